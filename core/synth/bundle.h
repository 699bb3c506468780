// Writes a synthetic reference bundle and its ground truth to a directory (what relight-synth
// does): the references through core/image_io.h WriteBundle, and under <dir>/truth/ the true
// relit images, true visibility masks and truth.json. Layout: docs/synthetic-scenes.md.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "core/status.h"

namespace relight {

struct SynthBundleOptions {
  std::string scene = "teapot";   // MakeScene name
  int references = 4;             // reference cameras on the ring, 1 .. 64
  int width = 512, height = 512;  // 1 .. 8192 each
  double scale = 1.0;             // world = scale * scene + offset (MakeScene)
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
  std::string lights = "default";  // only "default" (the scene's default_lights) for now
  int area_samples = 16;           // stratified samples per area light, 1 .. 1024
  int truth_views = 3;             // desired views between references, 0 .. 64
  float exposure_stops = 0.0f;     // for the PNG previews only (EXRs are linear, unscaled)
};

// INVALID_ARGUMENT naming the option (--refs, --size, --scale, ...) when out of range.
Status ValidateSynthBundleOptions(const SynthBundleOptions& options);

// Builds the scene, renders and writes everything; returns the paths written (bundle files are
// reported as the bundle directory). Errors from the scene (unknown name, missing teapot data),
// the renderer and the file writers are passed on with the path in the message.
StatusOr<std::vector<std::string>> WriteSynthBundle(const std::string& dir,
                                                    const SynthBundleOptions& options);

}  // namespace relight
