#include "core/raycast.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>

namespace relight {
namespace {

using Clock = std::chrono::steady_clock;
double MsSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}
constexpr int kTile = 4;  // 4 x 4 pixels = one packet of 16

Eigen::Vector3f ToEigen(const cv::Vec3f& c) { return Eigen::Vector3f(c[0], c[1], c[2]); }

}  // namespace

StatusOr<Frame> RenderRayCast(const Camera& desired, const SceneBvh& bvh,
                              std::span<const ViewSource> sources, std::span<const Light> lights,
                              const MaterialTable& materials, const RenderOptions& options) {
  const auto t0 = Clock::now();
  if (desired.width() <= 0 || desired.height() <= 0) {
    return absl::InvalidArgumentError("desired camera has no size");
  }
  if (bvh.num_meshes() != sources.size()) {
    return absl::InvalidArgumentError(absl::StrCat("ray cast: the BVH holds ", bvh.num_meshes(),
                                                   " meshes for ", sources.size(), " sources"));
  }
  for (size_t i = 0; i < sources.size(); ++i) {
    RELIGHT_RETURN_IF_ERROR(ValidateViewSource(sources[i], i, lights.size()));
    if (sources[i].mesh == nullptr) {
      return absl::InvalidArgumentError(
          absl::StrCat("view source ", i, ": ray cast needs its full-resolution mesh"));
    }
  }
  const int dw = desired.width(), dh = desired.height();
  Frame frame;
  frame.camera = desired;
  frame.rgb = cv::Mat3f(
      dh, dw, cv::Vec3f(options.background.x(), options.background.y(), options.background.z()));
  frame.valid = cv::Mat1b(dh, dw, uchar{0});
  frame.depth = cv::Mat1f(dh, dw, std::numeric_limits<float>::infinity());
  frame.source_reference = cv::Mat1i(dh, dw, -1);
  frame.source_pixel = cv::Mat1i(dh, dw, -1);

  const Eigen::Vector3d eye = desired.center();
  const Eigen::Vector3f org = (eye - bvh.origin()).cast<float>();
  const bool specular = materials.any_specular();
  std::vector<uint8_t> use_cache(sources.size(), 0);
  for (size_t i = 0; i < sources.size(); ++i) {
    use_cache[i] = options.use_shading_cache && sources[i].view_independent != nullptr &&
                   !sources[i].view_independent->empty();
  }
  std::atomic<int64_t> specular_pixels{0};
  std::atomic<int64_t> trace_us{0};
  const int tile_rows = (dh + kTile - 1) / kTile;
  const int tiles_x = (dw + kTile - 1) / kTile;

  tbb::parallel_for(
      tbb::blocked_range<int>(0, tile_rows, 1), [&](const tbb::blocked_range<int>& range) {
        std::vector<ShadowRay> rays(static_cast<size_t>(tiles_x) * kTile * kTile);
        std::vector<RayHit> hits(rays.size());
        std::vector<int> pixel_of(rays.size());
        std::vector<float> vis(lights.size()), vis_corner;
        int64_t spec_count = 0;
        for (int tr = range.begin(); tr < range.end(); ++tr) {
          // Rays in tile order: 16 consecutive rays form one 4 x 4 packet.
          size_t n = 0;
          for (int tx = 0; tx < tiles_x; ++tx) {
            for (int j = 0; j < kTile * kTile; ++j) {
              const int u = tx * kTile + j % kTile, v = tr * kTile + j / kTile;
              if (u >= dw || v >= dh) continue;
              const Eigen::Vector3d d = desired.Ray(u, v);
              rays[n] = ShadowRay{
                  {org.x(), org.y(), org.z()},
                  0.0f,
                  {static_cast<float>(d.x()), static_cast<float>(d.y()), static_cast<float>(d.z())},
                  std::numeric_limits<float>::infinity()};
              pixel_of[n] = v * dw + u;
              ++n;
            }
          }
          const auto tt = Clock::now();
          bvh.Intersect(std::span<const ShadowRay>(rays.data(), n),
                        std::span<RayHit>(hits.data(), n));
          trace_us += static_cast<int64_t>(MsSince(tt) * 1000.0);
          for (size_t k = 0; k < n; ++k) {
            const RayHit& hit = hits[k];
            if (!hit.hit || !(hit.t > 0) || !std::isfinite(hit.t)) continue;
            const ViewSource& s = sources[hit.mesh_id];
            const ComponentMesh& mesh = *s.mesh;
            if (hit.triangle_id >= mesh.triangles.size())
              continue;  // cannot happen for a matching BVH
            const Triangle& tri = mesh.triangles[hit.triangle_id];
            const float b[3] = {std::max(0.0f, 1.0f - hit.u - hit.v), hit.u, hit.v};
            int best = 0;
            if (b[1] > b[best]) best = 1;
            if (b[2] > b[best]) best = 2;
            const int pixel = static_cast<int>(tri.v[best]);
            const int u = pixel_of[k] % dw, v = pixel_of[k] / dw;
            // Interpolated surface point.
            SurfacePoint p;
            p.position = eye + static_cast<double>(hit.t) * desired.Ray(u, v);
            p.normal.setZero();
            p.albedo.setZero();
            std::fill(vis.begin(), vis.end(), 0.0f);
            Eigen::Vector3f cached = Eigen::Vector3f::Zero();
            for (int c = 0; c < 3; ++c) {
              const SurfacePoint q = SourceSurfacePoint(s, static_cast<int>(tri.v[c]));
              p.normal += b[c] * q.normal;
              p.albedo += b[c] * q.albedo;
              SourceVisibility(s, static_cast<int>(tri.v[c]), lights.size(), vis_corner);
              for (size_t l = 0; l < lights.size(); ++l) vis[l] += b[c] * vis_corner[l];
              if (use_cache[hit.mesh_id]) {
                const int rw = s.ref->width();
                cached += b[c] * ToEigen((*s.view_independent)(static_cast<int>(tri.v[c]) / rw,
                                                               static_cast<int>(tri.v[c]) % rw));
              }
            }
            const float n_len = p.normal.norm();
            if (n_len > 1e-6f) {
              p.normal /= n_len;
            } else {
              p.normal.setZero();  // opposite or absent normals: ambient only
            }
            const Material& m = SourceMaterial(s, materials, pixel);
            Eigen::Vector3f colour =
                use_cache[hit.mesh_id] ? cached : ShadeViewIndependent(p, m, lights, vis);
            if (specular && m.has_specular()) {
              colour += ShadeSpecular(p, m, eye, lights, vis);
              ++spec_count;
            }
            if (!colour.allFinite()) colour.setZero();
            frame.rgb(v, u) = cv::Vec3f(colour.x(), colour.y(), colour.z());
            frame.valid(v, u) = 255;
            frame.depth(v, u) = hit.t;
            frame.source_reference(v, u) = static_cast<int>(hit.mesh_id);
            frame.source_pixel(v, u) = pixel;
          }
        }
        specular_pixels += spec_count;
      });
  FillHoles(frame, options);
  frame.specular_pixels = specular_pixels.load();
  frame.total_ms = MsSince(t0);
  // warp_ms: CPU time inside Embree summed over threads; shade_ms: the rest of the wall time.
  frame.warp_ms = static_cast<double>(trace_us.load()) / 1000.0;
  frame.shade_ms = std::max(0.0, frame.total_ms - frame.warp_ms);
  return frame;
}

}  // namespace relight
