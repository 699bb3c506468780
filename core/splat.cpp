#include "core/splat.h"

#include <Eigen/Core>
#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>

namespace relight {
namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();
// Warped coordinates beyond this many pixels are dropped (float keeps integers exact below 2^24).
constexpr double kMaxWarpCoordinate = 16777216.0;
// Barycentric tolerance for "inside a triangle": shared edges are covered by both neighbours.
constexpr double kInsideEps = 1e-9;

using LayerSample = ViewWorkspace::LayerSample;
using WarpedPoint = ViewWorkspace::WarpedPoint;

inline void Write(LayerSample* layer, size_t index, float z, int32_t source) {
  // Later writes win (occlusion-compatible order) unless clearly behind the stored surface.
  LayerSample& stored = layer[index];
  if (z <= stored.depth * static_cast<float>(1.0 + kBlendDepthTolerance)) stored = {z, source};
}

// Rounds half away from zero, as std::lround, for |x| < 2^24 (warped coordinates are bounded by
// kMaxWarpCoordinate): the truncation and x - trunc(x) are exact there.
inline int RoundHalfAway(double x) {
  int i = static_cast<int>(x);
  const double frac = x - i;
  if (frac >= 0.5) ++i;
  if (frac <= -0.5) --i;
  return i;
}

// Integer ceil / floor of a float; exact for |x| < 2^31 (warped coordinates are below 2^24).
inline int CeilToInt(float x) {
  const int i = static_cast<int>(x);  // truncates toward zero
  return i + (static_cast<float>(i) < x ? 1 : 0);
}
inline int FloorToInt(float x) {
  const int i = static_cast<int>(x);
  return i - (static_cast<float>(i) > x ? 1 : 0);
}

// The desired rows one splat call writes, inclusive: its band (SplatOptions::row_begin/row_end).
struct RowBand {
  int lo, hi;
};

// Rasterises one triangle of warped points into the layer's rows band.lo ..= band.hi: pixel
// centres inside (inclusive edges) take the nearest corner's source pixel and the linearly
// interpolated disparity (affine in the image for a plane). Most triangles are about half a
// desired pixel in size and cover no pixel centre or one, so the centre bounding box is found
// first, in float (the points are float: exact), and the double-precision barycentrics only run
// for the centres inside it. A centre's arithmetic does not depend on the band.
void RasteriseTriangle(const WarpedPoint& a, int32_t a_source, const WarpedPoint& b,
                       int32_t b_source, const WarpedPoint& c, int32_t c_source, int width,
                       RowBand band, LayerSample* layer) {
  const int y0 = std::max(band.lo, CeilToInt(std::min(a.y, std::min(b.y, c.y))));
  const int y1 = std::min(band.hi, FloorToInt(std::max(a.y, std::max(b.y, c.y))));
  if (y0 > y1) return;
  const int x0 = std::max(0, CeilToInt(std::min(a.x, std::min(b.x, c.x))));
  const int x1 = std::min(width - 1, FloorToInt(std::max(a.x, std::max(b.x, c.x))));
  if (x0 > x1) return;
  const double ax = a.x, ay = a.y, bx = b.x, by = b.y, cx = c.x, cy = c.y;
  const double area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
  if (!(std::abs(area) > 1e-12)) return;  // degenerate: the corners' point splats cover it
  const double inv_area = 1.0 / area;
  for (int py = y0; py <= y1; ++py) {
    for (int px = x0; px <= x1; ++px) {
      // Barycentric weights of a, b, c at the pixel centre.
      const double wb = ((px - ax) * (cy - ay) - (py - ay) * (cx - ax)) * inv_area;
      const double wc = ((bx - ax) * (py - ay) - (by - ay) * (px - ax)) * inv_area;
      const double wa = 1.0 - wb - wc;
      if (wa < -kInsideEps || wb < -kInsideEps || wc < -kInsideEps) continue;
      const double delta = wa * a.delta + wb * b.delta + wc * c.delta;
      if (!(delta > 0)) continue;  // convex combination of positive disparities; guard anyway
      // The corner nearest the pixel centre in the desired image (ties: a, then b).
      const double da = (px - ax) * (px - ax) + (py - ay) * (py - ay);
      const double db = (px - bx) * (px - bx) + (py - by) * (py - by);
      const double dc = (px - cx) * (px - cx) + (py - cy) * (py - cy);
      int32_t source = a_source;
      if (db < da && db <= dc)
        source = b_source;
      else if (dc < da && dc < db)
        source = c_source;
      Write(layer, static_cast<size_t>(py) * width + px, static_cast<float>(1.0 / delta), source);
    }
  }
}

// False when no desired pixel centre lies in the bounding box of the quad's live corners (delta >
// 0; at least three: any one corner may be dropped, its coordinates then unspecified), clipped to
// the image's columns and the band's rows, so none of its triangles covers one there.
inline bool QuadMayCoverACentre(const WarpedPoint& q00, const WarpedPoint& q10,
                                const WarpedPoint& q01, const WarpedPoint& q11, int width,
                                RowBand band) {
  // The common case first, without a loop (this runs for every quad of a frame): q10 and q01
  // are live in every quad but the one missing q10 or q01.
  const WarpedPoint& a = q10.delta > 0.0f ? q10 : q00;
  const WarpedPoint& b = q01.delta > 0.0f ? q01 : q00;
  const WarpedPoint& c = q00.delta > 0.0f ? q00 : q11;
  float x_lo = std::min(a.x, std::min(b.x, c.x));
  float x_hi = std::max(a.x, std::max(b.x, c.x));
  float y_lo = std::min(a.y, std::min(b.y, c.y));
  float y_hi = std::max(a.y, std::max(b.y, c.y));
  if (q11.delta > 0.0f) {
    x_lo = std::min(x_lo, q11.x);
    x_hi = std::max(x_hi, q11.x);
    y_lo = std::min(y_lo, q11.y);
    y_hi = std::max(y_hi, q11.y);
  }
  return std::max(band.lo, CeilToInt(y_lo)) <= std::min(band.hi, FloorToInt(y_hi)) &&
         std::max(0, CeilToInt(x_lo)) <= std::min(width - 1, FloorToInt(x_hi));
}

// Are reference pixels p and q (neighbours, q to the right of or below p) on one surface?
bool Connected(const ViewSource& s, int u, int v, bool right) {
  if (s.segmentation != nullptr) {
    return right ? s.segmentation->connect_right(v, u) != 0
                 : s.segmentation->connect_down(v, u) != 0;
  }
  const cv::Mat1f& d = s.ref->disparity;
  return FallbackConnected(d(v, u), right ? d(v, u + 1) : d(v + 1, u));
}

// Back-face culling of one source (RenderOptions::cull_back_faces, header comment): the
// reference's normals, P1, b = C2 - C1 (world) and tau^2. Inactive (normals null): nothing culled.
struct BackFaceCull {
  const cv::Mat3f* normals = nullptr;
  Eigen::Matrix3d P1;
  Eigen::Vector3d b;
  double tau2 = 0;
};

// Is the warped reference pixel (u, v) with disparity d1 > 0 a back face for the desired centre?
// With X = C1 + P1 x1 / d1 and the unit normal n: d1 (C2 - X) = d1 b - P1 x1 =: w and
// d1 (C1 - X) = -P1 x1 (d1 > 0 keeps signs). Culled when n.w < 0 and (n.w)^2 >= tau^2 |n|^2 |w|^2
// (n.(C2 - X) <= -tau |n| |C2 - X|), but only when the reference itself sees the front side
// (n.(C1 - X) > 0): a normal facing away from its own camera (an open sheet seen from behind,
// silhouette interpolation) is not trusted. Unknown (zero) or non-finite normals compare false:
// kept.
inline bool IsBackFace(const BackFaceCull& cull, const cv::Vec3f& nf, const Eigen::Vector3d& p1x,
                       double d1) {
  const Eigen::Vector3d n(nf[0], nf[1], nf[2]);
  const Eigen::Vector3d w = d1 * cull.b - p1x;
  const double nw = n.dot(w);
  if (!(nw < 0.0) || !(-n.dot(p1x) > 0.0)) return false;
  return nw * nw >= cull.tau2 * n.squaredNorm() * w.squaredNorm();
}

// The span of a warped row's points: [first, last] of the points kept (first > last: none),
// [live_first, live_last] of those not culled as back faces, and [y_lo, y_hi] the desired rows
// (as coordinates) of the kept points (y_lo > y_hi: none).
struct RowSpan {
  int first, last, live_first, live_last;
  float y_lo, y_hi;
};

// The warping equation (ARCHITECTURE.md §3) for reference pixels (u, v), u in [u0, u1], in
// double: y = delta1 a + M [u, v, 1]^T with a = P2^-1 (C1 - C2), M = P2^-1 P1; the row's part
// M [0, v, 1]^T is evaluated once. Dropped pixels get delta = 0 (header comment); culled[u] = 1
// marks kept points that are back faces (IsBackFace; cull inactive: all 0).
RowSpan WarpRow(const ViewSource& source, const Eigen::Vector3d& a, const Eigen::Matrix3d& M,
                const BackFaceCull& cull, int v, int u0, int u1, WarpedPoint* pts,
                uint8_t* culled) {
  const float* disp = source.ref->disparity.ptr<float>(v);
  const Eigen::Vector3d row = M.col(1) * v + M.col(2);
  const cv::Vec3f* nrow = cull.normals != nullptr ? cull.normals->ptr<cv::Vec3f>(v) : nullptr;
  const Eigen::Vector3d p1_row = cull.P1.col(1) * v + cull.P1.col(2);
  int first = u1 + 1, last = u0 - 1, live_first = u1 + 1, live_last = u0 - 1;
  float y_lo = kInf, y_hi = -kInf;
  for (int u = u0; u <= u1; ++u) {
    pts[u].delta = 0.0f;
    culled[u] = 0;
    const double d1 = disp[u];
    if (!(d1 > 0)) continue;  // background / points at infinity: skipped (header)
    const Eigen::Vector3d y = d1 * a + M.col(0) * u + row;
    const double y_norm = std::abs(y.x()) + std::abs(y.y()) + std::abs(y.z());
    if (!(y.z() > kMinY3 * y_norm)) continue;  // behind the desired camera or on its plane
    const double inv = 1.0 / y.z();
    const double x2 = y.x() * inv, v2 = y.y() * inv;
    if (!(std::abs(x2) < kMaxWarpCoordinate && std::abs(v2) < kMaxWarpCoordinate)) continue;
    const double delta2 = d1 * inv;  // delta2 = delta1 / y3 = 1 / z2
    if (!(delta2 > 0) || !std::isfinite(delta2)) continue;
    const float delta_f = static_cast<float>(delta2);
    if (!(delta_f > 0.0f)) continue;  // underflows float: the splat would drop it anyway
    pts[u] = {static_cast<float>(x2), static_cast<float>(v2), delta_f,
              static_cast<float>(1.0 / static_cast<double>(delta_f))};
    first = std::min(first, u);
    last = u;
    y_lo = std::min(y_lo, pts[u].y);
    y_hi = std::max(y_hi, pts[u].y);
    if (nrow != nullptr && IsBackFace(cull, nrow[u], cull.P1.col(0) * u + p1_row, d1)) {
      culled[u] = 1;
      continue;
    }
    live_first = std::min(live_first, u);
    live_last = u;
  }
  return {first, last, live_first, live_last, y_lo, y_hi};
}

// Warps one reference and splats it into its layer in occlusion-compatible order. The warp is
// evaluated row by row as the sheets reach the rows (two rows of warped points at a time, the
// anchor row and the one below it), so the points never make a round trip through memory.
// quads = false leaves out the quads: point splats only (RenderOptions::quad_splats).
// Back faces (cull active): a culled point is not splatted, and a quad whose corners are all
// culled (or dropped) is not rasterised; anchors outside the union of rows v and v + 1's live
// spans (one column to the left) have no live corner and are skipped.
// covered (null: none): per quad, non-zero where an earlier source holds the surface; that
// anchor's point splat and quad are left out (ViewSource::covered_quads).
// band: the desired rows written. An anchor row whose point and quads cannot reach them (the
// warped y of rows v and v + 1, widened by the point splat's rounding) is skipped whole; every
// write is also clipped to them, so the skip only saves work.
void SplatSource(const ViewSource& source, const Eigen::Vector3d& a, const Eigen::Matrix3d& M,
                 const BackFaceCull& cull, const uint8_t* covered,
                 std::span<const WarpSheet> sheets, int dw, RowBand band, bool quads,
                 std::vector<WarpedPoint>& rows_buffer, std::vector<uint8_t>& culled_buffer,
                 LayerSample* layer) {
  const int w = source.ref->width(), h = source.ref->height();
  const bool seg = source.segmentation != nullptr;
  rows_buffer.resize(2 * static_cast<size_t>(w));
  culled_buffer.resize(2 * static_cast<size_t>(w));
  for (const WarpSheet& sheet : sheets) {
    // Columns this sheet reads: its anchors and their right neighbours.
    const int u_lo = std::min(sheet.col_begin, sheet.col_end - sheet.col_step);
    const int u_hi = std::min(w - 1, std::max(sheet.col_begin, sheet.col_end - sheet.col_step) + 1);
    int cached[2] = {-1, -1};  // reference row held by each half of rows_buffer (v & 1)
    RowSpan span[2];           // its kept and live points' columns
    auto warped_row = [&](int v) {
      WarpedPoint* r = rows_buffer.data() + static_cast<size_t>(v & 1) * w;
      if (cached[v & 1] != v) {
        span[v & 1] = WarpRow(source, a, M, cull, v, u_lo, u_hi, r,
                              culled_buffer.data() + static_cast<size_t>(v & 1) * w);
        cached[v & 1] = v;
      }
      return r;
    };
    for (int v = sheet.row_begin; v != sheet.row_end; v += sheet.row_step) {
      const bool last_row = v + 1 >= h;
      const WarpedPoint* p0 = warped_row(v);
      const WarpedPoint* p1 = last_row ? nullptr : warped_row(v + 1);
      const uint8_t* c0 = culled_buffer.data() + static_cast<size_t>(v & 1) * w;
      const uint8_t* c1 = culled_buffer.data() + static_cast<size_t>((v + 1) & 1) * w;
      const uint8_t* right0 = seg ? source.segmentation->connect_right.ptr<uint8_t>(v) : nullptr;
      const uint8_t* right1 =
          seg && !last_row ? source.segmentation->connect_right.ptr<uint8_t>(v + 1) : nullptr;
      const uint8_t* down0 = seg ? source.segmentation->connect_down.ptr<uint8_t>(v) : nullptr;
      const int32_t row_index = v * w;
      // Nothing of this anchor row lands in the band: the point splat rounds y to within 0.5 of
      // it, the quads span the warped y of rows v and v + 1 (NaN-free: kept points are finite).
      {
        float y_lo = span[v & 1].y_lo, y_hi = span[v & 1].y_hi;
        if (!last_row && quads) {
          y_lo = std::min(y_lo, span[(v + 1) & 1].y_lo);
          y_hi = std::max(y_hi, span[(v + 1) & 1].y_hi);
        }
        if (y_hi + 1.0f < static_cast<float>(band.lo) || y_lo - 1.0f > static_cast<float>(band.hi))
          continue;
      }
      // Anchors outside the span of the row's kept points do nothing: the sheet's columns,
      // clipped to that span (in the direction of travel).
      // One column to the left as well: an anchor whose own point is missing still has the
      // triangle of its other three corners (q10 is row v's first point).
      int first = span[v & 1].first - (quads ? 1 : 0), last = span[v & 1].last;
      if (cull.normals != nullptr) {
        // An anchor needs a live corner in row v or v + 1, in its column or the next.
        int live_first = span[v & 1].live_first, live_last = span[v & 1].live_last;
        if (!last_row && quads) {
          live_first = std::min(live_first, span[(v + 1) & 1].live_first);
          live_last = std::max(live_last, span[(v + 1) & 1].live_last);
        }
        first = std::max(first, live_first - 1);
        last = std::min(last, live_last);
      }
      int u_begin = sheet.col_begin, u_end = sheet.col_end;
      if (sheet.col_step > 0) {
        u_begin = std::max(u_begin, first);
        u_end = std::min(u_end, last + 1);
        if (u_begin >= u_end) continue;
      } else {
        u_begin = std::min(u_begin, last);
        u_end = std::max(u_end, first - 1);
        if (u_begin <= u_end) continue;
      }
      for (int u = u_begin; u != u_end; u += sheet.col_step) {
        if (u < 0) continue;  // the column left of the first point, at the image's edge
        const WarpedPoint& q00 = p0[u];
        const bool live00 = q00.delta > 0.0f;
        const int32_t i00 = row_index + u;
        // Held by an earlier source: its quads splat this surface (point and quad left out).
        if (covered != nullptr && covered[i00]) continue;
        // Point splat on the nearest desired pixel. A point's depth is its own, not the depth at
        // the desired pixel centre: it fills an empty pixel or covers a clearly farther surface,
        // but yields to quads of its surface (which interpolate the exact depth).
        if (live00 && !c0[u]) {
          const int px = RoundHalfAway(q00.x), py = RoundHalfAway(q00.y);
          if (px >= 0 && px < dw && py >= band.lo && py <= band.hi) {
            LayerSample& stored = layer[static_cast<size_t>(py) * dw + px];
            if (q00.z * static_cast<float>(1.0 + kBlendDepthTolerance) < stored.depth) {
              stored = {q00.z, i00};
            }
          }
        }
        // The quad anchored here (top-left corner), as the triangles of its component: two
        // split along q10-q01 where all four corners are there, else the one of the three that
        // are (as the mesh has it: a quad with exactly three connected corners has one triangle).
        if (!quads || u + 1 >= w || last_row) continue;
        const bool r0 = seg ? right0[u] != 0 : Connected(source, u, v, true);
        const bool r1 = seg ? right1[u] != 0 : Connected(source, u, v + 1, true);
        if (!(r0 || r1)) continue;  // every triangle needs one of them
        const WarpedPoint& q10 = p0[u + 1];
        const WarpedPoint& q01 = p1[u];
        const WarpedPoint& q11 = p1[u + 1];
        const bool live10 = q10.delta > 0.0f, live01 = q01.delta > 0.0f, live11 = q11.delta > 0.0f;
        if (live00 + live10 + live01 + live11 < 3) continue;
        // Every live corner culled: nothing of the quad faces the camera.
        if ((!live00 || c0[u]) && (!live10 || c0[u + 1]) && (!live01 || c1[u]) &&
            (!live11 || c1[u + 1]))
          continue;
        // Most quads are about one desired pixel in size; the ones whose corners' bounding box
        // holds no pixel centre cover nothing (each triangle's box lies inside the quad's).
        if (!QuadMayCoverACentre(q00, q10, q01, q11, dw, band)) continue;
        const bool d0 = seg ? down0[u] != 0 : Connected(source, u, v, false);
        const bool d1 = seg ? down0[u + 1] != 0 : Connected(source, u + 1, v, false);
        if (live00 && live10 && live01) {
          if (r0 && d0) RasteriseTriangle(q00, i00, q10, i00 + 1, q01, i00 + w, dw, band, layer);
          if (r1 && d1 && live11) {
            RasteriseTriangle(q10, i00 + 1, q11, i00 + w + 1, q01, i00 + w, dw, band, layer);
          }
        } else if (!live00) {  // q10, q01, q11
          if (r1 && d1) {
            RasteriseTriangle(q10, i00 + 1, q11, i00 + w + 1, q01, i00 + w, dw, band, layer);
          }
        } else if (!live10) {  // q00, q01, q11
          if (d0 && r1) {
            RasteriseTriangle(q00, i00, q11, i00 + w + 1, q01, i00 + w, dw, band, layer);
          }
        } else if (r0 && d1) {  // q00, q10, q11 (q01 missing)
          RasteriseTriangle(q00, i00, q10, i00 + 1, q11, i00 + w + 1, dw, band, layer);
        }
      }
    }
  }
}

}  // namespace

std::vector<WarpSheet> OcclusionCompatibleOrder(const Camera& reference, const Camera& desired) {
  const int w = reference.width(), h = reference.height();
  // Epipole: the desired centre seen from the reference, e = P1^-1 (C2 - C1).
  const Eigen::Vector3d e = reference.P_inverse() * (desired.center() - reference.center());
  const double scale = e.norm();
  // Toward the epipole when e3 > 0; away from it when e3 < 0. e3 ~ 0 (or coincident centres):
  // the epipole is at infinity in direction (e1, e2), a sweep along it.
  double ex, ey;
  bool toward;
  if (!(scale > 0)) {
    ex = -1.0;  // coincident centres: any order is compatible (a pure rotation has no parallax)
    ey = -1.0;
    toward = false;
  } else if (std::abs(e.z()) > 1e-12 * scale) {
    ex = e.x() / e.z();
    ey = e.y() / e.z();
    toward = e.z() > 0;
  } else {
    const double big = 4.0 * kMaxWarpCoordinate;
    ex = e.x() > 0 ? big : (e.x() < 0 ? -big : -1.0);
    ey = e.y() > 0 ? big : (e.y() < 0 ? -big : -1.0);
    toward = true;
  }
  // Split column / row: pixels with index < split lie before the epipole.
  auto split = [](double c, int n) {
    if (!(c > -1.0)) return 0;  // also NaN
    if (c >= n) return n;
    return static_cast<int>(std::ceil(c));
  };
  const int sx = split(ex, w), sy = split(ey, h);
  struct Range {
    int begin, end, step;
  };
  // Toward the epipole: the part before it ascending, the part after it descending.
  auto ranges = [&](int s, int n) {
    std::vector<Range> r;
    if (toward) {
      if (s > 0) r.push_back({0, s, 1});
      if (s < n) r.push_back({n - 1, s - 1, -1});
    } else {
      if (s > 0) r.push_back({s - 1, -1, -1});
      if (s < n) r.push_back({s, n, 1});
    }
    return r;
  };
  std::vector<WarpSheet> sheets;
  for (const Range& rr : ranges(sy, h)) {
    for (const Range& cr : ranges(sx, w)) {
      sheets.push_back({rr.begin, rr.end, rr.step, cr.begin, cr.end, cr.step});
    }
  }
  return sheets;
}

void SplatReference(const Camera& desired, const ViewSource& source, const SplatOptions& options,
                    std::vector<WarpedPoint>& rows, std::vector<uint8_t>& culled,
                    std::span<LayerSample> layer) {
  const Camera& ref = source.ref->camera;
  const int dw = desired.width(), dh = desired.height();
  assert(layer.size() == static_cast<size_t>(dw) * dh);  // the caller sizes the layer
  const RowBand band{std::max(0, options.row_begin), std::min(dh, options.row_end) - 1};
  if (band.lo > band.hi) return;
  const Eigen::Vector3d a = desired.P_inverse() * (ref.center() - desired.center());
  const Eigen::Matrix3d M = desired.P_inverse() * ref.P();
  // Cleared by the task that splats into it: the clear also brings the band into this core's
  // cache for the splats' scattered writes (resetting it in pass 2 instead, spread over both
  // cores, made pass 1 slower).
  std::fill(layer.begin() + static_cast<ptrdiff_t>(band.lo) * dw,
            layer.begin() + static_cast<ptrdiff_t>(band.hi + 1) * dw, LayerSample{kInf, -1});
  // Back-face culling needs normals and a desired centre apart from the reference's (a
  // coincident reference sees only its front sides: the identity warp stays exact).
  BackFaceCull cull;
  const cv::Mat3f* normals = source.normals != nullptr ? source.normals : &source.ref->normals;
  const Eigen::Vector3d b = desired.center() - ref.center();
  if (options.cull_back_faces && !normals->empty() && normals->isContinuous() &&
      !CentresCoincide(desired.center(), ref.center())) {
    cull.normals = normals;
    cull.P1 = ref.P();
    cull.b = b;
    cull.tau2 = kBackFaceCullSin * kBackFaceCullSin;
  }
  const uint8_t* covered =
      options.skip_covered && !source.covered_quads.empty() ? source.covered_quads.data() : nullptr;
  SplatSource(source, a, M, cull, covered, OcclusionCompatibleOrder(ref, desired), dw, band,
              options.quads, rows, culled, layer.data());
}

std::vector<SplatBand> SplatBands(const Camera& desired, const ViewSource& source,
                                  bool skip_covered, int n_bands) {
  const int dh = desired.height();
  n_bands = std::clamp(n_bands, 1, std::max(1, dh));
  const uint8_t* covered =
      skip_covered && !source.covered_quads.empty() ? source.covered_quads.data() : nullptr;
  // Every 4th pixel of every 4th row: the warping equation and the guards of WarpRow (without
  // the culling); per desired row, the samples that land there and are splatted.
  const Camera& ref = source.ref->camera;
  const Eigen::Vector3d a = desired.P_inverse() * (ref.center() - desired.center());
  const Eigen::Matrix3d M = desired.P_inverse() * ref.P();
  std::vector<int64_t> splatted(static_cast<size_t>(dh), 0);
  int64_t foreground = 0, total = 0;
  constexpr int kStride = 4;
  const int rw = source.ref->width();
  for (int v = 0; v < source.ref->height(); v += kStride) {
    const float* disp = source.ref->disparity.ptr<float>(v);
    const Eigen::Vector3d row = M.col(1) * v + M.col(2);
    for (int u = 0; u < rw; u += kStride) {
      const double d1 = disp[u];
      if (!(d1 > 0)) continue;
      ++foreground;
      if (covered != nullptr && covered[static_cast<size_t>(v) * rw + u]) continue;
      const Eigen::Vector3d y = d1 * a + M.col(0) * u + row;
      const double y_norm = std::abs(y.x()) + std::abs(y.y()) + std::abs(y.z());
      if (!(y.z() > kMinY3 * y_norm)) continue;
      const double v2 = y.y() / y.z();
      if (!(v2 > -0.5 && v2 < dh - 0.5)) continue;  // lands on no row (also NaN)
      ++splatted[static_cast<size_t>(std::lround(v2))];
      ++total;
    }
  }
  // Boundary k at the first row where the running count reaches k / n of the total (equal
  // heights when nothing is splatted).
  std::vector<int> bounds{0};
  int64_t running = 0;
  for (int r = 0; r < dh && static_cast<int>(bounds.size()) < n_bands; ++r) {
    running += splatted[static_cast<size_t>(r)];
    const int64_t k = static_cast<int64_t>(bounds.size());
    const bool reached =
        total > 0 ? running * n_bands >= total * k : int64_t{r + 1} * n_bands >= int64_t{dh} * k;
    if (reached && r + 1 > bounds.back() && r + 1 < dh) bounds.push_back(r + 1);
  }
  bounds.push_back(dh);
  std::vector<SplatBand> bands;
  for (size_t b = 0; b + 1 < bounds.size(); ++b) {
    int64_t in_band = 0;
    for (int r = bounds[b]; r < bounds[b + 1]; ++r) in_band += splatted[static_cast<size_t>(r)];
    // Every band repeats the warp of all the reference's foreground.
    const double work =
        kStride * kStride *
        (kSplatWarpCost * static_cast<double>(foreground) + static_cast<double>(in_band));
    bands.push_back({bounds[b], bounds[b + 1], work});
  }
  return bands;
}

}  // namespace relight
