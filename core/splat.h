// Pass 1 of the forward warp (core/warp.h): one reference warped to the desired camera and
// splatted into its own layer, a depth and a reference pixel per desired pixel.
//
// Warping equation (ARCHITECTURE.md §3), reference 1 -> desired view 2, x1 = [u, v, 1]^T:
//   y = delta1(x1) * P2^-1 (C1 - C2) + P2^-1 P1 x1,   x2 = y / y3,   z2 = y3 / delta1.
// Evaluated in double per pixel. Guards:
//   - delta1 = 0 (points at infinity): no surface to splat, so they are skipped here; where a
//     reference captured an environment, the frame's background shows them afterwards, warped by
//     rotation only (x2 ~ P2^-1 P1 x1, by inverse mapping: core/environment.h).
//   - y3 <= kMinY3 * |y| (behind the desired camera, or on its focal plane, x2 undefined): dropped.
//   - non-finite x2 or |x2| beyond +-2^24 pixels (far outside the image): dropped.
//
// Order: pixels are visited in McMillan's occlusion-compatible order: the epipole
// e = P1^-1 (C2 - C1) splits image 1 into up to four sheets; each sheet is visited from the image
// border toward the epipole when e3 > 0 and from the epipole toward the border when e3 < 0
// (e3 = 0: a sweep along (e1, e2)). Points that land on the same desired pixel then arrive far to
// near, so a later write wins unless it is clearly behind the stored one (depth > stored *
// (1 + kBlendDepthTolerance)): the order resolves near-equal depths, the depth test guards the
// quads (below), whose interiors the order does not strictly cover.
//
// Splat footprint: every foreground pixel is a point splat on its nearest desired pixel (it fills
// an empty pixel or covers a surface farther by more than the tolerance, and otherwise yields to
// quads, whose depth is exact at the pixel centre; isolated pixels need it), and every pixel quad
// whose edges lie inside one connected component (Segmentation connect_right / connect_down;
// without a segmentation, a relative disparity step <= kFallbackConnectStep) is rasterised in the
// desired view as two triangles (top-left/bottom-right split), as MPEG's RVS does. So a magnified
// surface has no cracks while depth discontinuities stay open. Except (SplatOptions::skip_covered):
// an anchor pixel whose quad an earlier source holds (ViewSource::covered_quads) splats neither
// its point nor its quad. Each covered desired pixel takes the corner of its triangle nearest to it
// in the desired image as its source pixel (no interpolation of reference data: the shading is the
// source pixel's, as the paper), and its depth from the triangle's linearly interpolated disparity
// (exact for a plane).
//
// Back-face culling (SplatOptions::cull_back_faces): a warped reference pixel whose unit normal n
// satisfies n . (C2 - X) <= -tau |C2 - X| (tau = kBackFaceCullSin, so grazing surfaces are kept)
// is not point-splatted, and a quad is not rasterised when all its corners are culled (or
// dropped). Not culled: pixels of unknown (zero) or non-finite normal, pixels whose normal faces
// away from their own reference centre (n . (C1 - X) <= 0: an open sheet seen from behind, or an
// unreliable normal), and every pixel of a reference whose centre coincides with the desired one
// (the identity warp stays exact). The warping equation still runs for culled pixels (a live quad
// needs its culled corners).
//
// Execution: the reference's rows are warped as the sheets reach them (two rows of warped points
// at a time), so no warped coordinates go through memory; a layer belongs to one source, so
// sources splat in parallel without synchronisation. One source may also be splatted by several
// tasks at once, each owning a band of desired rows (SplatOptions::row_begin / row_end): every
// task visits the reference in the same occlusion-compatible order and writes only the pixels
// of its band, so each desired pixel sees exactly the writes, in exactly the order, of a single
// task over the whole image (the layer is bit-identical). The warping equation runs in every
// band's task (it is a small part of the work); reference rows whose warped points all land
// outside the band are skipped after it. SplatBands places the bands' boundaries so that they
// share the source's splatted pixels about evenly, and estimates each band's cost, by which the
// caller orders its tasks.
#pragma once

#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "core/camera.h"
#include "core/view_source.h"
#include "core/view_workspace.h"

namespace relight {

// Relative depth window: a later write within it wins; the compositing blends within it too.
inline constexpr double kBlendDepthTolerance = 0.01;
inline constexpr double kMinY3 = 1e-9;  // y3 / |y| below this: dropped
// Back-face culling margin tau = sin(5 degrees): a surface is culled only when the desired centre
// lies more than 5 degrees behind its tangent plane, so grazing surfaces are kept.
inline constexpr double kBackFaceCullSin = 0.08715574274765817;

// The occlusion-compatible visiting order of reference pixels for a warp from `reference` to
// `desired`: a list of sheets; each sheet visits rows row_begin, row_begin + row_step, ... (until
// row_end, exclusive) and in each row the columns col_begin, col_begin + col_step, ... (until
// col_end). Together the sheets visit every pixel exactly once.
struct WarpSheet {
  int row_begin, row_end, row_step;
  int col_begin, col_end, col_step;
};
std::vector<WarpSheet> OcclusionCompatibleOrder(const Camera& reference, const Camera& desired);

// How one source is splatted (decided per source by the caller, RenderOptions).
struct SplatOptions {
  bool quads = true;             // false: point splats only (RenderOptions::quad_splats)
  bool cull_back_faces = false;  // RenderOptions::cull_back_faces (header comment)
  // The source's ViewSource::covered_quads are left out (RenderOptions::skip_covered_quads, for a
  // source that is not the nearest to the desired centre).
  bool skip_covered = false;
  // The band of desired rows [row_begin, row_end) this call clears and writes (clamped to the
  // image); the default is the whole image. Bands of one layer must not overlap.
  int row_begin = 0;
  int row_end = std::numeric_limits<int>::max();
};

// Warps `source` to `desired` and splats it into the rows [options.row_begin, options.row_end)
// of `layer` (desired width x height samples, row-major), which it clears to {+inf, -1} (nothing
// landed) first; other rows are neither read nor written, so tasks with disjoint bands may share
// a layer. rows and culled are scratch (two warped reference rows and their back-face flags), one
// pair per concurrent call, kept by the caller across frames.
void SplatReference(const Camera& desired, const ViewSource& source, const SplatOptions& options,
                    std::vector<ViewWorkspace::WarpedPoint>& rows, std::vector<uint8_t>& culled,
                    std::span<ViewWorkspace::LayerSample> layer);

// One band of desired rows [row_begin, row_end) of a source and the estimated cost of splatting
// it, in splatted reference pixels: each splatted pixel (its point and quad) counts 1, and every
// reference foreground pixel counts kSplatWarpCost in every band (the warping equation, and the
// anchor loop that passes a covered quad by). Measured on the teapot at 512^2 (4 references,
// docs/views.md): 13 / 8 / 6.2 / 5.3 ms for 61 k foreground pixels of which 61 / 28 / 20 / 14 k
// splatted fit 0.06 ms per thousand foreground and 0.15 per thousand splatted.
inline constexpr double kSplatWarpCost = 0.4;
struct SplatBand {
  int row_begin, row_end;
  double work;
};

// k <= n_bands bands from row 0 to the desired height (fewer when the image has fewer rows) that
// receive about equal numbers of the source's splatted pixels (with skip_covered, the pixels
// ViewSource::covered_quads leaves out are not splatted), estimated from every 4th pixel of every
// 4th row (a sixteenth of the warping equation). Rows nothing lands on go with the next row that
// receives samples; with no splatted sample at all the bands are of equal height.
std::vector<SplatBand> SplatBands(const Camera& desired, const ViewSource& source,
                                  bool skip_covered, int n_bands);

}  // namespace relight
