// server/frame_encoder: chunk 0 carries the frame's fields, the counters of what the render left
// out among them; later chunks carry only the data and their place.
#include "server/frame_encoder.h"

#include <gtest/gtest.h>

#include <string>

namespace relight::server {
namespace {

Frame TestFrame(int w, int h) {
  Frame f;
  StatusOr<Camera> cam = Camera::LookAt(w, h, 50, {0, 0, -3}, {0, 0, 0}, {0, -1, 0});
  EXPECT_TRUE(cam.ok());
  f.camera = *cam;
  // A gradient, so that lost, repeated or reordered bytes change the data.
  f.rgb = cv::Mat3f(h, w);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u)
      f.rgb(v, u) = cv::Vec3f(float(u) / w, float(v) / h, float((u * 7 + v * 13) % 97) / 97.0f);
  f.valid = cv::Mat1b(h, w, uchar{0});
  f.valid(cv::Rect(0, 0, w / 2, h)).setTo(255);
  f.depth = cv::Mat1f(h, w, 1.0f);
  f.specular_pixels = 123;
  f.environment_pixels = 45;
  return f;
}

TEST(FrameEncoderTest, ChunkZeroCarriesTheCountersAndCoverage) {
  RenderPlan plan;
  plan.encoding = ImageEncoding::kRaw;
  plan.wire_encoding = v1::ENCODING_RAW;
  EncodedFrameInfo info;
  info.frame_number = 7;
  StatusOr<std::vector<v1::Frame>> one = EncodeFrame(TestFrame(16, 8), plan, info, 0);
  ASSERT_TRUE(one.ok()) << one.status();
  ASSERT_EQ(one->size(), 1u);
  const v1::Frame& f = (*one)[0];
  EXPECT_EQ(f.frame_number(), 7);
  EXPECT_EQ(f.specular_pixels(), 123);
  EXPECT_EQ(f.environment_pixels(), 45);
  EXPECT_DOUBLE_EQ(f.coverage(), 0.5);
  EXPECT_EQ(f.total_bytes(), static_cast<int64_t>(f.data().size()));
  // In chunks: the counters in chunk 0 only, the data split without loss.
  StatusOr<std::vector<v1::Frame>> many = EncodeFrame(TestFrame(256, 128), plan, info, 65536);
  ASSERT_TRUE(many.ok()) << many.status();
  ASSERT_GT(many->size(), 1u);
  std::string data;
  for (size_t i = 0; i < many->size(); ++i) {
    const v1::Frame& c = (*many)[i];
    EXPECT_EQ(c.chunk_index(), static_cast<int>(i));
    EXPECT_EQ(c.chunk_count(), static_cast<int>(many->size()));
    EXPECT_EQ(c.specular_pixels(), i == 0 ? 123 : 0);
    data += c.data();
  }
  EXPECT_EQ(static_cast<int64_t>(data.size()), (*many)[0].total_bytes());
  // Joined, the chunks are the frame's bytes encoded in one piece.
  StatusOr<std::vector<v1::Frame>> whole = EncodeFrame(TestFrame(256, 128), plan, info, 0);
  ASSERT_TRUE(whole.ok()) << whole.status();
  ASSERT_EQ(whole->size(), 1u);
  EXPECT_TRUE(data == (*whole)[0].data());
}

}  // namespace
}  // namespace relight::server
