// Load benchmark of relightd on loopback (issue 6 targets), table mode: starts relightd as a real
// process on port 0 (--demo: the teapot with 4 references of --size^2) and measures
//   (a) light edit -> first updated frame at a viewer (StreamViews, JPEG), p50 over --edits edits,
//       against the in-process time of the same visibility update plus one frame
//       (relight::Scene::SetLight + Render + EncodeImage) on the same references, interleaved in
//       the same run; the ratio's target is <= 1.3;
//   (b) one viewer streaming JPEG with pipelined camera moves (--depth in flight): frames/s
//       (target >= 60), next to the in-process Render + EncodeImage time that bounds it (the
//       server renders one frame per viewer at a time, and overlaps its encode with the next
//       render, so the stream may beat the serial in-process bound);
//   (c) --viewers viewers on one scene for --seconds, each moving its camera, while another client
//       edits a light: failed calls (target 0).
// Every time is wall-clock milliseconds on this machine; the load average is printed because the
// machines are shared. Writes a CSV (--csv, default docs/results/service.csv).
//
//   service_bench [--size=512] [--edits=30] [--seconds=3] [--viewers=16] [--threads=2]
//                 [--depth=4] [--csv=PATH]
#include <tbb/global_control.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iostream>

#include "core/image_io.h"
#include "core/scene.h"
#include "tests/integration/relightd_process.h"

namespace relight::bench {
namespace {

namespace v1 = relight::v1;
using Clock = std::chrono::steady_clock;
using relight::testing::Ctx;
using relight::testing::Relightd;

double MsSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

// Nearest-rank percentile of `v` (p in [0, 100]); 0 for an empty sample.
double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t rank = static_cast<size_t>(std::ceil(p / 100.0 * static_cast<double>(v.size())));
  return v[std::min(v.size() - 1, rank == 0 ? 0 : rank - 1)];
}

double LoadAverage() {
  double load = 0;
  std::ifstream f("/proc/loadavg");
  f >> load;
  return load;
}

struct Flags {
  int size = 512;
  int edits = 30;
  double seconds = 3;
  int viewers = 16;
  int threads = 2;
  int depth = 4;
  std::string csv = "docs/results/service.csv";
};

Flags ParseFlags(int argc, char** argv) {
  Flags f;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](const char* name) -> const char* {
      const std::string prefix = std::string("--") + name + "=";
      return a.rfind(prefix, 0) == 0 ? argv[i] + prefix.size() : nullptr;
    };
    if (const char* v = value("size"))
      f.size = std::atoi(v);
    else if (const char* v = value("edits"))
      f.edits = std::atoi(v);
    else if (const char* v = value("seconds"))
      f.seconds = std::atof(v);
    else if (const char* v = value("viewers"))
      f.viewers = std::atoi(v);
    else if (const char* v = value("threads"))
      f.threads = std::atoi(v);
    else if (const char* v = value("depth"))
      f.depth = std::atoi(v);
    else if (const char* v = value("csv"))
      f.csv = v;
    else {
      std::cerr << "service_bench: unknown flag " << a << "\n";
      std::exit(2);
    }
  }
  f.size = std::max(f.size, 16);
  f.edits = std::max(f.edits, 1);
  f.viewers = std::max(f.viewers, 1);
  f.depth = std::max(f.depth, 1);
  return f;
}

using ViewStream = grpc::ClientReaderWriter<v1::ViewRequest, v1::ViewResponse>;

// Reads until a whole frame (all chunks) arrives; light changes are counted, not returned.
bool ReadFrame(ViewStream& stream, v1::Frame* frame, int* light_changes = nullptr) {
  v1::ViewResponse r;
  std::string data;
  while (stream.Read(&r)) {
    if (r.has_light_change()) {
      if (light_changes) ++*light_changes;
      continue;
    }
    if (!r.has_frame()) continue;
    if (r.frame().chunk_index() == 0) {
      *frame = r.frame();
      data.clear();
    }
    data += r.frame().data();
    if (r.frame().chunk_index() + 1 >= r.frame().chunk_count()) {
      frame->set_data(std::move(data));
      return true;
    }
  }
  return false;
}

v1::ViewRequest FirstRequest(const v1::Camera& camera) {
  v1::ViewRequest req;
  req.set_scene("scenes/teapot");
  req.set_sequence(1);
  *req.mutable_camera() = camera;
  req.mutable_settings()->set_encoding(v1::ENCODING_JPEG);
  req.mutable_settings()->set_refine_delay_ms(-1);  // fast frames only: no refined frame
  return req;
}

// The camera moved sideways by `dx` scene units (world_to_camera's t_x: a pure translation).
v1::Camera Shifted(v1::Camera camera, double dx) {
  if (camera.world_to_camera_size() == 16)
    camera.set_world_to_camera(3, camera.world_to_camera(3) + dx);
  return camera;
}

// The light moved by `dx` along world x (point, spot: position; area: centre).
v1::Light MovedLight(v1::Light light, double dx) {
  if (light.has_point()) {
    auto* p = light.mutable_point()->mutable_position();
    p->set_x(p->x() + dx);
  } else if (light.has_spot()) {
    auto* p = light.mutable_spot()->mutable_position();
    p->set_x(p->x() + dx);
  } else if (light.has_area()) {
    auto* p = light.mutable_area()->mutable_center();
    p->set_x(p->x() + dx);
  }
  return light;
}

struct Row {
  std::string metric;
  double value;
  std::string unit;
  std::string target;
  std::string note;
};

// (b): one StreamViews call, `flags.depth` camera moves kept in flight, for flags.seconds.
struct OneViewer {
  double fps = 0, latency_p50 = 0, server_render_p50 = 0;
  int64_t frames = 0;
  int failed = 0;
};

OneViewer StreamOneViewer(v1::Relight::Stub& stub, const v1::Camera& view_camera, v1::Splat splat,
                          const Flags& flags) {
  OneViewer out;
  auto ctx = Ctx(600);
  auto stream = stub.StreamViews(ctx.get());
  v1::Frame frame;
  v1::ViewRequest first = FirstRequest(view_camera);
  first.mutable_settings()->set_splat(splat);
  // The product's default: refinement on (it never fires here: the camera never rests), so an
  // unspecified splat gives point splats in motion.
  first.mutable_settings()->clear_refine_delay_ms();
  if (!stream->Write(first) || !ReadFrame(*stream, &frame)) ++out.failed;
  std::atomic<int64_t> answered{1};
  std::atomic<bool> stop{false};
  // Writer: keeps `depth` camera moves ahead of the newest answered one.
  std::thread writer([&] {
    int64_t seq = 1;
    while (!stop.load()) {
      if (seq - answered.load() >= flags.depth) {
        std::this_thread::sleep_for(std::chrono::microseconds(200));
        continue;
      }
      ++seq;
      v1::ViewRequest move;
      move.set_sequence(seq);
      *move.mutable_camera() = Shifted(view_camera, 0.002 * static_cast<double>(seq % 50));
      if (!stream->Write(move)) break;
    }
  });
  std::vector<double> latencies, server_render;
  const Clock::time_point t0 = Clock::now();
  while (MsSince(t0) < flags.seconds * 1000 && ReadFrame(*stream, &frame)) {
    answered.store(frame.camera_sequence());
    ++out.frames;
    latencies.push_back(frame.timings().latency_ms());
    server_render.push_back(frame.timings().render_ms() + frame.timings().encode_ms());
  }
  const double elapsed = MsSince(t0);
  stop.store(true);
  writer.join();
  stream->WritesDone();
  v1::ViewResponse r;
  while (stream->Read(&r)) {
  }
  if (!stream->Finish().ok()) ++out.failed;
  out.fps = elapsed > 0 ? 1000.0 * static_cast<double>(out.frames) / elapsed : 0;
  out.latency_p50 = Percentile(latencies, 50);
  out.server_render_p50 = Percentile(server_render, 50);
  return out;
}

int Run(const Flags& flags) {
  std::vector<Row> rows;
  const double load_before = LoadAverage();
  const Clock::time_point t_start = Clock::now();
  auto server = Relightd::Start({"--demo", "--demo-size=" + std::to_string(flags.size),
                                 "--threads=" + std::to_string(flags.threads)});
  if (!server) {
    std::cerr << "service_bench: relightd did not start (" << RELIGHTD_PATH << ")\n";
    return 1;
  }
  std::cout << "relightd --demo --demo-size=" << flags.size << " ready in " << MsSince(t_start)
            << " ms on " << server->address() << "\n";
  auto stub = server->Stub();
  v1::ListReferencesRequest lr;
  lr.set_parent("scenes/teapot");
  v1::ListReferencesResponse refs;
  v1::ListLightsRequest ll;
  ll.set_parent("scenes/teapot");
  v1::ListLightsResponse lights;
  if (!stub->ListReferences(Ctx().get(), lr, &refs).ok() || refs.references_size() == 0 ||
      !stub->ListLights(Ctx().get(), ll, &lights).ok() || lights.lights_size() == 0) {
    std::cerr << "service_bench: the demo scene has no references or lights\n";
    return 1;
  }
  const v1::Camera view_camera = refs.references(0).camera();
  const v1::Light key = lights.lights(0);
  const std::string key_id = key.name().substr(key.name().rfind('/') + 1);

  // The same scene in-process: the demo's references (core/synth ground truth, deterministic),
  // materials and lights, with the server's thread count.
  StatusOr<SynthScene> synth = MakeScene("teapot");
  StatusOr<GroundTruth> truth =
      synth.ok() ? GroundTruth::Create(*synth) : StatusOr<GroundTruth>(synth.status());
  if (!truth.ok()) {
    std::cerr << "service_bench: " << truth.status() << "\n";
    return 1;
  }
  SceneOptions options;
  options.materials = synth->materials;
  tbb::global_control parallelism(tbb::global_control::max_allowed_parallelism,
                                  std::max(1, flags.threads));
  Scene local(options);
  const std::vector<Camera> cams =
      ReferenceCameras(*synth, refs.references_size(), flags.size, flags.size);
  for (size_t i = 0; i < cams.size(); ++i) {
    ReferenceImage ref = truth->RenderReference(cams[i]);
    ref.name = "scenes/teapot/references/ref" + std::to_string(i);
    if (Status s = local.AddReference("ref" + std::to_string(i), std::move(ref)); !s.ok()) {
      std::cerr << "service_bench: in-process reference: " << s << "\n";
      return 1;
    }
  }
  for (const v1::Light& l : lights.lights()) {
    StatusOr<Light> core_light = server::LightFromProto(l, "light");
    if (!core_light.ok()) {
      std::cerr << "service_bench: " << core_light.status() << "\n";
      return 1;
    }
    (void)local.SetLight(l.name().substr(l.name().rfind('/') + 1), *core_light);
  }
  StatusOr<Camera> local_camera = server::CameraFromProto(view_camera, "camera", 0);
  if (!local_camera.ok()) {
    std::cerr << "service_bench: " << local_camera.status() << "\n";
    return 1;
  }

  // ---- (a) light edit -> first updated frame ----------------------------------------------
  std::vector<double> remote_ms, local_ms, trace_ms_local, set_ms_local;
  int failed_a = 0;
  {
    auto ctx = Ctx(600);
    auto stream = stub->StreamViews(ctx.get());
    v1::Frame frame;
    if (!stream->Write(FirstRequest(view_camera)) || !ReadFrame(*stream, &frame)) {
      std::cerr << "service_bench: no first frame\n";
      return 1;
    }
    const int warmup = 2;
    for (int i = 0; i < flags.edits + warmup; ++i) {
      // Alternate between two positions either side of the original: every edit retraces.
      const v1::Light moved = MovedLight(key, i % 2 == 0 ? -0.6 : 0.6);
      StatusOr<Light> core_moved = server::LightFromProto(moved, "light");
      if (!core_moved.ok()) return 1;

      Clock::time_point t0 = Clock::now();
      StatusOr<LightUpdateStats> st = local.SetLight(key_id, *core_moved);
      const double set_elapsed = MsSince(t0);
      StatusOr<Frame> f = local.Render(*local_camera, RenderOptions{});
      StatusOr<std::string> jpeg =
          f.ok() ? EncodeImage(f->rgb, ImageEncoding::kJpeg, 0, 90) : f.status();
      const double local_elapsed = MsSince(t0);
      if (!st.ok() || !jpeg.ok()) {
        std::cerr << "service_bench: in-process update failed\n";
        return 1;
      }

      v1::ViewRequest edit;
      auto* update = edit.add_light_edits()->mutable_update();
      *update->mutable_light() = moved;
      int changes = 0;
      t0 = Clock::now();
      const bool ok = stream->Write(edit) && ReadFrame(*stream, &frame, &changes);
      const double remote_elapsed = MsSince(t0);
      if (!ok) {
        ++failed_a;
        break;
      }
      if (i < warmup) continue;
      local_ms.push_back(local_elapsed);
      remote_ms.push_back(remote_elapsed);
      trace_ms_local.push_back(st->milliseconds);
      set_ms_local.push_back(set_elapsed);
    }
    stream->WritesDone();
    v1::ViewResponse r;
    while (stream->Read(&r)) {
    }
    if (!stream->Finish().ok()) ++failed_a;
  }
  const double remote_p50 = Percentile(remote_ms, 50), local_p50 = Percentile(local_ms, 50);
  const double ratio = local_p50 > 0 ? remote_p50 / local_p50 : 0;  // 0: nothing measured
  std::cout << "(a) light edit -> first updated frame, " << flags.size << "^2 JPEG, "
            << remote_ms.size() << " edits: relightd p50 " << remote_p50 << " ms (p90 "
            << Percentile(remote_ms, 90) << "), in-process SetLight+Render+Encode p50 " << local_p50
            << " ms (SetLight p50 " << Percentile(set_ms_local, 50) << " ms, of which trace "
            << Percentile(trace_ms_local, 50) << " ms), ratio " << ratio << " (target <= 1.3)\n";
  rows.push_back({"edit_to_frame_p50", remote_p50, "ms", "", "relightd StreamViews"});
  rows.push_back({"edit_to_frame_p90", Percentile(remote_ms, 90), "ms", "", "relightd"});
  rows.push_back({"inprocess_edit_frame_p50", local_p50, "ms", "",
                  "Scene::SetLight+Render+EncodeImage(JPEG 90)"});
  rows.push_back(
      {"inprocess_setlight_p50", Percentile(set_ms_local, 50), "ms", "", "Scene::SetLight alone"});
  rows.push_back({"inprocess_trace_p50", Percentile(trace_ms_local, 50), "ms", "",
                  "LightUpdateStats.milliseconds"});
  rows.push_back({"edit_ratio", ratio, "x", "<=1.3", "relightd p50 / in-process p50"});

  // In-process Render + EncodeImage alone: what bounds one viewer's frame rate.
  std::vector<double> render_ms;
  for (int i = 0; i < 15; ++i) {
    StatusOr<Camera> c =
        server::CameraFromProto(Shifted(view_camera, 0.002 * (i % 7)), "camera", 0);
    const Clock::time_point t0 = Clock::now();
    StatusOr<Frame> f = local.Render(*c, RenderOptions{});
    StatusOr<std::string> jpeg =
        f.ok() ? EncodeImage(f->rgb, ImageEncoding::kJpeg, 0, 90) : f.status();
    if (!jpeg.ok()) return 1;
    if (i >= 3) render_ms.push_back(MsSince(t0));
  }
  const double render_p50 = Percentile(render_ms, 50);
  const double bound_fps = render_p50 > 0 ? 1000.0 / render_p50 : 0;

  // ---- (b) one viewer, pipelined camera moves: quads asked for, then the default (points) -----
  const OneViewer quads = StreamOneViewer(*stub, view_camera, v1::SPLAT_QUADS, flags);
  const OneViewer points = StreamOneViewer(*stub, view_camera, v1::SPLAT_UNSPECIFIED, flags);
  const int failed_b = quads.failed + points.failed;
  for (const auto& [name, r] :
       {std::pair{"QUADS", quads}, std::pair{"unspecified (points in motion)", points}})
    std::cout << "(b) one viewer, " << flags.size << "^2 JPEG, splat " << name << ", "
              << flags.depth << " camera moves in flight: " << r.fps << " frames/s (" << r.frames
              << " frames; target >= 60); server render+encode p50 " << r.server_render_p50
              << " ms, latency p50 " << r.latency_p50 << " ms\n";
  std::cout << "    in-process Render+Encode p50 (quads) " << render_p50 << " ms = " << bound_fps
            << " frames/s bound\n";
  rows.push_back({"one_viewer_fps_quads", quads.fps, "frames/s", ">=60",
                  "pipelined camera moves, RenderSettings.splat = QUADS"});
  rows.push_back({"one_viewer_server_render_encode_p50", quads.server_render_p50, "ms", "",
                  "FrameTimings render_ms+encode_ms"});
  rows.push_back(
      {"one_viewer_latency_p50", quads.latency_p50, "ms", "", "FrameTimings.latency_ms"});
  rows.push_back({"one_viewer_fps", points.fps, "frames/s", ">=60",
                  "pipelined camera moves, default settings (point splats in motion)"});
  rows.push_back({"one_viewer_server_render_encode_p50_points", points.server_render_p50, "ms", "",
                  "FrameTimings render_ms+encode_ms, POINTS"});
  rows.push_back({"inprocess_render_encode_p50", render_p50, "ms", "", "Render+EncodeImage"});
  rows.push_back(
      {"inprocess_fps_bound", bound_fps, "frames/s", "",
       "1000 / serial in-process Render+Encode (the server overlaps encode N with render N+1)"});

  // ---- (c) many viewers on one scene -----------------------------------------------------
  std::atomic<int> failed_c{0};
  std::atomic<int64_t> frames_c{0};
  std::atomic<int> starved{0};  // viewers that never got a frame
  {
    std::atomic<bool> stop{false};
    std::vector<std::thread> threads;
    for (int v = 0; v < flags.viewers; ++v) {
      threads.emplace_back([&, v] {
        auto vstub = server->Stub();
        auto ctx = Ctx(600);
        auto stream = vstub->StreamViews(ctx.get());
        const v1::Camera base = refs.references(v % refs.references_size()).camera();
        std::atomic<int64_t> answered{1};
        const bool write_ok = stream->Write(FirstRequest(base));
        // The writer owns the stream's writes and half-closes when told to stop; the server
        // then ends the stream with OK, which ends the reads below.
        std::thread writer([&] {
          int64_t seq = 1;
          while (write_ok && !stop.load()) {
            if (seq - answered.load() >= 2) {
              std::this_thread::sleep_for(std::chrono::milliseconds(1));
              continue;
            }
            ++seq;
            v1::ViewRequest move;
            move.set_sequence(seq);
            *move.mutable_camera() = Shifted(base, 0.003 * static_cast<double>(seq % 40));
            if (!stream->Write(move)) break;
          }
          stream->WritesDone();
        });
        v1::Frame frame;
        int64_t got = 0;
        while (ReadFrame(*stream, &frame)) {
          answered.store(frame.camera_sequence());
          ++got;
        }
        writer.join();
        grpc::Status s = stream->Finish();
        if (!write_ok || !s.ok()) {
          ++failed_c;
          std::cerr << "viewer " << v << ": " << s.error_code() << " " << s.error_message() << "\n";
        }
        if (got == 0) ++starved;
        frames_c += got;
      });
    }
    // Another client edits the key light while they stream.
    std::thread editor([&] {
      auto estub = server->Stub();
      for (int i = 0; !stop.load(); ++i) {
        v1::UpdateLightRequest up;
        *up.mutable_light() = MovedLight(key, i % 2 == 0 ? -0.3 : 0.3);
        v1::LightChange change;
        if (!estub->UpdateLight(Ctx().get(), up, &change).ok()) ++failed_c;
        std::this_thread::sleep_for(std::chrono::milliseconds(250));
      }
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(static_cast<int>(flags.seconds * 1000)));
    stop.store(true);
    editor.join();
    for (auto& t : threads) t.join();
  }
  v1::ServerStats stats;
  (void)stub->GetServerStats(Ctx().get(), {}, &stats);
  std::cout << "(c) " << flags.viewers << " viewers for " << flags.seconds
            << " s: " << failed_c.load() << " failed calls (target 0), " << frames_c.load()
            << " frames received, " << starved.load()
            << " viewers without a frame; server: " << stats.frames_sent() << " frames sent, "
            << stats.frames_dropped() << " dropped (newest wins)\n";
  rows.push_back({"viewers", static_cast<double>(flags.viewers), "streams", "", ""});
  rows.push_back({"many_viewers_failed_calls", static_cast<double>(failed_c.load()), "calls", "0",
                  "StreamViews + UpdateLight"});
  rows.push_back({"many_viewers_frames", static_cast<double>(frames_c.load()), "frames", "",
                  "all viewers, " + std::to_string(flags.seconds) + " s"});
  rows.push_back(
      {"many_viewers_without_frame", static_cast<double>(starved.load()), "viewers", "0", ""});
  rows.push_back({"failed_calls_a_b", static_cast<double>(failed_a + failed_b), "calls", "0", ""});
  const double load_after = LoadAverage();
  rows.push_back({"load_average", (load_before + load_after) / 2, "", "",
                  "1-min load average, mean of start and end; " +
                      std::to_string(std::thread::hardware_concurrency()) + " CPUs"});
  std::cout << "load average " << load_before << " -> " << load_after << " on "
            << std::thread::hardware_concurrency() << " CPUs\n";

  if (!flags.csv.empty()) {
    std::ofstream csv(flags.csv);
    csv << "metric,value,unit,target,size,threads,note\n";
    for (const Row& r : rows)
      csv << r.metric << "," << r.value << "," << r.unit << "," << r.target << "," << flags.size
          << "," << flags.threads << ",\"" << r.note << "\"\n";
    if (!csv) std::cerr << "service_bench: cannot write " << flags.csv << "\n";
  }
  return failed_a + failed_b + failed_c.load() == 0 ? 0 : 3;
}

}  // namespace
}  // namespace relight::bench

int main(int argc, char** argv) {
  return relight::bench::Run(relight::bench::ParseFlags(argc, argv));
}
