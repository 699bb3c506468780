#include "core/shadow_ray.h"

#include <cmath>
#include <limits>

namespace relight {
namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();
}  // namespace

double FloatErrorBound(const Eigen::Vector3d& p_local) {
  return FloatGamma(8) * p_local.cwiseAbs().sum();
}

double ShadowRayOffset(const Eigen::Vector3d& p_local, double footprint, double occluder_max_error,
                       double footprint_factor) {
  return footprint_factor * footprint + occluder_max_error + FloatErrorBound(p_local);
}

bool SpawnShadowRay(const Eigen::Vector3d& p_local, const Eigen::Vector3d& n,
                    const Eigen::Vector3d& wi, double distance, double offset, ShadowRay* ray) {
  // Toward the light's side of the surface.
  const double side = n.dot(wi) >= 0 ? 1.0 : -1.0;
  const Eigen::Vector3d o = p_local + (side * offset) * n;
  Eigen::Vector3d dir = wi;
  double tfar = kInf;
  if (std::isfinite(distance)) {
    const Eigen::Vector3d light_point = p_local + wi * distance;
    const Eigen::Vector3d d = light_point - o;
    const double len = d.norm();
    // Stop short of the light by the same bound, plus the light point's own float error.
    const double stop = offset + FloatErrorBound(light_point);
    // len <= tnear + stop: nothing but the surface itself can lie between (also len == 0).
    if (!(len > offset + stop)) return false;
    dir = d / len;
    tfar = len - stop;
  }
  ray->org[0] = static_cast<float>(o.x());
  ray->org[1] = static_cast<float>(o.y());
  ray->org[2] = static_cast<float>(o.z());
  ray->dir[0] = static_cast<float>(dir.x());
  ray->dir[1] = static_cast<float>(dir.y());
  ray->dir[2] = static_cast<float>(dir.z());
  ray->tnear = static_cast<float>(offset);
  ray->tfar = static_cast<float>(tfar);  // +inf stays +inf
  return true;
}

}  // namespace relight
