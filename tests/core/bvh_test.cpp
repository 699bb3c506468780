// SceneBvh (core/bvh.h): RAII ownership, empty meshes, mesh_id / triangle_id mapping, origin
// translation, local bounds, packet vs single-ray occlusion, Intersect barycentrics, non-finite
// vertices.
#include "core/bvh.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "tests/core/visibility_test_scene.h"

namespace relight {
namespace {

constexpr float kInfF = std::numeric_limits<float>::infinity();

// One triangle (0,0,z) (1,0,z) (0,1,z) in the mesh frame.
ComponentMesh UnitTriangle(double z, const Eigen::Vector3d& origin = Eigen::Vector3d::Zero()) {
  ComponentMesh m;
  m.origin = origin;
  m.vertices = {Eigen::Vector3f(0, 0, static_cast<float>(z)),
                Eigen::Vector3f(1, 0, static_cast<float>(z)),
                Eigen::Vector3f(0, 1, static_cast<float>(z))};
  m.triangles = {{{0, 1, 2}}};
  m.triangle_component = {0};
  return m;
}

std::shared_ptr<const SceneBvh> Build(std::vector<const ComponentMesh*> meshes,
                                      const Eigen::Vector3d& origin = Eigen::Vector3d::Zero()) {
  BvhOptions o;
  o.origin = origin;
  auto bvh = SceneBvh::Build(EmbreeDevice::Default(), meshes, o);
  EXPECT_TRUE(bvh.ok()) << bvh.status();
  return bvh.ok() ? *bvh : nullptr;
}

ShadowRay Ray(const Eigen::Vector3f& o, const Eigen::Vector3f& d, float tnear, float tfar) {
  return ShadowRay{{o.x(), o.y(), o.z()}, tnear, {d.x(), d.y(), d.z()}, tfar};
}

TEST(SceneBvh, OwnsItsDeviceAndScene) {
  auto device = EmbreeDevice::Create(1);
  ASSERT_TRUE(device.ok()) << device.status();
  ASSERT_NE((*device)->handle(), nullptr);
  const ComponentMesh tri = UnitTriangle(0);
  const ComponentMesh* meshes[] = {&tri};
  auto bvh = SceneBvh::Build(*device, meshes);
  ASSERT_TRUE(bvh.ok()) << bvh.status();
  std::weak_ptr<EmbreeDevice> weak = *device;
  device->reset();  // the BVH keeps the device alive
  EXPECT_FALSE(weak.expired());
  const RayHit h = (*bvh)->Intersect({0.2f, 0.2f, 1}, {0, 0, -1}, 0, kInfF);
  EXPECT_TRUE(h.hit);
  bvh->reset();  // last owner: scene, then device released
  EXPECT_TRUE(weak.expired());
  // The default device is shared.
  EXPECT_EQ(EmbreeDevice::Default(), EmbreeDevice::Default());
}

TEST(SceneBvh, EmptyMeshesKeepTheirMeshIdSlot) {
  const ComponentMesh empty;
  const ComponentMesh tri = UnitTriangle(0);
  auto none = Build({});
  ASSERT_NE(none, nullptr);
  EXPECT_EQ(none->num_meshes(), 0u);
  std::vector<ShadowRay> rays = {Ray({0.2f, 0.2f, 1}, {0, 0, -1}, 0, kInfF)};
  std::vector<uint8_t> occ(1, 7);
  none->Occluded(rays, occ);
  EXPECT_EQ(occ[0], 0);
  EXPECT_FALSE(none->Intersect({0.2f, 0.2f, 1}, {0, 0, -1}, 0, kInfF).hit);

  auto bvh = Build({&empty, &empty, &tri});
  ASSERT_NE(bvh, nullptr);
  EXPECT_EQ(bvh->num_meshes(), 3u);
  EXPECT_EQ(bvh->num_triangles(), 1u);
  const RayHit h = bvh->Intersect({0.2f, 0.2f, 1}, {0, 0, -1}, 0, kInfF);
  ASSERT_TRUE(h.hit);
  EXPECT_EQ(h.mesh_id, 2u);
  EXPECT_EQ(h.triangle_id, 0u);
}

TEST(SceneBvh, MeshIdAndTriangleIdNameTheClosestHit) {
  // Mesh 0: far triangle at z = -1. Mesh 1: two triangles, the second at z = 0.5 over x, y in
  // [2, 3]. Mesh 2: near triangle at z = 0.
  const ComponentMesh far = UnitTriangle(-1);
  ComponentMesh two = UnitTriangle(5);
  two.vertices.push_back({2, 2, 0.5f});
  two.vertices.push_back({3, 2, 0.5f});
  two.vertices.push_back({2, 3, 0.5f});
  two.triangles.push_back({{3, 4, 5}});
  two.triangle_component.push_back(1);
  const ComponentMesh near = UnitTriangle(0);
  auto bvh = Build({&far, &two, &near});
  ASSERT_NE(bvh, nullptr);
  // Down from z = 2 at (0.2, 0.2): mesh 1's first triangle is at z = 5 (behind the origin), so
  // the closest is mesh 2 at t = 2.
  RayHit h = bvh->Intersect({0.2f, 0.2f, 2}, {0, 0, -1}, 0, kInfF);
  ASSERT_TRUE(h.hit);
  EXPECT_EQ(h.mesh_id, 2u);
  EXPECT_NEAR(h.t, 2.0f, 1e-6f);
  // With tnear past mesh 2: mesh 0 at t = 3.
  h = bvh->Intersect({0.2f, 0.2f, 2}, {0, 0, -1}, 2.5f, kInfF);
  ASSERT_TRUE(h.hit);
  EXPECT_EQ(h.mesh_id, 0u);
  EXPECT_NEAR(h.t, 3.0f, 1e-6f);
  // tfar short of every triangle: no hit.
  EXPECT_FALSE(bvh->Intersect({0.2f, 0.2f, 2}, {0, 0, -1}, 0, 1.5f).hit);
  // Mesh 1, triangle 1.
  h = bvh->Intersect({2.2f, 2.2f, 2}, {0, 0, -1}, 0, kInfF);
  ASSERT_TRUE(h.hit);
  EXPECT_EQ(h.mesh_id, 1u);
  EXPECT_EQ(h.triangle_id, 1u);
  EXPECT_NEAR(h.t, 1.5f, 1e-6f);
}

TEST(SceneBvh, IntersectReturnsBarycentricsAndGeometricNormal) {
  const ComponentMesh tri = UnitTriangle(0);
  auto bvh = Build({&tri});
  ASSERT_NE(bvh, nullptr);
  // p = (1-u-v) v0 + u v1 + v v2 = (u, v, 0).
  const RayHit h = bvh->Intersect({0.2f, 0.3f, 1}, {0, 0, -1}, 0, kInfF);
  ASSERT_TRUE(h.hit);
  EXPECT_NEAR(h.t, 1.0f, 1e-6f);
  EXPECT_NEAR(h.u, 0.2f, 1e-6f);
  EXPECT_NEAR(h.v, 0.3f, 1e-6f);
  const Eigen::Vector3f ng = h.geometric_normal.normalized();
  EXPECT_NEAR(std::abs(ng.z()), 1.0f, 1e-6f);
  EXPECT_NEAR(ng.x(), 0.0f, 1e-6f);
  // Outside the triangle (u + v > 1): a miss.
  EXPECT_FALSE(bvh->Intersect({0.6f, 0.6f, 1}, {0, 0, -1}, 0, kInfF).hit);
  // Batch form agrees.
  std::vector<ShadowRay> rays = {Ray({0.2f, 0.3f, 1}, {0, 0, -1}, 0, kInfF),
                                 Ray({0.6f, 0.6f, 1}, {0, 0, -1}, 0, kInfF)};
  std::vector<RayHit> hits(2);
  bvh->Intersect(rays, hits);
  EXPECT_TRUE(hits[0].hit);
  EXPECT_NEAR(hits[0].u, 0.2f, 1e-6f);
  EXPECT_FALSE(hits[1].hit);
}

TEST(SceneBvh, MeshesAreTranslatedIntoTheBvhFrame) {
  // The mesh lives at world origin + 1e5 (vertices small); the BVH frame is 1e5 + (0, 0, 3), so
  // the triangle (world z = 1e5's z + 0) sits at local z = -3.
  const Eigen::Vector3d mesh_origin(1e5, -2e5, 7e4);
  const ComponentMesh tri = UnitTriangle(0, mesh_origin);
  const Eigen::Vector3d bvh_origin = mesh_origin + Eigen::Vector3d(0, 0, 3);
  auto bvh = Build({&tri}, bvh_origin);
  ASSERT_NE(bvh, nullptr);
  EXPECT_EQ(bvh->origin(), bvh_origin);
  const RayHit h = bvh->Intersect({0.25f, 0.25f, 0}, {0, 0, -1}, 0, kInfF);
  ASSERT_TRUE(h.hit);
  EXPECT_NEAR(h.t, 3.0f, 1e-5f);
  EXPECT_NEAR(h.u, 0.25f, 1e-5f);
  // Same frame as the mesh: no translation.
  auto same = Build({&tri}, mesh_origin);
  EXPECT_NEAR(same->Intersect({0.25f, 0.25f, 1}, {0, 0, -1}, 0, kInfF).t, 1.0f, 1e-6f);
}

// The local bounds hold every triangle, translated like the rays (the ray cast culls tiles with
// them), and are empty (lower > upper) without a triangle.
TEST(SceneBvh, LocalBoundsHoldTheTranslatedTriangles) {
  const Eigen::Vector3d mesh_origin(10, -20, 5);
  const ComponentMesh a = UnitTriangle(0, mesh_origin), b = UnitTriangle(2, mesh_origin);
  const Eigen::Vector3d bvh_origin = mesh_origin + Eigen::Vector3d(1, 0, 3);
  auto bvh = Build({&a, &b}, bvh_origin);
  ASSERT_NE(bvh, nullptr);
  const Eigen::Vector3f lo = bvh->local_lower(), hi = bvh->local_upper();
  // Triangles span x, y in [0, 1], z in [0, 2] in the mesh frame: local x - 1, z - 3.
  EXPECT_NEAR(lo.x(), -1.0f, 1e-5f);
  EXPECT_NEAR(hi.x(), 0.0f, 1e-5f);
  EXPECT_NEAR(lo.y(), 0.0f, 1e-5f);
  EXPECT_NEAR(hi.y(), 1.0f, 1e-5f);
  EXPECT_NEAR(lo.z(), -3.0f, 1e-5f);
  EXPECT_NEAR(hi.z(), -1.0f, 1e-5f);
  const ComponentMesh none;
  auto empty = Build({&none});
  ASSERT_NE(empty, nullptr);
  EXPECT_GT(empty->local_lower().x(), empty->local_upper().x());
  EXPECT_GT(empty->local_lower().y(), empty->local_upper().y());
  EXPECT_GT(empty->local_lower().z(), empty->local_upper().z());
}

TEST(SceneBvh, PacketAndSingleRayOcclusionAgree) {
  // A closed sphere (radius 1, chord error 1 - cos(pi / 96) < 6e-4) and random rays from points
  // around it: both entry points agree on every ray, and with the analytic sphere wherever the
  // ray's closest approach is not within the chord error of the surface.
  const Eigen::Vector3d c(0, 0, 0);
  const ComponentMesh sphere = testing::SphereMesh(c, 1.0, 96, 48);
  auto bvh = Build({&sphere});
  ASSERT_NE(bvh, nullptr);
  std::mt19937 rng(1234);
  std::uniform_real_distribution<float> uni(-3, 3);
  std::vector<ShadowRay> rays;
  std::vector<int> truth;  // 1 blocked, 0 free, -1 too close to call
  for (int i = 0; i < 4000; ++i) {
    Eigen::Vector3f o(uni(rng), uni(rng), uni(rng));
    if (o.norm() < 1.05f) continue;
    Eigen::Vector3f d(uni(rng), uni(rng), uni(rng));
    if (d.norm() < 1e-3f) continue;
    d.normalize();
    const float tfar = i % 3 == 0 ? kInfF : std::abs(uni(rng)) + 0.5f;
    rays.push_back(Ray(o, d, 0, tfar));
    // Closest approach of the segment [0, tfar] to the centre.
    const Eigen::Vector3d od = o.cast<double>(), dd = d.cast<double>();
    const double t_closest = std::clamp(-od.dot(dd), 0.0, static_cast<double>(tfar));
    const double dist = (od + t_closest * dd).norm();
    const double far_end = std::isinf(tfar) ? 1e9 : tfar;
    // The segment enters the sphere iff its closest point is inside; the far end inside the
    // sphere also counts as blocked (it crossed the surface).
    const double margin = 2e-3;
    if (std::abs(dist - 1.0) < margin || std::abs((od + far_end * dd).norm() - 1.0) < margin)
      truth.push_back(-1);
    else
      truth.push_back(dist < 1.0 ? 1 : 0);
  }
  std::vector<uint8_t> packet(rays.size()), single(rays.size());
  bvh->Occluded(rays, packet);
  bvh->OccludedSingle(rays, single);
  int blocked = 0, checked = 0;
  for (size_t i = 0; i < rays.size(); ++i) {
    EXPECT_EQ(packet[i], single[i]) << "ray " << i;
    if (truth[i] < 0) continue;
    ++checked;
    blocked += truth[i];
    EXPECT_EQ(packet[i], truth[i]) << "ray " << i;
  }
  EXPECT_GT(checked, 3000);
  EXPECT_GT(blocked, 50);  // both outcomes are exercised
  EXPECT_LT(blocked, checked - 50);
}

// Occluded16 traces a caller-filled structure-of-arrays packet in place: valid lanes agree with
// one ray per call, invalid lanes are left exactly as they were.
TEST(SceneBvh, Occluded16TracesValidLanesInPlaceAndLeavesTheOthers) {
  const ComponentMesh sphere = testing::SphereMesh({0, 0, 0}, 1.0, 96, 48);
  auto bvh = Build({&sphere});
  ASSERT_NE(bvh, nullptr);
  std::mt19937 rng(99);
  std::uniform_real_distribution<float> uni(-3, 3);
  int blocked = 0, traced = 0;
  for (int packet = 0; packet < 64; ++packet) {
    alignas(64) ShadowPacket16 p;
    alignas(64) int32_t valid[16];
    std::vector<ShadowRay> rays(16);
    for (int i = 0; i < 16; ++i) {
      Eigen::Vector3f o(uni(rng), uni(rng), uni(rng));
      while (o.norm() < 1.05f) o *= 1.5f;
      // Aim near the sphere so that both outcomes occur.
      Eigen::Vector3f d = (Eigen::Vector3f(uni(rng), uni(rng), uni(rng)) * 0.4f - o).normalized();
      const float tfar = i % 4 == 0 ? kInfF : 2.0f + std::abs(uni(rng));
      rays[i] = Ray(o, d, 0, tfar);
      p.org_x[i] = o.x(), p.org_y[i] = o.y(), p.org_z[i] = o.z();
      p.dir_x[i] = d.x(), p.dir_y[i] = d.y(), p.dir_z[i] = d.z();
      p.tnear[i] = 0, p.tfar[i] = tfar, p.time[i] = 0;
      p.mask[i] = 0xFFFFFFFFu, p.id[i] = 0, p.flags[i] = 0;
      valid[i] = (i + packet) % 5 == 0 ? 0 : -1;
    }
    std::vector<uint8_t> single(16);
    bvh->OccludedSingle(rays, single);
    alignas(64) const ShadowPacket16 before = p;
    bvh->Occluded16(valid, &p);
    // Every field of a lane, as bytes (a float's bits, so that a written NaN also shows).
    auto lane = [](const ShadowPacket16& q, int i) {
      const float f[] = {q.org_x[i], q.org_y[i], q.org_z[i], q.tnear[i], q.dir_x[i],
                         q.dir_y[i], q.dir_z[i], q.time[i],  q.tfar[i]};
      const uint32_t u[] = {q.mask[i], q.id[i], q.flags[i]};
      std::string bytes(reinterpret_cast<const char*>(f), sizeof(f));
      bytes.append(reinterpret_cast<const char*>(u), sizeof(u));
      return bytes;
    };
    for (int i = 0; i < 16; ++i) {
      if (!valid[i]) {
        EXPECT_EQ(lane(p, i), lane(before, i)) << "invalid lane " << i << " was written";
        continue;
      }
      ++traced;
      EXPECT_EQ(p.tfar[i] < 0.0f, single[i] != 0) << "packet " << packet << " lane " << i;
      blocked += single[i];
    }
  }
  EXPECT_GT(blocked, 50);
  EXPECT_LT(blocked, traced - 50);
}

TEST(SceneBvh, TrianglesWithNonFiniteVerticesAreDroppedWithoutACrash) {
  ComponentMesh m = UnitTriangle(0);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  m.vertices.push_back({2, 0, 0});
  m.vertices.push_back({3, 0, nan});
  m.vertices.push_back({2, 1, 0});
  m.triangles.push_back({{3, 4, 5}});
  m.vertices.push_back({kInfF, 5, 0});
  m.triangles.push_back({{0, 6, 2}});
  m.triangle_component = {0, 0, 0};
  auto bvh = Build({&m});
  ASSERT_NE(bvh, nullptr);
  // The finite triangle still hits, with its own triangle_id; the others never do.
  const RayHit h = bvh->Intersect({0.2f, 0.2f, 1}, {0, 0, -1}, 0, kInfF);
  ASSERT_TRUE(h.hit);
  EXPECT_EQ(h.triangle_id, 0u);
  EXPECT_FALSE(bvh->Intersect({2.2f, 0.2f, 1}, {0, 0, -1}, 0, kInfF).hit);
  std::vector<ShadowRay> rays = {Ray({2.2f, 0.2f, 1}, {0, 0, -1}, 0, kInfF),
                                 Ray({0.2f, 3.0f, 1}, {0, 0, -1}, 0, kInfF),
                                 Ray({0.2f, 0.2f, 1}, {0, 0, -1}, 0, kInfF)};
  std::vector<uint8_t> occ(3), occ1(3);
  bvh->Occluded(rays, occ);
  bvh->OccludedSingle(rays, occ1);
  EXPECT_EQ(occ, (std::vector<uint8_t>{0, 0, 1}));
  EXPECT_EQ(occ1, occ);
}

// A subset of a mesh's triangles: only those are traced, and hits report the mesh's own triangle
// indices; malformed subsets are INVALID_ARGUMENT.
TEST(SceneBvh, TriangleSubsetsReportTheMeshsIndices) {
  ComponentMesh strip;  // four unit triangles side by side at z = 0, triangle t over x in [t, t+1]
  for (int t = 0; t < 4; ++t) {
    const uint32_t b = static_cast<uint32_t>(strip.vertices.size());
    strip.vertices.push_back(Eigen::Vector3f(static_cast<float>(t), 0, 0));
    strip.vertices.push_back(Eigen::Vector3f(static_cast<float>(t) + 1, 0, 0));
    strip.vertices.push_back(Eigen::Vector3f(static_cast<float>(t), 1, 0));
    strip.triangles.push_back({{b, b + 1, b + 2}});
    strip.triangle_component.push_back(0);
  }
  const ComponentMesh* meshes[] = {&strip};
  const std::vector<uint32_t> subset[] = {{1, 3}};
  auto bvh = SceneBvh::Build(EmbreeDevice::Default(), meshes, subset);
  ASSERT_TRUE(bvh.ok()) << bvh.status();
  EXPECT_EQ((*bvh)->num_triangles(), 2u);
  for (int t = 0; t < 4; ++t) {
    const RayHit h =
        (*bvh)->Intersect({static_cast<float>(t) + 0.2f, 0.2f, 1}, {0, 0, -1}, 0, kInfF);
    EXPECT_EQ(h.hit, t == 1 || t == 3) << t;
    if (h.hit) {
      EXPECT_EQ(h.triangle_id, static_cast<uint32_t>(t));
    }
  }
  const std::vector<uint32_t> unsorted[] = {{3, 1}};
  const std::vector<uint32_t> outside[] = {{4}};
  const std::vector<uint32_t> two[] = {{0}, {1}};
  for (std::span<const std::vector<uint32_t>> bad :
       {std::span<const std::vector<uint32_t>>(unsorted),
        std::span<const std::vector<uint32_t>>(outside),
        std::span<const std::vector<uint32_t>>(two)}) {
    auto b = SceneBvh::Build(EmbreeDevice::Default(), meshes, bad);
    EXPECT_EQ(b.status().code(), absl::StatusCode::kInvalidArgument) << b.status();
  }
}

}  // namespace
}  // namespace relight
