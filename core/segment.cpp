#include "core/segment.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <initializer_list>

namespace relight {
namespace {

// Rounding of three float-stored disparities entering a second difference: 4 ulp of the largest.
constexpr double kFloatNoise = 4.0 * 1.1920929e-07;
// How far along a narrow face (pixels) an edge looks for the place where the face is two pixels
// across (Segment(), narrow faces).
constexpr int kNarrowReach = 32;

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
  // The smaller label becomes the root: a component's root is then the label of its first
  // raster pixel (Segment()).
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

// True when every AllowedExcess and NoiseBound of `t` is at least the float-noise floor
// kFloatNoise * big (their other terms are >= 0; MakeEdgeTolerance clamps the quanta), so an
// excess at or below that floor passes any of them: the tests below stop there, before
// computing their tolerances (most edges lie on a surface).
inline bool NoiseFloorBounds(const EdgeTolerance& t) {
  return t.epsilon >= 0.0 && t.depth_quantum >= 0.0 && t.disparity_quantum >= 0.0;
}

}  // namespace

namespace {

// Tolerances between the noise bound and the allowance: noise + (allowed - noise) / parts, the
// noise (quanta and float rounding, the same terms in both) plus a part of the geometric
// allowance min(epsilon d, k d / f). Where the footprint term binds (f >= k / epsilon, 60 px at
// the defaults) and k = 3, kPlanar (parts = 3) is one footprint: two secants of one plane agree
// to it; kStraight (12) a quarter footprint: a side straight enough to extend.
constexpr double kPlanar = 3.0, kStraight = 12.0;
inline double PartOfAllowance(double noise, double allowed, double parts) {
  return noise + (allowed - noise) / parts;
}

// Storage and quantisation noise of a difference of disparities up to `big` (AllowedExcess with
// no geometric allowance).
double NoiseBound(const EdgeTolerance& t, double big) {
  EdgeTolerance noise = t;
  noise.epsilon = 0.0;
  noise.jump_spacings = 0.0;
  return AllowedExcess(noise, big, big, big);
}

// The edge test of segment.h; `extra` are further slopes (disparity per pixel along the edge) of
// the planes the two pixels are known to lie on (narrow faces, Segment()).
bool EdgeConnected(double dm1, double d0, double d1, double d2, bool has_m1, bool has_2,
                   std::initializer_list<double> extra, const EdgeTolerance& tolerance) {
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
  for (const double s : extra) {
    lo = std::min(lo, s);
    hi = std::max(hi, s);
  }
  const double excess = step < lo ? lo - step : (step > hi ? step - hi : 0.0);
  // Not for big = +inf: every allowance is then NaN (0 * inf) and splits, the floor is +inf.
  if (excess <= kFloatNoise * big && std::isfinite(big) && NoiseFloorBounds(tolerance)) return true;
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

// Two-sided extrapolation (docs/preprocessing.md, "Where the boundary lies"). d[0..5] are six
// consecutive foreground disparities along a row or column, the edge between d[2] and d[3], which
// the excess test connected. The excess is the gap for the most favourable boundary position in
// [0, 1] (the one nearest to a crease); where no position gives a crease (excess above the noise)
// the step is a real discontinuity of unknown size, and its size at the expected boundary
// position, the middle, is |D - (sL + sR) / 2|: the two sides' lines extrapolated to the middle
// disagree by that much. Used only where the slopes are slopes of the two surfaces: each side
// planar over its three pixels (its two secants agree within a third of the allowance, one
// footprint at the default k = 3) and the near side receding towards the boundary (the geometry
// of an occluding contour: a surface turning away or seen past its edge at a grazing angle).
// Returns true where that midpoint gap exceeds the allowance: split.
bool TwoSidedGapSplits(const double* d, const EdgeTolerance& t) {
  const double sLL = d[1] - d[0], sL = d[2] - d[1], D = d[3] - d[2];
  const double sR = d[4] - d[3], sRR = d[5] - d[4];
  // A crease explains the step (excess within noise): connected. Most edges stop at the
  // noise floor (NoiseFloorBounds), before the tolerances are computed.
  const double lo = std::min({0.0, sL, sR}), hi = std::max({0.0, sL, sR});
  const double excess = D < lo ? lo - D : (D > hi ? D - hi : 0.0);
  if (!(excess > kFloatNoise * std::max(d[2], d[3])) && NoiseFloorBounds(t)) return false;
  const double big = std::max({d[0], d[1], d[2], d[3], d[4], d[5]});
  const double noise = NoiseBound(t, big);
  const double allowed = AllowedExcess(t, d[2], d[3], big);
  if (!(excess > noise)) return false;
  const double planar = PartOfAllowance(noise, allowed, kPlanar);
  if (!(std::fabs(sL - sLL) <= planar) || !(std::fabs(sR - sRR) <= planar)) return false;
  // Slope of the near side (larger disparity) towards the boundary: <= 0 recedes.
  const double toward = d[2] > d[3] ? sL : -sR;
  if (!(toward <= noise)) return false;
  return std::fabs(D - 0.5 * (sL + sR)) > allowed;
}

// Occluding contour of a curved surface (docs/preprocessing.md, "Contours of curved surfaces").
// d[0..7]: eight consecutive disparities along a row or column, the edge between d[3] and d[4],
// which the excess test connected and the two-sided test did not split. The excess test takes any
// step between the two sides' slopes for a crease; but when the near side (larger disparity at
// the edge) recedes towards the edge over its last three steps, the last one steeper by more than
// a footprint, it is a curved surface turning away towards the contour where its rays
// become tangent, and its last slope is no slope of the far side's surface. Then the far side
// decides: where it is straight (its two secants agree to a quarter footprint: a plane, the one
// extended), the gap is what separates the near pixel from that plane extended under it,
// |D - s_far|; split where that exceeds the allowance — unless the step continues the near side's
// own line as exactly (the far pixel then lies on the near surface: a crease is further on).
// Each condition failing leaves the excess test's connection:
//   - near side planar, or bending towards the far side's slope (a crease or a smooth bend);
//   - a near side that does not recede over all three steps (a tread before a riser: a crease
//     a pixel or two behind the near pixel gives a steeper last secant without any curvature);
//   - a far side that is not straight (no plane to extend).
bool ContourGapSplits(const double* d_in, const EdgeTolerance& t) {
  // Near side first (left): a right near side is mirrored. The edge is then d[3] -> d[4].
  const bool mirror = d_in[4] > d_in[3];
  const auto near = [&](int i) { return mirror ? d_in[7 - i] : d_in[i]; };
  const double s3 = near(1) - near(0), s2 = near(2) - near(1), s1 = near(3) - near(2);
  // Most edges lie on planes (equal secants): reject them before anything else is read.
  // Necessary for the test below, since noise and planar are >= 0.
  if (!(s3 < 0.0) || !(s2 < 0.0) || !(s1 < s2)) return false;
  for (int i = 0; i < 8; ++i)
    if (!(d_in[i] > 0.0)) return false;
  double d[8];
  for (int i = 0; i < 8; ++i) d[i] = near(i);
  const double D = d[4] - d[3];
  const double f1 = d[5] - d[4], f2 = d[6] - d[5];  // far side, away from the edge
  const double big = *std::max_element(d, d + 8);
  const double noise = NoiseBound(t, big);
  const double allowed = AllowedExcess(t, d[3], d[4], big);
  const double planar = PartOfAllowance(noise, allowed, kPlanar);
  const double straight = PartOfAllowance(noise, allowed, kStraight);
  if (!(s3 < -noise) || !(s2 < -noise) || !(s1 < s2 - planar)) return false;  // ever faster
  if (!(std::fabs(f1 - f2) <= straight)) return false;                        // the far plane
  if (std::fabs(D - s1) <= straight) return false;  // the near line continues
  return std::fabs(D - f1) > allowed;
}

}  // namespace

bool DisparityEdgeConnected(double dm1, double d0, double d1, double d2, bool has_m1, bool has_2,
                            const EdgeTolerance& tolerance) {
  return EdgeConnected(dm1, d0, d1, d2, has_m1, has_2, {}, tolerance);
}

bool DisparityEdgeConnected(double dm1, double d0, double d1, double d2, bool has_m1, bool has_2,
                            double epsilon) {
  EdgeTolerance t;
  t.epsilon = epsilon;
  return DisparityEdgeConnected(dm1, d0, d1, d2, has_m1, has_2, t);
}

namespace {

// Disparity of a reference with the image border: a pixel outside the image counts as
// background (0).
class DisparityGrid {
 public:
  explicit DisparityGrid(const cv::Mat1f& d) : d_(d) {}
  int width() const { return d_.cols; }
  int height() const { return d_.rows; }
  double at(int u, int v) const {
    return (u >= 0 && u < d_.cols && v >= 0 && v < d_.rows) ? double(d_(v, u)) : 0.0;
  }

 private:
  const cv::Mat1f& d_;
};

// ---- Second chances for edges the excess test splits (Segment()) ----------------------------

// An edge with no outer neighbour on either side (a surface only two pixels long in that
// direction, e.g. a grazing plane just before its horizon) carries no slope of its own; on a
// plane disparity is affine, so the parallel edges beside it have the same step. Used only then.
bool ParallelPredicts(const DisparityGrid& g, int u0, int v0, int u1, int v1, int du, int dv,
                      const EdgeTolerance& t) {
  const double d0 = g.at(u0, v0), d1 = g.at(u1, v1), step = d1 - d0;
  for (int side : {-1, 1}) {
    const double p0 = g.at(u0 + side * du, v0 + side * dv),
                 p1 = g.at(u1 + side * du, v1 + side * dv);
    if (!(p0 > 0.0) || !(p1 > 0.0)) continue;
    const double tol = AllowedExcess(t, d0, d1, std::max({d0, d1, p0, p1}));
    if (std::fabs((p1 - p0) - step) <= tol) return true;
  }
  return false;
}

// Narrow faces (docs/preprocessing.md): a face seen nearly edge-on covers one or two pixels
// across but many along its length (a box side at 89°). Across it both one-sided slopes are
// secants onto the neighbouring faces, so the steep step inside it, or the crease where it
// meets the next face, looks like a jump. Along its length the face is measurable. For pixel q
// of an edge along e and n perpendicular (either side): q, q + n, q + 2n collinear in disparity,
// the parallel edges (q + n, q + n + e) and (q + 2n, q + 2n + e) with equal steps (one plane
// over that 2 x 3 block, to the noise bound), and that plane's gradient along n different from
// the gradients of the columns just outside it on both sides (q + n - e and q + n + 2e): it is
// a separate face two pixels across, not the boundary between two surfaces of equal gradient
// (every horizontal plane has the same zero gradient along rows for a camera without roll).
// Its step along e is then a slope of q's own surface and joins the interval of the excess
// test. NarrowSlope: that slope along e at q, or false.
bool NarrowSlope(const DisparityGrid& g, int qu, int qv, int eu, int ev, int nu, int nv,
                 const EdgeTolerance& t, double* slope) {
  auto d = [&](int i, int j) { return g.at(qu + i * eu + j * nu, qv + i * ev + j * nv); };
  const double a0 = d(0, 0);
  if (!(a0 > 0.0)) return false;
  // Along n from q: q + j n, q + (j + 1) n with j = 1 .. kNarrowReach must continue q's line
  // (collinear with q and the pixels between); the first such pair whose 2 x 2 block with the
  // column on either side (o = +1: towards e, -1: away) is a verified narrow face gives the
  // slope (the face may be two pixels across on either side of q's column there).
  double prev = a0, step_n = 0.0;
  for (int j = 1; j <= kNarrowReach; ++j) {
    const double a1 = d(0, j), a2 = d(0, j + 1);
    if (!(a1 > 0.0) || !(a2 > 0.0)) return false;
    const double noise0 = NoiseBound(t, std::max({a0, a1, a2}));
    if (j == 1) step_n = a1 - a0;
    if (!(std::fabs((a1 - prev) - step_n) <= noise0)) return false;  // left q's line
    if (!(std::fabs((a2 - a1) - step_n) <= noise0)) return false;
    prev = a1;
    for (const int o : {1, -1}) {
      const double b1 = d(o, j), b2 = d(o, j + 1), o1 = d(-o, j), o2 = d(-o, j + 1);
      const double p1 = d(2 * o, j), p2 = d(2 * o, j + 1);
      if (!(b1 > 0.0) || !(b2 > 0.0) || !(o1 > 0.0) || !(o2 > 0.0) || !(p1 > 0.0) || !(p2 > 0.0))
        continue;
      const double noise = NoiseBound(t, std::max({a0, a1, a2, b1, b2, o1, o2, p1, p2}));
      if (!(std::fabs((b1 - a1) - (b2 - a2)) <= noise)) continue;  // one plane across e
      // Its gradient along n: not 0 (the gradient of every plane parallel to the image's n
      // axis, e.g. all horizontal planes along rows for a camera without roll: two of them at
      // different heights pass the check above) and not that of the columns just outside it.
      const double grad = a2 - a1;
      if (!(std::fabs(grad) > noise)) continue;
      if (!(std::fabs((o2 - o1) - grad) > noise) || !(std::fabs((p2 - p1) - grad) > noise))
        continue;
      *slope = o * (b1 - a1);  // along +e
      return true;
    }
  }
  return false;
}

// The edge (u0, v0) -> (u0 + eu, v0 + ev) with the narrow-face slopes of both its pixels.
bool NarrowFaceConnects(const DisparityGrid& g, int u0, int v0, int eu, int ev,
                        const EdgeTolerance& t) {
  const int nu = ev, nv = eu;  // perpendicular
  const int u1 = u0 + eu, v1 = v0 + ev;
  double s[4];
  int n = 0;
  for (int side : {-1, 1}) {
    double slope;
    if (NarrowSlope(g, u0, v0, eu, ev, side * nu, side * nv, t, &slope)) s[n++] = slope;
    if (NarrowSlope(g, u1, v1, eu, ev, side * nu, side * nv, t, &slope)) s[n++] = slope;
  }
  if (n == 0) return false;
  for (int k = n; k < 4; ++k) s[k] = s[0];  // pad: repeats do not widen the interval
  const bool has_m1 = u0 - eu >= 0 && v0 - ev >= 0;
  const bool has_2 = u1 + eu < g.width() && v1 + ev < g.height();
  return EdgeConnected(g.at(u0 - eu, v0 - ev), g.at(u0, v0), g.at(u1, v1), g.at(u1 + eu, v1 + ev),
                       has_m1, has_2, {s[0], s[1], s[2], s[3]}, t);
}

// Faces one pixel across (docs/preprocessing.md, "Faces seen edge-on, one pixel across"): a box
// side seen within a degree or two of edge-on covers a single pixel column S between the
// surface it rises from (e.g. the floor) and the face it meets in a crease (e.g. the box's
// front). Its one sample lies far off the plane of at least one of them, so the excess test
// splits that edge, and no slope of S across can be measured (NarrowSlope needs two pixels).
// Along its length S is measurable.
// FaceBetween(g, su, sv, du, dv): is pixel S = (su, sv) such a face, hinged to A = S + e (e =
// (du, dv), A nearer) and rising from B = S - e? With n perpendicular to e:
//   - A and B are planes over three pixels each along e (secants within a footprint); S lies
//     behind A's plane by more than the allowance (the reason the edge split), not behind B,
//     and off B's line (S is not part of B) — or, with `foot`, on B's line but continuing the
//     column of a next pixel that is such a face (the row where the face meets B);
//   - along n, S and the next two pixels of its column are collinear (one plane) with a
//     gradient that is neither A's nor B's by more than a footprint (a face of its own: S's
//     column must run across the edge line's image, which needs the edge slanted in the image),
//     and the parallel edge of the next row fails the excess test too (its interior form, no
//     silhouette relaxation: the strip continues).
// A sliver of a surface rising from B and occluded by A gives the same samples (no sample
// sees whether S reaches A); measured in docs/preprocessing.md.
bool FaceBetween(const DisparityGrid& g, int su, int sv, int du, int dv, const EdgeTolerance& t,
                 bool foot) {
  // d(i, j): i steps along e from S (1: A, -1: B), j steps along n = (dv, du).
  auto d = [&](int i, int j) { return g.at(su + i * du + j * dv, sv + i * dv + j * du); };
  const double S = d(0, 0), A0 = d(1, 0), A1 = d(2, 0), A2 = d(3, 0);
  const double B0 = d(-1, 0), B1 = d(-2, 0), B2 = d(-3, 0);
  if (!(S > 0.0) || !(A0 > 0.0) || !(A1 > 0.0) || !(A2 > 0.0) || !(B0 > 0.0) || !(B1 > 0.0) ||
      !(B2 > 0.0))
    return false;
  const double big = std::max({S, A0, A1, A2, B0, B1, B2});
  const double noise = NoiseBound(t, big);
  const double allowed = AllowedExcess(t, S, A0, big);
  const double planar = PartOfAllowance(noise, allowed, kPlanar);
  // S and the next two pixels of its column on `side` are foreground and collinear (one plane).
  auto column_is_plane = [&](int side) {
    const double S1 = d(0, side), S2 = d(0, 2 * side);
    return S1 > 0.0 && S2 > 0.0 && std::fabs((S2 - S1) - (S1 - S)) <= noise;
  };
  const double sA = A1 - A0;
  if (!(std::fabs((A2 - A1) - sA) <= planar)) return false;         // A's plane
  if (!(std::fabs((B0 - B1) - (B1 - B2)) <= planar)) return false;  // B's plane
  if (!(S < A0 - sA - allowed)) return false;                       // behind A's plane
  if (!(S >= B0 - noise)) return false;                             // not behind B
  if (!(std::fabs(S - (2.0 * B0 - B1)) > planar)) {
    // S on B's line: a pixel of B, or the face's foot, the row where it meets B. The foot when
    // the next pixel of S's column is such a face (checked without this exception) and S
    // continues that column's line.
    if (!foot) return false;
    for (const int side : {1, -1}) {
      if (column_is_plane(side) && FaceBetween(g, su + side * dv, sv + side * du, du, dv, t, false))
        return true;
    }
    return false;
  }
  for (const int side : {1, -1}) {
    const double An = d(1, side), An1 = d(2, side), Bn = d(-1, side);
    if (!column_is_plane(side) || !(An > 0.0) || !(Bn > 0.0)) continue;
    const double S1 = d(0, side), grad = S1 - S;
    if (!(std::fabs((An - A0) - grad) > planar)) continue;  // not A's gradient along n
    if (!(std::fabs((Bn - B0) - grad) > planar)) continue;  // nor B's
    if (EdgeConnected(Bn, S1, An, An1, true, An1 > 0.0, {}, t)) continue;  // strip continues
    return true;
  }
  return false;
}

// The edge (u0, v0) -> (u0 + eu, v0 + ev): a crease where its farther pixel is such a face and
// the nearer one lies on A. Only this way round: S as the nearer pixel, hinged to a plane behind
// it and rising from one in front, is also every occluding contour's last pixel before the
// surface it hides (tried: 29-81 more jumps connected per 1024² teapot and tabletop reference).
bool EdgeOnFaceConnects(const DisparityGrid& g, int u0, int v0, int eu, int ev,
                        const EdgeTolerance& t) {
  const double a0 = g.at(u0, v0), a1 = g.at(u0 + eu, v0 + ev);
  return a0 < a1 ? FaceBetween(g, u0, v0, eu, ev, t, true)
                 : (a1 < a0 && FaceBetween(g, u0 + eu, v0 + ev, -eu, -ev, t, true));
}

}  // namespace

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

  const DisparityGrid grid(ref.disparity);
  for (int v = 0; v < H; ++v) {
    const float* d = ref.disparity[v];
    uint8_t* cr = seg.connect_right[v];
    for (int u = 0; u + 1 < W; ++u) {
      const bool has_m1 = u >= 1, has_2 = u + 2 < W;
      const bool excess_ok = DisparityEdgeConnected(has_m1 ? d[u - 1] : 0.0, d[u], d[u + 1],
                                                    has_2 ? d[u + 2] : 0.0, has_m1, has_2, tol_row);
      cr[u] = excess_ok;
      if (excess_ok && u >= 2 && u + 3 < W) {
        const double q[6] = {d[u - 2], d[u - 1], d[u], d[u + 1], d[u + 2], d[u + 3]};
        if (q[0] > 0.0 && q[1] > 0.0 && q[4] > 0.0 && q[5] > 0.0 && TwoSidedGapSplits(q, tol_row))
          cr[u] = 0;
      }
      if (cr[u] && u >= 3 && u + 4 < W) {
        const double q[8] = {d[u - 3], d[u - 2], d[u - 1], d[u],
                             d[u + 1], d[u + 2], d[u + 3], d[u + 4]};
        if (ContourGapSplits(q, tol_row)) cr[u] = 0;
      }
      // The second chances below are for edges the excess test failed, not for those the
      // two-sided test split (their own slopes, verified planar, show the gap).
      if (excess_ok) continue;
      if (!cr[u] && d[u] > 0.0f && d[u + 1] > 0.0f && !(grid.at(u - 1, v) > 0.0) &&
          !(grid.at(u + 2, v) > 0.0))
        cr[u] = ParallelPredicts(grid, u, v, u + 1, v, 0, 1, tol_row);
      if (!cr[u] && d[u] > 0.0f && d[u + 1] > 0.0f)
        cr[u] = NarrowFaceConnects(grid, u, v, 1, 0, tol_row);
      if (!cr[u] && d[u] > 0.0f && d[u + 1] > 0.0f)
        cr[u] = EdgeOnFaceConnects(grid, u, v, 1, 0, tol_row);
    }
  }
  // And along columns (row pointers so the inner loop runs along memory).
  for (int v = 0; v + 1 < H; ++v) {
    const float* dm1 = v >= 1 ? ref.disparity[v - 1] : nullptr;
    const float* d0 = ref.disparity[v];
    const float* d1 = ref.disparity[v + 1];
    const float* d2 = v + 2 < H ? ref.disparity[v + 2] : nullptr;
    // Two further rows each way for the two-sided extrapolation, three for contours.
    const float* dm2 = v >= 2 ? ref.disparity[v - 2] : nullptr;
    const float* d3 = v + 3 < H ? ref.disparity[v + 3] : nullptr;
    const float* dm3 = v >= 3 ? ref.disparity[v - 3] : nullptr;
    const float* d4 = v + 4 < H ? ref.disparity[v + 4] : nullptr;
    uint8_t* cd = seg.connect_down[v];
    for (int u = 0; u < W; ++u) {
      const bool excess_ok =
          DisparityEdgeConnected(dm1 ? dm1[u] : 0.0, d0[u], d1[u], d2 ? d2[u] : 0.0, dm1 != nullptr,
                                 d2 != nullptr, tol_col);
      cd[u] = excess_ok;
      if (excess_ok && dm2 != nullptr && d3 != nullptr) {
        const double q[6] = {dm2[u], dm1[u], d0[u], d1[u], d2[u], d3[u]};
        if (q[0] > 0.0 && q[1] > 0.0 && q[4] > 0.0 && q[5] > 0.0 && TwoSidedGapSplits(q, tol_col))
          cd[u] = 0;
      }
      if (cd[u] && dm3 != nullptr && d4 != nullptr) {
        const double q[8] = {dm3[u], dm2[u], dm1[u], d0[u], d1[u], d2[u], d3[u], d4[u]};
        if (ContourGapSplits(q, tol_col)) cd[u] = 0;
      }
      if (excess_ok) continue;
      if (!cd[u] && d0[u] > 0.0f && d1[u] > 0.0f && !(grid.at(u, v - 1) > 0.0) &&
          !(grid.at(u, v + 2) > 0.0))
        cd[u] = ParallelPredicts(grid, u, v, u, v + 1, 1, 0, tol_col);
      if (!cd[u] && d0[u] > 0.0f && d1[u] > 0.0f)
        cd[u] = NarrowFaceConnects(grid, u, v, 0, 1, tol_col);
      if (!cd[u] && d0[u] > 0.0f && d1[u] > 0.0f)
        cd[u] = EdgeOnFaceConnects(grid, u, v, 0, 1, tol_col);
    }
  }

  // Components, two raster passes (Rosenfeld-Pfaltz): each foreground pixel takes the
  // provisional label of its connected left or upper neighbour, or a new one; where both
  // connect, their labels are merged (union-find over provisional labels, the smaller the root).
  // A component's first raster pixel has no connected earlier neighbour, so it opens the
  // component's smallest provisional label, its root: numbering the roots in ascending order
  // gives dense labels in raster order of the first pixel.
  int* labels = seg.labels.ptr<int>(0);
  std::vector<int32_t> parent;
  std::vector<int> count;  // pixels per provisional label
  for (int v = 0; v < H; ++v) {
    const float* d = ref.disparity[v];
    const uint8_t* right = seg.connect_right[v];
    const uint8_t* down_above = v > 0 ? seg.connect_down[v - 1] : nullptr;
    int* row = labels + static_cast<size_t>(v) * W;
    const int* above = v > 0 ? row - W : nullptr;
    for (int u = 0; u < W; ++u) {
      if (!(d[u] > 0.0f)) {
        row[u] = -1;
        continue;
      }
      const int32_t left = u > 0 && right[u - 1] ? row[u - 1] : -1;
      const int32_t up = above != nullptr && down_above[u] ? above[u] : -1;
      if (left < 0 && up < 0) {
        row[u] = static_cast<int32_t>(parent.size());
        parent.push_back(row[u]);
        count.push_back(0);
      } else if (up < 0) {
        row[u] = left;
      } else {
        row[u] = up;
        if (left >= 0 && left != up) Union(parent, left, up);
      }
      ++count[row[u]];
    }
  }
  // Dense labels of the roots, in ascending order, and each component's size.
  std::vector<int> sizes;
  std::vector<int32_t> dense(parent.size(), -1);
  for (size_t p = 0; p < parent.size(); ++p) {
    const int32_t r = Find(parent, static_cast<int32_t>(p));
    if (r == static_cast<int32_t>(p)) {
      dense[p] = static_cast<int32_t>(sizes.size());
      sizes.push_back(0);
    } else {
      dense[p] = dense[r];  // r < p: numbered already
    }
    sizes[dense[p]] += count[p];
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
  // Every pixel's final label in one pass: provisional -> dense -> kept.
  for (size_t p = 0; p < parent.size(); ++p) dense[p] = remap[dense[p]];
  const int64_t N = int64_t{W} * H;
  for (int64_t i = 0; i < N; ++i)
    if (labels[i] >= 0) labels[i] = dense[labels[i]];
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
