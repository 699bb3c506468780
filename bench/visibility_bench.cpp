// Visibility benchmarks (docs/visibility.md).
//
//   visibility_bench                 Google Benchmark: service pass vs bare Embree loops vs one ray
//                                    per call over the same rays, then the ratio summary.
//   visibility_bench [--quality low|medium|high] [--scene NAME] --ratios [reps]
//                                    the ratio summary alone: service (both tracings), bare loops
//                                    (service packets, compacted 16/8/4, 1M streams), one ray per
//                                    call; medians of interleaved repetitions in one run. The rays:
//                                    one point light over reference 0 of NAME (default tabletop),
//                                    4 x 1024^2 references.
//   visibility_bench --only NAME REPS  one method of the summary (name contains NAME), REPS calls
//   visibility_bench --move          light-move update time with 4 x 1024^2 references (tabletop)
//   visibility_bench --table [size]  accuracy/time table -> docs/results/visibility.csv
//   visibility_bench --area [size] [csv]  the table's area-light rows only (and sampling error)
//   visibility_bench [--scale S] [--angle A] [--factor F] --diagnose SCENE REFS SIZE
//   visibility_bench [--scale S] [--angle A] [--factor F] --acne SCENE REFS SIZE LIGHT_INDEX
//                                    who casts the false shadows / what the acne pixels share
//
// Scenes come from core/synth (MakeScene, ReferenceCameras, GroundTruth); the pipeline's own
// preprocessing (core/mesh Preprocess: segmentation, meshes, normals) makes the shadow meshes.
#include <benchmark/benchmark.h>
#include <embree3/rtcore.h>
#include <pmmintrin.h>
#include <sys/resource.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>
#include <xmmintrin.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <numbers>
#include <numeric>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "core/bvh.h"
#include "core/mesh.h"
#include "core/shadow_map.h"
#include "core/shadow_mesh.h"
#include "core/shadow_ray.h"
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

// Minor page faults of the process so far (first touches of freshly mapped memory).
int64_t MinorFaults() {
  rusage u;
  getrusage(RUSAGE_SELF, &u);
  return u.ru_minflt;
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
// bound in pixel footprints, FootprintErrorBound (0 = full resolution).
double g_min_view_angle = kDefaultMinViewAngleDeg;
double g_scale = 1.0;  // --scale: MakeScene's scale (acne at 1e-3 ... 1e4)
// --factor: VisibilityOptions::footprint_factor of the diagnosis modes (--diagnose, --acne).
double g_footprint_factor = VisibilityOptions{}.footprint_factor;
VisibilityOptions FactorOptions() {
  VisibilityOptions o;
  o.footprint_factor = g_footprint_factor;
  return o;
}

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

// ---- Throughput: the same rays, several ways ----------------------------------------------------
// Every loop traces the same BVH (the SceneBvh's own Embree scene), on the same TBB arena (default
// thread count), over the rays of the same pass: the service generates and traces them; the bare
// loops get them pre-generated (GenerateShadowRays: compacted, tile order; GenerateShadowPackets:
// exactly the service's packets) and only copy them into Embree's ray structures and trace.

struct Throughput {
  Prepared p;
  Light light;
  std::vector<ShadowRay> rays;               // compacted, in the pass's order
  std::vector<ShadowRayPacket> packets;      // the service's packets (invalid lanes included)
  std::vector<int64_t> packet_row_begin;     // the service's tile rows (the compacted loops' chunk)
  std::optional<VisibilitySurface> surface;  // built once, as a caller holding it would
  RTCScene scene = nullptr;                  // t.p.bvh's Embree scene
  size_t chunk = 0;                          // compacted loops: rays per task (a tile row's worth)
  TracingTuner tuner;  // the default service pass's, as a Scene holds one (its trials run first)
};

Throughput* g_tp = nullptr;
BvhQuality g_quality = BvhQuality::kMedium;  // --quality low|medium|high (throughput only)
std::string g_tp_scene = "tabletop";         // --scene NAME (throughput only)

void WarmUpTuner(Throughput& t);

Throughput* Tp() {
  if (g_tp != nullptr) return g_tp;
  g_tp = new Throughput;
  g_tp->p = Prepare(g_tp_scene, 4, 1024, false);
  Throughput& t = *g_tp;
  if (g_quality != BvhQuality::kMedium) {
    std::vector<const ComponentMesh*> meshes;
    for (const auto& m : t.p.shadow) meshes.push_back(&m);
    BvhOptions bo;
    bo.origin = t.p.origin;
    bo.quality = g_quality;
    t.p.bvh = *SceneBvh::Build(EmbreeDevice::Default(), meshes, bo);
  }
  // A light high above the scene, so that most pixels face it: the benchmark measures tracing.
  t.light = BenchLights(t.p.scene)[0];
  t.light.position = t.p.scene.bounds.center() +
                     t.p.scene.bounds.diagonal().norm() * Eigen::Vector3d(0.1, -0.1, 1.0);
  VisibilityInput in{&t.p.refs[0], &t.p.pre[0].normals, 0.0};
  t.surface = *VisibilitySurface::Build(in, t.p.bvh->origin());
  in.surface = &*t.surface;
  t.rays = *GenerateShadowRays(*t.p.bvh, in, t.light);
  t.packets = *GenerateShadowPackets(*t.p.bvh, in, t.light);
  t.packet_row_begin = t.surface->packet_row_begin();
  t.scene = t.p.bvh->embree_scene();
  {
    LightUpdateStats st;
    (void)ComputeVisibility(*t.p.bvh, in, t.light, {}, &st);
    std::printf(
        "throughput pass: %zu foreground points, %lld rays in %zu packets of 16 (%.1f%% of lanes "
        "used), left out: background %lld, facing away %lld, cone %lld, range %lld\n",
        t.surface->points().size(), static_cast<long long>(st.rays_traced), t.packets.size(),
        100.0 * st.rays_traced / std::max<size_t>(1, 16 * t.packets.size()),
        static_cast<long long>(st.skipped_background),
        static_cast<long long>(st.skipped_facing_away),
        static_cast<long long>(st.skipped_outside_cone),
        static_cast<long long>(st.skipped_out_of_range));
  }
  t.chunk = static_cast<size_t>(t.rays.size() / std::max<size_t>(1, t.packet_row_begin.size() - 1));
  t.chunk = std::max<size_t>(16, t.chunk / 16 * 16);
  WarmUpTuner(t);
  return g_tp;
}

void Ftz() {
  _MM_SET_FLUSH_ZERO_MODE(_MM_FLUSH_ZERO_ON);
  _MM_SET_DENORMALS_ZERO_MODE(_MM_DENORMALS_ZERO_ON);
}

RTCIntersectContext Context(bool coherent) {
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  if (coherent) ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  return ctx;
}

template <ShadowTracing kTracing>
int64_t RunServiceWith(Throughput& t) {
  VisibilityInput in{&t.p.refs[0], &t.p.pre[0].normals, 0.0};
  in.surface = &*t.surface;
  LightUpdateStats stats;
  VisibilityOptions o;
  o.tracing = kTracing;
  auto v = ComputeVisibility(*t.p.bvh, in, t.light, o, &stats);
  benchmark::DoNotOptimize(v);
  return stats.rays_traced;
}
// The service's default: the way its tuner picks, each pass a trial (as a Scene's light edit).
int64_t RunService(Throughput& t) {
  const ShadowTracing way = t.tuner.Choose(static_cast<int64_t>(t.surface->points().size()));
  const auto t0 = std::chrono::steady_clock::now();
  const int64_t rays = way == ShadowTracing::kStream ? RunServiceWith<ShadowTracing::kStream>(t)
                                                     : RunServiceWith<ShadowTracing::kPackets16>(t);
  t.tuner.Record(way, rays,
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  return rays;
}
// The tuner's trials, run before any timing (a Scene's first passes).
void WarmUpTuner(Throughput& t) {
  for (int i = 0; i < 2 * TracingTuner::kTrials; ++i) RunService(t);
}

// Compacted rays, packets of N (4, 8, 16): copy ShadowRay -> RTCRayN, trace.
template <int N, typename RayN, void (*Occluded)(const int*, RTCScene, RTCIntersectContext*, RayN*),
          bool kCoherent = true>
int64_t RunBareN(Throughput& t) {
  const size_t n = t.rays.size(), chunk = t.chunk;
  std::vector<uint8_t> occ(n);
  tbb::parallel_for(size_t{0}, (n + chunk - 1) / chunk, [&](size_t c) {
    Ftz();
    RTCIntersectContext ctx = Context(kCoherent);
    alignas(64) RayN r;
    alignas(64) int valid[N];
    const size_t end = std::min(n, (c + 1) * chunk);
    for (size_t b = c * chunk; b < end; b += N) {
      for (int i = 0; i < N; ++i) {
        valid[i] = b + i < end ? -1 : 0;
        if (!valid[i]) continue;
        const ShadowRay& s = t.rays[b + i];
        r.org_x[i] = s.org[0], r.org_y[i] = s.org[1], r.org_z[i] = s.org[2];
        r.dir_x[i] = s.dir[0], r.dir_y[i] = s.dir[1], r.dir_z[i] = s.dir[2];
        r.tnear[i] = s.tnear, r.tfar[i] = s.tfar, r.time[i] = 0, r.mask[i] = 0xFFFFFFFFu;
        r.id[i] = 0, r.flags[i] = 0;
      }
      Occluded(valid, t.scene, &ctx, &r);
      for (size_t i = 0; i < N && b + i < end; ++i) occ[b + i] = r.tfar[i] < 0;
    }
  });
  benchmark::DoNotOptimize(occ.data());
  return static_cast<int64_t>(n);
}
int64_t RunBare16(Throughput& t) { return RunBareN<16, RTCRay16, rtcOccluded16>(t); }
int64_t RunBare16Incoherent(Throughput& t) {
  return RunBareN<16, RTCRay16, rtcOccluded16, false>(t);
}
int64_t RunBare8(Throughput& t) { return RunBareN<8, RTCRay8, rtcOccluded8>(t); }
int64_t RunBare4(Throughput& t) { return RunBareN<4, RTCRay4, rtcOccluded4>(t); }

// The service's task size for point-like passes (core/visibility.cpp, kPacketsPerTask): the bare
// packet loops split their work the same way, so that balance does not differ between them.
constexpr int64_t kServicePacketsPerTask = 32;

// Exactly the service's packets (same lanes, same ranges of packets per task): copy, trace.
// kCoherent = false is the service's own call (SceneBvh::Occluded16: incoherent flag); true is
// Embree's coherent packet traversal on the same packets.
template <bool kCoherent>
int64_t RunBarePackets(Throughput& t) {
  const int64_t n = static_cast<int64_t>(t.packets.size());
  std::vector<uint8_t> occ(16 * t.packets.size());
  std::atomic<int64_t> rays{0};
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, n, kServicePacketsPerTask),
                    [&](const tbb::blocked_range<int64_t>& r) {
                      Ftz();
                      alignas(64) RTCRay16 ray;
                      int64_t local = 0;
                      for (int64_t p = r.begin(); p < r.end(); ++p) {
                        const ShadowRayPacket& sp = t.packets[p];
                        std::memcpy(&ray, &sp.rays, sizeof(ray));
                        RTCIntersectContext ctx = Context(kCoherent);
                        rtcOccluded16(sp.valid, t.scene, &ctx, &ray);
                        for (int i = 0; i < 16; ++i) {
                          occ[16 * p + i] = sp.valid[i] && ray.tfar[i] < 0;
                          local += sp.valid[i] != 0;
                        }
                      }
                      rays += local;
                    });
  benchmark::DoNotOptimize(occ.data());
  return rays.load();
}

// Exactly the service's packets as one structure-of-arrays stream per task's range of packets
// (rtcOccludedNM, N = 16, incoherent flag): copied into a per-thread array of RTCRay16 whose
// invalid lanes get tfar = -inf (Embree's stream filter skips rays with tnear > tfar or
// tfar < 0), traced in place.
int64_t RunBarePacketStream(Throughput& t) {
  const int64_t n = static_cast<int64_t>(t.packets.size());
  std::vector<uint8_t> occ(16 * t.packets.size());
  std::atomic<int64_t> rays{0};
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, n, kServicePacketsPerTask),
                    [&](const tbb::blocked_range<int64_t>& r) {
                      Ftz();
                      thread_local std::vector<RTCRay16> buf;
                      int64_t local = 0;
                      const int64_t b = r.begin(), e = r.end();
                      buf.resize(static_cast<size_t>(e - b));
                      for (int64_t p = b; p < e; ++p) {
                        const ShadowRayPacket& sp = t.packets[p];
                        RTCRay16& ray = buf[p - b];
                        std::memcpy(&ray, &sp.rays, sizeof(ray));
                        for (int i = 0; i < 16; ++i)
                          if (!sp.valid[i]) ray.tfar[i] = -std::numeric_limits<float>::infinity();
                      }
                      RTCIntersectContext ctx = Context(false);
                      rtcOccludedNM(t.scene, &ctx, reinterpret_cast<RTCRayN*>(buf.data()), 16,
                                    static_cast<unsigned>(e - b), sizeof(RTCRay16));
                      for (int64_t p = b; p < e; ++p)
                        for (int i = 0; i < 16; ++i) {
                          const bool v = t.packets[p].valid[i] != 0;
                          occ[16 * p + i] = v && buf[p - b].tfar[i] < 0;
                          local += v;
                        }
                      rays += local;
                    });
  benchmark::DoNotOptimize(occ.data());
  return rays.load();
}

// Streams: rtcOccluded1M over the compacted rays (RTCRay array per chunk), coherent or not.
template <bool kCoherent>
int64_t RunStream(Throughput& t) {
  const size_t n = t.rays.size(), chunk = t.chunk;
  std::vector<uint8_t> occ(n);
  tbb::parallel_for(size_t{0}, (n + chunk - 1) / chunk, [&](size_t c) {
    Ftz();
    RTCIntersectContext ctx = Context(kCoherent);
    thread_local std::vector<RTCRay> buf;
    const size_t b = c * chunk, end = std::min(n, b + chunk);
    buf.resize(end - b);
    for (size_t i = b; i < end; ++i) {
      const ShadowRay& s = t.rays[i];
      RTCRay& r = buf[i - b];
      r.org_x = s.org[0], r.org_y = s.org[1], r.org_z = s.org[2], r.tnear = s.tnear;
      r.dir_x = s.dir[0], r.dir_y = s.dir[1], r.dir_z = s.dir[2], r.time = 0;
      r.tfar = s.tfar, r.mask = 0xFFFFFFFFu, r.id = 0, r.flags = 0;
    }
    rtcOccluded1M(t.scene, &ctx, buf.data(), static_cast<unsigned>(end - b), sizeof(RTCRay));
    for (size_t i = b; i < end; ++i) occ[i] = buf[i - b].tfar < 0;
  });
  benchmark::DoNotOptimize(occ.data());
  return static_cast<int64_t>(n);
}

// One rtcOccluded1 per ray over the compacted rays (SceneBvh::OccludedSingle, same scene).
int64_t RunSingle(Throughput& t) {
  const size_t n = t.rays.size(), chunk = t.chunk;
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
BENCHMARK(BM_Rays<RunBarePackets<false>>)
    ->Name("VisibilityPass/bare_rtcOccluded16_service_packets")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_Rays<RunBare16>)
    ->Name("VisibilityPass/bare_rtcOccluded16_compacted")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_Rays<RunSingle>)
    ->Name("VisibilityPass/one_ray_per_call")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

struct Method {
  const char* name;
  int64_t (*run)(Throughput&);
  std::vector<double> wall, cpu;  // Mrays/s
  int64_t faults = 0;             // minor page faults, all timed calls
};

std::vector<Method> Methods() {
  return {{"service pass (default tracing)", RunService, {}, {}},
          {"service pass, packets of 16", RunServiceWith<ShadowTracing::kPackets16>, {}, {}},
          {"service pass, rtcOccluded1M streams", RunServiceWith<ShadowTracing::kStream>, {}, {}},
          {"bare rtcOccluded16, service packets", RunBarePackets<false>, {}, {}},
          {"bare rtcOccluded16, compacted", RunBare16, {}, {}},
          {"bare rtcOccluded16 coherent, service packets", RunBarePackets<true>, {}, {}},
          {"bare rtcOccluded16 incoherent, compacted", RunBare16Incoherent, {}, {}},
          {"bare rtcOccluded8, compacted", RunBare8, {}, {}},
          {"bare rtcOccluded4, compacted", RunBare4, {}, {}},
          {"bare rtcOccludedNM(16) incoherent, service packets", RunBarePacketStream, {}, {}},
          {"bare rtcOccluded1M coherent", RunStream<true>, {}, {}},
          {"bare rtcOccluded1M incoherent", RunStream<false>, {}, {}},
          {"one rtcOccluded1 per ray", RunSingle, {}, {}}};
}

// --only NAME REPS: the first method whose name contains NAME, REPS times (for perf record).
void RunOnly(const char* name, int reps) {
  Throughput& t = *Tp();
  for (const Method& x : Methods()) {
    if (std::strstr(x.name, name) == nullptr) continue;
    const double t0 = NowMs(), c0 = CpuMs();
    int64_t rays = 0;
    for (int rep = 0; rep < reps; ++rep) rays += x.run(t);
    const double t1 = NowMs(), c1 = CpuMs();
    std::printf("%s: %d calls, %.2f Mrays/s wall, %.2f per CPU second\n", x.name, reps,
                rays / (t1 - t0) * 1e-3, rays / (c1 - c0) * 1e-3);
    return;
  }
  std::printf("no method matches \"%s\"\n", name);
}

void PrintRatios(int reps) {
  Throughput& t = *Tp();
  std::vector<Method> m = Methods();
  const double load0 = LoadAverage();
  for (auto& x : m) x.run(t);  // warm-up (page in buffers, TBB workers)
  // Interleaved, in a new random order each round (fixed seed): with a fixed cyclic order each
  // method always ran after the same one and inherited its state (the heap's top, freshly mapped
  // pages: the "page faults per call" stuck to one method per run).
  std::mt19937 order_rng(20261222);
  std::vector<size_t> order(m.size());
  std::iota(order.begin(), order.end(), size_t{0});
  for (int rep = 0; rep < reps; ++rep) {
    std::shuffle(order.begin(), order.end(), order_rng);
    for (size_t j : order) {
      Method& x = m[j];
      const double t0 = NowMs(), c0 = CpuMs();
      const int64_t f0 = MinorFaults();
      const int64_t rays = x.run(t);
      const double t1 = NowMs(), c1 = CpuMs();
      x.faults += MinorFaults() - f0;
      x.wall.push_back(rays / std::max(1e-9, t1 - t0) * 1e-3);
      x.cpu.push_back(rays / std::max(1e-9, c1 - c0) * 1e-3);
    }
  }
  auto med = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
  };
  auto mx = [](const std::vector<double>& v) { return *std::max_element(v.begin(), v.end()); };
  {
    // Where the service's time goes, on one thread (a one-thread TBB arena): the service's packet
    // pass against the bare loop over its own packets; the difference is generation,
    // classification, result writes and the pass's fixed costs.
    tbb::task_arena one(1);
    std::vector<double> svc1, bare1;
    for (int rep = 0; rep < 5; ++rep) {
      one.execute([&] {
        const double a = NowMs();
        RunServiceWith<ShadowTracing::kPackets16>(t);  // not a tuner's trial: one thread
        const double b = NowMs();
        RunBarePackets<false>(t);
        const double c = NowMs();
        svc1.push_back((b - a) * 1e6 / t.rays.size());
        bare1.push_back((c - b) * 1e6 / t.rays.size());
      });
    }
    std::printf(
        "one thread, ns per ray: service pass %.1f, bare loop over its packets %.1f -> set-up "
        "%.1f\n",
        med(svc1), med(bare1), med(svc1) - med(bare1));
  }
  std::printf(
      "\nthroughput (%s, 4 refs 1024^2, point light, %zu rays, BVH quality %s, %zu TBB "
      "threads, median/max of %d interleaved; Mrays/s per wall second | per CPU second), load "
      "average %.1f -> %.1f:\n",
      g_tp_scene.c_str(), t.rays.size(),
      g_quality == BvhQuality::kHigh  ? "high"
      : g_quality == BvhQuality::kLow ? "low"
                                      : "medium",
      static_cast<size_t>(tbb::this_task_arena::max_concurrency()), reps, load0, LoadAverage());
  for (const Method& x : m)
    std::printf("  %-38s %6.2f / %6.2f | %6.2f   (%.0f page faults per call)\n", x.name,
                med(x.wall), mx(x.wall), med(x.cpu), static_cast<double>(x.faults) / reps);
  std::printf(
      "  default tracing: the tuner prefers %s (passes timed: %d packets, %d streams; reviews "
      "included)\n",
      t.tuner.Preferred() == ShadowTracing::kStream ? "streams" : "packets",
      t.tuner.Timed(ShadowTracing::kPackets16), t.tuner.Timed(ShadowTracing::kStream));
  // The reference for the 0.90 target: the faster of the two bare 16-wide loops.
  const double svc = med(m[0].wall), svc_cpu = med(m[0].cpu);
  const double bare = std::max(med(m[3].wall), med(m[4].wall));
  const double bare_cpu = std::max(med(m[3].cpu), med(m[4].cpu));
  double best_bare = 0, best_bare_cpu = 0;
  for (size_t j = 3; j + 1 < m.size(); ++j) {
    best_bare = std::max(best_bare, med(m[j].wall));
    best_bare_cpu = std::max(best_bare_cpu, med(m[j].cpu));
  }
  const double single = med(m.back().wall), single_cpu = med(m.back().cpu);
  std::printf(
      "  service / bare16 (faster of the two) = %.3f wall, %.3f CPU; service / fastest bare loop "
      "= %.3f wall, %.3f CPU (target >= 0.90)\n",
      svc / bare, svc_cpu / bare_cpu, svc / best_bare, svc_cpu / best_bare_cpu);
  std::printf(
      "  service / one-ray-per-call = %.2f wall, %.2f CPU (target >= 2); fastest bare loop / "
      "one-ray-per-call = %.2f (the ceiling of that ratio on these rays)\n",
      svc / single, svc_cpu / single_cpu, best_bare / single);
  // The fastest bare loop is the largest of several noisy medians, which biases it upward (and
  // the ratio to it downward). Without that selection: the loop named in advance (Embree's
  // incoherent stream, the fastest in every run so far), as the median of the ratios within each
  // repetition (the two ran within one round).
  const auto named = std::find_if(m.begin(), m.end(), [](const Method& x) {
    return std::strcmp(x.name, "bare rtcOccluded1M incoherent") == 0;
  });
  if (named != m.end()) {
    std::vector<double> to_named, to_single;
    for (int rep = 0; rep < reps; ++rep) {
      to_named.push_back(m[0].wall[rep] / named->wall[rep]);
      to_single.push_back(m[0].wall[rep] / m.back().wall[rep]);
    }
    std::printf(
        "  per repetition, median: service / bare rtcOccluded1M incoherent = %.3f; service / "
        "one-ray-per-call = %.2f\n",
        med(to_named), med(to_single));
  }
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
  double abs_error = 0;  // sum over facing pixels of |V - V_true|
  // Point-like lights, shadow rays only (AddAcne): false shadows (truth lit, pass blocked) over
  // all facing pixels, edge band included, and those of them that are acne.
  int64_t false_shadow = 0;
  int64_t acne = 0;              // blocking hit within kAcneFootprints footprints of the origin
  int64_t acne_same_object = 0;  // blocking hit on the pixel's own true object (any distance)
  int64_t not_traced = 0;        // the pass's normal estimate faces away: no ray (not acne)
  int64_t no_hit = 0;            // re-traced ray (double set-up) hits nothing (float set-up did)
  bool acne_measured = false;
};

// A false shadow is acne when the ray is blocked within this many pixel footprints (z / f) of
// its (already offset) origin: that blocker is some mesh's approximation of the very surface the
// ray starts from, not a separate occluder (the meshes of all references agree within a fraction
// of a footprint; a real occluder that close would be a contact).
constexpr double kAcneFootprints = 2.0;

// Light-facing pixels by the TRUE normals of the synthetic render (the population scored).
cv::Mat1b FacingMask(const ReferenceImage& ref, const Light& light) {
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
  return facing;
}

void AddScore(const ReferenceImage& ref, const cv::Mat1f& vis, const cv::Mat1f& truth,
              const Light& light, Score* s) {
  const int H = ref.height(), W = ref.width();
  const cv::Mat1b facing = FacingMask(ref, light);
  const cv::Mat1b band = EdgeBand(truth, facing, 2);
  const float tol = light.kind == LightKind::kArea ? 0.25f : 0.5f;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      if (!facing(v, u)) continue;
      ++s->facing;
      const float e = std::abs(vis(v, u) - truth(v, u));
      s->abs_error += e;
      if (e > tol) (band(v, u) ? s->wrong_edge : s->wrong_else)++;
    }
}

// Acne among the false shadows of a point-like light: each light-facing pixel that the truth
// lights and the pass shadows is re-traced with SceneBvh::Intersect (the pass's own ray rule:
// SpawnShadowRay with the estimated normal, ShadowRayOffset with the pass's bounds) and its
// blocking hit classified by distance (kAcneFootprints) and by true object (the hit point
// projected into the camera of the reference whose mesh was hit, that pixel's object id).
void AddAcne(const ReferenceImage& ref, const cv::Mat3f& normals,
             const std::vector<ReferenceImage>& refs, const SceneBvh& bvh, double max_error,
             const cv::Mat1f& vis, const cv::Mat1f& truth, const Light& light, Score* s) {
  if (light.kind == LightKind::kArea) return;
  s->acne_measured = true;
  const VisibilityInput in{&ref, &normals, max_error};
  const cv::Mat1b facing = FacingMask(ref, light);
  std::vector<ShadowRay> rays;
  std::vector<double> footprints;
  std::vector<int> objects;
  for (int v = 0; v < ref.height(); ++v)
    for (int u = 0; u < ref.width(); ++u) {
      if (!facing(v, u) || !(truth(v, u) > 0.5f) || !(vis(v, u) < 0.5f)) continue;
      ++s->false_shadow;
      Eigen::Vector3d x, n;
      double fp;
      if (!PixelSurface(in, u, v, &x, &n, &fp)) continue;
      const LightSample ls = SampleLight(light, x, 0);
      if (!(n.dot(ls.wi) > 0)) {
        ++s->not_traced;
        continue;
      }
      const Eigen::Vector3d pl = x - bvh.origin();
      ShadowRay r;
      if (!SpawnShadowRay(pl, n, ls.wi, ls.distance,
                          ShadowRayOffset(pl, fp, max_error, g_footprint_factor), &r)) {
        ++s->no_hit;
        continue;
      }
      rays.push_back(r);
      footprints.push_back(fp);
      objects.push_back(ref.object_id.empty() ? -1 : ref.object_id(v, u));
    }
  std::vector<RayHit> hits(rays.size());
  bvh.Intersect(rays, hits);
  for (size_t k = 0; k < rays.size(); ++k) {
    const RayHit& h = hits[k];
    if (!h.hit) {
      ++s->no_hit;
      continue;
    }
    if (h.t < kAcneFootprints * footprints[k]) ++s->acne;
    const ShadowRay& r = rays[k];
    const Eigen::Vector3d hit_world =
        bvh.origin() + Eigen::Vector3d(r.org[0], r.org[1], r.org[2]) +
        static_cast<double>(h.t) * Eigen::Vector3d(r.dir[0], r.dir[1], r.dir[2]);
    if (h.mesh_id >= refs.size() || refs[h.mesh_id].object_id.empty()) continue;
    const ReferenceImage& hr = refs[h.mesh_id];
    const Eigen::Vector3d q = hr.camera.Project(hit_world);
    const int hu = static_cast<int>(std::lround(q.x())), hv = static_cast<int>(std::lround(q.y()));
    if (q.z() > 0 && hu >= 0 && hv >= 0 && hu < hr.width() && hv < hr.height() &&
        hr.object_id(hv, hu) == objects[k] && objects[k] >= 0)
      ++s->acne_same_object;
  }
}

// Timed passes per table row (after one untimed pass); the row's time is their median.
constexpr int kTableRepeats = 3;

// The median of kTableRepeats values of `one()` (a timed run's milliseconds), which the caller
// runs after one untimed run: a single cold pass was up to 1.4x slower than the next.
double MedianOfRepeats(const std::function<double()>& one) {
  std::vector<double> ms;
  for (int rep = 0; rep < kTableRepeats; ++rep) ms.push_back(one());
  std::sort(ms.begin(), ms.end());
  return ms[ms.size() / 2];
}

// Samples per pixel of the area lights' ground truth in every table row (point-like lights: 1).
constexpr int kAreaTruthSamples = 256;
int TruthSamples(const Light& light) {
  return light.kind == LightKind::kArea ? kAreaTruthSamples : 1;
}

// One line of docs/results/visibility.csv.
struct Row {
  std::string scene, light, method;
  int references = 0;
  double simplify = 0;
  int resolution = 0;
  Score s;
  double ms = 0;
  int64_t rays = 0;
  size_t triangles = 0;
  int samples = 1;            // light samples per pixel (area lights: strata)
  double error_target = 0;    // area lights: VisibilityBudget::error_target (0 = all strata)
  double scale = 1;           // MakeScene scale
  double error_estimate = 0;  // area lights: the pass's mean standard error
  int truth_samples = 1;      // samples per pixel of the truth it is scored against
};

const char* kCsvHeader =
    "scene,light,method,references,simplify,resolution,wrong_edge,wrong_elsewhere,time_ms,"
    "facing_pixels,rays,shadow_triangles,samples,error_target,scale,mean_abs_error,"
    "error_estimate,false_shadow,acne,acne_same_object,truth_samples\n";

void Emit(std::ofstream& csv, const Row& r) {
  const Score& s = r.s;
  const double f = s.facing > 0 ? 1.0 / s.facing : 0.0;
  csv << r.scene << ',' << r.light << ',' << r.method << ',' << r.references << ',' << r.simplify
      << ',' << r.resolution << ',' << s.wrong_edge * f << ',' << s.wrong_else * f << ',' << r.ms
      << ',' << s.facing << ',' << r.rays << ',' << r.triangles << ',' << r.samples << ','
      << r.error_target << ',' << r.scale << ',' << s.abs_error * f << ',' << r.error_estimate
      << ',';
  if (s.acne_measured)
    csv << s.false_shadow * f << ',' << s.acne * f << ',' << s.acne_same_object * f;
  else
    csv << ",,";
  csv << ',' << r.truth_samples << '\n';
  csv.flush();
  std::printf(
      "%-8s %-14s %-11s refs=%d simplify=%.1f res=%4d samples=%d target=%g scale=%g "
      "wrong_edge=%.4f wrong_elsewhere=%.4f mae=%.4f time=%.1f ms",
      r.scene.c_str(), r.light.c_str(), r.method.c_str(), r.references, r.simplify, r.resolution,
      r.samples, r.error_target, r.scale, s.wrong_edge * f, s.wrong_else * f, s.abs_error * f,
      r.ms);
  if (s.acne_measured)
    std::printf(
        " false_shadow=%.4f%% acne=%.4f%% same_object=%.4f%% (not traced %lld, no hit %lld)",
        100 * s.false_shadow * f, 100 * s.acne * f, 100 * s.acne_same_object * f,
        static_cast<long long>(s.not_traced), static_cast<long long>(s.no_hit));
  std::printf("\n");
}

std::string ShapeName(AreaShape s) {
  return s == AreaShape::kRectangle ? "rectangle" : s == AreaShape::kDisk ? "disk" : "sphere";
}

// Shadow rays against a prepared scene's full-resolution shadow BVH, all references.
Row RayRow(const Prepared& p, const std::vector<VisibilitySurface>& surfaces, const SceneBvh& bvh,
           double max_error, const Light& light, const std::vector<cv::Mat1f>& truth,
           const VisibilityOptions& options, std::vector<cv::Mat1f>* masks = nullptr) {
  Row row;
  row.method = "shadow_rays";
  row.truth_samples = TruthSamples(light);
  row.references = static_cast<int>(p.refs.size());
  row.samples = SampleCount(light);
  row.error_target = options.budget.error_target;
  row.scale = g_scale;
  row.triangles = bvh.num_triangles();
  double se = 0;
  for (size_t i = 0; i < p.refs.size(); ++i) {
    VisibilityInput in{&p.refs[i], &p.pre[i].normals, max_error};
    in.surface = &surfaces[i];
    // The untimed pass gives the mask and counts (the passes are deterministic).
    LightUpdateStats st;
    auto v = ComputeVisibility(bvh, in, light, options, &st);
    row.ms += MedianOfRepeats([&] {
      const double t0 = NowMs();
      auto again = ComputeVisibility(bvh, in, light, options);
      benchmark::DoNotOptimize(again);
      return NowMs() - t0;
    });
    row.rays += st.rays_traced;
    se += st.error_estimate;
    AddScore(p.refs[i], *v, truth[i], light, &row.s);
    AddAcne(p.refs[i], p.pre[i].normals, p.refs, bvh, max_error, *v, truth[i], light, &row.s);
    if (masks != nullptr) masks->push_back(*v);
  }
  row.error_estimate = se / std::max<size_t>(1, p.refs.size());
  return row;
}

std::vector<VisibilitySurface> Surfaces(const Prepared& p) {
  std::vector<VisibilitySurface> surfaces;
  for (size_t i = 0; i < p.refs.size(); ++i)
    surfaces.push_back(
        *VisibilitySurface::Build(VisibilityInput{&p.refs[i], &p.pre[i].normals, 0.0}, p.origin));
  return surfaces;
}

// Area lights: error against time. Light "area_<shape>": the bench's area light with that
// emitter shape (rectangle half-size = disk radius = sphere radius = 0.04 scene diagonals);
// truth: TrueVisibility with 256 jittered samples on the true geometry. Settings: 4, 16, 64
// strata (exact passes) and 64 strata with error targets 0.1, 0.05, 0.02, 0.01. Each adaptive
// row also prints its mean absolute difference to the exact 64-strata pass (the sampling error
// alone, which error_estimate estimates) beside the reported estimate.
void AreaRows(const std::vector<std::string>& scenes, int size, std::ofstream& csv) {
  for (const std::string& name : scenes) {
    Prepared p = Prepare(name, 4, size);
    const std::vector<VisibilitySurface> surfaces = Surfaces(p);
    const Light base = BenchLights(p.scene)[3];
    for (AreaShape shape : {AreaShape::kRectangle, AreaShape::kDisk, AreaShape::kSphere}) {
      Light light = base;
      light.shape = shape;
      light.radius = base.half_size.x();
      std::vector<cv::Mat1f> truth;
      for (const auto& r : p.refs)
        truth.push_back(p.truth->TrueVisibility(r, light, kAreaTruthSamples));
      struct Setting {
        int samples;
        double target;
      };
      std::vector<cv::Mat1f> exact;  // the 64-strata exact pass
      for (const Setting& set : {Setting{4, 0}, Setting{16, 0}, Setting{64, 0}, Setting{64, 0.1},
                                 Setting{64, 0.05}, Setting{64, 0.02}, Setting{64, 0.01}}) {
        Light l = light;
        l.samples = set.samples;
        VisibilityOptions o;
        o.budget.error_target = set.target;
        std::vector<cv::Mat1f> masks;
        Row row = RayRow(p, surfaces, *p.bvh, 0.0, l, truth, o, &masks);
        row.scene = name;
        row.light = "area_" + ShapeName(shape);
        Emit(csv, row);
        if (set.samples == 64 && set.target == 0) exact = masks;
        if (set.target > 0 && exact.size() == masks.size()) {
          Score vs_exact;
          for (size_t i = 0; i < masks.size(); ++i)
            AddScore(p.refs[i], masks[i], exact[i], l, &vs_exact);
          const double mae_exact = vs_exact.abs_error / std::max<int64_t>(1, vs_exact.facing);
          std::printf("  sampling error (vs exact 64) %.5f, estimate %.5f, ratio %.2f\n", mae_exact,
                      row.error_estimate, mae_exact > 0 ? row.error_estimate / mae_exact : 0.0);
        }
      }
    }
  }
}

// The table: (1) every scene x 1, 2, 4 references x light kind x {shadow rays at four
// simplification bounds, shadow map at five resolutions}, scale 1; (2) area lights of each shape,
// 4 references: the samples / error-target knob against a 256-sample truth; (3) the scale rows:
// 4 references, point-like lights, shadow rays, scene scaled by 1e-3 and 1e4 (acne).
void Table(int size) {
  if (std::system("mkdir -p docs/results") != 0)
    std::fprintf(stderr, "cannot create docs/results\n");
  std::ofstream csv("docs/results/visibility.csv");
  csv << kCsvHeader;
  const std::vector<std::string> scenes = {"teapot", "tabletop", "maze"};
  for (const std::string& name : scenes) {
    for (int count : {1, 2, 4}) {
      Prepared p = Prepare(name, count, size);
      // Shadow meshes per simplification bound (footprints, FootprintErrorBound; 0 = full), veil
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
                             FootprintErrorBound(p.refs[i], bound));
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
      const std::vector<VisibilitySurface> surfaces = Surfaces(p);
      std::vector<const ComponentMesh*> meshes;
      for (const auto& m : p.shadow) meshes.push_back(&m);
      for (const Light& light : BenchLights(p.scene)) {
        // Area lights against a 256-sample truth (as the area_<shape> rows): a 16-sample truth
        // on the pass's own 4 x 4 strata shared its discretisation error, which then cancelled.
        std::vector<cv::Mat1f> truth;
        for (const auto& r : p.refs)
          truth.push_back(p.truth->TrueVisibility(r, light, kAreaTruthSamples));
        for (const Variant& var : variants) {
          Row row = RayRow(p, surfaces, *var.bvh, var.max_error, light, truth, {});
          row.scene = name;
          row.light = LightKindName(light.kind);
          row.simplify = var.bound;
          row.triangles = var.triangles;
          Emit(csv, row);
        }
        for (int res : {256, 512, 1024, 2048, 4096}) {
          ShadowMapOptions o;
          o.resolution = res;
          auto map = ShadowMap::Build(meshes, light, o);  // untimed, as the rays' first pass
          const double build_ms =
              MedianOfRepeats([&] { return ShadowMap::Build(meshes, light, o)->build_ms(); });
          Row row;
          row.scene = name;
          row.light = LightKindName(light.kind);
          row.method = "shadow_map";
          row.truth_samples = TruthSamples(light);
          row.references = count;
          row.resolution = res;
          row.samples = 1;  // the map is looked up once per pixel (area: from the centre)
          row.scale = g_scale;
          row.triangles = variants[0].triangles;
          double lookup = 0;
          for (size_t i = 0; i < p.refs.size(); ++i) {
            VisibilityInput in{&p.refs[i], &p.pre[i].normals, 0.0};
            auto v = ShadowMapVisibility(*map, in, light);
            lookup += MedianOfRepeats([&] {
              const double t1 = NowMs();
              auto again = ShadowMapVisibility(*map, in, light);
              benchmark::DoNotOptimize(again);
              return NowMs() - t1;
            });
            AddScore(p.refs[i], *v, truth[i], light, &row.s);
          }
          row.ms = build_ms + lookup;
          Emit(csv, row);
        }
      }
    }
  }
  AreaRows(scenes, size, csv);
  // (3) Scale rows (acne at 1e-3 and 1e4; the scale-1 rows are above).
  const double scale0 = g_scale;
  for (double scale : {1e-3, 1e4}) {
    g_scale = scale * scale0;
    for (const std::string& name : scenes) {
      Prepared p = Prepare(name, 4, size);
      const std::vector<VisibilitySurface> surfaces = Surfaces(p);
      for (const Light& light : BenchLights(p.scene)) {
        if (light.kind == LightKind::kArea) continue;
        std::vector<cv::Mat1f> truth;
        for (const auto& r : p.refs)
          truth.push_back(p.truth->TrueVisibility(r, light, kAreaTruthSamples));
        Row row = RayRow(p, surfaces, *p.bvh, 0.0, light, truth, {});
        row.scene = name;
        row.light = LightKindName(light.kind);
        Emit(csv, row);
      }
    }
  }
  g_scale = scale0;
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
    const cv::Mat1f vis = *ComputeVisibility(*p.bvh, in, light, FactorOptions());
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
        if (!SpawnShadowRay(pl, n, ls.wi, ls.distance,
                            ShadowRayOffset(pl, fp, 0.0, g_footprint_factor), &r))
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

// ---- Acne diagnosis: what the acne pixels (AddAcne's rule) have in common -----------------------
void DiagnoseAcne(const std::string& name, int count, int size, int light_index) {
  Prepared p = Prepare(name, count, size);
  const Light light = BenchLights(p.scene)[light_index];
  std::vector<double> t_fp, cos_est, cos_true, normal_err, edge_fp;
  int64_t own = 0, other = 0, total = 0, false_lit = 0;
  Score score;
  for (size_t i = 0; i < p.refs.size(); ++i) {
    const ReferenceImage& ref = p.refs[i];
    VisibilityInput in{&ref, &p.pre[i].normals, 0.0};
    const cv::Mat1f vis = *ComputeVisibility(*p.bvh, in, light, FactorOptions());
    const cv::Mat1f truth = p.truth->TrueVisibility(ref, light, 16);
    const cv::Mat1b facing = FacingMask(ref, light);
    AddScore(ref, vis, truth, light, &score);
    for (int v = 0; v < ref.height(); ++v)
      for (int u = 0; u < ref.width(); ++u) {
        if (facing(v, u) && truth(v, u) < 0.5f && vis(v, u) > 0.5f) ++false_lit;
        if (!facing(v, u) || !(truth(v, u) > 0.5f) || !(vis(v, u) < 0.5f)) continue;
        Eigen::Vector3d x, n;
        double fp;
        if (!PixelSurface(in, u, v, &x, &n, &fp)) continue;
        const LightSample ls = SampleLight(light, x, 0);
        if (!(n.dot(ls.wi) > 0)) continue;
        const Eigen::Vector3d pl = x - p.bvh->origin();
        ShadowRay r;
        if (!SpawnShadowRay(pl, n, ls.wi, ls.distance,
                            ShadowRayOffset(pl, fp, 0.0, g_footprint_factor), &r))
          continue;
        const RayHit h =
            p.bvh->Intersect(Eigen::Vector3f(r.org[0], r.org[1], r.org[2]),
                             Eigen::Vector3f(r.dir[0], r.dir[1], r.dir[2]), r.tnear, r.tfar);
        if (!h.hit || !(h.t < kAcneFootprints * fp)) continue;
        ++total;
        (h.mesh_id == i ? own : other)++;
        t_fp.push_back(h.t / fp);
        const cv::Vec3f tn = ref.normals(v, u);
        const Eigen::Vector3d nt(tn[0], tn[1], tn[2]);
        cos_est.push_back(n.dot(ls.wi));
        cos_true.push_back(nt.dot(ls.wi));
        normal_err.push_back(std::acos(std::clamp(n.dot(nt), -1.0, 1.0)) * 180 / std::numbers::pi);
        const ComponentMesh& m = p.shadow[h.mesh_id];
        const Triangle& tri = m.triangles[h.triangle_id];
        double longest = 0;
        for (int k = 0; k < 3; ++k)
          longest = std::max(
              longest,
              (m.vertices[tri.v[k]] - m.vertices[tri.v[(k + 1) % 3]]).cast<double>().norm());
        edge_fp.push_back(longest / fp);
      }
  }
  auto q = [](std::vector<double> v, double f) {
    if (v.empty()) return 0.0;
    std::sort(v.begin(), v.end());
    return v[static_cast<size_t>(f * (v.size() - 1))];
  };
  const double f = 100.0 / std::max<int64_t>(1, score.facing);
  std::printf(
      "%s %s refs=%d size=%d factor=%g angle=%g: %lld acne pixels (%.4f%%; own mesh %lld, other "
      "%lld); wrong edge %.3f%%, elsewhere %.3f%%, false lit %.3f%% (all facing pixels)\n",
      name.c_str(), LightKindName(light.kind).c_str(), count, size, g_footprint_factor,
      g_min_view_angle, static_cast<long long>(total), total * f, static_cast<long long>(own),
      static_cast<long long>(other), score.wrong_edge * f, score.wrong_else * f, false_lit * f);
  auto line = [&](const char* what, const std::vector<double>& v) {
    std::printf("  %-28s p10 %.3f p50 %.3f p90 %.3f\n", what, q(v, 0.1), q(v, 0.5), q(v, 0.9));
  };
  line("hit t / footprint", t_fp);
  line("cos(light, estimated normal)", cos_est);
  line("cos(light, true normal)", cos_true);
  line("normal error (deg)", normal_err);
  line("hit triangle edge / fp", edge_fp);
}

}  // namespace
}  // namespace relight

int main(int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--table") == 0) {
      relight::Table(i + 1 < argc ? std::atoi(argv[i + 1]) : 256);
      return 0;
    }
    if (std::strcmp(argv[i], "--area") == 0) {
      // Area rows only, to a CSV of their own (same columns as --table).
      const int size = i + 1 < argc ? std::atoi(argv[i + 1]) : 256;
      const char* path = i + 2 < argc ? argv[i + 2] : "visibility_area.csv";
      std::ofstream csv(path);
      csv << relight::kCsvHeader;
      relight::AreaRows({"teapot", "tabletop", "maze"}, size, csv);
      return 0;
    }
    if (std::strcmp(argv[i], "--scale") == 0 && i + 1 < argc) {
      relight::g_scale = std::atof(argv[++i]);
      continue;
    }
    if (std::strcmp(argv[i], "--factor") == 0 && i + 1 < argc) {
      relight::g_footprint_factor = std::atof(argv[++i]);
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
    if (std::strcmp(argv[i], "--acne") == 0 && i + 4 < argc) {
      relight::DiagnoseAcne(argv[i + 1], std::atoi(argv[i + 2]), std::atoi(argv[i + 3]),
                            std::atoi(argv[i + 4]));
      return 0;
    }
    if (std::strcmp(argv[i], "--move") == 0) {
      relight::LightMove();
      return 0;
    }
    if (std::strcmp(argv[i], "--quality") == 0 && i + 1 < argc) {
      const std::string q = argv[++i];
      relight::g_quality = q == "high"  ? relight::BvhQuality::kHigh
                           : q == "low" ? relight::BvhQuality::kLow
                                        : relight::BvhQuality::kMedium;
      continue;
    }
    if (std::strcmp(argv[i], "--scene") == 0 && i + 1 < argc) {
      relight::g_tp_scene = argv[++i];
      continue;
    }
    if (std::strcmp(argv[i], "--only") == 0 && i + 2 < argc) {
      relight::RunOnly(argv[i + 1], std::max(1, std::atoi(argv[i + 2])));
      return 0;
    }
    if (std::strcmp(argv[i], "--ratios") == 0) {
      relight::PrintRatios(i + 1 < argc ? std::max(1, std::atoi(argv[i + 1])) : 9);
      return 0;
    }
  }
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  relight::PrintRatios(9);
  return 0;
}
