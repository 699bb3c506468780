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

Eigen::Vector3f Finite(Eigen::Vector3f c) {
  if (!c.allFinite()) c.setZero();
  return c;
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
  if (desired.width() <= 0 || desired.height() <= 0) {
    return absl::InvalidArgumentError("desired camera has no size");
  }
  if (bvh.num_meshes() != sources.size()) {
    return absl::InvalidArgumentError(absl::StrCat("ray cast: the BVH holds ", bvh.num_meshes(),
                                                   " meshes for ", sources.size(), " sources"));
  }
  for (size_t i = 0; i < sources.size(); ++i) {
    RELIGHT_RETURN_IF_ERROR(ValidateViewSource(sources[i], i, lights.size()));
    if (sources[i].mesh == nullptr) {
      return absl::InvalidArgumentError(
          absl::StrCat("view source ", i, ": ray cast needs its full-resolution mesh"));
    }
  }
  // The ray cast needs no ViewWorkspace buffers (its silhouette fallback copies two planes of
  // the frame when any ray missed).
  (void)workspace;
  const int dw = desired.width(), dh = desired.height();
  const size_t n_src = sources.size();
  const size_t n_lights = lights.size();
  Frame frame = MakeEmptyFrame(desired, options);

  const Eigen::Vector3d eye = desired.center();
  const Eigen::Vector3f org = (eye - bvh.origin()).cast<float>();
  const bool specular = materials.any_specular();
  const std::vector<RayCastSource> views =
      MakeRayCastSources(sources, n_lights, options.use_shading_cache, specular);
  std::atomic<int64_t> specular_pixels{0};
  std::atomic<int64_t> trace_us{0};
  std::atomic<int64_t> missed{0};
  const int tile_rows = (dh + kTile - 1) / kTile;
  const int tiles_x = (dw + kTile - 1) / kTile;
  // Tiles whose rays cannot meet the BVH's bounding box are not traced (their pixels are
  // misses, as tracing them would give): the box's corners projected into the desired image, a
  // rectangle grown by kCullPadPixels (float rays and bounds); no culling when a corner is not
  // in front of the desired camera.
  int tile_u0 = 0, tile_u1 = tiles_x - 1, tile_v0 = 0, tile_v1 = tile_rows - 1;
  {
    const Eigen::Vector3f& b_lo = bvh.local_lower();
    const Eigen::Vector3f& b_hi = bvh.local_upper();
    const double lo[3] = {b_lo.x(), b_lo.y(), b_lo.z()}, hi[3] = {b_hi.x(), b_hi.y(), b_hi.z()};
    double u_min = kInfD, u_max = -kInfD, v_min = kInfD, v_max = -kInfD;
    bool cull = lo[0] <= hi[0] && lo[1] <= hi[1] && lo[2] <= hi[2];  // empty scene: no culling
    for (int c = 0; c < 8 && cull; ++c) {
      const Eigen::Vector3d corner =
          bvh.origin() + Eigen::Vector3d((c & 1) ? hi[0] : lo[0], (c & 2) ? hi[1] : lo[1],
                                         (c & 4) ? hi[2] : lo[2]);
      const Eigen::Vector3d p = desired.P_inverse() * (corner - eye);
      if (!(p.z() > 1e-9 * (corner - eye).norm())) {
        cull = false;  // at or behind the desired centre's plane
        break;
      }
      u_min = std::min(u_min, p.x() / p.z());
      u_max = std::max(u_max, p.x() / p.z());
      v_min = std::min(v_min, p.y() / p.z());
      v_max = std::max(v_max, p.y() / p.z());
    }
    if (cull && std::isfinite(u_min + u_max + v_min + v_max)) {
      auto tile_of = [](double x, int n_tiles) {
        return static_cast<int>(
            std::clamp(std::floor(x / kTile), -1.0, static_cast<double>(n_tiles)));
      };
      tile_u0 = std::max(0, tile_of(u_min - kCullPadPixels, tiles_x));
      tile_u1 = std::min(tiles_x - 1, tile_of(u_max + kCullPadPixels, tiles_x));
      tile_v0 = std::max(0, tile_of(v_min - kCullPadPixels, tile_rows));
      tile_v1 = std::min(tile_rows - 1, tile_of(v_max + kCullPadPixels, tile_rows));
    }
  }

  // Shades one desired pixel from blended samples; returns the colour.
  auto shade = [&](const GatheredSample& blended, const Eigen::Vector3d& X, const Material& m,
                   bool use_cache, int64_t& spec_count) {
    SurfacePoint p;
    p.position = X;
    p.albedo = blended.albedo;
    const float n_len = blended.normal.norm();
    p.normal = n_len > 1e-6f ? Eigen::Vector3f(blended.normal / n_len)
                             : Eigen::Vector3f::Zero();  // opposite / absent: ambient only
    const std::span<const float> vis(blended.vis.data(), n_lights);
    Eigen::Vector3f colour = use_cache ? blended.cached : ShadeViewIndependent(p, m, lights, vis);
    if (specular && m.has_specular()) {
      colour += ShadeSpecular(p, m, eye, lights, vis);
      ++spec_count;
    }
    return Finite(colour);
  };

  auto usable = [&](const RayHit& hit) {
    return hit.hit && hit.t > 0 && std::isfinite(hit.t) && hit.mesh_id < n_src &&
           hit.triangle_id < sources[hit.mesh_id].mesh->triangles.size();
  };
  struct Pending {
    int pixel;
    RayHit first, last;
  };
  tbb::enumerable_thread_specific<GatherScratch> scratch([&] { return GatherScratch(n_src); });
  // Shades desired pixel (u, v) from a usable hit; false (nothing written) when may_skip and the
  // hit is an unconfirmed edge-on triangle.
  auto resolve = [&](GatherScratch& sc, const RayHit& hit, int u, int v, bool may_skip,
                     int64_t& spec_count) {
    const Eigen::Vector3d X = eye + static_cast<double>(hit.t) * desired.Ray(u, v);
    GatherResult gathered;
    if (!GatherAtHit(views, hit, eye, X, n_lights, may_skip, sc, gathered)) return false;
    const GatheredSample& blended = sc.blended;
    const int best = gathered.best_source;
    const bool back_side = gathered.back_side;
    const bool all_cached = gathered.all_cached;
    // The material is read only for shading from the blended data or for specular.
    const Material& m = views[best].cached_only && !back_side
                            ? materials.default_material
                            : SourceMaterial(*views[best].s, materials, blended.pixel);
    const Eigen::Vector3f colour = shade(blended, X, m, all_cached, spec_count);
    frame.rgb(v, u) = cv::Vec3f(colour.x(), colour.y(), colour.z());
    frame.valid(v, u) = 255;
    frame.depth(v, u) = hit.t;
    frame.source_reference(v, u) = best;
    frame.source_pixel(v, u) = blended.pixel;
    return true;
  };

  tbb::parallel_for(
      tbb::blocked_range<int>(0, tile_rows, 1), [&](const tbb::blocked_range<int>& range) {
        thread_local std::vector<ShadowRay> rays;
        thread_local std::vector<RayHit> hits;
        // Desired pixel of each ray: (u, v) kept apart, so that the per-ray loops below divide
        // nothing (two integer divisions per pixel were a measurable part of the tile loop).
        thread_local std::vector<int> pixel_u, pixel_v;
        rays.resize(static_cast<size_t>(tiles_x) * kTile * kTile);
        hits.resize(rays.size());
        pixel_u.resize(rays.size());
        pixel_v.resize(rays.size());
        thread_local std::vector<Pending> pending;
        thread_local std::vector<int> missed_px;
        thread_local std::vector<uint8_t> band_hit;  // per column: a usable hit in the tile row
        pending.clear();
        missed_px.clear();
        GatherScratch& sc = scratch.local();  // once per task, not per pixel
        int64_t spec_count = 0, miss_count = 0;
        for (int tr = range.begin(); tr < range.end(); ++tr) {
          // Rays in tile order: 16 consecutive rays form one 4 x 4 packet.
          size_t n = 0;
          for (int tx = 0; tx < tiles_x; ++tx) {
            for (int j = 0; j < kTile * kTile; ++j) {
              const int u = tx * kTile + j % kTile, v = tr * kTile + j / kTile;
              if (u >= dw || v >= dh) continue;
              if (tr < tile_v0 || tr > tile_v1 || tx < tile_u0 || tx > tile_u1) {
                ++miss_count;  // culled: cannot meet the bounding box
                continue;
              }
              const Eigen::Vector3d d = desired.Ray(u, v);
              rays[n] = ShadowRay{
                  {org.x(), org.y(), org.z()},
                  0.0f,
                  {static_cast<float>(d.x()), static_cast<float>(d.y()), static_cast<float>(d.z())},
                  kInf};
              pixel_u[n] = u;
              pixel_v[n] = v;
              ++n;
            }
          }
          pending.clear();
          const auto tt = Clock::now();
          bvh.Intersect(std::span<const ShadowRay>(rays.data(), n),
                        std::span<RayHit>(hits.data(), n));
          trace_us += static_cast<int64_t>(MsSince(tt) * 1000.0);
          // Columns of this tile row with any usable hit (for the retrace of misses below).
          band_hit.assign(static_cast<size_t>(dw), 0);
          for (size_t k = 0; k < n; ++k) {
            if (usable(hits[k])) band_hit[pixel_u[k]] = 1;
          }
          for (size_t k = 0; k < n; ++k) {
            const RayHit& hit = hits[k];
            const int u = pixel_u[k], v = pixel_v[k];
            if (!usable(hit)) {
              // (a bad id cannot happen for a matching BVH)
              bool near_hit = false;
              for (int du = -kRayCastMissReach; du <= kRayCastMissReach && !near_hit; ++du) {
                near_hit = u + du >= 0 && u + du < dw && band_hit[u + du];
              }
              if (near_hit) {
                missed_px.push_back(v * dw + u);
              } else {
                ++miss_count;
              }
              continue;
            }
            if (!resolve(sc, hit, u, v, true, spec_count))
              pending.push_back({v * dw + u, hit, hit});
          }
          // A ray exactly through a mesh vertex can slip between its triangles (float edge
          // tests): missed rays within kRayCastMissReach columns of a hit of the same tile row
          // (a vertex slip is surrounded by hits; far from every hit lies background) are
          // retraced once kRayCastMissJitter pixels off the centre.
          if (!missed_px.empty()) {
            const size_t m = missed_px.size();
            for (size_t k = 0; k < m; ++k) {
              const int u = missed_px[k] % dw, v = missed_px[k] / dw;
              const Eigen::Vector3d d = desired.Ray(u + kRayCastMissJitter, v + kRayCastMissJitter);
              rays[k] = ShadowRay{
                  {org.x(), org.y(), org.z()},
                  0.0f,
                  {static_cast<float>(d.x()), static_cast<float>(d.y()), static_cast<float>(d.z())},
                  kInf};
            }
            bvh.Intersect(std::span<const ShadowRay>(rays.data(), m),
                          std::span<RayHit>(hits.data(), m));
            for (size_t k = 0; k < m; ++k) {
              const int u = missed_px[k] % dw, v = missed_px[k] / dw;
              if (usable(hits[k])) {
                resolve(sc, hits[k], u, v, false, spec_count);
              } else {
                ++miss_count;
              }
            }
            missed_px.clear();
          }
          // Retrace skipped skirt hits from just behind them; a ray that then misses keeps its
          // first hit. The last round skips nothing.
          for (int round = 1; round <= kRayCastMaxRetraces && !pending.empty(); ++round) {
            const size_t m = pending.size();
            for (size_t k = 0; k < m; ++k) {
              const int u = pending[k].pixel % dw, v = pending[k].pixel / dw;
              const Eigen::Vector3d d = desired.Ray(u, v);
              rays[k] = ShadowRay{
                  {org.x(), org.y(), org.z()},
                  pending[k].last.t * (1.0f + kRayCastRetraceStep),
                  {static_cast<float>(d.x()), static_cast<float>(d.y()), static_cast<float>(d.z())},
                  kInf};
            }
            bvh.Intersect(std::span<const ShadowRay>(rays.data(), m),
                          std::span<RayHit>(hits.data(), m));
            size_t kept = 0;
            for (size_t k = 0; k < m; ++k) {
              const int u = pending[k].pixel % dw, v = pending[k].pixel / dw;
              if (!usable(hits[k])) {
                resolve(sc, pending[k].first, u, v, false, spec_count);
              } else if (!resolve(sc, hits[k], u, v, round < kRayCastMaxRetraces, spec_count)) {
                pending[kept] = pending[k];
                pending[kept++].last = hits[k];
              }
            }
            pending.resize(kept);
          }
        }
        specular_pixels += spec_count;
        missed += miss_count;
      });

  // Silhouette fallback (core/raycast_silhouette.h): a missed pixel within kRayCastSilhouetteReach
  // pixels of a hit takes the nearest border-pixel square splat that the references' samples
  // confirm.
  if (missed.load() > 0) {
    constexpr int reach = kRayCastSilhouetteReach;
    const cv::Mat kernel = cv::Mat::ones(2 * reach + 1, 2 * reach + 1, CV_8U);
    // The ray-cast hits as they were before the fallback (the fallback reads its seeds there, so
    // that pixels it fills never seed others: no dependence on the order of rows or threads).
    // Local to the call (not thread_local: a TBB thread waiting in the parallel_for below may
    // start another frame).
    cv::Mat1b valid0 = frame.valid.clone(), near_hit;
    cv::Mat1f depth0 = frame.depth.clone();
    cv::dilate(valid0, near_hit, kernel);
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
          const Eigen::Vector3d ray = desired.Ray(u, v);
          const SilhouetteSplat splat =
              FindSilhouetteSplat(views, eye, ray, z_lo, z_hi, seed_block);
          const int best_j = splat.source, best_pixel = splat.pixel;
          const double best_t = splat.t;
          if (best_j < 0) continue;
          const int j = best_j, pixel = best_pixel;
          ClearSample(s, n_lights);
          Accumulate(views[j], pixel, 1.0f, n_lights, s);
          s.pixel = pixel;
          const SurfacePoint sp = SourceSurfacePoint(sources[j], pixel);
          const Material& m = SourceMaterial(sources[j], materials, pixel);
          const Eigen::Vector3f colour =
              shade(s, sp.position, m, views[j].cache != nullptr, spec_count);
          frame.rgb(v, u) = cv::Vec3f(colour.x(), colour.y(), colour.z());
          frame.valid(v, u) = 255;
          frame.depth(v, u) = static_cast<float>(best_t);
          frame.source_reference(v, u) = j;
          frame.source_pixel(v, u) = pixel;
        }
      }
      specular_pixels += spec_count;
    });
  }
  FillHoles(frame, options);
  frame.specular_pixels = specular_pixels.load();
  frame.total_ms = MsSince(t0);
  // warp_ms: CPU time inside Embree summed over threads; shade_ms: the rest of the wall time.
  frame.warp_ms = static_cast<double>(trace_us.load()) / 1000.0;
  frame.shade_ms = std::max(0.0, frame.total_ms - frame.warp_ms);
  return frame;
}

}  // namespace relight
