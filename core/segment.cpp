#include "core/segment.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>

namespace relight {
namespace {

// Rounding of three float-stored disparities entering a second difference: 4 ulp of the largest.
constexpr double kFloatNoise = 4.0 * 1.1920929e-07;

int Find(std::vector<int32_t>& parent, int32_t x) {
  while (parent[x] != x) {
    parent[x] = parent[parent[x]];  // path halving
    x = parent[x];
  }
  return x;
}

void Union(std::vector<int32_t>& parent, int32_t a, int32_t b) {
  a = Find(parent, a);
  b = Find(parent, b);
  if (a == b) return;
  // Smaller index becomes the root: roots are then each component's first raster pixel.
  if (a < b)
    parent[b] = a;
  else
    parent[a] = b;
}

}  // namespace

EdgeTolerance MakeEdgeTolerance(const SegmentationOptions& options, double focal) {
  EdgeTolerance t;
  t.epsilon = options.epsilon;
  t.jump_spacings = options.jump_spacings;
  t.focal = focal;
  t.depth_quantum = std::max(0.0, options.depth_quantum);
  t.disparity_quantum = std::max(0.0, options.disparity_quantum);
  return t;
}

namespace {

// Allowed excess in disparity units for the pair d0, d1 > 0 (segment.h); `big` is the largest
// |disparity| of the pixels involved. Every depth term z_term is multiplied by d0 * d1 to convert
// it to disparity (excess_z = excess / (d0 d1)).
double AllowedExcess(const EdgeTolerance& t, double d0, double d1, double big) {
  const double dmin = std::min(d0, d1);
  // epsilon * z_near * d0 d1 = epsilon * dmin.
  double allowed = t.epsilon * dmin;
  if (t.jump_spacings > 0.0 && t.focal > 0.0 && std::isfinite(t.focal)) {
    // k footprints z_near / f, times d0 d1: k dmin / f. Not widened by the slope: the excess is
    // what the slopes do not explain, so on a slanted plane it is 0 however far apart its samples
    // are; a gap of k footprints is as harmful there as anywhere (docs/preprocessing.md).
    allowed = std::min(allowed, t.jump_spacings * dmin / t.focal);
  }
  // Quantisation: 2 quanta of depth; a depth step dz moves delta by about dz * delta^2, at most
  // with the largest delta involved.
  allowed += 2.0 * t.depth_quantum * big * big + 2.0 * t.disparity_quantum;
  return allowed + kFloatNoise * big;
}

}  // namespace

bool DisparityEdgeConnected(double dm1, double d0, double d1, double d2, bool has_m1, bool has_2,
                            const EdgeTolerance& tolerance) {
  // Both pixels must be surfaces; NaN fails these comparisons and splits.
  if (!(d0 > 0.0) || !(d1 > 0.0)) return false;
  const double step = d1 - d0;
  double lo = 0.0, hi = 0.0;  // 0 in the interval: a small first difference always connects
  double big = std::max(d0, d1);
  if (has_m1 && dm1 > 0.0) {
    const double s = d0 - dm1;
    lo = std::min(lo, s);
    hi = std::max(hi, s);
    big = std::max(big, dm1);
  }
  if (has_2 && d2 > 0.0) {
    const double s = d2 - d1;
    lo = std::min(lo, s);
    hi = std::max(hi, s);
    big = std::max(big, d2);
  }
  const double excess = step < lo ? lo - step : (step > hi ? step - hi : 0.0);
  // Next to background (an outer neighbour inside the image with no surface) that side's slope
  // is unknown: the pixel may be a face seen so obliquely that it covers one pixel before the
  // silhouette. There only the relative cap applies (the paper's criterion).
  const bool silhouette = (has_m1 && !(dm1 > 0.0)) || (has_2 && !(d2 > 0.0));
  if (silhouette) {
    EdgeTolerance relative = tolerance;
    relative.jump_spacings = 0.0;
    return excess <= AllowedExcess(relative, d0, d1, big);
  }
  return excess <= AllowedExcess(tolerance, d0, d1, big);
}

bool DisparityEdgeConnected(double dm1, double d0, double d1, double d2, bool has_m1, bool has_2,
                            double epsilon) {
  EdgeTolerance t;
  t.epsilon = epsilon;
  return DisparityEdgeConnected(dm1, d0, d1, d2, has_m1, has_2, t);
}

Segmentation Segment(const ReferenceImage& ref, const SegmentationOptions& options) {
  Segmentation seg;
  const int W = ref.disparity.cols, H = ref.disparity.rows;
  seg.width = W;
  seg.height = H;
  seg.labels.create(H, W);
  seg.connect_right = cv::Mat1b::zeros(H, W);
  seg.connect_down = cv::Mat1b::zeros(H, W);
  if (W <= 0 || H <= 0) return seg;
  const EdgeTolerance tol_row = MakeEdgeTolerance(options, ref.camera.K()(0, 0));
  const EdgeTolerance tol_col = MakeEdgeTolerance(options, ref.camera.K()(1, 1));

  // Eq. 1-2 along rows. A pixel outside the image counts as background.
  auto at = [&](int u, int v) -> double {
    return (u >= 0 && u < W && v >= 0 && v < H) ? double(ref.disparity(v, u)) : 0.0;
  };
  // An edge with no outer neighbour on either side (a surface only two pixels long in that
  // direction, e.g. a grazing plane just before its horizon) carries no slope of its own; on a
  // plane disparity is affine, so the parallel edges beside it have the same step. Used only then.
  auto parallel_predicts = [&](int u0, int v0, int u1, int v1, int du, int dv,
                               const EdgeTolerance& t) {
    const double d0 = at(u0, v0), d1 = at(u1, v1), step = d1 - d0;
    for (int side : {-1, 1}) {
      const double p0 = at(u0 + side * du, v0 + side * dv), p1 = at(u1 + side * du, v1 + side * dv);
      if (!(p0 > 0.0) || !(p1 > 0.0)) continue;
      const double tol = AllowedExcess(t, d0, d1, std::max({d0, d1, p0, p1}));
      if (std::fabs((p1 - p0) - step) <= tol) return true;
    }
    return false;
  };
  for (int v = 0; v < H; ++v) {
    const float* d = ref.disparity[v];
    uint8_t* cr = seg.connect_right[v];
    for (int u = 0; u + 1 < W; ++u) {
      const bool has_m1 = u >= 1, has_2 = u + 2 < W;
      cr[u] = DisparityEdgeConnected(has_m1 ? d[u - 1] : 0.0, d[u], d[u + 1],
                                     has_2 ? d[u + 2] : 0.0, has_m1, has_2, tol_row);
      if (!cr[u] && d[u] > 0.0f && d[u + 1] > 0.0f && !(at(u - 1, v) > 0.0) &&
          !(at(u + 2, v) > 0.0))
        cr[u] = parallel_predicts(u, v, u + 1, v, 0, 1, tol_row);
    }
  }
  // And along columns (row pointers so the inner loop runs along memory).
  for (int v = 0; v + 1 < H; ++v) {
    const float* dm1 = v >= 1 ? ref.disparity[v - 1] : nullptr;
    const float* d0 = ref.disparity[v];
    const float* d1 = ref.disparity[v + 1];
    const float* d2 = v + 2 < H ? ref.disparity[v + 2] : nullptr;
    uint8_t* cd = seg.connect_down[v];
    for (int u = 0; u < W; ++u) {
      cd[u] = DisparityEdgeConnected(dm1 ? dm1[u] : 0.0, d0[u], d1[u], d2 ? d2[u] : 0.0,
                                     dm1 != nullptr, d2 != nullptr, tol_col);
      if (!cd[u] && d0[u] > 0.0f && d1[u] > 0.0f && !(at(u, v - 1) > 0.0) && !(at(u, v + 2) > 0.0))
        cd[u] = parallel_predicts(u, v, u, v + 1, 1, 0, tol_col);
    }
  }

  // Union-find over connected edges.
  const int64_t N = int64_t{W} * H;
  std::vector<int32_t> parent(N);
  std::iota(parent.begin(), parent.end(), 0);
  for (int v = 0; v < H; ++v) {
    for (int u = 0; u < W; ++u) {
      const int32_t i = v * W + u;
      if (u + 1 < W && seg.connect_right(v, u)) Union(parent, i, i + 1);
      if (v + 1 < H && seg.connect_down(v, u)) Union(parent, i, i + W);
    }
  }
  // Dense labels in raster order of the first pixel (the root, by the union rule).
  std::vector<int32_t> root_label(N, -1);
  std::vector<int> sizes;
  int* labels = seg.labels.ptr<int>(0);
  for (int64_t i = 0; i < N; ++i) {
    const int v = static_cast<int>(i / W), u = static_cast<int>(i % W);
    if (!(ref.disparity(v, u) > 0.0f)) {
      labels[i] = -1;
      continue;
    }
    const int32_t r = Find(parent, static_cast<int32_t>(i));
    if (root_label[r] < 0) {
      root_label[r] = static_cast<int32_t>(sizes.size());
      sizes.push_back(0);
    }
    labels[i] = root_label[r];
    ++sizes[root_label[r]];
  }

  // Minimum-size policy: small components become label -1 and lose their edges.
  const int min_size = std::max(1, options.min_component_pixels);
  std::vector<int> remap(sizes.size(), -1);
  for (size_t c = 0; c < sizes.size(); ++c) {
    if (sizes[c] >= min_size) {
      remap[c] = static_cast<int>(seg.component_sizes.size());
      seg.component_sizes.push_back(sizes[c]);
    }
  }
  for (int64_t i = 0; i < N; ++i)
    if (labels[i] >= 0) labels[i] = remap[labels[i]];
  if (seg.component_sizes.size() != sizes.size()) {
    for (int v = 0; v < H; ++v)
      for (int u = 0; u < W; ++u) {
        if (seg.labels(v, u) >= 0) continue;
        if (u + 1 < W) seg.connect_right(v, u) = 0;
        if (u >= 1) seg.connect_right(v, u - 1) = 0;
        if (v + 1 < H) seg.connect_down(v, u) = 0;
        if (v >= 1) seg.connect_down(v - 1, u) = 0;
      }
  }
  return seg;
}

}  // namespace relight
