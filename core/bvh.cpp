#include "core/bvh.h"

#include <embree3/rtcore.h>
#include <pmmintrin.h>
#include <xmmintrin.h>

#include <cmath>
#include <cstddef>
#include <limits>
#include <mutex>

#include "core/log.h"

namespace relight {
namespace {

void ErrorCallback(void* /*user*/, RTCError code, const char* message) {
  LogError(absl::StrCat("embree error ", static_cast<int>(code), ": ", message ? message : ""));
}

RTCBuildQuality ToEmbree(BvhQuality q) {
  switch (q) {
    case BvhQuality::kLow:
      return RTC_BUILD_QUALITY_LOW;
    case BvhQuality::kMedium:
      return RTC_BUILD_QUALITY_MEDIUM;
    case BvhQuality::kHigh:
      return RTC_BUILD_QUALITY_HIGH;
  }
  return RTC_BUILD_QUALITY_MEDIUM;
}

constexpr int kPacket = 16;

// ShadowPacket16 is passed to Embree as an RTCRay16: the layouts must agree field by field.
#define RELIGHT_SAME_FIELD(f) \
  static_assert(offsetof(ShadowPacket16, f) == offsetof(RTCRay16, f), "ShadowPacket16::" #f)
RELIGHT_SAME_FIELD(org_x);
RELIGHT_SAME_FIELD(org_y);
RELIGHT_SAME_FIELD(org_z);
RELIGHT_SAME_FIELD(tnear);
RELIGHT_SAME_FIELD(dir_x);
RELIGHT_SAME_FIELD(dir_y);
RELIGHT_SAME_FIELD(dir_z);
RELIGHT_SAME_FIELD(time);
RELIGHT_SAME_FIELD(tfar);
RELIGHT_SAME_FIELD(mask);
RELIGHT_SAME_FIELD(id);
RELIGHT_SAME_FIELD(flags);
#undef RELIGHT_SAME_FIELD
static_assert(sizeof(ShadowPacket16) == sizeof(RTCRay16));
#define RELIGHT_SAME_FIELD1(f) \
  static_assert(offsetof(ShadowRay1, f) == offsetof(RTCRay, f), "ShadowRay1::" #f)
RELIGHT_SAME_FIELD1(org_x);
RELIGHT_SAME_FIELD1(org_y);
RELIGHT_SAME_FIELD1(org_z);
RELIGHT_SAME_FIELD1(tnear);
RELIGHT_SAME_FIELD1(dir_x);
RELIGHT_SAME_FIELD1(dir_y);
RELIGHT_SAME_FIELD1(dir_z);
RELIGHT_SAME_FIELD1(time);
RELIGHT_SAME_FIELD1(tfar);
RELIGHT_SAME_FIELD1(mask);
RELIGHT_SAME_FIELD1(id);
RELIGHT_SAME_FIELD1(flags);
#undef RELIGHT_SAME_FIELD1
static_assert(sizeof(ShadowRay1) == sizeof(RTCRay));
static_assert(alignof(ShadowPacket16) >= alignof(RTCRay16));

constexpr unsigned kFtzDaz = _MM_FLUSH_ZERO_ON | _MM_DENORMALS_ZERO_ON;  // MXCSR bits

}  // namespace

void EnableFlushToZero() {
  // Reading MXCSR is cheap; writing it only when needed keeps per-packet entry points cheap.
  const unsigned csr = _mm_getcsr();
  if ((csr & kFtzDaz) != kFtzDaz) _mm_setcsr(csr | kFtzDaz);
}

StatusOr<std::shared_ptr<EmbreeDevice>> EmbreeDevice::Create(int threads) {
  const std::string config = threads > 0 ? absl::StrCat("threads=", threads) : std::string();
  RTCDevice device = rtcNewDevice(config.empty() ? nullptr : config.c_str());
  if (device == nullptr)
    return absl::InternalError(absl::StrCat("embree: rtcNewDevice failed (error ",
                                            static_cast<int>(rtcGetDeviceError(nullptr)), ")"));
  rtcSetDeviceErrorFunction(device, ErrorCallback, nullptr);
  return std::shared_ptr<EmbreeDevice>(new EmbreeDevice(device));
}

std::shared_ptr<EmbreeDevice> EmbreeDevice::Default() {
  static std::once_flag once;
  static std::shared_ptr<EmbreeDevice> device;
  std::call_once(once, [] {
    auto d = Create(0);
    RELIGHT_CHECK(d.ok());
    device = *d;
  });
  return device;
}

EmbreeDevice::~EmbreeDevice() { rtcReleaseDevice(device_); }

StatusOr<std::shared_ptr<const SceneBvh>> SceneBvh::Build(
    const std::shared_ptr<EmbreeDevice>& device, std::span<const ComponentMesh* const> meshes,
    const BvhOptions& options) {
  return Build(device, meshes, {}, options);
}

StatusOr<std::shared_ptr<const SceneBvh>> SceneBvh::Build(
    const std::shared_ptr<EmbreeDevice>& device, std::span<const ComponentMesh* const> meshes,
    std::span<const std::vector<uint32_t>> triangles, const BvhOptions& options) {
  RELIGHT_CHECK(device != nullptr);
  if (!triangles.empty() && triangles.size() != meshes.size())
    return absl::InvalidArgumentError(absl::StrCat(
        "BVH: ", triangles.size(), " triangle subsets for ", meshes.size(), " meshes"));
  std::shared_ptr<SceneBvh> bvh(new SceneBvh());
  bvh->device_ = device;
  bvh->origin_ = options.origin;
  bvh->num_meshes_ = meshes.size();
  RTCScene scene = rtcNewScene(device->handle());
  if (scene == nullptr) return absl::InternalError("embree: rtcNewScene failed");
  bvh->scene_ = scene;
  rtcSetSceneBuildQuality(scene, ToEmbree(options.quality));
  for (size_t m = 0; m < meshes.size(); ++m) {
    const ComponentMesh& mesh = *meshes[m];
    const std::vector<uint32_t>* subset = triangles.empty() ? nullptr : &triangles[m];
    if (subset != nullptr) {
      for (size_t k = 0; k < subset->size(); ++k) {
        if ((*subset)[k] >= mesh.triangles.size())
          return absl::InvalidArgumentError(absl::StrCat("BVH: triangle subset of mesh ", m,
                                                         ", entry ", k, ": triangle ", (*subset)[k],
                                                         " of ", mesh.triangles.size()));
        if (k > 0 && (*subset)[k] <= (*subset)[k - 1])
          return absl::InvalidArgumentError(
              absl::StrCat("BVH: triangle subset of mesh ", m, ", entry ", k, ": not ascending"));
      }
    }
    const size_t count = subset != nullptr ? subset->size() : mesh.triangles.size();
    if (count == 0) continue;
    RTCGeometry geom = rtcNewGeometry(device->handle(), RTC_GEOMETRY_TYPE_TRIANGLE);
    rtcSetGeometryBuildQuality(geom, ToEmbree(options.quality));
    // Embree reads vertex buffers with 16-byte loads: one float of padding at the end.
    auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0,
                                                           RTC_FORMAT_FLOAT3, 3 * sizeof(float),
                                                           mesh.vertices.size() + 1));
    if (vb == nullptr) {
      rtcReleaseGeometry(geom);
      return absl::ResourceExhaustedError("embree: out of memory for a vertex buffer");
    }
    const Eigen::Vector3d shift = mesh.origin - options.origin;
    const bool same_origin = shift.isZero(0.0);
    for (size_t i = 0; i < mesh.vertices.size(); ++i) {
      Eigen::Vector3f p = mesh.vertices[i];
      if (!same_origin) p = (mesh.vertices[i].cast<double>() + shift).cast<float>();
      vb[3 * i + 0] = p.x();
      vb[3 * i + 1] = p.y();
      vb[3 * i + 2] = p.z();
    }
    auto* ib = static_cast<uint32_t*>(rtcSetNewGeometryBuffer(
        geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(uint32_t), count));
    if (ib == nullptr) {
      rtcReleaseGeometry(geom);
      return absl::ResourceExhaustedError("embree: out of memory for an index buffer");
    }
    for (size_t t = 0; t < count; ++t) {
      const Triangle& tri = mesh.triangles[subset != nullptr ? (*subset)[t] : t];
      for (int k = 0; k < 3; ++k) {
        RELIGHT_CHECK(tri.v[k] < mesh.vertices.size());
        ib[3 * t + k] = tri.v[k];
      }
    }
    rtcCommitGeometry(geom);
    rtcAttachGeometryByID(scene, geom, static_cast<unsigned>(m));
    rtcReleaseGeometry(geom);
    bvh->num_triangles_ += count;
  }
  if (!triangles.empty()) bvh->triangle_ids_.assign(triangles.begin(), triangles.end());
  rtcCommitScene(scene);
  const RTCError err = rtcGetDeviceError(device->handle());
  if (err != RTC_ERROR_NONE)
    return err == RTC_ERROR_OUT_OF_MEMORY
               ? absl::ResourceExhaustedError("embree: out of memory building the BVH")
               : absl::InternalError(absl::StrCat("embree: scene build failed (error ",
                                                  static_cast<int>(err), ")"));
  if (bvh->num_triangles_ > 0) {
    RTCBounds b;
    rtcGetSceneBounds(scene, &b);
    bvh->lower_ = Eigen::Vector3f(b.lower_x, b.lower_y, b.lower_z);
    bvh->upper_ = Eigen::Vector3f(b.upper_x, b.upper_y, b.upper_z);
  }
  return std::shared_ptr<const SceneBvh>(std::move(bvh));
}

SceneBvh::~SceneBvh() {
  if (scene_ != nullptr) rtcReleaseScene(scene_);
}

namespace {

// Copies rays[base, base + 16) (fewer at the end) into an Embree packet: valid[i] = -1 for the
// lanes filled, 0 for the rest (Embree neither reads nor writes those). Returns the lanes filled.
size_t LoadPacket(std::span<const ShadowRay> rays, size_t base, RTCRay16* packet, int* valid) {
  const size_t n = std::min<size_t>(kPacket, rays.size() - base);
  for (int i = 0; i < kPacket; ++i) {
    if (static_cast<size_t>(i) >= n) {
      valid[i] = 0;
      continue;
    }
    const ShadowRay& r = rays[base + i];
    valid[i] = -1;
    packet->org_x[i] = r.org[0];
    packet->org_y[i] = r.org[1];
    packet->org_z[i] = r.org[2];
    packet->dir_x[i] = r.dir[0];
    packet->dir_y[i] = r.dir[1];
    packet->dir_z[i] = r.dir[2];
    packet->tnear[i] = r.tnear;
    packet->tfar[i] = r.tfar;
    packet->time[i] = 0.0f;
    packet->mask[i] = 0xFFFFFFFFu;  // a zero mask returns no hits in Debian's build
    packet->id[i] = 0;
    packet->flags[i] = 0;
  }
  return n;
}

}  // namespace

void SceneBvh::Occluded(std::span<const ShadowRay> rays, std::span<uint8_t> occluded) const {
  RELIGHT_CHECK(rays.size() == occluded.size());
  EnableFlushToZero();
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  alignas(64) RTCRay16 packet;
  alignas(64) int valid[kPacket];
  for (size_t base = 0; base < rays.size(); base += kPacket) {
    const size_t n = LoadPacket(rays, base, &packet, valid);
    rtcOccluded16(valid, scene_, &context, &packet);
    // On hit Embree sets tfar to -inf.
    for (size_t i = 0; i < n; ++i) occluded[base + i] = packet.tfar[i] < 0.0f ? 1 : 0;
  }
}

void SceneBvh::Occluded16(const int32_t* valid, ShadowPacket16* packet) const {
  EnableFlushToZero();
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  // No COHERENT flag: on a tile's shadow rays to a point light the incoherent traversal was the
  // faster in every measurement (visibility_bench --ratios, bare rtcOccluded16 over the same
  // rays: +3-4 % and +10 % on two Xeons; docs/visibility.md, "Throughput").
  context.flags = RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT;
  // The layouts agree (static_asserts above); Embree reads and writes the packet in its own
  // library code.
  rtcOccluded16(reinterpret_cast<const int*>(valid), scene_, &context,
                reinterpret_cast<RTCRay16*>(packet));
}

void SceneBvh::OccludedStream(std::span<ShadowRay1> rays, bool coherent) const {
  if (rays.empty()) return;
  EnableFlushToZero();
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  if (coherent) context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  // M is an unsigned int: long spans go in pieces.
  constexpr size_t kMaxM = size_t{1} << 30;
  for (size_t b = 0; b < rays.size(); b += kMaxM) {
    const size_t m = std::min(kMaxM, rays.size() - b);
    rtcOccluded1M(scene_, &context, reinterpret_cast<RTCRay*>(rays.data() + b),
                  static_cast<unsigned>(m), sizeof(ShadowRay1));
  }
}

void SceneBvh::OccludedSingle(std::span<const ShadowRay> rays, std::span<uint8_t> occluded) const {
  RELIGHT_CHECK(rays.size() == occluded.size());
  EnableFlushToZero();
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  for (size_t i = 0; i < rays.size(); ++i) {
    const ShadowRay& r = rays[i];
    RTCRay ray;
    ray.org_x = r.org[0];
    ray.org_y = r.org[1];
    ray.org_z = r.org[2];
    ray.dir_x = r.dir[0];
    ray.dir_y = r.dir[1];
    ray.dir_z = r.dir[2];
    ray.tnear = r.tnear;
    ray.tfar = r.tfar;
    ray.time = 0.0f;
    ray.mask = 0xFFFFFFFFu;
    ray.id = 0;
    ray.flags = 0;
    rtcOccluded1(scene_, &context, &ray);
    occluded[i] = ray.tfar < 0.0f ? 1 : 0;
  }
}

RayHit SceneBvh::Intersect(const Eigen::Vector3f& org, const Eigen::Vector3f& dir, float tnear,
                           float tfar) const {
  ShadowRay r{{org.x(), org.y(), org.z()}, tnear, {dir.x(), dir.y(), dir.z()}, tfar};
  RayHit hit;
  Intersect(std::span<const ShadowRay>(&r, 1), std::span<RayHit>(&hit, 1));
  return hit;
}

void SceneBvh::Intersect(std::span<const ShadowRay> rays, std::span<RayHit> hits) const {
  RELIGHT_CHECK(rays.size() == hits.size());
  EnableFlushToZero();
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  alignas(64) RTCRayHit16 packet;
  alignas(64) int valid[kPacket];
  for (size_t base = 0; base < rays.size(); base += kPacket) {
    const size_t n = LoadPacket(rays, base, &packet.ray, valid);
    for (int i = 0; i < kPacket; ++i) {
      packet.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
      packet.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
    }
    rtcIntersect16(valid, scene_, &context, &packet);
    for (size_t i = 0; i < n; ++i) {
      RayHit& h = hits[base + i];
      h = RayHit{};
      if (packet.hit.geomID[i] == RTC_INVALID_GEOMETRY_ID) continue;
      h.hit = true;
      h.t = packet.ray.tfar[i];
      h.u = packet.hit.u[i];
      h.v = packet.hit.v[i];
      h.mesh_id = packet.hit.geomID[i];
      h.triangle_id = triangle_ids_.empty() ? packet.hit.primID[i]
                                            : triangle_ids_[h.mesh_id][packet.hit.primID[i]];
      h.geometric_normal = {packet.hit.Ng_x[i], packet.hit.Ng_y[i], packet.hit.Ng_z[i]};
    }
  }
}

}  // namespace relight
