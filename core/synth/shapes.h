// Triangle meshes of simple shapes and the Utah teapot, in double precision, for synthetic scenes
// whose geometry (and so every ground-truth quantity) is known exactly.
//
// Conventions (docs/synthetic-scenes.md):
//  - world axes: right-handed, +z is up; shapes that have a "bottom" are built standing on the
//    plane z = 0 (box, cylinder, teapot) or centred on the origin (sphere, torus);
//  - triangles are wound counter-clockwise seen from outside (outward normal by the right-hand
//    rule); open surfaces (plane) face +z. The ground-truth renderer does not depend on the winding
//    (it orients normals toward the viewer), but closed shapes keep it consistent;
//  - units are scene units (think metres); nothing here assumes a scale.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.h"

namespace relight {

struct TriangleMesh {
  std::vector<Eigen::Vector3d> vertices;
  // Vertex indices, each in [0, vertices.size()).
  std::vector<Eigen::Vector3i> triangles;
  // Which object of a scene this is; copied into the ground truth's object_id channel.
  int object_id = 0;
  size_t num_triangles() const { return triangles.size(); }
};

// ---- Builders ------------------------------------------------------------------------------
// All builders RELIGHT_CHECK their size arguments (> 0, finite) and segment counts (>= 1 or the
// stated minimum): they are called by code with constants, never with request data.

// Rectangle in the plane z = 0 centred on the origin, size_x by size_y, split into
// subdivisions x subdivisions quads (two triangles each). Faces +z.
TriangleMesh MakePlane(double size_x, double size_y, int subdivisions = 1);
// Quad with corners corner, corner + edge_u, corner + edge_u + edge_v, corner + edge_v; faces
// edge_u x edge_v.
TriangleMesh MakeQuad(const Eigen::Vector3d& corner, const Eigen::Vector3d& edge_u,
                      const Eigen::Vector3d& edge_v);
// Axis-aligned box [min, max] (12 triangles, closed). Requires min < max per axis.
TriangleMesh MakeBox(const Eigen::Vector3d& min, const Eigen::Vector3d& max);
// UV sphere centred on the origin, poles on the z axis; slices >= 3 around, stacks >= 2 from pole
// to pole. Pole caps are triangle fans (no degenerate triangles). Closed.
TriangleMesh MakeSphere(double radius, int slices = 32, int stacks = 16);
// Torus centred on the origin around the z axis: major radius R (centre of the tube), minor radius
// r < R; major_segments >= 3, minor_segments >= 3. Closed.
TriangleMesh MakeTorus(double major_radius, double minor_radius, int major_segments = 48,
                       int minor_segments = 16);
// Closed cylinder around the z axis from z = 0 to z = height, with both caps (triangle fans).
TriangleMesh MakeCylinder(double radius, double height, int segments = 32);

// ---- Bezier patches and the Utah teapot ----------------------------------------------------
struct BezierPatchSet {
  // Bicubic patches, 16 control points each, row-major 4x4 (patches[p][4 * i + j]: row i, col j).
  std::vector<std::array<Eigen::Vector3d, 16>> patches;
};

// Parses the indexed patch format of /work/shared/data/teapot.bpt: lines starting with '#' are
// comments; then the patch count N; N lines of 16 one-based control-point indices (row-major 4x4);
// the control-point count M; M lines "x y z". Errors (INVALID_ARGUMENT) name `source`, the line and
// what was expected (counts, index range, non-finite coordinates, trailing data).
StatusOr<BezierPatchSet> ParseBezierPatches(std::string_view text, const std::string& source);

// Tessellates every patch into a (resolution x resolution) grid of quads (two triangles each),
// evaluating the Bernstein form in double. Vertices shared by neighbouring patches are welded
// (positions equal to 1e-9 of the set's extent), and triangles that collapse (the teapot's lid
// and bottom poles) are dropped, so the result has no degenerate triangle and no NaN. Winding
// follows the patches' (u, v) orientation. resolution >= 1.
TriangleMesh TessellatePatches(const BezierPatchSet& patches, int resolution);

// Path of the teapot data: env RELIGHT_TEAPOT if set and non-empty, else
// RELIGHT_SOURCE_DIR "/../shared/data/teapot.bpt".
std::string TeapotPath();

// The Utah teapot, upright (+z up: the data set's own up axis, checked by its extent), with its
// body's axis on the z axis and its lowest point on z = 0 (it sits on the ground plane). Native
// size: about 6.4 (handle to spout tip, x in [-3, 3.43]) by 4.0 (y) by 3.15 (z) units. `path` empty
// means TeapotPath(). A missing or unreadable file is NOT_FOUND naming the path and RELIGHT_TEAPOT;
// a malformed one INVALID_ARGUMENT (see ParseBezierPatches).
StatusOr<TriangleMesh> MakeTeapot(int resolution = 8, const std::string& path = "");
// Number of patches in the teapot file (for tests: the tessellation must cover all of them).
StatusOr<int> TeapotPatchCount(const std::string& path = "");

// ---- Transforms (in place, double precision) -----------------------------------------------
void Scale(TriangleMesh& mesh, double s);                  // about the origin
void Scale(TriangleMesh& mesh, const Eigen::Vector3d& s);  // per axis, about the origin
void Translate(TriangleMesh& mesh, const Eigen::Vector3d& t);
void Rotate(TriangleMesh& mesh, const Eigen::Matrix3d& rotation);  // about the origin
// Rotation by angle_rad about `axis` (any non-zero vector) through the origin.
void Rotate(TriangleMesh& mesh, const Eigen::Vector3d& axis, double angle_rad);
// x -> A x for a general affine map; a mirroring map (det < 0) flips the winding so outward stays
// outward.
void Transform(TriangleMesh& mesh, const Eigen::Affine3d& transform);

// Axis-aligned bounds of the vertices (empty box for an empty mesh).
Eigen::AlignedBox3d Bounds(const TriangleMesh& mesh);
// Unit normal of triangle t by the winding; zero for a degenerate triangle.
Eigen::Vector3d TriangleNormal(const TriangleMesh& mesh, size_t t);

}  // namespace relight
