// PNG_DEPTH16 uploads built in memory, for the server's unit tests (tests/server/*_test.cpp).
#pragma once

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "server/convert.h"
#include "server/validation.h"

namespace relight::server::testing {

inline std::string EncodePng(const cv::Mat& image) {
  std::vector<uchar> bytes;
  EXPECT_TRUE(cv::imencode(".png", image, bytes));
  return std::string(bytes.begin(), bytes.end());
}

struct PngUpload {
  std::string bytes;  // the colour file, then the depth file
  v1::UploadHeader header;
  UploadPlan plan;  // ValidateUploadHeader(header); call Revalidate after changing the header
  void Revalidate() {
    StatusOr<UploadPlan> p = ValidateUploadHeader(header, Limits{});
    EXPECT_TRUE(p.ok()) << p.status();
    if (p.ok()) plan = *p;
  }
};

// Reference "r" of scene "s": a uniform grey colour file and `depth` (16-bit z-depth in
// millimetres, 0 = background), seen by a camera at the origin looking along +z.
inline PngUpload MakePngUpload(const cv::Mat1w& depth) {
  PngUpload u;
  const std::string colour = EncodePng(cv::Mat3b(depth.rows, depth.cols, cv::Vec3b(90, 120, 150)));
  u.bytes = colour + EncodePng(depth);
  v1::UploadHeader& h = u.header;
  h.set_parent("scenes/s");
  h.set_reference_id("r");
  h.set_size_bytes(static_cast<int64_t>(u.bytes.size()));
  h.set_checksum_kind(v1::CHECKSUM_KIND_CRC32C);
  h.set_checksum("abcd");  // the upload stream checks it, not the code these tests call
  h.set_depth_kind(v1::DEPTH_KIND_Z);
  StatusOr<Camera> cam =
      Camera::LookAt(depth.cols, depth.rows, 60, {0, 0, 0}, {0, 0, 1}, {0, -1, 0});
  EXPECT_TRUE(cam.ok());
  if (cam.ok()) *h.mutable_camera() = CameraToProto(*cam);
  h.set_format(v1::REFERENCE_FORMAT_PNG_DEPTH16);
  h.set_colour_size_bytes(static_cast<int64_t>(colour.size()));
  u.Revalidate();
  return u;
}

}  // namespace relight::server::testing
