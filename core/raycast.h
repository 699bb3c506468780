// Ray-cast view mode: primary rays from the desired camera into the full-resolution component
// meshes of every reference (one SceneBvh, mesh_id = source index, vertex index = pixel index),
// with barycentric interpolation of the hit triangle's reference data. No holes inside surfaces
// and exact occlusion between references, at the price of one primary ray per pixel. The BVH may
// hold one sheet per surface instead of every reference's (core/primary_sheets.h; the server
// builds it so): of the hit triangle only X, the skirt test's cos against its own reference and
// the sign of its plane (sources behind it) are used below, and the gathering is the same
// whichever coincident sheet a ray hits.
//
// Per desired pixel (u, v): ray origin C (the desired centre, in the BVH's local frame), direction
// P x (camera-z 1), so the hit distance t is the depth z in the desired camera. Rays are traced
// in 4 x 4 tiles (packets of 16, coherent), tile rows in parallel (TBB).
// At a hit on triangle (i0, i1, i2) of source i with Embree barycentrics (b1, b2), b0 = 1 - b1 -
// b2, the surface point X = C + t P x (exact on the mesh) gathers the data of every source that
// sees it, weighted by sampling quality (as MPEG's RVS/TMIV weigh by triangle quality):
//   - every source j, the hit source i included: X projected into j, bilinear weights of the
//     four surrounding pixels; a corner counts when its depth agrees with X's depth in j within
//     kRayCastLooseDepth (relative) and it lies in the component of the anchor (the counting
//     corner of largest weight); weights are renormalised over counting corners; j sees X only
//     when the interpolated disparity agrees within kRayCastDepthTolerance (relative:
//     |delta z_j - 1|). Source i always sees X: where its reprojection rejects X, the
//     b-weighted sums of its triangle's three pixels are used.
//   - sides: a zero-thickness sheet seen from both sides has opposite normals in references on
//     opposite sides (each reference's normals face its camera, as the truth's face each viewer),
//     and each side's data (normal, visibility, cache) describe that side only. When any
//     candidate's interpolated normal faces the desired eye (n . (eye - X) > 0), candidates whose
//     normal faces away are left out, the hit source's included; otherwise all are kept.
//   - back sides: when no candidate faces the eye and the blended normal faces away by more
//     than kRayCastBackSideCos (cos against the ray to the eye), the eye sees the back of an open
//     sheet that no reference saw from this side (the inside of the teapot's body through its
//     opening): the references' normal, visibility and cache describe the other side. (Near the
//     outline of a closed surface the interpolated normal may face slightly away: not flipped.) It
//     is shaded afresh (cache or not) with the blended normal flipped to face the eye (as the
//     truth's normals face each viewer; lights behind it then add nothing, by Lambert's cosine),
//     visibility 1 for every light (unknown for this side), and the albedo and material of the
//     highest-weight source's anchor corner.
//   - quality q_j = f_j cos(theta_j) / r_j, reference pixels per unit length along the surface in
//     j's most stretched direction (theta_j between the surface normal n, the normalised plain
//     sum of the candidates' normals or else the hit triangle's geometric normal, facing the eye,
//     and the ray to C_j; r_j the range); weight w_j = (q_j / q_max)^kRayCastQualityExponent
//     (q_max the best quality of any source, seen or not); candidates with w_j <=
//     kRayCastMinWeight are left out unless none is above it (a point seen only edge-on: then
//     all candidates count equally).
// Why: where several references' meshes sample one surface they coincide within float and
// approximation error, so which one the closest hit picks is arbitrary (it flips with float
// rounding, e.g. when the whole scene is scaled). Nothing above depends on that choice (only on
// X): the hit source is sampled like the others and the quality normal is not its normal.
// An obliquely seen reference's long triangles interpolate normals and shadows poorly
// (docs/views.md measures it): hence the weights.
//   - blended normal (normalised; zero sum or no normals: ambient only), albedo, visibility;
//     without the cache the blended point is shaded (ShadeViewIndependent); with the cache the
//     blended cached values are used (Gouraud; differs slightly, measured in docs/views.md);
//     specular (when any material has it) at the blended point; material and source_pixel:
//     the highest-weight source's anchor corner.
// Skirts: an edge-on triangle of the hit source (|cos| of its geometric normal against the ray to
// its own centre below kRayCastGrazingCos) that no other source confirms is most likely a sheet
// across a depth step that the segmentation kept; the ray is retraced from just behind it
// (tnear = t (1 + kRayCastRetraceStep), up to kRayCastMaxRetraces rounds; a ray that then misses
// keeps its first hit).
// Misses: a ray exactly through a mesh vertex can slip between its triangles (float edge tests);
// each missed ray within kRayCastMissReach columns of a usable hit of its tile row (4 rows) is
// retraced once kRayCastMissJitter pixels off the centre (misses far from every hit are
// background: not retraced).
// Silhouettes: a pixel centre just outside a component's outer border (where the true surface
// still is, up to one reference pixel) misses the mesh; so does every border pixel centre when
// the desired camera equals a reference's. A missed pixel within kRayCastSilhouetteReach pixels
// of a hit (a (2 reach + 1)^2 dilation of the valid mask) seeds two points on its ray, at the
// nearest and farthest depth of the hits around it; in every source, the 3 x 3 pixels nearest to
// each seed's projection that are border pixels (foreground with a 4-neighbour outside the
// image, in the background, or not connected in the segmentation; without one, a relative
// disparity step > kFallbackConnectStep) are candidates. A candidate holds when the ray meets
// its square splat (its tangent plane: its normal, else facing its reference; the point seen by
// the reference within +-kRayCastSplatHalfSize (+1e-3) of the pixel) at depth t > 0, and the
// references' samples put the outline beyond that point: every source votes with the 3 x 3
// pixels nearest to it, a pixel on the tangent plane (kRayCastLooseDepth) being a foreground
// sample, a background pixel or one whose surface lies beyond its ray's crossing of the plane
// being free space at the crossing, one in front saying nothing; the nearest foreground sample
// must lie within kRayCastOutlineBias times the distance of the nearest free-space crossing (3D).
// The nearest candidate that holds (smallest t; within 1e-3 relative the lower source, then
// pixel index, as coincident sheets' order flips with rounding) shades the pixel from that
// reference pixel alone, depth t. Seeds come from the hits only, never from pixels the fallback
// filled (no dependence on row or thread order). Why: the meshes stop up to a reference pixel short
// of the outline, and each reference's splats alone, OR-ed over several references, put it beyond
// the truth nearly everywhere (the outline is known only between the farthest foreground sample and
// the nearest free-space sample of any reference); the bias < 1 because a limb curves away from the
// tangent plane the square assumes (docs/views.md measures it). Misses left keep the background; an
// isolated reference pixel (no hit within the reach) is not drawn.
#pragma once

#include <span>

#include "core/bvh.h"
#include "core/warp.h"

namespace relight {

inline constexpr double kRayCastLooseDepth = 0.05;      // corner depth agreement, relative
inline constexpr double kRayCastDepthTolerance = 0.01;  // interpolated depth agreement
inline constexpr double kRayCastQualityExponent = 2.0;  // sharpness of the weights (measured)
inline constexpr double kRayCastMinWeight = 1e-3;       // at or below: the source is left out
inline constexpr double kRayCastGrazingCos = 0.2;       // own |cos| below: possible skirt
inline constexpr double kRayCastBehindCos = 0.05;       // behind the hit plane: not sampled
inline constexpr double kRayCastBackSideCos = 0.2;      // back side: blend faces away by more
inline constexpr double kRayCastSplatHalfSize = 0.5;    // silhouette splat square, ref. pixels
inline constexpr double kRayCastOutlineBias = 0.4;      // d_fg <= bias d_bg (measured)
inline constexpr int kRayCastSilhouetteReach = 2;       // pixels: misses this near a hit
inline constexpr double kRayCastMissJitter = 1e-3;      // pixels: retrace offset of missed rays
inline constexpr int kRayCastMissReach = 2;             // columns: misses near a hit retraced
inline constexpr int kRayCastMaxRetraces = 3;           // rounds of looking behind skirts
inline constexpr float kRayCastRetraceStep = 1e-4f;     // relative tnear step behind a hit

// `bvh` holds sources[i].mesh as its mesh i (every source must have a full-resolution mesh).
// INVALID_ARGUMENT when a source is invalid, has no mesh, or the BVH's mesh count differs.
StatusOr<Frame> RenderRayCast(const Camera& desired, const SceneBvh& bvh,
                              std::span<const ViewSource> sources, std::span<const Light> lights,
                              const MaterialTable& materials, const RenderOptions& options);
// The same signature as RenderForwardWarp's workspace overload; the ray cast keeps no buffers in
// a ViewWorkspace, so `workspace` is not used.
StatusOr<Frame> RenderRayCast(const Camera& desired, const SceneBvh& bvh,
                              std::span<const ViewSource> sources, std::span<const Light> lights,
                              const MaterialTable& materials, const RenderOptions& options,
                              ViewWorkspace* workspace);

}  // namespace relight
