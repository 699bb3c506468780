// Shadow rays from reference pixels. Used by the visibility pass (core/visibility.h), whose packet
// generator (core/shadow_packet.h) evaluates the same formulas sixteen lanes at a time, by the
// Scene's point queries and by the benchmark's bare-Embree rays.
//
// Ray origins (SpawnShadowRay, the one place that owns every offset; never a fixed epsilon):
//   offset = footprint_factor * z / f   (pixel footprint: other references' meshes of the same
//                                        surface deviate from this one by up to a fraction of it)
//          + occluder_max_error         (simplified shadow meshes: the simplifier's bound)
//          + gamma(8) * |p_local|_1     (float error of the point and of Embree's float
//                                        intersection test, after pbrt-v4's OffsetRayOrigin)
//   The origin moves by `offset` along the normal toward the light, tnear = offset, and the ray
//   stops short of the light by the same bound plus the light point's float error.
#pragma once

#include <Eigen/Core>

#include "core/bvh.h"  // ShadowRay

namespace relight {

// Float rounding: u = 2^-24 (binary32) and pbrt's gamma(n) = n u / (1 - n u), the relative error
// bound of n chained float operations.
inline constexpr double kFloatUnitRoundoff = 0x1p-24;
constexpr double FloatGamma(int n) { return n * kFloatUnitRoundoff / (1 - n * kFloatUnitRoundoff); }

// Float error bound of a point in the BVH's local frame: gamma(8) * (|x| + |y| + |z|), gamma(n) =
// n u / (1 - n u), u = 2^-24.
double FloatErrorBound(const Eigen::Vector3d& p_local);
// The origin offset (scene units) of a shadow ray from a point at `p_local` whose pixel footprint
// is `footprint` (z / f) on a scene whose occluders have error bound `occluder_max_error`.
double ShadowRayOffset(const Eigen::Vector3d& p_local, double footprint, double occluder_max_error,
                       double footprint_factor);
// Builds the shadow ray from surface point `p_local` (BVH frame, double) with unit normal `n`
// toward unit direction `wi` to a light point at `distance` (+inf: directional). `offset` from
// ShadowRayOffset. Returns false when no ray is needed: the light point is within the offset bound
// of the origin (nothing can lie between them that is not the surface itself; the pixel counts
// as lit).
bool SpawnShadowRay(const Eigen::Vector3d& p_local, const Eigen::Vector3d& n,
                    const Eigen::Vector3d& wi, double distance, double offset, ShadowRay* ray);

}  // namespace relight
