// Shading model known values (ARCHITECTURE.md §3): ambient, Lambert, Blinn-Phong, visibility,
// directional light, guards, materials, tone mapping.
#include "core/shade.h"

#include <gtest/gtest.h>

#include <cmath>

namespace relight {
namespace {

constexpr double kPi = 3.14159265358979323846;

SurfacePoint Point(const Eigen::Vector3f& albedo = {0.5f, 0.25f, 1.0f}) {
  return SurfacePoint{Eigen::Vector3d::Zero(), Eigen::Vector3f(0, 0, 1), albedo};
}

Light Point(const Eigen::Vector3d& p, float i) {
  Light l;
  l.kind = LightKind::kPoint;
  l.position = p;
  l.intensity = Eigen::Vector3f::Constant(i);
  return l;
}

TEST(ShadeTest, AmbientOnlyWithoutLights) {
  Material m;
  m.ambient = 0.3f;
  const Eigen::Vector3f c = ShadeViewIndependent(Point(), m, {}, {});
  EXPECT_FLOAT_EQ(c.x(), 0.15f);
  EXPECT_FLOAT_EQ(c.y(), 0.075f);
  EXPECT_FLOAT_EQ(c.z(), 0.3f);
}

TEST(ShadeTest, LambertPointLightKnownValues) {
  Material m;
  m.ambient = 0.0f;
  // Normal incidence at distance 2: rho / pi * I / r^2 = 0.5 / pi * 8 / 4.
  std::vector<Light> lights = {Point({0, 0, 2}, 8.0f)};
  std::vector<float> vis = {1.0f};
  Eigen::Vector3f c = ShadeViewIndependent(Point(), m, lights, vis);
  EXPECT_NEAR(c.x(), 0.5 / kPi * 2.0, 1e-6);
  // 60 degrees off the normal at distance 2: cos = 0.5.
  lights[0].position = {2 * std::sin(kPi / 3), 0, 2 * std::cos(kPi / 3)};
  c = ShadeViewIndependent(Point(), m, lights, vis);
  EXPECT_NEAR(c.x(), 0.5 / kPi * 2.0 * 0.5, 1e-6);
  // Half visible halves it; invisible or behind the surface gives zero.
  vis[0] = 0.5f;
  EXPECT_NEAR(ShadeViewIndependent(Point(), m, lights, vis).x(), 0.5 / kPi * 0.5, 1e-6);
  vis[0] = 0.0f;
  EXPECT_EQ(ShadeViewIndependent(Point(), m, lights, vis).x(), 0.0f);
  vis[0] = 1.0f;
  lights[0].position = {0, 0, -2};
  EXPECT_EQ(ShadeViewIndependent(Point(), m, lights, vis).x(), 0.0f);
  // k_d scales the Lambert term.
  lights[0].position = {0, 0, 2};
  m.diffuse = 0.5f;
  EXPECT_NEAR(ShadeViewIndependent(Point(), m, lights, vis).x(), 0.5 / kPi, 1e-6);
}

TEST(ShadeTest, TwoLightsAddAndDirectionalLight) {
  Material m;
  m.ambient = 0.1f;
  Light sun;
  sun.kind = LightKind::kDirectional;
  sun.direction = Eigen::Vector3d(0, 0, -1);  // travelling down onto the +z normal
  sun.intensity = Eigen::Vector3f::Constant(3.0f);
  std::vector<Light> lights = {sun, Point({0, 0, 1}, 1.0f)};
  std::vector<float> vis = {1.0f, 1.0f};
  const Eigen::Vector3f c = ShadeViewIndependent(Point({1, 1, 1}), m, lights, vis);
  EXPECT_NEAR(c.x(), 0.1 + (3.0 + 1.0) / kPi, 1e-5);
}

TEST(ShadeTest, ZeroNormalIsAmbientOnly) {
  SurfacePoint p = Point({1, 1, 1});
  p.normal.setZero();
  std::vector<Light> lights = {Point({0, 0, 2}, 8.0f)};
  Material glossy;
  glossy.specular = {1, 1, 1};
  EXPECT_FLOAT_EQ(ShadeViewIndependent(p, glossy, lights, {}).x(), 1.0f);
  EXPECT_TRUE(ShadeSpecular(p, glossy, {0, 0, 3}, lights, {}).isZero());
}

TEST(ShadeTest, BlinnPhongKnownValues) {
  Material m;
  m.specular = {0.5f, 0.5f, 0.5f};
  m.shininess = 16.0f;
  std::vector<Light> lights = {Point({0, 0, 2}, 8.0f)};
  // Light and eye on the normal: n.h = 1, L = k_s I / r^2 = 0.5 * 2.
  EXPECT_NEAR(ShadeSpecular(Point(), m, {0, 0, 5}, lights, {}).x(), 1.0, 1e-6);
  // Eye at 90 degrees from the light direction in the x-z plane: h at 45 degrees,
  // n.h = cos 45, lobe = cos(45)^16 = 2^-8.
  EXPECT_NEAR(ShadeSpecular(Point(), m, {5, 0, 0}, lights, {}).x(), 1.0 / 256.0, 1e-6);
  // Diffuse material: no specular at all.
  EXPECT_TRUE(ShadeSpecular(Point(), Material{}, {0, 0, 5}, lights, {}).isZero());
  // Eye on the surface point: no view direction, zero.
  EXPECT_TRUE(ShadeSpecular(Point(), m, {0, 0, 0}, lights, {}).isZero());
}

Light Sphere(const Eigen::Vector3d& c, double radius, float radiance, int samples) {
  Light l;
  l.kind = LightKind::kArea;
  l.shape = AreaShape::kSphere;
  l.position = c;
  l.radius = radius;
  l.intensity = Eigen::Vector3f::Constant(radiance);
  l.samples = samples;
  return l;
}

// A sphere of radiance L at distance D on a surface facing it: E = pi L (R / D)^2 (the cap's
// projected solid angle). Samples cover the hemisphere facing the point, so one sample lights it
// too (it sat on the terminator and lit nothing) and many converge to the analytic value.
TEST(ShadeTest, SphereLightIrradianceMatchesTheAnalyticCap) {
  const double R = 0.5, D = 4.0;
  const float L = 10.0f;
  const double truth = kPi * L * (R / D) * (R / D);
  for (int samples : {1, 64, 1024}) {
    const Eigen::Vector3f e = UnshadowedIrradiance(Sphere({0, 0, D}, R, L, samples), Point());
    SCOPED_TRACE(samples);
    EXPECT_GT(e.x(), 0.5 * truth);
    if (samples >= 64) {
      EXPECT_NEAR(e.x(), truth, 0.01 * truth);
    }
  }
}

// Area-light specular: lobe toward the samples' irradiance-weighted direction, times the
// irradiance of the samples above the horizon. A mirror-like sphere highlight exists (none
// before: the "centre" sample was on the terminator); a rectangle straddling the surface (its
// centre on the tangent plane, the normal jittered by 1e-7) stays within k_s times the samples'
// irradiance (it was divided by the centre's cosine: up to 1e6 x), and never NaN.
TEST(ShadeTest, AreaLightSpecularIsBoundedAndSeesSpheres) {
  Material m;
  m.specular = Eigen::Vector3f::Constant(0.5f);
  m.shininess = 64;
  const std::vector<float> lit = {1.0f};
  for (int samples : {1, 16}) {
    const std::vector<Light> sphere = {Sphere({1, 0, 2}, 0.2, 10.0f, samples)};
    // The viewer at the mirror direction of the sphere's centre about the normal (0, 0, 1).
    const Eigen::Vector3f c = ShadeSpecular(Point(), m, {-1, 0, 2}, sphere, lit);
    EXPECT_GT(c.x(), 0.0f) << samples;
  }
  Light rect;
  rect.kind = LightKind::kArea;
  rect.shape = AreaShape::kRectangle;
  rect.position = {-1, 0, 0};  // on the surface's plane z = 0
  rect.direction = {1, 0, 0};  // facing the point
  rect.tangent_u = {0, 1, 0};
  rect.tangent_v = {0, 0, 1};  // half above the plane, half below
  rect.half_size = {0.3, 0.3};
  rect.intensity = Eigen::Vector3f::Constant(5.0f);
  rect.samples = 16;
  for (float tilt : {-1e-7f, 0.0f, 1e-7f}) {
    SurfacePoint p = Point();
    p.normal = Eigen::Vector3f(tilt, 0, 1).normalized();
    Eigen::Vector3f above = Eigen::Vector3f::Zero();
    for (int s = 0; s < SampleCount(rect); ++s) {
      const LightSample ls = SampleLight(rect, p.position, s);
      if (p.normal.cast<double>().dot(ls.wi) > 0) above += ls.irradiance;
    }
    ASSERT_GT(above.x(), 0.0f);
    const std::vector<Light> lights = {rect};
    const Eigen::Vector3f c = ShadeSpecular(p, m, {1, 0, 0.5}, lights, lit);
    SCOPED_TRACE(tilt);
    EXPECT_TRUE(c.allFinite());
    EXPECT_LE(c.x(), 0.5f * above.x() * (1 + 1e-6f));
    EXPECT_GT(c.x(), 0.0f);
  }
}

TEST(ShadeTest, MaterialTable) {
  MaterialTable t;
  EXPECT_FALSE(t.any_specular());
  t.by_object_id[3].specular = {0, 0.1f, 0};
  EXPECT_TRUE(t.any_specular());
  EXPECT_TRUE(t.For(3).has_specular());
  EXPECT_FALSE(t.For(4).has_specular());
}

TEST(ShadeTest, SrgbKnownValues) {
  EXPECT_EQ(LinearToSrgb8(0.0f), 0);
  EXPECT_EQ(LinearToSrgb8(1.0f), 255);
  EXPECT_EQ(LinearToSrgb8(2.0f), 255);
  EXPECT_EQ(LinearToSrgb8(-1.0f), 0);
  EXPECT_EQ(LinearToSrgb8(std::nanf("")), 0);
  // 0.5 linear = 0.7354 sRGB -> 187.5 -> 188; exposure +1 stop doubles: 0.25 -> 188.
  EXPECT_EQ(LinearToSrgb8(0.5f), 188);
  EXPECT_EQ(LinearToSrgb8(0.25f, 1.0f), 188);
  // Linear segment: 0.002 * 12.92 * 255 = 6.59 -> 7.
  EXPECT_EQ(LinearToSrgb8(0.002f), 7);
  for (float s : {0.0f, 0.02f, 0.04045f, 0.2f, 0.5f, 0.9f, 1.0f}) {
    const float l = SrgbToLinear(s);
    const float back = l <= 0.0031308f ? 12.92f * l : 1.055f * std::pow(l, 1 / 2.4f) - 0.055f;
    EXPECT_NEAR(back, s, 1e-5f);
  }
  EXPECT_NEAR(SrgbToLinear(0.5f), 0.21404f, 1e-5f);
}

}  // namespace
}  // namespace relight
