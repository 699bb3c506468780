// grpcurl (a real, independent gRPC client) against relightd --demo: server reflection lists
// relight.v1.Relight and grpc.health.v1.Health and describes the service, a ListScenes call
// through reflection lists the teapot, and the standard health check answers SERVING.
// grpcurl comes from PATH or ~/go/bin, else `go install ...grpcurl@v1.9.3` (pinned) here; the
// test is skipped with a message when neither grpcurl nor go is available.
#include <cstdlib>
#include <fstream>

#include "tests/integration/relightd_process.h"

namespace relight::testing {
namespace {

constexpr const char* kGrpcurlModule = "github.com/fullstorydev/grpcurl/cmd/grpcurl@v1.9.3";

struct ShellRun {
  int exit_code = -1;
  std::string output;  // stdout and stderr
};

ShellRun Shell(const std::string& command) {
  ShellRun run;
  FILE* p = popen((command + " 2>&1").c_str(), "r");
  if (!p) return run;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof(buf), p)) > 0) run.output.append(buf, n);
  const int status = pclose(p);
  run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return run;
}

std::string Trimmed(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  return s;
}

bool Executable(const std::string& path) {
  return !path.empty() && access(path.c_str(), X_OK) == 0;
}

// The grpcurl binary, or "" with `why` saying what was tried.
std::string FindGrpcurl(std::string* why) {
  if (ShellRun r = Shell("command -v grpcurl"); r.exit_code == 0 && Executable(Trimmed(r.output)))
    return Trimmed(r.output);
  const char* home = std::getenv("HOME");
  std::vector<std::string> candidates;
  if (home) candidates.push_back(std::string(home) + "/go/bin/grpcurl");
  std::string go = Trimmed(Shell("command -v go").output);
  if (!Executable(go) && Executable("/usr/local/go/bin/go")) go = "/usr/local/go/bin/go";
  if (Executable(go)) {
    const std::string gobin = Trimmed(Shell(go + " env GOBIN").output);
    const std::string gopath = Trimmed(Shell(go + " env GOPATH").output);
    if (!gobin.empty()) candidates.push_back(gobin + "/grpcurl");
    if (!gopath.empty()) candidates.push_back(gopath.substr(0, gopath.find(':')) + "/bin/grpcurl");
  }
  for (const std::string& c : candidates)
    if (Executable(c)) return c;
  if (!Executable(go)) {
    *why = "neither grpcurl (PATH, ~/go/bin) nor go is available";
    return "";
  }
  // One-time install, bounded: the first build of grpcurl and its modules takes minutes on a
  // loaded 2-core machine.
  const ShellRun install = Shell("cd / && timeout 420 " + go + " install " + kGrpcurlModule);
  for (const std::string& c : candidates)
    if (Executable(c)) return c;
  *why = "go install " + std::string(kGrpcurlModule) + " failed (exit " +
         std::to_string(install.exit_code) + "): " + install.output.substr(0, 2000);
  return "";
}

// The health proto for grpcurl (reflection lists the health service but cannot describe it,
// grpc/grpc#36665): Debian's grpc-proto copy, else the standard definition written here.
std::string HealthProtoImportPath() {
  if (std::filesystem::exists("/usr/share/grpc-proto/grpc/health/v1/health.proto"))
    return "/usr/share/grpc-proto";
  const std::string dir = TempDir("health-proto");
  std::filesystem::create_directories(dir + "/grpc/health/v1");
  std::ofstream(dir + "/grpc/health/v1/health.proto") << R"(syntax = "proto3";
package grpc.health.v1;
message HealthCheckRequest { string service = 1; }
message HealthCheckResponse {
  enum ServingStatus { UNKNOWN = 0; SERVING = 1; NOT_SERVING = 2; SERVICE_UNKNOWN = 3; }
  ServingStatus status = 1;
}
service Health {
  rpc Check(HealthCheckRequest) returns (HealthCheckResponse);
  rpc Watch(HealthCheckRequest) returns (stream HealthCheckResponse);
}
)";
  return dir;
}

class Grpcurl : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    grpcurl_ = new std::string(FindGrpcurl(&why_));
    if (grpcurl_->empty()) return;
    server_ = Relightd::Start({"--demo", "--demo-size=48", "--threads=2"}).release();
  }
  static void TearDownTestSuite() {
    delete server_;
    server_ = nullptr;
    delete grpcurl_;
    grpcurl_ = nullptr;
  }
  void SetUp() override {
    if (grpcurl_->empty()) GTEST_SKIP() << "grpcurl tests skipped: " << why_;
    ASSERT_NE(server_, nullptr) << "relightd did not start";
  }
  // grpcurl -plaintext [flags] ADDRESS args, with a deadline.
  static ShellRun Call(const std::string& flags, const std::string& args) {
    return Shell(*grpcurl_ + " -plaintext -max-time 30 " + flags + " " + server_->address() + " " +
                 args);
  }

  static std::string* grpcurl_;
  static std::string why_;
  static Relightd* server_;
};
std::string* Grpcurl::grpcurl_ = nullptr;
std::string Grpcurl::why_;
Relightd* Grpcurl::server_ = nullptr;

TEST_F(Grpcurl, ReflectionListsAndDescribesTheServices) {
  const ShellRun list = Call("", "list");
  ASSERT_EQ(list.exit_code, 0) << list.output;
  EXPECT_NE(list.output.find("relight.v1.Relight\n"), std::string::npos) << list.output;
  EXPECT_NE(list.output.find("grpc.health.v1.Health\n"), std::string::npos) << list.output;
  const ShellRun methods = Call("", "list relight.v1.Relight");
  ASSERT_EQ(methods.exit_code, 0) << methods.output;
  for (const char* m : {"relight.v1.Relight.ListScenes", "relight.v1.Relight.StreamViews",
                        "relight.v1.Relight.UploadReference"})
    EXPECT_NE(methods.output.find(m), std::string::npos) << m << " missing:\n" << methods.output;
  const ShellRun describe = Call("", "describe relight.v1.Frame");
  ASSERT_EQ(describe.exit_code, 0) << describe.output;
  EXPECT_NE(describe.output.find("render_start_unix_us"), std::string::npos) << describe.output;
}

TEST_F(Grpcurl, ListScenesThroughReflectionShowsTheDemoScene) {
  const ShellRun r = Call("-d '{}'", "relight.v1.Relight/ListScenes");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("\"name\": \"scenes/teapot\""), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("\"reference_count\": 4"), std::string::npos) << r.output;
  // An error travels as its gRPC code: grpcurl prints the code name and exits non-zero.
  const ShellRun missing = Call("-d '{\"name\": \"scenes/nope\"}'", "relight.v1.Relight/GetScene");
  EXPECT_NE(missing.exit_code, 0) << missing.output;
  EXPECT_NE(missing.output.find("NotFound"), std::string::npos) << missing.output;
}

TEST_F(Grpcurl, HealthCheckAnswersServing) {
  const ShellRun r =
      Call("-import-path " + HealthProtoImportPath() + " -proto grpc/health/v1/health.proto",
           "grpc.health.v1.Health/Check");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("\"status\": \"SERVING\""), std::string::npos) << r.output;
}

}  // namespace
}  // namespace relight::testing
