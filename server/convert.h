// Translation between relight.v1 messages and core types. The *FromProto functions are also the
// wire-level validation of those messages: errors are INVALID_ARGUMENT and name the field by its
// path in the request (`field` is the prefix, e.g. "header.camera").
#pragma once

#include <string>

#include "core/camera.h"
#include "core/lights.h"
#include "core/reference.h"
#include "core/scene.h"
#include "core/status.h"
#include "relight/v1/relight.pb.h"

namespace relight::server {

// Validates sizes, element counts, finiteness and the Camera::Create rules; `max_pixels` <= 0
// means no limit (RESOURCE_EXHAUSTED above it).
StatusOr<Camera> CameraFromProto(const v1::Camera& camera, const std::string& field,
                                 int64_t max_pixels);
v1::Camera CameraToProto(const Camera& camera);

// The light's kind must be set; defaults documented in relight.proto are applied (spot cone 20/30,
// area samples 16, range 0 = unlimited); directions are normalised.
StatusOr<Light> LightFromProto(const v1::Light& light, const std::string& field);
// `name` is the full resource name.
v1::Light LightToProto(const Light& light, const std::string& name);

StatusOr<VisibilityBudget> BudgetFromProto(const v1::VisibilityBudget& budget,
                                           const std::string& field);
v1::VisibilityStats StatsToProto(const LightUpdateStats& stats);

StatusOr<DepthKind> DepthKindFromProto(v1::DepthKind kind, const std::string& field);
v1::PreprocessStage StageToProto(PreprocessStage stage);

}  // namespace relight::server
