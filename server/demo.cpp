#include "server/demo.h"

#include "core/log.h"
#include "core/synth/ground_truth.h"
#include "core/synth/scenes.h"

namespace relight::server {

Status AddDemoScene(SceneStore& store, int size, int references, const SceneOptions& base) {
  RELIGHT_ASSIGN_OR_RETURN(SynthScene synth, MakeScene("teapot"));
  RELIGHT_ASSIGN_OR_RETURN(GroundTruth truth, GroundTruth::Create(synth));
  SceneOptions options = base;
  options.materials = synth.materials;
  RELIGHT_ASSIGN_OR_RETURN(
      std::shared_ptr<SceneEntry> entry,
      store.CreateBuiltinScene("teapot", "Utah teapot (built-in demo)", options));
  const std::vector<Camera> cameras = ReferenceCameras(synth, references, size, size);
  for (size_t i = 0; i < cameras.size(); ++i) {
    ReferenceImage ref = truth.RenderReference(cameras[i]);
    ref.name = absl::StrCat("scenes/teapot/references/ref", i);
    RELIGHT_RETURN_IF_ERROR(
        store.AddReference(entry, absl::StrCat("ref", i), std::move(ref), 0, {}).status());
  }
  for (size_t i = 0; i < synth.default_lights.size(); ++i) {
    LightEditPlan plan{"teapot", absl::StrCat("light", i), synth.default_lights[i], {}};
    RELIGHT_RETURN_IF_ERROR(store.CreateLight(plan).status());
  }
  LogInfo(absl::StrCat("demo scene scenes/teapot: ", cameras.size(), " references of ", size, "x",
                       size, ", ", synth.default_lights.size(), " lights"));
  return absl::OkStatus();
}

}  // namespace relight::server
