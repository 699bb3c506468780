// Fast image-space simplification of a full-resolution component mesh, for the shadow BVH only
// (normals and shading keep full resolution). Exploits the pixel grid: a restricted (2:1
// balanced) quadtree over the pixel quads of each component, merging a square block of quads when
// every full-resolution vertex inside it lies within `max_error` (scene units) of the block's
// triangles. Linear in the pixel count (at most kMaxSimplifyLevel levels).
//
// Crack-free: where a merged block meets a finer neighbour, the block is triangulated as a fan
// around its centre that includes the neighbour's vertex at the middle of the shared side (the
// 2:1 balance guarantees at most one such vertex per side), so every edge is shared exactly as in
// the full mesh: no T-junctions, and the simplified mesh's boundary edges lie on the full mesh's
// boundary (docs/preprocessing.md).
#pragma once

#include "core/mesh.h"
#include "core/reference.h"
#include "core/segment.h"

namespace relight {

// Largest block side is 2^kMaxSimplifyLevel quads.
inline constexpr int kMaxSimplifyLevel = 7;

// `full` must be BuildComponentMesh(ref, seg, ...). The result has compact vertices (only those
// used, same origin as `full`), triangles wound toward the reference camera, their component
// labels, and max_error = the largest error actually measured over the merged blocks (0 when
// nothing merged). The error of a vertex is its distance, along its pixel's ray, to the simplified
// triangle covering the pixel: an upper bound on its distance to the simplified mesh.
// max_error <= 0 returns the full mesh's triangles unchanged (compacted).
ComponentMesh SimplifyGrid(const ComponentMesh& full, const Segmentation& seg,
                           const ReferenceImage& ref, double max_error);

// A vertex's allowance: min(max_error, relative * z), z its depth (scene units); relative = 0
// means the uniform max_error.
struct GridErrorBound {
  double max_error = 0.0;  // scene units; <= 0: no simplification
  double relative = 0.0;   // per unit of depth
};
ComponentMesh SimplifyGrid(const ComponentMesh& full, const Segmentation& seg,
                           const ReferenceImage& ref, const GridErrorBound& bound);

// The bound of the scene's shadow meshes (core/scene.cpp): `error_pixels` pixel footprints
// (z / f) of each vertex's own depth, capped at `error_pixels` footprints of the depth at the 5th
// percentile of the foreground. Why not one footprint for the whole image (the median's, as
// before): where far surfaces fill most of the image, the median footprint is theirs, and the
// near geometry was simplified by many of its own footprints; the mesh's max_error (added to
// every shadow ray's offset, core/shadow_ray.h) then moved near ray origins off their surface
// and lost their shadows (tests/stability NearShadowBesideASlantedFarPlaneCoveringMostOfTheImage).
// The cap keeps max_error, which is one number for all rays, at the near footprints; far
// surfaces are simplified less than their own footprint would allow. An all-background image
// (or error_pixels <= 0) gives {} (no simplification).
GridErrorBound FootprintErrorBound(const ReferenceImage& ref, double error_pixels);

}  // namespace relight
