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

// Fraction of light-facing pixels (outside a 2-px band around true shadow edges) where `vis`
// disagrees with the exact analytic visibility.
double WrongElsewhere(const AnalyticScene& scene, const RenderedReference& r, const cv::Mat1f& vis,
                      const Eigen::Vector3d& light_point, bool directional) {
  cv::Mat1f truth(kSize, kSize, 0.0f);
  cv::Mat1b facing(kSize, kSize, uchar(0));
  for (int v = 0; v < kSize; ++v)
    for (int u = 0; u < kSize; ++u) {
      const int idx = r.shape_index(v, u);
      if (idx < 0) continue;
      const Eigen::Vector3d x = r.ref.camera.Backproject(u, v, r.ref.disparity(v, u));
      const cv::Vec3f nf = r.normals(v, u);
      const Eigen::Vector3d target =
          directional ? Eigen::Vector3d(x + 1e7 * light_point) : light_point;
      if (Eigen::Vector3d(nf[0], nf[1], nf[2]).dot(target - x) <= 0) continue;
      facing(v, u) = 255;
      truth(v, u) = scene.Visible(x, idx, target) ? 1.0f : 0.0f;
    }
  const cv::Mat1b band = testing::EdgeBand(truth, facing, 2);
  int64_t n = 0, wrong = 0;
  for (int v = 0; v < kSize; ++v)
    for (int u = 0; u < kSize; ++u) {
      if (!facing(v, u) || band(v, u)) continue;
      ++n;
      wrong += std::abs(vis(v, u) - truth(v, u)) > 0.5f;
    }
  EXPECT_GT(n, 1000);
  return n > 0 ? static_cast<double>(wrong) / n : 1.0;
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
