// tests/support/mesh_distance: the independent measure behind every simplifier bound, checked
// against brute force (dense sampling of a triangle; every triangle for every vertex).
#include "tests/support/mesh_distance.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

namespace relight::test_support {
namespace {

// The closest of (n + 1)(n + 2) / 2 barycentric samples of abc: never nearer than the exact
// distance, and farther by at most the sample spacing (the longest edge / n).
double SampledDistance(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                       const Eigen::Vector3d& c, int n) {
  double best = std::numeric_limits<double>::infinity();
  for (int i = 0; i <= n; ++i)
    for (int j = 0; i + j <= n; ++j) {
      const double wb = double(i) / n, wc = double(j) / n;
      best = std::min(best, (p - (a + wb * (b - a) + wc * (c - a))).norm());
    }
  return best;
}

TEST(MeshDistance, PointTriangleDistanceMatchesDenseSampling) {
  std::mt19937 rng(11);
  std::normal_distribution<double> g(0.0, 1.0);
  auto rnd = [&] { return Eigen::Vector3d(g(rng), g(rng), g(rng)); };
  constexpr int kSteps = 400;
  for (int trial = 0; trial < 300; ++trial) {
    Eigen::Vector3d a = rnd(), b = rnd(), c = rnd();
    if (trial % 10 == 1) c = a + 0.3 * (b - a);  // collinear
    if (trial % 10 == 2) b = c = a;              // a point
    const Eigen::Vector3d p = 2.0 * rnd();
    const double exact = PointTriangleDistance(p, a, b, c);
    const double sampled = SampledDistance(p, a, b, c, kSteps);
    const double spacing = std::max({(b - a).norm(), (c - a).norm(), (c - b).norm()}) / kSteps;
    ASSERT_TRUE(std::isfinite(exact)) << trial;
    EXPECT_LE(exact, sampled + 1e-12) << trial;
    EXPECT_GE(exact, sampled - spacing - 1e-12) << trial;
  }
}

// A random mesh of `n` triangles in components 0 and 1, vertices around `centre` at `scale`.
ComponentMesh RandomMesh(std::mt19937& rng, int n, double scale, const Eigen::Vector3d& centre) {
  std::normal_distribution<double> g(0.0, 1.0);
  ComponentMesh m;
  m.origin = centre;
  for (int t = 0; t < n; ++t) {
    // Triangles of very different sizes, so that the grid's shells matter.
    const double size = scale * std::pow(10.0, -2.0 * std::uniform_real_distribution<>(0, 1)(rng));
    const Eigen::Vector3d base(scale * g(rng), scale * g(rng), scale * g(rng));
    const uint32_t first = static_cast<uint32_t>(m.vertices.size());
    for (int k = 0; k < 3; ++k)
      m.vertices.push_back((base + size * Eigen::Vector3d(g(rng), g(rng), g(rng))).cast<float>());
    m.triangles.push_back({{first, first + 1, first + 2}});
    m.triangle_component.push_back(t % 2);
  }
  return m;
}

// MaxVertexDistance equals the brute force over every triangle of the vertex's component.
TEST(MeshDistance, MaxVertexDistanceEqualsBruteForce) {
  std::mt19937 rng(5);
  for (double scale : {1e-3, 1.0, 1e3}) {
    SCOPED_TRACE(scale);
    const Eigen::Vector3d centre(10 * scale, -3 * scale, 2 * scale);
    const ComponentMesh full = RandomMesh(rng, 300, scale, centre);
    const ComponentMesh simp = RandomMesh(rng, 120, scale, centre);
    double brute = 0;
    for (size_t t = 0; t < full.triangles.size(); ++t) {
      for (uint32_t v : full.triangles[t].v) {
        const Eigen::Vector3d p = WorldVertex(full, v);
        double nearest = std::numeric_limits<double>::infinity();
        for (size_t s = 0; s < simp.triangles.size(); ++s) {
          if (simp.triangle_component[s] != full.triangle_component[t]) continue;
          const auto& tri = simp.triangles[s].v;
          nearest = std::min(
              nearest, PointTriangleDistance(p, WorldVertex(simp, tri[0]),
                                             WorldVertex(simp, tri[1]), WorldVertex(simp, tri[2])));
        }
        brute = std::max(brute, nearest);
      }
    }
    ASSERT_GT(brute, 0.0);
    EXPECT_EQ(MaxVertexDistance(full, simp), brute);
  }
}

TEST(MeshDistance, AComponentMissingFromTheSimplificationIsInfinitelyFar) {
  std::mt19937 rng(3);
  const ComponentMesh full = RandomMesh(rng, 10, 1.0, Eigen::Vector3d::Zero());
  ComponentMesh simp = RandomMesh(rng, 10, 1.0, Eigen::Vector3d::Zero());
  for (int32_t& c : simp.triangle_component) c = 0;  // component 1 has no triangle left
  EXPECT_EQ(MaxVertexDistance(full, simp), std::numeric_limits<double>::infinity());
  EXPECT_EQ(MaxVertexDistance(full, full), 0.0);
}

}  // namespace
}  // namespace relight::test_support
