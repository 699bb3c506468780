// The ground-truth ray tracer (core/synth/ground_truth.h) against analytic answers.
#include "core/synth/ground_truth.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "core/synth/scenes.h"
#include "core/synth/shapes.h"

namespace relight {
namespace {

constexpr double kPi = 3.14159265358979323846;

// A scene of the given meshes with ids 0.., albedo 0.5 + 0.1 id, default (diffuse) materials with
// k_a = 0.1.
SynthScene CustomScene(std::vector<TriangleMesh> meshes) {
  SynthScene s;
  s.name = "custom";
  for (size_t i = 0; i < meshes.size(); ++i) {
    meshes[i].object_id = static_cast<int>(i);
    s.albedo[static_cast<int>(i)] = Eigen::Vector3f::Constant(0.5f + 0.1f * i);
    s.bounds.extend(Bounds(meshes[i]));
  }
  s.objects = std::move(meshes);
  s.materials.default_material.ambient = 0.1f;
  return s;
}

Camera Look(int w, int h, double fov, const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
            const Eigen::Vector3d& up = Eigen::Vector3d::UnitZ()) {
  auto c = Camera::LookAt(w, h, fov, eye, target, up);
  EXPECT_TRUE(c.ok()) << c.status();
  return *c;
}

TEST(GroundTruthTest, CreateRejectsBadScenes) {
  SynthScene empty;
  empty.name = "empty";
  auto e = GroundTruth::Create(empty);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(e.status().message().find("no triangles"), std::string::npos);

  TriangleMesh bad = MakeBox({0, 0, 0}, {1, 1, 1});
  bad.triangles[3][1] = 42;
  auto b = GroundTruth::Create(CustomScene({bad}));
  ASSERT_FALSE(b.ok());
  EXPECT_NE(b.status().message().find("triangle 3"), std::string::npos) << b.status();

  TriangleMesh nan = MakeBox({0, 0, 0}, {1, 1, 1});
  nan.vertices[5].y() = std::nan("");
  auto n = GroundTruth::Create(CustomScene({nan}));
  ASSERT_FALSE(n.ok());
  EXPECT_NE(n.status().message().find("vertex 5"), std::string::npos) << n.status();
}

// A plane at known distance: disparity is 1/z exactly, at every scale and offset.
TEST(GroundTruthTest, PlaneDisparityIsOneOverZ) {
  for (const auto& [scale, offset] :
       std::vector<std::pair<double, Eigen::Vector3d>>{{1.0, Eigen::Vector3d::Zero()},
                                                       {1e-3, Eigen::Vector3d(1e5, -1e5, 1e5)},
                                                       {1e4, Eigen::Vector3d(1e5, 0, 0)}}) {
    TriangleMesh plane = MakePlane(40, 40);
    Scale(plane, scale);
    Translate(plane, offset);
    auto gt = GroundTruth::Create(CustomScene({plane}));
    ASSERT_TRUE(gt.ok()) << gt.status();
    // Straight down from height 2.5: constant depth.
    const Camera down =
        Look(48, 36, 60, offset + scale * Eigen::Vector3d(0.2, 0.1, 2.5),
             offset + scale * Eigen::Vector3d(0.2, 0.1, 0), Eigen::Vector3d::UnitY());
    const ReferenceImage top = gt->RenderReference(down);
    const double expect = 1.0 / (2.5 * scale);
    for (int v = 0; v < 36; ++v)
      for (int u = 0; u < 48; ++u)
        ASSERT_NEAR(top.disparity(v, u), expect, 1e-6 * expect)
            << u << "," << v << " scale " << scale;
    // Oblique: z = -C_z / d_z for the pixel ray d (camera-z 1), from the plane equation.
    const Camera tilt = Look(64, 48, 70, offset + scale * Eigen::Vector3d(0.3, -2.0, 2.5),
                             offset + scale * Eigen::Vector3d(0, 1, 0));
    const ReferenceImage ref = gt->RenderReference(tilt);
    int checked = 0;
    for (int v = 0; v < 48; ++v)
      for (int u = 0; u < 64; ++u) {
        const Eigen::Vector3d d = tilt.Ray(u, v);
        if (d.z() >= 0) {
          EXPECT_EQ(ref.disparity(v, u), 0.0f);
          EXPECT_EQ(ref.object_id(v, u), -1);
          continue;
        }
        const double z = -(tilt.center().z() - offset.z()) / d.z();
        const Eigen::Vector3d X = tilt.center() + z * d;
        if (std::abs(X.x() - offset.x()) > 19 * scale || std::abs(X.y() - offset.y()) > 19 * scale)
          continue;  // near or past the plane's edge
        ASSERT_NEAR(ref.disparity(v, u), 1.0 / z, 1e-6 / z) << u << "," << v << " scale " << scale;
        ++checked;
      }
    EXPECT_GT(checked, 1000);
  }
}

TEST(GroundTruthTest, DepthReprojectsOntoItsOwnPixelCentres) {
  for (double scale : {1.0, 1e4}) {
    auto scene = MakeScene("teapot", scale, Eigen::Vector3d(1e5, 2e5, 0));
    ASSERT_TRUE(scene.ok()) << scene.status();
    auto gt = GroundTruth::Create(*scene);
    ASSERT_TRUE(gt.ok()) << gt.status();
    double worst_px = 0, worst_disp = 0;
    int hits = 0;
    for (const Camera& cam : ReferenceCameras(*scene, 3, 96, 72)) {
      const ReferenceImage ref = gt->RenderReference(cam);
      for (int v = 0; v < cam.height(); ++v)
        for (int u = 0; u < cam.width(); ++u) {
          const TrueHit h = gt->TracePixel(cam, u, v);
          ASSERT_EQ(h.hit, ref.disparity(v, u) > 0);
          ASSERT_EQ(h.hit ? h.object_id : -1, ref.object_id(v, u));
          if (!h.hit) continue;
          ++hits;
          const Eigen::Vector3d p = cam.Project(h.position);
          worst_px = std::max({worst_px, std::abs(p.x() - u), std::abs(p.y() - v)});
          EXPECT_NEAR(p.z(), h.t, 1e-9 * h.t);
          worst_disp = std::max(worst_disp, std::abs(ref.disparity(v, u) * h.t - 1.0));
          // The float disparity back-projects onto the same pixel centre too.
          const Eigen::Vector3d q = cam.Project(cam.Backproject(u, v, ref.disparity(v, u)));
          worst_px = std::max({worst_px, std::abs(q.x() - u), std::abs(q.y() - v)});
        }
    }
    EXPECT_GT(hits, 3 * 96 * 72 / 5);
    EXPECT_LE(worst_px, 1e-4) << "scale " << scale;
    EXPECT_LE(worst_disp, 1e-6) << "scale " << scale;
  }
}

TEST(GroundTruthTest, NormalsUnitFacingTheCameraAndMatchTheShapes) {
  for (const std::string& name : SceneNames()) {
    auto scene = MakeScene(name);
    ASSERT_TRUE(scene.ok());
    auto gt = GroundTruth::Create(*scene);
    ASSERT_TRUE(gt.ok());
    for (const Camera& cam : ReferenceCameras(*scene, 2, 80, 60)) {
      const ReferenceImage ref = gt->RenderReference(cam);
      int fg = 0;
      for (int v = 0; v < 60; ++v)
        for (int u = 0; u < 80; ++u) {
          const cv::Vec3f n = ref.normals(v, u);
          const Eigen::Vector3d nn(n[0], n[1], n[2]);
          if (ref.disparity(v, u) == 0) {
            EXPECT_EQ(nn.norm(), 0.0);
            EXPECT_EQ(ref.object_id(v, u), -1);
            EXPECT_EQ(ref.colour(v, u), cv::Vec3f(0, 0, 0));
            continue;
          }
          ++fg;
          ASSERT_LE(std::abs(nn.norm() - 1.0), 1e-6) << name << " " << u << "," << v;
          const Eigen::Vector3d X = cam.Backproject(u, v, ref.disparity(v, u));
          ASSERT_GT(nn.dot(cam.center() - X), 0) << name << " " << u << "," << v;
          const Eigen::Vector3f a = scene->AlbedoFor(ref.object_id(v, u));
          EXPECT_EQ(ref.colour(v, u), cv::Vec3f(a.x(), a.y(), a.z()));
          EXPECT_EQ(ref.albedo(v, u), ref.colour(v, u));
          if (ref.object_id(v, u) == 0) {
            EXPECT_NEAR(nn.z(), 1.0, 1e-6);  // the ground faces up
          }
          if (name == "tabletop" && ref.object_id(v, u) == 3) {
            // The large sphere (centre (0.1, -0.4, 0.3), 48 x 24 facets): flat facet normals stay
            // within a facet's half-angle of the radial direction.
            const Eigen::Vector3d radial = (X - Eigen::Vector3d(0.1, -0.4, 0.3)).normalized();
            EXPECT_GT(nn.dot(radial), std::cos(8.0 * kPi / 180)) << u << "," << v;
          }
        }
      EXPECT_GT(fg, 80 * 60 / 6) << name;
    }
  }
}

// A unit box on a plane under a point light straight above it at height 3: a plane point (x, y)
// outside the footprint is in shadow exactly when max(|x|, |y|) <= 0.75 (its ray to the light
// passes z = 1 at 2/3 of its offset, inside the top face iff 2/3 max(|x|, |y|) <= 0.5).
TEST(GroundTruthTest, BoxCastsTheAnalyticShadowOfAPointLight) {
  SynthScene s = CustomScene({MakePlane(8, 8), MakeBox({-0.5, -0.5, 0}, {0.5, 0.5, 1})});
  auto gt = GroundTruth::Create(s);
  ASSERT_TRUE(gt.ok());
  Light light;
  light.kind = LightKind::kPoint;
  light.position = {0, 0, 3};
  light.intensity = Eigen::Vector3f::Constant(9.0f);
  const Light lights[] = {light};
  const Camera cams[] = {Look(200, 200, 40, {0, 0, 6}, {0, 0, 0}, Eigen::Vector3d::UnitY()),
                         Look(200, 150, 50, {2.5, -3.0, 3.0}, {0, 0, 0.3})};
  int shadowed = 0, lit = 0, top = 0, side = 0;
  for (const Camera& cam : cams) {
    const ReferenceImage ref = gt->RenderReference(cam);
    const cv::Mat1f vis = gt->TrueVisibility(ref, light, 1);
    const cv::Mat3f relit = gt->RenderRelit(cam, lights, 1);
    for (int v = 0; v < cam.height(); ++v)
      for (int u = 0; u < cam.width(); ++u) {
        const int id = ref.object_id(v, u);
        if (id < 0) {
          EXPECT_EQ(vis(v, u), 0.0f);
          EXPECT_EQ(relit(v, u), cv::Vec3f(0, 0, 0));
          continue;
        }
        const TrueHit h = gt->TracePixel(cam, u, v);
        const Eigen::Vector3d X = h.position;
        if (id == 1) {
          if (X.z() > 1 - 1e-9) {
            EXPECT_EQ(vis(v, u), 1.0f);
            ++top;
          } else if (X.z() < 0.99) {  // a side, away from the top edge (the offset moves rays
                                      // that start within a few offsets of it over the edge)
            EXPECT_EQ(vis(v, u), 0.0f)
                << X.transpose() << " n " << h.normal.transpose() << " px " << u << ","
                << v;  // sides face away from a light above the box
            ++side;
          }
          continue;
        }
        const double m = std::max(std::abs(X.x()), std::abs(X.y()));
        if (std::abs(m - 0.75) < 2e-3) continue;  // the shadow's edge, within the offset bound
        const float expect_vis = m < 0.75 ? 0.0f : 1.0f;
        ASSERT_EQ(vis(v, u), expect_vis) << "pixel " << u << "," << v << " at " << X.transpose();
        // Relit: k_a rho + rho / pi * I cos(theta) / r^2 * V with cos(theta) = 3 / r.
        const double r = (light.position - X).norm();
        const double rho = 0.5;
        const double expect = 0.1 * rho + rho / kPi * 9.0 * (3.0 / r) / (r * r) * expect_vis;
        EXPECT_NEAR(relit(v, u)[0], expect, 1e-5) << u << "," << v;
        (expect_vis == 0 ? shadowed : lit)++;
      }
  }
  EXPECT_GT(shadowed, 500);
  EXPECT_GT(lit, 5000);
  EXPECT_GT(top, 500);
  EXPECT_GT(side, 500);
}

// The same box under a small square area light at height 3 (half size a): lit, umbra and
// penumbra from the exact segment/box test, and the penumbra's value against a dense estimate.
TEST(GroundTruthTest, AreaLightPenumbraMatchesADenseEstimate) {
  SynthScene s = CustomScene({MakePlane(8, 8), MakeBox({-0.5, -0.5, 0}, {0.5, 0.5, 1})});
  auto gt = GroundTruth::Create(s);
  ASSERT_TRUE(gt.ok());
  const double a = 0.3;
  Light light;
  light.kind = LightKind::kArea;
  light.shape = AreaShape::kRectangle;
  light.position = {0, 0, 3};
  light.direction = {0, 0, -1};
  light.tangent_u = {1, 0, 0};
  light.tangent_v = {0, 1, 0};
  light.half_size = {a, a};
  light.intensity = Eigen::Vector3f::Constant(20.0f);
  // Does the segment from plane point p (outside the footprint) to light point q (z = 3) meet
  // the box? Its part with z <= 1 runs in x-y from p to p + (q - p) / 3; clip it to the square.
  auto blocked = [](const Eigen::Vector2d& p, const Eigen::Vector2d& q) {
    const Eigen::Vector2d e = (q - p) / 3.0;
    double t0 = 0, t1 = 1;
    for (int k = 0; k < 2; ++k) {
      for (double bound : {-0.5, 0.5}) {
        const bool lower = bound < 0;
        if (e[k] == 0) {
          if (lower ? p[k] < bound : p[k] > bound) return false;
          continue;
        }
        const double t = (bound - p[k]) / e[k];
        const bool entering = lower ? e[k] > 0 : e[k] < 0;
        if (entering)
          t0 = std::max(t0, t);
        else
          t1 = std::min(t1, t);
      }
    }
    return t0 <= t1;
  };
  const int kGrid = 41;
  // From high above with a narrow field, so the umbra ring just outside the box is visible.
  const Camera cam = Look(240, 240, 6, {0, 0, 40}, {0, 0, 0}, Eigen::Vector3d::UnitY());
  const ReferenceImage ref = gt->RenderReference(cam);
  const cv::Mat1f vis = gt->TrueVisibility(ref, light, 64);
  int n_lit = 0, n_umbra = 0, n_pen = 0;
  double sum_err = 0, max_err = 0;
  for (int v = 0; v < 240; ++v)
    for (int u = 0; u < 240; ++u) {
      if (ref.object_id(v, u) != 0) continue;
      const TrueHit h = gt->TracePixel(cam, u, v);
      const Eigen::Vector2d p = h.position.head<2>();
      if (p.cwiseAbs().maxCoeff() > 1.2) {
        // Beyond (1.5 + 1.1 a) / 2 < 1.2 in the max norm no segment to the light meets the box.
        EXPECT_EQ(vis(v, u), 1.0f) << u << "," << v;
        ++n_lit;
        continue;
      }
      int blocked_grid = 0, blocked_wide = 0;
      for (int i = 0; i < kGrid; ++i)
        for (int j = 0; j < kGrid; ++j) {
          const Eigen::Vector2d g(-1 + 2.0 * (i + 0.5) / kGrid, -1 + 2.0 * (j + 0.5) / kGrid);
          blocked_grid += blocked(p, a * g);
          blocked_wide += blocked(p, 1.1 * a * g);
        }
      bool umbra = true;  // the blocked set is convex: corners of a wider light decide
      for (double cx : {-1.1 * a, 1.1 * a})
        for (double cy : {-1.1 * a, 1.1 * a}) umbra = umbra && blocked(p, {cx, cy});
      if (blocked_wide == 0) {
        EXPECT_EQ(vis(v, u), 1.0f) << u << "," << v;
        ++n_lit;
      } else if (umbra) {
        EXPECT_EQ(vis(v, u), 0.0f) << u << "," << v;
        ++n_umbra;
      } else if (blocked_grid > 0 && blocked_grid < kGrid * kGrid) {
        const double expect = 1.0 - static_cast<double>(blocked_grid) / (kGrid * kGrid);
        const double err = std::abs(vis(v, u) - expect);
        sum_err += err;
        max_err = std::max(max_err, err);
        ++n_pen;
      }
    }
  EXPECT_GT(n_lit, 10000);
  EXPECT_GT(n_umbra, 200);
  ASSERT_GT(n_pen, 1000);
  // 64 jittered strata against a 41^2 unweighted grid (the cosine weights vary by < 5 % over this
  // small light): a few percent on average, never a whole stratum row.
  EXPECT_LT(sum_err / n_pen, 0.03);
  RecordProperty("penumbra_mean_abs_error", std::to_string(sum_err / n_pen));
  RecordProperty("penumbra_max_abs_error", std::to_string(max_err));
  EXPECT_LT(max_err, 0.15);
}

double Luma(const cv::Vec3f& c) { return (c[0] + c[1] + c[2]) / 3.0; }

// Scaling the whole scene (and its lights, as MakeScene does) leaves every normalized image
// unchanged: ids, normals, disparity x scale, relit radiance and visibility.
TEST(GroundTruthTest, ScaledScenesGiveTheSameNormalizedImages) {
  const int W = 96, H = 72;
  auto base_scene = MakeScene("tabletop");
  ASSERT_TRUE(base_scene.ok());
  auto base = GroundTruth::Create(*base_scene);
  ASSERT_TRUE(base.ok());
  const auto base_cams = ReferenceCameras(*base_scene, 2, W, H);
  for (const auto& [scale, offset] :
       std::vector<std::pair<double, Eigen::Vector3d>>{{1e-3, Eigen::Vector3d(1e5, 1e5, 1e5)},
                                                       {1e4, Eigen::Vector3d::Zero()},
                                                       {1e4, Eigen::Vector3d(1e5, -1e5, 0)}}) {
    auto scene = MakeScene("tabletop", scale, offset);
    ASSERT_TRUE(scene.ok());
    auto gt = GroundTruth::Create(*scene);
    ASSERT_TRUE(gt.ok());
    const auto cams = ReferenceCameras(*scene, 2, W, H);
    for (size_t c = 0; c < cams.size(); ++c) {
      const ReferenceImage a = base->RenderReference(base_cams[c]);
      const ReferenceImage b = gt->RenderReference(cams[c]);
      const cv::Mat3f ra = base->RenderRelit(base_cams[c], base_scene->default_lights, 16);
      const cv::Mat3f rb = gt->RenderRelit(cams[c], scene->default_lights, 16);
      const cv::Mat1f va = base->TrueVisibility(a, base_scene->default_lights[0], 16);
      const cv::Mat1f vb = gt->TrueVisibility(b, scene->default_lights[0], 16);
      int id_mismatch = 0, relit_off = 0, vis_off = 0, fg = 0;
      double worst_disp = 0, worst_normal = 0, sum_relit = 0;
      for (int v = 0; v < H; ++v)
        for (int u = 0; u < W; ++u) {
          const double d_relit = std::abs(Luma(ra(v, u)) - Luma(rb(v, u)));
          sum_relit += d_relit;
          relit_off += d_relit > 1e-3;
          vis_off += std::abs(va(v, u) - vb(v, u)) > 1e-3;
          if (a.object_id(v, u) != b.object_id(v, u)) {
            ++id_mismatch;
            continue;
          }
          if (a.object_id(v, u) < 0) continue;
          ++fg;
          worst_disp =
              std::max(worst_disp, std::abs(b.disparity(v, u) * scale / a.disparity(v, u) - 1.0));
          const cv::Vec3f na = a.normals(v, u), nb = b.normals(v, u);
          worst_normal = std::max(worst_normal, 1.0 - static_cast<double>(na.dot(nb)));
        }
      const int n = W * H;
      EXPECT_GT(fg, n / 6);
      EXPECT_LE(id_mismatch, n / 500) << "scale " << scale;  // silhouette pixels within float eps
      EXPECT_LE(worst_disp, 1e-5) << "scale " << scale;
      EXPECT_LE(worst_normal, 1e-6) << "scale " << scale;
      EXPECT_LE(relit_off, n / 200) << "scale " << scale;
      EXPECT_LE(sum_relit / n, 1e-4) << "scale " << scale;
      EXPECT_LE(vis_off, n / 200) << "scale " << scale;
    }
  }
}

// A composition check, not an accuracy one: RenderRelit is shade.h applied to TrueVisibility (the
// same function on both sides, by design). The parts are checked independently elsewhere:
// RenderRelit against a hand-written Lambert term with an analytic shadow
// (BoxCastsTheAnalyticShadowOfAPointLight), area-light sampling against closed forms
// (Lights.RectangleLightMatchesTheClosedFormIrradianceNearby, ...AnalyticIrradiance...,
// ShadeTest.SphereLightIrradianceMatchesTheAnalyticCap).
TEST(GroundTruthTest, RelitIsDeterministicAndShadesTheTrueVisibility) {
  auto scene = MakeScene("maze");
  ASSERT_TRUE(scene.ok());
  auto gt = GroundTruth::Create(*scene);
  ASSERT_TRUE(gt.ok());
  Light area;
  area.kind = LightKind::kArea;
  area.position = {0.5, -0.5, 1.5};
  area.direction = {0, 0, -1};
  area.half_size = {0.3, 0.3};
  area.intensity = Eigen::Vector3f::Constant(10.0f);
  std::vector<Light> lights = scene->default_lights;
  lights.push_back(area);
  const Camera cam = ReferenceCameras(*scene, 1, 80, 60)[0];
  const cv::Mat3f a = gt->RenderRelit(cam, lights, 16);
  const cv::Mat3f b = gt->RenderRelit(cam, lights, 16);
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
  // Re-shade each pixel from TrueVisibility with shade.h: the same image (maze is diffuse).
  const ReferenceImage ref = gt->RenderReference(cam);
  std::vector<cv::Mat1f> vis;
  for (const Light& l : lights) vis.push_back(gt->TrueVisibility(ref, l, 16));
  std::vector<Light> shaded = lights;
  for (Light& l : shaded)
    if (l.kind == LightKind::kArea) l.samples = 16;
  double worst = 0;
  int partial = 0;
  for (int v = 0; v < 60; ++v)
    for (int u = 0; u < 80; ++u) {
      if (ref.object_id(v, u) < 0) continue;
      const TrueHit h = gt->TracePixel(cam, u, v);
      SurfacePoint p{h.position, h.normal.cast<float>(), scene->AlbedoFor(h.object_id)};
      std::vector<float> pv;
      for (const auto& m : vis) pv.push_back(m(v, u));
      partial += pv.back() > 0 && pv.back() < 1;
      const Eigen::Vector3f c =
          ShadeViewIndependent(p, scene->materials.For(h.object_id), shaded, pv);
      worst = std::max(
          worst,
          static_cast<double>(
              (c - Eigen::Vector3f(a(v, u)[0], a(v, u)[1], a(v, u)[2])).cwiseAbs().maxCoeff()));
    }
  EXPECT_LE(worst, 1e-6);
  EXPECT_GT(partial, 0);  // the area light really produces penumbrae here
}

// ProbeEdge / ClassifyTrueEdge on a box standing on a floor, seen from above and in front: the
// edge across the box's front-top crease is continuous (no discontinuity, gap 0, normals 90°
// apart: a crease); the edge from the box top past its back edge onto the floor is a jump whose
// gap is the analytic distance from the back edge to where the grazing ray meets the floor.
TEST(GroundTruthTest, EdgeProbeFindsCreasesAndJumps) {
  const SynthScene scene =
      CustomScene({MakeBox({-0.5, -0.5, 0}, {0.5, 0.5, 1}), MakeBox({-5, -5, -0.1}, {5, 5, 0})});
  auto gt = GroundTruth::Create(scene);
  ASSERT_TRUE(gt.ok()) << gt.status();
  const Camera cam = Look(256, 256, 40, {3, 0.2, 2.5}, {0, 0, 0.5});
  auto pixel = [&](const Eigen::Vector3d& X) { return cam.Project(X).head<2>().eval(); };
  auto hit = [&](const Eigen::Vector2d& p) {
    return gt->Trace(cam.center(), cam.Ray(p.x(), p.y()));
  };
  auto angle_deg = [](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
    return std::atan2(a.cross(b).norm(), a.dot(b)) * 180.0 / kPi;
  };

  // Crease: a point on the front face (x = 0.5) just below the top edge, one on the top just
  // behind it.
  const Eigen::Vector2d pa = pixel({0.5, 0.0, 0.97}), pb = pixel({0.46, 0.0, 1.0});
  const TrueHit ha = hit(pa), hb = hit(pb);
  ASSERT_TRUE(ha.hit && hb.hit);
  const double footprint = ha.t / cam.focal_pixels();
  const EdgeProbe crease = ProbeEdge(*gt, cam, pa, ha, pb, hb, 0.25 * footprint);
  EXPECT_EQ(crease.discontinuities, 0);
  EXPECT_EQ(crease.sheet_gap, 0.0);
  EXPECT_FALSE(crease.background);
  EXPECT_GT(crease.rays, 0);
  EXPECT_EQ(ClassifyTrueEdge(crease.sheet_gap / footprint, true, angle_deg(ha.normal, hb.normal)),
            TrueEdgeClass::kCrease);

  // Jump: from the top near the back edge (x = -0.5) to 3 px beyond it in the image.
  const Eigen::Vector3d edge(-0.5, 0.0, 1.0);
  const Eigen::Vector2d pe = pixel(edge);
  const Eigen::Vector2d pc = pixel({-0.45, 0.0, 1.0});
  const Eigen::Vector2d pf = pe + 3.0 * (pe - pc).normalized();
  const TrueHit hc = hit(pc), hf = hit(pf);
  ASSERT_TRUE(hc.hit && hf.hit);
  EXPECT_EQ(hc.object_id, 0);
  EXPECT_EQ(hf.object_id, 1);  // the floor
  const double fp_top = hc.t / cam.focal_pixels();
  const EdgeProbe jump = ProbeEdge(*gt, cam, pc, hc, pf, hf, 0.25 * fp_top);
  EXPECT_GE(jump.discontinuities, 1);
  // The ray through the edge continues to the floor z = 0: F = E + s (E - C), s = E.z / (C.z -
  // E.z).
  const Eigen::Vector3d C = cam.center();
  const Eigen::Vector3d F = edge + (edge.z() / (C.z() - edge.z())) * (edge - C);
  // The sheets end and start within 2^-20 px of the edge's image: far below a footprint.
  EXPECT_NEAR(jump.sheet_gap, (F - edge).norm(), 1e-3 * fp_top);
  EXPECT_EQ(ClassifyTrueEdge(jump.sheet_gap / fp_top, false, angle_deg(hc.normal, hf.normal)),
            TrueEdgeClass::kJump);
  // Below the jump criterion, different objects are a contact and a continuous same-object edge
  // with similar normals is continuous.
  EXPECT_EQ(ClassifyTrueEdge(1.0, false, 90.0), TrueEdgeClass::kContact);
  EXPECT_EQ(ClassifyTrueEdge(1.0, true, 90.0), TrueEdgeClass::kContinuous);  // a gap: no crease
  EXPECT_EQ(ClassifyTrueEdge(0.0, true, 5.0), TrueEdgeClass::kContinuous);
}

}  // namespace
}  // namespace relight
