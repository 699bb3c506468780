// StreamViews: one interactive viewer (relight.proto documents the protocol).
//
// Each viewer is a ViewSession observing its scene. Every input (camera move, settings, a light or
// reference event of the scene from ANY client) bumps the session's generation; the session keeps
// at most one render of it on the worker pool and always renders the newest generation.
// Newest-frame-wins: one write in flight; a frame rendered while another is being written
// replaces the pending one (counted in ServerStats.frames_dropped). Progressive: when a generation
// has been sent and nothing changes for refine_delay_ms, one refined frame follows (lossy
// encodings only: JPEG quality 98 instead of the stream's quality).
#pragma once

#include <grpcpp/grpcpp.h>

#include "relight/v1/relight.pb.h"
#include "server/scene_store.h"
#include "server/worker_pool.h"

namespace relight::server {

grpc::ServerBidiReactor<v1::ViewRequest, v1::ViewResponse>* NewViewReactor(
    grpc::CallbackServerContext* ctx, SceneStore* store, WorkerPool* pool);

}  // namespace relight::server
