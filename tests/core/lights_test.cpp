// Light sampling against closed-form values (core/lights.h): point I / r^2, spot falloff inside,
// between and outside the cones, directional, area lights (rectangle, disk, sphere) converging to
// the analytic irradiance of a small emitter far away, zero-size area = point, validation messages
// and SameShadowGeometry.
#include "core/lights.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <string>

namespace relight {
namespace {

constexpr double kPi = std::numbers::pi;

// A rectangle light at height z above the origin, facing down (-z), with these half sizes.
Light DownwardRectangle(double z, const Eigen::Vector2d& half_size,
                        const Eigen::Vector3f& intensity) {
  Light l;
  l.kind = LightKind::kArea;
  l.shape = AreaShape::kRectangle;
  l.position = {0, 0, z};
  l.direction = {0, 0, -1};
  l.tangent_u = {1, 0, 0};
  l.tangent_v = {0, 1, 0};
  l.half_size = half_size;
  l.intensity = intensity;
  return l;
}

double Deg(double d) { return d * kPi / 180.0; }

// Irradiance on a surface at p with unit normal n: sum over the light's samples of E_s max(0,
// n . wi_s) (the sum core/shade.h forms), green channel.
double Irradiance(const Light& l, const Eigen::Vector3d& p, const Eigen::Vector3d& n) {
  double e = 0;
  for (int s = 0; s < SampleCount(l); ++s) {
    const LightSample ls = SampleLight(l, p, s);
    e += ls.irradiance.y() * std::max(0.0, n.dot(ls.wi));
  }
  return e;
}

TEST(Lights, PointLightIsIntensityOverDistanceSquared) {
  Light l;
  l.kind = LightKind::kPoint;
  l.position = {1, 2, 5};
  l.intensity = {4, 8, 12};
  const Eigen::Vector3d p(1, 2, 1);  // r = 4
  ASSERT_EQ(SampleCount(l), 1);
  const LightSample s = SampleLight(l, p, 0);
  EXPECT_NEAR(s.distance, 4.0, 1e-12);
  EXPECT_NEAR((s.wi - Eigen::Vector3d(0, 0, 1)).norm(), 0.0, 1e-12);
  EXPECT_NEAR(s.irradiance.x(), 4.0 / 16, 1e-6);
  EXPECT_NEAR(s.irradiance.y(), 8.0 / 16, 1e-6);
  EXPECT_NEAR(s.irradiance.z(), 12.0 / 16, 1e-6);
  EXPECT_DOUBLE_EQ(DistanceToLight(l, p), 4.0);
  // At the light: no direction, no irradiance (never a NaN or an infinity).
  const LightSample at = SampleLight(l, l.position, 0);
  EXPECT_TRUE(at.irradiance.isZero(0.0f));
  EXPECT_TRUE(at.wi.allFinite());
  // Beyond the range: nothing.
  l.range = 3.5;
  EXPECT_TRUE(SampleLight(l, p, 0).irradiance.isZero(0.0f));
  l.range = 4.5;
  EXPECT_FALSE(SampleLight(l, p, 0).irradiance.isZero(0.0f));
}

TEST(Lights, SpotFalloffInsideBetweenAndOutsideTheCones) {
  Light l;
  l.kind = LightKind::kSpot;
  l.position = {0, 0, 10};
  l.direction = {0, 0, -2};  // not unit: normalised by the light
  l.intensity = {100, 100, 100};
  l.spot_inner_deg = 20;
  l.spot_outer_deg = 30;
  // A point on the plane z = 0 at angle a off the axis, at distance r = 10 / cos a.
  auto at_angle = [&](double a) { return Eigen::Vector3d(10 * std::tan(Deg(a)), 0, 0); };
  auto expected = [&](double a) {
    const double r = 10 / std::cos(Deg(a));
    const double ci = std::cos(Deg(20)), co = std::cos(Deg(30)), c = std::cos(Deg(a));
    double f = 1;
    if (c <= co)
      f = 0;
    else if (c < ci) {
      const double t = (c - co) / (ci - co);
      f = t * t * (3 - 2 * t);
    }
    return 100 * f / (r * r);
  };
  for (double a : {0.0, 10.0, 19.9}) {
    SCOPED_TRACE(a);
    EXPECT_NEAR(SampleLight(l, at_angle(a), 0).irradiance.y(),
                100 / std::pow(10 / std::cos(Deg(a)), 2), 1e-6);
  }
  for (double a : {21.0, 25.0, 29.0}) {
    SCOPED_TRACE(a);
    const double e = SampleLight(l, at_angle(a), 0).irradiance.y();
    EXPECT_NEAR(e, expected(a), 1e-6);
    EXPECT_GT(e, 0.0);
    EXPECT_LT(e, 100 / std::pow(10 / std::cos(Deg(a)), 2));
  }
  // The falloff decreases monotonically across the band.
  EXPECT_GT(SampleLight(l, at_angle(21), 0).irradiance.y(),
            SampleLight(l, at_angle(25), 0).irradiance.y());
  EXPECT_GT(SampleLight(l, at_angle(25), 0).irradiance.y(),
            SampleLight(l, at_angle(29), 0).irradiance.y());
  for (double a : {30.5, 45.0, 80.0}) {
    SCOPED_TRACE(a);
    EXPECT_EQ(SampleLight(l, at_angle(a), 0).irradiance.y(), 0.0f);
  }
  // Behind the spot: outside the cone.
  EXPECT_EQ(SampleLight(l, Eigen::Vector3d(0, 0, 20), 0).irradiance.y(), 0.0f);
}

TEST(Lights, DirectionalLightIsConstantIrradianceFromTheOppositeDirection) {
  Light l;
  l.kind = LightKind::kDirectional;
  l.direction = {0, 3, -4};  // travels along +y, -z
  l.intensity = {2, 2, 2};
  for (const Eigen::Vector3d& p : {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(1e6, -1e6, 5)}) {
    const LightSample s = SampleLight(l, p, 0);
    EXPECT_NEAR((s.wi - Eigen::Vector3d(0, -0.6, 0.8)).norm(), 0.0, 1e-12);
    EXPECT_TRUE(std::isinf(s.distance));
    EXPECT_FLOAT_EQ(s.irradiance.y(), 2.0f);
    EXPECT_EQ(DistanceToLight(l, p), 0.0);
  }
  // Lambert: E cos(theta) on a horizontal surface.
  EXPECT_NEAR(Irradiance(l, Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitZ()), 2 * 0.8, 1e-6);
}

// A small emitter far away: the stratified sum converges to the analytic irradiance.
TEST(Lights, AreaLightSamplesSumToTheAnalyticIrradianceOfASmallDistantEmitter) {
  const Eigen::Vector3d p = Eigen::Vector3d::Zero(), n = Eigen::Vector3d::UnitZ();
  const double d = 10, L = 3;
  // Rectangle 2a x 2b facing down at height d: E ~= L A / d^2 (cosines 1 to O((a/d)^2)).
  Light rect = DownwardRectangle(d, {0.2, 0.1}, {L, L, L});
  // Disk of radius R facing down: exact E = L pi R^2 / (d^2 + R^2).
  Light disk = rect;
  disk.shape = AreaShape::kDisk;
  disk.radius = 0.3;
  // Sphere of radius R: exact E = L pi R^2 / d^2 on a surface facing its centre.
  Light sphere = rect;
  sphere.shape = AreaShape::kSphere;
  sphere.radius = 0.3;
  const double e_rect = L * (4 * 0.2 * 0.1) / (d * d);
  const double e_disk = L * kPi * 0.09 / (d * d + 0.09);
  const double e_sphere = L * kPi * 0.09 / (d * d);
  for (int samples : {4, 16, 64, 256}) {
    SCOPED_TRACE(samples);
    rect.samples = disk.samples = sphere.samples = samples;
    EXPECT_EQ(SampleCount(rect), samples);
    EXPECT_NEAR(Irradiance(rect, p, n), e_rect, 1e-3 * e_rect);
    EXPECT_NEAR(Irradiance(disk, p, n), e_disk, 2e-3 * e_disk);
  }
  // The sphere's stratified area samples converge more slowly (half of them face away): the
  // error shrinks with the sample count.
  double previous = 1e9;
  for (int samples : {16, 256, 4096}) {
    sphere.samples = samples;
    const double err = std::abs(Irradiance(sphere, p, n) - e_sphere) / e_sphere;
    EXPECT_LT(err, samples >= 256 ? 0.02 : 0.1) << samples;
    EXPECT_LE(err, previous + 1e-3) << samples;
    previous = err;
  }
  EXPECT_LT(previous, 0.005);
  // Behind a one-sided emitter: nothing.
  EXPECT_EQ(Irradiance(rect, Eigen::Vector3d(0, 0, 2 * d), -n), 0.0);
  // samples rounds down to a square.
  rect.samples = 10;
  EXPECT_EQ(SampleCount(rect), 9);
}

// Near field, against the closed form (the form factor of a parallel rectangle from a point below
// its corner, four times): a rectangle 2 x 1 at height 1, seen under wide angles, so that neither
// distance nor cosines are small. The ground truth's area lights sample the same way; this checks
// that sampling against geometry alone.
TEST(Lights, RectangleLightMatchesTheClosedFormIrradianceNearby) {
  const double L = 2.0, a = 1.0, b = 0.5, d = 1.0;
  Light rect = DownwardRectangle(d, {a, b}, Eigen::Vector3f::Constant(static_cast<float>(L)));
  const double A = a / d, B = b / d;
  const double corner = A / std::sqrt(1 + A * A) * std::atan(B / std::sqrt(1 + A * A)) +
                        B / std::sqrt(1 + B * B) * std::atan(A / std::sqrt(1 + B * B));
  const double exact = 4 * 0.5 * L * corner;  // E = pi L F per corner, F = corner / (2 pi)
  double previous = 1e9;
  for (int samples : {16, 256, 4096}) {
    rect.samples = samples;
    const double err =
        std::abs(Irradiance(rect, Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitZ()) - exact) /
        exact;
    EXPECT_LT(err, samples >= 256 ? 0.002 : 0.03) << samples;  // measured 1.4 %, 0.09 %, 0.005 %
    EXPECT_LE(err, previous) << samples;
    previous = err;
  }
}

TEST(Lights, ZeroSizeAreaLightEqualsThePointLight) {
  Light point;
  point.kind = LightKind::kPoint;
  point.position = {0.5, -1, 4};
  point.intensity = {2, 3, 4};
  for (AreaShape shape : {AreaShape::kRectangle, AreaShape::kDisk, AreaShape::kSphere}) {
    Light area = point;
    area.kind = LightKind::kArea;
    area.shape = shape;
    area.half_size = {0, 0.5};  // a segment: zero area
    area.radius = 0;
    area.samples = 16;
    ASSERT_TRUE(IsDegenerateArea(area));
    ASSERT_EQ(SampleCount(area), 1);
    for (const Eigen::Vector3d& q : {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(3, 2, -1)}) {
      const LightSample a = SampleLight(area, q, 0), b = SampleLight(point, q, 0);
      EXPECT_EQ(a.wi, b.wi);
      EXPECT_EQ(a.distance, b.distance);
      EXPECT_EQ(a.irradiance, b.irradiance);
    }
  }
  Light nondegenerate = point;
  nondegenerate.kind = LightKind::kArea;
  EXPECT_FALSE(IsDegenerateArea(nondegenerate));
  EXPECT_FALSE(IsDegenerateArea(point));
}

TEST(Lights, ValidationNamesTheField) {
  // Every case is INVALID_ARGUMENT; the message is returned for the field check.
  auto message = [](const Light& l) {
    const Status s = ValidateLight(l);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << s;
    return std::string(s.message());
  };
  Light ok;
  EXPECT_TRUE(ValidateLight(ok).ok());
  Light l = ok;
  l.position.x() = std::nan("");
  EXPECT_NE(message(l).find("light.position"), std::string::npos);
  l = ok;
  l.direction = Eigen::Vector3d::Zero();
  EXPECT_NE(message(l).find("light.direction"), std::string::npos);
  l = ok;
  l.intensity.y() = -1;
  EXPECT_NE(message(l).find("light.intensity"), std::string::npos);
  l = ok;
  l.range = 0;
  EXPECT_NE(message(l).find("light.range"), std::string::npos);
  l = ok;
  l.kind = LightKind::kSpot;
  l.spot_outer_deg = 90;
  EXPECT_NE(message(l).find("light.spot_outer_deg"), std::string::npos);
  l.spot_outer_deg = 30;
  l.spot_inner_deg = 31;
  EXPECT_NE(message(l).find("light.spot_inner_deg"), std::string::npos);
  l = ok;
  l.kind = LightKind::kArea;
  l.half_size.x() = -1;
  EXPECT_NE(message(l).find("light.half_size"), std::string::npos);
  l.half_size.x() = 1;
  l.tangent_u = Eigen::Vector3d::Zero();
  EXPECT_NE(message(l).find("light.tangent_u"), std::string::npos);
  l = ok;
  l.kind = LightKind::kArea;
  l.shape = AreaShape::kDisk;
  l.radius = -0.5;
  EXPECT_NE(message(l).find("light.radius"), std::string::npos);
  l.radius = 0.5;
  l.samples = 0;
  EXPECT_NE(message(l).find("light.samples"), std::string::npos);
  // Emitters whose area overflows a double (inf times a zero channel was NaN in the shading).
  l = ok;
  l.kind = LightKind::kArea;
  l.half_size = {1e200, 1e200};
  EXPECT_NE(message(l).find("the area 4 hx hy overflows"), std::string::npos);
  l.shape = AreaShape::kSphere;
  l.radius = 1e160;
  EXPECT_NE(message(l).find("the area 4 pi r^2 overflows"), std::string::npos);
  // Beyond the shadow engine's float frame (1e18 from the origin): the position, or the emitter.
  l = ok;
  l.position = {0, -2e18, 0};
  EXPECT_NE(message(l).find("light.position is 2e+18"), std::string::npos);
  l.position = {0, -1e18, 0};
  EXPECT_TRUE(ValidateLight(l).ok());
  l.kind = LightKind::kArea;
  l.half_size = {1e17, 1e17};
  EXPECT_NE(message(l).find("light.half_size: the emitter reaches beyond"), std::string::npos);
  l.shape = AreaShape::kSphere;
  l.radius = 1e17;
  EXPECT_NE(message(l).find("light.radius: the emitter reaches beyond"), std::string::npos);
}

// Irradiance beyond the float range saturates at FLT_MAX instead of an out-of-range conversion
// (undefined behaviour; the sanitizer tree's float-cast-overflow check stops on it).
TEST(Lights, IrradianceBeyondFloatSaturates) {
  // Radiance 1e30 over an area of 4e16 one unit above the point, taken as one sample:
  // E ~ 4e46 > FLT_MAX.
  Light huge = DownwardRectangle(1, {1e8, 1e8}, {1e30f, 0.0f, 2e30f});
  huge.samples = 1;
  ASSERT_TRUE(ValidateLight(huge).ok());
  const LightSample s = SampleLight(huge, Eigen::Vector3d::Zero(), 0);
  EXPECT_TRUE(s.irradiance.allFinite()) << s.irradiance.transpose();
  EXPECT_EQ(s.irradiance.x(), std::numeric_limits<float>::max());
  EXPECT_EQ(s.irradiance.y(), 0.0f);
  Light point;
  point.position = {0, 0, 1e-30};
  point.intensity = {1e30f, 1e30f, 1e30f};
  const LightSample p = SampleLight(point, Eigen::Vector3d::Zero(), 0);
  EXPECT_EQ(p.irradiance.x(), std::numeric_limits<float>::max());
}

// Points nearer a light than 1e-154 (1 / r^2 overflows): the irradiance is I / r^2 saturated per
// channel, never 0 * inf = NaN (a zero channel of a point light, a spot's point outside its cone).
TEST(Lights, TinyDistancesGiveNoNaN) {
  Light point;
  point.position = {0, 0, 1e-160};
  point.intensity = {1, 0, 0};
  const LightSample p = SampleLight(point, Eigen::Vector3d::Zero(), 0);
  EXPECT_EQ(p.irradiance.x(), std::numeric_limits<float>::max());
  EXPECT_EQ(p.irradiance.y(), 0.0f);
  EXPECT_EQ(p.irradiance.z(), 0.0f);
  Light spot = point;
  spot.kind = LightKind::kSpot;
  spot.intensity = {1, 1, 1};
  spot.direction = {0, 0, 1};  // pointing away from the point below it: outside the cone
  ASSERT_TRUE(ValidateLight(spot).ok());
  const LightSample s = SampleLight(spot, Eigen::Vector3d::Zero(), 0);
  EXPECT_TRUE(s.irradiance.isZero(0.0f)) << s.irradiance.transpose();
}

// Rectangle tangents that span no rectangle (parallel, or along the normal) are refused by the
// core as they were by the server: the emitter would collapse to a segment emitting with 4 hx hy.
TEST(Lights, RectangleTangentsMustBeOrthogonal) {
  Light l = DownwardRectangle(1, {0.5, 0.5}, {1, 1, 1});
  ASSERT_TRUE(ValidateLight(l).ok());
  for (const auto& [u, v] : {std::pair<Eigen::Vector3d, Eigen::Vector3d>{{1, 0, 0}, {1, 0, 0}},
                             {{1, 0, 0}, {0, 1, 0.01}},
                             {{0, 0, 1}, {0, 1, 0}}}) {
    l.tangent_u = u;
    l.tangent_v = v;
    const Status s = ValidateLight(l);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument)
        << u.transpose() << " / " << v.transpose();
    EXPECT_NE(std::string(s.message()).find("orthogonal"), std::string::npos) << s;
  }
  l.tangent_u = {3, 0, 0};  // lengths do not matter
  l.tangent_v = {0, 1e-9, 0};
  EXPECT_TRUE(ValidateLight(l).ok());
}

TEST(Lights, SameShadowGeometryIgnoresColourOnly) {
  for (LightKind kind :
       {LightKind::kPoint, LightKind::kDirectional, LightKind::kSpot, LightKind::kArea}) {
    SCOPED_TRACE(LightKindName(kind));
    Light a;
    a.kind = kind;
    a.position = {1, 2, 3};
    a.direction = {0, 0, -1};
    Light b = a;
    b.intensity = {5, 0.1f, 2};
    EXPECT_TRUE(SameShadowGeometry(a, b));
    b = a;
    b.kind = kind == LightKind::kPoint ? LightKind::kSpot : LightKind::kPoint;
    EXPECT_FALSE(SameShadowGeometry(a, b));
    b = a;
    if (kind == LightKind::kDirectional) {
      b.direction = {0, 0, -7};  // same direction, another length
      EXPECT_TRUE(SameShadowGeometry(a, b));
      b.direction = {0, 0, -1e200};  // normalized() of this is 0, whatever the direction
      EXPECT_TRUE(SameShadowGeometry(a, b));
      b.direction = {0, 1e200, 0};
      EXPECT_FALSE(SameShadowGeometry(a, b));
      b.direction = {0, 0.1, -1};
    } else {
      b.position.x() += 1e-9;
    }
    EXPECT_FALSE(SameShadowGeometry(a, b));
  }
  Light s;
  s.kind = LightKind::kSpot;
  Light t = s;
  t.spot_outer_deg += 1;
  EXPECT_FALSE(SameShadowGeometry(s, t));
  t = s;
  t.spot_inner_deg = s.spot_outer_deg / 2;  // the falloff changes, which pixels are lit does not
  EXPECT_TRUE(SameShadowGeometry(s, t));
  Light area;
  area.kind = LightKind::kArea;
  Light bigger = area;
  bigger.half_size.x() *= 2;
  EXPECT_FALSE(SameShadowGeometry(area, bigger));
  bigger = area;
  bigger.samples = 64;
  EXPECT_FALSE(SameShadowGeometry(area, bigger));
  // Strata as traced: floor(sqrt(n))^2.
  Light a16 = area, a20 = area, a25 = area;
  a16.samples = 16;
  a20.samples = 20;
  a25.samples = 25;
  EXPECT_TRUE(SameShadowGeometry(a16, a20));
  EXPECT_FALSE(SameShadowGeometry(a20, a25));
}

}  // namespace
}  // namespace relight
