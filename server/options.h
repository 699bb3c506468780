// relightd's command line. Every flag: --name=value or --name value.
#pragma once

#include <string>
#include <vector>

#include "core/status.h"
#include "server/limits.h"

namespace relight::server {

struct ServerOptions {
  std::string listen = "127.0.0.1:50051";  // host:port; port 0 picks a free port
  std::string data_dir;                    // empty: nothing persists
  int threads = 0;                         // worker pool and TBB; 0 = hardware threads
  Limits limits;
  std::string auth_token;         // non-empty: calls need "authorization: Bearer <token>"
  std::string tls_cert, tls_key;  // PEM files; both or neither
  bool demo = false;              // serve the built-in "teapot" scene
  int demo_size = 256;            // demo reference images are demo_size^2
  int demo_references = 4;
  // An approximate area light is refined (retraced exactly) once it has been still this long.
  int refine_delay_ms = 300;
  bool help = false;
};

// INVALID_ARGUMENT naming the flag for unknown flags, bad numbers, or inconsistent choices.
StatusOr<ServerOptions> ParseServerFlags(const std::vector<std::string>& args);
std::string ServerUsage();

}  // namespace relight::server
