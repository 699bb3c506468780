// One reference as the views read it (core/warp.h, core/raycast.h, core/shading_cache.h): its
// planes, its per-light visibility and §4.5 cache, its connectivity and mesh, borrowed for one
// call, and the per-pixel reads every view mode shares.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <opencv2/core.hpp>
#include <span>
#include <vector>

#include "core/mesh.h"
#include "core/reference.h"
#include "core/segment.h"
#include "core/shade.h"
#include "core/status.h"

namespace relight {

// Everything a view needs of one reference. Pointers are borrowed for the call; all planes have
// the reference's size.
struct ViewSource {
  const ReferenceImage* ref = nullptr;
  // World-space unit normals per pixel (0 = unknown: ambient only). Null: ref->normals if present,
  // else unknown everywhere.
  const cv::Mat3f* normals = nullptr;
  // One plane per light, in the order of the lights span, values in [0, 1]. Missing entries (or
  // null) mean fully visible.
  std::vector<const cv::Mat1f*> visibility;
  // §4.5 cache: ComputeViewIndependentShading of this reference for the current lights. May be
  // null; then (or with RenderOptions.use_shading_cache false) frames reshade fully.
  const cv::Mat3f* view_independent = nullptr;
  // Connectivity for the warp's quads (forward warp). Null: kFallbackConnectStep.
  const Segmentation* segmentation = nullptr;
  // Full-resolution mesh (vertex index = pixel index); needed by the ray-cast mode only.
  const ComponentMesh* mesh = nullptr;
  // Forward warp with quad splats: per quad (index v * W + u of its top-left pixel; W * H
  // entries), non-zero where an earlier source of the same sources span holds that surface
  // (PrimarySheets::covered_quads, core/primary_sheets.h). Valid only for exactly the sources it
  // was selected over, in that order: a covering source left out of the span leaves holes.
  // Empty: nothing is covered.
  std::span<const uint8_t> covered_quads;
  // The reference captured an environment: its delta = 0 pixels are points at infinity shown
  // behind every surface (core/environment.h; HasPointsAtInfinity, computed once per reference by
  // the caller). false: they are empty background.
  bool points_at_infinity = false;
};

// Two neighbouring pixels lie on one surface without a segmentation when their disparities
// differ by at most this fraction of the larger: |d_a - d_b| <= step * max(d_a, d_b).
inline constexpr float kFallbackConnectStep = 0.05f;
// The fallback rule itself, for two neighbouring disparities (background 0: never connected).
inline bool FallbackConnected(float a, float b) {
  if (!(a > 0.0f) || !(b > 0.0f)) return false;
  return std::abs(a - b) <= kFallbackConnectStep * std::max(a, b);
}

// Checks that the planes of a source have the reference's size and are continuous (the renderers
// index them as one array; a region of a larger cv::Mat is refused), and that the reference is
// usable. INVALID_ARGUMENT naming the source index and plane.
Status ValidateViewSource(const ViewSource& source, size_t index, size_t num_lights);

// The surface point and material of one reference pixel (pixel index v * W + u, foreground).
SurfacePoint SourceSurfacePoint(const ViewSource& source, int pixel);
const Material& SourceMaterial(const ViewSource& source, const MaterialTable& materials, int pixel);
// Visibility of one reference pixel to each light, into `out` (resized to lights).
void SourceVisibility(const ViewSource& source, int pixel, size_t num_lights,
                      std::vector<float>& out);

}  // namespace relight
