// Stability: fields of view 1 ... 170 degrees, grazing light (n.l ~ +-1e-6) and grazing view
// (89 degrees), a light at the camera centre, a light on a surface, a light inside a closed box.
// Every case asserts finite outputs and a correct result against analytic geometry or the synth
// GroundTruth. Tolerances: docs/stability.md.
#include <gtest/gtest.h>

#include <cmath>
#include <set>

#include "absl/strings/str_cat.h"
#include "core/mesh.h"
#include "core/scene.h"
#include "core/segment.h"
#include "core/synth/ground_truth.h"
#include "core/synth/scenes.h"
#include "core/synth/shapes.h"
#include "tests/stability/stability_util.h"

namespace relight::stability {
namespace {

constexpr double kDeg = M_PI / 180.0;

Quad BigPlane(const Eigen::Vector3d& c, const Eigen::Vector3d& n, double extent,
              Eigen::Vector3f albedo = Eigen::Vector3f(0.6f, 0.5f, 0.4f)) {
  Quad q;
  q.c = c;
  const Eigen::Vector3d helper =
      std::abs(n.y()) < 0.9 ? Eigen::Vector3d::UnitY() : Eigen::Vector3d::UnitX();
  q.a = extent * n.cross(helper).normalized();
  q.b = extent * n.cross(q.a).normalized();
  q.albedo = albedo;
  return q;
}

Light Directional(const Eigen::Vector3d& travel, float irradiance = 1.0f) {
  Light l;
  l.kind = LightKind::kDirectional;
  l.direction = travel.normalized();
  l.intensity = Eigen::Vector3f::Constant(irradiance);
  return l;
}

// Largest angle (rad) between estimated and analytic normals over pixels of object `id` (-1: all).
double WorstNormal(const ReferenceImage& ref, const QuadScene& qs, const cv::Mat3f& normals) {
  double worst = 0;
  for (int v = 0; v < ref.height(); ++v)
    for (int u = 0; u < ref.width(); ++u) {
      const int id = ref.object_id(v, u);
      if (id < 0) continue;
      const cv::Vec3f n = normals(v, u);
      worst = std::max(worst, AngleBetween(Eigen::Vector3d(n[0], n[1], n[2]).normalized(),
                                           FacingNormal(qs.quads[id], ref.camera.center())));
    }
  return worst;
}

// Largest distance (px) between a valid frame pixel and the projection of its source pixel.
double WorstWarp(const Frame& f, const ReferenceImage& ref, const Camera& desired) {
  double worst = 0;
  for (int v = 0; v < f.valid.rows; ++v)
    for (int u = 0; u < f.valid.cols; ++u) {
      if (!f.valid(v, u)) continue;
      const int p = f.source_pixel(v, u), su = p % ref.width(), sv = p / ref.width();
      const Eigen::Vector3d X = ref.camera.Backproject(su, sv, ref.disparity(sv, su));
      const Eigen::Vector3d proj = desired.Project(X);
      worst = std::max(worst, std::hypot(proj.x() - u, proj.y() - v));
    }
  return worst;
}

int CountLabels(const Segmentation& seg, const cv::Mat1i& ids, int id) {
  std::set<int> labels;
  for (int v = 0; v < ids.rows; ++v)
    for (int u = 0; u < ids.cols; ++u)
      if (ids(v, u) == id) labels.insert(seg.labels(v, u));
  return static_cast<int>(labels.size());
}

// ---- Fields of view ---------------------------------------------------------------------------
class FovTest : public ::testing::TestWithParam<double> {};

TEST_P(FovTest, PlaneAndOccluderAtEveryFieldOfView) {
  const double fov = GetParam();
  constexpr int W = 48, H = 36;
  const Camera cam = MakeCamera(W, H, fov, Eigen::Vector3d::Zero());
  // A plane tilted 20 degrees (its horizon is at 70 degrees off-axis: a 170-degree view sees the
  // disparity fall towards 0 there) and a square occluder covering ~30 % of the image width.
  QuadScene qs;
  qs.quads.push_back(
      BigPlane({0, 0, 10}, Eigen::Vector3d(-std::sin(20 * kDeg), 0, std::cos(20 * kDeg)), 1e4));
  // The occluder covers ~30 % of the image width at depth 5, or at depth 1.5 beyond 120 degrees
  // (at 170 degrees the tilted plane comes as near as ~2: a wide occluder at 5 would pierce it and
  // form a crease).
  const double tan_half = std::tan(fov / 2 * kDeg);
  const double occ_z = fov > 120 ? 1.5 : 5.0, half = 0.3 * occ_z * tan_half;
  Quad occ;
  occ.c = {0, 0, occ_z};
  occ.a = {half, 0, 0};
  occ.b = {0, half, 0};
  qs.quads.push_back(occ);
  const ReferenceImage ref = RenderQuads(cam, qs);
  ASSERT_GT(cv::countNonZero(ref.object_id == 1), 9);
  const PreprocessedReference prep = Preprocess(ref);
  EXPECT_EQ(CountLabels(prep.segmentation, ref.object_id, 0), 1) << "fov " << fov;
  EXPECT_EQ(CountLabels(prep.segmentation, ref.object_id, 1), 1) << "fov " << fov;
  ASSERT_EQ(CountNonFinite(prep.normals), 0);
  const double worst_n = WorstNormal(ref, qs, prep.normals);
  if (getenv("STAB_DEBUG")) {
    for (int v = 0; v < H; ++v)
      for (int u = 0; u < W; ++u) {
        const int id = ref.object_id(v, u);
        if (id < 0) continue;
        const cv::Vec3f n = prep.normals(v, u);
        const double e = AngleBetween(Eigen::Vector3d(n[0], n[1], n[2]).normalized(),
                                      FacingNormal(qs.quads[id], cam.center()));
        if (e > 1e-4)
          printf("normal err %g at (%d, %d) id %d disp %g\n", e, u, v, id, ref.disparity(v, u));
      }
  }
  EXPECT_LT(worst_n, 1e-3) << "fov " << fov;

  Scene scene;
  ASSERT_TRUE(scene.AddReference("r", ref).ok());
  // Shadow offset proportional to the image (the light's slope capped at 60 degrees), towards -x
  // and -y, where the occluder's shadow falls clear of the occluder's own image (towards +x half
  // as far, it lay mostly behind it: 0-6 interior shadow pixels, a check that could hardly fail).
  const double slope = std::min(tan_half, std::tan(60 * kDeg));
  const Light light = Directional({-slope, -0.5 * slope, 1});
  ASSERT_TRUE(scene.SetLight("l", light).ok());
  auto mask = scene.VisibilityMask("r", "l");
  ASSERT_TRUE(mask.ok());
  ASSERT_TRUE(MaskIsSane(*mask));
  const cv::Mat1f truth = TrueQuadVisibility(ref, qs, light);
  const cv::Mat1b interior = InteriorMask(truth, ref.object_id, 1);
  int wrong = 0, shadowed = 0, lit = 0;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      if (!interior(v, u)) continue;
      wrong += (*mask)(v, u) != truth(v, u);
      shadowed += truth(v, u) == 0.0f;
      lit += truth(v, u) == 1.0f;
    }
  EXPECT_EQ(wrong, 0) << "fov " << fov;
  // Both kinds are checked away from the shadow's edges: 27-36 interior shadow pixels up to 120
  // degrees. At 170 degrees the occluder's shadow has no interior pixel (its edges are within
  // 2 px of each other in the image): lit pixels only there.
  EXPECT_GT(lit, 900) << "fov " << fov;
  if (fov <= 120) {
    EXPECT_GE(shadowed, 20) << "fov " << fov;
  }

  // A desired camera moved by 4 % of the half-width seen at the occluder and turned by 2 % of the
  // field of view.
  const double side = 0.04 * occ_z * tan_half;
  const Eigen::Matrix3d R =
      Eigen::AngleAxisd(0.02 * fov * kDeg, Eigen::Vector3d::UnitY()).toRotationMatrix().transpose();
  const Camera desired = MakeCamera(W, H, fov, {side, 0.5 * side, 0}, R);
  auto frame = scene.Render(desired);
  ASSERT_TRUE(frame.ok());
  ASSERT_TRUE(FrameIsFinite(*frame));
  EXPECT_GT(cv::countNonZero(frame->valid), W * H / 2);
  // The nearest-corner rule: within 1 px where magnification ~1; at 170 degrees the image edge
  // magnifies by up to 1 / cos^2(85 deg) between views, so allow the quad's projected size there.
  EXPECT_LE(WorstWarp(*frame, ref, desired), fov > 120 ? 3.0 : 1.0) << "fov " << fov;
}

INSTANTIATE_TEST_SUITE_P(Fovs, FovTest, ::testing::Values(1.0, 10.0, 60.0, 120.0, 170.0),
                         [](const ::testing::TestParamInfo<double>& info) {
                           return "fov_" + std::to_string(static_cast<int>(info.param));
                         });

// ---- Grazing light --------------------------------------------------------------------------
// A fronto-parallel plane and a directional light with n.l = c (tiny, either sign, or exactly 0).
// c > 0: every pixel lit (the plane must not shadow itself along the grazing ray), the rendered
// colour rho (1 + E c / pi). c <= 0: facing away, V = 0, colour rho (ambient only).
TEST(GrazingTest, GrazingDirectionalLight) {
  constexpr int W = 40, H = 30;
  const Camera cam = MakeCamera(W, H, 50, Eigen::Vector3d::Zero());
  QuadScene qs;
  // Tilted 35 degrees so that its float vertices are not exactly planar.
  const Eigen::Vector3d n(std::sin(35 * kDeg), 0, -std::cos(35 * kDeg));  // faces the camera
  qs.quads.push_back(BigPlane({0, 0, 7}, n, 1e3));
  const ReferenceImage ref = RenderQuads(cam, qs);
  ASSERT_EQ(cv::countNonZero(ref.object_id == 0), W * H);
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r", ref).ok());
  const Eigen::Vector3d t = n.cross(Eigen::Vector3d::UnitY()).normalized();  // in the plane
  for (const double c : {1e-6, 1e-3, 0.0, -1e-6}) {
    // wi = -direction = c n + sqrt(1 - c^2) t.
    const Eigen::Vector3d wi = c * n + std::sqrt(1 - c * c) * t;
    const Light light = Directional(-wi, 1000.0f);
    auto stats = scene.SetLight("l", light);
    ASSERT_TRUE(stats.ok());
    auto mask = scene.VisibilityMask("r", "l");
    ASSERT_TRUE(mask.ok());
    ASSERT_TRUE(MaskIsSane(*mask));
    const int lit = cv::countNonZero(*mask == 1.0f);
    // The estimated normals are float, from float disparity: n.l is known to ~1e-6 absolute, so
    // at |n.l| <= 1e-6 a pixel may count as facing away (V = 0) or not. What must never happen is
    // a traced ray that the plane's own mesh blocks: lit + facing away = every pixel.
    EXPECT_EQ(lit + stats->skipped_facing_away, W * H) << "self-shadowing at n.l = " << c;
    if (c >= 1e-3) {
      EXPECT_EQ(lit, W * H) << "n.l = " << c;
    }
    if (c < 0) {
      EXPECT_LE(lit, W * H / 20) << "lit while facing away, n.l = " << c;
    }
    auto frame = scene.Render(cam);
    ASSERT_TRUE(frame.ok());
    ASSERT_TRUE(FrameIsFinite(*frame));
    double worst = 0;
    for (int v = 0; v < H; ++v)
      for (int u = 0; u < W; ++u)
        for (int k = 0; k < 3; ++k) {
          const double rho = qs.quads[0].albedo[k];
          const double want = rho * (1 + 1000.0 * std::max(c, 0.0) / M_PI);
          worst = std::max(worst, std::abs(frame->rgb(v, u)[k] - want) / rho);
        }
    // |error| <= rho E |n.l error| / pi with the normals' measured n.l error 2e-6.
    EXPECT_LT(worst, 1000.0 * 2e-6 / M_PI) << "n.l = " << c;
    RecordProperty(absl::StrCat("worst_rgb_over_rho_at_", c), std::to_string(worst));
  }
}

// A point light in the plane's tangent plane, lifted by 1e-6 of its distance: n.l ~ 1e-6 at every
// pixel; the plane is lit everywhere, never self-shadowed.
TEST(GrazingTest, GrazingPointLight) {
  constexpr int W = 40, H = 30;
  const Camera cam = MakeCamera(W, H, 50, Eigen::Vector3d::Zero());
  QuadScene qs;
  const Eigen::Vector3d n(std::sin(35 * kDeg), 0, -std::cos(35 * kDeg));
  qs.quads.push_back(BigPlane({0, 0, 7}, n, 1e3));
  const ReferenceImage ref = RenderQuads(cam, qs);
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r", ref).ok());
  const Eigen::Vector3d t = n.cross(Eigen::Vector3d::UnitY()).normalized();
  Light l;
  l.kind = LightKind::kPoint;
  l.position = Eigen::Vector3d(0, 0, 7) + 50.0 * t + 50e-6 * n;
  l.intensity = Eigen::Vector3f::Constant(2500.0f);
  auto stats = scene.SetLight("l", l);
  ASSERT_TRUE(stats.ok());
  auto mask = scene.VisibilityMask("r", "l");
  ASSERT_TRUE(mask.ok());
  // As above: pixels are lit or (float normals, n.l ~ 1e-6) facing away, never self-shadowed.
  EXPECT_EQ(cv::countNonZero(*mask == 1.0f) + stats->skipped_facing_away, W * H);
  EXPECT_GT(cv::countNonZero(*mask == 1.0f), W * H / 2);
  auto frame = scene.Render(cam);
  ASSERT_TRUE(frame.ok());
  EXPECT_TRUE(FrameIsFinite(*frame));
}

// ---- Grazing view -----------------------------------------------------------------------------
// The camera sees a plane at 89 degrees incidence near its horizon: disparity falls steeply to 0
// but stays affine, so the plane is one component; normals and the warp stay correct.
TEST(GrazingTest, GrazingView) {
  constexpr int W = 48, H = 32;
  const Camera cam = MakeCamera(W, H, 60, Eigen::Vector3d::Zero());
  QuadScene qs;
  // Normal at 89 degrees to the optical axis: the plane's horizon is 1 degree left of the centre.
  const Eigen::Vector3d n(std::sin(89 * kDeg), 0, -std::cos(89 * kDeg));
  qs.quads.push_back(BigPlane({0.5, 0, 10}, n, 1e3));
  const ReferenceImage ref = RenderQuads(cam, qs);
  const int fg = cv::countNonZero(ref.object_id == 0);
  ASSERT_GT(fg, W * H / 3);
  ASSERT_LT(fg, W * H);
  const PreprocessedReference prep = Preprocess(ref);
  EXPECT_EQ(CountLabels(prep.segmentation, ref.object_id, 0), 1);
  ASSERT_EQ(CountNonFinite(prep.normals), 0);
  const double worst_n = WorstNormal(ref, qs, prep.normals);
  EXPECT_LT(worst_n, 1e-2) << "grazing view normals";
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r", ref).ok());
  ASSERT_TRUE(scene.SetLight("l", Directional({1, 0.1, 0.2})).ok());
  auto mask = scene.VisibilityMask("r", "l");
  ASSERT_TRUE(mask.ok());
  EXPECT_EQ(cv::countNonZero(*mask == 1.0f), fg) << "a lone plane facing the light is lit";
  const Camera desired = MakeCamera(W, H, 60, {-0.2, 0.1, 0.3});
  auto frame = scene.Render(desired);
  ASSERT_TRUE(frame.ok());
  ASSERT_TRUE(FrameIsFinite(*frame));
  // Grazing surfaces stretch between views: a quad can cover several desired pixels.
  EXPECT_LE(WorstWarp(*frame, ref, desired), 2.0);
}

// ---- Light and camera coincident ----------------------------------------------------------------
// A point light at the reference camera's centre: every surface the camera sees is lit (the shadow
// ray retraces the view ray). Zero shadowed pixels, also with the same reference added twice.
TEST(CoincidentTest, LightAtTheCameraLightsEverythingItSees) {
  constexpr int W = 48, H = 40;
  const Camera cam = MakeCamera(W, H, 60, Eigen::Vector3d(3, -2, 1));
  QuadScene qs;
  qs.quads.push_back(
      BigPlane(Eigen::Vector3d(3, -2, 11), Eigen::Vector3d(0.3, 0.2, -1).normalized(), 1e3));
  Quad occ;
  occ.c = Eigen::Vector3d(3.2, -2.1, 6);
  occ.a = {1, 0.2, 0};
  occ.b = {-0.1, 0.5, 0.3};
  qs.quads.push_back(occ);
  const ReferenceImage ref = RenderQuads(cam, qs);
  ASSERT_GT(cv::countNonZero(ref.object_id == 1), 30);
  Light l;
  l.kind = LightKind::kPoint;
  l.position = cam.center();
  l.intensity = Eigen::Vector3f::Constant(100.0f);
  for (int copies = 1; copies <= 2; ++copies) {
    Scene scene;
    for (int i = 0; i < copies; ++i)
      ASSERT_TRUE(scene.AddReference(absl::StrCat("r", i), ref).ok());
    ASSERT_TRUE(scene.SetLight("l", l).ok());
    for (int i = 0; i < copies; ++i) {
      auto mask = scene.VisibilityMask(absl::StrCat("r", i), "l");
      ASSERT_TRUE(mask.ok());
      EXPECT_EQ(cv::countNonZero(*mask != 1.0f), 0) << copies << " copies, ref " << i;
    }
    auto frame = scene.Render(cam);
    ASSERT_TRUE(frame.ok());
    EXPECT_TRUE(FrameIsFinite(*frame));
  }
}

// ---- Light on a surface -----------------------------------------------------------------------
// A point light exactly at a pixel's point of the back plane (n.l = 0 on that plane, r = 0 at that
// pixel): the back plane and the occluder (which faces away from it) get no direct light, so the
// frame is the ambient term rho everywhere, up to the float normals' n.l ~ 1e-7.
TEST(LightOnSurfaceTest, LightOnTheBackPlane) {
  constexpr int W = 48, H = 40;
  const Camera cam = MakeCamera(W, H, 60, Eigen::Vector3d::Zero());
  QuadScene qs;
  qs.quads.push_back(BigPlane({0, 0, 10}, Eigen::Vector3d(0, 0, -1), 1e3));
  Quad occ;
  occ.c = {0, 0, 5};
  occ.a = {1, 0, 0};
  occ.b = {0, 1, 0};
  qs.quads.push_back(occ);
  const ReferenceImage ref = RenderQuads(cam, qs);
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r", ref).ok());
  Light l;
  l.kind = LightKind::kPoint;
  l.position = cam.Backproject(5, 7, ref.disparity(7, 5));  // exactly on a pixel of the back plane
  l.intensity = Eigen::Vector3f::Constant(1.0f);
  ASSERT_TRUE(scene.SetLight("l", l).ok());
  auto mask = scene.VisibilityMask("r", "l");
  ASSERT_TRUE(mask.ok());
  ASSERT_TRUE(MaskIsSane(*mask));
  auto frame = scene.Render(cam);
  ASSERT_TRUE(frame.ok());
  ASSERT_TRUE(FrameIsFinite(*frame));
  double worst = 0;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u)
      for (int k = 0; k < 3; ++k) {
        const double rho = ref.colour(v, u)[k];
        worst = std::max(worst, std::abs(frame->rgb(v, u)[k] - rho) / rho);
      }
  EXPECT_LT(worst, 1e-3) << "direct light from a light lying in the surface";
  EXPECT_EQ((*mask)(7, 5), 0.0f) << "the pixel at the light";
}

// A point light exactly on a pixel's point of the occluder (which faces the camera): the back
// plane sees the light unobstructed (the occluder plane is crossed only at the light itself), the
// occluder gets no direct light (n.l = 0).
TEST(LightOnSurfaceTest, LightOnTheOccluderLightsTheBackPlane) {
  constexpr int W = 48, H = 40;
  const Camera cam = MakeCamera(W, H, 60, Eigen::Vector3d::Zero());
  QuadScene qs;
  qs.quads.push_back(BigPlane({0, 0, 10}, Eigen::Vector3d(0, 0, -1), 1e3));
  Quad occ;
  occ.c = {0, 0, 5};
  occ.a = {1.2, 0, 0};
  occ.b = {0, 1.2, 0};
  qs.quads.push_back(occ);
  const ReferenceImage ref = RenderQuads(cam, qs);
  ASSERT_EQ(ref.object_id(H / 2, W / 2), 1);
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r", ref).ok());
  Light l;
  l.kind = LightKind::kPoint;
  l.position = cam.Backproject(W / 2, H / 2, ref.disparity(H / 2, W / 2));
  ASSERT_TRUE(scene.SetLight("l", l).ok());
  auto mask = scene.VisibilityMask("r", "l");
  ASSERT_TRUE(mask.ok());
  ASSERT_TRUE(MaskIsSane(*mask));
  int back = 0, back_lit = 0;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      if (ref.object_id(v, u) != 0) continue;
      ++back;
      back_lit += (*mask)(v, u) == 1.0f;
    }
  EXPECT_EQ(back_lit, back) << "back-plane pixels shadowed by the surface the light lies on";
  auto frame = scene.Render(cam);
  ASSERT_TRUE(frame.ok());
  EXPECT_TRUE(FrameIsFinite(*frame));
}

// ---- Light inside a closed object --------------------------------------------------------------
// A closed box on a ground plane seen by a ring of references, a point light at the box's centre:
// the truth is dark everywhere (no light escapes). The box's outer faces face away from the light
// (V = 0 exactly); on the ground, light may leak only where the meshes of different references
// meet the box's bottom edge (within half a pixel of the contact, visibility.h).
TEST(LightInsideTest, LightInsideAClosedBox) {
  SynthScene s;
  s.name = "box_on_ground";
  TriangleMesh ground = MakePlane(4, 4);
  ground.object_id = 0;
  TriangleMesh box = MakeBox({-0.5, -0.4, 0}, {0.5, 0.4, 0.9});
  box.object_id = 1;
  s.objects = {ground, box};
  s.albedo[0] = {0.7f, 0.7f, 0.7f};
  s.albedo[1] = {0.8f, 0.3f, 0.2f};
  s.bounds = Bounds(ground).extend(Bounds(box));
  auto gt = GroundTruth::Create(s);
  ASSERT_TRUE(gt.ok()) << gt.status();
  Light l;
  l.kind = LightKind::kPoint;
  l.position = {0.05, -0.03, 0.45};
  l.intensity = Eigen::Vector3f::Constant(3.0f);
  Scene scene;
  std::vector<ReferenceImage> refs;
  for (const Camera& c : ReferenceCameras(s, 4, 64, 64)) {
    refs.push_back(gt->RenderReference(c));
    ASSERT_TRUE(scene.AddReference(absl::StrCat("r", refs.size() - 1), refs.back()).ok());
  }
  ASSERT_TRUE(scene.SetLight("l", l).ok());
  int ground_px = 0, ground_lit = 0, box_lit = 0, far_lit = 0;
  for (size_t i = 0; i < refs.size(); ++i) {
    const cv::Mat1f truth = gt->TrueVisibility(refs[i], l, 1);
    ASSERT_EQ(cv::countNonZero(truth), 0) << "ground truth: light escapes the box";
    auto mask = scene.VisibilityMask(absl::StrCat("r", i), "l");
    ASSERT_TRUE(mask.ok());
    ASSERT_TRUE(MaskIsSane(*mask));
    for (int v = 0; v < 64; ++v)
      for (int u = 0; u < 64; ++u) {
        const int id = refs[i].object_id(v, u);
        if (id == 1 && (*mask)(v, u) > 0) {
          // Only where the box's mesh meets the ground's (its pixel normal averages both
          // surfaces across the crease): within a pixel of a ground pixel.
          bool near_ground = false;
          for (int dv = -1; dv <= 1; ++dv)
            for (int du = -1; du <= 1; ++du) {
              const int uu = std::clamp(u + du, 0, 63), vv = std::clamp(v + dv, 0, 63);
              near_ground |= refs[i].object_id(vv, uu) == 0;
            }
          EXPECT_TRUE(near_ground)
              << "box face lit from inside at (" << u << ", " << v << "), ref " << i;
          ++box_lit;
        }
        if (id == 0) {
          ++ground_px;
          ground_lit += (*mask)(v, u) > 0;
          if ((*mask)(v, u) > 0) {
            bool near_box = false;
            for (int dv = -1; dv <= 1; ++dv)
              for (int du = -1; du <= 1; ++du) {
                const int uu = std::clamp(u + du, 0, 63), vv = std::clamp(v + dv, 0, 63);
                near_box |= refs[i].object_id(vv, uu) == 1;
              }
            far_lit += !near_box;
          }
        }
      }
  }
  RecordProperty("ground_leak_pixels", std::to_string(ground_lit));
  RecordProperty("box_contact_leak_pixels", std::to_string(box_lit));
  EXPECT_LE(box_lit, 8);
  EXPECT_LE(ground_lit, ground_px / 100) << ground_lit << " of " << ground_px << " ground pixels";
  // A leak only at the box's bottom contact (measured: 1 ground pixel lit, next to the box): no
  // lit ground pixel is more than a pixel away from the box, so no crack lets a wedge through.
  EXPECT_EQ(far_lit, 0) << far_lit << " lit ground pixels away from the box";
  auto frame = scene.Render(ViewBetween(s, 0.125, 64, 64));
  ASSERT_TRUE(frame.ok());
  EXPECT_TRUE(FrameIsFinite(*frame));
}

}  // namespace
}  // namespace relight::stability
