// Shared by the image I/O tests (image_io_test.cpp, exr_reference_test.cpp): status matchers,
// temporary directories, an independent minimal OpenEXR writer, and a reference with every plane.
#pragma once

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <random>

#include "core/camera.h"
#include "core/reference.h"
#include "core/shade.h"
#include "core/status.h"

namespace relight::testing_io {

namespace fs = std::filesystem;
inline constexpr float kInf = std::numeric_limits<float>::infinity();
inline constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// gtest only (no gmock): the status is an error with `code` whose message contains `sub`.
inline ::testing::AssertionResult IsError(const Status& st, absl::StatusCode code,
                                          std::string_view sub) {
  if (st.ok()) return ::testing::AssertionFailure() << "status is OK, expected \"" << sub << "\"";
  if (st.code() != code)
    return ::testing::AssertionFailure()
           << "code " << absl::StatusCodeToString(st.code()) << " (" << st.message()
           << "), expected " << absl::StatusCodeToString(code);
  if (std::string(st.message()).find(sub) == std::string::npos)
    return ::testing::AssertionFailure()
           << "\"" << st.message() << "\" does not contain \"" << sub << "\"";
  return ::testing::AssertionSuccess();
}
inline constexpr auto kInvalid = absl::StatusCode::kInvalidArgument;
inline constexpr auto kExhausted = absl::StatusCode::kResourceExhausted;

inline std::string TempDir(const std::string& leaf) {
  const fs::path p = fs::path(::testing::TempDir()) / ("relight_image_io_" + leaf);
  fs::remove_all(p);
  fs::create_directories(p);
  return p.string();
}

// ---- An independent, minimal OpenEXR writer (uncompressed scanline, FLOAT channels) ----------
// Written from the file-format document, not with OpenEXR, so that tests can make headers the
// library would refuse to write (deep flag, B44, custom matrices) and cross-check the reader.
class RawExr {
 public:
  RawExr(int w, int h) : w_(w), h_(h), dx0_(0), dy0_(0), dispw_(w), disph_(h) {}
  // Channel values row-major, w*h. Channels are stored sorted by name (as OpenEXR requires).
  RawExr& Channel(const std::string& name, std::vector<float> values) {
    channels_[name] = std::move(values);
    return *this;
  }
  RawExr& Fill(const std::string& name, float value) {
    return Channel(name, std::vector<float>(static_cast<size_t>(w_) * h_, value));
  }
  RawExr& Compression(uint8_t c) {
    compression_ = c;
    return *this;
  }
  RawExr& VersionFlags(uint32_t f) {
    flags_ = f;
    return *this;
  }
  // Data window origin (absolute pixel coordinates); display window stays [0, dispw-1] etc.
  RawExr& DataOrigin(int x0, int y0) {
    dx0_ = x0;
    dy0_ = y0;
    return *this;
  }
  RawExr& DisplaySize(int w, int h) {
    dispw_ = w;
    disph_ = h;
    return *this;
  }
  RawExr& M44f(const std::string& name, const Eigen::Matrix4d& m) {
    std::string v;
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 4; ++j) PutF(v, static_cast<float>(m(i, j)));
    extra_.push_back({name, "m44f", v});
    return *this;
  }
  RawExr& Attribute(const std::string& name, const std::string& type, const std::string& value) {
    extra_.push_back({name, type, value});
    return *this;
  }

  std::string Build() const {
    std::string out = {'\x76', '\x2f', '\x31', '\x01'};
    PutI(out, static_cast<int32_t>(2u | flags_));
    std::string ch;
    for (const auto& [name, values] : channels_) {
      ch += name;
      ch += '\0';
      PutI(ch, 2);                 // FLOAT
      ch += std::string(4, '\0');  // pLinear + reserved
      PutI(ch, 1);
      PutI(ch, 1);
    }
    ch += '\0';
    Attr(out, "channels", "chlist", ch);
    Attr(out, "compression", "compression", std::string(1, static_cast<char>(compression_)));
    std::string dw;
    PutI(dw, dx0_);
    PutI(dw, dy0_);
    PutI(dw, dx0_ + w_ - 1);
    PutI(dw, dy0_ + h_ - 1);
    Attr(out, "dataWindow", "box2i", dw);
    std::string disp;
    PutI(disp, 0);
    PutI(disp, 0);
    PutI(disp, dispw_ - 1);
    PutI(disp, disph_ - 1);
    Attr(out, "displayWindow", "box2i", disp);
    Attr(out, "lineOrder", "lineOrder", std::string(1, '\0'));
    std::string f1;
    PutF(f1, 1.0f);
    Attr(out, "pixelAspectRatio", "float", f1);
    std::string c2;
    PutF(c2, 0.0f);
    PutF(c2, 0.0f);
    Attr(out, "screenWindowCenter", "v2f", c2);
    Attr(out, "screenWindowWidth", "float", f1);
    for (const auto& e : extra_) Attr(out, e.name, e.type, e.value);
    out += '\0';
    // Offset table, then one block per scanline: y, byte count, channels in name order.
    const size_t line_bytes = channels_.size() * w_ * 4;
    uint64_t offset = out.size() + 8 * static_cast<size_t>(h_);
    for (int y = 0; y < h_; ++y) {
      PutU64(out, offset);
      offset += 8 + line_bytes;
    }
    for (int y = 0; y < h_; ++y) {
      PutI(out, dy0_ + y);
      PutI(out, static_cast<int32_t>(line_bytes));
      for (const auto& [name, values] : channels_)
        for (int x = 0; x < w_; ++x) PutF(out, values[static_cast<size_t>(y) * w_ + x]);
    }
    return out;
  }

 private:
  struct Extra {
    std::string name, type, value;
  };
  static void PutI(std::string& s, int32_t v) {
    char b[4];
    std::memcpy(b, &v, 4);  // little-endian host (x86-64)
    s.append(b, 4);
  }
  static void PutF(std::string& s, float v) {
    char b[4];
    std::memcpy(b, &v, 4);
    s.append(b, 4);
  }
  static void PutU64(std::string& s, uint64_t v) {
    char b[8];
    std::memcpy(b, &v, 8);
    s.append(b, 8);
  }
  static void Attr(std::string& out, const std::string& name, const std::string& type,
                   const std::string& value) {
    out += name;
    out += '\0';
    out += type;
    out += '\0';
    PutI(out, static_cast<int32_t>(value.size()));
    out += value;
  }
  int w_, h_, dx0_, dy0_, dispw_, disph_;
  uint8_t compression_ = 0;
  uint32_t flags_ = 0;
  std::map<std::string, std::vector<float>> channels_;
  std::vector<Extra> extra_;
};

inline Camera TestCamera(int w = 8, int h = 6) {
  auto cam = Camera::LookAt(w, h, 70.0, {0.4, -0.3, -4.0}, {0, 0, 0}, {0, -1, 0});
  EXPECT_TRUE(cam.ok()) << cam.status();
  return *cam;
}

// A reference with every plane, distinct values, two background pixels.
inline ReferenceImage TestRef(int w = 8, int h = 6, const std::string& name = "ref0") {
  ReferenceImage r;
  r.name = name;
  r.camera = TestCamera(w, h);
  r.colour.create(h, w);
  r.disparity.create(h, w);
  r.albedo.create(h, w);
  r.normals.create(h, w);
  r.coverage.create(h, w);
  r.object_id.create(h, w);
  std::mt19937 rng(42);
  std::uniform_real_distribution<float> c(0.01f, 8.0f), d(0.05f, 2.0f), n(-1.0f, 1.0f);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      r.colour(v, u) = cv::Vec3f(c(rng), c(rng), c(rng));
      r.disparity(v, u) = d(rng);
      r.albedo(v, u) = cv::Vec3f(c(rng), c(rng), c(rng)) / 8.0f;
      r.normals(v, u) = cv::normalize(cv::Vec3f(n(rng), n(rng), n(rng)));
      r.coverage(v, u) = 1.0f;
      r.object_id(v, u) = (u * 7 + v * 3) % 5;
    }
  r.disparity(0, 0) = 0.0f;
  r.disparity(h - 1, w - 1) = 0.0f;
  r.object_id(0, 0) = -1;
  r.object_id(h - 1, w - 1) = -1;
  return r;
}

inline bool BitEqual(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  for (int v = 0; v < a.rows; ++v)
    if (std::memcmp(a.ptr(v), b.ptr(v), a.cols * a.elemSize()) != 0) return false;
  return true;
}

// Independent half rounding (round to nearest even, 11 significant bits) for normal-range values.
inline float RoundToHalf(float x) {
  int e = 0;
  const double m = std::frexp(double{x}, &e);  // x = m 2^e, 0.5 <= |m| < 1
  return static_cast<float>(std::ldexp(std::nearbyint(std::ldexp(m, 11)), e - 11));
}

}  // namespace relight::testing_io
