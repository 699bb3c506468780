// Image and reference-image I/O: OpenEXR (multi-channel references), PNG/JPEG colour + 16-bit
// depth (Kinect/TUM style), tone-mapped previews, and reference bundles (directories).
//
// Every reader is a trust boundary: bytes come from uploads. No input may crash the process — any
// exception from OpenEXR or OpenCV is caught here and becomes a Status whose message names the
// file (`name`), and where relevant the channel or pixel. Formats, channel names and limits:
// docs/image-io.md.
#pragma once

#include <opencv2/core.hpp>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/camera.h"
#include "core/reference.h"
#include "core/status.h"

namespace relight {

// ---- EXR references ------------------------------------------------------------------------
// Channels: R,G,B (half or float, required); depth `Z` (kZDepth or kRange; background +inf) or
// `disparity` (kDisparity; background 0), required; optional A (coverage), N.X N.Y N.Z (normals),
// albedo.R albedo.G albedo.B, objectId (float holding an integer, -1 background).
struct ExrReadOptions {
  DepthKind depth_kind = DepthKind::kZDepth;  // explicit, never guessed
  std::string depth_channel;  // empty: "Z" for kZDepth/kRange, "disparity" for kDisparity
  ValidationOptions validation;
};

// From memory (uploads arrive as bytes). `name` is used in every error message. Camera: `camera`
// if given, else the EXR header attributes worldToCamera (+ worldToNDC for intrinsics) when
// present, else INVALID_ARGUMENT.
StatusOr<ReferenceImage> ReadExrReference(std::string_view bytes, const std::string& name,
                                          const std::optional<Camera>& camera,
                                          const ExrReadOptions& options = {});
// From a file; camera from `camera_json_path` if non-empty (CameraFromJson), else header
// attributes.
StatusOr<ReferenceImage> ReadExrReferenceFile(const std::string& exr_path,
                                              const std::string& camera_json_path,
                                              const ExrReadOptions& options = {});

// ---- PNG/JPEG + 16-bit depth references ----------------------------------------------------
struct PngReadOptions {
  // 16-bit depth value per scene unit (TUM/Kinect: 5000 or 1000 per metre). Must be > 0.
  double depth_scale = 1000.0;
  DepthKind depth_kind = DepthKind::kZDepth;
  ValidationOptions validation;
};

// sRGB 8-bit PNG/JPEG colour (decoded to linear) + 16-bit single-channel PNG depth (0 =
// background). For kDisparity the 16-bit value / depth_scale is the disparity (1/scene units).
StatusOr<ReferenceImage> ReadPngReference(std::string_view colour_bytes,
                                          std::string_view depth16_bytes, const Camera& camera,
                                          const std::string& name,
                                          const PngReadOptions& options = {});

// ---- EXR writing ---------------------------------------------------------------------------
struct ExrWriteOptions {
  DepthKind depth_kind = DepthKind::kZDepth;
  bool half_colour = false;  // R,G,B (and albedo) as half instead of float
  bool write_normals = true;
  bool write_albedo = true;
  bool write_object_id = true;
  // Compression is always ZIP. The camera is written as header attributes worldToCamera and
  // worldToNDC (see docs/image-io.md), so a file is self-describing.
};

// Returns the EXR file's bytes.
StatusOr<std::string> WriteExrReference(const ReferenceImage& ref,
                                        const ExrWriteOptions& options = {});
Status WriteExrReferenceFile(const ReferenceImage& ref, const std::string& path,
                             const ExrWriteOptions& options = {});

// ---- Plain images --------------------------------------------------------------------------
enum class ImageEncoding {
  kPng,
  kJpeg,
  kExr,  // RGB half, ZIP
  kRaw,  // 8-bit sRGB RGB bytes, row-major, no header
};

// Linear float RGB <-> files. PNG/JPEG/raw are tone mapped: exposure in stops then sRGB 8-bit
// (core/shade.h LinearToSrgb8). EXR stores the linear values (times 2^exposure).
StatusOr<std::string> EncodeImage(const cv::Mat3f& linear_rgb, ImageEncoding encoding,
                                  float exposure_stops = 0, int jpeg_quality = 90);
// Encoding chosen by extension (.png, .jpg/.jpeg, .exr; case-insensitive).
Status WriteImageFile(const cv::Mat3f& linear_rgb, const std::string& path,
                      float exposure_stops = 0);
// EXR RGB, or PNG/JPEG sRGB -> linear.
StatusOr<cv::Mat3f> ReadImageFile(const std::string& path);
// Values in [0, 1] (clamped; NaN -> 0) as an 8-bit grey PNG.
Status WriteMaskPng(const cv::Mat1f& values01, const std::string& path);

// ---- Bundles -------------------------------------------------------------------------------
// A bundle is a directory: bundle.json {"references": ["ref0", ...], "depth_kind": "z"} and per
// reference <name>.exr + <name>.json (camera sidecar, CameraToJson). depth_kind is one of "z",
// "range", "disparity". relight-synth writes them, the client uploads them. Reference names must
// be plain file names ([A-Za-z0-9_.-], not starting with '.').
Status WriteBundle(const std::string& dir, std::span<const ReferenceImage> refs,
                   const ExrWriteOptions& options = {});
// The bundle's depth_kind overrides options.depth_kind; options.depth_channel and validation apply.
StatusOr<std::vector<ReferenceImage>> ReadBundle(const std::string& dir,
                                                 const ExrReadOptions& options = {});

// Process-wide OpenEXR limits (Imf::Header::setMaxImageSize / setMaxTileSize); called once at
// start and by tests. Non-positive values mean "no OpenEXR limit" (ValidationOptions still apply).
void SetExrLimits(int max_width, int max_height);

// ---- Camera <-> OpenEXR header attributes ---------------------------------------------------
// OpenEXR's worldToCamera / worldToNDC (M44f, row-vector convention p' = p * M, M[i][j] = m(i, j);
// camera left-handed as in RenderMan: x right, y up, +z forward; NDC (0, 0) and (1, 1) are the
// outer upper-left and lower-right corners of the display window). Derivation: docs/image-io.md.
struct ExrWindows {  // inclusive pixel boxes, as in the header
  int data_min_x = 0, data_min_y = 0, data_max_x = 0, data_max_y = 0;
  int display_min_x = 0, display_min_y = 0, display_max_x = 0, display_max_y = 0;
};
// Errors (INVALID_ARGUMENT, naming `name`): non-finite entries, a non-rigid worldToCamera, a
// worldToNDC that is not a pinhole projection of that frame (orthographic, shifted, sheared in
// y) beyond a relative tolerance of 1e-4, or intrinsics Camera::Create rejects.
StatusOr<Camera> CameraFromExrAttributes(const Eigen::Matrix4d& world_to_camera_rm,
                                         const Eigen::Matrix4d& world_to_ndc,
                                         const ExrWindows& windows, const std::string& name);
struct ExrCameraAttributes {
  Eigen::Matrix4d world_to_camera;  // row-vector convention, RenderMan camera
  Eigen::Matrix4d world_to_ndc;     // NDC z = 1 / z (the generalized disparity)
};
// For a file whose data window = display window = [0, W-1] x [0, H-1].
ExrCameraAttributes ExrAttributesFromCamera(const Camera& camera);

// Name of a DepthKind in bundle.json / docs: "z", "range", "disparity"; and its inverse.
const char* DepthKindName(DepthKind kind);
StatusOr<DepthKind> DepthKindFromName(std::string_view name);

}  // namespace relight
