#include "core/visibility.h"

#include <emmintrin.h>  // SSE2 (baseline x86-64): StreamZeros' non-temporal stores, prefetches
#include <tbb/blocked_range.h>
#include <tbb/combinable.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>

#include "core/log.h"
#include "core/shadow_packet.h"
#include "core/shadow_ray.h"

namespace relight {
namespace {

constexpr int kTile = kVisibilityTile;  // one coherent packet of 16 per sample index
// Point-like passes: the grain of the packet loop (about 512 rays; a task costs ~1 us, a packet
// ~1 us). TBB's auto partitioner stops splitting where it sees no need, so a task's range is
// often larger (60 and 120 packets measured on 2 threads); streams are cut to this size anyway.
constexpr int64_t kPacketsPerTask = 32;
constexpr int kExactBatchStrata = 64;  // strata per batch of an exact area-light pass
constexpr double kInf = std::numeric_limits<double>::infinity();

// What a pass does with one pixel.
enum Mode : uint8_t {
  kKeep = 0,       // keep the previous value (incremental updates)
  kTracePrimary,   // classify and trace against the primary BVH
  kTraceSecondary  // classify and trace against the secondary BVH
};

// Why a pixel traced no ray.
using Skip = PixelSkip;

// Light-dependent constants of a pass.
struct LightPlan {
  Light unit;               // the light with unit intensity: visibility never depends on intensity
  int strata = 1;           // SampleCount
  bool area = false;        // non-degenerate area light (fractional visibility)
  std::vector<int> order;   // stratum visiting order, coarse to fine
  double bound_radius = 0;  // area: radius of a sphere around `position` holding the emitter
  // Point-like lights, in the BVH frame: light position (point, spot, degenerate area) or the
  // direction toward the light (directional); spot axis and cone cosines.
  bool directional = false, spot = false;
  Eigen::Vector3d local_position = Eigen::Vector3d::Zero();
  Eigen::Vector3d to_light = Eigen::Vector3d::Zero();
  Eigen::Vector3d axis = Eigen::Vector3d::Zero();
  double cos_outer = -1;
};

// Order in which an adaptive pass visits the side x side strata: deterministic (incremental
// updates and the exact pass see the same samples), and every batch of 4 holds one stratum per
// quadrant of the emitter, so a prefix of 4 j samples is balanced (j per quadrant; a penumbra
// edge crossing the emitter is not over- or under-counted by an uneven prefix).
// side = 2^k: position -> stratum by base-4 digit reversal (the position's lowest digit picks
// the quadrant, the next the sub-quadrant, ...), each digit through {0, 3, 1, 2} so that two
// successive samples of one (sub-)quadrant lie diagonally apart, and the coordinates XOR side/4
// so that the first batch is the 2 x 2 lattice of spacing side / 2 at strata side/4 and
// 3 side/4 per axis (for 64 strata columns 2 and 6: the spread of a 4-stratum light's centres,
// not the emitter's corners, which a penumbra reaches last). Other sides (9, 36, 100 strata: no
// quadrant balance): a first 2 x 2 lattice at side/4 and side - 1 - side/4, then greedy
// farthest-point order. balanced = false (exact passes): greedy
// farthest-point order from stratum 0, the order the exact pass has always summed in, so its
// values stay bit-identical.
std::vector<int> StratumOrder(int strata, bool balanced = true) {
  const int side =
      std::max(1, static_cast<int>(std::lround(std::sqrt(static_cast<double>(strata)))));
  std::vector<int> order;
  order.reserve(strata);
  if (balanced && side * side == strata && std::has_single_bit(static_cast<unsigned>(side))) {
    const int k = std::countr_zero(static_cast<unsigned>(side));
    const int digit[4] = {0, 3, 1, 2};
    const int mask = side / 4;
    for (int pos = 0; pos < strata; ++pos) {
      int x = 0, y = 0;
      for (int i = 0; i < k; ++i) {
        const int d = digit[(pos >> (2 * i)) & 3];
        x |= (d & 1) << (k - 1 - i);
        y |= (d >> 1) << (k - 1 - i);
      }
      order.push_back((y ^ mask) * side + (x ^ mask));
    }
    return order;
  }
  std::vector<double> dist(strata, kInf);
  std::vector<bool> used(strata, false);
  auto take = [&](int s) {
    order.push_back(s);
    used[s] = true;
    const double sx = s % side, sy = s / side;
    for (int i = 0; i < strata; ++i) {
      const double dx = i % side - sx, dy = i / side - sy;
      dist[i] = std::min(dist[i], dx * dx + dy * dy);
    }
  };
  if (!balanced) {
    take(0);
  } else if (side >= 2) {
    const int a = side / 4, b = side - 1 - a;  // symmetric: side 3 -> 0, 2; side 6 -> 1, 4
    for (int y : {a, b})
      for (int x : {a, b})
        if (y * side + x < strata && !used[y * side + x]) take(y * side + x);
  }
  while (static_cast<int>(order.size()) < strata) {
    int best = -1;
    double best_d = -1;
    for (int i = 0; i < strata; ++i) {
      if (!used[i] && dist[i] > best_d) {
        best_d = dist[i];
        best = i;
      }
    }
    take(best);
  }
  return order;
}

LightPlan MakePlan(const Light& light, const Eigen::Vector3d& origin, bool with_order = true) {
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
  plan.directional = light.kind == LightKind::kDirectional;
  plan.spot = light.kind == LightKind::kSpot;
  plan.local_position = light.position - origin;
  // ValidateLight guarantees a finite non-zero direction.
  if (plan.directional) plan.to_light = -light.direction.normalized();
  if (plan.spot) {
    plan.axis = light.direction.normalized();
    plan.cos_outer = std::cos(light.spot_outer_deg * std::numbers::pi / 180.0);
  }
  return plan;
}

// Pixel-level reasons for no ray (before sampling), general form (any light; world point).
Skip Classify(const Light& light, const LightPlan& plan, const Eigen::Vector3d& p_world,
              const Eigen::Vector3d& n) {
  if (light.kind != LightKind::kDirectional && DistanceToLight(light, p_world) > light.range)
    return Skip::kOutOfRange;
  if (!plan.area) {
    const LightSample s = SampleLight(plan.unit, p_world, 0);
    if (s.irradiance.isZero(0.0f)) {
      const bool at_light = !(s.distance > 0);
      return light.kind == LightKind::kSpot && !at_light ? Skip::kOutsideCone : Skip::kFacingAway;
    }
    return n.dot(s.wi) > 0 ? Skip::kNone : Skip::kFacingAway;
  }
  // Area light: every emitter point q lies within bound_radius of the centre c, so n.(q - p) <=
  // n.(c - p) + bound_radius: when that is <= 0 no sample can face the point.
  if (n.dot(light.position - p_world) + plan.bound_radius <= 0) return Skip::kFacingAway;
  // One-sided flat emitters light only the half-space in front of them.
  if (light.shape != AreaShape::kSphere &&
      light.direction.normalized().dot(p_world - light.position) <= 0)
    return Skip::kFacingAway;
  return Skip::kNone;
}

// Per-point accumulators of the (area light) estimator.
struct Accum {
  double sum_w = 0, sum_wu = 0, sum_w2 = 0;
};

// Estimators of one pixel's area-light V (declared, with their formulas, in visibility.h).
double StandardError(const Accum& a, int n, int strata) {
  return AreaStoppingError(a.sum_w, a.sum_wu, a.sum_w2, n, strata);
}
double ExpectedAbsError(const Accum& a, int n, int strata) {
  return AreaReportedError(a.sum_w, a.sum_wu, a.sum_w2, n, strata);
}

struct RayRef {
  int32_t index;  // point-like lights: the pixel; area lights: the surface point
  float weight;   // w_s (area) or 1
};

// State shared by every tile row of a pass.
struct Pass {
  const VisibilitySurface* surface;
  const Light* light;
  const LightPlan* plan;
  const SceneBvh* bvh[3];  // indexed by Mode (kKeep unused)
  const cv::Mat1b* mode;   // null: every pixel kTracePrimary
  double footprint_factor;
  double occluder_max_error;
  float* out;                    // W * H, row-major; rows initialised by InitRows
  const float* previous;         // W * H: the initial values (incremental updates); null: zeros
  std::vector<Accum>* accum;     // area lights: per surface point
  std::vector<uint8_t>* active;  // area lights: per surface point, 1 = sample in this batch
  bool first_pass;
  int s_begin, s_end;  // stratum-order positions traced in this batch (area lights)
};

inline Mode PointMode(const Pass& pass, const VisibilityPoint& sp) {
  return pass.mode == nullptr ? kTracePrimary
                              : static_cast<Mode>(pass.mode->ptr<uint8_t>(0)[sp.pixel]);
}

inline Eigen::Vector3d P(const VisibilityPoint& sp) { return {sp.p[0], sp.p[1], sp.p[2]}; }
inline Eigen::Vector3d N(const VisibilityPoint& sp) { return {sp.n[0], sp.n[1], sp.n[2]}; }

inline double Offset(const Pass& pass, const VisibilityPoint& sp) {
  return ShadowRayOffset(P(sp), sp.footprint, pass.occluder_max_error, pass.footprint_factor);
}

void CountSkip(Skip skip, LightUpdateStats* c) {
  if (skip == Skip::kFacingAway)
    ++c->skipped_facing_away;
  else if (skip == Skip::kOutsideCone)
    ++c->skipped_outside_cone;
  else
    ++c->skipped_out_of_range;
}

// ---- Point-like lights: packets of 16 points (core/shadow_packet.h), no per-ray branches ----

float FloatAtMost(double x) {
  float f = static_cast<float>(x);
  if (static_cast<double>(f) > x) f = std::nextafter(f, -std::numeric_limits<float>::infinity());
  return f;
}

PointLikeConsts MakePointLikeConsts(const LightPlan& plan, double footprint_factor,
                                    double occluder_max_error) {
  PointLikeConsts k;
  k.directional = plan.directional;
  k.spot = plan.spot;
  auto f = [](double x) { return static_cast<float>(x); };
  k.lx = f(plan.local_position.x());
  k.ly = f(plan.local_position.y());
  k.lz = f(plan.local_position.z());
  k.tx = f(plan.to_light.x());
  k.ty = f(plan.to_light.y());
  k.tz = f(plan.to_light.z());
  k.ax = f(plan.axis.x());
  k.ay = f(plan.axis.y());
  k.az = f(plan.axis.z());
  k.cos_outer = f(plan.cos_outer);
  k.range = FloatAtMost(plan.unit.range);
  k.gamma8 = static_cast<float>(FloatGamma(8));
  k.light_error = f(FloatErrorBound(plan.local_position));
  k.factor = f(footprint_factor);
  k.max_error = f(occluder_max_error);
  return k;
}

// Zeros with non-temporal stores: the result is several MB per reference, written once here and
// read back only where a lane writes a pixel, so ordinary stores would read every line in first
// and push the BVH out of the caches the traversal runs from.
void StreamZeros(float* p, size_t n) {
  size_t i = 0;
  for (; i < n && (reinterpret_cast<uintptr_t>(p + i) & 15u) != 0; ++i) p[i] = 0.0f;
  const __m128 zero = _mm_setzero_ps();
  for (; i + 4 <= n; i += 4) _mm_stream_ps(p + i, zero);
  for (; i < n; ++i) p[i] = 0.0f;
  // Non-temporal stores are weakly ordered: fenced before the task ends, so the zeros are visible
  // to whichever thread then writes the lanes' answers to the same lines (after TBB's join).
  _mm_sfence();
}

// Initialises the image rows of one tile row of the result: the previous mask (incremental
// updates) or zeros (background and left-out pixels are 0). Called from TBB tasks (area lights:
// the row's own task; point-like lights: a parallel loop before tracing), so the 4-byte-per-pixel
// result is zeroed and paged in by several threads, not by a serial fill.
void InitRows(const Pass& pass, int tile_row) {
  const int W = pass.surface->width(), H = pass.surface->height();
  const int v0 = tile_row * kTile, v1 = std::min(H, v0 + kTile);
  const size_t begin = static_cast<size_t>(v0) * W, count = static_cast<size_t>(v1 - v0) * W;
  if (pass.previous != nullptr)
    std::copy_n(pass.previous + begin, count, pass.out + begin);
  else
    StreamZeros(pass.out + begin, count);
}

// Set lanes of a 16-lane mask. Inline bit arithmetic: the build targets baseline x86-64 (no
// POPCNT), where std::popcount is a call into libgcc, 1.7 % of a point-light pass in perf.
inline int CountLanes(unsigned mask) {
  unsigned x = mask & 0xFFFFu;
  x = x - ((x >> 1) & 0x5555u);
  x = (x & 0x3333u) + ((x >> 2) & 0x3333u);
  x = (x + (x >> 4)) & 0x0F0Fu;
  return static_cast<int>((x + (x >> 8)) & 0x1Fu);
}

// Generation waits on memory, not on arithmetic (perf: a third of its samples on the first load
// of a packet): the points are read once per pass, 512 bytes per packet, in bursts between
// traversals that the hardware prefetcher does not follow far enough. Packets this far ahead are
// requested while the current one is generated (past the task's range too: the next packets are
// often this thread's next range).
constexpr int64_t kPrefetchPackets = 2;
inline void PrefetchPacket(const PointPacket16& packet) {
  const char* bytes = reinterpret_cast<const char*>(&packet);
  for (size_t line = 0; line < sizeof(PointPacket16); line += 64)
    _mm_prefetch(bytes + line, _MM_HINT_T0);
}

// One packet of an update pass: `mode` (null: a full pass) enables the lanes to retrace and marks
// those that go to the secondary BVH (secondary_bits); kept lanes count as skipped_unchanged.
// Generates the packet and counts what it traces and what it leaves out, by reason.
PacketOutcome GenerateCountedPacket(const PointLikeConsts& k, const PointPacket16& in,
                                    const uint8_t* mode, int32_t* enable, ShadowPacket16* rays,
                                    int32_t* valid, unsigned* secondary_bits, LightUpdateStats* c) {
  if (mode != nullptr) {
    for (int i = 0; i < 16; ++i) {
      const Mode m = in.pixel[i] >= 0 ? static_cast<Mode>(mode[in.pixel[i]]) : kKeep;
      if (in.pixel[i] >= 0 && m == kKeep) ++c->skipped_unchanged;
      enable[i] = m == kKeep ? 0 : -1;
      if (m == kTraceSecondary) *secondary_bits |= 1u << i;
    }
  }
  const PacketOutcome o = GeneratePacket(k, in, mode != nullptr ? enable : nullptr, rays, valid);
  c->pixels_lit_tested += CountLanes(o.trace | o.lit | o.range | o.cone | o.facing);
  c->skipped_out_of_range += CountLanes(o.range);
  c->skipped_outside_cone += CountLanes(o.cone);
  c->skipped_facing_away += CountLanes(o.facing);
  c->rays_traced += CountLanes(o.trace);
  return o;
}

// Point-like lights: packets [b, e), each generated and traced in place (the packet stays in
// L1 between generation and traversal). Pixels decided without a ray are written directly.
void TracePackets(const Pass& pass, const PointLikeConsts& k, int64_t b, int64_t e,
                  LightUpdateStats* c) {
  const std::vector<PointPacket16>& packets = pass.surface->packets();
  const int64_t npackets = static_cast<int64_t>(packets.size());
  alignas(64) ShadowPacket16 rays;
  alignas(64) int32_t valid[16];
  alignas(64) int32_t enable[16];
  alignas(64) int32_t secondary[16];
  const uint8_t* mode = pass.mode != nullptr ? pass.mode->ptr<uint8_t>(0) : nullptr;
  for (int64_t p = b; p < e; ++p) {
    if (p + kPrefetchPackets < npackets) PrefetchPacket(packets[p + kPrefetchPackets]);
    const PointPacket16& in = packets[p];
    unsigned secondary_bits = 0;
    const PacketOutcome o =
        GenerateCountedPacket(k, in, mode, enable, &rays, valid, &secondary_bits, c);
    const unsigned to_secondary = o.trace & secondary_bits;
    if (to_secondary != 0) {
      // Incremental update: lanes that test the secondary BVH only; the primary call then leaves
      // them untouched (Embree writes valid lanes only).
      for (int i = 0; i < 16; ++i) {
        secondary[i] = (to_secondary >> i) & 1u ? -1 : 0;
        if (secondary[i]) valid[i] = 0;
      }
      pass.bvh[kTraceSecondary]->Occluded16(secondary, &rays);
    }
    if (o.trace & ~secondary_bits) pass.bvh[kTracePrimary]->Occluded16(valid, &rays);
    StorePacketVisibility(in, rays.tfar, o, pass.out);
  }
}

// Area lights: one batch of strata for the active points of one tile row; per tile, sample-major
// then the tile's points (coherent packets).
void BuildRowArea(const Pass& pass, int tile_row, std::vector<ShadowRay> rays[3],
                  std::vector<RayRef> refs[3], LightUpdateStats* c) {
  const std::vector<VisibilityPoint>& pts = pass.surface->points();
  const int W = pass.surface->width();
  const LightPlan& plan = *pass.plan;
  const Eigen::Vector3d& origin = pass.surface->origin();
  const int64_t b = pass.surface->row_begin()[tile_row],
                e = pass.surface->row_begin()[tile_row + 1];
  int64_t tile_start = b;
  int32_t idx[kTile * kTile];
  while (tile_start < e) {
    // One tile: the run of points with the same tile column.
    const int tile_col = (pts[tile_start].pixel % W) / kTile;
    int64_t tile_end = tile_start;
    int count = 0;
    while (tile_end < e && (pts[tile_end].pixel % W) / kTile == tile_col) {
      const int64_t i = tile_end++;
      const VisibilityPoint& sp = pts[i];
      const Mode m = PointMode(pass, sp);
      if (pass.first_pass) {
        if (m == kKeep) {
          ++c->skipped_unchanged;
          (*pass.active)[i] = 0;
          continue;
        }
        ++c->pixels_lit_tested;
        const Skip skip = Classify(*pass.light, plan, P(sp) + origin, N(sp));
        if (skip != Skip::kNone) {
          pass.out[sp.pixel] = 0.0f;
          (*pass.active)[i] = 0;
          CountSkip(skip, c);
          continue;
        }
        (*pass.active)[i] = 1;
      } else if ((*pass.active)[i] != 1) {
        continue;
      }
      idx[count++] = static_cast<int32_t>(i);
    }
    tile_start = tile_end;
    for (int s = pass.s_begin; s < pass.s_end; ++s) {
      const int stratum = plan.order[s];
      for (int k = 0; k < count; ++k) {
        const VisibilityPoint& sp = pts[idx[k]];
        const Eigen::Vector3d p = P(sp), n = N(sp);
        const LightSample ls = SampleLight(plan.unit, p + origin, stratum);
        const double cos_theta = n.dot(ls.wi);
        const double w = cos_theta > 0 ? static_cast<double>(ls.irradiance.sum()) * cos_theta : 0.0;
        // This sample carries no light: it neither adds nor needs a ray.
        if (!(w > 0) || !std::isfinite(w)) continue;
        ShadowRay ray;
        if (!SpawnShadowRay(p, n, ls.wi, ls.distance, Offset(pass, sp), &ray)) {
          // The light point is within the offset bound: unblocked without a ray.
          Accum& a = (*pass.accum)[idx[k]];
          a.sum_w += w;
          a.sum_wu += w;
          a.sum_w2 += w * w;
          continue;
        }
        const Mode m = PointMode(pass, sp);
        rays[m].push_back(ray);
        refs[m].push_back({idx[k], static_cast<float>(w)});
      }
    }
  }
}

// Reusable per-thread buffers of a pass (no allocation per tile row once warm): area lights'
// rays, point-like lights' streams (ShadowTracing::kStream), indexed by Mode.
struct RowBuffers {
  std::vector<ShadowRay> rays[3];
  std::vector<RayRef> refs[3];
  std::vector<uint8_t> occluded;
  // Streams are written lane by lane without value-initialisation (a resize would zero 48 bytes
  // per ray that are overwritten at once): capacity in rays, grown by EnsureStreamCapacity.
  std::unique_ptr<ShadowRay1[]> stream[3];
  std::unique_ptr<int32_t[]> stream_pixel[3];
  size_t stream_capacity = 0;
};

void EnsureStreamCapacity(RowBuffers* buf, size_t rays) {
  if (buf->stream_capacity >= rays) return;
  for (int m = kTracePrimary; m <= kTraceSecondary; ++m) {
    buf->stream[m] = std::make_unique_for_overwrite<ShadowRay1[]>(rays);
    buf->stream_pixel[m] = std::make_unique_for_overwrite<int32_t[]>(rays);
  }
  buf->stream_capacity = rays;
}

// Point-like lights, ShadowTracing::kStream: packets are generated as in TracePackets, their
// traced lanes compacted into one stream per BVH, traced by rtcOccluded1M. In chunks of
// kPacketsPerTask packets whatever range TBB hands out (ranges of 120 packets, 92 KB of rays,
// measured on 2 threads): a chunk's stream (about 24 KB) stays in L1/L2 from its generation to
// its traversal.
void TraceStream(const Pass& pass, const PointLikeConsts& k, int64_t b, int64_t e, RowBuffers* buf,
                 LightUpdateStats* c) {
  const std::vector<PointPacket16>& packets = pass.surface->packets();
  const int64_t npackets = static_cast<int64_t>(packets.size());
  alignas(64) ShadowPacket16 rays;
  alignas(64) int32_t valid[16];
  alignas(64) int32_t enable[16];
  const uint8_t* mode = pass.mode != nullptr ? pass.mode->ptr<uint8_t>(0) : nullptr;
  // 16 rays per packet, and AppendToStream's scratch of 16 past the end.
  EnsureStreamCapacity(buf, static_cast<size_t>(16 * kPacketsPerTask + 16));
  for (int64_t chunk = b; chunk < e; chunk += kPacketsPerTask) {
    const int64_t chunk_end = std::min(e, chunk + kPacketsPerTask);
    size_t n[3] = {0, 0, 0};
    for (int64_t p = chunk; p < chunk_end; ++p) {
      if (p + kPrefetchPackets < npackets) PrefetchPacket(packets[p + kPrefetchPackets]);
      const PointPacket16& in = packets[p];
      unsigned secondary_bits = 0;
      const PacketOutcome o =
          GenerateCountedPacket(k, in, mode, enable, &rays, valid, &secondary_bits, c);
      const unsigned decided = o.lit | o.range | o.cone | o.facing;
      for (unsigned bits = decided; bits != 0; bits &= bits - 1) {
        const int i = std::countr_zero(bits);
        pass.out[in.pixel[i]] = (o.lit >> i) & 1u ? 1.0f : 0.0f;
      }
      const unsigned to_secondary = o.trace & secondary_bits;
      n[kTracePrimary] =
          AppendToStream(rays, in.pixel, o.trace & ~to_secondary, buf->stream[kTracePrimary].get(),
                         buf->stream_pixel[kTracePrimary].get(), n[kTracePrimary]);
      if (to_secondary != 0)
        n[kTraceSecondary] =
            AppendToStream(rays, in.pixel, to_secondary, buf->stream[kTraceSecondary].get(),
                           buf->stream_pixel[kTraceSecondary].get(), n[kTraceSecondary]);
    }
    for (int m = kTracePrimary; m <= kTraceSecondary; ++m) {
      if (n[m] == 0) continue;
      ShadowRay1* s = buf->stream[m].get();
      pass.bvh[m]->OccludedStream(std::span<ShadowRay1>(s, n[m]));
      const int32_t* pix = buf->stream_pixel[m].get();
      for (size_t i = 0; i < n[m]; ++i) pass.out[pix[i]] = s[i].tfar < 0.0f ? 0.0f : 1.0f;
    }
  }
}

void TraceRow(const Pass& pass, int tile_row, RowBuffers* buf, LightUpdateStats* c) {
  for (auto& r : buf->rays) r.clear();
  for (auto& r : buf->refs) r.clear();
  BuildRowArea(pass, tile_row, buf->rays, buf->refs, c);
  for (int m = kTracePrimary; m <= kTraceSecondary; ++m) {
    const std::vector<ShadowRay>& rays = buf->rays[m];
    const std::vector<RayRef>& refs = buf->refs[m];
    if (rays.empty()) continue;
    buf->occluded.resize(rays.size());
    pass.bvh[m]->Occluded(rays, buf->occluded);
    c->rays_traced += static_cast<int64_t>(rays.size());
    for (size_t i = 0; i < refs.size(); ++i) {
      Accum& a = (*pass.accum)[refs[i].index];
      const double w = refs[i].weight;
      a.sum_w += w;
      if (!buf->occluded[i]) a.sum_wu += w;
      a.sum_w2 += w * w;
    }
  }
}

Status CheckInput(const VisibilityInput& in, const Light& light) {
  RELIGHT_RETURN_IF_ERROR(CheckVisibilityPlanes(in));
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

// The surface a pass uses: the caller's (checked against the BVH frame) or a temporary one.
StatusOr<const VisibilitySurface*> SurfaceFor(const VisibilityInput& in, const SceneBvh& bvh,
                                              std::optional<VisibilitySurface>* temp) {
  if (in.surface != nullptr) {
    const VisibilitySurface& s = *in.surface;
    if (s.width() != in.reference->width() || s.height() != in.reference->height())
      return absl::InvalidArgumentError(absl::StrCat("visibility: surface of reference ",
                                                     in.reference->name, " has the wrong size"));
    if (s.origin() != bvh.origin())
      return absl::InvalidArgumentError(
          absl::StrCat("visibility: surface of reference ", in.reference->name,
                       " was built for another BVH frame (origin differs)"));
    return in.surface;
  }
  RELIGHT_ASSIGN_OR_RETURN(VisibilitySurface s, VisibilitySurface::Build(in, bvh.origin()));
  temp->emplace(std::move(s));
  return &**temp;
}

// The one engine behind every entry point. `mode` null = full pass against `primary`.
StatusOr<cv::Mat1f> Run(const SceneBvh& primary, const SceneBvh* secondary,
                        const VisibilityInput& in, const Light& requested,
                        const VisibilityOptions& options, const cv::Mat1b* mode,
                        const cv::Mat1f* previous, LightUpdateStats* stats) {
  RELIGHT_RETURN_IF_ERROR(CheckInput(in, requested));
  // Sampling assumes unit directions and tangents (lights.h); a caller's 1e200 * d is d here.
  const Light light = CanonicalLight(requested);
  if (secondary != nullptr && secondary->origin() != primary.origin())
    return absl::InvalidArgumentError(
        "visibility: the two BVHs of an update have different frames");
  const auto start = std::chrono::steady_clock::now();
  std::optional<VisibilitySurface> temp;
  RELIGHT_ASSIGN_OR_RETURN(const VisibilitySurface* surface, SurfaceFor(in, primary, &temp));
  const int W = in.reference->width(), H = in.reference->height();
  LightPlan plan = MakePlan(light, primary.origin());  // order replaced below for exact passes
  // Not initialised here: every tile row's task initialises its rows first (InitRows).
  cv::Mat1f out(H, W);
  const cv::Mat1f prev = previous != nullptr && !previous->isContinuous() ? previous->clone()
                         : previous != nullptr                            ? *previous
                                                                          : cv::Mat1f();
  const size_t npts = surface->points().size();
  // Accumulators only for area lights (point-like lights write each ray's answer directly).
  std::vector<Accum> accum(plan.area ? npts : 0);
  // Area lights, per surface point: 0 = no sampling (kept, skipped), 1 = sampling, 2 = converged.
  std::vector<uint8_t> active(plan.area ? npts : 0, 0);
  std::vector<float> stopped_error(plan.area ? npts : 0, 0.0f);
  // Per-task counts, folded together at the end (LightUpdateStats::Add).
  tbb::combinable<LightUpdateStats> counts;

  Pass pass{surface,
            &light,
            &plan,
            {nullptr, &primary, secondary != nullptr ? secondary : &primary},
            mode,
            options.footprint_factor,
            in.occluder_max_error,
            out.ptr<float>(0),
            previous != nullptr ? prev.ptr<float>(0) : nullptr,
            &accum,
            &active,
            true,
            0,
            0};
  const int strata = plan.strata;
  const double target = options.budget.error_target;
  const double budget_ms = options.budget.time_budget_ms;
  const bool adaptive = plan.area && (target > 0 || budget_ms > 0);
  if (plan.area && !adaptive) plan.order = StratumOrder(plan.strata, /*balanced=*/false);
  // Exact passes run in batches of kExactBatchStrata too, only so that a cancel is seen within a
  // batch of a tile row (a 4096-wide row at 1024 strata is 1.7e7 rays); each pixel still adds its
  // strata in the same order, so the result is the same, bit for bit.
  const int first =
      adaptive ? std::clamp(options.first_batch, 1, strata) : std::min(strata, kExactBatchStrata);
  const int later = adaptive ? std::max(1, options.later_batch) : kExactBatchStrata;
  const int tile_rows = static_cast<int>(surface->row_begin().size()) - 1;
  auto elapsed_ms = [&] {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
        .count();
  };
  tbb::enumerable_thread_specific<RowBuffers> buffers;
  auto cancelled = [cancel = options.cancel] {
    return cancel != nullptr && cancel->load(std::memory_order_relaxed);
  };
  const Status kCancelled = absl::CancelledError("visibility: cancelled");

  int taken = 0;
  std::vector<int32_t> point_of;  // adaptive area passes: pixel -> surface point (-1: none)
  if (!plan.area) {
    // Point-like lights: one sample per pixel, packets of the surface traced in place.
    const PointLikeConsts k =
        MakePointLikeConsts(plan, options.footprint_factor, in.occluder_max_error);
    const bool stream = options.tracing == ShadowTracing::kStream;
    // Rows are initialised first (memory-bound), then the packets are traced in ranges of equal
    // size: tile rows hold from 0 to W / 4 packets, so ranges of rows would balance badly.
    tbb::parallel_for(tbb::blocked_range<int>(0, tile_rows, 4),
                      [&](const tbb::blocked_range<int>& r) {
                        for (int row = r.begin(); row < r.end(); ++row) InitRows(pass, row);
                      });
    const int64_t npackets = static_cast<int64_t>(surface->packets().size());
    tbb::parallel_for(tbb::blocked_range<int64_t>(0, npackets, kPacketsPerTask),
                      [&](const tbb::blocked_range<int64_t>& r) {
                        if (cancelled()) return;
                        LightUpdateStats c;
                        if (stream)
                          TraceStream(pass, k, r.begin(), r.end(), &buffers.local(), &c);
                        else
                          TracePackets(pass, k, r.begin(), r.end(), &c);
                        counts.local().Add(c);
                      });
    if (cancelled()) return kCancelled;
  }
  while (plan.area) {
    pass.s_begin = taken;
    pass.s_end = pass.first_pass ? first : std::min(strata, taken + later);
    tbb::parallel_for(tbb::blocked_range<int>(0, tile_rows, 1),
                      [&](const tbb::blocked_range<int>& r) {
                        if (cancelled()) return;
                        LightUpdateStats c;
                        RowBuffers& buf = buffers.local();
                        for (int row = r.begin(); row < r.end() && !cancelled(); ++row) {
                          if (pass.first_pass) InitRows(pass, row);
                          TraceRow(pass, row, &buf, &c);
                        }
                        counts.local().Add(c);
                      });
    if (cancelled()) return kCancelled;
    taken = pass.s_end;
    pass.first_pass = false;
    if (taken >= strata) break;
    if (budget_ms > 0 && elapsed_ms() >= budget_ms) break;
    // Points below the error target stop; a target of 0 with only a time budget refines all.
    // A point whose samples all agree (V^ = 0 or 1) next to a sampled 4-neighbour whose V^
    // differs from it by more than the target is at a shadow edge or in a penumbra that its own
    // samples have not reached yet: it goes on sampling (until its samples disagree and its
    // standard error meets the target, or its neighbours agree, or all strata are traced).
    // Decided on the state after the batch: independent of the order of the points.
    if (target > 0 && point_of.empty()) {
      point_of.assign(static_cast<size_t>(W) * H, -1);
      for (size_t i = 0; i < npts; ++i)
        point_of[surface->points()[i].pixel] = static_cast<int32_t>(i);
    }
    auto estimate = [&](size_t i) { return accum[i].sum_wu / accum[i].sum_w; };
    auto at_edge = [&](size_t i) {
      const Accum& a = accum[i];
      if (!(a.sum_w > 0) || (a.sum_wu > 0 && a.sum_wu < a.sum_w)) return false;
      const double vi = estimate(i);
      const int pixel = surface->points()[i].pixel, u = pixel % W, v = pixel / W;
      const int du[4] = {-1, 1, 0, 0}, dv[4] = {0, 0, -1, 1};
      for (int k = 0; k < 4; ++k) {
        const int nu = u + du[k], nv = v + dv[k];
        if (nu < 0 || nv < 0 || nu >= W || nv >= H) continue;
        const int32_t j = point_of[static_cast<size_t>(nv) * W + nu];
        if (j < 0 || active[j] == 0 || !(accum[j].sum_w > 0)) continue;
        if (std::abs(estimate(j) - vi) > target) return true;
      }
      return false;
    };
    int64_t remaining = 0;
    for (size_t i = 0; i < npts; ++i) {
      if (active[i] != 1) continue;
      const double se = StandardError(accum[i], taken, strata);
      if (target > 0 && se <= target && !at_edge(i)) {
        active[i] = 2;  // converged: stops sampling
        stopped_error[i] = static_cast<float>(ExpectedAbsError(accum[i], taken, strata));
      } else {
        ++remaining;
      }
    }
    if (remaining == 0) break;
  }

  // Resolve (area lights): V = sum w u / sum w; points whose every sample carried no light face
  // away.
  double se_sum = 0;
  int64_t se_count = 0, all_dark = 0;
  bool stopped_early = false;  // a point converged, or the budget ended, before all strata
  for (size_t i = 0; i < (plan.area ? npts : 0); ++i) {
    if (active[i] == 0) continue;  // kept or skipped: already written
    if (active[i] == 2 || taken < strata) stopped_early = true;
    const Accum& a = accum[i];
    float& o = out.ptr<float>(0)[surface->points()[i].pixel];
    if (a.sum_w > 0) {
      o = static_cast<float>(std::clamp(a.sum_wu / a.sum_w, 0.0, 1.0));
      se_sum += active[i] == 1 ? ExpectedAbsError(a, taken, strata) : stopped_error[i];
      ++se_count;
    } else {
      o = 0.0f;
      ++all_dark;
    }
  }
  LightUpdateStats total;
  counts.combine_each([&](const LightUpdateStats& c) { total.Add(c); });
  total.skipped_facing_away += all_dark;
  total.skipped_background = surface->background_pixels();
  total.error_estimate = se_count > 0 ? se_sum / static_cast<double>(se_count) : 0.0;
  total.approximate = stopped_early;
  total.retraced = true;
  total.milliseconds = elapsed_ms();
  if (stats != nullptr) *stats = total;
  return out;
}

}  // namespace

// Why smoothed: the plain p (1 - p) / m is 0 when the samples agree, which stopped such pixels
// after the first batch and missed penumbrae its first samples did not reach (the estimate was
// 2-50x below the measured error, docs/visibility.md).
double AreaStoppingError(double sum_w, double sum_wu, double sum_w2, int n, int strata) {
  if (!(sum_w > 0)) return kInf;  // no light-facing sample yet: unknown
  if (n >= strata) return 0.0;
  const double p = std::clamp(sum_wu / sum_w, 0.0, 1.0);
  // sum_w2 > 0 whenever sum_w > 0 (every sample has w > 0); the max guards underflow.
  const double m = sum_w * sum_w / std::max(sum_w2, 1e-300);
  const double ps = (p * m + 0.5) / (m + 1);
  const double fpc = strata > 1 ? static_cast<double>(strata - n) / (strata - 1) : 0.0;
  return std::sqrt(std::max(0.0, ps * (1 - ps) / (m + 1) * fpc));
}

double AreaReportedError(double sum_w, double sum_wu, double sum_w2, int n, int strata) {
  if (!(sum_w > 0) || n >= strata) return 0.0;
  const double p = std::clamp(sum_wu / sum_w, 0.0, 1.0);
  const double m = sum_w * sum_w / std::max(sum_w2, 1e-300);
  const double fpc = strata > 1 ? static_cast<double>(strata - n) / (strata - 1) : 0.0;
  return std::sqrt(2.0 / std::numbers::pi) * std::sqrt(std::max(0.0, p * (1 - p) / m * fpc));
}

PixelSkip ClassifyPoint(const Light& requested, const Eigen::Vector3d& p_world,
                        const Eigen::Vector3d& n) {
  const Light light = CanonicalLight(requested);
  const LightPlan plan = MakePlan(light, Eigen::Vector3d::Zero(), /*with_order=*/false);
  return Classify(light, plan, p_world, n);
}

StatusOr<cv::Mat1f> ComputeVisibility(const SceneBvh& bvh, const VisibilityInput& input,
                                      const Light& light, const VisibilityOptions& options,
                                      LightUpdateStats* stats) {
  return Run(bvh, nullptr, input, light, options, nullptr, nullptr, stats);
}

StatusOr<std::vector<ShadowRayPacket>> GenerateShadowPackets(const SceneBvh& bvh,
                                                             const VisibilityInput& input,
                                                             const Light& requested,
                                                             const VisibilityOptions& options) {
  RELIGHT_RETURN_IF_ERROR(CheckInput(input, requested));
  const Light light = CanonicalLight(requested);
  const LightPlan plan = MakePlan(light, bvh.origin(), /*with_order=*/false);
  if (plan.area)
    return absl::InvalidArgumentError("GenerateShadowRays: point-like lights only (not area)");
  std::optional<VisibilitySurface> temp;
  RELIGHT_ASSIGN_OR_RETURN(const VisibilitySurface* surface, SurfaceFor(input, bvh, &temp));
  const PointLikeConsts k =
      MakePointLikeConsts(plan, options.footprint_factor, input.occluder_max_error);
  std::vector<ShadowRayPacket> packets(surface->packets().size());
  for (size_t p = 0; p < packets.size(); ++p)
    GeneratePacket(k, surface->packets()[p], nullptr, &packets[p].rays, packets[p].valid);
  return packets;
}

StatusOr<std::vector<ShadowRay>> GenerateShadowRays(const SceneBvh& bvh,
                                                    const VisibilityInput& input,
                                                    const Light& light,
                                                    const VisibilityOptions& options) {
  RELIGHT_ASSIGN_OR_RETURN(std::vector<ShadowRayPacket> packets,
                           GenerateShadowPackets(bvh, input, light, options));
  std::vector<ShadowRay> all;
  for (const ShadowRayPacket& p : packets)
    for (int i = 0; i < 16; ++i) {
      if (!p.valid[i]) continue;
      const ShadowPacket16& r = p.rays;
      all.push_back(ShadowRay{{r.org_x[i], r.org_y[i], r.org_z[i]},
                              r.tnear[i],
                              {r.dir_x[i], r.dir_y[i], r.dir_z[i]},
                              r.tfar[i]});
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
