// What the shadow BVH leaves out of a reference's mesh (core/visibility.h traces against it;
// rendering keeps the full mesh).
#pragma once

#include <cstdint>

#include "core/camera.h"
#include "core/mesh.h"

namespace relight {

// Default angle of DropGrazingTriangles (PCL's range-image mesher drops "shadow" edges within
// 12.5 degrees of the view ray; measured in docs/visibility.md).
inline constexpr double kDefaultMinViewAngleDeg = 12.5;

// The shadow mesh of a reference without its "veil" triangles: a triangle is dropped when one of
// its edges makes an angle below `min_view_angle_deg` with the reference camera's ray through the
// edge's midpoint (the edge runs nearly along the line of sight). Such triangles are either skins
// that segmentation let across a depth discontinuity, or surfaces seen so obliquely that one
// pixel step spans many footprints (1 / sin(angle): 4.6 footprints at 12.5 degrees); either way
// other references sample that surface better, and the skins cast false shadows on the surfaces
// behind them (docs/visibility.md, "Accuracy with several references"). For the shadow BVH only:
// rendering keeps the full mesh. Vertices are kept (indices unchanged); triangle_component and
// max_error are carried over. Degenerate edges (zero length) are ignored. `min_view_angle_deg`
// <= 0 returns the mesh unchanged; `dropped` (may be null) receives the count.
ComponentMesh DropGrazingTriangles(const ComponentMesh& mesh, const Camera& camera,
                                   double min_view_angle_deg, int64_t* dropped = nullptr);

}  // namespace relight
