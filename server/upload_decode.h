// Uploaded bytes -> ReferenceImage, through core/image_io (the trust boundary for file formats).
#pragma once

#include <string_view>

#include "core/reference.h"
#include "relight/v1/relight.pb.h"
#include "server/validation.h"

namespace relight::server {

// `name` appears in every error ("scenes/s/references/r0: channel Z missing ...").
StatusOr<ReferenceImage> DecodeUpload(const UploadPlan& plan, const v1::UploadHeader& header,
                                      std::string_view bytes, const std::string& name);

}  // namespace relight::server
