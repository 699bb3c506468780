// Ray-cast view mode: primary rays from the desired camera into the full-resolution component
// meshes of every reference (one SceneBvh, mesh_id = source index, vertex index = pixel index),
// with barycentric interpolation of the hit triangle's reference data. No holes inside surfaces
// and exact occlusion between references, at the price of one primary ray per pixel.
//
// Per desired pixel (u, v): ray origin C (the desired centre, in the BVH's local frame), direction
// P x (camera-z 1), so the hit distance t is the depth z in the desired camera. Rays are traced
// in 4 x 4 tiles (packets of 16, coherent), tile rows in parallel (TBB).
// At a hit on triangle (i0, i1, i2) of source s with Embree barycentrics (b1, b2), b0 = 1 - b1 -
// b2:
//   - position: the hit point C + t P x (exact on the mesh);
//   - normal: normalised b-weighted sum of the three pixel normals (zero sum, or no normals:
//     ambient only); albedo and visibility per light: b-weighted sums;
//   - material and source_pixel: the corner with the largest weight;
//   - without the §4.5 cache the interpolated point is shaded (ShadeViewIndependent); with the
//     cache the three cached values are interpolated (Gouraud). The two differ by the shading's
//     non-linearity inside a pixel-sized triangle (measured in docs/views.md); the forward warp's
//     cached and uncached frames are identical.
//   - specular (when any material has it): ShadeSpecular at the interpolated point.
// Misses keep the background; the closest hit decides among references (no blending).
#pragma once

#include <span>

#include "core/bvh.h"
#include "core/warp.h"

namespace relight {

// `bvh` holds sources[i].mesh as its mesh i (every source must have a full-resolution mesh).
// INVALID_ARGUMENT when a source is invalid, has no mesh, or the BVH's mesh count differs.
StatusOr<Frame> RenderRayCast(const Camera& desired, const SceneBvh& bvh,
                              std::span<const ViewSource> sources, std::span<const Light> lights,
                              const MaterialTable& materials, const RenderOptions& options);

}  // namespace relight
