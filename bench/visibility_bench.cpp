// Visibility benchmarks (docs/visibility.md).
//
//   visibility_bench                 Google Benchmark: service pass vs bare Embree loop vs one ray
//                                    per call over the same rays, then a ratio summary (medians of
//                                    interleaved repetitions, one run).
//   visibility_bench --move          light-move update time with 4 x 1024^2 references (tabletop)
//   visibility_bench --table [size]  accuracy/time table -> docs/results/visibility.csv
//
// Scenes come from core/synth (MakeScene, ReferenceCameras, GroundTruth); the pipeline's own
// preprocessing (core/mesh Preprocess: segmentation, meshes, normals) makes the shadow meshes.
#include <benchmark/benchmark.h>
#include <embree3/rtcore.h>
#include <pmmintrin.h>
#include <sys/resource.h>
#include <tbb/parallel_for.h>
#include <xmmintrin.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/bvh.h"
#include "core/mesh.h"
#include "core/shadow_map.h"
#include "core/simplify.h"
#include "core/synth/ground_truth.h"
#include "core/synth/scenes.h"
#include "core/visibility.h"

namespace relight {
namespace {

// Process CPU time (all threads), milliseconds.
double CpuMs() {
  rusage u;
  getrusage(RUSAGE_SELF, &u);
  return (u.ru_utime.tv_sec + u.ru_stime.tv_sec) * 1e3 +
         (u.ru_utime.tv_usec + u.ru_stime.tv_usec) * 1e-3;
}

// The 1-minute load average (how busy the shared machine was).
double LoadAverage() {
  double l = -1;
  if (FILE* f = std::fopen("/proc/loadavg", "r")) {
    if (std::fscanf(f, "%lf", &l) != 1) l = -1;
    std::fclose(f);
  }
  return l;
}

double NowMs() {
  return std::chrono::duration<double, std::milli>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

struct Prepared {
  SynthScene scene;
  std::vector<ReferenceImage> refs;
  std::vector<PreprocessedReference> pre;
  std::vector<ComponentMesh> shadow;  // the BVH's meshes (DropGrazingTriangles of pre[i].mesh)
  std::shared_ptr<const SceneBvh> bvh;
  std::unique_ptr<GroundTruth> truth;
  Eigen::Vector3d origin;
};

// Shadow-mesh settings of a prepared scene: veil-triangle angle (0 = keep all) and simplification
// bound in median pixel footprints (0 = full resolution).
double g_min_view_angle = kDefaultMinViewAngleDeg;
double g_scale = 1.0;  // --scale: MakeScene's scale (acne at 1e-3 ... 1e4)

Prepared Prepare(const std::string& name, int count, int size, bool with_truth = true) {
  Prepared p;
  auto scene = MakeScene(name, g_scale);
  if (!scene.ok()) {
    std::fprintf(stderr, "%s\n", std::string(scene.status().message()).c_str());
    std::exit(1);
  }
  p.scene = *scene;
  auto gt = GroundTruth::Create(p.scene);
  if (!gt.ok()) std::exit(1);
  p.truth = std::make_unique<GroundTruth>(std::move(*gt));
  p.origin = p.scene.bounds.center();
  MeshOptions mo;
  mo.origin = p.origin;
  for (const Camera& c : ReferenceCameras(p.scene, count, size, size)) {
    p.refs.push_back(p.truth->RenderReference(c));
    p.pre.push_back(Preprocess(p.refs.back(), SegmentationOptions{}, mo));
  }
  std::vector<const ComponentMesh*> meshes;
  for (size_t i = 0; i < p.pre.size(); ++i)
    p.shadow.push_back(DropGrazingTriangles(p.pre[i].mesh, p.refs[i].camera, g_min_view_angle));
  for (const auto& m : p.shadow) meshes.push_back(&m);
  BvhOptions bo;
  bo.origin = p.origin;
  p.bvh = *SceneBvh::Build(EmbreeDevice::Default(), meshes, bo);
  if (!with_truth) p.truth.reset();
  return p;
}

// Lights derived from the scene's bounds (same for every scene, scale-free).
std::vector<Light> BenchLights(const SynthScene& s) {
  const Eigen::Vector3d c = s.bounds.center();
  const double d = s.bounds.diagonal().norm();
  const Eigen::Vector3d pos = c + d * Eigen::Vector3d(0.35, -0.25, 0.6);
  Light point;
  point.position = pos;
  Light dir;
  dir.kind = LightKind::kDirectional;
  dir.direction = (c - pos).normalized();
  Light spot;
  spot.kind = LightKind::kSpot;
  spot.position = pos;
  spot.direction = (c - pos).normalized();
  spot.spot_inner_deg = 15;
  spot.spot_outer_deg = 25;
  Light area;
  area.kind = LightKind::kArea;
  area.position = pos;
  area.direction = (c - pos).normalized();
  area.tangent_u = area.direction.cross(Eigen::Vector3d(0, 0, 1)).normalized();
  area.tangent_v = area.direction.cross(area.tangent_u).normalized();
  area.half_size = {0.04 * d, 0.04 * d};
  area.samples = 16;
  return {point, dir, spot, area};
}

// ---- Throughput: the same rays three ways
// --------------------------------------------------------

struct Throughput {
  Prepared p;
  Light light;
  std::vector<ShadowRay> rays;
  std::optional<VisibilitySurface> surface;  // built once, as a caller holding it would
  RTCDevice device = nullptr;
  RTCScene raw = nullptr;  // a bare Embree scene of the same meshes, same build quality
  int chunk = 0;           // rays per task: one tile row's worth
};

Throughput* g_tp = nullptr;

Throughput* Tp() {
  if (g_tp != nullptr) return g_tp;
  g_tp = new Throughput;
  g_tp->p = Prepare("tabletop", 4, 1024, false);
  Throughput& t = *g_tp;
  // A light high above the scene, so that most pixels face it: the benchmark measures tracing.
  t.light = BenchLights(t.p.scene)[0];
  t.light.position = t.p.scene.bounds.center() +
                     t.p.scene.bounds.diagonal().norm() * Eigen::Vector3d(0.1, -0.1, 1.0);
  VisibilityInput in{&t.p.refs[0], &t.p.pre[0].normals, 0.0};
  t.surface = *VisibilitySurface::Build(in, t.p.bvh->origin());
  in.surface = &*t.surface;
  t.rays = *GenerateShadowRays(*t.p.bvh, in, t.light);
  {
    LightUpdateStats st;
    (void)ComputeVisibility(*t.p.bvh, in, t.light, {}, &st);
    std::printf(
        "throughput pass: %zu foreground points, %lld rays, left out: background %lld, facing "
        "away %lld, cone %lld, range %lld\n",
        t.surface->points().size(), static_cast<long long>(st.rays_traced),
        static_cast<long long>(st.skipped_background),
        static_cast<long long>(st.skipped_facing_away),
        static_cast<long long>(st.skipped_outside_cone),
        static_cast<long long>(st.skipped_out_of_range));
  }
  t.chunk = 4 * t.p.refs[0].width();
  t.device = rtcNewDevice(nullptr);
  t.raw = rtcNewScene(t.device);
  rtcSetSceneBuildQuality(t.raw, RTC_BUILD_QUALITY_MEDIUM);
  for (size_t m = 0; m < t.p.pre.size(); ++m) {
    const ComponentMesh& mesh = t.p.shadow[m];
    if (mesh.triangles.empty()) continue;
    RTCGeometry g = rtcNewGeometry(t.device, RTC_GEOMETRY_TYPE_TRIANGLE);
    auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(
        g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 12, mesh.vertices.size() + 1));
    for (size_t i = 0; i < mesh.vertices.size(); ++i)
      std::memcpy(vb + 3 * i, mesh.vertices[i].data(), 12);
    auto* ib = static_cast<uint32_t*>(rtcSetNewGeometryBuffer(
        g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 12, mesh.triangles.size()));
    std::memcpy(ib, mesh.triangles.data(), 12 * mesh.triangles.size());
    rtcCommitGeometry(g);
    rtcAttachGeometry(t.raw, g);
    rtcReleaseGeometry(g);
  }
  rtcCommitScene(t.raw);
  return g_tp;
}

int64_t RunService(Throughput& t) {
  VisibilityInput in{&t.p.refs[0], &t.p.pre[0].normals, 0.0};
  in.surface = &*t.surface;
  LightUpdateStats stats;
  auto v = ComputeVisibility(*t.p.bvh, in, t.light, {}, &stats);
  benchmark::DoNotOptimize(v);
  return stats.rays_traced;
}

int64_t RunBare(Throughput& t) {
  const size_t n = t.rays.size(), chunk = static_cast<size_t>(t.chunk);
  std::vector<uint8_t> occ(n);
  tbb::parallel_for(size_t{0}, (n + chunk - 1) / chunk, [&](size_t c) {
    _MM_SET_FLUSH_ZERO_MODE(_MM_FLUSH_ZERO_ON);
    _MM_SET_DENORMALS_ZERO_MODE(_MM_DENORMALS_ZERO_ON);
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    alignas(64) RTCRay16 r;
    alignas(64) int valid[16];
    const size_t end = std::min(n, (c + 1) * chunk);
    for (size_t b = c * chunk; b < end; b += 16) {
      for (int i = 0; i < 16; ++i) {
        valid[i] = b + i < end ? -1 : 0;
        if (!valid[i]) continue;
        const ShadowRay& s = t.rays[b + i];
        r.org_x[i] = s.org[0], r.org_y[i] = s.org[1], r.org_z[i] = s.org[2];
        r.dir_x[i] = s.dir[0], r.dir_y[i] = s.dir[1], r.dir_z[i] = s.dir[2];
        r.tnear[i] = s.tnear, r.tfar[i] = s.tfar, r.time[i] = 0, r.mask[i] = 0xFFFFFFFFu;
        r.id[i] = 0, r.flags[i] = 0;
      }
      rtcOccluded16(valid, t.raw, &ctx, &r);
      for (size_t i = 0; i < 16 && b + i < end; ++i) occ[b + i] = r.tfar[i] < 0;
    }
  });
  benchmark::DoNotOptimize(occ.data());
  return static_cast<int64_t>(n);
}

int64_t RunSingle(Throughput& t) {
  const size_t n = t.rays.size(), chunk = static_cast<size_t>(t.chunk);
  std::vector<uint8_t> occ(n);
  tbb::parallel_for(size_t{0}, (n + chunk - 1) / chunk, [&](size_t c) {
    const size_t b = c * chunk, e = std::min(n, b + chunk);
    t.p.bvh->OccludedSingle(std::span<const ShadowRay>(t.rays.data() + b, e - b),
                            std::span<uint8_t>(occ.data() + b, e - b));
  });
  benchmark::DoNotOptimize(occ.data());
  return static_cast<int64_t>(n);
}

template <int64_t (*F)(Throughput&)>
void BM_Rays(benchmark::State& state) {
  Throughput& t = *Tp();
  int64_t rays = 0;
  for (auto _ : state) rays += F(t);
  state.counters["rays/s"] =
      benchmark::Counter(static_cast<double>(rays), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Rays<RunService>)
    ->Name("VisibilityPass/service")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_Rays<RunBare>)
    ->Name("VisibilityPass/bare_embree_rtcOccluded16")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_Rays<RunSingle>)
    ->Name("VisibilityPass/one_ray_per_call")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void PrintRatios() {
  Throughput& t = *Tp();
  std::vector<double> svc, bare, single, svc_cpu, bare_cpu, single_cpu;
  const double load0 = LoadAverage();
  for (int rep = 0; rep < 9; ++rep) {
    const double t0 = NowMs(), c0 = CpuMs();
    const int64_t rs = RunService(t);
    const double t1 = NowMs(), c1 = CpuMs();
    const int64_t rb = RunBare(t);
    const double t2 = NowMs(), c2 = CpuMs();
    const int64_t r1 = RunSingle(t);
    const double t3 = NowMs(), c3 = CpuMs();
    svc.push_back(rs / (t1 - t0) * 1e-3);
    bare.push_back(rb / (t2 - t1) * 1e-3);
    single.push_back(r1 / (t3 - t2) * 1e-3);
    svc_cpu.push_back(rs / (c1 - c0) * 1e-3);
    bare_cpu.push_back(rb / (c2 - c1) * 1e-3);
    single_cpu.push_back(r1 / (c3 - c2) * 1e-3);
  }
  auto med = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
  };
  auto mx = [](const std::vector<double>& v) { return *std::max_element(v.begin(), v.end()); };
  {
    // Where the service's time goes: ray generation alone (one thread) and SceneBvh::Occluded
    // alone (one thread) over the same rays.
    VisibilityInput in{&t.p.refs[0], &t.p.pre[0].normals, 0.0};
    in.surface = &*t.surface;
    std::vector<double> gen, occ;
    std::vector<uint8_t> o(t.rays.size());
    for (int rep = 0; rep < 5; ++rep) {
      const double a = NowMs();
      auto r = GenerateShadowRays(*t.p.bvh, in, t.light);
      const double b = NowMs();
      t.p.bvh->Occluded(t.rays, o);
      const double c = NowMs();
      gen.push_back((b - a) * 1e6 / t.rays.size());
      occ.push_back((c - b) * 1e6 / t.rays.size());
    }
    std::printf("one thread, ns per ray: generate %.1f, SceneBvh::Occluded %.1f\n", med(gen),
                med(occ));
  }
  std::printf(
      "\nthroughput (tabletop, 4 refs 1024^2, point light, %zu rays, median/max of 9 interleaved, "
      "Mrays/s per wall second | per CPU second), load average %.1f -> %.1f:\n",
      t.rays.size(), load0, LoadAverage());
  std::printf("  service pass       %.2f / %.2f | %.2f\n", med(svc), mx(svc), med(svc_cpu));
  std::printf("  bare rtcOccluded16 %.2f / %.2f | %.2f\n", med(bare), mx(bare), med(bare_cpu));
  std::printf("  one ray per call   %.2f / %.2f | %.2f\n", med(single), mx(single),
              med(single_cpu));
  std::printf(
      "  service / bare = %.3f wall, %.3f CPU (target >= 0.90); service / single = %.2f wall, "
      "%.2f CPU (target >= 2)\n",
      med(svc) / med(bare), med(svc_cpu) / med(bare_cpu), med(svc) / med(single),
      med(svc_cpu) / med(single_cpu));
}

// ---- Light move with 4 x 1024^2 references ---------------------------------------------------

void LightMove() {
  const double t0 = NowMs();
  Prepared p = Prepare("tabletop", 4, 1024, false);
  std::printf("prepared 4 x 1024^2 tabletop references, %zu BVH triangles, in %.0f ms\n",
              p.bvh->num_triangles(), NowMs() - t0);
  // The light-independent surfaces: built once per reference (as the scene holds them).
  const double s0 = NowMs();
  std::vector<VisibilitySurface> surfaces;
  for (size_t i = 0; i < p.refs.size(); ++i)
    surfaces.push_back(*VisibilitySurface::Build(
        VisibilityInput{&p.refs[i], &p.pre[i].normals, 0.0}, p.bvh->origin()));
  std::printf("VisibilitySurface::Build x 4: %.0f ms (once per reference)\n", NowMs() - s0);
  Light a = BenchLights(p.scene)[0];
  Light b = a;
  b.position += 0.1 * p.scene.bounds.diagonal().norm() * Eigen::Vector3d(1, 0.5, 0);
  std::vector<cv::Mat1f> masks(p.refs.size());
  std::vector<double> times, cpu;
  const double load0 = LoadAverage();
  for (int rep = 0; rep < 9; ++rep) {
    const Light& from = rep % 2 ? b : a;
    const Light& to = rep % 2 ? a : b;
    const double s = NowMs(), c = CpuMs();
    int64_t rays = 0;
    for (size_t i = 0; i < p.refs.size(); ++i) {
      VisibilityInput in{&p.refs[i], &p.pre[i].normals, 0.0};
      in.surface = &surfaces[i];
      LightUpdateStats st;
      masks[i] = *UpdateLight(*p.bvh, in, rep == 0 ? nullptr : &from, masks[i], to, {}, &st);
      rays += st.rays_traced;
    }
    times.push_back(NowMs() - s);
    cpu.push_back(CpuMs() - c);
    std::printf("  move %d: %.1f ms wall, %.1f ms CPU, %lld rays\n", rep, times.back(), cpu.back(),
                static_cast<long long>(rays));
  }
  std::sort(times.begin(), times.end());
  std::sort(cpu.begin(), cpu.end());
  std::printf(
      "light move, 4 x 1024^2: median %.1f ms wall (min %.1f), median %.1f ms CPU (CPU / 2 = %.1f "
      "ms: the wall time on 2 idle cores); load average %.1f -> %.1f (target <= 150 ms on 2 "
      "cores)\n",
      times[times.size() / 2], times.front(), cpu[cpu.size() / 2], cpu[cpu.size() / 2] / 2, load0,
      LoadAverage());
}

// ---- Accuracy table -----------------------------------------------------------------------------

cv::Mat1b EdgeBand(const cv::Mat1f& truth, const cv::Mat1b& valid, int radius) {
  const int H = truth.rows, W = truth.cols;
  cv::Mat1b edge(H, W, uchar(0)), band(H, W, uchar(0));
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      if (!valid(v, u)) continue;
      const bool lit = truth(v, u) > 0.5f;
      if ((u + 1 < W && valid(v, u + 1) && (truth(v, u + 1) > 0.5f) != lit) ||
          (v + 1 < H && valid(v + 1, u) && (truth(v + 1, u) > 0.5f) != lit)) {
        edge(v, u) = 255;
        if (u + 1 < W && (truth(v, u + 1) > 0.5f) != lit) edge(v, u + 1) = 255;
        if (v + 1 < H && (truth(v + 1, u) > 0.5f) != lit) edge(v + 1, u) = 255;
      }
    }
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u)
      if (edge(v, u))
        for (int y = std::max(0, v - radius); y <= std::min(H - 1, v + radius); ++y)
          for (int x = std::max(0, u - radius); x <= std::min(W - 1, u + radius); ++x)
            band(y, x) = 255;
  return band;
}

struct Score {
  int64_t facing = 0, wrong_edge = 0, wrong_else = 0;
};

void AddScore(const ReferenceImage& ref, const cv::Mat1f& vis, const cv::Mat1f& truth,
              const Light& light, Score* s) {
  const int H = ref.height(), W = ref.width();
  cv::Mat1b facing(H, W, uchar(0));
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      if (!(ref.disparity(v, u) > 0) || ref.normals.empty()) continue;
      const Eigen::Vector3d p = ref.camera.Backproject(u, v, ref.disparity(v, u));
      const cv::Vec3f nf = ref.normals(v, u);  // true normals of the synthetic render
      if (ClassifyPoint(light, p, Eigen::Vector3d(nf[0], nf[1], nf[2])) == PixelSkip::kNone)
        facing(v, u) = 255;
    }
  const cv::Mat1b band = EdgeBand(truth, facing, 2);
  const float tol = light.kind == LightKind::kArea ? 0.25f : 0.5f;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      if (!facing(v, u)) continue;
      ++s->facing;
      if (std::abs(vis(v, u) - truth(v, u)) > tol) (band(v, u) ? s->wrong_edge : s->wrong_else)++;
    }
}

// Median pixel footprint z / f of a reference's foreground (as core/scene.cpp sizes the
// simplifier's bound), 0 when all background.
double MedianFootprint(const ReferenceImage& ref) {
  std::vector<float> d;
  for (int v = 0; v < ref.height(); ++v)
    for (int u = 0; u < ref.width(); ++u)
      if (ref.disparity(v, u) > 0) d.push_back(ref.disparity(v, u));
  if (d.empty()) return 0.0;
  std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
  return 1.0 / (static_cast<double>(d[d.size() / 2]) * ref.camera.focal_pixels());
}

void Table(int size) {
  if (std::system("mkdir -p docs/results") != 0)
    std::fprintf(stderr, "cannot create docs/results\n");
  std::ofstream csv("docs/results/visibility.csv");
  csv << "scene,light,method,references,simplify,resolution,wrong_edge,wrong_elsewhere,time_ms,"
         "facing_pixels,rays,shadow_triangles\n";
  for (const std::string& name :
       {std::string("teapot"), std::string("tabletop"), std::string("maze")}) {
    for (int count : {1, 2, 4}) {
      Prepared p = Prepare(name, count, size);
      // Shadow meshes per simplification bound (median footprints; 0 = full resolution), veil
      // triangles dropped after simplification as core/scene.cpp does.
      struct Variant {
        double bound;
        std::vector<ComponentMesh> meshes;
        std::shared_ptr<const SceneBvh> bvh;
        double max_error = 0;
        size_t triangles = 0;
      };
      std::vector<Variant> variants;
      for (double bound : {0.0, 0.5, 1.0, 2.0}) {
        Variant var;
        var.bound = bound;
        std::vector<const ComponentMesh*> ptrs;
        for (size_t i = 0; i < p.refs.size(); ++i) {
          if (bound == 0) {
            var.meshes.push_back(p.shadow[i]);
          } else {
            const ComponentMesh simple =
                SimplifyGrid(p.pre[i].mesh, p.pre[i].segmentation, p.refs[i],
                             bound * MedianFootprint(p.refs[i]));
            var.meshes.push_back(DropGrazingTriangles(simple, p.refs[i].camera, g_min_view_angle));
          }
        }
        for (const auto& m : var.meshes) {
          ptrs.push_back(&m);
          var.max_error = std::max(var.max_error, m.max_error);
          var.triangles += m.num_triangles();
        }
        BvhOptions bo;
        bo.origin = p.origin;
        var.bvh = *SceneBvh::Build(EmbreeDevice::Default(), ptrs, bo);
        variants.push_back(std::move(var));
      }
      std::vector<VisibilitySurface> surfaces;
      for (size_t i = 0; i < p.refs.size(); ++i)
        surfaces.push_back(*VisibilitySurface::Build(
            VisibilityInput{&p.refs[i], &p.pre[i].normals, 0.0}, p.origin));
      std::vector<const ComponentMesh*> meshes;
      for (const auto& m : p.shadow) meshes.push_back(&m);
      for (const Light& light : BenchLights(p.scene)) {
        std::vector<cv::Mat1f> truth;
        for (const auto& r : p.refs) truth.push_back(p.truth->TrueVisibility(r, light, 16));
        auto emit = [&](const char* method, double simplify, int res, const Score& s, double ms,
                        int64_t rays, size_t triangles) {
          const double f = s.facing > 0 ? 1.0 / s.facing : 0.0;
          csv << name << ',' << LightKindName(light.kind) << ',' << method << ',' << count << ','
              << simplify << ',' << res << ',' << s.wrong_edge * f << ',' << s.wrong_else * f << ','
              << ms << ',' << s.facing << ',' << rays << ',' << triangles << '\n';
          std::printf(
              "%-8s %-11s %-11s refs=%d simplify=%.1f res=%4d wrong_edge=%.4f "
              "wrong_elsewhere=%.4f time=%.1f ms\n",
              name.c_str(), LightKindName(light.kind).c_str(), method, count, simplify, res,
              s.wrong_edge * f, s.wrong_else * f, ms);
        };
        for (const Variant& var : variants) {
          Score rs;
          double ms = 0;
          int64_t rays = 0;
          for (size_t i = 0; i < p.refs.size(); ++i) {
            VisibilityInput in{&p.refs[i], &p.pre[i].normals, var.max_error};
            in.surface = &surfaces[i];
            LightUpdateStats st;
            const double t0 = NowMs();
            auto v = ComputeVisibility(*var.bvh, in, light, {}, &st);
            ms += NowMs() - t0;
            rays += st.rays_traced;
            AddScore(p.refs[i], *v, truth[i], light, &rs);
          }
          emit("shadow_rays", var.bound, 0, rs, ms, rays, var.triangles);
        }
        for (int res : {256, 512, 1024, 2048, 4096}) {
          ShadowMapOptions o;
          o.resolution = res;
          auto map = ShadowMap::Build(meshes, light, o);
          Score ss;
          double lookup = 0;
          for (size_t i = 0; i < p.refs.size(); ++i) {
            VisibilityInput in{&p.refs[i], &p.pre[i].normals, 0.0};
            const double t1 = NowMs();
            auto v = ShadowMapVisibility(*map, in, light);
            lookup += NowMs() - t1;
            AddScore(p.refs[i], *v, truth[i], light, &ss);
          }
          emit("shadow_map", 0, res, ss, map->build_ms() + lookup, 0, variants[0].triangles);
        }
        csv.flush();
      }
    }
  }
  std::printf("wrote docs/results/visibility.csv\n");
}

// ---- Diagnosis: which meshes cast the false shadows ---------------------------------------------
// For every light-facing pixel that the pass shadows but the truth lights, re-trace its ray with
// Intersect and report who was hit: its own reference's mesh or another's, the hit distance in
// units of the pixel's footprint, and how stretched the hit triangle is (longest edge over the
// hit reference's footprint at the hit point).
void Diagnose(const std::string& name, int count, int size) {
  Prepared p = Prepare(name, count, size);
  const Light light = BenchLights(p.scene)[0];
  int64_t facing = 0, false_shadow = 0, false_lit = 0, own = 0, other = 0, nohit = 0;
  std::vector<double> t_fp, stretch;
  std::vector<int64_t> by_mesh(p.refs.size(), 0);
  std::map<int, int64_t> lit_by_object;
  for (size_t i = 0; i < p.refs.size(); ++i) {
    VisibilityInput in{&p.refs[i], &p.pre[i].normals, 0.0};
    const cv::Mat1f vis = *ComputeVisibility(*p.bvh, in, light);
    const cv::Mat1f truth = p.truth->TrueVisibility(p.refs[i], light, 16);
    const ReferenceImage& ref = p.refs[i];
    cv::Mat1b facing_mask(ref.height(), ref.width(), uchar(0));
    for (int v = 0; v < ref.height(); ++v)
      for (int u = 0; u < ref.width(); ++u) {
        if (!(ref.disparity(v, u) > 0)) continue;
        const Eigen::Vector3d x = ref.camera.Backproject(u, v, ref.disparity(v, u));
        const cv::Vec3f tn = ref.normals(v, u);
        if (ClassifyPoint(light, x, Eigen::Vector3d(tn[0], tn[1], tn[2])) == PixelSkip::kNone)
          facing_mask(v, u) = 255;
      }
    const cv::Mat1b band = EdgeBand(truth, facing_mask, 2);
    for (int v = 0; v < ref.height(); ++v)
      for (int u = 0; u < ref.width(); ++u) {
        Eigen::Vector3d x, n;
        double fp;
        if (!facing_mask(v, u) || !PixelSurface(in, u, v, &x, &n, &fp)) continue;
        ++facing;
        if (band(v, u)) continue;  // near a true shadow edge: not diagnosed
        if (vis(v, u) > 0.5f && truth(v, u) < 0.5f) {
          ++false_lit;
          // Which true object blocks it, and is that object in this reference's own view?
          const TrueHit th = p.truth->Trace(x, light.position - x);
          if (th.hit && th.t < 1.0) ++lit_by_object[th.object_id];
        }
        if (!(vis(v, u) < 0.5f && truth(v, u) > 0.5f)) continue;
        ++false_shadow;
        const Eigen::Vector3d pl = x - p.bvh->origin();
        const LightSample ls = SampleLight(light, x, 0);
        ShadowRay r;
        if (!SpawnShadowRay(pl, n, ls.wi, ls.distance, ShadowRayOffset(pl, fp, 0.0, 0.5), &r))
          continue;
        const RayHit h =
            p.bvh->Intersect(Eigen::Vector3f(r.org[0], r.org[1], r.org[2]),
                             Eigen::Vector3f(r.dir[0], r.dir[1], r.dir[2]), r.tnear, r.tfar);
        if (!h.hit) {
          ++nohit;
          continue;
        }
        (h.mesh_id == i ? own : other)++;
        ++by_mesh[h.mesh_id];
        t_fp.push_back(h.t / fp);
        const ComponentMesh& m = p.shadow[h.mesh_id];
        const Triangle& tri = m.triangles[h.triangle_id];
        double longest = 0;
        Eigen::Vector3d c = Eigen::Vector3d::Zero();
        for (int k = 0; k < 3; ++k) {
          const Eigen::Vector3d a = m.vertices[tri.v[k]].cast<double>();
          const Eigen::Vector3d b = m.vertices[tri.v[(k + 1) % 3]].cast<double>();
          longest = std::max(longest, (a - b).norm());
          c += a / 3.0;
        }
        const Camera& cb = p.refs[h.mesh_id].camera;
        const double zb = cb.Project(c + m.origin).z();
        stretch.push_back(longest / std::max(1e-30, zb / cb.focal_pixels()));
      }
  }
  auto q = [](std::vector<double> v, double f) {
    if (v.empty()) return 0.0;
    std::sort(v.begin(), v.end());
    return v[static_cast<size_t>(f * (v.size() - 1))];
  };
  std::printf(
      "%s scale=%g refs=%d size=%d angle=%.1f facing=%lld; away from shadow edges: "
      "false_shadow=%lld "
      "(%.3f%%) false_lit=%lld (%.3f%%)\n",
      name.c_str(), g_scale, count, size, g_min_view_angle, static_cast<long long>(facing),
      static_cast<long long>(false_shadow), 100.0 * false_shadow / std::max<int64_t>(1, facing),
      static_cast<long long>(false_lit), 100.0 * false_lit / std::max<int64_t>(1, facing));
  std::printf("  false-lit pixels by true blocking object id:");
  for (const auto& [id, c] : lit_by_object) std::printf(" %d:%lld", id, static_cast<long long>(c));
  std::printf("\n");
  std::printf("  hit own mesh %lld, other meshes %lld, no hit on re-trace %lld; by mesh:",
              static_cast<long long>(own), static_cast<long long>(other),
              static_cast<long long>(nohit));
  for (int64_t b : by_mesh) std::printf(" %lld", static_cast<long long>(b));
  std::printf(
      "\n  hit t / footprint: p10 %.2f p50 %.2f p90 %.2f; triangle longest edge / its "
      "footprint: p10 %.2f p50 %.2f p90 %.2f max %.1f\n",
      q(t_fp, 0.1), q(t_fp, 0.5), q(t_fp, 0.9), q(stretch, 0.1), q(stretch, 0.5), q(stretch, 0.9),
      q(stretch, 1.0));
}

}  // namespace
}  // namespace relight

int main(int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--table") == 0) {
      relight::Table(i + 1 < argc ? std::atoi(argv[i + 1]) : 256);
      return 0;
    }
    if (std::strcmp(argv[i], "--scale") == 0 && i + 1 < argc) {
      relight::g_scale = std::atof(argv[++i]);
      continue;
    }
    if (std::strcmp(argv[i], "--angle") == 0 && i + 1 < argc) {
      relight::g_min_view_angle = std::atof(argv[++i]);
      continue;
    }
    if (std::strcmp(argv[i], "--diagnose") == 0 && i + 3 < argc) {
      relight::Diagnose(argv[i + 1], std::atoi(argv[i + 2]), std::atoi(argv[i + 3]));
      return 0;
    }
    if (std::strcmp(argv[i], "--move") == 0) {
      relight::LightMove();
      return 0;
    }
    if (std::strcmp(argv[i], "--ratios") == 0) {
      relight::PrintRatios();
      return 0;
    }
  }
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  relight::PrintRatios();
  return 0;
}
