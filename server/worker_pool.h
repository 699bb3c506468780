// The server's worker pool: every piece of Embree / render / decode / encode work runs here, never
// on a gRPC callback thread. Fixed threads (--threads) draining one FIFO queue, plus delayed
// tasks (progressive refinement timers) kept by a timer thread that hands them to the queue.
#pragma once

#include <chrono>
#include <condition_variable>
#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <thread>
#include <vector>

namespace relight::server {

class WorkerPool {
 public:
  explicit WorkerPool(int threads);
  ~WorkerPool();  // runs the queued tasks, drops pending timers, joins
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  void Submit(std::function<void()> task);
  void SubmitAfter(std::chrono::milliseconds delay, std::function<void()> task);
  int threads() const { return static_cast<int>(workers_.size()); }

 private:
  void WorkerLoop();
  void TimerLoop();

  std::mutex mu_;
  std::condition_variable cv_;
  std::condition_variable timer_cv_;
  std::deque<std::function<void()>> queue_;
  std::multimap<std::chrono::steady_clock::time_point, std::function<void()>> timers_;
  bool stopping_ = false;
  std::vector<std::thread> workers_;
  std::thread timer_;
};

}  // namespace relight::server
