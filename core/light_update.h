// What a light change costs and reaches (the counters that prove what the visibility pass left
// out), and the budget an area light's pass may spend. Shared by core/visibility, the shadow-map
// baseline and the Scene API; no dependencies beyond the standard library.
#pragma once

#include <cstdint>

namespace relight {

// What a light change cost and reached.
struct LightUpdateStats {
  int64_t rays_traced = 0;
  int64_t pixels_lit_tested = 0;  // foreground pixels considered
  int64_t skipped_background = 0;
  int64_t skipped_facing_away = 0;   // n . l <= 0
  int64_t skipped_outside_cone = 0;  // spot
  int64_t skipped_out_of_range = 0;
  int64_t skipped_unchanged = 0;  // colour/intensity-only change: nothing traced
  double milliseconds = 0;
  // Area lights under an error target / time budget: the mean expected absolute error of the
  // pixels' visibility (AreaReportedError, core/visibility.h); 0 = exact.
  double error_estimate = 0;
  // Some pixel's sampling stopped before all its strata (error target, time budget): the mask is
  // an estimate even where error_estimate reads 0 (a pixel whose few samples all agreed reports
  // no error). False for exact passes.
  bool approximate = false;
  bool retraced = false;  // false when the change needed no shadow rays

  // Folds in the stats of another part of the same change (another reference, another tile row):
  // counts and milliseconds add up, error_estimate is the worse of the two, approximate and
  // retraced if either.
  void Add(const LightUpdateStats& o) {
    rays_traced += o.rays_traced;
    pixels_lit_tested += o.pixels_lit_tested;
    skipped_background += o.skipped_background;
    skipped_facing_away += o.skipped_facing_away;
    skipped_outside_cone += o.skipped_outside_cone;
    skipped_out_of_range += o.skipped_out_of_range;
    skipped_unchanged += o.skipped_unchanged;
    milliseconds += o.milliseconds;
    error_estimate = error_estimate > o.error_estimate ? error_estimate : o.error_estimate;
    approximate = approximate || o.approximate;
    retraced = retraced || o.retraced;
  }
};

struct VisibilityBudget {
  double error_target = 0.0;    // area lights: stop sampling a pixel below this standard error
  double time_budget_ms = 0.0;  // area lights: stop refining when spent (0 = unlimited)
};

}  // namespace relight
