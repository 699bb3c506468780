#include "core/reference.h"

#include <cmath>
#include <limits>
#include <utility>

namespace relight {

const char* DepthKindName(DepthKind kind) {
  switch (kind) {
    case DepthKind::kZDepth:
      return "z";
    case DepthKind::kRange:
      return "range";
    case DepthKind::kDisparity:
      return "disparity";
  }
  return "z";
}

StatusOr<DepthKind> DepthKindFromName(std::string_view name) {
  if (name == "z") return DepthKind::kZDepth;
  if (name == "range") return DepthKind::kRange;
  if (name == "disparity") return DepthKind::kDisparity;
  return absl::InvalidArgumentError(absl::StrCat("depth kind must be \"z\", \"range\" or ",
                                                 "\"disparity\", got \"", std::string(name), "\""));
}
namespace {

const char* Describe(float x) {
  if (std::isnan(x)) return "NaN";
  if (std::isinf(x)) return x > 0 ? "+inf" : "-inf";
  return "a finite value";
}

std::string ImageName(const std::string& name) { return name.empty() ? "<unnamed image>" : name; }

std::string Pixel(int u, int v) { return absl::StrCat("(", u, ", ", v, ")"); }

// Checks that an optional plane is absent or has the camera's size.
template <typename MatT>
Status CheckPlaneSize(const MatT& plane, const char* plane_name, const ReferenceImage& ref,
                      bool required) {
  if (plane.empty()) {
    if (!required) return absl::OkStatus();
    return absl::InvalidArgumentError(
        absl::StrCat(ImageName(ref.name), ": plane '", plane_name, "' is missing"));
  }
  if (plane.cols != ref.width() || plane.rows != ref.height())
    return absl::InvalidArgumentError(
        absl::StrCat(ImageName(ref.name), ": plane '", plane_name, "' is ", plane.cols, "x",
                     plane.rows, " but the camera is ", ref.width(), "x", ref.height()));
  return absl::OkStatus();
}

bool AllFinite(const cv::Vec3f& c) {
  return std::isfinite(c[0]) && std::isfinite(c[1]) && std::isfinite(c[2]);
}

float FirstNonFinite(const cv::Vec3f& c) {
  for (int k = 0; k < 3; ++k)
    if (!std::isfinite(c[k])) return c[k];
  return 0.0f;
}

}  // namespace

Status CheckImageSize(int64_t width, int64_t height, const std::string& image,
                      const ValidationOptions& options) {
  if (width <= 0 || height <= 0)
    return absl::InvalidArgumentError(
        absl::StrCat(ImageName(image), ": image size ", width, "x", height, " is empty"));
  if (width > options.max_side || height > options.max_side)
    return absl::ResourceExhaustedError(absl::StrCat(ImageName(image), ": image size ", width, "x",
                                                     height, " exceeds the limit of ",
                                                     options.max_side, " pixels per side"));
  // width, height <= max_side (an int), so the product fits in int64.
  if (width * height > options.max_pixels)
    return absl::ResourceExhaustedError(
        absl::StrCat(ImageName(image), ": image size ", width, "x", height, " (", width * height,
                     " pixels) exceeds the limit of ", options.max_pixels, " pixels"));
  return absl::OkStatus();
}

Status ValidateReference(ReferenceImage& ref, const ValidationOptions& options,
                         int* masked_pixels) {
  if (masked_pixels) *masked_pixels = 0;
  const std::string name = ImageName(ref.name);
  if (ref.width() <= 0 || ref.height() <= 0)
    return absl::InvalidArgumentError(absl::StrCat(name, ": the camera is empty (0x0)"));
  RELIGHT_RETURN_IF_ERROR(CheckImageSize(ref.width(), ref.height(), name, options));
  RELIGHT_RETURN_IF_ERROR(CheckPlaneSize(ref.colour, "colour", ref, true));
  RELIGHT_RETURN_IF_ERROR(CheckPlaneSize(ref.disparity, "disparity", ref, true));
  RELIGHT_RETURN_IF_ERROR(CheckPlaneSize(ref.albedo, "albedo", ref, false));
  RELIGHT_RETURN_IF_ERROR(CheckPlaneSize(ref.normals, "normals", ref, false));
  RELIGHT_RETURN_IF_ERROR(CheckPlaneSize(ref.coverage, "coverage", ref, false));
  RELIGHT_RETURN_IF_ERROR(CheckPlaneSize(ref.object_id, "object_id", ref, false));
  for (const auto& [quantum, field] : {std::pair{ref.depth_quantum, "depth_quantum"},
                                       std::pair{ref.disparity_quantum, "disparity_quantum"}}) {
    if (!(std::isfinite(quantum) && quantum >= 0))
      return absl::InvalidArgumentError(absl::StrCat(
          name, ": ", field, " must be finite and >= 0 (0 = float data), got ", quantum));
  }

  // Finiteness: an error naming the first bad pixel in row-major order, or (mask mode) the pixel
  // becomes background in every plane. Ranges (disparity >= 0, object_id >= -1) are never masked.
  int masked = 0;
  for (int v = 0; v < ref.height(); ++v) {
    for (int u = 0; u < ref.width(); ++u) {
      const char* bad_plane = nullptr;
      float bad_value = 0.0f;
      const float d = ref.disparity(v, u);
      if (!std::isfinite(d)) {
        bad_plane = "disparity";
        bad_value = d;
      } else if (d < 0.0f) {
        return absl::InvalidArgumentError(absl::StrCat(name, ": plane 'disparity' is negative (", d,
                                                       ") at pixel ", Pixel(u, v),
                                                       "; a surface behind the camera"));
      } else if (d > 0.0f && d < std::numeric_limits<float>::min()) {
        // A denormal disparity (depth beyond 1 / FLT_MIN ~ 8.5e37) is background: tracing threads
        // run with denormals-are-zero, so such a pixel would be foreground on one thread and
        // background on another.
        ref.disparity(v, u) = 0.0f;
      }
      if (!bad_plane && !AllFinite(ref.colour(v, u))) {
        bad_plane = "colour";
        bad_value = FirstNonFinite(ref.colour(v, u));
      }
      if (!bad_plane && !ref.albedo.empty() && !AllFinite(ref.albedo(v, u))) {
        bad_plane = "albedo";
        bad_value = FirstNonFinite(ref.albedo(v, u));
      }
      if (!bad_plane && !ref.normals.empty() && !AllFinite(ref.normals(v, u))) {
        bad_plane = "normals";
        bad_value = FirstNonFinite(ref.normals(v, u));
      }
      if (!bad_plane && !ref.coverage.empty() && !std::isfinite(ref.coverage(v, u))) {
        bad_plane = "coverage";
        bad_value = ref.coverage(v, u);
      }
      if (!ref.object_id.empty() && ref.object_id(v, u) < -1)
        return absl::InvalidArgumentError(
            absl::StrCat(name, ": plane 'object_id' is ", ref.object_id(v, u), " at pixel ",
                         Pixel(u, v), "; ids are >= 0, or -1 for background"));
      if (!bad_plane) continue;
      if (!options.mask_non_finite)
        return absl::InvalidArgumentError(
            absl::StrCat(name, ": plane '", bad_plane, "' is ", Describe(bad_value), " at pixel ",
                         Pixel(u, v), " (set mask_non_finite to treat such pixels as background)"));
      ref.disparity(v, u) = 0.0f;
      ref.colour(v, u) = cv::Vec3f(0, 0, 0);
      if (!ref.albedo.empty()) ref.albedo(v, u) = cv::Vec3f(0, 0, 0);
      if (!ref.normals.empty()) ref.normals(v, u) = cv::Vec3f(0, 0, 0);
      if (!ref.coverage.empty()) ref.coverage(v, u) = 0.0f;
      if (!ref.object_id.empty()) ref.object_id(v, u) = -1;
      ++masked;
    }
  }
  if (masked_pixels) *masked_pixels = masked;
  return absl::OkStatus();
}

Status CheckDepthPlane(cv::Mat1f& depth, DepthKind kind, const std::string& image,
                       const std::string& plane, const ValidationOptions& options) {
  const std::string name = ImageName(image);
  const bool is_disparity = kind == DepthKind::kDisparity;
  constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
  for (int v = 0; v < depth.rows; ++v) {
    for (int u = 0; u < depth.cols; ++u) {
      float& x = depth(v, u);
      // +inf is background for depth kinds; every other non-finite value is "bad".
      const bool non_finite = std::isnan(x) || (std::isinf(x) && (is_disparity || x < 0));
      if (non_finite) {
        if (!options.mask_non_finite)
          return absl::InvalidArgumentError(absl::StrCat(
              name, ": channel '", plane, "' is ", Describe(x), " at pixel ", Pixel(u, v),
              " (set mask_non_finite to treat such pixels as background)"));
        x = kNaN;  // ValidateReference masks it
        continue;
      }
      if (x < 0.0f)
        return absl::InvalidArgumentError(absl::StrCat(
            name, ": channel '", plane, "' is negative (", x, ") at pixel ", Pixel(u, v), "; ",
            is_disparity ? "disparity" : "depth", " must be >= 0 (0 means background",
            is_disparity ? "" : ", as does +inf", ")"));
    }
  }
  return absl::OkStatus();
}

cv::Mat1f DisparityFromDepthPlane(const cv::Mat1f& depth, DepthKind kind, const Camera& camera) {
  cv::Mat1f out(depth.rows, depth.cols);
  for (int v = 0; v < depth.rows; ++v) {
    for (int u = 0; u < depth.cols; ++u) {
      const double x = depth(v, u);
      double delta = 0.0;
      if (std::isnan(x)) {
        delta = x;  // left for validation to name or mask
      } else if (kind == DepthKind::kZDepth) {
        delta = Camera::DisparityFromDepth(x);  // z <= 0, +inf -> 0
      } else if (kind == DepthKind::kRange) {
        delta = camera.DisparityFromRange(u, v, x);  // r <= 0, +inf -> 0
      } else {
        delta = x > 0 ? x : 0.0;  // disparity <= 0 -> background
      }
      // A depth below ~3e-39 gives a disparity beyond FLT_MAX: +inf, which validation rejects.
      // A depth beyond 1 / FLT_MIN (~8.5e37) gives a denormal disparity: background (see
      // ValidateReference).
      if (delta > 0 && delta < std::numeric_limits<float>::min()) delta = 0.0;
      out(v, u) = static_cast<float>(delta);
    }
  }
  return out;
}

cv::Mat1f DepthPlaneFromDisparity(const cv::Mat1f& disparity, DepthKind kind,
                                  const Camera& camera) {
  cv::Mat1f out(disparity.rows, disparity.cols);
  for (int v = 0; v < disparity.rows; ++v) {
    for (int u = 0; u < disparity.cols; ++u) {
      const double delta = disparity(v, u);
      double x = 0.0;
      if (kind == DepthKind::kZDepth) {
        x = Camera::DepthFromDisparity(delta);  // delta <= 0 (or NaN) -> +inf
      } else if (kind == DepthKind::kRange) {
        x = camera.RangeFromDisparity(u, v, delta);  // delta <= 0 (or NaN) -> +inf
      } else {
        x = delta > 0 ? delta : 0.0;  // background (and NaN) -> 0
      }
      out(v, u) = static_cast<float>(x);
    }
  }
  return out;
}

}  // namespace relight
