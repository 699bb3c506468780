// server/serial_queue: tasks of one queue run one at a time in order; a task waiting in a queue
// holds no pool thread, so other queues and plain pool tasks go on.
#include "server/serial_queue.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <functional>
#include <future>
#include <mutex>
#include <thread>
#include <vector>

namespace relight::server {
namespace {

TEST(SerialQueueTest, TasksRunOneAtATimeInOrder) {
  WorkerPool pool(4);
  auto queue = std::make_shared<SerialQueue>();
  std::vector<int> order;  // written by the tasks only: one at a time, or the sanitizers object
  std::atomic<int> running{0}, overlaps{0};
  std::promise<void> all_done;
  constexpr int kTasks = 200;
  for (int i = 0; i < kTasks; ++i)
    queue->Post(&pool, [&, i] {
      if (running.fetch_add(1) != 0) overlaps.fetch_add(1);
      order.push_back(i);
      running.fetch_sub(1);
      if (i == kTasks - 1) all_done.set_value();
    });
  ASSERT_EQ(all_done.get_future().wait_for(std::chrono::seconds(10)), std::future_status::ready);
  EXPECT_EQ(overlaps.load(), 0);
  ASSERT_EQ(order.size(), static_cast<size_t>(kTasks));
  for (int i = 0; i < kTasks; ++i) EXPECT_EQ(order[i], i);
  EXPECT_EQ(queue->waiting(), 0u);
}

// Two threads: queue A's first task blocks one; A's second task waits in the queue, not on the
// other thread, so queue B and a plain pool task still run; A's second runs after its first.
TEST(SerialQueueTest, WaitingTasksHoldNoThread) {
  WorkerPool pool(2);
  auto a = std::make_shared<SerialQueue>(), b = std::make_shared<SerialQueue>();
  std::promise<void> release, a_started;
  std::shared_future<void> released = release.get_future().share();
  std::promise<void> a2_done, b_done, plain_done;
  std::atomic<bool> a1_finished{false}, a2_after_a1{false};
  a->Post(&pool, [&, released] {
    a_started.set_value();
    released.wait();
    a1_finished.store(true);
  });
  a_started.get_future().wait();
  a->Post(&pool, [&] {
    a2_after_a1.store(a1_finished.load());
    a2_done.set_value();
  });
  EXPECT_EQ(a->waiting(), 1u);
  b->Post(&pool, [&] { b_done.set_value(); });
  pool.Submit([&] { plain_done.set_value(); });
  EXPECT_EQ(b_done.get_future().wait_for(std::chrono::seconds(10)), std::future_status::ready);
  EXPECT_EQ(plain_done.get_future().wait_for(std::chrono::seconds(10)), std::future_status::ready);
  auto a2 = a2_done.get_future();
  EXPECT_EQ(a2.wait_for(std::chrono::milliseconds(50)), std::future_status::timeout);
  release.set_value();
  ASSERT_EQ(a2.wait_for(std::chrono::seconds(10)), std::future_status::ready);
  EXPECT_TRUE(a2_after_a1.load());
}

// A bounded Post refuses the task that would be the (max + 1)-th waiting one, without running it;
// the running task does not count, and once the queue drains it accepts again.
TEST(SerialQueueTest, ABoundedPostRefusesBeyondItsWaitingTasks) {
  WorkerPool pool(2);
  auto q = std::make_shared<SerialQueue>();
  std::promise<void> release, started;
  std::shared_future<void> released = release.get_future().share();
  std::atomic<int> ran{0};
  ASSERT_TRUE(q->Post(
      &pool,
      [&, released] {
        started.set_value();
        released.wait();
        ran.fetch_add(1);
      },
      2));
  started.get_future().wait();  // running: not waiting
  EXPECT_TRUE(q->Post(
      &pool, [&] { ran.fetch_add(1); }, 2));
  EXPECT_TRUE(q->Post(
      &pool, [&] { ran.fetch_add(1); }, 2));
  EXPECT_EQ(q->waiting(), 2u);
  bool refused_ran = false;
  EXPECT_FALSE(q->Post(
      &pool, [&] { refused_ran = true; }, 2));
  EXPECT_EQ(q->waiting(), 2u);
  EXPECT_TRUE(q->Post(&pool, [&] { ran.fetch_add(1); }));  // unbounded: accepted
  release.set_value();
  std::promise<void> last;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (ran.load() < 4 && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  EXPECT_EQ(ran.load(), 4);
  EXPECT_TRUE(q->Post(
      &pool, [&] { last.set_value(); }, 1));  // drained: accepts again
  EXPECT_EQ(last.get_future().wait_for(std::chrono::seconds(10)), std::future_status::ready);
  EXPECT_FALSE(refused_ran);
}

// A task may post to its own queue (it runs after the task, on the same drain).
TEST(SerialQueueTest, ATaskMayPostToItsOwnQueue) {
  WorkerPool pool(2);
  auto q = std::make_shared<SerialQueue>();
  std::promise<int> done;
  int step = 0;
  q->Post(&pool, [&] {
    step = 1;
    q->Post(&pool, [&] { done.set_value(step + 1); });
  });
  auto f = done.get_future();
  ASSERT_EQ(f.wait_for(std::chrono::seconds(10)), std::future_status::ready);
  EXPECT_EQ(f.get(), 2);
}

// A queue that never empties takes turns with other pool work: on one thread, a chain of 100
// tasks each posting the next does not hold the thread until it ends (a single drain loop did:
// the plain task ran 100th).
TEST(SerialQueueTest, ABusyQueueTakesTurnsWithOtherWork) {
  WorkerPool pool(1);
  auto q = std::make_shared<SerialQueue>();
  std::mutex mu;
  std::vector<int> order;  // chain tasks 0..99, the plain task as -1
  std::promise<void> chain_done;
  std::function<void(int)> link = [&](int i) {
    {
      std::lock_guard<std::mutex> lock(mu);
      order.push_back(i);
    }
    if (i + 1 < 100)
      q->Post(&pool, [&, i] { link(i + 1); });
    else
      chain_done.set_value();
  };
  std::promise<void> started, submitted;
  q->Post(&pool, [&] {
    started.set_value();
    submitted.get_future().wait();  // the plain task is in the pool's queue
    link(0);
  });
  started.get_future().wait();
  pool.Submit([&] {
    std::lock_guard<std::mutex> lock(mu);
    order.push_back(-1);
  });
  submitted.set_value();
  ASSERT_EQ(chain_done.get_future().wait_for(std::chrono::seconds(10)), std::future_status::ready);
  std::lock_guard<std::mutex> lock(mu);
  const auto plain = std::find(order.begin(), order.end(), -1);
  ASSERT_NE(plain, order.end());
  EXPECT_EQ(plain - order.begin(), 1) << "the plain task waited for the chain";
}

}  // namespace
}  // namespace relight::server
