// Scene: the orchestration API that server/ calls. Owns the references, their preprocessing, the
// Embree BVH of all meshes, the lights and their cached visibility, and renders frames.
//
// Data flows one way: ReferenceImage -> Segmentation -> ComponentMesh -> SceneBvh -> Visibility ->
// Frame. Preprocessing happens once per reference, visibility once per light change, warping and
// shading once per frame.
//
// Thread safety: all methods may be called concurrently. Renders take a shared lock on a snapshot;
// mutations (references, lights) are serialised and swap in new state when done, so a render never
// sees half an update.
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
#include "core/lights.h"
#include "core/reference.h"
#include "core/segment.h"
#include "core/shade.h"
#include "core/status.h"

namespace relight {

enum class ViewMode {
  kForwardWarp,  // McMillan forward warp of every reference, depth-tested, splatted
  kRayCast,      // primary rays into the full-resolution component meshes
};

enum class HoleFill {
  kBackground,  // holes keep the background colour
  kNearest,     // nearest valid pixel
  kInpaint,     // cv::inpaint (Telea)
};

struct RenderOptions {
  ViewMode mode = ViewMode::kForwardWarp;
  HoleFill hole_fill = HoleFill::kBackground;
  // Use the per-reference cache of the view-independent shading (paper §4.5).
  bool use_shading_cache = true;
  // Forward warp: rasterise every connected pixel quad of a reference in the desired view, which
  // closes the cracks a magnifying view opens (core/warp.h). false: point splats only, the plain
  // warp of the paper: cheaper, with cracks where the desired view samples more finely.
  bool quad_splats = true;
  // Forward warp: leave out reference pixels whose normal faces away from the desired centre by
  // more than kBackFaceCullSin (core/warp.h). Off by default: back faces mostly lose the depth
  // test, but also fill silhouette pixels and cracks the front-facing samples miss (coverage;
  // docs/views.md, forward warp round 4).
  bool cull_back_faces = false;
  // Forward warp with quad splats: leave out the quads of a reference that an earlier reference
  // already holds (ViewSource::covered_quads, core/primary_sheets.h): most of a surface is
  // splatted by one reference instead of every one that sees it (measured 1.7-1.9x faster per
  // frame), and the blend has fewer candidates there (up to 0.2 dB: docs/views.md, forward warp
  // round 6). The source nearest the desired centre leaves nothing out. Off: every reference's
  // quads, as before. Point splats (quad_splats false) and back-face culling (cull_back_faces)
  // never leave anything out.
  bool skip_covered_quads = true;
  Eigen::Vector3f background = Eigen::Vector3f::Zero();  // linear RGB of holes / background
  // Invalid pixels within the closing of the valid mask by a (2 r + 1)^2 square are holes and get
  // hole_fill; the rest stays background (core/warp.h). 0 disables hole filling.
  int hole_radius = 3;
};

struct Frame {
  Camera camera;
  cv::Mat3f rgb;    // linear RGB
  cv::Mat1b valid;  // 255 where a reference pixel landed (before hole filling)
  cv::Mat1f depth;  // z in the frame's camera; +inf for holes
  // Which reference pixel each frame pixel came from: reference index (-1 hole) and pixel index.
  cv::Mat1i source_reference;
  cv::Mat1i source_pixel;
  double warp_ms = 0, shade_ms = 0, total_ms = 0;
  int64_t specular_pixels = 0;  // pixels that ran the specular pass (0 for a diffuse scene)
};

// What a light change cost and reached.
struct LightUpdateStats {
  int64_t rays_traced = 0;
  int64_t pixels_lit_tested = 0;  // foreground pixels considered
  int64_t skipped_background = 0;
  int64_t skipped_facing_away = 0;   // n . l <= 0
  int64_t skipped_outside_cone = 0;  // spot
  int64_t skipped_out_of_range = 0;
  int64_t skipped_unchanged = 0;  // colour/intensity-only change: nothing traced
  double milliseconds = 0;
  // Area lights under an error target / time budget: the mean expected absolute error of the
  // pixels' visibility (AreaReportedError, core/visibility.h); 0 = exact.
  double error_estimate = 0;
  bool retraced = false;  // false when the change needed no shadow rays

  // Folds in the stats of another part of the same change (another reference, another tile row):
  // counts and milliseconds add up, error_estimate is the worse of the two, retraced if either.
  void Add(const LightUpdateStats& o) {
    rays_traced += o.rays_traced;
    pixels_lit_tested += o.pixels_lit_tested;
    skipped_background += o.skipped_background;
    skipped_facing_away += o.skipped_facing_away;
    skipped_outside_cone += o.skipped_outside_cone;
    skipped_out_of_range += o.skipped_out_of_range;
    skipped_unchanged += o.skipped_unchanged;
    milliseconds += o.milliseconds;
    error_estimate = error_estimate > o.error_estimate ? error_estimate : o.error_estimate;
    retraced = retraced || o.retraced;
  }
};

struct VisibilityBudget {
  double error_target = 0.0;    // area lights: stop sampling a pixel below this standard error
  double time_budget_ms = 0.0;  // area lights: stop refining when spent (0 = unlimited)
};

struct SceneOptions {
  SegmentationOptions segmentation;
  // Fast image-space simplification of the shadow mesh: maximum geometric error relative to the
  // pixel footprint (0 disables simplification).
  double simplify_error_pixels = 0.5;
  MaterialTable materials;
  int threads = 0;  // 0 = TBB default
};

enum class PreprocessStage { kSegment, kMesh, kNormals, kSimplify, kBvh, kVisibility, kDone };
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
  Status AddReference(const std::string& id, ReferenceImage ref, const ProgressFn& progress = {},
                      const std::atomic<bool>* cancel = nullptr);
  Status RemoveReference(const std::string& id);
  std::vector<ReferenceInfo> References() const;

  // Adds or replaces a light. A change that keeps the shadow geometry (colour, intensity) traces
  // nothing; otherwise only this light is retraced.
  StatusOr<LightUpdateStats> SetLight(const std::string& id, const Light& light,
                                      const VisibilityBudget& budget = {});
  // Progressive refinement: retraces light `id` with `budget` when the visibility it holds was
  // approximate (an area light traced under an error target or time budget) with an error
  // estimate above budget.error_target (0 = exact); otherwise traces nothing (retraced = false).
  // NOT_FOUND for an unknown id.
  StatusOr<LightUpdateStats> RefineLight(const std::string& id,
                                         const VisibilityBudget& budget = {});
  Status RemoveLight(const std::string& id);
  std::map<std::string, Light> Lights() const;

  StatusOr<Frame> Render(const Camera& camera, const RenderOptions& options = {}) const;

  // Visibility of one reference's pixels to one light, in [0, 1]; NOT_FOUND for unknown ids.
  StatusOr<cv::Mat1f> VisibilityMask(const std::string& reference_id,
                                     const std::string& light_id) const;
  // General visibility service: for each world point and each light, 1 if the light reaches the
  // point (fraction for area lights). Result is points.size() x lights, row-major.
  StatusOr<std::vector<float>> QueryPoints(std::span<const Eigen::Vector3d> points,
                                           std::span<const std::string> light_ids) const;

  const SceneOptions& options() const { return options_; }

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
};

std::string PreprocessStageName(PreprocessStage stage);

}  // namespace relight
