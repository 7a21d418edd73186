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
//
// The steps are in their own files: setup.cpp (wedges, kinds and locks, quadrics, the output
// compaction), collapse.cpp (the passes); working.h holds what they share.
#include "stages/simplify/simplify.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "stages/simplify/working.h"

namespace citylod {

using namespace simplify_detail;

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

SimplifyResult simplifyMesh(Mesh& mesh, const SimplifyOptions& options) {
  SimplifyResult result;
  const std::size_t nt0 = mesh.triangleCount();
  result.inputTriangles = nt0;
  const double ratio = std::clamp(options.targetRatio, 0.0, 1.0);
  const std::size_t target = std::size_t(std::floor(ratio * double(nt0)));
  const double maxCost = options.maxError > 0 ? options.maxError * options.maxError : HUGE_VAL;

  Working w = takeMesh(mesh, options.ignoreSeams);
  classifyVertices(w, options.locked);
  buildQuadrics(w);
  std::vector<std::uint8_t> mustRemove;  // per position
  if (options.mustRemove.size() == w.nv0) {
    mustRemove.assign(w.np, 0);
    for (std::uint32_t v = 0; v < w.nv; ++v)
      if (options.mustRemove[w.srcOf(v)]) mustRemove[w.posId[v]] = 1;
  }
  const CollapseOutcome c =
      collapsePasses(w, target, maxCost, options.maxNormalFlipCos, options.minTriangleQuality, mustRemove);
  writeMesh(w, mesh);

  result.passes = c.passes;
  result.reachedMaxError = c.reachedMaxError;
  result.outputTriangles = mesh.triangleCount();
  result.maxError = std::sqrt(c.worst);
  result.stalled = c.stalled && result.outputTriangles > target;
  result.mustRemove = c.mustRemove;
  result.mustRemoveLeft = c.mustRemoveLeft;
  result.mustRemoveUnchecked = c.mustRemoveUnchecked;
  return result;
}

}  // namespace citylod
