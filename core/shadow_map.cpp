#include "core/shadow_map.h"

#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>

namespace relight {
namespace {

// A texel coordinate clamped to [0, res - 1] in double before the cast: a vertex clipped to the
// near plane (a light on or inside a surface) projects to |x| ~ res * 1e6, past INT_MAX for
// res >= 4300, and converting that to int is undefined behaviour. NaN gives 0.
int TexelIndex(double x, int res) {
  if (!(x >= 0)) return 0;
  if (x > res - 1) return res - 1;
  return static_cast<int>(x);
}

constexpr float kInfF = std::numeric_limits<float>::infinity();

// Rows of the rotation: face right, face down, face forward (a right-handed camera, like ours).
Eigen::Matrix3d FaceRotation(const Eigen::Vector3d& forward, const Eigen::Vector3d& up_hint) {
  const Eigen::Vector3d f = forward.normalized();
  Eigen::Vector3d right = f.cross(up_hint);
  if (right.norm() < 1e-9) right = f.cross(Eigen::Vector3d(1, 0, 0));
  right.normalize();
  const Eigen::Vector3d down = f.cross(right);
  Eigen::Matrix3d r;
  r.row(0) = right;
  r.row(1) = down;
  r.row(2) = f;
  return r;
}

struct V3 {
  double x, y, z;
};

// Rasterises one triangle (face coordinates) into the face's depth buffer.
void RasteriseTriangle(const V3 (&tri)[3], bool ortho, double half, int res, double near,
                       float* depth) {
  // Near-plane clipping (perspective only): Sutherland-Hodgman against z > near.
  V3 poly[4];
  int n = 0;
  if (ortho) {
    poly[0] = tri[0], poly[1] = tri[1], poly[2] = tri[2];
    n = 3;
  } else {
    for (int i = 0; i < 3; ++i) {
      const V3& a = tri[i];
      const V3& b = tri[(i + 1) % 3];
      const bool ain = a.z > near, bin = b.z > near;
      if (ain) poly[n++] = a;
      if (ain != bin) {
        // a.z != b.z here, so the division is safe.
        const double t = (near - a.z) / (b.z - a.z);
        poly[n++] = {a.x + t * (b.x - a.x), a.y + t * (b.y - a.y), near};
      }
    }
    if (n < 3) return;
  }
  // Screen coordinates (texel centres at integers + 0.5) and the interpolated quantity: 1/z for
  // perspective (affine in screen space), z for orthographic.
  double sx[4], sy[4], q[4];
  for (int i = 0; i < n; ++i) {
    const double px = ortho ? poly[i].x / half : poly[i].x / poly[i].z;
    const double py = ortho ? poly[i].y / half : poly[i].y / poly[i].z;
    sx[i] = (px + 1) * 0.5 * res;
    sy[i] = (py + 1) * 0.5 * res;
    q[i] = ortho ? poly[i].z : 1.0 / poly[i].z;
  }
  for (int k = 1; k + 1 < n; ++k) {
    const int i0 = 0, i1 = k, i2 = k + 1;
    const double area =
        (sx[i1] - sx[i0]) * (sy[i2] - sy[i0]) - (sy[i1] - sy[i0]) * (sx[i2] - sx[i0]);
    if (!(std::abs(area) > 1e-12)) continue;  // degenerate in screen space: covers no texel centre
    const double inv_area = 1.0 / area;
    const int x0 = TexelIndex(std::floor(std::min({sx[i0], sx[i1], sx[i2]})), res);
    const int x1 = TexelIndex(std::ceil(std::max({sx[i0], sx[i1], sx[i2]})), res);
    const int y0 = TexelIndex(std::floor(std::min({sy[i0], sy[i1], sy[i2]})), res);
    const int y1 = TexelIndex(std::ceil(std::max({sy[i0], sy[i1], sy[i2]})), res);
    for (int y = y0; y <= y1; ++y) {
      const double cy = y + 0.5;
      for (int x = x0; x <= x1; ++x) {
        const double cx = x + 0.5;
        const double w0 =
            ((sx[i1] - cx) * (sy[i2] - cy) - (sy[i1] - cy) * (sx[i2] - cx)) * inv_area;
        const double w1 =
            ((sx[i2] - cx) * (sy[i0] - cy) - (sy[i2] - cy) * (sx[i0] - cx)) * inv_area;
        const double w2 = 1.0 - w0 - w1;
        if (w0 < 0 || w1 < 0 || w2 < 0) continue;
        const double qq = w0 * q[i0] + w1 * q[i1] + w2 * q[i2];
        const float z = static_cast<float>(ortho ? qq : (qq > 0 ? 1.0 / qq : kInfF));
        float& d = depth[static_cast<size_t>(y) * res + x];
        if (z < d) d = z;
      }
    }
  }
}

}  // namespace

StatusOr<ShadowMap> ShadowMap::Build(std::span<const ComponentMesh* const> meshes,
                                     const Light& requested, const ShadowMapOptions& options) {
  RELIGHT_RETURN_IF_ERROR(ValidateLight(requested));
  const Light light = CanonicalLight(requested);  // unit direction: 1e200 * d is d
  if (options.resolution < 16 || options.resolution > 8192)
    return absl::InvalidArgumentError("shadow_map.resolution must be in [16, 8192]");
  if (!(options.bias_world >= 0) || !(options.bias_texels >= 0))
    return absl::InvalidArgumentError("shadow_map.bias_world/bias_texels must be >= 0");
  const auto start = std::chrono::steady_clock::now();
  ShadowMap map;
  map.options_ = options;
  map.light_ = light;
  const int res = options.resolution;

  // Bounds of all vertices (for the orthographic face and the near plane).
  Eigen::AlignedBox3d box;
  for (const ComponentMesh* m : meshes)
    for (const Triangle& t : m->triangles)
      for (uint32_t vi : t.v) box.extend(m->origin + m->vertices[vi].cast<double>());
  const double diag = box.isEmpty() ? 1.0 : std::max(box.diagonal().norm(), 1e-30);

  if (light.kind == LightKind::kDirectional) {
    Face f;
    f.orthographic = true;
    const Eigen::Vector3d d = light.direction.normalized();
    f.rotation = FaceRotation(
        d, std::abs(d.z()) < 0.9 ? Eigen::Vector3d(0, 0, 1) : Eigen::Vector3d(0, 1, 0));
    const Eigen::Vector3d c =
        box.isEmpty() ? Eigen::Vector3d(Eigen::Vector3d::Zero()) : Eigen::Vector3d(box.center());
    f.eye = c - d * diag;  // in front of everything
    f.half_extent = 0.5 * diag * 1.001;
    map.faces_.push_back(std::move(f));
  } else {
    const Eigen::Vector3d axes[6] = {{1, 0, 0},  {-1, 0, 0}, {0, 1, 0},
                                     {0, -1, 0}, {0, 0, 1},  {0, 0, -1}};
    for (const auto& a : axes) {
      Face f;
      f.rotation = FaceRotation(
          a, std::abs(a.z()) < 0.5 ? Eigen::Vector3d(0, 0, 1) : Eigen::Vector3d(0, 1, 0));
      f.eye = light.position;
      map.faces_.push_back(std::move(f));
    }
  }
  const double near = 1e-6 * diag;
  tbb::parallel_for(size_t{0}, map.faces_.size(), [&](size_t fi) {
    Face& f = map.faces_[fi];
    f.depth.assign(static_cast<size_t>(res) * res, kInfF);
    const Eigen::Matrix3d& R = f.rotation;
    for (const ComponentMesh* m : meshes) {
      const Eigen::Vector3d shift = m->origin - f.eye;
      for (const Triangle& t : m->triangles) {
        V3 tri[3];
        int left = 0, right = 0, top = 0, bottom = 0, behind = 0;
        for (int k = 0; k < 3; ++k) {
          const Eigen::Vector3d p = R * (m->vertices[t.v[k]].cast<double>() + shift);
          tri[k] = {p.x(), p.y(), p.z()};
          const double ext = f.orthographic ? f.half_extent : p.z();
          left += p.x() < -ext;
          right += p.x() > ext;
          top += p.y() < -ext;
          bottom += p.y() > ext;
          behind += !f.orthographic && p.z() <= near;
        }
        if (left == 3 || right == 3 || top == 3 || bottom == 3 || behind == 3) continue;
        RasteriseTriangle(tri, f.orthographic, f.half_extent, res, near, f.depth.data());
      }
    }
  });
  map.build_ms_ =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return map;
}

float ShadowMap::Lookup(const Eigen::Vector3d& p, const Eigen::Vector3d& n) const {
  const int res = options_.resolution;
  const Face* face = nullptr;
  Eigen::Vector3d q;
  if (faces_.size() == 1) {
    face = &faces_[0];
    q = face->rotation * (p - face->eye);
  } else {
    // The face whose axis is the major axis of p - light (faces_ order: +x -x +y -y +z -z).
    const Eigen::Vector3d d = p - light_.position;
    int axis = 0;
    d.cwiseAbs().maxCoeff(&axis);
    face = &faces_[2 * axis + (d[axis] < 0 ? 1 : 0)];
    q = face->rotation * d;
    if (!(q.z() > 0)) return 1.0f;  // p at the light: nothing in between
  }
  const double px = face->orthographic ? q.x() / face->half_extent : q.x() / q.z();
  const double py = face->orthographic ? q.y() / face->half_extent : q.y() / q.z();
  const int x = TexelIndex(std::floor((px + 1) * 0.5 * res), res);
  const int y = TexelIndex(std::floor((py + 1) * 0.5 * res), res);
  const float stored = face->depth[static_cast<size_t>(y) * res + x];
  // Texel world size at this depth, and the slope term from the angle to the light.
  const double texel = face->orthographic ? 2 * face->half_extent / res : 2 * q.z() / res;
  const Eigen::Vector3d to_light = face->orthographic
                                       ? Eigen::Vector3d(-light_.direction.normalized())
                                       : Eigen::Vector3d((light_.position - p).normalized());
  const double c = std::clamp(std::abs(n.dot(to_light)), 1e-6, 1.0);
  const double tan_theta = std::min(std::sqrt(std::max(0.0, 1 - c * c)) / c, 10.0);
  const double bias = options_.bias_world + options_.bias_texels * texel * (1 + tan_theta);
  return q.z() - bias <= stored ? 1.0f : 0.0f;
}

StatusOr<cv::Mat1f> ShadowMapVisibility(const ShadowMap& map, const VisibilityInput& input,
                                        const Light& requested, LightUpdateStats* stats) {
  if (input.reference == nullptr || input.normals == nullptr ||
      input.normals->size() != input.reference->disparity.size())
    return absl::InvalidArgumentError(
        "shadow map visibility: reference or normals plane missing or mis-sized");
  RELIGHT_RETURN_IF_ERROR(ValidateLight(requested));
  const Light light = CanonicalLight(requested);
  const auto start = std::chrono::steady_clock::now();
  const int W = input.reference->width(), H = input.reference->height();
  cv::Mat1f out(H, W, 0.0f);
  std::atomic<int64_t> tested{0}, background{0}, facing{0}, cone{0}, range{0};
  tbb::parallel_for(0, H, [&](int v) {
    int64_t t = 0, b = 0, fa = 0, co = 0, ra = 0;
    for (int u = 0; u < W; ++u) {
      Eigen::Vector3d p, n;
      double footprint;
      if (!PixelSurface(input, u, v, &p, &n, &footprint)) {
        ++b;
        continue;
      }
      ++t;
      const PixelSkip skip = ClassifyPoint(light, p, n);
      if (skip == PixelSkip::kFacingAway)
        ++fa;
      else if (skip == PixelSkip::kOutsideCone)
        ++co;
      else if (skip == PixelSkip::kOutOfRange)
        ++ra;
      if (skip != PixelSkip::kNone) continue;
      out(v, u) = map.Lookup(p, n);
    }
    tested += t;
    background += b;
    facing += fa;
    cone += co;
    range += ra;
  });
  if (stats != nullptr) {
    *stats = LightUpdateStats{};
    stats->pixels_lit_tested = tested;
    stats->skipped_background = background;
    stats->skipped_facing_away = facing;
    stats->skipped_outside_cone = cone;
    stats->skipped_out_of_range = range;
    stats->retraced = true;
    stats->milliseconds =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  }
  return out;
}

}  // namespace relight
