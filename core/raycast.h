// Ray-cast view mode: primary rays from the desired camera into the full-resolution component
// meshes of every reference (one SceneBvh, mesh_id = source index, vertex index = pixel index),
// the hit point gathering every reference's data by bilinear reprojection (core/raycast_gather.h;
// the hit triangle's barycentrics only as its own source's fallback). No holes inside surfaces
// and exact occlusion between references, at the price of one primary ray per pixel. The BVH may
// hold one sheet per surface instead of every reference's (core/primary_sheets.h; the server
// builds it so): of the hit triangle only X, the skirt test's cos against its own reference and
// the sign of its plane (sources behind it) are used below, and the gathering is the same
// whichever coincident sheet a ray hits.
//
// Per desired pixel (u, v): ray origin C (the desired centre, in the BVH's local frame), direction
// P x (camera-z 1), so the hit distance t is the depth z in the desired camera. Rays are traced
// in 4 x 4 tiles (packets of 16, coherent), tile rows in parallel (TBB).
// At a hit, the surface point gathers the data of every source that sees it (core/raycast_gather.h,
// which specifies the blend).
// Skirts: an edge-on triangle of the hit source (|cos| of its geometric normal against the ray to
// its own centre below kRayCastGrazingCos) that no other source confirms is most likely a sheet
// across a depth step that the segmentation kept; the ray is retraced from just behind it
// (tnear = t (1 + kRayCastRetraceStep), up to kRayCastMaxRetraces rounds; a ray that then misses
// keeps its first hit).
// Misses: a ray exactly through a mesh vertex can slip between its triangles (float edge tests);
// each missed ray within kRayCastMissReach columns of a usable hit of its tile row (4 rows) is
// retraced once kRayCastMissJitter pixels off the centre (misses far from every hit are
// background: not retraced).
// Silhouettes: missed pixels next to hits take a border pixel's square splat when the references'
// samples put the outline beyond it (core/raycast_silhouette.h).
#pragma once

#include <span>

#include "core/bvh.h"
#include "core/frame.h"
#include "core/view_source.h"

namespace relight {

struct ViewWorkspace;  // core/view_workspace.h (not used by the ray cast)

inline constexpr double kRayCastMissJitter = 1e-3;   // pixels: retrace offset of missed rays
inline constexpr int kRayCastMissReach = 2;          // columns: misses near a hit retraced
inline constexpr int kRayCastMaxRetraces = 3;        // rounds of looking behind skirts
inline constexpr float kRayCastRetraceStep = 1e-4f;  // relative tnear step behind a hit

// Rays are traced in float: a direction's rounding (about 6e-8 rad) must stay well below a
// pixel's angle 1 / f. Beyond this focal length (the larger of fx, fy; 0.06 px of error at it; a
// 512-px view of 0.03 degrees) Scene::Render draws ray-cast requests with the forward warp, which
// is in double (a fov of 1e-5 degrees put hits ~180 px off, silently).
inline constexpr double kMaxRayCastFocalPixels = 1e6;

// `bvh` holds sources[i].mesh as its mesh i (every source must have a full-resolution mesh).
// INVALID_ARGUMENT when a source is invalid, has no mesh, or the BVH's mesh count differs.
StatusOr<Frame> RenderRayCast(const Camera& desired, const SceneBvh& bvh,
                              std::span<const ViewSource> sources, std::span<const Light> lights,
                              const MaterialTable& materials, const RenderOptions& options);
// The same signature as RenderForwardWarp's workspace overload; the ray cast keeps no buffers in
// a ViewWorkspace, so `workspace` is not used.
StatusOr<Frame> RenderRayCast(const Camera& desired, const SceneBvh& bvh,
                              std::span<const ViewSource> sources, std::span<const Light> lights,
                              const MaterialTable& materials, const RenderOptions& options,
                              ViewWorkspace* workspace);

}  // namespace relight
