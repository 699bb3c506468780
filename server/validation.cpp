#include "server/validation.h"

#include <cmath>
#include <unordered_map>

#include "core/image_io.h"
#include "server/convert.h"
#include "server/names.h"

namespace relight::server {
namespace {

std::string Path(const std::string& prefix, const char* field) {
  return prefix.empty() ? std::string(field) : absl::StrCat(prefix, ".", field);
}

}  // namespace

Status ValidateCreateScene(const v1::CreateSceneRequest& request) {
  RELIGHT_RETURN_IF_ERROR(ValidateId(request.scene_id(), "scene_id"));
  if (request.display_name().size() > 256)
    return absl::InvalidArgumentError("display_name: at most 256 bytes");
  return absl::OkStatus();
}

StatusOr<std::string> ValidateGetScene(const v1::GetSceneRequest& request) {
  return ParseSceneName(request.name(), "name");
}
StatusOr<std::string> ValidateDeleteScene(const v1::DeleteSceneRequest& request) {
  return ParseSceneName(request.name(), "name");
}
StatusOr<std::string> ValidateListReferences(const v1::ListReferencesRequest& request) {
  return ParseSceneName(request.parent(), "parent");
}

StatusOr<ReferenceId> ValidateDeleteReference(const v1::DeleteReferenceRequest& request) {
  RELIGHT_ASSIGN_OR_RETURN(ChildName n, ParseChildName(request.name(), "references", "name"));
  return ReferenceId{n.scene, n.id};
}

StatusOr<UploadPlan> ValidateUploadHeader(const v1::UploadHeader& h, const Limits& limits) {
  UploadPlan plan;
  RELIGHT_ASSIGN_OR_RETURN(plan.scene, ParseSceneName(h.parent(), "header.parent"));
  RELIGHT_RETURN_IF_ERROR(ValidateId(h.reference_id(), "header.reference_id"));
  plan.reference = h.reference_id();
  if (h.size_bytes() <= 0)
    return absl::InvalidArgumentError(
        absl::StrCat("header.size_bytes: must be > 0, got ", h.size_bytes()));
  if (limits.max_upload_bytes > 0 && h.size_bytes() > limits.max_upload_bytes)
    return absl::ResourceExhaustedError(absl::StrCat("header.size_bytes: ", h.size_bytes(),
                                                     " exceeds the upload limit ",
                                                     limits.max_upload_bytes));
  switch (h.checksum_kind()) {
    case v1::CHECKSUM_KIND_SHA256:
      if (h.checksum().size() != 32)
        return absl::InvalidArgumentError(
            absl::StrCat("header.checksum: SHA-256 needs 32 bytes, got ", h.checksum().size()));
      break;
    case v1::CHECKSUM_KIND_CRC32C:
      if (h.checksum().size() != 4)
        return absl::InvalidArgumentError(
            absl::StrCat("header.checksum: CRC32C needs 4 bytes, got ", h.checksum().size()));
      break;
    default:
      return absl::InvalidArgumentError(
          "header.checksum_kind: must be CHECKSUM_KIND_SHA256 or CHECKSUM_KIND_CRC32C");
  }
  if (h.has_camera()) {
    RELIGHT_ASSIGN_OR_RETURN(plan.camera,
                             CameraFromProto(h.camera(), "header.camera", limits.max_image_pixels));
  }
  RELIGHT_ASSIGN_OR_RETURN(plan.depth_kind,
                           DepthKindFromProto(h.depth_kind(), "header.depth_kind"));
  switch (h.format()) {
    case v1::REFERENCE_FORMAT_UNSPECIFIED:
    case v1::REFERENCE_FORMAT_EXR:
      plan.format = v1::REFERENCE_FORMAT_EXR;
      break;
    case v1::REFERENCE_FORMAT_PNG_DEPTH16:
      plan.format = v1::REFERENCE_FORMAT_PNG_DEPTH16;
      if (!plan.camera)
        return absl::InvalidArgumentError(
            "header.camera: required for REFERENCE_FORMAT_PNG_DEPTH16");
      if (h.colour_size_bytes() <= 0 || h.colour_size_bytes() >= h.size_bytes())
        return absl::InvalidArgumentError(
            absl::StrCat("header.colour_size_bytes: must be in [1, size_bytes - 1], got ",
                         h.colour_size_bytes()));
      if (!(h.depth_scale() == 0 ||
            (h.depth_scale() >= kMinPngDepthScale && h.depth_scale() <= kMaxPngDepthScale)))
        return absl::InvalidArgumentError(absl::StrCat("header.depth_scale: must be in [",
                                                       kMinPngDepthScale, ", ", kMaxPngDepthScale,
                                                       "] (0 = 1000), got ", h.depth_scale()));
      plan.depth_scale = h.depth_scale() > 0 ? h.depth_scale() : 1000.0;
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("header.format: unknown value ", static_cast<int>(h.format())));
  }
  if (h.request_id().size() > 128)
    return absl::InvalidArgumentError("header.request_id: at most 128 bytes");
  plan.validation.mask_non_finite = h.mask_non_finite();
  plan.points_at_infinity = h.points_at_infinity();
  plan.validation.max_pixels = ReferencePixelLimit(limits);
  return plan;
}

StatusOr<LightEditPlan> ValidateCreateLight(const v1::CreateLightRequest& request,
                                            const std::string& field) {
  LightEditPlan plan;
  RELIGHT_ASSIGN_OR_RETURN(plan.scene, ParseSceneName(request.parent(), Path(field, "parent")));
  RELIGHT_RETURN_IF_ERROR(ValidateId(request.light_id(), Path(field, "light_id")));
  plan.light_id = request.light_id();
  if (!request.has_light())
    return absl::InvalidArgumentError(Path(field, "light") + ": is required");
  RELIGHT_ASSIGN_OR_RETURN(plan.light, LightFromProto(request.light(), Path(field, "light")));
  RELIGHT_ASSIGN_OR_RETURN(plan.budget, BudgetFromProto(request.budget(), Path(field, "budget")));
  return plan;
}

StatusOr<LightEditPlan> ValidateUpdateLight(const v1::UpdateLightRequest& request,
                                            const std::string& field) {
  LightEditPlan plan;
  if (!request.has_light())
    return absl::InvalidArgumentError(Path(field, "light") + ": is required");
  RELIGHT_ASSIGN_OR_RETURN(
      ChildName n, ParseChildName(request.light().name(), "lights", Path(field, "light.name")));
  plan.scene = n.scene;
  plan.light_id = n.id;
  RELIGHT_ASSIGN_OR_RETURN(plan.light, LightFromProto(request.light(), Path(field, "light")));
  RELIGHT_ASSIGN_OR_RETURN(plan.budget, BudgetFromProto(request.budget(), Path(field, "budget")));
  return plan;
}

StatusOr<LightId> ValidateDeleteLight(const v1::DeleteLightRequest& request,
                                      const std::string& field) {
  RELIGHT_ASSIGN_OR_RETURN(ChildName n,
                           ParseChildName(request.name(), "lights", Path(field, "name")));
  return LightId{n.scene, n.id};
}

StatusOr<std::string> ValidateListLights(const v1::ListLightsRequest& request) {
  return ParseSceneName(request.parent(), "parent");
}

StatusOr<MaskPlan> ValidateGetVisibilityMask(const v1::GetVisibilityMaskRequest& request) {
  RELIGHT_ASSIGN_OR_RETURN(ChildName ref,
                           ParseChildName(request.reference(), "references", "reference"));
  RELIGHT_ASSIGN_OR_RETURN(ChildName light, ParseChildName(request.light(), "lights", "light"));
  if (ref.scene != light.scene)
    return absl::InvalidArgumentError(absl::StrCat(
        "light: \"", request.light(), "\" is not in the reference's scene \"", ref.scene, "\""));
  return MaskPlan{ref.scene, ref.id, light.id};
}

StatusOr<QueryPlan> ValidateQueryVisibility(const v1::QueryVisibilityRequest& request) {
  QueryPlan plan;
  RELIGHT_ASSIGN_OR_RETURN(plan.scene, ParseSceneName(request.parent(), "parent"));
  if (request.points_size() == 0) return absl::InvalidArgumentError("points: must not be empty");
  if (request.points_size() > 1000000)  // a limit, as the proto says: not a malformed request
    return absl::ResourceExhaustedError(
        absl::StrCat("points: at most 1000000 per call, got ", request.points_size()));
  plan.points.reserve(request.points_size());
  for (int i = 0; i < request.points_size(); ++i) {
    const auto& p = request.points(i);
    Eigen::Vector3d v(p.x(), p.y(), p.z());
    if (!v.allFinite())
      return absl::InvalidArgumentError(absl::StrCat("points[", i, "]: must be finite"));
    plan.points.push_back(v);
  }
  std::unordered_map<std::string, int> first_index;
  for (int i = 0; i < request.lights_size(); ++i) {
    RELIGHT_ASSIGN_OR_RETURN(
        ChildName n, ParseChildName(request.lights(i), "lights", absl::StrCat("lights[", i, "]")));
    if (n.scene != plan.scene)
      return absl::InvalidArgumentError(
          absl::StrCat("lights[", i, "]: not in scene \"", plan.scene, "\""));
    // A repeat would only multiply the work and the answer (and is a client bug). A map of first
    // indices: a request can name some 400,000 lights within the receive limit.
    const auto [first, inserted] = first_index.emplace(n.id, i);
    if (!inserted)
      return absl::InvalidArgumentError(absl::StrCat(
          "lights[", i, "]: repeats lights[", first->second, "] (\"", request.lights(i), "\")"));
    plan.light_ids.push_back(n.id);
  }
  return plan;
}

Status CheckQueryWork(const QueryPlan& plan, const std::map<std::string, Light>& scene_lights) {
  const int64_t points = static_cast<int64_t>(plan.points.size());
  const int64_t lights = static_cast<int64_t>(plan.light_ids.size());
  if (points * lights > kMaxQueryValues)
    return absl::ResourceExhaustedError(absl::StrCat(
        "points x lights: at most ", kMaxQueryValues, " values per call, got ", points, " x ",
        lights, " = ", points * lights, " (split the points over several calls)"));
  int64_t samples = 0;  // shadow rays per point, at most (unknown lights are NOT_FOUND later)
  for (const std::string& id : plan.light_ids) {
    auto it = scene_lights.find(id);
    if (it != scene_lights.end()) samples += SampleCount(it->second);
  }
  if (points * samples > kMaxQueryRays)
    return absl::ResourceExhaustedError(absl::StrCat(
        "points x light samples: at most ", kMaxQueryRays, " shadow rays per call, got ", points,
        " x ", samples, " = ", points * samples, " (split the points over several calls)"));
  return absl::OkStatus();
}

StatusOr<RenderPlan> ValidateRenderSettings(const v1::RenderSettings& s, const std::string& field) {
  RenderPlan plan;
  switch (s.encoding()) {
    case v1::ENCODING_UNSPECIFIED:
    case v1::ENCODING_JPEG:
      plan.encoding = ImageEncoding::kJpeg;
      plan.wire_encoding = v1::ENCODING_JPEG;
      break;
    case v1::ENCODING_PNG:
      plan.encoding = ImageEncoding::kPng;
      plan.wire_encoding = v1::ENCODING_PNG;
      break;
    case v1::ENCODING_EXR:
      plan.encoding = ImageEncoding::kExr;
      plan.wire_encoding = v1::ENCODING_EXR;
      break;
    case v1::ENCODING_RAW:
      plan.encoding = ImageEncoding::kRaw;
      plan.wire_encoding = v1::ENCODING_RAW;
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat(field, ".encoding: unknown value ", static_cast<int>(s.encoding())));
  }
  if (s.jpeg_quality() < 0 || s.jpeg_quality() > 100)
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".jpeg_quality: must be in [1, 100] (0 = 90), got ", s.jpeg_quality()));
  plan.jpeg_quality = s.jpeg_quality() == 0 ? 90 : s.jpeg_quality();
  if (!(std::isfinite(s.exposure()) && std::abs(s.exposure()) <= 20))
    return absl::InvalidArgumentError(absl::StrCat(field, ".exposure: must be in [-20, 20] stops"));
  plan.exposure = s.exposure();
  switch (s.hole_fill()) {
    case v1::HOLE_FILL_UNSPECIFIED:
    case v1::HOLE_FILL_BACKGROUND:
      plan.options.hole_fill = HoleFill::kBackground;
      break;
    case v1::HOLE_FILL_NEAREST:
      plan.options.hole_fill = HoleFill::kNearest;
      break;
    case v1::HOLE_FILL_INPAINT:
      plan.options.hole_fill = HoleFill::kInpaint;
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat(field, ".hole_fill: unknown value ", static_cast<int>(s.hole_fill())));
  }
  plan.options.points_at_infinity = !s.hide_points_at_infinity();
  switch (s.mode()) {
    case v1::VIEW_MODE_UNSPECIFIED:
    case v1::VIEW_MODE_FORWARD_WARP:
      plan.options.mode = ViewMode::kForwardWarp;
      break;
    case v1::VIEW_MODE_RAY_CAST:
      plan.options.mode = ViewMode::kRayCast;
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat(field, ".mode: unknown value ", static_cast<int>(s.mode())));
  }
  plan.splat_unspecified = s.splat() == v1::SPLAT_UNSPECIFIED;
  switch (s.splat()) {
    case v1::SPLAT_UNSPECIFIED:
    case v1::SPLAT_QUADS:
      plan.options.quad_splats = true;
      break;
    case v1::SPLAT_POINTS:
      plan.options.quad_splats = false;
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat(field, ".splat: unknown value ", static_cast<int>(s.splat())));
  }
  if (s.has_background()) {
    Eigen::Vector3f bg(s.background().r(), s.background().g(), s.background().b());
    if (!bg.allFinite() || (bg.array() < 0).any())
      return absl::InvalidArgumentError(
          absl::StrCat(field, ".background: must be finite and >= 0"));
    plan.options.background = bg;
  }
  if (s.max_message_bytes() != 0) {
    if (s.max_message_bytes() < 64 * 1024 || s.max_message_bytes() > 64 * 1024 * 1024)
      return absl::InvalidArgumentError(absl::StrCat(
          field, ".max_message_bytes: must be in [65536, 67108864] (0 = 4 MiB - 64 KiB), got ",
          s.max_message_bytes()));
    plan.max_message_bytes = s.max_message_bytes();
  }
  if (s.refine_delay_ms() > 10000)
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".refine_delay_ms: must be <= 10000, got ", s.refine_delay_ms()));
  plan.refine_delay_ms = s.refine_delay_ms() == 0 ? 150 : s.refine_delay_ms();
  return plan;
}

StatusOr<ViewPlan> ValidateRenderView(const v1::RenderViewRequest& request, const Limits& limits) {
  ViewPlan plan;
  RELIGHT_ASSIGN_OR_RETURN(plan.scene, ParseSceneName(request.scene(), "scene"));
  if (!request.has_camera()) return absl::InvalidArgumentError("camera: is required");
  RELIGHT_ASSIGN_OR_RETURN(plan.camera,
                           CameraFromProto(request.camera(), "camera", limits.max_image_pixels));
  RELIGHT_ASSIGN_OR_RETURN(plan.render, ValidateRenderSettings(request.settings(), "settings"));
  return plan;
}

StatusOr<ViewUpdate> ValidateViewRequest(const v1::ViewRequest& request, bool first,
                                         const Limits& limits) {
  ViewUpdate update;
  if (first) {
    RELIGHT_ASSIGN_OR_RETURN(update.scene, ParseSceneName(request.scene(), "scene"));
    if (!request.has_camera())
      return absl::InvalidArgumentError("camera: is required in the first message");
  }
  if (request.has_camera()) {
    RELIGHT_ASSIGN_OR_RETURN(update.camera,
                             CameraFromProto(request.camera(), "camera", limits.max_image_pixels));
  }
  if (request.has_settings()) {
    RELIGHT_ASSIGN_OR_RETURN(update.settings,
                             ValidateRenderSettings(request.settings(), "settings"));
  }
  if (request.light_edits_size() > kMaxLightEditsPerViewRequest)
    return absl::ResourceExhaustedError(absl::StrCat("light_edits: ", request.light_edits_size(),
                                                     " edits in one message; at most ",
                                                     kMaxLightEditsPerViewRequest));
  return update;
}

StatusOr<std::string> ValidateWatchScene(const v1::WatchSceneRequest& request) {
  return ParseSceneName(request.name(), "name");
}

}  // namespace relight::server
