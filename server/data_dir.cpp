#include "server/data_dir.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/log.h"
#include "server/names.h"

namespace relight::server {
namespace fs = std::filesystem;
namespace {

Status Errno(const char* what, const std::string& path) {
  return absl::InternalError(absl::StrCat(what, " ", path, ": ", std::strerror(errno)));
}

Status FsyncDir(const std::string& dir) {
  int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) return Errno("open directory", dir);
  const int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) return Errno("fsync directory", dir);
  return absl::OkStatus();
}

Status MakeDirs(const std::string& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return absl::InternalError(absl::StrCat("create directory ", dir, ": ", ec.message()));
  return absl::OkStatus();
}

template <typename Message>
Status ParseFile(const std::string& path, Message* out) {
  RELIGHT_ASSIGN_OR_RETURN(std::string bytes, ReadWholeFile(path));
  if (!out->ParseFromString(bytes))
    return absl::DataLossError(absl::StrCat(path, ": not a valid ", out->GetTypeName()));
  return absl::OkStatus();
}

bool EndsWith(const std::string& s, std::string_view suffix) {
  return s.size() >= suffix.size() &&
         s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

}  // namespace

Status AtomicWriteFile(const std::string& path, std::string_view bytes) {
  const std::string tmp = path + ".tmp";
  int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return Errno("create", tmp);
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      Status s = Errno("write", tmp);
      ::close(fd);
      ::unlink(tmp.c_str());
      return s;
    }
    done += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0) {
    Status s = Errno("fsync", tmp);
    ::close(fd);
    ::unlink(tmp.c_str());
    return s;
  }
  ::close(fd);
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    Status s = Errno("rename", tmp);
    ::unlink(tmp.c_str());
    return s;
  }
  return FsyncDir(fs::path(path).parent_path().string());
}

StatusOr<std::string> ReadWholeFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open ", path));
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return absl::DataLossError(absl::StrCat("cannot read ", path));
  return ss.str();
}

std::string DataDir::SceneDir(const std::string& scene) const {
  return (fs::path(root_) / "scenes" / scene).string();
}

StatusOr<std::vector<LoadedScene>> DataDir::Load() {
  std::vector<LoadedScene> out;
  if (!enabled()) return out;
  const fs::path scenes = fs::path(root_) / "scenes";
  RELIGHT_RETURN_IF_ERROR(MakeDirs(scenes.string()));
  std::vector<fs::path> dirs;
  for (const auto& e : fs::directory_iterator(scenes)) dirs.push_back(e.path());
  std::sort(dirs.begin(), dirs.end());
  for (const fs::path& dir : dirs) {
    const std::string name = dir.filename().string();
    std::error_code ec;
    if (name.find(".deleted-") != std::string::npos || EndsWith(name, ".tmp")) {
      fs::remove_all(dir, ec);  // an interrupted deletion
      continue;
    }
    if (!ValidateId(name, "scene directory").ok() || !fs::is_directory(dir)) continue;
    LoadedScene scene;
    Status s = ParseFile((dir / "scene.pb").string(), &scene.scene);
    if (!s.ok()) {
      LogWarning(absl::StrCat("data dir: skipping scene ", name, ": ", s.message()));
      continue;
    }
    if (fs::exists(dir / "lights.pb")) {
      s = ParseFile((dir / "lights.pb").string(), &scene.lights);
      if (!s.ok())
        LogWarning(absl::StrCat("data dir: scene ", name, ": lights lost: ", s.message()));
    }
    const fs::path refs = dir / "references";
    if (fs::is_directory(refs)) {
      std::vector<fs::path> files;
      for (const auto& e : fs::directory_iterator(refs)) files.push_back(e.path());
      std::sort(files.begin(), files.end());
      for (const fs::path& f : files) {
        const std::string fname = f.filename().string();
        if (EndsWith(fname, ".tmp")) {
          fs::remove(f, ec);
          continue;
        }
        if (EndsWith(fname, ".bytes")) {
          fs::path meta = f;
          meta.replace_extension(".pb");
          if (!fs::exists(meta)) fs::remove(f, ec);  // upload interrupted before its header landed
          continue;
        }
        if (!EndsWith(fname, ".pb")) continue;
        LoadedReference ref;
        s = ParseFile(f.string(), &ref.stored);
        if (s.ok()) {
          fs::path data = f;
          data.replace_extension(".bytes");
          StatusOr<std::string> bytes = ReadWholeFile(data.string());
          if (bytes.ok()) {
            ref.bytes = std::move(*bytes);
            scene.references.push_back(std::move(ref));
            continue;
          }
          s = bytes.status();
        }
        LogWarning(absl::StrCat("data dir: scene ", name, ": skipping reference ", fname, ": ",
                                s.message()));
      }
    }
    out.push_back(std::move(scene));
  }
  return out;
}

Status DataDir::SaveScene(const v1::StoredScene& scene) {
  if (!enabled()) return absl::OkStatus();
  RELIGHT_ASSIGN_OR_RETURN(std::string id, ParseSceneName(scene.scene().name(), "scene.name"));
  const std::string dir = SceneDir(id);
  RELIGHT_RETURN_IF_ERROR(MakeDirs(dir + "/references"));
  RELIGHT_RETURN_IF_ERROR(AtomicWriteFile(dir + "/scene.pb", scene.SerializeAsString()));
  return FsyncDir((fs::path(root_) / "scenes").string());
}

Status DataDir::SaveLights(const std::string& scene, const v1::StoredLights& lights) {
  if (!enabled()) return absl::OkStatus();
  return AtomicWriteFile(SceneDir(scene) + "/lights.pb", lights.SerializeAsString());
}

Status DataDir::SaveReference(const std::string& scene, const std::string& ref,
                              const v1::StoredReference& stored, std::string_view bytes) {
  if (!enabled()) return absl::OkStatus();
  const std::string base = SceneDir(scene) + "/references/" + ref;
  RELIGHT_RETURN_IF_ERROR(MakeDirs(SceneDir(scene) + "/references"));
  RELIGHT_RETURN_IF_ERROR(AtomicWriteFile(base + ".bytes", bytes));
  return AtomicWriteFile(base + ".pb", stored.SerializeAsString());
}

Status DataDir::DeleteReference(const std::string& scene, const std::string& ref) {
  if (!enabled()) return absl::OkStatus();
  const std::string base = SceneDir(scene) + "/references/" + ref;
  std::error_code ec;
  fs::remove(base + ".pb", ec);  // the reference is gone from here on
  if (ec) return absl::InternalError(absl::StrCat("remove ", base, ".pb: ", ec.message()));
  // Removed: from here the deletion has happened and is reported as done (the caller publishes
  // it). A failed directory fsync only risks the entry's reappearing after a power loss.
  if (Status s = FsyncDir(SceneDir(scene) + "/references"); !s.ok())
    LogWarning(absl::StrCat("delete reference ", base, ": ", s.message()));
  fs::remove(base + ".bytes", ec);
  return absl::OkStatus();
}

Status DataDir::DeleteScene(const std::string& scene) {
  RELIGHT_ASSIGN_OR_RETURN(std::string retired, RetireScene(scene));
  RemoveRetired(retired);
  return absl::OkStatus();
}

StatusOr<std::string> DataDir::RetireScene(const std::string& scene) {
  if (!enabled()) return std::string();
  static std::atomic<int64_t> counter{0};
  const std::string dir = SceneDir(scene);
  const std::string doomed =
      absl::StrCat(dir, ".deleted-", std::chrono::steady_clock::now().time_since_epoch().count(),
                   "-", counter++);
  if (::rename(dir.c_str(), doomed.c_str()) != 0) {
    if (errno == ENOENT) return std::string();
    return Errno("rename", dir);
  }
  RELIGHT_RETURN_IF_ERROR(FsyncDir((fs::path(root_) / "scenes").string()));
  return doomed;
}

void DataDir::RemoveRetired(const std::string& retired) {
  if (retired.empty()) return;
  std::error_code ec;
  fs::remove_all(retired, ec);
}

}  // namespace relight::server
