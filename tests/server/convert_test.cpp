// server/convert: every light kind from the wire and back, directions of any finite magnitude, and
// each bad field named by its path in the request.
#include "server/convert.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>

namespace relight::server {
namespace {

v1::Vec3 V(double x, double y, double z) {
  v1::Vec3 v;
  v.set_x(x);
  v.set_y(y);
  v.set_z(z);
  return v;
}
v1::Rgb C(float r, float g, float b) {
  v1::Rgb c;
  c.set_r(r);
  c.set_g(g);
  c.set_b(b);
  return c;
}

v1::Light Point() {
  v1::Light l;
  *l.mutable_point()->mutable_position() = V(1, 2, 3);
  *l.mutable_point()->mutable_intensity() = C(4, 5, 6);
  return l;
}
v1::Light Directional(const v1::Vec3& direction) {
  v1::Light l;
  *l.mutable_directional()->mutable_direction() = direction;
  *l.mutable_directional()->mutable_irradiance() = C(1, 1, 1);
  return l;
}
v1::Light Spot() {
  v1::Light l;
  auto* s = l.mutable_spot();
  *s->mutable_position() = V(0, 0, 4);
  *s->mutable_direction() = V(0, 0, -3);
  *s->mutable_intensity() = C(2, 2, 2);
  s->set_inner_deg(10);
  s->set_outer_deg(25);
  return l;
}
v1::Light Area(v1::AreaShape shape) {
  v1::Light l;
  auto* a = l.mutable_area();
  a->set_shape(shape);
  *a->mutable_center() = V(0.5, -0.5, 3);
  *a->mutable_normal() = V(0, 0, -2);
  *a->mutable_tangent_u() = V(3, 0, 0);
  *a->mutable_tangent_v() = V(0, 0.5, 0);
  a->set_half_size_u(0.3);
  a->set_half_size_v(0.2);
  a->set_radius(0.25);
  *a->mutable_radiance() = C(7, 8, 9);
  a->set_samples(64);
  return l;
}

void ExpectSameLight(const Light& a, const Light& b) {
  EXPECT_EQ(a.kind, b.kind);
  EXPECT_EQ(a.position, b.position);
  EXPECT_LE((a.direction - b.direction).norm(), 1e-15);  // unit vectors normalised again
  EXPECT_EQ(a.intensity, b.intensity);
  EXPECT_EQ(a.range, b.range);
  EXPECT_EQ(a.spot_inner_deg, b.spot_inner_deg);
  EXPECT_EQ(a.spot_outer_deg, b.spot_outer_deg);
  EXPECT_EQ(a.shape, b.shape);
  EXPECT_LE((a.tangent_u - b.tangent_u).norm(), 1e-15);
  EXPECT_LE((a.tangent_v - b.tangent_v).norm(), 1e-15);
  EXPECT_EQ(a.half_size, b.half_size);
  EXPECT_EQ(a.radius, b.radius);
  EXPECT_EQ(a.samples, b.samples);
}

// Each kind reads as the values sent (directions normalised, range 0 = unlimited) and survives
// LightToProto -> LightFromProto unchanged.
TEST(ConvertTest, EveryLightKindReadsAsSentAndRoundTrips) {
  v1::Light ranged = Point();
  ranged.set_range(7);
  const v1::Light wire[] = {Point(),
                            ranged,
                            Directional(V(0, 0, -2)),
                            Spot(),
                            Area(v1::AREA_SHAPE_RECTANGLE),
                            Area(v1::AREA_SHAPE_DISK),
                            Area(v1::AREA_SHAPE_SPHERE)};
  for (const v1::Light& p : wire) {
    SCOPED_TRACE(p.DebugString());
    StatusOr<Light> l = LightFromProto(p, "light");
    ASSERT_TRUE(l.ok()) << l.status();
    StatusOr<Light> again = LightFromProto(LightToProto(*l, "scenes/s/lights/x"), "light");
    ASSERT_TRUE(again.ok()) << again.status();
    ExpectSameLight(*l, *again);
  }
  const Light point = *LightFromProto(Point(), "light");
  EXPECT_EQ(point.kind, LightKind::kPoint);
  EXPECT_EQ(point.position, Eigen::Vector3d(1, 2, 3));
  EXPECT_EQ(point.intensity, Eigen::Vector3f(4, 5, 6));
  EXPECT_EQ(point.range, std::numeric_limits<double>::infinity());
  EXPECT_EQ(LightFromProto(ranged, "light")->range, 7.0);
  EXPECT_EQ(LightFromProto(Directional(V(0, 0, -2)), "light")->direction,
            Eigen::Vector3d(0, 0, -1));
  const Light spot = *LightFromProto(Spot(), "light");
  EXPECT_EQ(spot.direction, Eigen::Vector3d(0, 0, -1));
  EXPECT_EQ(spot.spot_inner_deg, 10.0);
  EXPECT_EQ(spot.spot_outer_deg, 25.0);
  const Light rect = *LightFromProto(Area(v1::AREA_SHAPE_RECTANGLE), "light");
  EXPECT_EQ(rect.shape, AreaShape::kRectangle);
  EXPECT_EQ(rect.tangent_u, Eigen::Vector3d(1, 0, 0));
  EXPECT_EQ(rect.tangent_v, Eigen::Vector3d(0, 1, 0));
  EXPECT_EQ(rect.half_size, Eigen::Vector2d(0.3, 0.2));
  EXPECT_EQ(rect.samples, 64);
  EXPECT_EQ(LightFromProto(Area(v1::AREA_SHAPE_DISK), "light")->radius, 0.25);
  EXPECT_EQ(LightFromProto(Area(v1::AREA_SHAPE_SPHERE), "light")->shape, AreaShape::kSphere);
}

// A direction is any finite non-zero vector: 1e200 x (0.2, 0.1, 1) overflows a plain norm() and
// 1e-170 x (...) underflows its square, yet both read as the unit vector of (0.2, 0.1, 1).
TEST(ConvertTest, DirectionsOfAnyFiniteMagnitudeAreNormalised) {
  const Eigen::Vector3d unit = Eigen::Vector3d(0.2, 0.1, 1).normalized();
  for (double scale : {1.0, 1e200, 1e-170, 1e-300}) {
    SCOPED_TRACE(scale);
    const v1::Vec3 d = V(0.2 * scale, 0.1 * scale, scale);
    StatusOr<Light> dir = LightFromProto(Directional(d), "light");
    ASSERT_TRUE(dir.ok()) << dir.status();
    EXPECT_LT((dir->direction - unit).norm(), 1e-15);
    v1::Light spot = Spot();
    *spot.mutable_spot()->mutable_direction() = d;
    StatusOr<Light> s = LightFromProto(spot, "light");
    ASSERT_TRUE(s.ok()) << s.status();
    EXPECT_LT((s->direction - unit).norm(), 1e-15);
    v1::Light rect = Area(v1::AREA_SHAPE_RECTANGLE);
    *rect.mutable_area()->mutable_normal() = V(0, 0, -scale);
    *rect.mutable_area()->mutable_tangent_u() = V(scale, 0, 0);
    *rect.mutable_area()->mutable_tangent_v() = V(0, scale, 0);
    StatusOr<Light> r = LightFromProto(rect, "light");
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_EQ(r->direction, Eigen::Vector3d(0, 0, -1));
    EXPECT_EQ(r->tangent_u, Eigen::Vector3d(1, 0, 0));
    EXPECT_EQ(r->tangent_v, Eigen::Vector3d(0, 1, 0));
  }
}

// Every bad field is INVALID_ARGUMENT, named by its path under the caller's prefix.
TEST(ConvertTest, EachBadFieldIsNamed) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  struct Case {
    std::function<v1::Light()> make;
    const char* fragment;
  };
  const Case cases[] = {
      {[] { return v1::Light(); }, "light: one of point, directional, spot, area"},
      {[&] {
         v1::Light l = Point();
         l.set_range(-1);
         return l;
       },
       "light.range"},
      {[&] {
         v1::Light l = Point();
         l.mutable_point()->mutable_position()->set_y(nan);
         return l;
       },
       "light.point.position: must be finite"},
      {[] {
         v1::Light l = Point();
         l.mutable_point()->clear_intensity();
         return l;
       },
       "light.point.intensity: is required"},
      {[] { return Directional(V(0, 0, 0)); }, "light.directional.direction: must be non-zero"},
      {[] {
         v1::Light l = Directional(V(0, 0, 1));
         l.mutable_directional()->clear_direction();
         return l;
       },
       "light.directional.direction: is required"},
      {[] {
         v1::Light l = Spot();
         l.mutable_spot()->set_outer_deg(95);
         return l;
       },
       "light.spot.outer_deg"},
      {[] {
         v1::Light l = Spot();
         l.mutable_spot()->set_inner_deg(40);
         return l;
       },
       "light.spot.inner_deg"},
      {[] {
         v1::Light l = Area(v1::AREA_SHAPE_RECTANGLE);
         l.mutable_area()->set_shape(static_cast<v1::AreaShape>(9));
         return l;
       },
       "light.area.shape"},
      {[] {
         v1::Light l = Area(v1::AREA_SHAPE_RECTANGLE);
         *l.mutable_area()->mutable_tangent_v() = V(1, 1, 0);
         return l;
       },
       "light.area.tangent_u: tangent_u, tangent_v and normal must be orthogonal"},
      {[] {
         v1::Light l = Area(v1::AREA_SHAPE_RECTANGLE);
         l.mutable_area()->set_half_size_v(-1);
         return l;
       },
       "light.area.half_size_v"},
      {[&] {
         v1::Light l = Area(v1::AREA_SHAPE_DISK);
         l.mutable_area()->set_radius(inf);
         return l;
       },
       "light.area.radius"},
      {[] {
         v1::Light l = Area(v1::AREA_SHAPE_SPHERE);
         l.mutable_area()->set_samples(2000);
         return l;
       },
       "light.area.samples"},
      {[] {
         v1::Light l = Area(v1::AREA_SHAPE_SPHERE);
         l.mutable_area()->mutable_radiance()->set_g(-1);
         return l;
       },
       "light.area.radiance"},
      // The core's checks (ValidateLight) name its members; the client sees its own fields.
      {[] {
         v1::Light l = Point();
         l.mutable_point()->mutable_position()->set_x(2e18);
         return l;
       },
       "light.point.position: is 2e+18 scene units"},
      {[] {
         v1::Light l = Area(v1::AREA_SHAPE_SPHERE);
         l.mutable_area()->mutable_center()->set_x(2e18);
         return l;
       },
       "light.area.center: is 2e+18 scene units"},
      {[] {
         v1::Light l = Area(v1::AREA_SHAPE_RECTANGLE);
         l.mutable_area()->set_half_size_u(1e200);
         l.mutable_area()->set_half_size_v(1e200);
         return l;
       },
       "light.area.half_size_u/half_size_v: the area 4 hx hy overflows"},
      {[] {
         v1::Light l = Area(v1::AREA_SHAPE_SPHERE);
         l.mutable_area()->set_radius(2e18);
         return l;
       },
       "light.area.radius: the emitter reaches beyond"},
  };
  for (const Case& c : cases) {
    StatusOr<Light> l = LightFromProto(c.make(), "light");
    ASSERT_FALSE(l.ok()) << c.fragment;
    EXPECT_EQ(l.status().code(), absl::StatusCode::kInvalidArgument) << l.status();
    EXPECT_NE(l.status().message().find(c.fragment), std::string::npos)
        << "\"" << l.status().message() << "\" lacks \"" << c.fragment << "\"";
  }
}

// A camera's size: --max-image-pixels, and with it at 0 ("no limit") still at most 2^31 - 1
// pixels (frames index them with int); a camera of that size is not built, so nothing is
// allocated here.
TEST(ConvertTest, CameraSizeIsBoundedEvenWithoutALimit) {
  StatusOr<Camera> base = Camera::LookAt(4, 2, 60, {0, 0, 0}, {0, 0, 1}, {0, -1, 0});
  ASSERT_TRUE(base.ok());
  v1::Camera c = CameraToProto(*base);
  ASSERT_TRUE(CameraFromProto(c, "camera", 0).ok());
  EXPECT_EQ(CameraFromProto(c, "camera", 7).status().code(), absl::StatusCode::kResourceExhausted);
  c.set_width(65536);
  c.set_height(32768);  // 2^31 pixels
  const Status s = CameraFromProto(c, "camera", 0).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kResourceExhausted) << s;
  EXPECT_NE(s.message().find("2^31 - 1"), std::string::npos) << s;
  c.set_height(32767);  // just under: accepted (K is still 4x2's, which Create does not check)
  EXPECT_TRUE(CameraFromProto(c, "camera", 0).ok());
}

}  // namespace
}  // namespace relight::server
