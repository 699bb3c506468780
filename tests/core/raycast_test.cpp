// Ray-cast view mode: analytic plane depth and coverage, identity, occlusion between references,
// extreme cameras, the cache, and input errors.
#include "core/raycast.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/raycast_gather.h"  // kRayCastQualityExponent
#include "core/shade.h"
#include "core/shading_cache.h"
#include "tests/core/views_test_scenes.h"

namespace relight {
namespace {

using testing_views::AllFinite;
using testing_views::HitScene;
using testing_views::MakeCamera;
using testing_views::MeshOf;
using testing_views::Rect;
using testing_views::RenderRects;

struct Fixture {
  std::vector<ReferenceImage> refs;
  std::vector<ComponentMesh> meshes;
  std::vector<ViewSource> sources;
  std::shared_ptr<const SceneBvh> bvh;
};

// References of `scene` from `cams`, their meshes and the BVH (mesh i = source i).
std::unique_ptr<Fixture> Build(const std::vector<Rect>& scene, const std::vector<Camera>& cams) {
  auto f = std::make_unique<Fixture>();
  for (const Camera& c : cams) f->refs.push_back(RenderRects(scene, c));
  for (const ReferenceImage& r : f->refs) f->meshes.push_back(MeshOf(r));
  std::vector<const ComponentMesh*> ptrs;
  for (size_t i = 0; i < f->refs.size(); ++i) {
    ViewSource s;
    s.ref = &f->refs[i];
    s.mesh = &f->meshes[i];
    f->sources.push_back(s);
    ptrs.push_back(&f->meshes[i]);
  }
  auto bvh = SceneBvh::Build(EmbreeDevice::Default(), ptrs);
  EXPECT_TRUE(bvh.ok()) << bvh.status();
  f->bvh = *bvh;
  return f;
}

std::vector<Rect> TwoPlanes() {
  return {Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 2.0, 2.0, {0.8f, 0.6f, 0.4f}},
          Rect{{0.2, 0.1, 0.6}, {1, 0, 0}, {0, 1, 0}, 0.5, 0.4, {0.3f, 0.7f, 0.9f}}};
}

Light PointLight(const Eigen::Vector3d& p, float intensity) {
  Light l;
  l.position = p;
  l.intensity = Eigen::Vector3f::Constant(intensity);
  return l;
}

TEST(RaycastTest, PlaneDepthExactAndNoCracks) {
  const std::vector<Rect> plane = {Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 1.0, 1.0, {1, 1, 1}}};
  const Camera ref_cam = MakeCamera(64, 64, 60, {0.0, 0.0, 3.0}, {0, 0, 0});
  const Camera des = MakeCamera(80, 80, 40, {0.6, 0.3, 2.0}, {0.1, 0.0, 0});  // magnified
  auto fx = Build(plane, {ref_cam});
  auto f = RenderRayCast(des, *fx->bvh, fx->sources, {}, MaterialTable{}, {});
  ASSERT_TRUE(f.ok()) << f.status();
  int interior = 0;
  for (int v = 0; v < 80; ++v) {
    for (int u = 0; u < 80; ++u) {
      const auto hit = HitScene(plane, des.center(), des.Ray(u, v));
      bool inside = false;
      if (hit) {
        const Eigen::Vector3d p = ref_cam.Project(des.center() + hit->second * des.Ray(u, v));
        inside = p.x() > 0.5 && p.x() < 62.5 && p.y() > 0.5 && p.y() < 62.5;
      }
      if (inside) {
        ++interior;
        ASSERT_EQ(f->valid(v, u), 255) << u << "," << v;
      }
      if (f->valid(v, u)) {
        ASSERT_TRUE(hit);
        // The mesh of a plane is the plane: depth to float precision of the vertices.
        EXPECT_NEAR(f->depth(v, u), hit->second, 1e-4 * hit->second) << u << "," << v;
      }
    }
  }
  EXPECT_GT(interior, 3000);
  EXPECT_TRUE(AllFinite(f->rgb));
}

// A small plane off-centre in a wide view: most tiles lie outside the projection of the BVH's
// bounds and are not traced. Every pixel whose ray meets the plane between four foreground pixel
// centres of the reference (inside its mesh) must still be covered, at the plane's depth, and
// nothing off the plane.
TEST(RaycastTest, TilesOutsideTheBoundsLoseNoHit) {
  const std::vector<Rect> plane = {Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 0.4, 0.3, {1, 1, 1}}};
  const Camera ref_cam = MakeCamera(64, 64, 30, {0.0, 0.0, 3.0}, {0, 0, 0});
  auto fx = Build(plane, {ref_cam});
  for (const Camera& des : {MakeCamera(128, 128, 60, {1.5, 1.0, 3.5}, {-0.9, -0.7, 0}),
                            MakeCamera(128, 96, 80, {-1.2, 0.4, 2.5}, {0.9, 0.5, 0})}) {
    auto f = RenderRayCast(des, *fx->bvh, fx->sources, {}, MaterialTable{}, {});
    ASSERT_TRUE(f.ok()) << f.status();
    int interior = 0;
    for (int v = 0; v < des.height(); ++v) {
      for (int u = 0; u < des.width(); ++u) {
        const auto hit = HitScene(plane, des.center(), des.Ray(u, v));
        bool inside = false;
        if (hit) {
          const Eigen::Vector3d p = ref_cam.Project(des.center() + hit->second * des.Ray(u, v));
          const int u0 = static_cast<int>(std::floor(p.x())),
                    v0 = static_cast<int>(std::floor(p.y()));
          inside = u0 >= 0 && v0 >= 0 && u0 + 1 < 64 && v0 + 1 < 64;
          for (int c = 0; c < 4 && inside; ++c) {
            inside = fx->refs[0].disparity(v0 + c / 2, u0 + c % 2) > 0;
          }
        }
        if (inside) {
          ++interior;
          ASSERT_EQ(f->valid(v, u), 255) << u << "," << v;
        }
        if (f->valid(v, u)) {
          ASSERT_TRUE(hit) << u << "," << v;
          EXPECT_NEAR(f->depth(v, u), hit->second, 1e-4 * hit->second) << u << "," << v;
        }
      }
    }
    // The plane covers a small part of the frame (most tiles culled), but enough to count.
    EXPECT_GT(interior, 200);
    EXPECT_LT(interior, des.width() * des.height() / 4);
  }
}

TEST(RaycastTest, ReferenceCameraReproducesReference) {
  const Camera cam = MakeCamera(64, 48, 55, {0.3, 0.2, 3.0}, {0, 0, 0});
  auto fx = Build(TwoPlanes(), {cam});
  auto f = RenderRayCast(cam, *fx->bvh, fx->sources, {}, MaterialTable{}, {});
  ASSERT_TRUE(f.ok()) << f.status();
  const ReferenceImage& ref = fx->refs[0];
  int checked = 0;
  for (int v = 0; v < 48; ++v) {
    for (int u = 0; u < 64; ++u) {
      if (!f->valid(v, u)) continue;
      // The ray of a pixel centre hits its own vertex: barycentric weight 1 up to float error.
      EXPECT_EQ(f->source_pixel(v, u), v * 64 + u);
      for (int c = 0; c < 3; ++c) EXPECT_NEAR(f->rgb(v, u)[c], ref.colour(v, u)[c], 1e-3f);
      ++checked;
    }
  }
  EXPECT_GT(checked, 2000);
}

// A second reference from the same centre (turned, as a panorama rig's) sees every point with the
// same quality as the desired one; the reference whose camera is the desired one is still used
// alone there, in either order of the sources (they used to blend half and half).
TEST(RaycastTest, ReferenceCameraReproducesReferenceBesideACoCentredOne) {
  const Camera c0 = MakeCamera(64, 48, 55, {0.3, 0.2, 3.0}, {0, 0, 0});
  const Camera c1 = MakeCamera(64, 48, 55, {0.3, 0.2, 3.0}, {0.25, 0.1, 0});  // the same eye
  for (const bool swapped : {false, true}) {
    auto fx = swapped ? Build(TwoPlanes(), {c1, c0}) : Build(TwoPlanes(), {c0, c1});
    const int want = swapped ? 0 : 1;
    auto f = RenderRayCast(c1, *fx->bvh, fx->sources, {}, MaterialTable{}, {});
    ASSERT_TRUE(f.ok()) << f.status();
    const ReferenceImage& ref = fx->refs[want];
    int checked = 0;
    for (int v = 0; v < 48; ++v) {
      for (int u = 0; u < 64; ++u) {
        if (!f->valid(v, u)) continue;
        EXPECT_EQ(f->source_reference(v, u), want) << u << "," << v << " swapped " << swapped;
        EXPECT_EQ(f->source_pixel(v, u), v * 64 + u);
        for (int c = 0; c < 3; ++c) EXPECT_NEAR(f->rgb(v, u)[c], ref.colour(v, u)[c], 1e-3f);
        ++checked;
      }
    }
    EXPECT_GT(checked, 2000);
  }
}

// Every reference pixel, border pixels included (their centres lie on the mesh's outer edge, so
// primary rays may miss them), is covered when the desired camera is the reference camera.
TEST(RaycastTest, ReferenceCameraCoversEveryForegroundPixel) {
  const Camera cam = MakeCamera(96, 96, 55, {0.3, 0.2, 3.0}, {0, 0, 0});
  auto fx = Build(TwoPlanes(), {cam});
  auto f = RenderRayCast(cam, *fx->bvh, fx->sources, {}, MaterialTable{}, {});
  ASSERT_TRUE(f.ok()) << f.status();
  const ReferenceImage& ref = fx->refs[0];
  int fg = 0, covered = 0, over = 0;
  for (int v = 0; v < 96; ++v) {
    for (int u = 0; u < 96; ++u) {
      if (ref.IsForeground(u, v)) {
        ++fg;
        if (f->valid(v, u)) {
          ++covered;
          // Depth of the pixel's own surface (relative 1e-4: float vertices).
          const float z = 1.0f / ref.disparity(v, u);
          EXPECT_NEAR(f->depth(v, u), z, 1e-4f * z) << u << "," << v;
          for (int c = 0; c < 3; ++c) EXPECT_NEAR(f->rgb(v, u)[c], ref.colour(v, u)[c], 1e-3f);
        }
      } else if (f->valid(v, u)) {
        ++over;
      }
    }
  }
  ASSERT_GT(fg, 5000);
  for (int v = 0; v < 96 && covered < fg; ++v) {
    for (int u = 0; u < 96; ++u) {
      if (ref.IsForeground(u, v) && !f->valid(v, u)) ADD_FAILURE() << "missed " << u << "," << v;
    }
  }
  EXPECT_EQ(covered, fg);  // >= 99.5 % is the target; the square splats give all of them here
  EXPECT_EQ(over, 0);
}

// Two references of one plane, one frontal, one at 70 degrees; their meshes coincide, so which
// one the closest hit picks is arbitrary. The visibility planes disagree on purpose (frontal: lit,
// oblique: shadowed): every pixel must show the quality-weighted blend of raycast.h,
// w_j = (q_j / q_max)^kRayCastQualityExponent with q_j = f cos(theta_j) / r_j, computed here from
// the analytic plane.
TEST(RaycastTest, CoincidentReferencesBlendByQuality) {
  // Checker period 10: its only lines inside the rectangle are x = 0 and y = 0.
  const std::vector<Rect> plane = {
      Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 1.5, 1.5, {0.8f, 0.8f, 0.8f}, 10.0}};
  const double s70 = std::sin(70.0 * M_PI / 180.0), c70 = std::cos(70.0 * M_PI / 180.0);
  const Camera frontal = MakeCamera(96, 96, 60, {0.0, 0.0, 3.0}, {0, 0, 0});
  const Camera oblique = MakeCamera(96, 96, 60, {3.0 * s70, 0.0, 3.0 * c70}, {0, 0, 0});
  const Camera des = MakeCamera(64, 64, 40, {1.2, 0.1, 2.6}, {0, 0, 0});
  auto fx = Build(plane, {frontal, oblique});
  const cv::Mat1f lit(96, 96, 1.0f), dark(96, 96, 0.0f);
  fx->sources[0].visibility = {&lit};
  fx->sources[1].visibility = {&dark};
  const std::vector<Light> lights = {PointLight({0.3, -0.2, 2.0}, 6.0f)};
  RenderOptions opt;
  opt.use_shading_cache = false;
  auto f = RenderRayCast(des, *fx->bvh, fx->sources, lights, MaterialTable{}, opt);
  ASSERT_TRUE(f.ok()) << f.status();
  const Eigen::Vector3d n(0, 0, 1);
  int checked = 0;
  for (int v = 0; v < 64; ++v) {
    for (int u = 0; u < 64; ++u) {
      const auto hit = HitScene(plane, des.center(), des.Ray(u, v));
      if (!hit || !f->valid(v, u)) continue;
      const Eigen::Vector3d X = des.center() + hit->second * des.Ray(u, v);
      // Away from the albedo checker's lines (bilinear sampling blurs them) and the border.
      if (std::abs(X.x()) < 0.1 || std::abs(X.y()) < 0.1 || std::abs(X.x()) > 1.3 ||
          std::abs(X.y()) > 1.3) {
        continue;
      }
      // Seen by both references (inside both images with a pixel of margin)?
      bool both = true;
      for (const Camera* c : {&frontal, &oblique}) {
        const Eigen::Vector3d p = c->Project(X);
        both &= p.x() > 1 && p.x() < 94 && p.y() > 1 && p.y() < 94;
      }
      if (!both) continue;
      auto q = [&](const Camera& c) {
        const Eigen::Vector3d b = c.center() - X;
        return c.focal_pixels() * n.dot(b) / b.squaredNorm();
      };
      const double qf = q(frontal), qo = q(oblique), qmax = std::max(qf, qo);
      const double wf = std::pow(qf / qmax, kRayCastQualityExponent);
      const double wo = std::pow(qo / qmax, kRayCastQualityExponent);
      const float vis = static_cast<float>(wf / (wf + wo));  // lit 1, dark 0
      SurfacePoint p;
      p.position = X;
      p.normal = Eigen::Vector3f(0, 0, 1);
      p.albedo = testing_views::AlbedoAt(plane[0], X);
      const Eigen::Vector3f expect = ShadeViewIndependent(p, MaterialTable{}.default_material,
                                                          lights, std::vector<float>{vis});
      // Tolerance: float vertices and bilinear weights, 1e-3 relative.
      for (int c = 0; c < 3; ++c) {
        EXPECT_NEAR(f->rgb(v, u)[c], expect[c], 1e-3f * expect[c] + 1e-5f) << u << "," << v;
      }
      ++checked;
    }
  }
  EXPECT_GT(checked, 500);
}

// Calls fn(u, v, X) for each valid frame pixel whose ray meets the sheet at X away from its
// border (the silhouette fallback) and from the albedo checker's lines.
template <typename Fn>
void ForEachInteriorSheetHit(const std::vector<Rect>& sheet, const Camera& des, const Frame& f,
                             Fn fn) {
  for (int v = 0; v < des.height(); ++v)
    for (int u = 0; u < des.width(); ++u) {
      const auto hit = HitScene(sheet, des.center(), des.Ray(u, v));
      if (!hit || !f.valid(v, u)) continue;
      const Eigen::Vector3d X = des.center() + hit->second * des.Ray(u, v);
      if (std::abs(X.x()) < 0.05 || std::abs(X.y()) < 0.05 || std::abs(X.x()) > 1.1 ||
          std::abs(X.y()) > 1.1)
        continue;
      fn(u, v, X);
    }
}

// A zero-thickness sheet seen from both sides: each reference's normals face its own camera, so
// the two references' data describe opposite sides (here: front lit, back in shadow). Their
// meshes coincide, so the closest hit picks either. Every pixel seen from the front side must
// show the front reference's data alone: normal +z, visibility 1 (analytic shading).
TEST(RaycastTest, SheetSeenFromBothSidesUsesTheSideFacingTheEye) {
  const std::vector<Rect> sheet = {
      Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 1.2, 1.2, {0.8f, 0.6f, 0.4f}, 10.0}};
  const Camera front = MakeCamera(80, 80, 60, {0.2, 0.1, 3.0}, {0, 0, 0});
  const Camera back = MakeCamera(80, 80, 60, {-0.3, 0.2, -3.0}, {0, 0, 0});
  auto fx = Build(sheet, {front, back});
  ASSERT_GT(fx->refs[0].normals(40, 40)[2], 0.99f);   // faces the front camera
  ASSERT_LT(fx->refs[1].normals(40, 40)[2], -0.99f);  // faces the back camera
  const cv::Mat1f lit(80, 80, 1.0f), dark(80, 80, 0.0f);
  fx->sources[0].visibility = {&lit};
  fx->sources[1].visibility = {&dark};
  const std::vector<Light> lights = {PointLight({0.4, -0.3, 2.0}, 6.0f)};
  RenderOptions opt;
  opt.use_shading_cache = false;
  for (const Eigen::Vector3d& eye :
       {Eigen::Vector3d(0.9, 0.2, 2.6), Eigen::Vector3d(-0.7, -0.5, 2.8)}) {
    const Camera des = MakeCamera(64, 64, 45, eye, {0, 0, 0});
    auto f = RenderRayCast(des, *fx->bvh, fx->sources, lights, MaterialTable{}, opt);
    ASSERT_TRUE(f.ok()) << f.status();
    int checked = 0, from_front = 0;
    ForEachInteriorSheetHit(sheet, des, *f, [&](int u, int v, const Eigen::Vector3d& X) {
      SurfacePoint p;
      p.position = X;
      p.normal = Eigen::Vector3f(0, 0, 1);
      p.albedo = testing_views::AlbedoAt(sheet[0], X);
      const Eigen::Vector3f expect = ShadeViewIndependent(p, MaterialTable{}.default_material,
                                                          lights, std::vector<float>{1.0f});
      // Tolerance: float vertices and bilinear weights, 1e-3 relative.
      for (int c = 0; c < 3; ++c)
        EXPECT_NEAR(f->rgb(v, u)[c], expect[c], 1e-3f * expect[c] + 1e-5f) << u << "," << v;
      from_front += f->source_reference(v, u) == 0 ? 1 : 0;
      ++checked;
    });
    EXPECT_GT(checked, 1500);
    EXPECT_EQ(from_front, checked);
  }
}

// An open sheet seen from behind while its only reference saw its front: the reference's normal,
// shadow and cache describe the front (lit here only by ambient: the light is behind the sheet,
// the front in shadow). The frame must shade the back side: the normal flipped to face the eye
// (as the truth's faces each viewer), visibility 1, the reference's albedo; with and without the
// cache alike.
TEST(RaycastTest, BackSideNoReferenceSawIsShadedFacingTheEye) {
  const std::vector<Rect> sheet = {
      Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 1.2, 1.2, {0.8f, 0.6f, 0.4f}, 10.0}};
  auto fx = Build(sheet, {MakeCamera(80, 80, 60, {0.2, 0.1, 3.0}, {0, 0, 0})});
  ASSERT_GT(fx->refs[0].normals(40, 40)[2], 0.99f);  // faces the (front) reference
  const cv::Mat1f dark(80, 80, 0.0f);
  fx->sources[0].visibility = {&dark};
  const std::vector<Light> lights = {PointLight({0.3, -0.2, -2.0}, 6.0f)};
  MaterialTable materials;
  materials.default_material.ambient = 0.2f;
  const cv::Mat3f cache = ComputeViewIndependentShading(fx->sources[0], lights, materials);
  fx->sources[0].view_independent = &cache;
  const Camera des = MakeCamera(64, 64, 45, {0.6, -0.4, -2.7}, {0, 0, 0});
  for (bool use_cache : {false, true}) {
    RenderOptions opt;
    opt.use_shading_cache = use_cache;
    auto f = RenderRayCast(des, *fx->bvh, fx->sources, lights, materials, opt);
    ASSERT_TRUE(f.ok()) << f.status();
    int checked = 0;
    ForEachInteriorSheetHit(sheet, des, *f, [&](int u, int v, const Eigen::Vector3d& X) {
      SurfacePoint p;
      p.position = X;
      p.normal = Eigen::Vector3f(0, 0, -1);  // the back side, facing the eye
      p.albedo = testing_views::AlbedoAt(sheet[0], X);
      const Eigen::Vector3f expect =
          ShadeViewIndependent(p, materials.default_material, lights, std::vector<float>{1.0f});
      // The front's shading here is ambient only (0.2 albedo): the back side's is far brighter.
      EXPECT_GT(expect.minCoeff(), 0.3f * p.albedo.minCoeff());
      // Tolerance: float vertices and bilinear weights, 1e-3 relative.
      for (int c = 0; c < 3; ++c)
        EXPECT_NEAR(f->rgb(v, u)[c], expect[c], 1e-3f * expect[c] + 1e-5f) << u << "," << v;
      ++checked;
    });
    EXPECT_GT(checked, 1500) << use_cache;
  }
}

// The outline of a plane's straight edge seen by three references (each mesh stops up to a
// reference pixel short of it): the silhouette fallback must cover nearly all true foreground
// pixels and put frame pixels beyond the true edge only within a pixel of it, and fewer of them
// than it covers (the references' free-space samples bound the outline; OR-ing every reference's
// half-pixel splats put almost every edge pixel beyond it).
TEST(RaycastTest, SilhouetteFallbackStaysAtTheOutline) {
  const std::vector<Rect> plane = {
      Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 0.9, 0.7, {0.6f, 0.6f, 0.6f}, 10.0}};
  const std::vector<Camera> cams = {MakeCamera(96, 96, 50, {0.3, -2.4, 2.0}, {0, 0, 0}),
                                    MakeCamera(96, 96, 50, {2.2, 0.6, 2.1}, {0, 0, 0}),
                                    MakeCamera(96, 96, 50, {-1.9, 1.2, 2.3}, {0, 0, 0})};
  auto fx = Build(plane, cams);
  for (const Camera& des : {MakeCamera(128, 128, 45, {1.5, -1.4, 2.4}, {0, 0, 0}),
                            MakeCamera(128, 128, 45, {-1.2, -0.9, 2.9}, {0.05, 0, 0})}) {
    auto f = RenderRayCast(des, *fx->bvh, fx->sources, {}, MaterialTable{}, {});
    ASSERT_TRUE(f.ok()) << f.status();
    int fg = 0, covered = 0, over = 0, far_over = 0;
    for (int v = 0; v < 128; ++v) {
      for (int u = 0; u < 128; ++u) {
        const Eigen::Vector3d r = des.Ray(u, v);
        const auto hit = HitScene(plane, des.center(), r);
        if (hit) {
          ++fg;
          covered += f->valid(v, u) ? 1 : 0;
        }
        if (!f->valid(v, u)) continue;
        // Distance of the pixel centre's ray beyond the rectangle, on the infinite plane z = 0.
        const double t = -des.center().z() / r.z();
        const Eigen::Vector3d X = des.center() + t * r;
        const double out = std::max(std::abs(X.x()) - 0.9, std::abs(X.y()) - 0.7);
        if (!hit) {
          ++over;
          // Beyond the true edge by more than one desired pixel's footprint t / f?
          if (out > t / des.focal_pixels()) ++far_over;
        }
      }
    }
    ASSERT_GT(fg, 4000);
    EXPECT_GE(covered, 0.97 * fg) << covered << " of " << fg;  // measured 97.9 and 98.2 %
    EXPECT_EQ(far_over, 0);
    // Measured: 1 and 2 pixels beyond the edge against 104 and 94 missed (the bias < 1 of
    // raycast.h); accepting every splat (the OR of the references) gives hundreds beyond.
    EXPECT_LE(over, fg - covered) << over << " over, " << fg - covered << " missed";
    RecordProperty("over", over);
    RecordProperty("missed", fg - covered);
  }
}

TEST(RaycastTest, NearestSurfaceWinsAcrossReferences) {
  const auto scene = TwoPlanes();
  const Camera a = MakeCamera(96, 96, 60, {-0.8, 0.2, 3.0}, {0, 0, 0});
  const Camera b = MakeCamera(96, 96, 60, {0.9, -0.3, 3.1}, {0, 0, 0});
  const Camera des = MakeCamera(96, 96, 60, {0.1, 0.0, 3.0}, {0, 0, 0});
  auto fx = Build(scene, {a, b});
  auto f = RenderRayCast(des, *fx->bvh, fx->sources, {}, MaterialTable{}, {});
  ASSERT_TRUE(f.ok()) << f.status();
  int truth = 0, valid = 0, wrong = 0;
  for (int v = 0; v < 96; ++v) {
    for (int u = 0; u < 96; ++u) {
      const auto hit = HitScene(scene, des.center(), des.Ray(u, v));
      if (hit) ++truth;
      if (!f->valid(v, u)) continue;
      ++valid;
      if (!hit || std::abs(f->depth(v, u) - hit->second) > 1e-3 * hit->second) ++wrong;
    }
  }
  EXPECT_LT(wrong, 0.01 * valid) << wrong << " of " << valid;  // silhouette pixels only
  EXPECT_GT(valid, 0.97 * truth);
}

// Lights at float's limit: the ray cast's diffuse + specular passes FLT_MAX; the pixel saturates
// (it used to be zeroed to black in the middle of the highlight).
TEST(RaycastTest, LightsAtFloatsLimitSaturateFinite) {
  const Camera cam = MakeCamera(32, 32, 40, {0.0, 0.0, 3.0}, {0, 0, 0});
  auto fx = Build({Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 4.0, 4.0, {1.0f, 1.0f, 1.0f}}}, {cam});
  Light sun;
  sun.kind = LightKind::kDirectional;
  sun.direction = Eigen::Vector3d(0, 0, -1);
  sun.intensity = Eigen::Vector3f::Constant(3e38f);
  std::vector<Light> lights = {sun, sun};
  MaterialTable glossy;
  glossy.default_material.diffuse = 1.0f;
  glossy.default_material.specular = {1.0f, 1.0f, 1.0f};
  auto f = RenderRayCast(cam, *fx->bvh, fx->sources, lights, glossy, {});
  ASSERT_TRUE(f.ok()) << f.status();
  // std::isfinite, not cv::checkRange: that excludes FLT_MAX itself.
  const bool finite = std::all_of(f->rgb.begin(), f->rgb.end(), [](const cv::Vec3f& p) {
    return std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]);
  });
  EXPECT_TRUE(finite);
  ASSERT_EQ(f->valid(16, 16), 255);
  for (int c = 0; c < 3; ++c) EXPECT_EQ(f->rgb(16, 16)[c], std::numeric_limits<float>::max());
}

TEST(RaycastTest, ExtremeCamerasGiveFiniteFrames) {
  auto scene = testing_views::BoxRects({0, 0, 0}, 0.5, {0.7f, 0.5f, 0.3f});
  scene.push_back(Rect{{0, -0.5, 0}, {1, 0, 0}, {0, 0, -1}, 3.0, 3.0, {0.5f, 0.5f, 0.5f}});
  auto fx = Build(scene, {MakeCamera(48, 48, 50, {2.0, 1.0, 2.5}, {0, 0, 0}),
                          MakeCamera(48, 48, 50, {-2.0, 1.2, 2.0}, {0, 0, 0})});
  std::vector<Light> lights = {PointLight({0, 3, 0}, 10.0f)};
  MaterialTable glossy;
  glossy.default_material.specular = {0.3f, 0.3f, 0.3f};
  for (const Camera& cam : {MakeCamera(48, 32, 60, {0.05, 0.0, 0.1}, {1, 0.2, 0.3}),
                            MakeCamera(48, 48, 60, {0.0, 1.5, 6.0}, {0, 0, 0}),
                            MakeCamera(48, 48, 1, {0.0, 0.5, 4.0}, {0, 0, 0}),
                            MakeCamera(48, 48, 170, {0.5, 0.8, 1.5}, {0, 0, 0}),
                            MakeCamera(48, 48, 60, {2.0, 1.0, 2.5}, {4, 2, 5})}) {
    auto f = RenderRayCast(cam, *fx->bvh, fx->sources, lights, glossy, {});
    ASSERT_TRUE(f.ok()) << f.status();
    EXPECT_TRUE(AllFinite(f->rgb));
    for (int v = 0; v < f->depth.rows; ++v) {
      for (int u = 0; u < f->depth.cols; ++u) {
        if (f->valid(v, u)) {
          ASSERT_TRUE(f->depth(v, u) > 0 && std::isfinite(f->depth(v, u)));
        }
      }
    }
  }
}

// With the cache the three corners' cached shading is interpolated; without it the interpolated
// point is shaded. On a plane lit from far away the two agree closely; the specular count is 0
// for diffuse materials.
TEST(RaycastTest, CacheCloseToFullShadingAndSpecularSkipped) {
  const auto scene = TwoPlanes();
  auto fx = Build(scene, {MakeCamera(64, 64, 60, {-0.3, 0.2, 3.0}, {0, 0, 0})});
  std::vector<Light> lights = {PointLight({1, 2, 4}, 20.0f), PointLight({-3, 1, 2}, 10.0f)};
  MaterialTable materials;
  materials.default_material.ambient = 0.2f;
  const cv::Mat3f cache = ComputeViewIndependentShading(fx->sources[0], lights, materials);
  fx->sources[0].view_independent = &cache;
  const Camera des = MakeCamera(64, 64, 60, {0.2, 0.1, 2.9}, {0, 0, 0});
  RenderOptions without;
  without.use_shading_cache = false;
  auto f1 = RenderRayCast(des, *fx->bvh, fx->sources, lights, materials, {});
  auto f2 = RenderRayCast(des, *fx->bvh, fx->sources, lights, materials, without);
  ASSERT_TRUE(f1.ok() && f2.ok());
  ASSERT_GT(cv::countNonZero(f1->valid), 2000);
  EXPECT_LT(cv::norm(f1->rgb, f2->rgb, cv::NORM_INF), 2e-3);
  EXPECT_EQ(f1->specular_pixels, 0);
  EXPECT_EQ(f2->specular_pixels, 0);
}

TEST(RaycastTest, InputErrors) {
  const Camera cam = MakeCamera(16, 16, 50, {0, 0, 3}, {0, 0, 0});
  auto fx = Build(TwoPlanes(), {cam});
  std::vector<ViewSource> two = {fx->sources[0], fx->sources[0]};
  auto f = RenderRayCast(cam, *fx->bvh, two, {}, MaterialTable{}, {});
  ASSERT_FALSE(f.ok());
  EXPECT_EQ(f.status().code(), absl::StatusCode::kInvalidArgument);
  ViewSource no_mesh = fx->sources[0];
  no_mesh.mesh = nullptr;
  f = RenderRayCast(cam, *fx->bvh, std::span(&no_mesh, 1), {}, MaterialTable{}, {});
  ASSERT_FALSE(f.ok());
  EXPECT_NE(f.status().message().find("mesh"), std::string::npos);
}

}  // namespace
}  // namespace relight
