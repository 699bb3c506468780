// Forward warping of reference images to a desired camera (McMillan's 3D warp, the paper's §3 and
// Algorithm 1 step "warp the reference images to the desired view"), multi-reference compositing,
// hole filling, and per-pixel reshading with each pixel's own position, normal, albedo and
// visibility (§4.4), optionally from the §4.5 cache of the view-independent shading.
//
// Pass 1, per reference ("layer"): the warping equation, McMillan's occlusion-compatible order,
// the splat footprint (point splats and the quads of each connected component), covered quads and
// back-face culling: core/splat.h. The source whose centre is nearest the desired centre leaves
// no covered quad out (RenderOptions::skip_covered_quads; its samples dominate the blend there).
// A back face can win the depth test where no front-facing sample landed (silhouettes, cracks):
// culling then trades that coverage for a hole (docs/views.md).
//
// Pass 2, compositing of layers: per desired pixel, the nearest depth z_min over the layers;
// candidates within z <= z_min * (1 + kBlendDepthTolerance) are blended with weights
//   w = 1 / ((chord(theta) + kBlendAngle0) * d),
// theta = angle at the surface point between the rays to the desired and the reference centres,
// measured by its chord 2 sin(theta / 2) (= theta to 1 % below 28 degrees; no acos),
// d = distance from the reference centre to the point (a nearer reference samples the surface
// more finely), as RVS/TMIV weigh by ray angle and distance. When a reference's centre coincides
// with the desired centre (CentresCoincide, core/camera.h), its candidates alone are used,
// so a desired camera equal to a reference reproduces it exactly. The frame's source_* name the
// highest-weight candidate. The view-independent shading (ambient + diffuse, cached or not) is
// blended; the view-dependent specular is evaluated once, at the highest-weight candidate.
//
// Execution: pass 1 runs TBB tasks per reference and band of desired rows (SplatReference, each
// reference into its own layer; RenderOptions::splat_bands, frames bit-identical for any banding).
// Pass 2 composites and shades blocks of desired rows in parallel and writes every output pixel
// once (background included) into planes recycled from the previous frame (AcquireFrame).
// Holes: core/frame.h (FillHoles).
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <span>
#include <vector>

#include "core/camera.h"
#include "core/frame.h"
#include "core/lights.h"
#include "core/shade.h"
#include "core/splat.h"
#include "core/view_source.h"
#include "core/view_workspace.h"

namespace relight {

// Blend weight constant (see the header comment); the depth window is kBlendDepthTolerance.
inline constexpr double kBlendAngle0 = 0.5 * 3.14159265358979323846 / 180.0;  // 0.5 degree, rad

// The forward-warped, composited and shaded frame. Sources that fail validation are an error.
StatusOr<Frame> RenderForwardWarp(const Camera& desired, std::span<const ViewSource> sources,
                                  std::span<const Light> lights, const MaterialTable& materials,
                                  const RenderOptions& options);
// The same with caller-owned per-frame buffers (null: borrowed from the pool).
StatusOr<Frame> RenderForwardWarp(const Camera& desired, std::span<const ViewSource> sources,
                                  std::span<const Light> lights, const MaterialTable& materials,
                                  const RenderOptions& options, ViewWorkspace* workspace);

}  // namespace relight
