// Gathering for the ray cast (core/raycast.h): the reference data of every source that sees a
// surface point on a primary ray, blended by sampling quality. Used by core/raycast.cpp and
// core/raycast_silhouette.cpp only.
//
// At a hit on triangle (i0, i1, i2) of source i with Embree barycentrics (b1, b2), b0 = 1 - b1 -
// b2, the surface point X = C + t P x (exact on the mesh) gathers the data of every source that
// sees it, weighted by sampling quality (as MPEG's RVS/TMIV weigh by triangle quality):
//   - every source j, the hit source i included: X projected into j, bilinear weights of the
//     four surrounding pixels; a corner counts when its depth agrees with X's depth in j within
//     kRayCastLooseDepth (relative) and it lies in the component of the anchor (the counting
//     corner of largest weight); weights are renormalised over counting corners; j sees X only
//     when the interpolated disparity agrees within kRayCastDepthTolerance (relative:
//     |delta z_j - 1|). Source i always sees X: where its reprojection rejects X, the
//     b-weighted sums of its triangle's three pixels are used.
//   - sides: a zero-thickness sheet seen from both sides has opposite normals in references on
//     opposite sides (each reference's normals face its camera, as the truth's face each viewer),
//     and each side's data (normal, visibility, cache) describe that side only. When any
//     candidate's interpolated normal faces the desired eye (n . (eye - X) > 0), candidates whose
//     normal faces away are left out, the hit source's included; otherwise all are kept.
//   - back sides: when no candidate faces the eye and the blended normal faces away by more
//     than kRayCastBackSideCos (cos against the ray to the eye), the eye sees the back of an open
//     sheet that no reference saw from this side (the inside of the teapot's body through its
//     opening): the references' normal, visibility and cache describe the other side. (Near the
//     outline of a closed surface the interpolated normal may face slightly away: not flipped.) It
//     is shaded afresh (cache or not) with the blended normal flipped to face the eye (as the
//     truth's normals face each viewer; lights behind it then add nothing, by Lambert's cosine),
//     visibility 1 for every light (unknown for this side), the material of the highest-weight
//     source's anchor corner, and the blended albedo; where only cached values were gathered
//     (every source cached, no specular: the blend has no albedo) the anchor corner's albedo, so
//     back sides with and without the cache differ by bilinear against nearest albedo.
//   - quality q_j = f_j cos(theta_j) / r_j, reference pixels per unit length along the surface in
//     j's most stretched direction (theta_j between the surface normal n, the normalised plain
//     sum of the candidates' normals or else the hit triangle's geometric normal, facing the eye,
//     and the ray to C_j; r_j the range); weight w_j = (q_j / q_max)^kRayCastQualityExponent
//     (q_max the best quality of any source, seen or not); candidates with w_j <=
//     kRayCastMinWeight are left out unless none is above it (a point seen only edge-on: then
//     all candidates count equally).
// Why: where several references' meshes sample one surface they coincide within float and
// approximation error, so which one the closest hit picks is arbitrary (it flips with float
// rounding, e.g. when the whole scene is scaled). Nothing above depends on that choice (only on
// X): the hit source is sampled like the others and the quality normal is not its normal.
// An obliquely seen reference's long triangles interpolate normals and shadows poorly
// (docs/views.md measures it): hence the weights.
//   - blended normal (normalised; zero sum or no normals: ambient only), albedo, visibility;
//     without the cache the blended point is shaded (ShadeViewIndependent); with the cache the
//     blended cached values are used (Gouraud; differs slightly, measured in docs/views.md);
//     specular (when any material has it) at the blended point; material and source_pixel:
//     the highest-weight source's anchor corner.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <opencv2/core.hpp>
#include <span>
#include <vector>

#include "core/bvh.h"
#include "core/view_source.h"

namespace relight {

inline constexpr double kRayCastLooseDepth = 0.05;      // corner depth agreement, relative
inline constexpr double kRayCastDepthTolerance = 0.01;  // interpolated depth agreement
inline constexpr double kRayCastQualityExponent = 2.0;  // sharpness of the weights (measured)
inline constexpr double kRayCastMinWeight = 1e-3;       // at or below: the source is left out
inline constexpr double kRayCastGrazingCos = 0.2;       // own |cos| below: possible skirt
inline constexpr double kRayCastBehindCos = 0.05;       // behind the hit plane: not sampled
inline constexpr double kRayCastBackSideCos = 0.2;      // back side: blend faces away by more

// Everything the per-pixel loop reads of one source, resolved once per frame.
struct RayCastSource {
  const ViewSource* s = nullptr;
  int w = 0, h = 0;
  Eigen::Matrix3d Pinv;  // K R: Pinv (X - C) = z [u, v, 1]
  Eigen::Matrix3d P;     // pixel-to-ray: X = C + z P [u, v, 1]
  Eigen::Vector3d C;
  double f = 1;  // focal length in pixels (sampling density scale)
  const float* disparity = nullptr;
  const int* labels = nullptr;           // null: no segmentation (loose depth test only)
  const uchar* connect_right = nullptr;  // Segmentation planes; null: kFallbackConnectStep
  const uchar* connect_down = nullptr;
  const cv::Vec3f* normals = nullptr;  // null: unknown
  const cv::Vec3f* albedo = nullptr;
  const cv::Vec3f* cache = nullptr;  // null: not used
  std::vector<const float*> vis;     // per light; null = fully visible
  // Every source has its cache and no material is specular: shading reads only the cached
  // colour (and the normal for the blend), so albedo and visibility are not gathered.
  bool cached_only = false;
  // This source's camera is the desired camera (the first such source only): where it sees the
  // point it alone is used, so that the identity view reproduces it although another reference
  // from the same centre sees the point with equal quality (RenderRayCast sets it).
  bool is_desired_camera = false;
};

// The per-frame view of each source: its camera, planes and per-light masks; the cache only when
// options.use_shading_cache and the source has one. cached_only as in RayCastSource.
std::vector<RayCastSource> MakeRayCastSources(std::span<const ViewSource> sources,
                                              size_t num_lights, bool use_shading_cache,
                                              bool specular);

// Reference data interpolated at one surface point.
struct GatheredSample {
  Eigen::Vector3f normal = Eigen::Vector3f::Zero();  // weighted sum (not normalised)
  Eigen::Vector3f albedo = Eigen::Vector3f::Zero();
  Eigen::Vector3f cached = Eigen::Vector3f::Zero();
  std::vector<float> vis;  // per light (sized once per task, not per pixel)
  int pixel = -1;          // corner of largest weight (material, source_pixel)
};

// Accumulates `weight` x reference pixel `pixel`'s data into `out`.
inline void Accumulate(const RayCastSource& sv, int pixel, float weight, size_t num_lights,
                       GatheredSample& out) {
  if (sv.normals != nullptr) {
    const cv::Vec3f& n = sv.normals[pixel];
    out.normal += weight * Eigen::Vector3f(n[0], n[1], n[2]);
  }
  if (sv.cache != nullptr) {
    const cv::Vec3f& c = sv.cache[pixel];
    out.cached += weight * Eigen::Vector3f(c[0], c[1], c[2]);
  }
  if (sv.cached_only) return;  // albedo and visibility are not read in this frame
  const cv::Vec3f& a = sv.albedo[pixel];
  out.albedo += weight * Eigen::Vector3f(a[0], a[1], a[2]);
  for (size_t l = 0; l < num_lights; ++l) {
    float v = 1.0f;
    if (l < sv.vis.size() && sv.vis[l] != nullptr) {
      v = sv.vis[l][pixel];
      v = std::isfinite(v) ? std::clamp(v, 0.0f, 1.0f) : 0.0f;
    }
    out.vis[l] += weight * v;
  }
}

inline void ClearSample(GatheredSample& s, size_t num_lights) {
  s.normal.setZero();
  s.albedo.setZero();
  s.cached.setZero();
  s.vis.assign(num_lights, 0.0f);  // no reallocation after the first pixel
  s.pixel = -1;
}

// Per-thread scratch of GatherAtHit, sized for n sources once (no allocation per pixel).
struct GatherScratch {
  explicit GatherScratch(size_t num_sources);
  GatheredSample blended;               // the result of the last GatherAtHit
  std::vector<GatheredSample> samples;  // per source: its reprojected sample
  std::vector<double> quality, weight;
  std::vector<uint8_t> seen;
  std::vector<int8_t> sides;  // per source: +1 its normal faces the eye, -1 away, 0 unknown
};

// What GatherAtHit decided besides scratch.blended.
struct GatherResult {
  int best_source = -1;     // highest-weight source (material, frame.source_reference)
  bool back_side = false;   // the back of an open sheet: normal flipped, visibility 1
  bool all_cached = false;  // every contributing source has its §4.5 cache (and not back_side)
};

// Blends the data of every source that sees the surface point X = eye + hit.t * ray of a usable
// hit of views[hit.mesh_id]'s mesh into scratch.blended (normalised; see the header comment); a
// source marked is_desired_camera that sees X takes all the weight (the identity view).
// False, with nothing decided, when may_skip and the hit is an edge-on triangle of its source that
// no other source confirms by its blend weight (a probable skirt: the caller looks behind it).
bool GatherAtHit(std::span<const RayCastSource> views, const RayHit& hit,
                 const Eigen::Vector3d& eye, const Eigen::Vector3d& X, size_t num_lights,
                 bool may_skip, GatherScratch& scratch, GatherResult& result);

}  // namespace relight
