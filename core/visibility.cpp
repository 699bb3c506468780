#include "core/visibility.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>

#include "core/log.h"

namespace relight {
namespace {

constexpr int kTile = 4;  // 4x4 pixel tiles: one coherent packet of 16 per sample index
constexpr double kUnitRoundoff = 0x1p-24;
constexpr double kInf = std::numeric_limits<double>::infinity();

double Gamma(int n) { return n * kUnitRoundoff / (1 - n * kUnitRoundoff); }

// What a pass does with one pixel.
enum Mode : uint8_t {
  kKeep = 0,       // keep the previous value (incremental updates)
  kTracePrimary,   // classify and trace against the primary BVH
  kTraceSecondary  // classify and trace against the secondary BVH
};

// Why a pixel traced no ray.
using Skip = PixelSkip;

struct Counters {
  int64_t rays = 0, tested = 0, background = 0, facing = 0, cone = 0, range = 0, unchanged = 0;
  void Add(const Counters& o) {
    rays += o.rays;
    tested += o.tested;
    background += o.background;
    facing += o.facing;
    cone += o.cone;
    range += o.range;
    unchanged += o.unchanged;
  }
};

struct AtomicCounters {
  std::atomic<int64_t> rays{0}, tested{0}, background{0}, facing{0}, cone{0}, range{0},
      unchanged{0};
  void Add(const Counters& c) {
    rays += c.rays;
    tested += c.tested;
    background += c.background;
    facing += c.facing;
    cone += c.cone;
    range += c.range;
    unchanged += c.unchanged;
  }
};

// Light-independent geometry of one foreground pixel.
struct PixelGeom {
  Eigen::Vector3d p_world;
  Eigen::Vector3d p_local;  // p_world - bvh origin, double
  Eigen::Vector3d n;        // unit
  double footprint;         // z / f, scene units per pixel
};

// Light-dependent constants of a pass.
struct LightPlan {
  Light unit;               // the light with unit intensity: visibility never depends on intensity
  int strata = 1;           // SampleCount
  bool area = false;        // non-degenerate area light (fractional visibility)
  std::vector<int> order;   // stratum visiting order, coarse to fine
  double bound_radius = 0;  // area: radius of a sphere around `position` holding the emitter
};

// Greedy farthest-point order of the side x side stratum centres, so that any prefix covers the
// emitter evenly (the first 4 samples of 16 fall in the four quadrants).
std::vector<int> StratumOrder(int strata) {
  const int side =
      std::max(1, static_cast<int>(std::lround(std::sqrt(static_cast<double>(strata)))));
  std::vector<int> order;
  order.reserve(strata);
  std::vector<double> dist(strata, kInf);
  std::vector<bool> used(strata, false);
  int next = 0;
  for (int k = 0; k < strata; ++k) {
    order.push_back(next);
    used[next] = true;
    const double nx = next % side, ny = next / side;
    int best = -1;
    double best_d = -1;
    for (int i = 0; i < strata; ++i) {
      if (used[i]) continue;
      const double dx = i % side - nx, dy = i / side - ny;
      dist[i] = std::min(dist[i], dx * dx + dy * dy);
      if (dist[i] > best_d) {
        best_d = dist[i];
        best = i;
      }
    }
    if (best < 0) break;
    next = best;
  }
  return order;
}

LightPlan MakePlan(const Light& light, bool with_order = true) {
  LightPlan plan;
  plan.unit = light;
  plan.unit.intensity = Eigen::Vector3f::Ones();
  plan.strata = SampleCount(light);
  plan.area = light.kind == LightKind::kArea && !IsDegenerateArea(light);
  if (with_order) plan.order = StratumOrder(plan.strata);
  if (plan.area) {
    plan.bound_radius =
        light.shape == AreaShape::kRectangle ? light.half_size.norm() : light.radius;
  }
  return plan;
}

bool Geometry(const VisibilityInput& in, const Eigen::Vector3d& origin, int u, int v,
              PixelGeom* g) {
  const float delta = in.reference->disparity(v, u);
  if (!(delta > 0.0f)) return false;
  const Camera& cam = in.reference->camera;
  g->p_world = cam.Backproject(u, v, delta);
  g->p_local = g->p_world - origin;
  // focal_pixels() > 0 for every valid camera (fx, fy > 0).
  g->footprint = (1.0 / static_cast<double>(delta)) / cam.focal_pixels();
  const cv::Vec3f nf = (*in.normals)(v, u);
  Eigen::Vector3d n(nf[0], nf[1], nf[2]);
  const double len = n.norm();
  if (len > 0 && std::isfinite(len)) {
    n /= len;
  } else {
    // Unknown normal: the direction toward the camera (the surface faces the camera that saw it).
    const Eigen::Vector3d to_cam = cam.center() - g->p_world;
    const double d = to_cam.norm();
    n = d > 0 ? Eigen::Vector3d(to_cam / d) : Eigen::Vector3d(0, 0, 1);
  }
  g->n = n;
  return true;
}

// Pixel-level reasons for no ray (before sampling). kNone: sample it.
// Point-like lights: `sample` (optional) receives the one sample, reused for the ray.
Skip Classify(const Light& light, const LightPlan& plan, const PixelGeom& g,
              LightSample* sample = nullptr) {
  if (light.kind != LightKind::kDirectional && DistanceToLight(light, g.p_world) > light.range)
    return Skip::kOutOfRange;
  if (!plan.area) {
    const LightSample s = SampleLight(plan.unit, g.p_world, 0);
    if (sample != nullptr) *sample = s;
    if (s.irradiance.isZero(0.0f)) {
      const bool at_light = !(s.distance > 0);
      return light.kind == LightKind::kSpot && !at_light ? Skip::kOutsideCone : Skip::kFacingAway;
    }
    return g.n.dot(s.wi) > 0 ? Skip::kNone : Skip::kFacingAway;
  }
  // Area light: every emitter point q lies within bound_radius of the centre c, so n.(q - p) <=
  // n.(c - p) + bound_radius: when that is <= 0 no sample can face the point.
  if (g.n.dot(light.position - g.p_world) + plan.bound_radius <= 0) return Skip::kFacingAway;
  // One-sided flat emitters light only the half-space in front of them.
  if (light.shape != AreaShape::kSphere &&
      light.direction.normalized().dot(g.p_world - light.position) <= 0)
    return Skip::kFacingAway;
  return Skip::kNone;
}

// Per-pixel accumulators of the (area light) estimator.
struct Accum {
  double sum_w = 0, sum_wu = 0, sum_w2 = 0;
};

// Standard error of V = sum w u / sum w after n of N strata: binomial variance with the effective
// sample count (sum w)^2 / sum w^2 and the finite-population correction (N - n) / (N - 1) (the
// strata are the population: with all N traced the value is exact, as shading defines it).
double StandardError(const Accum& a, int n, int strata) {
  if (!(a.sum_w > 0)) return kInf;  // no light-facing sample yet: unknown
  if (n >= strata) return 0.0;
  const double p = std::clamp(a.sum_wu / a.sum_w, 0.0, 1.0);
  const double n_eff = a.sum_w * a.sum_w / std::max(a.sum_w2, 1e-300);
  const double fpc = strata > 1 ? static_cast<double>(strata - n) / (strata - 1) : 0.0;
  return std::sqrt(std::max(0.0, p * (1 - p) / n_eff * fpc));
}

struct RayRef {
  int32_t pixel;  // v * W + u
  float weight;   // w_s (area) or 1
};

// State shared by every row of a pass.
struct Pass {
  const VisibilityInput* in;
  const Light* light;
  const LightPlan* plan;
  const VisibilityOptions* options;
  const SceneBvh* bvh[3];  // indexed by Mode (kKeep unused)
  const cv::Mat1b* mode;   // null: every pixel kTracePrimary
  int width, height;
  // Output / state, indexed by pixel.
  cv::Mat1f* out;
  std::vector<Accum>* accum;     // per pixel
  std::vector<uint8_t>* active;  // per pixel: 1 = sample in this pass
  bool first_pass;
  int s_begin, s_end;  // stratum-order positions traced in this pass
};

Mode PixelMode(const Pass& pass, int u, int v) {
  return pass.mode == nullptr ? kTracePrimary : static_cast<Mode>((*pass.mode)(v, u));
}

// Builds the rays of one row of tiles for `pass` in tile order (per tile: sample-major, then the
// tile's pixels row-major) into rays[m] / refs[m] for each mode m. Pixels fully decided without a
// ray are written to the output directly; counters go to `c`.
void BuildRow(const Pass& pass, int tile_row, std::vector<ShadowRay> rays[3],
              std::vector<RayRef> refs[3], Counters* c) {
  const int v0 = tile_row * kTile, v1 = std::min(pass.height, v0 + kTile);
  const LightPlan& plan = *pass.plan;
  PixelGeom geom[kTile * kTile];
  int pix[kTile * kTile];
  Mode pmode[kTile * kTile];
  double offset[kTile * kTile];
  LightSample first_sample[kTile * kTile];  // point-like lights: the classifying sample
  for (int u0 = 0; u0 < pass.width; u0 += kTile) {
    const int u1 = std::min(pass.width, u0 + kTile);
    int count = 0;
    for (int v = v0; v < v1; ++v) {
      for (int u = u0; u < u1; ++u) {
        const int p = v * pass.width + u;
        const Mode m = PixelMode(pass, u, v);
        if (pass.first_pass) {
          if (m == kKeep) {
            if (pass.in->reference->disparity(v, u) > 0.0f)
              ++c->unchanged;
            else
              ++c->background;
            (*pass.active)[p] = 0;
            continue;
          }
          PixelGeom& g = geom[count];
          if (!Geometry(*pass.in, pass.bvh[m]->origin(), u, v, &g)) {
            ++c->background;
            (*pass.out)(v, u) = 0.0f;
            (*pass.active)[p] = 0;
            continue;
          }
          ++c->tested;
          const Skip skip = Classify(*pass.light, plan, g, &first_sample[count]);
          if (skip != Skip::kNone) {
            (*pass.out)(v, u) = 0.0f;
            (*pass.active)[p] = 0;
            if (skip == Skip::kFacingAway)
              ++c->facing;
            else if (skip == Skip::kOutsideCone)
              ++c->cone;
            else
              ++c->range;
            continue;
          }
          (*pass.active)[p] = 1;
        } else {
          if ((*pass.active)[p] != 1) continue;
          Geometry(*pass.in, pass.bvh[m]->origin(), u, v, &geom[count]);
        }
        const PixelGeom& g = geom[count];
        pix[count] = p;
        pmode[count] = m;
        offset[count] = ShadowRayOffset(g.p_local, g.footprint, pass.in->occluder_max_error,
                                        pass.options->footprint_factor);
        ++count;
      }
    }
    if (count == 0) continue;
    for (int s = pass.s_begin; s < pass.s_end; ++s) {
      const int stratum = plan.order[s];
      for (int i = 0; i < count; ++i) {
        const PixelGeom& g = geom[i];
        const LightSample ls = !plan.area && pass.first_pass
                                   ? first_sample[i]
                                   : SampleLight(plan.unit, g.p_world, stratum);
        const double cos_theta = g.n.dot(ls.wi);
        double w = 1.0;
        if (plan.area) {
          w = cos_theta > 0 ? static_cast<double>(ls.irradiance.sum()) * cos_theta : 0.0;
          if (!(w > 0) || !std::isfinite(w)) {
            // This sample carries no light: it neither adds nor needs a ray.
            continue;
          }
        }
        ShadowRay ray;
        if (!SpawnShadowRay(g.p_local, g.n, ls.wi, ls.distance, offset[i], &ray)) {
          // The light point is within the offset bound: unblocked without a ray.
          if (!plan.area) {
            (*pass.out)(pix[i] / pass.width, pix[i] % pass.width) = 1.0f;
            continue;
          }
          Accum& a = (*pass.accum)[pix[i]];
          a.sum_w += w;
          a.sum_wu += w;
          a.sum_w2 += w * w;
          continue;
        }
        rays[pmode[i]].push_back(ray);
        refs[pmode[i]].push_back({pix[i], static_cast<float>(w)});
      }
    }
  }
}

void TraceRow(const Pass& pass, int tile_row, Counters* c) {
  std::vector<ShadowRay> rays[3];
  std::vector<RayRef> refs[3];
  BuildRow(pass, tile_row, rays, refs, c);
  std::vector<uint8_t> occluded;
  for (int m = kTracePrimary; m <= kTraceSecondary; ++m) {
    if (rays[m].empty()) continue;
    occluded.assign(rays[m].size(), 0);
    pass.bvh[m]->Occluded(rays[m], occluded);
    c->rays += static_cast<int64_t>(rays[m].size());
    if (!pass.plan->area) {
      // One sample per pixel: the result is the ray's answer (no accumulators).
      float* out = pass.out->ptr<float>(0);
      for (size_t i = 0; i < refs[m].size(); ++i) out[refs[m][i].pixel] = occluded[i] ? 0.0f : 1.0f;
      continue;
    }
    for (size_t i = 0; i < refs[m].size(); ++i) {
      Accum& a = (*pass.accum)[refs[m][i].pixel];
      const double w = refs[m][i].weight;
      a.sum_w += w;
      if (!occluded[i]) a.sum_wu += w;
      a.sum_w2 += w * w;
    }
  }
}

Status CheckInput(const VisibilityInput& in, const Light& light) {
  if (in.reference == nullptr) return absl::InvalidArgumentError("visibility: no reference image");
  const ReferenceImage& ref = *in.reference;
  const int w = ref.camera.width(), h = ref.camera.height();
  if (w <= 0 || h <= 0)
    return absl::InvalidArgumentError(
        absl::StrCat("visibility: reference ", ref.name, " has no camera"));
  if (ref.disparity.rows != h || ref.disparity.cols != w)
    return absl::InvalidArgumentError(
        absl::StrCat("visibility: reference ", ref.name, ": disparity plane is not ", w, "x", h));
  if (in.normals == nullptr || in.normals->rows != h || in.normals->cols != w)
    return absl::InvalidArgumentError(absl::StrCat("visibility: reference ", ref.name,
                                                   ": normals plane missing or not ", w, "x", h));
  if (!(in.occluder_max_error >= 0) || !std::isfinite(in.occluder_max_error))
    return absl::InvalidArgumentError("visibility: occluder_max_error must be finite and >= 0");
  return ValidateLight(light);
}

Status CheckPrevious(const VisibilityInput& in, const cv::Mat1f& previous) {
  if (previous.rows != in.reference->height() || previous.cols != in.reference->width())
    return absl::InvalidArgumentError(absl::StrCat("visibility: previous mask of reference ",
                                                   in.reference->name, " has the wrong size"));
  return absl::OkStatus();
}

// The one engine behind every entry point. `mode` null = full pass against `primary`.
StatusOr<cv::Mat1f> Run(const SceneBvh& primary, const SceneBvh* secondary,
                        const VisibilityInput& in, const Light& light,
                        const VisibilityOptions& options, const cv::Mat1b* mode,
                        const cv::Mat1f* previous, LightUpdateStats* stats) {
  RELIGHT_RETURN_IF_ERROR(CheckInput(in, light));
  const auto start = std::chrono::steady_clock::now();
  const int W = in.reference->width(), H = in.reference->height();
  const LightPlan plan = MakePlan(light);
  cv::Mat1f out = previous != nullptr ? previous->clone() : cv::Mat1f(H, W, 0.0f);
  // Accumulators only for area lights (point-like lights write each ray's answer directly).
  std::vector<Accum> accum(plan.area ? static_cast<size_t>(W) * H : 0);
  // 0 = no sampling (kept, background, skipped), 1 = sampling, 2 = converged early.
  std::vector<uint8_t> active(static_cast<size_t>(W) * H, 0);
  std::vector<float> stopped_se(plan.area ? static_cast<size_t>(W) * H : 0, 0.0f);
  AtomicCounters counters;

  Pass pass{&in,
            &light,
            &plan,
            &options,
            {nullptr, &primary, secondary != nullptr ? secondary : &primary},
            mode,
            W,
            H,
            &out,
            &accum,
            &active,
            true,
            0,
            0};
  const int strata = plan.strata;
  const double target = options.budget.error_target;
  const double budget_ms = options.budget.time_budget_ms;
  const bool adaptive = plan.area && (target > 0 || budget_ms > 0);
  const int first = adaptive ? std::clamp(options.first_batch, 1, strata) : strata;
  const int later = std::max(1, options.later_batch);
  const int tile_rows = (H + kTile - 1) / kTile;
  auto elapsed_ms = [&] {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
        .count();
  };

  int taken = 0;
  while (true) {
    pass.s_begin = taken;
    pass.s_end = pass.first_pass ? first : std::min(strata, taken + later);
    tbb::parallel_for(tbb::blocked_range<int>(0, tile_rows, 1),
                      [&](const tbb::blocked_range<int>& r) {
                        Counters c;
                        for (int row = r.begin(); row < r.end(); ++row) TraceRow(pass, row, &c);
                        counters.Add(c);
                      });
    taken = pass.s_end;
    pass.first_pass = false;
    if (taken >= strata) break;
    if (budget_ms > 0 && elapsed_ms() >= budget_ms) break;
    // Pixels below the error target stop; a target of 0 with only a time budget refines all.
    int64_t remaining = 0;
    for (size_t p = 0; p < active.size(); ++p) {
      if (active[p] != 1) continue;
      const double se = StandardError(accum[p], taken, strata);
      if (target > 0 && se <= target) {
        active[p] = 2;  // converged: stops sampling
        stopped_se[p] = static_cast<float>(se);
      } else {
        ++remaining;
      }
    }
    if (remaining == 0) break;
  }

  // Resolve: V = sum w u / sum w. Area pixels whose every sample carried no light face away.
  double se_sum = 0;
  int64_t se_count = 0, all_dark = 0;
  for (int v = 0; v < (plan.area ? H : 0); ++v) {
    for (int u = 0; u < W; ++u) {
      const size_t p = static_cast<size_t>(v) * W + u;
      if (active[p] == 0) continue;  // kept, background or skipped: already written
      const Accum& a = accum[p];
      if (a.sum_w > 0) {
        out(v, u) = static_cast<float>(std::clamp(a.sum_wu / a.sum_w, 0.0, 1.0));
        if (plan.area) {
          se_sum += active[p] == 1 ? StandardError(a, taken, strata) : stopped_se[p];
          ++se_count;
        }
      } else {
        out(v, u) = 0.0f;
        ++all_dark;
      }
    }
  }
  counters.facing += all_dark;
  if (stats != nullptr) {
    *stats = LightUpdateStats{};
    stats->rays_traced = counters.rays;
    stats->pixels_lit_tested = counters.tested;
    stats->skipped_background = counters.background;
    stats->skipped_facing_away = counters.facing;
    stats->skipped_outside_cone = counters.cone;
    stats->skipped_out_of_range = counters.range;
    stats->skipped_unchanged = counters.unchanged;
    stats->error_estimate = se_count > 0 ? se_sum / static_cast<double>(se_count) : 0.0;
    stats->retraced = true;
    stats->milliseconds = elapsed_ms();
  }
  return out;
}

}  // namespace

bool PixelSurface(const VisibilityInput& input, int u, int v, Eigen::Vector3d* p_world,
                  Eigen::Vector3d* n, double* footprint) {
  PixelGeom g;
  if (!Geometry(input, Eigen::Vector3d::Zero(), u, v, &g)) return false;
  *p_world = g.p_world;
  *n = g.n;
  *footprint = g.footprint;
  return true;
}

PixelSkip ClassifyPoint(const Light& light, const Eigen::Vector3d& p_world,
                        const Eigen::Vector3d& n) {
  const LightPlan plan = MakePlan(light, /*with_order=*/false);
  PixelGeom g;
  g.p_world = g.p_local = p_world;
  g.n = n;
  g.footprint = 0;
  return Classify(light, plan, g);
}

double FloatErrorBound(const Eigen::Vector3d& p_local) {
  return Gamma(8) * p_local.cwiseAbs().sum();
}

double ShadowRayOffset(const Eigen::Vector3d& p_local, double footprint, double occluder_max_error,
                       double footprint_factor) {
  return footprint_factor * footprint + occluder_max_error + FloatErrorBound(p_local);
}

bool SpawnShadowRay(const Eigen::Vector3d& p_local, const Eigen::Vector3d& n,
                    const Eigen::Vector3d& wi, double distance, double offset, ShadowRay* ray) {
  // Toward the light's side of the surface.
  const double side = n.dot(wi) >= 0 ? 1.0 : -1.0;
  const Eigen::Vector3d o = p_local + (side * offset) * n;
  Eigen::Vector3d dir = wi;
  double tfar = kInf;
  if (std::isfinite(distance)) {
    const Eigen::Vector3d light_point = p_local + wi * distance;
    const Eigen::Vector3d d = light_point - o;
    const double len = d.norm();
    // Stop short of the light by the same bound, plus the light point's own float error.
    const double stop = offset + FloatErrorBound(light_point);
    // len <= tnear + stop: nothing but the surface itself can lie between (also len == 0).
    if (!(len > offset + stop)) return false;
    dir = d / len;
    tfar = len - stop;
  }
  ray->org[0] = static_cast<float>(o.x());
  ray->org[1] = static_cast<float>(o.y());
  ray->org[2] = static_cast<float>(o.z());
  ray->dir[0] = static_cast<float>(dir.x());
  ray->dir[1] = static_cast<float>(dir.y());
  ray->dir[2] = static_cast<float>(dir.z());
  ray->tnear = static_cast<float>(offset);
  ray->tfar = static_cast<float>(tfar);  // +inf stays +inf
  return true;
}

StatusOr<cv::Mat1f> ComputeVisibility(const SceneBvh& bvh, const VisibilityInput& input,
                                      const Light& light, const VisibilityOptions& options,
                                      LightUpdateStats* stats) {
  return Run(bvh, nullptr, input, light, options, nullptr, nullptr, stats);
}

StatusOr<std::vector<ShadowRay>> GenerateShadowRays(const SceneBvh& bvh,
                                                    const VisibilityInput& input,
                                                    const Light& light,
                                                    const VisibilityOptions& options) {
  RELIGHT_RETURN_IF_ERROR(CheckInput(input, light));
  const LightPlan plan = MakePlan(light);
  if (plan.area)
    return absl::InvalidArgumentError("GenerateShadowRays: point-like lights only (not area)");
  const int W = input.reference->width(), H = input.reference->height();
  cv::Mat1f out(H, W, 0.0f);
  std::vector<Accum> accum(static_cast<size_t>(W) * H);
  std::vector<uint8_t> active(static_cast<size_t>(W) * H, 0);
  Pass pass{&input,  &light, &plan, &options, {nullptr, &bvh, &bvh}, nullptr, W, H, &out, &accum,
            &active, true,   0,     1};
  std::vector<ShadowRay> all;
  std::vector<ShadowRay> rays[3];
  std::vector<RayRef> refs[3];
  Counters c;
  for (int row = 0; row < (H + kTile - 1) / kTile; ++row) {
    for (auto& r : rays) r.clear();
    for (auto& r : refs) r.clear();
    BuildRow(pass, row, rays, refs, &c);
    all.insert(all.end(), rays[kTracePrimary].begin(), rays[kTracePrimary].end());
  }
  return all;
}

StatusOr<cv::Mat1f> UpdateLight(const SceneBvh& bvh, const VisibilityInput& input,
                                const Light* previous, const cv::Mat1f& previous_visibility,
                                const Light& light, const VisibilityOptions& options,
                                LightUpdateStats* stats) {
  RELIGHT_RETURN_IF_ERROR(CheckInput(input, light));
  if (previous != nullptr && SameShadowGeometry(*previous, light) && !previous_visibility.empty()) {
    RELIGHT_RETURN_IF_ERROR(CheckPrevious(input, previous_visibility));
    if (stats != nullptr) {
      *stats = LightUpdateStats{};
      const int64_t fg = cv::countNonZero(input.reference->disparity > 0.0f);
      stats->skipped_unchanged = fg;
      stats->skipped_background = static_cast<int64_t>(input.reference->disparity.total()) - fg;
      stats->retraced = false;
    }
    return previous_visibility.clone();
  }
  return ComputeVisibility(bvh, input, light, options, stats);
}

StatusOr<cv::Mat1f> UpdateForAddedOccluders(const SceneBvh& full_bvh, const SceneBvh& added_bvh,
                                            const VisibilityInput& input, const Light& light,
                                            const cv::Mat1f& previous_visibility,
                                            const VisibilityOptions& options,
                                            LightUpdateStats* stats) {
  RELIGHT_RETURN_IF_ERROR(CheckInput(input, light));
  RELIGHT_RETURN_IF_ERROR(CheckPrevious(input, previous_visibility));
  cv::Mat1b mode(previous_visibility.size(), kKeep);
  for (int v = 0; v < mode.rows; ++v)
    for (int u = 0; u < mode.cols; ++u) {
      const float old = previous_visibility(v, u);
      if (!(input.reference->disparity(v, u) > 0.0f) || old <= 0.0f) continue;  // keep 0
      mode(v, u) = old >= 1.0f ? kTraceSecondary : kTracePrimary;
    }
  // Primary = old + new meshes (penumbra pixels), secondary = the new meshes (fully lit pixels).
  return Run(full_bvh, &added_bvh, input, light, options, &mode, &previous_visibility, stats);
}

StatusOr<cv::Mat1f> UpdateForRemovedOccluders(const SceneBvh& remaining_bvh,
                                              const VisibilityInput& input, const Light& light,
                                              const cv::Mat1f& previous_visibility,
                                              const VisibilityOptions& options,
                                              LightUpdateStats* stats) {
  RELIGHT_RETURN_IF_ERROR(CheckInput(input, light));
  RELIGHT_RETURN_IF_ERROR(CheckPrevious(input, previous_visibility));
  cv::Mat1b mode(previous_visibility.size(), kKeep);
  for (int v = 0; v < mode.rows; ++v)
    for (int u = 0; u < mode.cols; ++u)
      if (input.reference->disparity(v, u) > 0.0f && previous_visibility(v, u) < 1.0f)
        mode(v, u) = kTracePrimary;
  return Run(remaining_bvh, nullptr, input, light, options, &mode, &previous_visibility, stats);
}

}  // namespace relight
