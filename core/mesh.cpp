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
  mesh.vertices.assign(size_t(W) * H, Eigen::Vector3f::Zero());
  const Camera& cam = ref.camera;
  // Back-projection in double, X = C + P x / delta, stored relative to the origin (rounded once).
  const Eigen::Vector3d c_rel = cam.center() - options.origin;
  const Eigen::Matrix3d& P = cam.P();
  for (int v = 0; v < H; ++v) {
    const float* d = ref.disparity[v];
    const int* lab = seg.labels[v];
    for (int u = 0; u < W; ++u) {
      if (lab[u] < 0 || !(d[u] > 0.0f)) continue;
      const Eigen::Vector3d X = c_rel + P * Eigen::Vector3d(u, v, 1.0) / double(d[u]);
      mesh.vertices[size_t(v) * W + u] = X.cast<float>();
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
  const size_t N = size_t(W) * H;
  // Camera-frame positions in double (background: unused).
  std::vector<Eigen::Vector3d> pos(N, Eigen::Vector3d::Zero());
  for (int v = 0; v < H; ++v) {
    const float* d = ref.disparity[v];
    for (int u = 0; u < W; ++u)
      if (d[u] > 0.0f) pos[size_t(v) * W + u] = cf.Point(u, v, d[u]);
  }
  // Area-weighted sum: the unnormalised cross product has length 2 * area. Triangles only join
  // pixels of one component, so each pixel collects its own component's triangles only.
  std::vector<Eigen::Vector3d> acc(N, Eigen::Vector3d::Zero());
  for (const Triangle& t : mesh.triangles) {
    const Eigen::Vector3d& p0 = pos[t.v[0]];
    const Eigen::Vector3d& p1 = pos[t.v[1]];
    const Eigen::Vector3d& p2 = pos[t.v[2]];
    const Eigen::Vector3d n = (p1 - p0).cross(p2 - p0);  // toward the camera by the winding
    acc[t.v[0]] += n;
    acc[t.v[1]] += n;
    acc[t.v[2]] += n;
  }
  const Eigen::Matrix3d Rt = ref.camera.R().transpose();
  auto toward_camera = [&](const Eigen::Vector3d& p) -> Eigen::Vector3d {
    const double len = p.norm();
    return len > 0.0 ? Eigen::Vector3d(-p / len) : Eigen::Vector3d(0, 0, -1);
  };
  auto tangent = [&](int u, int v, bool row) -> Eigen::Vector3d {
    // Difference of the connected neighbours along a row or a column (zero if none).
    const size_t i = size_t(v) * W + u;
    bool prev, next;
    size_t ip, in;
    if (row) {
      prev = u >= 1 && seg.connect_right(v, u - 1);
      next = u + 1 < W && seg.connect_right(v, u);
      ip = i - 1;
      in = i + 1;
    } else {
      prev = v >= 1 && seg.connect_down(v - 1, u);
      next = v + 1 < H && seg.connect_down(v, u);
      ip = i - W;
      in = i + W;
    }
    const Eigen::Vector3d& a = prev ? pos[ip] : pos[i];
    const Eigen::Vector3d& b = next ? pos[in] : pos[i];
    return b - a;
  };
  for (int v = 0; v < H; ++v) {
    const float* d = ref.disparity[v];
    cv::Vec3f* out = normals[v];
    for (int u = 0; u < W; ++u) {
      if (!(d[u] > 0.0f)) continue;  // background: (0, 0, 0)
      const size_t i = size_t(v) * W + u;
      const Eigen::Vector3d view = toward_camera(pos[i]);
      Eigen::Vector3d n = acc[i];
      double len = n.norm();
      if (!(len > 0.0) || !std::isfinite(len)) {
        // Fallback: no (non-degenerate) triangle at this pixel.
        n = Eigen::Vector3d::Zero();
        if (seg.labels(v, u) >= 0) {
          const Eigen::Vector3d th = tangent(u, v, true), tv = tangent(u, v, false);
          const double lh = th.norm(), lv = tv.norm();
          if (lh > 0.0 && lv > 0.0) n = th.cross(tv);
          if (!(n.norm() > 1e-12 * lh * lv)) {
            const Eigen::Vector3d t = lh >= lv ? th : tv;
            const double lt = std::max(lh, lv);
            n = lt > 0.0 ? Eigen::Vector3d(view - view.dot(t / lt) * (t / lt)) : view;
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
