#include "core/simplify.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

#include "core/log.h"

namespace relight {
namespace {

// Affine disparity over an image-space triangle (disparity of a 3D plane is affine in (u, v)).
struct Affine {
  double a = 0, b = 0, c = 0;  // delta = a + b x + c y
  double operator()(double x, double y) const { return a + b * x + c * y; }
};

Affine FitAffine(double x0, double y0, double d0, double x1, double y1, double d1, double x2,
                 double y2, double d2) {
  // Non-degenerate by construction (grid triangles of positive area).
  const double det = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0);
  Affine f;
  f.b = ((d1 - d0) * (y2 - y0) - (d2 - d0) * (y1 - y0)) / det;
  f.c = ((x1 - x0) * (d2 - d0) - (x2 - x0) * (d1 - d0)) / det;
  f.a = d0 - f.b * x0 - f.c * y0;
  return f;
}

struct Grid {
  int W, H;    // pixels
  int QW, QH;  // quads
  const ReferenceImage* ref;
  std::vector<float> ray_length;  // |P x| per pixel
  double delta(int u, int v) const { return ref->disparity(v, u); }
};

struct BlockCheck {
  double worst = 0.0;  // the largest vertex error, scene units
  bool within = true;  // every vertex within its allowance
};

// Error of the block of side s at pixel (u0, v0): the ray distance of each full-resolution vertex
// to any of the block's possible triangulations (two triangles; centre fan with or without each
// side's midpoint), so that whichever the 2:1 balance picks stays within the bound; checked
// against each vertex's allowance min(bound.max_error, bound.relative * z).
BlockCheck BlockError(const Grid& g, const GridErrorBound& bound, int u0, int v0, int s,
                      bool diag_ad) {
  const int h = s / 2;
  auto D = [&](int x, int y) { return g.delta(u0 + x, v0 + y); };
  const double dA = D(0, 0), dB = D(s, 0), dC = D(0, s), dDd = D(s, s), dM = D(h, h);
  const double dT = D(h, 0), dBo = D(h, s), dL = D(0, h), dR = D(s, h);
  // Two-triangle surface.
  Affine t0, t1;
  if (diag_ad) {
    t0 = FitAffine(0, 0, dA, s, 0, dB, s, s, dDd);  // x >= y
    t1 = FitAffine(0, 0, dA, 0, s, dC, s, s, dDd);  // x < y
  } else {
    t0 = FitAffine(0, 0, dA, s, 0, dB, 0, s, dC);  // x + y <= s
    t1 = FitAffine(s, 0, dB, 0, s, dC, s, s, dDd);
  }
  // Fan quarters: top, right, bottom, left; without and with the side's midpoint.
  const Affine q[4] = {
      FitAffine(h, h, dM, 0, 0, dA, s, 0, dB), FitAffine(h, h, dM, s, 0, dB, s, s, dDd),
      FitAffine(h, h, dM, s, s, dDd, 0, s, dC), FitAffine(h, h, dM, 0, s, dC, 0, 0, dA)};
  const Affine m[4][2] = {
      {FitAffine(h, h, dM, 0, 0, dA, h, 0, dT), FitAffine(h, h, dM, h, 0, dT, s, 0, dB)},
      {FitAffine(h, h, dM, s, 0, dB, s, h, dR), FitAffine(h, h, dM, s, h, dR, s, s, dDd)},
      {FitAffine(h, h, dM, s, s, dDd, h, s, dBo), FitAffine(h, h, dM, h, s, dBo, 0, s, dC)},
      {FitAffine(h, h, dM, 0, s, dC, 0, h, dL), FitAffine(h, h, dM, 0, h, dL, 0, 0, dA)}};
  BlockCheck out;
  for (int y = 0; y <= s; ++y) {
    const float* drow = g.ref->disparity[v0 + y];
    const float* rl = &g.ray_length[size_t(v0 + y) * g.W + u0];
    for (int x = 0; x <= s; ++x) {
      const double z = 1.0 / drow[u0 + x];  // > 0: every pixel of a merged block is foreground
      const Affine& two = diag_ad ? (x >= y ? t0 : t1) : (x + y <= s ? t0 : t1);
      int quarter;
      int half;
      if (y <= x && y <= s - x) {
        quarter = 0;
        half = x >= h;
      } else if (x >= y && x >= s - y) {
        quarter = 1;
        half = y >= h;
      } else if (y >= x && y >= s - x) {
        quarter = 2;
        half = x <= h;
      } else {
        quarter = 3;
        half = y <= h;
      }
      // Interpolated disparities are convex combinations of positive values: > 0.
      const double e1 = std::fabs(z - 1.0 / two(x, y));
      const double e2 = std::fabs(z - 1.0 / q[quarter](x, y));
      const double e3 = std::fabs(z - 1.0 / m[quarter][half](x, y));
      const double e = rl[x] * std::max(e1, std::max(e2, e3));
      out.worst = std::max(out.worst, e);
      const double allowance =
          bound.relative > 0 ? std::min(bound.max_error, bound.relative * z) : bound.max_error;
      out.within = out.within && e <= allowance;
    }
  }
  return out;
}

}  // namespace

GridErrorBound FootprintErrorBound(const ReferenceImage& ref, double error_pixels) {
  std::vector<float> d;
  d.reserve(static_cast<size_t>(ref.width()) * ref.height() / 4 + 1);
  for (int v = 0; v < ref.height(); v += 2)
    for (int u = 0; u < ref.width(); u += 2)
      if (ref.disparity(v, u) > 0) d.push_back(ref.disparity(v, u));
  const double f = ref.camera.focal_pixels();
  if (d.empty() || !(error_pixels > 0) || !(f > 0)) return {};
  // The 5th percentile of depth is the 95th of disparity.
  const size_t k =
      std::min(d.size() - 1, static_cast<size_t>(0.95 * static_cast<double>(d.size())));
  std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(k), d.end());
  const double near_footprint = 1.0 / (static_cast<double>(d[k]) * f);
  return GridErrorBound{error_pixels * near_footprint, error_pixels / f};
}

ComponentMesh SimplifyGrid(const ComponentMesh& full, const Segmentation& seg,
                           const ReferenceImage& ref, double max_error) {
  return SimplifyGrid(full, seg, ref, GridErrorBound{max_error, 0.0});
}

ComponentMesh SimplifyGrid(const ComponentMesh& full, const Segmentation& seg,
                           const ReferenceImage& ref, const GridErrorBound& bound) {
  const double max_error = bound.max_error;
  ComponentMesh out;
  out.origin = full.origin;
  const int W = seg.width, H = seg.height;
  RELIGHT_CHECK(full.vertices.size() == size_t(W) * H);
  std::vector<int64_t> remap(full.vertices.size(), -1);
  auto vid = [&](int u, int v) -> uint32_t {
    const size_t p = size_t(v) * W + u;
    if (remap[p] < 0) {
      remap[p] = int64_t(out.vertices.size());
      out.vertices.push_back(full.vertices[p]);
    }
    return uint32_t(remap[p]);
  };
  // Emits a triangle given pixel corners, wound toward the camera: in image space (y down) the
  // full mesh's winding has negative 2D cross product.
  auto emit = [&](int u0, int v0, int u1, int v1, int u2, int v2, int32_t label) {
    const long cross = long(u1 - u0) * (v2 - v0) - long(v1 - v0) * (u2 - u0);
    if (cross > 0) {
      std::swap(u1, u2);
      std::swap(v1, v2);
    }
    out.triangles.push_back(Triangle{{vid(u0, v0), vid(u1, v1), vid(u2, v2)}});
    out.triangle_component.push_back(label);
  };
  const int QW = std::max(0, W - 1), QH = std::max(0, H - 1);
  // Leaf level of the quadtree leaf containing each quad (0 = single quad, full resolution).
  std::vector<int8_t> leaf(size_t(QW) * QH, 0);
  Grid g{W, H, QW, QH, &ref, {}};
  double achieved = 0.0;
  std::vector<std::vector<double>> level_error;  // per level, per block (merged blocks only)
  if (max_error > 0.0 && QW > 0 && QH > 0) {
    g.ray_length.resize(size_t(W) * H);
    for (int v = 0; v < H; ++v)
      for (int u = 0; u < W; ++u)
        g.ray_length[size_t(v) * W + u] = float(ref.camera.RayLength(u, v));
    // Level 0: a quad can merge when all four of its edges connect (two triangles).
    std::vector<uint8_t> ok(size_t(QW) * QH);
    for (int v = 0; v < QH; ++v)
      for (int u = 0; u < QW; ++u)
        ok[size_t(v) * QW + u] = seg.connect_right(v, u) && seg.connect_right(v + 1, u) &&
                                 seg.connect_down(v, u) && seg.connect_down(v, u + 1);
    int bw = QW;
    std::vector<std::vector<uint8_t>> oks{ok};
    level_error.emplace_back();  // level 0 unused
    for (int k = 1; k <= kMaxSimplifyLevel; ++k) {
      const int s = 1 << k;
      const int nbw = QW / s, nbh = QH / s;  // blocks entirely inside the grid
      if (nbw == 0 || nbh == 0) break;
      const std::vector<uint8_t>& prev = oks.back();
      std::vector<uint8_t> cur(size_t(nbw) * nbh, 0);
      std::vector<double> err(size_t(nbw) * nbh, 0.0);
      bool any = false;
      for (int by = 0; by < nbh; ++by)
        for (int bx = 0; bx < nbw; ++bx) {
          const bool children =
              prev[size_t(2 * by) * bw + 2 * bx] && prev[size_t(2 * by) * bw + 2 * bx + 1] &&
              prev[size_t(2 * by + 1) * bw + 2 * bx] && prev[size_t(2 * by + 1) * bw + 2 * bx + 1];
          if (!children) continue;
          const int u0 = bx * s, v0 = by * s;
          const bool diag_ad = std::fabs(g.delta(u0, v0) - g.delta(u0 + s, v0 + s)) <=
                               std::fabs(g.delta(u0 + s, v0) - g.delta(u0, v0 + s));
          const BlockCheck e = BlockError(g, bound, u0, v0, s, diag_ad);
          if (e.within) {
            cur[size_t(by) * nbw + bx] = 1;
            // In double: max_error is a bound, not rounded below it.
            err[size_t(by) * nbw + bx] = e.worst;
            any = true;
          }
        }
      oks.push_back(std::move(cur));
      level_error.push_back(std::move(err));
      bw = nbw;
      if (!any) break;
    }
    const int top = int(oks.size()) - 1;
    // Leaves: the highest merged level containing each quad (merging is hierarchical).
    for (int k = 1; k <= top; ++k) {
      const int s = 1 << k, nbw = QW / s, nbh = QH / s;
      for (int by = 0; by < nbh; ++by)
        for (int bx = 0; bx < nbw; ++bx) {
          if (!oks[k][size_t(by) * nbw + bx]) continue;
          for (int v = by * s; v < (by + 1) * s; ++v)
            std::fill(&leaf[size_t(v) * QW + bx * s], &leaf[size_t(v) * QW + (bx + 1) * s],
                      int8_t(k));
        }
    }
    // 2:1 balance: a leaf of level k whose side touches a leaf finer than k-1 splits into its
    // four children (themselves merged blocks); the split children are re-checked at once. A
    // cascade of splits can put finer leaves beside a leaf that was already checked (of any
    // level), so the sweep repeats until one changes nothing (each split lowers a level: it ends;
    // in practice after two or three sweeps). Test: BalanceHoldsAroundOneCutEdgeAnywhere.
    auto violates = [&](int k, int u0, int v0) {
      const int s = 1 << k;
      for (int i = 0; i < s; ++i) {
        if (v0 > 0 && leaf[size_t(v0 - 1) * QW + u0 + i] < k - 1) return true;
        if (v0 + s < QH && leaf[size_t(v0 + s) * QW + u0 + i] < k - 1) return true;
        if (u0 > 0 && leaf[size_t(v0 + i) * QW + u0 - 1] < k - 1) return true;
        if (u0 + s < QW && leaf[size_t(v0 + i) * QW + u0 + s] < k - 1) return true;
      }
      return false;
    };
    std::vector<std::array<int, 3>> stack;
    for (bool split = true; split;) {
      split = false;
      for (int k = 2; k <= top; ++k) {
        const int s = 1 << k, nbw = QW / s, nbh = QH / s;
        for (int by = 0; by < nbh; ++by)
          for (int bx = 0; bx < nbw; ++bx) {
            if (leaf[size_t(by * s) * QW + bx * s] != k) continue;
            stack.push_back({k, bx * s, by * s});
            while (!stack.empty()) {
              const auto [lk, u0, v0] = stack.back();
              stack.pop_back();
              if (lk < 2 || !violates(lk, u0, v0)) continue;
              split = true;
              const int ls = 1 << lk, hs = ls / 2;
              for (int v = v0; v < v0 + ls; ++v)
                std::fill(&leaf[size_t(v) * QW + u0], &leaf[size_t(v) * QW + u0 + ls],
                          int8_t(lk - 1));
              for (int c = 0; c < 4; ++c)
                stack.push_back({lk - 1, u0 + (c & 1) * hs, v0 + (c >> 1) * hs});
            }
          }
      }
    }
    // Emit merged leaves.
    for (int k = 1; k <= top; ++k) {
      const int s = 1 << k, h = s / 2, nbw = QW / s, nbh = QH / s;
      for (int by = 0; by < nbh; ++by)
        for (int bx = 0; bx < nbw; ++bx) {
          const int u0 = bx * s, v0 = by * s;
          if (leaf[size_t(v0) * QW + u0] != k) continue;
          achieved = std::max(achieved, level_error[k][size_t(by) * nbw + bx]);
          const int32_t label = seg.labels(v0, u0);
          // A side needs its midpoint when any quad beyond it is a finer leaf.
          bool mid[4] = {false, false, false, false};  // top, right, bottom, left
          for (int i = 0; i < s; ++i) {
            mid[0] = mid[0] || (v0 > 0 && leaf[size_t(v0 - 1) * QW + u0 + i] < k);
            mid[1] = mid[1] || (u0 + s < QW && leaf[size_t(v0 + i) * QW + u0 + s] < k);
            mid[2] = mid[2] || (v0 + s < QH && leaf[size_t(v0 + s) * QW + u0 + i] < k);
            mid[3] = mid[3] || (u0 > 0 && leaf[size_t(v0 + i) * QW + u0 - 1] < k);
          }
          const int u1 = u0 + s, v1 = v0 + s, um = u0 + h, vm = v0 + h;
          if (!mid[0] && !mid[1] && !mid[2] && !mid[3]) {
            const bool diag_ad = std::fabs(g.delta(u0, v0) - g.delta(u1, v1)) <=
                                 std::fabs(g.delta(u1, v0) - g.delta(u0, v1));
            if (diag_ad) {
              emit(u0, v0, u1, v0, u1, v1, label);
              emit(u0, v0, u1, v1, u0, v1, label);
            } else {
              emit(u0, v0, u1, v0, u0, v1, label);
              emit(u1, v0, u1, v1, u0, v1, label);
            }
            continue;
          }
          // Centre fan; corners in order around the block with the side midpoints.
          const int cu[4] = {u0, u1, u1, u0}, cv[4] = {v0, v0, v1, v1};
          const int mu[4] = {um, u1, um, u0}, mv[4] = {v0, vm, v1, vm};
          for (int side = 0; side < 4; ++side) {
            const int a = side, b = (side + 1) % 4;
            if (mid[side]) {
              emit(um, vm, cu[a], cv[a], mu[side], mv[side], label);
              emit(um, vm, mu[side], mv[side], cu[b], cv[b], label);
            } else {
              emit(um, vm, cu[a], cv[a], cu[b], cv[b], label);
            }
          }
        }
    }
  }
  // Level-0 leaves keep the full mesh's triangles (the quad of a triangle is its corners' minimum).
  for (size_t t = 0; t < full.triangles.size(); ++t) {
    const Triangle& tri = full.triangles[t];
    int qu = W, qv = H;
    for (uint32_t p : tri.v) {
      qu = std::min(qu, int(p % W));
      qv = std::min(qv, int(p / W));
    }
    if (qu >= QW || qv >= QH || leaf[size_t(qv) * QW + qu] != 0) continue;
    out.triangles.push_back(Triangle{{vid(int(tri.v[0] % W), int(tri.v[0] / W)),
                                      vid(int(tri.v[1] % W), int(tri.v[1] / W)),
                                      vid(int(tri.v[2] % W), int(tri.v[2] / W))}});
    out.triangle_component.push_back(t < full.triangle_component.size() ? full.triangle_component[t]
                                                                        : -1);
  }
  out.max_error = achieved;
  return out;
}

}  // namespace relight
