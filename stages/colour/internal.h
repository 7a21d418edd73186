// Helpers shared by the colour stage's files (not part of its API).
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "engine/core/mesh.h"

namespace citylod::colour::detail {

/// Welds vertices with bit-identical positions: returns the welded id of each vertex (ids in
/// order of first appearance, so deterministic) and sets `count` to the number of ids.
std::vector<std::uint32_t> weldExact(const Mesh& mesh, std::uint32_t& count);

inline std::array<double, 3> position(const Mesh& m, std::uint32_t v) {
  return {m.positions[3 * std::size_t(v)], m.positions[3 * std::size_t(v) + 1], m.positions[3 * std::size_t(v) + 2]};
}

/// Texture of triangle t, or kNoTexture.
inline std::uint32_t faceTex(const Mesh& m, std::size_t t) {
  if (m.faceTexture.size() == m.triangleCount()) return m.faceTexture[t];
  return m.textures.size() == 1 ? 0u : kNoTexture;
}

}  // namespace citylod::colour::detail
