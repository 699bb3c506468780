#include "core/frame.h"

#include <limits>
#include <opencv2/imgproc.hpp>
#include <opencv2/photo.hpp>
#include <vector>

namespace relight {

Frame MakeEmptyFrame(const Camera& desired, const RenderOptions& options) {
  const int dw = desired.width(), dh = desired.height();
  Frame frame;
  frame.camera = desired;
  frame.rgb = cv::Mat3f(
      dh, dw, cv::Vec3f(options.background.x(), options.background.y(), options.background.z()));
  frame.valid = cv::Mat1b(dh, dw, uchar{0});
  frame.depth = cv::Mat1f(dh, dw, std::numeric_limits<float>::infinity());
  frame.source_reference = cv::Mat1i(dh, dw, -1);
  frame.source_pixel = cv::Mat1i(dh, dw, -1);
  return frame;
}

cv::Mat1b ClosingHoles(const cv::Mat1b& valid, int r) {
  if (r <= 0 || valid.empty() || cv::countNonZero(valid) == 0) return {};
  // Beyond the frame's edge the mask continues as its edge pixels (padded by r, closed, cropped):
  // background between a surface and the edge stays background, a crack that runs into the edge
  // between two surfaces still closes. (OpenCV's own border would count the outside as valid
  // for the erosion and turn every background strip narrower than r at the edge into a hole.)
  cv::Mat1b padded, closed;
  cv::copyMakeBorder(valid, padded, r, r, r, r, cv::BORDER_REPLICATE);
  cv::morphologyEx(padded, closed, cv::MORPH_CLOSE,
                   cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * r + 1, 2 * r + 1)));
  return closed(cv::Rect(r, r, valid.cols, valid.rows)) & ~valid;
}

void FillHoles(Frame& frame, const RenderOptions& options) {
  if (options.hole_fill == HoleFill::kBackground) return;
  FillHoles(frame, options, ClosingHoles(frame.valid, options.hole_radius));
}

void FillHoles(Frame& frame, const RenderOptions& options, const cv::Mat1b& holes) {
  const int r = options.hole_radius;
  if (options.hole_fill == HoleFill::kBackground) return;
  if (holes.empty() || cv::countNonZero(holes) == 0) return;
  if (options.hole_fill == HoleFill::kNearest) {
    cv::Mat1b invalid = ~frame.valid;  // distanceTransform measures to the nearest zero = valid
    cv::Mat1f dist;
    cv::Mat1i labels;
    cv::distanceTransform(invalid, dist, labels, cv::DIST_L2, cv::DIST_MASK_5,
                          cv::DIST_LABEL_PIXEL);
    double max_label = 0;
    cv::minMaxLoc(labels, nullptr, &max_label);
    std::vector<int> donor(static_cast<size_t>(max_label) + 1, -1);
    const int w = frame.rgb.cols;
    for (int v = 0; v < frame.rgb.rows; ++v) {
      for (int u = 0; u < w; ++u) {
        if (frame.valid(v, u)) donor[labels(v, u)] = v * w + u;
      }
    }
    for (int v = 0; v < frame.rgb.rows; ++v) {
      for (int u = 0; u < w; ++u) {
        if (!holes(v, u)) continue;
        const int d = donor[labels(v, u)];
        if (d >= 0) frame.rgb(v, u) = frame.rgb(d / w, d % w);
      }
    }
  } else {
    cv::Mat1f channels[3];
    cv::split(frame.rgb, channels);
    for (cv::Mat1f& c : channels) {
      // Telea's weighted sums of neighbours overflow near FLT_MAX (saturated radiance,
      // core/shade.h): a channel that bright is inpainted scaled to its maximum, then scaled back.
      double lo = 0, hi = 0;
      cv::minMaxLoc(c, &lo, &hi);
      const double scale = hi > 1e30 ? hi : 1.0;
      if (scale != 1.0) c *= 1.0 / scale;
      cv::Mat1f filled;
      cv::inpaint(c, holes, filled, r, cv::INPAINT_TELEA);
      filled.copyTo(c, holes);
      if (scale != 1.0) c *= scale;
    }
    cv::merge(channels, 3, frame.rgb);
    // Inpainting can overshoot on float data in principle, and its weighted sums of neighbours
    // near FLT_MAX (saturated radiance, core/shade.h) overflow: keep outputs finite and >= 0.
    cv::patchNaNs(frame.rgb, 0.0);
    cv::max(frame.rgb, cv::Scalar::all(0.0), frame.rgb);
    cv::min(frame.rgb, cv::Scalar::all(std::numeric_limits<float>::max()), frame.rgb);
  }
}

}  // namespace relight
