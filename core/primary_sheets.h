// Primary sheets: the triangles of the references' full-resolution meshes that the ray cast's
// BVH needs (core/raycast.h) to find every first hit.
//
// Why: references seen from nearby cameras mesh the same surfaces, so four references put up to
// four coincident sheets under a pixel, and a primary ray pays for traversing all of them
// (teapot 512², 4 references: Embree 2.8x the time of one sheet, docs/views.md). The ray cast
// takes only the hit point X from Embree: its gathering reprojects X into every source anyway,
// and nothing in it depends on which coincident sheet was hit. One sheet per surface suffices.
// The shadow BVH keeps every sheet (more references, better shadows: the paper's §5).
//
// Rule, references in order 0, 1, ...: every triangle of reference 0 is kept; a triangle of
// reference j is left out when some earlier reference i already holds that surface:
//   - each of its three vertices X projects into i in front of C_i, and the depth of i
//     interpolated at the projection (bilinear disparity, all four corners foreground) agrees
//     with X's depth z_i within `depth_tolerance` footprints of i (z_i / f_i): |1 / delta - z_i|
//     <= tol z_i / f_i. A footprint, not a relative depth: a surface behind an occluding rim a
//     few footprints in front of it (the teapot's body behind its lid, seen from i) must not
//     count as held by the rim;
//   - i sees the surface there at least `min_cos` frontally (the corners' normals against the
//     ray to C_i): an edge-on sheet of i may be a skirt across a depth step, never a cover;
//   - every quad of i in the bounding box of the three projections, grown by one quad on each
//     side, is a full quad (both triangles) whose triangles i kept, and that box is at most
//     `max_span` quads wide and high (a triangle that i sees stretched is kept). The margin
//     makes i's kept surface reach at least one pixel of i beyond the left-out triangle, so no
//     crack opens between the sheets of two references.
// Conservative: a triangle that fails any test is kept (at worst a coincident sheet stays).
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
  double depth_tolerance = 0.2;  // footprints of the covering reference
  double min_cos = 0.3;          // i covers only where it sees the surface this frontally
  int max_span = 8;              // quads of i, per axis, incl. the margin
};

struct PrimarySheets {
  // Per source: the indices of the triangles kept, ascending.
  std::vector<std::vector<uint32_t>> triangles;
  size_t kept = 0, left_out = 0;
};

// The triangles each source contributes to the primary BVH. Sources whose mesh is not a
// full-resolution mesh of its reference (vertex count != pixel count), or without normals of the
// reference's size, keep every triangle and cover nothing.
PrimarySheets SelectPrimarySheets(std::span<const SheetSource> sources,
                                  const PrimarySheetOptions& options = {});

}  // namespace relight
