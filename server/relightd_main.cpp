// relightd: the relight gRPC server. Flags: server/options.h (relightd --help).
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/security/server_credentials.h>
#include <signal.h>
#include <tbb/global_control.h>

#include <chrono>
#include <cstdio>
#include <functional>
#include <iostream>
#include <optional>
#include <thread>

#include "core/image_io.h"
#include "core/log.h"
#include "server/auth.h"
#include "server/data_dir.h"
#include "server/demo.h"
#include "server/options.h"
#include "server/scene_store.h"
#include "server/service.h"
#include "server/worker_pool.h"

namespace {

using relight::server::ServerOptions;

relight::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeCredentials(
    const ServerOptions& o) {
  std::shared_ptr<grpc::ServerCredentials> creds;
  if (!o.tls_cert.empty()) {
    RELIGHT_ASSIGN_OR_RETURN(std::string cert, relight::server::ReadWholeFile(o.tls_cert));
    RELIGHT_ASSIGN_OR_RETURN(std::string key, relight::server::ReadWholeFile(o.tls_key));
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back({key, cert});
    creds = grpc::SslServerCredentials(ssl);
  } else if (!o.auth_token.empty()) {
    // Plaintext drops authentication; local credentials keep it (loopback connections only).
    creds = grpc::experimental::LocalServerCredentials(LOCAL_TCP);
  } else {
    return grpc::InsecureServerCredentials();
  }
  if (!o.auth_token.empty())
    creds->SetAuthMetadataProcessor(
        std::make_shared<relight::server::TokenAuthProcessor>(o.auth_token));
  return creds;
}

int Run(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  relight::StatusOr<ServerOptions> parsed = relight::server::ParseServerFlags(args);
  if (!parsed.ok()) {
    std::cerr << "relightd: " << parsed.status().message() << "\n"
              << relight::server::ServerUsage();
    return 2;
  }
  const ServerOptions& o = *parsed;
  if (o.help) {
    std::cout << relight::server::ServerUsage();
    return 0;
  }
  // SIGTERM / SIGINT are taken by sigwait below: block them before any thread starts.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  signal(SIGPIPE, SIG_IGN);

  const int side = o.limits.max_image_pixels > 0
                       ? static_cast<int>(std::min<int64_t>(o.limits.max_image_pixels, 1 << 20))
                       : 0;
  relight::SetExrLimits(side, side);

  const int threads = o.threads > 0 ? o.threads : std::max(1u, std::thread::hardware_concurrency());
  // --threads also bounds the parallel passes (TBB, and Embree's builds on TBB) for the whole
  // process; without it they took every core whatever the flag said.
  std::optional<tbb::global_control> parallelism;
  if (o.threads > 0) parallelism.emplace(tbb::global_control::max_allowed_parallelism, o.threads);
  relight::SceneOptions scene_options;  // max_reference_pixels: the store sets it from o.limits
  relight::server::SceneStore store(o.limits, scene_options, relight::server::DataDir(o.data_dir));
  if (relight::Status s = store.Load(); !s.ok()) {
    std::cerr << "relightd: --data-dir " << o.data_dir << ": " << s.message() << "\n";
    return 1;
  }
  if (o.demo) {
    if (store.Find("teapot").ok()) {
      relight::LogWarning("--demo: a stored scene named teapot exists; serving it instead");
    } else if (relight::Status s = relight::server::AddDemoScene(store, o.demo_size,
                                                                 o.demo_references, scene_options);
               !s.ok()) {
      std::cerr << "relightd: --demo: " << s.message() << "\n";
      return 1;
    }
  }
  relight::server::WorkerPool pool(threads);
  // Approximate area-light visibility is made exact once the light has been still this long.
  store.SetRefinementScheduler(
      [&pool](std::chrono::milliseconds delay, std::function<void()> task) {
        pool.SubmitAfter(delay, std::move(task));
      },
      std::chrono::milliseconds(o.refine_delay_ms));
  relight::server::RelightService service(&store, &pool);

  relight::StatusOr<std::shared_ptr<grpc::ServerCredentials>> creds = MakeCredentials(o);
  if (!creds.ok()) {
    std::cerr << "relightd: " << creds.status().message() << "\n";
    return 2;
  }
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort(o.listen, *creds, &port);
  builder.RegisterService(&service);
  builder.SetMaxReceiveMessageSize(8 * 1024 * 1024);  // 4 MiB chunks + framing
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (!server || port == 0) {
    std::cerr << "relightd: cannot listen on " << o.listen << "\n";
    return 1;
  }
  const std::string host = o.listen.substr(0, o.listen.rfind(':'));
  std::printf("relightd listening on %s:%d\n", host.c_str(), port);
  std::fflush(stdout);

  int sig = 0;
  sigwait(&signals, &sig);
  relight::LogInfo(sig == SIGTERM ? "SIGTERM: shutting down" : "SIGINT: shutting down");
  store.StopRefinements();   // an exact retrace in progress would otherwise hold up the pool's join
  store.AnnounceStopping();  // viewers and watchers end UNAVAILABLE now, not at the grace's end
  // Graceful: refuse new calls, give running ones 5 s, then cancel them.
  server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(5));
  server->Wait();
  relight::LogInfo("relightd stopped");
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return Run(argc, argv); }
