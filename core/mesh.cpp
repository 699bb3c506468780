#include "core/mesh.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>

#include "core/log.h"

namespace relight {
namespace {

// Camera-frame position of pixel (u, v) at disparity delta > 0: z * K^-1 [u, v, 1].
struct CameraFrame {
  double fx, fy, s, cx, cy;
  explicit CameraFrame(const Camera& c)
      : fx(c.K()(0, 0)), fy(c.K()(1, 1)), s(c.K()(0, 1)), cx(c.K()(0, 2)), cy(c.K()(1, 2)) {}
  Eigen::Vector3d Point(int u, int v, double delta) const {
    const double z = 1.0 / delta;    // delta > 0 by the caller
    const double y = (v - cy) / fy;  // fx, fy > 0 (Camera::Create)
    const double x = (u - cx - s * y) / fx;
    return {x * z, y * z, z};
  }
};

inline void Emit(ComponentMesh& m, uint32_t a, uint32_t b, uint32_t c, int32_t label) {
  m.triangles.push_back(Triangle{{a, b, c}});
  m.triangle_component.push_back(label);
}

}  // namespace

ComponentMesh BuildComponentMesh(const ReferenceImage& ref, const Segmentation& seg,
                                 const MeshOptions& options) {
  ComponentMesh mesh;
  mesh.origin = options.origin;
  const int W = seg.width, H = seg.height;
  if (W <= 0 || H <= 0) return mesh;
  RELIGHT_CHECK(ref.disparity.cols == W && ref.disparity.rows == H);
  // Every vertex is written below (Eigen's default constructor leaves it uninitialised).
  mesh.vertices.resize(size_t(W) * H);
  const Camera& cam = ref.camera;
  // Back-projection in double, X = C + P x / delta, stored relative to the origin (rounded once).
  const Eigen::Vector3d c_rel = cam.center() - options.origin;
  const Eigen::Matrix3d& P = cam.P();
  for (int v = 0; v < H; ++v) {
    const float* d = ref.disparity[v];
    const int* lab = seg.labels[v];
    Eigen::Vector3f* out = mesh.vertices.data() + size_t(v) * W;
    for (int u = 0; u < W; ++u) {
      if (lab[u] < 0 || !(d[u] > 0.0f)) {
        out[u].setZero();  // no triangle uses it
        continue;
      }
      const Eigen::Vector3d X = c_rel + P * Eigen::Vector3d(u, v, 1.0) / double(d[u]);
      out[u] = X.cast<float>();
    }
  }
  mesh.triangles.reserve(size_t(W) * H * 2);
  mesh.triangle_component.reserve(size_t(W) * H * 2);
  // Quad corners a=(u,v) b=(u+1,v) c=(u,v+1) d=(u+1,v+1). Winding (a, c, b) — image-space
  // counter-clockwise with y down — gives (c-a) x (b-a) pointing toward the camera, for every
  // triangle in front of it (projection preserves orientation).
  for (int v = 0; v + 1 < H; ++v) {
    const uint8_t* cr0 = seg.connect_right[v];
    const uint8_t* cr1 = seg.connect_right[v + 1];
    const uint8_t* cd = seg.connect_down[v];
    const float* d0 = ref.disparity[v];
    const float* d1 = ref.disparity[v + 1];
    const int* lab = seg.labels[v];
    for (int u = 0; u + 1 < W; ++u) {
      const bool ab = cr0[u], cdd = cr1[u], ac = cd[u], bd = cd[u + 1];
      const int n = ab + cdd + ac + bd;
      if (n < 2) continue;
      const uint32_t a = uint32_t(v) * W + u, b = a + 1, c = a + W, dd = c + 1;
      if (n == 4) {
        // Diagonal with the smaller disparity difference.
        const float dad = std::fabs(d0[u] - d1[u + 1]);
        const float dbc = std::fabs(d0[u + 1] - d1[u]);
        const int32_t l = lab[u];
        if (dad <= dbc) {
          Emit(mesh, a, c, dd, l);
          Emit(mesh, a, dd, b, l);
        } else {
          Emit(mesh, a, c, b, l);
          Emit(mesh, b, c, dd, l);
        }
        continue;
      }
      // Exactly three corners connected through two quad edges that share a corner; with three
      // edges, the triangle that avoids the split edge and has the smaller diagonal difference.
      const bool use_a = ab && ac, use_b = ab && bd, use_c = ac && cdd, use_d = bd && cdd;
      int corner = -1;  // the corner both edges meet at
      if (n == 3) {
        // Missing edge X-Y: candidate corners are the two not on it.
        const float dad = std::fabs(d0[u] - d1[u + 1]);
        const float dbc = std::fabs(d0[u + 1] - d1[u]);
        // Corner a or d uses diagonal b-c; corner b or c uses diagonal a-d.
        if (!ab)
          corner = dad <= dbc ? 2 : 3;  // c (a-d) or d (b-c)
        else if (!cdd)
          corner = dad <= dbc ? 1 : 0;  // b (a-d) or a (b-c)
        else if (!ac)
          corner = dad <= dbc ? 1 : 3;  // b (a-d) or d (b-c)
        else
          corner = dad <= dbc ? 2 : 0;  // !bd: c (a-d) or a (b-c)
      } else {
        corner = use_a ? 0 : use_b ? 1 : use_c ? 2 : use_d ? 3 : -1;
      }
      switch (corner) {
        case 0:
          Emit(mesh, a, c, b, seg.labels(v, u));
          break;  // a, b, c
        case 1:
          Emit(mesh, a, dd, b, seg.labels(v, u));
          break;  // a, b, d
        case 2:
          Emit(mesh, a, c, dd, seg.labels(v, u));
          break;  // a, c, d
        case 3:
          Emit(mesh, b, c, dd, seg.labels(v, u + 1));
          break;  // b, c, d
        default:
          break;  // two opposite edges only: no triangle
      }
    }
  }
  return mesh;
}

cv::Mat3f EstimateNormals(const ReferenceImage& ref, const Segmentation& seg,
                          const ComponentMesh& mesh) {
  const int W = seg.width, H = seg.height;
  cv::Mat3f normals = cv::Mat3f::zeros(std::max(H, 0), std::max(W, 0));
  if (W <= 0 || H <= 0) return normals;
  RELIGHT_CHECK(mesh.vertices.size() == size_t(W) * H);
  const CameraFrame cf(ref.camera);
  // Camera-frame ray (z = 1) of pixel (u, v) is (rx[u] - skew * ry[v], ry[v], 1).
  std::vector<double> rx(W), ry(H);
  for (int u = 0; u < W; ++u) rx[u] = (u - cf.cx) / cf.fx;
  for (int v = 0; v < H; ++v) ry[v] = (v - cf.cy) / cf.fy;
  const double skew = cf.s / cf.fx;
  auto point = [&](int u, int v) -> Eigen::Vector3d {
    const double d = ref.disparity(v, u);
    if (!(d > 0.0)) return Eigen::Vector3d::Zero();  // background: unused
    const double z = 1.0 / d;
    return {(rx[u] - skew * ry[v]) * z, ry[v] * z, z};
  };
  // Area-weighted sum, accumulated in the output (float): the unnormalised cross product (double,
  // camera frame, recomputed from the disparity) has length 2 * area. Triangles only join pixels
  // of one component, so each pixel collects its own component's triangles only. BuildComponentMesh
  // emits triangles quad row by quad row, so the points of rows v and v+1 are kept in a two-row
  // buffer (no per-pixel position array); a triangle outside the current rows (a mesh not in
  // that order) computes its points directly.
  std::vector<Eigen::Vector3d> rows(size_t(2) * W);
  int row_v = -1;
  auto load_rows = [&](int v) {
    row_v = v;
    for (int k = 0; k < 2; ++k) {
      const int vv = std::min(v + k, H - 1);
      for (int u = 0; u < W; ++u) rows[size_t(k) * W + u] = point(u, vv);
    }
  };
  cv::Vec3f* acc = normals.ptr<cv::Vec3f>(0);  // continuous: freshly allocated
  const uint32_t N = uint32_t(size_t(W) * H);
  for (const Triangle& t : mesh.triangles) {
    const uint32_t i0 = t.v[0], i1 = t.v[1], i2 = t.v[2];
    if (i0 >= N || i1 >= N || i2 >= N) continue;  // not a mesh of this image: ignored
    // The triangle's quad row: that of its lowest index (the rows loaded, most of the time).
    const uint32_t lo = std::min({i0, i1, i2});
    if (row_v < 0 || lo < uint32_t(row_v) * uint32_t(W) || lo >= uint32_t(row_v + 1) * uint32_t(W))
      load_rows(int(lo / uint32_t(W)));
    const uint32_t base = uint32_t(row_v) * uint32_t(W), end = base + 2 * uint32_t(W);
    auto p = [&](uint32_t i) -> Eigen::Vector3d {
      if (i < end) return rows[i - base];
      return point(int(i % uint32_t(W)), int(i / uint32_t(W)));
    };
    const Eigen::Vector3d p0 = p(i0);
    const Eigen::Vector3d n = (p(i1) - p0).cross(p(i2) - p0);  // toward the camera by winding
    const cv::Vec3f nf(float(n.x()), float(n.y()), float(n.z()));
    acc[i0] += nf;
    acc[i1] += nf;
    acc[i2] += nf;
  }
  const Eigen::Matrix3d Rt = ref.camera.R().transpose();
  auto tangent = [&](int u, int v, bool row) -> Eigen::Vector3d {
    // Difference of the connected neighbours along a row or a column (zero if none).
    bool prev, next;
    int up, vp, un, vn;
    if (row) {
      prev = u >= 1 && seg.connect_right(v, u - 1);
      next = u + 1 < W && seg.connect_right(v, u);
      up = u - 1, vp = v, un = u + 1, vn = v;
    } else {
      prev = v >= 1 && seg.connect_down(v - 1, u);
      next = v + 1 < H && seg.connect_down(v, u);
      up = u, vp = v - 1, un = u, vn = v + 1;
    }
    const Eigen::Vector3d a = prev ? point(up, vp) : point(u, v);
    const Eigen::Vector3d b = next ? point(un, vn) : point(u, v);
    return b - a;
  };
  for (int v = 0; v < H; ++v) {
    const float* d = ref.disparity[v];
    const int* lab = seg.labels[v];
    cv::Vec3f* out = normals[v];
    for (int u = 0; u < W; ++u) {
      if (!(d[u] > 0.0f)) {
        out[u] = cv::Vec3f(0, 0, 0);  // background (no triangle touches it)
        continue;
      }
      // Toward the camera: -ray / |ray| (|ray| >= 1 since its z is 1).
      const Eigen::Vector3d r(rx[u] - skew * ry[v], ry[v], 1.0);
      const Eigen::Vector3d view = -r / r.norm();
      Eigen::Vector3d n(out[u][0], out[u][1], out[u][2]);
      double len = n.norm();
      if (!(len > 0.0) || !std::isfinite(len)) {
        // Fallback: no (non-degenerate) triangle at this pixel, or a float overflow of the sum.
        n = Eigen::Vector3d::Zero();
        if (lab[u] >= 0) {
          const Eigen::Vector3d th = tangent(u, v, true), tv = tangent(u, v, false);
          const double lh = th.norm(), lv = tv.norm();
          if (lh > 0.0 && lv > 0.0) n = th.cross(tv);
          if (!(n.norm() > 1e-12 * lh * lv)) {
            const Eigen::Vector3d t = lh >= lv ? th : tv;
            const double lt = std::max(lh, lv);
            n = lt > 0.0 && std::isfinite(lt) ? Eigen::Vector3d(view - view.dot(t / lt) * (t / lt))
                                              : view;
          }
        }
        len = n.norm();
        if (!(len > 1e-12) || !std::isfinite(len)) {
          n = view;
          len = 1.0;
        }
      }
      n /= len;
      if (n.dot(view) < 0.0) n = -n;  // oriented toward the reference camera
      const Eigen::Vector3d w = Rt * n;
      out[u] = cv::Vec3f(float(w.x()), float(w.y()), float(w.z()));
    }
  }
  return normals;
}

PreprocessedReference Preprocess(const ReferenceImage& ref,
                                 const SegmentationOptions& segmentation_options,
                                 const MeshOptions& mesh_options) {
  PreprocessedReference out;
  out.segmentation = Segment(ref, segmentation_options);
  out.mesh = BuildComponentMesh(ref, out.segmentation, mesh_options);
  out.normals = EstimateNormals(ref, out.segmentation, out.mesh);
  return out;
}

Status WritePly(const ComponentMesh& mesh, const std::string& path) {
  // Only vertices that triangles use; each takes the colour of a component it belongs to.
  std::vector<int64_t> remap(mesh.vertices.size(), -1);
  std::vector<int32_t> vertex_label(mesh.vertices.size(), -1);
  std::vector<uint32_t> order;
  for (size_t t = 0; t < mesh.triangles.size(); ++t) {
    for (uint32_t vi : mesh.triangles[t].v) {
      if (vi >= mesh.vertices.size())
        return absl::InvalidArgumentError(absl::StrCat("WritePly ", path, ": triangle ", t,
                                                       " uses vertex ", vi, " of ",
                                                       mesh.vertices.size()));
      if (remap[vi] < 0) {
        remap[vi] = int64_t(order.size());
        order.push_back(vi);
        vertex_label[vi] = t < mesh.triangle_component.size() ? mesh.triangle_component[t] : 0;
      }
    }
  }
  std::unique_ptr<FILE, int (*)(FILE*)> f(std::fopen(path.c_str(), "wb"), &std::fclose);
  if (!f) return absl::PermissionDeniedError(absl::StrCat("WritePly: cannot open ", path));
  const std::string header = absl::StrCat(
      "ply\nformat binary_little_endian 1.0\ncomment relight component mesh, origin ",
      mesh.origin.x(), " ", mesh.origin.y(), " ", mesh.origin.z(), "\nelement vertex ",
      order.size(),
      "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty "
      "uchar green\nproperty uchar blue\nelement face ",
      mesh.triangles.size(), "\nproperty list uchar int vertex_indices\nend_header\n");
  bool ok = std::fwrite(header.data(), 1, header.size(), f.get()) == header.size();
  for (uint32_t vi : order) {
    const Eigen::Vector3f& p = mesh.vertices[vi];
    // Colour: hue by the golden ratio per label, full saturation.
    const double h = std::fmod(0.618033988749895 * (vertex_label[vi] + 1), 1.0) * 6.0;
    const int sector = std::min(5, int(h));
    const double fr = h - sector;
    double r = 0, g = 0, b = 0;
    switch (sector) {
      case 0:
        r = 1;
        g = fr;
        break;
      case 1:
        r = 1 - fr;
        g = 1;
        break;
      case 2:
        g = 1;
        b = fr;
        break;
      case 3:
        g = 1 - fr;
        b = 1;
        break;
      case 4:
        r = fr;
        b = 1;
        break;
      default:
        r = 1;
        b = 1 - fr;
        break;
    }
    unsigned char rec[15];
    std::memcpy(rec, p.data(), 12);
    rec[12] = static_cast<unsigned char>(std::lround(40 + 215 * r));
    rec[13] = static_cast<unsigned char>(std::lround(40 + 215 * g));
    rec[14] = static_cast<unsigned char>(std::lround(40 + 215 * b));
    ok = ok && std::fwrite(rec, 1, sizeof(rec), f.get()) == sizeof(rec);
  }
  for (const Triangle& t : mesh.triangles) {
    unsigned char rec[13];
    rec[0] = 3;
    for (int k = 0; k < 3; ++k) {
      const int32_t idx = static_cast<int32_t>(remap[t.v[k]]);
      std::memcpy(rec + 1 + 4 * k, &idx, 4);
    }
    ok = ok && std::fwrite(rec, 1, sizeof(rec), f.get()) == sizeof(rec);
  }
  if (!ok) return absl::DataLossError(absl::StrCat("WritePly: write failed for ", path));
  return absl::OkStatus();
}

}  // namespace relight
