#include "server/upload_decode.h"

#include "core/image_io.h"

namespace relight::server {

StatusOr<ReferenceImage> DecodeUpload(const UploadPlan& plan, const v1::UploadHeader& header,
                                      std::string_view bytes, const std::string& name) {
  StatusOr<ReferenceImage> image;
  if (plan.format == v1::REFERENCE_FORMAT_PNG_DEPTH16) {
    PngReadOptions options;
    options.depth_scale = plan.depth_scale;
    options.depth_kind = plan.depth_kind;
    options.validation = plan.validation;
    const size_t split = static_cast<size_t>(header.colour_size_bytes());
    image =
        ReadPngReference(bytes.substr(0, split), bytes.substr(split), *plan.camera, name, options);
  } else {
    ExrReadOptions options;
    options.depth_kind = plan.depth_kind;
    options.validation = plan.validation;
    image = ReadExrReference(bytes, name, plan.camera, options);
  }
  if (!image.ok()) return image.status();
  if (plan.camera && !(image->camera.width() == plan.camera->width() &&
                       image->camera.height() == plan.camera->height()))
    return absl::InvalidArgumentError(absl::StrCat(
        "header.camera: ", plan.camera->width(), "x", plan.camera->height(),
        " does not match the image's ", image->camera.width(), "x", image->camera.height()));
  image->name = name;
  image->points_at_infinity = plan.points_at_infinity;
  return image;
}

}  // namespace relight::server
