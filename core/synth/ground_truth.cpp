#include "core/synth/ground_truth.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "core/log.h"
#include "core/mesh.h"
#include "core/shade.h"

namespace relight {
namespace {

constexpr double kShadowOffsetFraction = 1e-5;  // of the scene bounds' diagonal
constexpr uint64_t kJitterSeed = 0x5eed5eed1234abcdULL;
constexpr float kInf = std::numeric_limits<float>::infinity();

uint64_t SplitMix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// Jitter in [0, 1)^2 for sample s of pixel (u, v): a pure function, so results do not depend on
// which thread renders which row.
Eigen::Vector2d Jitter(int u, int v, int s) {
  const uint64_t key = (static_cast<uint64_t>(static_cast<uint32_t>(v)) << 40) ^
                       (static_cast<uint64_t>(static_cast<uint32_t>(u)) << 16) ^
                       static_cast<uint64_t>(static_cast<uint32_t>(s));
  const uint64_t a = SplitMix64(key ^ kJitterSeed);
  const uint64_t b = SplitMix64(a);
  constexpr double kTo01 = 1.0 / 9007199254740992.0;  // 2^-53
  return {static_cast<double>(a >> 11) * kTo01, static_cast<double>(b >> 11) * kTo01};
}

// The light as the ground truth samples it: area lights with `area_samples` samples.
Light WithSamples(const Light& light, int area_samples) {
  Light l = light;
  if (l.kind == LightKind::kArea) l.samples = std::max(1, area_samples);
  return l;
}

void ForEachRow(int height, const auto& body) {
  tbb::parallel_for(tbb::blocked_range<int>(0, height, 1), [&](const tbb::blocked_range<int>& r) {
    for (int v = r.begin(); v < r.end(); ++v) body(v);
  });
}

}  // namespace

StatusOr<GroundTruth> GroundTruth::Create(const SynthScene& scene) {
  size_t total = 0;
  for (size_t i = 0; i < scene.objects.size(); ++i) {
    const TriangleMesh& o = scene.objects[i];
    for (size_t k = 0; k < o.vertices.size(); ++k)
      if (!o.vertices[k].allFinite())
        return absl::InvalidArgumentError(absl::StrCat("scene '", scene.name, "' object ", i,
                                                       " (id ", o.object_id, ") vertex ", k,
                                                       " is not finite"));
    for (size_t t = 0; t < o.triangles.size(); ++t)
      for (int c = 0; c < 3; ++c)
        if (o.triangles[t][c] < 0 || static_cast<size_t>(o.triangles[t][c]) >= o.vertices.size())
          return absl::InvalidArgumentError(absl::StrCat(
              "scene '", scene.name, "' object ", i, " triangle ", t, " has vertex index ",
              o.triangles[t][c], " outside [0, ", o.vertices.size(), ")"));
    total += o.triangles.size();
  }
  if (total == 0)
    return absl::InvalidArgumentError(absl::StrCat("scene '", scene.name, "' has no triangles"));

  GroundTruth gt;
  auto owned = std::make_shared<SynthScene>(scene);
  // Recompute the bounds from the vertices: the BVH frame and the offset depend on them.
  owned->bounds = Eigen::AlignedBox3d();
  for (const auto& o : owned->objects) owned->bounds.extend(Bounds(o));
  const Eigen::Vector3d centre = owned->bounds.center();

  std::vector<ComponentMesh> meshes(owned->objects.size());
  for (size_t i = 0; i < owned->objects.size(); ++i) {
    const TriangleMesh& o = owned->objects[i];
    ComponentMesh& m = meshes[i];
    m.origin = centre;
    m.vertices.reserve(o.vertices.size());
    for (const auto& p : o.vertices) m.vertices.push_back((p - centre).cast<float>());
    m.triangles.reserve(o.triangles.size());
    for (const auto& t : o.triangles)
      m.triangles.push_back(Triangle{
          {static_cast<uint32_t>(t[0]), static_cast<uint32_t>(t[1]), static_cast<uint32_t>(t[2])}});
    m.triangle_component.assign(o.triangles.size(), o.object_id);
  }
  std::vector<const ComponentMesh*> ptrs;
  for (const auto& m : meshes) ptrs.push_back(&m);
  BvhOptions options;
  options.origin = centre;
  options.quality = BvhQuality::kHigh;
  RELIGHT_ASSIGN_OR_RETURN(gt.bvh_, SceneBvh::Build(EmbreeDevice::Default(), ptrs, options));
  gt.shadow_offset_ = kShadowOffsetFraction * owned->bounds.diagonal().norm();
  gt.scene_ = std::move(owned);
  return gt;
}

namespace {

// Refines an Embree hit in double: the intersection of the ray with the hit triangle's plane.
// Falls back to Embree's float distance when the ray grazes the plane (|n.d| <= 1e-12 |n||d|),
// where the plane intersection is ill-conditioned.
TrueHit Refine(const SynthScene& scene, const RayHit& h, const Eigen::Vector3d& origin,
               const Eigen::Vector3d& dir) {
  TrueHit out;
  if (!h.hit || h.mesh_id >= scene.objects.size()) return out;
  const TriangleMesh& o = scene.objects[h.mesh_id];
  if (h.triangle_id >= o.triangles.size()) return out;
  const Eigen::Vector3i& tri = o.triangles[h.triangle_id];
  const Eigen::Vector3d& v0 = o.vertices[tri[0]];
  const Eigen::Vector3d n = (o.vertices[tri[1]] - v0).cross(o.vertices[tri[2]] - v0);
  const double n_len = n.norm(), d_len = dir.norm();
  if (!(n_len > 0) || !(d_len > 0)) return out;  // degenerate triangle or ray: report a miss
  const double denom = n.dot(dir);
  double t = static_cast<double>(h.t) / d_len;  // Embree traced the unit direction
  if (std::abs(denom) > 1e-12 * n_len * d_len) {
    const double t_plane = n.dot(v0 - origin) / denom;
    if (std::isfinite(t_plane) && t_plane > 0) t = t_plane;
  }
  out.hit = true;
  out.object_index = h.mesh_id;
  out.object_id = o.object_id;
  out.triangle = h.triangle_id;
  out.t = t;
  out.position = origin + t * dir;
  out.normal = n / n_len;
  if (out.normal.dot(dir) > 0) out.normal = -out.normal;  // face the ray's origin
  return out;
}

ShadowRay MakeRay(const Eigen::Vector3d& local_origin, const Eigen::Vector3d& unit_dir, float tnear,
                  float tfar) {
  const Eigen::Vector3f o = local_origin.cast<float>(), d = unit_dir.cast<float>();
  return ShadowRay{{o.x(), o.y(), o.z()}, tnear, {d.x(), d.y(), d.z()}, tfar};
}

}  // namespace

TrueHit GroundTruth::Trace(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir) const {
  const double d_len = dir.norm();
  if (!(d_len > 0) || !dir.allFinite() || !origin.allFinite()) return TrueHit{};
  const ShadowRay r = MakeRay(origin - bvh_->origin(), dir / d_len, 0.0f, kInf);
  RayHit h;
  bvh_->Intersect(std::span<const ShadowRay>(&r, 1), std::span<RayHit>(&h, 1));
  return Refine(*scene_, h, origin, dir);
}

TrueHit GroundTruth::TracePixel(const Camera& camera, int u, int v) const {
  return Trace(camera.center(), camera.Ray(u, v));
}

void GroundTruth::TraceRow(const Camera& camera, int v, std::span<TrueHit> hits) const {
  const int w = static_cast<int>(hits.size());
  std::vector<ShadowRay> rays(w);
  std::vector<RayHit> raw(w);
  const Eigen::Vector3d local = camera.center() - bvh_->origin();
  for (int u = 0; u < w; ++u) {
    const Eigen::Vector3d d = camera.Ray(u, v);
    rays[u] = MakeRay(local, d.normalized(), 0.0f, kInf);
  }
  bvh_->Intersect(rays, raw);
  for (int u = 0; u < w; ++u) hits[u] = Refine(*scene_, raw[u], camera.center(), camera.Ray(u, v));
}

void GroundTruth::RowVisibility(std::span<const TrueHit> hits, const Light& light_in,
                                int area_samples, int v, std::span<float> out) const {
  const Light light = WithSamples(light_in, area_samples);
  const int n_samples = SampleCount(light);
  const bool jitter = light.kind == LightKind::kArea && !IsDegenerateArea(light);
  const int w = static_cast<int>(hits.size());
  std::vector<ShadowRay> rays;
  std::vector<float> weight;   // per (pixel, sample)
  std::vector<int> ray_index;  // per (pixel, sample): index into rays, -1 = no ray (unblocked)
  rays.reserve(static_cast<size_t>(w) * n_samples);
  weight.assign(static_cast<size_t>(w) * n_samples, 0.0f);
  ray_index.assign(static_cast<size_t>(w) * n_samples, -1);
  const double off = shadow_offset_;
  for (int u = 0; u < w; ++u) {
    const TrueHit& h = hits[u];
    if (!h.hit) continue;
    const Eigen::Vector3d start = h.position + off * h.normal - bvh_->origin();
    for (int s = 0; s < n_samples; ++s) {
      const LightSample ls =
          SampleLight(light, h.position, s, jitter ? Jitter(u, v, s) : Eigen::Vector2d(0.5, 0.5));
      const size_t k = static_cast<size_t>(u) * n_samples + s;
      const double cos_theta = std::max(0.0, h.normal.dot(ls.wi));
      weight[k] = static_cast<float>(cos_theta) * ls.irradiance.mean();
      if (!(ls.wi.squaredNorm() > 0)) continue;  // the point is on the light: nothing between
      float tfar = kInf;
      if (std::isfinite(ls.distance)) {
        const double room = ls.distance - 2 * off;  // stop short of the light sample
        if (!(room > 0)) continue;  // light within the offset: no room for an occluder
        tfar = static_cast<float>(room);
      }
      ray_index[k] = static_cast<int>(rays.size());
      rays.push_back(MakeRay(start, ls.wi, 0.0f, tfar));
    }
  }
  std::vector<uint8_t> occluded(rays.size());
  bvh_->Occluded(rays, occluded);
  for (int u = 0; u < w; ++u) {
    if (!hits[u].hit) {
      out[u] = 0.0f;
      continue;
    }
    double lit = 0, total = 0;
    int unblocked = 0;
    for (int s = 0; s < n_samples; ++s) {
      const size_t k = static_cast<size_t>(u) * n_samples + s;
      const bool free = ray_index[k] < 0 || occluded[ray_index[k]] == 0;
      unblocked += free ? 1 : 0;
      total += weight[k];
      if (free) lit += weight[k];
    }
    // Irradiance-weighted where any sample carries light; geometric fraction otherwise.
    const double vis = total > 0 ? lit / total : static_cast<double>(unblocked) / n_samples;
    out[u] = static_cast<float>(std::clamp(vis, 0.0, 1.0));
  }
}

float GroundTruth::Visibility(const TrueHit& hit, const Light& light, int area_samples, int u,
                              int v) const {
  // Single-pixel form of RowVisibility; the jitter of pixel (u, v) is used.
  std::vector<TrueHit> row(static_cast<size_t>(std::max(0, u)) + 1);
  row.back() = hit;
  std::vector<float> out(row.size());
  RowVisibility(row, light, area_samples, v, out);
  return out.back();
}

ReferenceImage GroundTruth::RenderReference(const Camera& camera) const {
  ReferenceImage ref;
  ref.name = scene_->name;
  ref.camera = camera;
  const int w = camera.width(), h = camera.height();
  ref.colour = cv::Mat3f(h, w, cv::Vec3f(0, 0, 0));
  ref.albedo = cv::Mat3f(h, w, cv::Vec3f(0, 0, 0));
  ref.normals = cv::Mat3f(h, w, cv::Vec3f(0, 0, 0));
  ref.disparity = cv::Mat1f(h, w, 0.0f);
  ref.object_id = cv::Mat1i(h, w, -1);
  ForEachRow(h, [&](int v) {
    std::vector<TrueHit> hits(w);
    TraceRow(camera, v, hits);
    for (int u = 0; u < w; ++u) {
      const TrueHit& hit = hits[u];
      if (!hit.hit || !(hit.t > 0)) continue;
      const Eigen::Vector3f a = scene_->AlbedoFor(hit.object_id);
      ref.colour(v, u) = cv::Vec3f(a.x(), a.y(), a.z());  // ambient only, k_a = 1
      ref.albedo(v, u) = ref.colour(v, u);
      ref.disparity(v, u) = static_cast<float>(1.0 / hit.t);  // t = z > 0 for a pixel ray
      ref.normals(v, u) =
          cv::Vec3f(static_cast<float>(hit.normal.x()), static_cast<float>(hit.normal.y()),
                    static_cast<float>(hit.normal.z()));
      ref.object_id(v, u) = hit.object_id;
    }
  });
  return ref;
}

cv::Mat3f GroundTruth::RenderRelit(const Camera& camera, std::span<const Light> lights_in,
                                   int area_samples) const {
  const int w = camera.width(), h = camera.height();
  cv::Mat3f out(h, w, cv::Vec3f(0, 0, 0));
  // Lights that fail validation contribute nothing (callers validate user input first).
  std::vector<Light> lights;
  for (const Light& l : lights_in)
    if (ValidateLight(l).ok()) lights.push_back(WithSamples(l, area_samples));
  ForEachRow(h, [&](int v) {
    std::vector<TrueHit> hits(w);
    TraceRow(camera, v, hits);
    std::vector<std::vector<float>> vis(lights.size(), std::vector<float>(w, 0.0f));
    for (size_t l = 0; l < lights.size(); ++l)
      RowVisibility(hits, lights[l], area_samples, v, vis[l]);
    std::vector<float> pixel_vis(lights.size());
    for (int u = 0; u < w; ++u) {
      const TrueHit& hit = hits[u];
      if (!hit.hit) continue;
      for (size_t l = 0; l < lights.size(); ++l) pixel_vis[l] = vis[l][u];
      SurfacePoint p;
      p.position = hit.position;
      p.normal = hit.normal.cast<float>();
      p.albedo = scene_->AlbedoFor(hit.object_id);
      const Material& m = scene_->materials.For(hit.object_id);
      Eigen::Vector3f c = ShadeViewIndependent(p, m, lights, pixel_vis) +
                          ShadeSpecular(p, m, camera.center(), lights, pixel_vis);
      if (!c.allFinite()) c.setZero();  // never NaN in outputs
      out(v, u) = cv::Vec3f(c.x(), c.y(), c.z());
    }
  });
  return out;
}

cv::Mat1f GroundTruth::TrueVisibility(const ReferenceImage& ref, const Light& light,
                                      int area_samples) const {
  const int w = ref.camera.width(), h = ref.camera.height();
  cv::Mat1f out(h, w, 0.0f);
  if (!ValidateLight(light).ok()) return out;
  ForEachRow(h, [&](int v) {
    std::vector<TrueHit> hits(w);
    TraceRow(ref.camera, v, hits);
    RowVisibility(hits, light, area_samples, v, std::span<float>(out.ptr<float>(v), w));
  });
  return out;
}

EdgeProbe ProbeEdge(const GroundTruth& gt, const Camera& camera, const Eigen::Vector2d& pa,
                    const TrueHit& ha, const Eigen::Vector2d& pb, const TrueHit& hb, double tau) {
  EdgeProbe out;
  struct Node {
    bool hit;
    Eigen::Vector3d x;
  };
  struct Interval {
    double t0, t1;
    Node n0, n1;
    int depth;
  };
  Eigen::Vector3d a_end = ha.position, b_start = hb.position;
  // Depth first, left half first: discontinuities are found in increasing t.
  std::vector<Interval> stack{{0.0, 1.0, {ha.hit, ha.position}, {hb.hit, hb.position}, 0}};
  while (!stack.empty()) {
    const Interval iv = stack.back();
    stack.pop_back();
    if (!iv.n0.hit && !iv.n1.hit) continue;  // inside a window onto background
    if (iv.n0.hit && iv.n1.hit && (iv.n1.x - iv.n0.x).norm() <= tau) continue;
    if (iv.depth >= kEdgeProbeDepth) {
      if (out.discontinuities++ == 0) a_end = iv.n0.x;  // the first: a's sheet ends here
      b_start = iv.n1.x;                                // the last: b's sheet starts here
      continue;
    }
    const double tm = 0.5 * (iv.t0 + iv.t1);
    const Eigen::Vector2d p = pa + tm * (pb - pa);
    const TrueHit h = gt.Trace(camera.center(), camera.Ray(p.x(), p.y()));
    ++out.rays;
    out.background |= !h.hit;
    const Node m{h.hit, h.position};
    stack.push_back({tm, iv.t1, m, iv.n1, iv.depth + 1});
    stack.push_back({iv.t0, tm, iv.n0, m, iv.depth + 1});
  }
  if (out.discontinuities > 0) out.sheet_gap = (b_start - a_end).norm();
  return out;
}

TrueEdgeClass ClassifyTrueEdge(double gap_footprints, bool same_object, double normal_angle_deg,
                               const TrueEdgeCriteria& criteria) {
  if (gap_footprints > criteria.jump_footprints) return TrueEdgeClass::kJump;
  if (!same_object) return TrueEdgeClass::kContact;
  if (!(gap_footprints > 0.0) && normal_angle_deg > criteria.crease_deg)
    return TrueEdgeClass::kCrease;
  return TrueEdgeClass::kContinuous;
}

}  // namespace relight
