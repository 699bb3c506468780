#include "core/warp.h"

#include <tbb/blocked_range.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>

#include "core/environment.h"
#include "core/log.h"
#include "core/shading_cache.h"

namespace relight {
namespace {

using Clock = std::chrono::steady_clock;
double MsSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr int kPrefetchAhead = 8;  // compositing: desired pixels between prefetch and use
// Compositing: desired pixels between the prefetch of a layer's cache line and its use. The
// layers are streamed (8 bytes per pixel per source, written by the warp tasks and mostly out of
// this core's caches); the cache-colour prefetch kPrefetchAhead pixels ahead reads them, so they
// must already be near. 64-byte lines hold 8 samples: one prefetch per source every 8 pixels.
constexpr int kLayerPrefetchAhead = 256;
// Compositing: desired pixels tested together for "no source reached any of them" (background).
constexpr int kEmptyRun = 8;

using LayerSample = ViewWorkspace::LayerSample;

// True when no layer has a sample at desired pixels index .. index + kEmptyRun - 1. Sources are
// -1 (nothing landed) or >= 0, so the AND of them all is negative exactly when every one is -1.
inline bool RunIsEmpty(std::span<const LayerSample* const> layers, size_t index) {
  int32_t all = -1;
  for (const LayerSample* layer : layers) {
    for (int k = 0; k < kEmptyRun; ++k) all &= layer[index + k].source;
  }
  return all < 0;
}

}  // namespace

StatusOr<Frame> RenderForwardWarp(const Camera& desired, std::span<const ViewSource> sources,
                                  std::span<const Light> lights, const MaterialTable& materials,
                                  const RenderOptions& options) {
  return RenderForwardWarp(desired, sources, lights, materials, options, nullptr);
}

StatusOr<Frame> RenderForwardWarp(const Camera& desired, std::span<const ViewSource> sources,
                                  std::span<const Light> lights, const MaterialTable& materials,
                                  const RenderOptions& options, ViewWorkspace* workspace) {
  const auto t0 = Clock::now();
  if (desired.width() <= 0 || desired.height() <= 0) {
    return absl::InvalidArgumentError("desired camera has no size");
  }
  for (size_t i = 0; i < sources.size(); ++i) {
    RELIGHT_RETURN_IF_ERROR(ValidateViewSource(sources[i], i, lights.size()));
  }
  const int dw = desired.width(), dh = desired.height();
  const size_t n_pixels = static_cast<size_t>(dw) * dh;
  const size_t n_src = sources.size();

  WorkspaceLease lease(workspace);
  ViewWorkspace& ws = lease.get();
  if (ws.layers.size() < n_src) ws.layers.resize(n_src);
  for (size_t i = 0; i < n_src; ++i) ws.layers[i].resize(n_pixels);

  // Sources whose centre coincides with the desired centre take every pixel they reach alone.
  std::vector<uint8_t> coincident(n_src, 0);
  bool any_coincident = false;
  for (size_t i = 0; i < n_src; ++i) {
    if (CentresCoincide(sources[i].ref->camera.center(), desired.center()))
      coincident[i] = any_coincident = 1;
  }
  // A source whose camera *is* the desired one is the only coincident source (and the nearest):
  // several references may share a centre (a panorama rig, a wide and a tele shot from one spot),
  // and blending another one's resampled pixels would break the identity view.
  size_t identical = n_src;
  for (size_t i = 0; i < n_src && identical == n_src; ++i)
    if (coincident[i] && sources[i].ref->camera == desired) identical = i;
  if (identical < n_src)
    for (size_t i = 0; i < n_src; ++i) coincident[i] = i == identical;
  // The source whose centre is nearest the desired centre; a later one only when nearer by a
  // relative 1e-6, so that a view midway between two references picks the same one at any scene
  // scale or offset (float rounding would break the tie either way).
  size_t nearest = 0;
  double nearest_d = n_src > 0 ? (sources[0].ref->camera.center() - desired.center()).norm() : 0.0;
  for (size_t i = 1; i < n_src; ++i) {
    const double d = (sources[i].ref->camera.center() - desired.center()).norm();
    if (d < nearest_d * (1.0 - 1e-6)) nearest = i, nearest_d = d;
  }
  if (identical < n_src) nearest = identical;
  // Quads an earlier source holds are left out (RenderOptions::skip_covered_quads), except by
  // the source nearest the desired centre (a coincident one reproduces its reference exactly
  // and alone; a near one dominates the blend), with point splats only, and with back-face
  // culling (the covering source's samples of a two-sided sheet may be culled).
  auto skips_covered = [&](size_t i) {
    return options.quad_splats && options.skip_covered_quads && !options.cull_back_faces &&
           i != nearest;
  };
  // Pass 1: warp and splat each source into its layer, in bands of desired rows (core/splat.h:
  // the layer is the same for any banding). One task per band. With fewer sources than threads a
  // source gets ceil(threads / sources) bands, so that a single reference still keeps every
  // thread busy; otherwise one (every band repeats the warping equation: on 2 threads with 4
  // references a second band for the nearest source made frames slower, docs/views.md).
  // Each thread takes the next task when it is done. The nearest source's tasks (it leaves nothing
  // out: the most work) go first, then bands by SplatBand::work. A source of one band needs no
  // band boundaries, so SplatBands (a sixteenth of the warping equation) is not run for it.
  struct SplatTask {
    size_t source;
    SplatBand band;
  };
  std::vector<SplatTask> tasks;
  // The threads this render can use: the arena's, bounded by a process-wide global_control
  // (relightd --threads), which the arena's concurrency does not reflect.
  const size_t threads = static_cast<size_t>(
      std::max<int64_t>(1, std::min<int64_t>(tbb::this_task_arena::max_concurrency(),
                                             static_cast<int64_t>(tbb::global_control::active_value(
                                                 tbb::global_control::max_allowed_parallelism)))));
  {
    const int automatic =
        n_src > 0 && n_src < threads ? static_cast<int>((threads + n_src - 1) / n_src) : 1;
    for (size_t i = 0; i < n_src; ++i) {
      const int n_bands = options.splat_bands > 0 ? options.splat_bands : automatic;
      if (n_bands == 1) {
        tasks.push_back({i, SplatBand{0, dh, 0.0}});
        continue;
      }
      for (const SplatBand& b : SplatBands(desired, sources[i], skips_covered(i), n_bands))
        tasks.push_back({i, b});
    }
    std::stable_sort(tasks.begin(), tasks.end(), [&](const SplatTask& x, const SplatTask& y) {
      const bool x_first = !skips_covered(x.source), y_first = !skips_covered(y.source);
      if (x_first != y_first) return x_first;
      return x.band.work > y.band.work;
    });
  }
  if (ws.warped_rows.size() < tasks.size()) ws.warped_rows.resize(tasks.size());
  if (ws.culled_rows.size() < tasks.size()) ws.culled_rows.resize(tasks.size());
  std::atomic<size_t> next_task{0};
  tbb::parallel_for(size_t{0}, std::min(threads, tasks.size()), [&](size_t) {
    for (size_t t = next_task++; t < tasks.size(); t = next_task++) {
      const size_t i = tasks[t].source;
      SplatOptions splat;
      splat.quads = options.quad_splats;
      splat.cull_back_faces = options.cull_back_faces;
      splat.skip_covered = skips_covered(i);
      splat.row_begin = tasks[t].band.row_begin;
      splat.row_end = tasks[t].band.row_end;
      SplatReference(desired, sources[i], splat, ws.warped_rows[t], ws.culled_rows[t],
                     ws.layers[i]);
    }
  });
  const double warp_ms = MsSince(t0);
  const auto t1 = Clock::now();

  // Pass 2, rows in parallel: composite the layers and shade into the frame.
  Frame frame = AcquireFrame(desired, ws);
  std::vector<const LayerSample*> layer(n_src);
  for (size_t i = 0; i < n_src; ++i) layer[i] = ws.layers[i].data();

  const bool specular = materials.any_specular();
  // The §4.5 cache by reference pixel index (continuous planes), or null: reshade.
  std::vector<const cv::Vec3f*> cache(n_src, nullptr);
  std::vector<uint8_t> use_cache(n_src, 0);
  for (size_t i = 0; i < n_src; ++i) {
    use_cache[i] = options.use_shading_cache && sources[i].view_independent != nullptr &&
                   !sources[i].view_independent->empty();
    if (use_cache[i] && sources[i].view_independent->isContinuous()) {
      cache[i] = sources[i].view_independent->ptr<cv::Vec3f>(0);
    }
  }
  const Eigen::Vector3d eye = desired.center();
  std::vector<Eigen::Vector3d> centre(n_src);
  for (size_t i = 0; i < n_src; ++i) centre[i] = sources[i].ref->camera.center();
  const cv::Vec3f background(options.background.x(), options.background.y(),
                             options.background.z());
  std::atomic<int64_t> specular_pixels{0};

  tbb::parallel_for(tbb::blocked_range<int>(0, dh, 8), [&](const tbb::blocked_range<int>& rows) {
    std::vector<float> vis;
    int64_t spec_count = 0;
    struct Candidate {
      size_t ref;
      int pixel;
      float z;
    };
    std::vector<Candidate> cands;
    cands.reserve(n_src);
    for (int v = rows.begin(); v < rows.end(); ++v) {
      cv::Vec3f* out_rgb = frame.rgb.ptr<cv::Vec3f>(v);
      uint8_t* out_valid = frame.valid.ptr<uint8_t>(v);
      float* out_depth = frame.depth.ptr<float>(v);
      int32_t* out_ref = frame.source_reference.ptr<int32_t>(v);
      int32_t* out_pixel = frame.source_pixel.ptr<int32_t>(v);
      // The desired ray of pixel (u, v) is P [u, v, 1]^T = ray_row + u P.col(0).
      const Eigen::Vector3d ray_row = desired.P().col(1) * v + desired.P().col(2);
      for (int u = 0; u < dw; ++u) {
        const size_t di = static_cast<size_t>(v) * dw + u;
        // Most of a frame is often background: a run that no source reached is written at once
        // (its samples are all {+inf, -1}).
        if (u + kEmptyRun <= dw && RunIsEmpty(layer, di)) {
          if (di + kLayerPrefetchAhead < n_pixels) {
            for (size_t i = 0; i < n_src; ++i)
              __builtin_prefetch(layer[i] + di + kLayerPrefetchAhead);
          }
          for (int k = u; k < u + kEmptyRun; ++k) {
            out_rgb[k] = background;
            out_valid[k] = 0;
            out_depth[k] = kInf;
            out_ref[k] = -1;
            out_pixel[k] = -1;
          }
          u += kEmptyRun - 1;
          continue;
        }
        // The layers' lines far ahead (sequential, row-major across rows), then the cache
        // colours a few pixels ahead: their reads are scattered over the references.
        if ((di & 7) == 0 && di + kLayerPrefetchAhead < n_pixels) {
          for (size_t i = 0; i < n_src; ++i)
            __builtin_prefetch(layer[i] + di + kLayerPrefetchAhead);
        }
        if (u + kPrefetchAhead < dw) {
          for (size_t i = 0; i < n_src; ++i) {
            const int32_t p = layer[i][di + kPrefetchAhead].source;
            if (cache[i] != nullptr && p >= 0) __builtin_prefetch(cache[i] + p);
          }
        }
        // A coincident source that reached this pixel excludes the others.
        bool coincident_hit = false;
        if (any_coincident) {
          for (size_t i = 0; i < n_src; ++i)
            coincident_hit |= coincident[i] && layer[i][di].source >= 0;
        }
        auto usable = [&](size_t i) {
          return layer[i][di].source >= 0 && (!coincident_hit || coincident[i]);
        };
        float z_min = kInf;
        for (size_t i = 0; i < n_src; ++i) {
          if (usable(i)) z_min = std::min(z_min, layer[i][di].depth);
        }
        if (!(z_min < kInf)) {  // nothing landed: background
          out_rgb[u] = background;
          out_valid[u] = 0;
          out_depth[u] = kInf;
          out_ref[u] = -1;
          out_pixel[u] = -1;
          continue;
        }
        const float z_max = z_min * static_cast<float>(1.0 + kBlendDepthTolerance);
        cands.clear();
        for (size_t i = 0; i < n_src; ++i) {
          if (usable(i) && layer[i][di].depth <= z_max)
            cands.push_back({i, layer[i][di].source, layer[i][di].depth});
        }
        Eigen::Vector3f sum = Eigen::Vector3f::Zero();
        double weight_sum = 0, best_weight = -1;
        size_t best = 0;
        // Blend weights: one candidate needs none (exactness of the identity warp).
        Eigen::Vector3d X = Eigen::Vector3d::Zero(), to_eye = Eigen::Vector3d::Zero();
        if (cands.size() > 1) {
          const Eigen::Vector3d ray = ray_row + desired.P().col(0) * u;
          X = eye + static_cast<double>(z_min) * ray;
          const double ray_norm = ray.norm();  // >= 1: the ray's camera-z is 1
          to_eye = ray * (-1.0 / ray_norm);
        }
        for (size_t k = 0; k < cands.size(); ++k) {
          const Candidate& c = cands[k];
          const ViewSource& s = sources[c.ref];
          double weight = 1.0;
          if (cands.size() > 1) {
            const Eigen::Vector3d b = centre[c.ref] - X;
            const double d = b.norm();
            // theta as the chord |a^ - b^| = 2 sin(theta / 2) = sqrt(2 - 2 cos theta) of the unit
            // vectors to the eye and to the reference centre; d = 0 would put the reference's
            // centre on the surface: chord 0 and the smallest distance a pixel can have (1e-9).
            const double chord =
                d > 0 ? std::sqrt(std::max(0.0, 2.0 - 2.0 * to_eye.dot(b) / d)) : 0.0;
            weight = 1.0 / ((chord + kBlendAngle0) * std::max(d, 1e-9));
          }
          Eigen::Vector3f colour;
          if (cache[c.ref] != nullptr) {
            const cv::Vec3f& cv = cache[c.ref][c.pixel];
            colour = Eigen::Vector3f(cv[0], cv[1], cv[2]);
          } else if (use_cache[c.ref]) {
            const int rw = s.ref->width();
            const cv::Vec3f cv = (*s.view_independent)(c.pixel / rw, c.pixel % rw);
            colour = Eigen::Vector3f(cv[0], cv[1], cv[2]);
          } else {
            SourceVisibility(s, c.pixel, lights.size(), vis);
            colour = ShadeViewIndependent(SourceSurfacePoint(s, c.pixel),
                                          SourceMaterial(s, materials, c.pixel), lights, vis);
          }
          // A cache a caller filled may hold non-finite values: one candidate must not make the
          // blend NaN (a no-op for shading's own, already saturated, colours).
          colour = SaturateRadiance(colour);
          if (cands.size() == 1) {
            sum = colour;
            weight_sum = 1.0;
          } else {
            sum += static_cast<float>(weight) * colour;
            weight_sum += weight;
          }
          if (weight > best_weight) {
            best_weight = weight;
            best = k;
          }
        }
        Eigen::Vector3f rgb =
            cands.size() == 1 ? sum : sum / static_cast<float>(std::max(weight_sum, 1e-300));
        // The view-dependent specular comes from the highest-weight candidate alone (one
        // evaluation per desired pixel; the view-independent part is what blending smooths).
        if (specular) {
          const ViewSource& s = sources[cands[best].ref];
          const Material& m = SourceMaterial(s, materials, cands[best].pixel);
          if (m.has_specular()) {
            SourceVisibility(s, cands[best].pixel, lights.size(), vis);
            Eigen::Vector3f spec =
                ShadeSpecular(SourceSurfacePoint(s, cands[best].pixel), m, eye, lights, vis);
            rgb += spec;
            ++spec_count;
          }
        }
        rgb = SaturateRadiance(rgb);  // a blend or diffuse + specular may pass FLT_MAX
        out_rgb[u] = cv::Vec3f(rgb.x(), rgb.y(), rgb.z());
        out_valid[u] = 255;
        out_depth[u] = z_min;
        out_ref[u] = static_cast<int32_t>(cands[best].ref);
        out_pixel[u] = cands[best].pixel;
      }
    }
    specular_pixels += spec_count;
  });
  frame.environment_pixels = FillBackground(sources, options, frame);
  frame.specular_pixels = specular_pixels.load();
  frame.warp_ms = warp_ms;
  frame.shade_ms = MsSince(t1);
  frame.total_ms = MsSince(t0);
  return frame;
}

}  // namespace relight
