// Test scenes for visibility, shadow-map and BVH tests: analytic planes and spheres rendered into
// reference images (exact disparity and normals), a tiny local mesher (one vertex per pixel, two
// triangles per quad of four connected pixels), and exact analytic shadow tests for ground truth.
// Independent of core/segment and core/mesh so the tests check visibility alone.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <opencv2/core.hpp>
#include <vector>

#include "core/camera.h"
#include "core/mesh.h"
#include "core/reference.h"

namespace relight::testing {

struct Shape {
  enum Kind { kPlane, kSphere } kind = kPlane;
  Eigen::Vector3d point = Eigen::Vector3d::Zero();               // plane point / sphere centre
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();             // plane normal
  double radius = 1.0;                                           // sphere radius
  double half_extent = std::numeric_limits<double>::infinity();  // plane: |x - point|_inf limit
  int id = 0;
};

// Smallest t > t_min of o + t d on the shape (d need not be unit); +inf for none.
inline double IntersectShape(const Shape& s, const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                             double t_min) {
  const double inf = std::numeric_limits<double>::infinity();
  if (s.kind == Shape::kPlane) {
    const double dn = d.dot(s.normal);
    if (dn == 0) return inf;
    const double t = (s.point - o).dot(s.normal) / dn;
    if (!(t > t_min)) return inf;
    const Eigen::Vector3d x = o + t * d;
    if ((x - s.point).cwiseAbs().maxCoeff() > s.half_extent) return inf;
    return t;
  }
  const Eigen::Vector3d oc = o - s.point;
  const double a = d.squaredNorm(), b = oc.dot(d), c = oc.squaredNorm() - s.radius * s.radius;
  const double disc = b * b - a * c;
  if (disc < 0) return inf;
  const double sq = std::sqrt(disc);
  const double t0 = (-b - sq) / a, t1 = (-b + sq) / a;
  if (t0 > t_min) return t0;
  if (t1 > t_min) return t1;
  return inf;
}

struct AnalyticScene {
  std::vector<Shape> shapes;

  // Closest hit: t, shape index (or -1).
  std::pair<double, int> Trace(const Eigen::Vector3d& o, const Eigen::Vector3d& d) const {
    double best = std::numeric_limits<double>::infinity();
    int idx = -1;
    for (size_t i = 0; i < shapes.size(); ++i) {
      const double t = IntersectShape(shapes[i], o, d, 0.0);
      if (t < best) {
        best = t;
        idx = static_cast<int>(i);
      }
    }
    return {best, idx};
  }
  Eigen::Vector3d NormalAt(int idx, const Eigen::Vector3d& x) const {
    const Shape& s = shapes[idx];
    if (s.kind == Shape::kPlane) return s.normal.normalized();
    return (x - s.point).normalized();
  }
  // Exact: is the segment from surface point x (on shape `own`) to light point l free? Other
  // shapes block anywhere on the segment; the own shape only beyond a relative 1e-5
  // (the float-rounded surface point lies up to ~1e-7 z off its shape).
  bool Visible(const Eigen::Vector3d& x, int own, const Eigen::Vector3d& l) const {
    const Eigen::Vector3d d = l - x;
    for (size_t i = 0; i < shapes.size(); ++i) {
      const double t_min = static_cast<int>(i) == own ? 1e-5 : 0.0;
      const double t = IntersectShape(shapes[i], x, d, t_min);
      if (t < 1.0) return false;
    }
    return true;
  }
};

// A square ground plane (half extent 3, id 0) under a sphere (centre (0, 0, 1), radius 0.5,
// id 1), all lengths times `scale`: the scene most visibility and shadow-map tests use.
inline AnalyticScene PlaneAndSphere(double scale = 1.0) {
  AnalyticScene s;
  Shape plane;
  plane.kind = Shape::kPlane;
  plane.half_extent = 3.0 * scale;
  plane.id = 0;
  Shape sphere;
  sphere.kind = Shape::kSphere;
  sphere.point = Eigen::Vector3d(0, 0, 1) * scale;
  sphere.radius = 0.5 * scale;
  sphere.id = 1;
  s.shapes = {plane, sphere};
  return s;
}

struct RenderedReference {
  ReferenceImage ref;
  cv::Mat3f normals;      // exact, toward the camera
  cv::Mat1i shape_index;  // -1 background
};

inline RenderedReference RenderReference(const AnalyticScene& scene, const Camera& camera) {
  RenderedReference r;
  const int W = camera.width(), H = camera.height();
  r.ref.name = "analytic";
  r.ref.camera = camera;
  r.ref.colour = cv::Mat3f(H, W, cv::Vec3f(0.5f, 0.5f, 0.5f));
  r.ref.disparity = cv::Mat1f(H, W, 0.0f);
  r.ref.object_id = cv::Mat1i(H, W, -1);
  r.normals = cv::Mat3f(H, W, cv::Vec3f(0, 0, 0));
  r.shape_index = cv::Mat1i(H, W, -1);
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const Eigen::Vector3d d = camera.Ray(u, v);  // camera-z 1: t = z
      const auto [t, idx] = scene.Trace(camera.center(), d);
      if (idx < 0 || !std::isfinite(t)) continue;
      r.ref.disparity(v, u) = static_cast<float>(1.0 / t);
      const Eigen::Vector3d x = camera.Backproject(u, v, r.ref.disparity(v, u));
      Eigen::Vector3d n = scene.NormalAt(idx, x);
      if (n.dot(camera.center() - x) < 0) n = -n;
      r.normals(v, u) = cv::Vec3f(static_cast<float>(n.x()), static_cast<float>(n.y()),
                                  static_cast<float>(n.z()));
      r.shape_index(v, u) = idx;
      r.ref.object_id(v, u) = scene.shapes[idx].id;
    }
  return r;
}

// Full-resolution mesh: vertex per pixel (background vertices unused at the origin), two triangles
// per 2x2 quad whose four pixels see the same shape with disparities within 5 %.
inline ComponentMesh MeshFromReference(const RenderedReference& r,
                                       const Eigen::Vector3d& origin = Eigen::Vector3d::Zero()) {
  const ReferenceImage& ref = r.ref;
  const int W = ref.width(), H = ref.height();
  ComponentMesh m;
  m.origin = origin;
  m.vertices.resize(static_cast<size_t>(W) * H, Eigen::Vector3f::Zero());
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u)
      if (ref.disparity(v, u) > 0)
        m.vertices[static_cast<size_t>(v) * W + u] =
            (ref.camera.Backproject(u, v, ref.disparity(v, u)) - origin).cast<float>();
  auto ok = [&](int u, int v, int su, int sv) {
    const float a = ref.disparity(v, u), b = ref.disparity(sv, su);
    return a > 0 && b > 0 && r.shape_index(v, u) == r.shape_index(sv, su) &&
           std::abs(a - b) <= 0.05f * std::max(a, b);
  };
  for (int v = 0; v + 1 < H; ++v)
    for (int u = 0; u + 1 < W; ++u) {
      if (!ok(u, v, u + 1, v) || !ok(u, v, u, v + 1) || !ok(u, v, u + 1, v + 1)) continue;
      const uint32_t i00 = v * W + u, i10 = i00 + 1, i01 = i00 + W, i11 = i01 + 1;
      m.triangles.push_back({{i00, i10, i11}});
      m.triangles.push_back({{i00, i11, i01}});
      m.triangle_component.push_back(0);
      m.triangle_component.push_back(0);
    }
  return m;
}

// A closed axis-aligned box as a mesh (12 triangles).
inline ComponentMesh BoxMesh(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi,
                             const Eigen::Vector3d& origin = Eigen::Vector3d::Zero()) {
  ComponentMesh m;
  m.origin = origin;
  for (int i = 0; i < 8; ++i) {
    const Eigen::Vector3d c((i & 1) ? hi.x() : lo.x(), (i & 2) ? hi.y() : lo.y(),
                            (i & 4) ? hi.z() : lo.z());
    m.vertices.push_back((c - origin).cast<float>());
  }
  const uint32_t f[6][4] = {{0, 1, 3, 2}, {4, 6, 7, 5}, {0, 4, 5, 1},
                            {2, 3, 7, 6}, {0, 2, 6, 4}, {1, 5, 7, 3}};
  for (const auto& q : f) {
    m.triangles.push_back({{q[0], q[1], q[2]}});
    m.triangles.push_back({{q[0], q[2], q[3]}});
  }
  m.triangle_component.assign(m.triangles.size(), 0);
  return m;
}

// A closed UV sphere as a mesh (vertices on the sphere: chords lie inside it by at most
// r (1 - cos(pi / slices))).
inline ComponentMesh SphereMesh(const Eigen::Vector3d& centre, double radius, int slices = 96,
                                int stacks = 48,
                                const Eigen::Vector3d& origin = Eigen::Vector3d::Zero()) {
  ComponentMesh m;
  m.origin = origin;
  for (int i = 0; i <= stacks; ++i) {
    const double th = M_PI * i / stacks;
    for (int j = 0; j < slices; ++j) {
      const double ph = 2 * M_PI * j / slices;
      const Eigen::Vector3d p =
          centre + radius * Eigen::Vector3d(std::sin(th) * std::cos(ph),
                                            std::sin(th) * std::sin(ph), std::cos(th));
      m.vertices.push_back((p - origin).cast<float>());
    }
  }
  for (int i = 0; i < stacks; ++i)
    for (int j = 0; j < slices; ++j) {
      const uint32_t a = i * slices + j, b = i * slices + (j + 1) % slices, c = a + slices,
                     d = b + slices;
      if (i > 0) m.triangles.push_back({{a, b, d}});
      if (i + 1 < stacks) m.triangles.push_back({{a, d, c}});
    }
  m.triangle_component.assign(m.triangles.size(), 0);
  return m;
}

inline bool AllFinite01(const cv::Mat1f& m) {
  for (int v = 0; v < m.rows; ++v)
    for (int u = 0; u < m.cols; ++u) {
      const float x = m(v, u);
      if (!std::isfinite(x) || x < 0.0f || x > 1.0f) return false;
    }
  return true;
}

// Pixels within `radius` px of a valid pixel whose value differs from a valid 4-neighbour's (a
// true shadow edge).
inline cv::Mat1b EdgeBand(const cv::Mat1f& truth, const cv::Mat1b& valid, int radius) {
  const int H = truth.rows, W = truth.cols;
  cv::Mat1b edge(H, W, uchar(0));
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      if (!valid(v, u)) continue;
      const int du[4] = {1, -1, 0, 0}, dv[4] = {0, 0, 1, -1};
      for (int k = 0; k < 4; ++k) {
        const int uu = u + du[k], vv = v + dv[k];
        if (uu < 0 || vv < 0 || uu >= W || vv >= H) continue;
        if (valid(vv, uu) && truth(vv, uu) != truth(v, u)) edge(v, u) = 255;
      }
    }
  cv::Mat1b band(H, W, uchar(0));
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      if (!edge(v, u)) continue;
      for (int y = std::max(0, v - radius); y <= std::min(H - 1, v + radius); ++y)
        for (int x = std::max(0, u - radius); x <= std::min(W - 1, u + radius); ++x)
          band(y, x) = 255;
    }
  return band;
}

// Exact visibility of every pixel's true surface point to a point-like light position (or a
// direction when `directional`), with light-facing mask.
struct Truth {
  cv::Mat1f v;
  cv::Mat1b facing;
};
inline Truth PointTruth(const AnalyticScene& scene, const RenderedReference& r,
                        const Eigen::Vector3d& l, bool directional = false) {
  const int W = r.ref.width(), H = r.ref.height();
  Truth t{cv::Mat1f(H, W, 0.0f), cv::Mat1b(H, W, uchar(0))};
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const int idx = r.shape_index(v, u);
      if (idx < 0) continue;
      const Eigen::Vector3d x = r.ref.camera.Backproject(u, v, r.ref.disparity(v, u));
      const cv::Vec3f nf = r.normals(v, u);
      const Eigen::Vector3d n(nf[0], nf[1], nf[2]);
      const Eigen::Vector3d target = directional ? Eigen::Vector3d(x + 1e7 * l) : l;
      if (n.dot(target - x) <= 0) continue;
      t.facing(v, u) = 255;
      t.v(v, u) = scene.Visible(x, idx, target) ? 1.0f : 0.0f;
    }
  return t;
}

// Wrong visibility (|vis - truth| > 0.5) within 2 px of a true shadow edge and elsewhere.
struct Wrong {
  double edge = 0, elsewhere = 0;  // fractions of facing pixels
  int64_t facing = 0;
};
inline Wrong CompareWithTruth(const cv::Mat1f& vis, const Truth& truth) {
  const cv::Mat1b band = EdgeBand(truth.v, truth.facing, 2);
  Wrong w;
  int64_t we = 0, wo = 0;
  for (int v = 0; v < vis.rows; ++v)
    for (int u = 0; u < vis.cols; ++u) {
      if (!truth.facing(v, u)) continue;
      ++w.facing;
      if (std::abs(vis(v, u) - truth.v(v, u)) > 0.5f) (band(v, u) ? we : wo)++;
    }
  if (w.facing > 0) {
    w.edge = static_cast<double>(we) / w.facing;
    w.elsewhere = static_cast<double>(wo) / w.facing;
  }
  return w;
}

}  // namespace relight::testing
