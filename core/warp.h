// Forward warping of reference images to a desired camera (McMillan's 3D warp, the paper's §3 and
// Algorithm 1 step "warp the reference images to the desired view"), multi-reference compositing,
// hole filling, and per-pixel reshading with each pixel's own position, normal, albedo and
// visibility (§4.4), optionally from the §4.5 cache of the view-independent shading.
//
// Warping equation (ARCHITECTURE.md §3), reference 1 -> desired view 2, x1 = [u, v, 1]^T:
//   y = delta1(x1) * P2^-1 (C1 - C2) + P2^-1 P1 x1,   x2 = y / y3,   z2 = y3 / delta1.
// Evaluated in double per pixel. Guards:
//   - delta1 = 0 (background, points at infinity): such pixels would warp by rotation only
//     (x2 ~ P2^-1 P1 x1), but our references' background is empty (no sky), so they are skipped.
//   - y3 <= kMinY3 * |y| (behind the desired camera, or on its focal plane, x2 undefined): dropped.
//   - non-finite x2 or |x2| beyond +-2^24 pixels (far outside the image): dropped.
//
// Per reference ("layer"):
//   - pixels are visited in McMillan's occlusion-compatible order: the epipole e = P1^-1 (C2 - C1)
//     splits image 1 into up to four sheets; each sheet is visited from the image border toward the
//     epipole when e3 > 0 and from the epipole toward the border when e3 < 0 (e3 = 0: a sweep along
//     (e1, e2)). Points that land on the same desired pixel then arrive far to near, so a later
//     write wins unless it is clearly behind the stored one (depth > stored * (1 + tolerance)):
//     the order resolves near-equal depths, the depth test guards the quads (below), whose
//     interiors the order does not strictly cover.
//   - splat footprint: every foreground pixel is a point splat on its nearest desired pixel (it
//     fills an empty pixel or covers a surface farther by more than the tolerance, and otherwise
//     yields to quads, whose depth is exact at the pixel centre; isolated pixels need it), and
//     every pixel quad whose edges lie inside one connected component (Segmentation connect_right /
//     connect_down; without a segmentation, a relative disparity step <= kFallbackConnectStep) is
//     rasterised in the desired view as two triangles (top-left/bottom-right split), as MPEG's RVS
//     does. So a magnified surface has no cracks while depth discontinuities stay open. Except
//     (RenderOptions::skip_covered_quads): an anchor pixel whose quad an earlier source holds
//     (ViewSource::covered_quads) splats neither its point nor its quad; the source whose centre
//     is nearest the desired centre leaves nothing out (its samples dominate the blend there). Each
//     covered desired pixel takes the quad's corner nearest to it in the desired image as its
//     source pixel (no interpolation of reference data: the shading is the source pixel's, as the
//     paper), and its depth from the triangle's linearly interpolated disparity (exact for a
//     plane).
// Back-face culling (RenderOptions::cull_back_faces, off by default): a warped reference pixel
// whose unit normal n satisfies n . (C2 - X) <= -tau |C2 - X| (tau = kBackFaceCullSin, so
// grazing surfaces are kept) is not point-splatted, and a quad is not rasterised when all its
// corners are culled (or dropped). Not culled: pixels of unknown (zero) or non-finite normal,
// pixels whose normal faces away from their own reference centre (n . (C1 - X) <= 0: an open
// sheet seen from behind, or an unreliable normal), and every pixel of a reference whose centre
// coincides with the desired one (the identity warp stays exact). The warping equation still runs
// for culled pixels (a live quad needs its culled corners). A back face can win the depth test
// where no front-facing sample landed (silhouettes, cracks): culling then trades that coverage
// for a hole (docs/views.md).
// Compositing of layers: per desired pixel, the nearest depth z_min over the layers; candidates
// within z <= z_min * (1 + kBlendDepthTolerance) are blended with weights
//   w = 1 / ((theta + kBlendAngle0) * d),
// theta = angle at the surface point between the rays to the desired and the reference centres,
// d = distance from the reference centre to the point (a nearer reference samples the surface
// more finely), as RVS/TMIV weigh by ray angle and distance. When a reference's centre coincides
// with the desired centre (|C_ref - C_des| <= 1e-9 (1 + |C_des|)), its candidates alone are used,
// so a desired camera equal to a reference reproduces it exactly. The frame's source_* name the
// highest-weight candidate. The view-independent shading (ambient + diffuse, cached or not) is
// blended; the view-dependent specular is evaluated once, at the highest-weight candidate.
//
// Execution: pass 1 runs one TBB task per reference: its rows are warped as the sheets reach
// them (two rows of warped points at a time) and splatted into the reference's own layer, so no
// warped coordinates go through memory and layers need no synchronisation. Pass 2 composites and
// shades blocks of desired rows in parallel and writes every output pixel once (background
// included) into planes recycled from the previous frame (AcquireFrame).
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
#include "core/view_source.h"
#include "core/view_workspace.h"

namespace relight {

// Compositing and guard constants (see the header comment).
inline constexpr double kBlendDepthTolerance = 0.01;  // relative depth window for blending
inline constexpr double kBlendAngle0 = 0.5 * 3.14159265358979323846 / 180.0;  // 0.5 degree, rad
inline constexpr double kMinY3 = 1e-9;  // y3 / |y| below this: dropped
// Back-face culling margin tau = sin(5 degrees): a surface is culled only when the desired centre
// lies more than 5 degrees behind its tangent plane, so grazing surfaces are kept.
inline constexpr double kBackFaceCullSin = 0.08715574274765817;

// The forward-warped, composited and shaded frame. Sources that fail validation are an error.
StatusOr<Frame> RenderForwardWarp(const Camera& desired, std::span<const ViewSource> sources,
                                  std::span<const Light> lights, const MaterialTable& materials,
                                  const RenderOptions& options);
// The same with caller-owned per-frame buffers (null: borrowed from the pool).
StatusOr<Frame> RenderForwardWarp(const Camera& desired, std::span<const ViewSource> sources,
                                  std::span<const Light> lights, const MaterialTable& materials,
                                  const RenderOptions& options, ViewWorkspace* workspace);

// The occlusion-compatible visiting order of reference pixels for a warp from `reference` to
// `desired`: a list of sheets; each sheet visits rows row_begin, row_begin + row_step, ... (until
// row_end, exclusive) and in each row the columns col_begin, col_begin + col_step, ... (until
// col_end). Together the sheets visit every pixel exactly once.
struct WarpSheet {
  int row_begin, row_end, row_step;
  int col_begin, col_end, col_step;
};
std::vector<WarpSheet> OcclusionCompatibleOrder(const Camera& reference, const Camera& desired);

}  // namespace relight
