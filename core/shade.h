// Materials and the shading model of ARCHITECTURE.md §3, per point:
//   L = k_a rho                                             (ambient)
//     + sum_lights rho/pi * k_d * E_l * max(0, n.l) * V_l    (Lambert, E_l = I / r^2 for a point
//     light)
//     + sum_lights k_s * E_l * max(0, n.h)^shininess * V_l  (Blinn-Phong)
// V_l in [0, 1] is the visibility the shadow rays computed. For area lights the diffuse term sums
// over the light's stratified samples (SampleLight) and V_l is the irradiance-weighted fraction of
// unblocked samples, so that rho/pi * V_l * sum_s E_s cos_s equals the per-sample sum exactly; the
// specular term uses the irradiance-weighted mean direction of the samples above the horizon.
// Split into a view-independent part (ambient + diffuse, cacheable per reference, the paper's §4.5)
// and a view-dependent part (specular), which is skipped when no material has specular.
#pragma once

#include <Eigen/Core>
#include <span>
#include <unordered_map>

#include "core/lights.h"

namespace relight {

struct Material {
  float ambient = 1.0f;                                // k_a: the reference colour's ambient weight
  float diffuse = 1.0f;                                // k_d: scales the Lambert term
  Eigen::Vector3f specular = Eigen::Vector3f::Zero();  // k_s per channel; zero = diffuse material
  float shininess = 32.0f;                             // Blinn-Phong exponent, > 0
  bool has_specular() const { return specular.maxCoeff() > 0.0f; }
};

// Materials per object id (synthetic scenes know the id; uploaded references use the default).
struct MaterialTable {
  Material default_material;
  std::unordered_map<int, Material> by_object_id;
  const Material& For(int object_id) const {
    auto it = by_object_id.find(object_id);
    return it == by_object_id.end() ? default_material : it->second;
  }
  bool any_specular() const;
};

struct SurfacePoint {
  Eigen::Vector3d position;  // world
  Eigen::Vector3f normal;    // world, unit (zero means unknown: only ambient applies)
  Eigen::Vector3f albedo;    // rho, linear RGB
};

// Sum over the light's samples of E_s * max(0, n . w_s): the unshadowed diffuse irradiance.
Eigen::Vector3f UnshadowedIrradiance(const Light& light, const SurfacePoint& point);

// Ambient + diffuse, view independent. visibility[i] belongs to lights[i].
Eigen::Vector3f ShadeViewIndependent(const SurfacePoint& point, const Material& material,
                                     std::span<const Light> lights,
                                     std::span<const float> visibility);
// ShadeViewIndependent with each light's UnshadowedIrradiance at the point given (unshadowed[i]
// for lights[i], e.g. cached per reference pixel): the same arithmetic and the same bits.
Eigen::Vector3f ShadeViewIndependentFromIrradiance(const SurfacePoint& point,
                                                   const Material& material,
                                                   std::span<const Eigen::Vector3f> unshadowed,
                                                   std::span<const float> visibility);
// Specular only, for a viewer at `eye`. Zero when the material has no specular.
Eigen::Vector3f ShadeSpecular(const SurfacePoint& point, const Material& material,
                              const Eigen::Vector3d& eye, std::span<const Light> lights,
                              std::span<const float> visibility);

// A radiance made representable, channel by channel: NaN becomes 0 (no defined value), and
// magnitudes past FLT_MAX (+-inf from a light near float's limit, or sums of such) saturate at
// FLT_MAX: a light too bright for float stays the brightest pixel instead of turning black. Every
// shading function returns saturated values, and the frames' writers saturate blends and sums.
Eigen::Vector3f SaturateRadiance(Eigen::Vector3f c);

// Linear -> 8-bit sRGB with an exposure in stops (value * 2^exposure), clamped.
uint8_t LinearToSrgb8(float linear, float exposure_stops = 0.0f);
float SrgbToLinear(float srgb01);

}  // namespace relight
