// Scene: the orchestration API that server/ calls. Owns the references, their preprocessing, the
// Embree BVH of all meshes, the lights and their cached visibility, and renders frames.
//
// Data flows one way: ReferenceImage -> Segmentation -> ComponentMesh -> SceneBvh -> Visibility ->
// Frame. Preprocessing happens once per reference, visibility once per light change, warping and
// shading once per frame.
//
// Thread safety: all methods may be called concurrently. Renders copy a shared_ptr to the current
// immutable snapshot (under a short mutex) and read it unlocked; mutations (references, lights)
// are serialised and swap in new state when done, so a render never sees half an update.
#pragma once

#include <Eigen/Core>
#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <opencv2/core.hpp>
#include <span>
#include <string>
#include <vector>

#include "core/camera.h"
#include "core/frame.h"
#include "core/light_update.h"
#include "core/lights.h"
#include "core/reference.h"
#include "core/segment.h"
#include "core/shade.h"
#include "core/status.h"
#include "core/tracing_tuner.h"

namespace relight {

struct SceneOptions {
  SegmentationOptions segmentation;
  // Fast image-space simplification of the shadow mesh: maximum geometric error in pixel
  // footprints of each vertex's own depth, capped at the footprint of the nearest 5 % of the
  // reference (FootprintErrorBound, core/simplify.h; 0 disables simplification).
  double simplify_error_pixels = 0.5;
  MaterialTable materials;
  // Light edits with fewer expected shadow rays are no trials of the tracing tuner (tests lower
  // it).
  int64_t tracing_trial_min_rays = TracingTuner::kMinRays;
  // The largest reference AddReference / PrepareReference accept, in pixels (ValidationOptions::
  // max_pixels; relightd sets its --max-image-pixels, so that what an upload decodes the scene
  // also takes).
  int64_t max_reference_pixels = ValidationOptions{}.max_pixels;
};

enum class PreprocessStage { kSegment, kMesh, kNormals, kSimplify, kBvh, kVisibility, kDone };

struct PreprocessedReference;
struct ComponentMesh;

// A validated, preprocessed reference not yet in a scene (Scene::PrepareReference); move-only in
// practice (its planes are shared, never copied).
struct PreparedReference {
  std::string id;
  std::shared_ptr<const ReferenceImage> image;
  std::shared_ptr<const PreprocessedReference> prep;      // segmentation, full mesh, normals
  std::shared_ptr<const ComponentMesh> shadow_mesh;       // simplified, veil triangles dropped
  Eigen::Vector3d mesh_origin = Eigen::Vector3d::Zero();  // the meshes' float frame (world)
  bool points_at_infinity = false;                        // HasPointsAtInfinity(*image)
  double prepare_ms = 0;  // counted into ReferenceInfo::preprocess_ms
};
using ProgressFn = std::function<void(PreprocessStage stage, double fraction)>;

struct ReferenceInfo {
  std::string id;
  int width = 0, height = 0;
  int components = 0;
  int64_t triangles = 0, shadow_triangles = 0;
  double preprocess_ms = 0;
};

class SceneState;  // defined in scene.cpp

class Scene {
 public:
  explicit Scene(SceneOptions options = {});
  ~Scene();
  Scene(const Scene&) = delete;
  Scene& operator=(const Scene&) = delete;

  // Validates, preprocesses and adds a reference, rebuilds the BVH and retraces every light (the
  // new meshes can cast shadows on old references). ALREADY_EXISTS for a used id. When `cancel`
  // becomes true before the new state is published (checked between stages and last under the
  // write lock), nothing is added and the answer is CANCELLED; once published, the reference stays.
  // The same as PrepareReference then CommitReference.
  Status AddReference(const std::string& id, ReferenceImage ref, const ProgressFn& progress = {},
                      const std::atomic<bool>* cancel = nullptr);
  // The first half of AddReference, which reads only the new reference and the scene's options
  // and takes no lock: validation, segmentation, meshes, normals, the shadow mesh (progress stages
  // kSegment at 0, kNormals at 1 once segmentation, meshes and normals are done, kSimplify). A
  // caller that serialises the scene's mutations can run it before taking its own lock, so that
  // edits are not held up by preprocessing.
  StatusOr<PreparedReference> PrepareReference(const std::string& id, ReferenceImage ref,
                                               const ProgressFn& progress = {},
                                               const std::atomic<bool>* cancel = nullptr) const;
  // The second half, under the write lock: ALREADY_EXISTS (again: another reference may have
  // taken the id meanwhile), the BVH, every light's masks (stages kBvh .. kDone), publication.
  Status CommitReference(PreparedReference prepared, const ProgressFn& progress = {},
                         const std::atomic<bool>* cancel = nullptr);
  // Removes reference `id` and retraces what its meshes could have shadowed. When `cancel` becomes
  // true during the retrace, nothing changes and the answer is CANCELLED. `before_publish`, when
  // given, runs under the write lock once the new state is complete and before it replaces the
  // old one (the server deletes the reference's files there); its error fails the call with
  // nothing changed, so memory never differs from what the caller committed elsewhere.
  Status RemoveReference(const std::string& id, const std::atomic<bool>* cancel = nullptr,
                         const std::function<Status()>& before_publish = {});
  std::vector<ReferenceInfo> References() const;

  // Adds or replaces a light. A change that keeps the shadow geometry (colour, intensity) traces
  // nothing; otherwise only this light is retraced. When `cancel` becomes true during the trace
  // (polled between its tasks), nothing changes and the answer is CANCELLED.
  StatusOr<LightUpdateStats> SetLight(const std::string& id, const Light& light,
                                      const VisibilityBudget& budget = {},
                                      const std::atomic<bool>* cancel = nullptr);
  // Progressive refinement: retraces light `id` with `budget` when the visibility it holds was
  // approximate (an area light traced under an error target or time budget) with an error
  // estimate above budget.error_target (0 = exact); otherwise traces nothing (retraced = false).
  // A retrace that ends with a larger error estimate than the light's (its time budget ran out
  // first) is dropped: the masks stay, retraced = false with the light's error estimate.
  // NOT_FOUND for an unknown id; CANCELLED (nothing changed) as SetLight.
  StatusOr<LightUpdateStats> RefineLight(const std::string& id, const VisibilityBudget& budget = {},
                                         const std::atomic<bool>* cancel = nullptr);
  Status RemoveLight(const std::string& id);
  std::map<std::string, Light> Lights() const;

  StatusOr<Frame> Render(const Camera& camera, const RenderOptions& options = {}) const;

  // Visibility of one reference's pixels to one light, in [0, 1]; NOT_FOUND for unknown ids.
  StatusOr<cv::Mat1f> VisibilityMask(const std::string& reference_id,
                                     const std::string& light_id) const;
  // General visibility service: for each world point and each light, 1 if the light reaches the
  // point (fraction for area lights). Result is points.size() x lights, row-major.
  // RESOURCE_EXHAUSTED when max_rays > 0 and points x the lights' samples exceeds it, counted on
  // the lights this call traces (a light edited meanwhile cannot slip past the bound).
  StatusOr<std::vector<float>> QueryPoints(std::span<const Eigen::Vector3d> points,
                                           std::span<const std::string> light_ids,
                                           int64_t max_rays = 0) const;

  const SceneOptions& options() const { return options_; }

  // How point-like lights' shadow rays go to Embree on this scene (core/tracing_tuner.h).
  const TracingTuner& tracing_tuner() const { return tracing_tuner_; }

  // Area-light irradiance maps of the §4.5 cache computed so far (core/shading_cache.h): a light
  // edit adds one per reference for the edited light, if it is an area light, and none for the
  // others.
  int64_t irradiance_maps_computed() const {
    return irradiance_maps_computed_.load(std::memory_order_relaxed);
  }

 private:
  std::shared_ptr<const SceneState> Snapshot() const;
  void Publish(std::shared_ptr<const SceneState> state);

  SceneOptions options_;
  // Mutations build a new SceneState and publish it; renders take a snapshot and never wait for a
  // retrace. write_mutex_ serialises mutations; snapshot_mutex_ guards only the pointer swap.
  std::mutex write_mutex_;
  mutable std::mutex snapshot_mutex_;
  std::shared_ptr<const SceneState> state_;
  mutable std::atomic<int64_t> irradiance_maps_computed_{0};
  // Times the two ways of tracing point-like lights on this scene's light edits and keeps the
  // faster (core/tracing_tuner.h): SetLight's trials; every other pass follows its preference.
  TracingTuner tracing_tuner_;
};

std::string PreprocessStageName(PreprocessStage stage);

}  // namespace relight
