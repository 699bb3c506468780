// Primary sheets (core/primary_sheets.h): coincident sheets of later references are left out, a
// surface that an earlier reference sees covered by a nearby occluder is kept, and primary rays
// through the selected triangles hit what they hit through every triangle, at the true depth.
#include "core/primary_sheets.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>

#include "core/bvh.h"
#include "tests/core/views_test_scenes.h"

namespace relight {
namespace {

using testing_views::HitScene;
using testing_views::MakeCamera;
using testing_views::MeshOf;
using testing_views::Rect;
using testing_views::RenderRects;

struct Fixture {
  std::vector<ReferenceImage> refs;
  std::vector<ComponentMesh> meshes;
  PrimarySheets sheets;
  std::shared_ptr<const SceneBvh> all, selected;
};

// References of scenes[i] from cams[i] (one scene for all when scenes has one entry); `edit`
// may change the meshes before the selection.
std::unique_ptr<Fixture> Build(const std::vector<std::vector<Rect>>& scenes,
                               const std::vector<Camera>& cams,
                               void (*edit)(std::vector<ComponentMesh>&) = nullptr) {
  auto f = std::make_unique<Fixture>();
  for (size_t i = 0; i < cams.size(); ++i)
    f->refs.push_back(RenderRects(scenes[scenes.size() == 1 ? 0 : i], cams[i]));
  for (const ReferenceImage& r : f->refs) f->meshes.push_back(MeshOf(r));
  if (edit != nullptr) edit(f->meshes);
  std::vector<SheetSource> sources;
  std::vector<const ComponentMesh*> ptrs;
  for (size_t i = 0; i < f->refs.size(); ++i) {
    sources.push_back({&f->refs[i], &f->meshes[i], &f->refs[i].normals});
    ptrs.push_back(&f->meshes[i]);
  }
  f->sheets = SelectPrimarySheets(sources);
  auto all = SceneBvh::Build(EmbreeDevice::Default(), ptrs);
  auto selected = SceneBvh::Build(EmbreeDevice::Default(), ptrs, f->sheets.triangles);
  EXPECT_TRUE(all.ok() && selected.ok());
  f->all = *all;
  f->selected = *selected;
  return f;
}

// Every pixel of `des`: the selected BVH hits exactly where the full one does, at its depth
// (within `depth_tol` relative; 1e-4: the references' sheets are the same planes, float vertices),
// and at the scene's true depth wherever the full BVH does (scene given). Returns the number of
// hits.
int ExpectSameHits(const Fixture& f, const std::vector<Rect>* scene, const Camera& des,
                   double depth_tol = 1e-4) {
  int hits = 0, at_true_depth = 0;
  for (int v = 0; v < des.height(); ++v) {
    for (int u = 0; u < des.width(); ++u) {
      const Eigen::Vector3f org = des.center().cast<float>();
      const Eigen::Vector3f dir = des.Ray(u, v).cast<float>();
      const float inf = std::numeric_limits<float>::infinity();
      const RayHit a = f.all->Intersect(org, dir, 0, inf);
      const RayHit s = f.selected->Intersect(org, dir, 0, inf);
      EXPECT_EQ(a.hit, s.hit) << "pixel " << u << "," << v;
      if (!a.hit || !s.hit) continue;
      ++hits;
      EXPECT_NEAR(s.t, a.t, depth_tol * a.t) << "pixel " << u << "," << v;
      if (scene == nullptr) continue;
      const auto truth = HitScene(*scene, des.center(), des.Ray(u, v));
      if (truth && std::abs(a.t - truth->second) <= 1e-4 * truth->second) {
        EXPECT_NEAR(s.t, truth->second, 1e-4 * truth->second) << "pixel " << u << "," << v;
        ++at_true_depth;
      }
      // The reported triangle is one of the selected ones, indexed in its own mesh.
      const std::vector<uint32_t>& kept = f.sheets.triangles[s.mesh_id];
      EXPECT_TRUE(std::binary_search(kept.begin(), kept.end(), s.triangle_id));
    }
  }
  // The full BVH itself is at the true depth on 96-99.8 % of the hits (measured; the rest are
  // mesh quads across silhouettes, which the truth does not have): the check above covers them.
  if (scene != nullptr) {
    EXPECT_GE(at_true_depth, hits * 95 / 100);
  }
  return hits;
}

std::vector<Rect> FloorAndPlate() {
  return {Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 2.0, 2.0, {0.8f, 0.6f, 0.4f}},
          Rect{{0.2, 0.1, 0.6}, {1, 0, 0}, {0, 1, 0}, 0.5, 0.4, {0.3f, 0.7f, 0.9f}}};
}

TEST(PrimarySheetsTest, CoincidentSheetsAreLeftOutAndNoHitIsLost) {
  const std::vector<Rect> scene = FloorAndPlate();
  const std::vector<Camera> cams = {MakeCamera(96, 96, 60, {0.0, 0.0, 3.0}, {0, 0, 0}),
                                    MakeCamera(96, 96, 60, {0.7, 0.3, 2.8}, {0, 0, 0}),
                                    MakeCamera(96, 96, 60, {-0.6, -0.5, 2.9}, {0, 0, 0})};
  auto f = Build({scene}, cams);
  // Reference 0 keeps everything; the later ones see mostly what it sees.
  EXPECT_EQ(f->sheets.triangles[0].size(), f->meshes[0].triangles.size());
  const size_t later = f->meshes[1].triangles.size() + f->meshes[2].triangles.size();
  EXPECT_GT(f->sheets.left_out, later / 2);
  EXPECT_EQ(f->sheets.kept + f->sheets.left_out, f->meshes[0].triangles.size() + later);
  for (const Camera& des : {MakeCamera(128, 128, 50, {0.3, 0.1, 2.9}, {0, 0, 0}),
                            MakeCamera(100, 80, 70, {-1.4, 0.9, 2.0}, {0.1, 0, 0}),
                            MakeCamera(64, 64, 20, {0.2, -0.3, 3.5}, {0.2, 0.1, 0.6})}) {
    EXPECT_GT(ExpectSameHits(*f, &scene, des), 1000);
  }
}

// A plate two footprints (of reference 0) above the floor: reference 0, straight above, sees the
// plate where reference 1, low at the side (67 degrees from the normal), sees the floor under the
// plate's edge (a strip about 4.7 pixels of reference 0 wide). That floor is within a relative
// 1.5 % of the plate's depth but two footprints behind it: not held by the plate, so reference
// 1's floor triangles under the edge are kept (a relative or a loose tolerance would drop them and
// open a hole there). Checked against the scene itself: each left-out triangle's vertices lie on
// the surface reference 0 sees (the first hit from C_0 toward them, within half a footprint), and
// a view beside reference 1 hits what it hits with every triangle.
TEST(PrimarySheetsTest, SurfaceBehindANearbyOccluderIsKept) {
  const Camera top = MakeCamera(96, 96, 40, {0.0, 0.0, 3.0}, {0, 0, 0});
  const double footprint = 3.0 / top.focal_pixels();
  const std::vector<Rect> scene = {
      Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 1.5, 1.5, {0.8f, 0.6f, 0.4f}},
      Rect{{0.0, 0.0, 2 * footprint}, {1, 0, 0}, {0, 1, 0}, 0.4, 0.4, {0.3f, 0.7f, 0.9f}}};
  const Camera side = MakeCamera(96, 96, 40, {3.0, 0.0, 1.1}, {0.4, 0, 0});
  auto f = Build({scene}, {top, side});
  ASSERT_GT(f->sheets.left_out, 1000u);
  int checked = 0;
  std::vector<uint8_t> kept(f->meshes[1].triangles.size(), 0);
  for (uint32_t t : f->sheets.triangles[1]) kept[t] = 1;
  for (size_t t = 0; t < kept.size(); ++t) {
    if (kept[t]) continue;
    for (uint32_t vi : f->meshes[1].triangles[t].v) {
      const Eigen::Vector3d X = f->meshes[1].vertices[vi].cast<double>();
      const auto first = HitScene(scene, top.center(), X - top.center());  // t = 1 at X
      ASSERT_TRUE(first.has_value());
      const double z = top.Project(X).z();
      ASSERT_NEAR(first->second * z, z, 0.5 * footprint) << "triangle " << t;
      ++checked;
    }
  }
  EXPECT_GT(checked, 3000);
  EXPECT_GT(ExpectSameHits(*f, &scene, MakeCamera(128, 128, 30, {2.9, 0.3, 1.2}, {0.4, 0, 0})),
            4000);
}

// Sheets that agree within the depth tolerance but not exactly: reference 1 sees the floor 0.19
// footprints (of reference 0) higher than reference 0 does, and reference 0's floor ends at
// x = 0.5. Reference 1's triangles over reference 0's floor are left out; a view skimming the
// floor at 5 degrees across the end of reference 0's floor must still hit wherever every sheet is
// hit: a ray that passes where a left-out triangle was travels 0.19 / tan(5 deg) = 2.2
// footprints before it reaches reference 0's lower sheet, inside the margin of two quads (with a
// margin of one quad such rays fall through beside the end of reference 0's floor).
TEST(PrimarySheetsTest, OffsetSheetsLeaveNoHoleAtShallowAngles) {
  const Camera top = MakeCamera(96, 96, 60, {0.0, 0.0, 2.0}, {0, 0, 0});
  const double footprint = 2.0 / top.focal_pixels();
  const std::vector<Rect> floor0 = {
      Rect{{-0.25, 0, 0}, {1, 0, 0}, {0, 1, 0}, 0.75, 1.0, {0.8f, 0.6f, 0.4f}}};
  const std::vector<Rect> floor1 = {
      Rect{{0, 0, 0.19 * footprint}, {1, 0, 0}, {0, 1, 0}, 1.0, 1.0, {0.8f, 0.6f, 0.4f}}};
  const Camera side = MakeCamera(96, 96, 60, {0.3, -0.2, 2.0}, {0, 0, 0});
  auto f = Build({floor0, floor1}, {top, side});
  ASSERT_GT(f->sheets.left_out, f->meshes[1].triangles.size() / 4);
  const double a = 5.0 * 3.14159265358979 / 180.0;  // elevation of the view's axis
  const Camera skim =
      MakeCamera(160, 120, 16, {0.5 - 1.0 * std::cos(a), 0.0, 1.0 * std::sin(a)}, {0.5, 0.0, 0.0});
  // Depths may differ by the sheets' offset seen at a grazing angle (2.2 fp here, 5 % of the
  // depth); what matters is that every ray hits.
  EXPECT_GT(ExpectSameHits(*f, nullptr, skim, 0.1), 4000);
}

// Only full quads of an earlier reference cover: reference 0 has kept only the upper-left half of
// each quad of column 32 (rows 16-47); every triangle of reference 1 with a vertex within the
// margin of that column is kept. (A quad is found from its triangle by the smallest vertex index,
// which for a lower-right half is the quad's top-right corner: counted on the wrong quad, column
// 32 would pass for full and column 33 not, and the triangles just left of the column would be
// left out.)
TEST(PrimarySheetsTest, HalfQuadsDoNotCover) {
  const std::vector<Rect> plane = {Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 1.0, 1.0, {1, 1, 1}}};
  const Camera top = MakeCamera(64, 64, 50, {0.0, 0.0, 2.0}, {0, 0, 0});
  const Camera near_top = MakeCamera(64, 64, 50, {0.05, 0.03, 2.0}, {0, 0, 0});
  constexpr int kColumn = 32;
  auto keep_half_quads = [](std::vector<ComponentMesh>& meshes) {
    ComponentMesh& m = meshes[0];
    std::vector<Triangle> kept;
    for (size_t k = 0; k + 1 < m.triangles.size(); k += 2) {  // MeshOf: upper-left, lower-right
      const uint32_t p00 = m.triangles[k].v[0];
      const int u = static_cast<int>(p00 % 64), v = static_cast<int>(p00 / 64);
      kept.push_back(m.triangles[k]);
      if (!(u == kColumn && v >= 16 && v < 48)) kept.push_back(m.triangles[k + 1]);
    }
    m.triangles = kept;
    m.triangle_component.assign(kept.size(), 0);
  };
  auto f = Build({plane}, {top, near_top}, keep_half_quads);
  ASSERT_GT(f->sheets.left_out, 1000u);  // away from the column the planes coincide
  std::vector<uint8_t> kept(f->meshes[1].triangles.size(), 0);
  for (uint32_t t : f->sheets.triangles[1]) kept[t] = 1;
  const int margin = PrimarySheetOptions{}.margin;
  int near_column = 0;
  for (size_t t = 0; t < kept.size(); ++t) {
    bool near = false;
    for (uint32_t vi : f->meshes[1].triangles[t].v) {
      const Eigen::Vector3d p = top.Project(f->meshes[1].vertices[vi].cast<double>());
      near |=
          p.x() >= kColumn - margin && p.x() < kColumn + margin + 1 && p.y() >= 20 && p.y() < 44;
    }
    if (!near) continue;
    ++near_column;
    EXPECT_TRUE(kept[t]) << "triangle " << t;
  }
  EXPECT_GT(near_column, 200);
}

}  // namespace
}  // namespace relight
