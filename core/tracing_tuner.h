// How a point-like light's pass hands its rays to Embree, and TracingTuner, which picks the faster
// way by timing both on the trials it sees (a Scene: its point-light edits).
//
// Which way wins depends on the CPU and, less, on the scene (docs/visibility.md, "Throughput"):
// in-place packets of 16 led by 19 % on one Xeon, Embree's incoherent rtcOccluded1M streams by
// 4-13 % on others. Both trace the same rays and give the same masks bit for bit
// (Visibility.StreamAndPacketTracingGiveTheSameMasks), so the choice changes time only, never a
// result.
#pragma once

#include <array>
#include <cstdint>
#include <mutex>
#include <random>
#include <vector>

namespace relight {

enum class ShadowTracing {
  kPackets16,  // each PointPacket16 generated into a ShadowPacket16 and traced in place
  kStream,     // a tile row's rays compacted into one rtcOccluded1M stream (incoherent flag)
};

// A trial is one unit of work traced one way: a Scene's light edit (the full passes of one
// point-like light over all references, so that every reference is timed each way), or a bench
// pass. Thread-safe: trials on several threads may ask and report at once.
//
// Policy. Only trials of at least kMinRays expected rays count (smaller ones are dominated by
// fixed costs and timer noise; they use the current preference and are not timed). The first
// 2 * kTrials counted trials are kTrials of each way in a random order; after that the way with
// the higher median rate (rays per wall second) over its last kTrials timed trials is used, and
// a counted trial uses the other way with probability 1 / kReviewEvery (a review), so that a
// change of load or scene can turn the choice. Random (from a fixed seed: runs repeat), not
// periodic: a periodic rule aliases with periodic work (lights or references edited in turn)
// and then compares the work instead of the two ways. Exploration hands out at most
// kMaxExploration trials (trials that end untimed give their slot back, so a scene whose edits
// are never timed would otherwise explore for ever).
class TracingTuner {
 public:
  static constexpr int64_t kMinRays = 16384;
  static constexpr int kTrials = 4;
  static constexpr int kReviewEvery = 16;
  static constexpr int kMaxExploration = 8 * kTrials;  // exploration trials handed out, at most

  // min_rays replaces kMinRays (tests with small scenes).
  explicit TracingTuner(int64_t min_rays = kMinRays) : min_rays_(min_rays) {}

  // The way the next trial should trace; `expected_rays` is an upper bound of the rays it will
  // trace (its foreground points).
  ShadowTracing Choose(int64_t expected_rays);
  // A trial that Choose sent has ended: its way, the rays it traced and its wall seconds. Call it
  // once per Choose, also for a trial that failed or was cancelled (rays 0): an exploration trial
  // holds its slot until then, and one that was not timed (below the minimum rays, seconds <= 0
  // or NaN) gives it back, so that kTrials of each way are still timed.
  void Record(ShadowTracing tracing, int64_t rays, double seconds);
  // The way used outside trials: kPackets16 until both ways have been timed.
  ShadowTracing Preferred() const;
  // Trials timed so far with `tracing`.
  int Timed(ShadowTracing tracing) const;

 private:
  ShadowTracing PreferredLocked() const;

  const int64_t min_rays_;
  mutable std::mutex mutex_;
  std::array<std::vector<double>, 2> rates_;  // per way: the last kTrials rates, oldest first
  std::array<int, 2> timed_ = {0, 0};
  std::array<int, 2> pending_ = {0, 0};  // exploration trials handed out, not yet recorded
  int explored_ = 0;                     // exploration trials handed out in all
  std::minstd_rand random_{20261221};    // trial order and reviews
};

}  // namespace relight
