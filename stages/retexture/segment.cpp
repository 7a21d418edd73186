#include "stages/retexture/segment.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <queue>
#include <tuple>

namespace citylod::retex {

namespace {
using V3 = std::array<double, 3>;
}

std::vector<std::uint32_t> growCharts(const Mesh& m, const std::vector<std::uint32_t>& weld,
                                      const std::vector<std::uint32_t>& adj, const SegmentOptions& o,
                                      std::uint32_t& count) {
  const std::size_t nf = m.triangleCount();
  std::vector<V3> normal(nf), centroid(nf);
  std::vector<double> area(nf, 0);
  std::uint32_t maxWeld = 0;
  for (std::uint32_t w : weld) maxWeld = std::max(maxWeld, w + 1);
  for (std::size_t f = 0; f < nf; ++f) {
    const auto* I = &m.indices[3 * f];
    const double* a = &m.positions[3 * I[0]];
    const double* b = &m.positions[3 * I[1]];
    const double* c = &m.positions[3 * I[2]];
    const V3 u{b[0] - a[0], b[1] - a[1], b[2] - a[2]}, v{c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    const V3 n{u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
    const double l = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    area[f] = 0.5 * l;
    normal[f] = l > 0 ? V3{n[0] / l, n[1] / l, n[2] / l} : V3{0, 0, 0};
    for (int k = 0; k < 3; ++k) centroid[f][std::size_t(k)] = (a[k] + b[k] + c[k]) / 3;
  }
  std::vector<std::uint32_t> order(nf);
  std::iota(order.begin(), order.end(), 0u);
  std::stable_sort(order.begin(), order.end(), [&](std::uint32_t x, std::uint32_t y) { return area[x] > area[y]; });

  constexpr std::uint32_t kNone = kNoTexture;
  std::vector<std::uint32_t> chartOf(nf, kNone);
  std::vector<std::uint32_t> vertStamp(maxWeld, kNone);  // == chart id while the vertex is in it
  const double cosCone = std::cos(o.coneDegrees * M_PI / 180.0);
  count = 0;
  struct Cand {
    double cost;
    std::uint32_t face;
    bool operator>(const Cand& b) const { return std::tie(cost, face) > std::tie(b.cost, b.face); }
  };
  for (std::uint32_t seed : order) {
    if (chartOf[seed] != kNone) continue;
    const std::uint32_t id = count++;
    chartOf[seed] = id;
    std::uint32_t faces = 1;
    if (!(area[seed] > 0)) continue;  // a degenerate face: a chart of its own
    V3 nsum{normal[seed][0] * area[seed], normal[seed][1] * area[seed], normal[seed][2] * area[seed]};
    V3 csum{centroid[seed][0] * area[seed], centroid[seed][1] * area[seed], centroid[seed][2] * area[seed]};
    double asum = area[seed];
    for (int k = 0; k < 3; ++k) vertStamp[weld[m.indices[3 * std::size_t(seed) + std::size_t(k)]]] = id;
    std::priority_queue<Cand, std::vector<Cand>, std::greater<Cand>> heap;
    auto cost = [&](std::uint32_t f) {
      const double nl = std::sqrt(nsum[0] * nsum[0] + nsum[1] * nsum[1] + nsum[2] * nsum[2]);
      const double cosA = nl > 0 ? (normal[f][0] * nsum[0] + normal[f][1] * nsum[1] + normal[f][2] * nsum[2]) / nl : 1;
      const V3 cc{csum[0] / asum - centroid[f][0], csum[1] / asum - centroid[f][1], csum[2] / asum - centroid[f][2]};
      const double d = std::sqrt(cc[0] * cc[0] + cc[1] * cc[1] + cc[2] * cc[2]) / std::sqrt(asum);
      return std::make_pair(cosA, (1 - cosA) + o.compactness * d);
    };
    auto pushNeighbours = [&](std::uint32_t f) {
      for (int e = 0; e < 3; ++e) {
        const std::uint32_t g = adj[3 * std::size_t(f) + std::size_t(e)];
        if (g != kNone && chartOf[g] == kNone && area[g] > 0) heap.push({cost(g).second, g});
      }
    };
    pushNeighbours(seed);
    while (!heap.empty() && (o.maxFaces == 0 || faces < o.maxFaces)) {
      const Cand top = heap.top();
      heap.pop();
      const std::uint32_t f = top.face;
      if (chartOf[f] != kNone) continue;
      const auto [cosA, now] = cost(f);
      if (now > top.cost + 1e-12) {  // stale: the chart moved since it was queued
        heap.push({now, f});
        continue;
      }
      if (cosA < cosCone) continue;
      // Disc test over welded vertices.
      int shared = 0, sharedEdge = -1;
      for (int e = 0; e < 3; ++e) {
        const std::uint32_t g = adj[3 * std::size_t(f) + std::size_t(e)];
        if (g != kNone && chartOf[g] == id) {
          ++shared;
          sharedEdge = e;
        }
      }
      // Two shared edges fill a notch (their common vertex leaves the boundary); one shared
      // edge keeps a disc when the corner opposite it (edge (c, c+1) -> corner c+2) is new.
      const bool ok = shared == 2 ||
                      (shared == 1 && vertStamp[weld[m.indices[3 * std::size_t(f) + std::size_t((sharedEdge + 2) % 3)]]] != id);
      if (!ok) continue;
      chartOf[f] = id;
      ++faces;
      for (int k = 0; k < 3; ++k) {
        nsum[std::size_t(k)] += normal[f][std::size_t(k)] * area[f];
        csum[std::size_t(k)] += centroid[f][std::size_t(k)] * area[f];
        vertStamp[weld[m.indices[3 * std::size_t(f) + std::size_t(k)]]] = id;
      }
      asum += area[f];
      pushNeighbours(f);
    }
  }
  return chartOf;
}

}  // namespace citylod::retex
