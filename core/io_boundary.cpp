#include "core/io_boundary.h"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>

namespace relight::io {

namespace fs = std::filesystem;

StatusOr<std::string> ReadFileBytes(const std::string& path, uint64_t max_bytes) {
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  if (ec || !fs::exists(st)) return absl::NotFoundError(absl::StrCat(path, ": no such file"));
  if (!fs::is_regular_file(st))
    return absl::InvalidArgumentError(absl::StrCat(path, ": not a regular file"));
  const uintmax_t size = fs::file_size(path, ec);
  if (ec) return absl::InternalError(absl::StrCat(path, ": cannot stat: ", ec.message()));
  if (size > max_bytes)
    return absl::ResourceExhaustedError(
        absl::StrCat(path, ": file is ", size, " bytes, over the limit of ", max_bytes));
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::InternalError(absl::StrCat(path, ": cannot open: ", std::strerror(errno)));
  std::string bytes(static_cast<size_t>(size), '\0');
  if (size > 0 && !in.read(bytes.data(), static_cast<std::streamsize>(size)))
    return absl::InternalError(absl::StrCat(path, ": read failed"));
  return bytes;
}

Status WriteFileBytes(const std::string& path, std::string_view bytes) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out)
      return absl::InternalError(
          absl::StrCat(path, ": cannot open for writing: ", std::strerror(errno)));
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.close();  // flushes; an error that shows only here (quota, NFS) fails the write too
    if (!out) {
      std::error_code ec;
      fs::remove(tmp, ec);
      return absl::InternalError(absl::StrCat(path, ": write failed"));
    }
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) {
    fs::remove(tmp, ec);
    return absl::InternalError(absl::StrCat(path, ": cannot rename into place: ", ec.message()));
  }
  return absl::OkStatus();
}

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

Status CheckReferencePlanes(const ReferenceImage& ref) {
  const std::string& name = ref.name.empty() ? std::string("<unnamed image>") : ref.name;
  const int w = ref.width(), h = ref.height();
  if (w <= 0 || h <= 0)
    return absl::InvalidArgumentError(absl::StrCat(name, ": the camera is empty (0x0)"));
  auto check = [&](const cv::Mat& m, const char* plane, bool required) -> Status {
    if (m.empty() && !required) return absl::OkStatus();
    if (m.cols != w || m.rows != h)
      return absl::InvalidArgumentError(absl::StrCat(name, ": plane '", plane, "' is ", m.cols, "x",
                                                     m.rows, " but the camera is ", w, "x", h));
    return absl::OkStatus();
  };
  RELIGHT_RETURN_IF_ERROR(check(ref.colour, "colour", true));
  RELIGHT_RETURN_IF_ERROR(check(ref.disparity, "disparity", true));
  RELIGHT_RETURN_IF_ERROR(check(ref.albedo, "albedo", false));
  RELIGHT_RETURN_IF_ERROR(check(ref.normals, "normals", false));
  RELIGHT_RETURN_IF_ERROR(check(ref.coverage, "coverage", false));
  RELIGHT_RETURN_IF_ERROR(check(ref.object_id, "object_id", false));
  return absl::OkStatus();
}

}  // namespace relight::io
