// SceneStore: the server's sessions. Owns every scene (a core relight::Scene plus its wire-level
// records), enforces the limits, persists changes through DataDir and tells observers (viewers,
// watchers) about every change. server/ never computes anything itself: the core Scene does.
//
// Locking: `mu_` guards the scene map; each SceneEntry's `mu` guards its records and observers;
// `mutation_mu` serialises one scene's mutations (light edits, references, its deletion) together
// with their persistence and their events, so the data directory and every observer see them in
// the order the core Scene applied them. Lock order: a scene's mutation_mu, then a stream
// session's own mutex (view, watch, upload), then mu_, then an entry's mu; the worker pool's
// mutex last. Observer callbacks run outside mu_ and the entries' mu but may run under
// mutation_mu: they must not block, wait on the pool, or call the store's mutators.
#pragma once

#include <atomic>
#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "core/scene.h"
#include "relight/v1/relight.pb.h"
#include "server/data_dir.h"
#include "server/limits.h"
#include "server/serial_queue.h"
#include "server/validation.h"

namespace relight::server {

class SceneObserver {
 public:
  virtual ~SceneObserver() = default;
  // Any thread, possibly under the scene's mutation_mu (header comment): must not block, wait on
  // the pool, or call the store's mutators.
  virtual void OnSceneEvent(const v1::SceneEvent& event) = 0;
};

struct SceneEntry {
  std::string id;
  std::unique_ptr<Scene> scene;
  bool persistent = true;  // false for the built-in demo scene

  std::mutex mutation_mu;
  // A refinement (SceneStore::Refine) holds mutation_mu for a whole exact retrace, which for an
  // area light of many samples takes seconds to minutes; it must not hold up an edit. Every other
  // mutation counts itself in `mutations_waiting` and raises `preempt_refinement` before it waits
  // for mutation_mu (WaitForMutation); a refinement stops at that flag, changes nothing, and is
  // scheduled again.
  std::atomic<int> mutations_waiting{0};
  std::atomic<bool> preempt_refinement{false};
  // The service runs the scene's light edits, reference and scene deletions here, one at a time
  // in the order queued (RelightService, ViewSession): a mutation waiting for another holds no
  // pool thread. (Uploads' commits and refinements take mutation_mu directly: a queued mutation may
  // wait for one of those on its thread, at most one thread per scene.)
  const std::shared_ptr<SerialQueue> mutations = std::make_shared<SerialQueue>();

  mutable std::mutex mu;  // guards what follows
  v1::Scene meta;         // name, display name, create time (counts filled by Describe)
  std::map<std::string, v1::Light> lights;
  std::map<std::string, int64_t> light_edits;  // edits per light id: a refinement of an older edit
                                               // is skipped
  std::map<std::string, v1::Reference> references;
  std::map<std::string, v1::StoredReference> stored;  // as persisted, by reference id
  std::map<std::string, std::string> request_ids;     // idempotency key -> reference id
  std::set<std::string> uploading;                    // reference ids being uploaded
  std::map<std::string, int64_t> memory;              // estimated bytes per reference
  std::vector<std::weak_ptr<SceneObserver>> observers;
  int64_t event_sequence = 0;
  int viewers = 0;
  bool deleted = false;
};

class SceneStore {
 public:
  SceneStore(Limits limits, SceneOptions scene_options, DataDir data_dir);

  // Reads the data directory and rebuilds every scene (preprocessing each reference again).
  Status Load();

  StatusOr<v1::Scene> CreateScene(const std::string& id, const std::string& display_name);
  // A scene that is not persisted (the --demo scene), filled by the caller through AddReference /
  // SetLight below.
  StatusOr<std::shared_ptr<SceneEntry>> CreateBuiltinScene(const std::string& id,
                                                           const std::string& display_name,
                                                           const SceneOptions& options);
  // NOT_FOUND 'scene "x" not found'.
  StatusOr<std::shared_ptr<SceneEntry>> Find(const std::string& id) const;
  v1::Scene Describe(const SceneEntry& entry) const;
  std::vector<v1::Scene> List() const;
  Status DeleteScene(const std::string& id);

  // ---- Uploads: Reserve, then Commit or Release ----
  struct Reservation {
    std::shared_ptr<SceneEntry> entry;
    std::string reference;
    std::optional<v1::Reference> existing;  // idempotent repeat: the answer, nothing to do
    bool reserved = false;
  };
  // NOT_FOUND scene, ALREADY_EXISTS id (unless the same request id completed it),
  // RESOURCE_EXHAUSTED beyond --max-references.
  StatusOr<Reservation> ReserveUpload(const UploadPlan& plan, const v1::UploadHeader& header);
  // Decodes, preprocesses, persists and publishes the reference. On error the reservation is
  // released and nothing stays behind. `cancel` (the client went away) set before the scene
  // publishes the reference refuses it with CANCELLED; after publication the upload stands (a
  // retry with the same request id answers it).
  StatusOr<v1::Reference> CommitUpload(Reservation& reservation, const UploadPlan& plan,
                                       const v1::UploadHeader& header, std::string bytes,
                                       const ProgressFn& progress,
                                       const std::atomic<bool>* cancel = nullptr);
  void ReleaseUpload(Reservation& reservation);
  // Adds an already decoded reference (demo scenes, reload).
  StatusOr<v1::Reference> AddReference(const std::shared_ptr<SceneEntry>& entry,
                                       const std::string& id, ReferenceImage image,
                                       int64_t masked_pixels, const ProgressFn& progress,
                                       const std::atomic<bool>* cancel = nullptr);
  // The files go (DataDir) only once the scene's new state is complete, just before it is
  // published; a failure or a cancel (`cancel`, during the retrace) changes neither.
  Status DeleteReference(const ReferenceId& id, const std::atomic<bool>* cancel = nullptr);
  StatusOr<std::vector<v1::Reference>> ListReferences(const std::string& scene) const;

  // ---- Lights ----
  // `cancel` (the client went away) set during the trace: CANCELLED, nothing changed.
  StatusOr<v1::LightChange> CreateLight(const LightEditPlan& plan,  // ALREADY_EXISTS
                                        const std::atomic<bool>* cancel = nullptr);
  StatusOr<v1::LightChange> UpdateLight(const LightEditPlan& plan,  // NOT_FOUND
                                        const std::atomic<bool>* cancel = nullptr);
  Status DeleteLight(const LightId& id);  // NOT_FOUND
  StatusOr<std::vector<v1::Light>> ListLights(const std::string& scene) const;
  // Progressive refinement: after a light edit whose visibility is approximate (an area light
  // under an error target or time budget), `schedule(delay, task)` is asked to run a task that,
  // if the light has not been edited since, retraces it exactly (Scene::RefineLight) and tells the
  // scene's observers (KIND_LIGHT_UPDATED), so viewers re-render with the better shadows. A
  // mutation of the scene that arrives meanwhile preempts it (SceneEntry::preempt_refinement):
  // it is then asked again. Without a scheduler nothing is refined. Call before serving.
  using Scheduler = std::function<void(std::chrono::milliseconds, std::function<void()>)>;
  void SetRefinementScheduler(Scheduler schedule, std::chrono::milliseconds delay);
  // Shutdown: running refinements stop (nothing changes) and none starts or is asked again, so
  // the worker pool drains at once instead of waiting for exact retraces.
  void StopRefinements();
  // Shutdown: tells every scene's observers KIND_SERVER_STOPPING, on which viewers and watchers
  // end UNAVAILABLE, so that the server's graceful shutdown does not wait for their grace period;
  // later subscriptions are refused UNAVAILABLE. Emitted without the scenes' mutation locks (an
  // edit's trace may hold one for seconds): it is the one event that may overtake another
  // (a watcher ends at it and drops what follows). A viewer that has not sent its first message
  // yet is not subscribed: it ends when its first message comes, or at the grace's end.
  void AnnounceStopping();

  // ---- Queries ----
  // FAILED_PRECONDITION when the scene has no references yet.
  StatusOr<Frame> Render(const SceneEntry& entry, const Camera& camera,
                         const RenderOptions& options) const;

  // ---- Observers and gauges ----
  // NOT_FOUND once the scene is deleted (the observer would never hear SCENE_DELETED).
  Status Subscribe(SceneEntry& entry, std::weak_ptr<SceneObserver> observer);
  void Unsubscribe(SceneEntry& entry, const SceneObserver* observer);
  // Upload admission against --max-upload-inflight-mb (RESOURCE_EXHAUSTED): `bytes` declared
  // bytes are held until the matching ReleaseUploadBytes.
  Status AcquireUploadBytes(int64_t bytes);
  void ReleaseUploadBytes(int64_t bytes);
  // Viewer admission against --max-viewers; every successful Acquire needs one Release.
  Status AcquireViewer();
  void ReleaseViewer();
  // Watcher admission against --max-watchers; likewise.
  Status AcquireWatcher();
  void ReleaseWatcher();
  void ViewerJoined(SceneEntry& entry, int delta);

  const Limits& limits() const { return limits_; }
  v1::ServerStats Stats() const;
  std::atomic<int64_t> frames_sent{0};
  std::atomic<int64_t> frames_dropped{0};
  // Watchers subscribed to their scene now (ServerStats.active_watchers: a test that sees it may
  // rely on the watcher getting the next event); admission counts separately, from the opening.
  std::atomic<int> active_watchers{0};
  std::atomic<int> active_uploads{0};
  std::atomic<int64_t> upload_bytes_inflight{0};
  std::atomic<int> refinements_running{0};
  std::atomic<int64_t> refinements_preempted{0};
  std::atomic<int64_t> light_edits_cancelled{0};
  std::atomic<int> light_edits_running{0};

 private:
  std::atomic<bool> refinements_stopped_{false};
  // Set by AnnounceStopping before its events: Subscribe refuses from then on (UNAVAILABLE), so
  // no viewer or watcher subscribes after the announcement and misses it.
  std::atomic<bool> stopping_{false};
  std::shared_ptr<SceneEntry> NewEntry(const std::string& id, const std::string& display_name,
                                       int64_t create_time, const SceneOptions& options) const;
  void Emit(SceneEntry& entry, v1::SceneEvent::Kind kind, const std::string& resource,
            const v1::Light* light);
  Status PersistLights(SceneEntry& entry);
  // AddReference after Scene::PrepareReference: commits it to the scene and records it.
  StatusOr<v1::Reference> AddPreparedReference(const std::shared_ptr<SceneEntry>& entry,
                                               PreparedReference prepared, int64_t masked_pixels,
                                               const ProgressFn& progress,
                                               const std::atomic<bool>* cancel);
  // The scene's mutation lock, held for the caller's whole mutation; NOT_FOUND (and no lock) when
  // the scene was deleted, also while the caller waited for the lock. Every mutation starts here,
  // so none writes into a deleted scene's directory. Takes entry.mu briefly: call it without.
  StatusOr<std::unique_lock<std::mutex>> LockForMutation(SceneEntry& entry);
  // mutation_mu, preempting a refinement that holds it (SceneEntry::preempt_refinement).
  static std::unique_lock<std::mutex> WaitForMutation(SceneEntry& entry);
  int64_t MemoryBytes() const;
  // RESOURCE_EXHAUSTED ("<what>: needs about N MiB; ...") when `need` more bytes would take the
  // server past --max-memory-mb (MemoryBytes takes each scene's entry lock: call it without).
  Status CheckMemory(const std::string& what, int64_t need) const;
  // The scene's reference pixels (from SceneEntry::memory); call with entry.mu held.
  static int64_t ScenePixels(const SceneEntry& entry);
  StatusOr<v1::LightChange> ApplyLight(SceneEntry& entry, const LightEditPlan& plan,
                                       const std::atomic<bool>* cancel = nullptr);
  StatusOr<v1::LightChange> EditLight(const LightEditPlan& plan, bool create,
                                      const std::atomic<bool>* cancel);
  void MaybeScheduleRefinement(const std::shared_ptr<SceneEntry>& entry,
                               const std::string& light_id, const v1::LightChange& change);
  void ScheduleRefinement(const std::shared_ptr<SceneEntry>& entry, const std::string& light_id,
                          int64_t edit);
  void Refine(const std::shared_ptr<SceneEntry>& entry, const std::string& light_id, int64_t edit);

  Limits limits_;
  SceneOptions scene_options_;
  DataDir data_dir_;
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
  Scheduler schedule_;
  std::chrono::milliseconds refine_delay_{0};

  mutable std::mutex mu_;
  std::map<std::string, std::shared_ptr<SceneEntry>> scenes_;
  std::atomic<int> active_viewers_{0};
  std::atomic<int> watchers_admitted_{0};  // --max-watchers slots held
};

// Memory estimates for --max-memory-mb, per reference pixel: what a reference holds once
// preprocessed (colour, disparity, normals, meshes, BVHs, caches); and per light of its scene the
// visibility mask and (area lights) the irradiance map (4 + 12 bytes).
inline constexpr int64_t kReferenceBytesPerPixel = 256;
inline constexpr int64_t kLightBytesPerPixel = 16;
int64_t EstimateReferenceBytes(int width, int height);

}  // namespace relight::server
