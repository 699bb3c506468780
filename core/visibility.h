// Visibility: which pixels of one reference image each light reaches, by Embree shadow rays against
// the shadow meshes of ALL references (the paper's §4.4 and Figures 6-9; SceneBvh, mesh_id =
// reference index). docs/visibility.md explains the design and the measured figures.
//
// Result: cv::Mat1f, one value per reference pixel, in [0, 1], never NaN.
//  - point, directional, spot, degenerate area light: 1 = lit, 0 = shadowed;
//  - area light: the irradiance-weighted fraction of unblocked samples,
//      V = sum_s w_s u_s / sum_s w_s,  w_s = |E_s| max(0, n . wi_s),  u_s in {0, 1},
//    over SampleLight's stratum-centre samples (jitter 0.5, exactly the samples shading uses), so
//    that rho/pi * V * sum_s E_s cos_s equals the per-sample sum of core/shade.h.
//  - pixels left out (no ray): V = 0. Reasons, counted in LightUpdateStats: background (disparity
//  0),
//    beyond the light's range, outside a spot cone (falloff 0), facing away (n . wi <= 0 for every
//    sample; also: the point is behind a one-sided emitter, or exactly at a point light).
// Visibility never depends on the light's colour or intensity (samples are taken with unit
// intensity), so SameShadowGeometry changes trace nothing.
//
// Ray origins (SpawnShadowRay, the one place that owns every offset; never a fixed epsilon):
//   offset = footprint_factor * z / f   (pixel footprint: other references' meshes of the same
//                                        surface deviate from this one by up to a fraction of it)
//          + occluder_max_error         (simplified shadow meshes: the simplifier's bound)
//          + gamma(8) * |p_local|_1     (float error of the point and of Embree's float
//                                        intersection test, after pbrt-v4's OffsetRayOrigin)
//   The origin moves by `offset` along the normal toward the light, tnear = offset, and the ray
//   stops short of the light by the same bound plus the light point's float error.
// Points: the pixel's world point in double from the disparity (Camera::Backproject), then in the
// BVH's local frame (SceneBvh::origin()), rounded to float once.
//
// Throughput: points in 4x4-tile order; rows of tiles run on TBB; FTZ/DAZ is enabled by SceneBvh on
// every tracing thread. Point-like lights: the surface's structure-of-arrays packets of 16 points
// become ShadowPacket16s (SSE, no per-ray branches) traced in place by SceneBvh::Occluded16; lanes
// that need no ray are invalid in the packet. Area lights: for every tile and sample index the
// rays of its pixels are contiguous (coherent packets of 16 for SceneBvh::Occluded).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "core/bvh.h"
#include "core/camera.h"
#include "core/light_update.h"
#include "core/lights.h"
#include "core/packet_layout.h"  // PointPacket16
#include "core/reference.h"
#include "core/status.h"

namespace relight {

class VisibilitySurface;

// What the visibility of one reference needs. Pointers are borrowed for the call.
struct VisibilityInput {
  const ReferenceImage* reference = nullptr;  // camera + disparity (colour is not read)
  // Per-pixel world-space unit normals toward the reference camera (EstimateNormals). A zero normal
  // on a foreground pixel falls back to the unit direction toward the reference camera.
  const cv::Mat3f* normals = nullptr;
  // Largest ComponentMesh::max_error of the meshes in the BVH the rays are traced against (the
  // occluders' approximation error, absolute scene units; 0 for full-resolution meshes).
  double occluder_max_error = 0.0;
  // Optional: the reference's light-independent surface data, built once (VisibilitySurface::
  // Build) in the frame of the BVH the pass traces against and reused by every pass. Null: the
  // pass builds a temporary one (back-projects every pixel). A surface of another size or BVH
  // frame is INVALID_ARGUMENT.
  const VisibilitySurface* surface = nullptr;
};

// One foreground pixel, light-independent (32 bytes).
struct VisibilityPoint {
  float p[3];       // BVH-frame point (world - origin), from double, rounded once
  float n[3];       // unit normal toward the camera's side (zero normals: toward the camera)
  float footprint;  // z / f, scene units per pixel (> 0)
  int32_t pixel;    // v * width + u
};

// The light-independent part of a visibility pass for one reference: the foreground pixels in
// 4x4-tile order (tile rows top to bottom, tiles left to right, pixels row-major inside a tile),
// each with its point, normal and footprint. Build once per reference (it depends on the
// reference's disparity, normals and the BVH frame only, not on lights or other references); a
// light pass then visits only these points.
class VisibilitySurface {
 public:
  // INVALID_ARGUMENT for a missing or mis-sized plane (as ComputeVisibility).
  static StatusOr<VisibilitySurface> Build(const VisibilityInput& input,
                                           const Eigen::Vector3d& bvh_origin);

  int width() const { return width_; }
  int height() const { return height_; }
  const Eigen::Vector3d& origin() const { return origin_; }
  // Foreground points in tile order; those of tile row r are
  // points()[row_begin()[r] .. row_begin()[r + 1]).
  const std::vector<VisibilityPoint>& points() const { return points_; }
  const std::vector<int64_t>& row_begin() const { return row_begin_; }
  // The same points packed 16 to a packet in the same order, each tile row starting a new packet
  // (its last packet padded with empty lanes); tile row r is
  // packets()[packet_row_begin()[r] .. packet_row_begin()[r + 1]).
  const std::vector<PointPacket16>& packets() const { return packets_; }
  const std::vector<int64_t>& packet_row_begin() const { return packet_row_begin_; }
  int64_t background_pixels() const {
    return static_cast<int64_t>(width_) * height_ - static_cast<int64_t>(points_.size());
  }

 private:
  int width_ = 0, height_ = 0;
  Eigen::Vector3d origin_ = Eigen::Vector3d::Zero();
  std::vector<VisibilityPoint> points_;
  std::vector<int64_t> row_begin_;
  std::vector<PointPacket16> packets_;
  std::vector<int64_t> packet_row_begin_;
};

// Default angle of DropGrazingTriangles (PCL's range-image mesher drops "shadow" edges within
// 12.5 degrees of the view ray; measured in docs/visibility.md).
inline constexpr double kDefaultMinViewAngleDeg = 12.5;

// How a point-like pass hands its rays to Embree (docs/visibility.md, "Throughput").
enum class ShadowTracing {
  kPackets16,  // each PointPacket16 generated into a ShadowPacket16 and traced in place
  kStream,     // a tile row's rays compacted into one rtcOccluded1M stream (incoherent flag)
};

struct VisibilityOptions {
  VisibilityBudget budget;  // area lights: error target / time budget (0 = all samples)
  // Point-like lights only (area lights trace packets of 16 per tile and sample).
  // Default: packets in place. Which is faster depends on the CPU (docs/visibility.md,
  // "Throughput"): the stream led by 4 % on one Xeon and on a Zen 5, packets by 19 % on another
  // Xeon; packets lose least where they lose.
  ShadowTracing tracing = ShadowTracing::kPackets16;
  // Origin offset in units of the pixel footprint z / f. 0.5 keeps two references' meshes of the
  // same surface apart (acne test at scales 1e-3..1e4) while leaking light only within half a pixel
  // of a contact.
  double footprint_factor = 0.5;
  // Area lights with an error target: samples in the first batch and in each later batch (a
  // pixel stops when AreaStoppingError meets the target and no 4-neighbour's estimate differs
  // from its all-agreeing one by more than the target).
  int first_batch = 4;
  int later_batch = 4;
};

// ---- Area-light estimator (adaptive passes) -----------------------------------------------------
// After n of `strata` strata of one pixel, with sum_w = sum of sample weights w_s (irradiance x
// cos), sum_wu = sum of the unblocked ones' weights, sum_w2 = sum of w_s^2; V^ = sum_wu / sum_w,
// effective count m = sum_w^2 / sum_w2, finite-population correction f = (N - n) / (N - 1).
// Stopping rule: the standard error of the smoothed proportion p~ = (V^ m + 1/2) / (m + 1)
// (Agresti-Coull at z = 1), sqrt(p~ (1 - p~) / (m + 1) f): never 0 before all strata are traced,
// so a pixel whose samples all agree stops only when n is large enough for the target (64
// strata: 8 / 12 / 28 samples for 0.1 / 0.05 / 0.02). +inf when sum_w = 0, 0 when n >= strata.
double AreaStoppingError(double sum_w, double sum_wu, double sum_w2, int n, int strata);
// Reported error (LightUpdateStats::error_estimate is its mean over sampled pixels): the expected
// absolute error sqrt(2 / pi) sqrt(V^ (1 - V^) / m f) of the plain estimate; 0 when the samples
// all agree (those pixels are nearly always exactly lit or blocked once the stopping rule and the
// neighbour rule have let them stop) or when n >= strata.
double AreaReportedError(double sum_w, double sum_wu, double sum_w2, int n, int strata);

// ---- Ray offsets -------------------------------------------------------------------------------
// Float error bound of a point in the BVH's local frame: gamma(8) * (|x| + |y| + |z|), gamma(n) =
// n u / (1 - n u), u = 2^-24.
double FloatErrorBound(const Eigen::Vector3d& p_local);
// The origin offset (scene units) of a shadow ray from a point at `p_local` whose pixel footprint
// is `footprint` (z / f) on a scene whose occluders have error bound `occluder_max_error`.
double ShadowRayOffset(const Eigen::Vector3d& p_local, double footprint, double occluder_max_error,
                       double footprint_factor);
// Builds the shadow ray from surface point `p_local` (BVH frame, double) with unit normal `n`
// toward unit direction `wi` to a light point at `distance` (+inf: directional). `offset` from
// ShadowRayOffset. Returns false when no ray is needed: the light point is within the offset bound
// of the origin (nothing can lie between them that is not the surface itself; the pixel counts
// as lit).
bool SpawnShadowRay(const Eigen::Vector3d& p_local, const Eigen::Vector3d& n,
                    const Eigen::Vector3d& wi, double distance, double offset, ShadowRay* ray);

// ---- Per-pixel building blocks (shared with core/shadow_map) ------------------------------------
// World point (double, from the disparity), unit normal (toward the camera; zero normals fall back
// to the direction toward the camera) and footprint z / f of pixel (u, v). False for background.
bool PixelSurface(const VisibilityInput& input, int u, int v, Eigen::Vector3d* p_world,
                  Eigen::Vector3d* n, double* footprint);

// Why a pass leaves a point out (no ray): kNone means it is sampled. For area lights this is the
// conservative pixel-level test (bounding sphere of the emitter, one-sided emitters); a pixel
// whose every sample then carries no light also counts as facing away.
enum class PixelSkip { kNone, kBackground, kFacingAway, kOutsideCone, kOutOfRange };
PixelSkip ClassifyPoint(const Light& light, const Eigen::Vector3d& p_world,
                        const Eigen::Vector3d& n);

// ---- Shadow meshes -----------------------------------------------------------------------------
// The shadow mesh of a reference without its "veil" triangles: a triangle is dropped when one of
// its edges makes an angle below `min_view_angle_deg` with the reference camera's ray through the
// edge's midpoint (the edge runs nearly along the line of sight). Such triangles are either skins
// that segmentation let across a depth discontinuity, or surfaces seen so obliquely that one
// pixel step spans many footprints (1 / sin(angle): 4.6 footprints at 12.5 degrees); either way
// other references sample that surface better, and the skins cast false shadows on the surfaces
// behind them (docs/visibility.md, "Accuracy with several references"). For the shadow BVH only:
// rendering keeps the full mesh. Vertices are kept (indices unchanged); triangle_component and
// max_error are carried over. Degenerate edges (zero length) are ignored. `min_view_angle_deg`
// <= 0 returns the mesh unchanged; `dropped` (may be null) receives the count.
ComponentMesh DropGrazingTriangles(const ComponentMesh& mesh, const Camera& camera,
                                   double min_view_angle_deg, int64_t* dropped = nullptr);

// ---- Full passes -------------------------------------------------------------------------------
// Visibility of every pixel of `input.reference` to `light` against `bvh`. Fills `stats` (may be
// null): rays traced, pixels left out by reason, time, and for area lights the mean standard error
// reached. INVALID_ARGUMENT for a missing/mis-sized plane or an invalid light.
StatusOr<cv::Mat1f> ComputeVisibility(const SceneBvh& bvh, const VisibilityInput& input,
                                      const Light& light, const VisibilityOptions& options = {},
                                      LightUpdateStats* stats = nullptr);

// The shadow rays a full pass of a point-like light (point, directional, spot, degenerate area)
// traces, in the pass's order (for the benchmark's bare-Embree comparison).
StatusOr<std::vector<ShadowRay>> GenerateShadowRays(const SceneBvh& bvh,
                                                    const VisibilityInput& input,
                                                    const Light& light,
                                                    const VisibilityOptions& options = {});

// The same rays as the packets the pass traces (one per PointPacket16 of the surface, in order;
// lanes the pass does not trace are invalid, valid[i] = 0), for the benchmark's bare loop over
// exactly the service's packets.
struct ShadowRayPacket {
  ShadowPacket16 rays;
  alignas(64) int32_t valid[16];  // -1 = trace
};
StatusOr<std::vector<ShadowRayPacket>> GenerateShadowPackets(const SceneBvh& bvh,
                                                             const VisibilityInput& input,
                                                             const Light& light,
                                                             const VisibilityOptions& options = {});

// ---- Incremental updates -----------------------------------------------------------------------
// A light edit. `previous` is the light before the edit (null for a new light) and
// `previous_visibility` its mask. A change that keeps SameShadowGeometry returns the previous mask
// and traces nothing (stats.retraced = false, skipped_unchanged = foreground pixels); any other
// change retraces this light only (a full pass).
StatusOr<cv::Mat1f> UpdateLight(const SceneBvh& bvh, const VisibilityInput& input,
                                const Light* previous, const cv::Mat1f& previous_visibility,
                                const Light& light, const VisibilityOptions& options = {},
                                LightUpdateStats* stats = nullptr);

// A reference was ADDED: for an OLD reference, new occluders can only darken. Pixels with V = 0 are
// kept (skipped_unchanged); pixels with V = 1 are retested against `added_bvh` (a BVH of the new
// reference's meshes only: they were unblocked by all the old ones); pixels with 0 < V < 1 (area
// penumbra: which samples were blocked is not stored) are retraced against `full_bvh` (old + new).
// The new reference's own pixels: ComputeVisibility against full_bvh.
StatusOr<cv::Mat1f> UpdateForAddedOccluders(const SceneBvh& full_bvh, const SceneBvh& added_bvh,
                                            const VisibilityInput& input, const Light& light,
                                            const cv::Mat1f& previous_visibility,
                                            const VisibilityOptions& options = {},
                                            LightUpdateStats* stats = nullptr);

// A reference was REMOVED: removed occluders can only brighten. Pixels with V = 1 are kept
// (skipped_unchanged); pixels with V < 1 are retraced against `remaining_bvh`.
StatusOr<cv::Mat1f> UpdateForRemovedOccluders(const SceneBvh& remaining_bvh,
                                              const VisibilityInput& input, const Light& light,
                                              const cv::Mat1f& previous_visibility,
                                              const VisibilityOptions& options = {},
                                              LightUpdateStats* stats = nullptr);

}  // namespace relight
