#include "server/options.h"

#include <limits>

#include "absl/strings/numbers.h"

namespace relight::server {
namespace {

// An integer in [min, max] (max: the type's largest by default); INVALID_ARGUMENT naming the flag
// otherwise, never truncated (4294967296 into an int was 0, "no limit").
template <typename T>
Status ParseNumber(const std::string& flag, const std::string& value, T min, T* out,
                   T max = std::numeric_limits<T>::max()) {
  int64_t v = 0;
  if (!absl::SimpleAtoi(value, &v) || v < static_cast<int64_t>(min))
    return absl::InvalidArgumentError(
        absl::StrCat("--", flag, ": expected an integer >= ", min, ", got \"", value, "\""));
  if (v > static_cast<int64_t>(max))
    return absl::InvalidArgumentError(absl::StrCat("--", flag, ": at most ", max, ", got ", value));
  *out = static_cast<T>(v);
  return absl::OkStatus();
}

}  // namespace

std::string ServerUsage() {
  return R"(usage: relightd [flags]
  --listen=HOST:PORT        address to serve on (default 127.0.0.1:50051; port 0 picks one and
                            prints "relightd listening on HOST:PORT")
  --data-dir=DIR            persist scenes, references and lights here (default: none)
  --threads=N               worker threads, and the parallelism of every pass (default: hardware
                            threads)
  --max-image-pixels=N      largest reference / view, pixels (default 16777216; 0: references
                            2^31 - 1, views no limit)
  --max-scenes=N            (default 64)     --max-references=N   per scene (default 32)
  --max-lights=N            per scene (default 64)
  --max-viewers=N           concurrent StreamViews (default 64)
  --max-watchers=N          concurrent WatchScene streams (default 1024)
  --max-queued-edits=N      light edits waiting on one scene (deletions: twice as many; default
                            256; 0 = no limit)
  --max-memory-mb=N         estimated scene memory (default 0 = no limit)
  --max-upload-inflight-mb=N  declared bytes of the uploads in memory at once (default 2048;
                            0 = no limit)
  --upload-idle-timeout-s=N an upload without progress this long is ended (default 60; 0 = never)
  --viewer-open-timeout-s=N a view stream without a first message this long is ended (default
                            30; 0 = never)
  --auth-token=TOKEN        require "authorization: Bearer TOKEN" on every call; needs TLS, or
                            else the server accepts local (loopback) connections only
  --tls-cert=PEM --tls-key=PEM   serve TLS
  --demo                    serve the built-in "teapot" scene (4 references, no upload)
  --demo-size=N             demo reference size in pixels (default 256)
  --refine-delay-ms=N       refine an approximate area light once it is still this long
                            (default 300)
)";
}

StatusOr<ServerOptions> ParseServerFlags(const std::vector<std::string>& args) {
  ServerOptions o;
  for (size_t i = 0; i < args.size(); ++i) {
    std::string a = args[i];
    if (a == "-h" || a == "--help") {
      o.help = true;
      continue;
    }
    if (a.rfind("--", 0) != 0)
      return absl::InvalidArgumentError(absl::StrCat("unexpected argument \"", a, "\""));
    std::string name = a.substr(2), value;
    bool has_value = false;
    if (size_t eq = name.find('='); eq != std::string::npos) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
      has_value = true;
    }
    if (name == "demo" && !has_value) {
      o.demo = true;
      continue;
    }
    if (!has_value) {
      if (i + 1 >= args.size())
        return absl::InvalidArgumentError(absl::StrCat("--", name, ": needs a value"));
      value = args[++i];
    }
    if (name == "listen")
      o.listen = value;
    else if (name == "data-dir")
      o.data_dir = value;
    else if (name == "threads")
      RELIGHT_RETURN_IF_ERROR(ParseNumber(name, value, 0, &o.threads));
    else if (name == "max-image-pixels")
      RELIGHT_RETURN_IF_ERROR(ParseNumber<int64_t>(name, value, 0, &o.limits.max_image_pixels));
    else if (name == "max-scenes")
      RELIGHT_RETURN_IF_ERROR(ParseNumber(name, value, 0, &o.limits.max_scenes));
    else if (name == "max-references")
      RELIGHT_RETURN_IF_ERROR(ParseNumber(name, value, 0, &o.limits.max_references));
    else if (name == "max-lights")
      RELIGHT_RETURN_IF_ERROR(ParseNumber(name, value, 0, &o.limits.max_lights));
    else if (name == "max-viewers")
      RELIGHT_RETURN_IF_ERROR(ParseNumber(name, value, 0, &o.limits.max_viewers));
    else if (name == "max-watchers")
      RELIGHT_RETURN_IF_ERROR(ParseNumber(name, value, 0, &o.limits.max_watchers));
    else if (name == "max-queued-edits")
      RELIGHT_RETURN_IF_ERROR(ParseNumber(name, value, 0, &o.limits.max_queued_edits));
    else if (name == "max-memory-mb")  // x 2^20 stays in int64
      RELIGHT_RETURN_IF_ERROR(
          ParseNumber<int64_t>(name, value, 0, &o.limits.max_memory_mb, int64_t{1} << 30));
    else if (name == "max-upload-inflight-mb")  // x 2^20 stays in int64
      RELIGHT_RETURN_IF_ERROR(
          ParseNumber<int64_t>(name, value, 0, &o.limits.max_upload_inflight_mb, int64_t{1} << 30));
    else if (name == "viewer-open-timeout-s")  // a day is long enough
      RELIGHT_RETURN_IF_ERROR(ParseNumber(name, value, 0, &o.limits.viewer_open_timeout_s, 86400));
    else if (name == "upload-idle-timeout-s")
      RELIGHT_RETURN_IF_ERROR(ParseNumber(name, value, 0, &o.limits.upload_idle_timeout_s, 86400));
    else if (name == "auth-token") {
      if (value.empty()) return absl::InvalidArgumentError("--auth-token: must not be empty");
      o.auth_token = value;
    } else if (name == "tls-cert")
      o.tls_cert = value;
    else if (name == "tls-key")
      o.tls_key = value;
    else if (name == "demo")
      o.demo = value != "false" && value != "0";
    else if (name == "demo-size")
      RELIGHT_RETURN_IF_ERROR(ParseNumber(name, value, 8, &o.demo_size));
    else if (name == "refine-delay-ms")
      RELIGHT_RETURN_IF_ERROR(ParseNumber(name, value, 0, &o.refine_delay_ms, 86400000));
    else
      return absl::InvalidArgumentError(absl::StrCat("unknown flag --", name, " (see --help)"));
  }
  if (o.tls_cert.empty() != o.tls_key.empty())
    return absl::InvalidArgumentError("--tls-cert and --tls-key go together");
  if (o.listen.find(':') == std::string::npos)
    return absl::InvalidArgumentError(
        absl::StrCat("--listen: expected HOST:PORT, got \"", o.listen, "\""));
  return o;
}

}  // namespace relight::server
