#include "core/primary_sheets.h"

#include <tbb/parallel_for.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>

namespace relight {
namespace {

// Everything the cover test reads of one earlier source.
struct Cover {
  int w = 0, h = 0;
  Eigen::Matrix3d Pinv;  // K R: Pinv (X - C) = z [u, v, 1]
  Eigen::Vector3d C;
  double f = 1;  // focal length in pixels: a footprint at depth z is z / f
  const float* disparity = nullptr;
  const cv::Vec3f* normals = nullptr;
  std::vector<uint8_t> kept_full_quad;  // quad (u, v) at v * w + u: both triangles kept
};

bool Usable(const SheetSource& s) {
  if (s.ref == nullptr || s.mesh == nullptr || s.normals == nullptr) return false;
  const int w = s.ref->width(), h = s.ref->height();
  return w >= 2 && h >= 2 && s.mesh->vertices.size() == static_cast<size_t>(w) * h &&
         s.normals->rows == h && s.normals->cols == w;
}

// The quad (top-left pixel index) of a triangle of a full-resolution mesh of width w: its
// smallest vertex index m, or m - 1 when the triangle is the quad's lower-right half (m is then
// the quad's top-right corner and the triangle holds its bottom-left corner m + w - 1).
uint32_t QuadOf(const Triangle& t, int w) {
  const uint32_t m = std::min(t.v[0], std::min(t.v[1], t.v[2]));
  const uint32_t bl = m + static_cast<uint32_t>(w) - 1;
  return (t.v[0] == bl || t.v[1] == bl || t.v[2] == bl) ? m - 1 : m;
}

// Does `c` hold the surface of the triangle with world vertices X[0..2]? (Header: the rule.)
// z_j[k]: vertex k's depth in its own reference j, f_j that reference's focal length.
bool Covers(const Cover& c, const Eigen::Vector3d X[3], const double z_j[3], double f_j,
            const PrimarySheetOptions& o) {
  double x_lo = 0, x_hi = 0, y_lo = 0, y_hi = 0;
  for (int k = 0; k < 3; ++k) {
    const Eigen::Vector3d p = c.Pinv * (X[k] - c.C);
    const double z = p.z();
    if (!(z > 0)) return false;  // behind (or at) the centre of c
    if (!(z * f_j <= o.max_footprint_ratio * z_j[k] * c.f)) return false;  // c samples coarser
    const double x = p.x() / z, y = p.y() / z;
    if (!(x >= 0 && y >= 0 && x < c.w - 1 && y < c.h - 1)) return false;  // also NaN
    const int u0 = static_cast<int>(x), v0 = static_cast<int>(y);
    const double fx = x - u0, fy = y - v0;
    const size_t i00 = static_cast<size_t>(v0) * c.w + u0;
    const double d00 = c.disparity[i00], d10 = c.disparity[i00 + 1];
    const double d01 = c.disparity[i00 + c.w], d11 = c.disparity[i00 + c.w + 1];
    if (!(d00 > 0 && d10 > 0 && d01 > 0 && d11 > 0)) return false;
    const double d = (1 - fy) * ((1 - fx) * d00 + fx * d10) + fy * ((1 - fx) * d01 + fx * d11);
    // |1/d - z| <= tol z / f  <=>  |1 - d z| <= tol d z / f (d > 0); with d z = 1 within the
    // tolerance, tol / f bounds it to first order: |1 - d z| <= tol / f.
    if (!(std::abs(d * z - 1.0) <= o.depth_tolerance / c.f)) return false;
    const size_t nearest = i00 + (fx > 0.5 ? 1 : 0) + (fy > 0.5 ? static_cast<size_t>(c.w) : 0);
    const cv::Vec3f& n = c.normals[nearest];
    const Eigen::Vector3d to_c = c.C - X[k];
    const double r = to_c.norm();
    if (!(n[0] * to_c.x() + n[1] * to_c.y() + n[2] * to_c.z() >= o.min_cos * r)) return false;
    x_lo = k == 0 ? x : std::min(x_lo, x), x_hi = k == 0 ? x : std::max(x_hi, x);
    y_lo = k == 0 ? y : std::min(y_lo, y), y_hi = k == 0 ? y : std::max(y_hi, y);
  }
  const int pu0 = static_cast<int>(x_lo), pu1 = static_cast<int>(x_hi);
  const int pv0 = static_cast<int>(y_lo), pv1 = static_cast<int>(y_hi);
  if (pu1 - pu0 + 1 > o.max_projected_span || pv1 - pv0 + 1 > o.max_projected_span) return false;
  const int qu0 = pu0 - o.margin, qu1 = pu1 + o.margin;
  const int qv0 = pv0 - o.margin, qv1 = pv1 + o.margin;
  if (qu0 < 0 || qv0 < 0 || qu1 > c.w - 2 || qv1 > c.h - 2) return false;  // no margin there
  for (int v = qv0; v <= qv1; ++v)
    for (int u = qu0; u <= qu1; ++u)
      if (!c.kept_full_quad[static_cast<size_t>(v) * c.w + u]) return false;
  return true;
}

}  // namespace

PrimarySheets SelectPrimarySheets(std::span<const SheetSource> sources,
                                  const PrimarySheetOptions& options) {
  PrimarySheets out;
  out.triangles.resize(sources.size());
  out.covered_quads.resize(sources.size());
  std::vector<Cover> covers;  // the usable sources done so far, in order
  for (size_t j = 0; j < sources.size(); ++j) {
    const SheetSource& s = sources[j];
    if (s.mesh == nullptr) continue;
    const std::vector<Triangle>& tris = s.mesh->triangles;
    std::vector<uint8_t> keep(tris.size(), 1);
    const bool usable = Usable(s);
    if (usable && !covers.empty()) {
      const ComponentMesh& mesh = *s.mesh;
      const Eigen::Matrix3d Pinv_j = s.ref->camera.P_inverse();
      const Eigen::Vector3d C_j = s.ref->camera.center();
      const double f_j = s.ref->camera.focal_pixels();
      tbb::parallel_for(tbb::blocked_range<size_t>(0, tris.size(), 4096),
                        [&](const tbb::blocked_range<size_t>& r) {
                          for (size_t t = r.begin(); t < r.end(); ++t) {
                            Eigen::Vector3d X[3];
                            double z_j[3];
                            for (int k = 0; k < 3; ++k) {
                              X[k] = mesh.origin + mesh.vertices[tris[t].v[k]].cast<double>();
                              z_j[k] = (Pinv_j * (X[k] - C_j)).z();
                            }
                            for (const Cover& c : covers) {
                              if (Covers(c, X, z_j, f_j, options)) {
                                keep[t] = 0;
                                break;
                              }
                            }
                          }
                        });
    }
    std::vector<uint32_t>& kept = out.triangles[j];
    for (size_t t = 0; t < tris.size(); ++t)
      if (keep[t]) kept.push_back(static_cast<uint32_t>(t));
    out.kept += kept.size();
    out.left_out += tris.size() - kept.size();
    if (!usable) continue;
    // This source's kept surface covers later sources' triangles.
    Cover c;
    c.w = s.ref->width();
    c.h = s.ref->height();
    c.Pinv = s.ref->camera.P_inverse();
    c.C = s.ref->camera.center();
    c.f = std::max(1e-9, s.ref->camera.focal_pixels());
    c.disparity = s.ref->disparity.ptr<float>(0);
    c.normals = s.normals->ptr<cv::Vec3f>(0);
    // One pass over the triangles, per quad: triangles in the mesh and triangles kept. A full quad
    // (two triangles) with both kept covers later sources; one with neither kept is covered (a
    // one-triangle quad is neither: the forward warp's split of it need not be the mesh's, so its
    // other corner was never tested).
    const size_t n_quads = static_cast<size_t>(c.w) * c.h;
    std::vector<uint8_t> in_mesh(n_quads, 0), kept_in(n_quads, 0);
    for (size_t t = 0; t < tris.size(); ++t) {
      const uint32_t q = QuadOf(tris[t], c.w);
      if (q >= n_quads) continue;
      ++in_mesh[q];
      kept_in[q] += keep[t];
    }
    c.kept_full_quad.resize(n_quads);
    std::vector<uint8_t>& covered = out.covered_quads[j];
    covered.resize(n_quads);
    for (size_t q = 0; q < n_quads; ++q) {
      c.kept_full_quad[q] = kept_in[q] == 2 ? 1 : 0;
      covered[q] = in_mesh[q] == 2 && kept_in[q] == 0 ? 1 : 0;
    }
    covers.push_back(std::move(c));
  }
  return out;
}

}  // namespace relight
