#include "server/view_stream.h"

#include <atomic>
#include <chrono>
#include <deque>
#include <mutex>
#include <optional>
#include <set>
#include <string>

#include "core/log.h"
#include "server/frame_encoder.h"
#include "server/names.h"
#include "server/stalled_write.h"
#include "server/status_mapping.h"

namespace relight::server {
namespace {

using Reactor = grpc::ServerBidiReactor<v1::ViewRequest, v1::ViewResponse>;
using Clock = std::chrono::steady_clock;

int64_t NowUnixUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::atomic<int64_t> g_next_viewer_id{1};

class ViewSession final : public SceneObserver, public std::enable_shared_from_this<ViewSession> {
 public:
  ViewSession(SceneStore* store, WorkerPool* pool, Reactor* reactor,
              grpc::CallbackServerContext* ctx)
      : store_(store), pool_(pool), id_(g_next_viewer_id++), ctx_(ctx), reactor_(reactor) {}

  // Admission against --max-viewers happens when the stream opens, before its first message: a
  // stream beyond it ends RESOURCE_EXHAUSTED at once; an admitted one holds its slot until it ends.
  void Start() {
    std::lock_guard<std::mutex> lock(mu_);
    Status admitted = store_->AcquireViewer();
    if (!admitted.ok()) return RequestFinish(ToGrpcStatus(admitted));
    admitted_ = true;
    reactor_->StartRead(&in_);
    // A stream that never says which scene it views would hold its slot for ever.
    if (const int s = store_->limits().viewer_open_timeout_s; s > 0) {
      pool_->SubmitAfter(std::chrono::seconds(s), [weak = weak_from_this()] {
        if (auto self = weak.lock()) self->OnOpenTimeout();
      });
    }
  }

  void OnOpenTimeout() {
    std::lock_guard<std::mutex> lock(mu_);
    if (started_ || finish_) return;
    RequestFinish(grpc::Status(
        grpc::StatusCode::DEADLINE_EXCEEDED,
        absl::StrCat("no first message within ", store_->limits().viewer_open_timeout_s,
                     " s (--viewer-open-timeout-s); the viewer slot is freed")));
  }

  void OnRead(bool ok) {
    std::unique_lock<std::mutex> lock(mu_);
    if (finish_) return;
    if (!ok) {  // the client half-closed: stop after the write in flight
      RequestFinish(grpc::Status::OK);
      return;
    }
    const bool first = !started_;
    StatusOr<ViewUpdate> update = ValidateViewRequest(in_, first, store_->limits());
    if (!update.ok()) return RequestFinish(ToGrpcStatus(update.status()));
    if (first) {
      StatusOr<std::shared_ptr<SceneEntry>> entry = store_->Find(update->scene);
      if (!entry.ok()) return RequestFinish(ToGrpcStatus(entry.status()));
      entry_ = *entry;
      store_->ViewerJoined(*entry_, +1);
      Status subscribed = store_->Subscribe(*entry_, weak_from_this());
      if (!subscribed.ok()) return RequestFinish(ToGrpcStatus(subscribed));  // deleted meanwhile
      started_ = true;
      LogInfo(absl::StrCat("viewer ", id_, " opened on ", entry_->meta.name()));
    }
    sequence_ = in_.sequence() != 0 ? in_.sequence() : sequence_ + 1;
    bool changed = false;
    if (update->camera) {
      camera_ = *update->camera;
      camera_sequence_ = sequence_;
      changed = true;
    }
    if (update->settings) {
      plan_ = *update->settings;
      changed = true;
    }
    if (changed) BumpLocked();
    if (in_.light_edits_size() == 0) {
      reactor_->StartRead(&in_);
      return;
    }
    // Light edits trace shadow rays: on the pool, in order; the next read starts when they are
    // applied, so edits of one stream never reorder. The frames they cause count their latency
    // from now, the trace included.
    edits_received_ = Clock::now();
    applying_edits_ = true;
    edited_lights_.clear();
    for (const v1::LightEdit& e : in_.light_edits()) {
      if (e.has_create())
        edited_lights_.insert(absl::StrCat(e.create().parent(), "/lights/", e.create().light_id()));
      if (e.has_update()) edited_lights_.insert(e.update().light().name());
      if (e.has_remove()) edited_lights_.insert(e.remove().name());
    }
    // On the scene's mutation queue (SceneEntry::mutations): waiting there holds no pool thread.
    auto edits = std::make_shared<v1::ViewRequest>(in_);
    entry_->mutations->Post(pool_,
                            [self = shared_from_this(), edits] { self->ApplyEdits(*edits); });
  }

  void OnWrite(bool ok) {
    std::lock_guard<std::mutex> lock(mu_);
    write_in_flight_ = false;
    stall_.WriteDone();
    if (!ok) {
      RequestFinish(grpc::Status(grpc::StatusCode::CANCELLED, "viewer went away"));
      return;
    }
    if (out_.has_frame() && out_.frame().chunk_index() + 1 == out_.frame().chunk_count()) {
      ++frames_sent_;
      ++store_->frames_sent;
    }
    Pump();
    if (read_paused_ && control_.size() <= kMaxQueuedResults / 2 && !finish_ && reactor_) {
      read_paused_ = false;
      reactor_->StartRead(&in_);
    }
  }

  void OnCancelled() {
    cancelled_.store(true);  // a light edit tracing now stops (nothing changes)
    std::lock_guard<std::mutex> lock(mu_);
    RequestFinish(grpc::Status(grpc::StatusCode::CANCELLED, "viewer cancelled"));
  }

  void OnDone() {
    cancelled_.store(true);
    {
      std::lock_guard<std::mutex> lock(mu_);
      reactor_ = nullptr;
      pending_.clear();
      current_.clear();
    }
    if (entry_) {
      store_->Unsubscribe(*entry_, this);
      store_->ViewerJoined(*entry_, -1);
    }
    if (admitted_) store_->ReleaseViewer();
    LogInfo(absl::StrCat("viewer ", id_, " closed: ", frames_sent_, " frames sent, ",
                         frames_dropped_, " dropped"));
  }

  void OnSceneEvent(const v1::SceneEvent& event) override {
    std::lock_guard<std::mutex> lock(mu_);
    if (event.kind() == v1::SceneEvent::KIND_SCENE_DELETED) {
      cancelled_.store(true);  // a light edit of this stream tracing now stops
      RequestFinish(grpc::Status(grpc::StatusCode::ABORTED,
                                 absl::StrCat("scene \"", event.resource(), "\" was deleted")));
      return;
    }
    if (event.kind() == v1::SceneEvent::KIND_SERVER_STOPPING) {
      cancelled_.store(true);
      RequestFinish(grpc::Status(grpc::StatusCode::UNAVAILABLE, "the server is shutting down"));
      return;
    }
    // This stream's own edit (its event comes while ApplyEdits runs and names a light the message
    // edits): from when it was received; any other change from now.
    const bool own = applying_edits_ && edited_lights_.count(event.resource()) > 0;
    BumpLocked(own ? edits_received_ : Clock::now());
  }

  // After a grace once the stream was to end with a write in flight (server/stalled_write.h).
  void CheckStalledWrite() {
    std::lock_guard<std::mutex> lock(mu_);
    // reactor_ is cleared in OnDone, under mu_: while it is set the call (and ctx_) is alive, so
    // TryCancel stays under the lock (gRPC runs OnCancel on its executor, never inline here).
    if (!reactor_ || finished_ || !write_in_flight_) return;
    if (!stall_.Stalled(pool_, weak_from_this())) return;  // still draining
    LogInfo(absl::StrCat("viewer ", id_, ": no write completed in ", kStalledWriteGrace.count(),
                         " ms after the stream was to end (", finish_->error_message(),
                         "); cancelled"));
    ctx_->TryCancel();
  }

 private:
  // ---- everything below: caller holds mu_ ----
  // A change of what the viewer sees, made at `when` (the newest input: Frame latency_ms).
  void BumpLocked(Clock::time_point when = Clock::now()) {
    ++generation_;
    change_time_ = when;
    MaybeRender();
  }

  // One render at a time per viewer; the next may start while the previous frame encodes (the
  // encoder is single-threaded, the renderer uses every core: overlapping them keeps both busy).
  void MaybeRender() {
    if (finish_ || !started_ || render_running_ || !reactor_) return;
    if (encodes_running_ > kMaxEncodesOverlapped) return;
    if (rendered_generation_ != generation_) {
      LaunchRender(false);
      return;
    }
    if (plan_.StreamRefines() && refined_generation_ != generation_ &&
        refine_timer_generation_ != generation_) {
      refine_timer_generation_ = generation_;
      const int64_t gen = generation_;
      pool_->SubmitAfter(std::chrono::milliseconds(plan_.refine_delay_ms),
                         [weak = weak_from_this(), gen] {
                           if (auto self = weak.lock()) self->OnRefineTimer(gen);
                         });
    }
  }

  void OnRefineTimer(int64_t gen) {
    std::lock_guard<std::mutex> lock(mu_);
    if (gen != generation_ || render_running_ || finish_ || refined_generation_ == gen) return;
    LaunchRender(true);
  }

  void LaunchRender(bool refined) {
    render_running_ = true;
    RenderJob job{camera_, plan_, camera_sequence_, generation_, change_time_, refined};
    pool_->Submit([self = shared_from_this(), job] { self->Render(job); });
  }

  struct RenderJob {
    Camera camera;
    RenderPlan plan;
    int64_t camera_sequence;
    int64_t generation;
    Clock::time_point change_time;
    bool refined;
  };

  // On the pool, without the lock.
  void Render(const RenderJob& job) {
    EncodedFrameInfo info;
    info.camera_sequence = job.camera_sequence;
    info.refined = job.refined;
    info.jpeg_quality = job.refined ? std::max(job.plan.jpeg_quality, 98) : job.plan.jpeg_quality;
    info.render_start_unix_us = NowUnixUs();
    // The refined frame at rest is ray cast (no holes, exact occlusion: docs/views.md), whatever
    // mode the fast frames use; above kMaxRayCastFocalPixels Scene::Render warps it instead.
    RenderOptions options = job.plan.options;
    if (job.refined) options.mode = ViewMode::kRayCast;
    // Fast frames first (issue 6): while the camera or the lights move, a stream that will refine
    // at rest and did not ask for a splat draws point splats (about half the warp time, about
    // 1 dB lower; docs/api.md); the refined frame replaces it within refine_delay_ms of stillness.
    if (!job.refined && job.plan.splat_unspecified && job.plan.StreamRefines())
      options.quad_splats = false;
    StatusOr<Frame> frame = store_->Render(*entry_, job.camera, options);
    {
      std::lock_guard<std::mutex> lock(mu_);
      render_running_ = false;
      if (!frame.ok()) {
        RequestFinish(DeletionAwareStatus(frame.status()));
        return;
      }
      // Frame numbers follow render order (renders never overlap), so a smaller number is an
      // older view even if its encode finishes later.
      info.frame_number = ++frame_counter_;
      rendered_generation_ = std::max(rendered_generation_, job.generation);
      if (job.refined) refined_generation_ = job.generation;
      ++encodes_running_;
      MaybeRender();
    }
    StatusOr<std::vector<v1::Frame>> chunks =
        EncodeFrame(*frame, job.plan, info, job.plan.max_message_bytes);
    std::lock_guard<std::mutex> lock(mu_);
    --encodes_running_;
    if (!chunks.ok()) {
      RequestFinish(ToGrpcStatus(chunks.status()));
      return;
    }
    if (finish_ || !reactor_) return;
    if (info.frame_number < newest_queued_frame_) {  // a newer frame overtook this one
      ++frames_dropped_;
      ++store_->frames_dropped;
      MaybeRender();
      return;
    }
    newest_queued_frame_ = info.frame_number;
    if (!pending_.empty()) {
      ++frames_dropped_;
      ++store_->frames_dropped;
    }
    pending_.clear();
    for (v1::Frame& c : *chunks) {
      v1::ViewResponse r;
      *r.mutable_frame() = std::move(c);
      pending_.push_back(std::move(r));
    }
    pending_change_time_ = job.change_time;
    Pump();
    MaybeRender();
  }

  // A render or light edit that failed because the scene was deleted meanwhile ends the stream as
  // the deletion's event does (ABORTED; the event may still be on its way), anything else with
  // its own status. Lock order: the session's mutex, then the entry's.
  grpc::Status DeletionAwareStatus(const Status& status) {
    if (absl::IsNotFound(status)) {
      std::lock_guard<std::mutex> lock(entry_->mu);
      if (entry_->deleted)
        return grpc::Status(grpc::StatusCode::ABORTED,
                            absl::StrCat("scene \"", SceneName(entry_->id), "\" was deleted"));
    }
    return ToGrpcStatus(status);
  }

  void ApplyEdits(const v1::ViewRequest& request) {  // on the pool, without the lock
    std::vector<v1::ViewResponse> results;
    Status failed;
    // An edit names its scene; a viewer edits only the scene it views (entry_ is set by the first
    // message, before any edit runs). `parsed` (a LightEditPlan or LightId) becomes the error.
    auto require_this_scene = [&](auto& parsed, const std::string& f) {
      if (!parsed.ok() || parsed->scene == entry_->id) return;
      parsed = absl::InvalidArgumentError(absl::StrCat(
          f, ": scene \"", parsed->scene, "\" is not this stream's scene \"", entry_->id, "\""));
    };
    for (int i = 0; i < request.light_edits_size() && failed.ok(); ++i) {
      // A stream that went away applies none of its remaining edits (the one tracing stops too).
      if (cancelled_.load()) {
        failed = absl::CancelledError(absl::StrCat("light_edits[", i, "]: the viewer went away"));
        break;
      }
      const v1::LightEdit& e = request.light_edits(i);
      const std::string field = absl::StrCat("light_edits[", i, "]");
      v1::ViewResponse r;
      if (e.has_create()) {
        StatusOr<LightEditPlan> plan = ValidateCreateLight(e.create(), field + ".create");
        require_this_scene(plan, field + ".create.parent");
        StatusOr<v1::LightChange> c = plan.ok() ? store_->CreateLight(*plan, &cancelled_)
                                                : StatusOr<v1::LightChange>(plan.status());
        if (c.ok())
          *r.mutable_light_change() = std::move(*c);
        else
          failed = c.status();
      } else if (e.has_update()) {
        StatusOr<LightEditPlan> plan = ValidateUpdateLight(e.update(), field + ".update");
        require_this_scene(plan, field + ".update.light.name");
        StatusOr<v1::LightChange> c = plan.ok() ? store_->UpdateLight(*plan, &cancelled_)
                                                : StatusOr<v1::LightChange>(plan.status());
        if (c.ok())
          *r.mutable_light_change() = std::move(*c);
        else
          failed = c.status();
      } else if (e.has_remove()) {
        StatusOr<LightId> id = ValidateDeleteLight(e.remove(), field + ".remove");
        require_this_scene(id, field + ".remove.name");
        failed = id.ok() ? store_->DeleteLight(*id) : id.status();
        if (failed.ok()) r.mutable_light_change()->mutable_light()->set_name(e.remove().name());
      } else {
        failed = absl::InvalidArgumentError(field + ": one of create, update, remove must be set");
      }
      if (failed.ok()) results.push_back(std::move(r));
    }
    std::lock_guard<std::mutex> lock(mu_);
    applying_edits_ = false;
    for (auto& r : results) control_.push_back(std::move(r));
    if (!failed.ok()) {
      RequestFinish(DeletionAwareStatus(failed));
      return;
    }
    Pump();
    // A client that sends edits and reads no result would queue results without bound: past
    // kMaxQueuedResults the next read waits until the writes have drained them (OnWrite).
    if (control_.size() > kMaxQueuedResults)
      read_paused_ = true;
    else if (!finish_ && reactor_)
      reactor_->StartRead(&in_);
  }

  void RequestFinish(grpc::Status status) {
    if (!finish_) finish_ = std::move(status);
    pending_.clear();
    Pump();
    // The status goes out after the writes still queued (server/stalled_write.h: a client that
    // reads nothing is cancelled after a grace without progress, and sees CANCELLED).
    if (write_in_flight_ && !finished_) stall_.Start(pool_, weak_from_this());
  }

  // Starts the next write: the rest of the frame being written, then light-change results, then
  // the newest pending frame; or finishes when asked and nothing is in flight.
  void Pump() {
    if (!reactor_ || write_in_flight_ || finished_) return;
    if (current_.empty() && control_.empty() && !pending_.empty() && !finish_) {
      current_ = std::move(pending_);
      pending_.clear();
      current_change_time_ = pending_change_time_;
    }
    // Light-change results go out between frames, or at once when the stream is finishing (the
    // frame being written is then abandoned, and the results must not be).
    if (!control_.empty() &&
        (finish_ || current_.empty() || current_.front().frame().chunk_index() == 0)) {
      out_ = std::move(control_.front());
      control_.pop_front();
    } else if (!current_.empty() && !finish_) {
      out_ = std::move(current_.front());
      current_.pop_front();
      if (out_.frame().chunk_index() == 0) {
        out_.mutable_frame()->mutable_timings()->set_latency_ms(
            std::chrono::duration<double, std::milli>(Clock::now() - current_change_time_).count());
      }
    } else if (finish_) {
      finished_ = true;
      reactor_->Finish(*finish_);
      return;
    } else {
      return;
    }
    write_in_flight_ = true;
    reactor_->StartWrite(&out_);
  }

  SceneStore* const store_;
  WorkerPool* const pool_;
  const int64_t id_;
  grpc::CallbackServerContext* const ctx_;
  std::shared_ptr<SceneEntry> entry_;  // set once by the first message
  bool admitted_ = false;
  std::atomic<bool> cancelled_{false};  // the client cancelled, or the stream is done

  std::mutex mu_;
  Reactor* reactor_;
  v1::ViewRequest in_;
  v1::ViewResponse out_;
  bool started_ = false;
  Camera camera_;
  RenderPlan plan_;
  int64_t sequence_ = 0, camera_sequence_ = 0;
  int64_t generation_ = 0, rendered_generation_ = 0, refined_generation_ = 0,
          refine_timer_generation_ = 0;
  Clock::time_point change_time_ = Clock::now(), pending_change_time_, current_change_time_;
  // The message whose light edits ApplyEdits is applying now, and when it was received.
  bool applying_edits_ = false;
  Clock::time_point edits_received_;
  std::set<std::string> edited_lights_;  // its lights' names ("scenes/{s}/lights/{l}")
  bool render_running_ = false;
  // A render may start while this many frames encode; one that ends before the previous encode
  // does makes it one more, briefly. Bounds the frames held in memory per viewer.
  static constexpr int kMaxEncodesOverlapped = 1;
  int encodes_running_ = 0;
  int64_t newest_queued_frame_ = 0;  // frame number of the newest frame handed to the writer
  int64_t frame_counter_ = 0, frames_sent_ = 0, frames_dropped_ = 0;
  std::deque<v1::ViewResponse> pending_;  // the newest rendered frame, not started
  std::deque<v1::ViewResponse> current_;  // the rest of the frame being written
  std::deque<v1::ViewResponse> control_;  // light-change results: never dropped
  // Results queued beyond this pause reading (ApplyEdits) until half of them are written.
  static constexpr size_t kMaxQueuedResults = 256;
  bool read_paused_ = false;
  bool write_in_flight_ = false;
  std::optional<grpc::Status> finish_;
  bool finished_ = false;
  StalledWriteWatch stall_;
};

class ViewReactor final : public Reactor {
 public:
  ViewReactor(SceneStore* store, WorkerPool* pool, grpc::CallbackServerContext* ctx)
      : session_(std::make_shared<ViewSession>(store, pool, this, ctx)) {
    session_->Start();
  }
  void OnReadDone(bool ok) override { session_->OnRead(ok); }
  void OnWriteDone(bool ok) override { session_->OnWrite(ok); }
  void OnCancel() override { session_->OnCancelled(); }
  void OnDone() override {
    session_->OnDone();
    delete this;
  }

 private:
  std::shared_ptr<ViewSession> session_;
};

}  // namespace

grpc::ServerBidiReactor<v1::ViewRequest, v1::ViewResponse>* NewViewReactor(
    grpc::CallbackServerContext* ctx, SceneStore* store, WorkerPool* pool) {
  return new ViewReactor(store, pool, ctx);
}

}  // namespace relight::server
