// simplifyMesh's setup (working.h): positions and wedges, open edges, vertex kinds and locks,
// quadrics; and the output compaction back into the mesh.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <unordered_map>

#include "stages/simplify/working.h"

namespace citylod::simplify_detail {

void Working::compactTriangles() {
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
}

Working takeMesh(Mesh& mesh, bool ignoreSeams) {
  Working w;
  const std::size_t nt0 = mesh.triangleCount();
  const std::size_t nv0 = mesh.vertexCount();
  w.nv0 = nv0;
  w.hasUv = mesh.uvs.size() == 2 * nv0;
  w.hasTex = mesh.faceTexture.size() == nt0;
  w.hasChart = mesh.faceChart.size() == nt0;
  w.idx = std::move(mesh.indices);
  w.triTex = std::move(mesh.faceTexture);
  w.triChart = std::move(mesh.faceChart);
  auto& idx = w.idx;
  const auto& triTex = w.triTex;
  auto& posId = w.posId;
  auto& src = w.src;

  w.np = positionIds(mesh.positions, posId);
  const std::uint32_t np = w.np;
  if (ignoreSeams) {
    // Position-welded: every corner takes the first vertex of its position.
    std::vector<std::uint32_t> first(np, kNone);
    for (std::uint32_t v = 0; v < nv0; ++v)
      if (first[posId[v]] == kNone) first[posId[v]] = v;
    for (auto& v : idx) v = first[posId[v]];
  } else if (w.hasTex) {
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
  w.nv = nv0 + src.size();
  w.pos.assign(3 * std::size_t(np), 0.0);
  for (std::uint32_t v = 0; v < nv0; ++v) std::memcpy(&w.pos[3 * std::size_t(posId[v])], &mesh.positions[3 * std::size_t(v)], 24);
  // Drop triangles that are degenerate by position from the start.
  w.compactTriangles();
  return w;
}

void classifyVertices(Working& w, const std::vector<std::uint8_t>& locked) {
  const auto& idx = w.idx;
  const auto& posId = w.posId;
  const std::size_t nv = w.nv;
  const std::uint32_t np = w.np;
  // Wedge cycles over used vertices.
  auto& used = w.used;
  auto& wedgeNext = w.wedgeNext;
  auto& posHead = w.posHead;
  auto& wedgeCount = w.wedgeCount;
  used.assign(nv, 0);
  for (auto v : idx) used[v] = 1;
  wedgeNext.assign(nv, kNone);
  posHead.assign(np, kNone);
  wedgeCount.assign(np, 0);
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

  // Open edges and kinds.
  auto& loop = w.loop;
  auto& loopback = w.loopback;
  auto& halfEdgeFlags = w.halfEdgeFlags;
  loop.assign(nv, kNone);                                         // wedge-open out
  loopback.assign(nv, kNone);                                     // wedge-open in
  std::vector<std::uint8_t> posOpenOut(np, 0), posOpenIn(np, 0);  // counts, saturating at 2
  halfEdgeFlags.assign(idx.size(), 0);                            // 1 wedge-open, 2 position-open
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
  auto& kind = w.kind;
  kind.assign(np, kLocked);
  const bool anyLocked = locked.size() == w.nv0;
  for (std::uint32_t p = 0; p < np; ++p) {
    const std::uint32_t v = posHead[p];
    if (v == kNone) continue;
    bool isLocked = false;
    if (anyLocked) {
      std::uint32_t u = v;
      do {
        isLocked |= locked[w.srcOf(u)] != 0;
        u = wedgeNext[u];
      } while (u != v);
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
      const std::uint32_t x = wedgeNext[v];
      if (valid(loop[v]) && valid(loopback[v]) && valid(loop[x]) && valid(loopback[x]) &&
          posId[loopback[v]] == posId[loop[x]] && posId[loop[v]] == posId[loopback[x]])
        kind[p] = kSeam;
    }
  }

  auto& loopVertices = w.loopVertices;  // wedges of border and seam positions
  loopVertices.clear();
  for (std::uint32_t v = 0; v < nv; ++v)
    if (used[v] && (kind[posId[v]] == kBorder || kind[posId[v]] == kSeam)) loopVertices.push_back(v);
}

void buildQuadrics(Working& w) {
  const auto& idx = w.idx;
  const auto& posId = w.posId;
  const auto& pos = w.pos;
  const auto& halfEdgeFlags = w.halfEdgeFlags;
  auto& quadric = w.quadric;
  quadric.assign(w.np, Quadric{});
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
      const double weight = (f & 2) ? 2.0 : 1.0;  // a seam gets one plane from each side
      Quadric eq;
      addPlane(eq, m[0] / ml, m[1] / ml, m[2] / ml, -dot3(m, ea) / ml, weight);
      addQuadric(quadric[pa], eq);
      addQuadric(quadric[pb], eq);
    }
  }
}

void writeMesh(Working& w, Mesh& mesh) {
  auto& idx = w.idx;
  std::vector<std::uint32_t> newId(w.nv, kNone);
  std::vector<double> outPos;
  std::vector<float> outUv;
  outPos.reserve(idx.size());
  std::uint32_t count = 0;
  for (auto& v : idx) {
    if (newId[v] == kNone) {
      newId[v] = count++;
      const std::size_t s = w.srcOf(v);
      outPos.insert(outPos.end(), &mesh.positions[3 * s], &mesh.positions[3 * s] + 3);
      if (w.hasUv) outUv.insert(outUv.end(), &mesh.uvs[2 * s], &mesh.uvs[2 * s] + 2);
    }
    v = newId[v];
  }
  mesh.positions = std::move(outPos);
  mesh.uvs = std::move(outUv);
  mesh.indices = std::move(idx);
  mesh.faceTexture = std::move(w.triTex);
  mesh.faceChart = std::move(w.triChart);
}

}  // namespace citylod::simplify_detail
