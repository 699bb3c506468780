#include "tests/support/mesh_distance.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <vector>

namespace relight::test_support {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// The triangles of one component in a uniform grid of cubic cells (each triangle in every cell
// its bounding box overlaps).
class TriangleGrid {
 public:
  TriangleGrid(const ComponentMesh& m, const std::vector<uint32_t>& triangles) : mesh_(m) {
    lo_ = Eigen::Vector3d::Constant(kInf);
    Eigen::Vector3d hi = Eigen::Vector3d::Constant(-kInf);
    for (uint32_t t : triangles)
      for (uint32_t v : m.triangles[t].v) {
        lo_ = lo_.cwiseMin(WorldVertex(m, v));
        hi = hi.cwiseMax(WorldVertex(m, v));
      }
    // About two triangles per cell along each axis of a surface-like set.
    const double extent = std::max((hi - lo_).maxCoeff(), 1e-12);
    const double per_axis = std::max(1.0, std::sqrt(static_cast<double>(triangles.size())));
    cell_ = extent / per_axis;
    for (int k = 0; k < 3; ++k)
      n_[k] = std::max(1, static_cast<int>(std::ceil((hi[k] - lo_[k]) / cell_)) + 1);
    cells_.resize(static_cast<size_t>(n_[0]) * n_[1] * n_[2]);
    for (uint32_t t : triangles) {
      Eigen::Vector3d a = Eigen::Vector3d::Constant(kInf), b = -a;
      for (uint32_t v : m.triangles[t].v) {
        a = a.cwiseMin(WorldVertex(m, v));
        b = b.cwiseMax(WorldVertex(m, v));
      }
      const Eigen::Vector3i c0 = Cell(a), c1 = Cell(b);
      for (int z = c0.z(); z <= c1.z(); ++z)
        for (int y = c0.y(); y <= c1.y(); ++y)
          for (int x = c0.x(); x <= c1.x(); ++x) cells_[Index(x, y, z)].push_back(t);
    }
    stamp_.assign(m.triangles.size(), 0);
  }

  // Distance from p to the nearest triangle: cells in shells of growing Chebyshev radius r
  // around p's cell (clamped into the grid); a cell of shell r + 1 is at least r cells away, so
  // the search stops once the best distance is <= r * cell.
  double Nearest(const Eigen::Vector3d& p) {
    ++epoch_;
    const Eigen::Vector3i c = Cell(p);
    const int r_max = std::max({n_[0], n_[1], n_[2]});
    double best = kInf;
    for (int r = 0; r <= r_max; ++r) {
      for (int z = c.z() - r; z <= c.z() + r; ++z)
        for (int y = c.y() - r; y <= c.y() + r; ++y)
          for (int x = c.x() - r; x <= c.x() + r; ++x) {
            if (std::max({std::abs(x - c.x()), std::abs(y - c.y()), std::abs(z - c.z())}) != r)
              continue;  // interior: an earlier shell
            if (x < 0 || y < 0 || z < 0 || x >= n_[0] || y >= n_[1] || z >= n_[2]) continue;
            for (uint32_t t : cells_[Index(x, y, z)]) {
              if (stamp_[t] == epoch_) continue;
              stamp_[t] = epoch_;
              const Triangle& tr = mesh_.triangles[t];
              best = std::min(best, PointTriangleDistance(p, WorldVertex(mesh_, tr.v[0]),
                                                          WorldVertex(mesh_, tr.v[1]),
                                                          WorldVertex(mesh_, tr.v[2])));
            }
          }
      if (best <= r * cell_) break;
    }
    return best;
  }

 private:
  // The cell of p, clamped into the grid (a point outside is searched from the nearest cell:
  // the shell bound still holds, since clamping moves p's cell towards every grid cell).
  Eigen::Vector3i Cell(const Eigen::Vector3d& p) const {
    Eigen::Vector3i c;
    for (int k = 0; k < 3; ++k)
      c[k] = std::clamp(static_cast<int>(std::floor((p[k] - lo_[k]) / cell_)), 0, n_[k] - 1);
    return c;
  }
  size_t Index(int x, int y, int z) const {
    return (static_cast<size_t>(z) * n_[1] + y) * n_[0] + x;
  }

  const ComponentMesh& mesh_;
  Eigen::Vector3d lo_;
  double cell_ = 1;
  int n_[3] = {1, 1, 1};
  std::vector<std::vector<uint32_t>> cells_;
  std::vector<uint32_t> stamp_;
  uint32_t epoch_ = 0;
};

}  // namespace

namespace {

// Distance from p to the segment ab (a point when a = b).
double PointSegmentDistance(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                            const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double len2 = ab.squaredNorm();
  const double t = len2 > 0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  return (p - (a + t * ab)).norm();
}

}  // namespace

double PointTriangleDistance(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                             const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  // Collinear or coincident corners: Ericson's regions assume a proper triangle (its last branch
  // divides by the area, and its edge regions can pick the wrong edge), so such a triangle is
  // its three edges. tests/support/mesh_distance_test.cpp found a collinear case 0.6 % too far.
  if (!(ab.cross(ac).squaredNorm() > 1e-24 * ab.squaredNorm() * ac.squaredNorm())) {
    return std::min({PointSegmentDistance(p, a, b), PointSegmentDistance(p, b, c),
                     PointSegmentDistance(p, a, c)});
  }
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return (p - a).norm();
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return (p - b).norm();
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return (p - (a + d1 / (d1 - d3) * ab)).norm();
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return (p - c).norm();
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return (p - (a + d2 / (d2 - d6) * ac)).norm();
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0)
    return (p - (b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b))).norm();
  const double denom = 1.0 / (va + vb + vc);
  return (p - (a + ab * vb * denom + ac * vc * denom)).norm();
}

Eigen::Vector3d WorldVertex(const ComponentMesh& m, uint32_t i) {
  return m.origin + m.vertices[i].cast<double>();
}

std::vector<double> VertexDistances(const ComponentMesh& full, const ComponentMesh& simp) {
  std::vector<int32_t> label(full.vertices.size(), -1);
  for (size_t t = 0; t < full.triangles.size(); ++t)
    for (uint32_t v : full.triangles[t].v) label[v] = full.triangle_component[t];
  std::map<int32_t, std::vector<uint32_t>> by_component;
  for (size_t t = 0; t < simp.triangles.size(); ++t)
    by_component[simp.triangle_component[t]].push_back(static_cast<uint32_t>(t));
  std::map<int32_t, TriangleGrid> grids;
  for (const auto& [c, tris] : by_component) grids.emplace(c, TriangleGrid(simp, tris));
  std::vector<double> out(full.vertices.size(), -1.0);
  for (size_t i = 0; i < full.vertices.size(); ++i) {
    if (label[i] < 0) continue;
    const auto it = grids.find(label[i]);
    out[i] =
        it == grids.end() ? kInf : it->second.Nearest(WorldVertex(full, static_cast<uint32_t>(i)));
  }
  return out;
}

double MaxVertexDistance(const ComponentMesh& full, const ComponentMesh& simp) {
  double worst = 0;
  for (double d : VertexDistances(full, simp)) worst = std::max(worst, d);
  return worst;
}

}  // namespace relight::test_support
