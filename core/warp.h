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
// Holes: the validity mask marks pixels where a reference pixel landed. Invalid pixels inside the
// morphological closing of the valid mask with a (2 r + 1)^2 square, r = RenderOptions.hole_radius,
// are holes; the rest is background. Holes are filled per RenderOptions.hole_fill: background
// colour, the colour of the nearest valid pixel (L2 distance transform), or cv::inpaint (Telea,
// radius r) per channel. Filled pixels keep valid = 0, source_reference = -1, depth = +inf.
#pragma once

#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <span>
#include <vector>

#include "core/camera.h"
#include "core/lights.h"
#include "core/mesh.h"
#include "core/reference.h"
#include "core/scene.h"
#include "core/segment.h"
#include "core/shade.h"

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
};

// Compositing and guard constants (see the header comment).
inline constexpr double kBlendDepthTolerance = 0.01;  // relative depth window for blending
inline constexpr double kBlendAngle0 = 0.5 * 3.14159265358979323846 / 180.0;  // 0.5 degree, rad
inline constexpr double kMinY3 = 1e-9;                // y3 / |y| below this: dropped
inline constexpr float kFallbackConnectStep = 0.05f;  // |d_a - d_b| <= step * max(d_a, d_b)
// Back-face culling margin tau = sin(5 degrees): a surface is culled only when the desired centre
// lies more than 5 degrees behind its tangent plane, so grazing surfaces are kept.
inline constexpr double kBackFaceCullSin = 0.08715574274765817;

// Checks that the planes of a source have the reference's size and that the reference is usable.
// INVALID_ARGUMENT naming the source index and plane.
Status ValidateViewSource(const ViewSource& source, size_t index, size_t num_lights);

// Ambient + diffuse with shadows for every reference pixel (the §4.5 cache, the paper's idea 2):
// recompute after a light change; zero for background pixels. Parallel over rows (TBB).
cv::Mat3f ComputeViewIndependentShading(const ViewSource& source, std::span<const Light> lights,
                                        const MaterialTable& materials);

// The surface point and material of one reference pixel (pixel index v * W + u, foreground).
SurfacePoint SourceSurfacePoint(const ViewSource& source, int pixel);
const Material& SourceMaterial(const ViewSource& source, const MaterialTable& materials, int pixel);
// Visibility of one reference pixel to each light, into `out` (resized to lights).
void SourceVisibility(const ViewSource& source, int pixel, size_t num_lights,
                      std::vector<float>& out);

// Per-frame buffers of the forward warp and the ray cast, reused across frames so that a frame
// allocates (and page-faults) nothing. A workspace serves one render at a time; its contents
// between renders are unspecified. Renders given no workspace borrow one from a process-wide pool
// that keeps at most kWorkspacePoolSize idle workspaces (thread-safe).
struct ViewWorkspace {
  // One source's sample at one desired pixel.
  struct LayerSample {
    float depth;     // z in the desired view; +inf: nothing landed
    int32_t source;  // reference pixel index, -1: nothing landed
  };
  // A reference pixel after the warping equation.
  struct WarpedPoint {
    float x, y;   // desired image position (pixels)
    float delta;  // disparity in the desired view, 1 / z2; 0: dropped (x, y, z unspecified)
    float z;      // float(1.0 / double(delta)): the point splat's depth
  };
  // Per source: its layer (per desired pixel, row-major) and the two warped reference rows the
  // splat reads at a time (row v in rows[(v & 1) * W ...]).
  std::vector<std::vector<LayerSample>> layers;
  std::vector<std::vector<WarpedPoint>> warped_rows;
  std::vector<std::vector<uint8_t>> culled_rows;  // per source: back-face flags of those rows
  // The last output planes handed out; reused by the next render when the caller has released
  // every plane (cv::Mat reference count 1), else replaced by fresh ones.
  Frame recycled;
  std::vector<uint64_t> splat_keys;  // SplatBorderPixels
  cv::Mat1f splat_limit;             // the ray cast's depth limit for SplatBorderPixels
};
inline constexpr size_t kWorkspacePoolSize = 4;

// The caller's workspace when given, else one borrowed from the pool for the lease's lifetime.
class WorkspaceLease {
 public:
  explicit WorkspaceLease(ViewWorkspace* given);
  ~WorkspaceLease();
  WorkspaceLease(const WorkspaceLease&) = delete;
  WorkspaceLease& operator=(const WorkspaceLease&) = delete;
  ViewWorkspace& get() { return given_ != nullptr ? *given_ : *owned_; }

 private:
  ViewWorkspace* given_;
  std::unique_ptr<ViewWorkspace> owned_;
};

// A frame of the desired camera's size with nothing in it: background colour, valid 0, depth
// +inf, sources -1.
Frame MakeEmptyFrame(const Camera& desired, const RenderOptions& options);
// A frame of the desired camera's size whose planes have unspecified contents (the caller writes
// every pixel): ws.recycled's planes when the previous frame's owner has released them all, else
// fresh ones (then remembered in ws.recycled).
Frame AcquireFrame(const Camera& desired, ViewWorkspace& ws);

// Square splats of the sources' border pixels (foreground pixels with a 4-neighbour that is
// outside the image, background, or not connected in the segmentation; without a segmentation,
// kFallbackConnectStep decides): a border pixel (u, v) covers each desired pixel whose centre's
// ray meets the pixel's tangent plane (its normal; unknown: facing the reference) at a point
// that the reference sees within [u - half, u + half] x [v - half, v + half] (+1e-3 for rounding;
// half = 0.5 is the pixel's square), where the splat's depth z satisfies
// z (1 + kBlendDepthTolerance) < depth_limit (+inf: anything may land). Candidates lie within
// 8 desired pixels of the splat's centre. The nearest splat wins per pixel (ties: lower source,
// then lower pixel index). Keys live in ws.splat_keys.
struct BorderSplats {
  const std::vector<uint64_t>* keys = nullptr;
  std::vector<uint64_t> offsets;  // offsets[j]: first global pixel index of source j
  // The winning splat of desired pixel `index`: false when none landed there.
  bool At(size_t index, int& source, int& pixel, float& z) const;
};
BorderSplats SplatBorderPixels(const Camera& desired, std::span<const ViewSource> sources,
                               const cv::Mat1f& depth_limit, double half, ViewWorkspace& ws);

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

// Fills holes of `frame.rgb` in place per options (see the header comment); uses frame.valid.
void FillHoles(Frame& frame, const RenderOptions& options);

}  // namespace relight
