// Segmentation against analytically rendered depth maps: every expected component count is
// derived from the geometry that was rendered, not from the segmenter.
#include "core/segment.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <functional>
#include <limits>
#include <random>
#include <utility>

namespace relight {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Depth z along the camera's optical axis of the first hit of the ray C + z * r (r has camera-z
// 1), or +inf for no hit.
using DepthFn =
    std::function<double(const Eigen::Vector3d& C, const Eigen::Vector3d& r, int u, int v)>;

Camera MakeCamera(int w, int h, double fov = 60.0,
                  const Eigen::Vector3d& eye = Eigen::Vector3d::Zero(),
                  const Eigen::Vector3d& target = Eigen::Vector3d(0, 0, 1)) {
  auto cam = Camera::LookAt(w, h, fov, eye, target, Eigen::Vector3d(0, -1, 0));
  EXPECT_TRUE(cam.ok()) << cam.status();
  return *cam;
}

ReferenceImage Render(const Camera& cam, const DepthFn& depth) {
  ReferenceImage ref;
  ref.name = "analytic";
  ref.camera = cam;
  ref.colour = cv::Mat3f::zeros(cam.height(), cam.width());
  ref.disparity = cv::Mat1f::zeros(cam.height(), cam.width());
  for (int v = 0; v < cam.height(); ++v)
    for (int u = 0; u < cam.width(); ++u) {
      const double z = depth(cam.center(), cam.Ray(u, v), u, v);
      ref.disparity(v, u) = static_cast<float>(Camera::DisparityFromDepth(z));
    }
  return ref;
}

// Depth of the plane n . X = c along the ray (inf when parallel or behind).
double PlaneDepth(const Eigen::Vector3d& n, double c, const Eigen::Vector3d& C,
                  const Eigen::Vector3d& r) {
  const double den = n.dot(r);
  if (den == 0.0) return kInf;
  const double z = (c - n.dot(C)) / den;
  return z > 0 ? z : kInf;
}

int CountForeground(const ReferenceImage& ref) { return cv::countNonZero(ref.disparity > 0.0f); }

// A plane through (0, 0, 3) whose normal makes `angle_deg` with the view axis, tilted about `axis`.
ReferenceImage SlantedPlane(int w, int h, double angle_deg, const Eigen::Vector3d& axis) {
  const Eigen::Vector3d n =
      Eigen::AngleAxisd(angle_deg * M_PI / 180.0, axis.normalized()) * Eigen::Vector3d(0, 0, -1);
  const double c = n.dot(Eigen::Vector3d(0, 0, 3));
  return Render(MakeCamera(w, h),
                [&](const auto& C, const auto& r, int, int) { return PlaneDepth(n, c, C, r); });
}

TEST(DisparityEdgeTest, PlaneCreaseAndJump) {
  // Linear disparity: any slope connects.
  EXPECT_TRUE(DisparityEdgeConnected(1.0, 1.5, 2.0, 2.5, true, true, 0.05));
  // Crease: slope changes from 0.1 to 0.5, the secant 0.3 lies between.
  EXPECT_TRUE(DisparityEdgeConnected(1.0, 1.1, 1.4, 1.9, true, true, 0.05));
  // Jump: flat on both sides, 20 % step.
  EXPECT_FALSE(DisparityEdgeConnected(1.0, 1.0, 1.2, 1.2, true, true, 0.05));
  // Small first difference (4 %) connects even without neighbours.
  EXPECT_TRUE(DisparityEdgeConnected(0, 1.0, 1.04, 0, false, false, 0.05));
  EXPECT_FALSE(DisparityEdgeConnected(0, 1.0, 1.06, 0, false, false, 0.05));
  // Background or NaN never connects.
  EXPECT_FALSE(DisparityEdgeConnected(1, 0.0, 1.0, 1, true, true, 0.05));
  EXPECT_FALSE(DisparityEdgeConnected(1, std::nan(""), 1.0, 1, true, true, 0.05));
  // Nor does an edge at or beside an infinite disparity (a point at the camera centre).
  EXPECT_FALSE(DisparityEdgeConnected(0, 1.0, kInf, 0, false, false, 0.05));
  EXPECT_FALSE(DisparityEdgeConnected(0, 1.0, 1.0, kInf, false, true, 0.05));
  // Scale invariance: the same relative geometry at 1e-9.
  EXPECT_TRUE(DisparityEdgeConnected(1e-9, 1.5e-9, 2e-9, 2.5e-9, true, true, 0.05));
  EXPECT_FALSE(DisparityEdgeConnected(1e-9, 1e-9, 1.2e-9, 1.2e-9, true, true, 0.05));
}

TEST(SegmentTest, SlantedPlanesAtManyAnglesAreOneComponent) {
  for (double angle : {0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 80.0, 85.0, 88.0, 89.0}) {
    for (const Eigen::Vector3d& axis : {Eigen::Vector3d(0, 1, 0), Eigen::Vector3d(1, 0, 0),
                                        Eigen::Vector3d(1, 1, 0), Eigen::Vector3d(1, -2, 0)}) {
      const ReferenceImage ref = SlantedPlane(64, 48, angle, axis);
      const Segmentation seg = Segment(ref);
      const int fg = CountForeground(ref);
      ASSERT_GT(fg, 64) << angle;
      EXPECT_EQ(seg.num_components(), 1) << "angle " << angle << " axis " << axis.transpose();
      if (seg.num_components() == 1) {
        EXPECT_EQ(seg.component_sizes[0], fg);
      }
    }
  }
}

TEST(SegmentTest, StepIsTwoComponents) {
  // Left half at z = 2, right half at z = 2.5 (25 % jump), both fronto-parallel.
  const ReferenceImage ref =
      Render(MakeCamera(40, 30), [](const auto& C, const auto& r, int u, int) {
        return PlaneDepth({0, 0, 1}, u < 20 ? 2.0 : 2.5, C, r);
      });
  const Segmentation seg = Segment(ref);
  ASSERT_EQ(seg.num_components(), 2);
  EXPECT_EQ(seg.component_sizes[0], 20 * 30);
  for (int v = 0; v < 30; ++v) {
    EXPECT_EQ(seg.connect_right(v, 19), 0);
    EXPECT_EQ(seg.labels(v, 0), 0);
    EXPECT_EQ(seg.labels(v, 39), 1);
  }
  // A step on a slanted plane (a staircase riser seen from the side) splits too.
  const Eigen::Vector3d n = Eigen::Vector3d(0.5, 0, -1).normalized();
  const ReferenceImage ref2 =
      Render(MakeCamera(40, 30), [&](const auto& C, const auto& r, int u, int) {
        return PlaneDepth(n, n.dot(Eigen::Vector3d(0, 0, u < 20 ? 2.0 : 2.6)), C, r);
      });
  EXPECT_EQ(Segment(ref2).num_components(), 2);
}

TEST(SegmentTest, JumpOnSteepPlaneSplitsAtFootprintScale) {
  // Two parallel planes 75° from the view direction (depth grows to the right by about 3.7
  // footprints per pixel); the right half is pushed back so that the true gap along the boundary
  // ray is g footprints (z / f of the near plane there): c_B = c_A (1 + g / f) gives
  // z_B - z_A = g z_A / f on every ray. The ground truth splits above 3 footprints. A tolerance
  // widened by the slope (the former sqrt(1 + 3.7^2) = 3.8 footprints per k, capped at 5 % of
  // depth = 5.5 footprints here) connected g = 4.5.
  const int w = 128, h = 16;
  const Camera cam = MakeCamera(w, h);
  const double f = cam.K()(0, 0);
  const double theta = 75.0 * M_PI / 180.0;
  const Eigen::Vector3d n(std::sin(theta), 0.0, -std::cos(theta));
  const double c_a = n.dot(Eigen::Vector3d(0, 0, 3));
  for (const double g : {1.5, 4.5}) {
    const double c_b = c_a * (1.0 + g / f);
    const ReferenceImage ref = Render(cam, [&](const auto& C, const auto& r, int u, int) {
      return PlaneDepth(n, u < w / 2 ? c_a : c_b, C, r);
    });
    ASSERT_GT(ref.disparity(0, w / 2 + 4), 0.0f);  // both sides visible at the boundary
    const Segmentation seg = Segment(ref);
    const bool split = g > 3.0;
    for (int v = 0; v < h; ++v) EXPECT_EQ(seg.connect_right(v, w / 2 - 1), split ? 0 : 1) << g;
    EXPECT_EQ(seg.num_components(), split ? 2 : 1) << g;
  }
}

TEST(SegmentTest, SmallGapPastAGrazingPlaneSplitsAtTheMiddle) {
  // A plane 75° from the view direction (depth grows about 3.7 footprints per pixel towards the
  // boundary) ends between columns w/2 - 1 and w/2; beyond it a wall facing the camera stands g
  // footprints behind the plane's depth on the ray through the boundary (u = w/2 - 1/2): z_wall =
  // z_A (1 + g / f). The excess test alone measures the gap at the most favourable boundary
  // position, the far pixel's centre, g - 3.7 / 2 = 2.6 footprints for g = 4.5, and connects; the
  // two-sided extrapolation to the middle measures g. g = 1.5 stays connected. Mirrored too (the
  // plane on the right, receding to the left).
  const int w = 64, h = 12;
  const Camera cam = MakeCamera(w, h);
  const double f = cam.K()(0, 0);
  const double theta = 75.0 * M_PI / 180.0;
  for (const int mirror : {0, 1}) {
    const double sx = mirror ? -1.0 : 1.0;
    const Eigen::Vector3d n(sx * std::sin(theta), 0.0, -std::cos(theta));
    const double c = n.dot(Eigen::Vector3d(0, 0, 3));
    const double z_b = PlaneDepth(n, c, cam.center(), cam.Ray(w / 2 - 0.5, 0.0));
    ASSERT_TRUE(std::isfinite(z_b));
    for (const double g : {1.5, 4.5}) {
      const double z_wall = z_b * (1.0 + g / f);
      const ReferenceImage ref = Render(cam, [&](const auto& C, const auto& r, int u, int) {
        const bool near = mirror ? u >= w / 2 : u < w / 2;
        return near ? PlaneDepth(n, c, C, r) : PlaneDepth({0, 0, 1}, z_wall, C, r);
      });
      // The plane recedes towards the boundary and is in front of the wall there.
      const int un = mirror ? w / 2 : w / 2 - 1, uw = mirror ? w / 2 - 1 : w / 2;
      ASSERT_GT(ref.disparity(0, un), ref.disparity(0, uw));
      ASSERT_LT(ref.disparity(0, un), ref.disparity(0, mirror ? un + 1 : un - 1));
      const Segmentation seg = Segment(ref);
      const bool split = g > 3.0;
      for (int v = 0; v < h; ++v)
        EXPECT_EQ(seg.connect_right(v, w / 2 - 1), split ? 0 : 1) << g << " mirror " << mirror;
      EXPECT_EQ(seg.num_components(), split ? 2 : 1) << g << " mirror " << mirror;
      // The excess test alone connects this configuration (the excess is below k).
      const double d0 = ref.disparity(0, w / 2 - 2), d1 = ref.disparity(0, w / 2 - 1);
      const double d2 = ref.disparity(0, w / 2), d3 = ref.disparity(0, w / 2 + 1);
      EXPECT_TRUE(DisparityEdgeConnected(d0, d1, d2, d3, true, true,
                                         MakeEdgeTolerance(SegmentationOptions{}, f)))
          << g << " mirror " << mirror;
    }
  }
}

TEST(SegmentTest, GrazingFoldOfACylinderStaysConnected) {
  // A vertical cylinder (radius 1, axis at z = 4) seen to its silhouettes: towards them the
  // surface turns to grazing and the depth slope grows without bound, but the profile is convex
  // (excess 0), so it is one component. With a wall behind it (z = 7, a 3-unit gap, hundreds of
  // footprints) the silhouettes split the cylinder from the wall on both sides.
  const Camera cam = MakeCamera(96, 24);
  const double R = 1.0, zc = 4.0;
  auto cylinder = [&](const Eigen::Vector3d& C, const Eigen::Vector3d& r) {
    // |(C + t r - (0, *, zc)) restricted to x-z| = R, nearest t > 0.
    const double ox = C.x(), oz = C.z() - zc;
    const double a = r.x() * r.x() + r.z() * r.z(), b = 2 * (ox * r.x() + oz * r.z());
    const double c = ox * ox + oz * oz - R * R, disc = b * b - 4 * a * c;
    if (!(disc >= 0) || !(a > 0)) return kInf;
    const double t = (-b - std::sqrt(disc)) / (2 * a);
    return t > 0 ? t * r.z() : kInf;
  };
  for (const bool wall : {false, true}) {
    const ReferenceImage ref = Render(cam, [&](const auto& C, const auto& r, int, int) {
      const double z = cylinder(C, r);
      return std::isinf(z) && wall ? PlaneDepth({0, 0, 1}, 7.0, C, r) : z;
    });
    const Segmentation seg = Segment(ref);
    int on_cylinder = 0, label = -2;
    bool one_label = true;
    for (int v = 0; v < ref.height(); ++v)
      for (int u = 0; u < ref.width(); ++u) {
        const double z = cylinder(cam.center(), cam.Ray(u, v));
        const bool cyl = !std::isinf(z);
        on_cylinder += cyl;
        if (!cyl) {
          if (wall) {
            EXPECT_NE(seg.labels(v, u), label) << u << "," << v;
          }
          continue;
        }
        if (label == -2) label = seg.labels(v, u);
        one_label &= seg.labels(v, u) == label;
      }
    ASSERT_GT(on_cylinder, 20 * 24) << wall;
    EXPECT_TRUE(one_label) << wall;
    EXPECT_GE(label, 0);
    if (label >= 0) {
      EXPECT_EQ(seg.component_sizes[label], on_cylinder) << wall;
    }
    EXPECT_EQ(seg.num_components(), wall ? 3 : 1);  // wall: left of, cylinder, right of it
  }
}

TEST(SegmentTest, ContourOfACurvedSurfaceSplitsFromAPlaneJustBehind) {
  // The cylinder of GrazingFoldOfACylinderStaysConnected (radius 1, axis at z = 4) in front of a
  // plane tilted 45° about the vertical that passes 6 footprints behind the cylinder's right
  // contour, measured along the contour's tangent ray: a real gap (the ground truth's jump is
  // 3 footprints). Towards a contour the cylinder's disparity slope grows; when the contour lies
  // just past a pixel centre, the last step onto the plane is smaller than the cylinder's last
  // slope, so the excess test alone takes it for a crease (the premise, checked below with
  // DisparityEdgeConnected). The contour rule (segment.cpp, ContourGapSplits) sees the near side
  // recede ever faster onto a straight far side and splits — at every sub-pixel phase of the
  // contour, scanned over one pixel by moving the cylinder sideways.
  constexpr int kW = 256, kH = 8;
  const Camera cam = MakeCamera(kW, kH);
  const double R = 1.0, zc = 4.0, gap_footprints = 6.0;
  int premise = 0;
  for (int k = 0; k < 10; ++k) {
    const double x0 = 0.0017 * k;  // 10 steps: about one pixel of the contour's image position
    auto cylinder = [&](const Eigen::Vector3d& C, const Eigen::Vector3d& r) {
      const double ox = C.x() - x0, oz = C.z() - zc;
      const double a = r.x() * r.x() + r.z() * r.z(), b = 2 * (ox * r.x() + oz * r.z());
      const double c = ox * ox + oz * oz - R * R, disc = b * b - 4 * a * c;
      if (!(disc >= 0) || !(a > 0)) return kInf;
      const double t = (-b - std::sqrt(disc)) / (2 * a);
      return t > 0 ? t * r.z() : kInf;
    };
    // The right contour point P (the tangent from the camera centre, the origin) and the plane
    // through Q, gap_footprints footprints behind P on the same ray.
    const double L = std::hypot(x0, zc), phi = std::atan2(x0, zc), alpha = std::asin(R / L);
    const double tangent = L * std::cos(alpha);
    const Eigen::Vector3d P(tangent * std::sin(phi + alpha), 0.0, tangent * std::cos(phi + alpha));
    const Eigen::Vector3d Q = P * (1.0 + gap_footprints * (P.z() / cam.focal_pixels()) / P.norm());
    const Eigen::Vector3d n = Eigen::Vector3d(1, 0, 1).normalized();
    auto plane = [&](const Eigen::Vector3d& C, const Eigen::Vector3d& r) {
      return PlaneDepth(n, n.dot(Q), C, r);
    };
    auto on_cylinder = [&](int u, int v) {
      return cylinder(cam.center(), cam.Ray(u, v)) < plane(cam.center(), cam.Ray(u, v));
    };
    const ReferenceImage ref = Render(cam, [&](const auto& C, const auto& r, int, int) {
      return std::min(cylinder(C, r), plane(C, r));
    });
    ASSERT_EQ(CountForeground(ref), kW * kH);
    const Segmentation seg = Segment(ref);
    const EdgeTolerance tol = MakeEdgeTolerance(SegmentationOptions{}, ref.camera.K()(0, 0));
    int cylinder_label = -2, mixed = 0, cylinder_pixels = 0, contour_edges = 0;
    for (int v = 0; v < kH; ++v)
      for (int u = 0; u < kW; ++u) {
        if (!on_cylinder(u, v)) continue;
        ++cylinder_pixels;
        if (cylinder_label == -2) cylinder_label = seg.labels(v, u);
        mixed += seg.labels(v, u) != cylinder_label;
        if (u + 2 < kW && u >= 1 && u > kW / 2 && !on_cylinder(u + 1, v)) {  // the right contour
          ++contour_edges;
          EXPECT_EQ(seg.connect_right(v, u), 0) << "phase " << k << " row " << v;
          const float* d = ref.disparity[v];
          premise += DisparityEdgeConnected(d[u - 1], d[u], d[u + 1], d[u + 2], true, true, tol);
        }
      }
    EXPECT_EQ(contour_edges, kH) << k;
    EXPECT_EQ(mixed, 0) << k;  // the cylinder is one component ...
    ASSERT_GE(cylinder_label, 0);
    EXPECT_EQ(seg.component_sizes[cylinder_label], cylinder_pixels) << k;  // ... with no plane
    EXPECT_EQ(seg.num_components(), 3) << k;  // the plane left of it, cylinder, plane right of it
  }
  // Some phases are the case the contour rule exists for (the excess test connects them).
  EXPECT_GE(premise, kH);
}

TEST(SegmentTest, CreasesStayConnected) {
  // Concave (floor meets wall, seen from inside: nearest of the two planes) and convex (box edge:
  // farthest of the two half-space boundaries), at several slants, including a grazing face.
  struct Case {
    Eigen::Vector3d n1, n2;
    bool convex;
  };
  const Case cases[] = {
      {{0, -1, 0}, {0, 0, -1}, false},  // floor + back wall
      {Eigen::Vector3d(1, 0, -1).normalized(), Eigen::Vector3d(-1, 0, -1).normalized(), true},
      {Eigen::Vector3d(1, 0, -1).normalized(), Eigen::Vector3d(-1, 0, -1).normalized(), false},
      {Eigen::Vector3d(3, 0, -1).normalized(), Eigen::Vector3d(-0.2, 0, -1).normalized(), true},
      // (A face so steep that it covers only two pixels is indistinguishable from a jump.)
      {Eigen::Vector3d(0, 6, -1).normalized(), Eigen::Vector3d(0, -0.3, -1).normalized(), true},
      {Eigen::Vector3d(40, 0, -1).normalized(), Eigen::Vector3d(-1, 0, -1).normalized(), false},
      // A face at 80° from the view direction meeting a frontal one, convex and concave.
      {Eigen::Vector3d(std::tan(80 * M_PI / 180), 0, -1).normalized(), {0, 0, -1}, true},
      {Eigen::Vector3d(std::tan(80 * M_PI / 180), 0, -1).normalized(), {0, 0, -1}, false},
  };
  const Eigen::Vector3d p(0.05, 0.03, 3.0);  // the crease passes through p
  for (const Case& cs : cases) {
    const ReferenceImage ref =
        Render(MakeCamera(64, 64), [&](const auto& C, const auto& r, int, int) {
          const double z1 = PlaneDepth(cs.n1, cs.n1.dot(p), C, r);
          const double z2 = PlaneDepth(cs.n2, cs.n2.dot(p), C, r);
          if (cs.convex) return std::isinf(z1) || std::isinf(z2) ? kInf : std::max(z1, z2);
          return std::min(z1, z2);
        });
    const Segmentation seg = Segment(ref);
    EXPECT_EQ(seg.num_components(), 1) << cs.n1.transpose() << " | " << cs.n2.transpose();
    if (seg.num_components() >= 1) {
      EXPECT_EQ(seg.component_sizes[0], CountForeground(ref));
    }
  }
}

TEST(SegmentTest, FaceSeenEdgeOnStaysConnected) {
  // A staircase step z = h(s), s = x cos a + y sin a (a = 2°: the riser's image runs slightly
  // slanted, so it covers one pixel across in some rows and two in others): a tread at z = 3,
  // a riser rising to z = 3.75 and a tread at z = 3.75. The riser is 0.7° from the line of sight
  // (89.3° from its normal), about 80 footprints of depth per pixel and 1.2 px across: both
  // one-sided slopes across it are secants onto the treads, so its creases and its inner step
  // look like jumps in a row. It is one continuous surface (ground truth: the graph of a
  // continuous h), so it must be one component; the narrow-face rule (segment.cpp) measures the
  // riser along its length. Without it edges beside the riser split (rows stay joined through
  // the treads, so the component count alone would not show it).
  const int w = 256, h = 32;
  const Camera cam = MakeCamera(w, h, 30.0);
  const double alpha = 2.0 * M_PI / 180.0, ca = std::cos(alpha), sa = std::sin(alpha);
  const double ray_angle = std::atan(0.2), riser_angle = ray_angle + 0.7 * M_PI / 180.0;
  const double s1 = 0.6, k = 1.0 / std::tan(riser_angle);  // riser: dz/ds = k
  const double s2 = s1 + 0.75 / k;
  const ReferenceImage ref = Render(cam, [&](const auto& C, const auto& r, int, int) {
    // Ray C + z r (r has camera-z 1); s(z) = (C.x + z r.x) ca + (C.y + z r.y) sa = s0 + z rs.
    const double s0 = C.x() * ca + C.y() * sa, rs = r.x() * ca + r.y() * sa;
    const double z_low = 3.0;  // first tread
    if (s0 + z_low * rs <= s1) return z_low;
    const double z_riser = (3.0 + k * (s0 - s1)) / (1.0 - k * rs);  // z = 3 + k (s - s1)
    if (z_riser > 0 && s0 + z_riser * rs <= s2) return z_riser;
    return 3.75;
  });
  ASSERT_EQ(CountForeground(ref), w * h);
  const Segmentation seg = Segment(ref);
  EXPECT_EQ(seg.num_components(), 1);
  int split = 0;  // every edge of the image lies on the continuous surface
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      if (u + 1 < w) split += seg.connect_right(v, u) == 0;
      if (v + 1 < h) split += seg.connect_down(v, u) == 0;
    }
  EXPECT_EQ(split, 0);
}

TEST(SegmentTest, BoxSideOnePixelAcrossStaysConnected) {
  // A box corner seen almost edge-on: the front face N (a plane tilted back so that disparity
  // varies down the columns), a side face S receding from N's edge to a back wall F parallel to
  // N, 2 units behind it. S makes 1.4° with the rays along the edge and covers about 0.75 px
  // across, so most rows hold one pixel of it. The edge is rolled by ±5° in the image: a vertical
  // edge would give S exactly N's gradient down its column (every plane through the edge line
  // has the same disparity along that line's image), and the rule needs S's own gradient to
  // differ from N's and F's by more than a footprint. Everything is one continuous surface:
  // N | S is a convex crease, S | F a concave one. Each rendering is also checked mirrored,
  // transposed and both (the rule along columns and from either side). Without the edge-on
  // face rule (segment.cpp) N | S splits where S's sample lies nearer F in disparity. The
  // counterpart without the side face (N in front of F, a plain occlusion 2 units deep) must
  // split along the whole edge, also where the boundary runs between pixels along it.
  const int size = 64;
  const Camera cam = MakeCamera(size, size);  // square: flips and transposes keep K
  const double f = cam.K()(0, 0);
  enum Surface : uint8_t { kN, kS, kF };
  for (const double roll_deg : {5.0, -5.0}) {
    const Eigen::Matrix3d roll =
        Eigen::AngleAxisd(roll_deg * M_PI / 180.0, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    const Eigen::Vector3d n = roll * Eigen::Vector3d(0, -0.5, -1).normalized();  // to the eye
    const Eigen::Vector3d ex = roll * Eigen::Vector3d::UnitX();
    const double cN = n.dot(Eigen::Vector3d(0, 0, 3)), depth_behind = 2.0;
    // S: ex . X = -eps * s(X), s(X) = cN - n . X the distance behind N (0 on N, 2 on F).
    const double eps = 0.75 * 4.0 / (f * depth_behind);
    const Eigen::Vector3d m = ex - eps * n;
    const double cS = -eps * cN;
    for (const bool side_face : {true, false}) {
      cv::Mat1b truth0(size, size);
      const ReferenceImage ref0 = Render(cam, [&](const auto& C, const auto& r, int u, int v) {
        const double zN = PlaneDepth(n, cN, C, r);
        truth0(v, u) = kN;
        if (ex.dot(C + zN * r) >= 0.0) return zN;
        if (side_face) {
          const double zS = PlaneDepth(m, cS, C, r);
          const double sS = cN - n.dot(C + zS * r);
          truth0(v, u) = kS;
          if (sS >= 0.0 && sS <= depth_behind) return zS;
        }
        truth0(v, u) = kF;
        return PlaneDepth(n, cN - depth_behind, C, r);
      });
      ASSERT_EQ(CountForeground(ref0), size * size);
      for (int orientation = 0; orientation < 4; ++orientation) {
        SCOPED_TRACE(::testing::Message() << "roll " << roll_deg << "°, orientation " << orientation
                                          << (side_face ? ", side face" : ""));
        // Fresh planes: ReferenceImage copies share cv::Mat data, and flip / transpose into a
        // shared plane of the same size would write through to ref0.
        ReferenceImage ref = ref0;
        ref.disparity = ref0.disparity.clone();
        cv::Mat1b truth = truth0.clone();
        if (orientation & 1) {  // mirrored left-right
          cv::Mat1f d;
          cv::Mat1b t;
          cv::flip(ref.disparity, d, 1);
          cv::flip(truth, t, 1);
          ref.disparity = d, truth = t;
        }
        if (orientation & 2) {  // transposed: the edge runs along rows, tested along columns
          cv::Mat1f d;
          cv::Mat1b t;
          cv::transpose(ref.disparity, d);
          cv::transpose(truth, t);
          ref.disparity = d, truth = t;
        }
        const Segmentation seg = Segment(ref);
        // Is the edge from (u, v) one step along (du, dv) connected?
        auto connected = [&](int u, int v, int du, int dv) {
          if (du < 0 || dv < 0) u += du, v += dv;
          return du != 0 ? seg.connect_right(v, u) != 0 : seg.connect_down(v, u) != 0;
        };
        auto on = [&](int u, int v, Surface s) {
          return u >= 0 && u < size && v >= 0 && v < size && truth(v, u) == s;
        };
        int one_pixel = 0, n_s_connected = 0, s_f_connected = 0, occlusion_edges = 0;
        for (int v = 3; v + 3 < size; ++v)
          for (int u = 3; u + 3 < size; ++u)
            for (const auto& [du, dv] : {std::pair{1, 0}, {-1, 0}, {0, 1}, {0, -1}}) {
              if (side_face && on(u, v, kS) && on(u + du, v + dv, kN) && on(u - du, v - dv, kF)) {
                // S one pixel across between F and N: the crease to the face it meets holds.
                ++one_pixel;
                n_s_connected += connected(u, v, du, dv);
                s_f_connected += connected(u, v, -du, -dv);
              }
              if (!side_face && on(u, v, kF) && on(u + du, v + dv, kN)) {
                ++occlusion_edges;
                EXPECT_FALSE(connected(u, v, du, dv)) << "F | N at (" << u << ", " << v << ")";
              }
            }
        if (side_face) {
          // N | S, the crease to the face S meets, holds in at least 95 % of the rows where S is
          // one pixel across (measured: 32 of 33 at +5°, 34 of 34 at -5°, in every orientation;
          // without the foot exception 31 of 33 and 33 of 34, without the rule 19 of 33 and 18
          // of 34). The row it misses is a limit of docs/preprocessing.md: S's sample within a
          // footprint of F's plane where the next row of the strip is joined to N by the excess
          // test, so no neighbour of S in its column is a verified face.
          EXPECT_GE(one_pixel, size / 3);
          EXPECT_GE(20 * n_s_connected, 19 * one_pixel) << n_s_connected << " of " << one_pixel;
          // S | F splits where S's sample lies nearer N in disparity (the mirrored rule would
          // connect occluding contours); S stays joined to F in some rows (17 of 33, 4 of 34).
          EXPECT_GT(s_f_connected, 0);
        } else {
          EXPECT_GE(occlusion_edges, size - 6);
        }
      }
    }
  }
}

TEST(SegmentTest, JumpBetweenPlanesOfEqualGradientStillSplits) {
  // Rows of a synthetic depth map: v < 12 on plane P, v = 12 on plane A, v = 13 on plane B 20
  // footprints behind A, v > 13 on plane Q. A and B have normals orthogonal to the camera's x
  // axis (like horizontal planes for a camera without roll): disparity constant along rows, so
  // the 2 x 2 blocks across the A|B boundary look like one plane across it. P and Q have other
  // gradients along rows. The A|B edges are a 20-footprint jump and must split (a narrow-face
  // rule without its "gradient along the face is not 0" check connected them).
  const int w = 64, h = 28;
  const Camera cam = MakeCamera(w, h);
  const double f = cam.K()(0, 0);
  const Eigen::Vector3d na = Eigen::Vector3d(0, -0.3, -1).normalized();
  const Eigen::Vector3d np = Eigen::Vector3d(0.4, -0.3, -1).normalized();
  const Eigen::Vector3d nq = Eigen::Vector3d(-0.4, -0.3, -1).normalized();
  const Eigen::Vector3d X12 = cam.center() + 3.0 * cam.Ray(w / 2, 12);  // A at z = 3 on row 12
  const double ca = na.dot(X12), cb = ca * (1.0 + 20.0 / f);            // B: 20 footprints back
  const ReferenceImage ref = Render(cam, [&](const auto& C, const auto& r, int, int v) {
    if (v < 12) return PlaneDepth(np, np.dot(X12 - 0.02 * Eigen::Vector3d::UnitY()), C, r);
    if (v == 12) return PlaneDepth(na, ca, C, r);
    if (v == 13) return PlaneDepth(na, cb, C, r);
    return PlaneDepth(nq, nq.dot(X12 * (1.0 + 20.0 / f)), C, r);
  });
  ASSERT_EQ(CountForeground(ref), w * h);
  const Segmentation seg = Segment(ref);
  for (int u = 2; u + 2 < w; ++u) EXPECT_EQ(seg.connect_down(12, u), 0) << u;
}

TEST(SegmentTest, ThinPolesSurvive) {
  // A wall at z = 5 and a vertical pole of width w pixels at z = 2 in front of it.
  for (int w : {1, 2, 3}) {
    const ReferenceImage ref =
        Render(MakeCamera(48, 32), [&](const auto& C, const auto& r, int u, int) {
          return PlaneDepth({0, 0, 1}, (u >= 20 && u < 20 + w) ? 2.0 : 5.0, C, r);
        });
    const Segmentation seg = Segment(ref);
    ASSERT_EQ(seg.num_components(), 3) << w;  // left wall, pole, right wall
    const int pole = seg.labels(0, 20);
    EXPECT_EQ(seg.component_sizes[pole], w * 32);
    for (int v = 0; v < 32; ++v)
      for (int u = 20; u < 20 + w; ++u) EXPECT_EQ(seg.labels(v, u), pole);
    EXPECT_NE(seg.labels(0, 19), pole);
    EXPECT_NE(seg.labels(0, 20 + w), pole);
  }
}

TEST(SegmentTest, TinyDisparitiesAreScaleInvariant) {
  // The same slanted plane and step as above, 1e9 times farther away (delta ~ 1e-9).
  const Eigen::Vector3d n = Eigen::Vector3d(0.7, 0.2, -1).normalized();
  const ReferenceImage ref =
      Render(MakeCamera(40, 30), [&](const auto& C, const auto& r, int u, int) {
        return PlaneDepth(n, n.dot(Eigen::Vector3d(0, 0, u < 20 ? 1e9 : 1.3e9)), C, r);
      });
  double max_d = 0;
  cv::minMaxLoc(ref.disparity, nullptr, &max_d);
  ASSERT_LT(max_d, 2e-9);
  const Segmentation seg = Segment(ref);
  EXPECT_EQ(seg.num_components(), 2);
}

TEST(SegmentTest, QuantisedDepthDoesNotShatterPlanes) {
  // 16-bit PNG depth at 1000 levels per metre (1 mm steps), on planes slanted up to 80°.
  for (double angle : {0.0, 40.0, 70.0, 80.0}) {
    const Eigen::Vector3d n =
        Eigen::AngleAxisd(angle * M_PI / 180.0, Eigen::Vector3d(0.3, 1, 0).normalized()) *
        Eigen::Vector3d(0, 0, -1);
    const double c = n.dot(Eigen::Vector3d(0, 0, 2.0));
    const ReferenceImage ref =
        Render(MakeCamera(128, 96), [&](const auto& C, const auto& r, int, int) {
          const double z = PlaneDepth(n, c, C, r);
          if (!(z < 65.535)) return kInf;  // beyond the 16-bit range: no depth
          const double q = std::round(z * 1000.0) / 1000.0;
          return q > 0 ? q : kInf;
        });
    const Segmentation seg = Segment(ref);
    ASSERT_GE(seg.num_components(), 1);
    EXPECT_EQ(seg.num_components(), 1) << angle;
    EXPECT_EQ(seg.component_sizes[0], CountForeground(ref)) << angle;
  }
}

TEST(SegmentTest, DepthQuantumBelowFootprintNeverSplits) {
  // A near plane at 0.4 m in a 1024-pixel-wide view: the pixel footprint (z / f ~ 0.45 mm) is
  // smaller than the 1 mm quantum, so rounding steps are several footprints of "excess". With the
  // quantum declared the plane stays whole; without it, it shatters (the term is what holds it).
  for (double angle : {0.0, 60.0, 80.0}) {
    const Eigen::Vector3d n =
        Eigen::AngleAxisd(angle * M_PI / 180.0, Eigen::Vector3d(1, 0.4, 0).normalized()) *
        Eigen::Vector3d(0, 0, -1);
    const double c = n.dot(Eigen::Vector3d(0, 0, 0.4));
    const Camera cam = MakeCamera(1024, 48);
    const ReferenceImage ref = Render(cam, [&](const auto& C, const auto& r, int, int) {
      const double z = PlaneDepth(n, c, C, r);
      if (!(z < 65.535)) return kInf;
      const double q = std::round(z * 1000.0) / 1000.0;
      return q > 0 ? q : kInf;
    });
    SegmentationOptions opt;
    opt.depth_quantum = 0.001;
    const Segmentation seg = Segment(ref, opt);
    ASSERT_GE(seg.num_components(), 1);
    EXPECT_EQ(seg.num_components(), 1) << angle;
    EXPECT_EQ(seg.component_sizes[0], CountForeground(ref)) << angle;
    if (angle == 60.0) {
      EXPECT_GT(Segment(ref).num_components(), 1) << "test does not exercise the quantum term";
    }
  }
  // A true 1 cm step there (22 footprints, 10 quanta) still splits with the quantum declared.
  const ReferenceImage step =
      Render(MakeCamera(1024, 48), [](const auto& C, const auto& r, int u, int) {
        return std::round(PlaneDepth({0, 0, 1}, u < 500 ? 0.4 : 0.41, C, r) * 1000.0) / 1000.0;
      });
  SegmentationOptions opt;
  opt.depth_quantum = 0.001;
  EXPECT_EQ(Segment(step, opt).num_components(), 2);
}

TEST(SegmentTest, FootprintThresholdSplitsSmallJumpsAtAnyResolution) {
  // Two fronto-parallel walls 2 % of depth apart (z = 3 and 3.06): 5 % relative (the paper's
  // criterion alone) connects them; the footprint term (z / f = 13.5 mm at 256 px, 3.4 mm at
  // 1024 px: a 4.4- and 17.7-footprint jump, k = 3) splits them at both resolutions.
  for (int w : {256, 1024}) {
    const ReferenceImage ref =
        Render(MakeCamera(w, 16), [&](const auto& C, const auto& r, int u, int) {
          return PlaneDepth({0, 0, 1}, u < w / 2 ? 3.0 : 3.06, C, r);
        });
    EXPECT_EQ(Segment(ref).num_components(), 2) << w;
    SegmentationOptions relative_only;
    relative_only.jump_spacings = 0.0;
    EXPECT_EQ(Segment(ref, relative_only).num_components(), 1) << w;
  }
}

TEST(SegmentTest, OnePixelAndAllBackground) {
  const ReferenceImage one =
      Render(MakeCamera(1, 1), [](const auto&, const auto&, int, int) { return 2.0; });
  const Segmentation s1 = Segment(one);
  ASSERT_EQ(s1.num_components(), 1);
  EXPECT_EQ(s1.labels(0, 0), 0);
  EXPECT_EQ(s1.component_sizes[0], 1);
  EXPECT_EQ(s1.connect_right(0, 0), 0);
  EXPECT_EQ(s1.connect_down(0, 0), 0);

  const ReferenceImage bg =
      Render(MakeCamera(17, 9), [](const auto&, const auto&, int, int) { return kInf; });
  const Segmentation s2 = Segment(bg);
  EXPECT_EQ(s2.num_components(), 0);
  EXPECT_EQ(cv::countNonZero(s2.labels >= 0), 0);
  EXPECT_EQ(cv::countNonZero(s2.connect_right), 0);
  EXPECT_EQ(cv::countNonZero(s2.connect_down), 0);
}

TEST(SegmentTest, BackgroundSplitsAndBelongsToNoComponent) {
  // Two plane patches separated by a background column: two components, background -1.
  const ReferenceImage ref =
      Render(MakeCamera(21, 10), [](const auto& C, const auto& r, int u, int) {
        return u == 10 ? kInf : PlaneDepth({0, 0, 1}, 3.0, C, r);
      });
  const Segmentation seg = Segment(ref);
  EXPECT_EQ(seg.num_components(), 2);
  for (int v = 0; v < 10; ++v) {
    EXPECT_EQ(seg.labels(v, 10), -1);
    EXPECT_EQ(seg.connect_right(v, 9), 0);
    EXPECT_EQ(seg.connect_right(v, 10), 0);
  }
}

TEST(SegmentTest, MinimumComponentSizeDropsSmallComponents) {
  // Random isolated specks at z = 1 on a wall at z = 4: dropped when below the minimum size.
  std::mt19937 rng(7);
  cv::Mat1b speck = cv::Mat1b::zeros(30, 30);
  for (int k = 0; k < 12; ++k) speck(2 + 2 * (rng() % 13), 2 + 2 * (rng() % 13)) = 1;
  const ReferenceImage ref =
      Render(MakeCamera(30, 30), [&](const auto& C, const auto& r, int u, int v) {
        return PlaneDepth({0, 0, 1}, speck(v, u) ? 1.0 : 4.0, C, r);
      });
  const int specks = cv::countNonZero(speck);
  EXPECT_EQ(Segment(ref).num_components(), 1 + specks);
  SegmentationOptions opt;
  opt.min_component_pixels = 2;
  const Segmentation seg = Segment(ref, opt);
  ASSERT_EQ(seg.num_components(), 1);
  EXPECT_EQ(seg.component_sizes[0], 900 - specks);
  for (int v = 0; v < 30; ++v)
    for (int u = 0; u < 30; ++u)
      if (speck(v, u)) {
        EXPECT_EQ(seg.labels(v, u), -1);
        EXPECT_EQ(seg.connect_right(v, u), 0);
        if (u > 0) {
          EXPECT_EQ(seg.connect_right(v, u - 1), 0);
        }
      }
}

TEST(SegmentTest, ConnectedEdgesJoinOneComponent) {
  // Invariant on a cluttered scene: a connected edge joins equal labels.
  std::mt19937 rng(3);
  cv::Mat1d zmap(40, 40);
  for (int v = 0; v < 40; ++v)
    for (int u = 0; u < 40; ++u)
      zmap(v, u) = 1.0 + ((u / 7 + v / 5) % 3) * 0.7 + 0.01 * (rng() % 3);
  const ReferenceImage ref = Render(
      MakeCamera(40, 40), [&](const auto&, const auto&, int u, int v) { return zmap(v, u); });
  const Segmentation seg = Segment(ref);
  for (int v = 0; v < 40; ++v)
    for (int u = 0; u < 40; ++u) {
      if (u + 1 < 40 && seg.connect_right(v, u)) {
        EXPECT_EQ(seg.labels(v, u), seg.labels(v, u + 1));
      }
      if (v + 1 < 40 && seg.connect_down(v, u)) {
        EXPECT_EQ(seg.labels(v, u), seg.labels(v + 1, u));
      }
    }
  int total = 0;
  for (int s : seg.component_sizes) total += s;
  EXPECT_EQ(total, 1600);
}

TEST(SegmentTest, LabelsAreTheConnectedPartitionInRasterOrder) {
  // Shapes whose arms meet only below their first row (a comb, a U, a spiral) at z = 1 before a
  // wall at z = 4: the labelling's provisional labels must merge. The labels must be the
  // partition of foreground pixels by connected edges, numbered in raster order of each
  // component's first pixel — checked against a flood fill over the same connection planes.
  const int W = 48, H = 40;
  cv::Mat1b mask = cv::Mat1b::zeros(H, W);
  for (int t = 0; t < 5; ++t) mask(cv::Rect(2 + 4 * t, 2, 2, 12)).setTo(1);  // comb's teeth
  mask(cv::Rect(2, 14, 18, 2)).setTo(1);                                     // its back
  mask(cv::Rect(24, 2, 2, 14)).setTo(1);                                     // U
  mask(cv::Rect(32, 2, 2, 14)).setTo(1);
  mask(cv::Rect(24, 16, 10, 2)).setTo(1);
  // A square spiral of one-pixel lines in rows 20-38, drawn inwards: each ring's left side stops
  // three rows short of its bottom, where the next ring's bottom row starts.
  for (int l = 4, r = 43, t = 20, b = 38, start = 4; r - l >= 4 && b - t >= 4;
       start = l, l += 3, r -= 3, t += 3, b -= 3) {
    for (int x = start; x <= r; ++x) mask(b, x) = 1;
    for (int y = t; y <= b; ++y) mask(y, r) = 1;
    for (int x = l; x <= r; ++x) mask(t, x) = 1;
    for (int y = t; y <= b - 3; ++y) mask(y, l) = 1;
  }
  const ReferenceImage ref =
      Render(MakeCamera(W, H), [&](const auto& C, const auto& r, int u, int v) {
        return PlaneDepth({0, 0, 1}, mask(v, u) ? 1.0 : 4.0, C, r);
      });
  const Segmentation seg = Segment(ref);
  cv::Mat1i flood(H, W, -1);
  std::vector<int> sizes;
  for (int v0 = 0; v0 < H; ++v0)
    for (int u0 = 0; u0 < W; ++u0) {
      if (flood(v0, u0) >= 0 || !(ref.disparity(v0, u0) > 0.0f)) continue;
      const int label = static_cast<int>(sizes.size());
      sizes.push_back(0);
      std::vector<std::pair<int, int>> stack = {{u0, v0}};
      flood(v0, u0) = label;
      while (!stack.empty()) {
        const auto [u, v] = stack.back();
        stack.pop_back();
        ++sizes[label];
        auto visit = [&](int un, int vn, bool connected) {
          if (connected && flood(vn, un) < 0) {
            flood(vn, un) = label;
            stack.push_back({un, vn});
          }
        };
        if (u + 1 < W) visit(u + 1, v, seg.connect_right(v, u) != 0);
        if (u > 0) visit(u - 1, v, seg.connect_right(v, u - 1) != 0);
        if (v + 1 < H) visit(u, v + 1, seg.connect_down(v, u) != 0);
        if (v > 0) visit(u, v - 1, seg.connect_down(v - 1, u) != 0);
      }
    }
  // Comb, U, spiral and the wall (one piece: the shapes do not enclose it), as rendered.
  EXPECT_EQ(sizes.size(), 4u);
  ASSERT_EQ(seg.component_sizes, sizes);
  int mismatches = 0;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) mismatches += seg.labels(v, u) != flood(v, u);
  EXPECT_EQ(mismatches, 0);
  // The comb's teeth are one component (merged below their first row), as are the U's arms.
  EXPECT_EQ(seg.labels(2, 2), seg.labels(2, 18));
  EXPECT_EQ(seg.labels(2, 24), seg.labels(2, 32));
}

}  // namespace
}  // namespace relight
