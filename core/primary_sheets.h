// Primary sheets: the triangles of the references' full-resolution meshes that the ray cast's
// BVH needs (core/raycast.h) to find every first hit, and the quads the forward warp needs.
//
// Why: references seen from nearby cameras mesh the same surfaces, so four references put up to
// four coincident sheets under a pixel, and a primary ray pays for traversing all of them
// (teapot 512², 4 references: Embree 2.8x the time of one sheet, docs/views.md). The ray cast
// takes only the hit point X from Embree: its gathering reprojects X into every source anyway,
// and nothing in it depends on which coincident sheet was hit. One sheet per surface suffices.
// The shadow BVH keeps every sheet (more references, better shadows: the paper's §5).
// The forward warp uses the same selection (covered_quads): a reference's full quads that an
// earlier reference holds are not splatted (RenderOptions::skip_covered_quads), so most of a
// surface is splatted by one reference instead of every one that sees it (creases, curved
// parts, silhouettes and coarser covers keep their duplicates; the warping equation still runs
// for every pixel); the blend then has fewer candidates there.
//
// Rule, references in order 0, 1, ...: every triangle of reference 0 is kept; a triangle of
// reference j is left out when some earlier reference i already holds that surface:
//   - each of its three vertices X projects into i in front of C_i, and the depth of i
//     interpolated at the projection (bilinear disparity, all four corners foreground) agrees
//     with X's depth z_i within `depth_tolerance` footprints of i (z_i / f_i): |1 / delta - z_i|
//     <= tol z_i / f_i. A footprint, not a relative depth: a surface behind an occluding rim a
//     few footprints in front of it (the teapot's body behind its lid, seen from i) must not
//     count as held by the rim. Small enough that at creases and on curved surfaces, where the
//     references' chords cut the true surface differently, most sheets stay (there the closest
//     hit of several picks the chord nearest a convex surface; maze 512², 4 references: 0.5
//     footprints cost 0.15 dB, 0.2 nothing measurable, docs/views.md);
//   - i samples the surface at least as finely as j, within `max_footprint_ratio` (z_i / f_i
//     <= ratio z_j / f_j): a distant overview listed first does not replace a close-up's mesh;
//   - i sees the surface there at least `min_cos` frontally (the normal of the pixel of i
//     nearest the projection against the ray to C_i): an edge-on sheet of i may be a skirt
//     across a depth step, never a cover;
//   - every quad of i in the bounding box of the three projections, grown by `margin` quads on
//     each side, is a full quad (both triangles) whose triangles i kept, and the projections'
//     box is at most `max_projected_span` quads wide and high (a triangle that i sees stretched
//     is kept). Why the margin: a ray through where the left-out triangle was meets i's sheet
//     up to depth_tolerance footprints behind it, so it must still be over i's kept surface after
//     travelling that far: with a margin of m pixels of i, rays down to atan(tol / m) from the
//     surface (5.7 degrees for 0.2 and 2) cannot pass beside i's sheet where it ends.
// Conservative: a triangle that fails any test is kept (at worst a coincident sheet stays).
// Sides: a zero-thickness sheet that j sees from the other side than i (the teapot's walls) is
// left out too where it coincides with i's. Primary rays hit either side alike (Embree is built
// without back-face culling) and the ray cast gathers each side from the sources' own normals.
// The forward warp has no side logic: from j's side it then shows i's samples, shaded for i's
// side; with every quad it blended both sides, which measured worse (teapot 512², 4 references,
// far view: keeping the other side's quads cost 0.29 dB against leaving them out; docs/views.md,
// forward warp round 6). With back-face culling on, the forward warp leaves nothing out (i's
// samples would be culled there and j's skipped: a hole).
#pragma once

#include <opencv2/core.hpp>
#include <span>
#include <vector>

#include "core/mesh.h"
#include "core/reference.h"

namespace relight {

struct SheetSource {
  const ReferenceImage* ref = nullptr;
  const ComponentMesh* mesh = nullptr;  // full resolution: vertex index = pixel index
  const cv::Mat3f* normals = nullptr;   // unit normals facing the reference's camera
};

struct PrimarySheetOptions {
  double depth_tolerance = 0.2;      // footprints of the covering reference
  double max_footprint_ratio = 2.0;  // i's footprint over j's, at each vertex
  double min_cos = 0.3;              // i covers only where it sees the surface this frontally
  int margin = 2;                    // quads of i around the projections' box
  int max_projected_span = 6;        // quads of i, per axis, of the projections' box
};

struct PrimarySheets {
  // Per source: the indices of the triangles kept, ascending.
  std::vector<std::vector<uint32_t>> triangles;
  // Per source, per quad (index v * W + u of its top-left pixel; W * H entries): 1 where the
  // quad had two triangles and both were left out (the forward warp's ViewSource::covered_quads);
  // empty for a source that is not usable (header of SelectPrimarySheets).
  std::vector<std::vector<uint8_t>> covered_quads;
  size_t kept = 0, left_out = 0;
};

// The triangles each source contributes to the primary BVH. Sources whose mesh is not a
// full-resolution mesh of its reference (vertex count != pixel count), or without normals of the
// reference's size, keep every triangle and cover nothing.
PrimarySheets SelectPrimarySheets(std::span<const SheetSource> sources,
                                  const PrimarySheetOptions& options = {});

}  // namespace relight
