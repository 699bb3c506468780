// The data directory: scenes, references (uploaded bytes + header) and lights survive a restart.
//
// Layout (every id is a safe file name, server/names.h):
//   <dir>/scenes/<scene>/scene.pb                  StoredScene
//   <dir>/scenes/<scene>/lights.pb                 StoredLights
//   <dir>/scenes/<scene>/references/<ref>.bytes    the uploaded bytes, verbatim
//   <dir>/scenes/<scene>/references/<ref>.pb       StoredReference (header; written LAST)
// Every file is written atomically: a temporary "<file>.tmp" in the same directory, fsync, rename
// over the target, fsync of the directory. A reference exists only once its .pb exists, so a
// crash mid-upload leaves at most an orphan .bytes or .tmp, which Load removes. A scene is deleted
// by renaming its directory to a "<scene>.deleted-*" name first, so it vanishes atomically.
#pragma once

#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.h"
#include "relight/v1/relight.pb.h"

namespace relight::server {

// Writes `bytes` to `path` atomically (temp + fsync + rename + directory fsync).
Status AtomicWriteFile(const std::string& path, std::string_view bytes);
StatusOr<std::string> ReadWholeFile(const std::string& path);

struct LoadedReference {
  v1::StoredReference stored;
  std::string bytes;
};
struct LoadedScene {
  v1::StoredScene scene;
  v1::StoredLights lights;
  std::vector<LoadedReference> references;  // ordered by id
};

class DataDir {
 public:
  // An empty `root` disables persistence (every call succeeds and stores nothing).
  explicit DataDir(std::string root) : root_(std::move(root)) {}
  bool enabled() const { return !root_.empty(); }

  // Creates the directory tree, removes leftovers of interrupted writes and deletions, and reads
  // every scene. A scene or reference that cannot be read is logged and skipped, never fatal.
  StatusOr<std::vector<LoadedScene>> Load();

  Status SaveScene(const v1::StoredScene& scene);
  Status SaveLights(const std::string& scene, const v1::StoredLights& lights);
  Status SaveReference(const std::string& scene, const std::string& ref,
                       const v1::StoredReference& stored, std::string_view bytes);
  Status DeleteReference(const std::string& scene, const std::string& ref);
  Status DeleteScene(const std::string& scene);
  // DeleteScene in two steps, so that a caller holding a lock does only the fast one: the rename
  // (the scene is gone from here on, also across a crash) returns the renamed directory ("" when
  // nothing was there), which RemoveRetired then deletes (slow for large scenes; a crash before
  // it leaves a "*.deleted-*" directory that the next Load removes).
  StatusOr<std::string> RetireScene(const std::string& scene);
  void RemoveRetired(const std::string& retired);

 private:
  std::string SceneDir(const std::string& scene) const;
  std::string root_;
};

}  // namespace relight::server
