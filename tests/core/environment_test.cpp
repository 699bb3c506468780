// Points at infinity (core/environment.h): a sky whose colour is a known function of the world
// direction, behind an analytic plane, warped by rotation only into both view modes.
#include "core/environment.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/raycast.h"
#include "core/warp.h"
#include "tests/core/views_test_scenes.h"

namespace relight {
namespace {

using testing_views::MakeCamera;
using testing_views::MeshOf;
using testing_views::Rect;
using testing_views::RenderRects;

// The sky's colour along a world direction: affine in the unit direction, so a lookup that is off
// by an angle a changes each channel by at most 0.5 a.
cv::Vec3f SkyColour(const Eigen::Vector3d& direction) {
  const Eigen::Vector3d d = direction.normalized();
  return cv::Vec3f(static_cast<float>(0.5 + 0.5 * d.x()), static_cast<float>(0.5 + 0.5 * d.y()),
                   static_cast<float>(0.5 + 0.5 * d.z()));
}

// `rects` in front of a sky: their pixels as RenderRects makes them, every other pixel a point at
// infinity (disparity 0) with the sky's colour along its ray, declared an environment.
ReferenceImage RectsBeforeSky(const std::vector<Rect>& rects, const Camera& cam) {
  ReferenceImage ref = RenderRects(rects, cam, "sky");
  ref.points_at_infinity = true;
  for (int v = 0; v < cam.height(); ++v)
    for (int u = 0; u < cam.width(); ++u)
      if (ref.disparity(v, u) == 0.0f) ref.colour(v, u) = SkyColour(cam.Ray(u, v));
  return ref;
}

// One plane in front of the sky.
ReferenceImage PlaneBeforeSky(const Camera& cam, double half_width = 0.6) {
  return RectsBeforeSky(
      {Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, half_width, 0.5, {0.8f, 0.6f, 0.4f}}}, cam);
}

// Two planes side by side with a gap of 0.1 (1.4 reference pixels at the test's distance) that
// shows the sky: a gap narrower than the closing of the hole radius.
ReferenceImage TwoPlanesBeforeSky(const Camera& cam) {
  return RectsBeforeSky({Rect{{-0.35, 0, 0}, {1, 0, 0}, {0, 1, 0}, 0.3, 0.5, {0.8f, 0.6f, 0.4f}},
                         Rect{{0.35, 0, 0}, {1, 0, 0}, {0, 1, 0}, 0.3, 0.5, {0.4f, 0.6f, 0.8f}}},
                        cam);
}

constexpr double kPi = 3.14159265358979323846;

// The half diagonal of one reference pixel, in radians at the image centre (the largest angular
// step of a nearest-pixel lookup for these fields of view), times the sky's slope 0.5, plus
// float rounding.
double SkyTolerance(const Camera& ref, double fov_deg) {
  return 0.5 * (std::sqrt(2.0) * 0.5 * fov_deg * kPi / 180.0 / ref.width()) + 1e-5;
}

// Checks every background pixel of `f` against the truth: the direction of the desired pixel,
// projected into the reference by Camera::Project (not by the homography the code uses); where
// that lands on a reference pixel with disparity 0 the frame shows the sky's colour for the
// desired direction, elsewhere the background colour. *sky: the number of sky pixels.
void ExpectSkyWhereSeen(const Frame& f, const Camera& des, const ReferenceImage& ref,
                        double tolerance, const cv::Vec3f& background, int64_t* sky) {
  *sky = 0;
  for (int v = 0; v < des.height(); ++v) {
    for (int u = 0; u < des.width(); ++u) {
      if (f.valid(v, u) != 0) continue;
      EXPECT_EQ(f.source_reference(v, u), -1);
      EXPECT_TRUE(std::isinf(f.depth(v, u)));
      const Eigen::Vector3d d = des.Ray(u, v);
      const Eigen::Vector3d p = ref.camera.Project(ref.camera.center() + d);
      bool seen = false;
      if (p.z() > 0) {
        const int pu = static_cast<int>(std::lround(p.x())),
                  pv = static_cast<int>(std::lround(p.y()));
        seen = pu >= 0 && pv >= 0 && pu < ref.width() && pv < ref.height() &&
               ref.disparity(pv, pu) == 0.0f;
      }
      const cv::Vec3f want = seen ? SkyColour(d) : background;
      for (int c = 0; c < 3; ++c) {
        ASSERT_NEAR(f.rgb(v, u)[c], want[c], seen ? tolerance : 0.0) << u << "," << v;
      }
      *sky += seen;
    }
  }
}

TEST(EnvironmentTest, HasPointsAtInfinityOnlyWithADeclaredColouredSky) {
  const Camera cam = MakeCamera(48, 40, 60, {0.2, 0.1, 3.0}, {0, 0, 0});
  ReferenceImage ref = PlaneBeforeSky(cam);
  EXPECT_TRUE(HasPointsAtInfinity(ref));
  // Undeclared, the same colours are empty background (depth holes of an RGB-D sensor).
  ref.points_at_infinity = false;
  EXPECT_FALSE(HasPointsAtInfinity(ref));
  // Declared but black (the synthetic scenes' background): nothing to show.
  const std::vector<Rect> plane = {Rect{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, 0.6, 0.5, {1, 1, 1}}};
  ReferenceImage black = RenderRects(plane, cam);
  black.points_at_infinity = true;
  EXPECT_FALSE(HasPointsAtInfinity(black));
  // One coloured point at infinity is enough.
  black.colour(0, 0) = cv::Vec3f(0, 0, 0.25f);
  EXPECT_TRUE(HasPointsAtInfinity(black));
}

TEST(EnvironmentTest, ForwardWarpShowsTheSkyByRotationOnly) {
  const double fov = 60;
  const Camera ref_cam = MakeCamera(96, 80, fov, {0.0, 0.0, 3.0}, {0, 0, 0});
  // Moved and turned, with a narrower field (magnified: a forward splat of the sky would crack).
  const Camera des = MakeCamera(120, 100, 45, {0.7, 0.4, 2.2}, {0.3, 0.2, 0});
  const ReferenceImage ref = PlaneBeforeSky(ref_cam);
  ViewSource src;
  src.ref = &ref;
  src.points_at_infinity = HasPointsAtInfinity(ref);
  ASSERT_TRUE(src.points_at_infinity);
  RenderOptions opt;
  opt.background = {0.05f, 0.1f, 0.15f};
  opt.hole_radius = 0;  // every invalid pixel is background (holes: CracksAreHoles... below)
  auto f = RenderForwardWarp(des, std::span(&src, 1), {}, MaterialTable{}, opt);
  ASSERT_TRUE(f.ok()) << f.status();
  int64_t sky = 0;
  ExpectSkyWhereSeen(*f, des, ref, SkyTolerance(ref_cam, fov), cv::Vec3f(0.05f, 0.1f, 0.15f), &sky);
  if (HasFatalFailure()) return;
  EXPECT_EQ(f->environment_pixels, sky);
  EXPECT_GT(sky, 120 * 100 / 4);
  // Surfaces are untouched: the same frame without the environment differs only in the sky.
  opt.points_at_infinity = false;
  auto plain = RenderForwardWarp(des, std::span(&src, 1), {}, MaterialTable{}, opt);
  ASSERT_TRUE(plain.ok());
  EXPECT_EQ(plain->environment_pixels, 0);
  EXPECT_EQ(cv::countNonZero(f->valid != plain->valid), 0);
  cv::Mat1b same_rgb;
  cv::compare(f->rgb.reshape(1), plain->rgb.reshape(1), same_rgb, cv::CMP_EQ);
  int64_t differing = 0;
  for (int v = 0; v < des.height(); ++v)
    for (int u = 0; u < des.width(); ++u) {
      const bool equal = same_rgb(v, 3 * u) && same_rgb(v, 3 * u + 1) && same_rgb(v, 3 * u + 2);
      if (f->valid(v, u)) {
        EXPECT_TRUE(equal) << u << "," << v;
      }
      differing += !equal;
    }
  EXPECT_GT(differing, 0);
}

TEST(EnvironmentTest, RayCastShowsTheSameSkyAndLooksBehindNothing) {
  const double fov = 60;
  const Camera ref_cam = MakeCamera(96, 80, fov, {0.0, 0.0, 3.0}, {0, 0, 0});
  const Camera des = MakeCamera(100, 90, 50, {-0.5, 0.3, 2.5}, {-0.1, 0.1, 0});
  const ReferenceImage ref = PlaneBeforeSky(ref_cam);
  const ComponentMesh mesh = MeshOf(ref);
  const std::vector<const ComponentMesh*> meshes = {&mesh};
  auto bvh = SceneBvh::Build(EmbreeDevice::Default(), meshes);
  ASSERT_TRUE(bvh.ok()) << bvh.status();
  ViewSource src;
  src.ref = &ref;
  src.mesh = &mesh;
  src.points_at_infinity = true;
  RenderOptions opt;
  opt.hole_radius = 0;
  auto f = RenderRayCast(des, **bvh, std::span(&src, 1), {}, MaterialTable{}, opt);
  ASSERT_TRUE(f.ok()) << f.status();
  int64_t sky = 0;
  ExpectSkyWhereSeen(*f, des, ref, SkyTolerance(ref_cam, fov), {0, 0, 0}, &sky);
  if (HasFatalFailure()) return;
  EXPECT_EQ(f->environment_pixels, sky);
  EXPECT_GT(sky, 100 * 90 / 4);
  // Looking away from everything the reference saw: no direction of the frame is in front of
  // the reference, so nothing is looked up into (no wrap-around through the homography's sign).
  const Camera away = MakeCamera(64, 64, 50, {0.0, 0.0, 3.0}, {0.0, 0.0, 6.0});
  auto back = RenderRayCast(away, **bvh, std::span(&src, 1), {}, MaterialTable{}, {});
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->environment_pixels, 0);
  int64_t behind = -1;
  ExpectSkyWhereSeen(*back, away, ref, 0.0, {0, 0, 0}, &behind);
  EXPECT_EQ(behind, 0);
}

TEST(EnvironmentTest, FirstSourceThatSeesTheDirectionWins) {
  // Two references of the same sky from different centres: directions both see take the first
  // source's colour; where the first source's plane hides the sky, the second one's shows.
  const Camera a = MakeCamera(64, 64, 70, {0.0, 0.0, 3.0}, {0, 0, 0});
  const Camera b = MakeCamera(64, 64, 70, {1.5, 0.0, 2.6}, {0, 0, 0});
  ReferenceImage ra = PlaneBeforeSky(a), rb = PlaneBeforeSky(b);
  // Tint the second reference's sky so that the winner is visible.
  for (int v = 0; v < 64; ++v)
    for (int u = 0; u < 64; ++u)
      if (rb.disparity(v, u) == 0.0f) rb.colour(v, u)[0] += 1.0f;
  std::vector<ViewSource> src(2);
  src[0].ref = &ra;
  src[1].ref = &rb;
  src[0].points_at_infinity = src[1].points_at_infinity = true;
  const Camera des = MakeCamera(64, 64, 70, {0.0, 0.0, 3.0}, {0, 0, 0});  // a's view
  RenderOptions opt;
  opt.hole_radius = 0;
  auto f = RenderForwardWarp(des, src, {}, MaterialTable{}, opt);
  ASSERT_TRUE(f.ok()) << f.status();
  int64_t from_a = 0, from_b = 0;
  for (int v = 0; v < 64; ++v)
    for (int u = 0; u < 64; ++u) {
      if (f->valid(v, u)) continue;
      if (ra.disparity(v, u) == 0.0f) {  // identity lookup into a: a's own colour, exactly
        EXPECT_EQ(f->rgb(v, u), ra.colour(v, u)) << u << "," << v;
        ++from_a;
      } else if (f->rgb(v, u)[0] > 1.0f) {
        ++from_b;
      }
    }
  EXPECT_GT(from_a, 64 * 64 / 3);
  // a's plane hides directions b sees past its plane's edge only if the warp left pixels there
  // without a surface: the plane is splatted by both, so b contributes nowhere here.
  EXPECT_EQ(from_b, 0);
  // From b's side the roles turn: the frame is b's view with a listed first, so directions a
  // sees take a's colour and the rest of b's field takes b's tinted sky.
  auto g = RenderForwardWarp(b, src, {}, MaterialTable{}, opt);
  ASSERT_TRUE(g.ok());
  int64_t tinted = 0, plain = 0;
  for (int v = 0; v < 64; ++v)
    for (int u = 0; u < 64; ++u) {
      if (g->valid(v, u)) continue;
      if (g->rgb(v, u)[0] > 1.0f) {
        ++tinted;
      } else if (g->rgb(v, u) != cv::Vec3f(0, 0, 0)) {
        ++plain;
      }
    }
  EXPECT_GT(plain, 0);   // directions inside a's field: a first
  EXPECT_GT(tinted, 0);  // directions only b saw
  EXPECT_EQ(g->environment_pixels, plain + tinted);
}

TEST(EnvironmentTest, CracksAreHolesNotWindowsOntoTheSky) {
  // Point splats only, magnified 2x: the planes' image is full of cracks, and the narrow gap
  // between them, where the reference saw sky, lies inside the closing of the valid mask too.
  // Such pixels are holes under every hole_fill policy: they equal the frame rendered without the
  // environment, and the sky shows only outside the closing.
  const Camera ref_cam = MakeCamera(48, 40, 60, {0.0, 0.0, 3.0}, {0, 0, 0});
  const Camera des = MakeCamera(96, 80, 60, {0.0, 0.0, 3.0}, {0, 0, 0});
  const ReferenceImage ref = TwoPlanesBeforeSky(ref_cam);
  int gap = 0;  // reference pixels of sky between the planes, in the middle row
  for (int u = 18; u < 30; ++u) gap += ref.disparity(20, u) == 0.0f;
  ASSERT_GE(gap, 1);
  ViewSource src;
  src.ref = &ref;
  src.points_at_infinity = HasPointsAtInfinity(ref);
  for (HoleFill fill : {HoleFill::kBackground, HoleFill::kNearest, HoleFill::kInpaint}) {
    RenderOptions opt;
    opt.quad_splats = false;
    opt.hole_fill = fill;
    opt.background = {0.05f, 0.1f, 0.15f};
    auto f = RenderForwardWarp(des, std::span(&src, 1), {}, MaterialTable{}, opt);
    opt.points_at_infinity = false;
    auto plain = RenderForwardWarp(des, std::span(&src, 1), {}, MaterialTable{}, opt);
    ASSERT_TRUE(f.ok() && plain.ok());
    const cv::Mat1b holes = ClosingHoles(f->valid, opt.hole_radius);
    ASSERT_FALSE(holes.empty());
    ASSERT_GT(cv::countNonZero(holes), 100) << "the view must crack";
    int64_t sky = 0;
    for (int v = 0; v < des.height(); ++v)
      for (int u = 0; u < des.width(); ++u) {
        if (f->valid(v, u)) continue;
        if (holes(v, u)) {
          if (fill == HoleFill::kInpaint) continue;  // blends toward the sky around it (header)
          ASSERT_EQ(f->rgb(v, u), plain->rgb(v, u))
              << static_cast<int>(fill) << " " << u << "," << v;
        } else if (f->rgb(v, u) != plain->rgb(v, u)) {
          ++sky;  // background pixels that show the sky (the rest keep the background colour)
        }
      }
    EXPECT_GT(sky, des.width() * des.height() / 4);
    EXPECT_EQ(f->environment_pixels, sky) << static_cast<int>(fill);
  }
}

TEST(EnvironmentTest, BlackPointsAtInfinityLetTheNextSourceShow) {
  // Masked pixels are black points at infinity: a square of them in the first source's sky lets
  // the second source's (tinted) sky show there, and the background colour where no source has
  // colour.
  const Camera cam = MakeCamera(64, 64, 60, {0.0, 0.0, 3.0}, {0, 0, 0});
  ReferenceImage a = PlaneBeforeSky(cam, 0.3), b = PlaneBeforeSky(cam, 0.3);
  for (int v = 0; v < 8; ++v)
    for (int u = 0; u < 8; ++u) {
      a.colour(v, u) = cv::Vec3f(0, 0, 0);                             // masked in a
      b.colour(v, u)[0] += 1.0f;                                       // tinted in b
      a.colour(v, u + 20) = b.colour(v, u + 20) = cv::Vec3f(0, 0, 0);  // masked in both
    }
  std::vector<ViewSource> src(2);
  src[0].ref = &a;
  src[1].ref = &b;
  src[0].points_at_infinity = HasPointsAtInfinity(a);
  src[1].points_at_infinity = HasPointsAtInfinity(b);
  RenderOptions opt;
  opt.background = {0.05f, 0.1f, 0.15f};
  auto f = RenderForwardWarp(cam, src, {}, MaterialTable{}, opt);
  ASSERT_TRUE(f.ok()) << f.status();
  for (int v = 0; v < 8; ++v)
    for (int u = 0; u < 8; ++u) {
      EXPECT_EQ(f->rgb(v, u), b.colour(v, u)) << u << "," << v;
      EXPECT_EQ(f->rgb(v, u + 20), cv::Vec3f(0.05f, 0.1f, 0.15f)) << u + 20 << "," << v;
      EXPECT_EQ(f->rgb(v + 10, u), a.colour(v + 10, u)) << u << "," << v + 10;
    }
}

}  // namespace
}  // namespace relight
