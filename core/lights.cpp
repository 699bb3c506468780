#include "core/lights.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>

namespace relight {
namespace {

constexpr double kPi = 3.14159265358979323846;

bool Finite(const Eigen::Vector3d& v) { return v.allFinite(); }

// Smooth cone falloff: 1 inside the inner half-angle, 0 outside the outer, smoothstep between.
double SpotFalloff(const Light& l, const Eigen::Vector3d& from_light) {
  const double cos_angle = l.direction.normalized().dot(from_light);
  const double cos_inner = std::cos(l.spot_inner_deg * kPi / 180.0);
  const double cos_outer = std::cos(l.spot_outer_deg * kPi / 180.0);
  if (cos_angle >= cos_inner) return 1.0;
  if (cos_angle <= cos_outer) return 0.0;
  // Guard: inner == outer gives a hard edge (handled by the two tests above).
  const double t = (cos_angle - cos_outer) / (cos_inner - cos_outer);
  return t * t * (3.0 - 2.0 * t);
}

// Irradiance in float: a value beyond FLT_MAX (a huge emitter, a point next to a light) is
// FLT_MAX, not an out-of-range conversion (undefined behaviour).
// NaN (0 * inf upstream) is 0: no light, rather than a NaN that blanks the pixel's other terms.
Eigen::Vector3f SaturateToFloat(const Eigen::Vector3d& e) {
  static constexpr double kMax = std::numeric_limits<float>::max();
  auto one = [](double x) { return std::isnan(x) ? 0.0 : std::min(x, kMax); };
  return Eigen::Vector3d(one(e.x()), one(e.y()), one(e.z())).cast<float>();
}

// Any unit vector orthogonal to n.
Eigen::Vector3d Orthogonal(const Eigen::Vector3d& n) {
  const Eigen::Vector3d a =
      std::abs(n.x()) < 0.9 ? Eigen::Vector3d(1, 0, 0) : Eigen::Vector3d(0, 1, 0);
  return n.cross(a).normalized();
}

}  // namespace

// Lights stay within this distance of the world origin, an area light's emitter included. The
// shadow engine works in float: beyond about 1.8e19 a point light's squared distance overflowed,
// every ray got a zero direction and no shadow (and beyond FLT_MAX the lanes went NaN), silently.
// Scenes lie within 1e18 of the world origin too (CheckExtent, scene.cpp), so the light's offset
// from the BVH's frame stays below 2e18. For a scene near the origin (within 1e15) a light
// farther than 1e18 is a directional light to 1e-3 rad: the error suggests one.
constexpr double kMaxLightDistance = 1e18;
// Rectangle tangents and normal: |cos| between any two at most this (the server's tolerance).
constexpr double kMaxTangentCosine = 1e-6;

Status ValidateLight(const Light& l) {
  if (!Finite(l.position)) return absl::InvalidArgumentError("light.position must be finite");
  if (!(l.position.stableNorm() <= kMaxLightDistance))
    return absl::InvalidArgumentError(absl::StrCat(
        "light.position is ", l.position.stableNorm(), " scene units from the origin; at most ",
        kMaxLightDistance, " (farther away, use a directional light)"));
  // stableNorm: a finite vector such as 1e200 * (0.2, 0.1, 1) overflows norm() but is a valid
  // direction (CanonicalLight scales it to unit length).
  if (!Finite(l.direction) || !(l.direction.stableNorm() > 0))
    return absl::InvalidArgumentError("light.direction must be finite and non-zero");
  if (!l.intensity.allFinite() || (l.intensity.array() < 0).any())
    return absl::InvalidArgumentError("light.intensity must be finite and >= 0");
  if (!(l.range > 0)) return absl::InvalidArgumentError("light.range must be > 0");
  if (l.kind == LightKind::kSpot) {
    if (!(l.spot_outer_deg > 0 && l.spot_outer_deg < 90))
      return absl::InvalidArgumentError("light.spot_outer_deg must be in (0, 90)");
    if (!(l.spot_inner_deg >= 0 && l.spot_inner_deg <= l.spot_outer_deg))
      return absl::InvalidArgumentError("light.spot_inner_deg must be in [0, spot_outer_deg]");
  }
  if (l.kind == LightKind::kArea) {
    if (l.shape == AreaShape::kRectangle) {
      if (!l.half_size.allFinite() || (l.half_size.array() < 0).any())
        return absl::InvalidArgumentError("light.half_size must be finite and >= 0");
      // The emitting area (and for the sphere and disk below, pi r^2 and 4 pi r^2) must be a
      // finite double: inf times a zero channel of the radiance was NaN in the shading.
      if (!std::isfinite(4.0 * l.half_size.x() * l.half_size.y()))
        return absl::InvalidArgumentError("light.half_size: the area 4 hx hy overflows");
      if (!Finite(l.tangent_u) || !Finite(l.tangent_v) || !(l.tangent_u.stableNorm() > 0) ||
          !(l.tangent_v.stableNorm() > 0))
        return absl::InvalidArgumentError("light.tangent_u/tangent_v must be finite and non-zero");
      // The emitter is the rectangle they span, its area 4 hx hy: parallel tangents would collapse
      // it to a segment that still emits with the full area.
      const Eigen::Vector3d u = l.tangent_u.stableNormalized(), v = l.tangent_v.stableNormalized(),
                            nl = l.direction.stableNormalized();
      if (std::abs(u.dot(v)) > kMaxTangentCosine || std::abs(u.dot(nl)) > kMaxTangentCosine ||
          std::abs(v.dot(nl)) > kMaxTangentCosine)
        return absl::InvalidArgumentError(
            "light.tangent_u/tangent_v must be orthogonal to each other and to light.direction");
      if (!(l.position.stableNorm() + l.half_size.stableNorm() <= kMaxLightDistance))
        return absl::InvalidArgumentError(
            absl::StrCat("light.half_size: the emitter reaches beyond ", kMaxLightDistance,
                         " scene units from the origin"));
    } else if (!(std::isfinite(l.radius) && l.radius >= 0)) {
      return absl::InvalidArgumentError("light.radius must be finite and >= 0");
    } else if (!std::isfinite(4.0 * kPi * l.radius * l.radius)) {
      return absl::InvalidArgumentError("light.radius: the area 4 pi r^2 overflows");
    } else if (!(l.position.stableNorm() + l.radius <= kMaxLightDistance)) {
      return absl::InvalidArgumentError(absl::StrCat("light.radius: the emitter reaches beyond ",
                                                     kMaxLightDistance,
                                                     " scene units from the origin"));
    }
    if (l.samples < 1) return absl::InvalidArgumentError("light.samples must be >= 1");
  }
  return absl::OkStatus();
}

Light CanonicalLight(const Light& light) {
  Light l = light;
  l.direction = light.direction.stableNormalized();
  l.tangent_u = light.tangent_u.stableNormalized();
  l.tangent_v = light.tangent_v.stableNormalized();
  return l;
}

bool SameShadowGeometry(const Light& a, const Light& b) {
  if (a.kind != b.kind) return false;
  switch (a.kind) {
    case LightKind::kDirectional:
      return a.direction.stableNormalized() == b.direction.stableNormalized();
    case LightKind::kPoint:
      return a.position == b.position && a.range == b.range;
    case LightKind::kSpot:
      // The inner cone shapes the falloff (shading) only: rays are left out beyond the outer.
      return a.position == b.position && a.range == b.range &&
             a.direction.stableNormalized() == b.direction.stableNormalized() &&
             a.spot_outer_deg == b.spot_outer_deg;
    case LightKind::kArea:
      // Samples as traced: floor(sqrt(samples))^2 strata (SampleCount), so 16 and 20 are equal.
      return a.position == b.position && a.range == b.range && a.direction == b.direction &&
             a.shape == b.shape && a.tangent_u == b.tangent_u && a.tangent_v == b.tangent_v &&
             a.half_size == b.half_size && a.radius == b.radius && SampleCount(a) == SampleCount(b);
  }
  return false;
}

bool IsDegenerateArea(const Light& l) {
  if (l.kind != LightKind::kArea) return false;
  if (l.shape == AreaShape::kRectangle) return l.half_size.x() == 0 || l.half_size.y() == 0;
  return l.radius == 0;
}

int SampleCount(const Light& l) {
  if (l.kind != LightKind::kArea || IsDegenerateArea(l)) return 1;
  const int side =
      std::max(1, static_cast<int>(std::floor(std::sqrt(static_cast<double>(l.samples)))));
  return side * side;
}

double DistanceToLight(const Light& l, const Eigen::Vector3d& p) {
  if (l.kind == LightKind::kDirectional) return 0.0;
  return (p - l.position).norm();
}

LightSample SampleLight(const Light& l, const Eigen::Vector3d& p, int index,
                        const Eigen::Vector2d& jitter) {
  LightSample s;
  if (l.kind == LightKind::kDirectional) {
    s.wi = -l.direction.normalized();
    s.distance = std::numeric_limits<double>::infinity();
    s.irradiance = l.intensity;
    return s;
  }
  if (DistanceToLight(l, p) > l.range) return s;  // beyond range: no contribution

  if (l.kind == LightKind::kPoint || l.kind == LightKind::kSpot || IsDegenerateArea(l)) {
    const Eigen::Vector3d d = l.position - p;
    const double r2 = d.squaredNorm();
    // A point exactly at the light has no direction: it receives nothing (the 1/r^2 pole is not
    // a finite irradiance).
    if (!(r2 > 0)) return s;
    const double r = std::sqrt(r2);
    s.wi = d / r;
    s.distance = r;
    // I / r^2 per channel, not I * (1 / r^2): below r ~ 1e-154 the reciprocal is inf, and a zero
    // channel (or a zero falloff) times inf was NaN.
    const double falloff = l.kind == LightKind::kSpot ? SpotFalloff(l, -s.wi) : 1.0;
    if (falloff == 0) return s;  // outside the cone
    s.irradiance = SaturateToFloat(l.intensity.cast<double>() * falloff / r2);
    return s;
  }

  // Area light: stratified sample on the emitter.
  const int side = static_cast<int>(std::lround(std::sqrt(static_cast<double>(SampleCount(l)))));
  const int n = side * side;
  const double a = (index % side + jitter.x()) / side;
  const double b = (index / side + jitter.y()) / side;
  Eigen::Vector3d q, nl;
  double area = 0;
  if (l.shape == AreaShape::kRectangle) {
    const Eigen::Vector3d tu = l.tangent_u.normalized(), tv = l.tangent_v.normalized();
    q = l.position + (2 * a - 1) * l.half_size.x() * tu + (2 * b - 1) * l.half_size.y() * tv;
    nl = l.direction.normalized();
    area = 4.0 * l.half_size.x() * l.half_size.y();
  } else if (l.shape == AreaShape::kDisk) {
    // Concentric-free polar mapping: radius sqrt(a) keeps strata of equal area.
    nl = l.direction.normalized();
    const Eigen::Vector3d tu = Orthogonal(nl), tv = nl.cross(tu);
    const double rr = l.radius * std::sqrt(a), phi = 2 * kPi * b;
    q = l.position + rr * (std::cos(phi) * tu + std::sin(phi) * tv);
    area = kPi * l.radius * l.radius;
  } else {
    // Sphere: uniform in solid angle over the cone of directions from p that meet it (half-angle
    // alpha, sin alpha = radius / D), cos theta = 1 - a (1 - cos alpha), phi = 2 pi b, in a frame
    // facing p so strata are stable; each sample carries E = L * Omega / n at normal incidence,
    // Omega = 2 pi (1 - cos alpha), so that sum E_s cos_s -> pi L sin^2 alpha on a facing surface
    // (exact in the limit; every sample lands on the visible cap). It sampled the whole sphere
    // uniformly in area: half the samples fell on the far side and carried nothing, and a
    // one-sample light (a = 1/2) sat on the terminator and lit nothing.
    Eigen::Vector3d w = l.position - p;  // toward the centre
    const double D = w.norm();
    const double R = l.radius;
    if (!(D > R) || !std::isfinite(D)) return s;  // on or inside the emitter: it emits outward
    w /= D;
    const Eigen::Vector3d tu = Orthogonal(w), tv = w.cross(tu);
    const double sin2_alpha = (R / D) * (R / D);
    const double cos_alpha = std::sqrt(std::max(0.0, (D - R) * (D + R))) / D;
    const double one_minus_cos_alpha = sin2_alpha / (1.0 + cos_alpha);  // no cancellation
    const double one_minus_cos_t = a * one_minus_cos_alpha;
    const double cos_t = 1.0 - one_minus_cos_t;
    const double sin_t = std::sqrt(std::max(0.0, one_minus_cos_t * (2.0 - one_minus_cos_t)));
    const double phi = 2 * kPi * b;
    s.wi = cos_t * w + sin_t * (std::cos(phi) * tu + std::sin(phi) * tv);
    // Nearest intersection of p + t wi with the sphere (D sin_t <= R up to rounding).
    const double half_chord = std::sqrt(std::max(0.0, R * R - D * D * sin_t * sin_t));
    s.distance = std::max(0.0, D * cos_t - half_chord);
    const double omega = 2 * kPi * one_minus_cos_alpha;
    s.irradiance = SaturateToFloat(l.intensity.cast<double>() * (omega / n));
    return s;
  }
  const Eigen::Vector3d d = q - p;
  const double r2 = d.squaredNorm();
  if (!(r2 > 0)) return s;
  const double r = std::sqrt(r2);
  s.wi = d / r;
  s.distance = r;
  const double cos_light = nl.dot(-s.wi);  // one-sided emitter
  if (cos_light <= 0) return s;
  s.irradiance = SaturateToFloat(l.intensity.cast<double>() * (cos_light * area / (n * r2)));
  return s;
}

std::string LightKindName(LightKind kind) {
  switch (kind) {
    case LightKind::kPoint:
      return "point";
    case LightKind::kDirectional:
      return "directional";
    case LightKind::kSpot:
      return "spot";
    case LightKind::kArea:
      return "area";
  }
  return "unknown";
}

}  // namespace relight
