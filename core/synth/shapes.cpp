#include "core/synth/shapes.h"

#include <algorithm>
#include <cerrno>
#include <climits>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <tuple>

#include "core/log.h"

#ifndef RELIGHT_SOURCE_DIR
#define RELIGHT_SOURCE_DIR "."
#endif

namespace relight {
namespace {

constexpr double kPi = 3.14159265358979323846;

bool PositiveFinite(double x) { return std::isfinite(x) && x > 0; }

void AddQuad(TriangleMesh& m, int a, int b, int c, int d) {
  // a-b-c-d counter-clockwise: two triangles (a, b, c), (a, c, d).
  m.triangles.emplace_back(a, b, c);
  m.triangles.emplace_back(a, c, d);
}

// Cubic Bernstein basis at t.
std::array<double, 4> Bernstein(double t) {
  const double s = 1.0 - t;
  return {s * s * s, 3.0 * t * s * s, 3.0 * t * t * s, t * t * t};
}

}  // namespace

TriangleMesh MakePlane(double size_x, double size_y, int subdivisions) {
  RELIGHT_CHECK(PositiveFinite(size_x) && PositiveFinite(size_y) && subdivisions >= 1);
  TriangleMesh m;
  const int n = subdivisions;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i)
      m.vertices.emplace_back(size_x * (static_cast<double>(i) / n - 0.5),
                              size_y * (static_cast<double>(j) / n - 0.5), 0.0);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const int a = j * (n + 1) + i;
      AddQuad(m, a, a + 1, a + n + 2, a + n + 1);
    }
  return m;
}

TriangleMesh MakeQuad(const Eigen::Vector3d& corner, const Eigen::Vector3d& edge_u,
                      const Eigen::Vector3d& edge_v) {
  RELIGHT_CHECK(edge_u.cross(edge_v).norm() > 0);
  TriangleMesh m;
  m.vertices = {corner, corner + edge_u, corner + edge_u + edge_v, corner + edge_v};
  AddQuad(m, 0, 1, 2, 3);
  return m;
}

TriangleMesh MakeBox(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  RELIGHT_CHECK(lo.allFinite() && hi.allFinite() && (lo.array() < hi.array()).all());
  TriangleMesh m;
  // Vertex k has x = hi if bit 0, y = hi if bit 1, z = hi if bit 2.
  for (int k = 0; k < 8; ++k)
    m.vertices.emplace_back(k & 1 ? hi.x() : lo.x(), k & 2 ? hi.y() : lo.y(),
                            k & 4 ? hi.z() : lo.z());
  AddQuad(m, 0, 2, 3, 1);  // z = lo, faces -z
  AddQuad(m, 4, 5, 7, 6);  // z = hi, faces +z
  AddQuad(m, 0, 1, 5, 4);  // y = lo, faces -y
  AddQuad(m, 2, 6, 7, 3);  // y = hi, faces +y
  AddQuad(m, 0, 4, 6, 2);  // x = lo, faces -x
  AddQuad(m, 1, 3, 7, 5);  // x = hi, faces +x
  return m;
}

TriangleMesh MakeSphere(double radius, int slices, int stacks) {
  RELIGHT_CHECK(PositiveFinite(radius) && slices >= 3 && stacks >= 2);
  TriangleMesh m;
  m.vertices.emplace_back(0, 0, radius);  // north pole, index 0
  for (int j = 1; j < stacks; ++j) {
    const double theta = kPi * j / stacks;  // from +z
    for (int i = 0; i < slices; ++i) {
      const double phi = 2 * kPi * i / slices;
      m.vertices.emplace_back(radius * std::sin(theta) * std::cos(phi),
                              radius * std::sin(theta) * std::sin(phi), radius * std::cos(theta));
    }
  }
  const int south = static_cast<int>(m.vertices.size());
  m.vertices.emplace_back(0, 0, -radius);
  auto ring = [&](int j, int i) { return 1 + (j - 1) * slices + (i % slices); };
  for (int i = 0; i < slices; ++i) m.triangles.emplace_back(0, ring(1, i), ring(1, i + 1));
  for (int j = 1; j + 1 < stacks; ++j)
    for (int i = 0; i < slices; ++i)
      AddQuad(m, ring(j, i), ring(j + 1, i), ring(j + 1, i + 1), ring(j, i + 1));
  for (int i = 0; i < slices; ++i)
    m.triangles.emplace_back(south, ring(stacks - 1, i + 1), ring(stacks - 1, i));
  return m;
}

TriangleMesh MakeTorus(double major_radius, double minor_radius, int major_segments,
                       int minor_segments) {
  RELIGHT_CHECK(PositiveFinite(major_radius) && PositiveFinite(minor_radius) &&
                minor_radius < major_radius && major_segments >= 3 && minor_segments >= 3);
  TriangleMesh m;
  for (int i = 0; i < major_segments; ++i) {
    const double phi = 2 * kPi * i / major_segments;
    for (int j = 0; j < minor_segments; ++j) {
      const double theta = 2 * kPi * j / minor_segments;
      const double rr = major_radius + minor_radius * std::cos(theta);
      m.vertices.emplace_back(rr * std::cos(phi), rr * std::sin(phi),
                              minor_radius * std::sin(theta));
    }
  }
  auto at = [&](int i, int j) {
    return (i % major_segments) * minor_segments + (j % minor_segments);
  };
  for (int i = 0; i < major_segments; ++i)
    for (int j = 0; j < minor_segments; ++j)
      AddQuad(m, at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
  return m;
}

TriangleMesh MakeCylinder(double radius, double height, int segments) {
  RELIGHT_CHECK(PositiveFinite(radius) && PositiveFinite(height) && segments >= 3);
  TriangleMesh m;
  for (int k = 0; k < 2; ++k)
    for (int i = 0; i < segments; ++i) {
      const double phi = 2 * kPi * i / segments;
      m.vertices.emplace_back(radius * std::cos(phi), radius * std::sin(phi), k * height);
    }
  const int bottom = static_cast<int>(m.vertices.size());
  m.vertices.emplace_back(0, 0, 0);
  const int top = bottom + 1;
  m.vertices.emplace_back(0, 0, height);
  for (int i = 0; i < segments; ++i) {
    const int i1 = (i + 1) % segments;
    AddQuad(m, i, i1, segments + i1, segments + i);
    m.triangles.emplace_back(bottom, i1, i);                     // faces -z
    m.triangles.emplace_back(top, segments + i, segments + i1);  // faces +z
  }
  return m;
}

// ---- Bezier patches --------------------------------------------------------------------------

namespace {

// Whitespace-separated fields of a line (absl's string_view is not std's in Debian's build, so
// this is done by hand).
std::vector<std::string> Fields(const std::string& line) {
  std::vector<std::string> out;
  std::istringstream in(line);
  std::string f;
  while (in >> f) out.push_back(f);
  return out;
}

bool ParseInt(const std::string& s, int* out) {
  if (s.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(s.c_str(), &end, 10);
  if (errno != 0 || end != s.c_str() + s.size() || v < INT32_MIN || v > INT32_MAX) return false;
  *out = static_cast<int>(v);
  return true;
}

bool ParseDouble(const std::string& s, double* out) {
  if (s.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(s.c_str(), &end);
  if (errno == ERANGE || end != s.c_str() + s.size() || !std::isfinite(v)) return false;
  *out = v;
  return true;
}

}  // namespace

StatusOr<BezierPatchSet> ParseBezierPatches(std::string_view text, const std::string& source) {
  // Collect non-comment, non-blank lines with their 1-based line numbers.
  std::vector<std::pair<int, std::string>> lines;
  {
    int number = 0;
    size_t pos = 0;
    while (pos <= text.size()) {
      size_t eol = text.find('\n', pos);
      if (eol == std::string_view::npos) eol = text.size();
      ++number;
      std::string line(text.substr(pos, eol - pos));
      const size_t first = line.find_first_not_of(" \t\r");
      if (first != std::string::npos && line[first] != '#') {
        const size_t last = line.find_last_not_of(" \t\r");
        lines.emplace_back(number, line.substr(first, last - first + 1));
      }
      pos = eol + 1;
    }
  }
  size_t next = 0;
  auto error = [&](int line, const std::string& what) {
    return absl::InvalidArgumentError(absl::StrCat(source, ":", line, ": ", what));
  };
  auto read_count = [&](const char* what, int* out) -> Status {
    if (next >= lines.size())
      return absl::InvalidArgumentError(
          absl::StrCat(source, ": unexpected end of file, expected the ", what));
    const auto& [line, content] = lines[next++];
    int value = 0;
    if (!ParseInt(content, &value) || value <= 0 || value > 1000000)
      return error(
          line, absl::StrCat("expected the ", what, " (a positive integer), got '", content, "'"));
    *out = value;
    return absl::OkStatus();
  };

  int patch_count = 0;
  RELIGHT_RETURN_IF_ERROR(read_count("patch count", &patch_count));
  std::vector<std::array<int, 16>> indices(patch_count);
  std::vector<int> index_lines(patch_count);
  for (int p = 0; p < patch_count; ++p) {
    if (next >= lines.size())
      return absl::InvalidArgumentError(
          absl::StrCat(source, ": unexpected end of file in patch ", p + 1, " of ", patch_count));
    const auto& [line, content] = lines[next++];
    const auto f = Fields(content);
    if (f.size() != 16)
      return error(
          line, absl::StrCat("patch ", p + 1, " needs 16 control-point indices, got ", f.size()));
    for (int k = 0; k < 16; ++k)
      if (!ParseInt(f[k], &indices[p][k]))
        return error(line, absl::StrCat("patch ", p + 1, ": index '", f[k], "' is not an integer"));
    index_lines[p] = line;
  }
  int point_count = 0;
  RELIGHT_RETURN_IF_ERROR(read_count("control-point count", &point_count));
  std::vector<Eigen::Vector3d> points(point_count);
  for (int i = 0; i < point_count; ++i) {
    if (next >= lines.size())
      return absl::InvalidArgumentError(absl::StrCat(
          source, ": unexpected end of file in control point ", i + 1, " of ", point_count));
    const auto& [line, content] = lines[next++];
    const auto f = Fields(content);
    if (f.size() != 3)
      return error(line,
                   absl::StrCat("control point ", i + 1, " needs 'x y z', got '", content, "'"));
    for (int k = 0; k < 3; ++k)
      if (!ParseDouble(f[k], &points[i][k]))
        return error(
            line, absl::StrCat("control point ", i + 1, ": '", f[k], "' is not a finite number"));
  }
  if (next < lines.size())
    return error(lines[next].first, "unexpected data after the last control point");

  BezierPatchSet set;
  set.patches.resize(patch_count);
  for (int p = 0; p < patch_count; ++p)
    for (int k = 0; k < 16; ++k) {
      const int idx = indices[p][k];
      if (idx < 1 || idx > point_count)
        return error(index_lines[p], absl::StrCat("patch ", p + 1, ": index ", idx,
                                                  " is outside [1, ", point_count, "]"));
      set.patches[p][k] = points[idx - 1];
    }
  return set;
}

TriangleMesh TessellatePatches(const BezierPatchSet& set, int resolution) {
  RELIGHT_CHECK(resolution >= 1);
  TriangleMesh m;
  Eigen::AlignedBox3d box;
  for (const auto& patch : set.patches)
    for (const auto& p : patch) box.extend(p);
  if (box.isEmpty()) return m;
  // Welding grid: positions that agree to 1e-9 of the extent are one vertex. Shared patch edges
  // evaluate to the same point up to a few ulp, far below this.
  const double quantum = std::max(1e-300, 1e-9 * box.diagonal().norm());
  std::map<std::tuple<int64_t, int64_t, int64_t>, int> welded;
  auto vertex = [&](const Eigen::Vector3d& p) {
    const auto key = std::make_tuple(std::llround(p.x() / quantum), std::llround(p.y() / quantum),
                                     std::llround(p.z() / quantum));
    auto [it, inserted] = welded.emplace(key, static_cast<int>(m.vertices.size()));
    if (inserted) m.vertices.push_back(p);
    return it->second;
  };
  const int n = resolution;
  std::vector<int> grid((n + 1) * (n + 1));
  for (const auto& patch : set.patches) {
    for (int a = 0; a <= n; ++a) {
      const auto bu = Bernstein(static_cast<double>(a) / n);
      for (int b = 0; b <= n; ++b) {
        const auto bv = Bernstein(static_cast<double>(b) / n);
        Eigen::Vector3d p = Eigen::Vector3d::Zero();
        for (int i = 0; i < 4; ++i)
          for (int j = 0; j < 4; ++j) p += (bu[i] * bv[j]) * patch[4 * i + j];
        grid[a * (n + 1) + b] = vertex(p);
      }
    }
    for (int a = 0; a < n; ++a)
      for (int b = 0; b < n; ++b) {
        const int i00 = grid[a * (n + 1) + b], i01 = grid[a * (n + 1) + b + 1];
        const int i10 = grid[(a + 1) * (n + 1) + b], i11 = grid[(a + 1) * (n + 1) + b + 1];
        for (const Eigen::Vector3i& t :
             {Eigen::Vector3i(i00, i10, i11), Eigen::Vector3i(i00, i11, i01)}) {
          if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) continue;  // collapsed at a pole
          const Eigen::Vector3d e =
              (m.vertices[t[1]] - m.vertices[t[0]]).cross(m.vertices[t[2]] - m.vertices[t[0]]);
          if (!(e.norm() > 0)) continue;  // zero area
          m.triangles.push_back(t);
        }
      }
  }
  return m;
}

std::string TeapotPath() {
  const char* env = std::getenv("RELIGHT_TEAPOT");
  if (env != nullptr && env[0] != '\0') return env;
  return std::string(RELIGHT_SOURCE_DIR) + "/../shared/data/teapot.bpt";
}

namespace {

StatusOr<BezierPatchSet> LoadPatches(const std::string& path_in) {
  const std::string path = path_in.empty() ? TeapotPath() : path_in;
  std::ifstream in(path, std::ios::binary);
  if (!in)
    return absl::NotFoundError(absl::StrCat(
        "teapot data not found at '", path,
        "' (set RELIGHT_TEAPOT to the path of teapot.bpt, or restore shared/data/teapot.bpt)"));
  std::stringstream buffer;
  buffer << in.rdbuf();
  if (in.bad()) return absl::DataLossError(absl::StrCat("cannot read teapot data '", path, "'"));
  return ParseBezierPatches(buffer.str(), path);
}

}  // namespace

StatusOr<int> TeapotPatchCount(const std::string& path) {
  RELIGHT_ASSIGN_OR_RETURN(BezierPatchSet set, LoadPatches(path));
  return static_cast<int>(set.patches.size());
}

StatusOr<TriangleMesh> MakeTeapot(int resolution, const std::string& path) {
  if (resolution < 1 || resolution > 256)
    return absl::InvalidArgumentError(
        absl::StrCat("teapot resolution must be in [1, 256] per patch, got ", resolution));
  RELIGHT_ASSIGN_OR_RETURN(BezierPatchSet set, LoadPatches(path));
  TriangleMesh mesh = TessellatePatches(set, resolution);
  const Eigen::AlignedBox3d box = Bounds(mesh);
  if (mesh.triangles.empty() || box.isEmpty())
    return absl::InvalidArgumentError("teapot data produced no triangles");
  // The data set is z-up (its height, 3.15, is its smallest extent; the body is round in x-y).
  // Check rather than assume, so a y-up file gives a clear error instead of a lying-down teapot.
  const Eigen::Vector3d size = box.sizes();
  if (!(size.z() < size.x() && size.z() < size.y()))
    return absl::InvalidArgumentError(
        absl::StrCat("teapot data does not look z-up (extent ", size.x(), " x ", size.y(), " x ",
                     size.z(), "): expected the height (z) to be the smallest extent"));
  // Body axis on the z axis (the data's), lowest point on z = 0.
  Translate(mesh, Eigen::Vector3d(0, 0, -box.min().z()));
  return mesh;
}

// ---- Transforms ------------------------------------------------------------------------------

void Scale(TriangleMesh& mesh, double s) { Scale(mesh, Eigen::Vector3d(s, s, s)); }

void Scale(TriangleMesh& mesh, const Eigen::Vector3d& s) {
  Transform(mesh, Eigen::Affine3d(Eigen::Scaling(s)));
}

void Translate(TriangleMesh& mesh, const Eigen::Vector3d& t) {
  for (auto& v : mesh.vertices) v += t;
}

void Rotate(TriangleMesh& mesh, const Eigen::Matrix3d& rotation) {
  for (auto& v : mesh.vertices) v = rotation * v;
}

void Rotate(TriangleMesh& mesh, const Eigen::Vector3d& axis, double angle_rad) {
  RELIGHT_CHECK(axis.norm() > 0);
  Rotate(mesh, Eigen::AngleAxisd(angle_rad, axis.normalized()).toRotationMatrix());
}

void Transform(TriangleMesh& mesh, const Eigen::Affine3d& transform) {
  for (auto& v : mesh.vertices) v = transform * v;
  if (transform.linear().determinant() < 0)
    for (auto& t : mesh.triangles) std::swap(t[1], t[2]);
}

Eigen::AlignedBox3d Bounds(const TriangleMesh& mesh) {
  Eigen::AlignedBox3d box;  // empty
  for (const auto& v : mesh.vertices) box.extend(v);
  return box;
}

Eigen::Vector3d TriangleNormal(const TriangleMesh& mesh, size_t t) {
  const Eigen::Vector3i& tri = mesh.triangles[t];
  const Eigen::Vector3d n = (mesh.vertices[tri[1]] - mesh.vertices[tri[0]])
                                .cross(mesh.vertices[tri[2]] - mesh.vertices[tri[0]]);
  const double len = n.norm();
  return len > 0 ? Eigen::Vector3d(n / len) : Eigen::Vector3d::Zero();
}

}  // namespace relight
