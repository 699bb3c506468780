#include "core/raycast_silhouette.h"

#include <climits>
#include <cmath>

namespace relight {
namespace {

// Pixels (u, v) and its right (right = true) or lower neighbour lie on one surface: the
// segmentation's connectivity, else a relative disparity step <= kFallbackConnectStep (as the
// forward warp's quads). The neighbour must be inside the image.
bool ConnectedTo(const RayCastSource& sv, int u, int v, bool right) {
  const int idx = v * sv.w + u;
  if (sv.connect_right != nullptr) return (right ? sv.connect_right : sv.connect_down)[idx] != 0;
  return FallbackConnected(sv.disparity[idx], sv.disparity[right ? idx + 1 : idx + sv.w]);
}

// A foreground pixel with a 4-neighbour outside the image, in the background, or not connected:
// its mesh ends at its centre.
bool IsBorderPixel(const RayCastSource& sv, int u, int v) {
  if (!(sv.disparity[v * sv.w + u] > 0)) return false;
  if (u == 0 || v == 0 || u + 1 == sv.w || v + 1 == sv.h) return true;
  return !ConnectedTo(sv, u - 1, v, true) || !ConnectedTo(sv, u, v, true) ||
         !ConnectedTo(sv, u, v - 1, false) || !ConnectedTo(sv, u, v, false);
}

// The ray eye + t ray met with the tangent plane of pixel `pixel` of source sj (its normal, else
// facing the reference): false for a background pixel, an edge-on plane or t <= 0. Xb = the
// pixel's surface point, nb = the plane's normal (not unit).
bool MeetTangentPlane(const RayCastSource& sj, int pixel, const Eigen::Vector3d& eye,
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
bool BorderSquareHit(const RayCastSource& sj, int pixel, const Eigen::Vector3d& eye,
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
bool SilhouetteSplatHolds(std::span<const RayCastSource> views, const RayCastSource& sj, int pixel,
                          const Eigen::Vector3d& eye, const Eigen::Vector3d& ray) {
  Eigen::Vector3d Xb, nb;
  double t = 0;
  if (!MeetTangentPlane(sj, pixel, eye, ray, Xb, nb, t)) return false;
  const Eigen::Vector3d Y = eye + t * ray;
  double d_fg = (Y - Xb).norm(), d_bg = std::numeric_limits<double>::infinity();
  for (const RayCastSource& sk : views) {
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

}  // namespace

SilhouetteSplat FindSilhouetteSplat(std::span<const RayCastSource> views,
                                    const Eigen::Vector3d& eye, const Eigen::Vector3d& ray,
                                    float z_lo, float z_hi,
                                    std::vector<std::pair<int, int>>& seed_block) {
  const size_t n_src = views.size();
  std::fill(seed_block.begin(), seed_block.end(), std::pair<int, int>(INT_MIN, INT_MIN));
  int best_j = -1, best_pixel = -1;
  double best_t = std::numeric_limits<double>::infinity();
  for (int seed = 0; seed < 2; ++seed) {
    const float z0 = seed == 0 ? z_lo : z_hi;
    const Eigen::Vector3d Y0 = eye + static_cast<double>(z0) * ray;
    for (size_t j = 0; j < n_src; ++j) {
      const RayCastSource& sj = views[j];
      const Eigen::Vector3d p = sj.Pinv * (Y0 - sj.C);
      if (!(p.z() > 0)) continue;
      const double x = p.x() / p.z(), y = p.y() / p.z();
      if (!(x > -2 && y > -2 && x < sj.w + 1 && y < sj.h + 1)) continue;  // also NaN
      const int cu = static_cast<int>(std::lround(x)), cv = static_cast<int>(std::lround(y));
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
          // references, whose order flips with rounding) the source whose camera is the
          // desired one (the identity view), else the lower source, then pixel.
          const bool tie = best_j >= 0 && std::abs(t - best_t) <= 1e-3 * best_t;
          const bool j_desired = sj.is_desired_camera;
          const bool best_desired = best_j >= 0 && views[best_j].is_desired_camera;
          const bool better = tie ? (j_desired != best_desired
                                         ? j_desired
                                         : (static_cast<int>(j) < best_j ||
                                            (static_cast<int>(j) == best_j && pixel < best_pixel)))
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
  SilhouetteSplat found;
  if (best_j >= 0) found = {best_j, best_pixel, best_t};
  return found;
}

}  // namespace relight
