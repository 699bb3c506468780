// SceneBvh: the one RAII wrapper around Embree. Nothing else in core/ includes Embree (only
// bench/visibility_bench.cpp, for its bare-Embree loops over embree_scene()).
//
// A SceneBvh is immutable once built: adding or removing a mesh means building a new SceneBvh and
// swapping a shared_ptr, so scene modification never overlaps queries (FIELD-NOTES: Embree).
// Queries are const and thread-safe; each call traces on the calling thread (callers parallelise
// with TBB). Every tracing entry point enables FTZ/DAZ on its thread.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "core/mesh.h"
#include "core/packet_layout.h"  // ShadowPacket16, ShadowRay1
#include "core/status.h"

struct RTCDeviceTy;
struct RTCSceneTy;

namespace relight {

// One process-wide Embree device; its error callback goes to the log.
class EmbreeDevice {
 public:
  // threads = 0: Embree's (TBB's) default.
  static StatusOr<std::shared_ptr<EmbreeDevice>> Create(int threads = 0);
  // A shared default device, created on first use.
  static std::shared_ptr<EmbreeDevice> Default();
  ~EmbreeDevice();
  EmbreeDevice(const EmbreeDevice&) = delete;
  EmbreeDevice& operator=(const EmbreeDevice&) = delete;
  RTCDeviceTy* handle() const { return device_; }

 private:
  explicit EmbreeDevice(RTCDeviceTy* d) : device_(d) {}
  RTCDeviceTy* device_;
};

// A shadow (occlusion) ray, in the BVH's local frame (world minus origin()).
struct ShadowRay {
  float org[3];
  float tnear;
  float dir[3];
  float tfar;
};

// ShadowRay1 (one ray in RTCRay layout, for streams) is in core/packet_layout.h.

struct RayHit {
  bool hit = false;
  float t = 0;
  float u = 0, v = 0;        // Embree barycentrics: p = (1-u-v) v0 + u v1 + v v2
  uint32_t mesh_id = 0;      // index into the meshes passed to Build
  uint32_t triangle_id = 0;  // index into that mesh's triangles
  Eigen::Vector3f geometric_normal = Eigen::Vector3f::Zero();  // unnormalised, Embree's Ng
};

enum class BvhQuality { kLow, kMedium, kHigh };

struct BvhOptions {
  BvhQuality quality = BvhQuality::kMedium;
  // Origin of the local float frame. Meshes whose origin differs are translated (in double).
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
};

class SceneBvh {
 public:
  // Builds one Embree scene with one triangle geometry per mesh. Meshes are copied into Embree-
  // owned buffers, so they may be freed afterwards. Empty meshes are allowed (a geometry with no
  // primitives is skipped but keeps its mesh_id slot).
  static StatusOr<std::shared_ptr<const SceneBvh>> Build(
      const std::shared_ptr<EmbreeDevice>& device, std::span<const ComponentMesh* const> meshes,
      const BvhOptions& options = {});
  // The same over a subset of each mesh's triangles: triangles[m] lists, ascending, the indices
  // into meshes[m]->triangles to build (core/primary_sheets.h); hits report those indices, so
  // RayHit::triangle_id always indexes the mesh's own triangles. triangles.size() must equal
  // meshes.size().
  static StatusOr<std::shared_ptr<const SceneBvh>> Build(
      const std::shared_ptr<EmbreeDevice>& device, std::span<const ComponentMesh* const> meshes,
      std::span<const std::vector<uint32_t>> triangles, const BvhOptions& options = {});
  ~SceneBvh();
  SceneBvh(const SceneBvh&) = delete;
  SceneBvh& operator=(const SceneBvh&) = delete;

  const Eigen::Vector3d& origin() const { return origin_; }
  // Bounding box of every triangle in the local frame (Embree's scene bounds after the build);
  // lower > upper in every axis when the BVH holds no triangle.
  const Eigen::Vector3f& local_lower() const { return lower_; }
  const Eigen::Vector3f& local_upper() const { return upper_; }
  size_t num_meshes() const { return num_meshes_; }
  size_t num_triangles() const { return num_triangles_; }

  // occluded[i] = 1 when rays[i] hits anything in (tnear, tfar). Coherent packets of 16.
  void Occluded(std::span<const ShadowRay> rays, std::span<uint8_t> occluded) const;
  // One coherent packet, traced in place: lanes with valid[i] == -1 are traced (valid[i] == 0 are
  // not); a blocked lane's tfar becomes negative. `valid` and `packet` are 64-byte aligned.
  void Occluded16(const int32_t* valid, ShadowPacket16* packet) const;
  // A stream of rays traced in place (rtcOccluded1M): a blocked ray's tfar becomes negative.
  // `coherent` sets Embree's coherent-stream flag (FIELD-NOTES: usually slower for streams).
  void OccludedStream(std::span<ShadowRay1> rays, bool coherent = false) const;
  // The same, one rtcOccluded1 call per ray (the baseline the benchmark compares with).
  void OccludedSingle(std::span<const ShadowRay> rays, std::span<uint8_t> occluded) const;
  // Closest hit of one ray in the local frame.
  RayHit Intersect(const Eigen::Vector3f& org, const Eigen::Vector3f& dir, float tnear,
                   float tfar) const;
  // Closest hits of a batch (packets of 16), rays given as ShadowRay for compactness.
  void Intersect(std::span<const ShadowRay> rays, std::span<RayHit> hits) const;

  // The Embree scene, for benchmarks that time bare Embree loops against this very BVH
  // (bench/visibility_bench.cpp). Project code traces through the methods above.
  RTCSceneTy* embree_scene() const { return scene_; }

 private:
  SceneBvh() = default;
  std::shared_ptr<EmbreeDevice> device_;
  RTCSceneTy* scene_ = nullptr;
  Eigen::Vector3d origin_ = Eigen::Vector3d::Zero();
  Eigen::Vector3f lower_ = Eigen::Vector3f::Constant(1.0f);
  Eigen::Vector3f upper_ = Eigen::Vector3f::Constant(-1.0f);
  size_t num_meshes_ = 0;
  size_t num_triangles_ = 0;
  // Per mesh, Embree's primID -> the mesh's triangle index; empty: the identity (all triangles).
  std::vector<std::vector<uint32_t>> triangle_ids_;
};

// Enables flush-to-zero / denormals-are-zero on the calling thread (Embree's recommendation).
void EnableFlushToZero();

}  // namespace relight
