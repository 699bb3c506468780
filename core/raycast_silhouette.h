// The ray cast's silhouette fallback (core/raycast.h): a desired pixel whose ray missed every
// mesh next to pixels that hit takes the nearest confirmed square splat of a border pixel.
// Used by core/raycast.cpp only.
//
// Silhouettes: a pixel centre just outside a component's outer border (where the true surface
// still is, up to one reference pixel) misses the mesh; so does every border pixel centre when
// the desired camera equals a reference's. A missed pixel within kRayCastSilhouetteReach pixels
// of a hit (a (2 reach + 1)^2 dilation of the valid mask) seeds two points on its ray, at the
// nearest and farthest depth of the hits around it; in every source, the 3 x 3 pixels nearest to
// each seed's projection that are border pixels (foreground with a 4-neighbour outside the
// image, in the background, or not connected in the segmentation; without one, a relative
// disparity step > kFallbackConnectStep) are candidates. A candidate holds when the ray meets
// its square splat (its tangent plane: its normal, else facing its reference; the point seen by
// the reference within +-kRayCastSplatHalfSize (+1e-3) of the pixel) at depth t > 0, and the
// references' samples put the outline beyond that point: every source votes with the 3 x 3
// pixels nearest to it, a pixel on the tangent plane (kRayCastLooseDepth) being a foreground
// sample, a background pixel or one whose surface lies beyond its ray's crossing of the plane
// being free space at the crossing, one in front saying nothing; the nearest foreground sample
// must lie within kRayCastOutlineBias times the distance of the nearest free-space crossing (3D).
// The nearest candidate that holds (smallest t; within 1e-3 relative the source whose camera is
// the desired one, else the lower source, then pixel index, as coincident sheets' order flips
// with rounding) shades the pixel from that
// reference pixel alone, depth t. Seeds come from the hits only, never from pixels the fallback
// filled (no dependence on row or thread order). Why: the meshes stop up to a reference pixel short
// of the outline, and each reference's splats alone, OR-ed over several references, put it beyond
// the truth nearly everywhere (the outline is known only between the farthest foreground sample and
// the nearest free-space sample of any reference); the bias < 1 because a limb curves away from the
// tangent plane the square assumes (docs/views.md measures it). Misses left keep the background; an
// isolated reference pixel (no hit within the reach) is not drawn.
#pragma once

#include <Eigen/Core>
#include <limits>
#include <span>
#include <utility>
#include <vector>

#include "core/raycast_gather.h"

namespace relight {

inline constexpr double kRayCastSplatHalfSize = 0.5;  // silhouette splat square, ref. pixels
inline constexpr double kRayCastOutlineBias = 0.4;    // d_fg <= bias d_bg (measured)
inline constexpr int kRayCastSilhouetteReach = 2;     // pixels: misses this near a hit

// The splat that holds, nearest along the ray (source -1: none).
struct SilhouetteSplat {
  int source = -1;
  int pixel = -1;                                      // border pixel index in that source
  double t = std::numeric_limits<double>::infinity();  // desired depth of the ray's crossing
};

// The silhouette search of the missed ray eye + t ray (camera-z 1: t = desired depth), seeded at
// the nearest (z_lo) and farthest (z_hi) depth of the hits around it. seed_block is scratch of one
// entry per source.
SilhouetteSplat FindSilhouetteSplat(std::span<const RayCastSource> views,
                                    const Eigen::Vector3d& eye, const Eigen::Vector3d& ray,
                                    float z_lo, float z_hi,
                                    std::vector<std::pair<int, int>>& seed_block);

}  // namespace relight
