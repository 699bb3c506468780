#include "core/image_io.h"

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

#include "core/shade.h"

namespace relight {
namespace {

namespace fs = std::filesystem;
constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// gtest only (no gmock): the status is an error with `code` whose message contains `sub`.
::testing::AssertionResult IsError(const Status& st, absl::StatusCode code, std::string_view sub) {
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
constexpr auto kInvalid = absl::StatusCode::kInvalidArgument;
constexpr auto kExhausted = absl::StatusCode::kResourceExhausted;

std::string TempDir(const std::string& leaf) {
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

Camera TestCamera(int w = 8, int h = 6) {
  auto cam = Camera::LookAt(w, h, 70.0, {0.4, -0.3, -4.0}, {0, 0, 0}, {0, -1, 0});
  EXPECT_TRUE(cam.ok()) << cam.status();
  return *cam;
}

// A reference with every plane, distinct values, two background pixels.
ReferenceImage TestRef(int w = 8, int h = 6, const std::string& name = "ref0") {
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

bool BitEqual(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  for (int v = 0; v < a.rows; ++v)
    if (std::memcmp(a.ptr(v), b.ptr(v), a.cols * a.elemSize()) != 0) return false;
  return true;
}

// Independent half rounding (round to nearest even, 11 significant bits) for normal-range values.
float RoundToHalf(float x) {
  int e = 0;
  const double m = std::frexp(double{x}, &e);  // x = m 2^e, 0.5 <= |m| < 1
  return static_cast<float>(std::ldexp(std::nearbyint(std::ldexp(m, 11)), e - 11));
}

// ---- EXR round trips --------------------------------------------------------------------------
class ExrRoundTripTest : public ::testing::TestWithParam<DepthKind> {};

TEST_P(ExrRoundTripTest, FloatFromMemoryIsBitExact) {
  const ReferenceImage ref = TestRef();
  ExrWriteOptions wo;
  wo.depth_kind = GetParam();
  auto bytes = WriteExrReference(ref, wo);
  ASSERT_TRUE(bytes.ok()) << bytes.status();
  ExrReadOptions ro;
  ro.depth_kind = GetParam();
  auto back = ReadExrReference(*bytes, "mem.exr", ref.camera, ro);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->name, "mem.exr");
  EXPECT_TRUE(back->camera == ref.camera);
  EXPECT_TRUE(BitEqual(back->colour, ref.colour));
  EXPECT_TRUE(BitEqual(back->normals, ref.normals));
  EXPECT_TRUE(BitEqual(back->albedo, ref.albedo));
  EXPECT_TRUE(BitEqual(back->coverage, ref.coverage));
  EXPECT_TRUE(BitEqual(back->object_id, ref.object_id));
  if (GetParam() == DepthKind::kDisparity) {
    EXPECT_TRUE(BitEqual(back->disparity, ref.disparity));
  } else {
    // z (or range) = 1/delta stored in float, then 1/z: two roundings, within 2 ulp.
    for (int v = 0; v < ref.height(); ++v)
      for (int u = 0; u < ref.width(); ++u)
        EXPECT_NEAR(back->disparity(v, u), ref.disparity(v, u), 2.5e-7f * ref.disparity(v, u));
  }
  EXPECT_EQ(back->disparity(0, 0), 0.0f);  // background survives as background
}

TEST_P(ExrRoundTripTest, HalfColourIsHalfRounded) {
  const ReferenceImage ref = TestRef();
  ExrWriteOptions wo;
  wo.depth_kind = GetParam();
  wo.half_colour = true;
  auto bytes = WriteExrReference(ref, wo);
  ASSERT_TRUE(bytes.ok()) << bytes.status();
  ExrReadOptions ro;
  ro.depth_kind = GetParam();
  auto back = ReadExrReference(*bytes, "half.exr", ref.camera, ro);
  ASSERT_TRUE(back.ok()) << back.status();
  for (int v = 0; v < ref.height(); ++v)
    for (int u = 0; u < ref.width(); ++u)
      for (int k = 0; k < 3; ++k) {
        EXPECT_EQ(back->colour(v, u)[k], RoundToHalf(ref.colour(v, u)[k]));
        EXPECT_EQ(back->albedo(v, u)[k], RoundToHalf(ref.albedo(v, u)[k]));
      }
  EXPECT_TRUE(BitEqual(back->normals, ref.normals));  // always float
}

TEST_P(ExrRoundTripTest, FileWithCameraSidecar) {
  const std::string dir = TempDir("file");
  const ReferenceImage ref = TestRef();
  ExrWriteOptions wo;
  wo.depth_kind = GetParam();
  ASSERT_TRUE(WriteExrReferenceFile(ref, dir + "/a.exr", wo).ok());
  std::ofstream(dir + "/a.json") << CameraToJson(ref.camera);
  ExrReadOptions ro;
  ro.depth_kind = GetParam();
  auto back = ReadExrReferenceFile(dir + "/a.exr", dir + "/a.json", ro);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_TRUE(back->camera == ref.camera);
  EXPECT_TRUE(BitEqual(back->colour, ref.colour));
  EXPECT_TRUE(BitEqual(back->object_id, ref.object_id));
  EXPECT_FALSE(fs::exists(dir + "/a.exr.tmp"));
}

INSTANTIATE_TEST_SUITE_P(AllKinds, ExrRoundTripTest,
                         ::testing::Values(DepthKind::kZDepth, DepthKind::kRange,
                                           DepthKind::kDisparity));

TEST(ExrTest, OptionalPlanesCanBeLeftOut) {
  const ReferenceImage ref = TestRef();
  ExrWriteOptions wo;
  wo.write_normals = wo.write_albedo = wo.write_object_id = false;
  auto bytes = WriteExrReference(ref, wo);
  ASSERT_TRUE(bytes.ok());
  auto back = ReadExrReference(*bytes, "x.exr", ref.camera);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_TRUE(back->normals.empty());
  EXPECT_TRUE(back->albedo.empty());
  EXPECT_TRUE(back->object_id.empty());
  EXPECT_FALSE(back->coverage.empty());
}

TEST(ExrTest, WrittenHeaderCameraReadsBackToFloatPrecision) {
  const ReferenceImage ref = TestRef();
  auto bytes = WriteExrReference(ref);
  ASSERT_TRUE(bytes.ok());
  auto back = ReadExrReference(*bytes, "x.exr", std::nullopt);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_TRUE(back->camera.K().isApprox(ref.camera.K(), 1e-6));
  EXPECT_TRUE(back->camera.R().isApprox(ref.camera.R(), 1e-6));
  EXPECT_LT((back->camera.center() - ref.camera.center()).norm(), 1e-5);
}

TEST(ExrTest, DepthKindAttributeMismatchIsAnError) {
  ExrWriteOptions wo;
  wo.depth_kind = DepthKind::kRange;
  auto bytes = WriteExrReference(TestRef(), wo);
  ASSERT_TRUE(bytes.ok());
  EXPECT_TRUE(IsError(ReadExrReference(*bytes, "r.exr", TestCamera()).status(), kInvalid,
                      "r.exr: the file says its depth kind is \"range\""));
}

// ---- Camera from EXR header attributes (hand-written attributes, known values) ---------------
// A RenderMan-style camera in a right-handed, y-up world: at C = (1, 2, -5), looking along
// f = (sin a, 0, cos a), up (0, 1, 0); right = up x forward in a left-handed frame, which in the
// right-handed world is (-cos a, 0, sin a). Projection: 90 degree field of view across the
// shorter side (height), screen window [-W/H, W/H] x [-1, 1] (RenderMan's default).
struct RmCamera {
  double a = 0.5;
  Eigen::Vector3d C{1, 2, -5};
  int W = 8, H = 6;
  Eigen::Vector3d right() const { return {-std::cos(a), 0, std::sin(a)}; }
  Eigen::Vector3d up() const { return {0, 1, 0}; }
  Eigen::Vector3d fwd() const { return {std::sin(a), 0, std::cos(a)}; }
  // Row-vector convention: p_cam = p_world * M, so the axes are M's columns.
  Eigen::Matrix4d WorldToCamera() const {
    Eigen::Matrix4d M = Eigen::Matrix4d::Zero();
    M.block<3, 1>(0, 0) = right();
    M.block<3, 1>(0, 1) = up();
    M.block<3, 1>(0, 2) = fwd();
    M(3, 0) = -C.dot(right());
    M(3, 1) = -C.dot(up());
    M(3, 2) = -C.dot(fwd());
    M(3, 3) = 1;
    return M;
  }
  Eigen::Matrix4d WorldToNdc() const {
    // camera -> screen: (x, y, z, 1) P = (x, y, 1.1 z - 0.1, z) (tan(45 deg) = 1; z row arbitrary).
    Eigen::Matrix4d P = Eigen::Matrix4d::Zero();
    P(0, 0) = 1;
    P(1, 1) = 1;
    P(2, 2) = 1.1;
    P(3, 2) = -0.1;
    P(2, 3) = 1;
    // screen -> NDC: ndc_x = sx H / (2 W) + 1/2, ndc_y = -sy / 2 + 1/2.
    Eigen::Matrix4d S = Eigen::Matrix4d::Identity();
    S(0, 0) = double(H) / (2.0 * W);
    S(1, 1) = -0.5;
    S(3, 0) = 0.5;
    S(3, 1) = 0.5;
    return WorldToCamera() * P * S;
  }
  // Pixel of a world point by the OpenEXR definition: p * worldToNDC, divide by w, scale.
  Eigen::Vector2d Pixel(const Eigen::Vector3d& X) const {
    const Eigen::RowVector4d p = Eigen::RowVector4d(X.x(), X.y(), X.z(), 1) * WorldToNdc();
    return {p(0) / p(3) * W - 0.5, p(1) / p(3) * H - 0.5};
  }
};

RawExr RgbZ(int w, int h) {
  RawExr e(w, h);
  e.Fill("R", 0.5f).Fill("G", 0.25f).Fill("B", 0.125f).Fill("Z", 2.0f);
  return e;
}

TEST(ExrCameraTest, FromHeaderAttributesKnownValues) {
  const RmCamera rm;
  const std::string bytes = RgbZ(rm.W, rm.H)
                                .M44f("worldToCamera", rm.WorldToCamera())
                                .M44f("worldToNDC", rm.WorldToNdc())
                                .Build();
  auto ref = ReadExrReference(bytes, "rm.exr", std::nullopt);
  ASSERT_TRUE(ref.ok()) << ref.status();
  const Camera& cam = ref->camera;
  // fx = fy = H/2 (90 degrees across the height), principal point at the image centre.
  EXPECT_NEAR(cam.fx(), 3.0, 1e-5);
  EXPECT_NEAR(cam.fy(), 3.0, 1e-5);
  EXPECT_NEAR(cam.K()(0, 1), 0.0, 1e-5);
  EXPECT_NEAR(cam.K()(0, 2), 3.5, 1e-5);
  EXPECT_NEAR(cam.K()(1, 2), 2.5, 1e-5);
  EXPECT_LT((cam.center() - rm.C).norm(), 1e-5);
  // Our axes: x right, y down (= -up), z forward.
  EXPECT_LT((cam.R().row(0).transpose() - rm.right()).norm(), 1e-6);
  EXPECT_LT((cam.R().row(1).transpose() + rm.up()).norm(), 1e-6);
  EXPECT_LT((cam.R().row(2).transpose() - rm.fwd()).norm(), 1e-6);
  // Projection agrees with OpenEXR's definition for points around the scene.
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> d(-3, 3);
  for (int i = 0; i < 50; ++i) {
    const Eigen::Vector3d X = rm.C + 6.0 * rm.fwd() + Eigen::Vector3d(d(rng), d(rng), d(rng));
    const Eigen::Vector3d p = cam.Project(X);
    const Eigen::Vector2d q = rm.Pixel(X);
    EXPECT_NEAR(p.x(), q.x(), 1e-4);
    EXPECT_NEAR(p.y(), q.y(), 1e-4);
    EXPECT_NEAR(p.z(), (X - rm.C).dot(rm.fwd()), 1e-5);
  }
}

TEST(ExrCameraTest, DataWindowOffsetShiftsThePrincipalPoint) {
  const RmCamera rm;
  // Display window 8x6 at (0,0); data window 4x4 at (2,1).
  const std::string bytes = RgbZ(4, 4)
                                .DataOrigin(2, 1)
                                .DisplaySize(8, 6)
                                .M44f("worldToCamera", rm.WorldToCamera())
                                .M44f("worldToNDC", rm.WorldToNdc())
                                .Build();
  auto ref = ReadExrReference(bytes, "crop.exr", std::nullopt);
  ASSERT_TRUE(ref.ok()) << ref.status();
  EXPECT_EQ(ref->width(), 4);
  EXPECT_NEAR(ref->camera.K()(0, 2), 1.5, 1e-5);
  EXPECT_NEAR(ref->camera.K()(1, 2), 1.5, 1e-5);
}

TEST(ExrCameraTest, MissingOrBadAttributesAreErrors) {
  const RmCamera rm;
  EXPECT_TRUE(IsError(ReadExrReference(RgbZ(8, 6).Build(), "none.exr", std::nullopt).status(),
                      kInvalid, "none.exr: no camera"));
  EXPECT_TRUE(IsError(ReadExrReference(RgbZ(8, 6).M44f("worldToCamera", rm.WorldToCamera()).Build(),
                                       "w2c.exr", std::nullopt)
                          .status(),
                      kInvalid, "w2c.exr: header has worldToCamera but no worldToNDC"));
  // A world with the camera's own (left-handed) axes: worldToCamera = identity.
  Eigen::Matrix4d I = Eigen::Matrix4d::Identity();
  EXPECT_TRUE(IsError(
      ReadExrReference(RgbZ(8, 6)
                           .M44f("worldToCamera", I)
                           .M44f("worldToNDC", rm.WorldToCamera().inverse() * rm.WorldToNdc())
                           .Build(),
                       "lh.exr", std::nullopt)
          .status(),
      kInvalid, "OpenEXR's camera is left-handed"));
  Eigen::Matrix4d projective = rm.WorldToCamera();
  projective(0, 3) = 0.5;
  EXPECT_TRUE(IsError(
      ReadExrReference(
          RgbZ(8, 6).M44f("worldToCamera", projective).M44f("worldToNDC", rm.WorldToNdc()).Build(),
          "proj.exr", std::nullopt)
          .status(),
      kInvalid, "proj.exr: worldToCamera is not an affine transform"));
  // Orthographic: w does not depend on z.
  Eigen::Matrix4d ortho = Eigen::Matrix4d::Identity();
  EXPECT_TRUE(IsError(ReadExrReference(RgbZ(8, 6)
                                           .M44f("worldToCamera", rm.WorldToCamera())
                                           .M44f("worldToNDC", rm.WorldToCamera() * ortho)
                                           .Build(),
                                       "ortho.exr", std::nullopt)
                          .status(),
                      kInvalid, "not a perspective projection"));
  EXPECT_TRUE(IsError(
      ReadExrReference(RgbZ(8, 6).Attribute("worldToCamera", "float", std::string(4, '\0')).Build(),
                       "type.exr", std::nullopt)
          .status(),
      kInvalid, "has type 'float', expected m44f"));
}

// ---- Invalid EXR input ------------------------------------------------------------------------
TEST(ExrInvalidTest, MissingChannelNamesFileAndChannel) {
  RawExr e(4, 3);
  e.Fill("R", 1).Fill("G", 1).Fill("B", 1);
  const Camera cam = TestCamera(4, 3);
  EXPECT_TRUE(IsError(ReadExrReference(e.Build(), "noz.exr", cam).status(), kInvalid,
                      "noz.exr: channel 'Z' (z-depth) is missing; the file has channels: B, G, R"));
  ExrReadOptions disp;
  disp.depth_kind = DepthKind::kDisparity;
  e.Fill("Z", 1);
  EXPECT_TRUE(IsError(ReadExrReference(e.Build(), "nod.exr", cam, disp).status(), kInvalid,
                      "nod.exr: channel 'disparity' (disparity) is missing"));
  ExrReadOptions custom;
  custom.depth_channel = "depth.Z";
  EXPECT_TRUE(IsError(ReadExrReference(e.Build(), "c.exr", cam, custom).status(), kInvalid,
                      "channel 'depth.Z' (z-depth) is missing"));
  RawExr g(4, 3);
  g.Fill("R", 1).Fill("B", 1).Fill("Z", 1);
  EXPECT_TRUE(IsError(ReadExrReference(g.Build(), "nog.exr", cam).status(), kInvalid,
                      "channel 'G' (colour) is missing"));
  e.Fill("N.X", 0).Fill("N.Z", 1);  // N.Y absent
  EXPECT_TRUE(IsError(ReadExrReference(e.Build(), "n.exr", cam).status(), kInvalid,
                      "n.exr: channel 'N.Y' (normals) is missing"));
}

TEST(ExrInvalidTest, SizeMismatchWithCamera) {
  EXPECT_TRUE(IsError(ReadExrReference(RgbZ(4, 3).Build(), "s.exr", TestCamera(5, 4)).status(),
                      kInvalid, "s.exr: image is 4x3 but the camera is 5x4"));
}

TEST(ExrInvalidTest, NonFiniteColourAndDepth) {
  const Camera cam = TestCamera(4, 3);
  std::vector<float> z(12, 2.0f), g(12, 0.5f);
  z[2 * 4 + 1] = kNaN;  // (u, v) = (1, 2)
  g[0 * 4 + 3] = kInf;  // (3, 0)
  RawExr bad_z = RgbZ(4, 3);
  bad_z.Channel("Z", z);
  EXPECT_TRUE(IsError(ReadExrReference(bad_z.Build(), "nz.exr", cam).status(), kInvalid,
                      "nz.exr: channel 'Z' is NaN at pixel (1, 2)"));
  RawExr bad_g = RgbZ(4, 3);
  bad_g.Channel("G", g);
  EXPECT_TRUE(IsError(ReadExrReference(bad_g.Build(), "ng.exr", cam).status(), kInvalid,
                      "ng.exr: plane 'colour' is +inf at pixel (3, 0)"));
  // Mask mode: both pixels become background, the rest is untouched.
  RawExr both = RgbZ(4, 3);
  both.Channel("Z", z).Channel("G", g);
  ExrReadOptions mask;
  mask.validation.mask_non_finite = true;
  auto ref = ReadExrReference(both.Build(), "m.exr", cam, mask);
  ASSERT_TRUE(ref.ok()) << ref.status();
  EXPECT_EQ(ref->disparity(2, 1), 0.0f);
  EXPECT_EQ(ref->disparity(0, 3), 0.0f);
  EXPECT_EQ(ref->colour(0, 3), cv::Vec3f(0, 0, 0));
  EXPECT_FLOAT_EQ(ref->disparity(1, 1), 0.5f);
  EXPECT_EQ(ref->colour(1, 1), cv::Vec3f(0.5f, 0.5f, 0.125f));
  // +inf and 0 depth are background, not errors.
  std::vector<float> bg(12, 4.0f);
  bg[0] = kInf;
  bg[1] = 0.0f;
  RawExr bgf = RgbZ(4, 3);
  bgf.Channel("Z", bg);
  auto bref = ReadExrReference(bgf.Build(), "bg.exr", cam);
  ASSERT_TRUE(bref.ok()) << bref.status();
  EXPECT_FALSE(bref->IsForeground(0, 0));
  EXPECT_FALSE(bref->IsForeground(1, 0));
  EXPECT_FLOAT_EQ(bref->disparity(0, 2), 0.25f);
}

TEST(ExrInvalidTest, NegativeDepth) {
  std::vector<float> z(12, 2.0f);
  z[1 * 4 + 2] = -3.0f;
  RawExr e = RgbZ(4, 3);
  e.Channel("Z", z);
  ExrReadOptions mask;
  mask.validation.mask_non_finite = true;  // negative is never masked
  EXPECT_TRUE(IsError(ReadExrReference(e.Build(), "neg.exr", TestCamera(4, 3), mask).status(),
                      kInvalid, "neg.exr: channel 'Z' is negative (-3) at pixel (2, 1)"));
}

TEST(ExrInvalidTest, NonIntegerObjectId) {
  std::vector<float> id(12, 1.0f);
  id[5] = 1.5f;
  RawExr e = RgbZ(4, 3);
  e.Channel("objectId", id);
  EXPECT_TRUE(IsError(ReadExrReference(e.Build(), "id.exr", TestCamera(4, 3)).status(), kInvalid,
                      "id.exr: channel 'objectId' is 1.5 at pixel (1, 1)"));
}

TEST(ExrInvalidTest, OverLimitSizes) {
  const std::string bytes = RgbZ(4, 3).Build();
  ExrReadOptions small;
  small.validation.max_pixels = 11;
  EXPECT_TRUE(IsError(ReadExrReference(bytes, "big.exr", TestCamera(4, 3), small).status(),
                      kExhausted, "big.exr: image size 4x3 (12 pixels) exceeds the limit of 11"));
  ExrReadOptions side;
  side.validation.max_side = 3;
  EXPECT_TRUE(IsError(ReadExrReference(bytes, "big.exr", TestCamera(4, 3), side).status(),
                      kExhausted, "exceeds the limit of 3 pixels per side"));
  // OpenEXR's own process-wide limit.
  SetExrLimits(3, 3);
  const Status st = ReadExrReference(bytes, "lim.exr", TestCamera(4, 3)).status();
  SetExrLimits(16384, 16384);
  EXPECT_TRUE(IsError(st, kExhausted, "lim.exr"));
  EXPECT_TRUE(IsError(st, kExhausted, "exceeds the maximum width"));
  EXPECT_TRUE(ReadExrReference(bytes, "ok.exr", TestCamera(4, 3)).ok());
}

TEST(ExrInvalidTest, DeepMultiPartAndCompressionAreRefused) {
  const Camera cam = TestCamera(4, 3);
  EXPECT_TRUE(
      IsError(ReadExrReference(RgbZ(4, 3).VersionFlags(0x800).Build(), "deep.exr", cam).status(),
              kInvalid, "deep.exr: deep OpenEXR files are not supported"));
  EXPECT_TRUE(
      IsError(ReadExrReference(RgbZ(4, 3).VersionFlags(0x1000).Build(), "mp.exr", cam).status(),
              kInvalid, "mp.exr: multi-part OpenEXR files are not supported"));
  EXPECT_TRUE(
      IsError(ReadExrReference(RgbZ(4, 3).VersionFlags(0x100000).Build(), "f.exr", cam).status(),
              kInvalid, "unknown OpenEXR version flags"));
  const std::map<uint8_t, std::string> refused = {
      {5, "pxr24"}, {6, "b44"}, {7, "b44a"}, {8, "dwaa"}, {9, "dwab"}};
  for (const auto& [code, cname] : refused)
    EXPECT_TRUE(
        IsError(ReadExrReference(RgbZ(4, 3).Compression(code).Build(), "cmp.exr", cam).status(),
                kInvalid, "cmp.exr: OpenEXR compression '" + cname + "' is not accepted"));
  EXPECT_TRUE(ReadExrReference(RgbZ(4, 3).Compression(0).Build(), "none.exr", cam).ok());
}

TEST(ExrInvalidTest, NotExrTruncatedAndOversizedAttributes) {
  const Camera cam = TestCamera(4, 3);
  EXPECT_TRUE(IsError(ReadExrReference("hello", "txt.exr", cam).status(), kInvalid,
                      "txt.exr: not an OpenEXR file (bad magic number)"));
  EXPECT_TRUE(IsError(ReadExrReference("", "empty.exr", cam).status(), kInvalid,
                      "empty.exr: not an OpenEXR"));
  // An attribute declaring more bytes than the file holds.
  std::string bytes = RgbZ(4, 3).Attribute("comment", "string", "abcd").Build();
  const size_t at = bytes.find(std::string("comment\0string\0", 15)) + 15;
  const uint32_t huge = 0x7ffffff0;
  std::memcpy(&bytes[at], &huge, 4);
  EXPECT_TRUE(IsError(ReadExrReference(bytes, "attr.exr", cam).status(), kInvalid,
                      "attr.exr: header attribute 'comment' declares 2147483632 bytes"));
  // Every truncation of valid files (ours, uncompressed; the library's, ZIP) is an error.
  auto zip = WriteExrReference(TestRef(4, 3));
  ASSERT_TRUE(zip.ok());
  for (const std::string& full : {RgbZ(4, 3).Build(), *zip}) {
    for (size_t n = 0; n < full.size(); n += 3) {
      const Status st =
          ReadExrReference(std::string_view(full).substr(0, n), "cut.exr", cam).status();
      EXPECT_FALSE(st.ok()) << "prefix " << n << " of " << full.size();
      EXPECT_NE(std::string(st.message()).find("cut.exr"), std::string::npos) << st.message();
    }
  }
}

TEST(ExrInvalidTest, MutatedAndRandomBytesNeverCrash) {
  const Camera cam = TestCamera(8, 6);
  auto zip = WriteExrReference(TestRef());
  ExrWriteOptions half;
  half.half_colour = true;
  auto zip_half = WriteExrReference(TestRef(), half);
  ASSERT_TRUE(zip.ok() && zip_half.ok());
  const RmCamera rm;
  const std::vector<std::string> seeds = {*zip, *zip_half,
                                          RgbZ(8, 6)
                                              .M44f("worldToCamera", rm.WorldToCamera())
                                              .M44f("worldToNDC", rm.WorldToNdc())
                                              .Build()};
  std::mt19937 rng(1234);
  int ok = 0, errors = 0;
  for (int iter = 0; iter < 3000; ++iter) {
    std::string b = seeds[iter % seeds.size()];
    const int edits = 1 + static_cast<int>(rng() % 8);
    for (int e = 0; e < edits; ++e) {
      const size_t pos = rng() % b.size();
      switch (rng() % 4) {
        case 0:
          b[pos] = static_cast<char>(rng());
          break;
        case 1:
          b[pos] = static_cast<char>(b[pos] ^ (1 << (rng() % 8)));
          break;
        case 2:
          b[pos] = (rng() % 2) ? '\xff' : '\0';
          break;
        case 3:
          b.erase(pos, 1 + rng() % 16);
          break;
      }
      if (b.empty()) b.push_back('x');
    }
    ExrReadOptions o;
    o.validation.mask_non_finite = (iter % 2) == 1;
    // Alternate a given camera and header cameras.
    auto r = ReadExrReference(b, "fuzz.exr",
                              iter % 3 == 2 ? std::nullopt : std::optional<Camera>(cam), o);
    r.ok() ? ++ok : ++errors;
    if (r.ok()) {  // whatever was accepted satisfies the invariants
      for (int v = 0; v < r->height(); ++v)
        for (int u = 0; u < r->width(); ++u) {
          ASSERT_TRUE(std::isfinite(r->disparity(v, u)) && r->disparity(v, u) >= 0);
          ASSERT_TRUE(std::isfinite(r->colour(v, u)[0]));
        }
    } else {
      ASSERT_NE(std::string(r.status().message()).find("fuzz.exr"), std::string::npos)
          << r.status();
    }
  }
  for (int iter = 0; iter < 500; ++iter) {
    std::string b(1 + rng() % 600, '\0');
    for (char& c : b) c = static_cast<char>(rng());
    if (iter % 2)
      std::memcpy(b.data(), "\x76\x2f\x31\x01\x02\x00\x00\x00", std::min<size_t>(8, b.size()));
    EXPECT_FALSE(ReadExrReference(b, "rand.exr", cam).ok());
  }
  EXPECT_GT(errors, 0);
  std::cout << "mutated EXR files: " << ok << " accepted, " << errors << " refused\n";
}

// ---- PNG references ---------------------------------------------------------------------------
std::string EncodePng(const cv::Mat& m) {
  std::vector<uchar> buf;
  EXPECT_TRUE(cv::imencode(".png", m, buf));
  return std::string(buf.begin(), buf.end());
}

TEST(PngReferenceTest, SrgbToLinearKnownValuesAndDepthScale) {
  const Camera cam = TestCamera(4, 1);
  cv::Mat bgr(1, 4, CV_8UC3);
  // Stored BGR; the decoded colour is RGB.
  bgr.at<cv::Vec3b>(0, 0) = cv::Vec3b(0, 0, 255);  // R = 255
  bgr.at<cv::Vec3b>(0, 1) = cv::Vec3b(128, 128, 128);
  bgr.at<cv::Vec3b>(0, 2) = cv::Vec3b(10, 10, 10);
  bgr.at<cv::Vec3b>(0, 3) = cv::Vec3b(255, 0, 0);  // B = 255
  cv::Mat1w d(1, 4);
  d(0, 0) = 0;
  d(0, 1) = 1000;
  d(0, 2) = 2500;
  d(0, 3) = 65535;
  auto ref = ReadPngReference(EncodePng(bgr), EncodePng(d), cam, "tum");
  ASSERT_TRUE(ref.ok()) << ref.status();
  // sRGB EOTF: 128/255 -> 0.2158605; 10/255 -> (10/255)/12.92 = 0.0030353.
  EXPECT_NEAR(ref->colour(0, 0)[0], 1.0f, 1e-6);
  EXPECT_EQ(ref->colour(0, 0)[2], 0.0f);
  EXPECT_NEAR(ref->colour(0, 1)[1], 0.2158605f, 1e-6);
  EXPECT_NEAR(ref->colour(0, 2)[0], 0.0030353f, 1e-6);
  EXPECT_NEAR(ref->colour(0, 3)[2], 1.0f, 1e-6);
  EXPECT_EQ(ref->colour(0, 3)[0], 0.0f);
  // depth = value / 1000: 0 (background), 1, 2.5, 65.535 -> disparity 0, 1, 0.4, 1/65.535.
  EXPECT_EQ(ref->disparity(0, 0), 0.0f);
  EXPECT_FLOAT_EQ(ref->disparity(0, 1), 1.0f);
  EXPECT_FLOAT_EQ(ref->disparity(0, 2), 0.4f);
  EXPECT_FLOAT_EQ(ref->disparity(0, 3), static_cast<float>(1.0 / 65.535));
  // The reference carries its quantisation step for segmentation: 1 / depth_scale of the kind.
  EXPECT_DOUBLE_EQ(ref->depth_quantum, 1.0 / 1000);
  EXPECT_EQ(ref->disparity_quantum, 0.0);
  PngReadOptions tum;
  tum.depth_scale = 5000;
  auto ref5 = ReadPngReference(EncodePng(bgr), EncodePng(d), cam, "tum", tum);
  ASSERT_TRUE(ref5.ok());
  EXPECT_FLOAT_EQ(ref5->disparity(0, 1), 5.0f);  // 1000 / 5000 = 0.2 scene units
  EXPECT_DOUBLE_EQ(ref5->depth_quantum, 1.0 / 5000);
  PngReadOptions disp;
  disp.depth_kind = DepthKind::kDisparity;
  auto refd = ReadPngReference(EncodePng(bgr), EncodePng(d), cam, "tum", disp);
  ASSERT_TRUE(refd.ok());
  EXPECT_FLOAT_EQ(refd->disparity(0, 2), 2.5f);
  EXPECT_DOUBLE_EQ(refd->disparity_quantum, 1.0 / 1000);
  EXPECT_EQ(refd->depth_quantum, 0.0);
}

TEST(PngReferenceTest, JpegColourDecodes) {
  const Camera cam = TestCamera(16, 8);
  cv::Mat bgr(8, 16, CV_8UC3, cv::Scalar(128, 128, 128));
  std::vector<uchar> jpg;
  ASSERT_TRUE(cv::imencode(".jpg", bgr, jpg, {cv::IMWRITE_JPEG_QUALITY, 100}));
  auto ref = ReadPngReference(std::string(jpg.begin(), jpg.end()),
                              EncodePng(cv::Mat1w(8, 16, uint16_t{1000})), cam, "j");
  ASSERT_TRUE(ref.ok()) << ref.status();
  EXPECT_NEAR(ref->colour(4, 4)[1], 0.2158605f, 0.005f);
}

TEST(PngReferenceTest, InvalidInputs) {
  const Camera cam = TestCamera(4, 2);
  const std::string colour = EncodePng(cv::Mat(2, 4, CV_8UC3, cv::Scalar(1, 2, 3)));
  const std::string depth = EncodePng(cv::Mat1w(2, 4, uint16_t{500}));
  EXPECT_TRUE(ReadPngReference(colour, depth, cam, "p").ok());
  EXPECT_TRUE(
      IsError(ReadPngReference(colour, EncodePng(cv::Mat1b(2, 4, uchar{5})), cam, "p").status(),
              kInvalid, "p (depth): depth must be a 16-bit single-channel"));
  EXPECT_TRUE(IsError(
      ReadPngReference(colour, EncodePng(cv::Mat(2, 4, CV_16UC3, cv::Scalar(1, 1, 1))), cam, "p")
          .status(),
      kInvalid, "depth must be a 16-bit single-channel"));
  EXPECT_TRUE(
      IsError(ReadPngReference(colour, EncodePng(cv::Mat1w(3, 4, uint16_t{5})), cam, "p").status(),
              kInvalid, "p (depth): image is 4x3 but the camera is 4x2"));
  EXPECT_TRUE(IsError(ReadPngReference(EncodePng(cv::Mat(2, 5, CV_8UC3)), depth, cam, "p").status(),
                      kInvalid, "p (colour): image is 5x2 but the camera is 4x2"));
  EXPECT_TRUE(IsError(ReadPngReference("GIF89a....", depth, cam, "p").status(), kInvalid,
                      "p (colour): not a PNG or JPEG file"));
  PngReadOptions zero;
  zero.depth_scale = 0;
  EXPECT_TRUE(IsError(ReadPngReference(colour, depth, cam, "p", zero).status(), kInvalid,
                      "depth_scale must be finite and > 0"));
  PngReadOptions small;
  small.validation.max_pixels = 7;
  EXPECT_TRUE(IsError(ReadPngReference(colour, depth, cam, "p", small).status(), kExhausted,
                      "exceeds the limit of 7 pixels"));
  // A PNG header claiming a huge image is refused before decoding.
  std::string huge = depth;
  const uint32_t big = 0x00ffffff;  // big-endian width
  const unsigned char be[4] = {uchar(big >> 24), uchar(big >> 16), uchar(big >> 8), uchar(big)};
  std::memcpy(&huge[16], be, 4);
  EXPECT_TRUE(IsError(ReadPngReference(colour, huge, cam, "p").status(), kExhausted,
                      "p (depth): image size 16777215x2"));
  // Truncations and mutations never crash.
  std::mt19937 rng(9);
  for (size_t n = 0; n < colour.size(); n += 7)
    EXPECT_FALSE(ReadPngReference(colour.substr(0, n), depth, cam, "p").ok());
  for (int i = 0; i < 500; ++i) {
    std::string c = colour, d = depth;
    std::string& t = (i % 2) ? c : d;
    for (int e = 0; e < 4; ++e) t[rng() % t.size()] = static_cast<char>(rng());
    (void)ReadPngReference(c, d, cam, "p");
  }
}

// ---- Plain images -----------------------------------------------------------------------------
TEST(EncodeImageTest, RawIsToneMappedSrgb) {
  cv::Mat3f img(1, 2);
  img(0, 0) = cv::Vec3f(0.2158605f, 0.0f, 1.0f);
  img(0, 1) = cv::Vec3f(0.2158605f / 2, kNaN, 5.0f);
  auto raw = EncodeImage(img, ImageEncoding::kRaw);
  ASSERT_TRUE(raw.ok());
  ASSERT_EQ(raw->size(), 6u);
  EXPECT_EQ(uint8_t((*raw)[0]), 128);
  EXPECT_EQ(uint8_t((*raw)[1]), 0);
  EXPECT_EQ(uint8_t((*raw)[2]), 255);
  EXPECT_EQ(uint8_t((*raw)[3]), 92);   // 0.10793: 1.055 * 0.10793^(1/2.4) - 0.055 = 0.3622 -> 92
  EXPECT_EQ(uint8_t((*raw)[4]), 0);    // NaN -> black
  EXPECT_EQ(uint8_t((*raw)[5]), 255);  // clamped
  auto raw_exposed = EncodeImage(img, ImageEncoding::kRaw, 1.0f);
  ASSERT_TRUE(raw_exposed.ok());
  EXPECT_EQ(uint8_t((*raw_exposed)[3]), 128);  // one stop up
  EXPECT_FALSE(EncodeImage(cv::Mat3f(), ImageEncoding::kPng).ok());
}

// The 8-bit encoders use a threshold table; it must equal LinearToSrgb8 (the reference formula)
// everywhere: at every code boundary and a few ulps around it, on random values, and on the
// special values, with and without exposure.
TEST(EncodeImageTest, TableToneMapEqualsLinearToSrgb8) {
  std::vector<float> values = {0.0f,
                               -0.0f,
                               -1.0f,
                               kNaN,
                               std::numeric_limits<float>::infinity(),
                               -std::numeric_limits<float>::infinity(),
                               std::numeric_limits<float>::denorm_min(),
                               1.0f,
                               1e30f};
  for (int k = 0; k <= 256; ++k) {
    const float boundary = SrgbToLinear((static_cast<float>(k) - 0.5f) / 255.0f);
    float up = boundary, down = boundary;
    for (int i = 0; i < 4; ++i) {
      values.push_back(up);
      values.push_back(down);
      up = std::nextafter(up, 2.0f);
      down = std::nextafter(down, -1.0f);
    }
  }
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> any(-0.1f, 1.5f);
  while (values.size() % 3 != 0 || values.size() < 30000) values.push_back(any(rng));
  const int pixels = static_cast<int>(values.size() / 3);
  cv::Mat3f img(1, pixels);
  std::memcpy(img.ptr<float>(0), values.data(), values.size() * sizeof(float));
  for (const float exposure : {0.0f, 1.5f, -2.0f}) {
    auto raw = EncodeImage(img, ImageEncoding::kRaw, exposure);
    ASSERT_TRUE(raw.ok());
    ASSERT_EQ(raw->size(), values.size());
    int mismatches = 0;
    for (size_t i = 0; i < values.size(); ++i)
      mismatches += uint8_t((*raw)[i]) != LinearToSrgb8(values[i], exposure);
    EXPECT_EQ(mismatches, 0) << "exposure " << exposure;
  }
}

TEST(EncodeImageTest, FilesRoundTrip) {
  const std::string dir = TempDir("images");
  cv::Mat3f img(6, 9);
  std::mt19937 rng(2);
  std::uniform_real_distribution<float> c(0.01f, 1.0f);
  for (auto& p : img) p = cv::Vec3f(c(rng), c(rng), c(rng));
  ASSERT_TRUE(WriteImageFile(img, dir + "/a.exr").ok());
  ASSERT_TRUE(WriteImageFile(img, dir + "/a.PNG").ok());
  // JPEG: a flat colour (noise does not survive 4:2:0 chroma subsampling).
  const cv::Mat3f flat(6, 9, cv::Vec3f(0.2f, 0.5f, 0.8f));
  ASSERT_TRUE(WriteImageFile(flat, dir + "/a.jpg").ok());
  EXPECT_TRUE(IsError(WriteImageFile(img, dir + "/a.bmp"), kInvalid, "unknown image extension"));
  auto exr = ReadImageFile(dir + "/a.exr");
  auto png = ReadImageFile(dir + "/a.PNG");
  auto jpg = ReadImageFile(dir + "/a.jpg");
  ASSERT_TRUE(exr.ok() && png.ok() && jpg.ok()) << exr.status() << png.status() << jpg.status();
  for (int v = 0; v < 6; ++v)
    for (int u = 0; u < 9; ++u)
      for (int k = 0; k < 3; ++k) {
        const float x = img(v, u)[k];
        EXPECT_EQ((*exr)(v, u)[k], RoundToHalf(x));
        EXPECT_FLOAT_EQ((*png)(v, u)[k], SrgbToLinear(LinearToSrgb8(x) / 255.0f));
        EXPECT_NEAR((*jpg)(v, u)[k], flat(v, u)[k], 0.02f);
      }
  auto mem_exr = EncodeImage(img, ImageEncoding::kExr, 1.0f);
  ASSERT_TRUE(mem_exr.ok());
  std::ofstream(dir + "/m.exr", std::ios::binary) << *mem_exr;
  auto m = ReadImageFile(dir + "/m.exr");
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ((*m)(2, 3)[1], RoundToHalf(2.0f * img(2, 3)[1]));
  EXPECT_TRUE(IsError(ReadImageFile(dir + "/missing.png").status(), absl::StatusCode::kNotFound,
                      "missing.png: no such file"));
}

TEST(EncodeImageTest, MaskPng) {
  const std::string dir = TempDir("mask");
  cv::Mat1f m(1, 5);
  m(0, 0) = 0.0f;
  m(0, 1) = 0.5f;
  m(0, 2) = 1.0f;
  m(0, 3) = 7.0f;
  m(0, 4) = kNaN;
  ASSERT_TRUE(WriteMaskPng(m, dir + "/m.png").ok());
  const cv::Mat g = cv::imread(dir + "/m.png", cv::IMREAD_UNCHANGED);
  ASSERT_EQ(g.type(), CV_8UC1);
  EXPECT_EQ(g.at<uchar>(0, 0), 0);
  EXPECT_EQ(g.at<uchar>(0, 1), 128);
  EXPECT_EQ(g.at<uchar>(0, 2), 255);
  EXPECT_EQ(g.at<uchar>(0, 3), 255);
  EXPECT_EQ(g.at<uchar>(0, 4), 0);
}

// ---- Bundles ----------------------------------------------------------------------------------
void ExpectIdentical(const ReferenceImage& a, const ReferenceImage& b, bool exact_disparity) {
  EXPECT_EQ(a.name, b.name);
  EXPECT_TRUE(a.camera == b.camera);
  EXPECT_TRUE(BitEqual(a.colour, b.colour));
  EXPECT_TRUE(BitEqual(a.albedo, b.albedo));
  EXPECT_TRUE(BitEqual(a.normals, b.normals));
  EXPECT_TRUE(BitEqual(a.coverage, b.coverage));
  EXPECT_TRUE(BitEqual(a.object_id, b.object_id));
  if (exact_disparity) {
    EXPECT_TRUE(BitEqual(a.disparity, b.disparity));
  } else {
    for (int v = 0; v < a.height(); ++v)
      for (int u = 0; u < a.width(); ++u)
        EXPECT_NEAR(a.disparity(v, u), b.disparity(v, u), 2.5e-7f * b.disparity(v, u));
  }
}

TEST(BundleTest, RoundTripIsIdentical) {
  std::vector<ReferenceImage> refs = {TestRef(8, 6, "ref0"), TestRef(5, 7, "ref_1.a")};
  refs[1].camera = *Camera::LookAt(5, 7, 40.0, {2, 1, -3}, {0, 0.5, 0}, {0, -1, 0});
  for (DepthKind kind : {DepthKind::kDisparity, DepthKind::kZDepth, DepthKind::kRange}) {
    const std::string dir = TempDir(std::string("bundle_") + DepthKindName(kind));
    ExrWriteOptions wo;
    wo.depth_kind = kind;
    ASSERT_TRUE(WriteBundle(dir, refs, wo).ok());
    EXPECT_TRUE(fs::exists(dir + "/ref0.exr") && fs::exists(dir + "/ref0.json") &&
                fs::exists(dir + "/ref_1.a.exr"));
    ExrReadOptions ro;
    ro.depth_kind = DepthKind::kZDepth;  // overridden by bundle.json
    auto back = ReadBundle(dir, ro);
    ASSERT_TRUE(back.ok()) << back.status();
    ASSERT_EQ(back->size(), 2u);
    for (size_t i = 0; i < 2; ++i)
      ExpectIdentical((*back)[i], refs[i], kind == DepthKind::kDisparity);
  }
}

TEST(BundleTest, Errors) {
  const std::string dir = TempDir("bundle_err");
  std::vector<ReferenceImage> bad = {TestRef(4, 3, "../evil")};
  EXPECT_TRUE(IsError(WriteBundle(dir, bad), kInvalid,
                      "reference name \"../evil\" is not a plain file name"));
  std::vector<ReferenceImage> dup = {TestRef(4, 3, "a"), TestRef(4, 3, "a")};
  EXPECT_TRUE(IsError(WriteBundle(dir, dup), kInvalid, "\"a\" appears twice"));
  EXPECT_TRUE(
      IsError(ReadBundle(dir).status(), absl::StatusCode::kNotFound, "bundle.json: no such file"));
  auto write = [&](const std::string& s) { std::ofstream(dir + "/bundle.json") << s; };
  write("{\"references\": [\"x\"], \"depth_kind\": \"inverse\"}");
  EXPECT_TRUE(IsError(ReadBundle(dir).status(), kInvalid, "bundle.json: depth kind must be"));
  write("{\"references\": [\"x\"]}");
  EXPECT_TRUE(IsError(ReadBundle(dir).status(), kInvalid,
                      "\"depth_kind\" (\"z\", \"range\" or \"disparity\") is required"));
  write("{\"references\": [\"/etc/passwd\"], \"depth_kind\": \"z\"}");
  EXPECT_TRUE(IsError(ReadBundle(dir).status(), kInvalid, "is not a plain file name"));
  write("{\"references\": [\"x\"], \"depth_kind\": \"z\"}");
  EXPECT_TRUE(
      IsError(ReadBundle(dir).status(), absl::StatusCode::kNotFound, "x.json: no such file"));
  write("{\"references\": [], \"depth_kind\": \"z\"}");
  EXPECT_TRUE(IsError(ReadBundle(dir).status(), kInvalid, "non-empty array"));
  write("not json at all {");
  EXPECT_FALSE(ReadBundle(dir).ok());
}

}  // namespace
}  // namespace relight
