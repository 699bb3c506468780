#include "core/shadow_mesh.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numbers>

namespace relight {

ComponentMesh DropGrazingTriangles(const ComponentMesh& mesh, const Camera& camera,
                                   double min_view_angle_deg, int64_t* dropped) {
  ComponentMesh out;
  out.origin = mesh.origin;
  out.vertices = mesh.vertices;
  out.max_error = mesh.max_error;
  int64_t count = 0;
  if (!(min_view_angle_deg > 0)) {
    out.triangles = mesh.triangles;
    out.triangle_component = mesh.triangle_component;
    if (dropped != nullptr) *dropped = 0;
    return out;
  }
  const double sin_min = std::sin(std::min(90.0, min_view_angle_deg) * std::numbers::pi / 180.0);
  const Eigen::Vector3d c = camera.center() - mesh.origin;  // camera centre in the mesh frame
  const bool has_component = mesh.triangle_component.size() == mesh.triangles.size();
  out.triangles.reserve(mesh.triangles.size());
  for (size_t t = 0; t < mesh.triangles.size(); ++t) {
    const Triangle& tri = mesh.triangles[t];
    bool grazing = false;
    for (int k = 0; k < 3 && !grazing; ++k) {
      const Eigen::Vector3d a = mesh.vertices[tri.v[k]].cast<double>();
      const Eigen::Vector3d b = mesh.vertices[tri.v[(k + 1) % 3]].cast<double>();
      const Eigen::Vector3d e = b - a, r = 0.5 * (a + b) - c;
      const double le = e.norm(), lr = r.norm();
      if (!(le > 0) || !(lr > 0)) continue;  // degenerate edge, or an edge through the centre
      // |e x r| / (|e| |r|) = sin(angle between the edge and the line of sight).
      grazing = e.cross(r).norm() < sin_min * le * lr;
    }
    if (grazing) {
      ++count;
      continue;
    }
    out.triangles.push_back(tri);
    if (has_component) out.triangle_component.push_back(mesh.triangle_component[t]);
  }
  if (dropped != nullptr) *dropped = count;
  return out;
}

}  // namespace relight
