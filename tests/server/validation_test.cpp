// server/validation: QueryVisibility's request checks and its bounds on the work of one call
// (CheckQueryWork), at the exact limits.
#include "server/validation.h"

#include <gtest/gtest.h>

#include <cmath>

#include "server/convert.h"

namespace relight::server {
namespace {

v1::QueryVisibilityRequest Query(int points, std::initializer_list<const char*> lights) {
  v1::QueryVisibilityRequest q;
  q.set_parent("scenes/s");
  for (int i = 0; i < points; ++i) q.add_points();
  for (const char* l : lights) q.add_lights(l);
  return q;
}

void ExpectError(const Status& s, absl::StatusCode code, const std::string& fragment) {
  EXPECT_EQ(s.code(), code) << s;
  EXPECT_NE(s.message().find(fragment), std::string::npos)
      << "\"" << s.message() << "\" lacks \"" << fragment << "\"";
}

TEST(ValidationTest, QueryVisibilityNamesTheBadField) {
  ExpectError(ValidateQueryVisibility(Query(0, {})).status(), absl::StatusCode::kInvalidArgument,
              "points: must not be empty");
  v1::QueryVisibilityRequest nan = Query(3, {});
  nan.mutable_points(2)->set_z(std::numeric_limits<double>::quiet_NaN());
  ExpectError(ValidateQueryVisibility(nan).status(), absl::StatusCode::kInvalidArgument,
              "points[2]: must be finite");
  ExpectError(ValidateQueryVisibility(Query(1, {"scenes/t/lights/a"})).status(),
              absl::StatusCode::kInvalidArgument, "lights[0]: not in scene \"s\"");
  ExpectError(ValidateQueryVisibility(
                  Query(1, {"scenes/s/lights/a", "scenes/s/lights/b", "scenes/s/lights/a"}))
                  .status(),
              absl::StatusCode::kInvalidArgument, "lights[2]: repeats lights[0]");
  // A million points is the limit (RESOURCE_EXHAUSTED, as the proto documents); they fit in
  // one message (about 2 bytes per empty point).
  ExpectError(ValidateQueryVisibility(Query(1000001, {})).status(),
              absl::StatusCode::kResourceExhausted, "points: at most 1000000 per call");
  StatusOr<QueryPlan> ok = ValidateQueryVisibility(Query(2, {"scenes/s/lights/a"}));
  ASSERT_TRUE(ok.ok()) << ok.status();
  EXPECT_EQ(ok->points.size(), 2u);
  ASSERT_EQ(ok->light_ids.size(), 1u);
  EXPECT_EQ(ok->light_ids[0], "a");
}

// A StreamViews message carries at most kMaxLightEditsPerViewRequest edits (their results are
// queued for the client): one more is RESOURCE_EXHAUSTED naming the field.
TEST(ValidationTest, ViewRequestLightEditsAreBounded) {
  v1::ViewRequest r;
  for (int i = 0; i < kMaxLightEditsPerViewRequest; ++i)
    r.add_light_edits()->mutable_remove()->set_name("scenes/s/lights/a");
  EXPECT_TRUE(ValidateViewRequest(r, false, Limits{}).ok());
  r.add_light_edits()->mutable_remove()->set_name("scenes/s/lights/a");
  ExpectError(ValidateViewRequest(r, false, Limits{}).status(),
              absl::StatusCode::kResourceExhausted, "light_edits: 65 edits in one message");
}

// A valid header of a 4 x 2 PNG upload (the fields' values are not checked against any bytes).
v1::UploadHeader PngHeader() {
  v1::UploadHeader h;
  h.set_parent("scenes/s");
  h.set_reference_id("r");
  h.set_size_bytes(100);
  h.set_checksum_kind(v1::CHECKSUM_KIND_CRC32C);
  h.set_checksum("abcd");
  h.set_depth_kind(v1::DEPTH_KIND_Z);
  StatusOr<Camera> cam = Camera::LookAt(4, 2, 60, {0, 0, 0}, {0, 0, 1}, {0, -1, 0});
  EXPECT_TRUE(cam.ok());
  if (cam.ok()) *h.mutable_camera() = CameraToProto(*cam);
  h.set_format(v1::REFERENCE_FORMAT_PNG_DEPTH16);
  h.set_colour_size_bytes(50);
  return h;
}

// header.depth_scale of a PNG upload: 0 (= 1000) or within the range whose depths stay normal
// floats; outside it the field is named.
TEST(ValidationTest, UploadDepthScaleIsBounded) {
  v1::UploadHeader h = PngHeader();
  for (double ok : {0.0, 1e-30, 1000.0, 1e30}) {
    h.set_depth_scale(ok);
    StatusOr<UploadPlan> plan = ValidateUploadHeader(h, Limits{});
    ASSERT_TRUE(plan.ok()) << ok << ": " << plan.status();
    EXPECT_EQ(plan->depth_scale, ok == 0 ? 1000.0 : ok);
  }
  for (double bad : {-1.0, 1e-31, 1e31, double(NAN), double(INFINITY)}) {
    h.set_depth_scale(bad);
    ExpectError(ValidateUploadHeader(h, Limits{}).status(), absl::StatusCode::kInvalidArgument,
                "header.depth_scale: must be in [1e-30, 1e+30]");
  }
}

// The decode's pixel limit is --max-image-pixels (0: 2^31 - 1), the same value relightd gives its
// scenes (ReferencePixelLimit), not the core's default.
TEST(ValidationTest, UploadPixelLimitIsTheServers) {
  v1::UploadHeader h = PngHeader();
  for (const int64_t limit : {int64_t{0}, int64_t{100}, int64_t{1} << 28}) {
    Limits limits;
    limits.max_image_pixels = limit;
    StatusOr<UploadPlan> plan = ValidateUploadHeader(h, limits);
    ASSERT_TRUE(plan.ok()) << plan.status();
    EXPECT_EQ(plan->validation.max_pixels, ReferencePixelLimit(limits));
    EXPECT_EQ(ReferencePixelLimit(limits), limit == 0 ? int64_t{2147483647} : limit);
  }
}

// At most kMaxQueryValues answers and kMaxQueryRays shadow rays, each exactly at its limit.
// Points at infinity are shown by default (a reference that declares them wants them seen) and
// hidden on request.
TEST(ValidationTest, PointsAtInfinityAreShownUnlessHidden) {
  v1::RenderSettings s;
  StatusOr<RenderPlan> shown = ValidateRenderSettings(s, "settings");
  ASSERT_TRUE(shown.ok()) << shown.status();
  EXPECT_TRUE(shown->options.points_at_infinity);
  s.set_hide_points_at_infinity(true);
  StatusOr<RenderPlan> hidden = ValidateRenderSettings(s, "settings");
  ASSERT_TRUE(hidden.ok()) << hidden.status();
  EXPECT_FALSE(hidden->options.points_at_infinity);
}

TEST(ValidationTest, QueryWorkIsBoundedAtTheExactLimits) {
  Light area;
  area.kind = LightKind::kArea;
  area.shape = AreaShape::kSphere;
  area.samples = 1024;  // 32 x 32 strata
  ASSERT_EQ(SampleCount(area), 1024);
  std::map<std::string, Light> lights;
  lights.emplace("p", Light{});
  lights.emplace("q", Light{});
  lights.emplace("a", area);
  auto plan = [](int64_t points, std::initializer_list<const char*> ids) {
    QueryPlan p;
    p.scene = std::string("s");  // not = "s": GCC 12 -O3 false -Wrestrict (PR 105329)
    p.points.assign(static_cast<size_t>(points), Eigen::Vector3d::Zero());
    for (const char* id : ids) p.light_ids.emplace_back(id);
    return p;
  };
  EXPECT_TRUE(CheckQueryWork(plan(500000, {"p", "q"}), lights).ok());
  ExpectError(CheckQueryWork(plan(500001, {"p", "q"}), lights),
              absl::StatusCode::kResourceExhausted, "points x lights: at most 1000000");
  // 16384 x 1024 = 2^24 rays: the limit; one more point is over it.
  EXPECT_TRUE(CheckQueryWork(plan(16384, {"a"}), lights).ok());
  ExpectError(CheckQueryWork(plan(16385, {"a"}), lights), absl::StatusCode::kResourceExhausted,
              "points x light samples: at most 16777216");
  // Samples add up over the lights (1024 + 1 per point).
  ExpectError(CheckQueryWork(plan(16384, {"a", "p"}), lights), absl::StatusCode::kResourceExhausted,
              "16384 x 1025");
  // An unknown light costs nothing here: the scene answers NOT_FOUND for it.
  EXPECT_TRUE(CheckQueryWork(plan(16384, {"a", "missing"}), lights).ok());
}

}  // namespace
}  // namespace relight::server
