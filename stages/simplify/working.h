// Internals of simplifyMesh (simplify.h), shared by its step files:
//   setup.cpp     the working arrays (positions, wedges, open edges, vertex kinds and locks,
//                 quadrics), and the output compaction back into the mesh
//   collapse.cpp  the collapse passes
// Internal to stages/simplify: nothing outside it includes this header.
#pragma once

#include <cstdint>
#include <cstring>
#include <vector>

#include "engine/core/mesh.h"

namespace citylod::simplify_detail {

constexpr std::uint32_t kNone = ~0u;
constexpr std::uint32_t kMany = ~0u - 1;

inline bool valid(std::uint32_t v) { return v < kMany; }

enum Kind : std::uint8_t { kManifold = 0, kBorder = 1, kSeam = 2, kLocked = 3 };

struct Quadric {
  double a00 = 0, a01 = 0, a02 = 0, a11 = 0, a12 = 0, a22 = 0, b0 = 0, b1 = 0, b2 = 0, c = 0;
};

inline void addPlane(Quadric& q, double nx, double ny, double nz, double d, double w) {
  q.a00 += w * nx * nx;
  q.a01 += w * nx * ny;
  q.a02 += w * nx * nz;
  q.a11 += w * ny * ny;
  q.a12 += w * ny * nz;
  q.a22 += w * nz * nz;
  q.b0 += w * nx * d;
  q.b1 += w * ny * d;
  q.b2 += w * nz * d;
  q.c += w * d * d;
}

inline void addQuadric(Quadric& q, const Quadric& o) {
  q.a00 += o.a00;
  q.a01 += o.a01;
  q.a02 += o.a02;
  q.a11 += o.a11;
  q.a12 += o.a12;
  q.a22 += o.a22;
  q.b0 += o.b0;
  q.b1 += o.b1;
  q.b2 += o.b2;
  q.c += o.c;
}

/// Sum of w*(n.p + d)^2 over the planes of q.
inline double evalQuadric(const Quadric& q, const double* p) {
  const double x = p[0], y = p[1], z = p[2];
  const double r = x * (q.a00 * x + 2 * (q.a01 * y + q.a02 * z + q.b0)) + y * (q.a11 * y + 2 * (q.a12 * z + q.b1)) +
                   z * (q.a22 * z + 2 * q.b2) + q.c;
  return r > 0 ? r : 0;  // rounding can make a zero cost slightly negative
}

inline void sub3(const double* a, const double* b, double* r) {
  r[0] = a[0] - b[0];
  r[1] = a[1] - b[1];
  r[2] = a[2] - b[2];
}
inline void cross3(const double* a, const double* b, double* r) {
  r[0] = a[1] * b[2] - a[2] * b[1];
  r[1] = a[2] * b[0] - a[0] * b[2];
  r[2] = a[0] * b[1] - a[1] * b[0];
}
inline double dot3(const double* a, const double* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

/// Normal (cross product, length = 2 area) of triangle (a, b, c).
inline void triNormal(const double* a, const double* b, const double* c, double* n) {
  double e1[3], e2[3];
  sub3(b, a, e1);
  sub3(c, a, e2);
  cross3(e1, e2, n);
}

inline std::uint64_t mix64(std::uint64_t h) {
  h ^= h >> 33;
  h *= 0xff51afd7ed558ccdull;
  h ^= h >> 33;
  h *= 0xc4ceb9fe1a85ec53ull;
  h ^= h >> 33;
  return h;
}

/// Open-addressing table of vertex ids keyed by a caller's hash and equality.
template <class Hash, class Eq>
class IdTable {
 public:
  IdTable(std::size_t count, Hash hash, Eq eq) : hash_(hash), eq_(eq) {
    std::size_t cap = 16;
    while (cap < count * 2) cap *= 2;
    slots_.assign(cap, kNone);
    mask_ = cap - 1;
  }
  /// Returns the id stored for a key equal to `v`'s, inserting `v` when there is none.
  std::uint32_t findOrInsert(std::uint32_t v) {
    std::size_t i = std::size_t(hash_(v)) & mask_;
    for (;;) {
      const std::uint32_t s = slots_[i];
      if (s == kNone) {
        slots_[i] = v;
        return v;
      }
      if (eq_(s, v)) return s;
      i = (i + 1) & mask_;
    }
  }

 private:
  Hash hash_;
  Eq eq_;
  std::vector<std::uint32_t> slots_;
  std::size_t mask_ = 0;
};

inline std::uint64_t hashPosition(const double* p) {
  std::uint64_t b[3];
  std::memcpy(b, p, sizeof b);
  return mix64(b[0] ^ mix64(b[1] ^ mix64(b[2])));
}

/// posId[v] = compact id of v's bit-exact position, ids in first-appearance order.
inline std::uint32_t positionIds(const std::vector<double>& positions, std::vector<std::uint32_t>& posId) {
  const std::size_t n = positions.size() / 3;
  const double* p = positions.data();
  auto hash = [p](std::uint32_t v) { return hashPosition(p + 3 * std::size_t(v)); };
  auto eq = [p](std::uint32_t a, std::uint32_t b) {
    return std::memcmp(p + 3 * std::size_t(a), p + 3 * std::size_t(b), 3 * sizeof(double)) == 0;
  };
  IdTable<decltype(hash), decltype(eq)> table(n, hash, eq);
  posId.assign(n, kNone);
  std::uint32_t count = 0;
  for (std::uint32_t v = 0; v < n; ++v) {
    const std::uint32_t first = table.findOrInsert(v);
    posId[v] = first == v ? count++ : posId[first];
  }
  return count;
}

/// Compressed lists: for key k, items [offsets[k], offsets[k+1]).
struct Csr {
  std::vector<std::uint32_t> offsets;
  std::vector<std::uint32_t> items;
  bool contains(std::uint32_t k, std::uint32_t item) const {
    for (std::uint32_t i = offsets[k]; i < offsets[k + 1]; ++i)
      if (items[i] == item) return true;
    return false;
  }
};

/// Triangles around each key; keyOf maps a vertex to its key.
template <class KeyOf>
void buildTriangleLists(const std::vector<std::uint32_t>& idx, std::size_t keyCount, KeyOf keyOf, Csr& out) {
  out.offsets.assign(keyCount + 1, 0);
  for (std::uint32_t v : idx) ++out.offsets[keyOf(v) + 1];
  for (std::size_t k = 0; k < keyCount; ++k) out.offsets[k + 1] += out.offsets[k];
  out.items.resize(idx.size());
  std::vector<std::uint32_t> fill(out.offsets.begin(), out.offsets.end() - 1);
  for (std::size_t c = 0; c < idx.size(); ++c) out.items[fill[keyOf(idx[c])]++] = std::uint32_t(c / 3);
}

/// Outgoing half-edge targets per key (target key of each triangle edge key(a) -> key(b)).
template <class KeyOf>
void buildHalfEdges(const std::vector<std::uint32_t>& idx, std::size_t keyCount, KeyOf keyOf, Csr& out) {
  out.offsets.assign(keyCount + 1, 0);
  for (std::uint32_t v : idx) ++out.offsets[keyOf(v) + 1];
  for (std::size_t k = 0; k < keyCount; ++k) out.offsets[k + 1] += out.offsets[k];
  out.items.resize(idx.size());
  std::vector<std::uint32_t> fill(out.offsets.begin(), out.offsets.end() - 1);
  for (std::size_t t = 0; t < idx.size(); t += 3)
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t a = keyOf(idx[t + k]), b = keyOf(idx[t + (k + 1) % 3]);
      out.items[fill[a]++] = b;
    }
}

/// The mesh as the simplifier works on it. Vertices are wedges: vertex v is input vertex
/// srcOf(v) (the extra wedges of a vertex used by two textures come after the input's);
/// positions are shared by the wedges at one bit-exact position.
struct Working {
  std::size_t nv0 = 0;  ///< input vertices
  bool hasUv = false, hasTex = false, hasChart = false;
  std::vector<std::uint32_t> idx;       ///< triangles (working vertex ids), moved out of the mesh
  std::vector<std::uint32_t> triTex;    ///< per triangle, moved out of the mesh
  std::vector<std::uint32_t> triChart;  ///< per triangle, moved out of the mesh
  std::uint32_t np = 0;                 ///< distinct positions
  std::vector<std::uint32_t> posId;     ///< per working vertex, its position
  std::vector<std::uint32_t> src;       ///< working vertex -> input vertex, for vertices >= nv0
  std::size_t nv = 0;                   ///< working vertices: nv0 + src.size()
  std::vector<double> pos;              ///< per position, xyz
  std::vector<std::uint8_t> used;       ///< per working vertex: used by a triangle after setup
  std::vector<std::uint32_t> wedgeNext;   ///< per used vertex, the next wedge of its position (a cycle)
  std::vector<std::uint32_t> posHead;     ///< per position, its first used wedge (kNone: unused)
  std::vector<std::uint32_t> wedgeCount;  ///< per position, its used wedges
  std::vector<std::uint32_t> loop, loopback;  ///< per vertex, wedge-open edge out / in (kNone, kMany)
  std::vector<std::uint8_t> halfEdgeFlags;    ///< per corner: 1 wedge-open, 2 position-open
  std::vector<std::uint8_t> kind;             ///< per position, a Kind
  std::vector<std::uint32_t> loopVertices;    ///< wedges of border and seam positions
  std::vector<Quadric> quadric;               ///< per position

  std::uint32_t srcOf(std::uint32_t v) const { return v < nv0 ? v : src[v - nv0]; }
  /// Drops triangles that are degenerate by position (with their texture and chart ids).
  void compactTriangles();
};

/// Setup, step 1: takes the triangles out of `mesh` and makes the wedges (ignoreSeams: every
/// corner takes the first vertex of its position; else a vertex used by two textures becomes
/// two wedges); triangles degenerate by position dropped.
Working takeMesh(Mesh& mesh, bool ignoreSeams);

/// Setup, step 2: wedge cycles, open edges (wedge-open and position-open), the kind of every
/// position (locked where any of its wedges is in `locked`, sized to the input's vertices, or
/// where no allowed collapse keeps it consistent), the border / seam loop vertices.
void classifyVertices(Working& w, const std::vector<std::uint8_t>& locked);

/// Setup, step 3: per position, the quadric of its triangles' planes plus a plane through every
/// open or seam edge perpendicular to its triangle.
void buildQuadrics(Working& w);

struct CollapseOutcome {
  double worst = 0;              ///< largest accepted collapse cost (squared metres)
  bool stalled = false;          ///< no allowed collapse was left before the target
  bool reachedMaxError = false;  ///< every collapse left cost more than maxCost
  std::uint32_t passes = 0;
  std::uint64_t mustRemove = 0, mustRemoveLeft = 0;  ///< positions to remove: in all, left
  std::uint64_t mustRemoveUnchecked = 0;  ///< of them, collapsed without the one-ring checks
};

/// The collapse passes, until `target` triangles, `maxCost` or a stall; then, while any
/// position of `mustRemove` (per position; empty = none) is left, passes that collapse only
/// those along their border, whatever the target and the cost.
CollapseOutcome collapsePasses(Working& w, std::size_t target, double maxCost, double maxNormalFlipCos,
                               double minTriangleQuality, const std::vector<std::uint8_t>& mustRemove);

/// Output: vertices in first-use order (positions and UVs of their input vertices), the
/// triangles and their ids moved back into `mesh`.
void writeMesh(Working& w, Mesh& mesh);

}  // namespace citylod::simplify_detail
