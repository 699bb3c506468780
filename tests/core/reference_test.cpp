#include "core/reference.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <random>

namespace relight {
namespace {

// gtest only (no gmock): message contains the substring.
::testing::AssertionResult Contains(std::string_view text, std::string_view sub) {
  if (text.find(sub) != std::string_view::npos) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "\"" << text << "\" does not contain \"" << sub << "\"";
}

constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

Camera TestCamera(int w = 5, int h = 4) {
  auto cam = Camera::LookAt(w, h, 60.0, {0.3, -0.2, -3.0}, {0, 0, 0}, {0, -1, 0});
  EXPECT_TRUE(cam.ok()) << cam.status();
  return *cam;
}

// A small valid reference: every plane present, disparity 0.25..0.5, one background pixel.
ReferenceImage TestRef(int w = 5, int h = 4) {
  ReferenceImage r;
  r.name = "test.exr";
  r.camera = TestCamera(w, h);
  r.colour.create(h, w);
  r.disparity.create(h, w);
  r.albedo.create(h, w);
  r.normals.create(h, w);
  r.coverage.create(h, w);
  r.object_id.create(h, w);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      r.colour(v, u) = cv::Vec3f(0.1f * u, 0.2f * v, 0.5f);
      r.disparity(v, u) = 0.25f + 0.01f * (u + w * v);
      r.albedo(v, u) = cv::Vec3f(0.5f, 0.5f, 0.5f);
      r.normals(v, u) = cv::Vec3f(0, 0, -1);
      r.coverage(v, u) = 1.0f;
      r.object_id(v, u) = u % 2;
    }
  r.disparity(0, 0) = 0.0f;
  r.object_id(0, 0) = -1;
  return r;
}

TEST(ValidateReferenceTest, AcceptsValidReference) {
  ReferenceImage r = TestRef();
  int masked = -1;
  ASSERT_TRUE(ValidateReference(r, {}, &masked).ok());
  EXPECT_EQ(masked, 0);
}

TEST(ValidateReferenceTest, SizeMismatchNamesPlaneAndSizes) {
  ReferenceImage r = TestRef();
  r.colour = cv::Mat3f(3, 4, cv::Vec3f(0, 0, 0));
  const Status st = ValidateReference(r);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(
      Contains(std::string(st.message()), "test.exr: plane 'colour' is 4x3 but the camera is 5x4"));

  ReferenceImage r2 = TestRef();
  r2.normals = cv::Mat3f(4, 6, cv::Vec3f(0, 0, 0));
  EXPECT_TRUE(Contains(std::string(ValidateReference(r2).message()),
                       "plane 'normals' is 6x4 but the camera is 5x4"));

  ReferenceImage r3 = TestRef();
  r3.disparity.release();
  EXPECT_TRUE(
      Contains(std::string(ValidateReference(r3).message()), "plane 'disparity' is missing"));
}

TEST(ValidateReferenceTest, NonFiniteIsAnErrorNamingPlaneAndPixel) {
  ReferenceImage r = TestRef();
  r.colour(1, 2)[1] = kNaN;
  Status st = ValidateReference(r);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(
      Contains(std::string(st.message()), "test.exr: plane 'colour' is NaN at pixel (2, 1)"));

  ReferenceImage r2 = TestRef();
  r2.disparity(3, 4) = kInf;
  EXPECT_TRUE(Contains(std::string(ValidateReference(r2).message()),
                       "plane 'disparity' is +inf at pixel (4, 3)"));

  ReferenceImage r3 = TestRef();
  r3.albedo(2, 0)[2] = -kInf;
  EXPECT_TRUE(Contains(std::string(ValidateReference(r3).message()),
                       "plane 'albedo' is -inf at pixel (0, 2)"));

  // The first bad pixel in row-major order is named.
  ReferenceImage r4 = TestRef();
  r4.colour(3, 0)[0] = kNaN;
  r4.colour(2, 4)[0] = kNaN;
  EXPECT_TRUE(Contains(std::string(ValidateReference(r4).message()), "at pixel (4, 2)"));
}

TEST(ValidateReferenceTest, MaskModeTurnsNonFinitePixelsIntoBackground) {
  ReferenceImage r = TestRef();
  r.colour(1, 2)[0] = kNaN;
  r.disparity(3, 4) = kInf;
  r.normals(2, 1)[1] = kNaN;
  const ReferenceImage before = TestRef();
  ValidationOptions opt;
  opt.mask_non_finite = true;
  int masked = 0;
  ASSERT_TRUE(ValidateReference(r, opt, &masked).ok());
  EXPECT_EQ(masked, 3);
  for (int v = 0; v < r.height(); ++v)
    for (int u = 0; u < r.width(); ++u) {
      const bool bad = (u == 2 && v == 1) || (u == 4 && v == 3) || (u == 1 && v == 2);
      if (bad) {
        EXPECT_EQ(r.disparity(v, u), 0.0f);
        EXPECT_EQ(r.colour(v, u), cv::Vec3f(0, 0, 0));
        EXPECT_EQ(r.normals(v, u), cv::Vec3f(0, 0, 0));
        EXPECT_EQ(r.object_id(v, u), -1);
        EXPECT_FALSE(r.IsForeground(u, v));
      } else {
        EXPECT_EQ(r.disparity(v, u), before.disparity(v, u));
        EXPECT_EQ(r.colour(v, u), before.colour(v, u));
      }
    }
}

TEST(ValidateReferenceTest, NegativeDisparityIsAlwaysAnError) {
  ReferenceImage r = TestRef();
  r.disparity(2, 3) = -0.5f;
  ValidationOptions opt;
  opt.mask_non_finite = true;
  const Status st = ValidateReference(r, opt);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(
      Contains(std::string(st.message()), "plane 'disparity' is negative (-0.5) at pixel (3, 2)"));
}

TEST(ValidateReferenceTest, QuantumMustBeFiniteAndNonNegative) {
  ReferenceImage r = TestRef();
  r.depth_quantum = 1e-3;
  EXPECT_TRUE(ValidateReference(r).ok());
  r.depth_quantum = -1e-3;
  EXPECT_TRUE(Contains(std::string(ValidateReference(r).message()), "depth_quantum must be"));
  r.depth_quantum = 0;
  r.disparity_quantum = NAN;
  const Status st = ValidateReference(r);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(Contains(std::string(st.message()), "disparity_quantum must be"));
}

TEST(ValidateReferenceTest, ObjectIdBelowMinusOneIsAnError) {
  ReferenceImage r = TestRef();
  r.object_id(1, 1) = -7;
  EXPECT_TRUE(Contains(std::string(ValidateReference(r).message()),
                       "plane 'object_id' is -7 at pixel (1, 1)"));
}

TEST(ValidateReferenceTest, SizeLimitsAreResourceExhausted) {
  ReferenceImage r = TestRef();
  ValidationOptions opt;
  opt.max_pixels = 19;  // 5 x 4 = 20
  Status st = ValidateReference(r, opt);
  EXPECT_EQ(st.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_TRUE(Contains(std::string(st.message()),
                       "test.exr: image size 5x4 (20 pixels) exceeds the limit of 19"));
  opt.max_pixels = 20;
  EXPECT_TRUE(ValidateReference(r, opt).ok());
  opt.max_side = 4;
  st = ValidateReference(r, opt);
  EXPECT_EQ(st.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_TRUE(Contains(std::string(st.message()), "exceeds the limit of 4 pixels per side"));
}

TEST(CheckDepthPlaneTest, Policies) {
  cv::Mat1f z(2, 3, 2.0f);
  z(0, 1) = 0.0f;  // background
  z(1, 2) = kInf;  // background
  EXPECT_TRUE(CheckDepthPlane(z, DepthKind::kZDepth, "a.exr", "Z").ok());
  EXPECT_TRUE(CheckDepthPlane(z, DepthKind::kRange, "a.exr", "Z").ok());
  // +inf disparity is not background.
  Status st = CheckDepthPlane(z, DepthKind::kDisparity, "a.exr", "disparity");
  EXPECT_TRUE(
      Contains(std::string(st.message()), "a.exr: channel 'disparity' is +inf at pixel (2, 1)"));

  cv::Mat1f neg = z.clone();
  neg(1, 0) = -1.5f;
  ValidationOptions mask;
  mask.mask_non_finite = true;
  st = CheckDepthPlane(neg, DepthKind::kZDepth, "a.exr", "Z", mask);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(
      Contains(std::string(st.message()), "a.exr: channel 'Z' is negative (-1.5) at pixel (0, 1)"));

  cv::Mat1f nan = z.clone();
  nan(0, 2) = kNaN;
  nan(1, 1) = -kInf;
  st = CheckDepthPlane(nan, DepthKind::kZDepth, "a.exr", "Z");
  EXPECT_TRUE(Contains(std::string(st.message()), "channel 'Z' is NaN at pixel (2, 0)"));
  ASSERT_TRUE(CheckDepthPlane(nan, DepthKind::kZDepth, "a.exr", "Z", mask).ok());
  EXPECT_TRUE(std::isnan(nan(0, 2)));
  EXPECT_TRUE(std::isnan(nan(1, 1)));  // -inf -> NaN so the pixel is masked and counted
  EXPECT_EQ(nan(1, 2), kInf);          // background untouched
}

TEST(DepthConversionTest, DisparityFromEachKindMatchesIndependentGeometry) {
  const Camera cam = TestCamera(7, 5);
  const Eigen::Matrix3d Kinv = cam.K().inverse();
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> dist(0.5, 20.0);
  cv::Mat1f z(5, 7), r(5, 7);
  for (int v = 0; v < 5; ++v)
    for (int u = 0; u < 7; ++u) {
      z(v, u) = static_cast<float>(dist(rng));
      r(v, u) = static_cast<float>(dist(rng));
    }
  const cv::Mat1f dz = DisparityFromDepthPlane(z, DepthKind::kZDepth, cam);
  const cv::Mat1f dr = DisparityFromDepthPlane(r, DepthKind::kRange, cam);
  const cv::Mat1f dd = DisparityFromDepthPlane(z, DepthKind::kDisparity, cam);
  for (int v = 0; v < 5; ++v)
    for (int u = 0; u < 7; ++u) {
      EXPECT_FLOAT_EQ(dz(v, u), static_cast<float>(1.0 / z(v, u)));
      // Range: the world point at distance r along the pixel's unit ray, then its camera z.
      const Eigen::Vector3d ray_cam = Kinv * Eigen::Vector3d(u, v, 1);
      const Eigen::Vector3d X =
          cam.center() + cam.R().transpose() * ray_cam.normalized() * double{r(v, u)};
      const double zc = cam.ToCamera(X).z();
      EXPECT_NEAR(dr(v, u), 1.0 / zc, 1e-6 / zc);
      EXPECT_EQ(dd(v, u), z(v, u));
    }
}

TEST(DepthConversionTest, BackgroundAndNaN) {
  const Camera cam = TestCamera(3, 1);
  cv::Mat1f z(1, 3);
  z(0, 0) = 0.0f;
  z(0, 1) = kInf;
  z(0, 2) = kNaN;
  for (DepthKind k : {DepthKind::kZDepth, DepthKind::kRange}) {
    const cv::Mat1f d = DisparityFromDepthPlane(z, k, cam);
    EXPECT_EQ(d(0, 0), 0.0f);
    EXPECT_EQ(d(0, 1), 0.0f);
    EXPECT_TRUE(std::isnan(d(0, 2)));
  }
  cv::Mat1f d(1, 3, 0.0f);
  d(0, 1) = 0.5f;
  const cv::Mat1f back_z = DepthPlaneFromDisparity(d, DepthKind::kZDepth, cam);
  EXPECT_EQ(back_z(0, 0), kInf);
  EXPECT_EQ(back_z(0, 1), 2.0f);
  EXPECT_EQ(DepthPlaneFromDisparity(d, DepthKind::kRange, cam)(0, 0), kInf);
  EXPECT_EQ(DepthPlaneFromDisparity(d, DepthKind::kDisparity, cam)(0, 0), 0.0f);
}

TEST(DepthConversionTest, RoundTripWithinTwoUlp) {
  const Camera cam = TestCamera(16, 9);
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> dist(0.01f, 4.0f);
  cv::Mat1f d(9, 16);
  for (int v = 0; v < 9; ++v)
    for (int u = 0; u < 16; ++u) d(v, u) = dist(rng);
  for (DepthKind k : {DepthKind::kZDepth, DepthKind::kRange, DepthKind::kDisparity}) {
    const cv::Mat1f back = DisparityFromDepthPlane(DepthPlaneFromDisparity(d, k, cam), k, cam);
    for (int v = 0; v < 9; ++v)
      for (int u = 0; u < 16; ++u)
        EXPECT_NEAR(back(v, u), d(v, u), 2.5e-7f * d(v, u))
            << static_cast<int>(k) << " " << u << "," << v;
  }
}

}  // namespace
}  // namespace relight
