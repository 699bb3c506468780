// Resource names of relight.v1: scenes/{scene}, scenes/{scene}/references/{ref},
// scenes/{scene}/lights/{light}. Ids: 1..63 characters of [a-z0-9-_], the first a letter or digit
// (so an id is always a safe file name in the data directory).
#pragma once

#include <string>

#include "absl/strings/string_view.h"
#include "core/status.h"

namespace relight::server {

// INVALID_ARGUMENT "<field>: ..." when `id` breaks the rule.
Status ValidateId(absl::string_view id, absl::string_view field);

std::string SceneName(absl::string_view scene);
std::string ReferenceName(absl::string_view scene, absl::string_view ref);
std::string LightName(absl::string_view scene, absl::string_view light);

// Parses "scenes/{scene}"; INVALID_ARGUMENT naming `field` otherwise.
StatusOr<std::string> ParseSceneName(absl::string_view name, absl::string_view field);
struct ChildName {
  std::string scene;
  std::string id;
};
// "scenes/{scene}/{collection}/{id}", collection "references" or "lights".
StatusOr<ChildName> ParseChildName(absl::string_view name, absl::string_view collection,
                                   absl::string_view field);

}  // namespace relight::server
