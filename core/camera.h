// Pinhole camera in OpenCV convention and its McMillan (plenoptic-warping) form.
//
// Conventions (docs/conventions.md, ARCHITECTURE.md §3):
//  - camera axes: x right, y down, z forward (into the scene);
//  - pixel (u, v) = (column, row); integer coordinates are pixel centres, pixel (0,0) covers
//    [-0.5, 0.5]^2;
//  - X_cam = R X_world + t (world_to_camera = [R | t]);
//  - McMillan form: centre of projection C = -R^T t, pixel-to-ray matrix P = R^T K^-1. The ray of
//    pixel x = [u, v, 1]^T is P x and has camera-z exactly 1, so a point at depth z is
//    X = C + z P x = C + P x / delta with generalized disparity delta = 1 / z (the paper's d / r).
// All camera algebra is in double precision.
#pragma once

#include <Eigen/Core>
#include <string>

#include "core/status.h"

namespace relight {

class Camera {
 public:
  // An empty camera (width 0); only Create / LookAt make valid ones.
  Camera() = default;

  // Validates and builds a camera. Errors (INVALID_ARGUMENT) name the field: width/height must be
  // positive, K must be finite with fx > 0, fy > 0, K[2] = [0 0 1]; world_to_camera must be finite,
  // its rotation orthonormal with determinant +1 (tolerance 1e-6) and its last row [0 0 0 1].
  static StatusOr<Camera> Create(int width, int height, const Eigen::Matrix3d& K,
                                 const Eigen::Matrix4d& world_to_camera);

  // Convenience: a camera at `eye` looking at `target`, with `up` roughly the world's up (the
  // image's y axis points away from it). Horizontal field of view in degrees, square pixels,
  // principal point at the image centre ((W-1)/2, (H-1)/2). Fails for degenerate inputs.
  static StatusOr<Camera> LookAt(int width, int height, double horizontal_fov_deg,
                                 const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                                 const Eigen::Vector3d& up);

  int width() const { return width_; }
  int height() const { return height_; }
  const Eigen::Matrix3d& K() const { return K_; }
  const Eigen::Matrix3d& R() const { return R_; }
  const Eigen::Vector3d& t() const { return t_; }
  Eigen::Matrix4d world_to_camera() const;
  Eigen::Matrix4d camera_to_world() const;

  double fx() const { return K_(0, 0); }
  double fy() const { return K_(1, 1); }

  // McMillan form.
  const Eigen::Vector3d& center() const { return C_; }        // C = -R^T t
  const Eigen::Matrix3d& P() const { return P_; }             // R^T K^-1
  const Eigen::Matrix3d& P_inverse() const { return Pinv_; }  // K R

  // World-space ray direction of pixel (u, v), not normalised: camera-z component is 1.
  Eigen::Vector3d Ray(double u, double v) const { return P_ * Eigen::Vector3d(u, v, 1.0); }
  // World point of pixel (u, v) at generalized disparity delta (= 1/z). Requires delta > 0; points
  // at infinity (delta = 0) have no finite position: use Ray().
  Eigen::Vector3d Backproject(double u, double v, double delta) const;
  // World point of pixel (u, v) at depth z along the optical axis.
  Eigen::Vector3d BackprojectDepth(double u, double v, double z) const;

  // Projects a world point. Returns (u, v, z), z = depth along the optical axis. When z <= 0 the
  // point is behind the camera (or on its plane) and u, v are meaningless (set to NaN if z == 0).
  Eigen::Vector3d Project(const Eigen::Vector3d& X) const;
  // Camera-space coordinates of a world point.
  Eigen::Vector3d ToCamera(const Eigen::Vector3d& X) const { return R_ * X + t_; }

  // Depth kinds. |P x| is the length of the pixel's ray per unit depth (>= 1 for zero skew).
  double RayLength(double u, double v) const { return Ray(u, v).norm(); }
  // z-depth <-> range (distance from C) <-> generalized disparity. Conventions at the edges:
  // disparity 0 <-> depth +inf <-> range +inf (background); non-positive depth or range maps to
  // disparity 0 (no surface). Exact to a few ulp.
  double RangeFromDepth(double u, double v, double z) const { return z * RayLength(u, v); }
  double DepthFromRange(double u, double v, double r) const { return r / RayLength(u, v); }
  static double DisparityFromDepth(double z);
  static double DepthFromDisparity(double delta);
  double DisparityFromRange(double u, double v, double r) const;
  double RangeFromDisparity(double u, double v, double delta) const;

  // Focal length in pixels used for pixel footprints: the geometric mean of fx and fy. A pixel at
  // depth z spans about z / focal_pixels() scene units.
  double focal_pixels() const;

  bool operator==(const Camera& other) const;

 private:
  void Derive();

  int width_ = 0;
  int height_ = 0;
  Eigen::Matrix3d K_ = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d R_ = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d C_ = Eigen::Vector3d::Zero();
  Eigen::Matrix3d P_ = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d Pinv_ = Eigen::Matrix3d::Identity();
};

// True when two camera centres are one point up to the double rounding of C = -R^T t: |a - b| <=
// 1e-13 max(1, |a|, |b|) (C carries a few ulps of |t|, about 1e-16 relative). The warp treats a
// coincident reference specially (it alone fills the pixels it reaches; no back-face culling).
// The bound was 1e-9 (1 + |C|): 1e-4 units at 1e5 from the origin, a real baseline in a scene
// of scale 1e-4 there (the stability suite's far-offset tabletop).
bool CentresCoincide(const Eigen::Vector3d& a, const Eigen::Vector3d& b);

// ---- Camera JSON sidecar -------------------------------------------------------------------
// {"width": W, "height": H, "K": [[fx,s,cx],[0,fy,cy],[0,0,1]], "world_to_camera": [[..] x4]}
// Row-major matrices. Optional "convention": "opencv" (default), "opengl" (then the matrix key is
// "camera_to_world" with y up, -z forward, as Blender / NeRF transforms.json), or "colmap" (OpenCV
// axes, but the top-left pixel centre is at (0.5, 0.5)). `source` names the file in errors.
StatusOr<Camera> CameraFromJson(const std::string& json, const std::string& source = "camera");
std::string CameraToJson(const Camera& camera);

// ---- Convention helpers --------------------------------------------------------------------
// OpenGL / Blender: camera_to_world with camera axes x right, y up, z backward. Our camera axes are
// the same x with y and z flipped: R_cv = diag(1,-1,-1) R_gl.
StatusOr<Camera> CameraFromOpenGL(int width, int height, const Eigen::Matrix3d& K,
                                  const Eigen::Matrix4d& camera_to_world_gl);
Eigen::Matrix4d CameraToWorldOpenGL(const Camera& camera);
// COLMAP intrinsics put the top-left pixel centre at (0.5, 0.5): cx_opencv = cx_colmap - 0.5
// (same for cy). Extrinsics are already world->camera with OpenCV axes.
Eigen::Matrix3d IntrinsicsFromColmap(const Eigen::Matrix3d& K_colmap);
Eigen::Matrix3d IntrinsicsToColmap(const Eigen::Matrix3d& K_opencv);
// Horizontal field of view (degrees) -> fx for an image `width` pixels wide: fx = W / (2
// tan(fov/2)).
double FocalFromFov(int width, double fov_deg);

}  // namespace relight
