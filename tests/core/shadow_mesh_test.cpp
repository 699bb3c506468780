// The shadow BVH's mesh filter (core/shadow_mesh.h).
#include "core/shadow_mesh.h"

#include <gtest/gtest.h>

#include <vector>

namespace relight {
namespace {

Camera Look(const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  auto c = Camera::LookAt(64, 64, 50, eye, target, Eigen::Vector3d(0, 0, 1));
  EXPECT_TRUE(c.ok()) << c.status();
  return *c;
}

TEST(DropGrazingTriangles, DropsTrianglesWithEdgesAlongTheLineOfSight) {
  const Camera cam = Look({0, 0, 0}, {0, 5, 0});  // looking along +y, +z up
  ComponentMesh m;
  // 0: frontal (facing the camera). 1: a veil from depth 5 to 8 along the line of sight through
  // (0, 5, 0.5). 2: tilted, its smallest edge angle to the line of sight about 33 degrees.
  m.vertices = {{0, 5, 0},        {0.1f, 5, 0}, {0, 5, 0.1f},  {0, 5, 0.5f},    {0, 8, 0.8f},
                {0.05f, 5, 0.5f}, {0, 5, -1},   {0.1f, 5, -1}, {0, 5.1f, -1.1f}};
  m.triangles = {{{0, 1, 2}}, {{3, 4, 5}}, {{6, 7, 8}}};
  m.triangle_component = {0, 1, 2};
  m.max_error = 0.25;
  int64_t dropped = -1;
  const ComponentMesh out = DropGrazingTriangles(m, cam, 12.5, &dropped);
  EXPECT_EQ(dropped, 1);
  ASSERT_EQ(out.triangles.size(), 2u);
  EXPECT_EQ(out.triangle_component, (std::vector<int32_t>{0, 2}));
  EXPECT_EQ(out.vertices.size(), m.vertices.size());
  EXPECT_EQ(out.max_error, 0.25);
  // Angle 0: unchanged.
  const ComponentMesh same = DropGrazingTriangles(m, cam, 0.0, &dropped);
  EXPECT_EQ(dropped, 0);
  EXPECT_EQ(same.triangles.size(), 3u);
  // 40 degrees also drops the tilted triangle (33 degrees), not the frontal one.
  const ComponentMesh strict = DropGrazingTriangles(m, cam, 40.0, &dropped);
  EXPECT_EQ(dropped, 2);
  EXPECT_EQ(strict.triangle_component, (std::vector<int32_t>{0}));
}

}  // namespace
}  // namespace relight
