// Every bad input gets its status: INVALID_ARGUMENT naming the field, NOT_FOUND, ALREADY_EXISTS,
// FAILED_PRECONDITION, RESOURCE_EXHAUSTED, DATA_LOSS, UNAUTHENTICATED; and the CLI's exit codes.
#include <fstream>
#include <future>

#include "tests/integration/relightd_process.h"

namespace relight::testing {
namespace {

class Errors : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    server_ = Relightd::Start({"--threads=2", "--max-scenes=3", "--max-image-pixels=20000",
                               "--max-references=1", "--max-viewers=1"})
                  .release();
    ASSERT_TRUE(server_);
    synth_ = new SynthRefs(MakeTeapotRefs(1, 64));
  }
  static void TearDownTestSuite() {
    delete server_;
    delete synth_;
  }
  static Relightd* server_;
  static SynthRefs* synth_;
};
Relightd* Errors::server_ = nullptr;
SynthRefs* Errors::synth_ = nullptr;

void ExpectStatus(const grpc::Status& s, grpc::StatusCode code, const std::string& fragment) {
  EXPECT_EQ(s.error_code(), code) << s.error_message();
  EXPECT_NE(s.error_message().find(fragment), std::string::npos)
      << "message \"" << s.error_message() << "\" lacks \"" << fragment << "\"";
}

TEST_F(Errors, ScenesAndNames) {
  auto stub = server_->Stub();
  ExpectStatus(CreateScene(*stub, "Bad Name"), grpc::StatusCode::INVALID_ARGUMENT, "scene_id");
  ASSERT_TRUE(CreateScene(*stub, "a").ok());
  ExpectStatus(CreateScene(*stub, "a"), grpc::StatusCode::ALREADY_EXISTS, "scenes/a");
  v1::GetSceneRequest get;
  get.set_name("scenes/missing");
  v1::Scene scene;
  ExpectStatus(stub->GetScene(Ctx().get(), get, &scene), grpc::StatusCode::NOT_FOUND,
               "scenes/missing");
  get.set_name("scene/x");
  ExpectStatus(stub->GetScene(Ctx().get(), get, &scene), grpc::StatusCode::INVALID_ARGUMENT,
               "name");
  ASSERT_TRUE(CreateScene(*stub, "b").ok());
  ASSERT_TRUE(CreateScene(*stub, "c").ok());
  ExpectStatus(CreateScene(*stub, "d"), grpc::StatusCode::RESOURCE_EXHAUSTED, "--max-scenes");
  v1::DeleteSceneRequest del;
  del.set_name("scenes/c");
  v1::DeleteSceneResponse dr;
  ASSERT_TRUE(stub->DeleteScene(Ctx().get(), del, &dr).ok());
  ExpectStatus(stub->DeleteScene(Ctx().get(), del, &dr), grpc::StatusCode::NOT_FOUND, "scenes/c");
  for (const char* name : {"scenes/a", "scenes/b"}) {  // room for the other tests' scenes
    del.set_name(name);
    ASSERT_TRUE(stub->DeleteScene(Ctx().get(), del, &dr).ok());
  }
}

TEST_F(Errors, Uploads) {
  auto stub = server_->Stub();
  (void)CreateScene(*stub, "up");
  const std::string& bytes = synth_->exr[0];
  const Camera& cam = synth_->refs[0].camera;

  v1::UploadHeader h = MakeHeader("up", "r0", bytes, cam);
  h.mutable_camera()->set_k(0, -1.0);
  ExpectStatus(Upload(*stub, h, bytes).status, grpc::StatusCode::INVALID_ARGUMENT,
               "header.camera.k: fx must be > 0");
  h = MakeHeader("up", "r0", bytes, cam);
  h.mutable_camera()->mutable_world_to_camera()->RemoveLast();
  ExpectStatus(Upload(*stub, h, bytes).status, grpc::StatusCode::INVALID_ARGUMENT,
               "header.camera.world_to_camera");
  h = MakeHeader("up", "r0", bytes, cam);
  h.set_depth_kind(v1::DEPTH_KIND_UNSPECIFIED);
  ExpectStatus(Upload(*stub, h, bytes).status, grpc::StatusCode::INVALID_ARGUMENT,
               "header.depth_kind");
  h = MakeHeader("up", "r0", bytes, cam);
  h.set_checksum(std::string(32, 'x'));
  ExpectStatus(Upload(*stub, h, bytes).status, grpc::StatusCode::DATA_LOSS, "header.checksum");
  h = MakeHeader("up", "r0", bytes, cam);
  h.set_size_bytes(h.size_bytes() + 10);
  ExpectStatus(Upload(*stub, h, bytes).status, grpc::StatusCode::DATA_LOSS, "header.size_bytes");
  h = MakeHeader("up", "r0", "not an exr file", cam);
  ExpectStatus(Upload(*stub, h, "not an exr file").status, grpc::StatusCode::INVALID_ARGUMENT,
               "scenes/up/references/r0");
  h = MakeHeader("nosuch", "r0", bytes, cam);
  ExpectStatus(Upload(*stub, h, bytes).status, grpc::StatusCode::NOT_FOUND, "scenes/nosuch");
  h = MakeHeader("up", "r0", bytes, cam);
  h.mutable_camera()->set_width(200);
  h.mutable_camera()->set_height(200);
  ExpectStatus(Upload(*stub, h, bytes).status, grpc::StatusCode::RESOURCE_EXHAUSTED,
               "--max-image-pixels");
  // A good upload, then the per-scene limit and the duplicate id.
  h = MakeHeader("up", "r0", bytes, cam);
  UploadResult ok = Upload(*stub, h, bytes);
  ASSERT_TRUE(ok.status.ok()) << ok.status.error_message();
  ExpectStatus(Upload(*stub, h, bytes).status, grpc::StatusCode::ALREADY_EXISTS,
               "scenes/up/references/r0");
  h = MakeHeader("up", "r1", bytes, cam);
  ExpectStatus(Upload(*stub, h, bytes).status, grpc::StatusCode::RESOURCE_EXHAUSTED,
               "--max-references");
}

// QueryVisibility's work per call is bounded (server/validation.h CheckQueryWork): a repeated
// light is INVALID_ARGUMENT; more than 1,000,000 answers (points x lights, also when the empty
// list means every light) or 2^24 shadow rays (points x samples) is RESOURCE_EXHAUSTED naming
// the product; a call within both is answered. Points at the origin cost 2 bytes each on the
// wire (proto3 leaves zeros out), so the limits are reachable under the 8 MiB receive limit.
TEST_F(Errors, QueryVisibilityWorkIsBounded) {
  auto stub = server_->Stub();
  ASSERT_TRUE(CreateScene(*stub, "query").ok());
  v1::LightChange change;
  v1::CreateLightRequest create;
  create.set_parent("scenes/query");
  create.set_light_id("p");
  *create.mutable_light() = PointLight(0, 0, 5, 1);
  ASSERT_TRUE(stub->CreateLight(Ctx().get(), create, &change).ok());
  create.set_light_id("a");
  create.mutable_light()->Clear();
  v1::AreaLight* area = create.mutable_light()->mutable_area();
  area->set_shape(v1::AREA_SHAPE_SPHERE);
  area->mutable_center()->set_z(5);
  area->set_radius(0.5);
  area->mutable_radiance()->set_r(1);
  area->mutable_radiance()->set_g(1);
  area->mutable_radiance()->set_b(1);
  area->set_samples(1024);
  const grpc::Status made = stub->CreateLight(Ctx().get(), create, &change);
  ASSERT_TRUE(made.ok()) << made.error_message();

  auto query = [&](int points, std::initializer_list<const char*> lights) {
    v1::QueryVisibilityRequest q;
    q.set_parent("scenes/query");
    for (int i = 0; i < points; ++i) q.add_points();
    for (const char* l : lights) q.add_lights(l);
    v1::QueryVisibilityResponse r;
    grpc::Status s = stub->QueryVisibility(Ctx().get(), q, &r);
    return std::make_pair(s, r);
  };
  ExpectStatus(query(1, {"scenes/query/lights/p", "scenes/query/lights/p"}).first,
               grpc::StatusCode::INVALID_ARGUMENT, "lights[1]: repeats lights[0]");
  ExpectStatus(query(600000, {"scenes/query/lights/p", "scenes/query/lights/a"}).first,
               grpc::StatusCode::RESOURCE_EXHAUSTED, "points x lights");
  ExpectStatus(query(600000, {}).first, grpc::StatusCode::RESOURCE_EXHAUSTED, "points x lights");
  ExpectStatus(query(20000, {"scenes/query/lights/a"}).first, grpc::StatusCode::RESOURCE_EXHAUSTED,
               "points x light samples");
  // Within both: 16000 x 1024 = 16,384,000 rays <= 2^24 (the scene has no reference: all lit).
  const auto [ok, answer] = query(16000, {"scenes/query/lights/a", "scenes/query/lights/p"});
  ASSERT_TRUE(ok.ok()) << ok.error_message();
  ASSERT_EQ(answer.visibility_size(), 32000);
  EXPECT_EQ(answer.lights(0), "scenes/query/lights/a");
  for (float v : answer.visibility()) ASSERT_EQ(v, 1.0f);
  v1::DeleteSceneRequest del;
  del.set_name("scenes/query");
  v1::DeleteSceneResponse dr;
  EXPECT_TRUE(stub->DeleteScene(Ctx().get(), del, &dr).ok());
}

TEST_F(Errors, LightsAndViews) {
  auto stub = server_->Stub();
  (void)CreateScene(*stub, "empty");
  v1::CreateLightRequest create;
  create.set_parent("scenes/empty");
  create.set_light_id("k");
  *create.mutable_light() = PointLight(0, 0, std::numeric_limits<double>::quiet_NaN(), 1);
  v1::LightChange change;
  ExpectStatus(stub->CreateLight(Ctx().get(), create, &change), grpc::StatusCode::INVALID_ARGUMENT,
               "light.point.position");
  *create.mutable_light() = PointLight(0, 0, 1, -1);
  ExpectStatus(stub->CreateLight(Ctx().get(), create, &change), grpc::StatusCode::INVALID_ARGUMENT,
               "light.point.intensity");
  create.mutable_light()->Clear();
  ExpectStatus(stub->CreateLight(Ctx().get(), create, &change), grpc::StatusCode::INVALID_ARGUMENT,
               "light: one of point");
  v1::UpdateLightRequest update;
  *update.mutable_light() = PointLight(0, 0, 1, 1);
  update.mutable_light()->set_name("scenes/empty/lights/none");
  ExpectStatus(stub->UpdateLight(Ctx().get(), update, &change), grpc::StatusCode::NOT_FOUND,
               "scenes/empty/lights/none");

  v1::RenderViewRequest rv;
  rv.set_scene("scenes/empty");
  *rv.mutable_camera() = server::CameraToProto(synth_->refs[0].camera);
  v1::Frame frame;
  ExpectStatus(stub->RenderView(Ctx().get(), rv, &frame), grpc::StatusCode::FAILED_PRECONDITION,
               "no references");
  rv.mutable_settings()->set_jpeg_quality(101);
  ExpectStatus(stub->RenderView(Ctx().get(), rv, &frame), grpc::StatusCode::INVALID_ARGUMENT,
               "settings.jpeg_quality");
  rv.clear_settings();
  rv.mutable_settings()->set_mode(static_cast<v1::ViewMode>(7));
  ExpectStatus(stub->RenderView(Ctx().get(), rv, &frame), grpc::StatusCode::INVALID_ARGUMENT,
               "settings.mode");
  rv.clear_settings();
  rv.mutable_settings()->set_splat(static_cast<v1::Splat>(5));
  ExpectStatus(stub->RenderView(Ctx().get(), rv, &frame), grpc::StatusCode::INVALID_ARGUMENT,
               "settings.splat");
  rv.clear_settings();
  rv.mutable_camera()->set_height(0);
  ExpectStatus(stub->RenderView(Ctx().get(), rv, &frame), grpc::StatusCode::INVALID_ARGUMENT,
               "camera.height");

  v1::QueryVisibilityRequest q;
  q.set_parent("scenes/empty");
  v1::QueryVisibilityResponse qr;
  ExpectStatus(stub->QueryVisibility(Ctx().get(), q, &qr), grpc::StatusCode::INVALID_ARGUMENT,
               "points");
  v1::GetVisibilityMaskRequest m;
  m.set_reference("scenes/empty/references/x");
  m.set_light("scenes/other/lights/y");
  v1::VisibilityMask mask;
  ExpectStatus(stub->GetVisibilityMask(Ctx().get(), m, &mask), grpc::StatusCode::INVALID_ARGUMENT,
               "light");
  // Missing resources are named in full, as the API names them.
  m.set_light("scenes/empty/lights/y");
  ExpectStatus(stub->GetVisibilityMask(Ctx().get(), m, &mask), grpc::StatusCode::NOT_FOUND,
               "reference \"scenes/empty/references/x\" not found");
  q.add_points();
  q.add_lights("scenes/empty/lights/y");
  ExpectStatus(stub->QueryVisibility(Ctx().get(), q, &qr), grpc::StatusCode::NOT_FOUND,
               "light \"scenes/empty/lights/y\" not found");

  // StreamViews: the first message needs a camera; a second viewer is over --max-viewers=1.
  {
    auto ctx = Ctx();
    auto stream = stub->StreamViews(ctx.get());
    v1::ViewRequest req;
    req.set_scene("scenes/empty");
    stream->Write(req);
    v1::ViewResponse resp;
    while (stream->Read(&resp)) {
    }
    ExpectStatus(stream->Finish(), grpc::StatusCode::INVALID_ARGUMENT, "camera");
  }
  // The stream above held a viewer slot from its opening until it ended.
  ASSERT_TRUE(
      WaitForStats(*stub, [](const v1::ServerStats& st) { return st.active_viewers() == 0; }));
  {
    auto ctx1 = Ctx(), ctx2 = Ctx(), ctx3 = Ctx();
    auto s1 = stub->StreamViews(ctx1.get());
    v1::ViewRequest req;
    req.set_scene("scenes/up");  // has a reference (Uploads test) or fails NOT_FOUND/RENDER: fine
    *req.mutable_camera() = server::CameraToProto(synth_->refs[0].camera);
    req.mutable_settings()->set_refine_delay_ms(-1);
    s1->Write(req);
    // Wait until the first viewer is admitted.
    ASSERT_TRUE(
        WaitForStats(*stub, [](const v1::ServerStats& st) { return st.active_viewers() >= 1; }));
    v1::ViewRequest req2 = req;
    req2.set_scene("scenes/empty");
    auto s2 = stub->StreamViews(ctx2.get());
    s2->Write(req2);
    v1::ViewResponse resp;
    while (s2->Read(&resp)) {
    }
    ExpectStatus(s2->Finish(), grpc::StatusCode::RESOURCE_EXHAUSTED, "--max-viewers");
    // Refused at the opening, before any message: a silent stream cannot hold the server waiting.
    auto s3 = stub->StreamViews(ctx3.get());
    while (s3->Read(&resp)) {
    }
    ExpectStatus(s3->Finish(), grpc::StatusCode::RESOURCE_EXHAUSTED, "--max-viewers");
    ctx1->TryCancel();
    while (s1->Read(&resp)) {
    }
    (void)s1->Finish();
  }
}

TEST_F(Errors, ClientExitCodes) {
  ClientRun run = RunClient(*server_, "scenes get missing");
  EXPECT_EQ(run.exit_code, 1) << run.output;
  EXPECT_NE(run.output.find("NOT_FOUND"), std::string::npos) << run.output;
  run = RunClient(*server_, "frobnicate");
  EXPECT_EQ(run.exit_code, 2) << run.output;
  run = RunClient(*server_, "upload a /nonexistent/file.exr");
  EXPECT_EQ(run.exit_code, 3) << run.output;
  // Misspelt choices are usage errors (they used to fall back to the default silently).
  run = RunClient(*server_, "render empty --ref=x --out=f.png --hole-fill=neareset");
  EXPECT_EQ(run.exit_code, 2) << run.output;
  EXPECT_NE(run.output.find("--hole-fill=background|nearest|inpaint"), std::string::npos)
      << run.output;
  run = RunClient(*server_, "stream empty --ref=x --encoding=jpg");
  EXPECT_EQ(run.exit_code, 2) << run.output;
  EXPECT_NE(run.output.find("--encoding=jpeg|png|raw|exr"), std::string::npos) << run.output;
  // Numbers too: atoi/atof made "abc", a decimal comma or a missing value 0 (one frame, a radius
  // 0 = a point light, a deadline in the past) and the command went on, exit 0.
  for (const auto& [args, flag] : std::vector<std::pair<std::string, std::string>>{
           {"stream empty --ref=x --frames=abc", "--frames: expected an integer in [1, 1e+07]"},
           {"stream empty --ref=x --frames", "--frames: expected an integer"},
           {"light add empty l --area-sphere=0,0,3 --radius=0,5", "--radius: expected a number"},
           {"light add empty l --area-sphere=0,0,3 --samples=2.5",
            "--samples: expected an integer"},
           {"--timeout=1e10 scenes list", "--timeout: expected a number in [0.1, 86400]"}}) {
    run = RunClient(*server_, args);
    EXPECT_EQ(run.exit_code, 2) << args << ": " << run.output;
    EXPECT_NE(run.output.find(flag), std::string::npos) << args << ": " << run.output;
  }
  // Two paths, one id (ids are sanitised file names): refused before anything is uploaded (the
  // second upload failed, or with --request-id was answered with the first image, after the
  // first had gone up).
  {
    const std::string dir = TempDir("dupids");
    std::filesystem::create_directories(dir + "/x");
    std::filesystem::create_directories(dir + "/y");
    std::ofstream(dir + "/x/Ref0.exr") << "x";
    std::ofstream(dir + "/y/ref0.exr") << "y";
    run = RunClient(*server_, "upload a " + dir + "/x/Ref0.exr " + dir + "/y/ref0.exr");
    EXPECT_EQ(run.exit_code, 2) << run.output;
    EXPECT_NE(run.output.find("two of the paths give the reference id \"ref0\""), std::string::npos)
        << run.output;
  }
  ClientRun down;
  {
    const std::string cmd =
        std::string(RELIGHT_CLIENT_PATH) + " --server=127.0.0.1:1 --timeout=2 scenes list 2>&1";
    FILE* p = popen(cmd.c_str(), "r");
    char buf[1024];
    while (fgets(buf, sizeof(buf), p)) down.output += buf;
    const int status = pclose(p);
    down.exit_code = WEXITSTATUS(status);
  }
  EXPECT_EQ(down.exit_code, 4) << down.output;
}

// A server that takes the view stream and never sends a frame: `relight stream` ends at its
// --timeout (exit 1, saying so) instead of waiting for ever (the stream has no deadline).
TEST(ClientStream, SilentViewStreamEndsAtTheTimeout) {
  struct Silent final : v1::Relight::Service {
    grpc::Status StreamViews(
        grpc::ServerContext*,
        grpc::ServerReaderWriter<v1::ViewResponse, v1::ViewRequest>* stream) override {
      v1::ViewRequest in;
      while (stream->Read(&in)) {  // reads until the client goes away, answers nothing
      }
      return grpc::Status::OK;
    }
  } silent;
  int port = 0;
  grpc::ServerBuilder builder;
  builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
  builder.RegisterService(&silent);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  ASSERT_TRUE(server && port > 0);
  const std::string camera_path = (std::filesystem::temp_directory_path() /
                                   ("silent_cam_" + std::to_string(getpid()) + ".json"))
                                      .string();
  {
    StatusOr<Camera> cam = Camera::LookAt(32, 24, 50, {0, 0, -3}, {0, 0, 0}, {0, -1, 0});
    ASSERT_TRUE(cam.ok());
    std::ofstream(camera_path) << CameraToJson(*cam);
  }
  const auto t0 = std::chrono::steady_clock::now();
  const std::string cmd = std::string(RELIGHT_CLIENT_PATH) +
                          " --server=127.0.0.1:" + std::to_string(port) +
                          " --timeout=1 stream s --camera=" + camera_path + " --frames=3 2>&1";
  std::string output;
  FILE* p = popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  char buf[1024];
  while (fgets(buf, sizeof(buf), p)) output += buf;
  const int status = pclose(p);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  server->Shutdown();
  std::filesystem::remove(camera_path);
  EXPECT_EQ(WEXITSTATUS(status), 1) << output;
  EXPECT_NE(output.find("no message from the server for 1 s"), std::string::npos) << output;
  EXPECT_LT(seconds, 10.0) << output;
}

TEST(Auth, TokenRequired) {
  auto server = Relightd::Start({"--threads=1", "--auth-token=s3cret"});
  ASSERT_TRUE(server);
  auto creds = grpc::experimental::LocalCredentials(LOCAL_TCP);
  auto stub = server->Stub(creds);
  v1::ListScenesResponse resp;
  grpc::Status s = stub->ListScenes(Ctx().get(), {}, &resp);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAUTHENTICATED) << s.error_message();
  auto wrong = Ctx();
  wrong->AddMetadata("authorization", "Bearer nope");
  s = stub->ListScenes(wrong.get(), {}, &resp);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAUTHENTICATED) << s.error_message();
  auto right = Ctx();
  right->AddMetadata("authorization", "Bearer s3cret");
  s = stub->ListScenes(right.get(), {}, &resp);
  EXPECT_TRUE(s.ok()) << s.error_message();
  ClientRun run = RunClient(*server, "--token=s3cret scenes list");
  EXPECT_EQ(run.exit_code, 0) << run.output;
  run = RunClient(*server, "--token=bad scenes list");
  EXPECT_EQ(run.exit_code, 1) << run.output;
  EXPECT_NE(run.output.find("UNAUTHENTICATED"), std::string::npos) << run.output;
}

// A header beyond --max-upload-inflight-mb (counting the uploads held in memory) is
// RESOURCE_EXHAUSTED; once the holder is cancelled nothing is counted as in flight. (No idle
// timeout here: the holder stays until cancelled, whatever the machine's speed.)
TEST(UploadLimits, InflightBytesAreBounded) {
  auto server =
      Relightd::Start({"--threads=2", "--upload-idle-timeout-s=0", "--max-upload-inflight-mb=1"});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  SynthRefs synth = MakeTeapotRefs(1, 64);
  const std::string& bytes = synth.exr[0];
  ASSERT_LT(bytes.size(), 1u << 19);  // half the budget
  ASSERT_TRUE(CreateScene(*stub, "s").ok());
  ASSERT_TRUE(CreateScene(*stub, "t").ok());
  auto actx = Ctx();
  auto a = BeginUpload(*stub, actx.get(), MakeHeader("s", "r0", bytes, synth.refs[0].camera));
  ASSERT_TRUE(WaitForStats(
      *stub, [&](const v1::ServerStats& st) { return st.upload_bytes_inflight() > 0; }));
  // 1 MiB declared, on top of A's bytes: over the 1 MiB budget.
  const std::string big(1 << 20, 'x');
  ExpectStatus(Upload(*stub, MakeHeader("t", "r0", big, synth.refs[0].camera), big).status,
               grpc::StatusCode::RESOURCE_EXHAUSTED, "--max-upload-inflight-mb");
  actx->TryCancel();
  v1::UploadReferenceResponse resp;
  while (a->Read(&resp)) {
  }
  (void)a->Finish();
  EXPECT_TRUE(WaitForStats(*stub, [](const v1::ServerStats& st) {
    return st.upload_bytes_inflight() == 0 && st.active_uploads() == 0;
  }));
  UploadResult ok = Upload(*stub, MakeHeader("t", "r0", bytes, synth.refs[0].camera), bytes);
  EXPECT_TRUE(ok.status.ok()) << ok.status.error_message();
}

// A stream silent for --upload-idle-timeout-s ends DEADLINE_EXCEEDED (the server's, not the
// client's 10 s deadline) and frees its slot: with --max-references=1 the next upload to that
// scene succeeds.
TEST(UploadLimits, IdleStreamsEndAndFreeTheirSlot) {
  auto server = Relightd::Start({"--threads=2", "--max-references=1", "--upload-idle-timeout-s=1"});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  SynthRefs synth = MakeTeapotRefs(1, 64);
  const std::string& bytes = synth.exr[0];
  ASSERT_TRUE(CreateScene(*stub, "s").ok());
  auto actx = Ctx(10);
  auto a = BeginUpload(*stub, actx.get(), MakeHeader("s", "r0", bytes, synth.refs[0].camera));
  v1::UploadReferenceResponse resp;
  while (a->Read(&resp)) {
  }
  ExpectStatus(a->Finish(), grpc::StatusCode::DEADLINE_EXCEEDED, "--upload-idle-timeout-s");
  UploadResult ok = Upload(*stub, MakeHeader("s", "r1", bytes, synth.refs[0].camera), bytes);
  EXPECT_TRUE(ok.status.ok()) << ok.status.error_message();
  EXPECT_TRUE(WaitForStats(*stub, [](const v1::ServerStats& st) {
    return st.upload_bytes_inflight() == 0 && st.active_uploads() == 0;
  }));
}

// Empty chunks are no progress: a stream that sends only those ends at the idle timeout like a
// silent one (before, every message reset the clock, so a trickle of empty chunks held a slot and
// its admitted bytes forever), also after the last byte. Small chunks that add up to 64 KiB per
// period keep it alive.
TEST(UploadLimits, EmptyChunksDoNotKeepAStreamAlive) {
  auto server = Relightd::Start({"--threads=2", "--upload-idle-timeout-s=1"});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  SynthRefs synth = MakeTeapotRefs(1, 384);
  const std::string& bytes = synth.exr[0];
  ASSERT_GT(bytes.size(), 2u * 64 * 1024);  // more than one period of small chunks
  ASSERT_TRUE(CreateScene(*stub, "s").ok());
  {
    auto ctx = Ctx(20);
    auto a = BeginUpload(*stub, ctx.get(), MakeHeader("s", "r0", bytes, synth.refs[0].camera));
    v1::UploadReferenceRequest empty;
    empty.set_chunk("");
    // Three idle periods of empty chunks, then the half-close: the server ended the stream at
    // its idle timeout (before: it was still open, and the half-close ended it DATA_LOSS, the
    // declared bytes missing).
    const auto t0 = std::chrono::steady_clock::now();
    while (std::chrono::steady_clock::now() - t0 < std::chrono::seconds(3) && a->Write(empty))
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    a->WritesDone();
    v1::UploadReferenceResponse resp;
    while (a->Read(&resp)) {
    }
    ExpectStatus(a->Finish(), grpc::StatusCode::DEADLINE_EXCEEDED, "--upload-idle-timeout-s");
  }
  // All the bytes, then only empty chunks and no half-close: the server ends the stream at its
  // idle timeout while the empty chunks go on (before, after the last byte they met the size test
  // and kept the stream open for as long as they came).
  {
    auto ctx = Ctx(20);
    auto a = BeginUpload(*stub, ctx.get(), MakeHeader("s", "r0", bytes, synth.refs[0].camera));
    ASSERT_TRUE(SendChunks(*a, bytes));
    const auto t0 = std::chrono::steady_clock::now();
    auto ended = std::async(std::launch::async, [&] {
      v1::UploadReferenceResponse resp;
      while (a->Read(&resp)) {
      }
      return std::chrono::steady_clock::now() - t0;
    });
    v1::UploadReferenceRequest empty;
    empty.set_chunk("");
    while (std::chrono::steady_clock::now() - t0 < std::chrono::seconds(5) &&
           ended.wait_for(std::chrono::milliseconds(200)) != std::future_status::ready)
      if (!a->Write(empty)) break;
    EXPECT_LT(ended.get(), std::chrono::seconds(3)) << "the empty chunks kept the stream open";
    ExpectStatus(a->Finish(), grpc::StatusCode::DEADLINE_EXCEEDED, "--upload-idle-timeout-s");
  }
  // 32 KiB every 0.2 s is 160 KiB per second: progress; the upload completes after 1+ s.
  auto ctx = Ctx(60);
  auto b = BeginUpload(*stub, ctx.get(), MakeHeader("s", "r1", bytes, synth.refs[0].camera));
  constexpr size_t kSmall = 32 * 1024;
  bool written = true;
  for (size_t off = 0; off < bytes.size() && written; off += kSmall) {
    v1::UploadReferenceRequest m;
    m.set_chunk(bytes.substr(off, kSmall));
    written = b->Write(m);
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  EXPECT_TRUE(written);
  b->WritesDone();
  v1::UploadReferenceResponse resp;
  bool created = false;
  while (b->Read(&resp)) created = created || resp.has_reference();
  const grpc::Status s = b->Finish();
  EXPECT_TRUE(s.ok()) << s.error_message();
  EXPECT_TRUE(created);
}

// A view stream that never sends its first message ends DEADLINE_EXCEEDED after
// --viewer-open-timeout-s and frees its --max-viewers slot; the next viewer is admitted.
TEST(ViewerLimits, SilentStreamEndsAndFreesItsSlot) {
  auto server =
      Relightd::Start({"--threads=2", "--demo", "--max-viewers=1", "--viewer-open-timeout-s=1"});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  auto silent_ctx = Ctx(10);
  auto silent = stub->StreamViews(silent_ctx.get());
  v1::ViewResponse resp;
  while (silent->Read(&resp)) {
  }
  ExpectStatus(silent->Finish(), grpc::StatusCode::DEADLINE_EXCEEDED, "--viewer-open-timeout-s");
  ASSERT_TRUE(
      WaitForStats(*stub, [](const v1::ServerStats& st) { return st.active_viewers() == 0; }));
  const std::vector<v1::Reference> refs = ListReferences(*stub, "teapot");
  ASSERT_FALSE(refs.empty());
  auto ctx = Ctx(10);
  auto viewer = stub->StreamViews(ctx.get());
  v1::ViewRequest open;
  open.set_scene("scenes/teapot");
  *open.mutable_camera() = refs[0].camera();
  ASSERT_TRUE(viewer->Write(open));
  bool frame = false;
  while (!frame && viewer->Read(&resp)) frame = resp.has_frame();
  EXPECT_TRUE(frame);
  viewer->WritesDone();
  while (viewer->Read(&resp)) {
  }
  EXPECT_TRUE(viewer->Finish().ok());
}

// Lights are bounded per scene (--max-lights) and counted in the memory estimate (16 bytes per
// reference pixel per light, docs/api.md): a light beyond either is RESOURCE_EXHAUSTED naming the
// flag, and nothing else changes; a deleted light frees its slot.
TEST(LightLimits, CountAndMemoryAreBounded) {
  SynthRefs synth = MakeTeapotRefs(1, 64);
  const std::string& bytes = synth.exr[0];
  auto create = [](v1::Relight::Stub& stub, const std::string& id) {
    v1::CreateLightRequest req;
    req.set_parent("scenes/s");
    req.set_light_id(id);
    *req.mutable_light() = PointLight(0, 0, 5, 1);
    v1::LightChange change;
    return stub.CreateLight(Ctx().get(), req, &change);
  };
  {
    auto server = Relightd::Start({"--threads=2", "--max-lights=2"});
    ASSERT_TRUE(server);
    auto stub = server->Stub();
    ASSERT_TRUE(CreateScene(*stub, "s").ok());
    ASSERT_TRUE(create(*stub, "a").ok());
    ASSERT_TRUE(create(*stub, "b").ok());
    ExpectStatus(create(*stub, "c"), grpc::StatusCode::RESOURCE_EXHAUSTED, "--max-lights 2");
    v1::DeleteLightRequest del;
    del.set_name("scenes/s/lights/a");
    v1::DeleteLightResponse empty;
    ASSERT_TRUE(stub->DeleteLight(Ctx().get(), del, &empty).ok());
    EXPECT_TRUE(create(*stub, "c").ok());
  }
  {
    // 64 x 64 pixels: the reference is estimated at 256 x 4096 bytes = 1 MiB, exactly the limit;
    // one light more needs 64 KiB.
    auto server = Relightd::Start({"--threads=2", "--max-memory-mb=1"});
    ASSERT_TRUE(server);
    auto stub = server->Stub();
    ASSERT_TRUE(CreateScene(*stub, "s").ok());
    UploadResult up = Upload(*stub, MakeHeader("s", "r0", bytes, synth.refs[0].camera), bytes);
    ASSERT_TRUE(up.status.ok()) << up.status.error_message();
    ExpectStatus(create(*stub, "a"), grpc::StatusCode::RESOURCE_EXHAUSTED, "--max-memory-mb 1");
    v1::ServerStats stats;
    ASSERT_TRUE(stub->GetServerStats(Ctx().get(), {}, &stats).ok());
    EXPECT_EQ(stats.memory_bytes(), 1 << 20);
    v1::ListLightsRequest list;
    list.set_parent("scenes/s");
    v1::ListLightsResponse lights;
    ASSERT_TRUE(stub->ListLights(Ctx().get(), list, &lights).ok());
    EXPECT_EQ(lights.lights_size(), 0);
  }
}

}  // namespace
}  // namespace relight::testing
