// The light-independent input of a visibility pass (core/visibility.h): a reference's foreground
// pixels with their points, normals and footprints, in the pass's tile order, built once per
// reference and BVH frame and read by every light's pass (and, pixel by pixel, by the shadow-map
// baseline).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "core/packet_layout.h"  // PointPacket16
#include "core/reference.h"
#include "core/status.h"

namespace relight {

class VisibilitySurface;

// Passes visit pixels in tiles of kVisibilityTile x kVisibilityTile (16: one coherent packet).
inline constexpr int kVisibilityTile = 4;

// What the visibility of one reference needs. Pointers are borrowed for the call.
struct VisibilityInput {
  const ReferenceImage* reference = nullptr;  // camera + disparity (colour is not read)
  // Per-pixel world-space unit normals toward the reference camera (EstimateNormals). A zero normal
  // on a foreground pixel falls back to the unit direction toward the reference camera.
  const cv::Mat3f* normals = nullptr;
  // Largest ComponentMesh::max_error of the meshes in the BVH the rays are traced against (the
  // occluders' approximation error, absolute scene units; 0 for full-resolution meshes).
  double occluder_max_error = 0.0;
  // Optional: the reference's light-independent surface data, built once (VisibilitySurface::
  // Build) in the frame of the BVH the pass traces against and reused by every pass. Null: the
  // pass builds a temporary one (back-projects every pixel). A surface of another size or BVH
  // frame is INVALID_ARGUMENT.
  const VisibilitySurface* surface = nullptr;
};

// One foreground pixel, light-independent (32 bytes).
struct VisibilityPoint {
  float p[3];       // BVH-frame point (world - origin), from double, rounded once
  float n[3];       // unit normal toward the camera's side (zero normals: toward the camera)
  float footprint;  // z / f, scene units per pixel (> 0)
  int32_t pixel;    // v * width + u
};

// The light-independent part of a visibility pass for one reference: the foreground pixels in
// 4x4-tile order (tile rows top to bottom, tiles left to right, pixels row-major inside a tile),
// each with its point, normal and footprint. Build once per reference (it depends on the
// reference's disparity, normals and the BVH frame only, not on lights or other references); a
// light pass then visits only these points.
class VisibilitySurface {
 public:
  // INVALID_ARGUMENT for a missing or mis-sized plane (as ComputeVisibility).
  static StatusOr<VisibilitySurface> Build(const VisibilityInput& input,
                                           const Eigen::Vector3d& bvh_origin);

  int width() const { return width_; }
  int height() const { return height_; }
  const Eigen::Vector3d& origin() const { return origin_; }
  // Foreground points in tile order; those of tile row r are
  // points()[row_begin()[r] .. row_begin()[r + 1]).
  const std::vector<VisibilityPoint>& points() const { return points_; }
  const std::vector<int64_t>& row_begin() const { return row_begin_; }
  // The same points packed 16 to a packet in the same order, each tile row starting a new packet
  // (its last packet padded with empty lanes); tile row r is
  // packets()[packet_row_begin()[r] .. packet_row_begin()[r + 1]).
  const std::vector<PointPacket16>& packets() const { return packets_; }
  const std::vector<int64_t>& packet_row_begin() const { return packet_row_begin_; }
  int64_t background_pixels() const {
    return static_cast<int64_t>(width_) * height_ - static_cast<int64_t>(points_.size());
  }

 private:
  int width_ = 0, height_ = 0;
  Eigen::Vector3d origin_ = Eigen::Vector3d::Zero();
  std::vector<VisibilityPoint> points_;
  std::vector<int64_t> row_begin_;
  std::vector<PointPacket16> packets_;
  std::vector<int64_t> packet_row_begin_;
};

// INVALID_ARGUMENT naming the reference when the input has no reference, camera, disparity plane
// or normals plane of the camera's size.
Status CheckVisibilityPlanes(const VisibilityInput& input);

// World point (double, from the disparity), unit normal (toward the camera; zero normals fall back
// to the direction toward the camera) and footprint z / f of pixel (u, v). False for background.
bool PixelSurface(const VisibilityInput& input, int u, int v, Eigen::Vector3d* p_world,
                  Eigen::Vector3d* n, double* footprint);

}  // namespace relight
