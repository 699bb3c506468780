// TracingTuner (core/tracing_tuner.h): trials time each way kTrials times in a random order, the
// faster way by median rate is kept, reviews try the other way, small passes neither count nor are
// timed.
#include "core/tracing_tuner.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <limits>
#include <vector>

namespace relight {
namespace {

constexpr ShadowTracing kP = ShadowTracing::kPackets16;
constexpr ShadowTracing kS = ShadowTracing::kStream;
constexpr int64_t kRays = 100000;

// Runs `passes` counted passes: each asks Choose and reports `rays_per_s` of the way chosen.
std::vector<ShadowTracing> RunPasses(TracingTuner* t, int passes, double packets_rate,
                                     double stream_rate) {
  std::vector<ShadowTracing> chosen;
  for (int i = 0; i < passes; ++i) {
    const ShadowTracing way = t->Choose(kRays);
    chosen.push_back(way);
    t->Record(way, kRays, kRays / (way == kP ? packets_rate : stream_rate));
  }
  return chosen;
}

int Count(const std::vector<ShadowTracing>& v, ShadowTracing way) {
  return static_cast<int>(std::count(v.begin(), v.end(), way));
}

TEST(TracingTuner, TrialsTimeEachWayThenTheFasterWayIsKept) {
  TracingTuner t;
  EXPECT_EQ(t.Preferred(), kP);  // nothing timed yet
  const std::vector<ShadowTracing> trials = RunPasses(&t, 2 * TracingTuner::kTrials, 3e7, 4e7);
  EXPECT_EQ(Count(trials, kP), TracingTuner::kTrials);
  EXPECT_EQ(Count(trials, kS), TracingTuner::kTrials);
  EXPECT_NE(trials, (std::vector<ShadowTracing>{kP, kS, kP, kS, kP, kS, kP, kS}))
      << "not in a random order (an alternation aliases with work done in turn)";
  EXPECT_EQ(t.Timed(kP), TracingTuner::kTrials);
  EXPECT_EQ(t.Timed(kS), TracingTuner::kTrials);
  EXPECT_EQ(t.Preferred(), kS);
  // Later trials: the stream, except reviews (packets) at a rate of about 1 / kReviewEvery.
  const int later_passes = 20 * TracingTuner::kReviewEvery;
  const std::vector<ShadowTracing> later = RunPasses(&t, later_passes, 3e7, 4e7);
  const int reviews = Count(later, kP);
  EXPECT_GE(reviews, 10);  // 20 expected
  EXPECT_LE(reviews, 35);
  EXPECT_EQ(t.Timed(kP), TracingTuner::kTrials + reviews);
  EXPECT_EQ(t.Preferred(), kS);
}

// Two kinds of work done strictly in turn (two lights edited alternately) with different costs:
// every trial order would be fair only if neither kind always got the same way. Both kinds get
// both ways among the trials.
TEST(TracingTuner, WorkDoneInTurnIsTimedBothWays) {
  TracingTuner t;
  int kind_way[2][2] = {{0, 0}, {0, 0}};  // [work kind][way]
  for (int i = 0; i < 2 * TracingTuner::kTrials; ++i) {
    const ShadowTracing way = t.Choose(kRays);
    ++kind_way[i % 2][way == kS];
    t.Record(way, kRays, kRays / (i % 2 == 0 ? 3e7 : 6e7));
  }
  EXPECT_GT(kind_way[0][0] * kind_way[0][1] + kind_way[1][0] * kind_way[1][1], 0)
      << "each kind of work was timed one way only";
}

TEST(TracingTuner, PacketsKeptWhereTheyAreFaster) {
  TracingTuner t;
  RunPasses(&t, 2 * TracingTuner::kTrials, 5e7, 4e7);
  EXPECT_EQ(t.Preferred(), kP);
  EXPECT_EQ(t.Choose(kRays), kP);
}

// The median of the last kTrials rates decides: one outlier does not turn the choice, a lasting
// change of the machine does (through the reviews).
TEST(TracingTuner, MedianIgnoresOneOutlierAndReviewsFollowAChange) {
  TracingTuner t;
  RunPasses(&t, 2 * TracingTuner::kTrials, 3e7, 4e7);
  t.Record(kP, kRays, kRays / 9e7);  // one fast packet pass (a quiet moment)
  EXPECT_EQ(t.Preferred(), kS);
  // Packets now faster for good (6e7): the first review replaces the oldest packet rate, and the
  // median of (3e7, 3e7, 9e7, 6e7) beats the stream's 4e7.
  int passes = 0;
  for (; passes < 3 * TracingTuner::kReviewEvery && t.Preferred() == kS; ++passes) {
    const ShadowTracing way = t.Choose(kRays);
    t.Record(way, kRays, kRays / (way == kP ? 6e7 : 4e7));
  }
  EXPECT_EQ(t.Preferred(), kP);
  EXPECT_LT(passes, 3 * TracingTuner::kReviewEvery);  // turned at a review
}

TEST(TracingTuner, SmallPassesNeitherCountNorAreTimed) {
  TracingTuner t;
  for (int i = 0; i < 10; ++i) {
    EXPECT_EQ(t.Choose(TracingTuner::kMinRays - 1), kP);
    t.Record(kS, TracingTuner::kMinRays - 1, 1e-3);
  }
  EXPECT_EQ(t.Timed(kS), 0);
  // The trials are all still to come: kTrials of each way.
  std::vector<ShadowTracing> trials;
  for (int i = 0; i < 2 * TracingTuner::kTrials; ++i)
    trials.push_back(t.Choose(TracingTuner::kMinRays));
  EXPECT_EQ(Count(trials, kP), TracingTuner::kTrials);
  EXPECT_EQ(Count(trials, kS), TracingTuner::kTrials);
}

// Trials that end untimed (too few rays, a failed or cancelled pass: Record with 0 rays) give
// their exploration slots back: kTrials of each way are still timed afterwards.
TEST(TracingTuner, UntimedTrialsGiveTheirSlotsBack) {
  TracingTuner t(100);
  for (int i = 0; i < 2 * TracingTuner::kTrials; ++i) t.Record(t.Choose(1000), 50, 1e-3);
  for (int i = 0; i < 2 * TracingTuner::kTrials; ++i) t.Record(t.Choose(1000), 0, 0.0);
  EXPECT_EQ(t.Timed(kP) + t.Timed(kS), 0);
  for (int i = 0; i < 2 * TracingTuner::kTrials; ++i) t.Record(t.Choose(1000), 1000, 1e-3);
  EXPECT_EQ(t.Timed(kP), TracingTuner::kTrials);
  EXPECT_EQ(t.Timed(kS), TracingTuner::kTrials);
}

// Trials that are never timed do not keep the tuner exploring for ever: after kMaxExploration
// exploration trials it stays with its preference (packets, neither way timed).
TEST(TracingTuner, ExplorationEndsEvenIfNoTrialIsTimed) {
  TracingTuner t(100);
  for (int i = 0; i < TracingTuner::kMaxExploration; ++i) t.Record(t.Choose(1000), 50, 1e-3);
  std::vector<ShadowTracing> after;
  for (int i = 0; i < 32; ++i) {
    after.push_back(t.Choose(1000));
    t.Record(after.back(), 50, 1e-3);
  }
  EXPECT_EQ(Count(after, kP), 32);
}

TEST(TracingTuner, BadTimesAreIgnored) {
  TracingTuner t;
  t.Record(kS, kRays, 0.0);
  t.Record(kS, kRays, -1.0);
  t.Record(kS, kRays, std::numeric_limits<double>::quiet_NaN());
  EXPECT_EQ(t.Timed(kS), 0);
  EXPECT_EQ(t.Timed(kP), 0);
  EXPECT_EQ(t.Preferred(), kP);
}

}  // namespace
}  // namespace relight
