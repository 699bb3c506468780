#include "server/convert.h"

#include <cctype>
#include <cmath>
#include <limits>
#include <string_view>

namespace relight::server {
namespace {

bool Finite(double x) { return std::isfinite(x); }

Status Invalid(const std::string& field, const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat(field, ": ", what));
}

StatusOr<Eigen::Vector3d> VecFromProto(const v1::Vec3& v, bool present, const std::string& field,
                                       bool nonzero) {
  if (!present) return Invalid(field, "is required");
  Eigen::Vector3d out(v.x(), v.y(), v.z());
  if (!out.allFinite()) return Invalid(field, "must be finite");
  // stableNorm: a finite vector such as 1e200 * (0.2, 0.1, 1) or 1e-170 * (1, 0, 0) overflows or
  // underflows norm() but is a valid direction (normalised with stableNormalize).
  if (nonzero && !(out.stableNorm() > 0)) return Invalid(field, "must be non-zero");
  return out;
}

StatusOr<Eigen::Vector3f> RgbFromProto(const v1::Rgb& c, bool present, const std::string& field) {
  if (!present) return Invalid(field, "is required");
  Eigen::Vector3f out(c.r(), c.g(), c.b());
  if (!out.allFinite() || (out.array() < 0).any()) return Invalid(field, "must be finite and >= 0");
  return out;
}

v1::Vec3 VecToProto(const Eigen::Vector3d& v) {
  v1::Vec3 out;
  out.set_x(v.x());
  out.set_y(v.y());
  out.set_z(v.z());
  return out;
}

v1::Rgb RgbToProto(const Eigen::Vector3f& c) {
  v1::Rgb out;
  out.set_r(c.x());
  out.set_g(c.y());
  out.set_b(c.z());
  return out;
}

}  // namespace

StatusOr<Camera> CameraFromProto(const v1::Camera& c, const std::string& field,
                                 int64_t max_pixels) {
  if (c.width() <= 0)
    return Invalid(field + ".width", absl::StrCat("must be > 0, got ", c.width()));
  if (c.height() <= 0)
    return Invalid(field + ".height", absl::StrCat("must be > 0, got ", c.height()));
  const int64_t pixels = int64_t{c.width()} * c.height();
  if (max_pixels > 0 && pixels > max_pixels)
    return absl::ResourceExhaustedError(absl::StrCat(field, ": ", c.width(), "x", c.height(), " = ",
                                                     pixels, " pixels exceeds --max-image-pixels ",
                                                     max_pixels));
  // Frames and references index their pixels with int: --max-image-pixels=0 ("no limit") still
  // stops at 2^31 - 1.
  if (pixels > std::numeric_limits<int32_t>::max())
    return absl::ResourceExhaustedError(absl::StrCat(field, ": ", c.width(), "x", c.height(), " = ",
                                                     pixels, " pixels exceeds 2^31 - 1"));
  if (c.k_size() != 9)
    return Invalid(field + ".k",
                   absl::StrCat("must have 9 values (row-major 3x3), got ", c.k_size()));
  if (c.world_to_camera_size() != 16)
    return Invalid(
        field + ".world_to_camera",
        absl::StrCat("must have 16 values (row-major 4x4), got ", c.world_to_camera_size()));
  Eigen::Matrix3d K;
  for (int i = 0; i < 9; ++i) {
    if (!Finite(c.k(i))) return Invalid(field + ".k", absl::StrCat("value ", i, " is NaN or Inf"));
    K(i / 3, i % 3) = c.k(i);
  }
  Eigen::Matrix4d M;
  for (int i = 0; i < 16; ++i) {
    if (!Finite(c.world_to_camera(i)))
      return Invalid(field + ".world_to_camera", absl::StrCat("value ", i, " is NaN or Inf"));
    M(i / 4, i % 4) = c.world_to_camera(i);
  }
  if (!(K(0, 0) > 0)) return Invalid(field + ".k", absl::StrCat("fx must be > 0, got ", K(0, 0)));
  if (!(K(1, 1) > 0)) return Invalid(field + ".k", absl::StrCat("fy must be > 0, got ", K(1, 1)));
  if (K(1, 0) != 0 || K(2, 0) != 0 || K(2, 1) != 0 || K(2, 2) != 1)
    return Invalid(field + ".k", "must be upper triangular with last row [0, 0, 1]");
  StatusOr<Camera> camera = Camera::Create(c.width(), c.height(), K, M);
  if (!camera.ok()) {
    // Core names fields "camera.xxx"; re-root the name at this request's field path.
    std::string msg(camera.status().message());
    if (msg.rfind("camera.", 0) == 0) msg = msg.substr(7);
    return absl::Status(camera.status().code(), absl::StrCat(field, ".", msg));
  }
  return camera;
}

v1::Camera CameraToProto(const Camera& camera) {
  v1::Camera out;
  out.set_width(camera.width());
  out.set_height(camera.height());
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out.add_k(camera.K()(r, c));
  const Eigen::Matrix4d M = camera.world_to_camera();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) out.add_world_to_camera(M(r, c));
  return out;
}

// The proto path of a core Light member for the kind set: ValidateLight names members
// ("light.position is 2e+18 ..."), the client knows its message (light.point.position,
// light.area.center, ...).
std::string ProtoLightPath(const Light& l, std::string_view member) {
  const bool area = l.kind == LightKind::kArea;
  const std::string kind = l.kind == LightKind::kPoint         ? "point"
                           : l.kind == LightKind::kDirectional ? "directional"
                           : l.kind == LightKind::kSpot        ? "spot"
                                                               : "area";
  if (member == "range") return "range";
  if (member == "position") return area ? "area.center" : kind + ".position";
  if (member == "direction") return area ? "area.normal" : kind + ".direction";
  if (member == "intensity")
    return area                                ? "area.radiance"
           : l.kind == LightKind::kDirectional ? "directional.irradiance"
                                               : kind + ".intensity";
  if (member == "spot_outer_deg") return "spot.outer_deg";
  if (member == "spot_inner_deg") return "spot.inner_deg";
  if (member == "half_size") return "area.half_size_u/half_size_v";
  if (member == "tangent_u/tangent_v") return "area.tangent_u/tangent_v";
  return "area." + std::string(member);  // radius, samples
}

// A core ValidateLight error as INVALID_ARGUMENT naming the proto field.
Status CoreLightError(const Light& l, const std::string& field, const Status& core) {
  const std::string text(core.message());
  std::string_view msg = text;
  if (msg.rfind("light.", 0) != 0) return Invalid(field, std::string(msg));
  msg.remove_prefix(6);
  size_t end = 0;
  while (end < msg.size() &&
         (std::islower(static_cast<unsigned char>(msg[end])) || msg[end] == '_' || msg[end] == '/'))
    ++end;
  const std::string_view member = msg.substr(0, end);
  std::string_view rest = msg.substr(end);
  while (!rest.empty() && (rest.front() == ':' || rest.front() == ' ')) rest.remove_prefix(1);
  return Invalid(field + "." + ProtoLightPath(l, member), std::string(rest));
}

StatusOr<Light> LightFromProto(const v1::Light& p, const std::string& field) {
  Light l;
  if (!Finite(p.range()) || p.range() < 0)
    return Invalid(field + ".range", "must be finite and >= 0 (0 = unlimited)");
  l.range = p.range() > 0 ? p.range() : std::numeric_limits<double>::infinity();
  switch (p.kind_case()) {
    case v1::Light::kPoint: {
      const auto& s = p.point();
      l.kind = LightKind::kPoint;
      RELIGHT_ASSIGN_OR_RETURN(l.position, VecFromProto(s.position(), s.has_position(),
                                                        field + ".point.position", false));
      RELIGHT_ASSIGN_OR_RETURN(
          l.intensity, RgbFromProto(s.intensity(), s.has_intensity(), field + ".point.intensity"));
      break;
    }
    case v1::Light::kDirectional: {
      const auto& s = p.directional();
      l.kind = LightKind::kDirectional;
      RELIGHT_ASSIGN_OR_RETURN(l.direction, VecFromProto(s.direction(), s.has_direction(),
                                                         field + ".directional.direction", true));
      l.direction.stableNormalize();
      RELIGHT_ASSIGN_OR_RETURN(l.intensity, RgbFromProto(s.irradiance(), s.has_irradiance(),
                                                         field + ".directional.irradiance"));
      break;
    }
    case v1::Light::kSpot: {
      const auto& s = p.spot();
      l.kind = LightKind::kSpot;
      RELIGHT_ASSIGN_OR_RETURN(l.position, VecFromProto(s.position(), s.has_position(),
                                                        field + ".spot.position", false));
      RELIGHT_ASSIGN_OR_RETURN(l.direction, VecFromProto(s.direction(), s.has_direction(),
                                                         field + ".spot.direction", true));
      l.direction.stableNormalize();
      RELIGHT_ASSIGN_OR_RETURN(
          l.intensity, RgbFromProto(s.intensity(), s.has_intensity(), field + ".spot.intensity"));
      if (s.inner_deg() == 0 && s.outer_deg() == 0) {
        l.spot_inner_deg = 20;
        l.spot_outer_deg = 30;
      } else {
        if (!(s.outer_deg() > 0 && s.outer_deg() < 90))
          return Invalid(field + ".spot.outer_deg",
                         absl::StrCat("must be in (0, 90), got ", s.outer_deg()));
        if (!(s.inner_deg() >= 0 && s.inner_deg() <= s.outer_deg()))
          return Invalid(field + ".spot.inner_deg",
                         absl::StrCat("must be in [0, outer_deg], got ", s.inner_deg()));
        l.spot_inner_deg = s.inner_deg();
        l.spot_outer_deg = s.outer_deg();
      }
      break;
    }
    case v1::Light::kArea: {
      const auto& s = p.area();
      l.kind = LightKind::kArea;
      const std::string f = field + ".area";
      switch (s.shape()) {
        case v1::AREA_SHAPE_UNSPECIFIED:
        case v1::AREA_SHAPE_RECTANGLE:
          l.shape = AreaShape::kRectangle;
          break;
        case v1::AREA_SHAPE_DISK:
          l.shape = AreaShape::kDisk;
          break;
        case v1::AREA_SHAPE_SPHERE:
          l.shape = AreaShape::kSphere;
          break;
        default:
          return Invalid(f + ".shape", absl::StrCat("unknown value ", s.shape()));
      }
      RELIGHT_ASSIGN_OR_RETURN(l.position,
                               VecFromProto(s.center(), s.has_center(), f + ".center", false));
      if (l.shape != AreaShape::kSphere) {
        RELIGHT_ASSIGN_OR_RETURN(l.direction,
                                 VecFromProto(s.normal(), s.has_normal(), f + ".normal", true));
        l.direction.stableNormalize();
      }
      if (l.shape == AreaShape::kRectangle) {
        RELIGHT_ASSIGN_OR_RETURN(
            l.tangent_u, VecFromProto(s.tangent_u(), s.has_tangent_u(), f + ".tangent_u", true));
        RELIGHT_ASSIGN_OR_RETURN(
            l.tangent_v, VecFromProto(s.tangent_v(), s.has_tangent_v(), f + ".tangent_v", true));
        l.tangent_u.stableNormalize();
        l.tangent_v.stableNormalize();
        if (std::abs(l.tangent_u.dot(l.direction)) > 1e-6 ||
            std::abs(l.tangent_v.dot(l.direction)) > 1e-6 ||
            std::abs(l.tangent_u.dot(l.tangent_v)) > 1e-6)
          return Invalid(f + ".tangent_u", "tangent_u, tangent_v and normal must be orthogonal");
        if (!(Finite(s.half_size_u()) && s.half_size_u() >= 0))
          return Invalid(f + ".half_size_u", "must be finite and >= 0");
        if (!(Finite(s.half_size_v()) && s.half_size_v() >= 0))
          return Invalid(f + ".half_size_v", "must be finite and >= 0");
        l.half_size = Eigen::Vector2d(s.half_size_u(), s.half_size_v());
      } else {
        if (!(Finite(s.radius()) && s.radius() >= 0))
          return Invalid(f + ".radius", "must be finite and >= 0");
        l.radius = s.radius();
      }
      RELIGHT_ASSIGN_OR_RETURN(l.intensity,
                               RgbFromProto(s.radiance(), s.has_radiance(), f + ".radiance"));
      if (s.samples() < 0 || s.samples() > 1024)
        return Invalid(f + ".samples",
                       absl::StrCat("must be in [1, 1024] (0 = 16), got ", s.samples()));
      l.samples = s.samples() == 0 ? 16 : s.samples();
      break;
    }
    case v1::Light::KIND_NOT_SET:
    default:
      return Invalid(field, "one of point, directional, spot, area must be set");
  }
  Status core = ValidateLight(l);
  if (!core.ok()) return CoreLightError(l, field, core);
  return l;
}

v1::Light LightToProto(const Light& l, const std::string& name) {
  v1::Light out;
  out.set_name(name);
  if (std::isfinite(l.range)) out.set_range(l.range);
  switch (l.kind) {
    case LightKind::kPoint: {
      auto* s = out.mutable_point();
      *s->mutable_position() = VecToProto(l.position);
      *s->mutable_intensity() = RgbToProto(l.intensity);
      break;
    }
    case LightKind::kDirectional: {
      auto* s = out.mutable_directional();
      *s->mutable_direction() = VecToProto(l.direction);
      *s->mutable_irradiance() = RgbToProto(l.intensity);
      break;
    }
    case LightKind::kSpot: {
      auto* s = out.mutable_spot();
      *s->mutable_position() = VecToProto(l.position);
      *s->mutable_direction() = VecToProto(l.direction);
      *s->mutable_intensity() = RgbToProto(l.intensity);
      s->set_inner_deg(l.spot_inner_deg);
      s->set_outer_deg(l.spot_outer_deg);
      break;
    }
    case LightKind::kArea: {
      auto* s = out.mutable_area();
      s->set_shape(l.shape == AreaShape::kRectangle ? v1::AREA_SHAPE_RECTANGLE
                   : l.shape == AreaShape::kDisk    ? v1::AREA_SHAPE_DISK
                                                    : v1::AREA_SHAPE_SPHERE);
      *s->mutable_center() = VecToProto(l.position);
      if (l.shape != AreaShape::kSphere) *s->mutable_normal() = VecToProto(l.direction);
      if (l.shape == AreaShape::kRectangle) {
        *s->mutable_tangent_u() = VecToProto(l.tangent_u);
        *s->mutable_tangent_v() = VecToProto(l.tangent_v);
        s->set_half_size_u(l.half_size.x());
        s->set_half_size_v(l.half_size.y());
      } else {
        s->set_radius(l.radius);
      }
      *s->mutable_radiance() = RgbToProto(l.intensity);
      s->set_samples(l.samples);
      break;
    }
  }
  return out;
}

StatusOr<VisibilityBudget> BudgetFromProto(const v1::VisibilityBudget& b,
                                           const std::string& field) {
  if (!(Finite(b.error_target()) && b.error_target() >= 0 && b.error_target() < 1))
    return Invalid(field + ".error_target", "must be in [0, 1)");
  if (!(Finite(b.time_budget_ms()) && b.time_budget_ms() >= 0))
    return Invalid(field + ".time_budget_ms", "must be finite and >= 0");
  VisibilityBudget out;
  out.error_target = b.error_target();
  out.time_budget_ms = b.time_budget_ms();
  return out;
}

v1::VisibilityStats StatsToProto(const LightUpdateStats& s) {
  v1::VisibilityStats out;
  out.set_rays_traced(s.rays_traced);
  out.set_pixels_tested(s.pixels_lit_tested);
  out.set_skipped_background(s.skipped_background);
  out.set_skipped_facing_away(s.skipped_facing_away);
  out.set_skipped_outside_cone(s.skipped_outside_cone);
  out.set_skipped_out_of_range(s.skipped_out_of_range);
  out.set_skipped_unchanged(s.skipped_unchanged);
  out.set_milliseconds(s.milliseconds);
  out.set_error_estimate(s.error_estimate);
  out.set_retraced(s.retraced);
  out.set_approximate(s.approximate);
  return out;
}

StatusOr<DepthKind> DepthKindFromProto(v1::DepthKind kind, const std::string& field) {
  switch (kind) {
    case v1::DEPTH_KIND_Z:
      return DepthKind::kZDepth;
    case v1::DEPTH_KIND_RANGE:
      return DepthKind::kRange;
    case v1::DEPTH_KIND_DISPARITY:
      return DepthKind::kDisparity;
    default:
      return Invalid(field, "must be DEPTH_KIND_Z, DEPTH_KIND_RANGE or DEPTH_KIND_DISPARITY");
  }
}

v1::PreprocessStage StageToProto(PreprocessStage stage) {
  switch (stage) {
    case PreprocessStage::kSegment:
      return v1::PREPROCESS_STAGE_SEGMENT;
    case PreprocessStage::kMesh:
      return v1::PREPROCESS_STAGE_MESH;
    case PreprocessStage::kNormals:
      return v1::PREPROCESS_STAGE_NORMALS;
    case PreprocessStage::kSimplify:
      return v1::PREPROCESS_STAGE_SIMPLIFY;
    case PreprocessStage::kBvh:
      return v1::PREPROCESS_STAGE_BVH;
    case PreprocessStage::kVisibility:
      return v1::PREPROCESS_STAGE_VISIBILITY;
    case PreprocessStage::kDone:
      return v1::PREPROCESS_STAGE_DONE;
  }
  return v1::PREPROCESS_STAGE_UNSPECIFIED;
}

}  // namespace relight::server
