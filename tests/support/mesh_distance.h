// Distances between a full-resolution component mesh and a simplification of it, for the
// simplifier tests: measured independently of the simplifiers (closest points in double).
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/mesh.h"

namespace relight::test_support {

// World position of vertex i of `m` (origin + stored offset, in double).
Eigen::Vector3d WorldVertex(const ComponentMesh& m, uint32_t i);

// Distance from p to the closest point of triangle abc (Ericson, Real-Time Collision Detection
// 5.1.5); degenerate triangles give the distance to their closest edge or corner.
double PointTriangleDistance(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                             const Eigen::Vector3d& b, const Eigen::Vector3d& c);

// Largest distance from a vertex used by `full` to the triangles of `simp` of the same
// component (the component of a triangle using the vertex): the one-sided Hausdorff distance of
// the vertices. Exact: the same minimum as the brute force over all triangles, found with a
// uniform grid per component and shells searched until no closer triangle can exist.
// +inf when a vertex's component has no triangle in `simp`.
double MaxVertexDistance(const ComponentMesh& full, const ComponentMesh& simp);
// The same distance per vertex of `full` (index = vertex index); -1 for a vertex in no triangle.
std::vector<double> VertexDistances(const ComponentMesh& full, const ComponentMesh& simp);

}  // namespace relight::test_support
