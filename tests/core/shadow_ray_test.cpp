// Shadow-ray offsets (core/shadow_ray.h): the offset's parts, and rays that start off the surface
// and stop short of the light. The pass's own rays against these: visibility_test.cpp
// (VisibilitySurface.PassRaysMatchSpawnShadowRay).
#include "core/shadow_ray.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace relight {
namespace {

TEST(SpawnShadowRay, OffsetScalesWithFootprintErrorAndMagnitude) {
  const Eigen::Vector3d p(1, 2, 3);
  const double a = ShadowRayOffset(p, 0.01, 0.0, 0.5);
  const double b = ShadowRayOffset(p, 0.02, 0.0, 0.5);
  EXPECT_NEAR(b - a, 0.005, 1e-12);
  EXPECT_NEAR(ShadowRayOffset(p, 0.01, 0.25, 0.5) - a, 0.25, 1e-12);
  // Float part: grows with |p|, ~ gamma(8) |p|_1 (pbrt's bound).
  EXPECT_GT(FloatErrorBound(Eigen::Vector3d(1e4, 0, 0)), 1e4 * 4e-7);
  EXPECT_LT(FloatErrorBound(Eigen::Vector3d(1e4, 0, 0)), 1e4 * 6e-7);
  EXPECT_EQ(FloatErrorBound(Eigen::Vector3d::Zero()), 0.0);
}

TEST(SpawnShadowRay, StartsOffTheSurfaceAndStopsShortOfTheLight) {
  const Eigen::Vector3d p(0.5, -0.25, 0), n(0, 0, 1);
  const Eigen::Vector3d light(1.5, 0.75, 2);
  const double dist = (light - p).norm();
  const Eigen::Vector3d wi = (light - p) / dist;
  const double off = ShadowRayOffset(p, 0.01, 0, 0.5);
  ShadowRay ray;
  ASSERT_TRUE(SpawnShadowRay(p, n, wi, dist, off, &ray));
  EXPECT_NEAR(ray.org[2], off, 1e-7);  // moved along the normal toward the light
  EXPECT_FLOAT_EQ(ray.tnear, static_cast<float>(off));
  const Eigen::Vector3d o(ray.org[0], ray.org[1], ray.org[2]);
  const Eigen::Vector3d end = o + Eigen::Vector3d(ray.dir[0], ray.dir[1], ray.dir[2]) * ray.tfar;
  EXPECT_LT((end - light).norm(), 2 * off);
  EXPECT_GT((end - light).norm(), 0.9 * off);
  // Directional: unbounded.
  ASSERT_TRUE(SpawnShadowRay(p, n, wi, std::numeric_limits<double>::infinity(), off, &ray));
  EXPECT_TRUE(std::isinf(ray.tfar));
  // A light inside the bound needs no ray.
  EXPECT_FALSE(SpawnShadowRay(p, n, Eigen::Vector3d(0, 0, 1), 0.5 * off, off, &ray));
  EXPECT_FALSE(SpawnShadowRay(p, n, Eigen::Vector3d(0, 0, 1), 0.0, off, &ray));
}

}  // namespace
}  // namespace relight
