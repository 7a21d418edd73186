// Quadric-error half-edge-collapse simplification on flat arrays.
//
// Method:
//  - M. Garland, P. Heckbert, "Surface Simplification Using Quadric Error Metrics",
//    SIGGRAPH 1997: per-vertex plane quadrics, cost of a collapse = merged quadric at the
//    new position. Here the planes are unweighted (weight 1 per triangle plane), so
//    sqrt(cost) bounds the largest distance of the kept vertex to any absorbed input plane;
//    that is the figure reported as SimplifyResult::maxError.
//  - H. Hoppe, "New Quadric Metric for Simplifying Meshes with Appearance Attributes", 1999,
//    and Garland & Heckbert 1998: boundary-preserving planes perpendicular to open edges.
//  - A. Kapoulkine, meshoptimizer src/simplifier.cpp (MIT): the flat-array design followed
//    here — position remap so that the wedges of one position share one quadric, vertex kinds
//    (manifold / border / seam / locked) with a fixed table of allowed collapses, border and
//    seam edge loops, half-edge collapses only (the target vertex keeps its exact position and
//    UVs), and passes that sort all candidate collapses by cost and apply the cheapest
//    mutually independent ones (both end positions untouched in the pass).
//
// Pseudocode:
//   remap wedges to positions; classify each position; build plane + edge quadrics
//   repeat until the target triangle count, the error bound or a stall:
//     triangles around each position (CSR)
//     for each edge: allowed directions by kind; cost = (Q0 + Q1)(target); keep the cheaper
//     counting sort by cost; pass limit = 1.5 x cost of the (goal/2)-th candidate
//     for each candidate in order: skip if an end moved this pass, if the one-ring would
//       flip a normal or make a triangle worse than the aspect bound; else collapse
//     rewrite indices, drop degenerate triangles, follow the edge loops
//   compact vertices in first-use order
//
// Everything is sequential and ordered by array index, so the output depends only on input.
#include "stages/simplify/simplify.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <unordered_map>

namespace citylod {
namespace {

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
std::uint32_t positionIds(const std::vector<double>& positions, std::vector<std::uint32_t>& posId) {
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

struct Candidate {
  std::uint32_t from;  ///< wedge that moves
  std::uint32_t to;    ///< wedge it moves onto
  double cost;         ///< merged quadric at the target
};

/// Stable counting sort on the top 16 bits of the float cost (exponent + 7 mantissa bits):
/// the exact order inside 1% of cost does not matter, determinism does.
void sortCandidates(const std::vector<Candidate>& cands, std::vector<std::uint32_t>& order,
                    std::vector<std::uint32_t>& keys, std::vector<std::uint32_t>& hist) {
  const std::size_t n = cands.size();
  keys.resize(n);
  hist.assign(1u << 16, 0);
  for (std::size_t i = 0; i < n; ++i) {
    const float f = float(cands[i].cost);
    std::uint32_t bits;
    std::memcpy(&bits, &f, 4);
    keys[i] = (bits >> 16) & 0x7fff;
    ++hist[keys[i]];
  }
  std::uint32_t sum = 0;
  for (auto& h : hist) {
    const std::uint32_t c = h;
    h = sum;
    sum += c;
  }
  order.resize(n);
  for (std::size_t i = 0; i < n; ++i) order[hist[keys[i]]++] = std::uint32_t(i);
}

}  // namespace

std::size_t weldExact(Mesh& mesh) {
  const std::size_t nv = mesh.vertexCount();
  const std::size_t nt = mesh.triangleCount();
  const bool hasUv = mesh.uvs.size() == 2 * nv;
  const bool hasTex = mesh.faceTexture.size() == nt;
  const bool hasChart = mesh.faceChart.size() == nt;

  // Keys are corners: (position bits, uv bits, texture of the corner's triangle), so a vertex
  // used by two textures also becomes two wedges.
  std::vector<std::uint32_t> cornerTex(nt * 3, kNoTexture);
  if (hasTex)
    for (std::size_t c = 0; c < nt * 3; ++c) cornerTex[c] = mesh.faceTexture[c / 3];
  const double* p = mesh.positions.data();
  const float* uv = mesh.uvs.data();
  const std::uint32_t* ix = mesh.indices.data();
  auto hash = [&](std::uint32_t c) {
    const std::uint32_t v = ix[c];
    std::uint64_t h = hashPosition(p + 3 * std::size_t(v)) ^ mix64(cornerTex[c] + 0x9e3779b97f4a7c15ull);
    if (hasUv) {
      std::uint64_t b;
      std::memcpy(&b, uv + 2 * std::size_t(v), 8);
      h ^= mix64(b + 0x632be59bd9b4e019ull);
    }
    return h;
  };
  auto eq = [&](std::uint32_t a, std::uint32_t b) {
    const std::uint32_t va = ix[a], vb = ix[b];
    if (cornerTex[a] != cornerTex[b]) return false;
    if (std::memcmp(p + 3 * std::size_t(va), p + 3 * std::size_t(vb), 3 * sizeof(double)) != 0) return false;
    return !hasUv || std::memcmp(uv + 2 * std::size_t(va), uv + 2 * std::size_t(vb), 2 * sizeof(float)) == 0;
  };
  IdTable<decltype(hash), decltype(eq)> table(nt * 3, hash, eq);
  std::vector<std::uint32_t> cornerVertex(nt * 3, kNone);  // new vertex id of the first equal corner
  std::vector<double> pos;
  std::vector<float> uvs;
  pos.reserve(nv * 3);
  if (hasUv) uvs.reserve(nv * 2);
  std::uint32_t count = 0;
  for (std::uint32_t c = 0; c < nt * 3; ++c) {
    const std::uint32_t first = table.findOrInsert(c);
    if (first != c) {
      cornerVertex[c] = cornerVertex[first];
      continue;
    }
    cornerVertex[c] = count++;
    const std::size_t v = ix[c];
    pos.insert(pos.end(), p + 3 * v, p + 3 * v + 3);
    if (hasUv) uvs.insert(uvs.end(), uv + 2 * v, uv + 2 * v + 2);
  }
  // Drop triangles with two corners at one position (zero area, and they would pinch seams).
  std::vector<std::uint32_t> indices;
  indices.reserve(nt * 3);
  std::size_t kept = 0;
  for (std::size_t t = 0; t < nt; ++t) {
    const std::uint32_t a = cornerVertex[3 * t], b = cornerVertex[3 * t + 1], c = cornerVertex[3 * t + 2];
    const double* pa = &pos[3 * std::size_t(a)];
    const double* pb = &pos[3 * std::size_t(b)];
    const double* pc = &pos[3 * std::size_t(c)];
    if (std::memcmp(pa, pb, 24) == 0 || std::memcmp(pb, pc, 24) == 0 || std::memcmp(pa, pc, 24) == 0) continue;
    indices.push_back(a);
    indices.push_back(b);
    indices.push_back(c);
    if (hasTex) mesh.faceTexture[kept] = mesh.faceTexture[t];
    if (hasChart) mesh.faceChart[kept] = mesh.faceChart[t];
    ++kept;
  }
  if (hasTex) mesh.faceTexture.resize(kept);
  if (hasChart) mesh.faceChart.resize(kept);
  mesh.indices = std::move(indices);
  mesh.positions = std::move(pos);
  if (hasUv) mesh.uvs = std::move(uvs);
  // Vertices used by no kept triangle stay: they are removed by simplifyMesh's compaction.
  return nv > count ? nv - count : 0;
}

std::size_t lockSmallComponents(const Mesh& mesh, std::size_t maxFaces, std::vector<std::uint8_t>& locked) {
  const std::size_t nv = mesh.vertexCount(), nt = mesh.triangleCount();
  locked.resize(nv, 0);
  if (maxFaces == 0 || nt == 0) return 0;
  std::vector<std::uint32_t> posId;
  const std::uint32_t np = positionIds(mesh.positions, posId);
  std::vector<std::uint32_t> parent(np);
  for (std::uint32_t p = 0; p < np; ++p) parent[p] = p;
  auto find = [&](std::uint32_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  for (std::size_t t = 0; t < nt; ++t)
    for (int k = 1; k < 3; ++k) {
      const std::uint32_t a = find(posId[mesh.indices[3 * t]]), b = find(posId[mesh.indices[3 * t + std::size_t(k)]]);
      if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
  std::vector<std::uint32_t> faces(np, 0);
  for (std::size_t t = 0; t < nt; ++t) ++faces[find(posId[mesh.indices[3 * t]])];
  std::size_t lockedFaces = 0;
  for (std::size_t t = 0; t < nt; ++t) {
    if (faces[find(posId[mesh.indices[3 * t]])] >= maxFaces) continue;
    ++lockedFaces;
    for (int k = 0; k < 3; ++k) locked[mesh.indices[3 * t + std::size_t(k)]] = 1;
  }
  return lockedFaces;
}

std::vector<std::uint8_t> lockFootprintBorder(const Mesh& mesh, double minX, double minY, double maxX,
                                              double maxY, double tolerance) {
  const std::size_t nv = mesh.vertexCount();
  std::vector<std::uint8_t> locked(nv, 0);
  std::vector<std::uint32_t> posId;
  const std::uint32_t np = positionIds(mesh.positions, posId);
  // Undirected position edges used by exactly one triangle.
  std::vector<std::uint64_t> edges;
  edges.reserve(mesh.indices.size());
  for (std::size_t t = 0; t + 2 < mesh.indices.size(); t += 3)
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t a = posId[mesh.indices[t + k]], b = posId[mesh.indices[t + (k + 1) % 3]];
      if (a == b) continue;
      edges.push_back(a < b ? (std::uint64_t(a) << 32 | b) : (std::uint64_t(b) << 32 | a));
    }
  std::sort(edges.begin(), edges.end());
  std::vector<std::uint8_t> open(np, 0);
  for (std::size_t i = 0; i < edges.size();) {
    std::size_t j = i + 1;
    while (j < edges.size() && edges[j] == edges[i]) ++j;
    if (j - i == 1) {
      open[edges[i] >> 32] = 1;
      open[edges[i] & 0xffffffffu] = 1;
    }
    i = j;
  }
  for (std::size_t v = 0; v < nv; ++v) {
    if (!open[posId[v]]) continue;
    const double x = mesh.positions[3 * v], y = mesh.positions[3 * v + 1];
    const bool inside = x > minX + tolerance && x < maxX - tolerance && y > minY + tolerance && y < maxY - tolerance;
    if (!inside) locked[v] = 1;
  }
  return locked;
}

SimplifyResult simplifyMesh(Mesh& mesh, const SimplifyOptions& options) {
  SimplifyResult result;
  const std::size_t nt0 = mesh.triangleCount();
  const std::size_t nv0 = mesh.vertexCount();
  result.inputTriangles = nt0;
  const bool hasUv = mesh.uvs.size() == 2 * nv0;
  const bool hasTex = mesh.faceTexture.size() == nt0;
  const bool hasChart = mesh.faceChart.size() == nt0;
  const double ratio = std::clamp(options.targetRatio, 0.0, 1.0);
  const std::size_t target = std::size_t(std::floor(ratio * double(nt0)));
  const double maxCost = options.maxError > 0 ? options.maxError * options.maxError : HUGE_VAL;

  std::vector<std::uint32_t> idx = std::move(mesh.indices);
  std::vector<std::uint32_t> triTex = std::move(mesh.faceTexture);
  std::vector<std::uint32_t> triChart = std::move(mesh.faceChart);

  // --- positions and wedges --------------------------------------------------------------
  std::vector<std::uint32_t> posId;
  const std::uint32_t np = positionIds(mesh.positions, posId);
  std::vector<std::uint32_t> src;  // working vertex -> input vertex, for vertices >= nv0
  if (options.ignoreSeams) {
    // Position-welded: every corner takes the first vertex of its position.
    std::vector<std::uint32_t> first(np, kNone);
    for (std::uint32_t v = 0; v < nv0; ++v)
      if (first[posId[v]] == kNone) first[posId[v]] = v;
    for (auto& v : idx) v = first[posId[v]];
  } else if (hasTex) {
    // A vertex used by two textures is two wedges (its UV means different things).
    std::vector<std::uint32_t> vtex(nv0, kNone);
    std::unordered_map<std::uint64_t, std::uint32_t> extra;
    for (std::size_t c = 0; c < idx.size(); ++c) {
      const std::uint32_t v = idx[c], t = triTex[c / 3];
      if (vtex[v] == kNone) vtex[v] = t;
      if (vtex[v] == t) continue;
      const std::uint64_t key = std::uint64_t(v) << 32 | t;
      auto it = extra.find(key);
      if (it == extra.end()) {
        it = extra.emplace(key, std::uint32_t(nv0 + src.size())).first;
        src.push_back(v);
        posId.push_back(posId[v]);
      }
      idx[c] = it->second;
    }
  }
  const std::size_t nv = nv0 + src.size();
  auto srcOf = [&](std::uint32_t v) { return v < nv0 ? v : src[v - nv0]; };

  std::vector<double> pos(3 * std::size_t(np));
  for (std::uint32_t v = 0; v < nv0; ++v) std::memcpy(&pos[3 * std::size_t(posId[v])], &mesh.positions[3 * std::size_t(v)], 24);

  // Drop triangles that are degenerate by position from the start.
  auto compactTriangles = [&]() {
    std::size_t kept = 0;
    const std::size_t nt = idx.size() / 3;
    for (std::size_t t = 0; t < nt; ++t) {
      const std::uint32_t a = idx[3 * t], b = idx[3 * t + 1], c = idx[3 * t + 2];
      const std::uint32_t pa = posId[a], pb = posId[b], pc = posId[c];
      if (pa == pb || pb == pc || pa == pc) continue;
      idx[3 * kept] = a;
      idx[3 * kept + 1] = b;
      idx[3 * kept + 2] = c;
      if (hasTex) triTex[kept] = triTex[t];
      if (hasChart) triChart[kept] = triChart[t];
      ++kept;
    }
    idx.resize(3 * kept);
    if (hasTex) triTex.resize(kept);
    if (hasChart) triChart.resize(kept);
  };
  compactTriangles();

  // Wedge cycles over used vertices.
  std::vector<std::uint8_t> used(nv, 0);
  for (auto v : idx) used[v] = 1;
  std::vector<std::uint32_t> wedgeNext(nv, kNone), posHead(np, kNone), wedgeCount(np, 0);
  {
    std::vector<std::uint32_t> last(np, kNone);
    for (std::uint32_t v = 0; v < nv; ++v) {
      if (!used[v]) continue;
      const std::uint32_t p = posId[v];
      if (posHead[p] == kNone) posHead[p] = v;
      else wedgeNext[last[p]] = v;
      last[p] = v;
      ++wedgeCount[p];
    }
    for (std::uint32_t p = 0; p < np; ++p)
      if (last[p] != kNone) wedgeNext[last[p]] = posHead[p];
  }

  // --- open edges and kinds ---------------------------------------------------------------
  std::vector<std::uint32_t> loop(nv, kNone), loopback(nv, kNone);  // wedge-open out / in
  std::vector<std::uint8_t> posOpenOut(np, 0), posOpenIn(np, 0);     // counts, saturating at 2
  std::vector<std::uint8_t> halfEdgeFlags(idx.size(), 0);            // 1 wedge-open, 2 position-open
  {
    Csr wedgeOut, posOut;
    buildHalfEdges(idx, nv, [](std::uint32_t v) { return v; }, wedgeOut);
    buildHalfEdges(idx, np, [&](std::uint32_t v) { return posId[v]; }, posOut);
    for (std::size_t t = 0; t < idx.size(); t += 3)
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t a = idx[t + k], b = idx[t + (k + 1) % 3];
        if (!wedgeOut.contains(b, a)) {
          halfEdgeFlags[t + k] |= 1;
          loop[a] = loop[a] == kNone ? b : kMany;
          loopback[b] = loopback[b] == kNone ? a : kMany;
        }
        if (!posOut.contains(posId[b], posId[a])) {
          halfEdgeFlags[t + k] |= 2;
          if (posOpenOut[posId[a]] < 2) ++posOpenOut[posId[a]];
          if (posOpenIn[posId[b]] < 2) ++posOpenIn[posId[b]];
        }
      }
  }
  std::vector<std::uint8_t> kind(np, kLocked);
  const bool anyLocked = options.locked.size() == nv0;
  for (std::uint32_t p = 0; p < np; ++p) {
    const std::uint32_t v = posHead[p];
    if (v == kNone) continue;
    bool isLocked = false;
    if (anyLocked) {
      std::uint32_t w = v;
      do {
        isLocked |= options.locked[srcOf(w)] != 0;
        w = wedgeNext[w];
      } while (w != v);
    }
    if (isLocked) continue;
    if (wedgeCount[p] == 1) {
      if (posOpenOut[p] == 0 && posOpenIn[p] == 0) {
        // A single wedge with wedge-open edges is the end of a UV cut: keep it.
        if (loop[v] == kNone && loopback[v] == kNone) kind[p] = kManifold;
      } else if (posOpenOut[p] == 1 && posOpenIn[p] == 1 && valid(loop[v]) && valid(loopback[v])) {
        kind[p] = kBorder;
      }
    } else if (wedgeCount[p] == 2 && posOpenOut[p] == 0 && posOpenIn[p] == 0) {
      const std::uint32_t w = wedgeNext[v];
      if (valid(loop[v]) && valid(loopback[v]) && valid(loop[w]) && valid(loopback[w]) &&
          posId[loopback[v]] == posId[loop[w]] && posId[loop[v]] == posId[loopback[w]])
        kind[p] = kSeam;
    }
  }

  std::vector<std::uint32_t> loopVertices;  // wedges of border and seam positions
  for (std::uint32_t v = 0; v < nv; ++v)
    if (used[v] && (kind[posId[v]] == kBorder || kind[posId[v]] == kSeam)) loopVertices.push_back(v);

  // --- quadrics ---------------------------------------------------------------------------
  std::vector<Quadric> quadric(np);
  for (std::size_t t = 0; t < idx.size(); t += 3) {
    const std::uint32_t p0 = posId[idx[t]], p1 = posId[idx[t + 1]], p2 = posId[idx[t + 2]];
    const double *a = &pos[3 * std::size_t(p0)], *b = &pos[3 * std::size_t(p1)], *c = &pos[3 * std::size_t(p2)];
    double n[3];
    triNormal(a, b, c, n);
    const double len = std::sqrt(dot3(n, n));
    if (len == 0) continue;
    n[0] /= len;
    n[1] /= len;
    n[2] /= len;
    const double d = -dot3(n, a);
    Quadric q;
    addPlane(q, n[0], n[1], n[2], d, 1.0);
    addQuadric(quadric[p0], q);
    addQuadric(quadric[p1], q);
    addQuadric(quadric[p2], q);
    // Open borders and seams: a plane through the edge, perpendicular to the triangle.
    for (int k = 0; k < 3; ++k) {
      const std::uint8_t f = halfEdgeFlags[t + std::size_t(k)];
      if (!f) continue;
      const std::uint32_t pa = posId[idx[t + k]], pb = posId[idx[t + (k + 1) % 3]];
      const double *ea = &pos[3 * std::size_t(pa)], *eb = &pos[3 * std::size_t(pb)];
      double e[3], m[3];
      sub3(eb, ea, e);
      cross3(e, n, m);
      const double ml = std::sqrt(dot3(m, m));
      if (ml == 0) continue;
      const double w = (f & 2) ? 2.0 : 1.0;  // a seam gets one plane from each side
      Quadric eq;
      addPlane(eq, m[0] / ml, m[1] / ml, m[2] / ml, -dot3(m, ea) / ml, w);
      addQuadric(quadric[pa], eq);
      addQuadric(quadric[pb], eq);
    }
  }

  // --- passes -----------------------------------------------------------------------------
  std::vector<std::uint32_t> remap(nv);
  for (std::uint32_t v = 0; v < nv; ++v) remap[v] = v;
  std::vector<std::uint8_t> passLocked(np, 0);
  std::vector<std::uint32_t> touched;
  std::vector<Candidate> cands;
  std::vector<std::uint32_t> order, keys, hist;
  Csr around;
  double worst = 0;
  bool stalled = false;
  const double cosMax = options.maxNormalFlipCos;
  const double minQ = options.minTriangleQuality;

  // Would moving position pa onto pb flip a normal or make a bad triangle in pa's one-ring?
  auto ringOk = [&](std::uint32_t pa, std::uint32_t pb) {
    const double* a = &pos[3 * std::size_t(pa)];
    const double* b = &pos[3 * std::size_t(pb)];
    for (std::uint32_t i = around.offsets[pa]; i < around.offsets[pa + 1]; ++i) {
      const std::size_t t = 3 * std::size_t(around.items[i]);
      std::uint32_t q[3];
      int k0 = -1;
      for (int k = 0; k < 3; ++k) {
        q[k] = posId[remap[idx[t + k]]];
        if (q[k] == pa) k0 = k;
      }
      if (k0 < 0 || q[0] == pb || q[1] == pb || q[2] == pb) continue;  // collapses away
      const double* x = &pos[3 * std::size_t(q[(k0 + 1) % 3])];
      const double* y = &pos[3 * std::size_t(q[(k0 + 2) % 3])];
      double n0[3], n1[3];
      triNormal(a, x, y, n0);
      triNormal(b, x, y, n1);
      // Normal turn: dot(n0, n1) < cosMax |n0||n1|, without square roots.
      const double l0 = dot3(n0, n0), l1 = dot3(n1, n1), d = dot3(n0, n1);
      if (l0 > 0 && l1 > 0 && (cosMax >= 0 ? (d < 0 || d * d < cosMax * cosMax * l0 * l1)
                                            : (d < 0 && d * d > cosMax * cosMax * l0 * l1)))
        return false;
      if (minQ > 0) {
        // quality 2*sqrt(3)|n| / s < minQ  <=>  12 |n|^2 < (minQ s)^2
        double e[3];
        sub3(x, b, e);
        double s1 = dot3(e, e);
        sub3(y, x, e);
        s1 += dot3(e, e);
        sub3(b, y, e);
        s1 += dot3(e, e);
        if (12 * l1 < minQ * minQ * s1 * s1) {
          sub3(x, a, e);
          double s0 = dot3(e, e);
          sub3(y, x, e);
          s0 += dot3(e, e);
          sub3(a, y, e);
          s0 += dot3(e, e);
          // new worse than the bound and worse than before: |n1|/s1 < |n0|/s0
          if (l1 * s0 * s0 < l0 * s1 * s1) return false;
        }
      }
    }
    return true;
  };

  while (idx.size() / 3 > target) {
    const std::size_t nt = idx.size() / 3;
    buildTriangleLists(idx, np, [&](std::uint32_t v) { return posId[v]; }, around);

    cands.clear();
    for (std::size_t t = 0; t < idx.size(); t += 3)
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t a = idx[t + k], b = idx[t + (k + 1) % 3];
        const std::uint32_t pa = posId[a], pb = posId[b];
        const std::uint8_t ka = kind[pa], kb = kind[pb];
        // Edges with a manifold or seam end exist in both directions: take one.
        if ((ka == kManifold || ka == kSeam || kb == kManifold || kb == kSeam) && pb < pa) continue;
        const bool ab = ka == kManifold || ((ka == kBorder || ka == kSeam) && (kb == ka || kb == kLocked) && loop[a] == b);
        const bool ba = kb == kManifold || ((kb == kBorder || kb == kSeam) && (ka == kb || ka == kLocked) && loopback[b] == a);
        if (!ab && !ba) continue;
        Quadric sum = quadric[pa];
        addQuadric(sum, quadric[pb]);
        const double cab = ab ? evalQuadric(sum, &pos[3 * std::size_t(pb)]) : HUGE_VAL;
        const double cba = ba ? evalQuadric(sum, &pos[3 * std::size_t(pa)]) : HUGE_VAL;
        if (cab <= cba) cands.push_back({a, b, cab});
        else cands.push_back({b, a, cba});
      }
    if (cands.empty()) {
      stalled = true;
      break;
    }
    sortCandidates(cands, order, keys, hist);

    const std::size_t triGoal = nt - target;
    const std::size_t edgeGoal = triGoal / 2;
    double passLimit = maxCost;
    if (edgeGoal < cands.size()) passLimit = std::min(passLimit, 1.5 * cands[order[edgeGoal]].cost);

    std::size_t removed = 0, collapses = 0;
    auto perform = [&](double limit) {
      for (std::uint32_t oi : order) {
        const Candidate& c = cands[oi];
        if (c.cost > limit || removed >= triGoal) break;
        const std::uint32_t pa = posId[c.from], pb = posId[c.to];
        if (passLocked[pa] || passLocked[pb]) continue;
        std::uint32_t s0 = kNone, s1 = kNone;
        if (kind[pa] == kSeam) {
          // The other wedge follows along the other side of the seam.
          s0 = wedgeNext[c.from];
          s1 = loop[c.from] == c.to ? loopback[s0] : loop[s0];
          if (!valid(s1) || posId[s1] != pb) continue;
        }
        if (!ringOk(pa, pb)) continue;
        addQuadric(quadric[pb], quadric[pa]);
        remap[c.from] = c.to;
        if (s0 != kNone) remap[s0] = s1;
        passLocked[pa] = passLocked[pb] = 1;
        touched.push_back(pa);
        touched.push_back(pb);
        removed += kind[pa] == kBorder ? 1 : 2;
        worst = std::max(worst, c.cost);
        ++collapses;
      }
    };
    perform(passLimit);
    // The cheap candidates may all be blocked (flips, aspect): then allow the dearer ones.
    if (collapses == 0 && passLimit < maxCost) perform(maxCost);
    for (auto p : touched) passLocked[p] = 0;
    touched.clear();
    ++result.passes;
    if (collapses == 0) {
      // Either every remaining collapse costs more than the bound, or none is allowed.
      stalled = !(maxCost < HUGE_VAL && cands[order.front()].cost > maxCost);
      result.reachedMaxError = !stalled;
      break;
    }
    for (auto& v : idx) v = remap[v];
    compactTriangles();
    // Follow the border/seam loops past collapsed vertices.
    for (std::uint32_t v : loopVertices) {
      const std::uint32_t l = loop[v];
      if (valid(l) && remap[l] != l) loop[v] = remap[l] != v ? remap[l] : valid(loop[l]) ? remap[loop[l]] : loop[l];
      const std::uint32_t lb = loopback[v];
      if (valid(lb) && remap[lb] != lb)
        loopback[v] = remap[lb] != v ? remap[lb] : valid(loopback[lb]) ? remap[loopback[lb]] : loopback[lb];
    }
  }

  // --- output: vertices in first-use order ------------------------------------------------
  std::vector<std::uint32_t> newId(nv, kNone);
  std::vector<double> outPos;
  std::vector<float> outUv;
  outPos.reserve(idx.size());
  std::uint32_t count = 0;
  for (auto& v : idx) {
    if (newId[v] == kNone) {
      newId[v] = count++;
      const std::size_t s = srcOf(v);
      outPos.insert(outPos.end(), &mesh.positions[3 * s], &mesh.positions[3 * s] + 3);
      if (hasUv) outUv.insert(outUv.end(), &mesh.uvs[2 * s], &mesh.uvs[2 * s] + 2);
    }
    v = newId[v];
  }
  mesh.positions = std::move(outPos);
  mesh.uvs = std::move(outUv);
  mesh.indices = std::move(idx);
  mesh.faceTexture = std::move(triTex);
  mesh.faceChart = std::move(triChart);

  result.outputTriangles = mesh.triangleCount();
  result.maxError = std::sqrt(worst);
  result.stalled = stalled && result.outputTriangles > target;
  return result;
}

}  // namespace citylod
