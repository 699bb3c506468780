// GroundTruth: an exact ray tracer of a SynthScene (Embree through core/bvh.h), producing the
// reference images the pipeline consumes and the true answers it is scored against: true depth,
// normals and object ids per pixel, true shadow-ray visibility, and truly relit images with the
// shading model of core/shade.h.
//
// Precision: the BVH holds the scene's triangles as float relative to the centre of the scene
// bounds (SceneBvh origin). Embree finds which triangle a ray hits; the hit is then recomputed in
// double against that triangle's plane, so depth, disparity and the surface point are exact to
// double rounding whatever the scene's scale or offset (1e-3 ... 1e4, offsets of 1e5).
//
// Normals are the flat geometric normals of the true triangles (the truth *is* the tessellated
// mesh), unit length, oriented toward the viewer of the primary ray.
//
// Shadow rays start at the true surface point moved along its viewer-facing normal by
// shadow_offset() = 1e-5 x the diagonal of the scene bounds (about 300 x the float rounding of
// the BVH's local coordinates, which span at most half that diagonal; far below every feature
// size of the built-in scenes), and stop the same distance short of a finite light sample.
// Visibility of a light at a point (core/shade.h): with per-sample weights w_s = luminance of
// E_s max(0, n.w_s), V = sum_s w_s u_s / sum_s w_s, u_s = 1 when sample s is unblocked. Where no
// sample carries light (the point faces away, is outside a spot cone or beyond range) V is the
// plain fraction of unblocked samples instead (the geometric visibility). Area lights use
// `area_samples` stratified samples (rounded down to a square, at least 1), jittered inside their
// strata by a hash of (pixel, sample) with a fixed seed: deterministic and independent of thread
// scheduling. Rows are rendered in parallel with TBB.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <opencv2/core.hpp>
#include <span>

#include "core/bvh.h"
#include "core/camera.h"
#include "core/lights.h"
#include "core/reference.h"
#include "core/status.h"
#include "core/synth/scenes.h"

namespace relight {

struct TrueHit {
  bool hit = false;
  int object_id = -1;       // -1: the ray left the scene
  size_t object_index = 0;  // index into SynthScene::objects
  size_t triangle = 0;      // index into that object's triangles
  double t = 0;             // ray parameter of the hit (for a camera pixel ray: depth z)
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // world, double
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();    // unit, facing the ray's origin
};

class GroundTruth {
 public:
  // Builds the BVH of the scene (copied; the GroundTruth owns it). INVALID_ARGUMENT for a scene
  // with no triangles, a triangle index out of range or a non-finite vertex (named by object and
  // vertex); Embree failures are passed on.
  static StatusOr<GroundTruth> Create(const SynthScene& scene);

  const SynthScene& scene() const { return *scene_; }
  double shadow_offset() const { return shadow_offset_; }

  // Closest hit along origin + t dir, t > 0 (dir need not be unit; t is in units of |dir|).
  TrueHit Trace(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir) const;
  // The primary ray through pixel centre (u, v): t is the depth z along the optical axis.
  TrueHit TracePixel(const Camera& camera, int u, int v) const;

  // Visibility (as the header comment defines it) of `light` at a hit; 0 for a miss. `u`, `v`
  // select the jitter (the pixel the hit belongs to).
  float Visibility(const TrueHit& hit, const Light& light, int area_samples, int u, int v) const;

  // One primary ray per pixel centre. colour = albedo (ambient-only image, k_a = 1), disparity =
  // 1 / z of the hit (0 for a miss), albedo, normals (unit, facing the camera; 0 for a miss),
  // object_id (-1 for a miss). name = the scene's name.
  ReferenceImage RenderReference(const Camera& camera) const;

  // The true relit image: per pixel ShadeViewIndependent + ShadeSpecular (eye = camera centre)
  // with the scene's materials and albedos and exact per-light visibility. Black for a miss.
  // Area lights are shaded with `area_samples` samples (their own `samples` is replaced).
  cv::Mat3f RenderRelit(const Camera& camera, std::span<const Light> lights,
                        int area_samples) const;

  // Visibility of `light` at the TRUE surface point of every pixel of `ref` (recomputed from the
  // primary ray of ref.camera, not from its float disparity). 0 for background pixels. This is
  // the ground truth the visibility benchmark scores against.
  cv::Mat1f TrueVisibility(const ReferenceImage& ref, const Light& light, int area_samples) const;

 private:
  GroundTruth() = default;
  // Shadow-ray visibility of one light for `n` hits of one image row (u = 0 .. n-1 of row v).
  void RowVisibility(std::span<const TrueHit> hits, const Light& light, int area_samples, int v,
                     std::span<float> out) const;
  void TraceRow(const Camera& camera, int v, std::span<TrueHit> hits) const;

  std::shared_ptr<const SynthScene> scene_;
  std::shared_ptr<const SceneBvh> bvh_;
  double shadow_offset_ = 0;
};

// ---- Ground truth for segmentation edges ---------------------------------------------------
// (docs/preprocessing.md, "Ground truth for split edges"; bench/preprocess_bench.cpp scores the
// segmenter against it.)
//
// ProbeEdge: the true surface along the image segment from pa to pb (pixel coordinates; ha, hb
// the hits of their rays), refined below the pixel. Sub-intervals whose end hits are more than
// `tau` (scene units) apart are bisected, down to 2^-kEdgeProbeDepth px; one still open there is
// a discontinuity of the true surface. The segment then reads: pa's sheet (continuous from pa to
// the first discontinuity), possibly sub-pixel pieces (a crack or window onto a surface behind, a
// sliver in front, background), and pb's sheet (from the last discontinuity on). sheet_gap is the
// distance between the end of pa's sheet and the start of pb's: the gap a triangle between the
// two samples would bridge; exactly 0 when the segment has no discontinuity (the surface is
// continuous there, however steep or folded).
constexpr int kEdgeProbeDepth = 20;
struct EdgeProbe {
  double sheet_gap = 0;
  int discontinuities = 0;
  bool background = false;  // a sub-ray found no surface
  int rays = 0;             // sub-rays traced
};
EdgeProbe ProbeEdge(const GroundTruth& gt, const Camera& camera, const Eigen::Vector2d& pa,
                    const TrueHit& ha, const Eigen::Vector2d& pb, const TrueHit& hb, double tau);

// The class of an edge between two foreground pixels, from its probe's sheet gap in footprints
// of the nearer pixel (z / f), whether the pixels see the same object, and the angle between
// their true normals:
//   kJump        gap > jump_footprints: must split;
//   kContact     otherwise, different objects (not scored);
//   kCrease      no discontinuity at all (gap exactly 0), same object, normals more than
//                crease_deg apart: the surface is continuous and its slope is not — must stay
//                connected. An edge across a real gap, however small, is an occlusion, not a
//                crease, whatever its normals (e.g. the teapot's lid seen past the body's rim);
//   kContinuous  the rest (gap in [0, jump_footprints], same object): scored as continuous.
enum class TrueEdgeClass { kJump, kContact, kCrease, kContinuous };
struct TrueEdgeCriteria {
  double jump_footprints = 3.0;
  double crease_deg = 20.0;
};
TrueEdgeClass ClassifyTrueEdge(double gap_footprints, bool same_object, double normal_angle_deg,
                               const TrueEdgeCriteria& criteria = {});

}  // namespace relight
