// Server limits (flags --max-*); exceeding one is RESOURCE_EXHAUSTED. Zero means unlimited.
#pragma once

#include <chrono>
#include <cstdint>

namespace relight::server {

struct Limits {
  int64_t max_image_pixels = int64_t{4096} * 4096;  // per reference and per rendered view
  int max_scenes = 64;
  int max_references = 32;  // per scene
  int max_lights = 64;      // per scene
  int max_viewers = 64;     // StreamViews streams, whole server
  // WatchScene streams, whole server: each one gets every event of its scene under the scene's
  // mutation lock, so without a bound a client opening many slowed every edit for everyone.
  int max_watchers = 1024;
  // Mutations waiting behind the running one on one scene's queue: a unary light edit beyond it
  // is RESOURCE_EXHAUSTED (a deletion beyond twice it), so a client cannot queue unbounded work
  // (each waiting call holds its request and a light edit may trace for seconds). 0: no bound.
  int max_queued_edits = 256;
  int64_t max_memory_mb = 0;  // estimated scene memory, whole server
  int64_t max_upload_bytes = int64_t{1} << 30;
  // Declared bytes of the uploads held in memory at once (received, or being decoded), whole
  // server: a header beyond it is RESOURCE_EXHAUSTED, so parallel uploads cannot exhaust memory.
  int64_t max_upload_inflight_mb = 2048;
  // An upload stream that sends no message for this long (before it half-closes) is ended with
  // DEADLINE_EXCEEDED and frees its reference slot. Zero: never.
  int upload_idle_timeout_s = 60;
  // A StreamViews stream that sends no first message for this long ends DEADLINE_EXCEEDED and
  // frees its --max-viewers slot. Zero: never. (Later silence is normal: a still viewer.)
  int viewer_open_timeout_s = 30;
};

// A viewer or watcher whose stream is to end (its scene deleted, the watcher too far behind, an
// error) ends after the write in flight; a client that reads nothing never completes that write.
// This long after the end was decided such a call is cancelled, and frees its slot and the scene.
inline constexpr std::chrono::milliseconds kStalledWriteGrace{2000};

// The largest reference in pixels: --max-image-pixels, where 0 means 2^31 - 1 (pixel indices are
// int32). Uploads decode and scenes validate with this one value.
inline int64_t ReferencePixelLimit(const Limits& limits) {
  return limits.max_image_pixels > 0 ? limits.max_image_pixels : int64_t{2147483647};
}

}  // namespace relight::server
