// Stability: the same built-in scene scaled by 1e-4 ... 1e5 and moved 1e5 units from the origin
// (MakeScene(name, scale, offset)) must give the same visibility masks and the same rendered
// frames as the unscaled scene. Point-light intensity is multiplied by scale^2 (I / r^2 is then
// invariant), so frames compare without further normalisation. Where float precision limits the
// invariance (OpenEXR's float camera attributes), the limit is stated in docs/stability.md and
// tested below. Tolerances were measured on this suite and are stated next to each assertion.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>

#include "absl/strings/str_cat.h"
#include "core/image_io.h"
#include "core/scene.h"
#include "core/synth/ground_truth.h"
#include "core/synth/scenes.h"
#include "tests/stability/stability_util.h"

namespace relight::stability {
namespace {

constexpr int kSize = 64;
constexpr int kRefs = 3;
const char* kSceneName = "tabletop";

// Light in unscaled scene coordinates, mapped like MakeScene maps the scene's own lights.
Light KeyLight(double scale, const Eigen::Vector3d& offset) {
  Light l;
  l.kind = LightKind::kPoint;
  l.position = scale * Eigen::Vector3d(1.2, -0.8, 2.5) + offset;
  l.intensity = Eigen::Vector3f::Constant(static_cast<float>(8.0 * scale * scale));
  return l;
}

struct Result {
  std::vector<ReferenceImage> refs;
  std::vector<cv::Mat1f> masks;
  Frame frame;
  Frame raycast;
  cv::Mat1f true_mask0;
};

// The whole pipeline at one scale/offset: ground-truth references, Scene, one point light, one
// forward-warped and one ray-cast frame from between references 0 and 1.
Result RunPipeline(double scale, const Eigen::Vector3d& offset) {
  Result r;
  auto synth = MakeScene(kSceneName, scale, offset);
  EXPECT_TRUE(synth.ok()) << synth.status();
  if (!synth.ok()) return r;
  auto gt = GroundTruth::Create(*synth);
  EXPECT_TRUE(gt.ok()) << gt.status();
  if (!gt.ok()) return r;
  Scene scene;
  for (const Camera& c : ReferenceCameras(*synth, kRefs, kSize, kSize)) {
    r.refs.push_back(gt->RenderReference(c));
    EXPECT_TRUE(scene.AddReference(absl::StrCat("r", r.refs.size()), r.refs.back()).ok());
  }
  const Light light = KeyLight(scale, offset);
  EXPECT_TRUE(scene.SetLight("key", light).ok());
  for (int i = 0; i < kRefs; ++i) {
    auto m = scene.VisibilityMask(absl::StrCat("r", i + 1), "key");
    EXPECT_TRUE(m.ok()) << m.status();
    r.masks.push_back(m.ok() ? *m : cv::Mat1f());
  }
  r.true_mask0 = gt->TrueVisibility(r.refs[0], light, 1);
  const Camera view = ViewBetween(*synth, 0.5 / kRefs, kSize, kSize);
  auto f = scene.Render(view);
  EXPECT_TRUE(f.ok()) << f.status();
  if (f.ok()) r.frame = *f;
  RenderOptions rc;
  rc.mode = ViewMode::kRayCast;
  auto g = scene.Render(view, rc);
  EXPECT_TRUE(g.ok()) << g.status();
  if (g.ok()) r.raycast = *g;
  return r;
}

const Result& Baseline() {
  static const Result* r = new Result(RunPipeline(1.0, Eigen::Vector3d::Zero()));
  return *r;
}

struct ScaleCase {
  double scale;
  Eigen::Vector3d offset;
};

class ScaleOffsetTest : public ::testing::TestWithParam<ScaleCase> {};

int CountDiff(const cv::Mat1f& a, const cv::Mat1f& b) {
  return a.empty() || b.empty() ? -1 : cv::countNonZero(cv::abs(a - b) > 1e-6f);
}

// Pixels of two frames whose rgb differs by more than `tol` relative (to max(|a|, 1e-3)).
int CountRgbDiff(const Frame& a, const Frame& b, double tol, double* worst) {
  int n = 0;
  *worst = 0;
  for (int v = 0; v < a.rgb.rows; ++v)
    for (int u = 0; u < a.rgb.cols; ++u)
      for (int c = 0; c < 3; ++c) {
        const double x = a.rgb(v, u)[c], y = b.rgb(v, u)[c];
        const double d = std::abs(x - y) / std::max(std::abs(x), 1e-3);
        *worst = std::max(*worst, d);
        if (d > tol) {
          ++n;
          break;
        }
      }
  return n;
}

// Frames: finite, same validity, same colour within 1e-3 relative except on a few edge pixels
// (0.5 %), depth scaled by `scale` within 1e-4 relative where the source pixel is the same.
void ExpectFramesMatch(const Frame& a, const Frame& b, double scale, const char* what) {
  ASSERT_FALSE(a.rgb.empty()) << what;
  ASSERT_TRUE(FrameIsFinite(a)) << what;
  const int valid_diff = cv::countNonZero(a.valid != b.valid);
  EXPECT_LE(valid_diff, kSize * kSize / 500) << what;
  double worst = 0;
  const int rgb_diff = CountRgbDiff(a, b, 1e-3, &worst);
  EXPECT_LE(rgb_diff, kSize * kSize / 200) << what << ": worst relative " << worst;
  double worst_z = 0;
  for (int v = 0; v < kSize; ++v)
    for (int u = 0; u < kSize; ++u)
      if (a.valid(v, u) && b.valid(v, u) && a.source_pixel(v, u) == b.source_pixel(v, u))
        worst_z =
            std::max(worst_z, std::abs(a.depth(v, u) / scale - b.depth(v, u)) / b.depth(v, u));
  EXPECT_LT(worst_z, 1e-4) << what;
  ::testing::Test::RecordProperty(std::string(what) + "_pixels_differing",
                                  std::to_string(rgb_diff));
}

TEST_P(ScaleOffsetTest, MasksAndFramesMatchTheUnscaledScene) {
  const ScaleCase& sc = GetParam();
  const Result& base = Baseline();
  const Result got = RunPipeline(sc.scale, sc.offset);
  ASSERT_EQ(got.refs.size(), base.refs.size());
  const int fg = cv::countNonZero(base.refs[0].disparity > 0);
  ASSERT_GT(fg, kSize * kSize / 8);

  // References: same colour and object ids, disparity scaled by 1 / scale (double ground truth,
  // rounded to float once: a few ulp).
  for (int i = 0; i < kRefs; ++i) {
    EXPECT_EQ(cv::countNonZero(got.refs[i].object_id != base.refs[i].object_id), 0) << "ref " << i;
    double worst = 0;
    for (int v = 0; v < kSize; ++v)
      for (int u = 0; u < kSize; ++u) {
        const double a = base.refs[i].disparity(v, u), b = got.refs[i].disparity(v, u) * sc.scale;
        if (a > 0) worst = std::max(worst, std::abs(a - b) / a);
      }
    EXPECT_LT(worst, 1e-5) << "ref " << i;
  }

  // Visibility masks: identical up to a few pixels on shadow edges (float rounding of the local
  // vertices differs between scales). Stated tolerance: 0.5 % of the foreground per reference.
  int total_diff = 0;
  for (int i = 0; i < kRefs; ++i) {
    ASSERT_TRUE(MaskIsSane(got.masks[i]));
    const int d = CountDiff(got.masks[i], base.masks[i]);
    EXPECT_LE(d, fg / 200) << "ref " << i << ": " << d << " of " << fg << " pixels differ";
    total_diff += d;
  }
  RecordProperty("mask_pixels_differing", std::to_string(total_diff));
  // The pipeline's mask against the true visibility at this scale: as good as at scale 1.
  const int err_here = CountDiff(got.masks[0], got.true_mask0);
  const int err_base = CountDiff(base.masks[0], base.true_mask0);
  EXPECT_LE(err_here, err_base + fg / 200) << "scale " << sc.scale;

  ExpectFramesMatch(got.frame, base.frame, sc.scale, "warp");
}

// Ray-cast frames at every scale: finite, same validity and colour as at scale 1 (known issue 2
// of docs/stability.md, fixed: the blend no longer depends on which coincident sheet the closest
// hit picked, nor the silhouette fallback on near-equal depths; measured 0 differing pixels at
// every scale).
TEST_P(ScaleOffsetTest, RayCastFramesMatchTheUnscaledScene) {
  const ScaleCase& sc = GetParam();
  const Result& base = Baseline();
  const Result got = RunPipeline(sc.scale, sc.offset);
  ASSERT_FALSE(got.raycast.rgb.empty());
  ASSERT_TRUE(FrameIsFinite(got.raycast));
  ExpectFramesMatch(got.raycast, base.raycast, sc.scale, "raycast");
}

INSTANTIATE_TEST_SUITE_P(
    Scales, ScaleOffsetTest,
    ::testing::Values(
        ScaleCase{1e-4, Eigen::Vector3d::Zero()}, ScaleCase{1e-2, Eigen::Vector3d::Zero()},
        ScaleCase{1e2, Eigen::Vector3d::Zero()}, ScaleCase{1e4, Eigen::Vector3d::Zero()},
        ScaleCase{1e5, Eigen::Vector3d::Zero()}, ScaleCase{1.0, Eigen::Vector3d(1e5, 0, 0)},
        ScaleCase{1e-4, Eigen::Vector3d(-6e4, 8e4, 0)}, ScaleCase{1e5, Eigen::Vector3d(0, 1e5, 0)},
        ScaleCase{1e-2, Eigen::Vector3d(5.7735e4, 5.7735e4, 5.7735e4)}),
    [](const ::testing::TestParamInfo<ScaleCase>& info) {
      const int e = static_cast<int>(std::lround(std::log10(info.param.scale)));
      std::string name = e < 0 ? "scale_1e_m" + std::to_string(-e) : "scale_1e" + std::to_string(e);
      if (info.param.offset.norm() > 0) name += "_offset_1e5";
      return name;
    });

}  // namespace
}  // namespace relight::stability

namespace relight::stability {
namespace {

// The documented float limit: OpenEXR's worldToCamera / worldToNDC attributes are M44f, so a camera
// stored only in the EXR header keeps its centre to about |C| 2^-24 (a few ulp), while the JSON
// sidecar (CameraToJson) is exact to double rounding. At offset 1e5 and scale 1e-4 the header-only
// camera is off by ~1e-2 scene units, about 100 scene sizes: many pixels of reprojection error.
TEST(ScaleOffsetLimitTest, ExrHeaderCameraIsFloatSidecarIsDouble) {
  for (const auto& [scale, offset] :
       {std::pair{1.0, Eigen::Vector3d(0, 0, 0)}, std::pair{1.0, Eigen::Vector3d(1e5, 0, 0)},
        std::pair{1e-4, Eigen::Vector3d(-6e4, 8e4, 0)}}) {
    auto synth = MakeScene(kSceneName, scale, offset);
    ASSERT_TRUE(synth.ok());
    auto gt = GroundTruth::Create(*synth);
    ASSERT_TRUE(gt.ok());
    const Camera cam = ReferenceCameras(*synth, 1, 32, 32)[0];
    const ReferenceImage ref = gt->RenderReference(cam);
    auto bytes = WriteExrReference(ref);
    ASSERT_TRUE(bytes.ok()) << bytes.status();
    auto header = ReadExrReference(*bytes, "h.exr", std::nullopt);
    ASSERT_TRUE(header.ok()) << header.status();
    const double c = cam.center().norm();
    const double err = (header->camera.center() - cam.center()).norm();
    // Bound: float rounding of R and t (|t| ~ |C|), 16 ulp of |C| plus the rotation's rounding.
    EXPECT_LE(err, 16 * std::ldexp(c, -24) + 1e-6 * scale) << "scale " << scale;
    auto json = CameraFromJson(CameraToJson(cam));
    ASSERT_TRUE(json.ok());
    EXPECT_LE((json->center() - cam.center()).norm(), 1e-12 * std::max(c, 1.0));
    // Reprojection of a scene point through the header camera, in pixels.
    const Eigen::Vector3d X = synth->bounds.center();
    const Eigen::Vector3d a = cam.Project(X), b = header->camera.Project(X);
    const double px = std::hypot(a.x() - b.x(), a.y() - b.y());
    RecordProperty(absl::StrCat("header_camera_px_error_scale_", scale, "_offset_", offset.norm()),
                   std::to_string(px));
    if (offset.norm() / scale < 1e6) {
      EXPECT_LT(px, 0.05) << "header camera usable while |C| 6e-8 << footprint";
    } else {
      EXPECT_GT(px, 1.0) << "expected the documented float limit to show";
    }
  }
}

}  // namespace
}  // namespace relight::stability
