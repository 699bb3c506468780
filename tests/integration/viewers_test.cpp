// Many viewers per scene: one light edit re-renders every viewer; a viewer that disconnects frees
// its resources (ServerStats.active_viewers and the "viewer N closed" log line).
#include <atomic>
#include <future>
#include <thread>

#include "tests/integration/relightd_process.h"

namespace relight::testing {
namespace {

struct Viewer {
  std::unique_ptr<grpc::ClientContext> ctx;
  std::unique_ptr<grpc::ClientReaderWriter<v1::ViewRequest, v1::ViewResponse>> stream;

  // Reads until a complete frame (single chunk here) arrives.
  bool NextFrame(v1::Frame* out) {
    v1::ViewResponse r;
    while (stream->Read(&r))
      if (r.has_frame()) {
        *out = r.frame();
        return true;
      }
    return false;
  }
};

struct Watcher {
  std::unique_ptr<grpc::ClientContext> ctx;
  std::unique_ptr<grpc::ClientReader<v1::SceneEvent>> stream;
  bool subscribed = false;  // the server counts it (WatchScene has no handshake)
};

// WatchScene on "scenes/{scene}", waiting until the server counts the watcher (the only one).
Watcher OpenWatcher(v1::Relight::Stub& stub, const std::string& scene) {
  Watcher w;
  w.ctx = Ctx(60);
  v1::WatchSceneRequest req;
  req.set_name("scenes/" + scene);
  w.stream = stub.WatchScene(w.ctx.get(), req);
  w.subscribed =
      WaitForStats(stub, [](const v1::ServerStats& st) { return st.active_watchers() == 1; });
  return w;
}

// Half-closes, drains and returns the stream's status.
grpc::Status CloseViewer(Viewer& v) {
  v.stream->WritesDone();
  v1::ViewResponse r;
  while (v.stream->Read(&r)) {
  }
  return v.stream->Finish();
}

// StreamViews on the demo teapot from `camera` with `settings`.
Viewer OpenViewer(v1::Relight::Stub& stub, const v1::Camera& camera,
                  const v1::RenderSettings& settings) {
  Viewer v;
  v.ctx = Ctx(120);
  v.stream = stub.StreamViews(v.ctx.get());
  v1::ViewRequest req;
  req.set_scene("scenes/teapot");
  *req.mutable_camera() = camera;
  *req.mutable_settings() = settings;
  EXPECT_TRUE(v.stream->Write(req));
  return v;
}

// A JPEG stream that refines `refine_delay_ms` after it comes to rest.
Viewer OpenRefiningViewer(v1::Relight::Stub& stub, const v1::Camera& camera, int refine_delay_ms,
                          v1::Splat splat = v1::SPLAT_UNSPECIFIED) {
  v1::RenderSettings settings;
  settings.set_encoding(v1::ENCODING_JPEG);
  settings.set_refine_delay_ms(refine_delay_ms);
  settings.set_splat(splat);
  return OpenViewer(stub, camera, settings);
}

// RAW frames, no refinement.
Viewer OpenViewer(v1::Relight::Stub& stub, const v1::Camera& camera) {
  v1::RenderSettings settings;
  settings.set_encoding(v1::ENCODING_RAW);
  settings.set_refine_delay_ms(-1);
  return OpenViewer(stub, camera, settings);
}

int64_t NowUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// relightd --demo (the teapot, 4 references of size^2) with a stub and its reference list (empty
// when the server did not come up).
struct Demo {
  std::unique_ptr<Relightd> server;
  std::unique_ptr<v1::Relight::Stub> stub;
  std::vector<v1::Reference> refs;
};
Demo StartDemo() {
  Demo d;
  d.server = Relightd::Start({"--demo", "--demo-size=96", "--threads=2"});
  if (!d.server) return d;
  d.stub = d.server->Stub();
  d.refs = ListReferences(*d.stub, "teapot");
  return d;
}

// RenderView of the demo teapot from `camera`, JPEG, with `settings` on top.
std::string RenderJpeg(v1::Relight::Stub& stub, const v1::Camera& camera,
                       v1::RenderSettings settings) {
  v1::RenderViewRequest rv;
  rv.set_scene("scenes/teapot");
  *rv.mutable_camera() = camera;
  settings.set_encoding(v1::ENCODING_JPEG);
  *rv.mutable_settings() = settings;
  v1::Frame f;
  EXPECT_TRUE(stub.RenderView(Ctx().get(), rv, &f).ok());
  return f.data();
}

TEST(Viewers, OneLightEditReachesEveryViewerAndClosingFreesThem) {
  auto [server, stub, refs] = StartDemo();
  ASSERT_TRUE(server);
  ASSERT_EQ(refs.size(), 4u);

  Viewer a = OpenViewer(*stub, refs.at(0).camera());
  Viewer b = OpenViewer(*stub, refs.at(2).camera());
  v1::Frame a0, b0;
  ASSERT_TRUE(a.NextFrame(&a0));
  ASSERT_TRUE(b.NextFrame(&b0));
  EXPECT_EQ(a0.frame_number(), 1);
  EXPECT_EQ(a0.camera().width(), 96);
  v1::Scene scene;
  v1::GetSceneRequest gs;
  gs.set_name("scenes/teapot");
  ASSERT_TRUE(stub->GetScene(Ctx().get(), gs, &scene).ok());
  EXPECT_EQ(scene.viewer_count(), 2);

  // A third client moves the key light.
  v1::ListLightsRequest ll;
  ll.set_parent("scenes/teapot");
  v1::ListLightsResponse lights;
  ASSERT_TRUE(stub->ListLights(Ctx().get(), ll, &lights).ok());
  ASSERT_GE(lights.lights_size(), 1);
  v1::Light key = lights.lights(0);
  ASSERT_TRUE(key.has_point());
  key.mutable_point()->mutable_position()->set_x(key.point().position().x() - 2.5);
  v1::UpdateLightRequest up;
  *up.mutable_light() = key;
  v1::LightChange change;
  const int64_t before_edit = NowUs();
  grpc::Status s = stub->UpdateLight(Ctx().get(), up, &change);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_TRUE(change.stats().retraced());

  for (Viewer* v : {&a, &b}) {
    const v1::Frame& first = v == &a ? a0 : b0;
    v1::Frame f;
    // The next frame that started rendering after the edit shows the moved light.
    do {
      ASSERT_TRUE(v->NextFrame(&f));
    } while (f.render_start_unix_us() < before_edit);
    EXPECT_GT(f.frame_number(), first.frame_number());
    ASSERT_EQ(f.data().size(), first.data().size());
    size_t changed = 0;
    for (size_t i = 0; i < f.data().size(); ++i) changed += f.data()[i] != first.data()[i];
    EXPECT_GT(changed, f.data().size() / 100) << "the light edit did not change the frame";
  }

  // Both disconnect: one half-closes, the other cancels.
  a.stream->WritesDone();
  v1::ViewResponse r;
  while (a.stream->Read(&r)) {
  }
  EXPECT_TRUE(a.stream->Finish().ok());
  b.ctx->TryCancel();
  while (b.stream->Read(&r)) {
  }
  (void)b.stream->Finish();
  v1::ServerStats stats;
  for (int i = 0; i < 300; ++i) {
    ASSERT_TRUE(stub->GetServerStats(Ctx().get(), {}, &stats).ok());
    if (stats.active_viewers() == 0) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(stats.active_viewers(), 0);
  EXPECT_GE(stats.frames_sent(), 4);
  ASSERT_TRUE(stub->GetScene(Ctx().get(), gs, &scene).ok());
  EXPECT_EQ(scene.viewer_count(), 0);
  const std::string log = server->Log();
  EXPECT_NE(log.find("viewer 1 closed"), std::string::npos) << log;
  EXPECT_NE(log.find("viewer 2 closed"), std::string::npos) << log;
}

// Camera moves faster than frames: the server renders frame N+1 while N encodes and drops what
// is overtaken, yet a viewer sees frame numbers and camera sequences only move forward, and the
// stream settles on the last camera it sent.
TEST(Viewers, RapidCameraMovesKeepFramesInOrder) {
  auto [server, stub, refs] = StartDemo();
  ASSERT_TRUE(server);
  ASSERT_EQ(refs.size(), 4u);
  Viewer v = OpenViewer(*stub, refs.at(0).camera());
  constexpr int kMoves = 40;
  for (int i = 1; i <= kMoves; ++i) {
    v1::ViewRequest move;
    move.set_sequence(i + 1);  // the opening message was sequence 1
    *move.mutable_camera() = refs.at(i % 4).camera();
    ASSERT_TRUE(v.stream->Write(move));
  }
  int64_t last_number = 0, last_sequence = 0;
  int frames = 0;
  v1::Frame f;
  while (last_sequence < kMoves + 1 && v.NextFrame(&f)) {
    ++frames;
    EXPECT_GT(f.frame_number(), last_number);
    EXPECT_GE(f.camera_sequence(), last_sequence);
    last_number = f.frame_number();
    last_sequence = f.camera_sequence();
  }
  EXPECT_EQ(last_sequence, kMoves + 1);
  EXPECT_GE(frames, 1);  // one when every move arrived before the first render started
  EXPECT_TRUE(CloseViewer(v).ok());
}

// Deleting a scene ends every viewer of it ABORTED ("was deleted"), also a viewer whose render or
// light edit was under way when the scene went (it fails NOT_FOUND, and the stream must not end
// with that).
TEST(Viewers, DeletingTheSceneAbortsEveryViewer) {
  auto [server, stub, refs] = StartDemo();
  ASSERT_TRUE(server);
  ASSERT_EQ(refs.size(), 4u);
  constexpr int kViewers = 6;
  std::vector<Viewer> viewers;
  for (int i = 0; i < kViewers; ++i) viewers.push_back(OpenViewer(*stub, refs.at(i % 4).camera()));
  v1::ListLightsRequest list;
  list.set_parent("scenes/teapot");
  v1::ListLightsResponse lights;
  ASSERT_TRUE(stub->ListLights(Ctx().get(), list, &lights).ok());
  ASSERT_GT(lights.lights_size(), 0);
  std::atomic<bool> stop{false};
  std::vector<std::thread> movers;
  for (int i = 0; i < kViewers; ++i) {
    // Keeps the viewer busy: per frame received a camera move, and for odd viewers a recolour of
    // a light as well (an edit that may meet the deletion).
    movers.emplace_back([&, i] {
      v1::Frame f;
      for (int k = 1; !stop && viewers[i].NextFrame(&f); ++k) {
        v1::ViewRequest move;
        *move.mutable_camera() = refs.at((i + k) % 4).camera();
        if (i % 2 == 1) {
          v1::Light l = lights.lights(0);
          if (l.has_point()) l.mutable_point()->mutable_intensity()->set_r(1.0f + 0.01f * k);
          *move.add_light_edits()->mutable_update()->mutable_light() = l;
        }
        if (!viewers[i].stream->Write(move)) break;
      }
    });
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  v1::DeleteSceneRequest del;
  del.set_name("scenes/teapot");
  v1::DeleteSceneResponse dr;
  ASSERT_TRUE(stub->DeleteScene(Ctx().get(), del, &dr).ok());
  for (std::thread& t : movers) t.join();  // each stream ends: NextFrame or Write fails
  stop = true;
  for (Viewer& v : viewers) {
    // A mover that stopped at a failed Write left messages unread, and the synchronous Finish
    // waits for them to be read (it hung until the 120 s deadline in about 1 of 4 loaded runs).
    v1::ViewResponse unread;
    while (v.stream->Read(&unread)) {
    }
    const grpc::Status s = v.stream->Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::ABORTED) << s.error_message();
    EXPECT_NE(s.error_message().find("scenes/teapot\" was deleted"), std::string::npos)
        << s.error_message();
  }
}

// A viewer that reads nothing: it moves its camera until frames are dropped (newest-frame-wins:
// the server's write no longer completes, the transport's window is full), so a write stays in
// flight for good. DeleteScene must still end it (after kStalledWriteGrace, by cancelling the
// call) and free its slot; before, it stayed open with the deleted scene in memory for as long as
// the client kept the call.
TEST(Viewers, DeletingTheSceneEndsAViewerThatReadsNothing) {
  auto [server, stub, refs] = StartDemo();
  ASSERT_TRUE(server);
  ASSERT_FALSE(refs.empty());
  v1::Camera big = refs[0].camera();
  big.set_width(8 * big.width());
  big.set_height(8 * big.height());
  for (int i : {0, 2, 4, 5}) big.set_k(i, 8 * big.k(i));  // fx, cx, fy, cy
  Viewer v = OpenViewer(*stub, big);
  bool dropping = false;
  for (int k = 1; k < 200 && !dropping; ++k) {
    v1::ViewRequest move;
    *move.mutable_camera() = big;
    move.mutable_camera()->set_world_to_camera(3, big.world_to_camera(3) + 1e-3 * k);
    ASSERT_TRUE(v.stream->Write(move));
    dropping = WaitForStats(
        *stub, [](const v1::ServerStats& st) { return st.frames_dropped() > 2; }, 5);
  }
  ASSERT_TRUE(dropping) << "the transport took every frame: no write is stalled";
  v1::DeleteSceneRequest del;
  del.set_name("scenes/teapot");
  v1::DeleteSceneResponse dr;
  ASSERT_TRUE(stub->DeleteScene(Ctx().get(), del, &dr).ok());
  EXPECT_TRUE(WaitForStats(
      *stub, [](const v1::ServerStats& st) { return st.active_viewers() == 0; }, 1000))
      << "the viewer that reads nothing is still open 10 s after its scene was deleted";
  v.ctx->TryCancel();
  v.stream->Finish();
}

// Progressive: a still viewer gets a fast frame, then one refined frame, which is the ray-cast
// view at JPEG quality 98 (byte-equal to RenderView asking for exactly that).
TEST(Viewers, StillViewerGetsARefinedRayCastFrame) {
  auto [server, stub, refs] = StartDemo();
  ASSERT_TRUE(server);
  ASSERT_EQ(refs.size(), 4u);
  Viewer v = OpenRefiningViewer(*stub, refs.at(1).camera(), 50);
  v1::Frame fast, refined;
  ASSERT_TRUE(v.NextFrame(&fast));
  EXPECT_FALSE(fast.refined());
  ASSERT_TRUE(v.NextFrame(&refined));
  EXPECT_TRUE(refined.refined());
  EXPECT_GT(refined.frame_number(), fast.frame_number());

  v1::RenderSettings ray_cast;
  ray_cast.set_jpeg_quality(98);
  ray_cast.set_mode(v1::VIEW_MODE_RAY_CAST);
  const std::string expected = RenderJpeg(*stub, refs.at(1).camera(), ray_cast);
  EXPECT_TRUE(refined.data() == expected) << "the refined frame is not the ray-cast view";
  EXPECT_FALSE(fast.data() == expected);
  EXPECT_TRUE(CloseViewer(v).ok());
}

// Fast frames first: a refining JPEG stream that names no splat draws its frames in motion with
// point splats (the RenderView frame with SPLAT_POINTS, byte for byte); SPLAT_QUADS keeps quads.
TEST(Viewers, FastFramesInMotionArePointSplatsUnlessQuadsAreAsked) {
  auto [server, stub, refs] = StartDemo();
  ASSERT_TRUE(server);
  ASSERT_EQ(refs.size(), 4u);
  v1::Camera camera = refs.at(1).camera();  // moved off the reference: no identity warp
  ASSERT_EQ(camera.world_to_camera_size(), 16);
  camera.set_world_to_camera(3, camera.world_to_camera(3) + 0.05);
  auto render_view = [&](v1::Splat splat) {
    v1::RenderSettings settings;
    settings.set_splat(splat);
    return RenderJpeg(*stub, camera, settings);
  };
  const std::string points = render_view(v1::SPLAT_POINTS), quads = render_view(v1::SPLAT_QUADS);
  ASSERT_FALSE(points == quads) << "the view does not tell the splats apart";
  EXPECT_TRUE(render_view(v1::SPLAT_UNSPECIFIED) == quads);  // RenderView: quads
  for (const v1::Splat splat : {v1::SPLAT_UNSPECIFIED, v1::SPLAT_QUADS}) {
    Viewer v = OpenRefiningViewer(*stub, camera, 5000, splat);  // refines, not during the test
    v1::Frame fast;
    ASSERT_TRUE(v.NextFrame(&fast));
    EXPECT_FALSE(fast.refined());
    EXPECT_TRUE(fast.data() == (splat == v1::SPLAT_QUADS ? quads : points)) << splat;
    EXPECT_TRUE(CloseViewer(v).ok());
  }
}

// A sphere light over the demo teapot with `samples` strata. At 1024 its exact pass over the demo
// at 256^2 traces about 10^8 shadow rays: 10-30 s on two threads, far longer than the deadlines of
// the tests that use it.
v1::CreateLightRequest SphereLight(const std::string& id, int samples) {
  v1::CreateLightRequest cl;
  cl.set_parent("scenes/teapot");
  cl.set_light_id(id);
  v1::AreaLight* area = cl.mutable_light()->mutable_area();
  area->set_shape(v1::AREA_SHAPE_SPHERE);
  area->mutable_center()->set_x(1.5);
  area->mutable_center()->set_y(-1.0);
  area->mutable_center()->set_z(2.5);
  area->set_radius(0.4);
  area->set_samples(samples);
  area->mutable_radiance()->set_r(20);
  area->mutable_radiance()->set_g(20);
  area->mutable_radiance()->set_b(20);
  return cl;
}

v1::CreateLightRequest QuickPointLight(const std::string& id) {
  v1::CreateLightRequest cl;
  cl.set_parent("scenes/teapot");
  cl.set_light_id(id);
  v1::PointLight* point = cl.mutable_light()->mutable_point();
  point->mutable_position()->set_z(3);
  point->mutable_intensity()->set_r(5);
  point->mutable_intensity()->set_g(5);
  point->mutable_intensity()->set_b(5);
  return cl;
}

v1::ServerStats Stats(v1::Relight::Stub& stub) {
  v1::ServerStats stats;
  EXPECT_TRUE(stub.GetServerStats(Ctx().get(), {}, &stats).ok());
  return stats;
}

// The demo's sphere light at 1024 samples under a coarse error target: answered at once, then
// refined by an exact retrace of many seconds.
v1::CreateLightRequest CoarseHeavySphereLight(const std::string& id) {
  v1::CreateLightRequest cl = SphereLight(id, 1024);
  cl.mutable_budget()->set_error_target(0.3);
  return cl;
}

// Polls until one refinement runs (10 s at most).
bool WaitForRunningRefinement(v1::Relight::Stub& stub) {
  return WaitForStats(
      stub, [](const v1::ServerStats& st) { return st.refinements_running() == 1; }, 1000);
}

// Progressive refinement of shadows: an area light created under a coarse error target answers
// with approximate visibility; once it is still, the server retraces it exactly, tells watchers
// (KIND_LIGHT_UPDATED, no client edit) and the mask changes.
TEST(Viewers, ApproximateAreaLightIsRefinedWhenStill) {
  // A 2 s refinement delay: the coarse mask below is read long before it, however slow the
  // machine (with the default 300 ms a stalled test thread could read the refined one).
  auto server =
      Relightd::Start({"--demo", "--demo-size=96", "--threads=2", "--refine-delay-ms=2000"});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  Watcher w = OpenWatcher(*stub, "teapot");
  ASSERT_TRUE(w.subscribed);
  auto& watch = w.stream;
  auto& wctx = w.ctx;
  v1::CreateLightRequest cl = SphereLight("soft", 64);
  cl.mutable_budget()->set_error_target(0.2);
  v1::LightChange change;
  grpc::Status s = stub->CreateLight(Ctx().get(), cl, &change);
  ASSERT_TRUE(s.ok()) << s.error_message();
  ASSERT_GT(change.stats().error_estimate(), 0.0) << "the coarse pass was exact";
  // A colour change at once (before the refinement's delay) keeps the coarse masks and must say
  // so: the refinement scheduled for the creation is dropped (the light was edited since), so only
  // this answer's error estimate can ask for another.
  v1::UpdateLightRequest recolour;
  *recolour.mutable_light() = change.light();
  recolour.mutable_light()->mutable_area()->mutable_radiance()->set_r(10);
  v1::LightChange recoloured;
  s = stub->UpdateLight(Ctx().get(), recolour, &recoloured);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_FALSE(recoloured.stats().retraced());
  EXPECT_EQ(recoloured.stats().error_estimate(), change.stats().error_estimate());
  // The coarse mask, read after the colour change, which keeps it: the refinement delay runs
  // from the colour change, so the mask is read well before it.
  v1::GetVisibilityMaskRequest mreq;
  mreq.set_reference("scenes/teapot/references/ref0");
  mreq.set_light("scenes/teapot/lights/soft");
  v1::VisibilityMask coarse;
  ASSERT_TRUE(stub->GetVisibilityMask(Ctx().get(), mreq, &coarse).ok());

  v1::SceneEvent ev;
  bool created = false, refined = false;
  int updates = 0;  // the colour change's, then the refinement's
  while (!refined && watch->Read(&ev)) {
    if (ev.resource() != "scenes/teapot/lights/soft") continue;
    created = created || ev.kind() == v1::SceneEvent::KIND_LIGHT_CREATED;
    updates += ev.kind() == v1::SceneEvent::KIND_LIGHT_UPDATED;
    refined = updates == 2;
  }
  EXPECT_TRUE(created);
  ASSERT_TRUE(refined) << server->Log();
  v1::VisibilityMask exact;
  ASSERT_TRUE(stub->GetVisibilityMask(Ctx().get(), mreq, &exact).ok());
  EXPECT_NE(exact.values(), coarse.values()) << "the refinement changed no pixel";
  EXPECT_NE(server->Log().find("refined scenes/teapot/lights/soft"), std::string::npos)
      << server->Log();
  // "Exactly": the refined mask equals the same light created without a budget.
  cl.set_light_id("soft_exact");
  cl.clear_budget();
  s = stub->CreateLight(Ctx().get(), cl, &change);
  ASSERT_TRUE(s.ok()) << s.error_message();
  mreq.set_light("scenes/teapot/lights/soft_exact");
  v1::VisibilityMask unbudgeted;
  ASSERT_TRUE(stub->GetVisibilityMask(Ctx().get(), mreq, &unbudgeted).ok());
  EXPECT_EQ(exact.values(), unbudgeted.values()) << "the refined mask is not the exact one";
  wctx->TryCancel();
  (void)watch->Finish();
}

// A light edit whose client goes away (here: its deadline passes) stops tracing: the next edit of
// the scene is served at once, and the abandoned light was never created. Without the
// cancellation the next edit waits behind the whole trace and misses its 5 s deadline.
TEST(Viewers, AbandonedLightEditStopsTracing) {
  auto server = Relightd::Start({"--demo", "--demo-size=256", "--threads=2"});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  Stats(*stub);  // the channel is connected before the 0.5 s deadline starts
  v1::LightChange change;
  grpc::Status s = stub->CreateLight(Ctx(0.5).get(), SphereLight("heavy", 1024), &change);
  ASSERT_EQ(s.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << s.error_message();
  s = stub->CreateLight(Ctx(5).get(), QuickPointLight("key"), &change);
  ASSERT_TRUE(s.ok()) << s.error_message() << "\n" << server->Log();
  v1::ListLightsRequest list;
  list.set_parent("scenes/teapot");
  v1::ListLightsResponse lights;
  ASSERT_TRUE(stub->ListLights(Ctx().get(), list, &lights).ok());
  int heavy = 0, key = 0;
  for (const v1::Light& l : lights.lights()) {
    heavy += l.name() == "scenes/teapot/lights/heavy";
    key += l.name() == "scenes/teapot/lights/key";
  }
  EXPECT_EQ(heavy, 0);
  EXPECT_EQ(key, 1);
  EXPECT_EQ(Stats(*stub).light_edits_cancelled(), 1);
}

// relightd --demo at size^2 with the coarse heavy sphere light "soft" created (approximate) and
// its exact refinement running; a null server (after a test failure) when any step fails.
struct Refining {
  std::unique_ptr<Relightd> server;
  std::unique_ptr<v1::Relight::Stub> stub;
};
Refining StartRefining(int size) {
  Refining r;
  auto server = Relightd::Start({"--demo", absl::StrCat("--demo-size=", size), "--threads=2"});
  if (!server) return r;
  auto stub = server->Stub();
  v1::LightChange change;
  grpc::Status s = stub->CreateLight(Ctx().get(), CoarseHeavySphereLight("soft"), &change);
  if (!s.ok()) {
    ADD_FAILURE() << s.error_message();
    return r;
  }
  if (!(change.stats().error_estimate() > 0.0)) {
    ADD_FAILURE() << "the coarse pass was exact";
    return r;
  }
  if (!WaitForRunningRefinement(*stub)) {
    ADD_FAILURE() << "no refinement ran\n" << server->Log();
    return r;
  }
  r.server = std::move(server);
  r.stub = std::move(stub);
  return r;
}

// Progressive refinement yields: while the exact retrace of an approximate area light runs, an
// edit of the same scene is served at once; the refinement stops, changes nothing, and starts
// again afterwards. Without the preemption the edit waits behind the retrace (5 s deadline).
TEST(Viewers, RefinementYieldsToAnEdit) {
  auto [server, stub] = StartRefining(256);
  ASSERT_TRUE(server);
  v1::LightChange change;
  grpc::Status s = stub->CreateLight(Ctx(5).get(), QuickPointLight("key"), &change);
  ASSERT_TRUE(s.ok()) << s.error_message() << "\n" << server->Log();
  EXPECT_EQ(Stats(*stub).refinements_preempted(), 1);
  EXPECT_TRUE(WaitForRunningRefinement(*stub)) << "the preempted refinement was not asked again";
}

// Two approximate lights of one scene on a two-thread pool: while the first one's refinement runs,
// the second one's must not wait for the scene's lock on the other pool thread (it is asked again
// later instead), or the edit that should preempt the first could not even start.
TEST(Viewers, TwoRefinementsStillLetAnEditThrough) {
  auto server = Relightd::Start({"--demo", "--demo-size=256", "--threads=2"});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  for (const char* id : {"soft_a", "soft_b"}) {
    v1::LightChange change;
    grpc::Status s = stub->CreateLight(Ctx().get(), CoarseHeavySphereLight(id), &change);
    ASSERT_TRUE(s.ok()) << s.error_message();
    ASSERT_GT(change.stats().error_estimate(), 0.0) << id;
  }
  ASSERT_TRUE(WaitForRunningRefinement(*stub)) << server->Log();
  // Long enough for the second light's refinement (300 ms after its creation) to come and go.
  std::this_thread::sleep_for(std::chrono::milliseconds(700));
  v1::LightChange change;
  grpc::Status s = stub->CreateLight(Ctx(5).get(), QuickPointLight("key"), &change);
  ASSERT_TRUE(s.ok()) << s.error_message() << "\n" << server->Log();
  EXPECT_GE(Stats(*stub).refinements_preempted(), 1);
}

// An exact 1024-sample sphere light ("exact") being created on the demo scene: seconds of tracing
// on its scene's mutation queue. Start returns once it runs (light_edits_running == 1; false if
// not within 10 s); ctx.TryCancel() stops it, `status` is its answer.
struct LongEdit {
  grpc::ClientContext ctx;
  v1::LightChange change;
  std::future<grpc::Status> status;
  bool Start(v1::Relight::Stub& stub) {
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
    status = std::async(std::launch::async, [this, &stub] {
      return stub.CreateLight(&ctx, SphereLight("exact", 1024), &change);
    });
    return WaitForStats(
        stub, [](const v1::ServerStats& st) { return st.light_edits_running() == 1; }, 1000);
  }
};

// A light edit that waits for another edit of its scene (an exact 1024-sample area light, seconds
// of tracing) must not hold a pool thread: on a two-thread pool, the long edit on one thread and
// two waiting edits used to take the other, and a RenderView (which never waits for the scene's
// lock) ran out of its 3 s deadline. The waiting edits now queue on the scene (SerialQueue) and
// run in order after the long one.
TEST(Viewers, EditsWaitingForALongEditHoldNoPoolThread) {
  auto server = Relightd::Start({"--demo", "--demo-size=256", "--threads=2"});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  const std::vector<v1::Reference> refs = ListReferences(*stub, "teapot");
  ASSERT_FALSE(refs.empty());
  v1::ListLightsRequest list;
  list.set_parent("scenes/teapot");
  v1::ListLightsResponse lights;
  ASSERT_TRUE(stub->ListLights(Ctx().get(), list, &lights).ok());
  const int demo_lights = lights.lights_size();
  LongEdit heavy;
  ASSERT_TRUE(heavy.Start(*stub)) << "the long edit did not start\n" << server->Log();
  std::vector<std::future<grpc::Status>> waiting;
  std::vector<v1::LightChange> changes(2);
  for (int i = 0; i < 2; ++i)
    waiting.push_back(std::async(std::launch::async, [&, i] {
      return stub->CreateLight(Ctx().get(), QuickPointLight(absl::StrCat("key", i)), &changes[i]);
    }));
  ASSERT_TRUE(WaitForStats(
      *stub, [](const v1::ServerStats& st) { return st.mutations_queued() == 2; }, 1000))
      << "the waiting edits did not reach the queue\n"
      << server->Log();
  v1::RenderViewRequest rv;
  rv.set_scene("scenes/teapot");
  *rv.mutable_camera() = refs[0].camera();
  v1::Frame frame;
  const grpc::Status rendered = stub->RenderView(Ctx(3).get(), rv, &frame);
  EXPECT_TRUE(rendered.ok()) << rendered.error_message() << "\n" << server->Log();
  heavy.ctx.TryCancel();  // the long edit stops (CANCELLED, nothing changed) if still tracing
  const grpc::Status heavy_status = heavy.status.get();
  EXPECT_TRUE(heavy_status.ok() || heavy_status.error_code() == grpc::StatusCode::CANCELLED)
      << heavy_status.error_message();
  for (int i = 0; i < 2; ++i) {
    const grpc::Status s = waiting[i].get();
    EXPECT_TRUE(s.ok()) << i << ": " << s.error_message();
  }
  ASSERT_TRUE(stub->ListLights(Ctx().get(), list, &lights).ok());
  // key0, key1, and "exact" unless it was cancelled.
  EXPECT_EQ(lights.lights_size(), demo_lights + 2 + (heavy_status.ok() ? 1 : 0));
}

// Unary edits queue per scene, at most --max-queued-edits of them behind the running one: the next
// is RESOURCE_EXHAUSTED naming the flag (and changes nothing), while the queued one still runs.
TEST(Viewers, EditsBeyondTheSceneQueueAreRefused) {
  auto server =
      Relightd::Start({"--demo", "--demo-size=256", "--threads=2", "--max-queued-edits=1"});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  v1::ListLightsRequest list;
  list.set_parent("scenes/teapot");
  v1::ListLightsResponse lights;
  ASSERT_TRUE(stub->ListLights(Ctx().get(), list, &lights).ok());
  const int demo_lights = lights.lights_size();
  LongEdit heavy;
  ASSERT_TRUE(heavy.Start(*stub)) << "the long edit did not start\n" << server->Log();
  v1::LightChange queued_change;
  auto queued = std::async(std::launch::async, [&] {
    return stub->CreateLight(Ctx(60).get(), QuickPointLight("queued"), &queued_change);
  });
  ASSERT_TRUE(WaitForStats(
      *stub, [](const v1::ServerStats& st) { return st.mutations_queued() == 1; }, 1000))
      << "the second edit did not reach the queue\n"
      << server->Log();
  v1::LightChange refused_change;
  const grpc::Status refused =
      stub->CreateLight(Ctx(5).get(), QuickPointLight("refused"), &refused_change);
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << refused.error_message();
  EXPECT_NE(refused.error_message().find("--max-queued-edits"), std::string::npos)
      << refused.error_message();
  // A deletion still gets in line (deletions wait behind up to twice the bound): a flood of edits
  // does not lock out deleting.
  ASSERT_GT(demo_lights, 0);
  v1::DeleteLightRequest del;
  del.set_name(lights.lights(0).name());
  v1::DeleteLightResponse deleted;
  auto deletion = std::async(std::launch::async,
                             [&] { return stub->DeleteLight(Ctx(60).get(), del, &deleted); });
  ASSERT_TRUE(WaitForStats(
      *stub, [](const v1::ServerStats& st) { return st.mutations_queued() == 2; }, 1000))
      << "the deletion was not queued\n"
      << server->Log();
  heavy.ctx.TryCancel();
  const grpc::Status heavy_status = heavy.status.get();
  const grpc::Status queued_status = queued.get();
  EXPECT_TRUE(queued_status.ok()) << queued_status.error_message();
  const grpc::Status deletion_status = deletion.get();
  EXPECT_TRUE(deletion_status.ok()) << deletion_status.error_message();
  ASSERT_TRUE(stub->ListLights(Ctx().get(), list, &lights).ok());
  EXPECT_EQ(lights.lights_size(), demo_lights - 1 + 1 + (heavy_status.ok() ? 1 : 0));
  for (const v1::Light& l : lights.lights())
    EXPECT_EQ(l.name().find("refused"), std::string::npos) << l.name();
}

// SIGTERM during a refinement: the exact retrace stops, so the server exits (0) after its 5 s
// shutdown grace (measured: 5.0 s without any refinement) rather than after the retrace, which
// at 512^2 and 1024 samples takes well over 20 s on two threads. Bound: 12 s.
TEST(Viewers, ShutdownStopsARunningRefinement) {
  auto [server, stub] = StartRefining(512);
  ASSERT_TRUE(server);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(server->Stop(SIGTERM), 0);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(seconds, 12.0) << server->Log();
}

// SIGTERM with a viewer and a watcher open: both end UNAVAILABLE at once (the watcher after a
// KIND_SERVER_STOPPING event) instead of being cancelled when the shutdown's 5 s grace runs out.
// (The process itself may still take the grace to exit: in about half the runs Debian's gRPC
// 1.51 transport holds its graceful GOAWAY ping behind a BDP ping until the deadline; docs/api.md.)
TEST(Viewers, ShutdownEndsViewersAndWatchersAtOnce) {
  Demo d = StartDemo();
  ASSERT_TRUE(d.server && !d.refs.empty());
  Viewer v = OpenViewer(*d.stub, d.refs[0].camera());
  v1::Frame frame;
  ASSERT_TRUE(v.NextFrame(&frame));  // subscribed to the scene
  Watcher w = OpenWatcher(*d.stub, "teapot");
  ASSERT_TRUE(w.subscribed);
  const auto t0 = std::chrono::steady_clock::now();
  std::thread stop([&] { EXPECT_EQ(d.server->Stop(SIGTERM), 0); });
  v1::ViewResponse r;
  while (v.stream->Read(&r)) {
  }
  const grpc::Status viewer = v.stream->Finish();
  v1::SceneEvent event, last;
  while (w.stream->Read(&event)) last = event;
  const grpc::Status watcher = w.stream->Finish();
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  stop.join();
  EXPECT_EQ(viewer.error_code(), grpc::StatusCode::UNAVAILABLE) << viewer.error_message();
  EXPECT_EQ(watcher.error_code(), grpc::StatusCode::UNAVAILABLE) << watcher.error_message();
  EXPECT_NE(viewer.error_message().find("shutting down"), std::string::npos);  // not the transport
  EXPECT_NE(watcher.error_message().find("shutting down"), std::string::npos);
  EXPECT_EQ(last.kind(), v1::SceneEvent::KIND_SERVER_STOPPING);
  EXPECT_LT(seconds, 2.0) << "the streams waited for the grace";
}

// --max-watchers bounds the WatchScene streams of the whole server (every watcher gets each event
// of its scene under the scene's mutation lock): one more ends RESOURCE_EXHAUSTED at once naming
// the flag, and a closed watcher frees its slot.
TEST(Viewers, WatchersBeyondTheLimitAreRefused) {
  auto server = Relightd::Start({"--demo", "--demo-size=48", "--threads=2", "--max-watchers=2"});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  auto open = [&] {
    Watcher w;
    w.ctx = Ctx(60);
    v1::WatchSceneRequest req;
    req.set_name("scenes/teapot");
    w.stream = stub->WatchScene(w.ctx.get(), req);
    return w;
  };
  Watcher a = open(), b = open();
  ASSERT_TRUE(
      WaitForStats(*stub, [](const v1::ServerStats& st) { return st.active_watchers() == 2; }));
  Watcher c = open();
  v1::SceneEvent e;
  EXPECT_FALSE(c.stream->Read(&e));
  const grpc::Status refused = c.stream->Finish();
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << refused.error_message();
  EXPECT_NE(refused.error_message().find("--max-watchers 2"), std::string::npos);
  a.ctx->TryCancel();
  a.stream->Finish();
  ASSERT_TRUE(
      WaitForStats(*stub, [](const v1::ServerStats& st) { return st.active_watchers() == 1; }));
  Watcher d = open();  // the freed slot
  EXPECT_TRUE(
      WaitForStats(*stub, [](const v1::ServerStats& st) { return st.active_watchers() == 2; }));
  for (Watcher* w : {&b, &d}) {
    w->ctx->TryCancel();
    w->stream->Finish();
  }
}

// A viewer that sends light edits and reads nothing: the server stops reading its messages once
// results pile up (at most 256 queued beyond what the transport holds), so it does not apply,
// and queue the results of, everything the client sends. Measured by the last intensity applied
// to a light that every edit recolours (1, 2, 3, ...).
TEST(Viewers, UnreadLightResultsStopTheReads) {
  Demo d = StartDemo();
  ASSERT_TRUE(d.server && !d.refs.empty());
  v1::CreateLightRequest create;
  create.set_parent("scenes/teapot");
  create.set_light_id("c");
  *create.mutable_light() = PointLight(0, 0, 5, 1);
  v1::LightChange change;
  ASSERT_TRUE(d.stub->CreateLight(Ctx().get(), create, &change).ok());
  Viewer v = OpenViewer(*d.stub, d.refs[0].camera());
  constexpr int kMessages = 1000, kEdits = 64;
  std::atomic<int> written{0};
  std::thread writer([&] {
    for (int m = 0; m < kMessages; ++m) {
      v1::ViewRequest req;
      for (int e = 0; e < kEdits; ++e) {
        v1::Light l = change.light();
        const float k = static_cast<float>(m * kEdits + e + 1);
        l.mutable_point()->mutable_intensity()->set_r(k);
        *req.add_light_edits()->mutable_update()->mutable_light() = l;
      }
      if (!v.stream->Write(req)) break;
      ++written;
    }
  });
  // The last intensity the server applied.
  auto applied_now = [&] {
    v1::ListLightsRequest list;
    list.set_parent("scenes/teapot");
    v1::ListLightsResponse lights;
    EXPECT_TRUE(d.stub->ListLights(Ctx().get(), list, &lights).ok());
    for (const v1::Light& l : lights.lights())
      if (l.name() == change.light().name()) return l.point().intensity().r();
    return 0.0f;
  };
  // First until the server has applied some (a slow start is no stop), then until the value
  // holds for a whole second (four readings 250 ms apart; a server that keeps reading slowly
  // changes it).
  // (The light was created with intensity 1; the edits set 1, 2, 3, ...: above 1, some edit
  // after the first was applied.)
  float applied = 0;
  for (int i = 0; i < 400 && applied <= 1.0f; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(25));
    applied = applied_now();
  }
  ASSERT_GT(applied, 1.0f) << "no edit applied in 10 s";
  int unchanged = 0;
  for (int i = 0; i < 80 && unchanged < 4; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
    const float now = applied_now();
    unchanged = now == applied ? unchanged + 1 : 0;
    applied = now;
  }
  std::fprintf(stderr, "applied %.0f of %d edits, %d messages written\n", applied,
               kMessages * kEdits, written.load());
  EXPECT_EQ(unchanged, 4) << "the server kept applying edits";
  EXPECT_LT(applied, 0.5f * kMessages * kEdits);
  v.ctx->TryCancel();
  writer.join();
}

// A frame that answers the stream's own light edit counts its latency from when the edit was
// received, so the edit's trace is part of it (FrameTimings.latency_ms, the proto).
TEST(Viewers, LatencyOfAnEditIncludesItsTrace) {
  Demo d = StartDemo();
  ASSERT_TRUE(d.server && !d.refs.empty());
  Viewer v = OpenViewer(*d.stub, d.refs[0].camera());
  v1::Frame f;
  ASSERT_TRUE(v.NextFrame(&f));
  v1::ViewRequest edit;
  *edit.add_light_edits()->mutable_create() = SphereLight("s", 256);
  ASSERT_TRUE(v.stream->Write(edit));
  v1::ViewResponse r;
  double traced_ms = -1;
  while (v.stream->Read(&r)) {
    if (r.has_light_change()) traced_ms = r.light_change().stats().milliseconds();
    if (r.has_frame() && traced_ms >= 0) break;  // the first frame after the edit's result
  }
  ASSERT_TRUE(r.has_frame());
  EXPECT_GT(traced_ms, 20.0);  // a trace long enough to tell apart from a render
  EXPECT_GE(r.frame().timings().latency_ms(), traced_ms);
  EXPECT_TRUE(CloseViewer(v).ok());
}

TEST(Viewers, StreamLightEditsAndWatchEvents) {
  auto server = Relightd::Start({"--demo", "--demo-size=64", "--threads=2"});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  // A watcher sees the light created through a viewer's stream.
  Watcher w = OpenWatcher(*stub, "teapot");
  ASSERT_TRUE(w.subscribed);
  auto& watch = w.stream;
  auto& wctx = w.ctx;
  const std::vector<v1::Reference> refs = ListReferences(*stub, "teapot");
  ASSERT_EQ(refs.size(), 4u);
  Viewer v = OpenViewer(*stub, refs.at(1).camera());
  v1::ViewRequest edit;
  auto* create = edit.add_light_edits()->mutable_create();
  create->set_parent("scenes/teapot");
  create->set_light_id("fill");
  *create->mutable_light() = PointLight(-1, 1, 2, 4);
  ASSERT_TRUE(v.stream->Write(edit));
  bool got_change = false;
  v1::ViewResponse r;
  for (int i = 0; i < 20 && !got_change && v.stream->Read(&r); ++i)
    got_change =
        r.has_light_change() && r.light_change().light().name() == "scenes/teapot/lights/fill";
  EXPECT_TRUE(got_change);
  v1::SceneEvent ev;
  bool seen = false;
  while (!seen && watch->Read(&ev))
    seen = ev.kind() == v1::SceneEvent::KIND_LIGHT_CREATED &&
           ev.resource() == "scenes/teapot/lights/fill";
  EXPECT_TRUE(seen);
  v.ctx->TryCancel();
  wctx->TryCancel();
  while (v.stream->Read(&r)) {
  }
  (void)v.stream->Finish();
  (void)watch->Finish();
}

// A viewer edits only the scene it views: an edit naming another scene ends the stream with
// INVALID_ARGUMENT naming the edit's field, and the other scene's lights are untouched.
TEST(Viewers, LightEditsOfAnotherSceneAreRefused) {
  auto server = Relightd::Start({"--demo", "--demo-size=64", "--threads=2"});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  ASSERT_TRUE(CreateScene(*stub, "other").ok());
  v1::CreateLightRequest create;
  create.set_parent("scenes/other");
  create.set_light_id("x");
  *create.mutable_light() = PointLight(0, 0, 3, 1);
  v1::LightChange change;
  ASSERT_TRUE(stub->CreateLight(Ctx().get(), create, &change).ok());
  const std::vector<v1::Reference> refs = ListReferences(*stub, "teapot");
  ASSERT_FALSE(refs.empty());

  auto refused = [&](const v1::ViewRequest& edit, const std::string& field) {
    Viewer v = OpenViewer(*stub, refs.at(0).camera());
    ASSERT_TRUE(v.stream->Write(edit));
    v1::ViewResponse r;
    while (v.stream->Read(&r)) {
    }
    const grpc::Status s = v.stream->Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << s.error_message();
    EXPECT_NE(s.error_message().find(field + ": scene \"other\""), std::string::npos)
        << s.error_message();
  };
  v1::ViewRequest edit;
  auto* c = edit.add_light_edits()->mutable_create();
  c->set_parent("scenes/other");
  c->set_light_id("y");
  *c->mutable_light() = PointLight(1, 1, 3, 1);
  refused(edit, "light_edits[0].create.parent");
  edit.Clear();
  auto* u = edit.add_light_edits()->mutable_update();
  *u->mutable_light() = PointLight(5, 5, 5, 9);
  u->mutable_light()->set_name("scenes/other/lights/x");
  refused(edit, "light_edits[0].update.light.name");
  edit.Clear();
  edit.add_light_edits()->mutable_remove()->set_name("scenes/other/lights/x");
  refused(edit, "light_edits[0].remove.name");

  v1::ListLightsRequest list;
  list.set_parent("scenes/other");
  v1::ListLightsResponse lights;
  ASSERT_TRUE(stub->ListLights(Ctx().get(), list, &lights).ok());
  ASSERT_EQ(lights.lights_size(), 1);
  EXPECT_EQ(lights.lights(0).name(), "scenes/other/lights/x");
  EXPECT_EQ(lights.lights(0).point().position().z(), 3.0);
  EXPECT_EQ(lights.lights(0).point().intensity().r(), 1.0f);
}

// Concurrent edits of one light reach a watcher in the order the scene applied them: sequence
// numbers strictly increase as received, and the last event's light is the one ListLights
// reports. (Events used to be emitted after the scene's mutation lock was released, so two
// edits could arrive swapped.)
TEST(Viewers, ConcurrentLightEditsReachWatchersInOrder) {
  auto server = Relightd::Start({"--demo", "--demo-size=32", "--threads=4"});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  Watcher w = OpenWatcher(*stub, "teapot");
  ASSERT_TRUE(w.subscribed);
  v1::CreateLightRequest create;
  create.set_parent("scenes/teapot");
  create.set_light_id("race");
  *create.mutable_light() = PointLight(0, 0, 3, 1);
  v1::LightChange change;
  ASSERT_TRUE(stub->CreateLight(Ctx().get(), create, &change).ok());
  constexpr int kThreads = 8, kEdits = 10;
  std::vector<std::thread> threads;
  std::atomic<int> failed{0};
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&, t] {
      for (int k = 0; k < kEdits; ++k) {
        v1::UpdateLightRequest update;
        *update.mutable_light() = PointLight(0.1 * t, 0.01 * k, 3, 1);
        update.mutable_light()->set_name("scenes/teapot/lights/race");
        v1::LightChange c;
        failed += !stub->UpdateLight(Ctx().get(), update, &c).ok();
      }
    });
  }
  for (std::thread& t : threads) t.join();
  ASSERT_EQ(failed.load(), 0);
  int updates = 0;
  int64_t last_sequence = -1;
  v1::Light last;
  v1::SceneEvent ev;
  while (updates < kThreads * kEdits && w.stream->Read(&ev)) {
    EXPECT_GT(ev.sequence(), last_sequence) << "events arrived out of order";
    last_sequence = ev.sequence();
    if (ev.kind() == v1::SceneEvent::KIND_LIGHT_UPDATED &&
        ev.resource() == "scenes/teapot/lights/race") {
      ++updates;
      last = ev.light();
    }
  }
  ASSERT_EQ(updates, kThreads * kEdits);
  v1::ListLightsRequest list;
  list.set_parent("scenes/teapot");
  v1::ListLightsResponse lights;
  ASSERT_TRUE(stub->ListLights(Ctx().get(), list, &lights).ok());
  bool found = false;
  for (const v1::Light& l : lights.lights()) {
    if (l.name() != "scenes/teapot/lights/race") continue;
    found = true;
    EXPECT_EQ(l.point().position().x(), last.point().position().x());
    EXPECT_EQ(l.point().position().y(), last.point().position().y());
  }
  EXPECT_TRUE(found);
  w.ctx->TryCancel();
  (void)w.stream->Finish();
}

}  // namespace
}  // namespace relight::testing
