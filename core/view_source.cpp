#include "core/view_source.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "absl/strings/str_cat.h"

namespace relight {
namespace {

// Empty when m is a continuous plane of the camera's size (the renderers index planes as
// ptr(0)[v * width + u]), else what is wrong with it.
std::string PlaneProblem(const cv::Mat& m, const Camera& c) {
  if (m.rows != c.height() || m.cols != c.width())
    return absl::StrCat(": size ", m.cols, " x ", m.rows, " differs from the camera's ", c.width(),
                        " x ", c.height());
  if (!m.isContinuous()) return ": not continuous (a region of a larger image; clone it)";
  return "";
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
  auto check = [&](const cv::Mat& m, const std::string& what) -> Status {
    const std::string problem = PlaneProblem(m, c);
    if (problem.empty()) return absl::OkStatus();
    return absl::InvalidArgumentError(absl::StrCat(id, ": ", what, problem));
  };
  RELIGHT_RETURN_IF_ERROR(check(s.ref->disparity, "disparity plane"));
  RELIGHT_RETURN_IF_ERROR(check(s.ref->shading_albedo(), "colour/albedo plane"));
  if (!s.ref->object_id.empty())
    RELIGHT_RETURN_IF_ERROR(check(s.ref->object_id, "object_id plane"));
  const cv::Mat3f* normals = s.normals != nullptr ? s.normals : &s.ref->normals;
  if (!normals->empty()) RELIGHT_RETURN_IF_ERROR(check(*normals, "normals plane"));
  for (size_t l = 0; l < s.visibility.size() && l < num_lights; ++l) {
    if (s.visibility[l] != nullptr)
      RELIGHT_RETURN_IF_ERROR(
          check(*s.visibility[l], absl::StrCat("visibility plane of light ", l)));
  }
  if (!s.covered_quads.empty() &&
      s.covered_quads.size() != static_cast<size_t>(c.width()) * c.height()) {
    return absl::InvalidArgumentError(absl::StrCat(id, ": covered_quads has ",
                                                   s.covered_quads.size(), " entries for ",
                                                   c.width(), " x ", c.height(), " pixels"));
  }
  if (s.view_independent != nullptr && !s.view_independent->empty())
    RELIGHT_RETURN_IF_ERROR(check(*s.view_independent, "view-independent cache"));
  if (s.segmentation != nullptr && (s.segmentation->connect_right.rows != c.height() ||
                                    s.segmentation->connect_right.cols != c.width() ||
                                    s.segmentation->connect_down.rows != c.height() ||
                                    s.segmentation->connect_down.cols != c.width())) {
    return absl::InvalidArgumentError(absl::StrCat(id, ": segmentation size differs"));
  }
  if (s.segmentation != nullptr &&
      (!s.segmentation->connect_right.isContinuous() ||
       !s.segmentation->connect_down.isContinuous() ||
       !(s.segmentation->labels.empty() || s.segmentation->labels.isContinuous())))
    return absl::InvalidArgumentError(absl::StrCat(id, ": segmentation planes not continuous"));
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
