// The built-in demo: `relightd --demo` serves scenes/teapot (core/synth's teapot, its default
// lights, and `references` ground-truth reference images of size x size on the reference ring),
// with no upload. Not persisted.
#pragma once

#include "server/scene_store.h"

namespace relight::server {

Status AddDemoScene(SceneStore& store, int size, int references, const SceneOptions& base);

}  // namespace relight::server
