// Footprint-side border decimation (simplify.h planFootprintBorder).
//
// Two nodes of one level that share a footprint side are simplified apart (other jobs, other
// processes), so what each keeps on that side must be a function of what both see there. The
// re-cut and stitch steps give both the same open-border vertices on the side, exactly on it, bit
// for bit, but not the same edges: each node's own triangles join them (production5: 554 of ~710
// side edges common to the two nodes of a side, where 713 of ~720 vertices are), so a chain
// walk (Douglas-Peucker along the border) decides differently on the two sides. And a few
// vertices are on one side only (an open piece facing a hole of the neighbour): a global rule
// such as Douglas-Peucker over the sorted side then moves decisions far away. So the decision
// reads positions only, cell by cell: per side, the open positions exactly on it (within
// kOnSide), binned into cells of the side's plane `maxDeviation` square on a grid fixed to the
// coordinates' origin; each cell keeps its position nearest the cell's centre (ties to the
// smaller position). Positions on two sides (corners), near a side but not on it, or outside
// the footprint stay locked, as lockFootprintBorder locks them. The rest must go: simplifyMesh
// collapses each along its own open border (SimplifyOptions::mustRemove), after its target if
// need be, so both nodes end with the kept positions on the side, each joined by its own
// triangles. The kept ones are on the side exactly, so the next level up sees them the same way
// (induction); its cells are twice as large.
#include <algorithm>
#include <cmath>

#include "stages/simplify/simplify.h"
#include "stages/simplify/working.h"

namespace citylod {

using namespace simplify_detail;

namespace {

/// Open positions: on an undirected position edge used by exactly one triangle.
std::vector<std::uint64_t> openPositionEdges(const Mesh& mesh, const std::vector<std::uint32_t>& posId) {
  std::vector<std::uint64_t> edges;
  edges.reserve(mesh.indices.size());
  for (std::size_t t = 0; t + 2 < mesh.indices.size(); t += 3)
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t a = posId[mesh.indices[t + k]], b = posId[mesh.indices[t + (k + 1) % 3]];
      if (a == b) continue;
      edges.push_back(a < b ? (std::uint64_t(a) << 32 | b) : (std::uint64_t(b) << 32 | a));
    }
  std::sort(edges.begin(), edges.end());
  std::vector<std::uint64_t> open;
  for (std::size_t i = 0; i < edges.size();) {
    std::size_t j = i + 1;
    while (j < edges.size() && edges[j] == edges[i]) ++j;
    if (j - i == 1) open.push_back(edges[i]);
    i = j;
  }
  return open;
}

/// Relative distance within which a position lies on a footprint side (the cut and stitch steps
/// put a side's vertices on it exactly; 1e-7 x 1 km = 0.1 mm).
constexpr double kOnSide = 1e-7;

bool lessPos(const double* a, const double* b) {
  if (a[0] != b[0]) return a[0] < b[0];
  if (a[1] != b[1]) return a[1] < b[1];
  return a[2] < b[2];
}

/// The footprint sides (1 minX, 2 maxX, 4 minY, 8 maxY) that (x, y) lies within `tolerance` of,
/// or beyond.
std::uint8_t nearSides(double x, double y, double minX, double minY, double maxX, double maxY, double tolerance) {
  return std::uint8_t((x <= minX + tolerance ? 1 : 0) | (x >= maxX - tolerance ? 2 : 0) | (y <= minY + tolerance ? 4 : 0) |
                      (y >= maxY - tolerance ? 8 : 0));
}

bool onLine(double c, double line) { return std::abs(c - line) <= kOnSide * std::max(1.0, std::abs(line)); }

/// The footprint sides (bits as nearSides) that (x, y) lies on exactly (within kOnSide), within
/// the side's extent widened by `tolerance`.
std::uint8_t onSides(double x, double y, double minX, double minY, double maxX, double maxY, double tolerance) {
  const bool inX = x >= minX - tolerance && x <= maxX + tolerance, inY = y >= minY - tolerance && y <= maxY + tolerance;
  return std::uint8_t((inY && onLine(x, minX) ? 1 : 0) | (inY && onLine(x, maxX) ? 2 : 0) | (inX && onLine(y, minY) ? 4 : 0) |
                      (inX && onLine(y, maxY) ? 8 : 0));
}

/// Per position on no open edge: the sides with a neighbour (bits as nearSides) that it lies on
/// exactly while none of its triangles reaches beyond them. Such a fan closes only through
/// triangles lying in the side plane (a sliver the stitch's snap flattened, a wall on the side),
/// and the neighbour may have the same position on its open border (re-tiled Mars: a fin of one
/// node against the other's closing sliver): letting it go left that twin alone. A fan that
/// crosses the side (a mesh not cut to its cell) is ordinary surface.
std::vector<std::uint8_t> closedOnSide(const Mesh& mesh, const std::vector<std::uint32_t>& posId, std::uint32_t np,
                                       const std::vector<std::uint8_t>& open, double minX, double minY, double maxX,
                                       double maxY, double tolerance, std::uint8_t freeSides) {
  std::vector<std::uint8_t> beyond(np, 0), out(np, 0);
  auto past = [](double c, double line, int dir) { return dir * (c - line) > kOnSide * std::max(1.0, std::abs(line)); };
  for (std::size_t t = 0; t + 2 < mesh.indices.size(); t += 3) {
    std::uint8_t b = 0;
    for (int k = 0; k < 3; ++k) {
      const double* p = &mesh.positions[3 * std::size_t(mesh.indices[t + k])];
      b |= std::uint8_t((past(p[0], minX, -1) ? 1 : 0) | (past(p[0], maxX, 1) ? 2 : 0) | (past(p[1], minY, -1) ? 4 : 0) |
                        (past(p[1], maxY, 1) ? 8 : 0));
    }
    for (int k = 0; k < 3; ++k) beyond[posId[mesh.indices[t + k]]] |= b;
  }
  for (std::size_t v = 0; v < mesh.vertexCount(); ++v) {
    const std::uint32_t p = posId[v];
    if (open[p]) continue;
    const double* x = &mesh.positions[3 * v];
    out[p] = (onSides(x[0], x[1], minX, minY, maxX, maxY, tolerance) & ~freeSides & ~beyond[p]) != 0;
  }
  return out;
}

}  // namespace

std::vector<std::uint8_t> lockFootprintBorder(const Mesh& mesh, double minX, double minY, double maxX,
                                              double maxY, double tolerance, std::uint8_t freeSides) {
  const std::size_t nv = mesh.vertexCount();
  std::vector<std::uint8_t> locked(nv, 0);
  std::vector<std::uint32_t> posId;
  const std::uint32_t np = positionIds(mesh.positions, posId);
  std::vector<std::uint8_t> open(np, 0);
  for (const std::uint64_t e : openPositionEdges(mesh, posId)) open[e >> 32] = open[e & 0xffffffffu] = 1;
  const auto closed = closedOnSide(mesh, posId, np, open, minX, minY, maxX, maxY, tolerance, freeSides);
  for (std::size_t v = 0; v < nv; ++v) {
    const double* p = &mesh.positions[3 * v];
    if (!open[posId[v]]) locked[v] = closed[posId[v]];
    else if (nearSides(p[0], p[1], minX, minY, maxX, maxY, tolerance) & ~freeSides) locked[v] = 1;
  }
  return locked;
}

FootprintBorderPlan planFootprintBorder(const Mesh& mesh, double minX, double minY, double maxX, double maxY,
                                        double tolerance, double maxDeviation, std::uint8_t freeSides) {
  FootprintBorderPlan plan;
  const std::size_t nv = mesh.vertexCount();
  plan.locked.assign(nv, 0);
  plan.remove.assign(nv, 0);
  std::vector<std::uint32_t> posId;
  const std::uint32_t np = positionIds(mesh.positions, posId);
  std::vector<const double*> at(np, nullptr);
  for (std::size_t v = 0; v < nv; ++v)
    if (!at[posId[v]]) at[posId[v]] = &mesh.positions[3 * v];
  std::vector<std::uint8_t> isOpen(np, 0);
  for (const std::uint64_t e : openPositionEdges(mesh, posId)) isOpen[e >> 32] = isOpen[e & 0xffffffffu] = 1;

  // Per open position: locked (on a side within the tolerance, or outside the footprint) and
  // which sides it lies on exactly (1 minX, 2 maxX, 4 minY, 8 maxY; within kOnSide). Positions
  // on no open edge closed on a side (closedOnSide) are locked, not decimated.
  std::vector<std::uint8_t> lockPos = closedOnSide(mesh, posId, np, isOpen, minX, minY, maxX, maxY, tolerance, freeSides);
  std::vector<std::uint8_t> exact(np, 0);
  for (std::uint32_t p = 0; p < np; ++p) {
    if (!isOpen[p]) continue;
    const double x = at[p][0], y = at[p][1];
    if (!(nearSides(x, y, minX, minY, maxX, maxY, tolerance) & ~freeSides)) continue;
    lockPos[p] = 1;
    ++plan.sidePositions;
    const std::uint8_t s = std::uint8_t(onSides(x, y, minX, minY, maxX, maxY, tolerance) & ~freeSides);
    if ((s & (s - 1)) == 0) exact[p] = s;  // on two sides: a corner, kept
  }

  // Per side, cells of the side's plane (along the side x height, `maxDeviation` square, on a
  // grid fixed to the coordinates' origin): each keeps its position nearest the cell's centre.
  std::vector<std::uint8_t> removePos(np, 0);
  const double cell = maxDeviation;
  struct Entry {
    std::int64_t i, j;  ///< cell
    double d2;          ///< to the cell's centre
    std::uint32_t p;
  };
  std::vector<Entry> entries;
  for (int side = 0; side < 4 && cell > 0; ++side) {
    const int along = side < 2 ? 1 : 0;
    entries.clear();
    for (std::uint32_t p = 0; p < np; ++p) {
      if (exact[p] != (1u << side)) continue;
      const double t = at[p][along] / cell, z = at[p][2] / cell;
      const double ft = std::floor(t), fz = std::floor(z);
      const double dt = t - ft - 0.5, dz = z - fz - 0.5;
      entries.push_back({std::int64_t(ft), std::int64_t(fz), dt * dt + dz * dz, p});
    }
    std::sort(entries.begin(), entries.end(), [&](const Entry& a, const Entry& b) {
      if (a.i != b.i) return a.i < b.i;
      if (a.j != b.j) return a.j < b.j;
      if (a.d2 != b.d2) return a.d2 < b.d2;
      return lessPos(at[a.p], at[b.p]);
    });
    for (std::size_t k = 0; k < entries.size(); ++k) {
      if (k > 0 && entries[k].i == entries[k - 1].i && entries[k].j == entries[k - 1].j) removePos[entries[k].p] = 1;
      else ++plan.cells;
    }
  }

  for (std::uint32_t p = 0; p < np; ++p) plan.removePositions += removePos[p];
  for (std::size_t v = 0; v < nv; ++v) {
    const std::uint32_t p = posId[v];
    if (removePos[p]) plan.remove[v] = 1;
    else if (lockPos[p]) plan.locked[v] = 1;
  }
  return plan;
}

}  // namespace citylod
