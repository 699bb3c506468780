// RelightService: relight.v1.Relight on gRPC's callback API. Handlers validate (validation.h),
// then hand the work to the worker pool; the pool finishes the call. No handler runs Embree,
// rendering, decoding or disk I/O on a gRPC thread. Streams: upload_stream.h, view_stream.h,
// watch_stream.h.
#pragma once

#include "relight/v1/relight.grpc.pb.h"
#include "server/scene_store.h"
#include "server/worker_pool.h"

namespace relight::server {

class RelightService final : public v1::Relight::CallbackService {
 public:
  RelightService(SceneStore* store, WorkerPool* pool) : store_(store), pool_(pool) {}

  grpc::ServerUnaryReactor* CreateScene(grpc::CallbackServerContext* ctx,
                                        const v1::CreateSceneRequest* request,
                                        v1::Scene* response) override;
  grpc::ServerUnaryReactor* GetScene(grpc::CallbackServerContext* ctx,
                                     const v1::GetSceneRequest* request,
                                     v1::Scene* response) override;
  grpc::ServerUnaryReactor* ListScenes(grpc::CallbackServerContext* ctx,
                                       const v1::ListScenesRequest* request,
                                       v1::ListScenesResponse* response) override;
  grpc::ServerUnaryReactor* DeleteScene(grpc::CallbackServerContext* ctx,
                                        const v1::DeleteSceneRequest* request,
                                        v1::DeleteSceneResponse* response) override;
  grpc::ServerBidiReactor<v1::UploadReferenceRequest, v1::UploadReferenceResponse>* UploadReference(
      grpc::CallbackServerContext* ctx) override;
  grpc::ServerUnaryReactor* ListReferences(grpc::CallbackServerContext* ctx,
                                           const v1::ListReferencesRequest* request,
                                           v1::ListReferencesResponse* response) override;
  grpc::ServerUnaryReactor* DeleteReference(grpc::CallbackServerContext* ctx,
                                            const v1::DeleteReferenceRequest* request,
                                            v1::DeleteReferenceResponse* response) override;
  grpc::ServerUnaryReactor* CreateLight(grpc::CallbackServerContext* ctx,
                                        const v1::CreateLightRequest* request,
                                        v1::LightChange* response) override;
  grpc::ServerUnaryReactor* UpdateLight(grpc::CallbackServerContext* ctx,
                                        const v1::UpdateLightRequest* request,
                                        v1::LightChange* response) override;
  grpc::ServerUnaryReactor* DeleteLight(grpc::CallbackServerContext* ctx,
                                        const v1::DeleteLightRequest* request,
                                        v1::DeleteLightResponse* response) override;
  grpc::ServerUnaryReactor* ListLights(grpc::CallbackServerContext* ctx,
                                       const v1::ListLightsRequest* request,
                                       v1::ListLightsResponse* response) override;
  grpc::ServerUnaryReactor* GetVisibilityMask(grpc::CallbackServerContext* ctx,
                                              const v1::GetVisibilityMaskRequest* request,
                                              v1::VisibilityMask* response) override;
  grpc::ServerUnaryReactor* QueryVisibility(grpc::CallbackServerContext* ctx,
                                            const v1::QueryVisibilityRequest* request,
                                            v1::QueryVisibilityResponse* response) override;
  grpc::ServerUnaryReactor* RenderView(grpc::CallbackServerContext* ctx,
                                       const v1::RenderViewRequest* request,
                                       v1::Frame* response) override;
  grpc::ServerBidiReactor<v1::ViewRequest, v1::ViewResponse>* StreamViews(
      grpc::CallbackServerContext* ctx) override;
  grpc::ServerWriteReactor<v1::SceneEvent>* WatchScene(
      grpc::CallbackServerContext* ctx, const v1::WatchSceneRequest* request) override;
  grpc::ServerUnaryReactor* GetServerStats(grpc::CallbackServerContext* ctx,
                                           const v1::GetServerStatsRequest* request,
                                           v1::ServerStats* response) override;

 private:
  SceneStore* store_;
  WorkerPool* pool_;
};

}  // namespace relight::server
