// Helpers shared by the colour stage's files (not part of its API).
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "engine/core/mesh.h"

#if defined(__GLIBC__)
#include <malloc.h>
#endif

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

/// Gives the pages of freed heap memory back to the system (glibc: malloc_trim over every arena).
/// Called after a step's large transient buffers (decoded textures, factorisations) are freed:
/// glibc raises its mmap threshold to the size of a freed mapping (up to 32 MiB), so the next
/// buffers of that size come from a thread's arena and stay resident after they are freed; with
/// jobs on several threads the process then holds the high-water mark of every thread's jobs, not
/// the jobs in flight (production5, 3 tiles: 140.8 MB resident against 88 MB live).
inline void releaseFreedMemory() {
#if defined(__GLIBC__)
  malloc_trim(0);
#endif
}

}  // namespace citylod::colour::detail
