#include "core/raycast_gather.h"

#include <algorithm>
#include <cmath>

namespace relight {
namespace {

// Bilinear sample of source `sv` at world point X seen at depth z_j in it (see the header:
// corners that agree with X's depth within kRayCastLooseDepth and share the anchor's component;
// the interpolated disparity must agree within kRayCastDepthTolerance). False: sv does not see X.
bool Reproject(const RayCastSource& sv, const Eigen::Vector3d& X, size_t num_lights,
               GatheredSample& out, double& z_out) {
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

// Sampling quality of source sv at X with unit normal n: reference pixels per unit length on the
// surface in its most stretched direction, f cos(theta) / r (theta between n and the ray to the
// reference centre, r the range). 0 when the reference sees the surface edge-on or from behind.
inline double Quality(const RayCastSource& sv, const Eigen::Vector3d& X, const Eigen::Vector3d& n) {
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

}  // namespace

std::vector<RayCastSource> MakeRayCastSources(std::span<const ViewSource> sources, size_t n_lights,
                                              bool use_shading_cache, bool specular) {
  const size_t n_src = sources.size();
  std::vector<RayCastSource> views(n_src);
  for (size_t i = 0; i < n_src; ++i) {
    const ViewSource& s = sources[i];
    RayCastSource& sv = views[i];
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
        use_shading_cache && s.view_independent != nullptr && !s.view_independent->empty();
    sv.cache = use_cache ? s.view_independent->ptr<cv::Vec3f>(0) : nullptr;
    for (size_t l = 0; l < n_lights; ++l) {
      const cv::Mat1f* v = l < s.visibility.size() ? s.visibility[l] : nullptr;
      sv.vis.push_back(v != nullptr && !v->empty() ? v->ptr<float>(0) : nullptr);
    }
  }

  {
    bool all_have_cache = true;
    for (const RayCastSource& sv : views) all_have_cache &= sv.cache != nullptr;
    for (RayCastSource& sv : views) sv.cached_only = all_have_cache && !specular;
  }
  return views;
}

GatherScratch::GatherScratch(size_t num_sources)
    : samples(num_sources),
      quality(num_sources),
      weight(num_sources),
      seen(num_sources),
      sides(num_sources) {}

bool GatherAtHit(std::span<const RayCastSource> views, const RayHit& hit,
                 const Eigen::Vector3d& eye, const Eigen::Vector3d& X, size_t n_lights,
                 bool may_skip, GatherScratch& sc, GatherResult& result) {
  const size_t n_src = views.size();
  GatheredSample& blended = sc.blended;
  std::vector<double>& quality = sc.quality;
  std::vector<double>& weight = sc.weight;
  std::vector<uint8_t>& seen = sc.seen;
  const size_t i = hit.mesh_id;
  const RayCastSource& si = views[i];
  const Triangle& tri = si.s->mesh->triangles[hit.triangle_id];
  const float b[3] = {std::max(0.0f, 1.0f - hit.u - hit.v), hit.u, hit.v};
  int best_corner = 0;
  if (b[1] > b[best_corner]) best_corner = 1;
  if (b[2] > b[best_corner]) best_corner = 2;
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
  std::vector<GatheredSample>& samples = sc.samples;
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
    GatheredSample& own = samples[i];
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
  auto side = [&](const GatheredSample& s) {  // +1 faces the desired eye, -1 faces away, 0 unknown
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
  // Whether another source confirms the hit (the skirt test below), decided on the blend's own
  // weights, before the identity view may give one source all of them.
  bool confirmed = false;
  for (size_t j = 0; j < n_src; ++j)
    confirmed |= j != i && seen[j] && (any_weight ? weight[j] : 1.0) > kRayCastMinWeight;
  for (size_t j = 0; j < n_src; ++j) {
    if (!(views[j].is_desired_camera && seen[j])) continue;
    for (size_t k = 0; k < n_src; ++k) weight[k] = k == j ? 1.0 : 0.0;  // the identity view
    any_weight = true;
    break;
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
    const GatheredSample& sj = samples[j];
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
  if (may_skip && cos_own < kRayCastGrazingCos && !confirmed) return false;
  // w_sum > 0: at least one candidate that sees the point survives the filters above (the side
  // filter, the weights, the identity rule), whether or not it is the hit source.
  const float inv = static_cast<float>(1.0 / w_sum);
  blended.normal *= inv;
  blended.albedo *= inv;
  blended.cached *= inv;
  for (size_t l = 0; l < n_lights; ++l) blended.vis[l] *= inv;
  // The back side of an open sheet that no reference saw from the eye's side (every
  // candidate's normal faces away, the blend's by more than kRayCastBackSideCos; header "back
  // sides"): the references' shading (cache, visibility) describes the other side. Shaded
  // afresh with the normal flipped to face the eye, visibility 1 (unknown), the best source's
  // material, and the blended albedo (the anchor pixel's where the cache-only blend has none).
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
  result.all_cached = [&] {
    if (back_side) return false;
    for (size_t j = 0; j < n_src; ++j) {
      if (seen[j] && views[j].cache == nullptr) return false;
    }
    return true;
  }();
  result.best_source = best;
  result.back_side = back_side;
  return true;
}

}  // namespace relight
