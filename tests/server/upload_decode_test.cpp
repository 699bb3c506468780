// server/upload_decode: the upload header's declarations reach the decoded reference.
#include "server/upload_decode.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "server/convert.h"
#include "server/validation.h"

namespace relight::server {
namespace {

std::string Encode(const cv::Mat& image) {
  std::vector<uchar> bytes;
  EXPECT_TRUE(cv::imencode(".png", image, bytes));
  return std::string(bytes.begin(), bytes.end());
}

// A 4 x 2 PNG upload: a grey colour file, then 16-bit depth with the left half background (0).
TEST(UploadDecodeTest, PointsAtInfinityIsDeclaredByTheHeaderOnly) {
  const std::string colour = Encode(cv::Mat3b(2, 4, cv::Vec3b(90, 120, 150)));
  cv::Mat1w depth(2, 4, uint16_t{2000});
  depth(0, 0) = depth(0, 1) = depth(1, 0) = depth(1, 1) = 0;
  const std::string bytes = colour + Encode(depth);
  v1::UploadHeader h;
  h.set_parent("scenes/s");
  h.set_reference_id("r");
  h.set_size_bytes(static_cast<int64_t>(bytes.size()));
  h.set_checksum_kind(v1::CHECKSUM_KIND_CRC32C);
  h.set_checksum("abcd");
  h.set_depth_kind(v1::DEPTH_KIND_Z);
  StatusOr<Camera> cam = Camera::LookAt(4, 2, 60, {0, 0, 0}, {0, 0, 1}, {0, -1, 0});
  ASSERT_TRUE(cam.ok());
  *h.mutable_camera() = CameraToProto(*cam);
  h.set_format(v1::REFERENCE_FORMAT_PNG_DEPTH16);
  h.set_colour_size_bytes(static_cast<int64_t>(colour.size()));
  for (bool declared : {false, true}) {
    h.set_points_at_infinity(declared);
    StatusOr<UploadPlan> plan = ValidateUploadHeader(h, Limits{});
    ASSERT_TRUE(plan.ok()) << plan.status();
    EXPECT_EQ(plan->points_at_infinity, declared);
    StatusOr<ReferenceImage> ref = DecodeUpload(*plan, h, bytes, "r");
    ASSERT_TRUE(ref.ok()) << ref.status();
    EXPECT_EQ(ref->points_at_infinity, declared);
    EXPECT_EQ(ref->disparity(0, 0), 0.0f);  // background: a point at infinity when declared
    EXPECT_GT(ref->disparity(0, 3), 0.0f);
  }
}

}  // namespace
}  // namespace relight::server
