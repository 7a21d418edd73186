#include "stages/ingest/mesh_repair.h"

#include <algorithm>
#include <array>
#include <unordered_set>

namespace citylod {

namespace {
struct TriHash {
  std::size_t operator()(const std::array<std::uint32_t, 3>& t) const {
    std::uint64_t h = t[0];
    h = h * 0x9E3779B97F4A7C15ull ^ t[1];
    h = h * 0x9E3779B97F4A7C15ull ^ t[2];
    return std::size_t(h ^ (h >> 29));
  }
};

bool samePosition(const Mesh& m, std::uint32_t a, std::uint32_t b) {
  return m.positions[3 * a] == m.positions[3 * b] && m.positions[3 * a + 1] == m.positions[3 * b + 1] &&
         m.positions[3 * a + 2] == m.positions[3 * b + 2];
}
}  // namespace

RepairCounts repairTriangles(Mesh& mesh) {
  RepairCounts c;
  for (std::size_t v = 0; v * 2 + 1 < mesh.uvs.size(); ++v) {
    const float u = mesh.uvs[2 * v], w = mesh.uvs[2 * v + 1];
    if (u < 0.0f || u > 1.0f || w < 0.0f || w > 1.0f) ++c.uvOutside;
  }

  const std::size_t nt = mesh.triangleCount();
  std::unordered_set<std::array<std::uint32_t, 3>, TriHash> seen;
  seen.reserve(nt);
  std::size_t out = 0;
  for (std::size_t t = 0; t < nt; ++t) {
    const std::uint32_t a = mesh.indices[3 * t], b = mesh.indices[3 * t + 1], d = mesh.indices[3 * t + 2];
    if (a == b || b == d || a == d || samePosition(mesh, a, b) || samePosition(mesh, b, d) ||
        samePosition(mesh, a, d)) {
      ++c.degenerate;
      continue;
    }
    // Rotate so the smallest index comes first: the same triangle in any rotation, same winding.
    std::array<std::uint32_t, 3> k{a, b, d};
    std::rotate(k.begin(), std::min_element(k.begin(), k.end()), k.end());
    if (!seen.insert(k).second) {
      ++c.duplicate;
      continue;
    }
    if (out != t) {
      std::copy_n(mesh.indices.begin() + std::ptrdiff_t(3 * t), 3, mesh.indices.begin() + std::ptrdiff_t(3 * out));
      if (!mesh.faceTexture.empty()) mesh.faceTexture[out] = mesh.faceTexture[t];
      if (!mesh.faceChart.empty()) mesh.faceChart[out] = mesh.faceChart[t];
    }
    ++out;
  }
  mesh.indices.resize(3 * out);
  if (!mesh.faceTexture.empty()) mesh.faceTexture.resize(out);
  if (!mesh.faceChart.empty()) mesh.faceChart.resize(out);
  return c;
}

}  // namespace citylod
