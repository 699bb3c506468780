// Quality-path simplification of a full-resolution component mesh, for the shadow BVH only
// (normals and shading keep full resolution): CGAL's Surface_mesh_simplification edge collapse
// (Lindstrom-Turk cost and placement, placements that flip a triangle normal rejected), with
// every border edge constrained. Component meshes share no vertices, so component borders are
// mesh borders and stay exactly where they were: border vertices never move and border edges
// never collapse, hence the simplified mesh's border edges are the full mesh's border edges (no
// shrinking, no cracks between components). Cost: FIELD-NOTES measured ~1.8 s for 130 k faces and
// ~40 s for 2.1 M faces (one core) — 60-250x a BVH build — so SimplifyGrid (core/simplify.h) is
// the default and this path is opt-in (docs/preprocessing.md).
//
// CGAL lives only in simplify_cgal.cpp (its own library, relight_cgal: CGAL adds -frounding-math).
#pragma once

#include "core/mesh.h"
#include "core/status.h"

namespace relight {

// Simplifies `full` (any ComponentMesh: vertex indices need not be pixel indices, unused vertices
// are ignored) to about keep_ratio x its triangle count, in [0, 1]; fewer triangles cannot be
// reached once only border-pinned triangles remain, so the count may stay above the target
// (keep_ratio 0 collapses as far as the constraints allow). keep_ratio >= 1 keeps every triangle.
//
// The result has compact vertices (only those used, same origin as `full`), the input's winding
// (a collapse never flips a triangle's normal), each triangle's component label, and max_error =
// the largest distance (scene units) of a used full-resolution vertex to the simplified triangles
// of its own component, measured with an AABB tree in double on the float coordinates. Triangles
// of zero area are left out of that measurement, so it is an upper bound on the true distance; 0
// when nothing collapsed.
//
// Errors (InvalidArgument, naming the triangle / vertex / edge): keep_ratio NaN or < 0, a vertex
// index out of range or repeated within a triangle, triangle_component of the wrong size, a
// non-finite vertex, a non-manifold edge (more than two triangles) or two triangles that traverse
// a shared edge in the same direction. Vertices where separate fans of triangles touch
// (non-manifold vertices) are accepted: each fan gets its own copy of the vertex (a border vertex,
// so it stays put), merged again in the result. Empty input gives an empty mesh.
StatusOr<ComponentMesh> SimplifyCgal(const ComponentMesh& full, double keep_ratio);

// The measurement behind SimplifyCgal's max_error, for any simplified mesh (e.g. SimplifyGrid's,
// whose own max_error is a ray-distance bound): the largest distance of a vertex used by `full`'s
// triangles to the triangles of `simplified` with the same component label (AABB tree, double,
// zero-area triangles left out: an upper bound). 0 for two empty meshes. InvalidArgument when
// the origins differ, an index is out of range, a vertex is not finite, or a label of `full` has
// no triangle in `simplified`.
StatusOr<double> MaxDistanceToSimplified(const ComponentMesh& full,
                                         const ComponentMesh& simplified);

}  // namespace relight
