// UploadReference: chunks in, progress and the reference out (relight.proto). The bytes are held
// in memory until the stream half-closes with the declared size and checksum; only then does the
// pool decode, preprocess and persist them, so an interrupted upload leaves nothing behind.
#pragma once

#include <grpcpp/grpcpp.h>

#include "relight/v1/relight.pb.h"
#include "server/scene_store.h"
#include "server/worker_pool.h"

namespace relight::server {

grpc::ServerBidiReactor<v1::UploadReferenceRequest, v1::UploadReferenceResponse>* NewUploadReactor(
    grpc::CallbackServerContext* ctx, SceneStore* store, WorkerPool* pool);

}  // namespace relight::server
