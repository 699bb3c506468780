#include "server/scene_store.h"

#include <chrono>

#include "core/log.h"
#include "server/convert.h"
#include "server/names.h"
#include "server/upload_decode.h"

namespace relight::server {
namespace {

int64_t NowUnixUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// A light change applied in memory whose lights.pb could not be written: the error says so (the
// change stands and its event went out; a restart would lose it).
Status NotPersisted(const Status& persisted, const std::string& light) {
  if (persisted.ok()) return persisted;
  LogError(absl::StrCat(light, ": applied but not persisted: ", persisted.message()));
  return absl::InternalError(absl::StrCat(light,
                                          ": the change is applied but could not be "
                                          "saved to --data-dir (a restart loses it): ",
                                          persisted.message()));
}

Status SceneNotFound(const std::string& id) {
  return absl::NotFoundError(absl::StrCat("scene \"", SceneName(id), "\" not found"));
}

}  // namespace

int64_t EstimateReferenceBytes(int width, int height) {
  return kReferenceBytesPerPixel * width * height;
}

Status SceneStore::CheckMemory(const std::string& what, int64_t need) const {
  if (limits_.max_memory_mb > 0 && MemoryBytes() + need > limits_.max_memory_mb * 1024 * 1024)
    return absl::ResourceExhaustedError(absl::StrCat(what, ": needs about ", need / (1024 * 1024),
                                                     " MiB; the server is at --max-memory-mb ",
                                                     limits_.max_memory_mb));
  return absl::OkStatus();
}

int64_t SceneStore::ScenePixels(const SceneEntry& entry) {
  int64_t pixels = 0;
  for (const auto& [r, bytes] : entry.memory) pixels += bytes / kReferenceBytesPerPixel;
  return pixels;
}

SceneStore::SceneStore(Limits limits, SceneOptions scene_options, DataDir data_dir)
    : limits_(limits), scene_options_(std::move(scene_options)), data_dir_(std::move(data_dir)) {}

std::shared_ptr<SceneEntry> SceneStore::NewEntry(const std::string& id,
                                                 const std::string& display_name,
                                                 int64_t create_time,
                                                 const SceneOptions& options) const {
  auto entry = std::make_shared<SceneEntry>();
  entry->id = id;
  // The scene validates references with the server's pixel limit, as uploads decode with it.
  SceneOptions scene_options = options;
  scene_options.max_reference_pixels = ReferencePixelLimit(limits_);
  entry->scene = std::make_unique<Scene>(scene_options);
  entry->meta.set_name(SceneName(id));
  entry->meta.set_display_name(display_name);
  entry->meta.set_create_time_unix(create_time);
  return entry;
}

Status SceneStore::Load() {
  RELIGHT_ASSIGN_OR_RETURN(std::vector<LoadedScene> loaded, data_dir_.Load());
  for (LoadedScene& ls : loaded) {
    StatusOr<std::string> id = ParseSceneName(ls.scene.scene().name(), "scene.name");
    if (!id.ok()) continue;
    auto entry = NewEntry(*id, ls.scene.scene().display_name(), ls.scene.scene().create_time_unix(),
                          scene_options_);
    {
      std::lock_guard<std::mutex> lock(mu_);
      scenes_[*id] = entry;
    }
    for (LoadedReference& lr : ls.references) {
      const v1::UploadHeader& header = lr.stored.header();
      // The configured limits, not the defaults: a reference over a lowered limit is skipped (and
      // stays on disk for a restart with the limit raised again).
      StatusOr<UploadPlan> plan = ValidateUploadHeader(header, limits_);
      Status s = plan.status();
      if (s.ok()) {
        StatusOr<ReferenceImage> image =
            DecodeUpload(*plan, header, lr.bytes, ReferenceName(*id, plan->reference));
        s = image.status();
        if (s.ok()) {
          StatusOr<v1::Reference> ref =
              AddReference(entry, plan->reference, std::move(*image), 0, {});
          s = ref.status();
          if (s.ok()) {
            std::lock_guard<std::mutex> lock(entry->mu);
            entry->stored[plan->reference] = lr.stored;
            if (!header.request_id().empty())
              entry->request_ids[header.request_id()] = plan->reference;
          }
        }
      }
      if (!s.ok())
        LogWarning(absl::StrCat("reload: scene ", *id, ": reference ", header.reference_id(),
                                " skipped: ", s.message()));
    }
    for (const v1::Light& light : ls.lights.lights()) {
      StatusOr<ChildName> name = ParseChildName(light.name(), "lights", "light.name");
      StatusOr<Light> core = LightFromProto(light, "light");
      if (!name.ok() || !core.ok()) {  // e.g. stored before a validation rule it now breaks
        LogWarning(absl::StrCat("reload: light ", light.name(), " skipped: ",
                                (name.ok() ? core.status() : name.status()).message()));
        continue;
      }
      LightEditPlan plan{*id, name->id, *core, {}};
      std::lock_guard<std::mutex> lock(entry->mutation_mu);
      Status s = ApplyLight(*entry, plan).status();
      if (!s.ok())
        LogWarning(absl::StrCat("reload: light ", light.name(), " skipped: ", s.message()));
    }
    LogInfo(absl::StrCat("reloaded scene ", *id, ": ", entry->references.size(), " references, ",
                         entry->lights.size(), " lights"));
  }
  return absl::OkStatus();
}

StatusOr<v1::Scene> SceneStore::CreateScene(const std::string& id,
                                            const std::string& display_name) {
  const int64_t now = std::chrono::duration_cast<std::chrono::seconds>(
                          std::chrono::system_clock::now().time_since_epoch())
                          .count();
  auto entry = NewEntry(id, display_name, now, scene_options_);
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (scenes_.count(id))
      return absl::AlreadyExistsError(absl::StrCat("scene \"", SceneName(id), "\" already exists"));
    if (limits_.max_scenes > 0 && static_cast<int>(scenes_.size()) >= limits_.max_scenes)
      return absl::ResourceExhaustedError(
          absl::StrCat("scene_id: the server holds --max-scenes ", limits_.max_scenes, " scenes"));
    v1::StoredScene stored;
    *stored.mutable_scene() = entry->meta;
    RELIGHT_RETURN_IF_ERROR(data_dir_.SaveScene(stored));
    scenes_[id] = entry;
  }
  return Describe(*entry);
}

StatusOr<std::shared_ptr<SceneEntry>> SceneStore::CreateBuiltinScene(
    const std::string& id, const std::string& display_name, const SceneOptions& options) {
  auto entry = NewEntry(id, display_name, 0, options);
  entry->persistent = false;
  std::lock_guard<std::mutex> lock(mu_);
  if (scenes_.count(id))
    return absl::AlreadyExistsError(absl::StrCat("scene \"", SceneName(id), "\" already exists"));
  scenes_[id] = entry;
  return entry;
}

StatusOr<std::shared_ptr<SceneEntry>> SceneStore::Find(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = scenes_.find(id);
  if (it == scenes_.end()) return SceneNotFound(id);
  return it->second;
}

v1::Scene SceneStore::Describe(const SceneEntry& entry) const {
  std::lock_guard<std::mutex> lock(entry.mu);
  v1::Scene out = entry.meta;
  out.set_reference_count(static_cast<int>(entry.references.size()));
  out.set_light_count(static_cast<int>(entry.lights.size()));
  out.set_viewer_count(entry.viewers);
  return out;
}

std::vector<v1::Scene> SceneStore::List() const {
  std::vector<std::shared_ptr<SceneEntry>> entries;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [id, e] : scenes_) entries.push_back(e);
  }
  std::vector<v1::Scene> out;
  for (const auto& e : entries) out.push_back(Describe(*e));
  return out;
}

Status SceneStore::DeleteScene(const std::string& id) {
  std::string retired;  // the renamed directory, removed at the end (slow for big scenes)
  for (;;) {
    RELIGHT_ASSIGN_OR_RETURN(std::shared_ptr<SceneEntry> entry, Find(id));
    // After the scene's mutation in progress (an upload's commit, a light edit), whose files are
    // then deleted with the rest; every later mutation finds `deleted` and answers NOT_FOUND, so
    // none writes into the directory of a deleted scene (or of a new scene with the same id).
    // Lock order: scene_store.h.
    std::unique_lock<std::mutex> mutation = WaitForMutation(*entry);
    {
      std::lock_guard<std::mutex> lock(mu_);
      auto it = scenes_.find(id);
      if (it == scenes_.end()) return SceneNotFound(id);
      if (it->second != entry) continue;  // deleted and created again meanwhile: that one
      if (entry->persistent) {
        RELIGHT_ASSIGN_OR_RETURN(retired, data_dir_.RetireScene(id));
      }
      scenes_.erase(it);
    }
    {
      std::lock_guard<std::mutex> lock(entry->mu);
      entry->deleted = true;
    }
    Emit(*entry, v1::SceneEvent::KIND_SCENE_DELETED, SceneName(id), nullptr);
    break;
  }
  data_dir_.RemoveRetired(retired);  // outside every lock: nothing waits for it
  return absl::OkStatus();
}

int64_t SceneStore::MemoryBytes() const {
  std::vector<std::shared_ptr<SceneEntry>> entries;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [id, e] : scenes_) entries.push_back(e);
  }
  int64_t total = 0;
  for (const auto& e : entries) {
    std::lock_guard<std::mutex> lock(e->mu);
    for (const auto& [r, bytes] : e->memory) total += bytes;
    total += static_cast<int64_t>(e->lights.size()) * kLightBytesPerPixel * ScenePixels(*e);
  }
  return total;
}

StatusOr<SceneStore::Reservation> SceneStore::ReserveUpload(const UploadPlan& plan,
                                                            const v1::UploadHeader& header) {
  Reservation r;
  RELIGHT_ASSIGN_OR_RETURN(r.entry, Find(plan.scene));
  r.reference = plan.reference;
  std::lock_guard<std::mutex> lock(r.entry->mu);
  if (!header.request_id().empty()) {
    auto it = r.entry->request_ids.find(header.request_id());
    if (it != r.entry->request_ids.end()) {
      if (it->second != plan.reference)
        return absl::AlreadyExistsError(absl::StrCat("header.request_id: \"", header.request_id(),
                                                     "\" already created reference \"",
                                                     ReferenceName(plan.scene, it->second), "\""));
      r.existing = r.entry->references.at(it->second);
      return r;
    }
  }
  if (r.entry->references.count(plan.reference) || r.entry->uploading.count(plan.reference))
    return absl::AlreadyExistsError(absl::StrCat(
        "reference \"", ReferenceName(plan.scene, plan.reference), "\" already exists"));
  const int count = static_cast<int>(r.entry->references.size() + r.entry->uploading.size());
  if (limits_.max_references > 0 && count >= limits_.max_references)
    return absl::ResourceExhaustedError(absl::StrCat("scene \"", SceneName(plan.scene),
                                                     "\" holds --max-references ",
                                                     limits_.max_references, " references"));
  r.entry->uploading.insert(plan.reference);
  r.reserved = true;
  return r;
}

void SceneStore::ReleaseUpload(Reservation& r) {
  if (!r.reserved || !r.entry) return;
  std::lock_guard<std::mutex> lock(r.entry->mu);
  r.entry->uploading.erase(r.reference);
  r.reserved = false;
}

std::unique_lock<std::mutex> SceneStore::WaitForMutation(SceneEntry& entry) {
  // Counted first, flagged second: a refinement that clears the flag and then finds no waiter
  // (Refine) cannot miss a mutation whose flag came before its clearing.
  entry.mutations_waiting.fetch_add(1);
  entry.preempt_refinement.store(true);
  std::unique_lock<std::mutex> mutation(entry.mutation_mu);
  entry.mutations_waiting.fetch_sub(1);
  return mutation;
}

StatusOr<std::unique_lock<std::mutex>> SceneStore::LockForMutation(SceneEntry& entry) {
  std::unique_lock<std::mutex> mutation = WaitForMutation(entry);
  std::lock_guard<std::mutex> lock(entry.mu);
  if (entry.deleted) return SceneNotFound(entry.id);  // deleted while the caller waited
  return mutation;
}

StatusOr<v1::Reference> SceneStore::CommitUpload(Reservation& r, const UploadPlan& plan,
                                                 const v1::UploadHeader& header, std::string bytes,
                                                 const ProgressFn& progress,
                                                 const std::atomic<bool>* cancel) {
  if (r.existing) return *r.existing;
  auto release = [&](Status s) {
    ReleaseUpload(r);
    return s;
  };
  StatusOr<ReferenceImage> image =
      DecodeUpload(plan, header, bytes, ReferenceName(plan.scene, plan.reference));
  if (!image.ok()) return release(image.status());
  const int width = image->width(), height = image->height();
  // The memory the reference will take: itself, and one mask (and irradiance map) per light of
  // the scene for it. Checked before preprocessing, so that a refused upload costs no work, and
  // again under the mutation lock, where a light created meanwhile counts.
  auto check_memory = [&]() -> Status {
    int64_t lights = 0;
    {
      std::lock_guard<std::mutex> lock(r.entry->mu);
      lights = static_cast<int64_t>(r.entry->lights.size());
    }
    return CheckMemory(
        absl::StrCat("reference \"", ReferenceName(plan.scene, plan.reference), "\""),
        EstimateReferenceBytes(width, height) + lights * kLightBytesPerPixel * width * height);
  };
  if (Status s = check_memory(); !s.ok()) return release(s);
  // Preprocessing (segmentation, meshes, normals, the shadow mesh: most of an upload's time) reads
  // only the new reference, so it runs before the mutation lock: light edits and refinements of
  // the scene go on meanwhile (SceneStoreTest.LightEditsGoOnWhileAnUploadPreprocesses).
  StatusOr<PreparedReference> prepared =
      r.entry->scene->PrepareReference(plan.reference, std::move(*image), progress, cancel);
  if (!prepared.ok()) return release(prepared.status());
  // The rest under the scene's mutation lock, so that a light created meanwhile is counted (its
  // masks appear only when its trace is done).
  StatusOr<std::unique_lock<std::mutex>> mutation = LockForMutation(*r.entry);
  if (!mutation.ok()) return release(mutation.status());
  if (Status s = check_memory(); !s.ok()) return release(s);
  StatusOr<v1::Reference> ref =
      AddPreparedReference(r.entry, *std::move(prepared), 0, progress, cancel);
  if (!ref.ok()) return release(ref.status());
  v1::StoredReference stored;
  *stored.mutable_header() = header;
  if (r.entry->persistent) {
    Status s = data_dir_.SaveReference(plan.scene, plan.reference, stored, bytes);
    if (!s.ok()) {
      // AddReference published it and told the observers: take it back and tell them again.
      (void)r.entry->scene->RemoveReference(plan.reference);
      {
        std::lock_guard<std::mutex> lock(r.entry->mu);
        r.entry->references.erase(plan.reference);
        r.entry->memory.erase(plan.reference);
        r.entry->uploading.erase(plan.reference);
        r.reserved = false;
      }
      Emit(*r.entry, v1::SceneEvent::KIND_REFERENCE_REMOVED,
           ReferenceName(plan.scene, plan.reference), nullptr);
      return s;
    }
  }
  {
    std::lock_guard<std::mutex> lock(r.entry->mu);
    r.entry->stored[plan.reference] = stored;
    if (!header.request_id().empty()) r.entry->request_ids[header.request_id()] = plan.reference;
    r.entry->uploading.erase(plan.reference);
    r.reserved = false;
  }
  return ref;
}

StatusOr<v1::Reference> SceneStore::AddReference(const std::shared_ptr<SceneEntry>& entry,
                                                 const std::string& id, ReferenceImage image,
                                                 int64_t masked_pixels, const ProgressFn& progress,
                                                 const std::atomic<bool>* cancel) {
  RELIGHT_ASSIGN_OR_RETURN(PreparedReference prepared,
                           entry->scene->PrepareReference(id, std::move(image), progress, cancel));
  return AddPreparedReference(entry, std::move(prepared), masked_pixels, progress, cancel);
}

StatusOr<v1::Reference> SceneStore::AddPreparedReference(const std::shared_ptr<SceneEntry>& entry,
                                                         PreparedReference prepared,
                                                         int64_t masked_pixels,
                                                         const ProgressFn& progress,
                                                         const std::atomic<bool>* cancel) {
  const std::string id = prepared.id;
  const int w = prepared.image->width(), h = prepared.image->height();
  const Camera camera = prepared.image->camera;
  RELIGHT_RETURN_IF_ERROR(entry->scene->CommitReference(std::move(prepared), progress, cancel));
  v1::Reference ref;
  ref.set_name(ReferenceName(entry->id, id));
  *ref.mutable_camera() = CameraToProto(camera);
  ref.set_masked_pixels(masked_pixels);
  for (const ReferenceInfo& info : entry->scene->References()) {
    if (info.id != id) continue;
    ref.set_components(info.components);
    ref.set_triangles(info.triangles);
    ref.set_shadow_triangles(info.shadow_triangles);
    ref.set_preprocess_ms(info.preprocess_ms);
  }
  {
    std::lock_guard<std::mutex> lock(entry->mu);
    entry->references[id] = ref;
    entry->memory[id] = EstimateReferenceBytes(w, h);
  }
  Emit(*entry, v1::SceneEvent::KIND_REFERENCE_ADDED, ref.name(), nullptr);
  return ref;
}

Status SceneStore::DeleteReference(const ReferenceId& id, const std::atomic<bool>* cancel) {
  RELIGHT_ASSIGN_OR_RETURN(std::shared_ptr<SceneEntry> entry, Find(id.scene));
  RELIGHT_ASSIGN_OR_RETURN(std::unique_lock<std::mutex> mutation, LockForMutation(*entry));
  {
    std::lock_guard<std::mutex> lock(entry->mu);
    if (!entry->references.count(id.reference))
      return absl::NotFoundError(
          absl::StrCat("reference \"", ReferenceName(id.scene, id.reference), "\" not found"));
  }
  RELIGHT_RETURN_IF_ERROR(entry->scene->RemoveReference(id.reference, cancel, [&]() -> Status {
    if (!entry->persistent) return absl::OkStatus();
    return data_dir_.DeleteReference(id.scene, id.reference);
  }));
  {
    std::lock_guard<std::mutex> lock(entry->mu);
    entry->references.erase(id.reference);
    entry->memory.erase(id.reference);
    auto it = entry->stored.find(id.reference);
    if (it != entry->stored.end()) {
      entry->request_ids.erase(it->second.header().request_id());
      entry->stored.erase(it);
    }
  }
  Emit(*entry, v1::SceneEvent::KIND_REFERENCE_REMOVED, ReferenceName(id.scene, id.reference),
       nullptr);
  return absl::OkStatus();
}

StatusOr<std::vector<v1::Reference>> SceneStore::ListReferences(const std::string& scene) const {
  RELIGHT_ASSIGN_OR_RETURN(std::shared_ptr<SceneEntry> entry, Find(scene));
  std::lock_guard<std::mutex> lock(entry->mu);
  std::vector<v1::Reference> out;
  for (const auto& [id, ref] : entry->references) out.push_back(ref);
  return out;
}

Status SceneStore::PersistLights(SceneEntry& entry) {
  if (!entry.persistent) return absl::OkStatus();
  v1::StoredLights stored;
  {
    std::lock_guard<std::mutex> lock(entry.mu);
    for (const auto& [id, light] : entry.lights) *stored.add_lights() = light;
  }
  return data_dir_.SaveLights(entry.id, stored);
}

// Caller holds entry.mutation_mu.
StatusOr<v1::LightChange> SceneStore::ApplyLight(SceneEntry& entry, const LightEditPlan& plan,
                                                 const std::atomic<bool>* cancel) {
  ++light_edits_running;
  StatusOr<LightUpdateStats> traced =
      entry.scene->SetLight(plan.light_id, plan.light, plan.budget, cancel);
  --light_edits_running;
  if (absl::IsCancelled(traced.status())) ++light_edits_cancelled;
  RELIGHT_ASSIGN_OR_RETURN(LightUpdateStats stats, std::move(traced));
  v1::LightChange change;
  *change.mutable_light() = LightToProto(plan.light, LightName(plan.scene, plan.light_id));
  *change.mutable_stats() = StatsToProto(stats);
  std::lock_guard<std::mutex> lock(entry.mu);
  entry.lights[plan.light_id] = change.light();
  ++entry.light_edits[plan.light_id];
  return change;
}

void SceneStore::SetRefinementScheduler(Scheduler schedule, std::chrono::milliseconds delay) {
  schedule_ = std::move(schedule);
  refine_delay_ = delay;
}

void SceneStore::MaybeScheduleRefinement(const std::shared_ptr<SceneEntry>& entry,
                                         const std::string& light_id,
                                         const v1::LightChange& change) {
  if (!schedule_ || !change.stats().approximate()) return;
  int64_t edit = 0;
  {
    std::lock_guard<std::mutex> lock(entry->mu);
    edit = entry->light_edits[light_id];
  }
  ScheduleRefinement(entry, light_id, edit);
}

void SceneStore::StopRefinements() {
  refinements_stopped_.store(true);
  std::lock_guard<std::mutex> lock(mu_);
  for (const auto& [id, entry] : scenes_) entry->preempt_refinement.store(true);
}

void SceneStore::AnnounceStopping() {
  stopping_.store(true);  // before the events: Subscribe checks it under the entry's mu
  std::vector<std::shared_ptr<SceneEntry>> entries;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [id, entry] : scenes_) entries.push_back(entry);
  }
  for (const auto& entry : entries) Emit(*entry, v1::SceneEvent::KIND_SERVER_STOPPING, "", nullptr);
}

void SceneStore::ScheduleRefinement(const std::shared_ptr<SceneEntry>& entry,
                                    const std::string& light_id, int64_t edit) {
  if (refinements_stopped_.load()) return;
  // The store outlives the pool that runs the task (relightd_main); the entry may not.
  schedule_(refine_delay_, [this, weak = std::weak_ptr<SceneEntry>(entry), light_id, edit] {
    if (std::shared_ptr<SceneEntry> e = weak.lock()) Refine(e, light_id, edit);
  });
}

void SceneStore::Refine(const std::shared_ptr<SceneEntry>& entry, const std::string& light_id,
                        int64_t edit) {
  v1::Light light;
  bool preempted = false;
  // Still this light's latest edit, of a light that exists, in a live scene? (entry->mu held.)
  // Otherwise the task ends: a later edit schedules its own refinement.
  auto current = [&] {
    const auto it = entry->light_edits.find(light_id);
    return !entry->deleted && entry->lights.count(light_id) > 0 && it != entry->light_edits.end() &&
           it->second == edit;
  };
  {
    // Checked before the lock as well: a task of an outdated edit would otherwise be asked
    // again every refine_delay_ for as long as the scene stays busy, one chain per edit.
    std::lock_guard<std::mutex> lock(entry->mu);
    if (!current()) return;
  }
  {
    // Never waits for the lock: a refinement blocked behind another scene change (or another
    // refinement) would hold a pool thread, and with every thread so held the edit that should
    // preempt the running refinement could not even start. It is asked again later instead.
    std::unique_lock<std::mutex> mutation(entry->mutation_mu, std::try_to_lock);
    if (!mutation.owns_lock()) {
      ScheduleRefinement(entry, light_id, edit);
      return;
    }
    {
      std::lock_guard<std::mutex> lock(entry->mu);
      if (!current()) return;  // deleted or edited meanwhile
      auto it = entry->lights.find(light_id);
      light = it->second;
    }
    // Cleared, then the waiters counted (WaitForMutation raises the flag after counting itself):
    // a mutation already waiting is seen here, a later one raises the flag during the retrace.
    entry->preempt_refinement.store(false);
    StatusOr<LightUpdateStats> stats = absl::CancelledError("a mutation is waiting");
    if (entry->mutations_waiting.load() == 0 && !refinements_stopped_.load()) {
      ++refinements_running;
      stats = entry->scene->RefineLight(light_id, {}, &entry->preempt_refinement);
      --refinements_running;
    }
    if (absl::IsCancelled(stats.status())) {
      preempted = true;
      ++refinements_preempted;  // before the lock is released: the preempting edit sees it
    } else if (!stats.ok()) {
      LogWarning(absl::StrCat("refining ", light.name(), ": ", stats.status().message()));
      return;
    } else if (stats->retraced) {
      LogInfo(absl::StrCat("refined ", light.name(), ": exact visibility, ", stats->rays_traced,
                           " rays in ", stats->milliseconds, " ms"));
      Emit(*entry, v1::SceneEvent::KIND_LIGHT_UPDATED, light.name(), &light);
    }
  }
  if (preempted) {
    // After the mutations that preempted it; if one of them edits this light, the edit count
    // differs by then and this refinement is dropped.
    ScheduleRefinement(entry, light_id, edit);
  }
}

StatusOr<v1::LightChange> SceneStore::CreateLight(const LightEditPlan& plan,
                                                  const std::atomic<bool>* cancel) {
  return EditLight(plan, /*create=*/true, cancel);
}

StatusOr<v1::LightChange> SceneStore::UpdateLight(const LightEditPlan& plan,
                                                  const std::atomic<bool>* cancel) {
  return EditLight(plan, /*create=*/false, cancel);
}

StatusOr<v1::LightChange> SceneStore::EditLight(const LightEditPlan& plan, bool create,
                                                const std::atomic<bool>* cancel) {
  RELIGHT_ASSIGN_OR_RETURN(std::shared_ptr<SceneEntry> entry, Find(plan.scene));
  v1::LightChange change;
  {
    RELIGHT_ASSIGN_OR_RETURN(std::unique_lock<std::mutex> mutation, LockForMutation(*entry));
    int64_t pixels = 0;
    {
      std::lock_guard<std::mutex> lock(entry->mu);
      const bool exists = entry->lights.count(plan.light_id) > 0;
      if (create && exists)
        return absl::AlreadyExistsError(
            absl::StrCat("light \"", LightName(plan.scene, plan.light_id), "\" already exists"));
      if (!create && !exists)
        return absl::NotFoundError(
            absl::StrCat("light \"", LightName(plan.scene, plan.light_id), "\" not found"));
      if (create && limits_.max_lights > 0 &&
          entry->lights.size() >= static_cast<size_t>(limits_.max_lights))
        return absl::ResourceExhaustedError(absl::StrCat("scene \"", SceneName(plan.scene),
                                                         "\" holds --max-lights ",
                                                         limits_.max_lights, " lights"));
      pixels = ScenePixels(*entry);
    }
    // A new light keeps a mask (and an irradiance map) per reference pixel of the scene. Checked
    // under the scene's mutation lock (its references cannot change meanwhile); MemoryBytes takes
    // each scene's entry lock itself.
    if (create)
      RELIGHT_RETURN_IF_ERROR(
          CheckMemory(absl::StrCat("light \"", LightName(plan.scene, plan.light_id), "\""),
                      kLightBytesPerPixel * pixels));
    RELIGHT_ASSIGN_OR_RETURN(change, ApplyLight(*entry, plan, cancel));
    // Applied: the observers hear of it whatever the disk says (they see the scene as it is).
    const Status persisted = PersistLights(*entry);
    Emit(*entry, create ? v1::SceneEvent::KIND_LIGHT_CREATED : v1::SceneEvent::KIND_LIGHT_UPDATED,
         change.light().name(), &change.light());
    RELIGHT_RETURN_IF_ERROR(NotPersisted(persisted, change.light().name()));
  }
  MaybeScheduleRefinement(entry, plan.light_id, change);
  return change;
}

Status SceneStore::DeleteLight(const LightId& id) {
  RELIGHT_ASSIGN_OR_RETURN(std::shared_ptr<SceneEntry> entry, Find(id.scene));
  {
    RELIGHT_ASSIGN_OR_RETURN(std::unique_lock<std::mutex> mutation, LockForMutation(*entry));
    {
      std::lock_guard<std::mutex> lock(entry->mu);
      if (!entry->lights.count(id.light))
        return absl::NotFoundError(
            absl::StrCat("light \"", LightName(id.scene, id.light), "\" not found"));
    }
    RELIGHT_RETURN_IF_ERROR(entry->scene->RemoveLight(id.light));
    {
      std::lock_guard<std::mutex> lock(entry->mu);
      entry->lights.erase(id.light);
    }
    const Status persisted = PersistLights(*entry);
    Emit(*entry, v1::SceneEvent::KIND_LIGHT_DELETED, LightName(id.scene, id.light), nullptr);
    RELIGHT_RETURN_IF_ERROR(NotPersisted(persisted, LightName(id.scene, id.light)));
  }
  return absl::OkStatus();
}

StatusOr<std::vector<v1::Light>> SceneStore::ListLights(const std::string& scene) const {
  RELIGHT_ASSIGN_OR_RETURN(std::shared_ptr<SceneEntry> entry, Find(scene));
  std::lock_guard<std::mutex> lock(entry->mu);
  std::vector<v1::Light> out;
  for (const auto& [id, light] : entry->lights) out.push_back(light);
  return out;
}

StatusOr<Frame> SceneStore::Render(const SceneEntry& entry, const Camera& camera,
                                   const RenderOptions& options) const {
  {
    std::lock_guard<std::mutex> lock(entry.mu);
    if (entry.deleted) return SceneNotFound(entry.id);
    if (entry.references.empty())
      return absl::FailedPreconditionError(absl::StrCat(
          "scene \"", SceneName(entry.id), "\" has no references yet: upload one first"));
  }
  return entry.scene->Render(camera, options);
}

Status SceneStore::Subscribe(SceneEntry& entry, std::weak_ptr<SceneObserver> observer) {
  std::lock_guard<std::mutex> lock(entry.mu);
  // DeleteScene sets `deleted` under entry.mu before it emits SCENE_DELETED to the observers it
  // finds then: an observer added later would never hear of the deletion.
  if (entry.deleted) return SceneNotFound(entry.id);
  // After AnnounceStopping's flag (its events collect the observers under this mu: a subscriber
  // either is among them or sees the flag).
  if (stopping_.load()) return absl::UnavailableError("the server is shutting down");
  entry.observers.push_back(std::move(observer));
  return absl::OkStatus();
}

void SceneStore::Unsubscribe(SceneEntry& entry, const SceneObserver* observer) {
  std::lock_guard<std::mutex> lock(entry.mu);
  auto& obs = entry.observers;
  obs.erase(std::remove_if(obs.begin(), obs.end(),
                           [&](const std::weak_ptr<SceneObserver>& w) {
                             auto s = w.lock();
                             return !s || s.get() == observer;
                           }),
            obs.end());
}

void SceneStore::Emit(SceneEntry& entry, v1::SceneEvent::Kind kind, const std::string& resource,
                      const v1::Light* light) {
  v1::SceneEvent event;
  std::vector<std::shared_ptr<SceneObserver>> targets;
  {
    std::lock_guard<std::mutex> lock(entry.mu);
    event.set_sequence(++entry.event_sequence);
    for (const auto& w : entry.observers)
      if (auto s = w.lock()) targets.push_back(std::move(s));
  }
  event.set_kind(kind);
  event.set_resource(resource);
  event.set_time_unix_us(NowUnixUs());
  if (light) *event.mutable_light() = *light;
  for (const auto& t : targets) t->OnSceneEvent(event);
}

Status SceneStore::AcquireUploadBytes(int64_t bytes) {
  const int64_t now = upload_bytes_inflight += bytes;
  const int64_t limit = limits_.max_upload_inflight_mb * 1024 * 1024;
  if (limits_.max_upload_inflight_mb > 0 && now > limit) {
    upload_bytes_inflight -= bytes;
    return absl::ResourceExhaustedError(absl::StrCat(
        "header.size_bytes: ", bytes, " more bytes would put the uploads in memory over ",
        "--max-upload-inflight-mb ", limits_.max_upload_inflight_mb, "; retry later"));
  }
  return absl::OkStatus();
}

void SceneStore::ReleaseUploadBytes(int64_t bytes) { upload_bytes_inflight -= bytes; }

Status SceneStore::AcquireViewer() {
  const int now = ++active_viewers_;
  if (limits_.max_viewers > 0 && now > limits_.max_viewers) {
    --active_viewers_;
    return absl::ResourceExhaustedError(
        absl::StrCat("the server streams to --max-viewers ", limits_.max_viewers, " viewers"));
  }
  return absl::OkStatus();
}

void SceneStore::ReleaseViewer() { --active_viewers_; }

Status SceneStore::AcquireWatcher() {
  const int now = ++watchers_admitted_;
  if (limits_.max_watchers > 0 && now > limits_.max_watchers) {
    --watchers_admitted_;
    return absl::ResourceExhaustedError(absl::StrCat("the server streams events to --max-watchers ",
                                                     limits_.max_watchers, " watchers"));
  }
  return absl::OkStatus();
}

void SceneStore::ReleaseWatcher() { --watchers_admitted_; }

void SceneStore::ViewerJoined(SceneEntry& entry, int delta) {
  std::lock_guard<std::mutex> lock(entry.mu);
  entry.viewers += delta;
}

v1::ServerStats SceneStore::Stats() const {
  v1::ServerStats s;
  std::vector<std::shared_ptr<SceneEntry>> entries;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [id, e] : scenes_) entries.push_back(e);
  }
  s.set_scenes(static_cast<int>(entries.size()));
  int refs = 0, lights = 0, queued = 0;
  for (const auto& e : entries) {
    queued += static_cast<int>(e->mutations->waiting());
    std::lock_guard<std::mutex> lock(e->mu);
    refs += static_cast<int>(e->references.size());
    lights += static_cast<int>(e->lights.size());
  }
  s.set_mutations_queued(queued);
  s.set_references(refs);
  s.set_lights(lights);
  s.set_active_viewers(active_viewers_.load());
  s.set_active_watchers(active_watchers.load());
  s.set_active_uploads(active_uploads.load());
  s.set_upload_bytes_inflight(upload_bytes_inflight.load());
  s.set_refinements_running(refinements_running.load());
  s.set_refinements_preempted(refinements_preempted.load());
  s.set_light_edits_cancelled(light_edits_cancelled.load());
  s.set_light_edits_running(light_edits_running.load());
  s.set_frames_sent(frames_sent.load());
  s.set_frames_dropped(frames_dropped.load());
  s.set_memory_bytes(MemoryBytes());
  s.set_uptime_s(std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count());
  return s;
}

}  // namespace relight::server
