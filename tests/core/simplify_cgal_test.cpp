// CGAL edge-collapse simplifier: planes collapse with ~zero error, the reported max_error bounds
// the independently measured point-to-triangle distance of every full-resolution vertex, borders
// (image and component borders) are kept exactly, the triangle budget is met, labels and winding
// survive, and bad input gives errors rather than crashes.
#include "core/simplify_cgal.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <tuple>

#include "tests/support/mesh_distance.h"

namespace relight {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

Camera MakeCamera(int w, int h, double fov = 50.0) {
  auto cam = Camera::LookAt(w, h, fov, {0, 0, 0}, {0, 0, 1}, {0, -1, 0});
  EXPECT_TRUE(cam.ok());
  return *cam;
}

// Reference whose disparity is 1 / depth(ray) (depth = inf gives background).
ReferenceImage Render(const Camera& cam,
                      const std::function<double(const Eigen::Vector3d&, int)>& depth) {
  ReferenceImage ref;
  ref.camera = cam;
  ref.colour = cv::Mat3f::zeros(cam.height(), cam.width());
  ref.disparity = cv::Mat1f::zeros(cam.height(), cam.width());
  for (int v = 0; v < cam.height(); ++v)
    for (int u = 0; u < cam.width(); ++u)
      ref.disparity(v, u) = float(Camera::DisparityFromDepth(depth(cam.Ray(u, v), u)));
  return ref;
}

double PlaneDepth(const Eigen::Vector3d& n, double c, const Eigen::Vector3d& r) {
  const double den = n.dot(r);
  if (den == 0.0) return kInf;
  const double z = c / den;
  return z > 0 ? z : kInf;
}

double SphereDepth(const Eigen::Vector3d& S, double radius, const Eigen::Vector3d& r) {
  const Eigen::Vector3d oc = -S;
  const double a = r.squaredNorm(), b = 2 * oc.dot(r), c = oc.squaredNorm() - radius * radius;
  const double disc = b * b - 4 * a * c;
  if (disc < 0) return kInf;
  return (-b - std::sqrt(disc)) / (2 * a);
}

using Edge = std::pair<uint32_t, uint32_t>;

// Edges used by one triangle, in `ids` numbering (ids[i] = a stable name of vertex i); fails on
// an edge used more than twice.
std::set<Edge> BorderEdges(const ComponentMesh& m, const std::vector<uint32_t>& ids) {
  std::map<Edge, int> use;
  for (const Triangle& t : m.triangles)
    for (int k = 0; k < 3; ++k) {
      const uint32_t a = ids[t.v[k]], b = ids[t.v[(k + 1) % 3]];
      ++use[{std::min(a, b), std::max(a, b)}];
    }
  std::set<Edge> border;
  for (const auto& [e, n] : use) {
    EXPECT_LE(n, 2) << "edge " << e.first << "-" << e.second;
    if (n == 1) border.insert(e);
  }
  return border;
}

// The simplified mesh's border is exactly the full mesh's border: every simplified vertex on a
// border edge sits exactly on a full vertex (found by position), and the edge sets are equal.
void ExpectBorderKept(const ComponentMesh& full, const ComponentMesh& simp) {
  std::vector<uint32_t> full_ids(full.vertices.size());
  for (uint32_t i = 0; i < full_ids.size(); ++i) full_ids[i] = i;
  const std::set<Edge> full_border = BorderEdges(full, full_ids);
  std::map<std::tuple<float, float, float>, uint32_t> by_position;
  std::vector<char> used(full.vertices.size(), 0);
  for (const Triangle& t : full.triangles)
    for (uint32_t v : t.v) used[v] = 1;
  for (uint32_t i = 0; i < full.vertices.size(); ++i)
    if (used[i])
      by_position[{full.vertices[i].x(), full.vertices[i].y(), full.vertices[i].z()}] = i;
  std::vector<uint32_t> simp_ids(simp.vertices.size());
  for (uint32_t i = 0; i < simp.vertices.size(); ++i) {
    const auto it =
        by_position.find({simp.vertices[i].x(), simp.vertices[i].y(), simp.vertices[i].z()});
    // Moved (interior) vertices get names past the full mesh's.
    simp_ids[i] = it != by_position.end() ? it->second : uint32_t(full.vertices.size() + i);
  }
  const std::set<Edge> simp_border = BorderEdges(simp, simp_ids);
  EXPECT_FALSE(full_border.empty());
  EXPECT_EQ(simp_border.size(), full_border.size());
  EXPECT_TRUE(simp_border == full_border) << "border edges changed";
}

void ExpectFacesCamera(const ComponentMesh& m, const Camera& cam) {
  int away = 0;
  for (const Triangle& t : m.triangles) {
    const Eigen::Vector3d p0 = test_support::WorldVertex(m, t.v[0]),
                          p1 = test_support::WorldVertex(m, t.v[1]),
                          p2 = test_support::WorldVertex(m, t.v[2]);
    away += (p1 - p0).cross(p2 - p0).dot(cam.center() - p0) <= 0.0;
  }
  EXPECT_EQ(away, 0) << "triangles wound away from the camera";
}

void ExpectNoUnusedVertices(const ComponentMesh& m) {
  std::vector<char> used(m.vertices.size(), 0);
  for (const Triangle& t : m.triangles)
    for (uint32_t v : t.v) {
      ASSERT_LT(v, m.vertices.size());
      used[v] = 1;
    }
  for (size_t i = 0; i < used.size(); ++i) EXPECT_TRUE(used[i]) << "unused vertex " << i;
}

TEST(SimplifyCgalTest, PlaneCollapsesWithNearZeroError) {
  const Camera cam = MakeCamera(64, 48);
  for (double angle : {0.0, 45.0, 75.0}) {
    const Eigen::Vector3d n =
        Eigen::AngleAxisd(angle * M_PI / 180, Eigen::Vector3d(1, 0.5, 0).normalized()) *
        Eigen::Vector3d(0, 0, -1);
    const ReferenceImage ref = Render(
        cam, [&](const auto& r, int) { return PlaneDepth(n, n.dot(Eigen::Vector3d(0, 0, 3)), r); });
    PreprocessedReference pre = Preprocess(ref);
    ASSERT_EQ(pre.segmentation.num_components(), 1);
    pre.mesh.origin = Eigen::Vector3d(0.25, -0.5, 1.0);  // a non-zero origin must be carried over
    const size_t T = pre.mesh.num_triangles();
    // The border (2 x (63 + 47) pinned vertices) alone needs ~218 triangles: 3.7 % of T.
    auto simp = SimplifyCgal(pre.mesh, 0.1);
    ASSERT_TRUE(simp.ok()) << simp.status();
    EXPECT_EQ(simp->origin, pre.mesh.origin);
    EXPECT_LE(simp->num_triangles(), T / 10) << angle;
    EXPECT_GE(simp->num_triangles(), T / 10 - 2) << angle;
    // Float coordinates near 3 m: rounding is ~2e-7; the plane itself has no error.
    EXPECT_LT(simp->max_error, 1e-5) << angle;
    EXPECT_LE(test_support::MaxVertexDistance(pre.mesh, *simp), 1e-5) << angle;
    ExpectBorderKept(pre.mesh, *simp);
    ExpectFacesCamera(*simp, cam);
    ExpectNoUnusedVertices(*simp);
    // keep_ratio 0: as far as the pinned border allows.
    auto most = SimplifyCgal(pre.mesh, 0.0);
    ASSERT_TRUE(most.ok()) << most.status();
    EXPECT_LT(most->num_triangles(), T / 20) << angle;
    EXPECT_LT(most->max_error, 1e-5) << angle;
    ExpectBorderKept(pre.mesh, *most);
  }
}

// Sphere cap filling the image in front of a slanted wall with a step: curved surface, several
// components whose borders touch in the image but not in space.
ReferenceImage CapScene(const Camera& cam) {
  return Render(cam, [&](const auto& r, int u) {
    const double cap = SphereDepth({-0.1, 0.05, 2.2}, 0.75, r);
    const Eigen::Vector3d n = Eigen::Vector3d(0.3, 0.2, -1).normalized();
    const double wall = PlaneDepth(n, n.dot(Eigen::Vector3d(0, 0, u < 55 ? 4.0 : 4.6)), r);
    return std::min(cap, wall);
  });
}

TEST(SimplifyCgalTest, CurvedSurfaceErrorIsBoundedByMaxError) {
  const Camera cam = MakeCamera(80, 64);
  const ReferenceImage ref = CapScene(cam);
  const PreprocessedReference pre = Preprocess(ref);
  ASSERT_GE(pre.segmentation.num_components(), 3);
  const size_t T = pre.mesh.num_triangles();
  const double footprint = 2.2 / cam.focal_pixels();
  double previous = 0.0;
  for (double keep : {0.5, 0.2, 0.1}) {
    auto simp = SimplifyCgal(pre.mesh, keep);
    ASSERT_TRUE(simp.ok()) << simp.status();
    const size_t target = size_t(std::lround(keep * double(T)));
    // Budget: each collapse removes one or two triangles and the stop is checked before each.
    EXPECT_LE(simp->num_triangles(), target) << keep;
    EXPECT_GE(simp->num_triangles(), target - 2) << keep;
    const double measured = test_support::MaxVertexDistance(pre.mesh, *simp);
    EXPECT_GT(simp->max_error, 0.0) << keep;
    // max_error is the measured maximum (an upper bound only through zero-area triangles).
    EXPECT_LE(measured, simp->max_error * (1 + 1e-6) + 1e-9) << keep;
    EXPECT_GE(measured, simp->max_error * (1 - 1e-6) - 1e-9) << keep;
    // Sanity of the quality path: well under a pixel footprint at 10 % of the triangles.
    EXPECT_LT(simp->max_error, footprint) << keep;
    // Fewer triangles never gives a smaller error here.
    EXPECT_GE(simp->max_error, previous * (1 - 1e-6)) << keep;
    previous = simp->max_error;
    ExpectBorderKept(pre.mesh, *simp);
    ExpectFacesCamera(*simp, cam);
    ExpectNoUnusedVertices(*simp);
    // Every component keeps triangles, under its own label.
    std::map<int32_t, int> before, after;
    for (int32_t l : pre.mesh.triangle_component) ++before[l];
    for (int32_t l : simp->triangle_component) ++after[l];
    for (const auto& [l, n] : before) EXPECT_GT(after[l], 0) << "component " << l;
    for (const auto& [l, n] : after) EXPECT_GT(before[l], 0) << "invented component " << l;
  }
}

TEST(SimplifyCgalTest, EmptyAndIdentity) {
  ComponentMesh empty;
  empty.origin = Eigen::Vector3d(1, 2, 3);
  empty.vertices.assign(5, Eigen::Vector3f::Zero());  // unused vertices are dropped
  auto e = SimplifyCgal(empty, 0.1);
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_EQ(e->num_triangles(), 0u);
  EXPECT_TRUE(e->vertices.empty());
  EXPECT_EQ(e->origin, empty.origin);
  EXPECT_EQ(e->max_error, 0.0);

  const Camera cam = MakeCamera(20, 16);
  const PreprocessedReference pre = Preprocess(CapScene(cam));
  auto same = SimplifyCgal(pre.mesh, 1.0);
  ASSERT_TRUE(same.ok()) << same.status();
  EXPECT_EQ(same->num_triangles(), pre.mesh.num_triangles());
  EXPECT_EQ(same->max_error, 0.0);
  // Rounding of the point-triangle distance only.
  EXPECT_LT(test_support::MaxVertexDistance(pre.mesh, *same), 1e-12);
  ExpectNoUnusedVertices(*same);
}

ComponentMesh Soup(std::vector<Eigen::Vector3f> v, std::vector<Triangle> t) {
  ComponentMesh m;
  m.vertices = std::move(v);
  m.triangles = std::move(t);
  m.triangle_component.assign(m.triangles.size(), 0);
  return m;
}

TEST(SimplifyCgalTest, BadInputIsAnErrorNotACrash) {
  const std::vector<Eigen::Vector3f> quad = {
      {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}, {0.5, 0.5, 2}};
  ComponentMesh ok = Soup(quad, {{{0, 1, 2}}, {{0, 2, 3}}});
  EXPECT_EQ(SimplifyCgal(ok, std::nan("")).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SimplifyCgal(ok, -0.5).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(SimplifyCgal(ok, 0.5).ok());

  ComponentMesh out_of_range = Soup(quad, {{{0, 1, 7}}});
  EXPECT_EQ(SimplifyCgal(out_of_range, 0.5).status().code(), absl::StatusCode::kInvalidArgument);
  ComponentMesh repeated = Soup(quad, {{{0, 1, 1}}});
  EXPECT_EQ(SimplifyCgal(repeated, 0.5).status().code(), absl::StatusCode::kInvalidArgument);
  ComponentMesh labels = ok;
  labels.triangle_component.pop_back();
  EXPECT_EQ(SimplifyCgal(labels, 0.5).status().code(), absl::StatusCode::kInvalidArgument);
  ComponentMesh nan_vertex = ok;
  nan_vertex.vertices[2].x() = NAN;
  EXPECT_EQ(SimplifyCgal(nan_vertex, 0.5).status().code(), absl::StatusCode::kInvalidArgument);

  // Edge 0-2 shared by three triangles.
  ComponentMesh fin = Soup(quad, {{{0, 1, 2}}, {{0, 2, 3}}, {{2, 0, 4}}});
  const auto fin_result = SimplifyCgal(fin, 0.5);
  EXPECT_EQ(fin_result.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(fin_result.status().message().find("non-manifold edge"), std::string::npos)
      << fin_result.status();
  // Two triangles traversing edge 0-2 in the same direction.
  ComponentMesh flipped = Soup(quad, {{{0, 2, 1}}, {{0, 2, 3}}});
  EXPECT_EQ(SimplifyCgal(flipped, 0.5).status().code(), absl::StatusCode::kInvalidArgument);

  // A bowtie (two triangles touching at vertex 0 only) is a non-manifold vertex: accepted, kept
  // (every vertex is a border vertex), and the vertex is one vertex again in the result.
  ComponentMesh bowtie =
      Soup({{0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {-1, 0, 1}, {-1, -1, 1}}, {{{0, 1, 2}}, {{0, 3, 4}}});
  auto b = SimplifyCgal(bowtie, 0.0);
  ASSERT_TRUE(b.ok()) << b.status();
  EXPECT_EQ(b->num_triangles(), 2u);
  EXPECT_EQ(b->vertices.size(), 5u);
  EXPECT_EQ(b->max_error, 0.0);
}

}  // namespace
}  // namespace relight
