// WatchScene: a server stream of one scene's events. Events queue (at most 256 unsent; beyond
// that the watcher is ended with RESOURCE_EXHAUSTED), one write in flight.
#pragma once

#include <grpcpp/grpcpp.h>

#include "relight/v1/relight.pb.h"
#include "server/scene_store.h"
#include "server/worker_pool.h"

namespace relight::server {

grpc::ServerWriteReactor<v1::SceneEvent>* NewWatchReactor(grpc::CallbackServerContext* ctx,
                                                          const v1::WatchSceneRequest* request,
                                                          SceneStore* store, WorkerPool* pool);

}  // namespace relight::server
