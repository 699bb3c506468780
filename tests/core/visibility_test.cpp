// Visibility engine tests against exact analytic shadows (tests/core/visibility_test_scene.h).
// Meshes come from the local mesher there (one vertex per pixel), normals are exact.
#include "core/visibility.h"

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <cmath>
#include <numbers>

#include "core/shadow_ray.h"
#include "tests/core/visibility_test_scene.h"

namespace relight {
namespace {

using testing::AnalyticScene;
using testing::CompareWithTruth;
using testing::PlaneAndSphere;
using testing::PointTruth;
using testing::RenderedReference;
using testing::Shape;
using testing::Truth;
using testing::Wrong;

constexpr int kSize = 96;

// The sphere of PlaneAndSphere as a closed mesh: what the meshes of references all around it give.
const ComponentMesh& ClosedSphere() {
  static const ComponentMesh m = testing::SphereMesh({0, 0, 1}, 0.5);
  return m;
}

std::shared_ptr<const SceneBvh> Bvh(std::vector<const ComponentMesh*> meshes,
                                    const Eigen::Vector3d& origin = Eigen::Vector3d::Zero()) {
  BvhOptions o;
  o.origin = origin;
  auto bvh = SceneBvh::Build(EmbreeDevice::Default(), meshes, o);
  EXPECT_TRUE(bvh.ok()) << bvh.status();
  return *bvh;
}

VisibilityInput Input(const RenderedReference& r, double max_error = 0.0) {
  return VisibilityInput{&r.ref, &r.normals, max_error};
}

Camera Look(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, int size = kSize,
            double fov = 50) {
  auto c = Camera::LookAt(size, size, fov, eye, target, Eigen::Vector3d(0, 0, 1));
  EXPECT_TRUE(c.ok()) << c.status();
  return *c;
}

AnalyticScene PlaneOnly() {
  AnalyticScene s;
  s.shapes.push_back(Shape{});
  return s;
}

Light PointLight(const Eigen::Vector3d& p) {
  Light l;
  l.kind = LightKind::kPoint;
  l.position = p;
  return l;
}

int64_t CountBelow(const cv::Mat1f& m, const RenderedReference& r, float x) {
  int64_t n = 0;
  for (int v = 0; v < m.rows; ++v)
    for (int u = 0; u < m.cols; ++u)
      if (r.ref.disparity(v, u) > 0 && m(v, u) < x) ++n;
  return n;
}

int64_t Differences(const cv::Mat1f& a, const cv::Mat1f& b) {
  int64_t n = 0;
  for (int v = 0; v < a.rows; ++v)
    for (int u = 0; u < a.cols; ++u)
      if (a(v, u) != b(v, u)) ++n;
  return n;
}

// ---- Correctness against analytic shadows
// --------------------------------------------------------

TEST(Visibility, PointLightMatchesAnalyticShadow) {
  const AnalyticScene scene = PlaneAndSphere();
  const RenderedReference r = testing::RenderReference(scene, Look({0.5, -4, 4}, {0, 0, 0.3}));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  const Eigen::Vector3d lp(1.5, 1.0, 4.0);
  LightUpdateStats stats;
  auto vis =
      ComputeVisibility(*Bvh({&mesh, &ClosedSphere()}), Input(r), PointLight(lp), {}, &stats);
  ASSERT_TRUE(vis.ok()) << vis.status();
  EXPECT_TRUE(testing::AllFinite01(*vis));
  const Truth truth = PointTruth(scene, r, lp);
  const Wrong w = CompareWithTruth(*vis, truth);
  EXPECT_LE(w.elsewhere, 0.005);
  EXPECT_LE(w.edge, 0.05);
  EXPECT_GT(CountBelow(*vis, r, 0.5f), 50);  // the sphere casts a shadow that the test sees
  EXPECT_GT(stats.rays_traced, 0);
  EXPECT_EQ(stats.pixels_lit_tested + stats.skipped_background, int64_t{kSize} * kSize);
  EXPECT_EQ(stats.rays_traced, stats.pixels_lit_tested - stats.skipped_facing_away);
}

// A surface built once gives the same masks as the pass that builds its own; it must match the
// BVH's frame and the reference's size.
TEST(VisibilitySurface, PrecomputedSurfaceGivesTheSameMaskAndIsChecked) {
  const AnalyticScene scene = PlaneAndSphere();
  const RenderedReference r = testing::RenderReference(scene, Look({0.5, -4, 4}, {0, 0, 0.3}));
  const Eigen::Vector3d origin(0.3, -0.2, 0.1);
  const ComponentMesh mesh = testing::MeshFromReference(r, origin);
  auto bvh = Bvh({&mesh, &ClosedSphere()}, origin);
  auto surface = VisibilitySurface::Build(Input(r), origin);
  ASSERT_TRUE(surface.ok()) << surface.status();
  EXPECT_EQ(static_cast<int64_t>(surface->points().size()), cv::countNonZero(r.ref.disparity > 0));
  EXPECT_EQ(surface->background_pixels() + static_cast<int64_t>(surface->points().size()),
            int64_t{kSize} * kSize);
  // Tile order: tile rows ascending, and inside a row tile columns ascending.
  for (size_t k = 1; k < surface->points().size(); ++k) {
    const int a = surface->points()[k - 1].pixel, b = surface->points()[k].pixel;
    const int ra = a / kSize / 4, rb = b / kSize / 4;
    ASSERT_LE(ra, rb);
    if (ra == rb) {
      ASSERT_LE((a % kSize) / 4, (b % kSize) / 4);
    }
  }
  Light spot = PointLight({1.5, 1.0, 4.0});
  spot.kind = LightKind::kSpot;
  spot.direction = Eigen::Vector3d(-1.5, -1.0, -4.0);
  Light area = PointLight({1.5, 1.0, 4.0});
  area.kind = LightKind::kArea;
  area.direction = Eigen::Vector3d(0, 0, -1);
  area.half_size = {0.3, 0.3};
  for (const Light& light : {PointLight({1.5, 1.0, 4.0}), spot, area}) {
    SCOPED_TRACE(LightKindName(light.kind));
    VisibilityInput with = Input(r);
    with.surface = &*surface;
    LightUpdateStats s1, s2;
    auto a = ComputeVisibility(*bvh, Input(r), light, {}, &s1);
    auto b = ComputeVisibility(*bvh, with, light, {}, &s2);
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_EQ(cv::countNonZero(*a != *b), 0);
    EXPECT_EQ(s1.rays_traced, s2.rays_traced);
    EXPECT_GT(s1.rays_traced, 0);
  }
  // Another frame or another size: INVALID_ARGUMENT, naming the surface.
  auto other = VisibilitySurface::Build(Input(r), Eigen::Vector3d::Zero());
  ASSERT_TRUE(other.ok());
  VisibilityInput wrong = Input(r);
  wrong.surface = &*other;
  auto bad = ComputeVisibility(*bvh, wrong, PointLight({1.5, 1.0, 4.0}));
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(std::string(bad.status().message()).find("surface"), std::string::npos);
}

// The structure-of-arrays packets hold the points in the same order, 16 to a packet, each tile
// row starting a new packet (padding lanes: pixel -1), with the offset's float part precomputed.
TEST(VisibilitySurface, PacketsHoldThePointsInTileOrder) {
  const AnalyticScene scene = PlaneAndSphere();
  const RenderedReference r = testing::RenderReference(scene, Look({0.5, -4, 4}, {0, 0, 0.3}));
  auto surface = VisibilitySurface::Build(Input(r), Eigen::Vector3d(0.3, -0.2, 0.1));
  ASSERT_TRUE(surface.ok());
  const auto& pts = surface->points();
  const auto& rows = surface->row_begin();
  const auto& prow = surface->packet_row_begin();
  ASSERT_EQ(rows.size(), prow.size());
  int64_t checked = 0, padding = 0;
  for (size_t row = 0; row + 1 < rows.size(); ++row) {
    const int64_t n = rows[row + 1] - rows[row];
    ASSERT_EQ(prow[row + 1] - prow[row], (n + 15) / 16) << "tile row " << row;
    for (int64_t k = 0; k < 16 * (prow[row + 1] - prow[row]); ++k) {
      const PointPacket16& pk = surface->packets()[prow[row] + k / 16];
      const int lane = static_cast<int>(k % 16);
      if (k >= n) {
        EXPECT_EQ(pk.pixel[lane], -1);
        ++padding;
        continue;
      }
      const VisibilityPoint& sp = pts[rows[row] + k];
      ASSERT_EQ(pk.pixel[lane], sp.pixel);
      EXPECT_EQ(pk.px[lane], sp.p[0]);
      EXPECT_EQ(pk.py[lane], sp.p[1]);
      EXPECT_EQ(pk.pz[lane], sp.p[2]);
      EXPECT_EQ(pk.nx[lane], sp.n[0]);
      EXPECT_EQ(pk.ny[lane], sp.n[1]);
      EXPECT_EQ(pk.nz[lane], sp.n[2]);
      EXPECT_EQ(pk.footprint[lane], sp.footprint);
      ++checked;
    }
  }
  EXPECT_EQ(checked, static_cast<int64_t>(pts.size()));
  EXPECT_GT(checked, 1000);
  EXPECT_LT(padding, 16 * static_cast<int64_t>(rows.size()));
}

// The pass's float inner loop builds the rays that SpawnShadowRay (double) defines.
TEST(VisibilitySurface, PassRaysMatchSpawnShadowRay) {
  const AnalyticScene scene = PlaneAndSphere();
  const RenderedReference r = testing::RenderReference(scene, Look({0.5, -4, 4}, {0, 0, 0.3}));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  auto bvh = Bvh({&mesh});
  const Light light = PointLight({1.5, 1.0, 4.0});
  auto rays = GenerateShadowRays(*bvh, Input(r), light);
  ASSERT_TRUE(rays.ok());
  auto surface = VisibilitySurface::Build(Input(r), bvh->origin());
  ASSERT_TRUE(surface.ok());
  size_t k = 0;
  for (const VisibilityPoint& sp : surface->points()) {
    Eigen::Vector3d p, n;
    double fp;
    ASSERT_TRUE(PixelSurface(Input(r), sp.pixel % kSize, sp.pixel / kSize, &p, &n, &fp));
    const Eigen::Vector3d wi = (light.position - p).normalized();
    if (!(n.dot(wi) > 1e-4)) continue;  // facing away (or too close to call in float)
    ShadowRay ref;
    ASSERT_TRUE(SpawnShadowRay(p, n, wi, (light.position - p).norm(),
                               ShadowRayOffset(p, fp, 0.0, 0.5), &ref));
    ASSERT_LT(k, rays->size());
    const ShadowRay& got = (*rays)[k++];
    for (int a = 0; a < 3; ++a) {
      EXPECT_NEAR(got.org[a], ref.org[a], 1e-5);
      EXPECT_NEAR(got.dir[a], ref.dir[a], 1e-5);
    }
    EXPECT_NEAR(got.tnear, ref.tnear, 1e-6 + 1e-5 * ref.tnear);
    EXPECT_NEAR(got.tfar, ref.tfar, 1e-5 * ref.tfar);
  }
  EXPECT_GT(k, 1000u);
}

TEST(Visibility, LightOnASurface) {
  // The light sits exactly on top of the sphere: every sphere pixel faces away (n.l <= 0) and the
  // ground's shadow rays must stop short of the light without hitting the sphere there.
  const AnalyticScene scene = PlaneAndSphere();
  const RenderedReference r = testing::RenderReference(scene, Look({0.5, -4, 4}, {0, 0, 0.3}));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  const Eigen::Vector3d lp(0, 0, 1.5);
  LightUpdateStats stats;
  auto vis =
      ComputeVisibility(*Bvh({&mesh, &ClosedSphere()}), Input(r), PointLight(lp), {}, &stats);
  ASSERT_TRUE(vis.ok());
  EXPECT_TRUE(testing::AllFinite01(*vis));
  int64_t sphere_pixels = 0;
  for (int v = 0; v < kSize; ++v)
    for (int u = 0; u < kSize; ++u)
      if (r.shape_index(v, u) == 1) {
        ++sphere_pixels;
        EXPECT_EQ((*vis)(v, u), 0.0f);
      }
  EXPECT_GE(stats.skipped_facing_away, sphere_pixels - 2);  // n.l ~ 0 near the top can round
  // Ground truth with the light point on the sphere: blocked only strictly before the light.
  Truth truth = PointTruth(scene, r, lp);
  for (int v = 0; v < kSize; ++v)
    for (int u = 0; u < kSize; ++u)
      if (r.shape_index(v, u) == 0 && truth.facing(v, u)) {
        const Eigen::Vector3d x = r.ref.camera.Backproject(u, v, r.ref.disparity(v, u));
        const double t = testing::IntersectShape(scene.shapes[1], x, lp - x, 0.0);
        truth.v(v, u) = t < 1.0 - 1e-6 ? 0.0f : 1.0f;
      } else {
        truth.facing(v, u) = 0;
      }
  const Wrong w = CompareWithTruth(*vis, truth);
  EXPECT_GT(w.facing, 1000);
  EXPECT_LE(w.elsewhere, 0.005);
}

TEST(Visibility, LightInsideAClosedObjectBlocksEverything) {
  const AnalyticScene scene = PlaneOnly();
  const RenderedReference r = testing::RenderReference(scene, Look({0, -3, 3}, {0, 0, 0}));
  const ComponentMesh ground = testing::MeshFromReference(r);
  const ComponentMesh box = testing::BoxMesh({-0.3, -0.3, 1.7}, {0.3, 0.3, 2.3});
  LightUpdateStats stats;
  auto vis =
      ComputeVisibility(*Bvh({&ground, &box}), Input(r), PointLight({0.05, 0.02, 2.0}), {}, &stats);
  ASSERT_TRUE(vis.ok());
  EXPECT_EQ(cv::countNonZero(*vis), 0);
  EXPECT_EQ(stats.rays_traced, int64_t{kSize} * kSize);
  EXPECT_EQ(stats.skipped_facing_away, 0);
}

TEST(Visibility, LightAtTheReferenceCameraCentreLightsEverythingItSees) {
  const AnalyticScene scene = PlaneAndSphere();
  const Camera cam = Look({0.5, -4, 4}, {0, 0, 0.3});
  const RenderedReference r = testing::RenderReference(scene, cam);
  const ComponentMesh mesh = testing::MeshFromReference(r);
  LightUpdateStats stats;
  auto vis = ComputeVisibility(*Bvh({&mesh}), Input(r), PointLight(cam.center()), {}, &stats);
  ASSERT_TRUE(vis.ok());
  const int64_t fg = cv::countNonZero(r.ref.disparity > 0);
  // Every pixel the camera sees faces it and sees it: V = 1 (<= 0.05 % may round at silhouettes).
  EXPECT_LE(CountBelow(*vis, r, 1.0f), static_cast<int64_t>(0.0005 * fg));
  EXPECT_EQ(stats.rays_traced + stats.skipped_facing_away, fg);
}

TEST(Visibility, VeryFarPointLightMatchesDirectionalAndTruth) {
  const AnalyticScene scene = PlaneAndSphere();
  const RenderedReference r = testing::RenderReference(scene, Look({0.5, -4, 4}, {0, 0, 0.3}));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  const auto bvh = Bvh({&mesh, &ClosedSphere()});
  const Eigen::Vector3d dir = Eigen::Vector3d(0.4, 0.3, 0.85).normalized();  // toward the light
  const Eigen::Vector3d far = 1e6 * dir;
  auto point = ComputeVisibility(*bvh, Input(r), PointLight(far));
  Light d;
  d.kind = LightKind::kDirectional;
  d.direction = -dir;
  auto directional = ComputeVisibility(*bvh, Input(r), d);
  ASSERT_TRUE(point.ok() && directional.ok());
  EXPECT_TRUE(testing::AllFinite01(*point));
  const Wrong wp = CompareWithTruth(*point, PointTruth(scene, r, far));
  const Wrong wd = CompareWithTruth(*directional, PointTruth(scene, r, dir, /*directional=*/true));
  EXPECT_LE(wp.elsewhere, 0.005);
  EXPECT_LE(wd.elsewhere, 0.005);
  EXPECT_GT(CountBelow(*point, r, 0.5f), 50);
  EXPECT_LE(Differences(*point, *directional), static_cast<int64_t>(0.005 * kSize * kSize));
  // As far as ValidateLight allows (1e18): still the directional light's shadow, in every
  // tracing (beyond 1.8e19 the float squared distance overflowed and every shadow vanished).
  const Light farthest = PointLight(1e18 * dir);
  ASSERT_TRUE(ValidateLight(farthest).ok());
  for (ShadowTracing tracing : {ShadowTracing::kPackets16, ShadowTracing::kStream}) {
    VisibilityOptions o;
    o.tracing = tracing;
    auto v = ComputeVisibility(*bvh, Input(r), farthest, o);
    ASSERT_TRUE(v.ok());
    EXPECT_TRUE(testing::AllFinite01(*v));
    EXPECT_GT(CountBelow(*v, r, 0.5f), 50);
    EXPECT_LE(Differences(*v, *directional), static_cast<int64_t>(0.005 * kSize * kSize));
  }
}

TEST(Visibility, GrazingLightNoAcneAndFacingAwayTracesNothing) {
  const AnalyticScene scene = PlaneOnly();
  const RenderedReference a = testing::RenderReference(scene, Look({0, -3, 3}, {0, 0, 0}));
  const RenderedReference b = testing::RenderReference(scene, Look({2, -1, 2.5}, {0, 0.2, 0}));
  const ComponentMesh ma = testing::MeshFromReference(a), mb = testing::MeshFromReference(b);
  const auto bvh = Bvh({&ma, &mb});
  for (double sign : {1.0, -1.0}) {
    Light d;
    d.kind = LightKind::kDirectional;
    const double s = sign * 1e-6;  // n.l = s
    d.direction = -Eigen::Vector3d(std::sqrt(1 - s * s), 0, s);
    LightUpdateStats stats;
    auto vis = ComputeVisibility(*bvh, Input(a), d, {}, &stats);
    ASSERT_TRUE(vis.ok());
    EXPECT_TRUE(testing::AllFinite01(*vis));
    if (sign > 0) {
      EXPECT_EQ(stats.rays_traced, int64_t{kSize} * kSize);
      EXPECT_LE(CountBelow(*vis, a, 1.0f), static_cast<int64_t>(0.0005 * kSize * kSize));
    } else {
      EXPECT_EQ(stats.rays_traced, 0);
      EXPECT_EQ(stats.skipped_facing_away, int64_t{kSize} * kSize);
      EXPECT_EQ(cv::countNonZero(*vis), 0);
    }
  }
}

// Acne: a plane seen by two references, both meshes in the BVH, lights at 20 and 5 degrees
// elevation: no pixel of the plane may shadow itself (<= 0.05 %), at scales 1e-3, 1 and 1e4.
TEST(Visibility, NoAcneBetweenTwoReferencesAtAnyScale) {
  constexpr int kAcneSize = 160;
  for (double scale : {1e-3, 1.0, 1e4}) {
    const AnalyticScene scene = PlaneOnly();
    const RenderedReference a = testing::RenderReference(
        scene, Look(scale * Eigen::Vector3d(0, -3, 3), Eigen::Vector3d::Zero(), kAcneSize));
    const RenderedReference b =
        testing::RenderReference(scene, Look(scale * Eigen::Vector3d(2.5, -1, 2),
                                             scale * Eigen::Vector3d(0, 0.3, 0), kAcneSize, 60));
    const ComponentMesh ma = testing::MeshFromReference(a), mb = testing::MeshFromReference(b);
    const auto bvh = Bvh({&ma, &mb});
    Light low = PointLight(scale * Eigen::Vector3d(4, 2, 1.5));
    Light graze;
    graze.kind = LightKind::kDirectional;
    graze.direction = -Eigen::Vector3d(std::cos(0.087), 0.1, std::sin(0.087)).normalized();
    for (const Light& light : {low, graze}) {
      for (const RenderedReference* r : {&a, &b}) {
        auto vis = ComputeVisibility(*bvh, Input(*r), light);
        ASSERT_TRUE(vis.ok());
        const int64_t fg = cv::countNonZero(r->ref.disparity > 0);
        const int64_t acne = CountBelow(*vis, *r, 1.0f);
        EXPECT_LE(acne, static_cast<int64_t>(0.0005 * fg))
            << "scale " << scale << " light " << LightKindName(light.kind) << ": " << acne << " of "
            << fg;
      }
    }
  }
}

// ---- Lights
// --------------------------------------------------------------------------------------

TEST(Visibility, ZeroSizeAreaLightEqualsPointLight) {
  const AnalyticScene scene = PlaneAndSphere();
  const RenderedReference r = testing::RenderReference(scene, Look({0.5, -4, 4}, {0, 0, 0.3}));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  const auto bvh = Bvh({&mesh});
  const Eigen::Vector3d lp(1.5, 1.0, 4.0);
  LightUpdateStats sp, sa;
  auto point = ComputeVisibility(*bvh, Input(r), PointLight(lp), {}, &sp);
  Light area;
  area.kind = LightKind::kArea;
  area.position = lp;
  area.direction = {0, 0, -1};
  area.half_size = {0, 0};
  area.samples = 64;
  auto rect = ComputeVisibility(*bvh, Input(r), area, {}, &sa);
  area.shape = AreaShape::kDisk;
  area.radius = 0;
  auto disk = ComputeVisibility(*bvh, Input(r), area);
  ASSERT_TRUE(point.ok() && rect.ok() && disk.ok());
  EXPECT_EQ(Differences(*point, *rect), 0);
  EXPECT_EQ(Differences(*point, *disk), 0);
  EXPECT_EQ(sp.rays_traced, sa.rays_traced);
  // A tiny (non-degenerate) area light converges to the point light.
  area.shape = AreaShape::kSphere;
  area.radius = 1e-6;
  area.samples = 16;
  auto tiny = ComputeVisibility(*bvh, Input(r), area);
  ASSERT_TRUE(tiny.ok());
  EXPECT_LE(Differences(*point, *tiny), static_cast<int64_t>(0.002 * kSize * kSize));
}

// Exact analytic area-light visibility over SampleLight's strata (the quantity the pass
// estimates), per pixel of r; -1 where no sample faces the pixel or the pixel is background.
cv::Mat1f AnalyticAreaVisibility(const AnalyticScene& scene, const RenderedReference& r,
                                 const Light& area) {
  cv::Mat1f truth(kSize, kSize, -1.0f);
  for (int v = 0; v < kSize; ++v)
    for (int u = 0; u < kSize; ++u) {
      const int idx = r.shape_index(v, u);
      if (idx < 0) continue;
      const Eigen::Vector3d x = r.ref.camera.Backproject(u, v, r.ref.disparity(v, u));
      const cv::Vec3f nf = r.normals(v, u);
      const Eigen::Vector3d nn(nf[0], nf[1], nf[2]);
      double sw = 0, swu = 0;
      for (int s = 0; s < SampleCount(area); ++s) {
        const LightSample ls = SampleLight(area, x, s);
        const double w = ls.irradiance.sum() * std::max(0.0, nn.dot(ls.wi));
        if (!(w > 0)) continue;
        sw += w;
        if (scene.Visible(x, idx, x + ls.wi * ls.distance)) swu += w;
      }
      if (sw > 0) truth(v, u) = static_cast<float>(swu / sw);
    }
  return truth;
}

TEST(Visibility, AreaLightSoftShadowMatchesAnalytic) {
  const AnalyticScene scene = PlaneAndSphere();
  const RenderedReference r = testing::RenderReference(scene, Look({0.5, -4, 4}, {0, 0, 0.3}));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  Light area;
  area.kind = LightKind::kArea;
  area.position = {1.0, 0.5, 3.0};
  area.direction = {0, 0, -1};
  area.half_size = {0.4, 0.4};
  area.samples = 36;
  area.intensity = {5, 2, 1};  // colour must not matter
  LightUpdateStats stats;
  auto vis = ComputeVisibility(*Bvh({&mesh, &ClosedSphere()}), Input(r), area, {}, &stats);
  ASSERT_TRUE(vis.ok());
  EXPECT_TRUE(testing::AllFinite01(*vis));
  EXPECT_EQ(stats.error_estimate, 0.0);  // all strata traced: exact
  const cv::Mat1f truth = AnalyticAreaVisibility(scene, r, area);
  double err = 0;
  int64_t n = 0, penumbra = 0;
  for (int v = 0; v < kSize; ++v)
    for (int u = 0; u < kSize; ++u) {
      const float t = truth(v, u);
      if (t < 0.0f) continue;  // background, or no sample faces the pixel
      if (t > 0.02f && t < 0.98f) ++penumbra;
      err += std::abs(t - (*vis)(v, u));
      ++n;
    }
  ASSERT_GT(n, 1000);
  EXPECT_GT(penumbra, 100);
  EXPECT_LE(err / n, 0.01);
}

TEST(Visibility, AreaLightAdaptiveSamplingStopsEarlyAndReportsError) {
  const AnalyticScene scene = PlaneAndSphere();
  const RenderedReference r = testing::RenderReference(scene, Look({0.5, -4, 4}, {0, 0, 0.3}));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  const auto bvh = Bvh({&mesh});
  Light area;
  area.kind = LightKind::kArea;
  area.shape = AreaShape::kDisk;
  area.position = {1.0, 0.5, 3.0};
  area.direction = {0, 0, -1};
  area.radius = 0.5;
  area.samples = 64;
  LightUpdateStats full_stats, adaptive_stats, budget_stats;
  auto full = ComputeVisibility(*bvh, Input(r), area, {}, &full_stats);
  VisibilityOptions adaptive;
  adaptive.budget.error_target = 0.05;
  auto fast = ComputeVisibility(*bvh, Input(r), area, adaptive, &adaptive_stats);
  ASSERT_TRUE(full.ok() && fast.ok());
  EXPECT_TRUE(testing::AllFinite01(*fast));
  // Fully lit / blocked pixels stop after 12 of 64 samples (target 0.05): far fewer rays.
  EXPECT_LT(adaptive_stats.rays_traced, full_stats.rays_traced / 3);
  EXPECT_GT(adaptive_stats.error_estimate, 0.0);
  EXPECT_LE(adaptive_stats.error_estimate, 0.05);
  double diff = 0;
  for (int v = 0; v < kSize; ++v)
    for (int u = 0; u < kSize; ++u) diff += std::abs((*full)(v, u) - (*fast)(v, u));
  // Mean absolute difference to the exact pass (the sampling error; 0.0016 measured, with the
  // old first-batch stop it was bounded by 0.02 only): well below the target.
  EXPECT_LE(diff / (kSize * kSize), 0.005);
  // A spent time budget stops after the first batch: at most 4 rays per traced pixel.
  VisibilityOptions budget;
  budget.budget.time_budget_ms = 1e-6;
  auto quick = ComputeVisibility(*bvh, Input(r), area, budget, &budget_stats);
  ASSERT_TRUE(quick.ok());
  EXPECT_TRUE(testing::AllFinite01(*quick));
  EXPECT_LE(budget_stats.rays_traced,
            4 * (budget_stats.pixels_lit_tested - budget_stats.skipped_facing_away));
  EXPECT_GE(budget_stats.error_estimate, adaptive_stats.error_estimate);
}

// The stopping error of a pixel whose samples all agree is not 0 before all strata are traced;
// a half-covered pixel reports the binomial error; independent closed forms (equal weights w = 1,
// so m = n).
TEST(Visibility, AreaEstimatorsAfterTheFirstBatch) {
  // 4 of 64 agree: p~ = 0.5 / 5, sqrt(p~ (1 - p~) / 5 * 60 / 63).
  const double agree = std::sqrt(0.1 * 0.9 / 5 * 60 / 63);
  EXPECT_NEAR(AreaStoppingError(4, 4, 4, 4, 64), agree, 1e-12);
  EXPECT_NEAR(AreaStoppingError(4, 0, 4, 4, 64), agree, 1e-12);  // all blocked: symmetric
  // Half covered, 2 of 4 unblocked: p~ = 0.5, sqrt(0.25 / 5 * 60 / 63).
  EXPECT_NEAR(AreaStoppingError(4, 2, 4, 4, 64), std::sqrt(0.25 / 5 * 60 / 63), 1e-12);
  EXPECT_NEAR(AreaReportedError(4, 2, 4, 4, 64),
              std::sqrt(2 / std::numbers::pi) * std::sqrt(0.25 / 4 * 60 / 63), 1e-12);
  EXPECT_EQ(AreaReportedError(4, 4, 4, 4, 64), 0.0);
  // Decreasing in n; 0 with every stratum; unknown without a light-facing sample.
  EXPECT_LT(AreaStoppingError(12, 12, 12, 12, 64), AreaStoppingError(8, 8, 8, 8, 64));
  EXPECT_EQ(AreaStoppingError(64, 64, 64, 64, 64), 0.0);
  EXPECT_TRUE(std::isinf(AreaStoppingError(0, 0, 0, 4, 64)));
}

// A fully lit plane under a 64-stratum area light: every pixel's first batch agrees, yet none
// stops there; with a target each stops at the smallest multiple of 4 samples whose smoothed
// error meets it (8 / 12 / 28 for 0.1 / 0.05 / 0.02: fewer rays than the exact pass), V = 1.
TEST(Visibility, AgreeingFirstBatchKeepsANonZeroErrorAndStopsWhenTheTargetAllows) {
  const AnalyticScene scene = PlaneOnly();
  const RenderedReference r = testing::RenderReference(scene, Look({0, -3, 3}, {0, 0, 0}));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  const auto bvh = Bvh({&mesh});
  Light area;
  area.kind = LightKind::kArea;
  area.position = {0.2, 0.1, 4.0};
  area.direction = {0, 0, -1};
  area.half_size = {0.3, 0.3};
  area.samples = 64;
  VisibilityOptions first_only;
  first_only.budget.time_budget_ms = 1e-6;  // spent at once: the first batch only
  LightUpdateStats st;
  auto quick = ComputeVisibility(*bvh, Input(r), area, first_only, &st);
  ASSERT_TRUE(quick.ok());
  const int64_t sampled = st.pixels_lit_tested - st.skipped_facing_away;
  ASSERT_GT(sampled, 5000);
  EXPECT_EQ(st.rays_traced, 4 * sampled);
  for (const double target : {0.1, 0.05, 0.02}) {
    VisibilityOptions o;
    o.budget.error_target = target;
    LightUpdateStats ts;
    auto vis = ComputeVisibility(*bvh, Input(r), area, o, &ts);
    ASSERT_TRUE(vis.ok());
    for (int v = 0; v < kSize; ++v)
      for (int u = 0; u < kSize; ++u) ASSERT_EQ((*vis)(v, u), 1.0f) << u << "," << v;
    EXPECT_EQ(ts.error_estimate, 0.0);  // exactly lit: reported error 0
    // The smallest n = 4 j with sqrt(p~ (1 - p~) / (n + 1) (64 - n) / 63) <= target,
    // p~ = 0.5 / (n + 1) (weights nearly equal: m ~ n).
    int n = 4;
    while (n < 64) {
      const double ps = 0.5 / (n + 1);
      if (std::sqrt(ps * (1 - ps) / (n + 1) * (64.0 - n) / 63) <= target) break;
      n += 4;
    }
    EXPECT_EQ(n, target == 0.1 ? 8 : target == 0.05 ? 12 : 28);
    EXPECT_EQ(ts.rays_traced, n * sampled) << target;
  }
}

// On an analytic penumbra (sphere over a plane, disk light, 64 strata): the error of the
// adaptive pass against the analytic visibility over the same strata falls strictly as the
// target falls and stays below the target; the reported estimate is within 2x of the sampling
// error it estimates (the mean absolute difference to the exact 64-strata pass: the analytic
// error also holds the mesh's own ~0.002, which no sample count removes); every target traces
// fewer rays than the exact pass.
TEST(Visibility, AreaLightErrorFallsWithTheTarget) {
  const AnalyticScene scene = PlaneAndSphere();
  const RenderedReference r = testing::RenderReference(scene, Look({0.5, -4, 4}, {0, 0, 0.3}));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  const auto bvh = Bvh({&mesh, &ClosedSphere()});
  Light area;
  area.kind = LightKind::kArea;
  area.shape = AreaShape::kDisk;
  area.position = {1.0, 0.5, 3.0};
  area.direction = {0, 0, -1};
  area.radius = 0.5;
  area.samples = 64;
  const cv::Mat1f truth = AnalyticAreaVisibility(scene, r, area);
  LightUpdateStats exact_stats;
  auto exact = ComputeVisibility(*bvh, Input(r), area, {}, &exact_stats);
  ASSERT_TRUE(exact.ok());
  double previous = 1.0;
  for (const double target : {0.1, 0.05, 0.02, 0.01}) {
    VisibilityOptions o;
    o.budget.error_target = target;
    LightUpdateStats st;
    auto vis = ComputeVisibility(*bvh, Input(r), area, o, &st);
    ASSERT_TRUE(vis.ok());
    double err = 0, err_exact = 0, floor = 0;
    int64_t n = 0;
    for (int v = 0; v < kSize; ++v)
      for (int u = 0; u < kSize; ++u) {
        if (truth(v, u) < 0) continue;
        err += std::abs(truth(v, u) - (*vis)(v, u));
        err_exact += std::abs((*exact)(v, u) - (*vis)(v, u));
        floor += std::abs((*exact)(v, u) - truth(v, u));
        ++n;
      }

    ASSERT_GT(n, 1000);
    const double mae = err / n, sampling = err_exact / n;
    std::printf(
        "target %.2f: error %.5f (exact pass %.5f), sampling error %.5f, estimate %.5f, rays "
        "%lld of %lld\n",
        target, mae, floor / n, sampling, st.error_estimate, static_cast<long long>(st.rays_traced),
        static_cast<long long>(exact_stats.rays_traced));
    EXPECT_LT(mae, previous) << target;
    EXPECT_LE(mae, target) << target;
    EXPECT_LT(st.rays_traced, exact_stats.rays_traced) << target;
    EXPECT_LE(st.error_estimate, 2 * sampling) << target;
    EXPECT_GE(st.error_estimate, 0.5 * sampling) << target;
    previous = mae;
  }
}

TEST(Visibility, SpotConeAndRangeAreLeftOutWithoutRays) {
  const AnalyticScene scene = PlaneOnly();
  const RenderedReference r = testing::RenderReference(scene, Look({0, -3, 3}, {0, 0, 0}));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  const auto bvh = Bvh({&mesh});
  Light spot;
  spot.kind = LightKind::kSpot;
  spot.position = {0.2, 0.1, 2.0};
  spot.direction = {0, 0, -1};
  spot.spot_inner_deg = 10;
  spot.spot_outer_deg = 20;
  LightUpdateStats stats;
  auto vis = ComputeVisibility(*bvh, Input(r), spot, {}, &stats);
  ASSERT_TRUE(vis.ok());
  int64_t outside = 0;
  const double cos_outer = std::cos(20.0 * std::numbers::pi / 180.0);
  for (int v = 0; v < kSize; ++v)
    for (int u = 0; u < kSize; ++u) {
      const Eigen::Vector3d x = r.ref.camera.Backproject(u, v, r.ref.disparity(v, u));
      const bool out = (x - spot.position).normalized().dot(spot.direction) <= cos_outer;
      outside += out;
      if (out)
        EXPECT_EQ((*vis)(v, u), 0.0f);
      else
        EXPECT_EQ((*vis)(v, u), 1.0f);
    }
  EXPECT_GT(outside, 1000);
  EXPECT_NEAR(static_cast<double>(stats.skipped_outside_cone), static_cast<double>(outside), 2.0);
  EXPECT_EQ(stats.rays_traced, int64_t{kSize} * kSize - stats.skipped_outside_cone);

  Light ranged = PointLight({0.2, 0.1, 1.0});
  ranged.range = 1.6;
  auto vr = ComputeVisibility(*bvh, Input(r), ranged, {}, &stats);
  ASSERT_TRUE(vr.ok());
  int64_t beyond = 0;
  for (int v = 0; v < kSize; ++v)
    for (int u = 0; u < kSize; ++u) {
      const Eigen::Vector3d x = r.ref.camera.Backproject(u, v, r.ref.disparity(v, u));
      beyond += (x - ranged.position).norm() > ranged.range;
    }
  EXPECT_GT(beyond, 500);
  EXPECT_NEAR(static_cast<double>(stats.skipped_out_of_range), static_cast<double>(beyond), 2.0);
  EXPECT_EQ(stats.rays_traced, int64_t{kSize} * kSize - stats.skipped_out_of_range);
}

TEST(Visibility, AllBackgroundReferenceTracesNothing) {
  const AnalyticScene scene = PlaneOnly();
  const RenderedReference ground = testing::RenderReference(scene, Look({0, -3, 3}, {0, 0, 0}));
  const ComponentMesh mesh = testing::MeshFromReference(ground);
  // A camera looking at the sky sees no surface.
  const RenderedReference sky = testing::RenderReference(scene, Look({0, 0, 1}, {0, 1, 5}));
  ASSERT_EQ(cv::countNonZero(sky.ref.disparity), 0);
  LightUpdateStats stats;
  auto vis = ComputeVisibility(*Bvh({&mesh}), Input(sky), PointLight({0, 0, 3}), {}, &stats);
  ASSERT_TRUE(vis.ok());
  EXPECT_EQ(cv::countNonZero(*vis), 0);
  EXPECT_EQ(stats.rays_traced, 0);
  EXPECT_EQ(stats.skipped_background, int64_t{kSize} * kSize);
  EXPECT_EQ(stats.pixels_lit_tested, 0);
}

TEST(Visibility, FacingAwayPixelsTraceNoRay) {
  const AnalyticScene scene = PlaneOnly();
  const RenderedReference r = testing::RenderReference(scene, Look({0, -3, 3}, {0, 0, 0}));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  LightUpdateStats stats;
  auto vis = ComputeVisibility(*Bvh({&mesh}), Input(r), PointLight({0, 0, -2}), {}, &stats);
  ASSERT_TRUE(vis.ok());
  EXPECT_EQ(stats.rays_traced, 0);
  EXPECT_EQ(stats.skipped_facing_away, int64_t{kSize} * kSize);
  EXPECT_EQ(cv::countNonZero(*vis), 0);
}

// ---- Incremental updates -----------------------------------------------------------------------

TEST(VisibilityUpdate, ColourOnlyChangeTracesNothing) {
  const AnalyticScene scene = PlaneAndSphere();
  const RenderedReference r = testing::RenderReference(scene, Look({0.5, -4, 4}, {0, 0, 0.3}));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  const auto bvh = Bvh({&mesh});
  const Light a = PointLight({1.5, 1.0, 4.0});
  auto first = UpdateLight(*bvh, Input(r), nullptr, cv::Mat1f(), a);
  ASSERT_TRUE(first.ok());
  Light brighter = a;
  brighter.intensity = {3, 0.5, 7};
  LightUpdateStats stats;
  auto second = UpdateLight(*bvh, Input(r), &a, *first, brighter, {}, &stats);
  ASSERT_TRUE(second.ok());
  EXPECT_EQ(stats.rays_traced, 0);
  EXPECT_FALSE(stats.retraced);
  EXPECT_EQ(stats.skipped_unchanged, cv::countNonZero(r.ref.disparity > 0));
  EXPECT_EQ(Differences(*first, *second), 0);
}

TEST(VisibilityUpdate, LightMovedBackAndForthGivesTheSameResult) {
  const AnalyticScene scene = PlaneAndSphere();
  const RenderedReference r = testing::RenderReference(scene, Look({0.5, -4, 4}, {0, 0, 0.3}));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  const auto bvh = Bvh({&mesh});
  for (LightKind kind : {LightKind::kPoint, LightKind::kArea}) {
    Light l1 = PointLight({1.5, 1.0, 4.0});
    l1.kind = kind;
    l1.half_size = {0.3, 0.3};
    l1.samples = 16;
    Light l2 = l1;
    l2.position = {-1.5, 0.5, 3.0};
    LightUpdateStats s1, s2, s3;
    auto v1 = UpdateLight(*bvh, Input(r), nullptr, cv::Mat1f(), l1, {}, &s1);
    ASSERT_TRUE(v1.ok());
    auto v2 = UpdateLight(*bvh, Input(r), &l1, *v1, l2, {}, &s2);
    ASSERT_TRUE(v2.ok());
    auto v3 = UpdateLight(*bvh, Input(r), &l2, *v2, l1, {}, &s3);
    ASSERT_TRUE(v3.ok());
    EXPECT_TRUE(s2.retraced && s3.retraced);
    EXPECT_GT(Differences(*v1, *v2), 100);  // the move changed the shadows
    EXPECT_EQ(Differences(*v1, *v3), 0);    // and moving back restores them exactly
    EXPECT_EQ(s1.rays_traced, s3.rays_traced);
  }
}

// Reference A sees ground only; reference B (added later) sees the sphere, whose shadow falls into
// A's view. The incremental update must equal a full retrace and trace only what can change.
struct AddRemoveFixture {
  AnalyticScene scene = PlaneAndSphere();
  RenderedReference a = testing::RenderReference(scene, Look({2.5, 0, 2}, {1.5, 0, 0}));
  RenderedReference b = testing::RenderReference(scene, Look({0, -3, 2}, {0, 0, 0.8}));
  ComponentMesh ma = testing::MeshFromReference(a), mb = testing::MeshFromReference(b);
  ComponentMesh empty;  // keeps mesh_id 1 = reference B in the added-only BVH
};

// A 0.4 x 0.4 rectangle of 16 strata where the point light PointLight({-3, 0, 3}) is, facing the
// scene of AddRemoveFixture.
Light AreaBesidePointLight() {
  Light area;
  area.kind = LightKind::kArea;
  area.position = {-3, 0, 3};
  area.direction = Eigen::Vector3d(3, 0, -3).normalized();
  area.tangent_u = Eigen::Vector3d(1, 0, 1).normalized();
  area.tangent_v = {0, 1, 0};
  area.half_size = {0.2, 0.2};
  area.samples = 16;
  return area;
}

TEST(VisibilityUpdate, ReferenceAddedAfterLightsExistIsRetracedCorrectly) {
  AddRemoveFixture f;
  ASSERT_EQ(cv::countNonZero(f.a.shape_index == 1), 0);  // A does not see the sphere
  const auto only_a = Bvh({&f.ma}), both = Bvh({&f.ma, &f.mb}), only_b = Bvh({&f.empty, &f.mb});
  const Light area = AreaBesidePointLight();
  for (const Light& light : {PointLight({-3, 0, 3}), area}) {
    auto before = ComputeVisibility(*only_a, Input(f.a), light);
    ASSERT_TRUE(before.ok());
    LightUpdateStats stats;
    auto updated = UpdateForAddedOccluders(*both, *only_b, Input(f.a), light, *before, {}, &stats);
    auto full = ComputeVisibility(*both, Input(f.a), light);
    ASSERT_TRUE(updated.ok() && full.ok()) << updated.status();
    EXPECT_TRUE(testing::AllFinite01(*updated));
    EXPECT_EQ(Differences(*updated, *full), 0);
    EXPECT_GT(CountBelow(*updated, f.a, 0.5f), CountBelow(*before, f.a, 0.5f) + 50);  // new shadow
    // Only pixels the light reached were retested (SampleCount rays each at most).
    const int64_t reached = cv::countNonZero(*before > 0.0f);
    EXPECT_LE(stats.rays_traced, reached * SampleCount(light));
    EXPECT_EQ(stats.skipped_unchanged, cv::countNonZero(f.a.ref.disparity > 0) - reached);
    // The new reference's own pixels: a full pass.
    auto own = ComputeVisibility(*both, Input(f.b), light);
    ASSERT_TRUE(own.ok());
    EXPECT_TRUE(testing::AllFinite01(*own));

    // Removing B again restores A's old visibility, retracing only V < 1 pixels.
    LightUpdateStats rstats;
    auto removed = UpdateForRemovedOccluders(*only_a, Input(f.a), light, *updated, {}, &rstats);
    ASSERT_TRUE(removed.ok());
    EXPECT_EQ(Differences(*removed, *before), 0);
    const int64_t dark = CountBelow(*updated, f.a, 1.0f);
    EXPECT_LE(rstats.rays_traced, dark * SampleCount(light));
    EXPECT_EQ(rstats.skipped_unchanged, cv::countNonZero(f.a.ref.disparity > 0) - dark);
  }
}

TEST(Visibility, InvalidInputIsAnErrorNamingThePlane) {
  const AnalyticScene scene = PlaneOnly();
  const RenderedReference r = testing::RenderReference(scene, Look({0, -3, 3}, {0, 0, 0}));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  const auto bvh = Bvh({&mesh});
  cv::Mat3f small(4, 4, cv::Vec3f(0, 0, 1));
  VisibilityInput bad{&r.ref, &small, 0};
  auto v = ComputeVisibility(*bvh, bad, PointLight({0, 0, 1}));
  EXPECT_EQ(v.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(v.status().message().find("normals"), std::string::npos);
  Light l = PointLight({0, 0, 1});
  l.kind = LightKind::kArea;
  l.samples = 0;
  EXPECT_EQ(ComputeVisibility(*bvh, Input(r), l).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// Both ways of handing point-like rays to Embree (in-place packets of 16, rtcOccluded1M streams)
// trace the same rays: identical masks and counts, full passes and incremental updates.
TEST(Visibility, StreamAndPacketTracingGiveTheSameMasks) {
  AddRemoveFixture f;
  const auto only_a = Bvh({&f.ma}), both = Bvh({&f.ma, &f.mb}), only_b = Bvh({&f.empty, &f.mb});
  Light spot = PointLight({-3, 0, 3});
  spot.kind = LightKind::kSpot;
  spot.direction = Eigen::Vector3d(3, 0, -3);
  spot.spot_outer_deg = 30;
  spot.spot_inner_deg = 20;
  Light dir;
  dir.kind = LightKind::kDirectional;
  dir.direction = Eigen::Vector3d(1, 0.2, -1);
  VisibilityOptions packets, stream;
  packets.tracing = ShadowTracing::kPackets16;
  stream.tracing = ShadowTracing::kStream;
  for (const Light& light : {PointLight({-3, 0, 3}), spot, dir}) {
    SCOPED_TRACE(LightKindName(light.kind));
    LightUpdateStats sp, ss;
    auto a = ComputeVisibility(*both, Input(f.a), light, packets, &sp);
    auto b = ComputeVisibility(*both, Input(f.a), light, stream, &ss);
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_EQ(Differences(*a, *b), 0);
    EXPECT_EQ(sp.rays_traced, ss.rays_traced);
    EXPECT_EQ(sp.skipped_facing_away, ss.skipped_facing_away);
    EXPECT_EQ(sp.skipped_outside_cone, ss.skipped_outside_cone);
    EXPECT_GT(sp.rays_traced, 1000);
    EXPECT_GT(CountBelow(*a, f.a, 0.5f), 50);
    // Incremental: reference B added (secondary BVH for the lit pixels).
    auto before = ComputeVisibility(*only_a, Input(f.a), light, packets);
    ASSERT_TRUE(before.ok());
    auto up = UpdateForAddedOccluders(*both, *only_b, Input(f.a), light, *before, packets);
    auto us = UpdateForAddedOccluders(*both, *only_b, Input(f.a), light, *before, stream);
    ASSERT_TRUE(up.ok() && us.ok());
    EXPECT_EQ(Differences(*up, *us), 0);
    EXPECT_EQ(Differences(*us, *a), 0);
  }
}

// ValidateLight accepts any finite non-zero direction, and the passes take the light as given:
// 2^+-700 times a directional light's direction or a spot's axis is the same light (normalize()
// of them overflowed to 0 or stayed tiny: every pixel "facing away" or "outside the cone").
// Powers of two, so the canonical unit vector is the same bit for bit.
TEST(Visibility, DirectionLengthDoesNotMatter) {
  AddRemoveFixture f;
  const auto bvh = Bvh({&f.ma, &f.mb});
  Light dir;
  dir.kind = LightKind::kDirectional;
  dir.direction = Eigen::Vector3d(1, 0.2, -1);
  Light spot = PointLight({-3, 0, 3});
  spot.kind = LightKind::kSpot;
  spot.direction = Eigen::Vector3d(3, 0, -3);
  spot.spot_outer_deg = 30;
  spot.spot_inner_deg = 20;
  for (const Light& light : {dir, spot}) {
    SCOPED_TRACE(LightKindName(light.kind));
    LightUpdateStats unit_stats;
    auto unit = ComputeVisibility(*bvh, Input(f.a), light, {}, &unit_stats);
    ASSERT_TRUE(unit.ok());
    EXPECT_GT(unit_stats.rays_traced, 1000);
    for (double scale : {0x1p700, 0x1p-700}) {
      Light scaled = light;
      scaled.direction *= scale;
      LightUpdateStats stats;
      auto v = ComputeVisibility(*bvh, Input(f.a), scaled, {}, &stats);
      ASSERT_TRUE(v.ok()) << v.status();
      EXPECT_EQ(Differences(*v, *unit), 0) << scale;
      EXPECT_EQ(stats.rays_traced, unit_stats.rays_traced) << scale;
    }
  }
}

// Stream tracing splits whatever range of packets TBB hands a task into streams of at most
// kPacketsPerTask packets (core/visibility.cpp). On one thread TBB hands out ranges of hundreds of
// packets (the small scenes above never give a task more than one stream); the masks must still
// equal the packet path's, bit for bit, with the same counts.
TEST(Visibility, StreamTracingOfLargeRangesEqualsPackets) {
  const AnalyticScene scene = PlaneAndSphere();
  const RenderedReference r = testing::RenderReference(scene, Look({2.5, 0, 2}, {0, 0, 0.5}, 256));
  const ComponentMesh mesh = testing::MeshFromReference(r);
  const auto bvh = Bvh({&mesh});
  VisibilityOptions packets, stream;
  packets.tracing = ShadowTracing::kPackets16;
  stream.tracing = ShadowTracing::kStream;
  tbb::task_arena one_thread(1);
  one_thread.execute([&] {
    LightUpdateStats sp, ss;
    auto a = ComputeVisibility(*bvh, Input(r), PointLight({-3, 0, 3}), packets, &sp);
    auto b = ComputeVisibility(*bvh, Input(r), PointLight({-3, 0, 3}), stream, &ss);
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_EQ(Differences(*a, *b), 0);
    EXPECT_EQ(sp.rays_traced, ss.rays_traced);
    EXPECT_GT(ss.rays_traced, 20000);         // > 1250 packets: several ranges of many streams each
    EXPECT_GT(CountBelow(*a, r, 0.5f), 500);  // the sphere's shadow on the plane
  });
}

// VisibilityOptions::cancel: set before the pass, every kind of pass answers CANCELLED; present
// but never set, it changes nothing (the same mask, bit for bit).
TEST(Visibility, CancelStopsEveryKindOfPass) {
  AddRemoveFixture f;
  const auto only_a = Bvh({&f.ma}), both = Bvh({&f.ma, &f.mb}), only_b = Bvh({&f.empty, &f.mb});
  const Light area = AreaBesidePointLight();
  const std::atomic<bool> set{true}, unset{false};
  for (const Light& light : {PointLight({-3, 0, 3}), area}) {
    for (ShadowTracing tracing : {ShadowTracing::kPackets16, ShadowTracing::kStream}) {
      for (double target : {0.0, 0.05}) {
        SCOPED_TRACE(::testing::Message()
                     << LightKindName(light.kind) << " stream "
                     << (tracing == ShadowTracing::kStream) << " target " << target);
        VisibilityOptions plain, live, stop;
        plain.tracing = live.tracing = stop.tracing = tracing;
        plain.budget.error_target = live.budget.error_target = stop.budget.error_target = target;
        live.cancel = &unset;
        stop.cancel = &set;
        auto expected = ComputeVisibility(*both, Input(f.a), light, plain);
        auto with_flag = ComputeVisibility(*both, Input(f.a), light, live);
        ASSERT_TRUE(expected.ok() && with_flag.ok());
        EXPECT_GT(CountBelow(*expected, f.a, 0.5f), 50);  // a shadow to lose
        EXPECT_EQ(Differences(*expected, *with_flag), 0);
        EXPECT_TRUE(absl::IsCancelled(ComputeVisibility(*both, Input(f.a), light, stop).status()));
        // Incremental passes: reference B added, then removed again.
        auto before = ComputeVisibility(*only_a, Input(f.a), light, plain);
        ASSERT_TRUE(before.ok());
        auto added = UpdateForAddedOccluders(*both, *only_b, Input(f.a), light, *before, live);
        ASSERT_TRUE(added.ok());
        EXPECT_TRUE(absl::IsCancelled(
            UpdateForAddedOccluders(*both, *only_b, Input(f.a), light, *before, stop).status()));
        EXPECT_TRUE(absl::IsCancelled(
            UpdateForRemovedOccluders(*only_a, Input(f.a), light, *added, stop).status()));
        // A moved light (a full pass); a colour change traces nothing, so there is nothing to stop.
        Light moved = light;
        moved.position += Eigen::Vector3d(0.5, 0, 0);
        EXPECT_TRUE(absl::IsCancelled(
            UpdateLight(*both, Input(f.a), &light, *expected, moved, stop).status()));
        Light recoloured = light;
        recoloured.intensity = {2, 1, 1};
        auto same = UpdateLight(*both, Input(f.a), &light, *expected, recoloured, stop);
        ASSERT_TRUE(same.ok());
        EXPECT_EQ(Differences(*expected, *same), 0);
      }
    }
  }
}

}  // namespace
}  // namespace relight
