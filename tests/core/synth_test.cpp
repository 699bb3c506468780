// Shapes, the Utah teapot, the built-in scenes and their cameras (core/synth/shapes.h, scenes.h).
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <string>
#include <utility>

#include "core/image_io.h"
#include "core/synth/bundle.h"
#include "core/synth/ground_truth.h"
#include "core/synth/scenes.h"
#include "core/synth/shapes.h"

namespace relight {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Edge -> number of triangles using it (undirected).
std::map<std::pair<int, int>, int> EdgeUse(const TriangleMesh& m) {
  std::map<std::pair<int, int>, int> use;
  for (const auto& t : m.triangles)
    for (int k = 0; k < 3; ++k) {
      int a = t[k], b = t[(k + 1) % 3];
      if (a > b) std::swap(a, b);
      ++use[{a, b}];
    }
  return use;
}

bool Closed(const TriangleMesh& m) {
  for (const auto& [edge, n] : EdgeUse(m))
    if (n != 2) return false;
  return true;
}

// Signed volume by the divergence theorem: positive when triangles wind outward.
double SignedVolume(const TriangleMesh& m) {
  double v = 0;
  for (const auto& t : m.triangles)
    v += m.vertices[t[0]].dot(m.vertices[t[1]].cross(m.vertices[t[2]])) / 6.0;
  return v;
}

double Area(const TriangleMesh& m) {
  double a = 0;
  for (const auto& t : m.triangles)
    a += 0.5 *
         (m.vertices[t[1]] - m.vertices[t[0]]).cross(m.vertices[t[2]] - m.vertices[t[0]]).norm();
  return a;
}

// The patch count as the file states it, read independently of the parser: the first line that
// is not a comment.
int PatchCountInFile(const std::string& path) {
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line))
    if (!line.empty() && line[0] != '#') return std::stoi(line);
  return -1;
}

TEST(ShapesTest, BoxIsClosedOutwardWithExactVolume) {
  const TriangleMesh box = MakeBox({-1, -2, 0}, {2, 1, 0.5});
  EXPECT_EQ(box.num_triangles(), 12u);
  EXPECT_TRUE(Closed(box));
  EXPECT_NEAR(SignedVolume(box), 3 * 3 * 0.5, 1e-12);
  EXPECT_NEAR(Area(box), 2 * (3 * 3 + 3 * 0.5 + 3 * 0.5), 1e-12);
}

TEST(ShapesTest, SphereVerticesOnRadiusClosedOutward) {
  const double r = 0.7;
  const int slices = 24, stacks = 12;
  const TriangleMesh s = MakeSphere(r, slices, stacks);
  EXPECT_EQ(s.num_triangles(), static_cast<size_t>(2 * slices * (stacks - 1)));
  for (const auto& v : s.vertices) EXPECT_NEAR(v.norm(), r, 1e-14);
  EXPECT_TRUE(Closed(s));
  for (size_t t = 0; t < s.num_triangles(); ++t) {
    const auto& tri = s.triangles[t];
    const Eigen::Vector3d centroid =
        (s.vertices[tri[0]] + s.vertices[tri[1]] + s.vertices[tri[2]]) / 3;
    EXPECT_GT(TriangleNormal(s, t).dot(centroid), 0) << "triangle " << t << " winds inward";
  }
  // Inscribed polyhedron: a little less than the ball, converging to it.
  const double ball = 4.0 / 3.0 * kPi * r * r * r;
  EXPECT_LT(SignedVolume(s), ball);
  EXPECT_GT(SignedVolume(s), 0.95 * ball);
}

TEST(ShapesTest, CylinderVolumeIsThePrismVolume) {
  const int n = 20;
  const double r = 0.3, h = 2.0;
  const TriangleMesh c = MakeCylinder(r, h, n);
  EXPECT_TRUE(Closed(c));
  // A regular n-gon of circumradius r has area n/2 r^2 sin(2 pi / n).
  EXPECT_NEAR(SignedVolume(c), 0.5 * n * r * r * std::sin(2 * kPi / n) * h, 1e-12);
  EXPECT_NEAR(Bounds(c).min().z(), 0.0, 0.0);
  EXPECT_NEAR(Bounds(c).max().z(), h, 0.0);
}

TEST(ShapesTest, TorusClosedWithPappusVolume) {
  const double R = 1.0, r = 0.25;
  const TriangleMesh t = MakeTorus(R, r, 96, 48);
  EXPECT_TRUE(Closed(t));
  const double pappus = 2 * kPi * kPi * R * r * r;
  EXPECT_NEAR(SignedVolume(t), pappus, 0.01 * pappus);
  for (const auto& v : t.vertices) {
    const double ring = std::hypot(v.x(), v.y()) - R;
    EXPECT_NEAR(std::hypot(ring, v.z()), r, 1e-12);
  }
}

TEST(ShapesTest, PlaneAndQuad) {
  const TriangleMesh p = MakePlane(4, 2, 3);
  EXPECT_EQ(p.num_triangles(), 18u);
  EXPECT_NEAR(Area(p), 8.0, 1e-12);
  for (size_t t = 0; t < p.num_triangles(); ++t) EXPECT_NEAR(TriangleNormal(p, t).z(), 1.0, 1e-15);
  const TriangleMesh q = MakeQuad({0, 0, 1}, {2, 0, 0}, {0, 0, 3});
  EXPECT_NEAR(Area(q), 6.0, 1e-12);
  EXPECT_NEAR(TriangleNormal(q, 0).y(), -1.0, 1e-15);  // edge_u x edge_v = x cross z = -y
}

TEST(ShapesTest, TransformsComposeAndMirrorKeepsOutward) {
  TriangleMesh box = MakeBox({0, 0, 0}, {1, 2, 3});
  Scale(box, 2.0);
  EXPECT_NEAR(SignedVolume(box), 48.0, 1e-12);
  Rotate(box, Eigen::Vector3d(0, 0, 1), kPi / 2);
  const auto b = Bounds(box);
  EXPECT_NEAR(b.min().x(), -4.0, 1e-12);
  EXPECT_NEAR(b.max().y(), 2.0, 1e-12);
  Translate(box, {10, 0, 0});
  EXPECT_NEAR(Bounds(box).min().x(), 6.0, 1e-12);
  Scale(box, Eigen::Vector3d(-1, 1, 1));  // mirror: winding flips, volume stays positive
  EXPECT_NEAR(SignedVolume(box), 48.0, 1e-9);
  EXPECT_TRUE(Closed(box));
}

TEST(BezierTest, FlatPatchTessellatesToThePlane) {
  // One bilinear-in-disguise patch: control points on a regular grid of the unit square, z = 0.
  std::string text = "# test\n1\n";
  for (int k = 1; k <= 16; ++k) text += std::to_string(k) + (k < 16 ? " " : "\n");
  text += "16\n";
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j)
      text += std::to_string(i / 3.0) + " " + std::to_string(j / 3.0) + " 0\n";
  auto set = ParseBezierPatches(text, "flat.bpt");
  ASSERT_TRUE(set.ok()) << set.status();
  ASSERT_EQ(set->patches.size(), 1u);
  const TriangleMesh m = TessellatePatches(*set, 5);
  EXPECT_EQ(m.num_triangles(), 50u);
  EXPECT_EQ(m.vertices.size(), 36u);
  EXPECT_NEAR(Area(m), 1.0, 1e-9);  // std::to_string rounds 1/3 to 6 digits: linear precision
  for (const auto& v : m.vertices) EXPECT_EQ(v.z(), 0.0);
}

TEST(BezierTest, MalformedFilesGiveErrorsNamingTheLine) {
  auto bad_count = ParseBezierPatches("# c\nthirty-two\n", "a.bpt");
  ASSERT_FALSE(bad_count.ok());
  EXPECT_EQ(bad_count.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bad_count.status().message().find("a.bpt:2"), std::string::npos) << bad_count.status();

  auto short_patch = ParseBezierPatches("1\n1 2 3\n", "b.bpt");
  ASSERT_FALSE(short_patch.ok());
  EXPECT_NE(short_patch.status().message().find("b.bpt:2"), std::string::npos);
  EXPECT_NE(short_patch.status().message().find("16"), std::string::npos);

  std::string out_of_range = "1\n1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 99\n16\n";
  for (int i = 0; i < 16; ++i) out_of_range += "0 0 0\n";
  auto oor = ParseBezierPatches(out_of_range, "c.bpt");
  ASSERT_FALSE(oor.ok());
  EXPECT_NE(oor.status().message().find("99"), std::string::npos) << oor.status();

  auto truncated = ParseBezierPatches("1\n1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1\n2\n0 0 0\n", "d.bpt");
  ASSERT_FALSE(truncated.ok());
  EXPECT_NE(truncated.status().message().find("end of file"), std::string::npos);

  auto nan = ParseBezierPatches("1\n1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1\n1\n0 nan 0\n", "e.bpt");
  ASSERT_FALSE(nan.ok());
  EXPECT_NE(nan.status().message().find("e.bpt:4"), std::string::npos) << nan.status();
}

TEST(TeapotTest, ParsesEveryPatchAndTessellatesCleanly) {
  const std::string path = TeapotPath();
  const int expected_patches = PatchCountInFile(path);
  ASSERT_GT(expected_patches, 0) << "cannot read " << path;
  auto count = TeapotPatchCount();
  ASSERT_TRUE(count.ok()) << count.status();
  EXPECT_EQ(*count, expected_patches);

  const int res = 8;
  auto teapot = MakeTeapot(res);
  ASSERT_TRUE(teapot.ok()) << teapot.status();
  const TriangleMesh& m = *teapot;
  // Every patch contributes its grid; only triangles collapsed at the lid's and bottom's poles
  // (one triangle per pole quad) are dropped.
  const size_t full = static_cast<size_t>(expected_patches) * 2 * res * res;
  EXPECT_LE(m.num_triangles(), full);
  EXPECT_GE(m.num_triangles(), full - static_cast<size_t>(expected_patches) * res * 2);
  for (const auto& v : m.vertices) ASSERT_TRUE(v.allFinite());
  for (size_t t = 0; t < m.num_triangles(); ++t) ASSERT_GT(TriangleNormal(m, t).norm(), 0.5) << t;

  // Upright, sitting on z = 0: the file is z-up with its base at 0 and the lid knob at 3.15
  // (corner control points are interpolated); the body is round with radius <= 2 in y, the spout
  // and handle stay within the control points' x range [-3, 3.525].
  const Eigen::AlignedBox3d b = Bounds(m);
  EXPECT_NEAR(b.min().z(), 0.0, 1e-12);
  EXPECT_NEAR(b.max().z(), 3.15, 1e-12);
  EXPECT_GE(b.min().y(), -2.0 - 1e-12);
  EXPECT_LE(b.max().y(), 2.0 + 1e-12);
  EXPECT_GT(b.sizes().y(), 3.9);
  EXPECT_GE(b.min().x(), -3.0);
  EXPECT_LE(b.max().x(), 3.525);
  EXPECT_GT(b.sizes().x(), 5.5);

  // Watertight-ish: welding joins the patches, no edge is shared by more than two triangles, and
  // open boundary edges (spout tip, lid/rim gap, handle ends) are a small fraction.
  const auto use = EdgeUse(m);
  size_t boundary = 0, nonmanifold = 0;
  for (const auto& [edge, n] : use) {
    boundary += n == 1;
    nonmanifold += n > 2;
  }
  EXPECT_EQ(nonmanifold, 0u);
  EXPECT_LT(static_cast<double>(boundary), 0.05 * use.size()) << boundary << " of " << use.size();
}

TEST(TeapotTest, MissingFileIsAClearErrorNotACrash) {
  auto r = MakeTeapot(4, "/nonexistent/dir/teapot.bpt");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(r.status().message().find("/nonexistent/dir/teapot.bpt"), std::string::npos);
  EXPECT_NE(r.status().message().find("RELIGHT_TEAPOT"), std::string::npos);

  const char* old = std::getenv("RELIGHT_TEAPOT");
  const std::string saved = old ? old : "";
  setenv("RELIGHT_TEAPOT", "/nonexistent/env/teapot.bpt", 1);
  EXPECT_EQ(TeapotPath(), "/nonexistent/env/teapot.bpt");
  auto scene = MakeScene("teapot");
  EXPECT_EQ(scene.status().code(), absl::StatusCode::kNotFound);
  if (old)
    setenv("RELIGHT_TEAPOT", saved.c_str(), 1);
  else
    unsetenv("RELIGHT_TEAPOT");
}

TEST(ScenesTest, EveryScenehasDistinctObjectsAndSaneBounds) {
  for (const std::string& name : SceneNames()) {
    auto s = MakeScene(name);
    ASSERT_TRUE(s.ok()) << name << ": " << s.status();
    EXPECT_EQ(s->name, name);
    EXPECT_GE(s->objects.size(), 2u);
    std::set<int> ids;
    std::set<std::tuple<float, float, float>> albedos;
    Eigen::AlignedBox3d box;
    for (const auto& o : s->objects) {
      ids.insert(o.object_id);
      const Eigen::Vector3f a = s->AlbedoFor(o.object_id);
      EXPECT_TRUE((a.array() > 0).all() && (a.array() < 1).all()) << name << " id " << o.object_id;
      albedos.insert({a.x(), a.y(), a.z()});
      box.extend(Bounds(o));
      EXPECT_GT(o.num_triangles(), 0u);
      // Everything stands on or above the ground plane z = 0.
      EXPECT_GE(Bounds(o).min().z(), -1e-12) << name << " id " << o.object_id;
    }
    EXPECT_EQ(ids.size(), s->objects.size()) << name;
    EXPECT_EQ(albedos.size(), s->objects.size()) << name;
    EXPECT_TRUE(box.isApprox(s->bounds)) << name;
    EXPECT_NEAR(s->bounds.min().z(), 0.0, 1e-12) << name;
    EXPECT_FALSE(s->default_lights.empty()) << name;
    for (const Light& l : s->default_lights) EXPECT_TRUE(ValidateLight(l).ok()) << name;
  }
}

TEST(ScenesTest, MaterialsTabletopHasOneSpecularMazeNone) {
  auto table = MakeScene("tabletop");
  ASSERT_TRUE(table.ok());
  int specular = 0;
  for (const auto& o : table->objects) specular += table->materials.For(o.object_id).has_specular();
  EXPECT_EQ(specular, 1);
  auto maze = MakeScene("maze");
  ASSERT_TRUE(maze.ok());
  EXPECT_FALSE(maze->materials.any_specular());
  EXPECT_GE(maze->objects.size(), 8u);  // floor + walls
}

TEST(ScenesTest, TeapotSitsOnTheGround) {
  auto s = MakeScene("teapot");
  ASSERT_TRUE(s.ok()) << s.status();
  ASSERT_EQ(s->objects.size(), 2u);
  const auto ground = Bounds(s->objects[0]), pot = Bounds(s->objects[1]);
  EXPECT_EQ(ground.min().z(), 0.0);
  EXPECT_EQ(ground.max().z(), 0.0);
  EXPECT_NEAR(pot.min().z(), 0.0, 1e-12);
  EXPECT_NEAR(pot.max().z(), 1.05, 1e-12);  // 3.15 / 3
  EXPECT_TRUE(ground.contains(Eigen::Vector3d(pot.min().x(), pot.min().y(), 0)));
  EXPECT_TRUE(ground.contains(Eigen::Vector3d(pot.max().x(), pot.max().y(), 0)));
}

TEST(ScenesTest, ErrorsForBadNamesAndTransforms) {
  auto unknown = MakeScene("kitchen");
  ASSERT_FALSE(unknown.ok());
  EXPECT_EQ(unknown.status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(unknown.status().message().find("tabletop"), std::string::npos);
  EXPECT_EQ(MakeScene("maze", 0.0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MakeScene("maze", -1.0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MakeScene("maze", std::nan("")).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MakeScene("maze", 1.0, Eigen::Vector3d(0, INFINITY, 0)).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ScenesTest, ScaleAndOffsetMapEverything) {
  const double s = 1e4;
  const Eigen::Vector3d off(1e5, -2e5, 3e5);
  auto base = MakeScene("tabletop");
  auto big = MakeScene("tabletop", s, off);
  ASSERT_TRUE(base.ok() && big.ok());
  ASSERT_EQ(base->objects.size(), big->objects.size());
  for (size_t i = 0; i < base->objects.size(); ++i)
    for (size_t k = 0; k < base->objects[i].vertices.size(); ++k) {
      const Eigen::Vector3d expect = s * base->objects[i].vertices[k] + off;
      ASSERT_LE((big->objects[i].vertices[k] - expect).norm(), 1e-12 * expect.norm());
    }
  EXPECT_EQ(big->scale, s);
  EXPECT_TRUE(big->offset.isApprox(off));
  for (size_t l = 0; l < base->default_lights.size(); ++l) {
    const Light& a = base->default_lights[l];
    const Light& b = big->default_lights[l];
    EXPECT_LE((b.position - (s * a.position + off)).norm(), 1e-9 * b.position.norm());
    const float factor = a.kind == LightKind::kPoint ? static_cast<float>(s * s) : 1.0f;
    EXPECT_NEAR(b.intensity.x(), factor * a.intensity.x(), 1e-6 * factor * a.intensity.x());
    if (a.kind == LightKind::kArea) {
      EXPECT_NEAR(b.half_size.x(), s * a.half_size.x(), 1e-9 * s);
    }
  }
}

TEST(CamerasTest, RingCoversTheSceneLooksAtTheCentreAndIsDeterministic) {
  auto s = MakeScene("teapot");
  ASSERT_TRUE(s.ok());
  const int W = 160, H = 120, n = 5;
  const auto cams = ReferenceCameras(*s, n, W, H);
  ASSERT_EQ(cams.size(), static_cast<size_t>(n));
  const auto again = ReferenceCameras(*s, n, W, H);
  const Eigen::Vector3d centre = s->bounds.center();
  for (int i = 0; i < n; ++i) {
    const Camera& c = cams[i];
    EXPECT_TRUE(c == again[i]) << "camera " << i << " is not deterministic";
    EXPECT_TRUE(c == ViewBetween(*s, static_cast<double>(i) / n, W, H));
    EXPECT_EQ(c.width(), W);
    EXPECT_EQ(c.height(), H);
    // Looks at the centre: it projects to the principal point.
    const Eigen::Vector3d p = c.Project(centre);
    EXPECT_NEAR(p.x(), (W - 1) / 2.0, 1e-6);
    EXPECT_NEAR(p.y(), (H - 1) / 2.0, 1e-6);
    // Elevation and azimuth on the ring.
    const Eigen::Vector3d d = (c.center() - centre).normalized();
    EXPECT_NEAR(std::asin(d.z()) * 180 / kPi, kRingElevationDeg, 1e-9);
    double az = std::atan2(d.y(), d.x()) * 180 / kPi - (kRingAzimuth0Deg + 360.0 * i / n);
    az = std::remainder(az, 360.0);
    EXPECT_NEAR(az, 0.0, 1e-9);
    // Covers the whole scene (all corners inside), tightly (some corner near the 2 % margin).
    double slack = 1e9;
    for (int k = 0; k < 8; ++k) {
      const Eigen::Vector3d q =
          c.Project(s->bounds.corner(static_cast<Eigen::AlignedBox3d::CornerType>(k)));
      ASSERT_GT(q.z(), 0);
      EXPECT_GE(q.x(), -0.5);
      EXPECT_LE(q.x(), W - 0.5);
      EXPECT_GE(q.y(), -0.5);
      EXPECT_LE(q.y(), H - 0.5);
      slack = std::min({slack, q.x() + 0.5 - 0.02 * W, W - 0.5 - 0.02 * W - q.x(),
                        q.y() + 0.5 - 0.02 * H, H - 0.5 - 0.02 * H - q.y()});
    }
    EXPECT_GE(slack, -1e-6);
    EXPECT_LE(slack, 0.01);
  }
  // Between views: halfway in azimuth.
  const Camera mid = ViewBetween(*s, 0.5 / n, W, H);
  const Eigen::Vector3d d = (mid.center() - centre).normalized();
  EXPECT_NEAR(
      std::remainder(std::atan2(d.y(), d.x()) * 180 / kPi - (kRingAzimuth0Deg + 36.0), 360.0), 0.0,
      1e-9);
  EXPECT_TRUE(ReferenceCameras(*s, 0, W, H).empty());
  EXPECT_TRUE(ReferenceCameras(*s, 3, 0, H).empty());
  EXPECT_EQ(ViewBetween(*s, 0.1, W, -1).width(), 0);
}

TEST(CamerasTest, ScaledSceneGivesScaledCameras) {
  auto a = MakeScene("maze");
  auto b = MakeScene("maze", 1e-3, Eigen::Vector3d(1e5, 1e5, 0));
  ASSERT_TRUE(a.ok() && b.ok());
  const auto ca = ReferenceCameras(*a, 3, 64, 48), cb = ReferenceCameras(*b, 3, 64, 48);
  for (int i = 0; i < 3; ++i) {
    EXPECT_TRUE(ca[i].R().isApprox(cb[i].R(), 1e-9));
    EXPECT_TRUE(ca[i].K().isApprox(cb[i].K(), 1e-12));
    const Eigen::Vector3d expect = 1e-3 * ca[i].center() + Eigen::Vector3d(1e5, 1e5, 0);
    EXPECT_LE((cb[i].center() - expect).norm(), 1e-9);
  }
}

TEST(SynthBundleTest, WritesABundleThatReadsBackWithItsTruth) {
  const std::string dir =
      (std::filesystem::temp_directory_path() / ("synth_bundle_test_" + std::to_string(getpid())))
          .string();
  std::filesystem::remove_all(dir);
  SynthBundleOptions o;
  o.scene = "maze";
  o.references = 2;
  o.width = 40;
  o.height = 30;
  o.truth_views = 1;
  o.area_samples = 4;
  auto written = WriteSynthBundle(dir, o);
  ASSERT_TRUE(written.ok()) << written.status();
  for (const std::string& f : *written) EXPECT_TRUE(std::filesystem::exists(f)) << f;
  for (const char* f :
       {"truth/truth.json", "truth/view0.exr", "truth/view0.png", "truth/view0.json",
        "truth/relit_ref1.exr", "truth/vis_ref1_light1.png", "bundle.json"})
    EXPECT_TRUE(std::filesystem::exists(std::filesystem::path(dir) / f)) << f;

  auto refs = ReadBundle(dir);
  ASSERT_TRUE(refs.ok()) << refs.status();
  ASSERT_EQ(refs->size(), 2u);
  auto scene = MakeScene("maze");
  auto gt = GroundTruth::Create(*scene);
  ASSERT_TRUE(gt.ok());
  const auto cams = ReferenceCameras(*scene, 2, 40, 30);
  for (int i = 0; i < 2; ++i) {
    const ReferenceImage& r = (*refs)[i];
    const ReferenceImage truth = gt->RenderReference(cams[i]);
    EXPECT_TRUE(r.camera.K().isApprox(cams[i].K(), 1e-12));
    EXPECT_TRUE(r.camera.R().isApprox(cams[i].R(), 1e-12));
    ASSERT_FALSE(r.object_id.empty());
    EXPECT_EQ(cv::countNonZero(r.object_id != truth.object_id), 0);
    EXPECT_LE(cv::norm(r.disparity, truth.disparity, cv::NORM_INF), 1e-6);
    EXPECT_LE(cv::norm(r.colour, truth.colour, cv::NORM_INF), 1e-6);
  }
  EXPECT_EQ(ValidateSynthBundleOptions([] {
              SynthBundleOptions bad;
              bad.references = 0;
              return bad;
            }())
                .code(),
            absl::StatusCode::kInvalidArgument);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace relight
