#include "core/scene.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "absl/cleanup/cleanup.h"
#include "core/bvh.h"
#include "core/environment.h"
#include "core/log.h"
#include "core/mesh.h"
#include "core/primary_sheets.h"
#include "core/raycast.h"
#include "core/shading_cache.h"
#include "core/shadow_mesh.h"
#include "core/shadow_ray.h"
#include "core/simplify.h"
#include "core/visibility.h"
#include "core/warp.h"

namespace relight {
namespace {

using Clock = std::chrono::steady_clock;

// The options of the visibility passes of a mutation; `tracing` from the scene's tuner.
VisibilityOptions PassOptions(ShadowTracing tracing, const std::atomic<bool>* cancel,
                              const VisibilityBudget& budget = {}) {
  VisibilityOptions options;
  options.tracing = tracing;
  options.budget = budget;
  options.cancel = cancel;
  return options;
}

double MillisecondsSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

// The §4.5 cache of one reference for the lights of one SceneState: computed on first use by a
// render, then shared by every frame until the lights or the references change.
struct ShadingCacheSlot {
  std::once_flag once;
  cv::Mat3f view_independent;
};

// One area light's unshadowed irradiance over one reference (core/shading_cache.h): computed on
// first use by a render, kept while the light and the reference stay (other lights' changes and
// visibility refinements do not touch it).
struct IrradianceSlot {
  std::once_flag once;
  cv::Mat3f map;
};

}  // namespace

// One reference and everything preprocessing derived from it. Immutable once built.
struct ReferenceEntry {
  std::string id;
  std::shared_ptr<const ReferenceImage> image;
  std::shared_ptr<const PreprocessedReference> prep;  // segmentation, full mesh, normals
  std::shared_ptr<const ComponentMesh> shadow_mesh;   // simplified, veil triangles dropped
  // Light-independent visibility data (points in the scene's BVH frame), built once.
  std::shared_ptr<const VisibilitySurface> surface;
  ReferenceInfo info;
  bool points_at_infinity = false;  // HasPointsAtInfinity(*image), core/environment.h
};

struct LightEntry {
  Light light;
  // The largest error estimate the visibility below reached; see Scene::RefineLight. `approximate`
  // says whether it is an estimate at all (error_estimate can read 0 for a budgeted mask whose
  // pixels' few samples all agreed: LightUpdateStats::approximate).
  double error_estimate = 0;
  bool approximate = false;
  // Visibility per reference id: one value per reference pixel in [0, 1].
  std::map<std::string, cv::Mat1f> visibility;
  // Per reference id, for lights with CachesIrradiance only: the unshadowed irradiance map.
  std::map<std::string, std::shared_ptr<IrradianceSlot>> irradiance;
  void AddIrradianceSlot(const std::string& reference_id) {
    if (CachesIrradiance(light)) irradiance[reference_id] = std::make_shared<IrradianceSlot>();
  }
};

// An immutable snapshot of the scene. Mutations copy it (cheap: shared pointers and reference-
// counted cv::Mat headers; planes are never written after publication) and publish a new one.
class SceneState {
 public:
  std::vector<ReferenceEntry> references;
  std::map<std::string, LightEntry> lights;
  // Shadow BVH over every reference's shadow mesh, primary BVH over the full-resolution meshes;
  // mesh_id = index into `references`. Null when there are no references.
  std::shared_ptr<const SceneBvh> shadow_bvh;
  std::shared_ptr<const SceneBvh> primary_bvh;
  // Per reference (same index): the quads an earlier reference holds (PrimarySheets::
  // covered_quads, selected over all references in this order); the forward warp skips them.
  std::shared_ptr<const std::vector<std::vector<uint8_t>>> covered_quads;
  // The local float frame of both BVHs: fixed by the first reference, kept while any remains.
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  bool has_origin = false;
  // Per reference (same index): the §4.5 cache for these lights.
  std::vector<std::shared_ptr<ShadingCacheSlot>> shading_cache;

  // The occluders' error bound that every shadow ray's offset includes: the largest simplifier
  // error, rounded up to a power of 2^(1/4) (at most 19 % more). Masks traced under one value
  // are only valid under that value, so a reference change that moves it retraces every mask
  // in full (AddReference, RemoveReference); the rounding makes that the exception: references
  // of similar footprints (errors within a few percent) keep the incremental updates.
  double OccluderMaxError() const {
    double e = 0;
    for (const auto& r : references) e = std::max(e, r.shadow_mesh->max_error);
    if (!(e > 0) || !std::isfinite(e)) return 0.0;
    return std::exp2(std::ceil(4.0 * std::log2(e)) / 4.0);
  }
  int IndexOf(const std::string& id) const {
    for (size_t i = 0; i < references.size(); ++i)
      if (references[i].id == id) return static_cast<int>(i);
    return -1;
  }
  VisibilityInput InputFor(size_t i) const {
    VisibilityInput in;
    in.reference = references[i].image.get();
    in.normals = &references[i].prep->normals;
    in.occluder_max_error = OccluderMaxError();
    in.surface = references[i].surface.get();
    return in;
  }
  void ResetShadingCache() {
    shading_cache.clear();
    for (size_t i = 0; i < references.size(); ++i)
      shading_cache.push_back(std::make_shared<ShadingCacheSlot>());
  }
};

namespace {

// The extent the BVH's float frame can hold, scene units. Embree drops every primitive with a
// coordinate at or above about 1.8e18 (measured with Debian's 3.13.5) and misses triangles whose
// edges are about 1e-15 (its products of coordinates underflow): both silently, so that shadows
// vanish and ray-cast views go empty. The limits keep three orders of magnitude from both.
constexpr double kMaxLocalExtent = 1e15;
constexpr double kMinFootprint = 1e-12;
// Scenes also lie within 1e18 of the world origin, as lights do (ValidateLight): a light's offset
// from the BVH's frame then stays below 2e18, whose float square (the pass's distance) is finite.
constexpr double kMaxWorldExtent = 1e18;

// INVALID_ARGUMENT, naming the pixel, when a foreground pixel of `ref` lies beyond
// kMaxLocalExtent of `origin` (the BVH's frame) or kMaxWorldExtent of the world origin, or its
// footprint z / f is below kMinFootprint.
Status CheckExtent(const std::string& id, const ReferenceImage& ref,
                   const Eigen::Vector3d& origin) {
  const double centre = (ref.camera.center() - origin).norm();
  const double f = ref.camera.focal_pixels();
  // Bounds first (one pass over the disparities, no ray per pixel: the call holds the scene's
  // write lock); the pixel is looked for only when they fail.
  float d_min = std::numeric_limits<float>::infinity(), d_max = 0.0f;
  for (int v = 0; v < ref.height(); ++v) {
    const float* row = ref.disparity[v];
    for (int u = 0; u < ref.width(); ++u)
      if (row[u] > 0.0f) {
        d_min = std::min(d_min, row[u]);
        d_max = std::max(d_max, row[u]);
      }
  }
  if (!(d_max > 0.0f)) return absl::OkStatus();  // all background
  double longest_ray = 0;                        // |P x| is largest at a corner of the image
  for (double u : {-0.5, ref.width() - 0.5})
    for (double v : {-0.5, ref.height() - 0.5})
      longest_ray = std::max(longest_ray, ref.camera.RayLength(u, v));
  const double world_centre = ref.camera.center().norm();
  if (centre + longest_ray / d_min <= kMaxLocalExtent &&
      world_centre + longest_ray / d_min <= kMaxWorldExtent && 1.0 / (d_max * f) >= kMinFootprint)
    return absl::OkStatus();
  for (int v = 0; v < ref.height(); ++v)
    for (int u = 0; u < ref.width(); ++u) {
      const double d = ref.disparity(v, u);
      if (!(d > 0)) continue;
      const double range = ref.camera.RangeFromDisparity(u, v, d);
      const double extent = centre + range;
      const double footprint = 1.0 / (d * f);
      if (!(world_centre + range <= kMaxWorldExtent))
        return absl::InvalidArgumentError(absl::StrCat(
            "reference \"", id, "\": pixel (", u, ", ", v, ") lies up to ", world_centre + range,
            " scene units from the world origin; scenes and lights are held within ",
            kMaxWorldExtent, " (move the scene's coordinates nearer the origin)"));
      if (!(extent <= kMaxLocalExtent) || !(footprint >= kMinFootprint))
        return absl::InvalidArgumentError(
            absl::StrCat("reference \"", id, "\": pixel (", u, ", ", v, ") lies ", extent,
                         " scene units from the scene's origin with a footprint of ", footprint,
                         "; the shadow engine holds ", kMinFootprint, " to ", kMaxLocalExtent,
                         " (rescale the scene's units)"));
    }
  return absl::OkStatus();
}

StatusOr<std::shared_ptr<const SceneBvh>> BuildBvh(const std::vector<const ComponentMesh*>& meshes,
                                                   const Eigen::Vector3d& origin) {
  BvhOptions options;
  options.origin = origin;
  return SceneBvh::Build(EmbreeDevice::Default(), meshes, options);
}

// Rebuilds both BVHs of `state` from its references.
Status RebuildBvhs(SceneState& state) {
  if (state.references.empty()) {
    state.shadow_bvh.reset();
    state.primary_bvh.reset();
    state.covered_quads.reset();
    state.has_origin = false;
    return absl::OkStatus();
  }
  std::vector<const ComponentMesh*> shadow, primary;
  std::vector<SheetSource> sheet_sources;
  for (const auto& r : state.references) {
    shadow.push_back(r.shadow_mesh.get());
    primary.push_back(&r.prep->mesh);
    sheet_sources.push_back({r.image.get(), &r.prep->mesh, &r.prep->normals});
  }
  RELIGHT_ASSIGN_OR_RETURN(state.shadow_bvh, BuildBvh(shadow, state.origin));
  // The ray cast's BVH: the full-resolution meshes, one sheet per surface (core/primary_sheets.h);
  // the shadow BVH keeps every reference's sheet.
  PrimarySheets sheets = SelectPrimarySheets(sheet_sources);
  state.covered_quads =
      std::make_shared<const std::vector<std::vector<uint8_t>>>(std::move(sheets.covered_quads));
  if (sheets.left_out == 0 && std::equal(shadow.begin(), shadow.end(), primary.begin())) {
    state.primary_bvh = state.shadow_bvh;  // no simplification, one sheet each: one BVH for both
  } else {
    BvhOptions options;
    options.origin = state.origin;
    const std::span<const std::vector<uint32_t>> subsets =
        sheets.left_out > 0 ? std::span<const std::vector<uint32_t>>(sheets.triangles)
                            : std::span<const std::vector<uint32_t>>();  // all: no id table
    RELIGHT_ASSIGN_OR_RETURN(state.primary_bvh,
                             SceneBvh::Build(EmbreeDevice::Default(), primary, subsets, options));
  }
  return absl::OkStatus();
}

}  // namespace

Scene::Scene(SceneOptions options)
    : options_(std::move(options)),
      state_(std::make_shared<SceneState>()),
      tracing_tuner_(options_.tracing_trial_min_rays) {}

Scene::~Scene() = default;

std::shared_ptr<const SceneState> Scene::Snapshot() const {
  std::lock_guard<std::mutex> lock(snapshot_mutex_);
  return state_;
}

void Scene::Publish(std::shared_ptr<const SceneState> state) {
  std::lock_guard<std::mutex> lock(snapshot_mutex_);
  state_ = std::move(state);
}

namespace {

// CANCELLED once `cancel` is set: an added reference is refused until its state is published.
Status CancelledUpload(const std::atomic<bool>* cancel, const std::string& id) {
  if (cancel != nullptr && cancel->load())
    return absl::CancelledError(absl::StrCat("reference \"", id, "\": cancelled; nothing added"));
  return absl::OkStatus();
}

}  // namespace

Status Scene::AddReference(const std::string& id, ReferenceImage ref, const ProgressFn& progress,
                           const std::atomic<bool>* cancel) {
  RELIGHT_ASSIGN_OR_RETURN(PreparedReference prepared,
                           PrepareReference(id, std::move(ref), progress, cancel));
  return CommitReference(std::move(prepared), progress, cancel);
}

StatusOr<PreparedReference> Scene::PrepareReference(const std::string& id, ReferenceImage ref,
                                                    const ProgressFn& progress,
                                                    const std::atomic<bool>* cancel) const {
  const auto start = Clock::now();
  auto report = [&](PreprocessStage stage, double fraction) {
    if (progress) progress(stage, fraction);
  };
  auto cancelled = [&] { return CancelledUpload(cancel, id); };
  if (id.empty()) return absl::InvalidArgumentError("reference id must not be empty");
  if (ref.name.empty()) ref.name = id;
  ValidationOptions validation;
  validation.max_pixels = options_.max_reference_pixels;
  RELIGHT_RETURN_IF_ERROR(ValidateReference(ref, validation));
  if (Snapshot()->IndexOf(id) >= 0)
    return absl::AlreadyExistsError(absl::StrCat("reference \"", id, "\" already exists"));

  // Preprocessing needs no lock: it reads only the new reference.
  MeshOptions mesh_options;
  // The float frame's origin is the reference camera's centre: a point at depth z then carries a
  // float error of about z * 6e-8, which scales like its pixel footprint z / f, so every depth in
  // the image keeps the same sub-pixel precision (a centroid would put near geometry far from the
  // origin when the image also holds very distant surfaces).
  mesh_options.origin = ref.camera.center();
  // A quantised source (16-bit PNG) widens the edge test by its step, never narrows it.
  SegmentationOptions segmentation = options_.segmentation;
  segmentation.depth_quantum = std::max(segmentation.depth_quantum, ref.depth_quantum);
  segmentation.disparity_quantum = std::max(segmentation.disparity_quantum, ref.disparity_quantum);
  report(PreprocessStage::kSegment, 0.0);
  auto prep = std::make_shared<PreprocessedReference>(Preprocess(ref, segmentation, mesh_options));
  RELIGHT_RETURN_IF_ERROR(cancelled());
  report(PreprocessStage::kNormals, 1.0);
  std::shared_ptr<const ComponentMesh> shadow_mesh;
  const GridErrorBound bound = FootprintErrorBound(ref, options_.simplify_error_pixels);
  if (bound.max_error > 0) {
    report(PreprocessStage::kSimplify, 0.0);
    shadow_mesh =
        std::make_shared<ComponentMesh>(SimplifyGrid(prep->mesh, prep->segmentation, ref, bound));
  } else {
    shadow_mesh = std::shared_ptr<const ComponentMesh>(prep, &prep->mesh);
  }
  // Veil triangles (edges along the line of sight: skins across depth edges, grazing surfaces)
  // cast false shadows on other references' surfaces: out of the shadow mesh only
  // (docs/visibility.md).
  shadow_mesh = std::make_shared<ComponentMesh>(
      DropGrazingTriangles(*shadow_mesh, ref.camera, kDefaultMinViewAngleDeg));
  report(PreprocessStage::kSimplify, 1.0);
  RELIGHT_RETURN_IF_ERROR(cancelled());
  PreparedReference prepared;
  prepared.id = id;
  prepared.image = std::make_shared<const ReferenceImage>(std::move(ref));
  prepared.prep = std::move(prep);
  prepared.shadow_mesh = std::move(shadow_mesh);
  prepared.mesh_origin = mesh_options.origin;
  prepared.points_at_infinity = HasPointsAtInfinity(*prepared.image);  // a scan: not under the lock
  prepared.prepare_ms = MillisecondsSince(start);
  return prepared;
}

Status Scene::CommitReference(PreparedReference prepared, const ProgressFn& progress,
                              const std::atomic<bool>* cancel) {
  const auto start = Clock::now();
  const std::string& id = prepared.id;
  auto report = [&](PreprocessStage stage, double fraction) {
    if (progress) progress(stage, fraction);
  };
  auto cancelled = [&] { return CancelledUpload(cancel, id); };
  if (prepared.image == nullptr || prepared.prep == nullptr || prepared.shadow_mesh == nullptr)
    return absl::InvalidArgumentError("CommitReference: not a prepared reference");
  RELIGHT_RETURN_IF_ERROR(cancelled());  // cancelled while the caller waited for its own lock
  const ReferenceImage& ref = *prepared.image;
  const std::shared_ptr<const PreprocessedReference>& prep = prepared.prep;
  const std::shared_ptr<const ComponentMesh>& shadow_mesh = prepared.shadow_mesh;

  std::lock_guard<std::mutex> write(write_mutex_);
  const std::shared_ptr<const SceneState> old = Snapshot();
  if (old->IndexOf(id) >= 0)
    return absl::AlreadyExistsError(absl::StrCat("reference \"", id, "\" already exists"));
  auto next = std::make_shared<SceneState>(*old);
  if (!next->has_origin) {
    next->origin = prepared.mesh_origin;
    next->has_origin = true;
  }
  RELIGHT_RETURN_IF_ERROR(CheckExtent(id, ref, next->origin));
  ReferenceEntry entry;
  entry.id = id;
  entry.image = prepared.image;
  entry.points_at_infinity = prepared.points_at_infinity;
  entry.prep = prep;
  entry.shadow_mesh = shadow_mesh;
  {
    VisibilityInput in;
    in.reference = entry.image.get();
    in.normals = &prep->normals;
    RELIGHT_ASSIGN_OR_RETURN(VisibilitySurface surface, VisibilitySurface::Build(in, next->origin));
    entry.surface = std::make_shared<const VisibilitySurface>(std::move(surface));
  }
  entry.info.id = id;
  entry.info.width = entry.image->width();
  entry.info.height = entry.image->height();
  entry.info.components = prep->segmentation.num_components();
  entry.info.triangles = static_cast<int64_t>(prep->mesh.num_triangles());
  entry.info.shadow_triangles = static_cast<int64_t>(shadow_mesh->num_triangles());
  next->references.push_back(entry);
  const size_t added = next->references.size() - 1;

  report(PreprocessStage::kBvh, 0.0);
  RELIGHT_RETURN_IF_ERROR(RebuildBvhs(*next));
  report(PreprocessStage::kBvh, 1.0);

  // Visibility: the new reference's pixels against everything; the old references' lit pixels
  // only against the new meshes (new occluders can only darken). Unless the new mesh changes the
  // occluders' error bound, which every ray's offset includes: then the old masks were traced
  // with another offset, and keeping any of their pixels would make the masks depend on the
  // order of the changes (SceneTest.IncrementalChangesEqualFromScratchWhenTheOffsetChanges).
  const bool same_offsets = old->OccluderMaxError() == next->OccluderMaxError();
  if (!next->lights.empty()) {
    // A CANCELLED pass fails the call like any other error: nothing added.
    const VisibilityOptions options = PassOptions(tracing_tuner_.Preferred(), cancel);
    std::shared_ptr<const SceneBvh> added_bvh;
    RELIGHT_ASSIGN_OR_RETURN(added_bvh, BuildBvh({shadow_mesh.get()}, next->origin));
    size_t done = 0;
    for (auto& [light_id, light_entry] : next->lights) {
      report(PreprocessStage::kVisibility, static_cast<double>(done++) / next->lights.size());
      // An approximate light's masks (an area light traced under an error target or budget) are
      // not updated in place either: a pixel at V = 1 may have stopped before strata that the old
      // meshes block, and tracing only the new meshes would lose them. Retraced in full, exactly.
      const bool retrace_all = !same_offsets || light_entry.approximate;
      for (size_t i = 0; i < next->references.size(); ++i) {
        const std::string& ref_id = next->references[i].id;
        StatusOr<cv::Mat1f> mask =
            i == added || retrace_all
                ? ComputeVisibility(*next->shadow_bvh, next->InputFor(i), light_entry.light,
                                    options)
                : UpdateForAddedOccluders(*next->shadow_bvh, *added_bvh, next->InputFor(i),
                                          light_entry.light, light_entry.visibility[ref_id],
                                          options);
        if (absl::IsCancelled(mask.status())) {
          // CANCELLED whatever the flag reads now (a caller may clear it again): nothing added.
          const Status c = cancelled();
          return c.ok() ? mask.status() : c;
        }
        if (!mask.ok()) return mask.status();
        light_entry.visibility[ref_id] = *std::move(mask);
      }
      if (retrace_all) {  // every mask traced exactly
        light_entry.error_estimate = 0.0;
        light_entry.approximate = false;
      }
      light_entry.AddIrradianceSlot(next->references[added].id);
    }
  }
  next->references[added].info.preprocess_ms = prepared.prepare_ms + MillisecondsSince(start);
  next->ResetShadingCache();
  RELIGHT_RETURN_IF_ERROR(cancelled());  // the last point where the reference can be refused
  Publish(std::move(next));
  report(PreprocessStage::kDone, 1.0);
  return absl::OkStatus();
}

Status Scene::RemoveReference(const std::string& id, const std::atomic<bool>* cancel,
                              const std::function<Status()>& before_publish) {
  std::lock_guard<std::mutex> write(write_mutex_);
  const std::shared_ptr<const SceneState> old = Snapshot();
  const int index = old->IndexOf(id);
  if (index < 0) return absl::NotFoundError(absl::StrCat("reference \"", id, "\" not found"));
  auto next = std::make_shared<SceneState>(*old);
  next->references.erase(next->references.begin() + index);
  RELIGHT_RETURN_IF_ERROR(RebuildBvhs(*next));
  // As in AddReference: a changed error bound (the removed mesh had the largest) retraces all.
  const bool same_offsets = old->OccluderMaxError() == next->OccluderMaxError();
  const VisibilityOptions options = PassOptions(tracing_tuner_.Preferred(), cancel);
  for (auto& [light_id, light_entry] : next->lights) {
    light_entry.visibility.erase(id);
    light_entry.irradiance.erase(id);
    // Removed occluders can only brighten: retrace the shadowed pixels only.
    for (size_t i = 0; i < next->references.size(); ++i) {
      const std::string& ref_id = next->references[i].id;
      auto mask =
          same_offsets
              ? UpdateForRemovedOccluders(*next->shadow_bvh, next->InputFor(i), light_entry.light,
                                          light_entry.visibility[ref_id], options)
              : ComputeVisibility(*next->shadow_bvh, next->InputFor(i), light_entry.light, options);
      if (absl::IsCancelled(mask.status()))
        return absl::CancelledError(
            absl::StrCat("reference \"", id, "\": removal cancelled; nothing changed"));
      if (!mask.ok()) return mask.status();
      light_entry.visibility[ref_id] = *std::move(mask);
    }
    // Every mask traced exactly, or none left (no reference: nothing is approximate, and a later
    // RefineLight would report a retrace of nothing).
    if (!same_offsets || next->references.empty()) {
      light_entry.error_estimate = 0.0;
      light_entry.approximate = false;
    }
  }
  next->ResetShadingCache();
  if (before_publish) RELIGHT_RETURN_IF_ERROR(before_publish());
  Publish(std::move(next));
  return absl::OkStatus();
}

std::vector<ReferenceInfo> Scene::References() const {
  std::vector<ReferenceInfo> out;
  for (const auto& r : Snapshot()->references) out.push_back(r.info);
  return out;
}

StatusOr<LightUpdateStats> Scene::SetLight(const std::string& id, const Light& requested,
                                           const VisibilityBudget& budget,
                                           const std::atomic<bool>* cancel) {
  if (id.empty()) return absl::InvalidArgumentError("light id must not be empty");
  RELIGHT_RETURN_IF_ERROR(ValidateLight(requested));
  const Light light = CanonicalLight(requested);
  std::lock_guard<std::mutex> write(write_mutex_);
  const auto start = Clock::now();  // the change's own time, not the wait for the lock
  const std::shared_ptr<const SceneState> old = Snapshot();
  auto next = std::make_shared<SceneState>(*old);
  const auto previous = old->lights.find(id);
  const Light* previous_light = previous == old->lights.end() ? nullptr : &previous->second.light;
  LightEntry entry;
  entry.light = light;
  LightUpdateStats total;
  // A point-like light traced anew is one trial of the scene's tuner: all its passes trace one
  // way, so that over the trials every reference is timed both ways. Other edits (area lights,
  // colour-only changes) follow the tuner's preference.
  const bool trial = (light.kind != LightKind::kArea || IsDegenerateArea(light)) &&
                     (previous_light == nullptr || !SameShadowGeometry(*previous_light, light));
  int64_t expected_rays = 0;
  for (const auto& r : next->references)
    expected_rays += r.surface != nullptr ? static_cast<int64_t>(r.surface->points().size()) : 0;
  const VisibilityOptions options = PassOptions(
      trial ? tracing_tuner_.Choose(expected_rays) : tracing_tuner_.Preferred(), cancel, budget);
  const auto trace_start = Clock::now();
  // Every trial ends with a Record, also when a pass fails or is cancelled (untimed: 0 rays),
  // which gives its exploration slot back.
  int64_t trial_rays = 0;
  double trial_seconds = 0.0;
  absl::Cleanup trial_end = [&] {
    if (trial) tracing_tuner_.Record(options.tracing, trial_rays, trial_seconds);
  };
  for (size_t i = 0; i < next->references.size(); ++i) {
    const std::string& ref_id = next->references[i].id;
    cv::Mat1f previous_mask;
    if (previous_light != nullptr) {
      auto it = previous->second.visibility.find(ref_id);
      if (it != previous->second.visibility.end()) previous_mask = it->second;
    }
    LightUpdateStats stats;
    auto mask = UpdateLight(*next->shadow_bvh, next->InputFor(i),
                            previous_mask.empty() ? nullptr : previous_light, previous_mask, light,
                            options, &stats);
    if (absl::IsCancelled(mask.status()))
      return absl::CancelledError(absl::StrCat("light \"", id, "\": cancelled; nothing changed"));
    if (!mask.ok()) return mask.status();
    entry.visibility[ref_id] = *std::move(mask);
    entry.AddIrradianceSlot(ref_id);  // this light's maps only: the others' stay
    total.Add(stats);
  }
  trial_rays = total.rays_traced;
  trial_seconds = MillisecondsSince(trace_start) * 1e-3;
  // A change that traced nothing keeps the old masks, and with them their error, which is also
  // the answer's (a caller that refines approximate lights must see that this one still is).
  const bool traced = total.retraced || previous_light == nullptr;
  entry.error_estimate = traced ? total.error_estimate : previous->second.error_estimate;
  entry.approximate = traced ? total.approximate : previous->second.approximate;
  total.error_estimate = entry.error_estimate;
  total.approximate = entry.approximate;
  next->lights[id] = std::move(entry);
  next->ResetShadingCache();  // colour changes still change the cached shading
  Publish(std::move(next));
  total.milliseconds = MillisecondsSince(start);
  return total;
}

StatusOr<LightUpdateStats> Scene::RefineLight(const std::string& id, const VisibilityBudget& budget,
                                              const std::atomic<bool>* cancel) {
  std::lock_guard<std::mutex> write(write_mutex_);
  const auto start = Clock::now();  // the refinement's own time, not the wait for the lock
  const std::shared_ptr<const SceneState> old = Snapshot();
  const auto found = old->lights.find(id);
  if (found == old->lights.end())
    return absl::NotFoundError(absl::StrCat("light \"", id, "\" not found"));
  LightUpdateStats total;
  // Nothing to do for an exact light, or one whose estimate meets the target asked for (a target
  // of 0 asks for exact masks); the answer is then the light's own estimate.
  const LightEntry& now = found->second;
  if (!now.approximate || (budget.error_target > 0 && now.error_estimate <= budget.error_target)) {
    total.error_estimate = now.error_estimate;
    total.approximate = now.approximate;
    return total;
  }
  auto next = std::make_shared<SceneState>(*old);
  LightEntry& entry = next->lights[id];
  const VisibilityOptions options = PassOptions(tracing_tuner_.Preferred(), cancel, budget);
  for (size_t i = 0; i < next->references.size(); ++i) {
    LightUpdateStats stats;
    auto mask =
        ComputeVisibility(*next->shadow_bvh, next->InputFor(i), entry.light, options, &stats);
    if (absl::IsCancelled(mask.status()))
      return absl::CancelledError(
          absl::StrCat("light \"", id, "\": refinement cancelled; nothing changed"));
    if (!mask.ok()) return mask.status();
    entry.visibility[next->references[i].id] = *std::move(mask);
    total.Add(stats);
  }
  total.milliseconds = MillisecondsSince(start);
  // A refinement whose budget ran out before it reached the masks it would replace (a time budget
  // shorter than the first batch) keeps them: refining never makes a light worse.
  if (total.approximate && !(total.error_estimate <= found->second.error_estimate)) {
    total.retraced = false;
    total.error_estimate = found->second.error_estimate;
    total.approximate = found->second.approximate;
    return total;
  }
  total.retraced = true;
  entry.error_estimate = total.error_estimate;
  entry.approximate = total.approximate;
  next->ResetShadingCache();
  Publish(std::move(next));
  return total;
}

Status Scene::RemoveLight(const std::string& id) {
  std::lock_guard<std::mutex> write(write_mutex_);
  const std::shared_ptr<const SceneState> old = Snapshot();
  if (old->lights.find(id) == old->lights.end())
    return absl::NotFoundError(absl::StrCat("light \"", id, "\" not found"));
  auto next = std::make_shared<SceneState>(*old);
  next->lights.erase(id);
  next->ResetShadingCache();
  Publish(std::move(next));
  return absl::OkStatus();
}

std::map<std::string, Light> Scene::Lights() const {
  std::map<std::string, Light> out;
  for (const auto& [id, entry] : Snapshot()->lights) out[id] = entry.light;
  return out;
}

StatusOr<Frame> Scene::Render(const Camera& camera, const RenderOptions& options) const {
  const std::shared_ptr<const SceneState> state = Snapshot();
  std::vector<Light> lights;
  std::vector<const LightEntry*> entries;
  for (const auto& [id, entry] : state->lights) {
    lights.push_back(entry.light);
    entries.push_back(&entry);
  }
  std::vector<ViewSource> sources(state->references.size());
  for (size_t i = 0; i < state->references.size(); ++i) {
    const ReferenceEntry& r = state->references[i];
    ViewSource& s = sources[i];
    s.ref = r.image.get();
    s.normals = &r.prep->normals;
    s.segmentation = &r.prep->segmentation;
    s.mesh = &r.prep->mesh;
    s.points_at_infinity = r.points_at_infinity;
    if (state->covered_quads != nullptr && i < state->covered_quads->size() &&
        !(*state->covered_quads)[i].empty())
      s.covered_quads = (*state->covered_quads)[i];
    for (const LightEntry* e : entries) {
      auto it = e->visibility.find(r.id);
      s.visibility.push_back(it == e->visibility.end() ? nullptr : &it->second);
    }
  }
  if (options.use_shading_cache) {
    for (size_t i = 0; i < sources.size(); ++i) {
      ShadingCacheSlot& slot = *state->shading_cache[i];
      std::call_once(slot.once, [&] {
        std::vector<const cv::Mat3f*> maps(lights.size(), nullptr);
        for (size_t l = 0; l < entries.size(); ++l) {
          auto it = entries[l]->irradiance.find(state->references[i].id);
          if (it == entries[l]->irradiance.end()) continue;  // point-like: on the fly
          IrradianceSlot& e = *it->second;
          std::call_once(e.once, [&] {
            e.map = UnshadowedIrradianceMap(sources[i], lights[l]);
            irradiance_maps_computed_.fetch_add(1, std::memory_order_relaxed);
          });
          maps[l] = &e.map;
        }
        slot.view_independent =
            ViewIndependentShadingFromMaps(sources[i], lights, maps, options_.materials);
      });
      sources[i].view_independent = &slot.view_independent;
    }
  }
  if (options.mode == ViewMode::kRayCast && state->primary_bvh != nullptr &&
      std::max(camera.K()(0, 0), camera.K()(1, 1)) <= kMaxRayCastFocalPixels)
    return RenderRayCast(camera, *state->primary_bvh, sources, lights, options_.materials, options);
  return RenderForwardWarp(camera, sources, lights, options_.materials, options);
}

StatusOr<cv::Mat1f> Scene::VisibilityMask(const std::string& reference_id,
                                          const std::string& light_id) const {
  const std::shared_ptr<const SceneState> state = Snapshot();
  const int index = state->IndexOf(reference_id);
  if (index < 0)
    return absl::NotFoundError(absl::StrCat("reference \"", reference_id, "\" not found"));
  auto light = state->lights.find(light_id);
  if (light == state->lights.end())
    return absl::NotFoundError(absl::StrCat("light \"", light_id, "\" not found"));
  auto mask = light->second.visibility.find(reference_id);
  if (mask == light->second.visibility.end())
    return absl::InternalError("visibility missing for an existing reference and light");
  return mask->second.clone();
}

StatusOr<std::vector<float>> Scene::QueryPoints(std::span<const Eigen::Vector3d> points,
                                                std::span<const std::string> light_ids,
                                                int64_t max_rays) const {
  const std::shared_ptr<const SceneState> state = Snapshot();
  std::vector<Light> lights;
  int64_t samples = 0;
  for (const std::string& id : light_ids) {
    auto it = state->lights.find(id);
    if (it == state->lights.end())
      return absl::NotFoundError(absl::StrCat("light \"", id, "\" not found"));
    // Visibility does not depend on the light's intensity (a black or faint light still casts
    // its shadows): sample a unit-intensity copy, as the mask passes do.
    Light unit = it->second.light;
    unit.intensity = Eigen::Vector3f::Ones();
    lights.push_back(unit);
    samples += SampleCount(it->second.light);
  }
  int64_t wanted = 0;  // saturating: light ids may repeat, core Lights have no samples bound
  if (__builtin_mul_overflow(static_cast<int64_t>(points.size()), samples, &wanted))
    wanted = std::numeric_limits<int64_t>::max();
  if (max_rays > 0 && wanted > max_rays)
    return absl::ResourceExhaustedError(absl::StrCat(
        "points x light samples: at most ", max_rays, " shadow rays per call, got ", points.size(),
        " x ", samples, " = ", wanted, " (split the points over several calls)"));
  for (size_t i = 0; i < points.size(); ++i) {
    if (!points[i].allFinite())
      return absl::InvalidArgumentError(absl::StrCat("points[", i, "] is not finite"));
    // The bound of references and lights (CheckExtent, ValidateLight): beyond it the ray's float
    // origin overflows or means nothing.
    if (!(points[i].stableNorm() <= kMaxWorldExtent))
      return absl::InvalidArgumentError(absl::StrCat("points[", i, "]: farther than ",
                                                     kMaxWorldExtent, " from the world origin"));
  }
  std::vector<float> out(points.size() * lights.size(), 1.0f);
  if (state->shadow_bvh == nullptr) return out;  // nothing can block
  const double max_error = state->OccluderMaxError();
  std::vector<ShadowRay> rays;
  std::vector<uint8_t> occluded;
  for (size_t p = 0; p < points.size(); ++p) {
    const Eigen::Vector3d local = points[p] - state->origin;
    for (size_t l = 0; l < lights.size(); ++l) {
      // A free point has no surface and no footprint: the offset covers float error and the
      // occluders' approximation error only. Samples are equally weighted.
      const int n = SampleCount(lights[l]);
      rays.clear();
      int no_ray_lit = 0;
      for (int s = 0; s < n; ++s) {
        const LightSample ls = SampleLight(lights[l], points[p], s);
        // Outside a cone, beyond range, behind a one-sided emitter: this sample does not reach.
        if (ls.irradiance.isZero(0.0f)) continue;
        ShadowRay ray;
        const double offset = ShadowRayOffset(local, 0.0, max_error, 0.0);
        if (SpawnShadowRay(local, ls.wi, ls.wi, ls.distance, offset, &ray))
          rays.push_back(ray);
        else
          ++no_ray_lit;
      }
      occluded.assign(rays.size(), 0);
      state->shadow_bvh->Occluded(rays, occluded);
      int lit = no_ray_lit;
      for (uint8_t o : occluded) lit += o == 0;
      out[p * lights.size() + l] = static_cast<float>(lit) / static_cast<float>(n);
    }
  }
  return out;
}

std::string PreprocessStageName(PreprocessStage stage) {
  switch (stage) {
    case PreprocessStage::kSegment:
      return "segment";
    case PreprocessStage::kMesh:
      return "mesh";
    case PreprocessStage::kNormals:
      return "normals";
    case PreprocessStage::kSimplify:
      return "simplify";
    case PreprocessStage::kBvh:
      return "bvh";
    case PreprocessStage::kVisibility:
      return "visibility";
    case PreprocessStage::kDone:
      return "done";
  }
  return "unknown";
}

}  // namespace relight
