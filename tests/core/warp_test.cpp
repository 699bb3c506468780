// Forward warp: identity, analytic planes, occlusion, robustness at extreme cameras, lights,
// the §4.5 cache and the specular pass (the occlusion-compatible order: tests/core/splat_test.cpp;
// hole filling: tests/core/frame_test.cpp).
#include "core/warp.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <optional>
#include <set>

#include "core/primary_sheets.h"
#include "core/shading_cache.h"
#include "tests/core/views_test_scenes.h"

namespace relight {
namespace {

using testing_views::AllFinite;
using testing_views::HitScene;
using testing_views::MakeCamera;
using testing_views::Rect;
using testing_views::RenderRects;

constexpr float kPi = 3.14159265358979f;

// A back plane (z = 0, facing +z) and a smaller front plane 0.6 in front of it.
std::vector<Rect> TwoPlanes() {
  return {Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 2.0, 2.0, {0.8f, 0.6f, 0.4f}},
          Rect{{0.2, 0.1, 0.6}, {1, 0, 0}, {0, 1, 0}, 0.5, 0.4, {0.3f, 0.7f, 0.9f}}};
}

ViewSource SourceOf(const ReferenceImage& ref) {
  ViewSource s;
  s.ref = &ref;
  return s;
}

Frame Warp(const Camera& cam, std::span<const ViewSource> sources, std::span<const Light> lights,
           const MaterialTable& materials, RenderOptions options = {}) {
  auto f = RenderForwardWarp(cam, sources, lights, materials, options);
  EXPECT_TRUE(f.ok()) << f.status();
  return f.ok() ? *std::move(f) : Frame{};
}

Light PointLight(const Eigen::Vector3d& p, float intensity) {
  Light l;
  l.kind = LightKind::kPoint;
  l.position = p;
  l.intensity = Eigen::Vector3f::Constant(intensity);
  return l;
}

// Independent Lambert + ambient for point lights (ARCHITECTURE.md §3), in double.
Eigen::Vector3f LambertByHand(const Eigen::Vector3d& X, const Eigen::Vector3d& n,
                              const Eigen::Vector3f& rho, float ka, std::span<const Light> lights) {
  Eigen::Vector3d out = ka * rho.cast<double>();
  for (const Light& l : lights) {
    const Eigen::Vector3d d = l.position - X;
    const double r2 = d.squaredNorm();
    const double cosine = std::max(0.0, n.dot(d.normalized()));
    out += rho.cast<double>().cwiseProduct(l.intensity.cast<double>()) * (cosine / (kPi * r2));
  }
  return out.cast<float>();
}

TEST(WarpTest, IdentityWarpIsBitExactAmbientOnly) {
  const Camera cam = MakeCamera(96, 80, 50, {0.3, 0.2, 3.0}, {0, 0, 0});
  const ReferenceImage ref = RenderRects(TwoPlanes(), cam);
  const ViewSource src = SourceOf(ref);
  MaterialTable materials;  // ambient 1: the frame must be the reference colour
  RenderOptions opt;
  opt.background = {0.1f, 0.2f, 0.3f};
  const Frame f = Warp(cam, std::span(&src, 1), {}, materials, opt);
  int foreground = 0;
  for (int v = 0; v < cam.height(); ++v) {
    for (int u = 0; u < cam.width(); ++u) {
      if (ref.IsForeground(u, v)) {
        ++foreground;
        ASSERT_EQ(f.valid(v, u), 255) << u << "," << v;
        ASSERT_EQ(f.source_reference(v, u), 0);
        ASSERT_EQ(f.source_pixel(v, u), v * cam.width() + u);
        for (int c = 0; c < 3; ++c) ASSERT_EQ(f.rgb(v, u)[c], ref.colour(v, u)[c]) << u << "," << v;
        ASSERT_NEAR(f.depth(v, u), 1.0 / ref.disparity(v, u), 1e-6 / ref.disparity(v, u));
      } else {
        ASSERT_EQ(f.valid(v, u), 0);
        ASSERT_EQ(f.rgb(v, u), cv::Vec3f(0.1f, 0.2f, 0.3f));
      }
    }
  }
  EXPECT_GT(foreground, 96 * 80 / 2);
}

TEST(WarpTest, IdentityWarpIsBitExactLitWithOtherReferences) {
  const auto scene = TwoPlanes();
  const Camera cam = MakeCamera(64, 64, 55, {0.0, 0.3, 3.0}, {0, 0, 0});
  const Camera other = MakeCamera(64, 64, 55, {1.0, 0.0, 2.8}, {0, 0, 0});
  const ReferenceImage ref = RenderRects(scene, cam), ref2 = RenderRects(scene, other);
  std::vector<ViewSource> src = {SourceOf(ref2), SourceOf(ref)};  // the coincident one second
  std::vector<Light> lights = {PointLight({1, 2, 3}, 8.0f)};
  MaterialTable materials;
  materials.default_material.ambient = 0.2f;
  materials.default_material.specular = {0.3f, 0.3f, 0.3f};
  const Frame f = Warp(cam, src, lights, materials);
  for (int v = 0; v < 64; ++v) {
    for (int u = 0; u < 64; ++u) {
      if (!ref.IsForeground(u, v)) continue;
      const int p = v * 64 + u;
      ASSERT_EQ(f.source_reference(v, u), 1);
      ASSERT_EQ(f.source_pixel(v, u), p);
      const SurfacePoint sp = SourceSurfacePoint(src[1], p);
      std::vector<float> vis(1, 1.0f);
      const Eigen::Vector3f want =
          ShadeViewIndependent(sp, materials.default_material, lights, vis) +
          ShadeSpecular(sp, materials.default_material, cam.center(), lights, vis);
      for (int c = 0; c < 3; ++c) ASSERT_EQ(f.rgb(v, u)[c], want[c]);
    }
  }
  EXPECT_GT(f.specular_pixels, 0);
}

// Two references from one centre (turned apart, as a panorama rig's): the desired camera equal to
// either reproduces that one exactly and alone, in either order of the sources. Both used to count
// as coincident and blend, and the other one's resampled pixels entered the identity view.
TEST(WarpTest, IdentityHoldsWithACoCentredReference) {
  const Camera c0 = MakeCamera(64, 64, 55, {0.0, 0.3, 3.0}, {0, 0, 0});
  const Camera c1 = MakeCamera(64, 64, 55, {0.0, 0.3, 3.0}, {0.3, 0.1, 0});  // the same eye
  const ReferenceImage r0 = RenderRects(TwoPlanes(), c0), r1 = RenderRects(TwoPlanes(), c1);
  MaterialTable materials;  // ambient 1: a pixel is its source's colour
  for (const bool swapped : {false, true}) {
    std::vector<ViewSource> src = {SourceOf(r0), SourceOf(r1)};
    if (swapped) std::swap(src[0], src[1]);
    const int want_source = swapped ? 0 : 1;
    const Frame f = Warp(c1, src, {}, materials);
    int foreground = 0;
    for (int v = 0; v < 64; ++v) {
      for (int u = 0; u < 64; ++u) {
        if (!r1.IsForeground(u, v)) continue;
        ++foreground;
        ASSERT_EQ(f.source_reference(v, u), want_source) << u << "," << v << " swapped " << swapped;
        ASSERT_EQ(f.source_pixel(v, u), v * 64 + u);
        for (int c = 0; c < 3; ++c) ASSERT_EQ(f.rgb(v, u)[c], r1.colour(v, u)[c]) << u << "," << v;
      }
    }
    EXPECT_GT(foreground, 64 * 64 / 2);
  }
}

// A plane seen from a reference and warped to a closer, rotated camera (magnified ~1.5x): depth
// equals the analytic ray-plane depth, source pixels project within the quad's reach, and the
// plane's interior has no cracks.
TEST(WarpTest, AnalyticPlaneLandsWhereProjectSays) {
  const std::vector<Rect> plane = {Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 1.0, 1.0, {1, 1, 1}}};
  const Camera ref_cam = MakeCamera(80, 80, 60, {0.0, 0.0, 3.0}, {0, 0, 0});
  const Camera des = MakeCamera(80, 80, 50, {0.5, 0.3, 2.2}, {0.1, 0.0, 0});
  const ReferenceImage ref = RenderRects(plane, ref_cam);
  const ViewSource src = SourceOf(ref);
  const Frame f = Warp(des, std::span(&src, 1), {}, MaterialTable{});
  int inside = 0;
  for (int v = 0; v < 80; ++v) {
    for (int u = 0; u < 80; ++u) {
      const Eigen::Vector3d r = des.Ray(u, v);
      const auto hit = HitScene(plane, des.center(), r);
      // Interior: the hit is inside the plane and seen by the reference with a 2-pixel margin.
      bool interior = false;
      if (hit) {
        const Eigen::Vector3d X = des.center() + hit->second * r;
        const Eigen::Vector3d p = ref_cam.Project(X);
        interior = std::abs(X.x()) < 0.97 && std::abs(X.y()) < 0.97 && p.x() > 2 && p.x() < 77 &&
                   p.y() > 2 && p.y() < 77;
      }
      if (!f.valid(v, u)) {
        EXPECT_FALSE(interior) << "crack at " << u << "," << v;
        continue;
      }
      ASSERT_TRUE(hit) << u << "," << v;
      if (interior) ++inside;
      // Quads interpolate the plane's disparity exactly (float rounding aside); a point splat at
      // the border carries its own depth, off by up to the slope times half a pixel.
      EXPECT_NEAR(f.depth(v, u), hit->second, (interior ? 1e-4 : 1e-2) * hit->second)
          << u << "," << v;
      const int sp = f.source_pixel(v, u);
      const Eigen::Vector3d X =
          ref_cam.Backproject(sp % 80, sp / 80, ref.disparity(sp / 80, sp % 80));
      const Eigen::Vector3d x2 = des.Project(X);
      // Nearest corner of a quad magnified ~1.5x: within 0.75 * 1.5 * sqrt(2) < 1.6 pixels.
      EXPECT_LT(std::hypot(x2.x() - u, x2.y() - v), 1.6) << u << "," << v;
    }
  }
  EXPECT_GT(inside, 2000);
}

// The splat knob: a view magnifying a plane 2x (the reference's pixels land 2 desired pixels
// apart) is closed by quad splats and cracked by point splats alone, which reach at most one
// desired pixel per reference pixel.
TEST(WarpTest, QuadSplatsCloseTheCracksOfAMagnifiedView) {
  const std::vector<Rect> plane = {Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 1.0, 1.0, {1, 1, 1}}};
  const Camera ref_cam = MakeCamera(40, 40, 60, {0.0, 0.0, 3.0}, {0, 0, 0});
  const Camera des = MakeCamera(80, 80, 60, {0.0, 0.0, 3.0}, {0, 0, 0});  // same view, 2x pixels
  const ReferenceImage ref = RenderRects(plane, ref_cam);
  const ViewSource src = SourceOf(ref);
  RenderOptions points;
  points.quad_splats = false;
  points.hole_radius = 0;
  RenderOptions quads = points;
  quads.quad_splats = true;
  const Frame with_quads = Warp(des, std::span(&src, 1), {}, MaterialTable{}, quads);
  const Frame with_points = Warp(des, std::span(&src, 1), {}, MaterialTable{}, points);
  int plane_pixels = 0, covered_quads = 0, covered_points = 0;
  for (int v = 0; v < 80; ++v) {
    for (int u = 0; u < 80; ++u) {
      // Interior of the plane as the desired camera sees it, two pixels in from its outline.
      const Eigen::Vector3d r = des.Ray(u, v);
      const auto hit = HitScene(plane, des.center(), r);
      if (!hit) continue;
      const Eigen::Vector3d X = des.center() + hit->second * r;
      if (!(std::abs(X.x()) < 0.9 && std::abs(X.y()) < 0.9)) continue;
      ++plane_pixels;
      covered_quads += with_quads.valid(v, u) != 0;
      covered_points += with_points.valid(v, u) != 0;
    }
  }
  ASSERT_GT(plane_pixels, 1000);
  EXPECT_EQ(covered_quads, plane_pixels);
  // One desired pixel per reference pixel at most: about a quarter of the magnified plane.
  EXPECT_LT(covered_points, plane_pixels / 3);
  EXPECT_GT(covered_points, plane_pixels / 6);
}

// An n x n reference of the plane z = 3 and a desired camera with the same centre (world to
// camera: identity), 4x its focal length and the principal point moved so that reference pixel
// (u, v) lands on (4u + 0.4, 4v + 0.4) of the 4n x 4n desired image.
struct Magnified {
  std::optional<Camera> ref, desired;
  ReferenceImage image;
};
Magnified Magnified4x(int n) {
  Eigen::Matrix3d K1;
  K1 << 30, 0, (n - 1) / 2.0, 0, 30, (n - 1) / 2.0, 0, 0, 1;
  Eigen::Matrix3d K2 = K1;
  K2(0, 0) = K2(1, 1) = 120;
  K2(0, 2) = K2(1, 2) = 4 * K1(0, 2) + 0.4;
  Magnified m;
  if (auto c = Camera::Create(n, n, K1, Eigen::Matrix4d::Identity()); c.ok()) m.ref = *c;
  if (auto c = Camera::Create(4 * n, 4 * n, K2, Eigen::Matrix4d::Identity()); c.ok())
    m.desired = *c;
  const std::vector<Rect> plane = {Rect{{0, 0, 3}, {1, 0, 0}, {0, 1, 0}, 5.0, 5.0, {1, 1, 1}}};
  if (m.ref) m.image = RenderRects(plane, *m.ref);
  return m;
}

// A magnified pixel takes the quad corner nearest to it in the desired image (header of
// core/splat.h): same centre, 4x the focal length and the principal point moved by 0.4 px, so
// reference pixel (u, v) lands on (4u + 0.4, 4v + 0.4) (world to camera: identity, plane z = 3).
// Every covered desired pixel's source is the reference pixel whose landing point is nearest,
// found independently by rounding. (The largest barycentric weight picked (u + 1, v) at
// (4u + 2, 4v + 2), 2.9 px away against 2.3.)
TEST(WarpTest, MagnifiedPixelsTakeTheNearestCorner) {
  const int n = 24;
  const Magnified m = Magnified4x(n);
  ASSERT_TRUE(m.ref && m.desired);
  const std::optional<Camera>& des = m.desired;
  const ReferenceImage& ref = m.image;
  const ViewSource src = SourceOf(ref);
  RenderOptions opt;
  opt.hole_radius = 0;
  const Frame f = Warp(*des, std::span(&src, 1), {}, MaterialTable{}, opt);
  int checked = 0;
  for (int y = 0; y < 4 * n; ++y) {
    for (int x = 0; x < 4 * n; ++x) {
      // Inside the landing points' hull: x, y in [0.4, 4 (n - 1) + 0.4].
      if (x < 1 || y < 1 || x > 4 * (n - 1) || y > 4 * (n - 1)) continue;
      const int u = static_cast<int>(std::lround((x - 0.4) / 4.0));
      const int v = static_cast<int>(std::lround((y - 0.4) / 4.0));
      ASSERT_TRUE(f.valid(y, x)) << x << "," << y;
      EXPECT_EQ(f.source_pixel(y, x), v * n + u) << x << "," << y;
      ++checked;
    }
  }
  EXPECT_GT(checked, 8000);
}

// A quad with one corner missing is the triangle of the other three, whichever corner it is (as
// the mesh has it): a plane magnified 4x with one background pixel P. Of the four quads around
// P, the one whose bottom-right corner is P was drawn before; the three whose top-left, top-right
// or bottom-left corner is P had only their corners' point splats. Every desired pixel centre
// well inside each of the four triangles is covered now, by one of its corners.
TEST(WarpTest, QuadsWithOneCornerMissingDrawTheOtherThree) {
  const int n = 12;
  Magnified m = Magnified4x(n);
  ASSERT_TRUE(m.ref && m.desired);
  const std::optional<Camera>& des = m.desired;
  ReferenceImage& ref = m.image;
  const int pu = 5, pv = 5;  // P
  ref.disparity = ref.disparity.clone();
  ref.disparity(pv, pu) = 0.0f;
  const ViewSource src = SourceOf(ref);
  RenderOptions opt;
  opt.hole_radius = 0;
  const Frame f = Warp(*des, std::span(&src, 1), {}, MaterialTable{}, opt);
  auto land = [](int u, int v) { return Eigen::Vector2d(4 * u + 0.4, 4 * v + 0.4); };
  // The triangle of each quad around P, its corners as reference pixels.
  const std::array<std::array<Eigen::Vector2i, 3>, 4> triangles = {{
      {{{pu - 1, pv - 1}, {pu, pv - 1}, {pu - 1, pv}}},  // P bottom-right (drawn before)
      {{{pu, pv - 1}, {pu + 1, pv - 1}, {pu + 1, pv}}},  // P bottom-left
      {{{pu - 1, pv}, {pu - 1, pv + 1}, {pu, pv + 1}}},  // P top-right
      {{{pu + 1, pv}, {pu + 1, pv + 1}, {pu, pv + 1}}},  // P top-left
  }};
  for (size_t t = 0; t < triangles.size(); ++t) {
    const auto& tri = triangles[t];
    const Eigen::Vector2d a = land(tri[0].x(), tri[0].y()), b = land(tri[1].x(), tri[1].y()),
                          c = land(tri[2].x(), tri[2].y());
    int inside = 0;
    for (int y = 0; y < 4 * n; ++y) {
      for (int x = 0; x < 4 * n; ++x) {
        // Barycentric weights of the pixel centre; "well inside": every weight above 0.05.
        const Eigen::Vector2d p(x, y);
        const double area = (b - a).x() * (c - a).y() - (b - a).y() * (c - a).x();
        const double wb = ((p - a).x() * (c - a).y() - (p - a).y() * (c - a).x()) / area;
        const double wc = ((b - a).x() * (p - a).y() - (b - a).y() * (p - a).x()) / area;
        if (wb < 0.05 || wc < 0.05 || 1 - wb - wc < 0.05) continue;
        ++inside;
        ASSERT_TRUE(f.valid(y, x)) << "triangle " << t << ", desired pixel " << x << "," << y;
        const int s = f.source_pixel(y, x);
        EXPECT_TRUE(s == tri[0].y() * n + tri[0].x() || s == tri[1].y() * n + tri[1].x() ||
                    s == tri[2].y() * n + tri[2].x())
            << "triangle " << t << ", desired pixel " << x << "," << y << ": source " << s;
      }
    }
    EXPECT_GE(inside, 2) << "triangle " << t;  // (the 0.4 px offset puts 2-6 centres in each)
  }
  EXPECT_FALSE(f.valid(static_cast<int>(land(pu, pv).y()), static_cast<int>(land(pu, pv).x())))
      << "P's own landing point stays a hole (no triangle reaches over it)";
}

// Two references, a side view: the visible surface (front plane over back plane) wins, checked
// against analytic ray casting; blending draws on both references.
TEST(WarpTest, OcclusionAndCompositingMatchAnalyticVisibility) {
  const auto scene = TwoPlanes();
  const Camera a = MakeCamera(96, 96, 60, {-0.8, 0.2, 3.0}, {0, 0, 0});
  const Camera b = MakeCamera(96, 96, 60, {0.9, -0.3, 3.1}, {0, 0, 0});
  const Camera des = MakeCamera(96, 96, 60, {0.1, 0.0, 3.0}, {0, 0, 0});
  const ReferenceImage ra = RenderRects(scene, a, "a"), rb = RenderRects(scene, b, "b");
  std::vector<ViewSource> src = {SourceOf(ra), SourceOf(rb)};
  const Frame f = Warp(des, src, {}, MaterialTable{});
  int valid = 0, wrong = 0, truth = 0, from[2] = {0, 0};
  for (int v = 0; v < 96; ++v) {
    for (int u = 0; u < 96; ++u) {
      const auto hit = HitScene(scene, des.center(), des.Ray(u, v));
      if (hit) ++truth;
      if (!f.valid(v, u)) continue;
      ++valid;
      ++from[f.source_reference(v, u)];
      const ReferenceImage& r = f.source_reference(v, u) == 0 ? ra : rb;
      const int sp = f.source_pixel(v, u);
      if (!hit || r.object_id(sp / 96, sp % 96) != hit->first ||
          std::abs(f.depth(v, u) - hit->second) > 0.01 * hit->second) {
        ++wrong;
      }
    }
  }
  // Mismatches only on the front plane's silhouette (about its perimeter in pixels, ~2 rows).
  EXPECT_LT(wrong, 0.02 * valid) << wrong << " of " << valid;
  EXPECT_GT(valid, 0.97 * truth);
  EXPECT_GT(from[0], 100);
  EXPECT_GT(from[1], 100);
}

// Three references of `scene` (w x h) around the z axis, their meshes, the primary-sheet
// selection and view sources carrying its covered quads (the sources point into refs).
struct ThreeSources {
  std::vector<Camera> cams;
  std::vector<ReferenceImage> refs;
  std::vector<ComponentMesh> meshes;
  PrimarySheets sheets;
  std::vector<ViewSource> sources;
};
std::unique_ptr<ThreeSources> ThreeSourcesWithCoveredQuads(const std::vector<Rect>& scene, int w,
                                                           int h) {
  auto t = std::make_unique<ThreeSources>();
  t->cams = {MakeCamera(w, h, 60, {-0.8, 0.2, 3.0}, {0, 0, 0}),
             MakeCamera(w, h, 60, {0.9, -0.3, 3.1}, {0, 0, 0}),
             MakeCamera(w, h, 60, {0.1, 0.6, 2.9}, {0, 0, 0})};
  for (const Camera& c : t->cams) t->refs.push_back(RenderRects(scene, c));
  for (const ReferenceImage& r : t->refs) t->meshes.push_back(testing_views::MeshOf(r));
  std::vector<SheetSource> sheet_sources;
  for (size_t i = 0; i < t->refs.size(); ++i)
    sheet_sources.push_back({&t->refs[i], &t->meshes[i], &t->refs[i].normals});
  t->sheets = SelectPrimarySheets(sheet_sources);
  for (size_t i = 0; i < t->refs.size(); ++i) {
    ViewSource s = SourceOf(t->refs[i]);
    s.covered_quads = t->sheets.covered_quads[i];
    t->sources.push_back(s);
  }
  return t;
}

// Quads an earlier reference holds (core/primary_sheets.h) are left out of the forward warp: the
// frame covers what the full warp covers (within 0.2 % of its valid pixels, the silhouettes'
// sub-pixel differences), at the analytic depth and object as often as the full warp, with
// fewer candidates; and a desired camera at a later reference's centre still reproduces that
// reference exactly (a coincident source leaves nothing out).
TEST(WarpTest, CoveredQuadsLeftOutKeepCoverageAndIdentity) {
  const auto scene = TwoPlanes();
  const auto three = ThreeSourcesWithCoveredQuads(scene, 96, 96);
  const std::vector<Camera>& cams = three->cams;
  const std::vector<ReferenceImage>& refs = three->refs;
  const std::vector<ComponentMesh>& meshes = three->meshes;
  const std::vector<ViewSource>& src = three->sources;
  ASSERT_GT(three->sheets.left_out, (meshes[1].triangles.size() + meshes[2].triangles.size()) / 2);
  RenderOptions all;
  all.skip_covered_quads = false;
  const std::vector<Camera> views = {MakeCamera(96, 96, 60, {0.1, 0.0, 3.0}, {0, 0, 0}),
                                     MakeCamera(128, 96, 45, {-0.4, -0.5, 2.5}, {0.1, 0, 0})};
  for (const Camera& des : views) {
    const Frame skip = Warp(des, src, {}, MaterialTable{});
    const Frame full = Warp(des, src, {}, MaterialTable{}, all);
    int valid_full = 0, differ = 0, right_skip = 0, right_full = 0;
    auto right = [&](const Frame& f, int u, int v) {
      const auto hit = HitScene(scene, des.center(), des.Ray(u, v));
      if (!hit || !f.valid(v, u)) return false;
      const int sp = f.source_pixel(v, u), w = refs[0].width();
      return refs[f.source_reference(v, u)].object_id(sp / w, sp % w) == hit->first &&
             std::abs(f.depth(v, u) - hit->second) <= 0.01 * hit->second;
    };
    for (int v = 0; v < des.height(); ++v) {
      for (int u = 0; u < des.width(); ++u) {
        valid_full += full.valid(v, u) != 0;
        differ += (full.valid(v, u) != 0) != (skip.valid(v, u) != 0);
        right_full += right(full, u, v);
        right_skip += right(skip, u, v);
      }
    }
    EXPECT_GT(valid_full, 3000);
    EXPECT_LE(differ, 0.002 * valid_full) << differ << " of " << valid_full;
    // Skipping happened: where the nearest reference (2 for the first view) is not the first,
    // reference 1's covered quads are gone, so it wins fewer pixels (measured 587 of 912). (For
    // the second view the nearest is reference 0, which wins wherever it has a sample: the
    // later ones win only where nothing covers them, with or without skipping.)
    int ref1_skip = 0, ref1_full = 0;
    for (int v = 0; v < des.height(); ++v) {
      for (int u = 0; u < des.width(); ++u) {
        ref1_full += full.source_reference(v, u) == 1;
        ref1_skip += skip.source_reference(v, u) == 1;
      }
    }
    if (&des == &views[0]) {
      EXPECT_GT(ref1_full, 300);
      EXPECT_LT(ref1_skip, 0.8 * ref1_full) << ref1_skip << " of " << ref1_full;
    }
    EXPECT_GE(right_skip, right_full - 0.002 * valid_full) << right_skip << " vs " << right_full;
  }
  // A mask of the wrong size is an error that names the field.
  std::vector<ViewSource> bad = src;
  bad[1].covered_quads = bad[1].covered_quads.first(100);
  auto e = RenderForwardWarp(cams[0], bad, {}, MaterialTable{}, {});
  EXPECT_EQ(e.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(std::string(e.status().message()).find("covered_quads"), std::string::npos);
  // Identity at reference 2's centre: every foreground pixel is its own, exactly.
  const Frame id = Warp(cams[2], src, {}, MaterialTable{});
  for (int v = 0; v < 96; ++v) {
    for (int u = 0; u < 96; ++u) {
      if (!refs[2].IsForeground(u, v)) continue;
      ASSERT_EQ(id.source_reference(v, u), 2);
      ASSERT_EQ(id.source_pixel(v, u), v * 96 + u);
    }
  }
}

// Extreme cameras: inside a box, behind every reference, 1 and 170 degree fields of view, looking
// away. Every frame is produced, finite, and its valid depths are positive.
TEST(WarpTest, ExtremeCamerasGiveFiniteFrames) {
  const auto box = testing_views::BoxRects({0, 0, 0}, 0.5, {0.7f, 0.5f, 0.3f});
  std::vector<Rect> scene = box;
  scene.push_back(Rect{{0, -0.5, 0}, {1, 0, 0}, {0, 0, -1}, 3.0, 3.0, {0.5f, 0.5f, 0.5f}});
  const Camera r0 = MakeCamera(64, 64, 50, {2.0, 1.0, 2.5}, {0, 0, 0});
  const Camera r1 = MakeCamera(64, 64, 50, {-2.0, 1.2, 2.0}, {0, 0, 0});
  const ReferenceImage a = RenderRects(scene, r0), b = RenderRects(scene, r1);
  std::vector<ViewSource> src = {SourceOf(a), SourceOf(b)};
  std::vector<Light> lights = {PointLight({0, 3, 0}, 10.0f)};
  const std::vector<Camera> cams = {
      MakeCamera(64, 48, 60, {0.05, 0.0, 0.1}, {1, 0.2, 0.3}),       // inside the box
      MakeCamera(64, 64, 60, {0.0, 1.5, 6.0}, {0, 0, 0}),            // behind both references
      MakeCamera(64, 64, 1, {0.0, 0.5, 4.0}, {0, 0, 0}),             // 1 degree
      MakeCamera(64, 64, 170, {0.5, 0.8, 1.5}, {0, 0, 0}),           // 170 degrees
      MakeCamera(64, 64, 60, {2.0, 1.0, 2.5}, {4, 2, 5}),            // looking away
      MakeCamera(32, 32, 60, {0.0, -0.49, 0.0}, {0.0, -2.0, 0.01}),  // on the floor, looking down
  };
  for (size_t i = 0; i < cams.size(); ++i) {
    for (HoleFill fill : {HoleFill::kBackground, HoleFill::kNearest, HoleFill::kInpaint}) {
      RenderOptions opt;
      opt.hole_fill = fill;
      auto f = RenderForwardWarp(cams[i], src, lights, MaterialTable{}, opt);
      ASSERT_TRUE(f.ok()) << f.status();
      EXPECT_TRUE(AllFinite(f->rgb)) << "camera " << i;
      for (int v = 0; v < f->depth.rows; ++v) {
        for (int u = 0; u < f->depth.cols; ++u) {
          if (f->valid(v, u)) {
            ASSERT_TRUE(std::isfinite(f->depth(v, u)) && f->depth(v, u) > 0) << "camera " << i;
          } else {
            ASSERT_EQ(f->source_reference(v, u), -1);
          }
        }
      }
      if (i == 4) {
        EXPECT_EQ(cv::countNonZero(f->valid), 0) << "looking away sees nothing";
      }
      if (i == 1 || i == 2) {
        EXPECT_GT(cv::countNonZero(f->valid), 0);
      }
    }
  }
}

// Lights at float's limit (irradiance 3e38, finite and accepted): diffuse + specular pass FLT_MAX.
// Frames stay finite and the lit plane saturates instead of overflowing to +inf (which inpainting
// spreads) or being zeroed to black.
TEST(WarpTest, LightsAtFloatsLimitSaturateFinite) {
  const Camera cam = MakeCamera(32, 32, 40, {0.0, 0.0, 3.0}, {0, 0, 0});
  const std::vector<Rect> plane = {
      Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 4.0, 4.0, {1.0f, 1.0f, 1.0f}}};
  const ReferenceImage ref = RenderRects(plane, cam);
  const ViewSource src = SourceOf(ref);
  Light sun;
  sun.kind = LightKind::kDirectional;
  sun.direction = Eigen::Vector3d(0, 0, -1);  // along the view axis, onto the plane
  sun.intensity = Eigen::Vector3f::Constant(3e38f);
  std::vector<Light> lights = {sun, sun};  // two: their sum alone overflows
  MaterialTable materials;
  materials.default_material.diffuse = 1.0f;
  materials.default_material.specular = {1.0f, 1.0f, 1.0f};
  for (HoleFill fill : {HoleFill::kBackground, HoleFill::kInpaint}) {
    RenderOptions opt;
    opt.hole_fill = fill;
    const Frame f = Warp(cam, std::span(&src, 1), lights, materials, opt);
    // std::isfinite, not cv::checkRange: that excludes FLT_MAX itself.
    const bool finite = std::all_of(f.rgb.begin(), f.rgb.end(), [](const cv::Vec3f& p) {
      return std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]);
    });
    EXPECT_TRUE(finite);
    ASSERT_EQ(f.valid(16, 16), 255);
    for (int c = 0; c < 3; ++c) EXPECT_EQ(f.rgb(16, 16)[c], std::numeric_limits<float>::max());
  }
}

// No light (ambient only), one light, many lights: each warped pixel matches an independent
// computation of ARCHITECTURE.md's Lambert model at its source pixel.
TEST(WarpTest, NoOneAndManyLightsMatchIndependentLambert) {
  const auto scene = TwoPlanes();
  const Camera ref_cam = MakeCamera(48, 48, 55, {0.2, 0.4, 3.0}, {0, 0, 0});
  const Camera des = MakeCamera(48, 48, 55, {0.6, 0.1, 2.9}, {0, 0, 0});
  const ReferenceImage ref = RenderRects(scene, ref_cam);
  const ViewSource src = SourceOf(ref);
  MaterialTable materials;
  materials.default_material.ambient = 0.1f;
  std::vector<std::vector<Light>> cases = {{}, {PointLight({1, 1, 2}, 5.0f)}, {}};
  for (int i = 0; i < 12; ++i) {
    cases[2].push_back(PointLight({std::cos(i * 0.5) * 2, 1.0 + 0.1 * i, 1.5 + std::sin(i * 0.5)},
                                  0.5f + 0.25f * i));
  }
  for (const auto& lights : cases) {
    const Frame f = Warp(des, std::span(&src, 1), lights, materials);
    int checked = 0;
    for (int v = 0; v < 48; ++v) {
      for (int u = 0; u < 48; ++u) {
        if (!f.valid(v, u)) continue;
        const int sp = f.source_pixel(v, u);
        const int su = sp % 48, sv = sp / 48;
        const Eigen::Vector3d X = ref_cam.Backproject(su, sv, ref.disparity(sv, su));
        const cv::Vec3f n = ref.normals(sv, su);
        const cv::Vec3f rho = ref.colour(sv, su);
        const Eigen::Vector3f want = LambertByHand(X, Eigen::Vector3d(n[0], n[1], n[2]),
                                                   {rho[0], rho[1], rho[2]}, 0.1f, lights);
        for (int c = 0; c < 3; ++c) {
          ASSERT_NEAR(f.rgb(v, u)[c], want[c], 1e-5f + 1e-5f * want[c]) << lights.size();
        }
        ++checked;
      }
    }
    EXPECT_GT(checked, 1000);
    EXPECT_EQ(f.specular_pixels, 0);
  }
}

TEST(WarpTest, ShadingCacheGivesIdenticalPixels) {
  const auto scene = TwoPlanes();
  const Camera a = MakeCamera(64, 64, 60, {-0.8, 0.2, 3.0}, {0, 0, 0});
  const Camera b = MakeCamera(64, 64, 60, {0.9, -0.3, 3.1}, {0, 0, 0});
  const Camera des = MakeCamera(64, 64, 60, {0.1, 0.5, 2.7}, {0, 0, 0});
  const ReferenceImage ra = RenderRects(scene, a), rb = RenderRects(scene, b);
  std::vector<Light> lights = {PointLight({1, 1, 2}, 5.0f), PointLight({-2, 1, 1}, 3.0f)};
  // Half-shadowed visibility planes, so the visibility path is exercised.
  cv::Mat1f vis_a(64, 64), vis_b(64, 64);
  cv::randu(vis_a, 0.0f, 1.0f);
  cv::randu(vis_b, 0.0f, 1.0f);
  MaterialTable materials;
  materials.default_material.ambient = 0.3f;
  materials.by_object_id[1].specular = {0.4f, 0.4f, 0.4f};  // the front plane is glossy
  std::vector<ViewSource> src = {SourceOf(ra), SourceOf(rb)};
  src[0].visibility = {&vis_a, nullptr};
  src[1].visibility = {&vis_b, &vis_a};
  const cv::Mat3f ca = ComputeViewIndependentShading(src[0], lights, materials);
  const cv::Mat3f cb = ComputeViewIndependentShading(src[1], lights, materials);
  src[0].view_independent = &ca;
  src[1].view_independent = &cb;
  RenderOptions with, without;
  without.use_shading_cache = false;
  const Frame f1 = Warp(des, src, lights, materials, with);
  const Frame f2 = Warp(des, src, lights, materials, without);
  ASSERT_GT(cv::countNonZero(f1.valid), 2000);
  EXPECT_EQ(cv::norm(f1.rgb, f2.rgb, cv::NORM_INF), 0.0);
  EXPECT_GT(f1.specular_pixels, 0);
  EXPECT_EQ(f1.specular_pixels, f2.specular_pixels);
}

// A caller-owned workspace reused across frames of different sizes and source counts gives the
// frames of a fresh render, bit for bit (stale buffer contents must never leak into a frame).
TEST(WarpTest, WorkspaceReuseGivesIdenticalFrames) {
  const auto scene = TwoPlanes();
  const Camera a = MakeCamera(64, 64, 60, {-0.8, 0.2, 3.0}, {0, 0, 0});
  const Camera b = MakeCamera(48, 40, 50, {0.9, -0.3, 3.1}, {0, 0, 0});
  const Camera big = MakeCamera(80, 72, 60, {0.1, 0.5, 2.7}, {0, 0, 0});
  const Camera small = MakeCamera(32, 24, 70, {-0.3, 0.1, 2.2}, {0, 0, 0});
  const ReferenceImage ra = RenderRects(scene, a), rb = RenderRects(scene, b);
  const std::vector<Light> lights = {PointLight({1, 1, 2}, 5.0f)};
  const std::vector<ViewSource> two = {SourceOf(ra), SourceOf(rb)}, one = {SourceOf(rb)};
  const RenderOptions opt;
  auto fresh = RenderForwardWarp(big, two, lights, MaterialTable{}, opt, nullptr);
  ASSERT_TRUE(fresh.ok()) << fresh.status();
  ViewWorkspace ws;
  for (int round = 0; round < 2; ++round) {
    auto s = RenderForwardWarp(small, one, lights, MaterialTable{}, opt, &ws);
    ASSERT_TRUE(s.ok()) << s.status();
    auto f = RenderForwardWarp(big, two, lights, MaterialTable{}, opt, &ws);
    ASSERT_TRUE(f.ok()) << f.status();
    ASSERT_GT(cv::countNonZero(f->valid), 2000);
    EXPECT_EQ(cv::norm(f->rgb, fresh->rgb, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(f->source_pixel, fresh->source_pixel, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(f->valid, fresh->valid, cv::NORM_INF), 0.0);
  }
}

// Consecutive frames of one size from one workspace give a fresh workspace's frames, with 2, then
// 1, then 2 sources, and an image width (61) that is not a multiple of the compositing's
// background runs (8 pixels written at once). Every pixel that is not valid carries the
// background colour, +inf depth and no source.
TEST(WarpTest, WorkspaceReuseAtOneSizeGivesIdenticalFrames) {
  const auto scene = TwoPlanes();
  const Camera a = MakeCamera(64, 64, 60, {-0.8, 0.2, 3.0}, {0, 0, 0});
  const Camera b = MakeCamera(48, 40, 50, {0.9, -0.3, 3.1}, {0, 0, 0});
  const Camera d1 = MakeCamera(61, 47, 80, {0.1, 0.5, 3.4}, {0, 0, 0});
  const Camera d2 = MakeCamera(61, 47, 80, {-0.6, -0.2, 3.2}, {0, 0, 0});
  const ReferenceImage ra = RenderRects(scene, a), rb = RenderRects(scene, b);
  const std::vector<Light> lights = {PointLight({1, 1, 2}, 5.0f)};
  const std::vector<ViewSource> two = {SourceOf(ra), SourceOf(rb)}, one = {SourceOf(rb)};
  RenderOptions opt;
  opt.background = {0.25f, 0.5f, 0.75f};
  struct Step {
    const Camera* cam;
    const std::vector<ViewSource>* sources;
  };
  const Step steps[] = {{&d1, &two}, {&d2, &one}, {&d1, &two}, {&d2, &two}, {&d2, &one}};
  ViewWorkspace ws;
  for (const Step& step : steps) {
    ViewWorkspace fresh_ws;  // new buffers (the pool's could be reused ones)
    auto fresh =
        RenderForwardWarp(*step.cam, *step.sources, lights, MaterialTable{}, opt, &fresh_ws);
    auto f = RenderForwardWarp(*step.cam, *step.sources, lights, MaterialTable{}, opt, &ws);
    ASSERT_TRUE(fresh.ok() && f.ok());
    const int valid = cv::countNonZero(f->valid);
    ASSERT_GT(valid, 200);
    ASSERT_LT(valid, 61 * 47 - 200);  // the frame has background too
    EXPECT_EQ(cv::norm(f->rgb, fresh->rgb, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(f->valid, fresh->valid, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::countNonZero(f->depth != fresh->depth), 0);  // +inf == +inf
    EXPECT_EQ(cv::norm(f->source_reference, fresh->source_reference, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(f->source_pixel, fresh->source_pixel, cv::NORM_INF), 0.0);
    for (int v = 0; v < f->rgb.rows; ++v) {
      for (int u = 0; u < f->rgb.cols; ++u) {
        if (f->valid(v, u)) continue;
        ASSERT_EQ(f->rgb(v, u), cv::Vec3f(0.25f, 0.5f, 0.75f)) << u << "," << v;
        ASSERT_TRUE(std::isinf(f->depth(v, u)));
        ASSERT_EQ(f->source_reference(v, u), -1);
        ASSERT_EQ(f->source_pixel(v, u), -1);
      }
    }
  }
}

// Output planes are recycled only when the caller has released the previous frame: a frame the
// caller still holds (even one plane of it) keeps its pixels through later renders, and a released
// one is reused with every pixel rewritten (same pixels as a fresh render).
TEST(WarpTest, HeldFramesAreNeverOverwritten) {
  const auto scene = TwoPlanes();
  const Camera a = MakeCamera(64, 64, 60, {-0.8, 0.2, 3.0}, {0, 0, 0});
  const Camera d1 = MakeCamera(64, 64, 60, {0.1, 0.5, 2.7}, {0, 0, 0});
  const Camera d2 = MakeCamera(64, 64, 60, {-0.5, -0.4, 2.4}, {0, 0, 0});
  const ReferenceImage ra = RenderRects(scene, a);
  const std::vector<Light> lights = {PointLight({1, 1, 2}, 5.0f)};
  const std::vector<ViewSource> src = {SourceOf(ra)};
  RenderOptions opt;
  opt.background = {0.25f, 0.5f, 0.75f};
  auto render = [&](const Camera& cam, ViewWorkspace* ws) {
    auto f = RenderForwardWarp(cam, src, lights, MaterialTable{}, opt, ws);
    EXPECT_TRUE(f.ok()) << f.status();
    return f.ok() ? *std::move(f) : Frame{};
  };
  const Frame fresh1 = render(d1, nullptr), fresh2 = render(d2, nullptr);
  ASSERT_GT(cv::norm(fresh1.rgb, fresh2.rgb, cv::NORM_INF), 0.0);  // the views differ
  ViewWorkspace ws;
  Frame held = render(d1, &ws);
  const cv::Mat1i held_pixel = held.source_pixel;  // one plane kept beyond the frame
  const Frame second = render(d2, &ws);
  EXPECT_NE(second.rgb.data, held.rgb.data);
  EXPECT_EQ(cv::norm(held.rgb, fresh1.rgb, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(second.rgb, fresh2.rgb, cv::NORM_INF), 0.0);
  held = Frame{};  // released except source_pixel: still no reuse of any plane
  const uchar* second_rgb = second.rgb.data;
  Frame third = render(d1, &ws);
  EXPECT_EQ(cv::norm(held_pixel, fresh1.source_pixel, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(third.rgb, fresh1.rgb, cv::NORM_INF), 0.0);
  EXPECT_NE(third.rgb.data, second_rgb);  // `second` is still held
  // Released: the next frame reuses the planes and rewrites every pixel (background included).
  const uchar* third_rgb = third.rgb.data;
  third = Frame{};
  const Frame fourth = render(d2, &ws);
  EXPECT_EQ(fourth.rgb.data, third_rgb);
  EXPECT_EQ(cv::norm(fourth.rgb, fresh2.rgb, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(fourth.valid, fresh2.valid, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::countNonZero(fourth.depth != fresh2.depth), 0);  // +inf == +inf
  EXPECT_EQ(cv::norm(fourth.source_reference, fresh2.source_reference, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(fourth.source_pixel, fresh2.source_pixel, cv::NORM_INF), 0.0);
}

TEST(WarpTest, SpecularPassSkippedForDiffuseMaterials) {
  const auto scene = TwoPlanes();
  const Camera a = MakeCamera(48, 48, 60, {0.1, 0.2, 3.0}, {0, 0, 0});
  const Camera des = MakeCamera(48, 48, 60, {0.3, 0.2, 2.9}, {0, 0, 0});
  const ReferenceImage ra = RenderRects(scene, a);
  const ViewSource src = SourceOf(ra);
  std::vector<Light> lights = {PointLight({0.2, 0.2, 2}, 5.0f)};
  MaterialTable diffuse, glossy;
  glossy.default_material.specular = {0.5f, 0.5f, 0.5f};
  const Frame fd = Warp(des, std::span(&src, 1), lights, diffuse);
  const Frame fg = Warp(des, std::span(&src, 1), lights, glossy);
  EXPECT_EQ(fd.specular_pixels, 0);
  EXPECT_EQ(fg.specular_pixels, cv::countNonZero(fg.valid));
  EXPECT_GT(cv::norm(fd.rgb, fg.rgb, cv::NORM_INF), 0.01);  // the highlight shows
}

// Back-face culling (RenderOptions::cull_back_faces) on a plane z = 0 seen by a reference in
// front of it (normals +z): a desired camera behind it (n.(C2 - X) = C2.z < 0 for every X, far
// past the 5 degree margin) gets nothing; one in front, or one behind the plane within the margin
// (grazing: sin of the angle behind the plane <= 0.1 / 3 < sin 5 degrees), gets exactly the frame
// without culling; so does a reference without normals, and one whose normals face away from
// its own camera (not trusted).
TEST(WarpTest, BackFaceCullingLeavesOutOnlySurfacesFacingAway) {
  const std::vector<Rect> plane = {Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 1.0, 1.0, {1, 1, 1}}};
  const Camera ref_cam = MakeCamera(64, 64, 60, {0.2, 0.1, 3.0}, {0, 0, 0});
  const ReferenceImage ref = RenderRects(plane, ref_cam);
  const ViewSource src = SourceOf(ref);
  RenderOptions cull;
  cull.cull_back_faces = true;
  auto same = [](const Frame& a, const Frame& b) {
    return cv::norm(a.rgb, b.rgb, cv::NORM_INF) == 0 && cv::countNonZero(a.valid != b.valid) == 0 &&
           cv::countNonZero(a.source_pixel != b.source_pixel) == 0;
  };
  const Camera behind = MakeCamera(64, 64, 60, {0.3, -0.2, -3.0}, {0, 0, 0});
  const Frame behind_off = Warp(behind, std::span(&src, 1), {}, MaterialTable{});
  const Frame behind_on = Warp(behind, std::span(&src, 1), {}, MaterialTable{}, cull);
  EXPECT_GT(cv::countNonZero(behind_off.valid), 500);  // the warp shows the sheet's back
  EXPECT_EQ(cv::countNonZero(behind_on.valid), 0);
  EXPECT_TRUE(AllFinite(behind_on.rgb));

  const Camera front = MakeCamera(64, 64, 50, {0.6, 0.3, 2.2}, {0.1, 0.0, 0});
  const Frame front_off = Warp(front, std::span(&src, 1), {}, MaterialTable{});
  EXPECT_GT(cv::countNonZero(front_off.valid), 500);
  EXPECT_TRUE(same(front_off, Warp(front, std::span(&src, 1), {}, MaterialTable{}, cull)));

  const Camera grazing = MakeCamera(64, 64, 60, {4.0, 0.0, -0.1}, {0, 0, 0});
  const Frame grazing_off = Warp(grazing, std::span(&src, 1), {}, MaterialTable{});
  EXPECT_GT(cv::countNonZero(grazing_off.valid), 20);
  EXPECT_TRUE(same(grazing_off, Warp(grazing, std::span(&src, 1), {}, MaterialTable{}, cull)));

  ReferenceImage no_normals = ref;
  no_normals.normals = cv::Mat3f();
  const ViewSource src_nn = SourceOf(no_normals);
  EXPECT_TRUE(same(Warp(behind, std::span(&src_nn, 1), {}, MaterialTable{}),
                   Warp(behind, std::span(&src_nn, 1), {}, MaterialTable{}, cull)));

  ReferenceImage flipped = ref;
  flipped.normals = -ref.normals;  // facing away from the reference: the desired front is behind
  const ViewSource src_f = SourceOf(flipped);
  EXPECT_TRUE(same(Warp(front, std::span(&src_f, 1), {}, MaterialTable{}),
                   Warp(front, std::span(&src_f, 1), {}, MaterialTable{}, cull)));
}

// A closed box seen by a reference on the desired camera's side (faces +x, +y, +z) and one on
// the opposite side (faces -x, -y, -z: all facing away from the desired centre): culling leaves
// out the second reference entirely.
TEST(WarpTest, BackFaceCullingOfAClosedBoxLeavesOutTheFarReference) {
  const std::vector<Rect> box = testing_views::BoxRects({0, 0, 0}, 0.5, {0.6f, 0.5f, 0.4f});
  const Camera near_cam = MakeCamera(96, 96, 50, {1.2, 1.0, 3.0}, {0, 0, 0});
  const Camera far_cam = MakeCamera(96, 96, 50, {-1.2, -1.0, -3.0}, {0, 0, 0});
  const ReferenceImage ref_near = RenderRects(box, near_cam), ref_far = RenderRects(box, far_cam);
  const std::vector<ViewSource> src = {SourceOf(ref_near), SourceOf(ref_far)};
  const Camera des = MakeCamera(96, 96, 50, {0.9, 0.8, 2.9}, {0, 0, 0});
  RenderOptions cull;
  cull.cull_back_faces = true;
  const Frame off = Warp(des, src, {}, MaterialTable{});
  const Frame on = Warp(des, src, {}, MaterialTable{}, cull);
  EXPECT_GT(cv::countNonZero(on.valid), 1500);
  // Every sample of the far reference faces away, so the culled frame is the near reference's
  // own, bit for bit. Without culling the far reference's back faces also filled pixels (17 here)
  // along the silhouette and in the near reference's cracks on the grazing top face: some on the
  // true box, some on background. That is the coverage culling gives up.
  const Frame near_alone = Warp(des, std::span(&src[0], 1), {}, MaterialTable{});
  EXPECT_EQ(cv::norm(on.rgb, near_alone.rgb, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::countNonZero(on.valid != near_alone.valid), 0);
  EXPECT_EQ(cv::countNonZero(on.source_pixel != near_alone.source_pixel), 0);
  EXPECT_EQ(cv::countNonZero(on.valid & ~off.valid), 0);  // culling only removes samples
  EXPECT_EQ(cv::countNonZero(on.source_reference == 1), 0);
  EXPECT_TRUE(AllFinite(on.rgb));
  // The far reference alone: everything it holds faces away.
  EXPECT_GT(cv::countNonZero(Warp(des, std::span(&src[1], 1), {}, MaterialTable{}).valid), 0);
  EXPECT_EQ(cv::countNonZero(Warp(des, std::span(&src[1], 1), {}, MaterialTable{}, cull).valid), 0);
}

// Pass 1 in bands of desired rows (core/splat.h) writes every desired pixel with the same
// writes in the same order as one task over the whole image: every plane of the frame is
// bit-identical for any banding. Views: magnified (quads span many rows, across band
// boundaries), minified, rolled 90 degrees (reference rows run down desired columns, so every
// band needs every row), with covered quads, back-face culling and point splats; band counts up
// to more than the image has rows.
TEST(WarpTest, BandedSplatGivesIdenticalFrames) {
  const auto three = ThreeSourcesWithCoveredQuads(TwoPlanes(), 72, 64);
  const std::vector<ViewSource>& src = three->sources;
  const std::vector<Light> lights = {PointLight({1, 1, 2}, 5.0f)};
  auto rolled = Camera::LookAt(96, 80, 50, {0.3, -0.2, 2.6}, {0, 0, 0}, {1, 0, 0});
  ASSERT_TRUE(rolled.ok());
  const std::vector<Camera> views = {MakeCamera(160, 150, 40, {0.1, 0.0, 2.2}, {0.1, 0, 0}),
                                     MakeCamera(40, 36, 60, {-0.4, -0.5, 3.5}, {0, 0, 0}), *rolled};
  RenderOptions culled;
  culled.cull_back_faces = true;
  RenderOptions points;
  points.quad_splats = false;
  for (const Camera& des : views) {
    for (const RenderOptions& base : {RenderOptions{}, culled, points}) {
      RenderOptions one = base;
      one.splat_bands = 1;
      const Frame reference = Warp(des, src, lights, MaterialTable{}, one);
      ASSERT_GT(cv::countNonZero(reference.valid), des.width() * des.height() / 10);
      for (int bands : {2, 3, 7, 1000}) {
        RenderOptions banded = base;
        banded.splat_bands = bands;
        const Frame f = Warp(des, src, lights, MaterialTable{}, banded);
        SCOPED_TRACE(::testing::Message()
                     << des.width() << "x" << des.height() << ", " << bands << " bands, quads "
                     << base.quad_splats << ", cull " << base.cull_back_faces);
        EXPECT_EQ(cv::norm(f.rgb, reference.rgb, cv::NORM_INF), 0.0);
        EXPECT_EQ(cv::norm(f.valid, reference.valid, cv::NORM_INF), 0.0);
        EXPECT_EQ(cv::norm(f.source_reference, reference.source_reference, cv::NORM_INF), 0.0);
        EXPECT_EQ(cv::norm(f.source_pixel, reference.source_pixel, cv::NORM_INF), 0.0);
        // Depth: +inf at holes on both sides, so compare the finite ones.
        cv::Mat1b same = (f.depth == reference.depth);
        EXPECT_EQ(cv::countNonZero(same), des.width() * des.height());
      }
    }
  }
}

// SplatBands: bands from 0 to the height, adjacent, each receiving about an equal share of the
// warped pixels (counted here from the projection of every foreground pixel's true point), with
// the cost estimate its header states; covered pixels are not counted when skipped.
TEST(WarpTest, SplatBandsShareTheWarpedPixels) {
  const auto scene = TwoPlanes();
  const Camera ref_cam = MakeCamera(96, 96, 60, {-0.8, 0.2, 3.0}, {0, 0, 0});
  const ReferenceImage ref = RenderRects(scene, ref_cam);
  const ViewSource src = SourceOf(ref);
  // The plane sits in the upper part of this view: equal bands would not be balanced.
  const Camera des = MakeCamera(64, 120, 60, {0.2, -1.2, 2.6}, {0, 0.9, 0});
  std::vector<int64_t> per_row(static_cast<size_t>(des.height()), 0);
  int64_t total = 0;
  for (int v = 0; v < ref.height(); ++v) {
    for (int u = 0; u < ref.width(); ++u) {
      if (!ref.IsForeground(u, v)) continue;
      const Eigen::Vector3d X = ref_cam.Backproject(u, v, ref.disparity(v, u));
      const Eigen::Vector3d x = des.Project(X);  // (u, v, z)
      const double row = x.y();
      if (x.z() > 0 && row > -0.5 && row < des.height() - 0.5) {
        ++per_row[static_cast<size_t>(std::lround(row))];
        ++total;
      }
    }
  }
  ASSERT_GT(total, 2000);
  for (int n : {1, 2, 4, 8}) {
    const std::vector<SplatBand> b = SplatBands(des, src, false, n);
    ASSERT_EQ(static_cast<int>(b.size()), n);
    EXPECT_EQ(b.front().row_begin, 0);
    EXPECT_EQ(b.back().row_end, des.height());
    for (size_t k = 0; k < b.size(); ++k) {
      ASSERT_LT(b[k].row_begin, b[k].row_end);
      if (k > 0) {
        ASSERT_EQ(b[k].row_begin, b[k - 1].row_end);
      }
      int64_t in_band = 0;
      for (int r = b[k].row_begin; r < b[k].row_end; ++r)
        in_band += per_row[static_cast<size_t>(r)];
      // A sixteenth of the pixels estimates the split: within 30 % of the equal share.
      EXPECT_NEAR(static_cast<double>(in_band), static_cast<double>(total) / n, 0.3 * total / n)
          << n << " bands, band " << k;
      // The cost estimate: the band's splatted pixels plus kSplatWarpCost per foreground pixel
      // of the reference (every band warps them all), within 30 %.
      const double expected =
          static_cast<double>(in_band) + kSplatWarpCost * cv::countNonZero(ref.disparity > 0);
      EXPECT_NEAR(b[k].work, expected, 0.3 * expected) << n << " bands, band " << k;
    }
  }
  // Covered pixels are not splatted: the left half covered moves the split to the right half's
  // share and lowers the cost.
  std::vector<uint8_t> left_covered(static_cast<size_t>(ref.width()) * ref.height(), 0);
  for (int v = 0; v < ref.height(); ++v)
    for (int u = 0; u < ref.width() / 2; ++u)
      left_covered[static_cast<size_t>(v) * ref.width() + u] = 1;
  ViewSource half = src;
  half.covered_quads = left_covered;
  const std::vector<SplatBand> all = SplatBands(des, src, false, 1);
  const std::vector<SplatBand> skipped = SplatBands(des, half, true, 1);
  const std::vector<SplatBand> not_skipped = SplatBands(des, half, false, 1);
  EXPECT_LT(skipped[0].work, 0.8 * all[0].work);
  EXPECT_EQ(not_skipped[0].work, all[0].work);
  // More bands than rows: one row each at most; nothing lands: equal bands.
  EXPECT_EQ(SplatBands(MakeCamera(8, 5, 60, {0, 0, 3}, {0, 0, 0}), src, false, 100).size(), 5u);
  const std::vector<SplatBand> away =
      SplatBands(MakeCamera(40, 40, 60, {0, 0, 3}, {0, 0, 6}), src, false, 4);
  ASSERT_EQ(away.size(), 4u);
  for (size_t k = 0; k < 4; ++k) {
    EXPECT_EQ(away[k].row_begin, 10 * static_cast<int>(k));
    EXPECT_EQ(away[k].row_end, 10 * static_cast<int>(k) + 10);
  }
}

// No source at all (a scene without references): a background frame (the automatic banding
// divides by the source count only when there is one; the sanitizer build checks it).
TEST(WarpTest, NoSourcesGiveABackgroundFrame) {
  const Camera cam = MakeCamera(24, 16, 50, {0, 0, 3}, {0, 0, 0});
  RenderOptions opt;
  opt.background = Eigen::Vector3f(0.25f, 0.5f, 0.75f);
  const Frame f = Warp(cam, {}, {}, MaterialTable{}, opt);
  ASSERT_EQ(f.rgb.rows, 16);
  EXPECT_EQ(cv::countNonZero(f.valid), 0);
  EXPECT_EQ(cv::norm(f.rgb, cv::Mat3f(16, 24, cv::Vec3f(0.25f, 0.5f, 0.75f)), cv::NORM_INF), 0.0);
}

TEST(WarpTest, InvalidSourcesAreErrors) {
  const Camera cam = MakeCamera(16, 16, 50, {0, 0, 3}, {0, 0, 0});
  ReferenceImage ref = RenderRects(TwoPlanes(), cam);
  ViewSource s = SourceOf(ref);
  cv::Mat1f small(8, 8, 1.0f);
  s.visibility = {&small};
  std::vector<Light> lights = {PointLight({0, 0, 3}, 1.0f)};
  auto f = RenderForwardWarp(cam, std::span(&s, 1), lights, MaterialTable{}, {});
  ASSERT_FALSE(f.ok());
  EXPECT_EQ(f.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(f.status().message().find("visibility plane of light 0"), std::string::npos);
  ViewSource none;
  EXPECT_FALSE(RenderForwardWarp(cam, std::span(&none, 1), {}, MaterialTable{}, {}).ok());
}

}  // namespace
}  // namespace relight
