// Shared helpers of the stability suite (tests/stability, docs/stability.md): analytic scenes of
// bounded planes rendered into exact references, independent analytic shadow truth, and checks
// that no output holds NaN or Inf. Independent of core/segment, core/mesh and core/visibility, so
// the tests score the pipeline against geometry, not against itself.
#pragma once

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "core/camera.h"
#include "core/reference.h"
#include "core/scene.h"

namespace relight::stability {

inline constexpr double kInfD = std::numeric_limits<double>::infinity();

// A planar parallelogram c + s a + t b, |s| <= 1, |t| <= 1 (a, b orthogonal, any length; an
// "infinite" plane is a parallelogram with huge a, b).
struct Quad {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  Eigen::Vector3d a = Eigen::Vector3d::UnitX();
  Eigen::Vector3d b = Eigen::Vector3d::UnitY();
  Eigen::Vector3f albedo = Eigen::Vector3f::Constant(0.5f);
  Eigen::Vector3d normal() const { return a.cross(b).normalized(); }
};

// Ray parameter t > t_min of o + t d on the quad, +inf for none. Double precision, relative
// coordinates so that large offsets from the origin cancel before they multiply.
inline double IntersectQuad(const Quad& q, const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                            double t_min = 0.0) {
  const Eigen::Vector3d n = q.a.cross(q.b);
  const double dn = d.dot(n);
  if (dn == 0 || !std::isfinite(dn)) return kInfD;
  const double t = (q.c - o).dot(n) / dn;
  if (!(t > t_min) || !std::isfinite(t)) return kInfD;
  const Eigen::Vector3d r = (o - q.c) + t * d;
  const double s = r.dot(q.a) / q.a.squaredNorm(), w = r.dot(q.b) / q.b.squaredNorm();
  if (std::abs(s) > 1 || std::abs(w) > 1) return kInfD;
  return t;
}

struct QuadScene {
  std::vector<Quad> quads;
  // Closest hit (t, quad index), (+inf, -1) for a miss.
  std::pair<double, int> Trace(const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                               double t_min = 0.0, int skip = -1) const {
    double best = kInfD;
    int idx = -1;
    for (size_t i = 0; i < quads.size(); ++i) {
      if (static_cast<int>(i) == skip) continue;
      const double t = IntersectQuad(quads[i], o, d, t_min);
      if (t < best) {
        best = t;
        idx = static_cast<int>(i);
      }
    }
    return {best, idx};
  }
};

// Exact reference of a quad scene: colour = albedo, disparity = 1 / z (z from the ray with
// camera-z 1, so t is z), object_id = quad index (-1 background).
inline ReferenceImage RenderQuads(const Camera& cam, const QuadScene& scene,
                                  const std::string& name = "quads") {
  ReferenceImage ref;
  ref.name = name;
  ref.camera = cam;
  ref.colour = cv::Mat3f(cam.height(), cam.width(), cv::Vec3f(0, 0, 0));
  ref.disparity = cv::Mat1f(cam.height(), cam.width(), 0.0f);
  ref.object_id = cv::Mat1i(cam.height(), cam.width(), -1);
  for (int v = 0; v < cam.height(); ++v)
    for (int u = 0; u < cam.width(); ++u) {
      const auto [t, i] = scene.Trace(cam.center(), cam.Ray(u, v));
      if (i < 0) continue;
      const Eigen::Vector3f& al = scene.quads[i].albedo;
      ref.colour(v, u) = cv::Vec3f(al.x(), al.y(), al.z());
      ref.disparity(v, u) = static_cast<float>(1.0 / t);
      ref.object_id(v, u) = i;
    }
  return ref;
}

// Unit normal of quad i facing the camera centre C.
inline Eigen::Vector3d FacingNormal(const Quad& q, const Eigen::Vector3d& C) {
  Eigen::Vector3d n = q.normal();
  return (C - q.c).dot(n) < 0 ? Eigen::Vector3d(-n) : n;
}

// Analytic visibility of a point light (distance finite) or directional light at the true surface
// point of every foreground pixel of `ref`: 1 when n . l > 0 and no other quad blocks the segment.
inline cv::Mat1f TrueQuadVisibility(const ReferenceImage& ref, const QuadScene& scene,
                                    const Light& light) {
  cv::Mat1f out(ref.height(), ref.width(), 0.0f);
  const Camera& cam = ref.camera;
  for (int v = 0; v < ref.height(); ++v)
    for (int u = 0; u < ref.width(); ++u) {
      const int i = ref.object_id(v, u);
      if (i < 0) continue;
      const double z = IntersectQuad(scene.quads[i], cam.center(), cam.Ray(u, v));
      const Eigen::Vector3d x = cam.center() + z * cam.Ray(u, v);
      Eigen::Vector3d wi;
      double dist = kInfD;
      if (light.kind == LightKind::kDirectional) {
        wi = -light.direction.normalized();
      } else {
        wi = light.position - x;
        dist = wi.norm();
        wi /= dist;
      }
      if (FacingNormal(scene.quads[i], cam.center()).dot(wi) <= 0) continue;
      const auto [t, j] = scene.Trace(x, wi, 0.0, i);
      out(v, u) = (j < 0 || t >= dist) ? 1.0f : 0.0f;
    }
  return out;
}

// Pixels whose (2r+1)^2 neighbourhood has one truth value and one object id: away from shadow
// and silhouette boundaries, where a pixel-sampled mesh is exact up to the stated offsets.
inline cv::Mat1b InteriorMask(const cv::Mat1f& truth, const cv::Mat1i& ids, int r) {
  cv::Mat1b out(truth.rows, truth.cols, uchar{0});
  for (int v = 0; v < truth.rows; ++v)
    for (int u = 0; u < truth.cols; ++u) {
      if (ids(v, u) < 0) continue;
      bool uniform = true;
      for (int dv = -r; dv <= r && uniform; ++dv)
        for (int du = -r; du <= r && uniform; ++du) {
          const int uu = std::clamp(u + du, 0, truth.cols - 1);
          const int vv = std::clamp(v + dv, 0, truth.rows - 1);
          uniform = truth(vv, uu) == truth(v, u) && ids(vv, uu) == ids(v, u);
        }
      out(v, u) = uniform ? 255 : 0;
    }
  return out;
}

// Number of NaN / Inf entries of any float / double Mat (all channels).
inline int64_t CountNonFinite(const cv::Mat& m) {
  if (m.empty()) return 0;
  CV_Assert(m.depth() == CV_32F || m.depth() == CV_64F);
  cv::Mat flat = m.reshape(1, static_cast<int>(m.total()));
  int64_t bad = 0;
  for (int i = 0; i < flat.rows; ++i)
    for (int c = 0; c < flat.cols; ++c) {
      const double x = m.depth() == CV_32F ? flat.at<float>(i, c) : flat.at<double>(i, c);
      if (!std::isfinite(x)) ++bad;
    }
  return bad;
}

// Every floating output of a frame is finite where it must be: rgb everywhere, depth where valid
// (holes and background are +inf by contract, never NaN).
inline ::testing::AssertionResult FrameIsFinite(const Frame& f) {
  if (CountNonFinite(f.rgb) > 0)
    return ::testing::AssertionFailure() << CountNonFinite(f.rgb) << " non-finite rgb values";
  for (int v = 0; v < f.depth.rows; ++v)
    for (int u = 0; u < f.depth.cols; ++u) {
      const float z = f.depth(v, u);
      if (std::isnan(z) || z == -std::numeric_limits<float>::infinity())
        return ::testing::AssertionFailure() << "depth " << z << " at (" << u << ", " << v << ")";
      if (f.valid(v, u) && !(std::isfinite(z) && z > 0))
        return ::testing::AssertionFailure()
               << "valid pixel (" << u << ", " << v << ") has depth " << z;
    }
  return ::testing::AssertionSuccess();
}

// A mask is in [0, 1] and finite everywhere.
inline ::testing::AssertionResult MaskIsSane(const cv::Mat1f& m) {
  for (int v = 0; v < m.rows; ++v)
    for (int u = 0; u < m.cols; ++u)
      if (!(m(v, u) >= 0.0f && m(v, u) <= 1.0f))
        return ::testing::AssertionFailure()
               << "mask value " << m(v, u) << " at (" << u << ", " << v << ")";
  return ::testing::AssertionSuccess();
}

// The status is an error with `code` whose message contains every one of `parts`.
inline ::testing::AssertionResult IsError(const Status& st, absl::StatusCode code,
                                          std::initializer_list<std::string_view> parts) {
  if (st.ok()) return ::testing::AssertionFailure() << "status is OK";
  if (st.code() != code)
    return ::testing::AssertionFailure()
           << "code " << absl::StatusCodeToString(st.code()) << " (" << st.message()
           << "), expected " << absl::StatusCodeToString(code);
  for (std::string_view p : parts)
    if (std::string(st.message()).find(p) == std::string::npos)
      return ::testing::AssertionFailure()
             << "\"" << st.message() << "\" does not contain \"" << p << "\"";
  return ::testing::AssertionSuccess();
}

// A camera at `eye` with rotation R (world_to_camera [R | -R eye]), square pixels, horizontal
// field of view `fov_deg`, principal point at the centre.
inline Camera MakeCamera(int w, int h, double fov_deg, const Eigen::Vector3d& eye,
                         const Eigen::Matrix3d& R = Eigen::Matrix3d::Identity()) {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  K(0, 0) = K(1, 1) = FocalFromFov(w, fov_deg);
  K(0, 2) = 0.5 * (w - 1);
  K(1, 2) = 0.5 * (h - 1);
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  M.topLeftCorner<3, 3>() = R;
  M.topRightCorner<3, 1>() = -R * eye;
  auto cam = Camera::Create(w, h, K, M);
  EXPECT_TRUE(cam.ok()) << cam.status();
  return cam.ok() ? *cam : Camera();
}

// Angle in radians between two unit vectors, robust near 0 and pi.
inline double AngleBetween(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

}  // namespace relight::stability
