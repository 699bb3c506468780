// Stability: generalized disparity from 1e-9 to 1e3 (planes at depth 1e9 ... 1e-3). At every depth
// scale the same analytic scene (a tilted back plane and a square occluder halfway to it) must
// segment into exactly its two surfaces, give the planes' normals, cast the analytic shadow, and
// warp every pixel to where Camera::Project puts it. Tolerances: docs/stability.md.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>

#include "core/mesh.h"
#include "core/scene.h"
#include "core/segment.h"
#include "tests/stability/stability_util.h"

namespace relight::stability {
namespace {

constexpr int kW = 48, kH = 40;
constexpr double kFov = 60.0;

struct PlaneSetup {
  QuadScene scene;
  Camera cam;
  Light directional, point;
};

// Depth scale Z: back plane through (0, 0, Z) tilted 30 degrees about y, occluder square at Z / 2
// covering the central ~30 % of the image. Camera at `eye` looking down +z.
PlaneSetup MakeSetup(double Z, const Eigen::Vector3d& eye = Eigen::Vector3d::Zero()) {
  PlaneSetup s;
  const double k30 = 30.0 * M_PI / 180.0;
  Quad back;
  back.c = eye + Eigen::Vector3d(0, 0, Z);
  back.a = 10 * Z * Eigen::Vector3d(std::cos(k30), 0, std::sin(k30));
  back.b = 10 * Z * Eigen::Vector3d(0, 1, 0);
  back.albedo = Eigen::Vector3f(0.6f, 0.5f, 0.4f);
  Quad occ;
  const double half = 0.3 * (Z / 2) * std::tan(kFov / 2 * M_PI / 180.0);
  occ.c = eye + Eigen::Vector3d(0.02 * Z, 0.01 * Z, Z / 2);
  occ.a = Eigen::Vector3d(half, 0, 0);
  occ.b = Eigen::Vector3d(0, half, 0);
  occ.albedo = Eigen::Vector3f(0.2f, 0.7f, 0.3f);
  s.scene.quads = {back, occ};
  s.cam = MakeCamera(kW, kH, kFov, eye);
  s.directional.kind = LightKind::kDirectional;
  s.directional.direction = Eigen::Vector3d(0.8, 0.5, 1).normalized();
  s.directional.intensity = Eigen::Vector3f(1.0f, 0.8f, 0.6f);
  s.point.kind = LightKind::kPoint;
  s.point.position = eye + Z * Eigen::Vector3d(-0.3, -0.2, 0.1);
  // I / r^2 stays O(1) at every scale.
  s.point.intensity = Eigen::Vector3f::Constant(static_cast<float>(Z * Z));
  return s;
}

class DisparityRangeTest : public ::testing::TestWithParam<double> {};

TEST_P(DisparityRangeTest, SegmentationKeepsEachPlaneOneComponent) {
  const double Z = GetParam();
  const PlaneSetup s = MakeSetup(Z);
  const ReferenceImage ref = RenderQuads(s.cam, s.scene);
  ASSERT_EQ(cv::countNonZero(ref.disparity > 0), kW * kH);
  const PreprocessedReference prep = Preprocess(ref);
  EXPECT_EQ(prep.segmentation.num_components(), 2) << "Z = " << Z;
  int label_of[2] = {-2, -2};
  int wrong = 0;
  for (int v = 0; v < kH; ++v)
    for (int u = 0; u < kW; ++u) {
      const int id = ref.object_id(v, u), l = prep.segmentation.labels(v, u);
      if (label_of[id] == -2) label_of[id] = l;
      if (l != label_of[id] || l < 0) ++wrong;
    }
  EXPECT_EQ(wrong, 0) << "pixels whose label differs from their plane's";
  EXPECT_NE(label_of[0], label_of[1]) << "back plane and occluder merged";
}

TEST_P(DisparityRangeTest, NormalsMatchThePlanes) {
  const double Z = GetParam();
  const PlaneSetup s = MakeSetup(Z);
  const ReferenceImage ref = RenderQuads(s.cam, s.scene);
  const PreprocessedReference prep = Preprocess(ref);
  ASSERT_EQ(CountNonFinite(prep.normals), 0);
  double worst = 0;
  for (int v = 0; v < kH; ++v)
    for (int u = 0; u < kW; ++u) {
      const cv::Vec3f n = prep.normals(v, u);
      const Eigen::Vector3d got(n[0], n[1], n[2]);
      const Eigen::Vector3d want = FacingNormal(s.scene.quads[ref.object_id(v, u)], s.cam.center());
      EXPECT_NEAR(got.norm(), 1.0, 1e-5);
      worst = std::max(worst, AngleBetween(got.normalized(), want));
    }
  // Float disparity (relative rounding 6e-8) over a pixel's baseline: ~1e-5 rad; 1e-4 stated.
  EXPECT_LT(worst, 1e-4) << "Z = " << Z;
  RecordProperty("worst_normal_error_rad", std::to_string(worst));
}

TEST_P(DisparityRangeTest, VisibilityMatchesTheAnalyticShadow) {
  const double Z = GetParam();
  const PlaneSetup s = MakeSetup(Z);
  const ReferenceImage ref = RenderQuads(s.cam, s.scene);
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r", ref).ok());
  for (const auto& [id, light] : {std::pair{"dir", s.directional}, std::pair{"point", s.point}}) {
    ASSERT_TRUE(scene.SetLight(id, light).ok());
    auto mask = scene.VisibilityMask("r", id);
    ASSERT_TRUE(mask.ok()) << mask.status();
    ASSERT_TRUE(MaskIsSane(*mask));
    const cv::Mat1f truth = TrueQuadVisibility(ref, s.scene, light);
    ASSERT_GT(cv::countNonZero(truth == 0), 20) << "the scene must cast a shadow";
    ASSERT_GT(cv::countNonZero(truth == 1), 20);
    const cv::Mat1b interior = InteriorMask(truth, ref.object_id, 1);
    int interior_wrong = 0, all_wrong = 0;
    for (int v = 0; v < kH; ++v)
      for (int u = 0; u < kW; ++u) {
        const bool wrong = (*mask)(v, u) != truth(v, u);
        all_wrong += wrong;
        if (interior(v, u)) interior_wrong += wrong;
      }
    EXPECT_EQ(interior_wrong, 0) << id << ", Z = " << Z;
    // Shadow edges move by at most half a pixel of the occluder (its mesh spans pixel centres).
    EXPECT_LE(all_wrong, kW + kH) << id << ", Z = " << Z;
  }
}

TEST_P(DisparityRangeTest, WarpLandsWhereProjectSays) {
  const double Z = GetParam();
  const PlaneSetup s = MakeSetup(Z);
  const ReferenceImage ref = RenderQuads(s.cam, s.scene);
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r", ref).ok());
  ASSERT_TRUE(scene.SetLight("dir", s.directional).ok());
  const Eigen::Matrix3d R = Eigen::AngleAxisd(2.0 * M_PI / 180.0, Eigen::Vector3d::UnitY())
                                .toRotationMatrix()
                                .transpose();
  const Camera desired = MakeCamera(kW, kH, kFov, Z * Eigen::Vector3d(0.04, -0.02, -0.05), R);
  auto frame = scene.Render(desired);
  ASSERT_TRUE(frame.ok()) << frame.status();
  ASSERT_TRUE(FrameIsFinite(*frame));
  const cv::Mat1f truth = TrueQuadVisibility(ref, s.scene, s.directional);
  auto mask = scene.VisibilityMask("r", "dir");
  ASSERT_TRUE(mask.ok());
  int valid = 0, shade_checked = 0;  // shade_checked: source pixels whose mask equals the truth
  double worst_px = 0, worst_depth = 0, worst_rgb = 0;
  for (int v = 0; v < kH; ++v)
    for (int u = 0; u < kW; ++u) {
      if (!frame->valid(v, u)) continue;
      ++valid;
      ASSERT_EQ(frame->source_reference(v, u), 0);
      const int p = frame->source_pixel(v, u), su = p % kW, sv = p / kW;
      const Eigen::Vector3d X = ref.camera.Backproject(su, sv, ref.disparity(sv, su));
      const Eigen::Vector3d proj = desired.Project(X);
      worst_px = std::max(worst_px, std::hypot(proj.x() - u, proj.y() - v));
      // Depth: a quad gives the source plane's depth at this desired pixel centre (disparity
      // interpolated linearly: exact on a plane up to float); a point splat (component borders,
      // where the pixel centre lies outside every quad) gives its source point's own depth.
      const int id = ref.object_id(sv, su);
      const double z_plane = IntersectQuad(s.scene.quads[id], desired.center(), desired.Ray(u, v));
      const double d = frame->depth(v, u);
      double e = std::abs(d - proj.z()) / proj.z();
      if (std::isfinite(z_plane)) e = std::min(e, std::abs(d - z_plane) / z_plane);
      if (getenv("STAB_DEBUG") && e > 1e-6)
        printf("depth err %g at (%d,%d) src (%d,%d) id %d\n", e, u, v, su, sv, id);
      worst_depth = std::max(worst_depth, e);
      // Shading of the source pixel: rho (1 + E max(0, n.l) V / pi), V from the analytic truth.
      const Eigen::Vector3d n = FacingNormal(s.scene.quads[id], ref.camera.center());
      const double cosl = std::max(0.0, n.dot(-s.directional.direction));
      for (int c = 0; c < 3; ++c) {
        const double rho = s.scene.quads[id].albedo[c];
        const double want = rho * (1 + s.directional.intensity[c] * cosl * truth(sv, su) / M_PI);
        const double got = frame->rgb(v, u)[c];
        if (truth(sv, su) == (*mask)(sv, su))
          worst_rgb = std::max(worst_rgb, std::abs(got - want) / want);
      }
      shade_checked += truth(sv, su) == (*mask)(sv, su);
    }
  EXPECT_GT(valid, kW * kH * 7 / 10) << "Z = " << Z;
  // Nearest quad corner: within sqrt(2)/2 px at unit magnification; 1 px stated.
  EXPECT_LE(worst_px, 1.0) << "Z = " << Z;
  EXPECT_LT(worst_depth, 1e-5) << "Z = " << Z;
  EXPECT_LT(worst_rgb, 1e-4) << "Z = " << Z;
  // The shading check ran on nearly every valid pixel (the mask is wrong only at shadow edges).
  EXPECT_GT(shade_checked, valid * 95 / 100) << "Z = " << Z;
  RecordProperty("worst_px", std::to_string(worst_px));
  RecordProperty("worst_depth_rel", std::to_string(worst_depth));
}

INSTANTIATE_TEST_SUITE_P(DepthScales, DisparityRangeTest,
                         ::testing::Values(1e-3, 1e-1, 1.0, 1e2, 1e4, 1e6, 1e9),
                         [](const ::testing::TestParamInfo<double>& info) {
                           const int e = static_cast<int>(std::lround(std::log10(info.param)));
                           return e < 0 ? "depth_1e_m" + std::to_string(-e)
                                        : "depth_1e" + std::to_string(e);
                         });

// Both extremes in one image: an occluder at depth 1e-3 in front of a plane at depth 1e9
// (disparity 1e3 and 1e-9, twelve orders apart). Two components, every plane pixel lit by a light
// from the camera side (the tiny occluder's shadow falls far outside the image), no NaN.
TEST(DisparityRangeMixedTest, NearAndFarInOneImage) {
  QuadScene qs;
  Quad far;
  far.c = Eigen::Vector3d(0, 0, 1e9);
  far.a = Eigen::Vector3d(1e10, 0, 0);
  far.b = Eigen::Vector3d(0, 1e10, 0);
  Quad near;
  near.c = Eigen::Vector3d(0, 0, 1e-3);
  near.a = Eigen::Vector3d(1e-4, 0, 0);
  near.b = Eigen::Vector3d(0, 1e-4, 0);
  qs.quads = {far, near};
  const Camera cam = MakeCamera(kW, kH, kFov, Eigen::Vector3d::Zero());
  const ReferenceImage ref = RenderQuads(cam, qs);
  ASSERT_GT(cv::countNonZero(ref.object_id == 1), 16);
  const PreprocessedReference prep = Preprocess(ref);
  EXPECT_EQ(prep.segmentation.num_components(), 2);
  EXPECT_EQ(CountNonFinite(prep.normals), 0);
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r", ref).ok());
  Light l;
  l.kind = LightKind::kDirectional;
  l.direction = Eigen::Vector3d(0.3, 0.1, 1).normalized();
  ASSERT_TRUE(scene.SetLight("l", l).ok());
  auto mask = scene.VisibilityMask("r", "l");
  ASSERT_TRUE(mask.ok());
  ASSERT_TRUE(MaskIsSane(*mask));
  const cv::Mat1f truth = TrueQuadVisibility(ref, qs, l);
  EXPECT_EQ(cv::countNonZero(truth != *mask), 0);
  // The desired camera moves 1e-4 (a tenth of the near depth): the near square shifts by
  // fx * 1e-4 / 1e-3 ~ 4 px, the far plane by 4e-12 px.
  const Camera desired = MakeCamera(kW, kH, kFov, Eigen::Vector3d(1e-4, 0, 0));
  auto frame = scene.Render(desired);
  ASSERT_TRUE(frame.ok());
  ASSERT_TRUE(FrameIsFinite(*frame));
  double worst_px = 0;
  for (int v = 0; v < kH; ++v)
    for (int u = 0; u < kW; ++u) {
      if (!frame->valid(v, u)) continue;
      const int p = frame->source_pixel(v, u), su = p % kW, sv = p / kW;
      const Eigen::Vector3d proj = desired.Project(cam.Backproject(su, sv, ref.disparity(sv, su)));
      worst_px = std::max(worst_px, std::hypot(proj.x() - u, proj.y() - v));
    }
  EXPECT_LE(worst_px, 1.0);
}

}  // namespace
}  // namespace relight::stability

namespace relight::stability {
namespace {

// A near scene (plane at depth 1, occluder at 0.7, a shadow of ~8 x 8 px) beside a far plane at
// depth 1e9 that fills the other half of the image. The far pixels must not cost the near ones
// their precision (e.g. through the float frame of the shadow meshes): the near shadow is the
// analytic one, exactly as without the far plane.
TEST(DisparityRangeMixedTest, NearShadowBesideFarBackground) {
  constexpr int W = 96, H = 80;
  const Camera cam = MakeCamera(W, H, kFov, Eigen::Vector3d::Zero());
  Quad near_plane;
  near_plane.c = {-0.5, 0, 1};
  near_plane.a = {0.5, 0, 0};
  near_plane.b = {0, 1, 0};
  Quad occ;
  occ.c = {-0.1, -0.05, 0.7};
  occ.a = {0.05, 0, 0};
  occ.b = {0, 0.05, 0};
  Quad far_plane;
  far_plane.c = {0, 0, 1e9};
  far_plane.a = {1e10, 0, 0};
  far_plane.b = {0, 1e10, 0};
  Light l;
  l.kind = LightKind::kDirectional;
  l.direction = Eigen::Vector3d(-0.8, 0.3, 1).normalized();
  for (const bool with_far : {false, true}) {
    QuadScene qs;
    qs.quads = {near_plane, occ};
    if (with_far) qs.quads.push_back(far_plane);
    const ReferenceImage ref = RenderQuads(cam, qs);
    Scene scene;
    ASSERT_TRUE(scene.AddReference("r", ref).ok());
    ASSERT_TRUE(scene.SetLight("l", l).ok());
    auto mask = scene.VisibilityMask("r", "l");
    ASSERT_TRUE(mask.ok());
    ASSERT_TRUE(MaskIsSane(*mask));
    const cv::Mat1f truth = TrueQuadVisibility(ref, qs, l);
    ASSERT_GT(cv::countNonZero((truth == 0) & (ref.object_id == 0)), 30) << "no visible shadow";
    // The float frame's origin is the reference camera's centre, so the far plane does not
    // cost the near surface its precision.
    const cv::Mat1b interior = InteriorMask(truth, ref.object_id, 1);
    int wrong = 0;
    for (int v = 0; v < H; ++v)
      for (int u = 0; u < W; ++u) wrong += interior(v, u) && (*mask)(v, u) != truth(v, u);
    EXPECT_EQ(wrong, 0) << (with_far ? "with" : "without") << " the far plane";
    auto frame = scene.Render(cam);
    ASSERT_TRUE(frame.ok());
    ASSERT_TRUE(FrameIsFinite(*frame));
  }
}

}  // namespace
}  // namespace relight::stability

namespace relight::stability {
namespace {

// As above, but the far plane is slanted (its float disparities then differ, so its simplified
// blocks carry a rounding error of about 1e9 x 1e-7 = 100 units) and covers most of the image, so
// the median depth is the far plane's. The simplifier's bound and the ray offsets that follow from
// it must still be those of the near surface: a bound sized by the median footprint merged the
// near geometry and pushed every near ray origin about 100 units off its surface (the shadow
// read lit).
TEST(DisparityRangeMixedTest, NearShadowBesideASlantedFarPlaneCoveringMostOfTheImage) {
  constexpr int W = 96, H = 80;
  const Camera cam = MakeCamera(W, H, kFov, Eigen::Vector3d::Zero());
  Quad near_plane;
  near_plane.c = {-0.35, 0, 1};
  near_plane.a = {0.25, 0, 0};
  near_plane.b = {0, 1, 0};
  Quad occ;
  occ.c = {-0.1, -0.05, 0.7};
  occ.a = {0.05, 0, 0};
  occ.b = {0, 0.05, 0};
  Quad far_plane;
  far_plane.c = {0, 0, 1e9};
  far_plane.a = {1e10, 0, 3e9};
  far_plane.b = {0, 1e10, 0};
  Light l;
  l.kind = LightKind::kDirectional;
  l.direction = Eigen::Vector3d(-0.8, 0.3, 1).normalized();
  QuadScene qs;
  qs.quads = {near_plane, occ, far_plane};
  const ReferenceImage ref = RenderQuads(cam, qs);
  ASSERT_GT(cv::countNonZero(ref.object_id == 2), W * H / 2) << "the far plane is not the median";
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r", ref).ok());
  ASSERT_TRUE(scene.SetLight("l", l).ok());
  auto mask = scene.VisibilityMask("r", "l");
  ASSERT_TRUE(mask.ok());
  ASSERT_TRUE(MaskIsSane(*mask));
  const cv::Mat1f truth = TrueQuadVisibility(ref, qs, l);
  ASSERT_GT(cv::countNonZero((truth == 0) & (ref.object_id == 0)), 30) << "no visible shadow";
  const cv::Mat1b interior = InteriorMask(truth, ref.object_id, 1);
  int wrong = 0, near_interior = 0;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      if (!interior(v, u) || ref.object_id(v, u) != 0) continue;
      ++near_interior;
      wrong += (*mask)(v, u) != truth(v, u);
    }
  ASSERT_GT(near_interior, 300);
  EXPECT_EQ(wrong, 0);
}

}  // namespace
}  // namespace relight::stability

namespace relight::stability {
namespace {

// Beyond what the BVH's float frame holds, a reference is refused with an error naming the
// pixel (Embree silently dropped such geometry: no shadows, empty ray-cast views), and the scene
// is unchanged; within it, the same scene at 1e9 works (DepthScales above).
TEST(DisparityRangeLimitsTest, DepthsBeyondTheFloatFrameAreRefused) {
  for (double Z : {1e19, 1e-16}) {
    SCOPED_TRACE(Z);
    PlaneSetup s = MakeSetup(Z);
    const ReferenceImage ref = RenderQuads(s.cam, s.scene);
    ASSERT_EQ(cv::countNonZero(ref.disparity > 0), kW * kH);
    Scene scene;
    const Status st = scene.AddReference("r", ref);
    EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << st;
    EXPECT_NE(st.message().find("pixel ("), std::string::npos) << st;
    EXPECT_TRUE(scene.References().empty());
  }
  // A second reference whose camera is 1e16 from the first (the frame's origin).
  PlaneSetup near = MakeSetup(1.0);
  PlaneSetup far = MakeSetup(1.0, Eigen::Vector3d(1e16, 0, 0));
  Scene scene;
  ASSERT_TRUE(scene.AddReference("near", RenderQuads(near.cam, near.scene)).ok());
  const Status st = scene.AddReference("far", RenderQuads(far.cam, far.scene));
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << st;
  EXPECT_EQ(scene.References().size(), 1u);
}

}  // namespace
}  // namespace relight::stability
