#include "core/simplify_cgal.h"

#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Simple_cartesian.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/Bounded_normal_change_placement.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/Constrained_placement.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/LindstromTurk_cost.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/LindstromTurk_placement.h>
#include <CGAL/Surface_mesh_simplification/edge_collapse.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <unordered_map>
#include <vector>

namespace relight {
namespace {

using Kernel = CGAL::Simple_cartesian<double>;
using Point3 = Kernel::Point_3;
using SurfaceMesh = CGAL::Surface_mesh<Point3>;
using VertexIndex = SurfaceMesh::Vertex_index;
using FaceIndex = SurfaceMesh::Face_index;
namespace SMS = CGAL::Surface_mesh_simplification;

// Edge-is-constrained map: an edge is constrained while it is a border edge. Border edges stay
// border edges under constrained collapse, so this is the set of the input's border edges.
struct BorderIsConstrained {
  using key_type = boost::graph_traits<SurfaceMesh>::edge_descriptor;
  using value_type = bool;
  using reference = bool;
  using category = boost::readable_property_map_tag;
  const SurfaceMesh* mesh = nullptr;
  friend bool get(const BorderIsConstrained& m, const key_type& e) {
    return CGAL::is_border(e, *m.mesh);
  }
};

// Stops once the mesh has at most `target` faces (CGAL 5.5's ratio predicate counts edges).
struct FaceCountStop {
  size_t target = 0;
  template <typename F, typename Profile>
  bool operator()(const F& /*cost*/, const Profile& profile, size_t /*initial_edges*/,
                  size_t /*current_edges*/) const {
    return profile.surface_mesh().number_of_faces() <= target;
  }
};

struct UnionFind {
  std::vector<uint32_t> parent;
  explicit UnionFind(size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0u); }
  uint32_t Find(uint32_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  }
  void Union(uint32_t a, uint32_t b) {
    a = Find(a), b = Find(b);
    if (a != b) parent[std::max(a, b)] = std::min(a, b);
  }
};

// One half-edge of the input: triangle t, its corner k (vertex a) to corner k+1 (vertex b).
struct HalfEdge {
  uint32_t lo, hi;  // min/max of (a, b)
  uint32_t t;
  uint8_t k;
  bool forward;  // a < b
};

Status ValidateInput(const ComponentMesh& full, double keep_ratio) {
  if (!(keep_ratio >= 0.0))
    return absl::InvalidArgumentError(
        absl::StrCat("SimplifyCgal: keep_ratio must be >= 0 (got ", keep_ratio, ")"));
  if (full.triangle_component.size() != full.triangles.size())
    return absl::InvalidArgumentError(absl::StrCat("SimplifyCgal: triangle_component has ",
                                                   full.triangle_component.size(), " entries for ",
                                                   full.triangles.size(), " triangles"));
  const size_t n = full.vertices.size();
  for (size_t t = 0; t < full.triangles.size(); ++t) {
    const Triangle& tr = full.triangles[t];
    for (int k = 0; k < 3; ++k) {
      if (tr.v[k] >= n)
        return absl::InvalidArgumentError(
            absl::StrCat("SimplifyCgal: triangle ", t, " has vertex index ", tr.v[k], " >= ", n));
      if (!full.vertices[tr.v[k]].allFinite())
        return absl::InvalidArgumentError(
            absl::StrCat("SimplifyCgal: vertex ", tr.v[k], " (triangle ", t, ") is not finite"));
    }
    if (tr.v[0] == tr.v[1] || tr.v[1] == tr.v[2] || tr.v[0] == tr.v[2])
      return absl::InvalidArgumentError(absl::StrCat("SimplifyCgal: triangle ", t,
                                                     " repeats a vertex index (", tr.v[0], ", ",
                                                     tr.v[1], ", ", tr.v[2], ")"));
  }
  return absl::OkStatus();
}

// Splits every vertex into one copy per fan of triangles (corners joined through shared edges),
// so that each copy is manifold. Returns the copy of each corner (3 t + k) and, through
// `copy_source`, the input vertex of each copy. Fails on an edge with more than two triangles or
// two triangles traversing an edge in the same direction.
StatusOr<std::vector<uint32_t>> SplitIntoFans(const ComponentMesh& full,
                                              std::vector<uint32_t>* copy_source) {
  const size_t T = full.triangles.size();
  std::vector<HalfEdge> he;
  he.reserve(3 * T);
  for (uint32_t t = 0; t < T; ++t)
    for (uint8_t k = 0; k < 3; ++k) {
      const uint32_t a = full.triangles[t].v[k], b = full.triangles[t].v[(k + 1) % 3];
      he.push_back({std::min(a, b), std::max(a, b), t, k, a < b});
    }
  std::sort(he.begin(), he.end(), [](const HalfEdge& x, const HalfEdge& y) {
    return x.lo != y.lo ? x.lo < y.lo : x.hi != y.hi ? x.hi < y.hi : x.t < y.t;
  });
  UnionFind uf(3 * T);
  for (size_t i = 0; i < he.size();) {
    size_t j = i + 1;
    while (j < he.size() && he[j].lo == he[i].lo && he[j].hi == he[i].hi) ++j;
    if (j - i > 2)
      return absl::InvalidArgumentError(
          absl::StrCat("SimplifyCgal: non-manifold edge (", he[i].lo, ", ", he[i].hi, ") has ",
                       j - i, " triangles (first ", he[i].t, ", ", he[i + 1].t, ")"));
    if (j - i == 2) {
      const HalfEdge& x = he[i];
      const HalfEdge& y = he[i + 1];
      if (x.forward == y.forward)
        return absl::InvalidArgumentError(
            absl::StrCat("SimplifyCgal: triangles ", x.t, " and ", y.t, " traverse edge (", x.lo,
                         ", ", x.hi, ") in the same direction (inconsistent winding)"));
      // x runs a -> b at corners (k, k+1) of x.t; y runs b -> a at corners (k, k+1) of y.t.
      uf.Union(3 * x.t + x.k, 3 * y.t + (y.k + 1) % 3);
      uf.Union(3 * x.t + (x.k + 1) % 3, 3 * y.t + y.k);
    }
    i = j;
  }
  std::vector<uint32_t> corner_copy(3 * T);
  std::vector<uint32_t> root_copy(3 * T, UINT32_MAX);
  copy_source->clear();
  for (uint32_t c = 0; c < 3 * T; ++c) {
    const uint32_t r = uf.Find(c);
    if (root_copy[r] == UINT32_MAX) {
      root_copy[r] = uint32_t(copy_source->size());
      copy_source->push_back(full.triangles[c / 3].v[c % 3]);
    }
    corner_copy[c] = root_copy[r];
  }
  return corner_copy;
}

Kernel::Point_3 ToPoint(const Eigen::Vector3f& v) {
  return {double(v.x()), double(v.y()), double(v.z())};
}

// Point-segment distance in double (fallback for a component whose triangles all have zero area).
double PointSegmentDistance(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                            const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double len2 = ab.squaredNorm();
  // Zero length: the distance to the point a.
  const double s = len2 > 0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  return (p - (a + s * ab)).norm();
}

}  // namespace

StatusOr<double> MaxDistanceToSimplified(const ComponentMesh& full, const ComponentMesh& simp) {
  for (const ComponentMesh* m : {&full, &simp}) {
    const char* name = m == &full ? "full" : "simplified";
    if (m->triangle_component.size() != m->triangles.size())
      return absl::InvalidArgumentError(absl::StrCat(
          "MaxDistanceToSimplified: ", name, " mesh's triangle_component has ",
          m->triangle_component.size(), " entries for ", m->triangles.size(), " triangles"));
    for (size_t t = 0; t < m->triangles.size(); ++t)
      for (uint32_t v : m->triangles[t].v)
        if (v >= m->vertices.size() || !m->vertices[v].allFinite())
          return absl::InvalidArgumentError(absl::StrCat("MaxDistanceToSimplified: ", name,
                                                         " mesh's triangle ", t, " has vertex ", v,
                                                         " out of range or not finite"));
  }
  if (full.origin != simp.origin)
    return absl::InvalidArgumentError("MaxDistanceToSimplified: the meshes' origins differ");
  using TriangleIt = std::vector<Kernel::Triangle_3>::const_iterator;
  using Primitive = CGAL::AABB_triangle_primitive<Kernel, TriangleIt>;
  using Tree = CGAL::AABB_tree<CGAL::AABB_traits<Kernel, Primitive>>;
  // (label, vertex) pairs of the full mesh, and (label, triangle) of the simplified one.
  std::vector<std::pair<int32_t, uint32_t>> verts, tris;
  verts.reserve(3 * full.triangles.size());
  for (size_t t = 0; t < full.triangles.size(); ++t)
    for (uint32_t v : full.triangles[t].v) verts.push_back({full.triangle_component[t], v});
  std::sort(verts.begin(), verts.end());
  verts.erase(std::unique(verts.begin(), verts.end()), verts.end());
  for (size_t t = 0; t < simp.triangles.size(); ++t)
    tris.push_back({simp.triangle_component[t], uint32_t(t)});
  std::sort(tris.begin(), tris.end());
  auto pos = [](const ComponentMesh& m, uint32_t i) { return m.vertices[i].cast<double>(); };
  double worst = 0.0;
  size_t ti = 0;
  for (size_t vi = 0; vi < verts.size();) {
    const int32_t label = verts[vi].first;
    size_t vj = vi;
    while (vj < verts.size() && verts[vj].first == label) ++vj;
    while (ti < tris.size() && tris[ti].first < label) ++ti;
    size_t tj = ti;
    while (tj < tris.size() && tris[tj].first == label) ++tj;
    if (ti == tj)
      return absl::InvalidArgumentError(absl::StrCat("MaxDistanceToSimplified: component ", label,
                                                     " has no simplified triangles"));
    // Zero-area triangles are left out (CGAL's point-triangle distance needs a plane); leaving
    // primitives out can only increase the measured distance, so the result is an upper bound.
    std::vector<Kernel::Triangle_3> prims;
    for (size_t k = ti; k < tj; ++k) {
      const Triangle& tr = simp.triangles[tris[k].second];
      const Eigen::Vector3d a = pos(simp, tr.v[0]), b = pos(simp, tr.v[1]), c = pos(simp, tr.v[2]);
      const double scale2 =
          std::max({(b - a).squaredNorm(), (c - a).squaredNorm(), (c - b).squaredNorm()});
      if ((b - a).cross(c - a).squaredNorm() <= 1e-24 * scale2 * scale2) continue;
      prims.emplace_back(Point3(a.x(), a.y(), a.z()), Point3(b.x(), b.y(), b.z()),
                         Point3(c.x(), c.y(), c.z()));
    }
    if (prims.empty()) {
      // Only degenerate triangles: distance to their edges (they are segments).
      for (size_t q = vi; q < vj; ++q) {
        const Eigen::Vector3d p = pos(full, verts[q].second);
        double best = INFINITY;
        for (size_t k = ti; k < tj; ++k) {
          const Triangle& tr = simp.triangles[tris[k].second];
          for (int e = 0; e < 3; ++e)
            best = std::min(
                best, PointSegmentDistance(p, pos(simp, tr.v[e]), pos(simp, tr.v[(e + 1) % 3])));
        }
        worst = std::max(worst, best);
      }
    } else {
      Tree tree(prims.begin(), prims.end());
      tree.accelerate_distance_queries();
      for (size_t q = vi; q < vj; ++q) {
        const double d2 = tree.squared_distance(ToPoint(full.vertices[verts[q].second]));
        if (std::isfinite(d2)) worst = std::max(worst, std::sqrt(std::max(d2, 0.0)));
      }
    }
    vi = vj;
    ti = tj;
  }
  return worst;
}

StatusOr<ComponentMesh> SimplifyCgal(const ComponentMesh& full, double keep_ratio) {
  RELIGHT_RETURN_IF_ERROR(ValidateInput(full, keep_ratio));
  ComponentMesh out;
  out.origin = full.origin;
  if (full.triangles.empty()) return out;

  std::vector<uint32_t> copy_source;
  RELIGHT_ASSIGN_OR_RETURN(const std::vector<uint32_t> corner_copy,
                           SplitIntoFans(full, &copy_source));

  SurfaceMesh sm;
  sm.reserve(SurfaceMesh::size_type(copy_source.size()),
             SurfaceMesh::size_type(3 * full.triangles.size() / 2 + 3),
             SurfaceMesh::size_type(full.triangles.size()));
  for (uint32_t src : copy_source) sm.add_vertex(ToPoint(full.vertices[src]));
  auto [label_map, created] = sm.add_property_map<FaceIndex, int32_t>("f:component", -1);
  (void)created;
  for (size_t t = 0; t < full.triangles.size(); ++t) {
    const FaceIndex f =
        sm.add_face(VertexIndex(corner_copy[3 * t]), VertexIndex(corner_copy[3 * t + 1]),
                    VertexIndex(corner_copy[3 * t + 2]));
    // Fans are manifold and edges checked, so this should not fail; guard anyway.
    if (f == SurfaceMesh::null_face())
      return absl::InvalidArgumentError(absl::StrCat(
          "SimplifyCgal: triangle ", t, " (", full.triangles[t].v[0], ", ", full.triangles[t].v[1],
          ", ", full.triangles[t].v[2], ") cannot be added to a manifold surface mesh"));
    label_map[f] = full.triangle_component[t];
  }

  if (keep_ratio < 1.0) {
    const BorderIsConstrained constrained{&sm};
    using Constrained =
        SMS::Constrained_placement<SMS::LindstromTurk_placement<SurfaceMesh>, BorderIsConstrained>;
    using Placement = SMS::Bounded_normal_change_placement<Constrained>;
    const Placement placement{Constrained{constrained}};
    FaceCountStop stop;
    stop.target = size_t(std::floor(keep_ratio * double(full.triangles.size()) + 0.5));
    SMS::edge_collapse(sm, stop,
                       CGAL::parameters::edge_is_constrained_map(constrained)
                           .get_cost(SMS::LindstromTurk_cost<SurfaceMesh>())
                           .get_placement(placement));
  }

  // Back to a ComponentMesh. A copy that never moved is merged with the other copies of its input
  // vertex (same position); a moved vertex gets its own output vertex.
  std::unordered_map<uint32_t, uint32_t> unmoved;  // input vertex -> output vertex
  std::vector<uint32_t> vmap(copy_source.size(), UINT32_MAX);
  auto output_vertex = [&](VertexIndex v) {
    uint32_t& o = vmap[uint32_t(v)];
    if (o != UINT32_MAX) return o;
    const Point3& p = sm.point(v);
    const Eigen::Vector3f q(float(p.x()), float(p.y()), float(p.z()));
    const uint32_t src = copy_source[uint32_t(v)];
    if (q == full.vertices[src]) {
      auto [it, inserted] = unmoved.try_emplace(src, uint32_t(out.vertices.size()));
      if (inserted) out.vertices.push_back(q);
      return o = it->second;
    }
    o = uint32_t(out.vertices.size());
    out.vertices.push_back(q);
    return o;
  };
  out.triangles.reserve(sm.number_of_faces());
  out.triangle_component.reserve(sm.number_of_faces());
  for (FaceIndex f : sm.faces()) {
    Triangle tr{};
    int k = 0;
    for (VertexIndex v : CGAL::vertices_around_face(sm.halfedge(f), sm)) {
      if (k == 3) return absl::InternalError("SimplifyCgal: a face has more than three vertices");
      tr.v[k++] = output_vertex(v);
    }
    if (k != 3) return absl::InternalError("SimplifyCgal: a face has fewer than three vertices");
    out.triangles.push_back(tr);
    out.triangle_component.push_back(label_map[f]);
  }
  if (out.triangles.size() == full.triangles.size()) return out;  // nothing collapsed: error 0
  RELIGHT_ASSIGN_OR_RETURN(out.max_error, MaxDistanceToSimplified(full, out));
  return out;
}

}  // namespace relight
