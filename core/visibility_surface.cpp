#include "core/visibility_surface.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/strings/str_cat.h"
#include "core/log.h"

namespace relight {
namespace {

// Light-independent geometry of one foreground pixel (double; PixelSurface,
// VisibilitySurface::Build).
struct PixelGeom {
  Eigen::Vector3d p_world;
  Eigen::Vector3d n;  // unit
  double footprint;   // z / f, scene units per pixel
};

// A pixel sees a surface when its disparity is a finite normal float. Denormals are excluded
// explicitly: under denormals-are-zero (set on tracing threads) they compare equal to 0, so a
// plain `d > 0` would give different answers on different threads. ValidateReference already
// flushes them to background; this keeps the pass consistent for any caller.
bool IsSurfaceDisparity(float d) {
  return d >= std::numeric_limits<float>::min() && d <= std::numeric_limits<float>::max();
}

bool Geometry(const VisibilityInput& in, int u, int v, PixelGeom* g) {
  const float delta = in.reference->disparity(v, u);
  if (!IsSurfaceDisparity(delta)) return false;
  const Camera& cam = in.reference->camera;
  g->p_world = cam.Backproject(u, v, delta);
  // focal_pixels() > 0 for every valid camera (fx, fy > 0).
  g->footprint = (1.0 / static_cast<double>(delta)) / cam.focal_pixels();
  const cv::Vec3f nf = (*in.normals)(v, u);
  Eigen::Vector3d n(nf[0], nf[1], nf[2]);
  const double len = n.norm();
  if (len > 0 && std::isfinite(len)) {
    n /= len;
  } else {
    // Unknown normal: the direction toward the camera (the surface faces the camera that saw it).
    const Eigen::Vector3d to_cam = cam.center() - g->p_world;
    const double d = to_cam.norm();
    n = d > 0 ? Eigen::Vector3d(to_cam / d) : Eigen::Vector3d(0, 0, 1);
  }
  g->n = n;
  return true;
}

}  // namespace

Status CheckVisibilityPlanes(const VisibilityInput& in) {
  if (in.reference == nullptr) return absl::InvalidArgumentError("visibility: no reference image");
  const ReferenceImage& ref = *in.reference;
  const int w = ref.camera.width(), h = ref.camera.height();
  if (w <= 0 || h <= 0)
    return absl::InvalidArgumentError(
        absl::StrCat("visibility: reference ", ref.name, " has no camera"));
  if (ref.disparity.rows != h || ref.disparity.cols != w)
    return absl::InvalidArgumentError(
        absl::StrCat("visibility: reference ", ref.name, ": disparity plane is not ", w, "x", h));
  if (in.normals == nullptr || in.normals->rows != h || in.normals->cols != w)
    return absl::InvalidArgumentError(absl::StrCat("visibility: reference ", ref.name,
                                                   ": normals plane missing or not ", w, "x", h));
  return absl::OkStatus();
}

bool PixelSurface(const VisibilityInput& input, int u, int v, Eigen::Vector3d* p_world,
                  Eigen::Vector3d* n, double* footprint) {
  PixelGeom g;
  if (!Geometry(input, u, v, &g)) return false;
  *p_world = g.p_world;
  *n = g.n;
  *footprint = g.footprint;
  return true;
}

StatusOr<VisibilitySurface> VisibilitySurface::Build(const VisibilityInput& input,
                                                     const Eigen::Vector3d& bvh_origin) {
  RELIGHT_RETURN_IF_ERROR(CheckVisibilityPlanes(input));
  if (!bvh_origin.allFinite())
    return absl::InvalidArgumentError("VisibilitySurface: BVH origin must be finite");
  VisibilitySurface s;
  s.width_ = input.reference->width();
  s.height_ = input.reference->height();
  s.origin_ = bvh_origin;
  const int W = s.width_, H = s.height_;
  const int tile_rows = (H + kVisibilityTile - 1) / kVisibilityTile;
  s.row_begin_.assign(tile_rows + 1, 0);
  // Count per tile row, then fill each row in parallel (tile order inside a row).
  for (int r = 0; r < tile_rows; ++r) {
    int64_t n = 0;
    for (int v = r * kVisibilityTile; v < std::min(H, (r + 1) * kVisibilityTile); ++v) {
      const float* d = input.reference->disparity.ptr<float>(v);
      // The same predicate as Geometry(): counting and filling must agree on every thread.
      for (int u = 0; u < W; ++u) n += IsSurfaceDisparity(d[u]);
    }
    s.row_begin_[r + 1] = s.row_begin_[r] + n;
  }
  s.points_.resize(static_cast<size_t>(s.row_begin_.back()));
  tbb::parallel_for(tbb::blocked_range<int>(0, tile_rows, 1),
                    [&](const tbb::blocked_range<int>& rr) {
                      for (int r = rr.begin(); r < rr.end(); ++r) {
                        int64_t k = s.row_begin_[r];
                        const int v0 = r * kVisibilityTile, v1 = std::min(H, v0 + kVisibilityTile);
                        for (int u0 = 0; u0 < W; u0 += kVisibilityTile)
                          for (int v = v0; v < v1; ++v)
                            for (int u = u0; u < std::min(W, u0 + kVisibilityTile); ++u) {
                              PixelGeom g;
                              if (!Geometry(input, u, v, &g)) continue;
                              VisibilityPoint& sp = s.points_[k++];
                              const Eigen::Vector3d pl = g.p_world - bvh_origin;
                              for (int a = 0; a < 3; ++a) {
                                sp.p[a] = static_cast<float>(pl[a]);
                                sp.n[a] = static_cast<float>(g.n[a]);
                              }
                              sp.footprint = static_cast<float>(g.footprint);
                              sp.pixel = v * W + u;
                            }
                        RELIGHT_CHECK(k == s.row_begin_[r + 1]);
                      }
                    });
  // The packets: each tile row's points 16 to a packet, in the same order.
  s.packet_row_begin_.assign(tile_rows + 1, 0);
  for (int r = 0; r < tile_rows; ++r)
    s.packet_row_begin_[r + 1] =
        s.packet_row_begin_[r] + (s.row_begin_[r + 1] - s.row_begin_[r] + 15) / 16;
  s.packets_.resize(static_cast<size_t>(s.packet_row_begin_.back()));
  tbb::parallel_for(
      tbb::blocked_range<int>(0, tile_rows, 1), [&](const tbb::blocked_range<int>& rr) {
        for (int r = rr.begin(); r < rr.end(); ++r) {
          for (int64_t p = s.packet_row_begin_[r]; p < s.packet_row_begin_[r + 1]; ++p) {
            PointPacket16& pk = s.packets_[p];
            pk = PointPacket16{};
            const int64_t first = s.row_begin_[r] + 16 * (p - s.packet_row_begin_[r]);
            for (int i = 0; i < 16; ++i) {
              const int64_t k = first + i;
              if (k >= s.row_begin_[r + 1]) {
                pk.pixel[i] = -1;
                continue;
              }
              const VisibilityPoint& sp = s.points_[k];
              pk.px[i] = sp.p[0], pk.py[i] = sp.p[1], pk.pz[i] = sp.p[2];
              pk.nx[i] = sp.n[0], pk.ny[i] = sp.n[1], pk.nz[i] = sp.n[2];
              pk.footprint[i] = sp.footprint;
              pk.pixel[i] = sp.pixel;
            }
          }
        }
      });
  return s;
}

}  // namespace relight
