#include "core/raycast.h"

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "core/environment.h"
#include "core/raycast_gather.h"
#include "core/raycast_silhouette.h"

namespace relight {
namespace {

using Clock = std::chrono::steady_clock;
double MsSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}
constexpr int kTile = 4;  // 4 x 4 pixels = one packet of 16
constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr double kInfD = std::numeric_limits<double>::infinity();
// Pixels: margin of the culling rectangle (float rays and bounds, the retrace jitter).
constexpr double kCullPadPixels = 2.0;

Status ValidateRayCast(const Camera& desired, const SceneBvh& bvh,
                       std::span<const ViewSource> sources, size_t n_lights) {
  if (desired.width() <= 0 || desired.height() <= 0) {
    return absl::InvalidArgumentError("desired camera has no size");
  }
  if (bvh.num_meshes() != sources.size()) {
    return absl::InvalidArgumentError(absl::StrCat("ray cast: the BVH holds ", bvh.num_meshes(),
                                                   " meshes for ", sources.size(), " sources"));
  }
  for (size_t i = 0; i < sources.size(); ++i) {
    RELIGHT_RETURN_IF_ERROR(ValidateViewSource(sources[i], i, n_lights));
    if (sources[i].mesh == nullptr) {
      return absl::InvalidArgumentError(
          absl::StrCat("view source ", i, ": ray cast needs its full-resolution mesh"));
    }
  }
  return absl::OkStatus();
}

// A ray from the desired centre `org` (BVH-local) along `d`, from t_near on.
ShadowRay DesiredRay(const Eigen::Vector3f& org, const Eigen::Vector3d& d, float t_near) {
  return ShadowRay{
      {org.x(), org.y(), org.z()},
      t_near,
      {static_cast<float>(d.x()), static_cast<float>(d.y()), static_cast<float>(d.z())},
      kInf};
}

// The tiles whose rays can meet the BVH's bounding box, as inclusive index ranges (empty, u0 > u1
// or v0 > v1, when the box projects off the image); tiles outside are not traced (their pixels
// are misses, as tracing them would give).
struct TileRect {
  int u0, u1, v0, v1;
  bool Contains(int tx, int ty) const { return tx >= u0 && tx <= u1 && ty >= v0 && ty <= v1; }
};

// The box's corners projected into the desired image, a rectangle grown by kCullPadPixels (float
// rays and bounds); every tile when the scene is empty, a corner is not in front of the desired
// camera or the projected bounds are not finite.
TileRect TilesThatCanHit(const Camera& desired, const SceneBvh& bvh, int tiles_x, int tile_rows) {
  TileRect all{0, tiles_x - 1, 0, tile_rows - 1};
  const Eigen::Vector3d eye = desired.center();
  const Eigen::Vector3f& b_lo = bvh.local_lower();
  const Eigen::Vector3f& b_hi = bvh.local_upper();
  const double lo[3] = {b_lo.x(), b_lo.y(), b_lo.z()}, hi[3] = {b_hi.x(), b_hi.y(), b_hi.z()};
  if (!(lo[0] <= hi[0] && lo[1] <= hi[1] && lo[2] <= hi[2])) return all;  // empty scene
  double u_min = kInfD, u_max = -kInfD, v_min = kInfD, v_max = -kInfD;
  for (int c = 0; c < 8; ++c) {
    const Eigen::Vector3d corner =
        bvh.origin() +
        Eigen::Vector3d((c & 1) ? hi[0] : lo[0], (c & 2) ? hi[1] : lo[1], (c & 4) ? hi[2] : lo[2]);
    const Eigen::Vector3d p = desired.P_inverse() * (corner - eye);
    if (!(p.z() > 1e-9 * (corner - eye).norm())) return all;  // at or behind the centre's plane
    u_min = std::min(u_min, p.x() / p.z());
    u_max = std::max(u_max, p.x() / p.z());
    v_min = std::min(v_min, p.y() / p.z());
    v_max = std::max(v_max, p.y() / p.z());
  }
  if (!std::isfinite(u_min + u_max + v_min + v_max)) return all;
  auto tile_of = [](double x, int n_tiles) {
    return static_cast<int>(std::clamp(std::floor(x / kTile), -1.0, static_cast<double>(n_tiles)));
  };
  return TileRect{std::max(0, tile_of(u_min - kCullPadPixels, tiles_x)),
                  std::min(tiles_x - 1, tile_of(u_max + kCullPadPixels, tiles_x)),
                  std::max(0, tile_of(v_min - kCullPadPixels, tile_rows)),
                  std::min(tile_rows - 1, tile_of(v_max + kCullPadPixels, tile_rows))};
}

// What every desired pixel's shading reads, and the frame it writes. const is shallow: Write (and
// Resolve through it) changes `frame`, so callers on several threads write disjoint pixels (each
// desired pixel belongs to one tile row, or to one row of the silhouette pass).
struct RayCastContext {
  const Camera& desired;
  const SceneBvh& bvh;
  std::span<const ViewSource> sources;
  const std::vector<RayCastSource>& views;
  std::span<const Light> lights;
  const MaterialTable& materials;
  Frame& frame;
  Eigen::Vector3d eye;  // the desired centre, world
  Eigen::Vector3f org;  // the desired centre, BVH-local (the rays' origin)
  bool specular;        // any material has a specular term

  bool Usable(const RayHit& hit) const {
    return hit.hit && hit.t > 0 && std::isfinite(hit.t) && hit.mesh_id < sources.size() &&
           hit.triangle_id < sources[hit.mesh_id].mesh->triangles.size();
  }

  // The colour of a surface point X from blended samples (`use_cache`: their cached
  // view-independent term); counts the pixels given a specular term.
  Eigen::Vector3f Shade(const GatheredSample& blended, const Eigen::Vector3d& X, const Material& m,
                        bool use_cache, int64_t& spec_count) const {
    SurfacePoint p;
    p.position = X;
    p.albedo = blended.albedo;
    const float n_len = blended.normal.norm();
    p.normal = n_len > 1e-6f ? Eigen::Vector3f(blended.normal / n_len)
                             : Eigen::Vector3f::Zero();  // opposite / absent: ambient only
    const std::span<const float> vis(blended.vis.data(), lights.size());
    Eigen::Vector3f colour = use_cache ? blended.cached : ShadeViewIndependent(p, m, lights, vis);
    if (specular && m.has_specular()) {
      colour += ShadeSpecular(p, m, eye, lights, vis);
      ++spec_count;
    }
    return SaturateRadiance(colour);  // blends and diffuse + specular may pass FLT_MAX
  }

  void Write(int u, int v, const Eigen::Vector3f& colour, float depth, int source,
             int pixel) const {
    frame.rgb(v, u) = cv::Vec3f(colour.x(), colour.y(), colour.z());
    frame.valid(v, u) = 255;
    frame.depth(v, u) = depth;
    frame.source_reference(v, u) = source;
    frame.source_pixel(v, u) = pixel;
  }

  // Shades desired pixel (u, v) from a usable hit; false (nothing written) when may_skip and the
  // hit is an unconfirmed edge-on triangle.
  bool Resolve(GatherScratch& sc, const RayHit& hit, int u, int v, bool may_skip,
               int64_t& spec_count) const {
    const Eigen::Vector3d X = eye + static_cast<double>(hit.t) * desired.Ray(u, v);
    GatherResult gathered;
    if (!GatherAtHit(views, hit, eye, X, lights.size(), may_skip, sc, gathered)) return false;
    const GatheredSample& blended = sc.blended;
    const int best = gathered.best_source;
    // The material is read only for shading from the blended data or for specular.
    const Material& m = views[best].cached_only && !gathered.back_side
                            ? materials.default_material
                            : SourceMaterial(*views[best].s, materials, blended.pixel);
    const Eigen::Vector3f colour = Shade(blended, X, m, gathered.all_cached, spec_count);
    Write(u, v, colour, hit.t, best, blended.pixel);
    return true;
  }
};

// One thread's buffers for a tile row (kept between rows and frames: thread_local below). `rays`
// and `hits` are scratch that each step below overwrites; what a later step needs is queued in
// `pending` (with copies of its hits) and `missed_px`.
struct TileRowBuffers {
  struct Pending {
    int pixel;
    RayHit first, last;
  };
  std::vector<ShadowRay> rays;
  std::vector<RayHit> hits;
  // Desired pixel of each primary ray: (u, v) kept apart, so that the per-ray loops divide
  // nothing (two integer divisions per pixel were a measurable part of the tile loop).
  std::vector<int> pixel_u, pixel_v;
  std::vector<Pending> pending;   // skipped skirt hits, retraced from behind
  std::vector<int> missed_px;     // missed rays near a hit (v * width + u), retraced jittered
  std::vector<uint8_t> band_hit;  // per column: a usable hit in the tile row

  // Sizes the ray buffers for one tile row (the steps index them, they do not push_back) and
  // empties the queues.
  void PrepareRow(size_t n_rays) {
    rays.resize(n_rays);
    hits.resize(n_rays);
    pixel_u.resize(n_rays);
    pixel_v.resize(n_rays);
    pending.clear();
    missed_px.clear();
  }
};

// Per task: pixels given a specular term, and pixels left unwritten (any: run FillSilhouettes).
struct TileRowCounts {
  int64_t specular = 0;
  int64_t missed = 0;
};

// Primary rays of tile row `tr`, in tile order: 16 consecutive rays form one 4 x 4 packet.
// Resolves every usable hit; queues skipped skirt hits in buf.pending and missed rays near a hit
// in buf.missed_px.
void TracePrimaryRays(const RayCastContext& ctx, const TileRect& tiles, int tr, int tiles_x,
                      TileRowBuffers& buf, GatherScratch& sc, std::atomic<int64_t>& trace_us,
                      TileRowCounts& counts) {
  const int dw = ctx.desired.width(), dh = ctx.desired.height();
  buf.PrepareRow(static_cast<size_t>(tiles_x) * kTile * kTile);
  size_t n = 0;
  for (int tx = 0; tx < tiles_x; ++tx) {
    for (int j = 0; j < kTile * kTile; ++j) {
      const int u = tx * kTile + j % kTile, v = tr * kTile + j / kTile;
      if (u >= dw || v >= dh) continue;
      if (!tiles.Contains(tx, tr)) {
        ++counts.missed;  // culled: cannot meet the bounding box
        continue;
      }
      buf.rays[n] = DesiredRay(ctx.org, ctx.desired.Ray(u, v), 0.0f);
      buf.pixel_u[n] = u;
      buf.pixel_v[n] = v;
      ++n;
    }
  }
  const auto tt = Clock::now();
  ctx.bvh.Intersect(std::span<const ShadowRay>(buf.rays.data(), n),
                    std::span<RayHit>(buf.hits.data(), n));
  trace_us += static_cast<int64_t>(MsSince(tt) * 1000.0);
  // Columns of this tile row with any usable hit (for the retrace of misses).
  buf.band_hit.assign(static_cast<size_t>(dw), 0);
  for (size_t k = 0; k < n; ++k) {
    if (ctx.Usable(buf.hits[k])) buf.band_hit[buf.pixel_u[k]] = 1;
  }
  for (size_t k = 0; k < n; ++k) {
    const RayHit& hit = buf.hits[k];
    const int u = buf.pixel_u[k], v = buf.pixel_v[k];
    if (!ctx.Usable(hit)) {
      // (a bad id cannot happen for a matching BVH)
      bool near_hit = false;
      for (int du = -kRayCastMissReach; du <= kRayCastMissReach && !near_hit; ++du) {
        near_hit = u + du >= 0 && u + du < dw && buf.band_hit[u + du];
      }
      if (near_hit) {
        buf.missed_px.push_back(v * dw + u);
      } else {
        ++counts.missed;
      }
      continue;
    }
    if (!ctx.Resolve(sc, hit, u, v, true, counts.specular))
      buf.pending.push_back({v * dw + u, hit, hit});
  }
}

// A ray exactly through a mesh vertex can slip between its triangles (float edge tests): missed
// rays within kRayCastMissReach columns of a hit of the same tile row (a vertex slip is
// surrounded by hits; far from every hit lies background) are retraced once kRayCastMissJitter
// pixels off the centre.
void RetraceMisses(const RayCastContext& ctx, TileRowBuffers& buf, GatherScratch& sc,
                   TileRowCounts& counts) {
  if (buf.missed_px.empty()) return;
  const int dw = ctx.desired.width();
  const size_t m = buf.missed_px.size();
  for (size_t k = 0; k < m; ++k) {
    const int u = buf.missed_px[k] % dw, v = buf.missed_px[k] / dw;
    buf.rays[k] =
        DesiredRay(ctx.org, ctx.desired.Ray(u + kRayCastMissJitter, v + kRayCastMissJitter), 0.0f);
  }
  ctx.bvh.Intersect(std::span<const ShadowRay>(buf.rays.data(), m),
                    std::span<RayHit>(buf.hits.data(), m));
  for (size_t k = 0; k < m; ++k) {
    const int u = buf.missed_px[k] % dw, v = buf.missed_px[k] / dw;
    if (ctx.Usable(buf.hits[k])) {
      ctx.Resolve(sc, buf.hits[k], u, v, false, counts.specular);
    } else {
      ++counts.missed;
    }
  }
}

// Retraces skipped skirt hits from just behind them; a ray that then misses keeps its first hit.
// The last round skips nothing.
void RetraceSkirts(const RayCastContext& ctx, TileRowBuffers& buf, GatherScratch& sc,
                   TileRowCounts& counts) {
  const int dw = ctx.desired.width();
  auto& pending = buf.pending;
  for (int round = 1; round <= kRayCastMaxRetraces && !pending.empty(); ++round) {
    const size_t m = pending.size();
    for (size_t k = 0; k < m; ++k) {
      const int u = pending[k].pixel % dw, v = pending[k].pixel / dw;
      buf.rays[k] = DesiredRay(ctx.org, ctx.desired.Ray(u, v),
                               pending[k].last.t * (1.0f + kRayCastRetraceStep));
    }
    ctx.bvh.Intersect(std::span<const ShadowRay>(buf.rays.data(), m),
                      std::span<RayHit>(buf.hits.data(), m));
    size_t kept = 0;
    for (size_t k = 0; k < m; ++k) {
      const int u = pending[k].pixel % dw, v = pending[k].pixel / dw;
      if (!ctx.Usable(buf.hits[k])) {
        ctx.Resolve(sc, pending[k].first, u, v, false, counts.specular);
      } else if (!ctx.Resolve(sc, buf.hits[k], u, v, round < kRayCastMaxRetraces,
                              counts.specular)) {
        pending[kept] = pending[k];
        pending[kept++].last = buf.hits[k];
      }
    }
    pending.resize(kept);
  }
}

// Silhouette fallback (core/raycast_silhouette.h): a missed pixel within kRayCastSilhouetteReach
// pixels of a hit takes the nearest border-pixel square splat that the references' samples
// confirm. Returns the pixels given a specular term.
int64_t FillSilhouettes(const RayCastContext& ctx) {
  constexpr int reach = kRayCastSilhouetteReach;
  const int dw = ctx.desired.width(), dh = ctx.desired.height();
  const size_t n_src = ctx.sources.size(), n_lights = ctx.lights.size();
  const cv::Mat kernel = cv::Mat::ones(2 * reach + 1, 2 * reach + 1, CV_8U);
  // The ray-cast hits as they were before the fallback (the fallback reads its seeds there, so
  // that pixels it fills never seed others: no dependence on the order of rows or threads).
  // Local to the call (not thread_local: a TBB thread waiting in the parallel_for below may
  // start another frame).
  cv::Mat1b valid0 = ctx.frame.valid.clone(), near_hit;
  cv::Mat1f depth0 = ctx.frame.depth.clone();
  cv::dilate(valid0, near_hit, kernel);
  std::atomic<int64_t> specular_pixels{0};
  tbb::parallel_for(tbb::blocked_range<int>(0, dh, 16), [&](const tbb::blocked_range<int>& rows) {
    GatheredSample s;
    // Per source: the near seed's 3 x 3 block centre (INT_MIN: none).
    std::vector<std::pair<int, int>> seed_block(n_src);
    int64_t spec_count = 0;
    for (int v = rows.begin(); v < rows.end(); ++v) {
      for (int u = 0; u < dw; ++u) {
        if (valid0(v, u) || !near_hit(v, u)) continue;
        // Seed depths: the nearest and farthest hit around (a silhouette may lie on either).
        float z_lo = kInf, z_hi = 0;
        for (int dv = -reach; dv <= reach; ++dv) {
          for (int du = -reach; du <= reach; ++du) {
            const int uu = u + du, vv = v + dv;
            if (uu < 0 || vv < 0 || uu >= dw || vv >= dh || !valid0(vv, uu)) continue;
            z_lo = std::min(z_lo, depth0(vv, uu));
            z_hi = std::max(z_hi, depth0(vv, uu));
          }
        }
        if (!(z_lo <= z_hi)) continue;
        const SilhouetteSplat splat =
            FindSilhouetteSplat(ctx.views, ctx.eye, ctx.desired.Ray(u, v), z_lo, z_hi, seed_block);
        if (splat.source < 0) continue;
        const int j = splat.source, pixel = splat.pixel;
        ClearSample(s, n_lights);
        Accumulate(ctx.views[j], pixel, 1.0f, n_lights, s);
        s.pixel = pixel;
        const SurfacePoint sp = SourceSurfacePoint(ctx.sources[j], pixel);
        const Material& m = SourceMaterial(ctx.sources[j], ctx.materials, pixel);
        const Eigen::Vector3f colour =
            ctx.Shade(s, sp.position, m, ctx.views[j].cache != nullptr, spec_count);
        ctx.Write(u, v, colour, static_cast<float>(splat.t), j, pixel);
      }
    }
    specular_pixels += spec_count;
  });
  return specular_pixels.load();
}

}  // namespace

StatusOr<Frame> RenderRayCast(const Camera& desired, const SceneBvh& bvh,
                              std::span<const ViewSource> sources, std::span<const Light> lights,
                              const MaterialTable& materials, const RenderOptions& options) {
  return RenderRayCast(desired, bvh, sources, lights, materials, options, nullptr);
}

StatusOr<Frame> RenderRayCast(const Camera& desired, const SceneBvh& bvh,
                              std::span<const ViewSource> sources, std::span<const Light> lights,
                              const MaterialTable& materials, const RenderOptions& options,
                              ViewWorkspace* workspace) {
  const auto t0 = Clock::now();
  RELIGHT_RETURN_IF_ERROR(ValidateRayCast(desired, bvh, sources, lights.size()));
  // The ray cast needs no ViewWorkspace buffers (its silhouette fallback copies two planes of
  // the frame when any ray missed).
  (void)workspace;
  Frame frame = MakeEmptyFrame(desired, options);
  const bool specular = materials.any_specular();
  std::vector<RayCastSource> views =
      MakeRayCastSources(sources, lights.size(), options.use_shading_cache, specular);
  for (size_t j = 0; j < views.size(); ++j) {
    if (sources[j].ref->camera == desired) {
      views[j].is_desired_camera = true;
      break;
    }
  }
  const Eigen::Vector3d eye = desired.center();
  const RayCastContext ctx{.desired = desired,
                           .bvh = bvh,
                           .sources = sources,
                           .views = views,
                           .lights = lights,
                           .materials = materials,
                           .frame = frame,
                           .eye = eye,
                           .org = (eye - bvh.origin()).cast<float>(),
                           .specular = specular};

  const int tile_rows = (desired.height() + kTile - 1) / kTile;
  const int tiles_x = (desired.width() + kTile - 1) / kTile;
  const TileRect tiles = TilesThatCanHit(desired, bvh, tiles_x, tile_rows);
  std::atomic<int64_t> specular_pixels{0};
  std::atomic<int64_t> trace_us{0};
  std::atomic<int64_t> missed{0};
  tbb::enumerable_thread_specific<GatherScratch> scratch(
      [&] { return GatherScratch(sources.size()); });
  // Tile rows in parallel; each row's steps in order (they share the thread's buffers).
  auto trace_rows = [&](const tbb::blocked_range<int>& rows) {
    thread_local TileRowBuffers buf;
    GatherScratch& sc = scratch.local();  // once per task, not per pixel
    TileRowCounts counts;
    for (int tr = rows.begin(); tr < rows.end(); ++tr) {
      TracePrimaryRays(ctx, tiles, tr, tiles_x, buf, sc, trace_us, counts);
      RetraceMisses(ctx, buf, sc, counts);
      RetraceSkirts(ctx, buf, sc, counts);
    }
    specular_pixels += counts.specular;
    missed += counts.missed;
  };
  tbb::parallel_for(tbb::blocked_range<int>(0, tile_rows, 1), trace_rows);

  if (missed.load() > 0) specular_pixels += FillSilhouettes(ctx);
  frame.environment_pixels = FillBackground(sources, options, frame);
  frame.specular_pixels = specular_pixels.load();
  frame.total_ms = MsSince(t0);
  // warp_ms: CPU time inside Embree summed over threads; shade_ms: the rest of the wall time.
  frame.warp_ms = static_cast<double>(trace_us.load()) / 1000.0;
  frame.shade_ms = std::max(0.0, frame.total_ms - frame.warp_ms);
  return frame;
}

}  // namespace relight
