// Stability: degenerate and extreme image shapes and contents — 1x1, 1xN, Nx1, 8192x64, all
// background, a single valid pixel — and duplicate (the same reference under two ids) and coplanar
// references, which must not shadow each other (acne). Tolerances: docs/stability.md.
#include <gtest/gtest.h>

#include <cmath>

#include "absl/strings/str_cat.h"
#include "core/mesh.h"
#include "core/scene.h"
#include "core/segment.h"
#include "tests/stability/stability_util.h"

namespace relight::stability {
namespace {

constexpr double kDeg = M_PI / 180.0;

QuadScene TiltedPlane(double depth, double tilt_deg, const Eigen::Vector3d& eye) {
  QuadScene qs;
  Quad q;
  q.c = eye + Eigen::Vector3d(0, 0, depth);
  q.a = 1e3 * depth * Eigen::Vector3d(std::cos(tilt_deg * kDeg), 0, std::sin(tilt_deg * kDeg));
  q.b = 1e3 * depth * Eigen::Vector3d(0, 1, 0);
  qs.quads.push_back(q);
  return qs;
}

Light Directional(const Eigen::Vector3d& travel, float e = 1.0f) {
  Light l;
  l.kind = LightKind::kDirectional;
  l.direction = travel.normalized();
  l.intensity = Eigen::Vector3f::Constant(e);
  return l;
}

// Rendered colour of a lone lit plane pixel: rho (1 + E max(0, n.l) / pi).
double LambertAmbient(double rho, double e, double cosl) {
  return rho * (1 + e * std::max(0.0, cosl) / M_PI);
}

// ---- Image shapes ----------------------------------------------------------------------------
struct ShapeCase {
  int w, h;
};

class ImageShapeTest : public ::testing::TestWithParam<ShapeCase> {};

// A lone tilted plane: one component, every pixel lit, and the frame from the reference camera
// reproduces every pixel's depth and Lambert colour.
TEST_P(ImageShapeTest, PipelineOnALonePlane) {
  const auto [w, h] = GetParam();
  const Camera cam = MakeCamera(w, h, 40, Eigen::Vector3d(2, 1, -3));
  const QuadScene qs = TiltedPlane(6, 25, cam.center());
  const ReferenceImage ref = RenderQuads(cam, qs);
  ASSERT_EQ(cv::countNonZero(ref.object_id == 0), w * h);
  const PreprocessedReference prep = Preprocess(ref);
  EXPECT_EQ(prep.segmentation.num_components(), 1);
  ASSERT_EQ(CountNonFinite(prep.normals), 0);
  // Normals: exact where both tangents exist; with one tangent (1xN, Nx1) the fallback is the
  // camera direction made perpendicular to it, with none (1x1) the camera direction. Always unit,
  // facing the camera, perpendicular to the available tangent.
  const Eigen::Vector3d n_true = FacingNormal(qs.quads[0], cam.center());
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      const cv::Vec3f nf = prep.normals(v, u);
      const Eigen::Vector3d n(nf[0], nf[1], nf[2]);
      ASSERT_NEAR(n.norm(), 1.0, 1e-5);
      const Eigen::Vector3d X = cam.Backproject(u, v, ref.disparity(v, u));
      EXPECT_GT(n.dot(cam.center() - X), 0) << "normal faces away from the camera";
      if (w > 1 && h > 1) {
        EXPECT_LT(AngleBetween(n.normalized(), n_true), 1e-4);
      } else if (w > 1 || h > 1) {
        const int du = w > 1 ? (u + 1 < w ? 1 : -1) : 0, dv = h > 1 ? (v + 1 < h ? 1 : -1) : 0;
        const Eigen::Vector3d t =
            cam.Backproject(u + du, v + dv, ref.disparity(v + dv, u + du)) - X;
        EXPECT_LT(std::abs(n.dot(t.normalized())), 1e-5) << "normal not perpendicular to the row";
      }
    }

  Scene scene;
  ASSERT_TRUE(scene.AddReference("r", ref).ok());
  const Light light = Directional({0.3, 0.2, 1}, 2.0f);
  ASSERT_TRUE(scene.SetLight("l", light).ok());
  auto mask = scene.VisibilityMask("r", "l");
  ASSERT_TRUE(mask.ok());
  EXPECT_EQ(cv::countNonZero(*mask == 1.0f), w * h);
  for (const ViewMode mode : {ViewMode::kForwardWarp, ViewMode::kRayCast}) {
    RenderOptions opt;
    opt.mode = mode;
    auto frame = scene.Render(cam, opt);
    ASSERT_TRUE(frame.ok()) << frame.status();
    ASSERT_TRUE(FrameIsFinite(*frame));
    // The warp splats every pixel. The ray cast hits the mesh: a reference one pixel wide or tall
    // has no pixel quad, so no triangle (an empty frame, not garbage); 2x2 is covered whole.
    const int expected_valid = mode == ViewMode::kForwardWarp || (w > 1 && h > 1) ? w * h : 0;
    EXPECT_EQ(cv::countNonZero(frame->valid), expected_valid);
    double worst_rgb = 0, worst_z = 0;
    for (int v = 0; v < h; ++v)
      for (int u = 0; u < w; ++u) {
        if (!frame->valid(v, u)) continue;
        const cv::Vec3f nf = prep.normals(v, u);
        const double cosl = Eigen::Vector3d(nf[0], nf[1], nf[2]).dot(-light.direction);
        for (int k = 0; k < 3; ++k) {
          const double want = LambertAmbient(ref.colour(v, u)[k], 2.0, cosl);
          worst_rgb = std::max(worst_rgb, std::abs(frame->rgb(v, u)[k] - want) / want);
        }
        const double z = 1.0 / ref.disparity(v, u);
        worst_z = std::max(worst_z, std::abs(frame->depth(v, u) - z) / z);
      }
    EXPECT_LT(worst_rgb, 1e-4) << (mode == ViewMode::kRayCast ? "raycast" : "warp");
    // Warp: the source pixel's own depth (float). Ray cast: the hit distance; measured 1.6e-4 on a
    // 2x2 image where every pixel is a border pixel (docs/stability.md), stated 1e-3.
    EXPECT_LT(worst_z, mode == ViewMode::kRayCast ? 1e-3 : 1e-5)
        << (mode == ViewMode::kRayCast ? "raycast" : "warp");
  }
}

INSTANTIATE_TEST_SUITE_P(Shapes, ImageShapeTest,
                         ::testing::Values(ShapeCase{1, 1}, ShapeCase{1, 37}, ShapeCase{37, 1},
                                           ShapeCase{2, 2}, ShapeCase{3, 1}),
                         [](const ::testing::TestParamInfo<ShapeCase>& info) {
                           return absl::StrCat("w", info.param.w, "_h", info.param.h);
                         });

// 8192 x 64 (a panorama strip): a plane and an occluder, the analytic shadow and a finite frame.
TEST(ImageShapeWideTest, Strip8192x64) {
  constexpr int W = 8192, H = 64;
  const Camera cam = MakeCamera(W, H, 150, Eigen::Vector3d::Zero());
  QuadScene qs = TiltedPlane(10, 0, Eigen::Vector3d::Zero());
  Quad occ;
  occ.c = {1, 0, 5};
  occ.a = {2, 0, 0};
  occ.b = {0, 0.1, 0};  // fully inside the image's rows (|y / z| <= 0.146): its mesh is whole
  qs.quads.push_back(occ);
  const ReferenceImage ref = RenderQuads(cam, qs);
  ASSERT_GT(cv::countNonZero(ref.object_id == 1), 1000);
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r", ref).ok());
  const Light light = Directional({1.5, 0, 1});
  ASSERT_TRUE(scene.SetLight("l", light).ok());
  auto mask = scene.VisibilityMask("r", "l");
  ASSERT_TRUE(mask.ok());
  ASSERT_TRUE(MaskIsSane(*mask));
  const cv::Mat1f truth = TrueQuadVisibility(ref, qs, light);
  ASSERT_GT(cv::countNonZero(truth == 0), 1000);
  const cv::Mat1b interior = InteriorMask(truth, ref.object_id, 1);
  int wrong = 0;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) wrong += interior(v, u) && (*mask)(v, u) != truth(v, u);
  EXPECT_EQ(wrong, 0);
  const Camera desired = MakeCamera(W, H, 150, {0.05, 0.02, 0});
  auto frame = scene.Render(desired);
  ASSERT_TRUE(frame.ok());
  EXPECT_TRUE(FrameIsFinite(*frame));
  EXPECT_GT(cv::countNonZero(frame->valid), W * H * 9 / 10);
}

// ---- Contents ----------------------------------------------------------------------------------
TEST(ImageContentTest, AllBackground) {
  const Camera cam = MakeCamera(16, 12, 50, Eigen::Vector3d::Zero());
  ReferenceImage ref = RenderQuads(cam, QuadScene{});
  ASSERT_EQ(cv::countNonZero(ref.disparity), 0);
  const PreprocessedReference prep = Preprocess(ref);
  EXPECT_EQ(prep.segmentation.num_components(), 0);
  EXPECT_EQ(prep.mesh.num_triangles(), 0u);
  EXPECT_EQ(CountNonFinite(prep.normals), 0);
  Scene scene;
  ASSERT_TRUE(scene.AddReference("empty", ref).ok());
  Light p;
  p.kind = LightKind::kPoint;
  p.position = {0, 0, 1};
  ASSERT_TRUE(scene.SetLight("p", p).ok());
  auto mask = scene.VisibilityMask("empty", "p");
  ASSERT_TRUE(mask.ok());
  EXPECT_EQ(cv::countNonZero(*mask), 0);
  RenderOptions opt;
  opt.background = {0.1f, 0.2f, 0.3f};
  for (const ViewMode mode : {ViewMode::kForwardWarp, ViewMode::kRayCast}) {
    opt.mode = mode;
    auto frame = scene.Render(cam, opt);
    ASSERT_TRUE(frame.ok()) << frame.status();
    ASSERT_TRUE(FrameIsFinite(*frame));
    EXPECT_EQ(cv::countNonZero(frame->valid), 0);
    for (int v = 0; v < 12; ++v)
      for (int u = 0; u < 16; ++u) ASSERT_EQ(frame->rgb(v, u), cv::Vec3f(0.1f, 0.2f, 0.3f));
  }
  // Point queries against a scene with no geometry: nothing blocks.
  const std::vector<Eigen::Vector3d> pts = {{0, 0, 5}};
  const std::vector<std::string> ids = {"p"};
  auto q = scene.QueryPoints(pts, ids);
  ASSERT_TRUE(q.ok());
  EXPECT_EQ((*q)[0], 1.0f);
}

// One foreground pixel: no triangle, the camera-facing fallback normal, lit by a light in front,
// and it warps (as a point splat) to where Camera::Project puts it.
TEST(ImageContentTest, SingleValidPixel) {
  constexpr int W = 9, H = 7;
  const Camera cam = MakeCamera(W, H, 50, Eigen::Vector3d(1, 2, 3));
  ReferenceImage ref = RenderQuads(cam, QuadScene{});
  ref.disparity(4, 6) = 0.25f;
  ref.colour(4, 6) = cv::Vec3f(0.5f, 0.25f, 0.125f);
  const PreprocessedReference prep = Preprocess(ref);
  EXPECT_EQ(prep.segmentation.num_components(), 1);
  EXPECT_EQ(prep.mesh.num_triangles(), 0u);
  const Eigen::Vector3d X = cam.Backproject(6, 4, 0.25);
  const cv::Vec3f nf = prep.normals(4, 6);
  const Eigen::Vector3d n(nf[0], nf[1], nf[2]);
  EXPECT_LT(AngleBetween(n.normalized(), (cam.center() - X).normalized()), 1e-6);
  Scene scene;
  ASSERT_TRUE(scene.AddReference("one", ref).ok());
  Light p;
  p.kind = LightKind::kPoint;
  p.position = cam.center() + Eigen::Vector3d(0.5, 0, 0);
  p.intensity = Eigen::Vector3f::Constant(4.0f);
  ASSERT_TRUE(scene.SetLight("p", p).ok());
  auto mask = scene.VisibilityMask("one", "p");
  ASSERT_TRUE(mask.ok());
  EXPECT_EQ((*mask)(4, 6), 1.0f);
  EXPECT_EQ(cv::countNonZero(*mask), 1);
  const Camera desired = MakeCamera(W, H, 50, Eigen::Vector3d(1.3, 2.1, 3));
  auto frame = scene.Render(desired);
  ASSERT_TRUE(frame.ok());
  ASSERT_TRUE(FrameIsFinite(*frame));
  ASSERT_EQ(cv::countNonZero(frame->valid), 1);
  const Eigen::Vector3d proj = desired.Project(X);
  const int u2 = static_cast<int>(std::lround(proj.x())),
            v2 = static_cast<int>(std::lround(proj.y()));
  ASSERT_TRUE(u2 >= 0 && u2 < W && v2 >= 0 && v2 < H);
  EXPECT_TRUE(frame->valid(v2, u2)) << "splat not at the projected pixel";
  EXPECT_NEAR(frame->depth(v2, u2), proj.z(), 1e-5 * proj.z());
  // Colour: rho (1 + I / r^2 max(0, n.l) / pi).
  const Eigen::Vector3d L = p.position - X;
  const double e = 4.0 / L.squaredNorm(), cosl = n.normalized().dot(L.normalized());
  EXPECT_NEAR(frame->rgb(v2, u2)[0], LambertAmbient(0.5, e, cosl), 1e-5);
}

// ---- Duplicate and coplanar references ---------------------------------------------------------
QuadScene PlaneAndOccluder() {
  QuadScene qs;
  Quad back;
  back.c = {0, 0, 10};
  back.a = {1e3, 0, 300};
  back.b = {0, 1e3, 0};
  Quad occ;
  occ.c = {0.3, 0.2, 6};
  occ.a = {1, 0, 0};
  occ.b = {0, 0.8, 0.2};
  qs.quads = {back, occ};
  return qs;
}

// The same reference twice under two ids: two identical meshes of every surface. Masks must equal
// the single-reference masks exactly (no acne from the duplicate sheet) and the analytic shadow
// away from its edges; the frame equals the single-reference frame.
TEST(DuplicateReferenceTest, SameReferenceTwiceCastsNoExtraShadow) {
  constexpr int W = 48, H = 40;
  const Camera cam = MakeCamera(W, H, 60, Eigen::Vector3d::Zero());
  const QuadScene qs = PlaneAndOccluder();
  const ReferenceImage ref = RenderQuads(cam, qs);
  Light l;
  l.kind = LightKind::kPoint;
  l.position = {-4, -3, 1};
  l.intensity = Eigen::Vector3f::Constant(80.0f);
  Scene one, two;
  ASSERT_TRUE(one.AddReference("a", ref).ok());
  ASSERT_TRUE(two.AddReference("a", ref).ok());
  ASSERT_TRUE(two.AddReference("b", ref).ok());
  ASSERT_TRUE(one.SetLight("l", l).ok());
  ASSERT_TRUE(two.SetLight("l", l).ok());
  auto m1 = one.VisibilityMask("a", "l");
  ASSERT_TRUE(m1.ok());
  const cv::Mat1f truth = TrueQuadVisibility(ref, qs, l);
  ASSERT_GT(cv::countNonZero(truth == 0), 30);
  const cv::Mat1b interior = InteriorMask(truth, ref.object_id, 1);
  for (const char* id : {"a", "b"}) {
    auto m = two.VisibilityMask(id, "l");
    ASSERT_TRUE(m.ok());
    EXPECT_EQ(cv::countNonZero(*m != *m1), 0) << "duplicate " << id << " differs from single";
    int wrong = 0;
    for (int v = 0; v < H; ++v)
      for (int u = 0; u < W; ++u) wrong += interior(v, u) && (*m)(v, u) != truth(v, u);
    EXPECT_EQ(wrong, 0) << id;
  }
  auto f1 = one.Render(cam), f2 = two.Render(cam);
  ASSERT_TRUE(f1.ok() && f2.ok());
  ASSERT_TRUE(FrameIsFinite(*f2));
  EXPECT_LT(cv::norm(f1->rgb, f2->rgb, cv::NORM_INF), 1e-5);
}

// Two references of the same tilted plane from different cameras: coplanar meshes whose vertices
// differ. Lit at incidences down to n.l = 0.01 (89.4 degrees), neither shadows the other.
TEST(DuplicateReferenceTest, CoplanarReferencesDoNotShadowEachOther) {
  constexpr int W = 48, H = 40;
  const Eigen::Vector3d n = Eigen::Vector3d(0.2, -0.3, -1).normalized();  // faces the cameras
  QuadScene qs;
  Quad q;
  q.c = {0, 0, 10};
  q.a = 1e3 * n.cross(Eigen::Vector3d::UnitX()).normalized();
  q.b = 1e3 * n.cross(q.a).normalized();
  qs.quads.push_back(q);
  const Camera c0 = MakeCamera(W, H, 60, Eigen::Vector3d::Zero());
  const Eigen::Matrix3d R =
      Eigen::AngleAxisd(7 * kDeg, Eigen::Vector3d(0.3, 1, 0).normalized()).toRotationMatrix();
  const Camera c1 = MakeCamera(W - 5, H + 3, 45, Eigen::Vector3d(1.3, -0.7, 0.9), R.transpose());
  const ReferenceImage r0 = RenderQuads(c0, qs, "c0"), r1 = RenderQuads(c1, qs, "c1");
  ASSERT_EQ(cv::countNonZero(r1.object_id == 0), (W - 5) * (H + 3));
  Scene scene;
  ASSERT_TRUE(scene.AddReference("c0", r0).ok());
  ASSERT_TRUE(scene.AddReference("c1", r1).ok());
  const Eigen::Vector3d t = n.cross(Eigen::Vector3d(1, 1, 0)).normalized();
  for (const double c : {0.5, 0.05, 0.01}) {
    const Eigen::Vector3d wi = c * n + std::sqrt(1 - c * c) * t;
    ASSERT_TRUE(scene.SetLight("l", Directional(-wi)).ok());
    for (const char* id : {"c0", "c1"}) {
      auto m = scene.VisibilityMask(id, "l");
      ASSERT_TRUE(m.ok());
      EXPECT_EQ(cv::countNonZero(*m != 1.0f), 0) << id << " shadowed at n.l = " << c;
    }
  }
}

}  // namespace
}  // namespace relight::stability
