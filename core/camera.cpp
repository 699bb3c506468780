#include "core/camera.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/core.hpp>
#include <sstream>

namespace relight {
namespace {

constexpr double kRotationTolerance = 1e-6;
constexpr double kMinFocalPixels = 1e-6;
constexpr double kMaxFocalPixels = 1e12;

bool AllFinite(const Eigen::MatrixXd& m) { return m.allFinite(); }

}  // namespace

StatusOr<Camera> Camera::Create(int width, int height, const Eigen::Matrix3d& K,
                                const Eigen::Matrix4d& world_to_camera) {
  if (width <= 0)
    return absl::InvalidArgumentError(absl::StrCat("camera.width must be > 0, got ", width));
  if (height <= 0)
    return absl::InvalidArgumentError(absl::StrCat("camera.height must be > 0, got ", height));
  if (!AllFinite(K)) return absl::InvalidArgumentError("camera.K has a NaN or Inf entry");
  if (!(K(0, 0) > 0))
    return absl::InvalidArgumentError(absl::StrCat("camera.K fx must be > 0, got ", K(0, 0)));
  if (!(K(1, 1) > 0))
    return absl::InvalidArgumentError(absl::StrCat("camera.K fy must be > 0, got ", K(1, 1)));
  if (K(1, 0) != 0 || K(2, 0) != 0 || K(2, 1) != 0 || K(2, 2) != 1)
    return absl::InvalidArgumentError("camera.K must be upper triangular with K[2] = [0, 0, 1]");
  // Pixels. Within these ranges K's determinant, inverse and the rays P x (|x| up to 2^24) stay
  // far inside double range; beyond them K^-1 overflowed (fx = fy = 1e-170: det = 0, P = inf) or
  // the rays' norms did, and the camera saw nothing without an error. The range still spans
  // fields of view from 1e-10 degrees to within 1e-10 of 180 for images of 1 to 1e6 pixels.
  if (!(K(0, 0) >= kMinFocalPixels && K(0, 0) <= kMaxFocalPixels) ||
      !(K(1, 1) >= kMinFocalPixels && K(1, 1) <= kMaxFocalPixels))
    return absl::InvalidArgumentError(absl::StrCat("camera.K fx and fy must be in [",
                                                   kMinFocalPixels, ", ", kMaxFocalPixels,
                                                   "] pixels, got ", K(0, 0), " and ", K(1, 1)));
  if (!(std::abs(K(0, 1)) <= kMaxFocalPixels && std::abs(K(0, 2)) <= kMaxFocalPixels &&
        std::abs(K(1, 2)) <= kMaxFocalPixels))
    return absl::InvalidArgumentError(
        absl::StrCat("camera.K skew, cx and cy must be within +-", kMaxFocalPixels, " pixels"));
  if (!AllFinite(world_to_camera))
    return absl::InvalidArgumentError("camera.world_to_camera has a NaN or Inf entry");
  if (world_to_camera(3, 0) != 0 || world_to_camera(3, 1) != 0 || world_to_camera(3, 2) != 0 ||
      world_to_camera(3, 3) != 1)
    return absl::InvalidArgumentError("camera.world_to_camera last row must be [0, 0, 0, 1]");
  const Eigen::Matrix3d R = world_to_camera.topLeftCorner<3, 3>();
  const double orth = (R * R.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (orth > kRotationTolerance)
    return absl::InvalidArgumentError(
        absl::StrCat("camera.world_to_camera rotation is not orthonormal (max |R R^T - I| = ", orth,
                     "); scale and shear are not allowed"));
  if (R.determinant() < 0)
    return absl::InvalidArgumentError(
        "camera.world_to_camera rotation has determinant -1 (a reflection); check the axis "
        "convention (x right, y down, z forward)");
  Camera cam;
  cam.width_ = width;
  cam.height_ = height;
  cam.K_ = K;
  cam.R_ = R;
  cam.t_ = world_to_camera.topRightCorner<3, 1>();
  cam.Derive();
  return cam;
}

StatusOr<Camera> Camera::LookAt(int width, int height, double horizontal_fov_deg,
                                const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                                const Eigen::Vector3d& up) {
  if (!(horizontal_fov_deg > 0 && horizontal_fov_deg < 180))
    return absl::InvalidArgumentError("camera.fov must be in (0, 180) degrees");
  const Eigen::Vector3d forward = target - eye;
  if (!(forward.norm() > 0) || !forward.allFinite())
    return absl::InvalidArgumentError("camera.look_at: eye and target coincide");
  const Eigen::Vector3d z = forward.normalized();
  // Right-handed camera frame: x right = forward x up, y down = forward x right.
  Eigen::Vector3d x = z.cross(up);
  if (!(x.norm() > 1e-12))
    return absl::InvalidArgumentError("camera.look_at: up is parallel to the view");
  x.normalize();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d R;
  R.row(0) = x.transpose();
  R.row(1) = y.transpose();
  R.row(2) = z.transpose();
  Eigen::Matrix4d w2c = Eigen::Matrix4d::Identity();
  w2c.topLeftCorner<3, 3>() = R;
  w2c.topRightCorner<3, 1>() = -R * eye;
  const double f = FocalFromFov(width, horizontal_fov_deg);
  Eigen::Matrix3d K;
  K << f, 0, 0.5 * (width - 1), 0, f, 0.5 * (height - 1), 0, 0, 1;
  return Create(width, height, K, w2c);
}

void Camera::Derive() {
  C_ = -R_.transpose() * t_;
  P_ = R_.transpose() * K_.inverse();
  Pinv_ = K_ * R_;
}

Eigen::Matrix4d Camera::world_to_camera() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = R_;
  m.topRightCorner<3, 1>() = t_;
  return m;
}

Eigen::Matrix4d Camera::camera_to_world() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = R_.transpose();
  m.topRightCorner<3, 1>() = C_;
  return m;
}

Eigen::Vector3d Camera::Backproject(double u, double v, double delta) const {
  return C_ + Ray(u, v) / delta;
}

Eigen::Vector3d Camera::BackprojectDepth(double u, double v, double z) const {
  return C_ + Ray(u, v) * z;
}

Eigen::Vector3d Camera::Project(const Eigen::Vector3d& X) const {
  const Eigen::Vector3d y = Pinv_ * (X - C_);  // = K (R X + t)
  const double z = y.z();
  if (z == 0) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    return {nan, nan, 0.0};
  }
  return {y.x() / z, y.y() / z, z};
}

double Camera::DisparityFromDepth(double z) {
  // Background: z <= 0 (no surface), z = inf or NaN.
  if (!(z > 0) || std::isinf(z)) return 0.0;
  return 1.0 / z;
}

double Camera::DepthFromDisparity(double delta) {
  if (!(delta > 0)) return std::numeric_limits<double>::infinity();
  return 1.0 / delta;
}

double Camera::DisparityFromRange(double u, double v, double r) const {
  if (!(r > 0) || std::isinf(r)) return 0.0;
  return RayLength(u, v) / r;
}

double Camera::RangeFromDisparity(double u, double v, double delta) const {
  if (!(delta > 0)) return std::numeric_limits<double>::infinity();
  return RayLength(u, v) / delta;
}

double Camera::focal_pixels() const { return std::sqrt(fx()) * std::sqrt(fy()); }

bool Camera::operator==(const Camera& o) const {
  return width_ == o.width_ && height_ == o.height_ && K_ == o.K_ && R_ == o.R_ && t_ == o.t_;
}

bool CentresCoincide(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return (a - b).norm() <= 1e-13 * std::max({1.0, a.norm(), b.norm()});
}

double FocalFromFov(int width, double fov_deg) {
  return 0.5 * width / std::tan(0.5 * fov_deg * M_PI / 180.0);
}

// ---- JSON ------------------------------------------------------------------------------------
namespace {

StatusOr<Eigen::MatrixXd> ReadMatrix(const cv::FileNode& node, int rows, int cols,
                                     const std::string& source, const char* key) {
  if (node.empty() || !node.isSeq() || static_cast<int>(node.size()) != rows)
    return absl::InvalidArgumentError(
        absl::StrCat(source, ": \"", key, "\" must be a ", rows, "x", cols, " array of rows"));
  Eigen::MatrixXd m(rows, cols);
  for (int r = 0; r < rows; ++r) {
    const cv::FileNode row = node[r];
    if (!row.isSeq() || static_cast<int>(row.size()) != cols)
      return absl::InvalidArgumentError(
          absl::StrCat(source, ": \"", key, "\" row ", r, " must have ", cols, " numbers"));
    for (int c = 0; c < cols; ++c) {
      const cv::FileNode e = row[c];
      if (!e.isReal() && !e.isInt())
        return absl::InvalidArgumentError(
            absl::StrCat(source, ": \"", key, "\"[", r, "][", c, "] is not a number"));
      m(r, c) = static_cast<double>(e);
    }
  }
  return m;
}

}  // namespace

StatusOr<Camera> CameraFromJson(const std::string& json, const std::string& source) {
  cv::FileStorage fs;
  try {
    if (!fs.open(json,
                 cv::FileStorage::READ | cv::FileStorage::MEMORY | cv::FileStorage::FORMAT_JSON))
      return absl::InvalidArgumentError(absl::StrCat(source, ": not valid camera JSON"));
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat(source, ": not valid camera JSON (", e.msg, ")"));
  }
  const cv::FileNode root = fs.root();
  if (!root.isMap())
    return absl::InvalidArgumentError(absl::StrCat(source, ": camera JSON must be an object"));
  auto read_int = [&](const char* key) -> StatusOr<int> {
    const cv::FileNode n = root[key];
    if (n.empty() || !n.isInt())
      return absl::InvalidArgumentError(absl::StrCat(source, ": \"", key, "\" must be an integer"));
    return static_cast<int>(n);
  };
  RELIGHT_ASSIGN_OR_RETURN(const int width, read_int("width"));
  RELIGHT_ASSIGN_OR_RETURN(const int height, read_int("height"));
  RELIGHT_ASSIGN_OR_RETURN(Eigen::MatrixXd K, ReadMatrix(root["K"], 3, 3, source, "K"));
  std::string convention = "opencv";
  if (!root["convention"].empty()) convention = static_cast<std::string>(root["convention"]);
  StatusOr<Camera> cam = absl::InvalidArgumentError("unset");
  if (convention == "opencv" || convention == "colmap") {
    RELIGHT_ASSIGN_OR_RETURN(Eigen::MatrixXd w2c,
                             ReadMatrix(root["world_to_camera"], 4, 4, source, "world_to_camera"));
    const Eigen::Matrix3d K3 =
        convention == "colmap" ? IntrinsicsFromColmap(K) : Eigen::Matrix3d(K);
    cam = Camera::Create(width, height, K3, w2c);
  } else if (convention == "opengl") {
    RELIGHT_ASSIGN_OR_RETURN(Eigen::MatrixXd c2w,
                             ReadMatrix(root["camera_to_world"], 4, 4, source, "camera_to_world"));
    cam = CameraFromOpenGL(width, height, K, c2w);
  } else {
    return absl::InvalidArgumentError(absl::StrCat(
        source, ": \"convention\" must be \"opencv\", \"opengl\" or \"colmap\", got \"", convention,
        "\""));
  }
  if (!cam.ok())
    return absl::InvalidArgumentError(absl::StrCat(source, ": ", cam.status().message()));
  return cam;
}

std::string CameraToJson(const Camera& camera) {
  std::ostringstream os;
  os.precision(17);
  auto row = [&](const auto& m, int r, int cols) {
    os << "[";
    for (int c = 0; c < cols; ++c) os << (c ? ", " : "") << m(r, c);
    os << "]";
  };
  os << "{\n  \"width\": " << camera.width() << ",\n  \"height\": " << camera.height()
     << ",\n  \"K\": [";
  for (int r = 0; r < 3; ++r) {
    if (r) os << ", ";
    row(camera.K(), r, 3);
  }
  os << "],\n  \"world_to_camera\": [";
  const Eigen::Matrix4d w2c = camera.world_to_camera();
  for (int r = 0; r < 4; ++r) {
    if (r) os << ", ";
    row(w2c, r, 4);
  }
  os << "]\n}\n";
  return os.str();
}

// ---- Conventions -----------------------------------------------------------------------------
StatusOr<Camera> CameraFromOpenGL(int width, int height, const Eigen::Matrix3d& K,
                                  const Eigen::Matrix4d& camera_to_world_gl) {
  if (!camera_to_world_gl.allFinite())
    return absl::InvalidArgumentError("camera.camera_to_world has a NaN or Inf entry");
  // A transposed (column-major) matrix still has an orthonormal top-left block; only its last row
  // tells: it would put the camera at the origin with the inverse rotation, silently.
  if (camera_to_world_gl(3, 0) != 0 || camera_to_world_gl(3, 1) != 0 ||
      camera_to_world_gl(3, 2) != 0 || camera_to_world_gl(3, 3) != 1)
    return absl::InvalidArgumentError(
        "camera.camera_to_world last row must be [0, 0, 0, 1] (is the matrix transposed?)");
  // X_world = R_c2w X_gl + C, and X_gl = F X_cv with F = diag(1, -1, -1).
  const Eigen::Matrix3d F = Eigen::Vector3d(1, -1, -1).asDiagonal();
  const Eigen::Matrix3d R_c2w = camera_to_world_gl.topLeftCorner<3, 3>();
  const Eigen::Vector3d C = camera_to_world_gl.topRightCorner<3, 1>();
  const Eigen::Matrix3d R = F * R_c2w.transpose();  // world -> cv camera
  Eigen::Matrix4d w2c = Eigen::Matrix4d::Identity();
  w2c.topLeftCorner<3, 3>() = R;
  w2c.topRightCorner<3, 1>() = -R * C;
  return Camera::Create(width, height, K, w2c);
}

Eigen::Matrix4d CameraToWorldOpenGL(const Camera& camera) {
  const Eigen::Matrix3d F = Eigen::Vector3d(1, -1, -1).asDiagonal();
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = camera.R().transpose() * F;
  m.topRightCorner<3, 1>() = camera.center();
  return m;
}

Eigen::Matrix3d IntrinsicsFromColmap(const Eigen::Matrix3d& K_colmap) {
  Eigen::Matrix3d K = K_colmap;
  K(0, 2) -= 0.5;
  K(1, 2) -= 0.5;
  return K;
}

Eigen::Matrix3d IntrinsicsToColmap(const Eigen::Matrix3d& K_opencv) {
  Eigen::Matrix3d K = K_opencv;
  K(0, 2) += 0.5;
  K(1, 2) += 0.5;
  return K;
}

}  // namespace relight
