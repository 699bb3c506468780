#include "server/service.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <span>
#include <type_traits>

#include "server/frame_encoder.h"
#include "server/names.h"
#include "server/status_mapping.h"
#include "server/upload_stream.h"
#include "server/view_stream.h"
#include "server/watch_stream.h"

namespace relight::server {
namespace {

// A unary call's reactor whose cancellation (the client cancelled, or its deadline passed) long
// work can poll: a light edit's trace stops at it (Scene::SetLight). gRPC calls OnDone only after
// Finish, so the flag outlives every reader, which all run before Finish.
class PoolReactor final : public grpc::ServerUnaryReactor {
 public:
  void OnCancel() override { cancelled_.store(true); }
  void OnDone() override { delete this; }
  const std::atomic<bool>* cancelled() const { return &cancelled_; }
  // Before queued work starts: a call the client gave up on ends CANCELLED without running it.
  bool FinishIfCancelled() {
    if (!cancelled_.load()) return false;
    Finish(grpc::Status(grpc::StatusCode::CANCELLED, "cancelled by the client"));
    return true;
  }

 private:
  std::atomic<bool> cancelled_{false};
};

// Runs `work` on the pool and finishes the unary call with its status. `work` takes no argument,
// or the call's cancellation flag.
template <typename Work>
grpc::ServerUnaryReactor* OnPool(WorkerPool* pool, Work work) {
  auto* reactor = new PoolReactor;
  pool->Submit([reactor, work = std::move(work)]() mutable {
    if (reactor->FinishIfCancelled()) return;
    if constexpr (std::is_invocable_v<Work&, const std::atomic<bool>*>)
      reactor->Finish(ToGrpcStatus(work(reactor->cancelled())));
    else
      reactor->Finish(ToGrpcStatus(work()));
  });
  return reactor;
}

const std::string& SceneOf(const std::string& scene_id) { return scene_id; }
template <typename Plan>
const std::string& SceneOf(const Plan& plan) {
  return plan.scene;
}

// Which bound a queued mutation gets: light edits wait behind at most --max-queued-edits others;
// deletions behind twice as many, so that a flood of edits never locks out deleting their scene,
// reference or light (the bound counts every waiting mutation, a viewer's edits included).
enum class QueueBound { kEdit, kDeletion };

// A unary mutation of one scene: `validate` (returning a plan that names the scene) runs on the
// pool; `apply(plan, cancel)` then runs on the scene's SerialQueue after the scene's earlier
// mutations, so that a mutation waiting for another holds no pool thread.
template <typename Validate, typename Apply>
grpc::ServerUnaryReactor* OnSceneQueue(WorkerPool* pool, SceneStore* store, QueueBound bound,
                                       Validate validate, Apply apply) {
  auto* reactor = new PoolReactor;
  pool->Submit([reactor, pool, store, bound, validate = std::move(validate),
                apply = std::move(apply)]() mutable {
    if (reactor->FinishIfCancelled()) return;
    auto plan = validate();
    if (!plan.ok()) {
      reactor->Finish(ToGrpcStatus(plan.status()));
      return;
    }
    StatusOr<std::shared_ptr<SceneEntry>> entry = store->Find(SceneOf(*plan));
    if (!entry.ok()) {
      reactor->Finish(ToGrpcStatus(entry.status()));
      return;
    }
    const int64_t limit = std::max(0, store->limits().max_queued_edits);
    const int64_t max_waiting = bound == QueueBound::kDeletion ? 2 * limit : limit;
    const bool queued = (*entry)->mutations->Post(
        pool,
        [reactor, apply = std::move(apply), plan = *std::move(plan)]() mutable {
          if (reactor->FinishIfCancelled()) return;
          reactor->Finish(ToGrpcStatus(apply(plan, reactor->cancelled())));
        },
        static_cast<size_t>(max_waiting));
    if (!queued)
      reactor->Finish(ToGrpcStatus(absl::ResourceExhaustedError(
          absl::StrCat("scene \"", SceneName((*entry)->id), "\" has ", max_waiting,
                       " mutations waiting (--max-queued-edits ", limit, "); retry later"))));
  });
  return reactor;
}

// The core names a missing reference or light by its id; the API names resources in full
// ("scenes/s/lights/l"). `s` NOT_FOUND from a query of `entry`: the first of `references` and
// `lights` the scene does not hold, by its full name (`s` itself if all exist now: they were
// created meanwhile).
Status NamedNotFound(Status s, const SceneEntry& entry, std::span<const std::string> references,
                     std::span<const std::string> lights) {
  if (!absl::IsNotFound(s)) return s;
  std::lock_guard<std::mutex> lock(entry.mu);
  for (const std::string& r : references)
    if (!entry.references.count(r))
      return absl::NotFoundError(
          absl::StrCat("reference \"", ReferenceName(entry.id, r), "\" not found"));
  for (const std::string& l : lights)
    if (!entry.lights.count(l))
      return absl::NotFoundError(absl::StrCat("light \"", LightName(entry.id, l), "\" not found"));
  return s;
}

int64_t NowUnixUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

}  // namespace

grpc::ServerUnaryReactor* RelightService::CreateScene(grpc::CallbackServerContext*,
                                                      const v1::CreateSceneRequest* request,
                                                      v1::Scene* response) {
  return OnPool(pool_, [this, request, response]() -> Status {
    RELIGHT_RETURN_IF_ERROR(ValidateCreateScene(*request));
    RELIGHT_ASSIGN_OR_RETURN(*response,
                             store_->CreateScene(request->scene_id(), request->display_name()));
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* RelightService::GetScene(grpc::CallbackServerContext*,
                                                   const v1::GetSceneRequest* request,
                                                   v1::Scene* response) {
  return OnPool(pool_, [this, request, response]() -> Status {
    RELIGHT_ASSIGN_OR_RETURN(std::string id, ValidateGetScene(*request));
    RELIGHT_ASSIGN_OR_RETURN(std::shared_ptr<SceneEntry> entry, store_->Find(id));
    *response = store_->Describe(*entry);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* RelightService::ListScenes(grpc::CallbackServerContext*,
                                                     const v1::ListScenesRequest*,
                                                     v1::ListScenesResponse* response) {
  return OnPool(pool_, [this, response]() -> Status {
    for (v1::Scene& s : store_->List()) *response->add_scenes() = std::move(s);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* RelightService::DeleteScene(grpc::CallbackServerContext*,
                                                      const v1::DeleteSceneRequest* request,
                                                      v1::DeleteSceneResponse*) {
  return OnSceneQueue(
      pool_, store_, QueueBound::kDeletion, [request] { return ValidateDeleteScene(*request); },
      [this](const std::string& id, const std::atomic<bool>*) { return store_->DeleteScene(id); });
}

grpc::ServerBidiReactor<v1::UploadReferenceRequest, v1::UploadReferenceResponse>*
RelightService::UploadReference(grpc::CallbackServerContext* ctx) {
  return NewUploadReactor(ctx, store_, pool_);
}

grpc::ServerUnaryReactor* RelightService::ListReferences(grpc::CallbackServerContext*,
                                                         const v1::ListReferencesRequest* request,
                                                         v1::ListReferencesResponse* response) {
  return OnPool(pool_, [this, request, response]() -> Status {
    RELIGHT_ASSIGN_OR_RETURN(std::string id, ValidateListReferences(*request));
    RELIGHT_ASSIGN_OR_RETURN(std::vector<v1::Reference> refs, store_->ListReferences(id));
    for (auto& r : refs) *response->add_references() = std::move(r);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* RelightService::DeleteReference(grpc::CallbackServerContext*,
                                                          const v1::DeleteReferenceRequest* request,
                                                          v1::DeleteReferenceResponse*) {
  return OnSceneQueue(
      pool_, store_, QueueBound::kDeletion, [request] { return ValidateDeleteReference(*request); },
      [this](const ReferenceId& id, const std::atomic<bool>* cancel) {
        return store_->DeleteReference(id, cancel);
      });
}

grpc::ServerUnaryReactor* RelightService::CreateLight(grpc::CallbackServerContext*,
                                                      const v1::CreateLightRequest* request,
                                                      v1::LightChange* response) {
  return OnSceneQueue(
      pool_, store_, QueueBound::kEdit, [request] { return ValidateCreateLight(*request); },
      [this, response](const LightEditPlan& plan, const std::atomic<bool>* cancel) -> Status {
        RELIGHT_ASSIGN_OR_RETURN(*response, store_->CreateLight(plan, cancel));
        return absl::OkStatus();
      });
}

grpc::ServerUnaryReactor* RelightService::UpdateLight(grpc::CallbackServerContext*,
                                                      const v1::UpdateLightRequest* request,
                                                      v1::LightChange* response) {
  return OnSceneQueue(
      pool_, store_, QueueBound::kEdit, [request] { return ValidateUpdateLight(*request); },
      [this, response](const LightEditPlan& plan, const std::atomic<bool>* cancel) -> Status {
        RELIGHT_ASSIGN_OR_RETURN(*response, store_->UpdateLight(plan, cancel));
        return absl::OkStatus();
      });
}

grpc::ServerUnaryReactor* RelightService::DeleteLight(grpc::CallbackServerContext*,
                                                      const v1::DeleteLightRequest* request,
                                                      v1::DeleteLightResponse*) {
  return OnSceneQueue(
      pool_, store_, QueueBound::kDeletion, [request] { return ValidateDeleteLight(*request); },
      [this](const LightId& id, const std::atomic<bool>*) { return store_->DeleteLight(id); });
}

grpc::ServerUnaryReactor* RelightService::ListLights(grpc::CallbackServerContext*,
                                                     const v1::ListLightsRequest* request,
                                                     v1::ListLightsResponse* response) {
  return OnPool(pool_, [this, request, response]() -> Status {
    RELIGHT_ASSIGN_OR_RETURN(std::string id, ValidateListLights(*request));
    RELIGHT_ASSIGN_OR_RETURN(std::vector<v1::Light> lights, store_->ListLights(id));
    for (auto& l : lights) *response->add_lights() = std::move(l);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* RelightService::GetVisibilityMask(
    grpc::CallbackServerContext*, const v1::GetVisibilityMaskRequest* request,
    v1::VisibilityMask* response) {
  return OnPool(pool_, [this, request, response]() -> Status {
    RELIGHT_ASSIGN_OR_RETURN(MaskPlan plan, ValidateGetVisibilityMask(*request));
    RELIGHT_ASSIGN_OR_RETURN(std::shared_ptr<SceneEntry> entry, store_->Find(plan.scene));
    StatusOr<cv::Mat1f> found = entry->scene->VisibilityMask(plan.reference, plan.light);
    if (!found.ok()) {
      return NamedNotFound(found.status(), *entry, std::span<const std::string>(&plan.reference, 1),
                           std::span<const std::string>(&plan.light, 1));
    }
    const cv::Mat1f& mask = *found;
    response->set_width(mask.cols);
    response->set_height(mask.rows);
    std::string values(static_cast<size_t>(mask.total()) * sizeof(float), '\0');
    char* out = values.data();
    for (int v = 0; v < mask.rows; ++v) {
      std::memcpy(out, mask.ptr<float>(v), sizeof(float) * mask.cols);  // little-endian host
      out += sizeof(float) * mask.cols;
    }
    response->set_values(std::move(values));
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* RelightService::QueryVisibility(grpc::CallbackServerContext*,
                                                          const v1::QueryVisibilityRequest* request,
                                                          v1::QueryVisibilityResponse* response) {
  return OnPool(pool_, [this, request, response]() -> Status {
    RELIGHT_ASSIGN_OR_RETURN(QueryPlan plan, ValidateQueryVisibility(*request));
    RELIGHT_ASSIGN_OR_RETURN(std::shared_ptr<SceneEntry> entry, store_->Find(plan.scene));
    // The bounds on this snapshot name the fields; QueryPoints checks the ray bound again on the
    // lights it traces (a light edited in between into one of more samples is refused there).
    const std::map<std::string, Light> lights = entry->scene->Lights();
    if (plan.light_ids.empty())
      for (const auto& [id, light] : lights) plan.light_ids.push_back(id);
    RELIGHT_RETURN_IF_ERROR(CheckQueryWork(plan, lights));
    StatusOr<std::vector<float>> answered =
        entry->scene->QueryPoints(plan.points, plan.light_ids, kMaxQueryRays);
    if (!answered.ok()) return NamedNotFound(answered.status(), *entry, {}, plan.light_ids);
    const std::vector<float>& vis = *answered;
    for (const auto& id : plan.light_ids)
      response->add_lights(absl::StrCat("scenes/", plan.scene, "/lights/", id));
    response->mutable_visibility()->Assign(vis.begin(), vis.end());
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* RelightService::RenderView(grpc::CallbackServerContext*,
                                                     const v1::RenderViewRequest* request,
                                                     v1::Frame* response) {
  return OnPool(pool_, [this, request, response]() -> Status {
    RELIGHT_ASSIGN_OR_RETURN(ViewPlan plan, ValidateRenderView(*request, store_->limits()));
    RELIGHT_ASSIGN_OR_RETURN(std::shared_ptr<SceneEntry> entry, store_->Find(plan.scene));
    EncodedFrameInfo info;
    info.render_start_unix_us = NowUnixUs();
    info.jpeg_quality = plan.render.jpeg_quality;
    RELIGHT_ASSIGN_OR_RETURN(Frame frame, store_->Render(*entry, plan.camera, plan.render.options));
    RELIGHT_ASSIGN_OR_RETURN(std::vector<v1::Frame> chunks,
                             EncodeFrame(frame, plan.render, info, 0));
    *response = std::move(chunks[0]);
    return absl::OkStatus();
  });
}

grpc::ServerBidiReactor<v1::ViewRequest, v1::ViewResponse>* RelightService::StreamViews(
    grpc::CallbackServerContext* ctx) {
  return NewViewReactor(ctx, store_, pool_);
}

grpc::ServerWriteReactor<v1::SceneEvent>* RelightService::WatchScene(
    grpc::CallbackServerContext* ctx, const v1::WatchSceneRequest* request) {
  return NewWatchReactor(ctx, request, store_, pool_);
}

grpc::ServerUnaryReactor* RelightService::GetServerStats(grpc::CallbackServerContext* ctx,
                                                         const v1::GetServerStatsRequest*,
                                                         v1::ServerStats* response) {
  grpc::ServerUnaryReactor* reactor = ctx->DefaultReactor();
  *response = store_->Stats();  // counters only: cheap, no pool needed
  reactor->Finish(grpc::Status::OK);
  return reactor;
}

}  // namespace relight::server
