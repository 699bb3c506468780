// Segmentation: connected components of a reference image, split where generalized disparity
// changes abruptly (the paper's §4.2, equations 1-2). Background pixels (delta = 0) belong to no
// component.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "core/reference.h"

namespace relight {

struct SegmentationOptions {
  // Relative threshold on the second difference of disparity (see docs/segmentation.md); the
  // default is equivalent to the paper's epsilon = 0.05.
  double epsilon = 0.05;
  // Components with fewer pixels than this are dropped to background for meshing (documented
  // policy in docs/segmentation.md).
  int min_component_pixels = 1;
};

struct Segmentation {
  int width = 0, height = 0;
  // Component label per pixel, -1 for background / dropped pixels.
  cv::Mat1i labels;
  // connect_right(v, u): pixel (u, v) and (u+1, v) are on the same surface.
  // connect_down(v, u):  pixel (u, v) and (u, v+1) are on the same surface.
  cv::Mat1b connect_right, connect_down;
  std::vector<int> component_sizes;  // pixels per label
  int num_components() const { return static_cast<int>(component_sizes.size()); }
};

Segmentation Segment(const ReferenceImage& ref, const SegmentationOptions& options = {});

}  // namespace relight
