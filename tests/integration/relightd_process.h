// Test helpers for the integration suite: relightd as a real child process on port 0, a gRPC stub
// to it, the `relight` client binary, and synthetic reference uploads.
#pragma once

#include <fcntl.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "core/image_io.h"
#include "core/synth/ground_truth.h"
#include "core/synth/scenes.h"
#include "relight/v1/relight.grpc.pb.h"
#include "server/checksum.h"
#include "server/convert.h"

namespace relight::testing {

namespace v1 = relight::v1;

inline std::string TempDir(const std::string& tag) {
  std::string pattern =
      (std::filesystem::temp_directory_path() / ("relight-" + tag + "-XXXXXX")).string();
  char* made = mkdtemp(pattern.data());
  return made ? std::string(made) : std::string();
}

class Relightd {
 public:
  // Starts relightd with `args` (plus --listen=127.0.0.1:0) and waits for its "listening" line.
  static std::unique_ptr<Relightd> Start(std::vector<std::string> args) {
    auto d = std::unique_ptr<Relightd>(new Relightd());
    int out[2];
    if (pipe(out) != 0) return nullptr;
    d->log_ = TempDir("log") + "/relightd.log";
    args.insert(args.begin(), "--listen=127.0.0.1:0");
    args.insert(args.begin(), RELIGHTD_PATH);
    d->pid_ = fork();
    if (d->pid_ == 0) {
      dup2(out[1], 1);
      int err = open(d->log_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (err >= 0) dup2(err, 2);
      close(out[0]);
      std::vector<char*> argv;
      for (auto& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      execv(argv[0], argv.data());
      _exit(127);
    }
    close(out[1]);
    FILE* f = fdopen(out[0], "r");
    char line[512];
    const std::string prefix = "relightd listening on 127.0.0.1:";
    while (f && fgets(line, sizeof(line), f)) {
      std::string s(line);
      if (s.rfind(prefix, 0) == 0) {
        d->port_ = std::stoi(s.substr(prefix.size()));
        break;
      }
    }
    d->stdout_ = f;  // keep the pipe open: relightd must not get SIGPIPE / EPIPE
    if (d->port_ == 0) return nullptr;
    return d;
  }

  ~Relightd() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
    if (stdout_) fclose(stdout_);
  }

  int port() const { return port_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  const std::string& log_path() const { return log_; }

  // Sends `sig` and waits for the exit; returns the exit status (or 128 + signal).
  int Stop(int sig) {
    if (pid_ <= 0) return -1;
    kill(pid_, sig);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }

  std::unique_ptr<v1::Relight::Stub> Stub(
      std::shared_ptr<grpc::ChannelCredentials> creds = grpc::InsecureChannelCredentials()) const {
    grpc::ChannelArguments args;
    args.SetMaxReceiveMessageSize(64 * 1024 * 1024);
    return v1::Relight::NewStub(grpc::CreateCustomChannel(address(), creds, args));
  }

  std::string Log() const {
    FILE* f = fopen(log_.c_str(), "r");
    std::string out;
    if (!f) return out;
    char buf[4096];
    size_t n;
    while ((n = fread(buf, 1, sizeof(buf), f)) > 0) out.append(buf, n);
    fclose(f);
    return out;
  }

 private:
  Relightd() = default;
  pid_t pid_ = -1;
  int port_ = 0;
  FILE* stdout_ = nullptr;
  std::string log_;
};

struct ClientRun {
  int exit_code = -1;
  std::string output;  // stdout and stderr
};

// Runs the relight CLI against `server` with `args` (shell-quoted by the caller where needed).
inline ClientRun RunClient(const Relightd& server, const std::string& args) {
  const std::string cmd =
      std::string(RELIGHT_CLIENT_PATH) + " --server=" + server.address() + " " + args + " 2>&1";
  ClientRun run;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return run;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof(buf), p)) > 0) run.output.append(buf, n);
  const int status = pclose(p);
  run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return run;
}

inline std::unique_ptr<grpc::ClientContext> Ctx(double seconds = 60) {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(std::chrono::system_clock::now() +
                    std::chrono::milliseconds(static_cast<int64_t>(seconds * 1000)));
  return ctx;
}

// Ground-truth teapot references (EXR bytes, z-depth) from core/synth.
struct SynthRefs {
  SynthScene scene;
  std::vector<ReferenceImage> refs;
  std::vector<std::string> exr;
};

inline SynthRefs MakeTeapotRefs(int count, int size) {
  SynthRefs out;
  StatusOr<SynthScene> scene = MakeScene("teapot");
  EXPECT_TRUE(scene.ok()) << scene.status();
  out.scene = *scene;
  StatusOr<GroundTruth> truth = GroundTruth::Create(out.scene);
  EXPECT_TRUE(truth.ok()) << truth.status();
  for (const Camera& cam : ReferenceCameras(out.scene, count, size, size)) {
    ReferenceImage ref = truth->RenderReference(cam);
    StatusOr<std::string> bytes = WriteExrReference(ref);
    EXPECT_TRUE(bytes.ok()) << bytes.status();
    out.refs.push_back(std::move(ref));
    out.exr.push_back(*bytes);
  }
  return out;
}

inline v1::UploadHeader MakeHeader(const std::string& scene, const std::string& ref,
                                   const std::string& bytes, const Camera& camera) {
  v1::UploadHeader h;
  h.set_parent("scenes/" + scene);
  h.set_reference_id(ref);
  h.set_size_bytes(static_cast<int64_t>(bytes.size()));
  h.set_checksum_kind(v1::CHECKSUM_KIND_SHA256);
  h.set_checksum(server::Sha256(bytes));
  *h.mutable_camera() = server::CameraToProto(camera);
  h.set_depth_kind(v1::DEPTH_KIND_Z);
  h.set_format(v1::REFERENCE_FORMAT_EXR);
  return h;
}

struct UploadResult {
  grpc::Status status;
  std::vector<v1::UploadProgress> progress;
  v1::Reference reference;
};

using UploadStream =
    grpc::ClientReaderWriter<v1::UploadReferenceRequest, v1::UploadReferenceResponse>;

// An upload stream on `ctx` whose header is sent (false from Write: the stream is broken).
inline std::unique_ptr<UploadStream> BeginUpload(v1::Relight::Stub& stub, grpc::ClientContext* ctx,
                                                 const v1::UploadHeader& header) {
  auto stream = stub.UploadReference(ctx);
  v1::UploadReferenceRequest first;
  *first.mutable_header() = header;
  EXPECT_TRUE(stream->Write(first));
  return stream;
}

// Sends `bytes` in `chunk`-byte messages; false when a write fails.
inline bool SendChunks(UploadStream& stream, const std::string& bytes, size_t chunk = 1 << 20) {
  for (size_t off = 0; off < bytes.size(); off += chunk) {
    v1::UploadReferenceRequest m;
    m.set_chunk(bytes.substr(off, chunk));
    if (!stream.Write(m)) return false;
  }
  return true;
}

// Uploads `bytes` in `chunk`-byte messages with `header`.
inline UploadResult Upload(v1::Relight::Stub& stub, const v1::UploadHeader& header,
                           const std::string& bytes, size_t chunk = 64 * 1024) {
  UploadResult r;
  auto ctx = Ctx();
  auto stream = BeginUpload(stub, ctx.get(), header);
  SendChunks(*stream, bytes, chunk);
  stream->WritesDone();
  v1::UploadReferenceResponse resp;
  while (stream->Read(&resp)) {
    if (resp.has_progress()) r.progress.push_back(resp.progress());
    if (resp.has_reference()) r.reference = resp.reference();
  }
  r.status = stream->Finish();
  return r;
}

// Polls GetServerStats every 10 ms until `done` holds (true) or `tries` polls passed (false).
inline bool WaitForStats(v1::Relight::Stub& stub,
                         const std::function<bool(const v1::ServerStats&)>& done, int tries = 400) {
  for (int i = 0; i < tries; ++i) {
    v1::ServerStats st;
    if (stub.GetServerStats(Ctx().get(), {}, &st).ok() && done(st)) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

// The references of "scenes/{scene}" in the server's order; empty when the call fails.
inline std::vector<v1::Reference> ListReferences(v1::Relight::Stub& stub,
                                                 const std::string& scene) {
  v1::ListReferencesRequest req;
  req.set_parent("scenes/" + scene);
  v1::ListReferencesResponse resp;
  if (!stub.ListReferences(Ctx().get(), req, &resp).ok()) return {};
  return {resp.references().begin(), resp.references().end()};
}

inline grpc::Status CreateScene(v1::Relight::Stub& stub, const std::string& id) {
  v1::CreateSceneRequest req;
  req.set_scene_id(id);
  v1::Scene resp;
  return stub.CreateScene(Ctx().get(), req, &resp);
}

inline v1::Light PointLight(double x, double y, double z, float intensity) {
  v1::Light l;
  auto* p = l.mutable_point();
  p->mutable_position()->set_x(x);
  p->mutable_position()->set_y(y);
  p->mutable_position()->set_z(z);
  p->mutable_intensity()->set_r(intensity);
  p->mutable_intensity()->set_g(intensity);
  p->mutable_intensity()->set_b(intensity);
  return l;
}

}  // namespace relight::testing
