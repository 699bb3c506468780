#include "server/watch_stream.h"

#include <deque>
#include <mutex>
#include <optional>

#include "server/stalled_write.h"
#include "server/status_mapping.h"
#include "server/validation.h"

namespace relight::server {
namespace {

using Reactor = grpc::ServerWriteReactor<v1::SceneEvent>;
constexpr size_t kMaxQueued = 256;

class WatchSession final : public SceneObserver, public std::enable_shared_from_this<WatchSession> {
 public:
  WatchSession(SceneStore* store, WorkerPool* pool, Reactor* reactor,
               grpc::CallbackServerContext* ctx)
      : store_(store), pool_(pool), ctx_(ctx), reactor_(reactor) {}

  void Start(const v1::WatchSceneRequest& request) {
    {
      Status admitted = store_->AcquireWatcher();
      std::lock_guard<std::mutex> lock(mu_);
      if (!admitted.ok()) {
        finish_ = ToGrpcStatus(admitted);
        Pump();
        return;
      }
      admitted_ = true;
    }
    StatusOr<std::string> id = ValidateWatchScene(request);
    StatusOr<std::shared_ptr<SceneEntry>> entry =
        id.ok() ? store_->Find(*id) : StatusOr<std::shared_ptr<SceneEntry>>(id.status());
    std::lock_guard<std::mutex> lock(mu_);
    if (!entry.ok()) {
      finish_ = ToGrpcStatus(entry.status());
      Pump();
      return;
    }
    entry_ = *entry;
    Status subscribed = store_->Subscribe(*entry_, weak_from_this());
    if (!subscribed.ok()) {  // deleted between Find and Subscribe
      finish_ = ToGrpcStatus(subscribed);
      Pump();
      return;
    }
    subscribed_ = true;
    ++store_->active_watchers;  // counted once it gets events (tests wait on it)
  }

  void OnSceneEvent(const v1::SceneEvent& event) override {
    std::lock_guard<std::mutex> lock(mu_);
    if (finish_) return;
    if (queue_.size() >= kMaxQueued) {
      queue_.clear();
      finish_ = grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                             "watcher fell more than 256 events behind");
    } else {
      queue_.push_back(event);
      if (event.kind() == v1::SceneEvent::KIND_SCENE_DELETED) finish_ = grpc::Status::OK;
      if (event.kind() == v1::SceneEvent::KIND_SERVER_STOPPING)
        finish_ = grpc::Status(grpc::StatusCode::UNAVAILABLE, "the server is shutting down");
    }
    Pump();
  }

  void OnWrite(bool ok) {
    std::lock_guard<std::mutex> lock(mu_);
    write_in_flight_ = false;
    stall_.WriteDone();
    if (!ok && !finish_) {
      queue_.clear();
      finish_ = grpc::Status(grpc::StatusCode::CANCELLED, "watcher went away");
    }
    Pump();
  }

  void OnCancelled() {
    std::lock_guard<std::mutex> lock(mu_);
    queue_.clear();
    if (!finish_) finish_ = grpc::Status(grpc::StatusCode::CANCELLED, "watcher cancelled");
    Pump();
  }

  void OnDone() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      reactor_ = nullptr;
    }
    if (entry_) store_->Unsubscribe(*entry_, this);
    if (subscribed_) --store_->active_watchers;
    if (admitted_) store_->ReleaseWatcher();
  }

  // After a grace once the stream was to end with a write in flight (server/stalled_write.h).
  void CheckStalledWrite() {
    std::lock_guard<std::mutex> lock(mu_);
    if (!reactor_ || finished_ || !write_in_flight_) return;  // reactor_: the call is alive
    if (!stall_.Stalled(pool_, weak_from_this())) return;     // still draining
    ctx_->TryCancel();  // under mu_ (ctx_'s lifetime); gRPC runs OnCancel on its executor
  }

 private:
  void Pump() {  // caller holds mu_
    if (!reactor_ || write_in_flight_ || finished_) return;
    if (!queue_.empty()) {
      out_ = std::move(queue_.front());
      queue_.pop_front();
      write_in_flight_ = true;
      reactor_->StartWrite(&out_);
    } else if (finish_) {
      finished_ = true;
      reactor_->Finish(*finish_);
    }
    // The status waits for the writes still queued (server/stalled_write.h).
    if (finish_ && write_in_flight_ && !finished_) stall_.Start(pool_, weak_from_this());
  }

  SceneStore* const store_;
  WorkerPool* const pool_;
  grpc::CallbackServerContext* const ctx_;
  std::shared_ptr<SceneEntry> entry_;
  std::mutex mu_;
  Reactor* reactor_;
  std::deque<v1::SceneEvent> queue_;
  v1::SceneEvent out_;
  bool write_in_flight_ = false;
  std::optional<grpc::Status> finish_;
  bool finished_ = false;
  StalledWriteWatch stall_;
  bool admitted_ = false;    // holds a --max-watchers slot
  bool subscribed_ = false;  // counted in active_watchers
};

class WatchReactor final : public Reactor {
 public:
  WatchReactor(SceneStore* store, WorkerPool* pool, grpc::CallbackServerContext* ctx,
               const v1::WatchSceneRequest& request)
      : session_(std::make_shared<WatchSession>(store, pool, this, ctx)) {
    session_->Start(request);
  }
  void OnWriteDone(bool ok) override { session_->OnWrite(ok); }
  void OnCancel() override { session_->OnCancelled(); }
  void OnDone() override {
    session_->OnDone();
    delete this;
  }

 private:
  std::shared_ptr<WatchSession> session_;
};

}  // namespace

grpc::ServerWriteReactor<v1::SceneEvent>* NewWatchReactor(grpc::CallbackServerContext* ctx,
                                                          const v1::WatchSceneRequest* request,
                                                          SceneStore* store, WorkerPool* pool) {
  return new WatchReactor(store, pool, ctx, *request);
}

}  // namespace relight::server
