// View sources (core/view_source.h): validation names the source and the plane at fault, and the
// per-pixel reads (surface point, material, visibility) guard non-finite data.
#include "core/view_source.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <string>

#include "tests/core/views_test_scenes.h"

namespace relight {
namespace {

using testing_views::MakeCamera;
using testing_views::MeshOf;
using testing_views::Rect;
using testing_views::RenderRects;

constexpr int kW = 12, kH = 10;

ReferenceImage Plane() {
  const Camera cam = MakeCamera(kW, kH, 50, {0.1, 0.2, 3.0}, {0, 0, 0});
  return RenderRects({Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 3.0, 3.0, {0.8f, 0.6f, 0.4f}}}, cam,
                     "plane");
}

// Every plane of the right size: valid.
struct Planes {
  cv::Mat3f normals = cv::Mat3f(kH, kW, cv::Vec3f(0, 0, 1));
  cv::Mat1f vis0 = cv::Mat1f(kH, kW, 1.0f), vis1 = cv::Mat1f(kH, kW, 1.0f);
  cv::Mat3f cache = cv::Mat3f(kH, kW, cv::Vec3f(0, 0, 0));
  Segmentation segmentation;
  std::vector<uint8_t> covered = std::vector<uint8_t>(kW * kH, 0);
  Planes() {
    segmentation.connect_right = cv::Mat1b(kH, kW, uchar{1});
    segmentation.connect_down = cv::Mat1b(kH, kW, uchar{1});
  }
};

ViewSource FullSource(const ReferenceImage& ref, const Planes& p, const ComponentMesh& mesh) {
  ViewSource s;
  s.ref = &ref;
  s.normals = &p.normals;
  s.visibility = {&p.vis0, &p.vis1};
  s.view_independent = &p.cache;
  s.segmentation = &p.segmentation;
  s.mesh = &mesh;
  s.covered_quads = p.covered;
  return s;
}

TEST(ViewSourceTest, ValidationNamesTheSourceAndThePlane) {
  const ReferenceImage ref = Plane();
  const ComponentMesh mesh = MeshOf(ref);
  const Planes p;
  ASSERT_TRUE(ValidateViewSource(FullSource(ref, p, mesh), 3, 2).ok());

  const cv::Mat3f small3(kH - 1, kW, cv::Vec3f(0, 0, 1));
  const cv::Mat1f small1(kH, kW - 1, 1.0f);
  Segmentation small_seg;
  small_seg.connect_right = cv::Mat1b(kH, kW - 1, uchar{1});
  small_seg.connect_down = cv::Mat1b(kH, kW - 1, uchar{1});
  const std::vector<uint8_t> short_covered(kW * kH - 1, 0);
  ComponentMesh small_mesh = mesh;
  small_mesh.vertices.pop_back();
  ReferenceImage bad_disparity = ref;
  bad_disparity.disparity = cv::Mat1f(kH, kW + 1, 0.5f);
  ReferenceImage bad_colour = ref;
  bad_colour.colour = cv::Mat3f(kH + 1, kW, cv::Vec3f(0, 0, 0));
  bad_colour.albedo.release();
  ReferenceImage bad_ids = ref;
  bad_ids.object_id = cv::Mat1i(kH, kW + 2, 0);

  // Regions of larger images: the right size, not continuous.
  const cv::Mat3f wide3(kH, kW + 3, cv::Vec3f(0, 0, 1));
  const cv::Mat3f region3 = wide3(cv::Rect(1, 0, kW, kH));
  const cv::Mat1f wide1(kH, kW + 3, 1.0f);
  const cv::Mat1f region1 = wide1(cv::Rect(0, 0, kW, kH));
  ReferenceImage region_disparity = ref;
  region_disparity.disparity = cv::Mat1f(kH, kW + 1, 0.5f)(cv::Rect(0, 0, kW, kH));
  Segmentation region_seg;
  region_seg.connect_right = cv::Mat1b(kH, kW + 1, uchar{1})(cv::Rect(0, 0, kW, kH));
  region_seg.connect_down = cv::Mat1b(kH, kW, uchar{1});

  struct Case {
    const char* what;
    std::function<void(ViewSource&)> spoil;
  };
  const std::vector<Case> cases = {
      {"disparity plane", [&](ViewSource& s) { s.ref = &bad_disparity; }},
      {"colour/albedo plane", [&](ViewSource& s) { s.ref = &bad_colour; }},
      {"object_id plane", [&](ViewSource& s) { s.ref = &bad_ids; }},
      {"normals plane", [&](ViewSource& s) { s.normals = &small3; }},
      {"visibility plane of light 1", [&](ViewSource& s) { s.visibility[1] = &small1; }},
      {"covered_quads has", [&](ViewSource& s) { s.covered_quads = short_covered; }},
      {"view-independent cache", [&](ViewSource& s) { s.view_independent = &small3; }},
      {"segmentation size", [&](ViewSource& s) { s.segmentation = &small_seg; }},
      {"mesh is not full resolution", [&](ViewSource& s) { s.mesh = &small_mesh; }},
      {"no reference", [&](ViewSource& s) { s.ref = nullptr; }},
      {"disparity plane: not continuous", [&](ViewSource& s) { s.ref = &region_disparity; }},
      {"normals plane: not continuous", [&](ViewSource& s) { s.normals = &region3; }},
      {"visibility plane of light 0: not continuous",
       [&](ViewSource& s) { s.visibility[0] = &region1; }},
      {"view-independent cache: not continuous",
       [&](ViewSource& s) { s.view_independent = &region3; }},
      {"segmentation planes not continuous", [&](ViewSource& s) { s.segmentation = &region_seg; }},
  };
  for (const Case& c : cases) {
    ViewSource s = FullSource(ref, p, mesh);
    c.spoil(s);
    const Status st = ValidateViewSource(s, 3, 2);
    ASSERT_FALSE(st.ok()) << c.what;
    EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << c.what;
    const std::string message(st.message());
    EXPECT_NE(message.find("view source 3"), std::string::npos) << message;
    EXPECT_NE(message.find(c.what), std::string::npos) << message;
  }
  // A visibility plane beyond the lights of the call is not read, so not checked.
  ViewSource extra = FullSource(ref, p, mesh);
  extra.visibility[1] = &small1;
  EXPECT_TRUE(ValidateViewSource(extra, 3, 1).ok());
}

TEST(ViewSourceTest, PixelReadsGuardNonFiniteData) {
  const ReferenceImage ref = Plane();
  const ComponentMesh mesh = MeshOf(ref);
  Planes p;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const int u = 5, v = 4, pixel = v * kW + u;
  p.vis0(v, u) = nan;
  p.vis1(v, u) = 1.5f;
  p.normals(v, u) = cv::Vec3f(nan, 0, 1);
  ViewSource s = FullSource(ref, p, mesh);

  std::vector<float> vis;
  SourceVisibility(s, pixel, 3, vis);  // a third light without a plane: fully visible
  ASSERT_EQ(vis.size(), 3u);
  EXPECT_EQ(vis[0], 0.0f);  // NaN: not lit (never NaN downstream)
  EXPECT_EQ(vis[1], 1.0f);  // clamped to [0, 1]
  EXPECT_EQ(vis[2], 1.0f);
  p.vis0(v, u) = -0.25f;
  SourceVisibility(s, pixel, 1, vis);
  ASSERT_EQ(vis.size(), 1u);
  EXPECT_EQ(vis[0], 0.0f);

  const SurfacePoint sp = SourceSurfacePoint(s, pixel);
  const Eigen::Vector3d expected = ref.camera.Backproject(u, v, ref.disparity(v, u));
  EXPECT_LT((sp.position - expected).norm(), 1e-12);
  EXPECT_NEAR(sp.position.z(), 0.0, 1e-6);        // on the plane z = 0
  EXPECT_EQ(sp.normal, Eigen::Vector3f::Zero());  // non-finite normal: unknown (ambient only)
  const SurfacePoint next = SourceSurfacePoint(s, pixel + 1);
  EXPECT_EQ(next.normal, Eigen::Vector3f::UnitZ());
  const cv::Vec3f a = ref.colour(v, u);
  EXPECT_EQ(sp.albedo, Eigen::Vector3f(a[0], a[1], a[2]));

  MaterialTable materials;
  materials.default_material.diffuse = 0.5f;
  Material plane_material;
  plane_material.diffuse = 0.25f;
  materials.by_object_id[0] = plane_material;
  EXPECT_EQ(SourceMaterial(s, materials, pixel).diffuse, 0.25f);  // the plane's object id is 0
  ReferenceImage no_ids = ref;
  no_ids.object_id.release();
  s.ref = &no_ids;
  EXPECT_EQ(SourceMaterial(s, materials, pixel).diffuse, 0.5f);
}

}  // namespace
}  // namespace relight
