#include "core/synth/scenes.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_join.h"
#include "core/log.h"

namespace relight {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

// A point light that delivers irradiance `irradiance` (per channel, W/m^2) at `target` when
// facing it: I = E r^2.
Light PointLight(const Eigen::Vector3d& position, const Eigen::Vector3d& target,
                 const Eigen::Vector3f& irradiance) {
  Light l;
  l.kind = LightKind::kPoint;
  l.position = position;
  l.intensity = irradiance * static_cast<float>((position - target).squaredNorm());
  return l;
}

// A one-sided rectangular area light at `position` facing `target`, half extent `half` per side,
// whose radiance is chosen so that a surface at `target` facing it receives about `irradiance`
// (small-light approximation E = L A / r^2).
Light AreaLight(const Eigen::Vector3d& position, const Eigen::Vector3d& target, double half,
                const Eigen::Vector3f& irradiance) {
  Light l;
  l.kind = LightKind::kArea;
  l.shape = AreaShape::kRectangle;
  l.position = position;
  l.direction = (target - position).normalized();
  const Eigen::Vector3d helper =
      std::abs(l.direction.z()) < 0.9 ? Eigen::Vector3d(0, 0, 1) : Eigen::Vector3d(1, 0, 0);
  l.tangent_u = l.direction.cross(helper).normalized();
  l.tangent_v = l.direction.cross(l.tangent_u).normalized();
  l.half_size = Eigen::Vector2d(half, half);
  const double area = 4 * half * half;
  l.intensity = irradiance * static_cast<float>((position - target).squaredNorm() / area);
  l.samples = 16;
  return l;
}

Light DirectionalLight(const Eigen::Vector3d& direction, const Eigen::Vector3f& irradiance) {
  Light l;
  l.kind = LightKind::kDirectional;
  l.direction = direction.normalized();
  l.intensity = irradiance;
  return l;
}

Material Diffuse() {
  Material m;
  m.ambient = 0.1f;
  m.diffuse = 1.0f;
  return m;
}

void AddObject(SynthScene& s, TriangleMesh mesh, const Eigen::Vector3f& albedo,
               const Material& material = Diffuse()) {
  const int id = static_cast<int>(s.objects.size());
  mesh.object_id = id;
  s.objects.push_back(std::move(mesh));
  s.albedo[id] = albedo;
  s.materials.by_object_id[id] = material;
}

TriangleMesh At(TriangleMesh m, const Eigen::Vector3d& t) {
  Translate(m, t);
  return m;
}

const Eigen::Vector3f kPiF(static_cast<float>(kPi), static_cast<float>(kPi),
                           static_cast<float>(kPi));

// Teapot on a ground plane (the paper's Figs. 5-9).
StatusOr<SynthScene> TeapotScene() {
  SynthScene s;
  s.name = "teapot";
  AddObject(s, MakePlane(3.0, 3.0), {0.70f, 0.70f, 0.68f});
  RELIGHT_ASSIGN_OR_RETURN(TriangleMesh teapot, MakeTeapot(12));
  Scale(teapot, 1.0 / 3.0);  // height 1.05, about 2 long
  AddObject(s, std::move(teapot), {0.80f, 0.36f, 0.24f});
  s.default_lights.push_back(PointLight({1.6, -1.2, 2.4}, {0, 0, 0}, 0.6f * kPiF));
  s.default_lights.push_back(AreaLight({-1.5, -1.0, 2.0}, {0, 0, 0.3}, 0.25, 0.4f * kPiF));
  return s;
}

// Low walls on a floor (the paper's Fig. 3): every wall meets the floor in a crease.
SynthScene MazeScene() {
  SynthScene s;
  s.name = "maze";
  AddObject(s, MakePlane(4.0, 4.0), {0.75f, 0.74f, 0.70f});
  // Walls on the lines of a 4 x 4 grid of 0.8 cells covering [-1.6, 1.6]^2, given in grid units.
  // Where walls meet they interpenetrate (walls along x extend 0.4 thickness past their end
  // points, walls along y 0.25 thickness, and walls along y are 10 % lower), so no two objects
  // have overlapping coplanar faces: every visible junction is an honest crease, not z-fighting.
  constexpr double kCell = 0.8, kOrigin = -1.6, kThick = 0.08, kHeight = 0.35;
  struct Segment {
    int x0, y0, x1, y1;
  };
  const Segment walls[] = {
      {1, 0, 4, 0}, {0, 4, 3, 4}, {0, 0, 0, 4}, {4, 0, 4, 4}, {1, 1, 3, 1},
      {1, 1, 1, 3}, {2, 2, 4, 2}, {1, 3, 3, 3}, {2, 3, 2, 4}, {3, 1, 3, 2},
  };
  int k = 0;
  for (const Segment& w : walls) {
    const double ax = kOrigin + kCell * w.x0, ay = kOrigin + kCell * w.y0;
    const double bx = kOrigin + kCell * w.x1, by = kOrigin + kCell * w.y1;
    Eigen::Vector3d lo, hi;
    if (w.y0 == w.y1) {  // along x
      lo = {std::min(ax, bx) - 0.4 * kThick, ay - kThick / 2, 0};
      hi = {std::max(ax, bx) + 0.4 * kThick, ay + kThick / 2, kHeight};
    } else {  // along y
      lo = {ax - kThick / 2, std::min(ay, by) - 0.25 * kThick, 0};
      hi = {ax + kThick / 2, std::max(ay, by) + 0.25 * kThick, 0.9 * kHeight};
    }
    // Distinct albedos: hues around the colour wheel, moderate saturation.
    const double hue = 2 * kPi * k / 10.0;
    const Eigen::Vector3f albedo(static_cast<float>(0.5 + 0.3 * std::cos(hue)),
                                 static_cast<float>(0.5 + 0.3 * std::cos(hue - 2 * kPi / 3)),
                                 static_cast<float>(0.5 + 0.3 * std::cos(hue + 2 * kPi / 3)));
    AddObject(s, MakeBox(lo, hi), albedo);
    ++k;
  }
  s.default_lights.push_back(DirectionalLight({-0.5, 0.35, -0.8}, 0.6f * kPiF));
  s.default_lights.push_back(PointLight({1.0, 1.3, 1.8}, {0, 0, 0}, 0.4f * kPiF));
  return s;
}

// Boxes, spheres, a torus and a thin pole on a table (a thin occluder is a hard case for
// image-based shadows). Sphere 3 is the one specular material.
SynthScene TabletopScene() {
  SynthScene s;
  s.name = "tabletop";
  AddObject(s, MakePlane(3.0, 2.2), {0.62f, 0.46f, 0.30f});
  TriangleMesh box = MakeBox({-0.25, -0.25, 0}, {0.25, 0.25, 0.5});
  Rotate(box, Eigen::Vector3d::UnitZ(), 25 * kDeg);
  AddObject(s, At(std::move(box), {-0.85, 0.35, 0}), {0.30f, 0.45f, 0.75f});
  AddObject(s, MakeBox({0.75, 0.35, 0}, {1.05, 0.65, 0.7}), {0.85f, 0.80f, 0.30f});
  Material shiny = Diffuse();
  shiny.specular = Eigen::Vector3f(0.5f, 0.5f, 0.5f);
  shiny.shininess = 48.0f;
  AddObject(s, At(MakeSphere(0.3, 48, 24), {0.1, -0.4, 0.3}), {0.75f, 0.20f, 0.20f}, shiny);
  AddObject(s, At(MakeSphere(0.18, 32, 16), {-0.3, 0.6, 0.18}), {0.25f, 0.70f, 0.35f});
  AddObject(s, At(MakeTorus(0.25, 0.07, 48, 16), {0.8, -0.45, 0.07}), {0.70f, 0.40f, 0.75f});
  AddObject(s, At(MakeCylinder(0.02, 1.0, 16), {-0.35, -0.25, 0}), {0.90f, 0.90f, 0.90f});
  s.default_lights.push_back(PointLight({1.2, -1.0, 2.0}, {0, 0, 0}, 0.6f * kPiF));
  s.default_lights.push_back(AreaLight({-1.0, -0.8, 1.8}, {0, 0, 0.2}, 0.15, 0.4f * kPiF));
  return s;
}

Eigen::AlignedBox3d SceneBounds(const SynthScene& s) {
  Eigen::AlignedBox3d box;
  for (const auto& o : s.objects) box.extend(Bounds(o));
  return box;
}

}  // namespace

Eigen::Vector3f SynthScene::AlbedoFor(int object_id) const {
  auto it = albedo.find(object_id);
  return it == albedo.end() ? Eigen::Vector3f::Zero() : it->second;
}

std::vector<std::string> SceneNames() { return {"teapot", "maze", "tabletop"}; }

void TransformScene(SynthScene& s, double scale, const Eigen::Vector3d& offset) {
  RELIGHT_CHECK(std::isfinite(scale) && scale > 0 && offset.allFinite());
  for (auto& o : s.objects) {
    Scale(o, scale);
    Translate(o, offset);
  }
  const float s2 = static_cast<float>(scale * scale);
  for (Light& l : s.default_lights) {
    l.position = scale * l.position + offset;
    l.range *= scale;  // +inf stays +inf
    l.half_size *= scale;
    l.radius *= scale;
    // Point and spot intensities are W/sr: I / r^2 invariant needs I * scale^2. A degenerate area
    // light is sampled as a point light (lights.h), so it scales the same way.
    if (l.kind == LightKind::kPoint || l.kind == LightKind::kSpot || IsDegenerateArea(l))
      l.intensity *= s2;
  }
  s.scale *= scale;
  s.offset = scale * s.offset + offset;
  s.bounds = SceneBounds(s);
}

StatusOr<SynthScene> MakeScene(const std::string& name, double scale,
                               const Eigen::Vector3d& offset) {
  if (!(std::isfinite(scale) && scale > 0))
    return absl::InvalidArgumentError(
        absl::StrCat("scene scale must be finite and > 0, got ", scale));
  if (!offset.allFinite()) return absl::InvalidArgumentError("scene offset must be finite");
  SynthScene s;
  if (name == "teapot") {
    RELIGHT_ASSIGN_OR_RETURN(s, TeapotScene());
  } else if (name == "maze") {
    s = MazeScene();
  } else if (name == "tabletop") {
    s = TabletopScene();
  } else {
    return absl::NotFoundError(absl::StrCat(
        "unknown synthetic scene '", name, "'; known scenes: ", absl::StrJoin(SceneNames(), ", ")));
  }
  s.bounds = SceneBounds(s);
  if (scale != 1.0 || !offset.isZero(0.0)) TransformScene(s, scale, offset);
  return s;
}

// ---- Cameras ---------------------------------------------------------------------------------

Camera ViewBetween(const SynthScene& scene, double azimuth_fraction, int width, int height) {
  if (width < 1 || height < 1 || scene.bounds.isEmpty() || !std::isfinite(azimuth_fraction))
    return Camera();
  const Eigen::Vector3d centre = scene.bounds.center();
  const double radius = std::max(0.5 * scene.bounds.diagonal().norm(), 1e-300);
  const double az = (kRingAzimuth0Deg + 360.0 * azimuth_fraction) * kDeg;
  const double el = kRingElevationDeg * kDeg;
  const Eigen::Vector3d dir(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
  const Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
  auto make = [&](double distance) {
    auto cam = Camera::LookAt(width, height, kRingFovDeg, centre + distance * dir, centre, up);
    RELIGHT_CHECK(cam.ok());  // eye != target and the view is never vertical (elevation < 90)
    return *cam;
  };
  // Does every corner of the bounds project inside the image, 2 % margin, in front of the camera?
  const double mu = 0.02 * width, mv = 0.02 * height;
  auto covers = [&](const Camera& cam) {
    for (int k = 0; k < 8; ++k) {
      const Eigen::Vector3d corner =
          scene.bounds.corner(static_cast<Eigen::AlignedBox3d::CornerType>(k));
      const Eigen::Vector3d p = cam.Project(corner);
      if (!(p.z() > 0)) return false;
      if (p.x() < -0.5 + mu || p.x() > width - 0.5 - mu || p.y() < -0.5 + mv ||
          p.y() > height - 0.5 - mv)
        return false;
    }
    return true;
  };
  // The bounding sphere seen under the smaller half field of view always fits (upper bound);
  // coverage is monotonic in the distance, so bisect down to the tightest distance.
  const double half_h = 0.5 * kRingFovDeg * kDeg;
  const double half_v = std::atan(std::tan(half_h) * height / width);
  double hi = 1.2 * radius / std::sin(std::min(half_h, half_v));
  double lo = 0.0;
  if (!covers(make(hi))) return make(hi);  // margins larger than the image: keep the safe bound
  for (int i = 0; i < 60; ++i) {
    const double mid = 0.5 * (lo + hi);
    if (mid > 0 && covers(make(mid)))
      hi = mid;
    else
      lo = mid;
  }
  return make(hi);
}

std::vector<Camera> ReferenceCameras(const SynthScene& scene, int count, int width, int height) {
  std::vector<Camera> cams;
  if (count < 1 || width < 1 || height < 1) return cams;
  cams.reserve(count);
  for (int i = 0; i < count; ++i)
    cams.push_back(ViewBetween(scene, static_cast<double>(i) / count, width, height));
  return cams;
}

}  // namespace relight
