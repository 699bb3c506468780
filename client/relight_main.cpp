// relight: command-line client of relightd (relight.v1). It talks only to the wire; core/ is used
// for camera JSON, bundles and image files. Exit codes: 0 success, 1 the server answered an
// error, 2 usage error, 3 local file error, 4 server unreachable (UNAVAILABLE / DEADLINE_EXCEEDED).
#include <grpcpp/grpcpp.h>
#include <grpcpp/security/credentials.h>
#include <openssl/sha.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <mutex>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <thread>

#include "client/client_args.h"
#include "core/camera.h"
#include "core/image_io.h"
#include "core/io_boundary.h"
#include "relight/v1/relight.grpc.pb.h"

namespace fs = std::filesystem;
namespace v1 = relight::v1;
using relight::client::Args;

namespace {

constexpr int kExitOk = 0, kExitServer = 1, kExitUsage = 2, kExitFile = 3, kExitUnreachable = 4;

const char* kUsage =
    R"(usage: relight [--server=HOST:PORT] [--token=T] [--tls-ca=PEM] [--timeout=SECONDS] COMMAND
  scenes list | scenes create ID [--display-name=TEXT] | scenes get ID | scenes delete ID
  upload SCENE PATH...       PATH: a bundle directory (bundle.json, as relight-synth writes) or
                             an .exr file with its camera sidecar PATH.json (or header attributes)
      [--depth-kind=z|range|disparity] (files; default z)  [--id=REF] (one file)  [--request-id=K]
  references SCENE           list the scene's references
  light add SCENE ID (--point=X,Y,Z | --directional=DX,DY,DZ | --spot=X,Y,Z --direction=DX,DY,DZ
                      | --area-sphere=X,Y,Z --radius=R)  [--intensity=R,G,B] [--samples=N]
                      [--inner=DEG --outer=DEG] [--range=R] [--error-target=E] [--time-budget-ms=T]
  light move SCENE ID --to=X,Y,Z      light remove SCENE ID      light list SCENE
  render SCENE CAMERA --out=FILE.{png,jpg,exr} [--exposure=STOPS]
         [--hole-fill=background|nearest|inpaint] [--mode=forward|raycast] [--splat=quads|points]
  stream SCENE CAMERA [--frames=N] [--encoding=jpeg|png|raw|exr]
         [--quality=Q] [--move-light=ID] [--mode=forward|raycast] [--splat=quads|points]
         [--max-message-bytes=B] (65536 .. 64 MiB; larger frames arrive in chunks)
         streams N frames (default 100) while orbiting the
         camera (or moving light ID), prints frames/s and latency percentiles
  mask SCENE REF LIGHT --out=FILE.png   saves the reference's visibility mask of the light
  stats                      server gauges
CAMERA is --camera=CAMERA.json, --ref=REF (that reference's camera) or --between=REF_A,REF_B[,T]
  (T in [0, 1], default 0.5: centre and intrinsics linear, rotation slerp from A to B)
)";

struct Client {
  std::unique_ptr<v1::Relight::Stub> stub;
  std::string token;
  double timeout_s = 120;

  std::unique_ptr<grpc::ClientContext> Context(bool deadline = true) const {
    auto ctx = std::make_unique<grpc::ClientContext>();
    if (deadline)
      ctx->set_deadline(std::chrono::system_clock::now() +
                        std::chrono::milliseconds(static_cast<int64_t>(timeout_s * 1000)));
    // Plain metadata, not call credentials: gRPC drops those on channels it deems insecure.
    if (!token.empty()) ctx->AddMetadata("authorization", "Bearer " + token);
    return ctx;
  }
};

const char* CodeName(grpc::StatusCode code) {
  switch (code) {
    case grpc::StatusCode::OK:
      return "OK";
    case grpc::StatusCode::CANCELLED:
      return "CANCELLED";
    case grpc::StatusCode::UNKNOWN:
      return "UNKNOWN";
    case grpc::StatusCode::INVALID_ARGUMENT:
      return "INVALID_ARGUMENT";
    case grpc::StatusCode::DEADLINE_EXCEEDED:
      return "DEADLINE_EXCEEDED";
    case grpc::StatusCode::NOT_FOUND:
      return "NOT_FOUND";
    case grpc::StatusCode::ALREADY_EXISTS:
      return "ALREADY_EXISTS";
    case grpc::StatusCode::PERMISSION_DENIED:
      return "PERMISSION_DENIED";
    case grpc::StatusCode::RESOURCE_EXHAUSTED:
      return "RESOURCE_EXHAUSTED";
    case grpc::StatusCode::FAILED_PRECONDITION:
      return "FAILED_PRECONDITION";
    case grpc::StatusCode::ABORTED:
      return "ABORTED";
    case grpc::StatusCode::OUT_OF_RANGE:
      return "OUT_OF_RANGE";
    case grpc::StatusCode::UNIMPLEMENTED:
      return "UNIMPLEMENTED";
    case grpc::StatusCode::INTERNAL:
      return "INTERNAL";
    case grpc::StatusCode::UNAVAILABLE:
      return "UNAVAILABLE";
    case grpc::StatusCode::DATA_LOSS:
      return "DATA_LOSS";
    case grpc::StatusCode::UNAUTHENTICATED:
      return "UNAUTHENTICATED";
    default:
      return "UNKNOWN";
  }
}

int Fail(const grpc::Status& s, const std::string& what) {
  std::cerr << "relight: " << what << ": " << CodeName(s.error_code()) << ": " << s.error_message()
            << "\n";
  return s.error_code() == grpc::StatusCode::UNAVAILABLE ||
                 s.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED
             ? kExitUnreachable
             : kExitServer;
}

int Usage(const std::string& message) {
  std::cerr << "relight: " << message << "\n" << kUsage;
  return kExitUsage;
}

// Number option `name` in [min, max] (`fallback` when absent) into *out; false after a usage
// error naming it (atoi/atof turned "abc", "0,5" or a missing value into 0, often a valid default
// on the server, and the command went on).
bool NumberOption(const Args& a, const std::string& name, double fallback, double min, double max,
                  bool integral, double* out) {
  const std::optional<double> v =
      relight::client::NumberFlag(a, name, fallback, min, max, integral);
  if (!v) {
    std::ostringstream what;
    what << "--" << name << ": expected " << (integral ? "an integer" : "a number") << " in ["
         << min << ", " << max << "], got \"" << a.Get(name) << "\"";
    Usage(what.str());
    return false;
  }
  *out = *v;
  return true;
}

int FileError(const std::string& message) {
  std::cerr << "relight: " << message << "\n";
  return kExitFile;
}

bool ReadFile(const std::string& path, std::string* out) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  std::ostringstream ss;
  ss << in.rdbuf();
  *out = ss.str();
  return !in.bad();
}

// Through a temporary file and a rename (core's WriteFileBytes): a failed write leaves any earlier
// file whole, and an error that shows only when the buffer is flushed or closed is reported (the
// stream was checked before its buffer reached the disk).
bool WriteFile(const std::string& path, const std::string& bytes) {
  return relight::io::WriteFileBytes(path, bytes).ok();
}

std::string Scene(const std::string& id) { return "scenes/" + id; }
std::string LightName(const std::string& scene, const std::string& id) {
  return "scenes/" + scene + "/lights/" + id;
}

v1::Camera CameraToProto(const relight::Camera& c) {
  v1::Camera out;
  out.set_width(c.width());
  out.set_height(c.height());
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) out.add_k(c.K()(r, k));
  const Eigen::Matrix4d M = c.world_to_camera();
  for (int r = 0; r < 4; ++r)
    for (int k = 0; k < 4; ++k) out.add_world_to_camera(M(r, k));
  return out;
}

// A reference id from a bundle name: lower case, [a-z0-9-_], at most 63 characters.
std::string SanitizeId(const std::string& name) {
  std::string out;
  for (char c : name) {
    c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    const bool ok = (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '-' || c == '_';
    out.push_back(ok ? c : '-');
  }
  while (!out.empty() && (out[0] == '-' || out[0] == '_')) out.erase(0, 1);
  if (out.size() > 63) out.resize(63);
  return out.empty() ? "ref" : out;
}

// ---- scenes ------------------------------------------------------------------------------
void PrintScene(const v1::Scene& s) {
  std::printf("%s\treferences=%d\tlights=%d\tviewers=%d\t%s\n", s.name().c_str(),
              s.reference_count(), s.light_count(), s.viewer_count(), s.display_name().c_str());
}

int CmdScenes(Client& c, const Args& a) {
  if (a.positional.size() < 2) return Usage("scenes: list, create, get or delete");
  const std::string& verb = a.positional[1];
  if (verb == "list") {
    v1::ListScenesResponse resp;
    grpc::Status s = c.stub->ListScenes(c.Context().get(), {}, &resp);
    if (!s.ok()) return Fail(s, "scenes list");
    for (const auto& sc : resp.scenes()) PrintScene(sc);
    return kExitOk;
  }
  if (a.positional.size() != 3) return Usage("scenes " + verb + ": needs a scene id");
  const std::string& id = a.positional[2];
  if (verb == "create") {
    v1::CreateSceneRequest req;
    req.set_scene_id(id);
    req.set_display_name(a.Get("display-name"));
    v1::Scene resp;
    grpc::Status s = c.stub->CreateScene(c.Context().get(), req, &resp);
    if (!s.ok()) return Fail(s, "scenes create");
    PrintScene(resp);
    return kExitOk;
  }
  if (verb == "get") {
    v1::GetSceneRequest req;
    req.set_name(Scene(id));
    v1::Scene resp;
    grpc::Status s = c.stub->GetScene(c.Context().get(), req, &resp);
    if (!s.ok()) return Fail(s, "scenes get");
    PrintScene(resp);
    return kExitOk;
  }
  if (verb == "delete") {
    v1::DeleteSceneRequest req;
    req.set_name(Scene(id));
    v1::DeleteSceneResponse resp;
    grpc::Status s = c.stub->DeleteScene(c.Context().get(), req, &resp);
    if (!s.ok()) return Fail(s, "scenes delete");
    std::printf("deleted %s\n", Scene(id).c_str());
    return kExitOk;
  }
  return Usage("scenes: unknown verb \"" + verb + "\"");
}

// ---- upload ------------------------------------------------------------------------------
struct UploadItem {
  std::string id, path;
  std::optional<relight::Camera> camera;
  v1::DepthKind depth_kind = v1::DEPTH_KIND_Z;
};

v1::DepthKind DepthKindProto(relight::DepthKind k) {
  switch (k) {
    case relight::DepthKind::kZDepth:
      return v1::DEPTH_KIND_Z;
    case relight::DepthKind::kRange:
      return v1::DEPTH_KIND_RANGE;
    case relight::DepthKind::kDisparity:
      return v1::DEPTH_KIND_DISPARITY;
  }
  return v1::DEPTH_KIND_UNSPECIFIED;
}

int UploadOne(Client& c, const std::string& scene, const UploadItem& item,
              const std::string& request_id) {
  std::string bytes;
  if (!ReadFile(item.path, &bytes)) return FileError("cannot read " + item.path);
  v1::UploadReferenceRequest first;
  v1::UploadHeader* h = first.mutable_header();
  h->set_parent(Scene(scene));
  h->set_reference_id(item.id);
  h->set_size_bytes(static_cast<int64_t>(bytes.size()));
  h->set_checksum_kind(v1::CHECKSUM_KIND_SHA256);
  unsigned char digest[SHA256_DIGEST_LENGTH];
  SHA256(reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size(), digest);
  h->set_checksum(std::string(reinterpret_cast<const char*>(digest), sizeof(digest)));
  if (item.camera) *h->mutable_camera() = CameraToProto(*item.camera);
  h->set_depth_kind(item.depth_kind);
  h->set_format(v1::REFERENCE_FORMAT_EXR);
  h->set_request_id(request_id);
  // The upload's deadline covers the server's preprocessing too (seconds per 1024^2 reference on
  // two cores): at least 10 minutes, as the Python client allows.
  auto ctx = c.Context(false);
  ctx->set_deadline(
      std::chrono::system_clock::now() +
      std::chrono::milliseconds(static_cast<int64_t>(std::max(c.timeout_s, 600.0) * 1000)));
  auto stream = c.stub->UploadReference(ctx.get());
  bool ok = stream->Write(first);
  constexpr size_t kChunk = 1 << 20;
  for (size_t off = 0; ok && off < bytes.size(); off += kChunk) {
    v1::UploadReferenceRequest msg;
    msg.set_chunk(bytes.substr(off, kChunk));
    ok = stream->Write(msg);
  }
  stream->WritesDone();
  v1::UploadReferenceResponse resp;
  v1::Reference ref;
  bool got = false;
  while (stream->Read(&resp)) {
    if (resp.has_progress())
      std::fprintf(stderr, "  %s: stage %s %.0f%%\n", item.id.c_str(),
                   v1::PreprocessStage_Name(resp.progress().stage()).c_str(),
                   100 * resp.progress().fraction());
    if (resp.has_reference()) {
      ref = resp.reference();
      got = true;
    }
  }
  grpc::Status s = stream->Finish();
  if (!s.ok()) return Fail(s, "upload " + item.path);
  if (!got)
    return Fail(grpc::Status(grpc::StatusCode::INTERNAL, "no reference answered"), "upload");
  std::printf("%s\t%dx%d\tcomponents=%d\ttriangles=%lld\tpreprocess_ms=%.1f\n", ref.name().c_str(),
              ref.camera().width(), ref.camera().height(), ref.components(),
              static_cast<long long>(ref.triangles()), ref.preprocess_ms());
  return kExitOk;
}

int CmdUpload(Client& c, const Args& a) {
  if (a.positional.size() < 3) return Usage("upload: needs SCENE and at least one PATH");
  const std::string scene = a.positional[1];
  std::vector<UploadItem> items;
  for (size_t i = 2; i < a.positional.size(); ++i) {
    const std::string path = a.positional[i];
    std::error_code error;  // an unreadable path is a file error, not an exception
    const bool directory = fs::is_directory(path, error);
    if (error) return FileError(path + ": " + error.message());
    if (directory) {
      relight::DepthKind bundle_kind = relight::DepthKind::kZDepth;
      relight::StatusOr<std::vector<relight::ReferenceImage>> bundle =
          relight::ReadBundle(path, {}, &bundle_kind);
      if (!bundle.ok()) return FileError(std::string(bundle.status().message()));
      const v1::DepthKind kind = DepthKindProto(bundle_kind);  // as ReadBundle read it
      for (const relight::ReferenceImage& r : *bundle) {
        UploadItem item;
        item.id = SanitizeId(r.name);
        item.path = (fs::path(path) / (r.name + ".exr")).string();
        item.camera = r.camera;
        item.depth_kind = kind;
        items.push_back(std::move(item));
      }
    } else {
      UploadItem item;
      item.path = path;
      item.id = a.positional.size() == 3 && a.Has("id")
                    ? a.Get("id")
                    : SanitizeId(fs::path(path).stem().string());
      const std::string kind = a.Get("depth-kind", "z");
      relight::StatusOr<relight::DepthKind> k = relight::DepthKindFromName(kind);
      if (!k.ok()) return Usage("--depth-kind: " + std::string(k.status().message()));
      item.depth_kind = DepthKindProto(*k);
      std::string sidecar = (fs::path(path).replace_extension(".json")).string();
      if (a.Has("camera")) sidecar = a.Get("camera");
      std::string json;
      if (ReadFile(sidecar, &json)) {
        relight::StatusOr<relight::Camera> cam = relight::CameraFromJson(json, sidecar);
        if (!cam.ok()) return FileError(std::string(cam.status().message()));
        item.camera = *cam;
      } else if (a.Has("camera")) {  // the sidecar next to the image is optional; --camera is not
        return FileError("cannot read " + sidecar);
      }
      items.push_back(std::move(item));
    }
  }
  // Ids come from sanitised file names: "Ref0" and "ref0" are one id, and the second upload would
  // fail (or, with --request-id, be answered with the first image) after the first went up.
  for (size_t i = 0; i < items.size(); ++i)
    for (size_t j = 0; j < i; ++j)
      if (items[i].id == items[j].id)
        return Usage("upload: two of the paths give the reference id \"" + items[i].id +
                     "\"; rename one");
  for (size_t i = 0; i < items.size(); ++i) {
    const std::string rid = a.Has("request-id")
                                ? a.Get("request-id") + (items.size() > 1 ? "-" + items[i].id : "")
                                : "";
    if (int rc = UploadOne(c, scene, items[i], rid); rc != kExitOk) return rc;
  }
  return kExitOk;
}

int CmdReferences(Client& c, const Args& a) {
  if (a.positional.size() != 2) return Usage("references: needs SCENE");
  v1::ListReferencesRequest req;
  req.set_parent(Scene(a.positional[1]));
  v1::ListReferencesResponse resp;
  grpc::Status s = c.stub->ListReferences(c.Context().get(), req, &resp);
  if (!s.ok()) return Fail(s, "references");
  for (const auto& r : resp.references())
    std::printf("%s\t%dx%d\tcomponents=%d\ttriangles=%lld\n", r.name().c_str(), r.camera().width(),
                r.camera().height(), r.components(), static_cast<long long>(r.triangles()));
  return kExitOk;
}

// ---- lights ------------------------------------------------------------------------------
v1::Vec3 Vec(const std::vector<double>& v) {
  v1::Vec3 out;
  out.set_x(v[0]);
  out.set_y(v[1]);
  out.set_z(v[2]);
  return out;
}
v1::Rgb Rgb(const std::vector<double>& v) {
  v1::Rgb out;
  out.set_r(static_cast<float>(v[0]));
  out.set_g(static_cast<float>(v[1]));
  out.set_b(static_cast<float>(v[2]));
  return out;
}

void PrintChange(const v1::LightChange& ch) {
  const auto& st = ch.stats();
  std::printf(
      "%s\trays=%lld\ttested=%lld\tskipped(background=%lld facing_away=%lld cone=%lld "
      "range=%lld unchanged=%lld)\tms=%.2f\terror=%.4f\n",
      ch.light().name().c_str(), static_cast<long long>(st.rays_traced()),
      static_cast<long long>(st.pixels_tested()), static_cast<long long>(st.skipped_background()),
      static_cast<long long>(st.skipped_facing_away()),
      static_cast<long long>(st.skipped_outside_cone()),
      static_cast<long long>(st.skipped_out_of_range()),
      static_cast<long long>(st.skipped_unchanged()), st.milliseconds(), st.error_estimate());
}

int BuildLight(const Args& a, v1::Light* light, v1::VisibilityBudget* budget) {
  std::vector<double> intensity = {1, 1, 1};
  if (a.Has("intensity")) {
    auto v = relight::client::ParseDoubles(a.Get("intensity"), 3);
    if (!v) return Usage("--intensity: expected R,G,B");
    intensity = *v;
  }
  auto vec = [&](const std::string& flag) { return relight::client::ParseDoubles(a.Get(flag), 3); };
  if (a.Has("point")) {
    auto p = vec("point");
    if (!p) return Usage("--point: expected X,Y,Z");
    *light->mutable_point()->mutable_position() = Vec(*p);
    *light->mutable_point()->mutable_intensity() = Rgb(intensity);
  } else if (a.Has("directional")) {
    auto d = vec("directional");
    if (!d) return Usage("--directional: expected DX,DY,DZ");
    *light->mutable_directional()->mutable_direction() = Vec(*d);
    *light->mutable_directional()->mutable_irradiance() = Rgb(intensity);
  } else if (a.Has("spot")) {
    auto p = vec("spot"), d = vec("direction");
    if (!p || !d) return Usage("--spot=X,Y,Z needs --direction=DX,DY,DZ");
    auto* s = light->mutable_spot();
    *s->mutable_position() = Vec(*p);
    *s->mutable_direction() = Vec(*d);
    *s->mutable_intensity() = Rgb(intensity);
    double inner = 0, outer = 0;
    if (!NumberOption(a, "inner", 0, 0, 90, false, &inner) ||
        !NumberOption(a, "outer", 0, 0, 90, false, &outer))
      return kExitUsage;
    s->set_inner_deg(inner);
    s->set_outer_deg(outer);
  } else if (a.Has("area-sphere")) {
    auto p = vec("area-sphere");
    if (!p) return Usage("--area-sphere: expected X,Y,Z");
    auto* s = light->mutable_area();
    s->set_shape(v1::AREA_SHAPE_SPHERE);
    *s->mutable_center() = Vec(*p);
    double radius = 0.1, samples = 0;
    if (!NumberOption(a, "radius", 0.1, 0, 1e18, false, &radius) ||
        !NumberOption(a, "samples", 0, 0, 1024, true, &samples))
      return kExitUsage;
    s->set_radius(radius);
    *s->mutable_radiance() = Rgb(intensity);
    s->set_samples(static_cast<int>(samples));
  } else {
    return Usage("light add: one of --point, --directional, --spot, --area-sphere");
  }
  double range = 0, error_target = 0, time_budget_ms = 0;
  if (!NumberOption(a, "range", 0, 0, 1e300, false, &range) ||
      !NumberOption(a, "error-target", 0, 0, 1, false, &error_target) ||
      !NumberOption(a, "time-budget-ms", 0, 0, 1e9, false, &time_budget_ms))
    return kExitUsage;
  if (range > 0) light->set_range(range);
  budget->set_error_target(error_target);
  budget->set_time_budget_ms(time_budget_ms);
  return kExitOk;
}

int CmdLight(Client& c, const Args& a) {
  if (a.positional.size() < 3) return Usage("light: add, move, remove or list, then SCENE");
  const std::string& verb = a.positional[1];
  const std::string& scene = a.positional[2];
  if (verb == "list") {
    v1::ListLightsRequest req;
    req.set_parent(Scene(scene));
    v1::ListLightsResponse resp;
    grpc::Status s = c.stub->ListLights(c.Context().get(), req, &resp);
    if (!s.ok()) return Fail(s, "light list");
    for (const auto& l : resp.lights())
      std::printf("%s\t%s\n", l.name().c_str(), l.ShortDebugString().c_str());
    return kExitOk;
  }
  if (a.positional.size() != 4) return Usage("light " + verb + ": needs SCENE and ID");
  const std::string& id = a.positional[3];
  if (verb == "add") {
    v1::CreateLightRequest req;
    req.set_parent(Scene(scene));
    req.set_light_id(id);
    if (int rc = BuildLight(a, req.mutable_light(), req.mutable_budget()); rc != kExitOk) return rc;
    v1::LightChange resp;
    grpc::Status s = c.stub->CreateLight(c.Context().get(), req, &resp);
    if (!s.ok()) return Fail(s, "light add");
    PrintChange(resp);
    return kExitOk;
  }
  if (verb == "move") {
    auto to = relight::client::ParseDoubles(a.Get("to"), 3);
    if (!to) return Usage("light move: --to=X,Y,Z");
    v1::ListLightsRequest lreq;
    lreq.set_parent(Scene(scene));
    v1::ListLightsResponse lresp;
    grpc::Status s = c.stub->ListLights(c.Context().get(), lreq, &lresp);
    if (!s.ok()) return Fail(s, "light move");
    const std::string name = LightName(scene, id);
    auto it = std::find_if(lresp.lights().begin(), lresp.lights().end(),
                           [&](const v1::Light& l) { return l.name() == name; });
    if (it == lresp.lights().end())
      return Fail(grpc::Status(grpc::StatusCode::NOT_FOUND, "light \"" + name + "\" not found"),
                  "light move");
    v1::UpdateLightRequest req;
    *req.mutable_light() = *it;
    v1::Light* l = req.mutable_light();
    if (l->has_point())
      *l->mutable_point()->mutable_position() = Vec(*to);
    else if (l->has_spot())
      *l->mutable_spot()->mutable_position() = Vec(*to);
    else if (l->has_area())
      *l->mutable_area()->mutable_center() = Vec(*to);
    else
      *l->mutable_directional()->mutable_direction() = Vec(*to);  // a direction "moves"
    v1::LightChange resp;
    s = c.stub->UpdateLight(c.Context().get(), req, &resp);
    if (!s.ok()) return Fail(s, "light move");
    PrintChange(resp);
    return kExitOk;
  }
  if (verb == "remove") {
    v1::DeleteLightRequest req;
    req.set_name(LightName(scene, id));
    v1::DeleteLightResponse resp;
    grpc::Status s = c.stub->DeleteLight(c.Context().get(), req, &resp);
    if (!s.ok()) return Fail(s, "light remove");
    std::printf("removed %s\n", req.name().c_str());
    return kExitOk;
  }
  return Usage("light: unknown verb \"" + verb + "\"");
}

// ---- cameras, render, stream, mask --------------------------------------------------------
// --mode=forward|raycast (default forward) and --splat=quads|points (default: the server's, i.e.
// quads for render, point splats in motion for a refining stream) into the request's settings.
int ParseViewMode(const Args& a, v1::RenderSettings* settings) {
  const std::string mode = a.Get("mode", "forward");
  if (mode != "forward" && mode != "raycast")
    return Usage("--mode=forward|raycast, got \"" + mode + "\"");
  settings->set_mode(mode == "raycast" ? v1::VIEW_MODE_RAY_CAST : v1::VIEW_MODE_FORWARD_WARP);
  if (!a.Has("splat")) return kExitOk;
  const std::string splat = a.Get("splat");
  if (splat != "quads" && splat != "points")
    return Usage("--splat=quads|points, got \"" + splat + "\"");
  settings->set_splat(splat == "points" ? v1::SPLAT_POINTS : v1::SPLAT_QUADS);
  return kExitOk;
}

// The view a fraction t of the way from camera a to camera b: intrinsics and centre linear,
// rotation by quaternion slerp (the shorter arc). Both have the same image size (checked by the
// caller). t = 0 gives a, t = 1 gives b (up to rounding).
v1::Camera CameraBetween(const v1::Camera& a, const v1::Camera& b, double t) {
  auto rotation = [](const v1::Camera& c) {
    Eigen::Matrix3d r;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) r(i, j) = c.world_to_camera(4 * i + j);
    return r;
  };
  auto centre = [](const v1::Camera& c, const Eigen::Matrix3d& r) {  // C = -R^T t
    const Eigen::Vector3d tr(c.world_to_camera(3), c.world_to_camera(7), c.world_to_camera(11));
    return Eigen::Vector3d(-r.transpose() * tr);
  };
  const Eigen::Matrix3d ra = rotation(a), rb = rotation(b);
  const Eigen::Quaterniond q = Eigen::Quaterniond(ra).slerp(t, Eigen::Quaterniond(rb));
  const Eigen::Matrix3d r = q.normalized().toRotationMatrix();
  const Eigen::Vector3d c = (1 - t) * centre(a, ra) + t * centre(b, rb);
  const Eigen::Vector3d tr = -r * c;
  v1::Camera out = a;
  for (int i = 0; i < 9; ++i) out.set_k(i, (1 - t) * a.k(i) + t * b.k(i));
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) out.set_world_to_camera(4 * i + j, r(i, j));
    out.set_world_to_camera(4 * i + 3, tr(i));
  }
  return out;
}

// The camera of CAMERA (see the usage text): a file, a reference's camera, or a view between two.
int ResolveCamera(Client& c, const Args& a, const std::string& scene, v1::Camera* out) {
  if (a.Has("camera")) {
    std::string json;
    if (!ReadFile(a.Get("camera"), &json)) return FileError("cannot read " + a.Get("camera"));
    relight::StatusOr<relight::Camera> cam = relight::CameraFromJson(json, a.Get("camera"));
    if (!cam.ok()) return FileError(std::string(cam.status().message()));
    *out = CameraToProto(*cam);
    return kExitOk;
  }
  if (!a.Has("ref") && !a.Has("between"))
    return Usage("needs --camera=FILE.json, --ref=REF or --between=REF_A,REF_B[,T]");
  std::vector<std::string> ids = {a.Get("ref")};
  double t = 0.5;
  if (!a.Has("ref")) {
    ids.clear();
    std::stringstream list(a.Get("between"));
    for (std::string item; std::getline(list, item, ',');) ids.push_back(item);
    if (ids.size() == 3) {
      char* end = nullptr;
      t = std::strtod(ids[2].c_str(), &end);
      if (ids[2].empty() || *end != '\0' || !(t >= 0 && t <= 1))
        return Usage("--between: T must be a number in [0, 1], got \"" + ids[2] + "\"");
      ids.pop_back();
    }
    if (ids.size() != 2) return Usage("--between needs REF_A,REF_B[,T]");
  }
  v1::ListReferencesRequest req;
  req.set_parent(Scene(scene));
  v1::ListReferencesResponse resp;
  grpc::Status s = c.stub->ListReferences(c.Context().get(), req, &resp);
  if (!s.ok()) return Fail(s, "camera of the reference");
  std::vector<v1::Camera> cameras;
  for (const std::string& id : ids) {
    const std::string name = "scenes/" + scene + "/references/" + id;
    auto it = std::find_if(resp.references().begin(), resp.references().end(),
                           [&](const v1::Reference& r) { return r.name() == name; });
    if (it == resp.references().end())
      return Fail(grpc::Status(grpc::StatusCode::NOT_FOUND, "reference \"" + name + "\" not found"),
                  "camera of the reference");
    cameras.push_back(it->camera());
  }
  if (cameras.size() == 1) {
    *out = cameras[0];
    return kExitOk;
  }
  if (cameras[0].width() != cameras[1].width() || cameras[0].height() != cameras[1].height() ||
      cameras[0].k_size() != 9 || cameras[1].k_size() != 9 ||
      cameras[0].world_to_camera_size() != 16 || cameras[1].world_to_camera_size() != 16)
    return Usage("--between: the two references' cameras differ in image size");
  *out = CameraBetween(cameras[0], cameras[1], t);
  return kExitOk;
}

v1::Encoding EncodingFor(const std::string& path) {
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char ch) { return std::tolower(ch); });
  if (ext == ".png") return v1::ENCODING_PNG;
  if (ext == ".jpg" || ext == ".jpeg") return v1::ENCODING_JPEG;
  if (ext == ".exr") return v1::ENCODING_EXR;
  return v1::ENCODING_UNSPECIFIED;
}

int CmdRender(Client& c, const Args& a) {
  if (a.positional.size() != 2) return Usage("render: needs SCENE");
  const std::string out = a.Get("out");
  const v1::Encoding enc = EncodingFor(out);
  if (out.empty() || enc == v1::ENCODING_UNSPECIFIED)
    return Usage("render: --out=FILE.{png,jpg,exr}");
  const std::string fill = a.Get("hole-fill", "background");
  if (fill != "background" && fill != "nearest" && fill != "inpaint")
    return Usage("render: --hole-fill=background|nearest|inpaint");
  v1::RenderViewRequest req;
  req.set_scene(Scene(a.positional[1]));
  if (int rc = ResolveCamera(c, a, a.positional[1], req.mutable_camera()); rc != kExitOk) return rc;
  req.mutable_settings()->set_encoding(enc);
  double exposure = 0;
  if (!NumberOption(a, "exposure", 0, -64, 64, false, &exposure)) return kExitUsage;
  req.mutable_settings()->set_exposure(static_cast<float>(exposure));
  req.mutable_settings()->set_hole_fill(fill == "nearest"   ? v1::HOLE_FILL_NEAREST
                                        : fill == "inpaint" ? v1::HOLE_FILL_INPAINT
                                                            : v1::HOLE_FILL_BACKGROUND);
  if (int rc = ParseViewMode(a, req.mutable_settings()); rc != kExitOk) return rc;
  v1::Frame frame;
  grpc::Status s = c.stub->RenderView(c.Context().get(), req, &frame);
  if (!s.ok()) return Fail(s, "render");
  if (!WriteFile(out, frame.data())) return FileError("cannot write " + out);
  std::printf("%s\t%dx%d\trender_ms=%.2f\tencode_ms=%.2f\tcoverage=%.3f\n", out.c_str(),
              frame.camera().width(), frame.camera().height(), frame.timings().render_ms(),
              frame.timings().encode_ms(), frame.coverage());
  return kExitOk;
}

// Camera i of a sway: the start camera turned by 0.05 rad * sin(0.2 i) about its own y axis (the
// image's vertical), through its own centre, which keeps the scene in view at these angles.
v1::Camera OrbitCamera(const v1::Camera& start, int i) {
  v1::Camera out = start;
  Eigen::Matrix4d M;
  for (int k = 0; k < 16; ++k) M(k / 4, k % 4) = start.world_to_camera(k);
  const double angle = 0.05 * std::sin(i * 0.2);  // radians
  Eigen::Matrix3d yaw = Eigen::AngleAxisd(angle, Eigen::Vector3d::UnitY()).toRotationMatrix();
  Eigen::Matrix4d R = Eigen::Matrix4d::Identity();
  R.topLeftCorner<3, 3>() = yaw;
  const Eigen::Matrix4d N = R * M;  // rotate in camera space: the camera turns about its centre
  for (int k = 0; k < 16; ++k) out.set_world_to_camera(k, N(k / 4, k % 4));
  return out;
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t idx =
      std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size() - 1) + 0.5));
  return v[idx];
}

// The stream's watchdog fired: exit 1 with what arrived.
int Stalled(double timeout_s, int received, int frames) {
  std::fprintf(
      stderr, "relight: stream: no message from the server for %g s (--timeout); %d of %d frames\n",
      timeout_s, received, frames);
  return kExitServer;
}

int CmdStream(Client& c, const Args& a) {
  if (a.positional.size() != 2) return Usage("stream: needs SCENE");
  const std::string scene = a.positional[1];
  double frames_flag = 100, quality = 0, max_message_bytes = 0;
  if (!NumberOption(a, "frames", 100, 1, 1e7, true, &frames_flag) ||
      !NumberOption(a, "quality", 0, 0, 100, true, &quality) ||
      !NumberOption(a, "max-message-bytes", 0, 0, 2147483647, true, &max_message_bytes))
    return kExitUsage;
  const int frames = static_cast<int>(frames_flag);
  if (const std::string e = a.Get("encoding", "jpeg");
      e != "jpeg" && e != "png" && e != "raw" && e != "exr")
    return Usage("stream: --encoding=jpeg|png|raw|exr");
  v1::Camera start;
  if (int rc = ResolveCamera(c, a, scene, &start); rc != kExitOk) return rc;
  const std::string enc = a.Get("encoding", "jpeg");
  v1::RenderSettings settings;
  settings.set_encoding(enc == "png"   ? v1::ENCODING_PNG
                        : enc == "raw" ? v1::ENCODING_RAW
                        : enc == "exr" ? v1::ENCODING_EXR
                                       : v1::ENCODING_JPEG);
  settings.set_jpeg_quality(static_cast<int>(quality));
  settings.set_refine_delay_ms(-1);
  settings.set_max_message_bytes(static_cast<int>(max_message_bytes));
  if (int rc = ParseViewMode(a, &settings); rc != kExitOk) return rc;
  std::optional<v1::Light> moving;
  if (a.Has("move-light")) {
    v1::ListLightsRequest lreq;
    lreq.set_parent(Scene(scene));
    v1::ListLightsResponse lresp;
    grpc::Status s = c.stub->ListLights(c.Context().get(), lreq, &lresp);
    if (!s.ok()) return Fail(s, "stream");
    for (const auto& l : lresp.lights())
      if (l.name() == LightName(scene, a.Get("move-light"))) moving = l;
    if (!moving || !moving->has_point())
      return Usage("--move-light: needs an existing point light of the scene");
  }
  auto ctx = c.Context(false);
  auto stream = c.stub->StreamViews(ctx.get());
  using Clock = std::chrono::steady_clock;
  std::mutex mu;
  std::map<int64_t, Clock::time_point> sent;
  auto send = [&](int64_t seq, bool first) {
    v1::ViewRequest req;
    req.set_sequence(seq);
    if (first) {
      req.set_scene(Scene(scene));
      *req.mutable_settings() = settings;
    }
    if (moving && !first) {
      v1::Light l = *moving;
      auto* p = l.mutable_point()->mutable_position();
      p->set_x(p->x() + 0.2 * std::sin(static_cast<double>(seq) * 0.3));
      *req.add_light_edits()->mutable_update()->mutable_light() = l;
      if (first) *req.mutable_camera() = start;
    } else {
      *req.mutable_camera() = OrbitCamera(start, static_cast<int>(seq));
    }
    {
      std::lock_guard<std::mutex> lock(mu);
      sent[seq] = Clock::now();
    }
    return stream->Write(req);
  };
  const auto t0 = Clock::now();
  // The stream has no deadline (it lasts as long as frames come); a watchdog cancels it when no
  // message arrives for --timeout seconds (a write blocked on a server that never answers
  // included), so a silent server cannot hang the client. Joined on every return.
  std::atomic<int64_t> last_message_ms{0};
  std::atomic<bool> stalled{false};
  auto since_start_ms = [t0] {
    return std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now() - t0).count();
  };
  struct Watchdog {
    std::atomic<bool> done{false};
    std::thread thread;
    ~Watchdog() {
      done.store(true);
      if (thread.joinable()) thread.join();
    }
  } watchdog;
  watchdog.thread = std::thread([&] {
    const int64_t limit_ms = static_cast<int64_t>(c.timeout_s * 1000);
    while (!watchdog.done.load() && limit_ms > 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      if (since_start_ms() - last_message_ms.load() > limit_ms) {
        stalled.store(true);
        ctx->TryCancel();
        return;
      }
    }
  });
  if (!send(1, true)) {
    const grpc::Status s = stream->Finish();
    if (stalled.load()) return Stalled(c.timeout_s, 0, frames);
    return Fail(s, "stream");
  }
  int64_t next = 2;
  send(next++, false);  // keep two inputs outstanding
  std::vector<double> latencies;
  int received = 0;
  v1::ViewResponse resp;
  std::string partial;
  int64_t bytes = 0;
  int64_t frame_bytes = 0, frame_sequence = 0;  // of the frame being received (its chunk 0)
  // --move-light: message 1 + k carries the k-th edit; a frame is credited to message 1 + (the
  // light_change results received before it). Approximate: the server may send an edit's result
  // before the frame of the previous state, whose latency is then understated by up to a frame
  // interval (frames do not say which edit they show).
  int64_t changes = 0;
  while (received < frames && stream->Read(&resp)) {
    last_message_ms.store(since_start_ms());
    if (resp.has_light_change()) ++changes;
    if (!resp.has_frame()) continue;
    const v1::Frame& f = resp.frame();
    if (f.chunk_index() == 0) {  // the frame's fields other than its data are in chunk 0 only
      frame_bytes = f.total_bytes();
      frame_sequence = f.camera_sequence();
    }
    if (f.chunk_index() + 1 < f.chunk_count()) continue;  // wait for the last chunk
    bytes += frame_bytes;
    ++received;
    const int64_t answered = moving ? 1 + changes : frame_sequence;
    {
      std::lock_guard<std::mutex> lock(mu);
      auto it = sent.find(answered);
      if (it != sent.end()) {
        latencies.push_back(
            std::chrono::duration<double, std::milli>(Clock::now() - it->second).count());
        sent.erase(sent.begin(), std::next(it));
      }
    }
    if (received < frames) send(next++, false);
  }
  const double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  watchdog.done.store(true);
  if (watchdog.thread.joinable()) watchdog.thread.join();
  stream->WritesDone();
  ctx->TryCancel();
  grpc::Status s = stream->Finish();
  if (stalled.load() && received < frames) return Stalled(c.timeout_s, received, frames);
  if (received < frames && !s.ok()) return Fail(s, "stream");
  std::printf(
      "frames=%d\tseconds=%.3f\tframes_per_s=%.1f\tmean_kb=%.1f\tlatency_ms p50=%.2f p90=%.2f "
      "p99=%.2f max=%.2f\n",
      received, seconds, received / std::max(seconds, 1e-9),
      received ? static_cast<double>(bytes) / received / 1024.0 : 0.0, Percentile(latencies, 0.5),
      Percentile(latencies, 0.9), Percentile(latencies, 0.99), Percentile(latencies, 1.0));
  return received == frames ? kExitOk : kExitServer;
}

int CmdMask(Client& c, const Args& a) {
  if (a.positional.size() != 4) return Usage("mask: needs SCENE REF LIGHT");
  const std::string out = a.Get("out");
  if (out.empty()) return Usage("mask: --out=FILE.png");
  v1::GetVisibilityMaskRequest req;
  req.set_reference("scenes/" + a.positional[1] + "/references/" + a.positional[2]);
  req.set_light(LightName(a.positional[1], a.positional[3]));
  v1::VisibilityMask mask;
  grpc::Status s = c.stub->GetVisibilityMask(c.Context().get(), req, &mask);
  if (!s.ok()) return Fail(s, "mask");
  const size_t n = static_cast<size_t>(mask.width()) * mask.height();
  if (mask.values().size() != n * sizeof(float))
    return Fail(grpc::Status(grpc::StatusCode::INTERNAL, "mask size disagrees"), "mask");
  cv::Mat1f values(mask.height(), mask.width());
  std::memcpy(values.data, mask.values().data(), n * sizeof(float));
  relight::Status w = relight::WriteMaskPng(values, out);
  if (!w.ok()) return FileError(std::string(w.message()));
  double lit = 0;
  for (size_t i = 0; i < n; ++i)
    lit += values(static_cast<int>(i / mask.width()), static_cast<int>(i % mask.width()));
  std::printf("%s\t%dx%d\tmean_visibility=%.4f\n", out.c_str(), mask.width(), mask.height(),
              n ? lit / static_cast<double>(n) : 0.0);
  return kExitOk;
}

int CmdStats(Client& c) {
  v1::ServerStats st;
  grpc::Status s = c.stub->GetServerStats(c.Context().get(), {}, &st);
  if (!s.ok()) return Fail(s, "stats");
  std::printf("%s\n", st.ShortDebugString().c_str());
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  Args a = relight::client::ParseArgs(argc, argv, {"help"});
  if (a.Has("help") || a.positional.empty()) {
    std::cout << kUsage;
    return a.Has("help") ? kExitOk : kExitUsage;
  }
  Client c;
  c.token = a.Get("token");
  if (const char* env = std::getenv("RELIGHT_TOKEN"); c.token.empty() && env) c.token = env;
  // Capped at a day: 1e10 s overflowed the deadline's clock arithmetic (every call failed at once).
  if (!NumberOption(a, "timeout", 120, 0.1, 86400, false, &c.timeout_s)) return kExitUsage;
  const std::string server = a.Get("server", "127.0.0.1:50051");
  std::shared_ptr<grpc::ChannelCredentials> creds;
  if (a.Has("tls-ca")) {
    grpc::SslCredentialsOptions ssl;
    if (!ReadFile(a.Get("tls-ca"), &ssl.pem_root_certs))
      return FileError("cannot read " + a.Get("tls-ca"));
    creds = grpc::SslCredentials(ssl);
  } else if (!c.token.empty()) {
    creds = grpc::experimental::LocalCredentials(LOCAL_TCP);  // relightd --auth-token without TLS
  } else {
    creds = grpc::InsecureChannelCredentials();
  }
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(64 * 1024 * 1024);
  c.stub = v1::Relight::NewStub(grpc::CreateCustomChannel(server, creds, args));
  const std::string& cmd = a.positional[0];
  if (cmd == "scenes") return CmdScenes(c, a);
  if (cmd == "upload") return CmdUpload(c, a);
  if (cmd == "references") return CmdReferences(c, a);
  if (cmd == "light") return CmdLight(c, a);
  if (cmd == "render") return CmdRender(c, a);
  if (cmd == "stream") return CmdStream(c, a);
  if (cmd == "mask") return CmdMask(c, a);
  if (cmd == "stats") return CmdStats(c);
  return Usage("unknown command \"" + cmd + "\"");
}
