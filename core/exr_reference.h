// OpenEXR references (multi-channel colour, depth, normals, albedo, object ids; the camera in
// the header) and the OpenEXR side of plain images. Part of the upload trust boundary of
// core/image_io.h: no input may crash the process, every error names the file. Everything that
// includes OpenEXR is in exr_reference.cpp.
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <string_view>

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

// ---- Plain images (core/image_io.h) ---------------------------------------------------------
// True when the bytes start with OpenEXR's magic number.
bool HasExrMagic(std::string_view bytes);
// Linear RGB (times 2^exposure_stops) as an RGB half EXR; zip: ZIP compression, else none.
StatusOr<std::string> EncodeExrRgb(const cv::Mat3f& rgb, float exposure_stops, bool zip);
// The R, G, B channels of an EXR file; INVALID_ARGUMENT naming `name` (and the pixel) for a
// missing channel or a non-finite value.
StatusOr<cv::Mat3f> DecodeExrRgb(std::string_view bytes, const std::string& name);

}  // namespace relight
