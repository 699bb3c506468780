// Rendered Frame -> wire Frame messages: encodes the image (core/image_io EncodeImage) and splits
// the bytes into chunks of at most `max_message_bytes` minus a header allowance.
#pragma once

#include <vector>

#include "core/scene.h"
#include "relight/v1/relight.pb.h"
#include "server/validation.h"

namespace relight::server {

struct EncodedFrameInfo {
  int64_t frame_number = 1;
  int64_t camera_sequence = 0;
  bool refined = false;
  int jpeg_quality = 90;  // overrides plan.jpeg_quality
  int64_t render_start_unix_us = 0;
};

// Chunk 0 carries every field; later chunks carry frame_number, chunk_index/count, data.
// `max_message_bytes` <= 0: one message.
StatusOr<std::vector<v1::Frame>> EncodeFrame(const Frame& frame, const RenderPlan& plan,
                                             const EncodedFrameInfo& info, int max_message_bytes);

}  // namespace relight::server
