#include "core/shading_cache.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <vector>

#include "core/log.h"

namespace relight {

bool CachesIrradiance(const Light& light) { return SampleCount(light) > 1; }

cv::Mat3f UnshadowedIrradianceMap(const ViewSource& s, const Light& light) {
  const int w = s.ref->width(), h = s.ref->height();
  cv::Mat3f out(h, w, cv::Vec3f(0, 0, 0));
  tbb::parallel_for(tbb::blocked_range<int>(0, h, 8), [&](const tbb::blocked_range<int>& rows) {
    for (int v = rows.begin(); v < rows.end(); ++v)
      for (int u = 0; u < w; ++u) {
        if (!s.ref->IsForeground(u, v)) continue;
        const SurfacePoint p = SourceSurfacePoint(s, v * w + u);
        if (p.normal.isZero(0.0f)) continue;  // ambient only: never read
        const Eigen::Vector3f e = UnshadowedIrradiance(light, p);
        out(v, u) = cv::Vec3f(e.x(), e.y(), e.z());
      }
  });
  return out;
}

cv::Mat3f ViewIndependentShadingFromMaps(const ViewSource& s, std::span<const Light> lights,
                                         std::span<const cv::Mat3f* const> irradiance,
                                         const MaterialTable& materials) {
  RELIGHT_CHECK(irradiance.size() == lights.size());
  const int w = s.ref->width(), h = s.ref->height();
  cv::Mat3f out(h, w, cv::Vec3f(0, 0, 0));
  tbb::parallel_for(tbb::blocked_range<int>(0, h, 8), [&](const tbb::blocked_range<int>& rows) {
    std::vector<float> vis;
    std::vector<Eigen::Vector3f> e(lights.size());
    for (int v = rows.begin(); v < rows.end(); ++v)
      for (int u = 0; u < w; ++u) {
        if (!s.ref->IsForeground(u, v)) continue;
        const int pixel = v * w + u;
        const SurfacePoint p = SourceSurfacePoint(s, pixel);
        SourceVisibility(s, pixel, lights.size(), vis);
        for (size_t i = 0; i < lights.size(); ++i) {
          if (vis[i] <= 0.0f) continue;  // not read (the light is left out)
          if (irradiance[i] != nullptr) {
            const cv::Vec3f& m = (*irradiance[i])(v, u);
            e[i] = Eigen::Vector3f(m[0], m[1], m[2]);
          } else {
            e[i] = UnshadowedIrradiance(lights[i], p);
          }
        }
        const Eigen::Vector3f c =
            ShadeViewIndependentFromIrradiance(p, SourceMaterial(s, materials, pixel), e, vis);
        out(v, u) = cv::Vec3f(c.x(), c.y(), c.z());
      }
  });
  return out;
}

cv::Mat3f ComputeViewIndependentShading(const ViewSource& s, std::span<const Light> lights,
                                        const MaterialTable& materials) {
  // No irradiance map: every light's irradiance on the fly (core/shading_cache.h).
  const std::vector<const cv::Mat3f*> no_maps(lights.size(), nullptr);
  return ViewIndependentShadingFromMaps(s, lights, no_maps, materials);
}

}  // namespace relight
