// Cube / orthographic shadow-map baseline against exact analytic shadows and the shadow-ray
// engine, on the same meshes.
#include "core/shadow_map.h"

#include <gtest/gtest.h>

#include "core/visibility.h"
#include "tests/core/visibility_test_scene.h"

namespace relight {
namespace {

using testing::AnalyticScene;
using testing::PlaneAndSphere;
using testing::RenderedReference;
using testing::Shape;

constexpr int kSize = 96;

// Fraction of light-facing pixels where `vis` is wrong away from (> 2 px) true shadow edges.
double WrongElsewhere(const AnalyticScene& scene, const RenderedReference& r, const cv::Mat1f& vis,
                      const Eigen::Vector3d& light_point, bool directional) {
  const testing::Wrong w =
      testing::CompareWithTruth(vis, testing::PointTruth(scene, r, light_point, directional));
  EXPECT_GT(w.facing, 1000);
  return w.facing > 0 ? w.elsewhere : 1.0;
}

int Dark(const cv::Mat1f& vis, const RenderedReference& r) {
  const cv::Mat1b dark = vis<0.5f, fg = r.ref.disparity> 0.0f;
  return cv::countNonZero(dark & fg);
}

struct Fixture {
  AnalyticScene scene = PlaneAndSphere();
  RenderedReference r = testing::RenderReference(
      scene, *Camera::LookAt(kSize, kSize, 50, {0.5, -4, 4}, {0, 0, 0.3}, {0, 0, 1}));
  ComponentMesh mesh = testing::MeshFromReference(r);
  ComponentMesh sphere = testing::SphereMesh({0, 0, 1}, 0.5);
  std::vector<const ComponentMesh*> meshes{&mesh, &sphere};
  VisibilityInput input{&r.ref, &r.normals, 0.0};
};

TEST(ShadowMap, PointLightCubeMapMatchesTruthAndShadowRays) {
  Fixture f;
  Light light;
  light.position = {1.5, 1.0, 4.0};
  // The shadow-ray engine on the same meshes: right as often as the truth demands, and the two
  // methods disagree only near shadow edges (checked per resolution below).
  auto bvh = SceneBvh::Build(EmbreeDevice::Default(), f.meshes, BvhOptions{});
  ASSERT_TRUE(bvh.ok()) << bvh.status();
  auto rays = ComputeVisibility(**bvh, f.input, light);
  ASSERT_TRUE(rays.ok()) << rays.status();
  EXPECT_LE(WrongElsewhere(f.scene, f.r, *rays, light.position, false), 0.005);
  const int fg = cv::countNonZero(f.r.ref.disparity > 0.0f);
  for (int res : {256, 1024}) {
    ShadowMapOptions o;
    o.resolution = res;
    auto map = ShadowMap::Build(f.meshes, light, o);
    ASSERT_TRUE(map.ok()) << map.status();
    EXPECT_EQ(map->faces(), 6);
    LightUpdateStats stats;
    auto vis = ShadowMapVisibility(*map, f.input, light, &stats);
    ASSERT_TRUE(vis.ok());
    EXPECT_TRUE(testing::AllFinite01(*vis));
    EXPECT_EQ(stats.rays_traced, 0);
    EXPECT_LE(WrongElsewhere(f.scene, f.r, *vis, light.position, false), 0.01) << res;
    EXPECT_GT(Dark(*vis, f.r), 50);
    const cv::Mat1b disagree = ((*vis < 0.5f) != (*rays < 0.5f)) & (f.r.ref.disparity > 0.0f);
    // Measured: 15 (256) and 11 (1024) of 6718 foreground pixels; stated 2 %.
    EXPECT_LE(cv::countNonZero(disagree), fg / 50) << "shadow map vs rays at " << res;
  }
}

TEST(ShadowMap, DirectionalOrthographicMapMatchesTruth) {
  Fixture f;
  Light light;
  light.kind = LightKind::kDirectional;
  const Eigen::Vector3d to_light = Eigen::Vector3d(0.4, 0.3, 0.85).normalized();
  light.direction = -to_light;
  ShadowMapOptions o;
  o.resolution = 1024;
  auto map = ShadowMap::Build(f.meshes, light, o);
  ASSERT_TRUE(map.ok());
  EXPECT_EQ(map->faces(), 1);
  auto vis = ShadowMapVisibility(*map, f.input, light);
  ASSERT_TRUE(vis.ok());
  EXPECT_LE(WrongElsewhere(f.scene, f.r, *vis, to_light, true), 0.01);
  // ValidateLight accepts any finite non-zero direction: 2^+-700 times it is the same light (a
  // plain normalize() of it overflows to 0 or keeps it tiny: the face had no rotation and every
  // point was lit). Powers of two: the canonical unit vector is the same, bit for bit.
  for (double scale : {0x1p700, 0x1p-700}) {
    Light scaled = light;
    scaled.direction = light.direction * scale;
    auto m = ShadowMap::Build(f.meshes, scaled, o);
    ASSERT_TRUE(m.ok()) << m.status();
    auto v = ShadowMapVisibility(*m, f.input, scaled);
    ASSERT_TRUE(v.ok());
    EXPECT_EQ(cv::countNonZero(*v != *vis), 0) << scale;
  }
}

TEST(ShadowMap, ZeroBiasShowsAcneAndBadResolutionIsAnError) {
  Fixture f;
  Light light;
  light.position = {0.3, -0.2, 3.0};
  // Without bias a shadow map shadows the surface it was rendered from (acne): the reason for
  // the bias, and why the comparison in the benchmark must choose one.
  ShadowMapOptions none;
  none.resolution = 256;
  none.bias_texels = 0;
  auto raw = ShadowMap::Build(f.meshes, light, none);
  ASSERT_TRUE(raw.ok());
  auto acne = ShadowMapVisibility(*raw, f.input, light);
  ShadowMapOptions biased = none;
  biased.bias_texels = 1.5;
  auto good = ShadowMapVisibility(*ShadowMap::Build(f.meshes, light, biased), f.input, light);
  ASSERT_TRUE(acne.ok() && good.ok());
  EXPECT_GT(Dark(*acne, f.r), Dark(*good, f.r) + 100);
  ShadowMapOptions tiny;
  tiny.resolution = 8;
  EXPECT_EQ(ShadowMap::Build(f.meshes, light, tiny).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace relight
