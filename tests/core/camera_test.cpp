#include "core/camera.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

namespace relight {
namespace {

Eigen::Matrix4d RigidTransform(const Eigen::Vector3d& axis, double angle,
                               const Eigen::Vector3d& t) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
  m.topRightCorner<3, 1>() = t;
  return m;
}

Camera TestCamera() {
  Eigen::Matrix3d K;
  K << 500, 0.5, 319.5, 0, 480, 239.5, 0, 0, 1;
  auto cam = Camera::Create(640, 480, K, RigidTransform({0.3, 1, 0.2}, 0.7, {0.1, -0.4, 2.5}));
  EXPECT_TRUE(cam.ok()) << cam.status();
  return *cam;
}

TEST(CameraTest, McMillanFormMatchesDefinition) {
  const Camera cam = TestCamera();
  EXPECT_TRUE(cam.center().isApprox(-cam.R().transpose() * cam.t(), 1e-15));
  EXPECT_TRUE((cam.P() * cam.P_inverse()).isIdentity(1e-12));
  // The ray of every pixel has camera-space z exactly 1 (relative to the centre).
  const Eigen::Vector3d ray = cam.Ray(12.0, 400.0);
  EXPECT_NEAR((cam.R() * ray).z(), 1.0, 1e-14);
}

TEST(CameraTest, PixelToWorldToPixelRoundTrip) {
  const Camera cam = TestCamera();
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> uu(-0.5, 639.5), vv(-0.5, 479.5), zz(1e-3, 1e4);
  double worst_px = 0, worst_z = 0;
  for (int i = 0; i < 10000; ++i) {
    const double u = uu(rng), v = vv(rng), z = zz(rng);
    const Eigen::Vector3d X = cam.Backproject(u, v, 1.0 / z);
    const Eigen::Vector3d p = cam.Project(X);
    worst_px = std::max({worst_px, std::abs(p.x() - u), std::abs(p.y() - v)});
    worst_z = std::max(worst_z, std::abs(p.z() - z) / z);
  }
  EXPECT_LE(worst_px, 1e-9);
  EXPECT_LE(worst_z, 1e-12);
}

TEST(CameraTest, DepthRangeDisparityConversionsAreExact) {
  const Camera cam = TestCamera();
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> uu(0, 639), vv(0, 479), zz(-6, 6);
  for (int i = 0; i < 10000; ++i) {
    const double u = uu(rng), v = vv(rng), z = std::pow(10.0, zz(rng));
    const double r = cam.RangeFromDepth(u, v, z);
    const double delta = Camera::DisparityFromDepth(z);
    ASSERT_NEAR(cam.DepthFromRange(u, v, r), z, 1e-12 * z);
    ASSERT_NEAR(cam.DisparityFromRange(u, v, r), delta, 1e-12 * delta);
    ASSERT_NEAR(cam.RangeFromDisparity(u, v, delta), r, 1e-12 * r);
    ASSERT_NEAR(Camera::DepthFromDisparity(delta), z, 1e-12 * z);
    // The paper's delta = d / r with d = |P x| is the same number.
    ASSERT_NEAR(cam.RayLength(u, v) / r, delta, 1e-12 * delta);
    // Range is the Euclidean distance from the centre of projection.
    // (subtracting C cancels digits when z << |C|: allow for that)
    ASSERT_NEAR((cam.BackprojectDepth(u, v, z) - cam.center()).norm(), r,
                1e-11 * r + 1e-15 * cam.center().norm());
  }
}

TEST(CameraTest, BackgroundConventions) {
  EXPECT_EQ(Camera::DisparityFromDepth(0.0), 0.0);
  EXPECT_EQ(Camera::DisparityFromDepth(-1.0), 0.0);
  EXPECT_EQ(Camera::DisparityFromDepth(INFINITY), 0.0);
  EXPECT_EQ(Camera::DisparityFromDepth(NAN), 0.0);
  EXPECT_TRUE(std::isinf(Camera::DepthFromDisparity(0.0)));
  const Camera cam = TestCamera();
  EXPECT_EQ(cam.DisparityFromRange(1, 1, 0.0), 0.0);
  EXPECT_TRUE(std::isinf(cam.RangeFromDisparity(1, 1, 0.0)));
}

TEST(CameraTest, PixelCentreConvention) {
  // Principal point at ((W-1)/2, (H-1)/2) puts the optical axis through the image centre.
  auto cam = Camera::LookAt(4, 2, 90.0, {0, 0, 0}, {0, 0, 1}, {0, -1, 0});
  ASSERT_TRUE(cam.ok());
  const Eigen::Vector3d p = cam->Project({0, 0, 5});
  EXPECT_DOUBLE_EQ(p.x(), 1.5);
  EXPECT_DOUBLE_EQ(p.y(), 0.5);
  // 90 degrees over 4 pixels: fx = 2; the image's left edge (u = -0.5) is at 45 degrees.
  EXPECT_DOUBLE_EQ(cam->fx(), 2.0);
  const Eigen::Vector3d edge = cam->Ray(-0.5, 0.5);
  EXPECT_NEAR(edge.x() / edge.z(), -1.0, 1e-15);
}

TEST(CameraTest, LookAtAxes) {
  // Looking down +x with world z up: image x right = world -y, image y down = world -z.
  auto cam = Camera::LookAt(100, 100, 60.0, {0, 0, 0}, {1, 0, 0}, {0, 0, 1});
  ASSERT_TRUE(cam.ok());
  EXPECT_TRUE(cam->R().row(0).transpose().isApprox(Eigen::Vector3d(0, -1, 0)));
  EXPECT_TRUE(cam->R().row(1).transpose().isApprox(Eigen::Vector3d(0, 0, -1)));
  EXPECT_TRUE(cam->R().row(2).transpose().isApprox(Eigen::Vector3d(1, 0, 0)));
  // A point above the axis projects above the centre (smaller v).
  EXPECT_LT(cam->Project({5, 0, 1}).y(), 49.5);
}

TEST(CameraTest, RejectsInvalidCameras) {
  Eigen::Matrix3d K;
  K << 100, 0, 50, 0, 100, 50, 0, 0, 1;
  const Eigen::Matrix4d I = Eigen::Matrix4d::Identity();
  auto expect_error = [](const StatusOr<Camera>& c, const std::string& needle) {
    ASSERT_FALSE(c.ok());
    EXPECT_EQ(c.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(c.status().message().find(needle), std::string::npos) << c.status().message();
  };
  expect_error(Camera::Create(0, 10, K, I), "camera.width");
  expect_error(Camera::Create(10, -1, K, I), "camera.height");
  Eigen::Matrix3d bad = K;
  bad(0, 0) = 0;
  expect_error(Camera::Create(10, 10, bad, I), "fx");
  bad = K;
  bad(1, 1) = -3;
  expect_error(Camera::Create(10, 10, bad, I), "fy");
  bad = K;
  bad(0, 2) = NAN;
  expect_error(Camera::Create(10, 10, bad, I), "NaN");
  // Focal lengths whose K^-1 or rays leave double range (fx = fy = 1e-170: det underflows to 0,
  // P was inf/NaN and the camera saw nothing), and their limits, which stay exact.
  for (double f : {1e-170, 1e-7, 1e13, 1e200}) {
    bad = K;
    bad(0, 0) = bad(1, 1) = f;
    expect_error(Camera::Create(10, 10, bad, I), "camera.K fx and fy");
  }
  bad = K;
  bad(0, 2) = 1e13;
  expect_error(Camera::Create(10, 10, bad, I), "cx and cy");
  for (double f : {1e-6, 1e12}) {
    Eigen::Matrix3d edge = K;
    edge(0, 0) = edge(1, 1) = f;
    auto cam = Camera::Create(10, 10, edge, I);
    ASSERT_TRUE(cam.ok()) << cam.status();
    EXPECT_TRUE(cam->P().allFinite() && cam->P_inverse().allFinite());
    const double residual =
        (cam->P() * cam->P_inverse() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    EXPECT_LE(residual, 1e-14 * cam->P().norm() * cam->P_inverse().norm()) << f;
    EXPECT_DOUBLE_EQ(cam->focal_pixels(), f);
    const Eigen::Vector3d ray = cam->Ray(9.5, 9.5);
    EXPECT_TRUE(ray.allFinite() && ray.norm() > 0 && std::isfinite(ray.norm())) << f;
  }
  Eigen::Matrix4d scaled = I;
  scaled(0, 0) = 2;
  expect_error(Camera::Create(10, 10, K, scaled), "orthonormal");
  Eigen::Matrix4d mirror = I;
  mirror(2, 2) = -1;
  expect_error(Camera::Create(10, 10, K, mirror), "determinant");
  Eigen::Matrix4d nan = I;
  nan(1, 3) = NAN;
  expect_error(Camera::Create(10, 10, K, nan), "world_to_camera");
}

TEST(CameraTest, JsonRoundTripIsExact) {
  const Camera cam = TestCamera();
  auto back = CameraFromJson(CameraToJson(cam));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_TRUE(*back == cam);
}

TEST(CameraTest, JsonErrorsNameTheField) {
  auto missing =
      CameraFromJson(R"({"width": 4, "height": 4, "K": [[1,0,0],[0,1,0],[0,0,1]]})", "cam.json");
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("cam.json"), std::string::npos);
  EXPECT_NE(missing.status().message().find("world_to_camera"), std::string::npos);
  auto garbage = CameraFromJson("{not json", "x.json");
  ASSERT_FALSE(garbage.ok());
  EXPECT_NE(garbage.status().message().find("x.json"), std::string::npos);
  auto bad_fx = CameraFromJson(
      R"({"width": 4, "height": 4, "K": [[0,0,0],[0,1,0],[0,0,1]],
          "world_to_camera": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]})",
      "c.json");
  ASSERT_FALSE(bad_fx.ok());
  EXPECT_NE(bad_fx.status().message().find("fx"), std::string::npos);
}

// Coincident centres: equal up to the rounding of C = -R^T t, at any distance from the origin;
// never a real baseline. 1e-4 beside a centre 1.4e5 from the origin is a whole unit of a scene of
// scale 1e-4 (the stability suite's far offset): the old bound, 1e-9 (1 + |C|), called it the
// same point.
TEST(CameraTest, CentresCoincideOnlyUpToRounding) {
  const Eigen::Vector3d far(-6e4, 8e4, 1e-4), near(0.3, -0.2, 2.0);
  EXPECT_FALSE(CentresCoincide(far, far + Eigen::Vector3d(1e-4, 0, 0)));
  EXPECT_FALSE(CentresCoincide(far, far + Eigen::Vector3d(0, 0, 1e-6)));
  EXPECT_FALSE(CentresCoincide(near, near + Eigen::Vector3d(1e-9, 0, 0)));
  EXPECT_TRUE(CentresCoincide(far, far));
  // The same camera built two ways (centre from -R^T t after a round trip through JSON).
  const Camera c = *Camera::LookAt(64, 48, 50, far, far + Eigen::Vector3d(1e-3, 2e-3, -1e-3),
                                   Eigen::Vector3d(0, 0, 1));
  const auto back = CameraFromJson(CameraToJson(c));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_TRUE(CentresCoincide(c.center(), back->center()));
  EXPECT_TRUE(CentresCoincide(c.center(), far));
}

TEST(CameraTest, OpenGLConventionKnownValue) {
  // An OpenGL camera at (0, 0, 5) with identity rotation looks down world -z, y up.
  Eigen::Matrix4d c2w = Eigen::Matrix4d::Identity();
  c2w(2, 3) = 5;
  Eigen::Matrix3d K;
  K << 100, 0, 49.5, 0, 100, 49.5, 0, 0, 1;
  auto cam = CameraFromOpenGL(100, 100, K, c2w);
  ASSERT_TRUE(cam.ok()) << cam.status();
  EXPECT_TRUE(cam->center().isApprox(Eigen::Vector3d(0, 0, 5)));
  // The origin is straight ahead at depth 5.
  const Eigen::Vector3d p = cam->Project({0, 0, 0});
  EXPECT_NEAR(p.x(), 49.5, 1e-12);
  EXPECT_NEAR(p.y(), 49.5, 1e-12);
  EXPECT_NEAR(p.z(), 5.0, 1e-12);
  // World +y (OpenGL up) appears above the centre: smaller v.
  EXPECT_LT(cam->Project({0, 1, 0}).y(), 49.5);
  EXPECT_TRUE(CameraToWorldOpenGL(*cam).isApprox(c2w, 1e-15));
  // A transposed (column-major) matrix: its rotation block is still orthonormal, so only the last
  // row can tell; it would put the camera at the origin with the inverse rotation.
  const auto transposed = CameraFromOpenGL(100, 100, K, Eigen::Matrix4d(c2w.transpose()));
  EXPECT_EQ(transposed.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(std::string(transposed.status().message()).find("last row"), std::string::npos);
  // Through JSON with the "opengl" convention.
  auto json = CameraFromJson(R"({"width": 100, "height": 100, "convention": "opengl",
      "K": [[100,0,49.5],[0,100,49.5],[0,0,1]],
      "camera_to_world": [[1,0,0,0],[0,1,0,0],[0,0,1,5],[0,0,0,1]]})");
  ASSERT_TRUE(json.ok()) << json.status();
  EXPECT_TRUE(json->world_to_camera().isApprox(cam->world_to_camera()));
}

TEST(CameraTest, ColmapConventionKnownValue) {
  Eigen::Matrix3d K;
  K << 100, 0, 50, 0, 100, 40, 0, 0, 1;  // COLMAP: image 100x80, centre at (50, 40)
  const Eigen::Matrix3d cv = IntrinsicsFromColmap(K);
  EXPECT_EQ(cv(0, 2), 49.5);
  EXPECT_EQ(cv(1, 2), 39.5);
  EXPECT_TRUE(IntrinsicsToColmap(cv) == K);
  auto json = CameraFromJson(R"({"width": 100, "height": 80, "convention": "colmap",
      "K": [[100,0,50],[0,100,40],[0,0,1]],
      "world_to_camera": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]})");
  ASSERT_TRUE(json.ok()) << json.status();
  EXPECT_EQ(json->K()(0, 2), 49.5);
}

TEST(CameraTest, FocalFromFov) {
  EXPECT_NEAR(FocalFromFov(512, 90.0), 256.0, 1e-12);
  EXPECT_NEAR(FocalFromFov(100, 60.0), 50.0 / std::tan(M_PI / 6), 1e-12);
}

}  // namespace
}  // namespace relight
