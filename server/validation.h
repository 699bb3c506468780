// One validation function per RPC. Each checks its request completely before anything runs and
// returns the parsed values; errors name the bad field by its path in the request
// (INVALID_ARGUMENT "header.camera.k: fx must be > 0"), or RESOURCE_EXHAUSTED for limits.
// Existence checks (NOT_FOUND, ALREADY_EXISTS) belong to the scene store, which owns the state.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "core/camera.h"
#include "core/image_io.h"
#include "core/lights.h"
#include "core/scene.h"
#include "relight/v1/relight.pb.h"
#include "server/limits.h"

namespace relight::server {

Status ValidateCreateScene(const v1::CreateSceneRequest& request);
StatusOr<std::string> ValidateGetScene(const v1::GetSceneRequest& request);
StatusOr<std::string> ValidateDeleteScene(const v1::DeleteSceneRequest& request);
StatusOr<std::string> ValidateListReferences(const v1::ListReferencesRequest& request);

struct ReferenceId {
  std::string scene, reference;
};
StatusOr<ReferenceId> ValidateDeleteReference(const v1::DeleteReferenceRequest& request);

struct UploadPlan {
  std::string scene, reference;
  std::optional<Camera> camera;
  DepthKind depth_kind = DepthKind::kZDepth;
  v1::ReferenceFormat format = v1::REFERENCE_FORMAT_EXR;
  ValidationOptions validation;
  double depth_scale = 1000;
  bool points_at_infinity = false;  // header.points_at_infinity
};
// The first message of UploadReference.
StatusOr<UploadPlan> ValidateUploadHeader(const v1::UploadHeader& header, const Limits& limits);

struct LightEditPlan {
  std::string scene, light_id;
  Light light;
  VisibilityBudget budget;
};
StatusOr<LightEditPlan> ValidateCreateLight(const v1::CreateLightRequest& request,
                                            const std::string& field = "");
StatusOr<LightEditPlan> ValidateUpdateLight(const v1::UpdateLightRequest& request,
                                            const std::string& field = "");
struct LightId {
  std::string scene, light;
};
StatusOr<LightId> ValidateDeleteLight(const v1::DeleteLightRequest& request,
                                      const std::string& field = "");
StatusOr<std::string> ValidateListLights(const v1::ListLightsRequest& request);

struct MaskPlan {
  std::string scene, reference, light;
};
StatusOr<MaskPlan> ValidateGetVisibilityMask(const v1::GetVisibilityMaskRequest& request);

struct QueryPlan {
  std::string scene;
  std::vector<Eigen::Vector3d> points;
  std::vector<std::string> light_ids;  // empty: every light
};
StatusOr<QueryPlan> ValidateQueryVisibility(const v1::QueryVisibilityRequest& request);
// QueryVisibility's work per call, checked once its lights are known (an empty list means every
// light of the scene): RESOURCE_EXHAUSTED beyond kMaxQueryValues answers (points x lights, about
// 4 MB of floats) or kMaxQueryRays shadow rays (points x the lights' samples; about a second of
// one pool thread), so that no call allocates without bound or holds the pool shared by every
// scene's viewers for long.
inline constexpr int64_t kMaxQueryValues = 1000000;
inline constexpr int64_t kMaxQueryRays = int64_t{1} << 24;
Status CheckQueryWork(const QueryPlan& plan, const std::map<std::string, Light>& scene_lights);

// RenderSettings with the documented defaults applied.
struct RenderPlan {
  ImageEncoding encoding = ImageEncoding::kJpeg;
  v1::Encoding wire_encoding = v1::ENCODING_JPEG;
  int jpeg_quality = 90;
  float exposure = 0;
  RenderOptions options;
  int max_message_bytes = 4 * 1024 * 1024 - 64 * 1024;
  int refine_delay_ms = 150;  // < 0: no refinement
  // RenderSettings.splat left unspecified: StreamViews may draw its fast frames with points
  // (StreamRefines() streams only; RenderView and explicit settings use options.quad_splats).
  bool splat_unspecified = true;
  // Whether a StreamViews call with this plan sends a refined frame at rest (JPEG only: the
  // lossless encodings are final already).
  bool StreamRefines() const { return refine_delay_ms >= 0 && encoding == ImageEncoding::kJpeg; }
};
StatusOr<RenderPlan> ValidateRenderSettings(const v1::RenderSettings& settings,
                                            const std::string& field);

struct ViewPlan {
  std::string scene;
  Camera camera;
  RenderPlan render;
};
StatusOr<ViewPlan> ValidateRenderView(const v1::RenderViewRequest& request, const Limits& limits);

// A StreamViews message. The first must name the scene and carry a camera; later ones may carry
// a camera, settings and light edits (validated when applied, by ValidateCreateLight & co. with
// the field prefix "light_edits[i]").
// Light edits one ViewRequest may carry (RESOURCE_EXHAUSTED beyond): each traces shadow rays and
// answers a light_change result, which the stream queues until the client reads it.
inline constexpr int kMaxLightEditsPerViewRequest = 64;
struct ViewUpdate {
  std::string scene;  // first message only
  std::optional<Camera> camera;
  std::optional<RenderPlan> settings;
};
StatusOr<ViewUpdate> ValidateViewRequest(const v1::ViewRequest& request, bool first,
                                         const Limits& limits);

StatusOr<std::string> ValidateWatchScene(const v1::WatchSceneRequest& request);

}  // namespace relight::server
