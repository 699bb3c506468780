// Light sources, in linear radiometric units (ARCHITECTURE.md §3).
//
// Every light is sampled through one function, SampleLight: for a surface point it returns
// stratified samples, each with a direction toward the light, the distance to stop a shadow ray at,
// and the unoccluded irradiance weight the sample carries. Shading and the ground-truth renderer
// both use it, so a light means the same thing everywhere.
#pragma once

#include <Eigen/Core>
#include <limits>
#include <string>
#include <vector>

#include "core/status.h"

namespace relight {

enum class LightKind { kPoint, kDirectional, kSpot, kArea };
enum class AreaShape { kRectangle, kDisk, kSphere };

struct Light {
  LightKind kind = LightKind::kPoint;
  // Point, spot: the light's position. Area: the shape's centre. Scene units.
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  // Directional: the direction light travels (unit). Spot: the cone axis (unit). Area rectangle /
  // disk: the emitting side's normal (unit; one-sided emitter).
  Eigen::Vector3d direction = Eigen::Vector3d(0, 0, -1);
  // Point, spot: radiant intensity (W/sr per channel). Directional: irradiance on a surface facing
  // it (W/m^2). Area: emitted radiance (W/(m^2 sr)).
  Eigen::Vector3f intensity = Eigen::Vector3f::Ones();
  // Beyond this distance from the light (point, spot, area centre) the light contributes nothing.
  double range = std::numeric_limits<double>::infinity();
  // Spot cone: full intensity inside inner, smooth falloff to zero at outer (half-angles, degrees).
  double spot_inner_deg = 20.0;
  double spot_outer_deg = 30.0;
  // Area light shape. Rectangle: half extents along two unit tangents (tangent_u, tangent_v are
  // orthogonal to direction; half_size in scene units). Disk and sphere: radius.
  AreaShape shape = AreaShape::kRectangle;
  Eigen::Vector3d tangent_u = Eigen::Vector3d(1, 0, 0);
  Eigen::Vector3d tangent_v = Eigen::Vector3d(0, 1, 0);
  Eigen::Vector2d half_size = Eigen::Vector2d(0.5, 0.5);
  double radius = 0.5;
  // Area: maximum stratified samples per pixel (rounded down to a square).
  int samples = 16;
};

// INVALID_ARGUMENT naming the field (light.position, light.direction, light.intensity, ...):
// non-finite values, zero direction, negative intensity, inner > outer, outer >= 90 degrees,
// non-positive range, negative sizes, rectangle tangents not orthogonal (to each other and to the
// direction, |cos| <= 1e-6), samples < 1.
Status ValidateLight(const Light& light);

// The light with unit direction and tangents (scaled without overflow, so 1e200 * d is d). The
// Scene stores lights in this form; every sampling routine assumes it for speed.
Light CanonicalLight(const Light& light);

// True when two lights cast the same shadows (geometry equal), whatever their colour or
// intensity: a change between them needs no re-trace.
bool SameShadowGeometry(const Light& a, const Light& b);

// True when the light has zero emitting area (a half size or the radius exactly 0). Convention
// (issue 4: "a zero-size area light equals the point light"): it is sampled as a point light at
// its centre whose intensity (W/sr) is the area light's `intensity` value. This is not the limit
// of shrinking the emitter: radiance L over area A delivers about L A cos / r^2, which goes to 0
// with A (a caller that shrinks an area light toward a point and wants its power kept scales the
// radiance by 1 / A).
bool IsDegenerateArea(const Light& light);

struct LightSample {
  Eigen::Vector3d wi =
      Eigen::Vector3d::Zero();  // unit direction from the surface point to the light
  double distance = 0;          // to the sampled light point; +inf for directional light
  // Unoccluded irradiance the sample delivers to a surface with normal n, *without* the n.wi cosine
  // (callers multiply by max(0, n.wi)): point I/r^2 (times spot falloff), directional E, flat area
  // L cos(theta_light) A / (N r^2), sphere L Omega / N (Omega: the solid angle it subtends). Zero
  // when the point is outside the cone, beyond range, or behind a one-sided emitter.
  Eigen::Vector3f irradiance = Eigen::Vector3f::Zero();
};

// Number of samples SampleLight returns for this light: 1 for point, directional, spot and
// degenerate area lights; floor(sqrt(samples))^2 for area lights (at least 1).
int SampleCount(const Light& light);

// Sample `index` of SampleCount(light) stratified samples as seen from world point `p`. `jitter` in
// [0,1)^2 places the sample inside its stratum (0.5, 0.5 = stratum centre, deterministic).
LightSample SampleLight(const Light& light, const Eigen::Vector3d& p, int index,
                        const Eigen::Vector2d& jitter = Eigen::Vector2d(0.5, 0.5));

// Distance from p to the light's position (an area light's centre; 0 for directional), used for
// the range test.
double DistanceToLight(const Light& light, const Eigen::Vector3d& p);

std::string LightKindName(LightKind kind);

}  // namespace relight
