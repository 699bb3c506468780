// The pieces every reader and writer of the upload trust boundary shares (core/image_io.h,
// core/exr_reference.h): size-limited file reads, atomic file writes, and the exception boundary
// that turns any exception of OpenEXR or OpenCV into a Status naming the file. Internal to those
// two modules.
#pragma once

#include <cstdint>
#include <exception>
#include <new>
#include <opencv2/core.hpp>
#include <string>
#include <string_view>

#include "absl/strings/str_cat.h"
#include "core/reference.h"
#include "core/status.h"

namespace relight::io {

// Files larger than this are refused before reading (RESOURCE_EXHAUSTED): an 8192^2 float
// reference with every channel is about 3.5 GB uncompressed.
constexpr uint64_t kMaxFileBytes = uint64_t{4} << 30;
constexpr uint64_t kMaxJsonBytes = uint64_t{1} << 20;

// The file's bytes: NOT_FOUND when missing, INVALID_ARGUMENT when not a regular file,
// RESOURCE_EXHAUSTED above max_bytes.
StatusOr<std::string> ReadFileBytes(const std::string& path, uint64_t max_bytes);
// Writes to `path`.tmp then renames, so a reader never sees a half-written file.
Status WriteFileBytes(const std::string& path, std::string_view bytes);
// ASCII lower case (file extensions).
std::string Lower(std::string s);
// INVALID_ARGUMENT naming the reference when a plane's size differs from its camera's (colour and
// disparity required; albedo, normals, coverage, object_id optional).
Status CheckReferencePlanes(const ReferenceImage& ref);

// ---- Exception boundary ------------------------------------------------------------------------
// Every call into OpenEXR or OpenCV runs inside Guard: exceptions become a Status naming `name`.
// OpenEXR's own size limits (SetExrLimits) surface as exceptions; they map to RESOURCE_EXHAUSTED.
template <typename F>
auto Guard(const std::string& name, const char* what, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const std::bad_alloc&) {
    return absl::ResourceExhaustedError(absl::StrCat(name, ": out of memory while ", what));
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(name, ": ", what, " failed: ", e.msg));
  } catch (const std::exception& e) {
    const std::string msg = e.what();
    if (msg.find("exceeds the maximum") != std::string::npos)
      return absl::ResourceExhaustedError(absl::StrCat(name, ": ", what, " failed: ", msg));
    return absl::InvalidArgumentError(absl::StrCat(name, ": ", what, " failed: ", msg));
  } catch (...) {
    return absl::InvalidArgumentError(absl::StrCat(name, ": ", what, " failed (unknown error)"));
  }
}

}  // namespace relight::io
