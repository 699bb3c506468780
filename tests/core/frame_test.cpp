// Frames (core/frame.h): the empty frame, and hole filling in each mode, on frames built by hand.
#include "core/frame.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "tests/core/views_test_scenes.h"

namespace relight {
namespace {

using testing_views::AllFinite;
using testing_views::MakeCamera;

TEST(FrameTest, EmptyFrameHoldsNothing) {
  const Camera cam = MakeCamera(7, 5, 50, {0, 0, 3}, {0, 0, 0});
  RenderOptions opt;
  opt.background = Eigen::Vector3f(0.25f, 0.5f, 0.75f);
  const Frame f = MakeEmptyFrame(cam, opt);
  ASSERT_EQ(f.rgb.rows, 5);
  ASSERT_EQ(f.rgb.cols, 7);
  for (int v = 0; v < 5; ++v) {
    for (int u = 0; u < 7; ++u) {
      EXPECT_EQ(f.rgb(v, u), cv::Vec3f(0.25f, 0.5f, 0.75f));
      EXPECT_EQ(f.valid(v, u), 0);
      EXPECT_TRUE(std::isinf(f.depth(v, u)) && f.depth(v, u) > 0);
      EXPECT_EQ(f.source_reference(v, u), -1);
      EXPECT_EQ(f.source_pixel(v, u), -1);
    }
  }
  EXPECT_EQ(f.camera.width(), 7);
  EXPECT_EQ(f.specular_pixels, 0);
}

TEST(FrameTest, HoleFillingModes) {
  Frame f;
  f.rgb = cv::Mat3f(40, 40, cv::Vec3f(0, 0, 0));
  f.valid = cv::Mat1b(40, 40, uchar{0});
  // A valid square 10..29 with a 2-pixel hole at (20, 20)-(21, 20); left half red, right half blue.
  for (int v = 10; v < 30; ++v) {
    for (int u = 10; u < 30; ++u) {
      f.valid(v, u) = 255;
      f.rgb(v, u) = u < 21 ? cv::Vec3f(1, 0, 0) : cv::Vec3f(0, 0, 1);
    }
  }
  f.valid(20, 20) = f.valid(20, 21) = 0;
  f.rgb(20, 20) = f.rgb(20, 21) = cv::Vec3f(0, 0, 0);
  RenderOptions opt;
  {
    Frame g = f;
    g.rgb = f.rgb.clone();
    opt.hole_fill = HoleFill::kBackground;
    FillHoles(g, opt);
    EXPECT_EQ(cv::norm(g.rgb, f.rgb, cv::NORM_INF), 0.0);
  }
  {
    Frame g = f;
    g.rgb = f.rgb.clone();
    opt.hole_fill = HoleFill::kNearest;
    FillHoles(g, opt);
    EXPECT_EQ(g.rgb(20, 20), cv::Vec3f(1, 0, 0));  // nearest valid: (19, 20) or (20, 19), red
    EXPECT_EQ(g.rgb(20, 21), cv::Vec3f(0, 0, 1));  // nearest: (22, 20), blue
    EXPECT_EQ(g.rgb(2, 2), cv::Vec3f(0, 0, 0));    // background far from the object stays
  }
  {
    Frame g = f;
    g.rgb = f.rgb.clone();
    opt.hole_fill = HoleFill::kInpaint;
    FillHoles(g, opt);
    const cv::Vec3f c = g.rgb(20, 20);
    EXPECT_GT(c[0] + c[2], 0.5f);  // filled from its neighbours
    EXPECT_LE(c[0], 1.0f + 1e-5f);
    EXPECT_EQ(g.rgb(2, 2), cv::Vec3f(0, 0, 0));
    EXPECT_TRUE(AllFinite(g.rgb));
  }
}

// Inpainting next to saturated radiance (FLT_MAX: a light at float's limit, core/shade.h): its
// weighted sums of the neighbours overflowed to +inf, which patchNaNs and the clamp at 0 kept.
TEST(FrameTest, InpaintingNextToSaturatedPixelsStaysFinite) {
  constexpr float kMax = std::numeric_limits<float>::max();
  Frame f;
  f.rgb = cv::Mat3f(40, 40, cv::Vec3f(kMax, kMax, kMax));
  f.valid = cv::Mat1b(40, 40, uchar{255});
  for (int v = 19; v < 21; ++v)  // a 2 x 2 hole, within the closing radius
    for (int u = 19; u < 21; ++u) {
      f.valid(v, u) = 0;
      f.rgb(v, u) = cv::Vec3f(0, 0, 0);
    }
  RenderOptions opt;
  opt.hole_fill = HoleFill::kInpaint;
  FillHoles(f, opt);
  int filled = 0;
  for (int v = 19; v < 21; ++v)
    for (int u = 19; u < 21; ++u) {
      for (int c = 0; c < 3; ++c) ASSERT_TRUE(std::isfinite(f.rgb(v, u)[c])) << u << "," << v;
      filled += f.rgb(v, u)[0] > 1e37f;
    }
  // Filled from the saturated neighbours, bright too (not 0 from NaN). Telea on float data is not
  // exact even on a constant field: 1.5, 0.37, 1.21, 2.87 x the neighbours' value here.
  EXPECT_EQ(filled, 4);
}

// The frame's edge is not a surface: background between a surface and the edge (narrower than
// the closing's radius) is background, while a crack running into the edge between two surfaces
// is still a hole. All four edges (the mask transposed and flipped).
TEST(FrameTest, BackgroundAtTheFrameEdgeIsNoHole) {
  const int r = RenderOptions{}.hole_radius;
  ASSERT_GE(r, 2);
  // 13 x 9: surface in columns 0..9 (a strip of 3 background columns at the right edge), with a
  // one-pixel crack in column 4 from row 0 down to row 3 (open at the top edge).
  cv::Mat1b base(9, 13, uchar{0});
  base(cv::Rect(0, 0, 10, 9)).setTo(255);
  for (int v = 0; v < 4; ++v) base(v, 4) = 0;
  for (int orientation = 0; orientation < 8; ++orientation) {
    SCOPED_TRACE(::testing::Message() << "orientation " << orientation);
    cv::Mat1b valid = base.clone(), strip(9, 13, uchar{0}), crack(9, 13, uchar{0});
    strip(cv::Rect(10, 0, 3, 9)).setTo(255);
    for (int v = 0; v < 4; ++v) crack(v, 4) = 255;
    auto orient = [&](cv::Mat1b& m) {
      if (orientation & 1) cv::flip(m, m, 1);
      if (orientation & 2) cv::flip(m, m, 0);
      if (orientation & 4) m = m.t();
    };
    orient(valid);
    orient(strip);
    orient(crack);
    const cv::Mat1b holes = ClosingHoles(valid, r);
    ASSERT_FALSE(holes.empty());
    EXPECT_EQ(cv::countNonZero(holes & strip), 0);  // the strip at the edge stays background
    EXPECT_EQ(cv::countNonZero(holes & crack), 4);  // the crack closes up to the edge
    EXPECT_EQ(cv::countNonZero(holes & ~(crack | strip)), 0);
    // Nearest filling leaves the strip in the background colour.
    Frame f;
    f.valid = valid;
    f.rgb = cv::Mat3f(valid.size(), cv::Vec3f(0, 0, 0));
    f.rgb.setTo(cv::Vec3f(1, 0, 0), valid);
    RenderOptions opt;
    opt.hole_fill = HoleFill::kNearest;
    FillHoles(f, opt);
    for (int v = 0; v < valid.rows; ++v)
      for (int u = 0; u < valid.cols; ++u)
        if (strip(v, u)) {
          EXPECT_EQ(f.rgb(v, u), cv::Vec3f(0, 0, 0)) << u << "," << v;
        } else if (crack(v, u)) {
          EXPECT_EQ(f.rgb(v, u), cv::Vec3f(1, 0, 0)) << u << "," << v;
        }
  }
}

// Radius 0 turns hole filling off, whatever the mode.
TEST(FrameTest, ZeroHoleRadiusFillsNothing) {
  Frame f;
  f.rgb = cv::Mat3f(9, 9, cv::Vec3f(0, 0, 0));
  f.valid = cv::Mat1b(9, 9, uchar{255});
  f.valid(4, 4) = 0;
  for (int v = 0; v < 9; ++v) {
    for (int u = 0; u < 9; ++u) {
      if (f.valid(v, u)) f.rgb(v, u) = cv::Vec3f(1, 1, 1);
    }
  }
  RenderOptions opt;
  opt.hole_radius = 0;
  for (HoleFill mode : {HoleFill::kNearest, HoleFill::kInpaint}) {
    opt.hole_fill = mode;
    Frame g = f;
    g.rgb = f.rgb.clone();
    FillHoles(g, opt);
    EXPECT_EQ(g.rgb(4, 4), cv::Vec3f(0, 0, 0));
  }
  opt.hole_radius = 1;
  opt.hole_fill = HoleFill::kNearest;
  FillHoles(f, opt);
  EXPECT_EQ(f.rgb(4, 4), cv::Vec3f(1, 1, 1));  // the control: radius 1 fills it
}

}  // namespace
}  // namespace relight
