#include "core/shade.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace relight {
namespace {
constexpr float kInvPi = 0.318309886183790671538f;
}  // namespace

bool MaterialTable::any_specular() const {
  if (default_material.has_specular()) return true;
  return std::any_of(by_object_id.begin(), by_object_id.end(),
                     [](const auto& kv) { return kv.second.has_specular(); });
}

Eigen::Vector3f UnshadowedIrradiance(const Light& light, const SurfacePoint& point) {
  Eigen::Vector3f sum = Eigen::Vector3f::Zero();
  const int n = SampleCount(light);
  const Eigen::Vector3d normal = point.normal.cast<double>();
  for (int s = 0; s < n; ++s) {
    const LightSample ls = SampleLight(light, point.position, s);
    const double cos_theta = normal.dot(ls.wi);
    if (cos_theta > 0) sum += ls.irradiance * static_cast<float>(cos_theta);
  }
  return sum;
}

Eigen::Vector3f SaturateRadiance(Eigen::Vector3f c) {
  constexpr float kMax = std::numeric_limits<float>::max();
  for (int i = 0; i < 3; ++i) c[i] = std::isnan(c[i]) ? 0.0f : std::clamp(c[i], -kMax, kMax);
  return c;
}

namespace {
// ShadeViewIndependent's arithmetic, with light i's unshadowed irradiance from irradiance_of(i):
// one definition for both entry points, so a cached irradiance gives the same bits.
template <typename IrradianceOf>
Eigen::Vector3f ViewIndependent(const SurfacePoint& point, const Material& material,
                                size_t num_lights, std::span<const float> visibility,
                                IrradianceOf irradiance_of) {
  Eigen::Vector3f out = material.ambient * point.albedo;
  if (point.normal.isZero(0.0f)) return SaturateRadiance(out);  // no normal: ambient only
  Eigen::Vector3f irradiance = Eigen::Vector3f::Zero();
  for (size_t i = 0; i < num_lights; ++i) {
    const float v = i < visibility.size() ? visibility[i] : 1.0f;
    if (v <= 0.0f) continue;  // fully shadowed: leave the light out
    irradiance += v * irradiance_of(i);
  }
  out += (material.diffuse * kInvPi) * point.albedo.cwiseProduct(irradiance);
  return SaturateRadiance(out);
}
}  // namespace

Eigen::Vector3f ShadeViewIndependent(const SurfacePoint& point, const Material& material,
                                     std::span<const Light> lights,
                                     std::span<const float> visibility) {
  return ViewIndependent(point, material, lights.size(), visibility,
                         [&](size_t i) { return UnshadowedIrradiance(lights[i], point); });
}

Eigen::Vector3f ShadeViewIndependentFromIrradiance(const SurfacePoint& point,
                                                   const Material& material,
                                                   std::span<const Eigen::Vector3f> unshadowed,
                                                   std::span<const float> visibility) {
  return ViewIndependent(point, material, unshadowed.size(), visibility,
                         [&](size_t i) { return unshadowed[i]; });
}

Eigen::Vector3f ShadeSpecular(const SurfacePoint& point, const Material& material,
                              const Eigen::Vector3d& eye, std::span<const Light> lights,
                              std::span<const float> visibility) {
  Eigen::Vector3f out = Eigen::Vector3f::Zero();
  if (!material.has_specular() || point.normal.isZero(0.0f)) return out;
  const Eigen::Vector3d to_eye = eye - point.position;
  const double eye_dist = to_eye.norm();
  if (!(eye_dist > 0)) return out;  // viewer on the surface: no defined view direction
  const Eigen::Vector3d v = to_eye / eye_dist;
  const Eigen::Vector3d n = point.normal.cast<double>();
  for (size_t i = 0; i < lights.size(); ++i) {
    const float vis = i < visibility.size() ? visibility[i] : 1.0f;
    if (vis <= 0.0f) continue;
    // Point-like lights: the one sample. Area lights: one lobe per light (a pow per sample and
    // pixel would multiply the frame's specular cost by the sample count), toward the
    // irradiance-weighted mean direction of the samples above the surface's horizon, times their
    // irradiance (at normal incidence, as a point light's). Both are bounded by the samples, and
    // the direction is above the horizon whenever a sample is. Before, the direction was the
    // one-sample stratum's (for a sphere its terminator: no specular at all; for a disk
    // off-centre) and the energy the cosine-weighted sum divided by that direction's cosine,
    // unbounded where it lies near the tangent plane (a light on or through the surface).
    Eigen::Vector3d wi = Eigen::Vector3d::Zero();
    Eigen::Vector3f e = Eigen::Vector3f::Zero();
    if (lights[i].kind == LightKind::kArea && !IsDegenerateArea(lights[i])) {
      const int samples = SampleCount(lights[i]);
      for (int s = 0; s < samples; ++s) {
        const LightSample ls = SampleLight(lights[i], point.position, s);
        if (!(n.dot(ls.wi) > 0)) continue;
        e += ls.irradiance;
        // Summed in double: three channels at FLT_MAX overflow a float sum to inf (and wi to NaN).
        wi += (static_cast<double>(ls.irradiance.x()) + ls.irradiance.y() + ls.irradiance.z()) *
              ls.wi;
      }
      const double len = wi.norm();
      if (!(len > 0) || !std::isfinite(len)) continue;  // nothing above the horizon
      wi /= len;
    } else {
      const LightSample ls = SampleLight(lights[i], point.position, 0);
      wi = ls.wi;
      e = ls.irradiance;
    }
    if (e.isZero(0.0f) || n.dot(wi) <= 0) continue;
    const Eigen::Vector3d h_raw = wi + v;
    const double h_norm = h_raw.norm();
    if (!(h_norm > 0)) continue;  // light exactly behind the viewer direction: no half vector
    const double n_dot_h = std::max(0.0, n.dot(h_raw / h_norm));
    const float lobe =
        static_cast<float>(std::pow(n_dot_h, static_cast<double>(material.shininess)));
    out += vis * lobe * material.specular.cwiseProduct(e);
  }
  return SaturateRadiance(out);
}

uint8_t LinearToSrgb8(float linear, float exposure_stops) {
  float x = linear * std::exp2(exposure_stops);
  if (!(x > 0.0f)) return 0;  // also maps NaN to black
  if (x >= 1.0f) return 255;
  const float s = x <= 0.0031308f ? 12.92f * x : 1.055f * std::pow(x, 1.0f / 2.4f) - 0.055f;
  return static_cast<uint8_t>(std::lround(std::clamp(s, 0.0f, 1.0f) * 255.0f));
}

float SrgbToLinear(float s) {
  if (s <= 0.04045f) return s / 12.92f;
  return std::pow((s + 0.055f) / 1.055f, 2.4f);
}

}  // namespace relight
