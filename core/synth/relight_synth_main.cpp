// relight-synth: writes a synthetic reference bundle and its ground truth.
//   relight-synth --scene teapot --refs 4 --size 512 --out DIR [--lights default] [--scale s]
// Exit codes: 0 success, 1 failure while building or writing, 2 usage error.
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include "core/synth/bundle.h"
#include "core/synth/scenes.h"

namespace {

constexpr const char* kUsage = R"(usage: relight-synth --scene NAME --out DIR [options]
Writes a reference bundle (DIR/bundle.json, DIR/refN.exr + refN.json) rendered from a built-in
synthetic scene, and its ground truth under DIR/truth/ (truth.json, true relit images, true
visibility masks). See docs/synthetic-scenes.md.

  --scene NAME         teapot | maze | tabletop                        (required)
  --out DIR            output directory, created if missing           (required)
  --refs N             reference cameras on the ring (1..64)           [4]
  --size N | WxH       image size in pixels (1..8192 per side)          [512]
  --lights default     light set: the scene's default lights           [default]
  --scale S            world = S * scene + offset (S > 0)              [1]
  --offset X,Y,Z       world offset                                    [0,0,0]
  --area-samples N     samples per area light (1..1024)                [16]
  --views N            true relit views between references (0..64)     [3]
  --exposure STOPS     exposure of the PNG previews                    [0]
  -h, --help           this text
)";

int Usage(const std::string& error) {
  std::fprintf(stderr, "relight-synth: %s\n\n%s", error.c_str(), kUsage);
  return 2;
}

bool ParseInt(const std::string& s, int* out) {
  char* end = nullptr;
  const long v = std::strtol(s.c_str(), &end, 10);
  if (s.empty() || *end != '\0' || v < -1000000000L || v > 1000000000L) return false;
  *out = static_cast<int>(v);
  return true;
}

bool ParseDouble(const std::string& s, double* out) {
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (s.empty() || *end != '\0') return false;
  *out = v;
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  relight::SynthBundleOptions options;
  std::string out_dir;
  bool have_scene = false;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "-h" || arg == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (arg.rfind("--", 0) != 0) return Usage("unexpected argument '" + arg + "'");
    if (i + 1 >= argc) return Usage(arg + " needs a value");
    const std::string value = argv[++i];
    if (arg == "--scene") {
      options.scene = value;
      have_scene = true;
    } else if (arg == "--out") {
      out_dir = value;
    } else if (arg == "--refs") {
      if (!ParseInt(value, &options.references)) return Usage("--refs needs an integer");
    } else if (arg == "--size") {
      const size_t x = value.find('x');
      if (x == std::string::npos) {
        if (!ParseInt(value, &options.width)) return Usage("--size needs N or WxH");
        options.height = options.width;
      } else if (!ParseInt(value.substr(0, x), &options.width) ||
                 !ParseInt(value.substr(x + 1), &options.height)) {
        return Usage("--size needs N or WxH");
      }
    } else if (arg == "--lights") {
      options.lights = value;
    } else if (arg == "--scale") {
      if (!ParseDouble(value, &options.scale)) return Usage("--scale needs a number");
    } else if (arg == "--offset") {
      double xyz[3];
      size_t start = 0;
      for (int k = 0; k < 3; ++k) {
        const size_t comma = k < 2 ? value.find(',', start) : value.size();
        if (comma == std::string::npos || !ParseDouble(value.substr(start, comma - start), &xyz[k]))
          return Usage("--offset needs X,Y,Z");
        start = comma + 1;
      }
      options.offset = Eigen::Vector3d(xyz[0], xyz[1], xyz[2]);
    } else if (arg == "--area-samples") {
      if (!ParseInt(value, &options.area_samples)) return Usage("--area-samples needs an integer");
    } else if (arg == "--views") {
      if (!ParseInt(value, &options.truth_views)) return Usage("--views needs an integer");
    } else if (arg == "--exposure") {
      double e = 0;
      if (!ParseDouble(value, &e)) return Usage("--exposure needs a number");
      options.exposure_stops = static_cast<float>(e);
    } else {
      return Usage("unknown option '" + arg + "'");
    }
  }
  if (!have_scene) return Usage("--scene is required (one of teapot, maze, tabletop)");
  if (out_dir.empty()) return Usage("--out is required");
  if (const relight::Status s = relight::ValidateSynthBundleOptions(options); !s.ok())
    return Usage(std::string(s.message()));
  bool known = false;
  for (const std::string& n : relight::SceneNames()) known = known || n == options.scene;
  if (!known) return Usage("unknown --scene '" + options.scene + "' (teapot, maze, tabletop)");

  auto written = relight::WriteSynthBundle(out_dir, options);
  if (!written.ok()) {
    std::fprintf(stderr, "relight-synth: %s\n", std::string(written.status().message()).c_str());
    return 1;
  }
  std::printf("relight-synth: wrote %s (%d references, %zu files under truth/)\n", out_dir.c_str(),
              options.references, written->size() - 1);
  return 0;
}
