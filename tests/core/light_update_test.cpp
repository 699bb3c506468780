// LightUpdateStats (core/light_update.h): folding the stats of the parts of one light change.
#include "core/light_update.h"

#include <gtest/gtest.h>

namespace relight {
namespace {

TEST(LightUpdateStats, AddSumsCountsKeepsTheWorseErrorAndAnyRetrace) {
  LightUpdateStats a, b;
  a.rays_traced = 10, a.pixels_lit_tested = 20, a.skipped_background = 1;
  a.skipped_facing_away = 2, a.skipped_outside_cone = 3, a.skipped_out_of_range = 4;
  a.skipped_unchanged = 5, a.milliseconds = 1.5, a.error_estimate = 0.25, a.retraced = false;
  b.rays_traced = 100, b.pixels_lit_tested = 200, b.skipped_background = 10;
  b.skipped_facing_away = 20, b.skipped_outside_cone = 30, b.skipped_out_of_range = 40;
  b.skipped_unchanged = 50, b.milliseconds = 2.0, b.error_estimate = 0.125, b.retraced = true;
  a.Add(b);
  EXPECT_EQ(a.rays_traced, 110);
  EXPECT_EQ(a.pixels_lit_tested, 220);
  EXPECT_EQ(a.skipped_background, 11);
  EXPECT_EQ(a.skipped_facing_away, 22);
  EXPECT_EQ(a.skipped_outside_cone, 33);
  EXPECT_EQ(a.skipped_out_of_range, 44);
  EXPECT_EQ(a.skipped_unchanged, 55);
  EXPECT_DOUBLE_EQ(a.milliseconds, 3.5);
  EXPECT_DOUBLE_EQ(a.error_estimate, 0.25);
  EXPECT_TRUE(a.retraced);
}

}  // namespace
}  // namespace relight
