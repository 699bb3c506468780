// The one rule for server streams whose end is decided (scene deleted, watcher too far behind,
// shutdown, an error) but whose status must wait for the writes still queued: a client that reads
// nothing never completes them, and the stream would hold its slot and its (perhaps deleted) scene
// for ever. A whole kStalledWriteGrace (server/limits.h) without one write completing ends it; a
// client that still reads, however slowly, gets its results and its status.
#pragma once

#include <cstdint>
#include <memory>

#include "server/limits.h"
#include "server/worker_pool.h"

namespace relight::server {

// Every call under the session's mutex. Session::CheckStalledWrite() takes that mutex, returns
// unless a write is still in flight, and cancels the call when Stalled() says so.
class StalledWriteWatch {
 public:
  void WriteDone() { ++writes_done_; }

  // The stream is to end with a write in flight: the first call schedules the first check.
  template <class Session>
  void Start(WorkerPool* pool, std::weak_ptr<Session> session) {
    if (started_) return;
    started_ = true;
    Schedule(pool, std::move(session));
  }

  // At a check: true when no write completed in the whole grace; otherwise the next check is
  // scheduled.
  template <class Session>
  bool Stalled(WorkerPool* pool, std::weak_ptr<Session> session) {
    if (writes_done_ == writes_at_check_) return true;
    Schedule(pool, std::move(session));
    return false;
  }

 private:
  template <class Session>
  void Schedule(WorkerPool* pool, std::weak_ptr<Session> session) {
    writes_at_check_ = writes_done_;
    pool->SubmitAfter(kStalledWriteGrace, [weak = std::move(session)] {
      if (auto self = weak.lock()) self->CheckStalledWrite();
    });
  }

  bool started_ = false;
  int64_t writes_done_ = 0, writes_at_check_ = 0;
};

}  // namespace relight::server
