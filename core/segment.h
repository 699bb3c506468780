// Segmentation: connected components of a reference image, split where generalized disparity
// changes abruptly (the paper's §4.2, equations 1-2). Background pixels (delta = 0) belong to no
// component.
//
// The edge test (docs/preprocessing.md): for neighbours i, i+1 along a row (or a column) with
// step D = delta[i+1] - delta[i] and one-sided slopes sL = delta[i] - delta[i-1],
// sR = delta[i+2] - delta[i+1] (only those whose outer pixel is foreground), the edge is
// connected iff
//     excess(D) = distance of D from the interval [min(0, sL, sR), max(0, sL, sR)]
//              <= epsilon * min(delta[i], delta[i+1]).
// On a plane disparity is affine in (u, v) so D = sL = sR (excess 0 at any slant, up to 89° and
// beyond); at a crease of two surfaces the secant D is a convex combination of sL and sR (excess
// 0); on a smooth curve the secant lies between its neighbours (mean value theorem); a true jump
// is larger than both slopes. Dividing by delta makes the threshold relative: excess / delta is a
// relative depth change (delta z / z), so the test does not depend on the scene's scale or
// distance. epsilon = 0.05 equals the paper's absolute 0.05 at delta = 1 and adapts as delta -> 0.
// A floor of 4 float ulp of the largest disparity covers storage rounding. An edge whose outer
// neighbours are both missing (background or outside the image) has no slope of its own; it
// connects when a parallel edge beside it has the same step (disparity is affine on a plane).
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "core/reference.h"

namespace relight {

struct SegmentationOptions {
  // Relative threshold on the excess of a disparity step over the linear prediction from its
  // neighbours (the paper's eq. 2 divided by delta); default equivalent to the paper's 0.05.
  double epsilon = 0.05;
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

// The edge test above for one step; exposed for tests and benchmarks. d0, d1 > 0 are the two
// pixels' disparities; dm1 / d2 their outer neighbours, used only when has_m1 / has_2.
bool DisparityEdgeConnected(double dm1, double d0, double d1, double d2, bool has_m1, bool has_2,
                            double epsilon);

Segmentation Segment(const ReferenceImage& ref, const SegmentationOptions& options = {});

}  // namespace relight
