// Built-in synthetic scenes whose geometry, materials and lights are known exactly, and the
// cameras that look at them. docs/synthetic-scenes.md describes each scene.
//
// World convention: right-handed, +z up, ground plane z = 0 (before `scale`/`offset`), scene units.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>
#include <unordered_map>
#include <vector>

#include "core/camera.h"
#include "core/lights.h"
#include "core/shade.h"
#include "core/status.h"
#include "core/synth/shapes.h"

namespace relight {

struct SynthScene {
  std::string name;
  // One mesh per object; object ids are distinct (the ground / table / floor is id 0).
  std::vector<TriangleMesh> objects;
  // Shading parameters per object id (core/shade.h). k_a is the weight of the albedo in the relit
  // image; reference images are rendered ambient-only with k_a = 1 (colour = albedo).
  MaterialTable materials;
  // Diffuse albedo rho (linear RGB) per object id; distinct per object.
  std::unordered_map<int, Eigen::Vector3f> albedo;
  // Bounds of every vertex of every object (after scale / offset).
  Eigen::AlignedBox3d bounds;
  std::vector<Light> default_lights;
  // The world transform the scene was built with: x_world = scale * x_scene + offset.
  double scale = 1.0;
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();

  // Albedo of an object id; black for ids the scene does not have (e.g. -1, background).
  Eigen::Vector3f AlbedoFor(int object_id) const;
};

// "teapot", "maze", "tabletop".
std::vector<std::string> SceneNames();

// Builds a scene, then maps it by x -> scale * x + offset (vertices, bounds, lights). Light
// quantities transform so that every image is unchanged: positions, sizes and ranges scale, point
// and spot intensities (W/sr) are multiplied by scale^2 (so I / r^2 is invariant), directional
// irradiance and area radiance are unchanged. Errors: NOT_FOUND for an unknown name (listing the
// known ones) or missing teapot data; INVALID_ARGUMENT for a scale that is not finite and > 0 or
// a non-finite offset.
StatusOr<SynthScene> MakeScene(const std::string& name, double scale = 1.0,
                               const Eigen::Vector3d& offset = Eigen::Vector3d::Zero());

// Applies x -> scale * x + offset to a scene as MakeScene describes (scale > 0, checked).
void TransformScene(SynthScene& scene, double scale, const Eigen::Vector3d& offset);

// ---- Cameras -------------------------------------------------------------------------------
// Reference and desired cameras sit on one elevated ring around the centre of the scene bounds,
// looking at that centre with +z up (image rows point down-world): elevation kRingElevationDeg,
// horizontal field of view kRingFovDeg, square pixels, principal point at the image centre.
// Azimuth of view fraction f (0 <= f < 1 goes once around) is kRingAzimuth0Deg + 360 f, measured
// counter-clockwise from +x seen from above. Each camera's distance is the smallest for which all
// eight corners of the bounds project inside the image with a margin of 2 % of its size, so every
// camera sees the whole scene. Deterministic.
inline constexpr double kRingElevationDeg = 35.0;
inline constexpr double kRingFovDeg = 50.0;
inline constexpr double kRingAzimuth0Deg = -60.0;

// `count` cameras at fractions i / count, i = 0 .. count-1. Empty when count < 1, width < 1 or
// height < 1 (callers validate user input first).
std::vector<Camera> ReferenceCameras(const SynthScene& scene, int count, int width, int height);
// The camera at azimuth fraction f (any real number; f = i / count is reference i exactly, so
// f = (i + 0.5) / count lies halfway between references i and i + 1). An empty camera (width 0)
// when width < 1 or height < 1.
Camera ViewBetween(const SynthScene& scene, double azimuth_fraction, int width, int height);

}  // namespace relight
