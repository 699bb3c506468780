#include "core/tracing_tuner.h"

#include <algorithm>

namespace relight {
namespace {

int Index(ShadowTracing t) { return t == ShadowTracing::kStream ? 1 : 0; }
ShadowTracing Way(int index) {
  return index == 1 ? ShadowTracing::kStream : ShadowTracing::kPackets16;
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace

ShadowTracing TracingTuner::Choose(int64_t expected_rays) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (expected_rays < min_rays_) return PreferredLocked();
  // Exploration: kTrials of each way, in a random order (a fixed alternation aliases with any
  // periodic workload: two lights edited in turn would each be timed one way only).
  // A way needs more trials while its timed and pending ones are fewer than kTrials; at most
  // kMaxExploration are handed out in all (a scene whose edits all trace too few rays to be
  // timed would otherwise explore, at random, for ever).
  const bool need[2] = {timed_[0] + pending_[0] < kTrials, timed_[1] + pending_[1] < kTrials};
  if ((need[0] || need[1]) && explored_ < kMaxExploration) {
    const int way = !need[0] ? 1 : !need[1] ? 0 : int(random_() & 1u);
    ++pending_[way];
    ++explored_;
    return Way(way);
  }
  // Every exploration trial handed out, some not yet recorded: no review until they are.
  if (timed_[0] < kTrials || timed_[1] < kTrials) return PreferredLocked();
  const ShadowTracing preferred = PreferredLocked();
  if (random_() % kReviewEvery == 0) return Way(1 - Index(preferred));  // a review
  return preferred;
}

void TracingTuner::Record(ShadowTracing tracing, int64_t rays, double seconds) {
  std::lock_guard<std::mutex> lock(mutex_);
  // The trial ends; an exploration trial of this way frees its slot. (A concurrent review of the
  // same way may free it instead: then one more exploration trial is handed out, harmless.)
  int& pending = pending_[Index(tracing)];
  if (pending > 0) --pending;
  if (rays < min_rays_ || !(seconds > 0)) return;
  std::vector<double>& r = rates_[Index(tracing)];
  r.push_back(static_cast<double>(rays) / seconds);
  if (r.size() > static_cast<size_t>(kTrials)) r.erase(r.begin());
  ++timed_[Index(tracing)];
}

ShadowTracing TracingTuner::Preferred() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return PreferredLocked();
}

ShadowTracing TracingTuner::PreferredLocked() const {
  if (rates_[0].empty() || rates_[1].empty()) return ShadowTracing::kPackets16;
  return Median(rates_[1]) > Median(rates_[0]) ? ShadowTracing::kStream : ShadowTracing::kPackets16;
}

int TracingTuner::Timed(ShadowTracing tracing) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return timed_[Index(tracing)];
}

}  // namespace relight
