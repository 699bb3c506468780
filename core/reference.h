// ReferenceImage: colour + generalized disparity + camera, validated once, immutable after.
// The first stage of the pipeline (bytes -> ReferenceImage -> Segmentation -> ComponentMesh ->
// ...).
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <string_view>

#include "core/camera.h"
#include "core/status.h"

namespace relight {

// What a depth channel holds. Tools disagree (Blender: z-depth, Mitsuba: range, Nuke: 1/z), so the
// kind is always explicit, never guessed.
enum class DepthKind {
  kZDepth,     // distance along the optical axis, scene units
  kRange,      // distance from the centre of projection, scene units
  kDisparity,  // generalized disparity delta = 1 / z (ARCHITECTURE.md §3)
};

// Name of a DepthKind in bundle.json / docs: "z", "range", "disparity"; and its inverse.
const char* DepthKindName(DepthKind kind);
StatusOr<DepthKind> DepthKindFromName(std::string_view name);

struct ReferenceImage {
  std::string name;  // for messages: a file name or a resource name
  Camera camera;
  // Linear RGB (channel 0 = R), row-major, width x height of the camera.
  cv::Mat3f colour;
  // Generalized disparity delta = 1/z per pixel (1 / scene units). 0 = background (no surface).
  cv::Mat1f disparity;
  // Optional per-pixel data; an empty Mat means absent.
  cv::Mat3f albedo;     // diffuse reflectance rho; when absent the colour is the albedo
  cv::Mat3f normals;    // world-space unit normals supplied by the file (N.X, N.Y, N.Z)
  cv::Mat1f coverage;   // A channel
  cv::Mat1i object_id;  // synthetic scenes only: which true object each pixel sees (-1 background)
  // Quantisation step of the source depth, 0 for float data: a 16-bit PNG stores depth (or
  // disparity) in steps of 1 / depth_scale. Segmentation widens its edge test by this step so
  // quantisation noise does not shatter planes (core/segment.h, SegmentationOptions).
  double depth_quantum = 0.0;      // z-depth / range step, scene units
  double disparity_quantum = 0.0;  // disparity step, 1 / scene units
  // The uploader declared the delta = 0 pixels a captured environment (a sky, a far backdrop):
  // frames show them behind every surface, warped by rotation only (core/environment.h). false:
  // they are empty background whatever their colour (an RGB-D sensor's depth holes, masked pixels).
  bool points_at_infinity = false;

  int width() const { return camera.width(); }
  int height() const { return camera.height(); }
  bool IsForeground(int u, int v) const { return disparity(v, u) > 0.0f; }
  // Albedo used for shading: the albedo channel when present, else the colour.
  const cv::Mat3f& shading_albedo() const { return albedo.empty() ? colour : albedo; }
};

struct ValidationOptions {
  // Pixels with NaN/Inf colour or depth: an error naming the pixel (default), or, when true, the
  // pixel becomes background (disparity 0, colour 0) and is counted.
  bool mask_non_finite = false;
  // Largest accepted image, in pixels (width * height) and per side.
  int64_t max_pixels = int64_t{8192} * 8192;
  int max_side = 16384;
};

// Checks sizes, finiteness and ranges of every plane. `ref` is modified in two cases only: a
// denormal disparity (depth beyond ~8.5e37) becomes 0, background, always (tracing threads run
// with denormals-are-zero); and with options.mask_non_finite the masked pixels. (cv::Mat planes
// share their data: a caller that keeps a copy of the planes sees the change.) Errors are
// INVALID_ARGUMENT (bad data) or RESOURCE_EXHAUSTED (size limits) and name the image, the plane and
// the first bad pixel.
Status ValidateReference(ReferenceImage& ref, const ValidationOptions& options = {},
                         int* masked_pixels = nullptr);

// Checks a raw depth plane of the given kind as read from a file, before conversion. `image` and
// `plane` (the channel name) are used in messages. Policy (docs/image-io.md):
//  - z-depth / range: 0 and +inf mean background; a negative value (a surface behind the camera)
//    is always an error; NaN and -inf are non-finite.
//  - disparity: 0 means background; a negative value is always an error; NaN and +-inf are
//    non-finite.
// Non-finite values are an error naming the pixel unless options.mask_non_finite, in which case
// they are replaced by NaN in `depth` so that the converted disparity is NaN and ValidateReference
// masks (and counts) the pixel. Errors are INVALID_ARGUMENT.
Status CheckDepthPlane(cv::Mat1f& depth, DepthKind kind, const std::string& image,
                       const std::string& plane, const ValidationOptions& options = {});

// Size limits alone (RESOURCE_EXHAUSTED naming `image`): width, height > 0 and within
// options.max_side, width * height within options.max_pixels.
Status CheckImageSize(int64_t width, int64_t height, const std::string& image,
                      const ValidationOptions& options = {});

// Converts a depth plane of the given kind into generalized disparity, per pixel, in double.
// z <= 0, range <= 0, +inf and disparity <= 0 become background (0). NaN is left as NaN so that
// validation can name it.
cv::Mat1f DisparityFromDepthPlane(const cv::Mat1f& depth, DepthKind kind, const Camera& camera);
// The inverse, for writing files: disparity -> plane of the given kind (background -> +inf for
// depth kinds, 0 for disparity).
cv::Mat1f DepthPlaneFromDisparity(const cv::Mat1f& disparity, DepthKind kind, const Camera& camera);

}  // namespace relight
