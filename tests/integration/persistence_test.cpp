// A restart keeps scenes, references and lights; kill -9 during an upload leaves no partial
// reference; SIGTERM shuts down gracefully (exit 0).
#include <filesystem>
#include <fstream>

#include "tests/integration/relightd_process.h"

namespace relight::testing {
namespace {

namespace fs = std::filesystem;

TEST(Persistence, RestartKeepsScenesAndKillDuringUploadLeavesNothing) {
  const std::string dir = TempDir("data");
  SynthRefs synth = MakeTeapotRefs(2, 64);
  std::string frame_before;
  {
    auto server = Relightd::Start({"--threads=2", "--data-dir=" + dir});
    ASSERT_TRUE(server);
    auto stub = server->Stub();
    ASSERT_TRUE(CreateScene(*stub, "kept").ok());
    UploadResult up =
        Upload(*stub, MakeHeader("kept", "r0", synth.exr[0], synth.refs[0].camera), synth.exr[0]);
    ASSERT_TRUE(up.status.ok()) << up.status.error_message();
    v1::CreateLightRequest cl;
    cl.set_parent("scenes/kept");
    cl.set_light_id("key");
    *cl.mutable_light() = PointLight(1.5, -1, 2.5, 15);
    v1::LightChange ch;
    ASSERT_TRUE(stub->CreateLight(Ctx().get(), cl, &ch).ok());
    v1::RenderViewRequest rv;
    rv.set_scene("scenes/kept");
    *rv.mutable_camera() = server::CameraToProto(synth.refs[1].camera);
    rv.mutable_settings()->set_encoding(v1::ENCODING_RAW);
    v1::Frame f;
    ASSERT_TRUE(stub->RenderView(Ctx().get(), rv, &f).ok());
    frame_before = f.data();
    EXPECT_EQ(server->Stop(SIGTERM), 0) << server->Log();
  }
  {
    auto server = Relightd::Start({"--threads=2", "--data-dir=" + dir});
    ASSERT_TRUE(server);
    auto stub = server->Stub();
    v1::GetSceneRequest gs;
    gs.set_name("scenes/kept");
    v1::Scene scene;
    grpc::Status s = stub->GetScene(Ctx().get(), gs, &scene);
    ASSERT_TRUE(s.ok()) << s.error_message();
    EXPECT_EQ(scene.reference_count(), 1);
    EXPECT_EQ(scene.light_count(), 1);
    v1::RenderViewRequest rv;
    rv.set_scene("scenes/kept");
    *rv.mutable_camera() = server::CameraToProto(synth.refs[1].camera);
    rv.mutable_settings()->set_encoding(v1::ENCODING_RAW);
    v1::Frame f;
    ASSERT_TRUE(stub->RenderView(Ctx().get(), rv, &f).ok());
    EXPECT_EQ(f.data(), frame_before) << "the reloaded scene renders differently";

    // Half an upload, then kill -9.
    auto ctx = Ctx();
    auto stream = BeginUpload(*stub, ctx.get(),
                              MakeHeader("kept", "half", synth.exr[1], synth.refs[1].camera));
    ASSERT_TRUE(SendChunks(*stream, synth.exr[1].substr(0, synth.exr[1].size() / 2)));
    // The server holds the partial upload, or the kill would test nothing.
    ASSERT_TRUE(WaitForStats(*stub, [](const v1::ServerStats& st) {
      return st.active_uploads() == 1 && st.upload_bytes_inflight() > 0;
    })) << server->Log();
    EXPECT_EQ(server->Stop(SIGKILL), 128 + SIGKILL);
  }
  {
    auto server = Relightd::Start({"--threads=2", "--data-dir=" + dir});
    ASSERT_TRUE(server);
    auto stub = server->Stub();
    v1::ListReferencesRequest lr;
    lr.set_parent("scenes/kept");
    v1::ListReferencesResponse refs;
    ASSERT_TRUE(stub->ListReferences(Ctx().get(), lr, &refs).ok());
    ASSERT_EQ(refs.references_size(), 1);
    EXPECT_EQ(refs.references(0).name(), "scenes/kept/references/r0");
    for (const auto& e : fs::recursive_directory_iterator(dir)) {
      const std::string name = e.path().filename().string();
      EXPECT_EQ(name.find("half"), std::string::npos) << e.path();
      EXPECT_EQ(name.find(".tmp"), std::string::npos) << e.path();
    }
    // Deleting the scene removes it from disk too.
    v1::DeleteSceneRequest del;
    del.set_name("scenes/kept");
    v1::DeleteSceneResponse dr;
    ASSERT_TRUE(stub->DeleteScene(Ctx().get(), del, &dr).ok());
    EXPECT_FALSE(fs::exists(fs::path(dir) / "scenes" / "kept"));
  }
  fs::remove_all(dir);
}

// The client cancels after every byte arrived, while the server preprocesses (1024^2: hundreds of
// milliseconds): the stream ends CANCELLED, no reference appears in memory or on disk, and the
// same request id uploads afresh.
TEST(Persistence, CancelDuringPreprocessingLeavesNothing) {
  const std::string dir = TempDir("data");
  SynthRefs synth = MakeTeapotRefs(1, 1024);
  auto server = Relightd::Start({"--threads=2", "--data-dir=" + dir});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  ASSERT_TRUE(CreateScene(*stub, "c").ok());
  v1::UploadHeader header = MakeHeader("c", "big", synth.exr[0], synth.refs[0].camera);
  header.set_request_id("upload-1");
  {
    auto ctx = Ctx();
    auto stream = BeginUpload(*stub, ctx.get(), header);
    ASSERT_TRUE(SendChunks(*stream, synth.exr[0]));
    ASSERT_TRUE(stream->WritesDone());
    v1::UploadReferenceResponse resp;
    ASSERT_TRUE(stream->Read(&resp));  // the first progress: the bytes are verified
    ASSERT_TRUE(resp.has_progress());
    ASSERT_NE(resp.progress().stage(), v1::PREPROCESS_STAGE_DONE) << "preprocessing too fast";
    ctx->TryCancel();
    while (stream->Read(&resp)) {
    }
    EXPECT_EQ(stream->Finish().error_code(), grpc::StatusCode::CANCELLED);
  }
  // Until the server's commit has given up.
  ASSERT_TRUE(
      WaitForStats(*stub, [](const v1::ServerStats& st) { return st.active_uploads() == 0; }));
  EXPECT_EQ(ListReferences(*stub, "c").size(), 0u) << "a cancelled upload landed";
  for (const auto& e : fs::recursive_directory_iterator(dir))
    EXPECT_EQ(e.path().filename().string().find("big"), std::string::npos) << e.path();
  EXPECT_NE(server->Log().find("cancelled"), std::string::npos) << server->Log();
  // The request id was not consumed: the retry preprocesses and lands.
  UploadResult retry = Upload(*stub, header, synth.exr[0], 1 << 20);
  ASSERT_TRUE(retry.status.ok()) << retry.status.error_message();
  EXPECT_EQ(retry.reference.name(), "scenes/c/references/big");
  EXPECT_FALSE(retry.progress.empty());
  EXPECT_EQ(ListReferences(*stub, "c").size(), 1u);
  EXPECT_EQ(server->Stop(SIGTERM), 0);
  fs::remove_all(dir);
}

// A reload applies the server's configured limits (not the defaults): with --max-image-pixels
// lowered below a stored reference it is skipped with a warning naming the flag, and it is back
// after a restart with the limit raised again (nothing is deleted).
TEST(Persistence, ReloadAppliesTheConfiguredLimits) {
  const std::string dir = TempDir("limits");
  SynthRefs synth = MakeTeapotRefs(1, 64);  // 4096 pixels
  auto reference_count = [&](const std::vector<std::string>& flags, std::string* log) {
    std::vector<std::string> args = {"--threads=2", "--data-dir=" + dir};
    args.insert(args.end(), flags.begin(), flags.end());
    auto server = Relightd::Start(args);
    if (!server) return -1;
    auto stub = server->Stub();
    v1::GetSceneRequest gs;
    gs.set_name("scenes/big");
    v1::Scene scene;
    if (!stub->GetScene(Ctx().get(), gs, &scene).ok()) return -2;
    if (log != nullptr) *log = server->Log();
    return static_cast<int>(scene.reference_count());
  };
  {
    auto server = Relightd::Start({"--threads=2", "--data-dir=" + dir, "--max-image-pixels=4096"});
    ASSERT_TRUE(server);
    auto stub = server->Stub();
    ASSERT_TRUE(CreateScene(*stub, "big").ok());
    UploadResult up =
        Upload(*stub, MakeHeader("big", "r0", synth.exr[0], synth.refs[0].camera), synth.exr[0]);
    ASSERT_TRUE(up.status.ok()) << up.status.error_message();
    EXPECT_EQ(server->Stop(SIGTERM), 0) << server->Log();
  }
  std::string log;
  EXPECT_EQ(reference_count({"--max-image-pixels=4095"}, &log), 0);
  EXPECT_NE(log.find("--max-image-pixels"), std::string::npos) << log;
  EXPECT_EQ(reference_count({"--max-image-pixels=4096"}, nullptr), 1);
}

// DeleteScene while an upload is being preprocessed (at its first progress message past decoding)
// waits for the upload's commit and then deletes its files too: the upload ends OK (it came
// first) or NOT_FOUND, and a new scene with the same id has no reference, before and after a
// restart (the commit used to write the reference into the deleted scene's directory, where the
// new scene found it).
TEST(Persistence, DeleteSceneDuringAnUploadLeavesNoGhostReference) {
  const std::string dir = TempDir("ghost");
  SynthRefs synth = MakeTeapotRefs(1, 512);
  {
    auto server = Relightd::Start({"--threads=2", "--data-dir=" + dir});
    ASSERT_TRUE(server);
    auto stub = server->Stub();
    ASSERT_TRUE(CreateScene(*stub, "same").ok());
    auto ctx = Ctx();
    auto stream =
        BeginUpload(*stub, ctx.get(), MakeHeader("same", "r0", synth.exr[0], synth.refs[0].camera));
    ASSERT_TRUE(SendChunks(*stream, synth.exr[0]));
    stream->WritesDone();
    v1::UploadReferenceResponse resp;
    bool progressed = false;
    // Wait for preprocessing proper (past decode: the reference is being added to the scene).
    while (!progressed && stream->Read(&resp))
      progressed = resp.has_progress() && resp.progress().stage() >= v1::PREPROCESS_STAGE_SEGMENT;
    ASSERT_TRUE(progressed);
    v1::DeleteSceneRequest del;
    del.set_name("scenes/same");
    v1::DeleteSceneResponse dr;
    const grpc::Status deleted = stub->DeleteScene(Ctx().get(), del, &dr);
    ASSERT_TRUE(deleted.ok()) << deleted.error_message();
    while (stream->Read(&resp)) {
    }
    const grpc::Status up = stream->Finish();
    EXPECT_TRUE(up.ok() || up.error_code() == grpc::StatusCode::NOT_FOUND) << up.error_message();
    ASSERT_TRUE(CreateScene(*stub, "same").ok());
    EXPECT_TRUE(ListReferences(*stub, "same").empty());
    EXPECT_EQ(server->Stop(SIGTERM), 0) << server->Log();
  }
  auto server = Relightd::Start({"--threads=2", "--data-dir=" + dir});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  v1::GetSceneRequest gs;
  gs.set_name("scenes/same");
  v1::Scene scene;
  const grpc::Status got = stub->GetScene(Ctx().get(), gs, &scene);
  ASSERT_TRUE(got.ok()) << got.error_message();
  EXPECT_EQ(scene.reference_count(), 0) << server->Log();
}

// DeleteScene between an upload's header and its bytes: the upload then ends NOT_FOUND (its
// commit finds the scene deleted) and costs the server nothing: with one pool thread, a later
// upload still completes. (That NOT_FOUND path used to deadlock its pool thread.)
TEST(Persistence, DeleteSceneDuringAnUploadKeepsThePoolServing) {
  const std::string dir = TempDir("decode");
  SynthRefs synth = MakeTeapotRefs(1, 64);
  auto server = Relightd::Start({"--threads=1", "--data-dir=" + dir});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  for (int round = 0; round < 3; ++round) {
    ASSERT_TRUE(CreateScene(*stub, "gone").ok());
    auto ctx = Ctx();
    auto stream =
        BeginUpload(*stub, ctx.get(), MakeHeader("gone", "r0", synth.exr[0], synth.refs[0].camera));
    ASSERT_TRUE(WaitForStats(*stub, [](const v1::ServerStats& st) {
      return st.upload_bytes_inflight() > 0;  // the header is in: the upload holds its slot
    }));
    v1::DeleteSceneRequest del;
    del.set_name("scenes/gone");
    v1::DeleteSceneResponse dr;
    ASSERT_TRUE(stub->DeleteScene(Ctx().get(), del, &dr).ok());
    ASSERT_TRUE(SendChunks(*stream, synth.exr[0]));
    stream->WritesDone();
    v1::UploadReferenceResponse resp;
    while (stream->Read(&resp)) {
    }
    const grpc::Status up = stream->Finish();
    EXPECT_EQ(up.error_code(), grpc::StatusCode::NOT_FOUND) << up.error_message();
  }
  ASSERT_TRUE(CreateScene(*stub, "after").ok());
  UploadResult later =
      Upload(*stub, MakeHeader("after", "r0", synth.exr[0], synth.refs[0].camera), synth.exr[0]);
  EXPECT_TRUE(later.status.ok()) << later.status.error_message() << server->Log();
}

// A reference whose files cannot be written (here: "references" is a regular file) fails the
// upload, and the reference, which the scene had already published and announced, is taken
// back and announced as removed: a watcher sees REFERENCE_ADDED then REFERENCE_REMOVED, and the
// scene lists no reference.
TEST(Persistence, FailedSaveTakesTheReferenceBackAndSaysSo) {
  const std::string dir = TempDir("data");
  SynthRefs synth = MakeTeapotRefs(1, 32);
  auto server = Relightd::Start({"--threads=2", "--data-dir=" + dir});
  ASSERT_TRUE(server);
  auto stub = server->Stub();
  ASSERT_TRUE(CreateScene(*stub, "s").ok());
  const fs::path refs = fs::path(dir) / "scenes" / "s" / "references";
  fs::remove_all(refs);
  { std::ofstream(refs.string()) << "not a directory"; }
  ASSERT_TRUE(fs::is_regular_file(refs));
  auto wctx = Ctx(60);
  v1::WatchSceneRequest wreq;
  wreq.set_name("scenes/s");
  auto watch = stub->WatchScene(wctx.get(), wreq);
  ASSERT_TRUE(
      WaitForStats(*stub, [](const v1::ServerStats& st) { return st.active_watchers() == 1; }));
  UploadResult up =
      Upload(*stub, MakeHeader("s", "r0", synth.exr[0], synth.refs[0].camera), synth.exr[0]);
  ASSERT_FALSE(up.status.ok());
  // The error says what failed, not where the server keeps its files.
  EXPECT_EQ(up.status.error_message().find(dir), std::string::npos) << up.status.error_message();
  std::vector<v1::SceneEvent::Kind> kinds;
  v1::SceneEvent ev;
  while (kinds.size() < 2 && watch->Read(&ev))
    if (ev.resource() == "scenes/s/references/r0") kinds.push_back(ev.kind());
  ASSERT_EQ(kinds.size(), 2u);
  EXPECT_EQ(kinds[0], v1::SceneEvent::KIND_REFERENCE_ADDED);
  EXPECT_EQ(kinds[1], v1::SceneEvent::KIND_REFERENCE_REMOVED);
  v1::ListReferencesRequest lr;
  lr.set_parent("scenes/s");
  v1::ListReferencesResponse refs_now;
  ASSERT_TRUE(stub->ListReferences(Ctx().get(), lr, &refs_now).ok());
  EXPECT_EQ(refs_now.references_size(), 0);
  wctx->TryCancel();
  (void)watch->Finish();
}

}  // namespace
}  // namespace relight::testing
