// Scene orchestration: incremental visibility equals a from-scratch pass, counters prove what was
// left out, renders are valid while lights change.
#include "core/scene.h"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <thread>

#include "core/image_io.h"
#include "core/raycast.h"
#include "core/synth/ground_truth.h"
#include "core/synth/scenes.h"
#include "tests/core/visibility_test_scene.h"

namespace relight {
namespace {

constexpr int kSize = 96;

struct Fixture {
  SynthScene scene;
  std::vector<ReferenceImage> refs;
};

const Fixture& Teapot() {
  static const Fixture* f = [] {
    auto* out = new Fixture;
    auto scene = MakeScene("teapot");
    EXPECT_TRUE(scene.ok()) << scene.status();
    out->scene = *scene;
    auto gt = GroundTruth::Create(out->scene);
    EXPECT_TRUE(gt.ok()) << gt.status();
    for (const Camera& c : ReferenceCameras(out->scene, 3, kSize, kSize))
      out->refs.push_back(gt->RenderReference(c));
    return out;
  }();
  return *f;
}

Light PointAbove(const SynthScene& s, double x_shift = 0.0) {
  Light l;
  l.kind = LightKind::kPoint;
  const Eigen::Vector3d c = s.bounds.center();
  const double d = s.bounds.diagonal().norm();
  l.position = c + Eigen::Vector3d(0.3 * d + x_shift, 0.2 * d, 0.8 * d);
  l.intensity = Eigen::Vector3f::Constant(static_cast<float>(d * d));
  return l;
}

// A sphere light of 64 strata where PointAbove puts its point light.
Light SphereAbove(const SynthScene& s) {
  Light l = PointAbove(s);
  l.kind = LightKind::kArea;
  l.shape = AreaShape::kSphere;
  l.radius = 0.08 * s.bounds.diagonal().norm();
  l.samples = 64;
  return l;
}

double MaxAbsDiff(const cv::Mat1f& a, const cv::Mat1f& b) { return cv::norm(a, b, cv::NORM_INF); }

TEST(SceneTest, DeclaredEnvironmentShowsBehindTheTeapot) {
  // A reference whose background is declared a (uniformly grey) sky shows it in the scene's
  // frames; undeclared, the same colours are empty background and nothing is looked up.
  const Fixture& f = Teapot();
  ReferenceImage sky = f.refs[0];
  sky.colour = sky.colour.clone();
  for (int v = 0; v < kSize; ++v)
    for (int u = 0; u < kSize; ++u)
      if (sky.disparity(v, u) == 0.0f) sky.colour(v, u) = cv::Vec3f(0.2f, 0.3f, 0.4f);
  for (bool declared : {true, false}) {
    sky.points_at_infinity = declared;
    Scene scene;
    ASSERT_TRUE(scene.AddReference("sky", sky).ok());
    auto frame = scene.Render(f.refs[0].camera, RenderOptions{});
    ASSERT_TRUE(frame.ok()) << frame.status();
    // Its own view: the identity lookup shows every background pixel (outside the closing of the
    // valid mask: holes stay holes) whose reference pixel is a point at infinity, in its colour.
    const cv::Mat1b holes = ClosingHoles(frame->valid, RenderOptions{}.hole_radius);
    int64_t background = 0;
    for (int v = 0; v < kSize; ++v)
      for (int u = 0; u < kSize; ++u) {
        if (frame->valid(v, u) || (!holes.empty() && holes(v, u)) || sky.disparity(v, u) != 0.0f)
          continue;
        ++background;
        if (declared) {
          EXPECT_EQ(frame->rgb(v, u), cv::Vec3f(0.2f, 0.3f, 0.4f)) << u << "," << v;
        }
      }
    if (declared) {
      EXPECT_EQ(frame->environment_pixels, background);
      EXPECT_GT(background, kSize * kSize / 4);
    } else {
      EXPECT_EQ(frame->environment_pixels, 0);
    }
  }
}

TEST(SceneTest, PreparedReferenceIsCheckedAgainWhenCommitted) {
  // PrepareReference takes no lock, so the id can be taken before the commit: the commit refuses
  // it and changes nothing; a prepared reference with a free id commits like AddReference.
  const Fixture& f = Teapot();
  Scene scene;
  StatusOr<PreparedReference> early = scene.PrepareReference("a", f.refs[0]);
  ASSERT_TRUE(early.ok()) << early.status();
  ASSERT_TRUE(scene.AddReference("a", f.refs[1]).ok());
  EXPECT_EQ(scene.CommitReference(*std::move(early)).code(), absl::StatusCode::kAlreadyExists);
  ASSERT_EQ(scene.References().size(), 1u);
  StatusOr<PreparedReference> b = scene.PrepareReference("b", f.refs[0]);
  ASSERT_TRUE(b.ok());
  EXPECT_GT(b->prepare_ms, 0.0);
  ASSERT_TRUE(scene.CommitReference(*std::move(b)).ok());
  ASSERT_EQ(scene.References().size(), 2u);
  EXPECT_EQ(scene.References()[1].id, "b");
  EXPECT_EQ(scene.CommitReference(PreparedReference{}).code(), absl::StatusCode::kInvalidArgument);
}

TEST(SceneTest, AddReferenceRejectsDuplicatesAndBadInput) {
  const Fixture& f = Teapot();
  Scene scene;
  ASSERT_TRUE(scene.AddReference("a", f.refs[0]).ok());
  const Status dup = scene.AddReference("a", f.refs[1]);
  EXPECT_EQ(dup.code(), absl::StatusCode::kAlreadyExists);
  ReferenceImage bad = f.refs[1];
  bad.disparity = bad.disparity.clone();
  bad.disparity(3, 4) = NAN;
  const Status nan = scene.AddReference("b", bad);
  EXPECT_EQ(nan.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(nan.message().find("(4, 3)"), std::string::npos) << nan.message();
  // Beyond the float frame: 1e16 from the scene's origin (the first reference, near the world
  // origin), or 2e18 from the world origin (the first reference of another scene).
  auto moved = [&](const Eigen::Vector3d& eye) {
    ReferenceImage r = f.refs[1];
    StatusOr<Camera> cam =
        Camera::LookAt(kSize, kSize, 50, eye, eye + Eigen::Vector3d(0, 0, 1), {0, -1, 0});
    EXPECT_TRUE(cam.ok());
    r.camera = *cam;
    return r;
  };
  const Status far = scene.AddReference("c", moved({1e16, 0, 0}));
  EXPECT_EQ(far.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(far.message().find("from the scene's origin"), std::string::npos) << far.message();
  Scene elsewhere;
  const Status world = elsewhere.AddReference("d", moved({2e18, 0, 0}));
  EXPECT_EQ(world.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(world.message().find("from the world origin"), std::string::npos) << world.message();
  // The failed uploads changed nothing.
  ASSERT_EQ(scene.References().size(), 1u);
  EXPECT_EQ(scene.References()[0].id, "a");
}

TEST(SceneTest, ColourChangeTracesNothingAndMoveBackRestoresTheMask) {
  const Fixture& f = Teapot();
  Scene scene;
  for (size_t i = 0; i < 2; ++i)
    ASSERT_TRUE(scene.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
  Light light = PointAbove(f.scene);
  auto first = scene.SetLight("key", light);
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_TRUE(first->retraced);
  EXPECT_GT(first->rays_traced, 0);
  EXPECT_GT(first->skipped_background, 0);
  auto mask0 = scene.VisibilityMask("r0", "key");
  ASSERT_TRUE(mask0.ok());

  Light recoloured = light;
  recoloured.intensity = Eigen::Vector3f(5, 1, 1);
  auto colour = scene.SetLight("key", recoloured);
  ASSERT_TRUE(colour.ok());
  EXPECT_FALSE(colour->retraced);
  EXPECT_EQ(colour->rays_traced, 0);
  EXPECT_GT(colour->skipped_unchanged, 0);

  Light moved = PointAbove(f.scene, 0.5 * f.scene.bounds.diagonal().norm());
  auto move = scene.SetLight("key", moved);
  ASSERT_TRUE(move.ok());
  EXPECT_TRUE(move->retraced);
  auto moved_mask = scene.VisibilityMask("r0", "key");
  ASSERT_TRUE(moved_mask.ok());
  EXPECT_GT(MaxAbsDiff(*moved_mask, *mask0), 0.5) << "moving the light changed no shadow";

  ASSERT_TRUE(scene.SetLight("key", light).ok());
  auto back = scene.VisibilityMask("r0", "key");
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(MaxAbsDiff(*back, *mask0), 0.0) << "stale cache after moving the light back";
}

// The scene's tracing tuner: a point-like light traced anew is one trial (all references one
// way), so 2 kTrials moves time each way kTrials times; colour changes, area lights and reference
// changes are no trials; whichever way traces, the masks are the packet pass's.
TEST(SceneTest, PointLightEditsAreTheTracingTunersTrials) {
  const Fixture& f = Teapot();
  SceneOptions options;
  options.tracing_trial_min_rays = 1;
  Scene scene(options), reference_scene;  // reference_scene: default options, its own tuner
  for (size_t i = 0; i < 2; ++i) {
    ASSERT_TRUE(scene.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
    ASSERT_TRUE(reference_scene.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
  }
  const TracingTuner& tuner = scene.tracing_tuner();
  const double diag = f.scene.bounds.diagonal().norm();
  for (int k = 0; k < 2 * TracingTuner::kTrials; ++k) {
    const Light light = PointAbove(f.scene, 0.1 * k * diag);
    ASSERT_TRUE(scene.SetLight("key", light).ok());
    ASSERT_TRUE(reference_scene.SetLight("key", light).ok());  // below its minimum: packets
    for (const char* ref : {"r0", "r1"}) {
      auto a = scene.VisibilityMask(ref, "key"), b = reference_scene.VisibilityMask(ref, "key");
      ASSERT_TRUE(a.ok() && b.ok());
      EXPECT_EQ(MaxAbsDiff(*a, *b), 0.0) << "trial " << k << ", " << ref;
    }
  }
  EXPECT_EQ(tuner.Timed(ShadowTracing::kPackets16), TracingTuner::kTrials);
  EXPECT_EQ(tuner.Timed(ShadowTracing::kStream), TracingTuner::kTrials);
  EXPECT_EQ(reference_scene.tracing_tuner().Timed(ShadowTracing::kPackets16), 0);
  // No trials: a colour change (nothing traced), an area light, a reference added.
  Light recoloured = PointAbove(f.scene, 0.1 * (2 * TracingTuner::kTrials - 1) * diag);
  recoloured.intensity = Eigen::Vector3f(3, 1, 1);
  ASSERT_TRUE(scene.SetLight("key", recoloured).ok());
  ASSERT_TRUE(scene.SetLight("soft", SphereAbove(f.scene)).ok());
  ASSERT_TRUE(scene.AddReference("r2", f.refs[2]).ok());
  EXPECT_EQ(tuner.Timed(ShadowTracing::kPackets16) + tuner.Timed(ShadowTracing::kStream),
            2 * TracingTuner::kTrials);
}

// Light edits that trace nothing they can time (cancelled before they start) are no trials: the
// tuner still times kTrials edits of each way afterwards.
TEST(SceneTest, CancelledEditsDoNotUseUpTheTunersTrials) {
  const Fixture& f = Teapot();
  SceneOptions options;
  options.tracing_trial_min_rays = 1;
  Scene scene(options);
  ASSERT_TRUE(scene.AddReference("r0", f.refs[0]).ok());
  const double diag = f.scene.bounds.diagonal().norm();
  const std::atomic<bool> cancelled{true};
  for (int k = 0; k < 2 * TracingTuner::kTrials; ++k)
    EXPECT_EQ(
        scene.SetLight("key", PointAbove(f.scene, 0.1 * k * diag), {}, &cancelled).status().code(),
        absl::StatusCode::kCancelled);
  for (int k = 0; k < 2 * TracingTuner::kTrials; ++k)
    ASSERT_TRUE(scene.SetLight("key", PointAbove(f.scene, 0.1 * k * diag)).ok());
  EXPECT_EQ(scene.tracing_tuner().Timed(ShadowTracing::kPackets16), TracingTuner::kTrials);
  EXPECT_EQ(scene.tracing_tuner().Timed(ShadowTracing::kStream), TracingTuner::kTrials);
}

// Progressive refinement of an area light traced under an error target: RefineLight retraces it
// exactly (bit-equal to an exact SetLight on a fresh scene), once; a colour change in between
// keeps the approximate masks and so still refines.
TEST(SceneTest, RefineLightMakesAnApproximateAreaLightExact) {
  const Fixture& f = Teapot();
  Scene scene, exact_scene;
  for (size_t i = 0; i < 2; ++i) {
    ASSERT_TRUE(scene.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
    ASSERT_TRUE(exact_scene.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
  }
  const Light area = SphereAbove(f.scene);
  VisibilityBudget coarse;
  coarse.error_target = 0.2;
  auto approximate = scene.SetLight("soft", area, coarse);
  ASSERT_TRUE(approximate.ok()) << approximate.status();
  ASSERT_GT(approximate->error_estimate, 0.0) << "the coarse pass was exact: nothing to refine";
  Light recoloured = area;
  recoloured.intensity *= 0.5f;
  auto colour = scene.SetLight("soft", recoloured, coarse);
  ASSERT_TRUE(colour.ok());
  EXPECT_FALSE(colour->retraced);
  // The masks are still the coarse ones, and the answer says so (the server refines on it).
  EXPECT_EQ(colour->error_estimate, approximate->error_estimate);
  ASSERT_TRUE(exact_scene.SetLight("soft", recoloured).ok());

  auto refined = scene.RefineLight("soft");
  ASSERT_TRUE(refined.ok()) << refined.status();
  EXPECT_TRUE(refined->retraced);
  EXPECT_GT(refined->rays_traced, approximate->rays_traced);
  EXPECT_EQ(refined->error_estimate, 0.0);
  for (const char* ref : {"r0", "r1"}) {
    auto got = scene.VisibilityMask(ref, "soft");
    auto want = exact_scene.VisibilityMask(ref, "soft");
    ASSERT_TRUE(got.ok() && want.ok());
    EXPECT_EQ(MaxAbsDiff(*got, *want), 0.0) << ref;
  }
  auto again = scene.RefineLight("soft");
  ASSERT_TRUE(again.ok());
  EXPECT_FALSE(again->retraced);
  EXPECT_EQ(again->rays_traced, 0);
  EXPECT_EQ(scene.RefineLight("nope").status().code(), absl::StatusCode::kNotFound);
}

// A budgeted pass whose samples all agree reports no error although it traced 4 of 64 strata (an
// unoccluded plane under a rectangle light, out of time after the first batch): the scene must
// still treat the masks as approximate. It treated error 0 as exact: RefineLight traced nothing
// (the server schedules no refinement), and an added reference kept them.
TEST(SceneTest, ABudgetedMaskWithoutErrorIsStillApproximate) {
  testing::AnalyticScene plane;
  plane.shapes.push_back(testing::Shape{});  // z = 0, facing +z
  auto cam = Camera::LookAt(48, 48, 50, {0.3, -2, 3}, {0, 0, 0}, {0, 0, 1});
  ASSERT_TRUE(cam.ok());
  const testing::RenderedReference r = testing::RenderReference(plane, *cam);
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r0", r.ref).ok());
  Light area;
  area.kind = LightKind::kArea;
  area.position = {0, 0, 2};
  area.direction = {0, 0, -1};
  area.half_size = {0.3, 0.3};
  area.samples = 64;
  VisibilityBudget hurried;
  hurried.time_budget_ms = 1e-6;
  auto set = scene.SetLight("soft", area, hurried);
  ASSERT_TRUE(set.ok()) << set.status();
  EXPECT_EQ(set->error_estimate, 0.0);  // every traced sample agreed ...
  EXPECT_TRUE(set->approximate);        // ... but most strata were never traced
  const int64_t first_batch = set->rays_traced;
  auto refined = scene.RefineLight("soft");
  ASSERT_TRUE(refined.ok()) << refined.status();
  EXPECT_TRUE(refined->retraced);
  EXPECT_FALSE(refined->approximate);
  EXPECT_GT(refined->rays_traced, 8 * first_batch);  // 64 strata against the first 4 or so
  auto again = scene.RefineLight("soft");
  ASSERT_TRUE(again.ok());
  EXPECT_FALSE(again->retraced);
  EXPECT_EQ(again->rays_traced, 0);
}

// SceneOptions::max_reference_pixels is the validation's limit (relightd passes its
// --max-image-pixels: a scene validating with the core's default refused uploads the server took).
TEST(SceneTest, ReferenceSizeLimitComesFromTheOptions) {
  const Fixture& f = Teapot();
  const int64_t pixels = static_cast<int64_t>(f.refs[0].width()) * f.refs[0].height();
  SceneOptions small;
  small.max_reference_pixels = pixels - 1;
  Scene tight(small);
  const Status refused = tight.AddReference("r0", f.refs[0]);
  EXPECT_EQ(refused.code(), absl::StatusCode::kResourceExhausted) << refused;
  EXPECT_NE(refused.message().find(absl::StrCat(pixels - 1)), std::string::npos) << refused;
  small.max_reference_pixels = pixels;
  Scene exact(small);
  EXPECT_TRUE(exact.AddReference("r0", f.refs[0]).ok());
}

// A refinement that ends worse than the masks it would replace (its time budget runs out in the
// first batch of strata, coarser than the light's error target reached) keeps the masks.
TEST(SceneTest, ARefinementThatEndsWorseKeepsTheMasks) {
  const Fixture& f = Teapot();
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r0", f.refs[0]).ok());
  VisibilityBudget fine;
  fine.error_target = 0.02;
  auto set = scene.SetLight("soft", SphereAbove(f.scene), fine);
  ASSERT_TRUE(set.ok()) << set.status();
  ASSERT_GT(set->error_estimate, 0.0) << "exact already: nothing to refine";
  const auto before = scene.VisibilityMask("r0", "soft");
  ASSERT_TRUE(before.ok());
  VisibilityBudget hurried;
  hurried.error_target = 1e-7;
  hurried.time_budget_ms = 1e-6;  // out of time after the first batch
  auto refined = scene.RefineLight("soft", hurried);
  ASSERT_TRUE(refined.ok()) << refined.status();
  EXPECT_GT(refined->rays_traced, 0);  // it did trace a batch ...
  EXPECT_FALSE(refined->retraced);     // ... and dropped it
  EXPECT_EQ(refined->error_estimate, set->error_estimate);
  const auto after = scene.VisibilityMask("r0", "soft");
  ASSERT_TRUE(after.ok());
  EXPECT_EQ(MaxAbsDiff(*before, *after), 0.0);
}

// Adding a reference after an approximate area light: its old masks are retraced in full and
// exactly (an in-place update against the new meshes alone would keep V = 1 pixels whose untraced
// strata the old meshes block), equal to adding both references first.
TEST(SceneTest, AddingAReferenceRetracesAnApproximateLightExactly) {
  const Fixture& f = Teapot();
  Scene scene, exact_scene;
  ASSERT_TRUE(scene.AddReference("r0", f.refs[0]).ok());
  VisibilityBudget coarse;
  coarse.error_target = 0.2;
  auto set = scene.SetLight("soft", SphereAbove(f.scene), coarse);
  ASSERT_TRUE(set.ok()) << set.status();
  ASSERT_GT(set->error_estimate, 0.0);
  ASSERT_TRUE(scene.AddReference("r1", f.refs[1]).ok());
  for (size_t i = 0; i < 2; ++i)
    ASSERT_TRUE(exact_scene.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
  ASSERT_TRUE(exact_scene.SetLight("soft", SphereAbove(f.scene)).ok());
  for (const char* ref : {"r0", "r1"}) {
    auto got = scene.VisibilityMask(ref, "soft");
    auto want = exact_scene.VisibilityMask(ref, "soft");
    ASSERT_TRUE(got.ok() && want.ok());
    EXPECT_EQ(MaxAbsDiff(*got, *want), 0.0) << ref;
  }
  // Exact now: nothing left to refine.
  auto refined = scene.RefineLight("soft");
  ASSERT_TRUE(refined.ok());
  EXPECT_FALSE(refined->retraced);
}

// The §4.5 cache keeps each area light's unshadowed irradiance per reference: moving the point
// light recomputes no map, moving the area light recomputes its maps only, and every cached frame
// equals full reshading and a fresh scene's cached frame, bit for bit.
TEST(SceneTest, LightEditRecomputesOnlyThatLightsIrradianceMaps) {
  const Fixture& f = Teapot();
  Light area = PointAbove(f.scene, -0.5);
  area.kind = LightKind::kArea;
  area.shape = AreaShape::kSphere;
  area.radius = 0.05 * f.scene.bounds.diagonal().norm();
  area.samples = 16;
  Scene scene;
  for (size_t i = 0; i < 2; ++i)
    ASSERT_TRUE(scene.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
  ASSERT_TRUE(scene.SetLight("key", PointAbove(f.scene)).ok());
  ASSERT_TRUE(scene.SetLight("soft", area).ok());
  const Camera view = f.refs[2].camera;  // a view no reference has
  RenderOptions cached, full;
  cached.use_shading_cache = true;
  full.use_shading_cache = false;
  auto same_as_fresh_and_full = [&](const char* what) {
    Scene fresh;
    for (size_t i = 0; i < 2; ++i)
      ASSERT_TRUE(fresh.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
    for (const auto& [id, light] : scene.Lights()) ASSERT_TRUE(fresh.SetLight(id, light).ok());
    auto a = scene.Render(view, cached), b = scene.Render(view, full),
         c = fresh.Render(view, cached);
    ASSERT_TRUE(a.ok() && b.ok() && c.ok()) << what;
    EXPECT_EQ(cv::norm(a->rgb, b->rgb, cv::NORM_INF), 0.0) << what << ": cache vs full reshading";
    EXPECT_EQ(cv::norm(a->rgb, c->rgb, cv::NORM_INF), 0.0) << what << ": edited vs fresh scene";
  };
  ASSERT_TRUE(scene.Render(view, cached).ok());
  EXPECT_EQ(scene.irradiance_maps_computed(), 2);  // the area light, two references
  ASSERT_TRUE(scene.SetLight("key", PointAbove(f.scene, 0.4)).ok());
  same_as_fresh_and_full("point light moved");
  EXPECT_EQ(scene.irradiance_maps_computed(), 2);  // none recomputed
  Light moved = area;
  moved.position.x() += 0.3;
  ASSERT_TRUE(scene.SetLight("soft", moved).ok());
  same_as_fresh_and_full("area light moved");
  EXPECT_EQ(scene.irradiance_maps_computed(), 4);  // the area light's two maps only
  ASSERT_TRUE(scene.RemoveLight("key").ok());
  same_as_fresh_and_full("point light removed");
  EXPECT_EQ(scene.irradiance_maps_computed(), 4);
}

TEST(SceneTest, IncrementalReferenceChangesEqualFromScratch) {
  const Fixture& f = Teapot();
  const Light light = PointAbove(f.scene);
  // From scratch: all references first, then the light.
  Scene full;
  for (size_t i = 0; i < 3; ++i)
    ASSERT_TRUE(full.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
  ASSERT_TRUE(full.SetLight("key", light).ok());
  // Incremental: the light first, then references one by one.
  Scene incremental;
  ASSERT_TRUE(incremental.SetLight("key", light).ok());
  for (size_t i = 0; i < 3; ++i)
    ASSERT_TRUE(incremental.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
  for (int i = 0; i < 3; ++i) {
    const std::string id = absl::StrCat("r", i);
    auto a = full.VisibilityMask(id, "key"), b = incremental.VisibilityMask(id, "key");
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_EQ(MaxAbsDiff(*a, *b), 0.0) << id;
  }
  // Removing a reference equals never having added it.
  Scene two;
  for (size_t i = 0; i < 2; ++i)
    ASSERT_TRUE(two.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
  ASSERT_TRUE(two.SetLight("key", light).ok());
  ASSERT_TRUE(full.RemoveReference("r2").ok());
  for (int i = 0; i < 2; ++i) {
    const std::string id = absl::StrCat("r", i);
    auto a = full.VisibilityMask(id, "key"), b = two.VisibilityMask(id, "key");
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_EQ(MaxAbsDiff(*a, *b), 0.0) << id;
  }
  EXPECT_EQ(full.VisibilityMask("r2", "key").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(full.RemoveReference("r2").code(), absl::StatusCode::kNotFound);
}

// A removal cancelled during its retrace, or whose before_publish step fails (the server deletes
// the files there), changes nothing; the step runs once the new state is complete, and a removal
// that goes through runs it exactly once.
TEST(SceneTest, ARemovalThatIsCancelledOrCannotCommitChangesNothing) {
  const Fixture& f = Teapot();
  Scene scene;
  for (size_t i = 0; i < 2; ++i)
    ASSERT_TRUE(scene.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
  ASSERT_TRUE(scene.SetLight("key", PointAbove(f.scene)).ok());
  const auto before = scene.VisibilityMask("r0", "key");
  ASSERT_TRUE(before.ok());
  int commits = 0;
  const std::atomic<bool> cancelled{true};
  EXPECT_EQ(
      scene.RemoveReference("r1", &cancelled, [&] { return ++commits, absl::OkStatus(); }).code(),
      absl::StatusCode::kCancelled);
  EXPECT_EQ(commits, 0);
  EXPECT_EQ(scene
                .RemoveReference("r1", nullptr,
                                 [&] {
                                   ++commits;
                                   return absl::InternalError("disk full");
                                 })
                .code(),
            absl::StatusCode::kInternal);
  EXPECT_EQ(commits, 1);
  EXPECT_EQ(scene.References().size(), 2u);
  const auto kept = scene.VisibilityMask("r0", "key");
  ASSERT_TRUE(kept.ok());
  EXPECT_EQ(MaxAbsDiff(*before, *kept), 0.0);
  EXPECT_TRUE(scene.VisibilityMask("r1", "key").ok());
  EXPECT_TRUE(
      scene.RemoveReference("r1", nullptr, [&] { return ++commits, absl::OkStatus(); }).ok());
  EXPECT_EQ(commits, 2);
  EXPECT_EQ(scene.References().size(), 1u);
}

// A very narrow field of view (f = 3e9 px: a 96-px view of 2e-6 degrees) is beyond what float
// rays resolve (kMaxRayCastFocalPixels): a ray-cast request is drawn by the forward warp, bit for
// bit, instead of hits ~180 px off. At an ordinary focal length the two modes differ.
TEST(SceneTest, RayCastBeyondFloatResolutionIsTheForwardWarp) {
  const Fixture& f = Teapot();
  SceneOptions options;
  options.materials = f.scene.materials;
  Scene scene(options);
  ASSERT_TRUE(scene.AddReference("r0", f.refs[0]).ok());
  const Camera& ref = f.refs[0].camera;
  for (const double focal : {1.3 * ref.focal_pixels(), 3e9}) {  // not the identity view
    Eigen::Matrix3d K = ref.K();
    K(0, 0) = K(1, 1) = focal;
    auto cam = Camera::Create(ref.width(), ref.height(), K, ref.world_to_camera());
    ASSERT_TRUE(cam.ok()) << cam.status();
    RenderOptions warp, cast;
    warp.mode = ViewMode::kForwardWarp;
    cast.mode = ViewMode::kRayCast;
    auto a = scene.Render(*cam, warp), b = scene.Render(*cam, cast);
    ASSERT_TRUE(a.ok() && b.ok());
    const bool same =
        cv::countNonZero(a->valid != b->valid) == 0 && cv::norm(a->rgb, b->rgb, cv::NORM_INF) == 0;
    EXPECT_EQ(same, focal > kMaxRayCastFocalPixels) << "f = " << focal;
    EXPECT_GT(cv::countNonZero(a->valid), 100) << "f = " << focal;
  }
}

TEST(SceneTest, RenderFromAReferenceCameraMatchesTheTruth) {
  const Fixture& f = Teapot();
  SceneOptions options;
  options.materials = f.scene.materials;
  Scene scene(options);
  for (size_t i = 0; i < 3; ++i)
    ASSERT_TRUE(scene.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
  const Light light = PointAbove(f.scene);
  ASSERT_TRUE(scene.SetLight("key", light).ok());
  auto gt = GroundTruth::Create(f.scene);
  ASSERT_TRUE(gt.ok());
  const Camera& cam = f.refs[0].camera;
  const cv::Mat3f truth = gt->RenderRelit(cam, std::span<const Light>(&light, 1), 1);
  // Pixels deep in a true shadow (the pixel and its 8 neighbours unlit): there the truth is the
  // ambient term alone, so a renderer that lost the shadows (visibility 1) is off by the whole
  // diffuse term; scored on their own below.
  const cv::Mat1f true_vis = gt->TrueVisibility(f.refs[0], light, 1);
  cv::Mat1f neighbourhood_max;
  cv::dilate(true_vis, neighbourhood_max, cv::Mat());  // max over the 3x3 neighbourhood
  const cv::Mat1b deep_shadow = (neighbourhood_max == 0.0f) & (f.refs[0].disparity > 0);
  for (ViewMode mode : {ViewMode::kForwardWarp, ViewMode::kRayCast}) {
    RenderOptions options;
    options.mode = mode;
    auto frame = scene.Render(cam, options);
    ASSERT_TRUE(frame.ok()) << frame.status();
    ASSERT_EQ(frame->rgb.size(), truth.size());
    // Relative L1 error over pixels both cover; NaN would fail the finiteness check.
    double err = 0, sum = 0, shadow_err = 0, shadow_sum = 0;
    int64_t covered = 0, fg = 0, shadowed = 0;
    for (int v = 0; v < kSize; ++v)
      for (int u = 0; u < kSize; ++u) {
        const cv::Vec3f a = frame->rgb(v, u), b = truth(v, u);
        ASSERT_TRUE(std::isfinite(a[0]) && std::isfinite(a[1]) && std::isfinite(a[2]));
        if (f.refs[0].disparity(v, u) <= 0) continue;
        ++fg;
        if (!frame->valid(v, u)) continue;
        ++covered;
        for (int c = 0; c < 3; ++c) {
          err += std::abs(a[c] - b[c]);
          sum += std::abs(b[c]);
        }
        if (deep_shadow(v, u)) {
          ++shadowed;
          for (int c = 0; c < 3; ++c) {
            shadow_err += std::abs(a[c] - b[c]);
            shadow_sum += std::abs(b[c]);
          }
        }
      }

    // Ray casting misses pixel centres on a component's outer border (the mesh spans pixel
    // centres, so border centres lie on its edge): 4-6 % of the foreground at 96^2.
    const double min_coverage = mode == ViewMode::kForwardWarp ? 0.99 : 0.93;
    EXPECT_GE(static_cast<double>(covered) / fg, min_coverage) << "mode " << static_cast<int>(mode);
    // Tolerances: estimated normals and shadow edges differ from the truth on a 96^2 image.
    // Measured: 0.028 (warp) and 0.038 (ray cast) overall; 0.058 and 0.071 over the 197 pixels
    // deep in shadow, where the truth is ambient only.
    EXPECT_LE(err / sum, 0.05) << "mode " << static_cast<int>(mode);
    ASSERT_GT(shadowed, 100);
    EXPECT_LE(shadow_err / shadow_sum, 0.10) << "mode " << static_cast<int>(mode);
  }
}

// AddReference reports its stages in pipeline order, ending with kDone at fraction 1; a cancel
// set before the call, or during it (here at the BVH stage), answers CANCELLED and adds nothing:
// the id stays free, the other reference's visibility is unchanged.
TEST(SceneTest, AddReferenceReportsProgressInOrderAndHonoursCancel) {
  const Fixture& f = Teapot();
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r0", f.refs[0]).ok());
  ASSERT_TRUE(scene.SetLight("key", PointAbove(f.scene)).ok());
  auto before = scene.VisibilityMask("r0", "key");
  ASSERT_TRUE(before.ok());

  std::atomic<bool> cancel{true};
  Status s = scene.AddReference("r1", f.refs[1], {}, &cancel);
  EXPECT_EQ(s.code(), absl::StatusCode::kCancelled) << s;
  EXPECT_EQ(scene.References().size(), 1u);

  cancel = false;
  auto cancel_at_bvh = [&](PreprocessStage stage, double) {
    if (stage == PreprocessStage::kBvh) cancel = true;
  };
  s = scene.AddReference("r1", f.refs[1], cancel_at_bvh, &cancel);
  EXPECT_EQ(s.code(), absl::StatusCode::kCancelled) << s;
  ASSERT_EQ(scene.References().size(), 1u);
  auto after = scene.VisibilityMask("r0", "key");
  ASSERT_TRUE(after.ok());
  EXPECT_EQ(cv::countNonZero(*before != *after), 0);

  std::vector<std::pair<PreprocessStage, double>> reported;
  s = scene.AddReference("r1", f.refs[1], [&](PreprocessStage stage, double fraction) {
    reported.emplace_back(stage, fraction);
  });
  ASSERT_TRUE(s.ok()) << s;
  EXPECT_EQ(scene.References().size(), 2u);
  ASSERT_FALSE(reported.empty());
  for (size_t k = 0; k < reported.size(); ++k) {
    EXPECT_GE(reported[k].second, 0.0);
    EXPECT_LE(reported[k].second, 1.0);
    if (k > 0) {
      EXPECT_GE(static_cast<int>(reported[k].first), static_cast<int>(reported[k - 1].first));
    }
  }
  EXPECT_EQ(reported.back().first, PreprocessStage::kDone);
  EXPECT_EQ(reported.back().second, 1.0);
  bool saw_bvh = false;
  for (const auto& [stage, fraction] : reported) saw_bvh |= stage == PreprocessStage::kBvh;
  EXPECT_TRUE(saw_bvh) << "the cancel above was never tried at the BVH stage";
}

// The same with references of very different footprints: the far one's simplified mesh has a
// larger error, which every shadow ray's offset includes (OccluderMaxError). An incremental
// update that kept the pixels traced with the old offset would depend on the order of the
// changes; adding or removing a reference that changes the offset retraces everything.
TEST(SceneTest, IncrementalChangesEqualFromScratchWhenTheOffsetChanges) {
  const Fixture& f = Teapot();
  auto gt = GroundTruth::Create(f.scene);
  ASSERT_TRUE(gt.ok());
  // A coarse reference: the same view as r1 at a quarter of the resolution (4x the footprint).
  const ReferenceImage coarse =
      gt->RenderReference(ReferenceCameras(f.scene, 3, kSize / 4, kSize / 4)[1]);
  SceneOptions options;
  options.simplify_error_pixels = 2.0;  // a large simplification error, so that it matters
  const Light light = PointAbove(f.scene);
  Scene full(options), incremental(options), removed(options);
  ASSERT_TRUE(full.AddReference("r0", f.refs[0]).ok());
  ASSERT_TRUE(full.AddReference("coarse", coarse).ok());
  ASSERT_TRUE(full.SetLight("key", light).ok());
  ASSERT_TRUE(incremental.AddReference("r0", f.refs[0]).ok());
  ASSERT_TRUE(incremental.SetLight("key", light).ok());
  auto alone = incremental.VisibilityMask("r0", "key");
  ASSERT_TRUE(alone.ok());
  ASSERT_TRUE(incremental.AddReference("coarse", coarse).ok());
  for (const char* id : {"r0", "coarse"}) {
    auto a = full.VisibilityMask(id, "key"), b = incremental.VisibilityMask(id, "key");
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_EQ(MaxAbsDiff(*a, *b), 0.0) << id;
  }
  // Removing the coarse reference gives back the mask traced without it.
  ASSERT_TRUE(incremental.RemoveReference("coarse").ok());
  auto back = incremental.VisibilityMask("r0", "key");
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(MaxAbsDiff(*alone, *back), 0.0);
}

// A light edit or a refinement whose cancel flag is set (the client went away, or a mutation
// preempts the refinement) answers CANCELLED and changes nothing: no new light, the old light and
// its masks and error estimate as they were.
TEST(SceneTest, CancelledLightEditsChangeNothing) {
  const Fixture& f = Teapot();
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r0", f.refs[0]).ok());
  const Light area = SphereAbove(f.scene);
  VisibilityBudget coarse;
  coarse.error_target = 0.2;
  auto created = scene.SetLight("soft", area, coarse);
  ASSERT_TRUE(created.ok()) << created.status();
  ASSERT_GT(created->error_estimate, 0.0);
  auto mask = scene.VisibilityMask("r0", "soft");
  ASSERT_TRUE(mask.ok());

  const std::atomic<bool> cancel{true};
  auto added = scene.SetLight("new", PointAbove(f.scene), {}, &cancel);
  EXPECT_EQ(added.status().code(), absl::StatusCode::kCancelled) << added.status();
  Light moved = area;
  moved.position.x() += 0.1 * f.scene.bounds.diagonal().norm();
  auto move = scene.SetLight("soft", moved, coarse, &cancel);
  EXPECT_EQ(move.status().code(), absl::StatusCode::kCancelled) << move.status();
  auto refine = scene.RefineLight("soft", {}, &cancel);
  EXPECT_EQ(refine.status().code(), absl::StatusCode::kCancelled) << refine.status();

  const std::map<std::string, Light> lights = scene.Lights();
  ASSERT_EQ(lights.size(), 1u);
  EXPECT_EQ(lights.at("soft").position, area.position);
  auto after = scene.VisibilityMask("r0", "soft");
  ASSERT_TRUE(after.ok());
  EXPECT_EQ(MaxAbsDiff(*mask, *after), 0.0);
  // The coarse error is still there to refine, and a refinement without the flag does it.
  auto refined = scene.RefineLight("soft");
  ASSERT_TRUE(refined.ok());
  EXPECT_TRUE(refined->retraced);
  EXPECT_EQ(refined->error_estimate, 0.0);
}

TEST(SceneTest, RendersStayValidWhileLightsChange) {
  const Fixture& f = Teapot();
  Scene scene;
  for (size_t i = 0; i < 2; ++i)
    ASSERT_TRUE(scene.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
  ASSERT_TRUE(scene.SetLight("key", PointAbove(f.scene)).ok());
  std::atomic<bool> stop{false};
  std::atomic<int> bad{0}, frames{0};
  std::atomic<bool> rendering{false};
  std::thread viewer([&] {
    while (!stop) {
      rendering = true;
      auto frame = scene.Render(f.refs[1].camera);
      rendering = false;
      if (!frame.ok() || cv::checkRange(frame->rgb) == false) ++bad;
      ++frames;
    }
  });
  // Interleave: each edit waits until the viewer has finished another frame, so that renders and
  // retraces can overlap; a render in progress when an edit starts or ends shows that they did.
  int overlapped = 0;
  for (int k = 0; k < 12; ++k) {
    while (frames.load() <= k) std::this_thread::yield();
    const bool at_start = rendering.load();
    EXPECT_TRUE(scene.SetLight("key", PointAbove(f.scene, 0.05 * k)).ok());  // no ASSERT: join
    overlapped += at_start || rendering.load();
  }
  stop = true;
  viewer.join();
  EXPECT_EQ(bad.load(), 0);
  EXPECT_GT(overlapped, 0) << "no render overlapped an edit: the test showed nothing";
}

TEST(SceneTest, QueryPointsAnswersShadowAndLight) {
  const Fixture& f = Teapot();
  Scene scene;
  for (size_t i = 0; i < 3; ++i)
    ASSERT_TRUE(scene.AddReference(absl::StrCat("r", i), f.refs[i]).ok());
  Light overhead;
  overhead.kind = LightKind::kDirectional;
  overhead.direction = Eigen::Vector3d(0, 0, -1);  // straight down (+z is up)
  ASSERT_TRUE(scene.SetLight("sun", overhead).ok());
  const Eigen::Vector3d c = f.scene.bounds.center();
  const double h = f.scene.bounds.max().z();
  // Just above the ground under the teapot's centre: shadowed by the teapot. High above: lit.
  const std::vector<Eigen::Vector3d> points = {
      Eigen::Vector3d(c.x(), c.y(),
                      f.scene.bounds.min().z() + 0.01 * (h - f.scene.bounds.min().z())),
      Eigen::Vector3d(c.x(), c.y(), h + 1.0)};
  const std::vector<std::string> ids = {"sun"};
  auto answer = scene.QueryPoints(points, ids);
  ASSERT_TRUE(answer.ok()) << answer.status();
  ASSERT_EQ(answer->size(), 2u);
  EXPECT_EQ((*answer)[0], 0.0f);
  EXPECT_EQ((*answer)[1], 1.0f);
  const std::vector<std::string> unknown = {"nope"};
  EXPECT_EQ(scene.QueryPoints(points, unknown).status().code(), absl::StatusCode::kNotFound);
  const std::vector<Eigen::Vector3d> nan = {Eigen::Vector3d(NAN, 0, 0)};
  EXPECT_EQ(scene.QueryPoints(nan, ids).status().code(), absl::StatusCode::kInvalidArgument);
  // The ray bound counts the lights as this call sees them: 2 points x 1 sample, then the light
  // made an area light of 64 strata (2 x 64 rays).
  EXPECT_TRUE(scene.QueryPoints(points, ids, 2).ok());
  Light area = PointAbove(f.scene);
  area.kind = LightKind::kArea;
  area.shape = AreaShape::kSphere;
  area.radius = 0.05 * f.scene.bounds.diagonal().norm();
  area.samples = 64;
  ASSERT_TRUE(scene.SetLight("sun", area).ok());
  EXPECT_EQ(scene.QueryPoints(points, ids, 127).status().code(),
            absl::StatusCode::kResourceExhausted);
  EXPECT_TRUE(scene.QueryPoints(points, ids, 128).ok());
}

// Visibility is geometry: a black light still answers which points it would reach (the masks do
// not depend on intensity either), and points beyond the scene bound of 1e18 are refused, not
// cast to float (overflow) and traced.
TEST(SceneTest, QueryPointsIgnoresIntensityAndRefusesFarPoints) {
  const Fixture& f = Teapot();
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r0", f.refs[0]).ok());
  Light black;
  black.kind = LightKind::kDirectional;
  black.direction = Eigen::Vector3d(0, 0, -1);
  black.intensity.setZero();
  ASSERT_TRUE(scene.SetLight("black", black).ok());
  const std::vector<std::string> ids = {"black"};
  const std::vector<Eigen::Vector3d> above = {
      f.scene.bounds.center() + Eigen::Vector3d(0, 0, f.scene.bounds.diagonal().norm())};
  auto answer = scene.QueryPoints(above, ids);
  ASSERT_TRUE(answer.ok()) << answer.status();
  EXPECT_EQ((*answer)[0], 1.0f);
  for (const double x : {2e18, 1e39}) {
    const std::vector<Eigen::Vector3d> far = {Eigen::Vector3d(x, 0, 0)};
    const auto refused = scene.QueryPoints(far, ids);
    EXPECT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument) << x;
    EXPECT_NE(refused.status().message().find("points[0]"), std::string::npos);
  }
}

// A steep plane far away, stored as a disparity-kind 16-bit PNG: the quantisation steps are a few
// per cent of the disparity, more than the edge test allows a float plane. ReadPngReference records
// the step and Scene::AddReference widens the test by it, so the plane stays one component.
TEST(SceneTest, QuantisedPngPlaneStaysOneComponent) {
  constexpr int kW = 96, kH = 64;
  constexpr double kScale = 1000;  // 16-bit value per unit disparity: step 1e-3 / scene unit
  auto cam = Camera::LookAt(kW, kH, 40, {0, 0, -30}, {0, 0, 0}, {0, -1, 0});
  ASSERT_TRUE(cam.ok());
  // Plane through the origin, its normal 65 degrees from the view axis (the field of view is +-20).
  const double a = 65.0 * M_PI / 180.0;
  const Eigen::Vector3d n(std::sin(a), 0.0, -std::cos(a));
  const Eigen::Vector3d c = cam->center();
  cv::Mat1w disparity16(kH, kW);
  for (int v = 0; v < kH; ++v) {
    for (int u = 0; u < kW; ++u) {
      // X(z) = C + z (X1 - C) with X1 the point at z = 1; the plane n.X = 0 gives z.
      const Eigen::Vector3d d = cam->Backproject(u, v, 1.0) - c;
      const double z = -n.dot(c) / n.dot(d);
      ASSERT_GT(z, 0);
      disparity16(v, u) = static_cast<uint16_t>(std::lround(kScale / z));
    }
  }
  std::vector<uchar> colour_png, depth_png;
  ASSERT_TRUE(cv::imencode(".png", cv::Mat3b(kH, kW, cv::Vec3b(128, 128, 128)), colour_png));
  ASSERT_TRUE(cv::imencode(".png", disparity16, depth_png));
  PngReadOptions options;
  options.depth_scale = kScale;
  options.depth_kind = DepthKind::kDisparity;
  auto ref =
      ReadPngReference(std::string(colour_png.begin(), colour_png.end()),
                       std::string(depth_png.begin(), depth_png.end()), *cam, "plane", options);
  ASSERT_TRUE(ref.ok()) << ref.status();
  ASSERT_DOUBLE_EQ(ref->disparity_quantum, 1.0 / kScale);

  Scene scene;
  ASSERT_TRUE(scene.AddReference("quantised", *ref).ok());
  EXPECT_EQ(scene.References()[0].components, 1);
  // Control: the same samples read as float data shatter, so the quantum is what holds them.
  ReferenceImage as_float = *ref;
  as_float.disparity_quantum = 0;
  ASSERT_TRUE(scene.AddReference("float", as_float).ok());
  EXPECT_GT(scene.References()[1].components, 1);
}

TEST(SceneTest, EmptySceneRendersBackground) {
  Scene scene;
  auto cam = Camera::LookAt(32, 24, 60, {0, 0, 0}, {0, 0, 1}, {0, -1, 0});
  ASSERT_TRUE(cam.ok());
  Light l;
  ASSERT_TRUE(scene.SetLight("l", l).ok());
  auto frame = scene.Render(*cam);
  ASSERT_TRUE(frame.ok()) << frame.status();
  EXPECT_EQ(cv::countNonZero(frame->valid), 0);
}

}  // namespace
}  // namespace relight
