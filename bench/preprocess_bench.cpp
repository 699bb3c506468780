// Preprocessing (segmentation, component meshes, normals, simplification) against the ground truth
// of the synthetic scenes. Two modes:
//   preprocess_bench            Google Benchmark timings (one core) of each stage at 256^2 / 1024^2
//   preprocess_bench --table    accuracy + timing table -> docs/results/preprocess.csv
//   preprocess_bench --simplify [path] [--append]
//                               both simplification paths on reference 0 of each scene (sizes
//                               from --sizes, default 256) -> docs/results/simplify.csv
//
// Ground truth per 4-neighbour edge between two pixels that both hit a surface
// (docs/preprocessing.md):
//   gap         the true surface along the image segment between the two pixel centres is
//               probed with sub-pixel rays (ProbeEdge) down to 2^-20 px; gap is the distance
//               between where pixel a's sheet of surface ends and pixel b's begins (0 when the
//               surface is continuous there, however steep or folded; sub-pixel cracks, windows
//               and slivers between the two sheets are skipped: no sample can see them);
//   jump        gap > kJumpFactor footprints (z/f of the nearer pixel): must split;
//   continuous  otherwise; contact when the two pixels' object ids differ (an object resting on
//               another: reported, not scored — a split there is harmless, a connection there is
//               physically right);
//   crease      continuous, same object, true normals differing by > kCreaseDeg: must stay
//               connected (counted separately).
// --old-truth scores against the former centre-distance truth instead (continuous iff the two
// true points are within kJumpFactor x footprint / |cos| of the true normal to the ray), which
// called grazing occlusions continuous (docs/preprocessing.md).
#include <benchmark/benchmark.h>
#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <fstream>
#include <memory>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/rgbd.hpp>
#include <string>
#include <vector>

#include "core/mesh.h"
#include "core/segment.h"
#include "core/simplify.h"
#include "core/simplify_cgal.h"
#include "core/synth/ground_truth.h"
#include "core/synth/scenes.h"

namespace relight {
namespace {

constexpr double kJumpFactor = 3.0;
constexpr double kCreaseDeg = 20.0;
const TrueEdgeCriteria kCriteria{kJumpFactor, kCreaseDeg};
constexpr double kBandFootprints = 1.0;  // f1_outside_band: |gap - kJumpFactor| <= this
constexpr double kProbeTau = 0.25;       // probe resolution, in near pixel footprints
bool g_old_truth = false;                // --old-truth: the centre-distance truth (no probes)
double g_epsilon = SegmentationOptions{}.epsilon;         // --epsilon X
double g_spacings = SegmentationOptions{}.jump_spacings;  // --spacings K
std::vector<std::string> g_scenes;                        // --scenes teapot (default: all)
bool g_opencv = true;  // --no-opencv skips the RgbdNormals columns (NaN)
int g_dump = 0;        // --dump N: print up to N misclassified edges per reference (stderr)
std::vector<int> g_sizes = {256, 1024};  // --sizes 256
bool g_sizes_given = false;
bool g_append = false;  // --append: --simplify adds rows, no header
// --crop SCENE RES REF U V R: print the disparity (x1e4), object ids and the segmenter's
// connections of the (2R+1)^2 pixels around (U, V) of one reference (a reading aid for --dump).
struct Crop {
  std::string scene;
  int res = 0, ref = 0, u = 0, v = 0, r = 0;
};
std::vector<Crop> g_crops;
constexpr double kCgalKeep = 0.10;            // SimplifyCgal keep ratio of the fixed-ratio rows
constexpr double kGridErrorFootprints = 1.0;  // SimplifyGrid bound: FootprintErrorBound(ref, k)

// Stage times are this thread's CPU time (the machine is shared: wall time counts other users).
struct CpuClock {
  using time_point = double;  // ms
  static time_point now() {
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
  }
};
double Ms(double a, double b) { return b - a; }

struct Percentiles {
  double median = NAN, p95 = NAN;
  size_t n = 0;
};
Percentiles Stats(std::vector<double> v) {
  Percentiles p;
  p.n = v.size();
  if (v.empty()) return p;
  std::sort(v.begin(), v.end());
  p.median = v[v.size() / 2];
  p.p95 = v[std::min(v.size() - 1, size_t(0.95 * v.size()))];
  return p;
}

double AngleDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b)) * 180.0 / M_PI;
}

// The sub-pixel probe of an edge and its classes: ProbeEdge / ClassifyTrueEdge
// (core/synth/ground_truth.h).

struct RefCase {
  std::string scene;
  int res;
  int index;
  ReferenceImage ref;
  std::shared_ptr<const GroundTruth> gt;  // the scene's tracer, for sub-pixel probes
};

std::vector<RefCase> LoadCases(const std::vector<std::string>& scenes,
                               const std::vector<int>& sizes, int refs) {
  std::vector<RefCase> out;
  for (const std::string& name : scenes) {
    auto scene = MakeScene(name);
    if (!scene.ok()) {
      std::fprintf(stderr, "scene %s: %s\n", name.c_str(),
                   std::string(scene.status().message()).c_str());
      continue;
    }
    auto created = GroundTruth::Create(*scene);
    if (!created.ok()) {
      std::fprintf(stderr, "ground truth %s: %s\n", name.c_str(),
                   std::string(created.status().message()).c_str());
      continue;
    }
    auto gt = std::make_shared<const GroundTruth>(*std::move(created));
    for (int res : sizes) {
      const std::vector<Camera> cams = ReferenceCameras(*scene, refs, res, res);
      for (int i = 0; i < int(cams.size()); ++i)
        out.push_back({name, res, i, gt->RenderReference(cams[i]), gt});
    }
  }
  return out;
}

// Camera-frame normals of an RgbdNormals method on the reference's depth, oriented to the camera.
// *ms: this thread's CPU time of the method's call alone (RunTable sets OpenCV to one thread);
// the conversion of disparity to its input (depth, 3D points) and initialize() are not counted.
cv::Mat3f OpenCvNormals(const ReferenceImage& ref, int method, double* ms) {
  const int H = ref.height(), W = ref.width();
  cv::Mat1f depth(H, W);
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const float d = ref.disparity(v, u);
      depth(v, u) = d > 0 ? 1.0f / d : 0.0f;
    }
  cv::Mat Kf;
  cv::Mat(cv::Matx33d(ref.camera.K()(0, 0), ref.camera.K()(0, 1), ref.camera.K()(0, 2), 0,
                      ref.camera.K()(1, 1), ref.camera.K()(1, 2), 0, 0, 1))
      .convertTo(Kf, CV_32F);
  cv::rgbd::RgbdNormals normals;
  normals.setRows(H);
  normals.setCols(W);
  normals.setK(Kf);
  normals.setWindowSize(5);
  normals.setMethod(method);
  cv::Mat out;
  if (method == cv::rgbd::RgbdNormals::RGBD_NORMALS_METHOD_LINEMOD) {
    // LINEMOD wants 16-bit depth in millimetres (FIELD-NOTES); the scenes are in metres.
    cv::Mat1w mm(H, W);
    for (int v = 0; v < H; ++v)
      for (int u = 0; u < W; ++u)
        mm(v, u) = cv::saturate_cast<uint16_t>(std::lround(depth(v, u) * 1000.0));
    normals.setDepth(CV_32F);
    normals.initialize();
    const double t0 = CpuClock::now();
    normals(mm, out);
    *ms = Ms(t0, CpuClock::now());
  } else {
    cv::Mat points;
    cv::rgbd::depthTo3d(depth, Kf, points);
    normals.setDepth(CV_32F);
    normals.initialize();
    const double t0 = CpuClock::now();
    normals(points, out);
    *ms = Ms(t0, CpuClock::now());
  }
  cv::Mat3f n;
  out.convertTo(n, CV_32FC3);
  return n;
}

struct Row {
  RefCase* c;
  long tp = 0, fp = 0, fn = 0, tn = 0, contact = 0, contact_split = 0, crease = 0, crease_split = 0;
  long small_gap = 0, small_gap_split = 0;  // true gaps of (0, kJumpFactor] footprints
  // Edges whose true gap is within kBandFootprints of kJumpFactor footprints (either verdict is
  // within the resolution of pixel-centre samples), and the verdicts among them.
  long band = 0, band_tp = 0, band_fp = 0, band_fn = 0;
  long hist[8] = {}, hist_split[8] = {};
  long relabel_cont = 0, relabel_jump = 0;  // edges the old truth called jump / continuous
  Percentiles ours_int, ours_all, ours_bnd;
  Percentiles cv_int[3], cv_all[3], cv_bnd[3];
  double cv_ms[3] = {NAN, NAN, NAN};  // LINEMOD, FALS, SRI: one thread, CPU ms
  double seg_ms = 0, mesh_ms = 0, normals_ms = 0;
  size_t tri_full = 0, tri_grid = 0;
  double grid_bound = 0, grid_error = 0, grid_ms = 0;
  int components = 0;
};

Row Evaluate(RefCase& c) {
  Row row;
  row.c = &c;
  const ReferenceImage& ref = c.ref;
  const int W = ref.width(), H = ref.height();
  const Camera& cam = ref.camera;
  // Preprocess, timed per stage (one thread).
  const auto t0 = CpuClock::now();
  SegmentationOptions so;
  so.epsilon = g_epsilon;
  so.jump_spacings = g_spacings;
  const Segmentation seg = Segment(ref, so);
  const auto t1 = CpuClock::now();
  const ComponentMesh mesh = BuildComponentMesh(ref, seg);
  const auto t2 = CpuClock::now();
  const cv::Mat3f normals = EstimateNormals(ref, seg, mesh);
  const auto t3 = CpuClock::now();
  row.seg_ms = Ms(t0, t1);
  row.mesh_ms = Ms(t1, t2);
  row.normals_ms = Ms(t2, t3);
  row.components = seg.num_components();
  row.tri_full = mesh.num_triangles();

  // Ground truth points and edge classes.
  std::vector<Eigen::Vector3d> X(size_t(W) * H);
  std::vector<Eigen::Vector3d> N(size_t(W) * H);
  std::vector<double> zs;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const float d = ref.disparity(v, u);
      if (!(d > 0)) continue;
      X[size_t(v) * W + u] = cam.Backproject(u, v, d);
      const cv::Vec3f n = ref.normals(v, u);
      N[size_t(v) * W + u] = Eigen::Vector3d(n[0], n[1], n[2]);
      zs.push_back(1.0 / d);
    }
  std::sort(zs.begin(), zs.end());
  const double f = cam.focal_pixels();
  cv::Mat1b near_boundary = cv::Mat1b::ones(H, W);  // 0 at pixels touching a discontinuity
  auto spacing = [&](size_t i, int u, int v) {
    const Eigen::Vector3d ray = (X[i] - cam.center()).normalized();
    const double cosang = std::max(std::fabs(N[i].dot(ray)), std::cos(89.4 * M_PI / 180));
    return (1.0 / ref.disparity(v, u)) / f / cosang;
  };
  // True hits of the pixel centres (triangle ids) and the sub-pixel probe of every edge between
  // two foreground pixels that do not lie on one triangle (a triangle's image is convex: the
  // segment between two centres on it stays on it). probe_*: gap in scene units, +inf when the
  // segment crosses background, NaN when not probed (background pixel).
  std::vector<TrueHit> hits(size_t(W) * H);
  cv::Mat1f probe_right(H, W, NAN), probe_down(H, W, NAN);
  cv::Mat1i probe_rays(H, W, 0);
  tbb::parallel_for(0, H, [&](int v) {
    for (int u = 0; u < W; ++u) hits[size_t(v) * W + u] = c.gt->TracePixel(cam, u, v);
  });
  tbb::parallel_for(0, H, [&](int v) {
    for (int u = 0; u < W; ++u) {
      const TrueHit& a = hits[size_t(v) * W + u];
      if (!a.hit) continue;
      for (int dir = 0; dir < 2; ++dir) {
        const int u1 = u + (dir == 0), v1 = v + (dir == 1);
        if (u1 >= W || v1 >= H) continue;
        const TrueHit& b = hits[size_t(v1) * W + u1];
        if (!b.hit) continue;
        float gap = 0.0f;
        if (a.object_index != b.object_index || a.triangle != b.triangle) {
          const double fp = std::min(a.t, b.t) / f;
          const EdgeProbe pr = ProbeEdge(*c.gt, cam, Eigen::Vector2d(u, v), a,
                                         Eigen::Vector2d(u1, v1), b, kProbeTau * fp);
          gap = float(pr.sheet_gap);
          probe_rays(v, u) += pr.rays;
        }
        (dir == 0 ? probe_right : probe_down)(v, u) = gap;
      }
    }
  });
  auto classify = [&](int u0, int v0, int u1, int v1, bool connected) {
    const size_t a = size_t(v0) * W + u0, b = size_t(v1) * W + u1;
    const bool fa = ref.disparity(v0, u0) > 0, fb = ref.disparity(v1, u1) > 0;
    if (!fa || !fb) {
      if (fa != fb) near_boundary(v0, u0) = near_boundary(v1, u1) = 0;
      return;
    }
    const double dist = (X[a] - X[b]).norm();
    const double lim = kJumpFactor * std::max(spacing(a, u0, v0), spacing(b, u1, v1));
    const bool old_continuous = dist <= lim;
    const double fp_near = std::min(1.0 / ref.disparity(v0, u0), 1.0 / ref.disparity(v1, u1)) / f;
    const double gap = (u1 > u0 ? probe_right : probe_down)(v0, u0);
    const double gap_fp = std::isnan(gap) ? 0.0 : gap / fp_near;
    const bool same_object = ref.object_id(v0, u0) == ref.object_id(v1, u1);
    const double nang = AngleDeg(N[a], N[b]);
    // The probe truth's classes (ClassifyTrueEdge): jump, contact, crease, continuous.
    const TrueEdgeClass cls = ClassifyTrueEdge(gap_fp, same_object, nang, kCriteria);
    const bool continuous = g_old_truth ? old_continuous : cls != TrueEdgeClass::kJump;
    if (!continuous || !same_object) near_boundary(v0, u0) = near_boundary(v1, u1) = 0;
    if (continuous && !same_object) {
      ++row.contact;
      row.contact_split += !connected;
      return;
    }
    // A real gap below kJumpFactor footprints (scored as continuous).
    if (continuous && gap_fp > 0) {
      ++row.small_gap;
      row.small_gap_split += !connected;
    }
    if (g_dump > 0 && (continuous == !connected)) {
      static int dumped = 0;
      static const RefCase* last = nullptr;
      if (last != &c) dumped = 0, last = &c;
      if (dumped++ < g_dump) {
        const int du = u1 - u0, dv = v1 - v0;
        auto dd = [&](int k) {
          const int uu = u0 + k * du, vv = v0 + k * dv;
          return (uu >= 0 && uu < W && vv >= 0 && vv < H) ? double(ref.disparity(vv, uu)) : -1.0;
        };
        auto cosr = [&](size_t i) {
          return std::fabs(N[i].dot((X[i] - cam.center()).normalized()));
        };
        // Depth profile along the segment, (z(t) - z0) in near footprints, t = 0, 1/8 .. 1.
        char prof[256];
        int len = 0;
        for (int k = 0; k <= 8; ++k) {
          const TrueHit h =
              c.gt->Trace(cam.center(), cam.Ray(u0 + du * k / 8.0, v0 + dv * k / 8.0));
          len += std::snprintf(prof + len, sizeof(prof) - len, k ? " %.2g" : "%.2g",
                               h.hit ? (h.t - 1.0 / ref.disparity(v0, u0)) / fp_near : NAN);
          if (h.hit && h.object_id != ref.object_id(v0, u0))
            len += std::snprintf(prof + len, sizeof(prof) - len, "o%d", h.object_id);
        }
        std::fprintf(stderr,
                     "%s %s %d %d %s (%d,%d)%c d=[%.6g | %.6g %.6g %.6g %.6g | %.6g] cos=%.3f/%.3f "
                     "nang=%.1f dist/fp=%.3g old=%s gap/fp=%.3g prof=[%s]\n",
                     continuous ? "FP" : "FN", c.scene.c_str(), c.res, c.index,
                     continuous ? "cont" : "jump", u0, v0, du ? 'r' : 'd', dd(-2), dd(-1), dd(0),
                     dd(1), dd(2), dd(3), cosr(a), cosr(b), nang, dist / fp_near,
                     old_continuous ? "cont" : "jump", gap_fp, prof);
      }
    }
    {
      static const double edges_[] = {0, 1, 2, 3, 4, 6, 10, 1e300};
      int bin = 0;
      if (gap_fp > 0) {
        bin = 1;
        while (bin < 7 && gap_fp > edges_[bin]) ++bin;
      }
      ++row.hist[bin];
      row.hist_split[bin] += !connected;
    }
    if (std::fabs(gap_fp - kJumpFactor) <= kBandFootprints) {
      ++row.band;
      if (continuous)
        row.band_fp += !connected;
      else
        ++(connected ? row.band_fn : row.band_tp);
    }
    if (old_continuous != continuous) ++(continuous ? row.relabel_cont : row.relabel_jump);
    if (!continuous) {
      connected ? ++row.fn : ++row.tp;
    } else {
      connected ? ++row.tn : ++row.fp;
      // A crease is continuous with no gap at all (ClassifyTrueEdge); the old truth had no
      // probe and labelled every continuous edge with differing normals.
      const bool crease = g_old_truth ? nang > kCreaseDeg : cls == TrueEdgeClass::kCrease;
      if (crease) {
        ++row.crease;
        row.crease_split += !connected;
      }
    }
  };
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      if (u + 1 < W) classify(u, v, u + 1, v, seg.connect_right(v, u));
      if (v + 1 < H) classify(u, v, u, v + 1, seg.connect_down(v, u));
    }
  // Distance (px) to the nearest discontinuity pixel.
  cv::Mat1f dist;
  cv::distanceTransform(near_boundary, dist, cv::DIST_L2, 3);

  // Normal errors: ours (world) and OpenCV's (camera frame -> world).
  const int methods[3] = {cv::rgbd::RgbdNormals::RGBD_NORMALS_METHOD_LINEMOD,
                          cv::rgbd::RgbdNormals::RGBD_NORMALS_METHOD_FALS,
                          cv::rgbd::RgbdNormals::RGBD_NORMALS_METHOD_SRI};
  cv::Mat3f cvn[3];
  for (int m = 0; m < 3; ++m)
    cvn[m] = g_opencv ? OpenCvNormals(ref, methods[m], &row.cv_ms[m])
                      : cv::Mat3f(H, W, cv::Vec3f(NAN, NAN, NAN));
  const Eigen::Matrix3d Rt = cam.R().transpose();
  std::vector<double> e_int, e_all, e_bnd, c_int[3], c_all[3], c_bnd[3];
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      if (!(ref.disparity(v, u) > 0)) continue;
      const size_t i = size_t(v) * W + u;
      const cv::Vec3f n = normals(v, u);
      const double e = AngleDeg(Eigen::Vector3d(n[0], n[1], n[2]), N[i]);
      const bool interior = dist(v, u) >= 2.0f;
      e_all.push_back(e);
      (interior ? e_int : e_bnd).push_back(e);
      const Eigen::Vector3d to_cam = (cam.center() - X[i]).normalized();
      for (int m = 0; m < 3; ++m) {
        const cv::Vec3f q = cvn[m](v, u);
        Eigen::Vector3d w = Rt * Eigen::Vector3d(q[0], q[1], q[2]);
        double ce = 180.0;  // invalid (NaN / zero) normals count as the worst error
        if (w.allFinite() && w.norm() > 0) {
          if (w.dot(to_cam) < 0) w = -w;
          ce = AngleDeg(w, N[i]);
        }
        c_all[m].push_back(ce);
        (interior ? c_int[m] : c_bnd[m]).push_back(ce);
      }
    }
  row.ours_int = Stats(e_int);
  row.ours_all = Stats(e_all);
  row.ours_bnd = Stats(e_bnd);
  for (int m = 0; m < 3; ++m) {
    row.cv_int[m] = Stats(c_int[m]);
    row.cv_all[m] = Stats(c_all[m]);
    row.cv_bnd[m] = Stats(c_bnd[m]);
  }
  // Fast simplifier at k footprints, the scene's bound (FootprintErrorBound); grid_bound is its
  // cap (k footprints at the 5th percentile of depth).
  const GridErrorBound grid_bound = FootprintErrorBound(ref, kGridErrorFootprints);
  row.grid_bound = grid_bound.max_error;
  const auto s0 = CpuClock::now();
  const ComponentMesh grid = SimplifyGrid(mesh, seg, ref, grid_bound);
  const auto s1 = CpuClock::now();
  row.grid_ms = Ms(s0, s1);
  row.tri_grid = grid.num_triangles();
  row.grid_error = grid.max_error;
  return row;
}

int RunTable(const std::string& path) {
  cv::setNumThreads(0);  // OpenCV on this thread only: its times are this thread's CPU time
  std::vector<RefCase> cases = LoadCases(g_scenes.empty() ? SceneNames() : g_scenes, g_sizes, 4);
  std::ofstream out(path);
  if (!out) {
    std::fprintf(stderr, "cannot write %s\n", path.c_str());
    return 1;
  }
  out << "scene,resolution,reference,components,split_tp,split_fp,split_fn,precision,recall,f1,"
         "contact_edges,contact_split,crease_edges,crease_split,"
         "ours_med_interior,ours_p95_interior,ours_med_all,ours_p95_all,ours_med_boundary,ours_p95_"
         "boundary,"
         "linemod_med_interior,linemod_p95_interior,linemod_med_boundary,linemod_p95_boundary,"
         "fals_med_interior,fals_p95_interior,fals_med_boundary,fals_p95_boundary,"
         "sri_med_interior,sri_p95_interior,sri_med_boundary,sri_p95_boundary,"
         "segment_ms,mesh_ms,normals_ms,preprocess_ms,triangles_full,grid_bound,triangles_grid,"
         "grid_error,grid_ms,linemod_ms,fals_ms,sri_ms,small_gap_edges,small_gap_split,"
         "band_edges,f1_outside_band\n";
  for (RefCase& c : cases) {
    const Row r = Evaluate(c);
    const double prec = r.tp + r.fp ? double(r.tp) / (r.tp + r.fp) : 1.0;
    const double rec = r.tp + r.fn ? double(r.tp) / (r.tp + r.fn) : 1.0;
    const double f1 = prec + rec > 0 ? 2 * prec * rec / (prec + rec) : 0.0;
    // The same without the edges whose true gap is within 1 footprint of the criterion.
    const long btp = r.tp - r.band_tp, bfp = r.fp - r.band_fp, bfn = r.fn - r.band_fn;
    const double bprec = btp + bfp ? double(btp) / (btp + bfp) : 1.0;
    const double brec = btp + bfn ? double(btp) / (btp + bfn) : 1.0;
    const double f1_band = bprec + brec > 0 ? 2 * bprec * brec / (bprec + brec) : 0.0;
    char buf[4096];
    std::snprintf(
        buf, sizeof(buf),
        "%s,%d,%d,%d,%ld,%ld,%ld,%.4f,%.4f,%.4f,%ld,%ld,%ld,%ld,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,"
        "%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.2f,%.2f,%.2f,%.2f,%zu,%.3g,%"
        "zu,"
        "%.3g,%.2f,%.2f,%.2f,%.2f,%ld,%ld,%ld,%.4f\n",
        c.scene.c_str(), c.res, c.index, r.components, r.tp, r.fp, r.fn, prec, rec, f1, r.contact,
        r.contact_split, r.crease, r.crease_split, r.ours_int.median, r.ours_int.p95,
        r.ours_all.median, r.ours_all.p95, r.ours_bnd.median, r.ours_bnd.p95, r.cv_int[0].median,
        r.cv_int[0].p95, r.cv_bnd[0].median, r.cv_bnd[0].p95, r.cv_int[1].median, r.cv_int[1].p95,
        r.cv_bnd[1].median, r.cv_bnd[1].p95, r.cv_int[2].median, r.cv_int[2].p95,
        r.cv_bnd[2].median, r.cv_bnd[2].p95, r.seg_ms, r.mesh_ms, r.normals_ms,
        r.seg_ms + r.mesh_ms + r.normals_ms, r.tri_full, r.grid_bound, r.tri_grid, r.grid_error,
        r.grid_ms, r.cv_ms[0], r.cv_ms[1], r.cv_ms[2], r.small_gap, r.small_gap_split, r.band,
        f1_band);
    out << buf;
    std::fputs(buf, stdout);
    if (g_dump > 0) {
      // Split / all scored edges per true gap, footprints: 0, (0,1], (1,2], (2,3], (3,4], (4,6],
      // (6,10], > 10.
      std::fprintf(stderr, "gaps %s %d %d:", c.scene.c_str(), c.res, c.index);
      for (int k = 0; k < 8; ++k) std::fprintf(stderr, " %ld/%ld", r.hist_split[k], r.hist[k]);
      std::fprintf(stderr, "\n");
    }
    if (!g_old_truth)
      std::fprintf(
          stderr,
          "%s %d %d: small gaps %ld (split %ld); vs old truth: cont->jump %ld, jump->cont %ld\n",
          c.scene.c_str(), c.res, c.index, r.small_gap, r.small_gap_split, r.relabel_jump,
          r.relabel_cont);
    std::fflush(stdout);
  }
  return 0;
}

// --crop: one pixel per cell, "dddd.d" = disparity x 1e4 ("   bg  " background), then the
// connection to the right ('-' connected, '|' split) and below (row of 'v' connected / '.' split).
int RunCrops() {
  for (const Crop& k : g_crops) {
    std::vector<RefCase> cases = LoadCases({k.scene}, {k.res}, 4);  // the table's cameras
    if (int(cases.size()) <= k.ref) return 1;
    const ReferenceImage& ref = cases[k.ref].ref;
    SegmentationOptions so;
    so.epsilon = g_epsilon;
    so.jump_spacings = g_spacings;
    const Segmentation seg = Segment(ref, so);
    const int W = ref.width(), H = ref.height();
    std::printf("%s %d ref %d around (%d,%d), f = %.2f px\n      ", k.scene.c_str(), k.res, k.ref,
                k.u, k.v, ref.camera.focal_pixels());
    for (int u = k.u - k.r; u <= k.u + k.r; ++u) std::printf("%7d   ", u);
    std::printf("\n");
    for (int v = std::max(0, k.v - k.r); v <= std::min(H - 1, k.v + k.r); ++v) {
      std::printf("%5d ", v);
      for (int u = k.u - k.r; u <= k.u + k.r; ++u) {
        if (u < 0 || u >= W) {
          std::printf("          ");
          continue;
        }
        const float d = ref.disparity(v, u);
        if (d > 0)
          std::printf("%7.1f", d * 1e4);
        else
          std::printf("   bg  ");
        std::printf("o%d%c", ref.object_id(v, u),
                    u + 1 < W ? (seg.connect_right(v, u) ? '-' : '|') : ' ');
      }
      std::printf("\n      ");
      for (int u = k.u - k.r; u <= k.u + k.r; ++u)
        std::printf("    %c     ",
                    u >= 0 && u < W && v + 1 < H ? (seg.connect_down(v, u) ? 'v' : '.') : ' ');
      std::printf("\n");
    }
  }
  return 0;
}

// ---- Both simplification paths, one reference per scene and size -------------------------
// Rows: grid (SimplifyGrid at FootprintErrorBound(ref, kGridErrorFootprints)), cgal (SimplifyCgal
// at kCgalKeep), cgal_matched (SimplifyCgal at the grid's triangle count). reported_error is the
// mesh's own max_error (grid: ray-distance bound; cgal: measured); measured_error is
// MaxDistanceToSimplified for all three (largest distance of a full vertex to its component's
// simplified triangles). Times are this thread's CPU ms; measure_ms is the measurement's.
int RunSimplify(const std::string& path) {
  std::vector<RefCase> cases = LoadCases(g_scenes.empty() ? SceneNames() : g_scenes,
                                         g_sizes_given ? g_sizes : std::vector<int>{256}, 1);
  const bool header = !g_append || !std::ifstream(path).good();
  std::ofstream out(path, g_append ? std::ios::app : std::ios::trunc);
  if (!out) {
    std::fprintf(stderr, "cannot write %s\n", path.c_str());
    return 1;
  }
  if (header)
    out << "scene,resolution,reference,method,keep_ratio,footprint,triangles_full,triangles,"
           "reported_error,measured_error,ms,measure_ms\n";
  for (RefCase& c : cases) {
    const Segmentation seg = Segment(c.ref);
    const ComponentMesh mesh = BuildComponentMesh(c.ref, seg);
    std::vector<double> zs;
    for (int v = 0; v < c.ref.height(); ++v)
      for (int u = 0; u < c.ref.width(); ++u)
        if (c.ref.disparity(v, u) > 0) zs.push_back(1.0 / c.ref.disparity(v, u));
    std::sort(zs.begin(), zs.end());
    const double footprint = zs.empty() ? 0.0 : zs[zs.size() / 2] / c.ref.camera.focal_pixels();
    auto emit = [&](const char* method, const ComponentMesh& simp, double keep, double ms) {
      const double m0 = CpuClock::now();
      const StatusOr<double> measured = MaxDistanceToSimplified(mesh, simp);
      const double m1 = CpuClock::now();
      if (!measured.ok())
        std::fprintf(stderr, "%s %s: %s\n", c.scene.c_str(), method,
                     std::string(measured.status().message()).c_str());
      char buf[512];
      std::snprintf(buf, sizeof(buf), "%s,%d,%d,%s,%.4f,%.4g,%zu,%zu,%.4g,%.4g,%.1f,%.1f\n",
                    c.scene.c_str(), c.res, c.index, method, keep, footprint, mesh.num_triangles(),
                    simp.num_triangles(), simp.max_error, measured.ok() ? *measured : NAN, ms,
                    Ms(m0, m1));
      out << buf;
      std::fputs(buf, stdout);
      std::fflush(stdout);
    };
    const double tri = std::max<double>(1.0, double(mesh.num_triangles()));
    const double g0 = CpuClock::now();
    const ComponentMesh grid =
        SimplifyGrid(mesh, seg, c.ref, FootprintErrorBound(c.ref, kGridErrorFootprints));
    const double g1 = CpuClock::now();
    emit("grid", grid, double(grid.num_triangles()) / tri, Ms(g0, g1));
    for (const auto& [method, keep] :
         {std::pair<const char*, double>{"cgal", kCgalKeep},
          std::pair<const char*, double>{"cgal_matched", double(grid.num_triangles()) / tri}}) {
      const double c0 = CpuClock::now();
      const StatusOr<ComponentMesh> cgal = SimplifyCgal(mesh, keep);
      const double c1 = CpuClock::now();
      if (!cgal.ok()) {
        std::fprintf(stderr, "%s %s: %s\n", c.scene.c_str(), method,
                     std::string(cgal.status().message()).c_str());
        continue;
      }
      emit(method, *cgal, keep, Ms(c0, c1));
    }
  }
  return 0;
}

// ---- Google Benchmark: one core, per stage -------------------------------------------------
const ReferenceImage& CachedReference(const std::string& scene, int res) {
  static std::vector<RefCase> cache;
  for (RefCase& c : cache)
    if (c.scene == scene && c.res == res) return c.ref;
  std::vector<RefCase> one = LoadCases({scene}, {res}, 1);
  cache.push_back(one.at(0));
  return cache.back().ref;
}

void BM_Segment(benchmark::State& st, const char* scene, int res) {
  const ReferenceImage& ref = CachedReference(scene, res);
  for (auto _ : st) benchmark::DoNotOptimize(Segment(ref));
}
void BM_Mesh(benchmark::State& st, const char* scene, int res) {
  const ReferenceImage& ref = CachedReference(scene, res);
  const Segmentation seg = Segment(ref);
  for (auto _ : st) benchmark::DoNotOptimize(BuildComponentMesh(ref, seg));
}
void BM_Normals(benchmark::State& st, const char* scene, int res) {
  const ReferenceImage& ref = CachedReference(scene, res);
  const Segmentation seg = Segment(ref);
  const ComponentMesh mesh = BuildComponentMesh(ref, seg);
  for (auto _ : st) benchmark::DoNotOptimize(EstimateNormals(ref, seg, mesh));
}
void BM_Preprocess(benchmark::State& st, const char* scene, int res) {
  const ReferenceImage& ref = CachedReference(scene, res);
  for (auto _ : st) benchmark::DoNotOptimize(Preprocess(ref));
}
void BM_SimplifyGrid(benchmark::State& st, const char* scene, int res) {
  const ReferenceImage& ref = CachedReference(scene, res);
  const PreprocessedReference pre = Preprocess(ref);
  const GridErrorBound bound = FootprintErrorBound(ref, 1.0);
  size_t tris = 0;
  for (auto _ : st) tris = SimplifyGrid(pre.mesh, pre.segmentation, ref, bound).num_triangles();
  st.counters["triangles_full"] = double(pre.mesh.num_triangles());
  st.counters["triangles"] = double(tris);
}

void BM_SimplifyCgal(benchmark::State& st, const char* scene, int res) {
  const ReferenceImage& ref = CachedReference(scene, res);
  const PreprocessedReference pre = Preprocess(ref);
  size_t tris = 0;
  for (auto _ : st) {
    const StatusOr<ComponentMesh> simp = SimplifyCgal(pre.mesh, kCgalKeep);
    if (!simp.ok()) {
      st.SkipWithError(std::string(simp.status().message()).c_str());
      break;
    }
    tris = simp->num_triangles();
  }
  st.counters["triangles_full"] = double(pre.mesh.num_triangles());
  st.counters["triangles"] = double(tris);
}

}  // namespace
}  // namespace relight

int main(int argc, char** argv) {
  for (int i = 1; i + 1 < argc; ++i) {
    if (std::strcmp(argv[i], "--epsilon") == 0) relight::g_epsilon = std::atof(argv[i + 1]);
    if (std::strcmp(argv[i], "--spacings") == 0) relight::g_spacings = std::atof(argv[i + 1]);
    if (std::strcmp(argv[i], "--dump") == 0) relight::g_dump = std::atoi(argv[i + 1]);
    if (std::strcmp(argv[i], "--sizes") == 0) {
      relight::g_sizes = {std::atoi(argv[i + 1])};
      relight::g_sizes_given = true;
    }
    if (std::strcmp(argv[i], "--scenes") == 0) relight::g_scenes = {argv[i + 1]};
    if (std::strcmp(argv[i], "--crop") == 0 && i + 6 < argc)
      relight::g_crops.push_back({argv[i + 1], std::atoi(argv[i + 2]), std::atoi(argv[i + 3]),
                                  std::atoi(argv[i + 4]), std::atoi(argv[i + 5]),
                                  std::atoi(argv[i + 6])});
  }
  if (!relight::g_crops.empty()) return relight::RunCrops();
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--no-opencv") == 0) relight::g_opencv = false;
    if (std::strcmp(argv[i], "--old-truth") == 0) relight::g_old_truth = true;
    if (std::strcmp(argv[i], "--append") == 0) relight::g_append = true;
  }
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--simplify") == 0) {
      const std::string path = i + 1 < argc && argv[i + 1][0] != '-'
                                   ? argv[i + 1]
                                   : std::string(RELIGHT_SOURCE_DIR) + "/docs/results/simplify.csv";
      return relight::RunSimplify(path);
    }
  }
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--table") == 0) {
      const std::string path =
          i + 1 < argc && argv[i + 1][0] != '-'
              ? argv[i + 1]
              : std::string(RELIGHT_SOURCE_DIR) + "/docs/results/preprocess.csv";
      return relight::RunTable(path);
    }
  }
  using namespace relight;
  for (const char* scene : {"teapot", "maze", "tabletop"})
    for (int res : {256, 1024}) {
      const std::string tag = std::string(scene) + "/" + std::to_string(res);
      benchmark::RegisterBenchmark(("Segment/" + tag).c_str(), BM_Segment, scene, res)
          ->Unit(benchmark::kMillisecond);
      benchmark::RegisterBenchmark(("Mesh/" + tag).c_str(), BM_Mesh, scene, res)
          ->Unit(benchmark::kMillisecond);
      benchmark::RegisterBenchmark(("Normals/" + tag).c_str(), BM_Normals, scene, res)
          ->Unit(benchmark::kMillisecond);
      benchmark::RegisterBenchmark(("Preprocess/" + tag).c_str(), BM_Preprocess, scene, res)
          ->Unit(benchmark::kMillisecond);
      benchmark::RegisterBenchmark(("SimplifyGrid/" + tag).c_str(), BM_SimplifyGrid, scene, res)
          ->Unit(benchmark::kMillisecond);
      // CGAL at 1024^2 takes ~40 s per run (FIELD-NOTES): 256^2 only.
      if (res == 256)
        benchmark::RegisterBenchmark(("SimplifyCgal/" + tag).c_str(), BM_SimplifyCgal, scene, res)
            ->Unit(benchmark::kMillisecond)
            ->Iterations(1);
    }
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
