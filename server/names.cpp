#include "server/names.h"

#include "absl/strings/str_split.h"

namespace relight::server {

Status ValidateId(absl::string_view id, absl::string_view field) {
  if (id.empty()) return absl::InvalidArgumentError(absl::StrCat(field, ": must not be empty"));
  if (id.size() > 63)
    return absl::InvalidArgumentError(
        absl::StrCat(field, ": at most 63 characters, got ", id.size()));
  for (size_t i = 0; i < id.size(); ++i) {
    const char c = id[i];
    const bool alnum = (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9');
    if (!alnum && !(i > 0 && (c == '-' || c == '_')))
      return absl::InvalidArgumentError(
          absl::StrCat(field, ": \"", id, "\" has '", std::string(1, c), "' at ", i,
                       "; ids use [a-z0-9-_] and start with a letter or digit"));
  }
  return absl::OkStatus();
}

std::string SceneName(absl::string_view scene) { return absl::StrCat("scenes/", scene); }
std::string ReferenceName(absl::string_view scene, absl::string_view ref) {
  return absl::StrCat("scenes/", scene, "/references/", ref);
}
std::string LightName(absl::string_view scene, absl::string_view light) {
  return absl::StrCat("scenes/", scene, "/lights/", light);
}

StatusOr<std::string> ParseSceneName(absl::string_view name, absl::string_view field) {
  std::vector<absl::string_view> parts = absl::StrSplit(name, '/');
  if (parts.size() != 2 || parts[0] != "scenes")
    return absl::InvalidArgumentError(
        absl::StrCat(field, ": \"", name, "\" is not a scene name \"scenes/{scene}\""));
  RELIGHT_RETURN_IF_ERROR(ValidateId(parts[1], field));
  return std::string(parts[1]);
}

StatusOr<ChildName> ParseChildName(absl::string_view name, absl::string_view collection,
                                   absl::string_view field) {
  std::vector<absl::string_view> parts = absl::StrSplit(name, '/');
  if (parts.size() != 4 || parts[0] != "scenes" || parts[2] != collection)
    return absl::InvalidArgumentError(absl::StrCat(
        field, ": \"", name, "\" is not a name \"scenes/{scene}/", collection, "/{id}\""));
  RELIGHT_RETURN_IF_ERROR(ValidateId(parts[1], field));
  RELIGHT_RETURN_IF_ERROR(ValidateId(parts[3], field));
  return ChildName{std::string(parts[1]), std::string(parts[3])};
}

}  // namespace relight::server
