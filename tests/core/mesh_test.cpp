// Component meshes and normals against analytic geometry.
#include "core/mesh.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <limits>
#include <random>
#include <set>

namespace relight {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

Camera MakeCamera(int w, int h, double fov = 60.0,
                  const Eigen::Vector3d& eye = Eigen::Vector3d::Zero(),
                  const Eigen::Vector3d& target = Eigen::Vector3d(0, 0, 1)) {
  auto cam = Camera::LookAt(w, h, fov, eye, target, Eigen::Vector3d(0, -1, 0));
  EXPECT_TRUE(cam.ok()) << cam.status();
  return *cam;
}

using DepthFn =
    std::function<double(const Eigen::Vector3d& C, const Eigen::Vector3d& r, int u, int v)>;

ReferenceImage Render(const Camera& cam, const DepthFn& depth) {
  ReferenceImage ref;
  ref.name = "analytic";
  ref.camera = cam;
  ref.colour = cv::Mat3f::zeros(cam.height(), cam.width());
  ref.disparity = cv::Mat1f::zeros(cam.height(), cam.width());
  for (int v = 0; v < cam.height(); ++v)
    for (int u = 0; u < cam.width(); ++u)
      ref.disparity(v, u) =
          static_cast<float>(Camera::DisparityFromDepth(depth(cam.center(), cam.Ray(u, v), u, v)));
  return ref;
}

double PlaneDepth(const Eigen::Vector3d& n, double c, const Eigen::Vector3d& C,
                  const Eigen::Vector3d& r) {
  const double den = n.dot(r);
  if (den == 0.0) return kInf;
  const double z = (c - n.dot(C)) / den;
  return z > 0 ? z : kInf;
}

double AngleDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b)) * 180.0 / M_PI;
}

Eigen::Vector3d NormalAt(const cv::Mat3f& n, int u, int v) {
  const cv::Vec3f x = n(v, u);
  return {x[0], x[1], x[2]};
}

void ExpectNoNaN(const cv::Mat3f& normals) {
  for (int v = 0; v < normals.rows; ++v)
    for (int u = 0; u < normals.cols; ++u)
      for (int k = 0; k < 3; ++k) ASSERT_TRUE(std::isfinite(normals(v, u)[k])) << u << "," << v;
}

// Every triangle faces the camera: ((v1 - v0) x (v2 - v0)) . (C - v0) > 0.
void ExpectFacesCamera(const ComponentMesh& m, const Camera& cam) {
  for (const Triangle& t : m.triangles) {
    const Eigen::Vector3d p0 = m.origin + m.vertices[t.v[0]].cast<double>();
    const Eigen::Vector3d p1 = m.origin + m.vertices[t.v[1]].cast<double>();
    const Eigen::Vector3d p2 = m.origin + m.vertices[t.v[2]].cast<double>();
    ASSERT_GT((p1 - p0).cross(p2 - p0).dot(cam.center() - p0), 0.0);
  }
}

TEST(MeshTest, PlaneVerticesTrianglesAndExactNormals) {
  // A slanted plane seen by a rotated, offset camera; the origin is far away to exercise the
  // relative storage.
  const Camera cam =
      MakeCamera(33, 25, 55.0, {1000.5, -2000.25, 3000.0}, {1001.0, -2000.0, 3004.0});
  for (double angle : {0.0, 30.0, 60.0, 80.0, 89.0}) {
    const Eigen::Vector3d view =
        (Eigen::Vector3d(1001.0, -2000.0, 3004.0) - cam.center()).normalized();
    const Eigen::Vector3d axis = view.unitOrthogonal();
    const Eigen::Vector3d n = Eigen::AngleAxisd(angle * M_PI / 180.0, axis) * (-view);
    const Eigen::Vector3d p = cam.center() + 4.0 * view;
    const ReferenceImage ref = Render(
        cam, [&](const auto& C, const auto& r, int, int) { return PlaneDepth(n, n.dot(p), C, r); });
    const Segmentation seg = Segment(ref);
    MeshOptions mo;
    mo.origin = {1000, -2000, 3000};
    const ComponentMesh mesh = BuildComponentMesh(ref, seg, mo);
    ASSERT_EQ(mesh.vertices.size(), size_t(33 * 25));
    // Expected triangles from the foreground mask alone: on one plane every foreground edge
    // connects, so a quad gives 2 triangles with four foreground corners and 1 with three.
    size_t expected = 0;
    for (int v = 0; v + 1 < 25; ++v)
      for (int u = 0; u + 1 < 33; ++u) {
        const int fg = (ref.disparity(v, u) > 0) + (ref.disparity(v, u + 1) > 0) +
                       (ref.disparity(v + 1, u) > 0) + (ref.disparity(v + 1, u + 1) > 0);
        expected += fg == 4 ? 2 : fg == 3 ? 1 : 0;
      }
    ASSERT_GT(expected, 100u);
    EXPECT_EQ(mesh.num_triangles(), expected) << angle;
    ExpectFacesCamera(mesh, cam);
    for (int v = 0; v < 25; ++v)
      for (int u = 0; u < 33; ++u) {
        if (!(ref.disparity(v, u) > 0)) continue;
        const Eigen::Vector3d X = cam.Backproject(u, v, ref.disparity(v, u));
        const Eigen::Vector3d got = mo.origin + mesh.vertices[v * 33 + u].cast<double>();
        EXPECT_LT((got - X).norm(), 1e-6 * (X - mo.origin).norm() + 1e-9);
        EXPECT_NEAR(n.dot(X - p), 0.0, 1e-5 * (X - cam.center()).norm());
      }
    const cv::Mat3f normals = EstimateNormals(ref, seg, mesh);
    ExpectNoNaN(normals);
    double worst = 0;
    for (int v = 0; v < 25; ++v)
      for (int u = 0; u < 33; ++u)
        if (ref.disparity(v, u) > 0) worst = std::max(worst, AngleDeg(NormalAt(normals, u, v), n));
    EXPECT_LT(worst, 0.01) << "angle " << angle;  // float disparity rounding only
  }
}

TEST(MeshTest, DiagonalFollowsSmallerDisparityDifference) {
  // A convex crease along the image diagonal u = v at constant depth (direction (1, 1, 0)), between
  // a gentle and a steep face: the a-d diagonal of every quad on it has zero disparity difference,
  // the b-c diagonal crosses the crease, so the split must follow the crease.
  const Camera cam = MakeCamera(16, 16);
  const ReferenceImage ref = Render(cam, [&](const auto& C, const auto& r, int, int) {
    const Eigen::Vector3d p(0, 0, 2);
    const Eigen::Vector3d n1 = Eigen::Vector3d(1, -1, -1.5).normalized();
    const Eigen::Vector3d n2 = Eigen::Vector3d(-3, 3, -1).normalized();
    return std::max(PlaneDepth(n1, n1.dot(p), C, r), PlaneDepth(n2, n2.dot(p), C, r));
  });
  const Segmentation seg = Segment(ref);
  ASSERT_EQ(seg.num_components(), 1);
  const ComponentMesh mesh = BuildComponentMesh(ref, seg);
  std::set<std::pair<uint32_t, uint32_t>> edges;
  for (const Triangle& t : mesh.triangles)
    for (int k = 0; k < 3; ++k) {
      const uint32_t a = t.v[k], b = t.v[(k + 1) % 3];
      edges.insert({std::min(a, b), std::max(a, b)});
    }
  // Interior quads only: where the crease meets the image border one side's slope is unknown and
  // the edge test can only see one face (docs/preprocessing.md).
  for (int i = 1; i + 2 < 16; ++i) {
    const uint32_t a = i * 16 + i, d = (i + 1) * 16 + i + 1;
    EXPECT_TRUE(edges.count({a, d})) << i;
  }
  // Normals on either side (away from the crease) are the two planes' normals.
  const cv::Mat3f normals = EstimateNormals(ref, seg, mesh);
  const Eigen::Vector3d n1 = Eigen::Vector3d(1, -1, -1.5).normalized();
  const Eigen::Vector3d n2 = Eigen::Vector3d(-3, 3, -1).normalized();
  EXPECT_LT(
      std::min(AngleDeg(NormalAt(normals, 12, 3), n1), AngleDeg(NormalAt(normals, 12, 3), n2)),
      0.01);
  EXPECT_LT(std::min(AngleDeg(NormalAt(normals, 3, 6), n1), AngleDeg(NormalAt(normals, 3, 6), n2)),
            0.01);
  EXPECT_GT(AngleDeg(NormalAt(normals, 12, 3), NormalAt(normals, 3, 6)), 30.0);
}

TEST(MeshTest, StepKeepsComponentsApartAndNormalsOneSided) {
  // Two fronto-parallel halves at z = 2 and z = 3: no triangle crosses the step, and the normals
  // of the pixels next to it are exactly the view axis (no smoothing across the jump).
  const Camera cam = MakeCamera(20, 12);
  const ReferenceImage ref = Render(cam, [](const auto& C, const auto& r, int u, int) {
    return PlaneDepth({0, 0, 1}, u < 10 ? 2.0 : 3.0, C, r);
  });
  const Segmentation seg = Segment(ref);
  ASSERT_EQ(seg.num_components(), 2);
  const ComponentMesh mesh = BuildComponentMesh(ref, seg);
  EXPECT_EQ(mesh.num_triangles(), size_t(2 * 11 * 9 + 2 * 11 * 9));
  for (size_t t = 0; t < mesh.triangles.size(); ++t) {
    const int l = mesh.triangle_component[t];
    for (uint32_t v : mesh.triangles[t].v) EXPECT_EQ(seg.labels(v / 20, v % 20), l);
  }
  const cv::Mat3f normals = EstimateNormals(ref, seg, mesh);
  for (int v = 0; v < 12; ++v)
    for (int u : {9, 10}) EXPECT_LT(AngleDeg(NormalAt(normals, u, v), {0, 0, -1}), 1e-4);
}

TEST(MeshTest, ThreeConnectedCornersGiveOneTriangle) {
  // A plane with one background pixel in the interior: the four quads around it each keep the one
  // triangle of their three foreground corners.
  const Camera cam = MakeCamera(7, 7);
  const ReferenceImage ref = Render(cam, [](const auto& C, const auto& r, int u, int v) {
    return (u == 3 && v == 3) ? kInf : PlaneDepth({0.2, 0.1, 1}, 2.0, C, r);
  });
  const Segmentation seg = Segment(ref);
  ASSERT_EQ(seg.num_components(), 1);
  const ComponentMesh mesh = BuildComponentMesh(ref, seg);
  EXPECT_EQ(mesh.num_triangles(), size_t(2 * 36 - 4 * 2 + 4));
  for (const Triangle& t : mesh.triangles)
    for (uint32_t v : t.v) EXPECT_NE(v, 3u * 7 + 3);
  ExpectFacesCamera(mesh, cam);
  const cv::Mat3f normals = EstimateNormals(ref, seg, mesh);
  ExpectNoNaN(normals);
  EXPECT_EQ(normals(3, 3), cv::Vec3f(0, 0, 0));
  const Eigen::Vector3d n = -Eigen::Vector3d(0.2, 0.1, 1).normalized();
  for (int v = 0; v < 7; ++v)
    for (int u = 0; u < 7; ++u)
      if (!(u == 3 && v == 3)) {
        EXPECT_LT(AngleDeg(NormalAt(normals, u, v), n), 0.01);
      }
}

TEST(MeshTest, FallbackNormalsForPixelsWithoutTriangles) {
  // A one-pixel-wide vertical pole on a far wall (only column edges, no triangle) and an isolated
  // pixel: the pole's normal is perpendicular to the pole and as close to the view as possible,
  // the isolated pixel's normal points at the camera.
  const Camera cam = MakeCamera(21, 15);
  const ReferenceImage ref = Render(cam, [](const auto& C, const auto& r, int u, int v) {
    if (u == 5) return PlaneDepth({0, 0, 1}, 2.0, C, r);
    if (u == 15 && v == 7) return 1.0;
    return PlaneDepth({0, 0, 1}, 6.0, C, r);
  });
  const Segmentation seg = Segment(ref);
  const ComponentMesh mesh = BuildComponentMesh(ref, seg);
  const cv::Mat3f normals = EstimateNormals(ref, seg, mesh);
  ExpectNoNaN(normals);
  for (int v = 0; v < 15; ++v) {
    const Eigen::Vector3d X = cam.Backproject(5, v, ref.disparity(v, 5));
    const Eigen::Vector3d n = NormalAt(normals, 5, v);
    EXPECT_NEAR(n.norm(), 1.0, 1e-6);
    EXPECT_NEAR(n.y(), 0.0, 1e-6);  // perpendicular to the pole (world y)
    const Eigen::Vector3d to_cam = (cam.center() - X).normalized();
    const Eigen::Vector3d expect = Eigen::Vector3d(to_cam.x(), 0, to_cam.z()).normalized();
    EXPECT_LT(AngleDeg(n, expect), 1e-3);
  }
  const Eigen::Vector3d X = cam.Backproject(15, 7, ref.disparity(7, 15));
  EXPECT_LT(AngleDeg(NormalAt(normals, 15, 7), cam.center() - X), 1e-4);
}

TEST(MeshTest, CurvedSurfaceNormalsAreAccurate) {
  // A sphere of radius 1 at z = 4: interior normals within a fraction of a degree.
  const Camera cam = MakeCamera(96, 96, 40.0);
  const Eigen::Vector3d S(0, 0, 4);
  auto sphere = [&](const Eigen::Vector3d& C, const Eigen::Vector3d& r, int, int) {
    const Eigen::Vector3d oc = C - S;
    const double a = r.squaredNorm(), b = 2 * oc.dot(r), c = oc.squaredNorm() - 1.0;
    const double disc = b * b - 4 * a * c;
    if (disc < 0) return kInf;
    return (-b - std::sqrt(disc)) / (2 * a);
  };
  const ReferenceImage ref = Render(cam, sphere);
  const Segmentation seg = Segment(ref);
  EXPECT_EQ(seg.num_components(), 1);
  const ComponentMesh mesh = BuildComponentMesh(ref, seg);
  ExpectFacesCamera(mesh, cam);
  const cv::Mat3f normals = EstimateNormals(ref, seg, mesh);
  ExpectNoNaN(normals);
  std::vector<double> err;
  for (int v = 0; v < 96; ++v)
    for (int u = 0; u < 96; ++u) {
      if (!(ref.disparity(v, u) > 0)) continue;
      const Eigen::Vector3d X = cam.Backproject(u, v, ref.disparity(v, u));
      const Eigen::Vector3d truth = (X - S).normalized();
      if (truth.dot((cam.center() - X).normalized()) < 0.5) continue;  // within 60° of the view
      err.push_back(AngleDeg(NormalAt(normals, u, v), truth));
    }
  ASSERT_GT(err.size(), 1000u);
  std::sort(err.begin(), err.end());
  EXPECT_LT(err[err.size() / 2], 0.2);
  EXPECT_LT(err.back(), 1.0);
}

TEST(MeshTest, DegenerateQuadsNeverGiveNaN) {
  // Hand-made segmentation connecting everything over hostile disparities: extreme ratios, equal
  // huge and tiny values, denormals. Normals must stay finite and unit (or zero for background).
  const Camera cam = MakeCamera(6, 5);
  ReferenceImage ref;
  ref.camera = cam;
  ref.disparity = cv::Mat1f(5, 6);
  const float vals[] = {1e30f, 1e-30f, 1.0f, 3e38f, 1e-44f, 1e-38f, 0.5f, 1e6f, 1e-6f, 2.0f};
  std::mt19937 rng(11);
  for (int v = 0; v < 5; ++v)
    for (int u = 0; u < 6; ++u) ref.disparity(v, u) = vals[rng() % 10];
  ref.disparity(4, 5) = 0.0f;  // one background pixel
  Segmentation seg;
  seg.width = 6;
  seg.height = 5;
  seg.labels = cv::Mat1i::zeros(5, 6);
  seg.labels(4, 5) = -1;
  seg.connect_right = cv::Mat1b::ones(5, 6);
  seg.connect_down = cv::Mat1b::ones(5, 6);
  seg.connect_right.col(5).setTo(0);
  seg.connect_down.row(4).setTo(0);
  seg.connect_right(4, 4) = 0;
  seg.connect_down(3, 5) = 0;
  seg.component_sizes = {29};
  const ComponentMesh mesh = BuildComponentMesh(ref, seg);
  const cv::Mat3f normals = EstimateNormals(ref, seg, mesh);
  ExpectNoNaN(normals);
  for (int v = 0; v < 5; ++v)
    for (int u = 0; u < 6; ++u) {
      const cv::Vec3f n = normals(v, u);
      const double len = std::sqrt(n.dot(n));
      if (u == 5 && v == 4) {
        EXPECT_EQ(len, 0.0);
      } else {
        EXPECT_NEAR(len, 1.0, 1e-5) << u << "," << v;
      }
    }
  // Collinear corners in a genuinely degenerate configuration: identical disparity everywhere on a
  // 1-pixel-high strip has no quads at all, and the normals fall back to the view direction.
  ReferenceImage strip;
  strip.camera = MakeCamera(8, 1);
  strip.disparity = cv::Mat1f(1, 8, 0.5f);
  const PreprocessedReference pre = Preprocess(strip);
  EXPECT_EQ(pre.mesh.num_triangles(), 0u);
  ExpectNoNaN(pre.normals);
  for (int u = 0; u < 8; ++u) {
    const cv::Vec3f n = pre.normals(0, u);
    EXPECT_NEAR(n[1], 0.0, 1e-6);  // perpendicular to the row
    EXPECT_GT(-n[2], 0.7);         // toward the camera
  }
}

TEST(MeshTest, OnePixelAndAllBackground) {
  ReferenceImage one;
  one.camera = MakeCamera(1, 1);
  one.disparity = cv::Mat1f(1, 1, 0.25f);
  const PreprocessedReference p1 = Preprocess(one);
  EXPECT_EQ(p1.mesh.num_triangles(), 0u);
  EXPECT_LT(AngleDeg(NormalAt(p1.normals, 0, 0), {0, 0, -1}), 1e-6);
  ReferenceImage bg;
  bg.camera = MakeCamera(9, 4);
  bg.disparity = cv::Mat1f::zeros(4, 9);
  const PreprocessedReference p2 = Preprocess(bg);
  EXPECT_EQ(p2.mesh.num_triangles(), 0u);
  EXPECT_EQ(cv::countNonZero(p2.normals.reshape(1)), 0);
}

TEST(MeshTest, WritePlyHeaderAndSize) {
  const Camera cam = MakeCamera(10, 8);
  const ReferenceImage ref = Render(cam, [](const auto& C, const auto& r, int u, int) {
    return PlaneDepth({0, 0, 1}, u < 5 ? 2.0 : 3.0, C, r);
  });
  const PreprocessedReference pre = Preprocess(ref);
  const std::string path = ::testing::TempDir() + "/mesh_test.ply";
  ASSERT_TRUE(WritePly(pre.mesh, path).ok());
  std::ifstream f(path, std::ios::binary);
  std::string all((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  EXPECT_NE(all.find("element vertex 80\n"), std::string::npos);  // every pixel is used
  EXPECT_NE(all.find(absl::StrCat("element face ", pre.mesh.num_triangles(), "\n")),
            std::string::npos);
  const size_t header_end = all.find("end_header\n") + 11;
  EXPECT_EQ(all.size() - header_end, 80 * 15 + pre.mesh.num_triangles() * 13);
  EXPECT_FALSE(WritePly(pre.mesh, "/nonexistent-dir/x.ply").ok());
}

}  // namespace
}  // namespace relight
