#include "core/view_source.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "absl/strings/str_cat.h"

namespace relight {
namespace {

bool SamePlaneSize(const cv::Mat& m, const Camera& c) {
  return m.rows == c.height() && m.cols == c.width();
}

}  // namespace

Status ValidateViewSource(const ViewSource& s, size_t index, size_t num_lights) {
  const std::string name = absl::StrCat("view source ", index);
  if (s.ref == nullptr) return absl::InvalidArgumentError(absl::StrCat(name, ": no reference"));
  const Camera& c = s.ref->camera;
  const std::string id = absl::StrCat(name, " (", s.ref->name, ")");
  if (c.width() <= 0 || c.height() <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(id, ": camera has no size"));
  }
  if (!SamePlaneSize(s.ref->disparity, c)) {
    return absl::InvalidArgumentError(
        absl::StrCat(id, ": disparity plane size differs from camera"));
  }
  if (!SamePlaneSize(s.ref->shading_albedo(), c)) {
    return absl::InvalidArgumentError(absl::StrCat(id, ": colour/albedo plane size differs"));
  }
  if (!s.ref->object_id.empty() && !SamePlaneSize(s.ref->object_id, c)) {
    return absl::InvalidArgumentError(absl::StrCat(id, ": object_id plane size differs"));
  }
  const cv::Mat3f* normals = s.normals != nullptr ? s.normals : &s.ref->normals;
  if (!normals->empty() && !SamePlaneSize(*normals, c)) {
    return absl::InvalidArgumentError(absl::StrCat(id, ": normals plane size differs"));
  }
  for (size_t l = 0; l < s.visibility.size() && l < num_lights; ++l) {
    if (s.visibility[l] != nullptr && !SamePlaneSize(*s.visibility[l], c)) {
      return absl::InvalidArgumentError(
          absl::StrCat(id, ": visibility plane of light ", l, " size differs"));
    }
  }
  if (!s.covered_quads.empty() &&
      s.covered_quads.size() != static_cast<size_t>(c.width()) * c.height()) {
    return absl::InvalidArgumentError(absl::StrCat(id, ": covered_quads has ",
                                                   s.covered_quads.size(), " entries for ",
                                                   c.width(), " x ", c.height(), " pixels"));
  }
  if (s.view_independent != nullptr && !s.view_independent->empty() &&
      !SamePlaneSize(*s.view_independent, c)) {
    return absl::InvalidArgumentError(absl::StrCat(id, ": view-independent cache size differs"));
  }
  if (s.segmentation != nullptr && (s.segmentation->connect_right.rows != c.height() ||
                                    s.segmentation->connect_right.cols != c.width() ||
                                    s.segmentation->connect_down.rows != c.height() ||
                                    s.segmentation->connect_down.cols != c.width())) {
    return absl::InvalidArgumentError(absl::StrCat(id, ": segmentation size differs"));
  }
  if (s.mesh != nullptr && s.mesh->vertices.size() != static_cast<size_t>(c.width()) * c.height()) {
    return absl::InvalidArgumentError(
        absl::StrCat(id, ": mesh is not full resolution (vertex count != pixel count)"));
  }
  return absl::OkStatus();
}

SurfacePoint SourceSurfacePoint(const ViewSource& s, int pixel) {
  const int w = s.ref->width();
  const int u = pixel % w, v = pixel / w;
  SurfacePoint p;
  const double delta = s.ref->disparity(v, u);
  p.position = delta > 0 ? s.ref->camera.Backproject(u, v, delta) : s.ref->camera.center();
  const cv::Mat3f& normals = s.normals != nullptr ? *s.normals : s.ref->normals;
  if (normals.empty()) {
    p.normal = Eigen::Vector3f::Zero();
  } else {
    const cv::Vec3f n = normals(v, u);
    p.normal = Eigen::Vector3f(n[0], n[1], n[2]);
    if (!p.normal.allFinite()) p.normal.setZero();
  }
  const cv::Vec3f a = s.ref->shading_albedo()(v, u);
  p.albedo = Eigen::Vector3f(a[0], a[1], a[2]);
  return p;
}

const Material& SourceMaterial(const ViewSource& s, const MaterialTable& materials, int pixel) {
  if (s.ref->object_id.empty()) return materials.default_material;
  const int w = s.ref->width();
  return materials.For(s.ref->object_id(pixel / w, pixel % w));
}

void SourceVisibility(const ViewSource& s, int pixel, size_t num_lights, std::vector<float>& out) {
  out.assign(num_lights, 1.0f);
  const int w = s.ref->width();
  for (size_t l = 0; l < num_lights && l < s.visibility.size(); ++l) {
    if (s.visibility[l] == nullptr) continue;
    const float v = (*s.visibility[l])(pixel / w, pixel % w);
    out[l] = std::isfinite(v) ? std::clamp(v, 0.0f, 1.0f) : 0.0f;
  }
}

}  // namespace relight
