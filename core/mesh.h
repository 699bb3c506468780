// ComponentMesh: the triangles of one reference's connected components, back-projected in double
// and stored as float relative to a scene origin, plus one normal per pixel.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "core/reference.h"
#include "core/segment.h"

namespace relight {

struct Triangle {
  uint32_t v[3];  // vertex indices; for a full-resolution mesh vertex index = pixel index v*W+u
};

struct ComponentMesh {
  // World position of vertex i is origin + vertices[i] (computed in double, rounded once).
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3f> vertices;
  std::vector<Triangle> triangles;
  std::vector<int32_t> triangle_component;  // component label of each triangle
  // Geometric error bound (scene units, absolute) of this mesh against the full-resolution mesh;
  // 0 for the full-resolution mesh. Shadow-ray offsets include it.
  double max_error = 0.0;
  size_t num_triangles() const { return triangles.size(); }
};

struct MeshOptions {
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
};

struct PreprocessedReference {
  Segmentation segmentation;
  ComponentMesh mesh;  // full resolution: vertex index = pixel index
  cv::Mat3f normals;   // per-pixel world-space unit normal toward the camera; 0 for background
};

// Builds the full-resolution mesh: one vertex per pixel (background pixels get a vertex at the
// origin that no triangle uses), two triangles per 2x2 quad fully inside one component (split
// along the diagonal with the smaller disparity difference), one where exactly three corners
// connect.
ComponentMesh BuildComponentMesh(const ReferenceImage& ref, const Segmentation& seg,
                                 const MeshOptions& options = {});

// Per-pixel normals: area-weighted average of the normals of the pixel's triangles of its own
// component, oriented toward the reference camera. Triangle normals are recomputed in double from
// the disparity (camera frame), not from the float vertices. Fallback for a pixel with no
// triangle (docs/preprocessing.md): the cross product of its row and column tangents to connected
// neighbours; with only one tangent, the direction toward the camera made perpendicular to it;
// with none (an isolated pixel, a dropped component), the direction toward the camera. Never
// NaN: background pixels get (0, 0, 0). `mesh` must be the full-resolution mesh of `seg`.
cv::Mat3f EstimateNormals(const ReferenceImage& ref, const Segmentation& seg,
                          const ComponentMesh& mesh);

// Segmentation + full-resolution mesh + normals of one reference (the preprocessing stage).
PreprocessedReference Preprocess(const ReferenceImage& ref,
                                 const SegmentationOptions& segmentation_options = {},
                                 const MeshOptions& mesh_options = {});

// PLY export for inspection (binary little-endian, only the vertices that triangles use): one
// colour per component. Errors name the path.
Status WritePly(const ComponentMesh& mesh, const std::string& path);

}  // namespace relight
