// The paper's shadow method as a baseline (Oliveira & Bishop 1998 §4.4 use shadow maps): the same
// component meshes rasterised on the CPU into a depth map seen from the light, then a depth
// comparison with a bias per reference pixel. Compared with core/visibility (shadow rays) on the
// same inputs by bench/visibility_bench.cpp.
//
// Point, spot and area lights: a cube map of six 90-degree perspective faces at the light's
// position (area lights: their centre, so the shadow is hard; the baseline has no soft shadows).
// Directional lights: one orthographic face covering the meshes' bounds.
// Depth stored per texel: the distance along the face's axis (perspective z, or orthographic
// depth), the nearest of every triangle covering the texel centre (half-space rasteriser,
// perspective-correct 1/z interpolation, near-plane clipping).
// Lookup: lit when depth(p) - bias <= map depth, bias = bias_world + bias_texels * texel(z) * (1 +
// min(tan(theta), 10)), texel(z) the world size of one texel at depth z, theta the angle between
// the normal and the light direction (slope-scaled bias).
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <span>
#include <vector>

#include "core/light_update.h"
#include "core/lights.h"
#include "core/mesh.h"
#include "core/status.h"
#include "core/visibility.h"

namespace relight {

struct ShadowMapOptions {
  int resolution = 1024;     // texels per face side, 16 .. 8192
  double bias_world = 0.0;   // constant bias, scene units
  double bias_texels = 1.5;  // bias in texel footprints (scaled by the slope term)
};

class ShadowMap {
 public:
  // Rasterises `meshes` (world position = mesh.origin + vertex) as seen from `light`.
  // INVALID_ARGUMENT for a bad resolution or light.
  static StatusOr<ShadowMap> Build(std::span<const ComponentMesh* const> meshes, const Light& light,
                                   const ShadowMapOptions& options = {});

  // 1 when the light reaches world point p with unit normal n (toward the light side), else 0.
  float Lookup(const Eigen::Vector3d& p, const Eigen::Vector3d& n) const;

  int resolution() const { return options_.resolution; }
  int faces() const { return static_cast<int>(faces_.size()); }
  double build_ms() const { return build_ms_; }

  struct Face {
    Eigen::Matrix3d rotation;  // world -> face axes (rows: right, down, forward)
    bool orthographic = false;
    double half_extent = 1.0;  // orthographic: world half-size of the face
    Eigen::Vector3d eye = Eigen::Vector3d::Zero();
    std::vector<float> depth;  // resolution^2, +inf where nothing
  };

 private:
  ShadowMapOptions options_;
  Light light_;
  std::vector<Face> faces_;
  double build_ms_ = 0;
};

// Visibility of every pixel of input.reference through the shadow map, with the same pixels left
// out as ComputeVisibility (background, facing away, outside a cone, beyond range; V = 0 there).
// stats.rays_traced stays 0 (lookups are counted in pixels_lit_tested).
StatusOr<cv::Mat1f> ShadowMapVisibility(const ShadowMap& map, const VisibilityInput& input,
                                        const Light& light, LightUpdateStats* stats = nullptr);

}  // namespace relight
