// Pass 1 of the forward warp (core/splat.h): the occlusion-compatible order of reference pixels.
#include "core/splat.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "tests/core/views_test_scenes.h"

namespace relight {
namespace {

using testing_views::MakeCamera;

// Every pixel once, whatever the epipole.
TEST(SplatTest, OcclusionCompatibleOrderVisitsEveryPixelOnce) {
  const Camera ref = MakeCamera(20, 15, 60, {0, 0, 3}, {0, 0, 0});
  const std::vector<Camera> desired = {
      MakeCamera(20, 15, 60, {0.3, 0.2, 2.0}, {0, 0, 0}),  // epipole inside, e3 > 0
      MakeCamera(20, 15, 60, {0.3, 0.2, 4.0}, {0, 0, 0}),  // e3 < 0
      MakeCamera(20, 15, 60, {5.0, 0.0, 3.0}, {0, 0, 0}),  // e3 = 0, at infinity
      MakeCamera(20, 15, 60, {0.0, 9.0, 2.5}, {0, 0, 0}),  // outside the image
      MakeCamera(20, 15, 40, {0.0, 0.0, 3.0}, {1, 0, 0}),  // coincident centre
  };
  for (const Camera& d : desired) {
    std::vector<int> count(20 * 15, 0);
    for (const WarpSheet& s : OcclusionCompatibleOrder(ref, d)) {
      for (int v = s.row_begin; v != s.row_end; v += s.row_step) {
        for (int u = s.col_begin; u != s.col_end; u += s.col_step) {
          ASSERT_TRUE(u >= 0 && u < 20 && v >= 0 && v < 15);
          ++count[v * 20 + u];
        }
      }
    }
    for (int c : count) ASSERT_EQ(c, 1);
  }
}

// McMillan's order: two pixels on one side of the epipole (same quadrant), where q is at least
// as close to the epipole as p on both axes (closer on one), are visited p before q when e3 > 0
// (toward the epipole) and q before p when e3 < 0. Pixels on an epipolar line are such pairs.
TEST(SplatTest, OrderIsOcclusionCompatible) {
  const int w = 20, h = 15;
  const Camera ref = MakeCamera(w, h, 60, {0, 0, 3}, {0, 0, 0});
  for (const Eigen::Vector3d& eye :
       {Eigen::Vector3d(0.3, 0.2, 2.0), Eigen::Vector3d(-0.4, 0.1, 4.5),
        Eigen::Vector3d(0.2, -0.3, 1.0)}) {
    const Camera des = MakeCamera(w, h, 60, eye, {0, 0, 0});
    const Eigen::Vector3d e = ref.P_inverse() * (des.center() - ref.center());
    const double ex = e.x() / e.z(), ey = e.y() / e.z();
    ASSERT_TRUE(ex > 0 && ex < w - 1 && ey > 0 && ey < h - 1) << "epipole inside for this test";
    std::vector<int> order(w * h, -1);
    int index = 0;
    for (const WarpSheet& s : OcclusionCompatibleOrder(ref, des)) {
      for (int v = s.row_begin; v != s.row_end; v += s.row_step) {
        for (int u = s.col_begin; u != s.col_end; u += s.col_step) order[v * w + u] = index++;
      }
    }
    int pairs = 0;
    for (int p = 0; p < w * h; ++p) {
      for (int q = 0; q < w * h; ++q) {
        const double pu = p % w - ex, pv = p / w - ey, qu = q % w - ex, qv = q / w - ey;
        if ((pu < 0) != (qu < 0) || (pv < 0) != (qv < 0)) continue;  // other quadrant
        const bool closer = std::abs(qu) <= std::abs(pu) && std::abs(qv) <= std::abs(pv) &&
                            (std::abs(qu) < std::abs(pu) || std::abs(qv) < std::abs(pv));
        if (!closer) continue;
        ++pairs;
        if (e.z() > 0) {
          ASSERT_GT(order[q], order[p]) << p << " " << q;
        } else {
          ASSERT_LT(order[q], order[p]) << p << " " << q;
        }
      }
    }
    EXPECT_GT(pairs, 1000);
  }
}

// McMillan's claim on true geometry: of two points on one desired ray (both in front of the
// reference, on different reference pixels), the one nearer the desired centre is visited later,
// so it wins the splat. Pixels on the epipole's row or column are left out: there the rounding to
// a pixel may cross the line between two sheets.
TEST(SplatTest, PointsOnADesiredRayAreVisitedFarToNear) {
  const int w = 64, h = 48;
  const Camera ref = MakeCamera(w, h, 60, {0, 0, 3}, {0, 0, 0});
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (const Eigen::Vector3d& eye :
       {Eigen::Vector3d(0.3, 0.2, 2.0), Eigen::Vector3d(-0.4, 0.1, 4.5),
        Eigen::Vector3d(2.5, -0.4, 3.0), Eigen::Vector3d(0.2, -0.3, 1.0)}) {
    SCOPED_TRACE(eye.transpose());
    const Camera des = MakeCamera(w, h, 60, eye, {0.1, 0, 0});
    std::vector<int> order(w * h, -1);
    int index = 0;
    for (const WarpSheet& s : OcclusionCompatibleOrder(ref, des)) {
      for (int v = s.row_begin; v != s.row_end; v += s.row_step) {
        for (int u = s.col_begin; u != s.col_end; u += s.col_step) order[v * w + u] = index++;
      }
    }
    const Eigen::Vector3d e = ref.P_inverse() * (des.center() - ref.center());
    const bool finite_epipole = std::abs(e.z()) > 1e-9 * e.norm();
    const double ex = finite_epipole ? e.x() / e.z() : 1e9,
                 ey = finite_epipole ? e.y() / e.z() : 1e9;
    // The reference pixel of X, or -1 when X is behind the reference, outside it, or on the
    // epipole's row or column (within a pixel).
    auto pixel_of = [&](const Eigen::Vector3d& X) {
      const Eigen::Vector3d p = ref.Project(X);
      if (!(p.z() > 0)) return -1;
      const long u = std::lround(p.x()), v = std::lround(p.y());
      if (u < 0 || u >= w || v < 0 || v >= h) return -1;
      if (std::abs(u - ex) < 1.0 || std::abs(v - ey) < 1.0) return -1;
      return static_cast<int>(v * w + u);
    };
    int pairs = 0;
    for (int trial = 0; trial < 20000; ++trial) {
      const Eigen::Vector3d ray = des.Ray(unit(rng) * (w - 1), unit(rng) * (h - 1));
      const double t_near = 0.5 + 4.0 * unit(rng), t_far = t_near * (1.05 + 2.0 * unit(rng));
      const int p_near = pixel_of(des.center() + t_near * ray);
      const int p_far = pixel_of(des.center() + t_far * ray);
      if (p_near < 0 || p_far < 0 || p_near == p_far) continue;
      ++pairs;
      ASSERT_GT(order[p_near], order[p_far])
          << "near pixel " << p_near << " visited before far pixel " << p_far;
    }
    EXPECT_GT(pairs, 1000);
  }
}

}  // namespace
}  // namespace relight
