// Analytic test references for the view tests (warp, raycast): planes and boxes whose depth,
// normal and albedo are computed in closed form from a Camera, and a full-resolution mesh built
// independently of core/mesh (two triangles per quad of foreground pixels).
#pragma once

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <opencv2/core.hpp>
#include <optional>
#include <vector>

#include "core/camera.h"
#include "core/mesh.h"
#include "core/reference.h"

namespace relight::testing_views {

// A finite rectangle n.X = n.P0, centred at `centre`, spanned by unit tangents a, b with half
// sizes.
struct Rect {
  Eigen::Vector3d centre, a, b;
  double half_a, half_b;
  Eigen::Vector3f albedo;  // base albedo; a checker of period `checker` modulates it
  double checker = 0.25;
  Eigen::Vector3d normal() const { return a.cross(b).normalized(); }
};

// Ray C + t r (t > 0) against the rectangle; returns t (the camera depth when r has camera-z 1).
inline std::optional<double> HitRect(const Rect& q, const Eigen::Vector3d& C,
                                     const Eigen::Vector3d& r) {
  const Eigen::Vector3d n = q.normal();
  const double den = n.dot(r);
  if (std::abs(den) < 1e-15) return std::nullopt;
  const double t = n.dot(q.centre - C) / den;
  if (!(t > 0)) return std::nullopt;
  const Eigen::Vector3d X = C + t * r;
  const Eigen::Vector3d d = X - q.centre;
  if (std::abs(d.dot(q.a)) > q.half_a || std::abs(d.dot(q.b)) > q.half_b) return std::nullopt;
  return t;
}

inline Eigen::Vector3f AlbedoAt(const Rect& q, const Eigen::Vector3d& X) {
  const Eigen::Vector3d d = X - q.centre;
  const int ia = static_cast<int>(std::floor(d.dot(q.a) / q.checker));
  const int ib = static_cast<int>(std::floor(d.dot(q.b) / q.checker));
  return ((ia + ib) & 1) ? q.albedo : Eigen::Vector3f(0.5f * q.albedo);
}

// Nearest hit of the scene along a ray: rect index and depth.
inline std::optional<std::pair<int, double>> HitScene(const std::vector<Rect>& scene,
                                                      const Eigen::Vector3d& C,
                                                      const Eigen::Vector3d& r) {
  std::optional<std::pair<int, double>> best;
  for (size_t i = 0; i < scene.size(); ++i) {
    const auto t = HitRect(scene[i], C, r);
    if (t && (!best || *t < best->second)) best = std::make_pair(static_cast<int>(i), *t);
  }
  return best;
}

// A reference of the scene: colour = albedo, disparity = 1/z, normals toward the camera,
// object_id = rect index.
inline ReferenceImage RenderRects(const std::vector<Rect>& scene, const Camera& cam,
                                  const std::string& name = "analytic") {
  ReferenceImage ref;
  ref.name = name;
  ref.camera = cam;
  const int w = cam.width(), h = cam.height();
  ref.colour = cv::Mat3f(h, w, cv::Vec3f(0, 0, 0));
  ref.disparity = cv::Mat1f(h, w, 0.0f);
  ref.normals = cv::Mat3f(h, w, cv::Vec3f(0, 0, 0));
  ref.object_id = cv::Mat1i(h, w, -1);
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      const Eigen::Vector3d r = cam.Ray(u, v);
      const auto hit = HitScene(scene, cam.center(), r);
      if (!hit) continue;
      const Rect& q = scene[hit->first];
      const Eigen::Vector3d X = cam.center() + hit->second * r;
      const Eigen::Vector3f a = AlbedoAt(q, X);
      ref.colour(v, u) = cv::Vec3f(a.x(), a.y(), a.z());
      ref.disparity(v, u) = static_cast<float>(1.0 / hit->second);
      Eigen::Vector3d n = q.normal();
      if (n.dot(r) > 0) n = -n;
      ref.normals(v, u) = cv::Vec3f(n.x(), n.y(), n.z());
      ref.object_id(v, u) = hit->first;
    }
  }
  return ref;
}

// Six faces of an axis-aligned box (outward normals), centre c, half size s.
inline std::vector<Rect> BoxRects(const Eigen::Vector3d& c, double s,
                                  const Eigen::Vector3f& albedo) {
  std::vector<Rect> rects;
  const Eigen::Vector3d e[3] = {Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY(),
                                Eigen::Vector3d::UnitZ()};
  for (int axis = 0; axis < 3; ++axis) {
    for (int sign : {-1, 1}) {
      const Eigen::Vector3d n = sign * e[axis];
      Eigen::Vector3d a = e[(axis + 1) % 3], b = e[(axis + 2) % 3];
      if (a.cross(b).dot(n) < 0) std::swap(a, b);
      rects.push_back(Rect{c + s * n, a, b, s, s, albedo});
    }
  }
  return rects;
}

// Full-resolution mesh (vertex index = pixel index, world origin): two triangles per 2 x 2 quad
// whose four pixels are foreground and see the same object id.
inline ComponentMesh MeshOf(const ReferenceImage& ref) {
  ComponentMesh mesh;
  const int w = ref.width(), h = ref.height();
  mesh.vertices.assign(static_cast<size_t>(w) * h, Eigen::Vector3f::Zero());
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      if (ref.disparity(v, u) > 0) {
        mesh.vertices[v * w + u] = ref.camera.Backproject(u, v, ref.disparity(v, u)).cast<float>();
      }
    }
  }
  for (int v = 0; v + 1 < h; ++v) {
    for (int u = 0; u + 1 < w; ++u) {
      const int id = ref.object_id(v, u);
      bool ok = id >= 0;
      for (int k = 0; k < 4 && ok; ++k) {
        const int uu = u + (k & 1), vv = v + (k >> 1);
        ok = ref.disparity(vv, uu) > 0 && ref.object_id(vv, uu) == id;
      }
      if (!ok) continue;
      const uint32_t i00 = v * w + u, i10 = i00 + 1, i01 = i00 + w, i11 = i01 + 1;
      mesh.triangles.push_back({{i00, i10, i01}});
      mesh.triangles.push_back({{i10, i11, i01}});
      mesh.triangle_component.push_back(id);
      mesh.triangle_component.push_back(id);
    }
  }
  return mesh;
}

inline Camera MakeCamera(int w, int h, double fov, const Eigen::Vector3d& eye,
                         const Eigen::Vector3d& target) {
  auto c = Camera::LookAt(w, h, fov, eye, target, Eigen::Vector3d(0, 1, 0));
  EXPECT_TRUE(c.ok()) << c.status();
  return *c;
}

inline bool AllFinite(const cv::Mat& m) { return cv::checkRange(m, true); }

}  // namespace relight::testing_views
