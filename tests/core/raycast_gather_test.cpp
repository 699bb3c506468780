// Gathering at a ray-cast hit (core/raycast_gather.h): the blend does not depend on which of two
// coincident sheets the ray hit, one source interpolates its own pixels bilinearly, the back of an
// open sheet is shaded as its own side, and an unconfirmed edge-on triangle is left to the caller.
#include "core/raycast_gather.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numeric>

#include "tests/core/views_test_scenes.h"

namespace relight {
namespace {

using testing_views::MakeCamera;
using testing_views::MeshOf;
using testing_views::Rect;
using testing_views::RenderRects;

constexpr float kInf = std::numeric_limits<float>::infinity();

// The plane z = 0 (normal +z), 4 x 4, checker albedo.
std::vector<Rect> Floor() {
  return {Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 2.0, 2.0, {0.8f, 0.6f, 0.4f}}};
}

struct Fixture {
  std::vector<ReferenceImage> refs;
  std::vector<ComponentMesh> meshes;
  std::vector<ViewSource> sources;
  // Per mesh m: a BVH over every mesh in which only mesh m holds triangles, so that its hits
  // report mesh_id = m, as in the ray cast's BVH.
  std::vector<std::shared_ptr<const SceneBvh>> alone;
};

std::unique_ptr<Fixture> Build(const std::vector<Rect>& scene, const std::vector<Camera>& cams) {
  auto f = std::make_unique<Fixture>();
  for (const Camera& c : cams) f->refs.push_back(RenderRects(scene, c));
  for (const ReferenceImage& r : f->refs) f->meshes.push_back(MeshOf(r));
  std::vector<const ComponentMesh*> meshes;
  for (size_t i = 0; i < f->refs.size(); ++i) {
    ViewSource s;
    s.ref = &f->refs[i];
    s.mesh = &f->meshes[i];
    f->sources.push_back(s);
    meshes.push_back(&f->meshes[i]);
  }
  for (size_t m = 0; m < meshes.size(); ++m) {
    std::vector<std::vector<uint32_t>> subsets(meshes.size());
    subsets[m].resize(f->meshes[m].triangles.size());
    std::iota(subsets[m].begin(), subsets[m].end(), 0u);
    auto bvh = SceneBvh::Build(EmbreeDevice::Default(), meshes, subsets);
    EXPECT_TRUE(bvh.ok()) << bvh.status();
    f->alone.push_back(bvh.ok() ? *bvh : nullptr);
  }
  return f;
}

// The closest hit of the ray eye + t ray on mesh m alone (the choice a closest hit makes between
// coincident sheets, made explicit).
RayHit HitOnMesh(const Fixture& f, size_t m, const Eigen::Vector3d& eye,
                 const Eigen::Vector3d& ray) {
  if (f.alone[m] == nullptr) return RayHit{};
  return f.alone[m]->Intersect(eye.cast<float>(), ray.cast<float>(), 0.0f, kInf);
}

Eigen::Vector3d PointOf(const RayHit& hit, const Eigen::Vector3d& eye, const Eigen::Vector3d& ray) {
  return eye + static_cast<double>(hit.t) * ray;
}

// Two references see the floor; a desired ray hits reference 0's sheet in one BVH and reference
// 1's in another (the choice a closest hit makes arbitrarily between coincident sheets). The blend
// must not depend on it: both hits give the same normal, albedo and source pixel (float rounding
// of X apart), and the normal is the floor's.
TEST(RayCastGather, CoincidentSheetsGiveTheSameBlend) {
  const auto f = Build(Floor(), {MakeCamera(64, 64, 50, {0.3, 0.2, 3.0}, {0, 0, 0}),
                                 MakeCamera(64, 64, 50, {-0.5, 0.1, 2.6}, {0, 0, 0})});
  const std::vector<RayCastSource> views = MakeRayCastSources(f->sources, 0, false, false);
  const Camera desired = MakeCamera(48, 48, 45, {0.1, -0.2, 2.8}, {0, 0, 0});
  const Eigen::Vector3d eye = desired.center();
  GatherScratch a(views.size()), b(views.size());
  int compared = 0;
  for (int v = 4; v < 48; v += 5) {
    for (int u = 4; u < 48; u += 5) {
      const Eigen::Vector3d ray = desired.Ray(u, v);
      const RayHit h0 = HitOnMesh(*f, 0, eye, ray), h1 = HitOnMesh(*f, 1, eye, ray);
      if (!h0.hit || !h1.hit) continue;
      ASSERT_EQ(h0.mesh_id, 0u);
      ASSERT_EQ(h1.mesh_id, 1u);
      GatherResult r0, r1;
      ASSERT_TRUE(GatherAtHit(views, h0, eye, PointOf(h0, eye, ray), 0, true, a, r0));
      ASSERT_TRUE(GatherAtHit(views, h1, eye, PointOf(h1, eye, ray), 0, true, b, r1));
      EXPECT_EQ(r0.best_source, r1.best_source) << u << "," << v;
      EXPECT_EQ(a.blended.pixel, b.blended.pixel) << u << "," << v;
      EXPECT_LT((a.blended.normal - b.blended.normal).norm(), 1e-4f) << u << "," << v;
      EXPECT_LT((a.blended.albedo - b.blended.albedo).norm(), 1e-4f) << u << "," << v;
      EXPECT_LT((a.blended.normal - Eigen::Vector3f::UnitZ()).norm(), 1e-4f) << u << "," << v;
      EXPECT_FALSE(r0.back_side);
      ++compared;
    }
  }
  EXPECT_GT(compared, 40);  // most of the grid sees the floor through both references
}

// One source, its §4.5 cache set to (u, v, u v) per pixel (bilinear in the pixel grid): the blend
// at X is that function at X's projection into the reference, computed independently with
// Camera::Project.
TEST(RayCastGather, OneSourceInterpolatesItsPixelsBilinearly) {
  auto f = Build(Floor(), {MakeCamera(64, 64, 50, {0.4, -0.3, 3.0}, {0, 0, 0})});
  cv::Mat3f cache(64, 64);
  for (int v = 0; v < 64; ++v) {
    for (int u = 0; u < 64; ++u) cache(v, u) = cv::Vec3f(u, v, static_cast<float>(u * v));
  }
  f->sources[0].view_independent = &cache;
  const std::vector<RayCastSource> views = MakeRayCastSources(f->sources, 0, true, false);
  ASSERT_TRUE(views[0].cached_only);
  const Camera desired = MakeCamera(40, 40, 40, {-0.2, 0.3, 2.5}, {0, 0, 0});
  const Eigen::Vector3d eye = desired.center();
  GatherScratch sc(1);
  int compared = 0;
  for (int v = 3; v < 40; v += 4) {
    for (int u = 3; u < 40; u += 4) {
      const Eigen::Vector3d ray = desired.Ray(u + 0.37, v + 0.61);
      const RayHit hit = HitOnMesh(*f, 0, eye, ray);
      if (!hit.hit) continue;
      const Eigen::Vector3d X = PointOf(hit, eye, ray);
      GatherResult r;
      ASSERT_TRUE(GatherAtHit(views, hit, eye, X, 0, true, sc, r));
      const Eigen::Vector3d p = f->refs[0].camera.Project(X);
      const Eigen::Vector3f expected(static_cast<float>(p.x()), static_cast<float>(p.y()),
                                     static_cast<float>(p.x() * p.y()));
      // Tolerance: X is a float hit on a float mesh, about 1e-6 of the scene, i.e. ~1e-4 pixel,
      // and u v's error scales with u + v; interpolating u v linearly instead would be off by up
      // to 0.25.
      EXPECT_NEAR(sc.blended.cached.x(), expected.x(), 2e-3) << u << "," << v;
      EXPECT_NEAR(sc.blended.cached.y(), expected.y(), 2e-3) << u << "," << v;
      EXPECT_NEAR(sc.blended.cached.z(), expected.z(), 2e-3 + 2e-4 * (p.x() + p.y()))
          << u << "," << v;
      EXPECT_EQ(r.best_source, 0);
      EXPECT_TRUE(r.all_cached);
      ++compared;
    }
  }
  EXPECT_GT(compared, 50);
}

// An open sheet seen from behind, which no reference saw from that side: its normal is turned to
// face the eye and its visibility (the other side's) replaced by 1; the cache is not used.
TEST(RayCastGather, BackOfAnOpenSheetIsShadedAsItsOwnSide) {
  auto f = Build(Floor(), {MakeCamera(48, 48, 50, {0.2, 0.1, 3.0}, {0, 0, 0})});
  const cv::Mat1f shadowed(48, 48, 0.0f);
  const cv::Mat3f cache(48, 48, cv::Vec3f(1, 1, 1));
  f->sources[0].visibility = {&shadowed};
  f->sources[0].view_independent = &cache;
  const std::vector<RayCastSource> views = MakeRayCastSources(f->sources, 1, true, false);
  const Camera desired = MakeCamera(32, 32, 40, {0.3, -0.2, -2.5}, {0, 0, 0});
  const Eigen::Vector3d eye = desired.center();
  GatherScratch sc(1);
  int compared = 0;
  for (int v = 2; v < 32; v += 3) {
    for (int u = 2; u < 32; u += 3) {
      const Eigen::Vector3d ray = desired.Ray(u, v);
      const RayHit hit = HitOnMesh(*f, 0, eye, ray);
      if (!hit.hit) continue;
      const Eigen::Vector3d X = PointOf(hit, eye, ray);
      GatherResult r;
      ASSERT_TRUE(GatherAtHit(views, hit, eye, X, 1, true, sc, r));
      EXPECT_TRUE(r.back_side) << u << "," << v;
      EXPECT_FALSE(r.all_cached);
      EXPECT_GT(sc.blended.normal.cast<double>().dot(eye - X), 0.0);
      EXPECT_LT((sc.blended.normal + Eigen::Vector3f::UnitZ()).norm(), 1e-4f);
      ASSERT_EQ(sc.blended.vis.size(), 1u);
      EXPECT_EQ(sc.blended.vis[0], 1.0f);
      // The cache alone was gathered (cached_only): the albedo of the anchor pixel is read for
      // the fresh shading.
      ASSERT_GE(sc.blended.pixel, 0);
      const cv::Vec3f a = f->refs[0].colour(sc.blended.pixel / 48, sc.blended.pixel % 48);
      EXPECT_EQ(sc.blended.albedo, Eigen::Vector3f(a[0], a[1], a[2]));
      ++compared;
    }
  }
  EXPECT_GT(compared, 50);
}

// A triangle its own reference sees almost edge-on (cos 0.1 < kRayCastGrazingCos) may be a skirt
// across a depth step: with no other source confirming the surface, GatherAtHit leaves the pixel
// to the caller (may_skip) or decides it (the last retrace); a second reference that sees the
// surface confirms it.
TEST(RayCastGather, UnconfirmedEdgeOnTriangleIsLeftToTheCaller) {
  const Camera grazing = MakeCamera(64, 64, 50, {3.0, 0.0, 0.3}, {0, 0, 0});
  const Camera above = MakeCamera(64, 64, 50, {0.2, 0.1, 3.0}, {0, 0, 0});
  const auto alone = Build(Floor(), {grazing});
  const auto both = Build(Floor(), {grazing, above});
  const std::vector<RayCastSource> views_alone =
      MakeRayCastSources(alone->sources, 0, false, false);
  const std::vector<RayCastSource> views_both = MakeRayCastSources(both->sources, 0, false, false);
  const Camera desired = MakeCamera(32, 32, 30, {0.0, 0.0, 3.0}, {0, 0, 0});
  const Eigen::Vector3d eye = desired.center();
  GatherScratch sc1(1), sc2(2);
  int compared = 0;
  for (int v = 2; v < 32; v += 3) {
    for (int u = 2; u < 32; u += 3) {
      const Eigen::Vector3d ray = desired.Ray(u, v);
      const RayHit hit = HitOnMesh(*alone, 0, eye, ray);
      if (!hit.hit) continue;
      const Eigen::Vector3d X = PointOf(hit, eye, ray);
      const Eigen::Vector3d to_c = grazing.center() - X;
      ASSERT_LT(std::abs(to_c.normalized().z()), kRayCastGrazingCos);  // the premise
      GatherResult r;
      r.best_source = 7;  // a sentinel: a skipped hit decides nothing
      EXPECT_FALSE(GatherAtHit(views_alone, hit, eye, X, 0, true, sc1, r)) << u << "," << v;
      EXPECT_EQ(r.best_source, 7);
      EXPECT_TRUE(GatherAtHit(views_alone, hit, eye, X, 0, false, sc1, r)) << u << "," << v;
      EXPECT_EQ(r.best_source, 0);
      const RayHit hit2 = HitOnMesh(*both, 0, eye, ray);
      ASSERT_TRUE(hit2.hit);
      EXPECT_TRUE(GatherAtHit(views_both, hit2, eye, PointOf(hit2, eye, ray), 0, true, sc2, r))
          << u << "," << v;
      EXPECT_EQ(r.best_source, 1);  // the frontal reference samples the floor far better
      ++compared;
    }
  }
  EXPECT_GT(compared, 20);
}

}  // namespace
}  // namespace relight
