// Views benchmark: frame times of the forward warp and the ray-cast view mode (Google Benchmark),
// and with --table[=path] the error-against-time table docs/results/views.csv: per scene, mode,
// reference count (1, 2, 4), resolution (256, 512, 1024; references and frame alike), view (near:
// azimuth fraction 0.03 of the ring, 10.8 degrees from reference 0; far: 0.125, halfway between
// references 0 and 1 of the 4-camera ring) and cache (the §4.5 view-independent cache on/off):
//   psnr      over the frame's valid pixels against GroundTruth::RenderRelit, peak = the largest
//             true value over the true foreground (linear RGB);
//   ssim      cv::quality::QualitySSIM over the whole frame (holes show the black background),
//             both images scaled by 255 / peak (its constants assume 8-bit), channel mean;
//   coverage  valid frame pixels / true foreground pixels (among the true foreground);
//   ms_per_frame  median wall time of RenderForwardWarp / RenderRayCast (cache built beforehand:
//             it is recomputed per light change, not per frame).
// Inputs: references rendered by GroundTruth (true normals, true albedo), segmentation and full-
// resolution meshes from core/segment + core/mesh, visibility GroundTruth::TrueVisibility (16 area
// samples), the scene's two default lights. Reference subsets: the first k of ReferenceCameras(4).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <fstream>
#include <map>
#include <memory>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/quality.hpp>
#include <string>
#include <vector>

#include "core/bvh.h"
#include "core/mesh.h"
#include "core/primary_sheets.h"
#include "core/raycast.h"
#include "core/segment.h"
#include "core/shading_cache.h"
#include "core/synth/ground_truth.h"
#include "core/synth/scenes.h"
#include "core/warp.h"

namespace relight {
namespace {

constexpr int kAreaSamples = 16;
constexpr double kNearView = 0.03, kFarView = 0.125;

// --all-sheets: every reference's sheet in every frame: the ray cast traces every reference's
// full mesh (no primary-sheet selection), the forward warp splats every reference's quads
// (RenderOptions::skip_covered_quads off);
// --verbose-sheets: the selection's counts and time per set-up (stderr);
// --splat-bands=N: the forward warp's bands of desired rows per reference (RenderOptions::
// splat_bands; frames identical for every N, 0 = automatic).
bool g_all_sheets = false;
bool g_verbose_sheets = false;

struct Setup {
  SynthScene scene;
  std::unique_ptr<GroundTruth> gt;
  std::vector<Light> lights;
  int resolution = 0;
  std::vector<ReferenceImage> refs;
  std::vector<Segmentation> segs;
  std::vector<ComponentMesh> meshes;
  std::vector<std::vector<cv::Mat1f>> vis;  // [ref][light]
  std::vector<cv::Mat3f> cache;
  // Ray-cast BVHs by reference count (the first k meshes): primary sheets, and every sheet.
  std::map<int, std::shared_ptr<const SceneBvh>> bvh, bvh_all;
  // Forward warp: per reference count, per reference, the quads an earlier one holds.
  std::map<int, std::vector<std::vector<uint8_t>>> covered;

  std::vector<ViewSource> Sources(int k) const {
    std::vector<ViewSource> out;
    for (int i = 0; i < k; ++i) {
      ViewSource s;
      s.ref = &refs[i];
      s.segmentation = &segs[i];
      s.mesh = &meshes[i];
      auto it = covered.find(k);
      if (it != covered.end()) s.covered_quads = it->second[i];
      for (const cv::Mat1f& v : vis[i]) s.visibility.push_back(&v);
      s.view_independent = &cache[i];
      out.push_back(s);
    }
    return out;
  }
};

std::unique_ptr<Setup> MakeSetup(const std::string& name, int res) {
  auto s = std::make_unique<Setup>();
  auto scene = MakeScene(name);
  if (!scene.ok()) {
    std::fprintf(stderr, "%s\n", std::string(scene.status().message()).c_str());
    return nullptr;
  }
  s->scene = *std::move(scene);
  auto gt = GroundTruth::Create(s->scene);
  if (!gt.ok()) {
    std::fprintf(stderr, "%s\n", std::string(gt.status().message()).c_str());
    return nullptr;
  }
  s->gt = std::make_unique<GroundTruth>(*std::move(gt));
  s->lights = s->scene.default_lights;
  if (s->lights.size() > 2) s->lights.resize(2);
  for (Light& l : s->lights) l.samples = kAreaSamples;
  s->resolution = res;
  for (const Camera& c : ReferenceCameras(s->scene, 4, res, res)) {
    s->refs.push_back(s->gt->RenderReference(c));
  }
  for (ReferenceImage& r : s->refs) {
    s->segs.push_back(Segment(r));
    s->meshes.push_back(BuildComponentMesh(r, s->segs.back()));
    std::vector<cv::Mat1f> v;
    for (const Light& l : s->lights) v.push_back(s->gt->TrueVisibility(r, l, kAreaSamples));
    s->vis.push_back(std::move(v));
  }
  for (size_t i = 0; i < s->refs.size(); ++i) {
    ViewSource src;
    src.ref = &s->refs[i];
    for (const cv::Mat1f& v : s->vis[i]) src.visibility.push_back(&v);
    s->cache.push_back(ComputeViewIndependentShading(src, s->lights, s->scene.materials));
  }
  for (int k : {1, 2, 4}) {
    std::vector<const ComponentMesh*> ptrs;
    std::vector<SheetSource> sheet_sources;
    for (int i = 0; i < k; ++i) {
      ptrs.push_back(&s->meshes[i]);
      sheet_sources.push_back({&s->refs[i], &s->meshes[i], &s->refs[i].normals});
    }
    // The ray cast's BVH: one sheet per surface (core/primary_sheets.h), as the server builds
    // it; and every sheet, for --all-sheets and the raycast_cache_allsheets benchmark.
    const auto t0 = std::chrono::steady_clock::now();
    const PrimarySheets sheets = SelectPrimarySheets(sheet_sources);
    const double select_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (g_verbose_sheets)
      std::fprintf(stderr,
                   "%s %d, %d refs: primary sheets keep %zu, leave out %zu triangles (%.1f ms)\n",
                   name.c_str(), res, k, sheets.kept, sheets.left_out, select_ms);
    auto selected = SceneBvh::Build(EmbreeDevice::Default(), ptrs, sheets.triangles);
    auto all = SceneBvh::Build(EmbreeDevice::Default(), ptrs);
    if (!selected.ok() || !all.ok()) return nullptr;
    s->bvh[k] = *selected;
    s->covered[k] = sheets.covered_quads;
    s->bvh_all[k] = *all;
  }
  return s;
}

// --cull=on|off: RenderOptions::cull_back_faces for every frame (-1: the default).
int g_cull_back_faces = -1;
int g_splat_bands = 0;  // --splat-bands=N: RenderOptions::splat_bands (0 automatic)

StatusOr<Frame> RenderFrame(const Setup& s, ViewMode mode, int k, bool cache, const Camera& cam,
                            bool quad_splats = true, bool all_sheets = g_all_sheets) {
  RenderOptions opt;
  opt.mode = mode;
  opt.use_shading_cache = cache;
  opt.quad_splats = quad_splats;
  if (g_cull_back_faces >= 0) opt.cull_back_faces = g_cull_back_faces != 0;
  opt.splat_bands = g_splat_bands;
  opt.skip_covered_quads = !all_sheets;
  const std::vector<ViewSource> src = s.Sources(k);
  if (mode == ViewMode::kRayCast) {
    return RenderRayCast(cam, all_sheets ? *s.bvh_all.at(k) : *s.bvh.at(k), src, s.lights,
                         s.scene.materials, opt);
  }
  return RenderForwardWarp(cam, src, s.lights, s.scene.materials, opt);
}

Setup& Shared512() {
  static std::unique_ptr<Setup> s = MakeSetup("teapot", 512);
  if (!s) std::abort();
  return *s;
}

// CPU time of the whole process (all TBB threads), seconds.
double ProcessCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// Frame of 512^2 from k x 512^2 references (far view), two lights. Counters: cpu_ms_per_frame =
// process CPU time (all threads) per frame; fps_2cores = 2000 / cpu_ms_per_frame, the frame rate
// two cores reach when they parallelise perfectly (not inflated by other processes' load, unlike
// the wall time); frames_per_s = wall-clock rate of this run; warp_ms / shade_ms = the frame's own
// split of its wall time (Frame::warp_ms, shade_ms), mean per frame.
void BM_Frame(benchmark::State& state, ViewMode mode, bool cache, bool all_sheets = false) {
  Setup& s = Shared512();
  const Camera cam = ViewBetween(s.scene, kFarView, 512, 512);
  const double cpu0 = ProcessCpuSeconds();
  double warp_ms = 0, shade_ms = 0;
  for (auto _ : state) {
    auto f = RenderFrame(s, mode, static_cast<int>(state.range(0)), cache, cam, true, all_sheets);
    if (!f.ok()) {
      state.SkipWithError("render failed");
      break;
    }
    warp_ms += f->warp_ms;
    shade_ms += f->shade_ms;
    benchmark::DoNotOptimize(f);
  }
  const double cpu_ms =
      1000.0 * (ProcessCpuSeconds() - cpu0) / std::max<double>(1.0, state.iterations());
  state.counters["cpu_ms_per_frame"] = cpu_ms;
  state.counters["fps_2cores"] = cpu_ms > 0 ? 2000.0 / cpu_ms : 0.0;
  // The renderer's own split of the wall time (Frame::warp_ms / shade_ms), per frame.
  const double n = std::max<double>(1.0, static_cast<double>(state.iterations()));
  state.counters["warp_ms"] = warp_ms / n;
  state.counters["shade_ms"] = shade_ms / n;
  state.counters["frames_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK_CAPTURE(BM_Frame, forward_cache, ViewMode::kForwardWarp, true)
    ->Arg(4)
    ->Arg(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
// The forward warp splatting every reference's quads (no covered quads skipped), for the ratio.
BENCHMARK_CAPTURE(BM_Frame, forward_cache_allquads, ViewMode::kForwardWarp, true, true)
    ->Arg(4)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_Frame, forward_nocache, ViewMode::kForwardWarp, false)
    ->Arg(4)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_Frame, raycast_cache, ViewMode::kRayCast, true)
    ->Arg(4)
    ->Arg(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
// The ray cast through every reference's full mesh (no primary-sheet selection), for the ratio.
BENCHMARK_CAPTURE(BM_Frame, raycast_cache_allsheets, ViewMode::kRayCast, true, true)
    ->Arg(4)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_Frame, raycast_nocache, ViewMode::kRayCast, false)
    ->Arg(4)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

struct Score {
  double psnr = 0, ssim = 0, coverage = 0;
};

Score ScoreFrame(const Frame& f, const cv::Mat3f& truth, const cv::Mat1b& true_fg) {
  Score out;
  double peak = 0, sse = 0;
  int64_t n = 0, fg = 0, covered = 0;
  for (int v = 0; v < truth.rows; ++v) {
    for (int u = 0; u < truth.cols; ++u) {
      const cv::Vec3f t = truth(v, u);
      if (true_fg(v, u)) {
        ++fg;
        if (f.valid(v, u)) ++covered;
        peak = std::max<double>({peak, t[0], t[1], t[2]});
      }
      if (!f.valid(v, u)) continue;
      const cv::Vec3f d = f.rgb(v, u) - t;
      sse += d.dot(d);
      n += 3;
    }
  }
  const double mse = n > 0 ? sse / static_cast<double>(n) : 0.0;
  out.psnr = mse > 0 && peak > 0 ? 10.0 * std::log10(peak * peak / mse) : 99.0;
  out.coverage = fg > 0 ? static_cast<double>(covered) / static_cast<double>(fg) : 1.0;
  // QualitySSIM's constants assume an 8-bit range: scale so that the peak maps to 255.
  const double scale = peak > 0 ? 255.0 / peak : 1.0;
  cv::Mat3f a = f.rgb * scale, b = truth * scale;
  const cv::Scalar ssim = cv::quality::QualitySSIM::compute(a, b, cv::noArray());
  out.ssim = (ssim[0] + ssim[1] + ssim[2]) / 3.0;
  return out;
}

int RunTable(const std::string& path, const std::vector<std::string>& scenes,
             const std::vector<int>& resolutions) {
  std::ofstream csv(path);
  if (!csv) {
    std::fprintf(stderr, "cannot write %s\n", path.c_str());
    return 1;
  }
  // splat: forward warp's footprint (quads = RenderOptions::quad_splats, points = point splats
  // only); "-" for the ray cast, which has none.
  csv << "scene,mode,refs,resolution,view,cache,splat,psnr,ssim,coverage,ms_per_frame\n";
  for (const std::string& name : scenes) {
    for (int res : resolutions) {
      auto s = MakeSetup(name, res);
      if (!s) return 1;
      for (const auto& [view_name, fraction] :
           std::vector<std::pair<std::string, double>>{{"near", kNearView}, {"far", kFarView}}) {
        const Camera cam = ViewBetween(s->scene, fraction, res, res);
        const cv::Mat3f truth = s->gt->RenderRelit(cam, s->lights, kAreaSamples);
        cv::Mat1b fg(res, res, uchar{0});
        for (int v = 0; v < res; ++v) {
          for (int u = 0; u < res; ++u) fg(v, u) = s->gt->TracePixel(cam, u, v).hit ? 255 : 0;
        }
        struct Variant {
          ViewMode mode;
          bool quads;
          const char* splat;
        };
        for (const Variant& variant : {Variant{ViewMode::kForwardWarp, true, "quads"},
                                       Variant{ViewMode::kForwardWarp, false, "points"},
                                       Variant{ViewMode::kRayCast, true, "-"}}) {
          const ViewMode mode = variant.mode;
          for (int k : {1, 2, 4}) {
            for (bool cache : {false, true}) {
              if (!variant.quads && !cache) continue;  // the splat knob, measured with the cache
              // Warm-up and the scored frame.
              auto f = RenderFrame(*s, mode, k, cache, cam, variant.quads);
              if (!f.ok()) return 1;
              const int reps = res >= 1024 ? 3 : (res >= 512 ? 7 : 15);
              std::vector<double> ms;
              for (int r = 0; r < reps; ++r) {
                const auto t0 = std::chrono::steady_clock::now();
                auto g = RenderFrame(*s, mode, k, cache, cam, variant.quads);
                ms.push_back(
                    std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0)
                        .count());
                benchmark::DoNotOptimize(g);
              }
              std::nth_element(ms.begin(), ms.begin() + reps / 2, ms.end());
              const Score sc = ScoreFrame(*f, truth, fg);
              char line[256];
              std::snprintf(line, sizeof(line), "%s,%s,%d,%d,%s,%d,%s,%.3f,%.4f,%.5f,%.3f\n",
                            name.c_str(), mode == ViewMode::kRayCast ? "raycast" : "forward", k,
                            res, view_name.c_str(), cache ? 1 : 0, variant.splat, sc.psnr, sc.ssim,
                            sc.coverage, ms[reps / 2]);
              csv << line;
              std::fputs(line, stdout);
              std::fflush(stdout);
            }
          }
        }
      }
    }
  }
  return 0;
}

// --diagnose: where the error of a frame comes from. Per winning reference: pixel count, the
// share of the frame's squared error, PSNR over its pixels, and pixels whose depth differs from
// the true depth by more than 1 % (a wrong surface won). Printed, not written to the table.
int RunDiagnose(const std::string& name, int res) {
  auto s = MakeSetup(name, res);
  if (!s) return 1;
  for (const auto& [view_name, fraction] :
       std::vector<std::pair<std::string, double>>{{"near", kNearView}, {"far", kFarView}}) {
    const Camera cam = ViewBetween(s->scene, fraction, res, res);
    const cv::Mat3f truth = s->gt->RenderRelit(cam, s->lights, kAreaSamples);
    cv::Mat1f true_z(res, res, 0.0f);
    double peak = 0;
    for (int v = 0; v < res; ++v) {
      for (int u = 0; u < res; ++u) {
        const TrueHit h = s->gt->TracePixel(cam, u, v);
        true_z(v, u) = h.hit ? static_cast<float>(h.t) : 0.0f;
        if (h.hit) {
          const cv::Vec3f t = truth(v, u);
          peak = std::max<double>({peak, t[0], t[1], t[2]});
        }
      }
    }
    for (ViewMode mode : {ViewMode::kForwardWarp, ViewMode::kRayCast}) {
      for (int k : {1, 2, 4}) {
        auto f = RenderFrame(*s, mode, k, false, cam);
        if (!f.ok()) return 1;
        std::vector<double> sse(k + 1, 0.0);
        std::vector<int64_t> n(k + 1, 0), wrong(k + 1, 0), missed_fg(1, 0);
        double total = 0, sse_wrong = 0, sse_edge = 0, sse_bg = 0, sse_front = 0;
        int64_t n_edge = 0, n_bg = 0, n_front = 0;
        std::vector<double> sse_rest_ref(k + 1, 0.0);
        std::vector<int64_t> n_rest_ref(k + 1, 0);
        for (int v = 0; v < res; ++v) {
          for (int u = 0; u < res; ++u) {
            if (!f->valid(v, u)) {
              if (true_z(v, u) > 0) ++missed_fg[0];
              continue;
            }
            const int r = std::max(-1, f->source_reference(v, u)) + 1;  // 0 = filled
            const cv::Vec3f d = f->rgb(v, u) - truth(v, u);
            sse[r] += d.dot(d);
            total += d.dot(d);
            ++n[r];
            const float tz = true_z(v, u);
            if (!(tz > 0) || std::abs(f->depth(v, u) - tz) > 0.01f * tz) {
              ++wrong[r];
              sse_wrong += d.dot(d);
              if (!(tz > 0)) {
                sse_bg += d.dot(d);
                ++n_bg;
              } else if (f->depth(v, u) < tz) {
                sse_front += d.dot(d);
                ++n_front;
              }
              continue;
            }
            bool edge = false;  // a true depth step of > 5 % within the 3 x 3 neighbourhood
            for (int dv = -1; dv <= 1; ++dv) {
              for (int du = -1; du <= 1; ++du) {
                const int uu = std::clamp(u + du, 0, res - 1), vv = std::clamp(v + dv, 0, res - 1);
                const float t2 = true_z(vv, uu);
                edge |= !(t2 > 0) || std::abs(t2 - tz) > 0.05f * tz;
              }
            }
            if (edge) {
              sse_edge += d.dot(d);
              ++n_edge;
            } else {
              sse_rest_ref[r] += d.dot(d);
              ++n_rest_ref[r];
            }
          }
        }
        int64_t n_all = 0;
        for (int64_t c : n) n_all += c;
        const double mse_all = total / (3.0 * std::max<int64_t>(1, n_all));
        const double mse_rest =
            (total - sse_wrong - sse_edge) / (3.0 * std::max<int64_t>(1, n_all - n_edge));
        std::printf(
            "%s %s %s k=%d res=%d: psnr %.2f, missed true fg %lld; SSE: wrong depth %.1f %%, "
            "true edges (%lld px) %.1f %%; psnr without both %.2f\n",
            name.c_str(), view_name.c_str(), mode == ViewMode::kRayCast ? "raycast" : "forward", k,
            res, 10.0 * std::log10(peak * peak / mse_all), static_cast<long long>(missed_fg[0]),
            100.0 * sse_wrong / std::max(total, 1e-30), static_cast<long long>(n_edge),
            100.0 * sse_edge / std::max(total, 1e-30), 10.0 * std::log10(peak * peak / mse_rest));
        std::printf(
            "    wrong: over true background %lld px %.1f %%, in front of truth %lld px %.1f %%\n",
            static_cast<long long>(n_bg), 100.0 * sse_bg / std::max(total, 1e-30),
            static_cast<long long>(n_front), 100.0 * sse_front / std::max(total, 1e-30));
        for (int r = 1; r <= k; ++r) {
          const double mse = n[r] > 0 ? sse[r] / (3.0 * n[r]) : 0.0;
          const double mse_rest = n_rest_ref[r] > 0 ? sse_rest_ref[r] / (3.0 * n_rest_ref[r]) : 0.0;
          std::printf(
              "  ref %d: %7lld px, %5.1f %% of SSE, psnr %.2f, wrong depth %lld; interior %lld px "
              "psnr %.2f\n",
              r - 1, static_cast<long long>(n[r]), total > 0 ? 100.0 * sse[r] / total : 0.0,
              mse > 0 ? 10.0 * std::log10(peak * peak / mse) : 99.0,
              static_cast<long long>(wrong[r]), static_cast<long long>(n_rest_ref[r]),
              mse_rest > 0 ? 10.0 * std::log10(peak * peak / mse_rest) : 99.0);
        }
        if (k == 4 || k == 1) {
          char path[256];
          std::snprintf(path, sizeof(path), "/tmp/diag_%s_%s_%s_%d.exr", name.c_str(),
                        view_name.c_str(), mode == ViewMode::kRayCast ? "rc" : "fw", k);
          cv::Mat3f err;
          cv::absdiff(f->rgb, truth, err);
          cv::Mat1f e1;
          cv::transform(err, e1, cv::Matx13f(1, 1, 1));
          cv::Mat1f src;
          f->source_reference.convertTo(src, CV_32F);
          // Map: grey = true foreground, white = frame valid over true background, red = frame
          // in front of the true surface by > 1 %, blue = true foreground missed; green channel
          // adds the error (peak / 4 = full scale).
          cv::Mat3b map(res, res, cv::Vec3b(0, 0, 0));
          for (int v = 0; v < res; ++v) {
            for (int u = 0; u < res; ++u) {
              const float tz = true_z(v, u);
              cv::Vec3b& m = map(v, u);
              if (tz > 0) m = cv::Vec3b(60, 60, 60);
              if (f->valid(v, u) && !(tz > 0)) m = cv::Vec3b(255, 255, 255);
              if (f->valid(v, u) && tz > 0 && f->depth(v, u) < 0.99f * tz) m = cv::Vec3b(0, 0, 255);
              if (!f->valid(v, u) && tz > 0) m = cv::Vec3b(255, 0, 0);
              if (f->valid(v, u) && tz > 0) {
                m[1] = static_cast<uchar>(std::min(255.0, 60 + 4 * 255.0 * e1(v, u) / peak));
              }
            }
          }
          cv::resize(map, map, cv::Size(), 3, 3, cv::INTER_NEAREST);
          cv::imwrite(std::string(path) + ".png", map);
        }
      }
    }
  }
  return 0;
}

// --dump-frames=DIR: forward-warp and ray-cast frames (teapot 512, tabletop 256; near, far and
// reference-0 views; 1, 2, 4 references; cache off/on) written as raw planes (rgb, valid, depth,
// source_reference, source_pixel) to DIR/<scene>_<res>_<view>_<k>_<cache>[_raycast].raw, to
// compare the pixels of two builds byte for byte (scripts: cmp). A regression tool, not a
// benchmark.
int RunDumpFrames(const std::string& dir) {
  for (const auto& [name, res] :
       std::vector<std::pair<std::string, int>>{{"teapot", 512}, {"tabletop", 256}}) {
    auto s = MakeSetup(name, res);
    if (!s) return 1;
    const std::vector<std::pair<std::string, Camera>> views = {
        {"near", ViewBetween(s->scene, kNearView, res, res)},
        {"far", ViewBetween(s->scene, kFarView, res, res)},
        {"ref0", s->refs[0].camera}};
    for (const auto& [view_name, cam] : views) {
      for (int k : {1, 2, 4}) {
        for (bool cache : {false, true}) {
          for (const ViewMode mode : {ViewMode::kForwardWarp, ViewMode::kRayCast}) {
            auto f = RenderFrame(*s, mode, k, cache, cam);
            if (!f.ok()) return 1;
            const std::string path =
                absl::StrCat(dir, "/", name, "_", res, "_", view_name, "_", k, "_", cache ? 1 : 0,
                             mode == ViewMode::kRayCast ? "_raycast" : "", ".raw");
            std::ofstream out(path, std::ios::binary);
            for (const cv::Mat* m :
                 {static_cast<const cv::Mat*>(&f->rgb), static_cast<const cv::Mat*>(&f->valid),
                  static_cast<const cv::Mat*>(&f->depth),
                  static_cast<const cv::Mat*>(&f->source_reference),
                  static_cast<const cv::Mat*>(&f->source_pixel)}) {
              const cv::Mat c = m->clone();  // continuous
              out.write(reinterpret_cast<const char*>(c.data),
                        static_cast<std::streamsize>(c.total() * c.elemSize()));
            }
            if (!out) {
              std::fprintf(stderr, "cannot write %s\n", path.c_str());
              return 1;
            }
          }
        }
      }
    }
  }
  return 0;
}

}  // namespace
}  // namespace relight

int main(int argc, char** argv) {
  // --table[=path] [--scenes=a,b] [--resolutions=256,512]: the CSV table instead of benchmarks.
  std::string table, diagnose, dump;
  std::vector<std::string> scenes = {"teapot"};
  std::vector<int> resolutions = {256, 512, 1024};
  auto split = [](const std::string& s) {
    std::vector<std::string> out;
    size_t start = 0;
    while (start <= s.size()) {
      const size_t comma = s.find(',', start);
      out.push_back(
          s.substr(start, comma == std::string::npos ? std::string::npos : comma - start));
      if (comma == std::string::npos) break;
      start = comma + 1;
    }
    return out;
  };
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--table") table = std::string(RELIGHT_SOURCE_DIR) + "/docs/results/views.csv";
    if (a.rfind("--table=", 0) == 0) table = a.substr(8);
    if (a.rfind("--diagnose=", 0) == 0) diagnose = a.substr(11);
    if (a.rfind("--dump-frames=", 0) == 0) dump = a.substr(14);
    if (a.rfind("--scenes=", 0) == 0) scenes = split(a.substr(9));
    if (a == "--cull=on") relight::g_cull_back_faces = 1;
    if (a == "--cull=off") relight::g_cull_back_faces = 0;
    if (a == "--all-sheets") relight::g_all_sheets = true;
    if (a.rfind("--splat-bands=", 0) == 0) relight::g_splat_bands = std::stoi(a.substr(14));
    if (a == "--verbose-sheets") relight::g_verbose_sheets = true;
    if (a.rfind("--resolutions=", 0) == 0) {
      resolutions.clear();
      for (const std::string& r : split(a.substr(14))) resolutions.push_back(std::stoi(r));
    }
  }
  if (!dump.empty()) return relight::RunDumpFrames(dump);
  if (!diagnose.empty()) {
    return relight::RunDiagnose(scenes.front(), std::stoi(diagnose));
  }
  if (!table.empty()) return relight::RunTable(table, scenes, resolutions);
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
