// server/upload_decode: the upload header's declarations reach the decoded reference.
#include "server/upload_decode.h"

#include <gtest/gtest.h>

#include "tests/server/png_upload.h"

namespace relight::server {
namespace {

// A 4 x 2 upload whose left half is background (depth 0).
TEST(UploadDecodeTest, PointsAtInfinityIsDeclaredByTheHeaderOnly) {
  cv::Mat1w depth(2, 4, uint16_t{2000});
  depth(0, 0) = depth(0, 1) = depth(1, 0) = depth(1, 1) = 0;
  testing::PngUpload u = testing::MakePngUpload(depth);
  for (bool declared : {false, true}) {
    u.header.set_points_at_infinity(declared);
    u.Revalidate();
    EXPECT_EQ(u.plan.points_at_infinity, declared);
    StatusOr<ReferenceImage> ref = DecodeUpload(u.plan, u.header, u.bytes, "r");
    ASSERT_TRUE(ref.ok()) << ref.status();
    EXPECT_EQ(ref->points_at_infinity, declared);
    EXPECT_EQ(ref->disparity(0, 0), 0.0f);  // background: a point at infinity when declared
    EXPECT_GT(ref->disparity(0, 3), 0.0f);
  }
}

}  // namespace
}  // namespace relight::server
