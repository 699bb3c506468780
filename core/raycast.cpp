#include "core/raycast.h"

#include <embree3/rtcore.h>
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <climits>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <opencv2/imgproc.hpp>

namespace relight {
namespace {

using Clock = std::chrono::steady_clock;
double MsSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}
constexpr int kTile = 4;  // 4 x 4 pixels = one packet of 16
constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr double kInfD = std::numeric_limits<double>::infinity();
// Pixels: margin of the culling rectangle (float rays and bounds, the retrace jitter).
constexpr double kCullPadPixels = 2.0;

// Everything the per-pixel loop reads of one source, resolved once per frame.
struct SourceView {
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
};

// Reference data interpolated at one surface point.
struct Sample {
  Eigen::Vector3f normal = Eigen::Vector3f::Zero();  // weighted sum (not normalised)
  Eigen::Vector3f albedo = Eigen::Vector3f::Zero();
  Eigen::Vector3f cached = Eigen::Vector3f::Zero();
  std::vector<float> vis;  // per light (sized once per task, not per pixel)
  int pixel = -1;          // corner of largest weight (material, source_pixel)
};

// Accumulates `weight` x reference pixel `pixel`'s data into `out`.
inline void Accumulate(const SourceView& sv, int pixel, float weight, size_t num_lights,
                       Sample& out) {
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

inline void ClearSample(Sample& s, size_t num_lights) {
  s.normal.setZero();
  s.albedo.setZero();
  s.cached.setZero();
  s.vis.assign(num_lights, 0.0f);  // no reallocation after the first pixel
  s.pixel = -1;
}

// Bilinear sample of source `sv` at world point X seen at depth z_j in it (see the header:
// corners that agree with X's depth within kRayCastLooseDepth and share the anchor's component;
// the interpolated disparity must agree within kRayCastDepthTolerance). False: sv does not see X.
bool Reproject(const SourceView& sv, const Eigen::Vector3d& X, size_t num_lights, Sample& out,
               double& z_out) {
  const Eigen::Vector3d p = sv.Pinv * (X - sv.C);
  const double z = p.z();
  if (!(z > 0)) return false;  // behind (or at) the reference centre
  const double x = p.x() / z, y = p.y() / z;
  if (!(x > -0.5 && x < sv.w - 0.5 && y > -0.5 && y < sv.h - 0.5)) return false;  // also NaN
  const int u0 = static_cast<int>(std::floor(x)), v0 = static_cast<int>(std::floor(y));
  const double fx = x - u0, fy = y - v0;
  int idx[4];
  double wt[4];
  bool ok[4];
  int anchor = -1;
  for (int c = 0; c < 4; ++c) {
    const int u = u0 + (c & 1), v = v0 + (c >> 1);
    wt[c] = ((c & 1) ? fx : 1.0 - fx) * ((c >> 1) ? fy : 1.0 - fy);
    ok[c] = false;
    idx[c] = -1;
    if (u < 0 || v < 0 || u >= sv.w || v >= sv.h) continue;
    idx[c] = v * sv.w + u;
    const double d = sv.disparity[idx[c]];
    ok[c] = d > 0 && std::abs(d * z - 1.0) <= kRayCastLooseDepth;
    if (ok[c] && (anchor < 0 || wt[c] > wt[anchor])) anchor = c;
  }
  if (anchor < 0) return false;
  double wsum = 0, dsum = 0;
  for (int c = 0; c < 4; ++c) {
    if (ok[c] && sv.labels != nullptr && sv.labels[idx[c]] != sv.labels[idx[anchor]]) {
      ok[c] = false;
    }
    if (!ok[c]) continue;
    wsum += wt[c];
    dsum += wt[c] * sv.disparity[idx[c]];
  }
  if (!(wsum > 1e-9)) {  // X exactly on an excluded corner's centre: the anchor alone
    for (int c = 0; c < 4; ++c) ok[c] = c == anchor;
    wt[anchor] = wsum = 1.0;
    dsum = sv.disparity[idx[anchor]];
  }
  const double d_interp = dsum / wsum;
  if (!(std::abs(d_interp * z - 1.0) <= kRayCastDepthTolerance)) return false;
  ClearSample(out, num_lights);
  for (int c = 0; c < 4; ++c) {
    if (ok[c]) Accumulate(sv, idx[c], static_cast<float>(wt[c] / wsum), num_lights, out);
  }
  out.pixel = idx[anchor];
  z_out = z;
  return true;
}

// Pixels (u, v) and its right (right = true) or lower neighbour lie on one surface: the
// segmentation's connectivity, else a relative disparity step <= kFallbackConnectStep (as the
// forward warp's quads). The neighbour must be inside the image.
bool ConnectedTo(const SourceView& sv, int u, int v, bool right) {
  const int idx = v * sv.w + u;
  if (sv.connect_right != nullptr) return (right ? sv.connect_right : sv.connect_down)[idx] != 0;
  const float a = sv.disparity[idx], b = sv.disparity[right ? idx + 1 : idx + sv.w];
  if (!(a > 0.0f) || !(b > 0.0f)) return false;
  return std::abs(a - b) <= kFallbackConnectStep * std::max(a, b);
}

// A foreground pixel with a 4-neighbour outside the image, in the background, or not connected:
// its mesh ends at its centre.
bool IsBorderPixel(const SourceView& sv, int u, int v) {
  if (!(sv.disparity[v * sv.w + u] > 0)) return false;
  if (u == 0 || v == 0 || u + 1 == sv.w || v + 1 == sv.h) return true;
  return !ConnectedTo(sv, u - 1, v, true) || !ConnectedTo(sv, u, v, true) ||
         !ConnectedTo(sv, u, v - 1, false) || !ConnectedTo(sv, u, v, false);
}

// The ray eye + t ray met with the tangent plane of pixel `pixel` of source sj (its normal, else
// facing the reference): false for a background pixel, an edge-on plane or t <= 0. Xb = the
// pixel's surface point, nb = the plane's normal (not unit).
bool MeetTangentPlane(const SourceView& sj, int pixel, const Eigen::Vector3d& eye,
                      const Eigen::Vector3d& ray, Eigen::Vector3d& Xb, Eigen::Vector3d& nb,
                      double& t) {
  const int uj = pixel % sj.w, vj = pixel / sj.w;
  const double dj = sj.disparity[pixel];
  if (!(dj > 0)) return false;
  Xb = sj.C + sj.P * Eigen::Vector3d(uj, vj, 1.0) / dj;
  nb = sj.C - Xb;
  if (sj.normals != nullptr) {
    const cv::Vec3f& n = sj.normals[pixel];
    const Eigen::Vector3d n3(n[0], n[1], n[2]);
    if (n3.allFinite() && n3.norm() > 1e-6) nb = n3;
  }
  const double den = nb.dot(ray);
  if (!(std::abs(den) > 1e-12 * nb.norm() * ray.norm())) return false;  // edge-on plane
  t = nb.dot(Xb - eye) / den;
  return t > 0 && std::isfinite(t);
}

// The square splat of border pixel `pixel` of source sj (half size `half` reference pixels, in
// the pixel's tangent plane: its normal, else facing the reference) is met by the desired ray
// eye + t ray (camera-z 1: t = desired depth) at a point that sj sees within the square.
bool BorderSquareHit(const SourceView& sj, int pixel, const Eigen::Vector3d& eye,
                     const Eigen::Vector3d& ray, double half, double& t_out) {
  const int uj = pixel % sj.w, vj = pixel / sj.w;
  Eigen::Vector3d Xb, nb;
  double t = 0;
  if (!MeetTangentPlane(sj, pixel, eye, ray, Xb, nb, t)) return false;
  const Eigen::Vector3d q = sj.Pinv * (eye + t * ray - sj.C);
  if (!(q.z() > 0)) return false;
  const double du = q.x() / q.z() - uj, dv = q.y() / q.z() - vj;
  if (!(std::abs(du) <= half + 1e-3 && std::abs(dv) <= half + 1e-3)) return false;
  t_out = t;
  return true;
}

// Silhouette test of a border splat (header: "Silhouettes"). Y = the desired pixel centre's ray
// `ray` from `eye` met with the tangent plane of border pixel `pixel` of source `sj`. Every source
// k votes with the 3 x 3 pixels nearest to Y's projection: a pixel whose surface lies on the
// plane where its ray crosses it (within kRayCastLooseDepth) is a foreground sample P; one that
// is background, or whose surface lies beyond the crossing B, says B is free space; one in front
// says nothing. True when the nearest foreground sample is within kRayCastOutlineBias times the
// distance of the nearest free-space crossing (3D distances): the outline is put between what
// any reference saw filled and what any reference saw empty, at alpha / (1 + alpha) of the gap
// (alpha = 1: midway; smaller: nearer the samples, because a limb curves away from the tangent
// plane the extension assumes).
bool SilhouetteSplatHolds(std::span<const SourceView> views, const SourceView& sj, int pixel,
                          const Eigen::Vector3d& eye, const Eigen::Vector3d& ray) {
  Eigen::Vector3d Xb, nb;
  double t = 0;
  if (!MeetTangentPlane(sj, pixel, eye, ray, Xb, nb, t)) return false;
  const Eigen::Vector3d Y = eye + t * ray;
  double d_fg = (Y - Xb).norm(), d_bg = std::numeric_limits<double>::infinity();
  for (const SourceView& sk : views) {
    const Eigen::Vector3d p = sk.Pinv * (Y - sk.C);
    if (!(p.z() > 0)) continue;
    const double x = p.x() / p.z(), y = p.y() / p.z();
    if (!(std::abs(x) < 1e9 && std::abs(y) < 1e9)) continue;  // also NaN
    const int cu = static_cast<int>(std::lround(x)), cv = static_cast<int>(std::lround(y));
    const double plane_k = nb.dot(Xb - sk.C);
    for (int dv = -1; dv <= 1; ++dv) {
      for (int du = -1; du <= 1; ++du) {
        const int u = cu + du, v = cv + dv;
        if (u < 0 || v < 0 || u >= sk.w || v >= sk.h) continue;  // outside: no evidence
        const Eigen::Vector3d dir = sk.P * Eigen::Vector3d(u, v, 1.0);
        const double dd = nb.dot(dir);
        if (!(std::abs(dd) > 1e-12 * nb.norm() * dir.norm())) continue;
        const double s = plane_k / dd;  // depth (camera z) where pixel (u, v)'s ray meets the plane
        if (!(s > 0)) continue;
        const double d = sk.disparity[v * sk.w + u];
        if (d > 0 && std::abs(d * s - 1.0) <= kRayCastLooseDepth) {
          d_fg = std::min(d_fg, (sk.C + dir / d - Y).norm());  // a sample of this surface
        } else if (!(d > 0) || d * s < 1.0 - kRayCastLooseDepth) {
          d_bg = std::min(d_bg, (sk.C + s * dir - Y).norm());  // the ray passes the plane freely
        }
      }
    }
  }
  return d_fg <= kRayCastOutlineBias * d_bg;
}

// Sampling quality of source sv at X with unit normal n: reference pixels per unit length on the
// surface in its most stretched direction, f cos(theta) / r (theta between n and the ray to the
// reference centre, r the range). 0 when the reference sees the surface edge-on or from behind.
inline double Quality(const SourceView& sv, const Eigen::Vector3d& X, const Eigen::Vector3d& n) {
  const Eigen::Vector3d b = sv.C - X;
  const double r2 = b.squaredNorm();
  if (!(r2 > 0)) return 0.0;  // reference centre on the surface
  return std::max(0.0, sv.f * n.dot(b) / r2);
}

// Blend weight from quality: quality^kRayCastQualityExponent, normalised by the best quality.
inline double QualityWeight(double q, double q_best) {
  if (!(q_best > 0)) return 1.0;
  const double r = q / q_best;
  if constexpr (kRayCastQualityExponent == 2.0) return r * r;  // the default: no pow per pixel
  return std::pow(r, kRayCastQualityExponent);
}

Eigen::Vector3f Finite(Eigen::Vector3f c) {
  if (!c.allFinite()) c.setZero();
  return c;
}

}  // namespace

StatusOr<Frame> RenderRayCast(const Camera& desired, const SceneBvh& bvh,
                              std::span<const ViewSource> sources, std::span<const Light> lights,
                              const MaterialTable& materials, const RenderOptions& options) {
  return RenderRayCast(desired, bvh, sources, lights, materials, options, nullptr);
}

StatusOr<Frame> RenderRayCast(const Camera& desired, const SceneBvh& bvh,
                              std::span<const ViewSource> sources, std::span<const Light> lights,
                              const MaterialTable& materials, const RenderOptions& options,
                              ViewWorkspace* workspace) {
  const auto t0 = Clock::now();
  if (desired.width() <= 0 || desired.height() <= 0) {
    return absl::InvalidArgumentError("desired camera has no size");
  }
  if (bvh.num_meshes() != sources.size()) {
    return absl::InvalidArgumentError(absl::StrCat("ray cast: the BVH holds ", bvh.num_meshes(),
                                                   " meshes for ", sources.size(), " sources"));
  }
  for (size_t i = 0; i < sources.size(); ++i) {
    RELIGHT_RETURN_IF_ERROR(ValidateViewSource(sources[i], i, lights.size()));
    if (sources[i].mesh == nullptr) {
      return absl::InvalidArgumentError(
          absl::StrCat("view source ", i, ": ray cast needs its full-resolution mesh"));
    }
  }
  // The ray cast needs no ViewWorkspace buffers (its silhouette fallback copies two planes of
  // the frame when any ray missed).
  (void)workspace;
  const int dw = desired.width(), dh = desired.height();
  const size_t n_src = sources.size();
  const size_t n_lights = lights.size();
  Frame frame = MakeEmptyFrame(desired, options);

  std::vector<SourceView> views(n_src);
  for (size_t i = 0; i < n_src; ++i) {
    const ViewSource& s = sources[i];
    SourceView& sv = views[i];
    sv.s = &s;
    sv.w = s.ref->width();
    sv.h = s.ref->height();
    sv.Pinv = s.ref->camera.P_inverse();
    sv.P = s.ref->camera.P();
    sv.C = s.ref->camera.center();
    sv.f = std::max(1e-9, s.ref->camera.focal_pixels());
    sv.disparity = s.ref->disparity.ptr<float>(0);
    // Labels only when they match the reference (a segmentation without labels: depth test only).
    sv.labels = s.segmentation != nullptr && s.segmentation->labels.rows == sv.h &&
                        s.segmentation->labels.cols == sv.w
                    ? s.segmentation->labels.ptr<int>(0)
                    : nullptr;
    if (sv.labels != nullptr && s.segmentation->connect_right.rows == sv.h &&
        s.segmentation->connect_right.cols == sv.w && s.segmentation->connect_down.rows == sv.h &&
        s.segmentation->connect_down.cols == sv.w) {
      sv.connect_right = s.segmentation->connect_right.ptr<uchar>(0);
      sv.connect_down = s.segmentation->connect_down.ptr<uchar>(0);
    }
    const cv::Mat3f& normals = s.normals != nullptr ? *s.normals : s.ref->normals;
    sv.normals = normals.empty() ? nullptr : normals.ptr<cv::Vec3f>(0);
    sv.albedo = s.ref->shading_albedo().ptr<cv::Vec3f>(0);
    const bool use_cache =
        options.use_shading_cache && s.view_independent != nullptr && !s.view_independent->empty();
    sv.cache = use_cache ? s.view_independent->ptr<cv::Vec3f>(0) : nullptr;
    for (size_t l = 0; l < n_lights; ++l) {
      const cv::Mat1f* v = l < s.visibility.size() ? s.visibility[l] : nullptr;
      sv.vis.push_back(v != nullptr && !v->empty() ? v->ptr<float>(0) : nullptr);
    }
  }

  const Eigen::Vector3d eye = desired.center();
  const Eigen::Vector3f org = (eye - bvh.origin()).cast<float>();
  const bool specular = materials.any_specular();
  {
    bool all_have_cache = true;
    for (const SourceView& sv : views) all_have_cache &= sv.cache != nullptr;
    for (SourceView& sv : views) sv.cached_only = all_have_cache && !specular;
  }
  std::atomic<int64_t> specular_pixels{0};
  std::atomic<int64_t> trace_us{0};
  std::atomic<int64_t> missed{0};
  const int tile_rows = (dh + kTile - 1) / kTile;
  const int tiles_x = (dw + kTile - 1) / kTile;
  // Tiles whose rays cannot meet the BVH's bounding box are not traced (their pixels are
  // misses, as tracing them would give): the box's corners projected into the desired image, a
  // rectangle grown by kCullPadPixels (float rays and bounds); no culling when a corner is not
  // in front of the desired camera.
  int tile_u0 = 0, tile_u1 = tiles_x - 1, tile_v0 = 0, tile_v1 = tile_rows - 1;
  {
    RTCBounds b;
    rtcGetSceneBounds(bvh.embree_scene(), &b);
    const double lo[3] = {b.lower_x, b.lower_y, b.lower_z},
                 hi[3] = {b.upper_x, b.upper_y, b.upper_z};
    double u_min = kInfD, u_max = -kInfD, v_min = kInfD, v_max = -kInfD;
    bool cull = lo[0] <= hi[0] && lo[1] <= hi[1] && lo[2] <= hi[2];  // empty scene: no culling
    for (int c = 0; c < 8 && cull; ++c) {
      const Eigen::Vector3d corner =
          bvh.origin() + Eigen::Vector3d((c & 1) ? hi[0] : lo[0], (c & 2) ? hi[1] : lo[1],
                                         (c & 4) ? hi[2] : lo[2]);
      const Eigen::Vector3d p = desired.P_inverse() * (corner - eye);
      if (!(p.z() > 1e-9 * (corner - eye).norm())) {
        cull = false;  // at or behind the desired centre's plane
        break;
      }
      u_min = std::min(u_min, p.x() / p.z());
      u_max = std::max(u_max, p.x() / p.z());
      v_min = std::min(v_min, p.y() / p.z());
      v_max = std::max(v_max, p.y() / p.z());
    }
    if (cull && std::isfinite(u_min + u_max + v_min + v_max)) {
      auto tile_of = [](double x, int n_tiles) {
        return static_cast<int>(
            std::clamp(std::floor(x / kTile), -1.0, static_cast<double>(n_tiles)));
      };
      tile_u0 = std::max(0, tile_of(u_min - kCullPadPixels, tiles_x));
      tile_u1 = std::min(tiles_x - 1, tile_of(u_max + kCullPadPixels, tiles_x));
      tile_v0 = std::max(0, tile_of(v_min - kCullPadPixels, tile_rows));
      tile_v1 = std::min(tile_rows - 1, tile_of(v_max + kCullPadPixels, tile_rows));
    }
  }

  // Shades one desired pixel from blended samples; returns the colour.
  auto shade = [&](const Sample& blended, const Eigen::Vector3d& X, const Material& m,
                   bool use_cache, int64_t& spec_count) {
    SurfacePoint p;
    p.position = X;
    p.albedo = blended.albedo;
    const float n_len = blended.normal.norm();
    p.normal = n_len > 1e-6f ? Eigen::Vector3f(blended.normal / n_len)
                             : Eigen::Vector3f::Zero();  // opposite / absent: ambient only
    const std::span<const float> vis(blended.vis.data(), n_lights);
    Eigen::Vector3f colour = use_cache ? blended.cached : ShadeViewIndependent(p, m, lights, vis);
    if (specular && m.has_specular()) {
      colour += ShadeSpecular(p, m, eye, lights, vis);
      ++spec_count;
    }
    return Finite(colour);
  };

  auto usable = [&](const RayHit& hit) {
    return hit.hit && hit.t > 0 && std::isfinite(hit.t) && hit.mesh_id < n_src &&
           hit.triangle_id < sources[hit.mesh_id].mesh->triangles.size();
  };
  struct Pending {
    int pixel;
    RayHit first, last;
  };
  // Per-task scratch (allocated once per task, reused for every pixel).
  struct Scratch {
    Sample blended;
    std::vector<Sample> samples;  // per source: its reprojected sample
    std::vector<double> quality, weight;
    std::vector<uint8_t> seen;
    std::vector<int8_t> sides;  // per source: side() of its sample
  };
  tbb::enumerable_thread_specific<Scratch> scratch([&] {
    Scratch sc;
    sc.quality.resize(n_src);
    sc.weight.resize(n_src);
    sc.samples.resize(n_src);
    sc.seen.resize(n_src);
    sc.sides.resize(n_src);
    return sc;
  });
  // Shades desired pixel (u, v) from a usable hit; false (nothing written) when may_skip and the
  // hit is an unconfirmed edge-on triangle.
  auto resolve = [&](Scratch& sc, const RayHit& hit, int u, int v, bool may_skip,
                     int64_t& spec_count) {
    Sample& blended = sc.blended;
    std::vector<double>& quality = sc.quality;
    std::vector<double>& weight = sc.weight;
    std::vector<uint8_t>& seen = sc.seen;
    const size_t i = hit.mesh_id;
    const SourceView& si = views[i];
    const Triangle& tri = si.s->mesh->triangles[hit.triangle_id];
    const float b[3] = {std::max(0.0f, 1.0f - hit.u - hit.v), hit.u, hit.v};
    int best_corner = 0;
    if (b[1] > b[best_corner]) best_corner = 1;
    if (b[2] > b[best_corner]) best_corner = 2;
    const Eigen::Vector3d X = eye + static_cast<double>(hit.t) * desired.Ray(u, v);
    // How frontally source i saw its own triangle: |cos| between the geometric normal and
    // the ray to C_i (1: frontal, 0: edge-on).
    const Eigen::Vector3d ng = hit.geometric_normal.cast<double>();
    const Eigen::Vector3d to_ci = si.C - X;
    const double ng_den = ng.norm() * to_ci.norm();
    const double cos_own = ng_den > 0 ? std::abs(ng.dot(to_ci)) / ng_den : 0.0;
    // Candidates: every source that sees X, the hit source included, all sampled alike
    // (bilinear reprojection), so that the frame does not depend on which of several coincident
    // sheets the closest hit picked (that choice flips with float rounding, e.g. when the scene
    // is scaled). The hit source always sees X: barycentric on its triangle where the
    // reprojection rejects X (corners excluded at a depth step the triangle spans).
    const bool blend = n_src > 1 && kRayCastQualityExponent > 0;
    std::vector<Sample>& samples = sc.samples;
    // Sources clearly behind the hit triangle's plane (as seen from the eye) can only see the
    // other side of a sheet or another surface: not reprojected (a knife edge only where their
    // weight would be ~0 anyway, |cos| <= kRayCastBehindCos).
    const double ng_eye = ng.dot(eye - X);
    const double ng_len = ng.norm();
    for (size_t j = 0; j < n_src; ++j) {
      double zj = 0;
      bool try_j = j == i || blend;
      if (try_j && j != i) {
        const Eigen::Vector3d to_cj = views[j].C - X;
        const double den = ng_len * to_cj.norm();
        const double cos_j = den > 0 ? (ng_eye < 0 ? -1.0 : 1.0) * ng.dot(to_cj) / den : 1.0;
        try_j = !(cos_j < -kRayCastBehindCos);
      }
      seen[j] = try_j && Reproject(views[j], X, n_lights, samples[j], zj);
    }
    if (!seen[i]) {
      Sample& own = samples[i];
      ClearSample(own, n_lights);
      for (int c = 0; c < 3; ++c) Accumulate(si, static_cast<int>(tri.v[c]), b[c], n_lights, own);
      own.pixel = static_cast<int>(tri.v[best_corner]);
      seen[i] = true;
    }
    // A sheet seen from both sides (an open surface: the truth's normal faces each viewer) has
    // opposite normals in references on opposite sides; their data (normal, visibility, cache)
    // describe the other side. When any candidate faces the desired eye, candidates facing away
    // are left out; otherwise all are kept.
    const Eigen::Vector3d to_eye = eye - X;
    auto side = [&](const Sample& s) {  // +1 faces the desired eye, -1 faces away, 0 unknown
      const double d = s.normal.cast<double>().dot(to_eye);
      return d > 0 ? 1 : (d < 0 ? -1 : 0);
    };
    std::vector<int8_t>& sides = sc.sides;
    int n_front = 0;
    for (size_t j = 0; j < n_src; ++j) {
      sides[j] = seen[j] ? static_cast<int8_t>(side(samples[j])) : int8_t{0};
      n_front += sides[j] > 0 ? 1 : 0;
    }
    // Surface normal for the quality weights: the plain mean of the candidates' normals (not the
    // hit source's, for the reason above), else the hit triangle's geometric normal; facing the
    // desired eye.
    Eigen::Vector3d n_ref = Eigen::Vector3d::Zero();
    for (size_t j = 0; j < n_src; ++j) {
      if (seen[j] && n_front > 0 && sides[j] < 0) seen[j] = false;
      if (seen[j]) n_ref += samples[j].normal.cast<double>();
    }
    if (!(n_ref.norm() > 1e-6)) n_ref = hit.geometric_normal.cast<double>();
    const double n_len = n_ref.norm();
    if (n_len > 0) n_ref /= n_len;
    if (n_ref.dot(to_eye) < 0) n_ref = -n_ref;
    // Quality per source (q_best over all sources, seen or not); weights below
    // kRayCastMinWeight are left out, unless no candidate is above it (a point seen only
    // edge-on: then every candidate counts equally).
    double q_best = 0;
    for (size_t j = 0; j < n_src; ++j) {
      quality[j] = Quality(views[j], X, n_ref);
      q_best = std::max(q_best, quality[j]);
    }
    bool any_weight = false;
    for (size_t j = 0; j < n_src; ++j) {
      weight[j] = blend ? QualityWeight(quality[j], q_best) : 1.0;
      any_weight |= seen[j] && weight[j] > kRayCastMinWeight;
    }
    int best = static_cast<int>(i);
    double best_w = -1;
    double w_sum = 0;
    ClearSample(blended, n_lights);
    for (size_t j = 0; j < n_src; ++j) {
      if (!seen[j]) continue;
      const double w = any_weight ? weight[j] : 1.0;
      if (!(w > kRayCastMinWeight)) {
        seen[j] = false;  // negligible next to the best source
        continue;
      }
      const Sample& sj = samples[j];
      blended.normal += static_cast<float>(w) * sj.normal;
      blended.albedo += static_cast<float>(w) * sj.albedo;
      blended.cached += static_cast<float>(w) * sj.cached;
      for (size_t l = 0; l < n_lights; ++l) blended.vis[l] += static_cast<float>(w) * sj.vis[l];
      w_sum += w;
      if (w > best_w) {
        best_w = w;
        best = static_cast<int>(j);
        blended.pixel = sj.pixel;
      }
    }
    // An edge-on triangle that no other source confirms is most likely a skirt across a
    // depth step that the segmentation kept (a steep slope next to a jump looks alike): look
    // behind it first (the caller retraces from just past it).
    if (may_skip && cos_own < kRayCastGrazingCos) {
      bool confirmed = false;
      for (size_t j = 0; j < n_src; ++j) confirmed |= j != i && seen[j];
      if (!confirmed) return false;
    }
    const float inv = static_cast<float>(1.0 / w_sum);  // w_sum > 0: the hit source is seen
    blended.normal *= inv;
    blended.albedo *= inv;
    blended.cached *= inv;
    for (size_t l = 0; l < n_lights; ++l) blended.vis[l] *= inv;
    // The back side of an open sheet that no reference saw from the eye's side (every
    // candidate's normal faces away, the blend's by more than kRayCastBackSideCos; header "back
    // sides"): the references' shading (cache, visibility) describes the other side. Shaded
    // afresh with the normal flipped to face the eye, visibility 1 (unknown), albedo and material
    // of the best source's anchor pixel.
    const double back_den = blended.normal.cast<double>().norm() * to_eye.norm();
    const bool back_side =
        n_front == 0 && back_den > 0 &&
        blended.normal.cast<double>().dot(to_eye) < -kRayCastBackSideCos * back_den;
    if (back_side) {
      blended.normal = -blended.normal;
      std::fill(blended.vis.begin(), blended.vis.end(), 1.0f);
      if (views[best].cached_only) {
        const cv::Vec3f& a = views[best].albedo[blended.pixel];
        blended.albedo = Eigen::Vector3f(a[0], a[1], a[2]);
      }
    }
    // The material is read only for shading from the blended data or for specular.
    const Material& m = views[best].cached_only && !back_side
                            ? materials.default_material
                            : SourceMaterial(*views[best].s, materials, blended.pixel);
    const bool all_cached = [&] {
      if (back_side) return false;
      for (size_t j = 0; j < n_src; ++j) {
        if (seen[j] && views[j].cache == nullptr) return false;
      }
      return true;
    }();
    const Eigen::Vector3f colour = shade(blended, X, m, all_cached, spec_count);
    frame.rgb(v, u) = cv::Vec3f(colour.x(), colour.y(), colour.z());
    frame.valid(v, u) = 255;
    frame.depth(v, u) = hit.t;
    frame.source_reference(v, u) = best;
    frame.source_pixel(v, u) = blended.pixel;
    return true;
  };

  tbb::parallel_for(
      tbb::blocked_range<int>(0, tile_rows, 1), [&](const tbb::blocked_range<int>& range) {
        thread_local std::vector<ShadowRay> rays;
        thread_local std::vector<RayHit> hits;
        // Desired pixel of each ray: (u, v) kept apart, so that the per-ray loops below divide
        // nothing (two integer divisions per pixel were a measurable part of the tile loop).
        thread_local std::vector<int> pixel_u, pixel_v;
        rays.resize(static_cast<size_t>(tiles_x) * kTile * kTile);
        hits.resize(rays.size());
        pixel_u.resize(rays.size());
        pixel_v.resize(rays.size());
        thread_local std::vector<Pending> pending;
        thread_local std::vector<int> missed_px;
        thread_local std::vector<uint8_t> band_hit;  // per column: a usable hit in the tile row
        pending.clear();
        missed_px.clear();
        Scratch& sc = scratch.local();  // once per task, not per pixel
        int64_t spec_count = 0, miss_count = 0;
        for (int tr = range.begin(); tr < range.end(); ++tr) {
          // Rays in tile order: 16 consecutive rays form one 4 x 4 packet.
          size_t n = 0;
          for (int tx = 0; tx < tiles_x; ++tx) {
            for (int j = 0; j < kTile * kTile; ++j) {
              const int u = tx * kTile + j % kTile, v = tr * kTile + j / kTile;
              if (u >= dw || v >= dh) continue;
              if (tr < tile_v0 || tr > tile_v1 || tx < tile_u0 || tx > tile_u1) {
                ++miss_count;  // culled: cannot meet the bounding box
                continue;
              }
              const Eigen::Vector3d d = desired.Ray(u, v);
              rays[n] = ShadowRay{
                  {org.x(), org.y(), org.z()},
                  0.0f,
                  {static_cast<float>(d.x()), static_cast<float>(d.y()), static_cast<float>(d.z())},
                  kInf};
              pixel_u[n] = u;
              pixel_v[n] = v;
              ++n;
            }
          }
          pending.clear();
          const auto tt = Clock::now();
          bvh.Intersect(std::span<const ShadowRay>(rays.data(), n),
                        std::span<RayHit>(hits.data(), n));
          trace_us += static_cast<int64_t>(MsSince(tt) * 1000.0);
          // Columns of this tile row with any usable hit (for the retrace of misses below).
          band_hit.assign(static_cast<size_t>(dw), 0);
          for (size_t k = 0; k < n; ++k) {
            if (usable(hits[k])) band_hit[pixel_u[k]] = 1;
          }
          for (size_t k = 0; k < n; ++k) {
            const RayHit& hit = hits[k];
            const int u = pixel_u[k], v = pixel_v[k];
            if (!usable(hit)) {
              // (a bad id cannot happen for a matching BVH)
              bool near_hit = false;
              for (int du = -kRayCastMissReach; du <= kRayCastMissReach && !near_hit; ++du) {
                near_hit = u + du >= 0 && u + du < dw && band_hit[u + du];
              }
              if (near_hit) {
                missed_px.push_back(v * dw + u);
              } else {
                ++miss_count;
              }
              continue;
            }
            if (!resolve(sc, hit, u, v, true, spec_count))
              pending.push_back({v * dw + u, hit, hit});
          }
          // A ray exactly through a mesh vertex can slip between its triangles (float edge
          // tests): missed rays within kRayCastMissReach columns of a hit of the same tile row
          // (a vertex slip is surrounded by hits; far from every hit lies background) are
          // retraced once kRayCastMissJitter pixels off the centre.
          if (!missed_px.empty()) {
            const size_t m = missed_px.size();
            for (size_t k = 0; k < m; ++k) {
              const int u = missed_px[k] % dw, v = missed_px[k] / dw;
              const Eigen::Vector3d d = desired.Ray(u + kRayCastMissJitter, v + kRayCastMissJitter);
              rays[k] = ShadowRay{
                  {org.x(), org.y(), org.z()},
                  0.0f,
                  {static_cast<float>(d.x()), static_cast<float>(d.y()), static_cast<float>(d.z())},
                  kInf};
            }
            bvh.Intersect(std::span<const ShadowRay>(rays.data(), m),
                          std::span<RayHit>(hits.data(), m));
            for (size_t k = 0; k < m; ++k) {
              const int u = missed_px[k] % dw, v = missed_px[k] / dw;
              if (usable(hits[k])) {
                resolve(sc, hits[k], u, v, false, spec_count);
              } else {
                ++miss_count;
              }
            }
            missed_px.clear();
          }
          // Retrace skipped skirt hits from just behind them; a ray that then misses keeps its
          // first hit. The last round skips nothing.
          for (int round = 1; round <= kRayCastMaxRetraces && !pending.empty(); ++round) {
            const size_t m = pending.size();
            for (size_t k = 0; k < m; ++k) {
              const int u = pending[k].pixel % dw, v = pending[k].pixel / dw;
              const Eigen::Vector3d d = desired.Ray(u, v);
              rays[k] = ShadowRay{
                  {org.x(), org.y(), org.z()},
                  pending[k].last.t * (1.0f + kRayCastRetraceStep),
                  {static_cast<float>(d.x()), static_cast<float>(d.y()), static_cast<float>(d.z())},
                  kInf};
            }
            bvh.Intersect(std::span<const ShadowRay>(rays.data(), m),
                          std::span<RayHit>(hits.data(), m));
            size_t kept = 0;
            for (size_t k = 0; k < m; ++k) {
              const int u = pending[k].pixel % dw, v = pending[k].pixel / dw;
              if (!usable(hits[k])) {
                resolve(sc, pending[k].first, u, v, false, spec_count);
              } else if (!resolve(sc, hits[k], u, v, round < kRayCastMaxRetraces, spec_count)) {
                pending[kept] = pending[k];
                pending[kept++].last = hits[k];
              }
            }
            pending.resize(kept);
          }
        }
        specular_pixels += spec_count;
        missed += miss_count;
      });

  // Silhouette fallback (header): a missed pixel within kRayCastSilhouetteReach pixels of a hit
  // takes the nearest border-pixel square splat that the references' samples confirm.
  if (missed.load() > 0) {
    constexpr int reach = kRayCastSilhouetteReach;
    const cv::Mat kernel = cv::Mat::ones(2 * reach + 1, 2 * reach + 1, CV_8U);
    // The ray-cast hits as they were before the fallback (the fallback reads its seeds there, so
    // that pixels it fills never seed others: no dependence on the order of rows or threads).
    // Local to the call (not thread_local: a TBB thread waiting in the parallel_for below may
    // start another frame).
    cv::Mat1b valid0 = frame.valid.clone(), near_hit;
    cv::Mat1f depth0 = frame.depth.clone();
    cv::dilate(valid0, near_hit, kernel);
    tbb::parallel_for(tbb::blocked_range<int>(0, dh, 16), [&](const tbb::blocked_range<int>& rows) {
      Sample s;
      // Per source: the near seed's 3 x 3 block centre (INT_MIN: none).
      std::vector<std::pair<int, int>> seed_block(n_src);
      int64_t spec_count = 0;
      for (int v = rows.begin(); v < rows.end(); ++v) {
        for (int u = 0; u < dw; ++u) {
          if (valid0(v, u) || !near_hit(v, u)) continue;
          // Seed depths: the nearest and farthest hit around (a silhouette may lie on either).
          float z_lo = kInf, z_hi = 0;
          for (int dv = -reach; dv <= reach; ++dv) {
            for (int du = -reach; du <= reach; ++du) {
              const int uu = u + du, vv = v + dv;
              if (uu < 0 || vv < 0 || uu >= dw || vv >= dh || !valid0(vv, uu)) continue;
              z_lo = std::min(z_lo, depth0(vv, uu));
              z_hi = std::max(z_hi, depth0(vv, uu));
            }
          }
          if (!(z_lo <= z_hi)) continue;
          std::fill(seed_block.begin(), seed_block.end(), std::pair<int, int>(INT_MIN, INT_MIN));
          const Eigen::Vector3d ray = desired.Ray(u, v);
          int best_j = -1, best_pixel = -1;
          double best_t = std::numeric_limits<double>::infinity();
          for (int seed = 0; seed < 2; ++seed) {
            const float z0 = seed == 0 ? z_lo : z_hi;
            const Eigen::Vector3d Y0 = eye + static_cast<double>(z0) * ray;
            for (size_t j = 0; j < n_src; ++j) {
              const SourceView& sj = views[j];
              const Eigen::Vector3d p = sj.Pinv * (Y0 - sj.C);
              if (!(p.z() > 0)) continue;
              const double x = p.x() / p.z(), y = p.y() / p.z();
              if (!(x > -2 && y > -2 && x < sj.w + 1 && y < sj.h + 1)) continue;  // also NaN
              const int cu = static_cast<int>(std::lround(x)),
                        cv = static_cast<int>(std::lround(y));
              // The far seed's 3 x 3 block in this source is the near seed's (the usual case:
              // z_lo ~ z_hi): its candidates were already weighed.
              if (seed == 0) {
                seed_block[j] = {cu, cv};
              } else if (seed_block[j] == std::pair<int, int>(cu, cv)) {
                continue;
              }
              for (int dv = -1; dv <= 1; ++dv) {
                for (int du = -1; du <= 1; ++du) {
                  const int bu = cu + du, bv = cv + dv;
                  if (bu < 0 || bv < 0 || bu >= sj.w || bv >= sj.h) continue;
                  if (!IsBorderPixel(sj, bu, bv)) continue;
                  const int pixel = bv * sj.w + bu;
                  double t = 0;
                  if (!BorderSquareHit(sj, pixel, eye, ray, kRayCastSplatHalfSize, t)) continue;
                  // Nearest wins; within 1e-3 relative (coincident sheets of several
                  // references, whose order flips with rounding) the lower source, then pixel.
                  const bool tie = best_j >= 0 && std::abs(t - best_t) <= 1e-3 * best_t;
                  const bool better = tie ? (static_cast<int>(j) < best_j ||
                                             (static_cast<int>(j) == best_j && pixel < best_pixel))
                                          : t < best_t;
                  if (!better) continue;
                  if (!SilhouetteSplatHolds(views, sj, pixel, eye, ray)) continue;
                  best_t = t;
                  best_j = static_cast<int>(j);
                  best_pixel = pixel;
                }
              }
            }
          }
          if (best_j < 0) continue;
          const int j = best_j, pixel = best_pixel;
          ClearSample(s, n_lights);
          Accumulate(views[j], pixel, 1.0f, n_lights, s);
          s.pixel = pixel;
          const SurfacePoint sp = SourceSurfacePoint(sources[j], pixel);
          const Material& m = SourceMaterial(sources[j], materials, pixel);
          const Eigen::Vector3f colour =
              shade(s, sp.position, m, views[j].cache != nullptr, spec_count);
          frame.rgb(v, u) = cv::Vec3f(colour.x(), colour.y(), colour.z());
          frame.valid(v, u) = 255;
          frame.depth(v, u) = static_cast<float>(best_t);
          frame.source_reference(v, u) = j;
          frame.source_pixel(v, u) = pixel;
        }
      }
      specular_pixels += spec_count;
    });
  }
  FillHoles(frame, options);
  frame.specular_pixels = specular_pixels.load();
  frame.total_ms = MsSince(t0);
  // warp_ms: CPU time inside Embree summed over threads; shade_ms: the rest of the wall time.
  frame.warp_ms = static_cast<double>(trace_us.load()) / 1000.0;
  frame.shade_ms = std::max(0.0, frame.total_ms - frame.warp_ms);
  return frame;
}

}  // namespace relight
