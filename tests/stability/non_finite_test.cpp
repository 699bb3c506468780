// Stability: NaN / Inf in inputs, per the validation policy (core/reference.h, docs/image-io.md):
// an INVALID_ARGUMENT naming the image, plane or channel and pixel; or, with
// ValidationOptions.mask_non_finite, the pixel becomes background and the rest of the pipeline runs
// on finite data. Through core/image_io (EXR bytes holding NaN / Inf, written by an independent
// minimal writer and by WriteExrReference) and through Scene::AddReference / SetLight /
// QueryPoints. Extreme finite depths (denormal, FLT_MAX) must not turn into NaN either.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <map>

#include "absl/strings/str_cat.h"
#include "core/image_io.h"
#include "core/scene.h"
#include "tests/stability/stability_util.h"

namespace relight::stability {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr auto kInvalid = absl::StatusCode::kInvalidArgument;

// ---- A minimal OpenEXR writer (scanline, uncompressed), from the file-format document ---------
// Channels FLOAT or HALF, stored sorted by name as the format requires.
uint16_t FloatToHalf(float f) {
  uint32_t x;
  std::memcpy(&x, &f, 4);
  const uint16_t sign = (x >> 16) & 0x8000;
  if (std::isnan(f)) return sign | 0x7e00;
  if (std::isinf(f) || std::abs(f) >= 65520.0f) return sign | 0x7c00;
  if (std::abs(f) < 6.1035156e-05f) return sign;  // flush subnormals: not needed here
  const int e = static_cast<int>((x >> 23) & 0xff) - 127 + 15;
  return sign | static_cast<uint16_t>(e << 10) | static_cast<uint16_t>((x >> 13) & 0x3ff);
}

class RawExrWriter {
 public:
  RawExrWriter(int w, int h) : w_(w), h_(h) {}
  RawExrWriter& Set(const std::string& name, std::vector<float> v, bool half = false) {
    channels_[name] = {std::move(v), half};
    return *this;
  }
  RawExrWriter& Fill(const std::string& name, float x, bool half = false) {
    return Set(name, std::vector<float>(static_cast<size_t>(w_) * h_, x), half);
  }
  RawExrWriter& Poke(const std::string& name, int u, int v, float x) {
    channels_.at(name).first[static_cast<size_t>(v) * w_ + u] = x;
    return *this;
  }
  std::string Build() const {
    std::string out = {'\x76', '\x2f', '\x31', '\x01'};
    I32(out, 2);
    std::string ch;
    for (const auto& [name, c] : channels_) {
      ch += name;
      ch += '\0';
      I32(ch, c.second ? 1 : 2);  // HALF : FLOAT
      ch += std::string(4, '\0');
      I32(ch, 1);
      I32(ch, 1);
    }
    ch += '\0';
    Attr(out, "channels", "chlist", ch);
    Attr(out, "compression", "compression", std::string(1, '\0'));
    std::string box;
    I32(box, 0);
    I32(box, 0);
    I32(box, w_ - 1);
    I32(box, h_ - 1);
    Attr(out, "dataWindow", "box2i", box);
    Attr(out, "displayWindow", "box2i", box);
    Attr(out, "lineOrder", "lineOrder", std::string(1, '\0'));
    std::string one;
    F32(one, 1.0f);
    Attr(out, "pixelAspectRatio", "float", one);
    std::string centre;
    F32(centre, 0);
    F32(centre, 0);
    Attr(out, "screenWindowCenter", "v2f", centre);
    Attr(out, "screenWindowWidth", "float", one);
    out += '\0';
    size_t line_bytes = 0;
    for (const auto& [name, c] : channels_)
      line_bytes += static_cast<size_t>(w_) * (c.second ? 2 : 4);
    const size_t table = out.size();
    for (int y = 0; y < h_; ++y) {
      const uint64_t off = table + 8 * static_cast<uint64_t>(h_) + y * (8 + line_bytes);
      out.append(reinterpret_cast<const char*>(&off), 8);
    }
    for (int y = 0; y < h_; ++y) {
      I32(out, y);
      I32(out, static_cast<int32_t>(line_bytes));
      for (const auto& [name, c] : channels_)
        for (int x = 0; x < w_; ++x) {
          const float f = c.first[static_cast<size_t>(y) * w_ + x];
          if (c.second) {
            const uint16_t hbits = FloatToHalf(f);
            out.append(reinterpret_cast<const char*>(&hbits), 2);
          } else {
            F32(out, f);
          }
        }
    }
    return out;
  }

 private:
  static void I32(std::string& s, int32_t x) { s.append(reinterpret_cast<const char*>(&x), 4); }
  static void F32(std::string& s, float x) { s.append(reinterpret_cast<const char*>(&x), 4); }
  static void Attr(std::string& s, const std::string& n, const std::string& t,
                   const std::string& v) {
    s += n;
    s += '\0';
    s += t;
    s += '\0';
    I32(s, static_cast<int32_t>(v.size()));
    s += v;
  }
  int w_, h_;
  std::map<std::string, std::pair<std::vector<float>, bool>> channels_;
};

constexpr int kW = 12, kH = 9;
constexpr int kBadU = 7, kBadV = 4;

Camera TestCamera() { return MakeCamera(kW, kH, 50, Eigen::Vector3d(0.5, -0.2, 0)); }

// A plane at depth 5 with every optional channel, as z-depth or disparity.
RawExrWriter GoodExr(bool disparity = false) {
  RawExrWriter e(kW, kH);
  e.Fill("R", 0.5f).Fill("G", 0.25f, /*half=*/true).Fill("B", 0.125f);
  if (disparity) {
    e.Fill("disparity", 0.2f);
  } else {
    e.Fill("Z", 5.0f);
  }
  e.Fill("N.X", 0.0f).Fill("N.Y", 0.0f).Fill("N.Z", -1.0f);
  e.Fill("albedo.R", 0.4f).Fill("albedo.G", 0.4f).Fill("albedo.B", 0.4f);
  e.Fill("A", 1.0f);
  return e;
}

struct BadChannel {
  const char* channel;
  float value;
  bool disparity_file;
  const char* expect;  // message part besides the file name and the pixel
};

class ExrNonFiniteTest : public ::testing::TestWithParam<BadChannel> {};

TEST_P(ExrNonFiniteTest, ErrorNamesThePixelOrMaskModeMasksIt) {
  const BadChannel& bc = GetParam();
  RawExrWriter e = GoodExr(bc.disparity_file);
  e.Poke(bc.channel, kBadU, kBadV, bc.value);
  const std::string bytes = e.Build();
  ExrReadOptions opt;
  opt.depth_kind = bc.disparity_file ? DepthKind::kDisparity : DepthKind::kZDepth;
  const std::string pixel = absl::StrCat("(", kBadU, ", ", kBadV, ")");
  auto bad = ReadExrReference(bytes, "upload.exr", TestCamera(), opt);
  EXPECT_TRUE(IsError(bad.status(), kInvalid, {"upload.exr", bc.expect, pixel}));

  // Masked: that pixel is background in every plane, the others are intact, and the masked
  // reference runs through the whole pipeline with finite outputs.
  opt.validation.mask_non_finite = true;
  auto ref = ReadExrReference(bytes, "upload.exr", TestCamera(), opt);
  ASSERT_TRUE(ref.ok()) << ref.status();
  EXPECT_EQ(ref->disparity(kBadV, kBadU), 0.0f);
  EXPECT_EQ(ref->colour(kBadV, kBadU), cv::Vec3f(0, 0, 0));
  EXPECT_EQ(cv::countNonZero(ref->disparity), kW * kH - 1);
  EXPECT_FLOAT_EQ(ref->disparity(kBadV - 1, kBadU), 0.2f);
  for (const cv::Mat& m : {cv::Mat(ref->colour), cv::Mat(ref->disparity), cv::Mat(ref->albedo),
                           cv::Mat(ref->normals), cv::Mat(ref->coverage)})
    EXPECT_EQ(CountNonFinite(m), 0);
  Scene scene;
  ASSERT_TRUE(scene.AddReference("masked", *ref).ok());
  Light l;
  l.kind = LightKind::kPoint;
  l.position = {0.5, -0.2, 0};
  ASSERT_TRUE(scene.SetLight("l", l).ok());
  RenderOptions ro;
  ro.hole_radius = 0;
  auto frame = scene.Render(ref->camera, ro);
  ASSERT_TRUE(frame.ok());
  ASSERT_TRUE(FrameIsFinite(*frame));
  EXPECT_EQ(frame->valid(kBadV, kBadU), 0) << "a masked pixel was rendered";
  EXPECT_EQ(cv::countNonZero(frame->valid), kW * kH - 1);
}

INSTANTIATE_TEST_SUITE_P(
    Channels, ExrNonFiniteTest,
    ::testing::Values(BadChannel{"Z", kNaN, false, "channel 'Z' is NaN at pixel"},
                      BadChannel{"Z", -kInf, false, "channel 'Z' is -inf at pixel"},
                      BadChannel{"disparity", kNaN, true, "channel 'disparity' is NaN at pixel"},
                      BadChannel{"disparity", kInf, true, "channel 'disparity' is +inf at pixel"},
                      BadChannel{"disparity", -kInf, true, "channel 'disparity' is -inf at pixel"},
                      BadChannel{"R", kNaN, false, "plane 'colour' is NaN at pixel"},
                      BadChannel{"G", kInf, false, "plane 'colour' is +inf at pixel"},  // half
                      BadChannel{"N.Y", kNaN, false, "plane 'normals' is NaN at pixel"},
                      BadChannel{"albedo.B", -kInf, false, "plane 'albedo' is -inf at pixel"},
                      BadChannel{"A", kNaN, false, "plane 'coverage' is NaN at pixel"}),
    [](const ::testing::TestParamInfo<BadChannel>& info) {
      std::string n = info.param.channel;
      for (char& c : n)
        if (c == '.') c = '_';
      const float x = info.param.value;
      return n + (std::isnan(x) ? "_nan" : x > 0 ? "_pinf" : "_minf");
    });

// +inf z-depth and 0 are background by policy, not errors.
TEST(ExrNonFiniteExtraTest, PositiveInfiniteDepthIsBackground) {
  RawExrWriter e = GoodExr();
  e.Poke("Z", kBadU, kBadV, kInf).Poke("Z", 0, 0, 0.0f);
  auto ref = ReadExrReference(e.Build(), "inf.exr", TestCamera());
  ASSERT_TRUE(ref.ok()) << ref.status();
  EXPECT_FALSE(ref->IsForeground(kBadU, kBadV));
  EXPECT_FALSE(ref->IsForeground(0, 0));
  EXPECT_EQ(cv::countNonZero(ref->disparity), kW * kH - 2);
}

// The library's own writer stores NaN colour verbatim; reading the bytes back names the pixel.
TEST(ExrNonFiniteExtraTest, WriterRoundTripOfNaNColourNamesThePixel) {
  auto ref = ReadExrReference(GoodExr().Build(), "good.exr", TestCamera());
  ASSERT_TRUE(ref.ok()) << ref.status();
  ReferenceImage bad = *ref;
  bad.colour = bad.colour.clone();
  bad.colour(kBadV, kBadU)[1] = kNaN;
  auto bytes = WriteExrReference(bad);
  ASSERT_TRUE(bytes.ok()) << bytes.status();
  auto back = ReadExrReference(*bytes, "written.exr", std::nullopt);
  EXPECT_TRUE(
      IsError(back.status(), kInvalid, {"written.exr", "plane 'colour' is NaN at pixel (7, 4)"}));
  ExrReadOptions mask;
  mask.validation.mask_non_finite = true;
  auto masked = ReadExrReference(*bytes, "written.exr", std::nullopt, mask);
  ASSERT_TRUE(masked.ok()) << masked.status();
  EXPECT_EQ(masked->disparity(kBadV, kBadU), 0.0f);
}

// Depths at the ends of float: a denormal z overflows the disparity to +inf (an error naming the
// pixel); z = 3e38 would give a denormal disparity (3.3e-39). Policy (core/reference.h): a
// disparity below FLT_MIN (depth beyond ~8.5e37) is background, because tracing threads run with
// denormals-are-zero and would disagree with the others about such a pixel. It must neither
// become NaN nor disturb the near plane beside it.
TEST(ExrNonFiniteExtraTest, ExtremeFiniteDepths) {
  RawExrWriter tiny = GoodExr();
  tiny.Poke("Z", kBadU, kBadV, 1e-40f);
  EXPECT_TRUE(IsError(ReadExrReference(tiny.Build(), "tiny.exr", TestCamera()).status(), kInvalid,
                      {"tiny.exr", "(7, 4)"}));
  RawExrWriter huge = GoodExr();
  huge.Poke("Z", kBadU, kBadV, 3e38f);
  auto ref = ReadExrReference(huge.Build(), "huge.exr", TestCamera());
  ASSERT_TRUE(ref.ok()) << ref.status();
  EXPECT_EQ(ref->disparity(kBadV, kBadU), 0.0f) << "a denormal disparity is background";
  // The same through the in-memory path: ValidateReference flushes it too.
  ReferenceImage direct = *ref;
  direct.disparity = ref->disparity.clone();
  direct.disparity(kBadV, kBadU) = 3.3e-39f;
  ASSERT_TRUE(ValidateReference(direct).ok());
  EXPECT_EQ(direct.disparity(kBadV, kBadU), 0.0f);
  Scene scene;
  ASSERT_TRUE(scene.AddReference("huge", *ref).ok());
  Light l;
  l.kind = LightKind::kDirectional;
  l.direction = Eigen::Vector3d(0.1, 0.2, 1).normalized();
  ASSERT_TRUE(scene.SetLight("l", l).ok());
  auto mask = scene.VisibilityMask("huge", "l");
  ASSERT_TRUE(mask.ok());
  ASSERT_TRUE(MaskIsSane(*mask));
  // The plane at depth 5 faces the light and nothing blocks it.
  int unlit = 0;
  for (int v = 0; v < kH; ++v)
    for (int u = 0; u < kW; ++u)
      if (!(u == kBadU && v == kBadV)) unlit += (*mask)(v, u) != 1.0f;
  EXPECT_EQ(unlit, 0) << "a far pixel shadows the near plane";
  auto frame = scene.Render(ref->camera);
  ASSERT_TRUE(frame.ok());
  EXPECT_TRUE(FrameIsFinite(*frame));
}

// ---- Scene::AddReference with non-finite planes ------------------------------------------------
struct PlanePoke {
  const char* plane;
  float value;
  const char* expect;
};

class AddReferenceNonFiniteTest : public ::testing::TestWithParam<PlanePoke> {};

TEST_P(AddReferenceNonFiniteTest, RejectedWithPlaneAndPixelAndNothingAdded) {
  const PlanePoke& p = GetParam();
  auto good = ReadExrReference(GoodExr().Build(), "good.exr", TestCamera());
  ASSERT_TRUE(good.ok());
  ReferenceImage ref = *good;
  ref.colour = ref.colour.clone();
  ref.disparity = ref.disparity.clone();
  ref.albedo = ref.albedo.clone();
  ref.normals = ref.normals.clone();
  ref.coverage = ref.coverage.clone();
  const std::string plane = p.plane;
  if (plane == "disparity") ref.disparity(kBadV, kBadU) = p.value;
  if (plane == "colour") ref.colour(kBadV, kBadU)[2] = p.value;
  if (plane == "albedo") ref.albedo(kBadV, kBadU)[0] = p.value;
  if (plane == "normals") ref.normals(kBadV, kBadU)[1] = p.value;
  if (plane == "coverage") ref.coverage(kBadV, kBadU) = p.value;
  Scene scene;
  EXPECT_TRUE(IsError(scene.AddReference("bad", ref), kInvalid, {p.expect, "(7, 4)"}));
  EXPECT_TRUE(scene.References().empty());
  auto frame = scene.Render(TestCamera());
  ASSERT_TRUE(frame.ok());
  EXPECT_EQ(cv::countNonZero(frame->valid), 0);
}

INSTANTIATE_TEST_SUITE_P(
    Planes, AddReferenceNonFiniteTest,
    ::testing::Values(PlanePoke{"disparity", kNaN, "plane 'disparity' is NaN"},
                      PlanePoke{"disparity", kInf, "plane 'disparity' is +inf"},
                      PlanePoke{"disparity", -1.0f, "plane 'disparity' is negative"},
                      PlanePoke{"colour", -kInf, "plane 'colour' is -inf"},
                      PlanePoke{"albedo", kNaN, "plane 'albedo' is NaN"},
                      PlanePoke{"normals", kInf, "plane 'normals' is +inf"},
                      PlanePoke{"coverage", kNaN, "plane 'coverage' is NaN"}),
    [](const ::testing::TestParamInfo<PlanePoke>& info) {
      const float x = info.param.value;
      return std::string(info.param.plane) + (std::isnan(x)   ? "_nan"
                                              : std::isinf(x) ? (x > 0 ? "_pinf" : "_minf")
                                                              : "_negative");
    });

// ---- Lights, cameras and point queries ---------------------------------------------------------
TEST(NonFiniteApiTest, LightsWithNonFiniteFieldsAreRejectedByName) {
  Scene scene;
  Light l;
  l.kind = LightKind::kPoint;
  Light a = l;
  a.position.y() = kNaN;
  EXPECT_TRUE(IsError(scene.SetLight("a", a).status(), kInvalid, {"light.position"}));
  Light b = l;
  b.intensity.x() = kInf;
  EXPECT_TRUE(IsError(scene.SetLight("b", b).status(), kInvalid, {"light.intensity"}));
  Light c = l;
  c.kind = LightKind::kDirectional;
  c.direction = Eigen::Vector3d::Zero();
  EXPECT_TRUE(IsError(scene.SetLight("c", c).status(), kInvalid, {"light.direction"}));
  Light d = l;
  d.range = std::nan("");
  EXPECT_TRUE(IsError(scene.SetLight("d", d).status(), kInvalid, {"light.range"}));
  Light e = l;
  e.kind = LightKind::kArea;
  e.radius = kInf;
  e.shape = AreaShape::kSphere;
  EXPECT_TRUE(IsError(scene.SetLight("e", e).status(), kInvalid, {"light.radius"}));
  EXPECT_TRUE(scene.Lights().empty());
}

// A direction that is finite but whose squared norm overflows (1e200 x d) or underflows
// (1e-200 x d) double is a valid direction: it behaves as its unit direction, never silently a
// zero vector (ValidateLight and CanonicalLight use stableNorm).
TEST(NonFiniteApiTest, HugeDirectionBehavesAsItsUnitDirection) {
  auto ref = ReadExrReference(GoodExr().Build(), "good.exr", TestCamera());
  ASSERT_TRUE(ref.ok());
  Scene scene;
  ASSERT_TRUE(scene.AddReference("r", *ref).ok());
  Light unit;
  unit.kind = LightKind::kDirectional;
  unit.direction = Eigen::Vector3d(0.2, 0.1, 1).normalized();
  ASSERT_TRUE(scene.SetLight("unit", unit).ok());
  auto a = scene.VisibilityMask("r", "unit");
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(cv::countNonZero(*a), kW * kH);
  for (double scale : {1e200, 1e-200}) {
    SCOPED_TRACE(scale);
    Light extreme = unit;
    extreme.direction = scale * Eigen::Vector3d(0.2, 0.1, 1);
    const std::string id = scale > 1 ? "huge" : "tiny";
    auto st = scene.SetLight(id, extreme);
    ASSERT_TRUE(st.ok()) << st.status();
    auto b = scene.VisibilityMask("r", id);
    ASSERT_TRUE(b.ok());
    // Scene stores CanonicalLight(light): the direction is scaled without overflow.
    EXPECT_EQ(cv::countNonZero(*a != *b), 0) << "an extreme direction vector changed the shadows";
  }
  auto frame = scene.Render(ref->camera);
  ASSERT_TRUE(frame.ok());
  EXPECT_TRUE(FrameIsFinite(*frame));
}

TEST(NonFiniteApiTest, CamerasAndPointQueries) {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  K(0, 0) = K(1, 1) = 20;
  Eigen::Matrix3d Kn = K;
  Kn(0, 2) = kNaN;
  EXPECT_TRUE(IsError(Camera::Create(8, 8, Kn, Eigen::Matrix4d::Identity()).status(), kInvalid,
                      {"camera.K"}));
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  M(1, 3) = kInf;
  EXPECT_TRUE(IsError(Camera::Create(8, 8, K, M).status(), kInvalid, {"world_to_camera"}));
  EXPECT_FALSE(Camera::LookAt(8, 8, kNaN, {0, 0, 0}, {0, 0, 1}, {0, -1, 0}).ok());
  EXPECT_FALSE(Camera::LookAt(8, 8, 50, {0, 0, 0}, {0, 0, kInf}, {0, -1, 0}).ok());

  Scene scene;
  auto ref = ReadExrReference(GoodExr().Build(), "good.exr", TestCamera());
  ASSERT_TRUE(ref.ok());
  ASSERT_TRUE(scene.AddReference("r", *ref).ok());
  Light l;
  l.kind = LightKind::kPoint;
  ASSERT_TRUE(scene.SetLight("l", l).ok());
  const std::vector<Eigen::Vector3d> pts = {{0, 0, 1}, {0, kNaN, 1}};
  const std::vector<std::string> ids = {"l"};
  EXPECT_TRUE(IsError(scene.QueryPoints(pts, ids).status(), kInvalid, {"points[1]"}));
}

}  // namespace
}  // namespace relight::stability
