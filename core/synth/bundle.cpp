#include "core/synth/bundle.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/camera.h"
#include "core/image_io.h"
#include "core/lights.h"
#include "core/synth/ground_truth.h"
#include "core/synth/scenes.h"

namespace relight {
namespace {

namespace fs = std::filesystem;

// Full-precision JSON number; non-finite values (an infinite light range) become null.
std::string Num(double x) {
  if (!std::isfinite(x)) return "null";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", x);
  return buf;
}

template <typename V>
std::string Vec(const V& v) {
  std::string s = "[";
  for (int i = 0; i < v.size(); ++i) absl::StrAppend(&s, i ? ", " : "", Num(v[i]));
  return s + "]";
}

std::string Quote(const std::string& s) { return absl::StrCat("\"", s, "\""); }

// CameraToJson output, re-indented to sit inside truth.json.
std::string CameraJson(const Camera& c, const std::string& indent) {
  std::string in = CameraToJson(c), out;
  while (!in.empty() && (in.back() == '\n' || in.back() == ' ')) in.pop_back();
  for (char ch : in) {
    out += ch;
    if (ch == '\n') out += indent;
  }
  return out;
}

std::string LightJson(const Light& l) {
  std::string s =
      absl::StrCat("{\"kind\": ", Quote(LightKindName(l.kind)), ", \"position\": ", Vec(l.position),
                   ", \"direction\": ", Vec(l.direction), ", \"intensity\": ", Vec(l.intensity),
                   ", \"range\": ", Num(l.range));
  if (l.kind == LightKind::kSpot)
    absl::StrAppend(&s, ", \"spot_inner_deg\": ", Num(l.spot_inner_deg),
                    ", \"spot_outer_deg\": ", Num(l.spot_outer_deg));
  if (l.kind == LightKind::kArea) {
    const char* shape = l.shape == AreaShape::kRectangle ? "rectangle"
                        : l.shape == AreaShape::kDisk    ? "disk"
                                                         : "sphere";
    absl::StrAppend(&s, ", \"shape\": ", Quote(shape), ", \"tangent_u\": ", Vec(l.tangent_u),
                    ", \"tangent_v\": ", Vec(l.tangent_v), ", \"half_size\": ", Vec(l.half_size),
                    ", \"radius\": ", Num(l.radius), ", \"samples\": ", l.samples);
  }
  return s + "}";
}

Status WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return absl::InternalError(absl::StrCat(path, ": cannot open for writing"));
  out << text;
  out.close();
  if (!out) return absl::InternalError(absl::StrCat(path, ": write failed"));
  return absl::OkStatus();
}

}  // namespace

Status ValidateSynthBundleOptions(const SynthBundleOptions& o) {
  if (o.references < 1 || o.references > 64)
    return absl::InvalidArgumentError(
        absl::StrCat("--refs must be in [1, 64], got ", o.references));
  if (o.width < 1 || o.width > 8192 || o.height < 1 || o.height > 8192)
    return absl::InvalidArgumentError(
        absl::StrCat("--size must be in [1, 8192] per side, got ", o.width, "x", o.height));
  if (!(std::isfinite(o.scale) && o.scale > 0))
    return absl::InvalidArgumentError(
        absl::StrCat("--scale must be finite and > 0, got ", o.scale));
  if (!o.offset.allFinite()) return absl::InvalidArgumentError("--offset must be finite");
  if (o.lights != "default")
    return absl::InvalidArgumentError(
        absl::StrCat("--lights: only 'default' is supported, got '", o.lights, "'"));
  if (o.area_samples < 1 || o.area_samples > 1024)
    return absl::InvalidArgumentError(
        absl::StrCat("--area-samples must be in [1, 1024], got ", o.area_samples));
  if (o.truth_views < 0 || o.truth_views > 64)
    return absl::InvalidArgumentError(
        absl::StrCat("--views must be in [0, 64], got ", o.truth_views));
  if (!std::isfinite(o.exposure_stops))
    return absl::InvalidArgumentError("--exposure must be finite");
  return absl::OkStatus();
}

StatusOr<std::vector<std::string>> WriteSynthBundle(const std::string& dir,
                                                    const SynthBundleOptions& o) {
  RELIGHT_RETURN_IF_ERROR(ValidateSynthBundleOptions(o));
  RELIGHT_ASSIGN_OR_RETURN(const SynthScene scene, MakeScene(o.scene, o.scale, o.offset));
  RELIGHT_ASSIGN_OR_RETURN(const GroundTruth gt, GroundTruth::Create(scene));
  const std::vector<Light>& lights = scene.default_lights;
  std::vector<std::string> written;

  // References: the bundle (EXR with Z, normals, albedo, objectId; camera JSON sidecars).
  const std::vector<Camera> cams = ReferenceCameras(scene, o.references, o.width, o.height);
  std::vector<ReferenceImage> refs;
  for (size_t i = 0; i < cams.size(); ++i) {
    ReferenceImage ref = gt.RenderReference(cams[i]);
    ref.name = absl::StrCat("ref", i);
    refs.push_back(std::move(ref));
  }
  RELIGHT_RETURN_IF_ERROR(WriteBundle(dir, refs));
  written.push_back(dir);

  const fs::path truth = fs::path(dir) / "truth";
  std::error_code ec;
  fs::create_directories(truth, ec);
  if (ec)
    return absl::InternalError(absl::StrCat(truth.string(), ": cannot create: ", ec.message()));
  auto out = [&](const std::string& name) { return (truth / name).string(); };

  std::string refs_json, views_json;
  for (size_t i = 0; i < refs.size(); ++i) {
    const std::string relit_name = absl::StrCat("relit_ref", i, ".exr");
    RELIGHT_RETURN_IF_ERROR(
        WriteImageFile(gt.RenderRelit(refs[i].camera, lights, o.area_samples), out(relit_name)));
    written.push_back(out(relit_name));
    std::string vis_list;
    for (size_t l = 0; l < lights.size(); ++l) {
      const std::string vis_name = absl::StrCat("vis_ref", i, "_light", l, ".png");
      RELIGHT_RETURN_IF_ERROR(
          WriteMaskPng(gt.TrueVisibility(refs[i], lights[l], o.area_samples), out(vis_name)));
      written.push_back(out(vis_name));
      absl::StrAppend(&vis_list, l ? ", " : "", Quote(vis_name));
    }
    absl::StrAppend(&refs_json, i ? ",\n" : "", "    {\"name\": ", Quote(refs[i].name),
                    ", \"azimuth_fraction\": ", Num(static_cast<double>(i) / refs.size()),
                    ", \"exr\": ", Quote(absl::StrCat("../", refs[i].name, ".exr")),
                    ", \"relit\": ", Quote(relit_name), ", \"visibility\": [", vis_list,
                    "],\n     \"camera\": ", CameraJson(refs[i].camera, "     "), "}");
  }
  // Desired views halfway between consecutive references (then around the ring again).
  for (int k = 0; k < o.truth_views; ++k) {
    const double f = (k + 0.5) / o.references;
    const Camera cam = ViewBetween(scene, f, o.width, o.height);
    const cv::Mat3f relit = gt.RenderRelit(cam, lights, o.area_samples);
    const std::string base = absl::StrCat("view", k);
    RELIGHT_RETURN_IF_ERROR(WriteImageFile(relit, out(base + ".exr")));
    RELIGHT_RETURN_IF_ERROR(WriteImageFile(relit, out(base + ".png"), o.exposure_stops));
    RELIGHT_RETURN_IF_ERROR(WriteText(out(base + ".json"), CameraToJson(cam)));
    for (const char* ext : {".exr", ".png", ".json"}) written.push_back(out(base + ext));
    absl::StrAppend(&views_json, k ? ",\n" : "", "    {\"name\": ", Quote(base),
                    ", \"azimuth_fraction\": ", Num(f), ", \"exr\": ", Quote(base + ".exr"),
                    ", \"png\": ", Quote(base + ".png"),
                    ", \"camera_json\": ", Quote(base + ".json"),
                    ",\n     \"camera\": ", CameraJson(cam, "     "), "}");
  }

  std::string lights_json, objects_json;
  for (size_t l = 0; l < lights.size(); ++l)
    absl::StrAppend(&lights_json, l ? ",\n" : "", "    ", LightJson(lights[l]));
  for (size_t i = 0; i < scene.objects.size(); ++i) {
    const TriangleMesh& ob = scene.objects[i];
    const Material& m = scene.materials.For(ob.object_id);
    absl::StrAppend(&objects_json, i ? ",\n" : "", "    {\"id\": ", ob.object_id,
                    ", \"triangles\": ", ob.num_triangles(),
                    ", \"albedo\": ", Vec(scene.AlbedoFor(ob.object_id)),
                    ", \"ambient\": ", Num(m.ambient), ", \"diffuse\": ", Num(m.diffuse),
                    ", \"specular\": ", Vec(m.specular), ", \"shininess\": ", Num(m.shininess),
                    "}");
  }
  const std::string json =
      absl::StrCat("{\n  \"scene\": ", Quote(scene.name), ",\n  \"up\": [0, 0, 1]",
                   ",\n  \"scale\": ", Num(scene.scale), ",\n  \"offset\": ", Vec(scene.offset),
                   ",\n  \"bounds\": {\"min\": ", Vec(scene.bounds.min()),
                   ", \"max\": ", Vec(scene.bounds.max()), "}", ",\n  \"depth_kind\": \"z\"",
                   ",\n  \"area_samples\": ", o.area_samples,
                   ",\n  \"shadow_offset\": ", Num(gt.shadow_offset()),
                   ",\n  \"exposure_stops\": ", Num(o.exposure_stops),
                   ",\n  \"visibility_png\": \"8-bit, 255 = fully visible, 0 = "
                   "shadowed or background\"",
                   ",\n  \"lights\": [\n", lights_json, "\n  ],\n  \"objects\": [\n", objects_json,
                   "\n  ],\n  \"references\": [\n", refs_json, "\n  ],\n  \"views\": [\n",
                   views_json, "\n  ]\n}\n");
  RELIGHT_RETURN_IF_ERROR(WriteText(out("truth.json"), json));
  written.push_back(out("truth.json"));
  return written;
}

}  // namespace relight
