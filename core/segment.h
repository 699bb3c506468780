// Segmentation: connected components of a reference image, split where generalized disparity
// changes abruptly (the paper's §4.2, equations 1-2). Background pixels (delta = 0) belong to no
// component.
//
// The edge test (docs/preprocessing.md): for neighbours i, i+1 along a row (or a column) with
// step D = delta[i+1] - delta[i] and one-sided slopes sL = delta[i] - delta[i-1],
// sR = delta[i+2] - delta[i+1] (only those whose outer pixel is foreground), the excess
//     excess(D) = distance of D from the interval [min(0, sL, sR), max(0, sL, sR)]
// is the part of the step that the neighbouring slopes do not explain (the paper's eq. 2). On a
// plane disparity is affine in (u, v) so D = sL = sR (excess 0 at any slant, up to 89° and
// beyond); at a crease the secant D is a convex combination of sL and sR (excess 0); on a convex
// or concave stretch the secant lies between its neighbours (mean value theorem); a true jump is
// larger than both slopes.
//
// The excess is converted to depth, excess_z = excess / (delta_i delta_i+1) (exact for a step:
// 1/d0 - 1/d1 = (d1 - d0) / (d0 d1)), and the edge connects iff
//     excess_z <= min(epsilon * z, k * z / f) + 2 * q_z   (+ the analogous disparity terms)
// with z the nearer pixel's depth, z / f its pixel footprint, k = jump_spacings (the ground
// truth's jump: a true gap of the surface of more than 3 footprints), and q_z the depth quantum
// of quantised input (16-bit PNG): rounding moves each depth by at most q_z / 2, so a second
// difference by at most 2 q_z — one quantum never splits. epsilon caps the allowance relative to
// depth (the paper's relative criterion); it binds only for focal lengths under k / epsilon =
// 60 px, and next to background, where it applies alone (a face seen so obliquely that it covers
// one pixel before its silhouette has no measurable slope). A floor of 4 float ulp of the largest
// disparity covers storage rounding. An edge whose outer neighbours are both missing (background
// or outside the image) has no slope of its own; it connects when a parallel edge beside it has
// the same step (disparity is affine on a plane).
//
// Segment() then re-tests each edge the excess test connected by two-sided extrapolation: the
// excess is the gap at the most favourable sub-pixel boundary position; where no position gives a
// crease (excess above noise), both sides are planar over three pixels and the near side recedes
// towards the boundary (an occluding contour), the gap at the expected position, the middle,
// |D - (sL + sR) / 2|, must also be within the allowance (docs/preprocessing.md).
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "core/reference.h"

namespace relight {

struct SegmentationOptions {
  // Cap on the allowed excess relative to depth (excess_z / z); 0.05 is the paper's epsilon read
  // as a relative threshold (equal to its absolute 0.05 where delta = 1). docs/preprocessing.md.
  double epsilon = 0.05;
  // k: allowed excess in pixel footprints z / f of the nearer pixel. 3 is the ground truth's jump
  // criterion (a true gap of the surface above 3 footprints, bench/preprocess_bench.cpp). <= 0
  // disables this term (the relative cap alone, the paper's form).
  double jump_spacings = 3.0;
  // Quantisation step of the input depth: z-depth / range quantum in scene units (1 / depth_scale
  // of a 16-bit PNG), or a disparity quantum in 1 / scene units. 0 = float data.
  double depth_quantum = 0.0;
  double disparity_quantum = 0.0;
  // Components with fewer pixels than this are dropped (label -1, no triangles); their pixels keep
  // their disparity for warping and get the view-direction normal. Default 1 keeps everything,
  // so a pole one pixel wide survives.
  int min_component_pixels = 1;
};

struct Segmentation {
  int width = 0, height = 0;
  // Component label per pixel, -1 for background / dropped pixels. Labels are dense
  // (0 .. num_components()-1) and numbered in raster order of each component's first pixel.
  cv::Mat1i labels;
  // connect_right(v, u): pixel (u, v) and (u+1, v) are on the same surface (last column 0).
  // connect_down(v, u):  pixel (u, v) and (u, v+1) are on the same surface (last row 0).
  // Values are 0 or 1; a connected edge always joins two pixels of the same component.
  cv::Mat1b connect_right, connect_down;
  std::vector<int> component_sizes;  // pixels per label
  int num_components() const { return static_cast<int>(component_sizes.size()); }
};

// Parameters of one edge test (a row edge uses fx, a column edge fy).
struct EdgeTolerance {
  double epsilon = 0.05;       // relative cap
  double jump_spacings = 0.0;  // k; <= 0 or focal <= 0: relative cap only
  double focal = 0.0;          // focal length in pixels along the edge
  double depth_quantum = 0.0;
  double disparity_quantum = 0.0;
};
EdgeTolerance MakeEdgeTolerance(const SegmentationOptions& options, double focal);

// The edge test above for one step; exposed for tests and benchmarks. d0, d1 > 0 are the two
// pixels' disparities; dm1 / d2 their outer neighbours, used only when has_m1 / has_2.
bool DisparityEdgeConnected(double dm1, double d0, double d1, double d2, bool has_m1, bool has_2,
                            const EdgeTolerance& tolerance);
// The relative form alone (excess_z <= epsilon * z): the paper's test made scale-free.
bool DisparityEdgeConnected(double dm1, double d0, double d1, double d2, bool has_m1, bool has_2,
                            double epsilon);

Segmentation Segment(const ReferenceImage& ref, const SegmentationOptions& options = {});

}  // namespace relight
