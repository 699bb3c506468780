// SerialQueue: tasks that must not overlap (one scene's mutations) run one at a time, in the
// order posted, on the WorkerPool, and the queue holds a pool thread only while it runs a task.
// Each task is a pool task of its own, the next one submitted at the back of the pool's queue when
// the previous ends: a queue that never empties (clients editing one scene back to back) takes
// turns with the rest of the pool's work instead of keeping a thread.
// A mutation waiting behind a long one (an exact area-light trace can take minutes) therefore
// holds no thread: with the pool's threads parked on one scene's lock, every other scene's
// renders, frames and edits would wait too.
#pragma once

#include <cstddef>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>

#include "server/worker_pool.h"

namespace relight::server {

class SerialQueue : public std::enable_shared_from_this<SerialQueue> {
 public:
  // Runs `task` after the tasks posted before it. Own it by shared_ptr (the pool task that runs
  // the queue keeps it alive). `pool` must outlive the queue's tasks; every Post names the same.
  // With `max_waiting` > 0, a task that would be the (max_waiting + 1)-th waiting one is refused:
  // false, and `task` is dropped unrun (the running task does not count). 0: no bound.
  bool Post(WorkerPool* pool, std::function<void()> task, size_t max_waiting = 0);
  // Tasks posted and not yet started.
  size_t waiting() const;

 private:
  void RunOne();

  mutable std::mutex mu_;
  std::deque<std::function<void()>> tasks_;
  WorkerPool* pool_ = nullptr;
  bool draining_ = false;  // a pool task of this queue is submitted or running (at most one)
};

}  // namespace relight::server
