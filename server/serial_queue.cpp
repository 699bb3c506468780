#include "server/serial_queue.h"

#include <utility>

namespace relight::server {

bool SerialQueue::Post(WorkerPool* pool, std::function<void()> task, size_t max_waiting) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (max_waiting > 0 && tasks_.size() >= max_waiting) return false;
    tasks_.push_back(std::move(task));
    pool_ = pool;
    if (draining_) return true;  // the submitted pool task takes it in turn
    draining_ = true;
  }
  pool->Submit([self = shared_from_this()] { self->RunOne(); });
  return true;
}

size_t SerialQueue::waiting() const {
  std::lock_guard<std::mutex> lock(mu_);
  return tasks_.size();
}

void SerialQueue::RunOne() {
  std::function<void()> task;
  {
    std::lock_guard<std::mutex> lock(mu_);
    task = std::move(tasks_.front());  // draining_ implies a task
    tasks_.pop_front();
  }
  task();
  task = nullptr;  // its captures go before the next task can start
  WorkerPool* pool = nullptr;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (tasks_.empty()) {
      draining_ = false;
      return;
    }
    pool = pool_;
  }
  pool->Submit([self = shared_from_this()] { self->RunOne(); });  // at the back: others go first
}

}  // namespace relight::server
