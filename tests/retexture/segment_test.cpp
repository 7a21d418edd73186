// Charts grown on the simplified mesh (stages/retexture/segment.h, issue 20): deterministic,
// every face in exactly one chart, charts are edge-connected discs, a box building splits into
// one chart per wall (or fewer), a plane stays one chart.
#include "stages/retexture/segment.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>
#include <set>
#include <unordered_map>

using namespace citylod;

namespace {

// Positions welded by exact value and the face adjacency across welded edges (the same rules
// as retexture.cpp's weldPositions / faceAdjacency).
struct Topology {
  std::vector<std::uint32_t> weld, adj;
};
Topology topology(const Mesh& m) {
  Topology t;
  std::map<std::array<double, 3>, std::uint32_t> ids;
  for (std::size_t v = 0; v < m.vertexCount(); ++v)
    t.weld.push_back(ids.emplace(std::array<double, 3>{m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]},
                                 std::uint32_t(ids.size()))
                         .first->second);
  std::map<std::pair<std::uint32_t, std::uint32_t>, std::vector<std::uint32_t>> edges;
  for (std::size_t f = 0; f < m.triangleCount(); ++f)
    for (int c = 0; c < 3; ++c) {
      auto a = t.weld[m.indices[3 * f + std::size_t(c)]], b = t.weld[m.indices[3 * f + std::size_t((c + 1) % 3)]];
      edges[{std::min(a, b), std::max(a, b)}].push_back(std::uint32_t(3 * f + std::size_t(c)));
    }
  t.adj.assign(3 * m.triangleCount(), kNoTexture);
  for (const auto& [k, l] : edges)
    if (l.size() == 2) {
      t.adj[l[0]] = l[1] / 3;
      t.adj[l[1]] = l[0] / 3;
    }
  return t;
}

// An n x n grid of quads (2 triangles each) spanning origin + s*u + t*v, counter-clockwise
// seen along u x v.
void addGrid(Mesh& m, std::array<double, 3> o, std::array<double, 3> u, std::array<double, 3> v, int n) {
  const auto base = std::uint32_t(m.vertexCount());
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i)
      for (int k = 0; k < 3; ++k)
        m.positions.push_back(o[std::size_t(k)] + u[std::size_t(k)] * i / n + v[std::size_t(k)] * j / n);
  auto id = [&](int i, int j) { return base + std::uint32_t(j * (n + 1) + i); };
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      m.indices.insert(m.indices.end(), {id(i, j), id(i + 1, j), id(i + 1, j + 1)});
      m.indices.insert(m.indices.end(), {id(i, j), id(i + 1, j + 1), id(i, j + 1)});
    }
}

// A closed box building: four walls and a roof (no floor), 6 x 6 quads per side.
Mesh box(double w, double d, double h, int n = 6) {
  Mesh m;
  addGrid(m, {0, 0, 0}, {w, 0, 0}, {0, 0, h}, n);  // south wall, normal -y
  addGrid(m, {w, 0, 0}, {0, d, 0}, {0, 0, h}, n);  // east, +x
  addGrid(m, {w, d, 0}, {-w, 0, 0}, {0, 0, h}, n); // north, +y
  addGrid(m, {0, d, 0}, {0, -d, 0}, {0, 0, h}, n); // west, -x
  addGrid(m, {0, 0, h}, {w, 0, 0}, {0, d, 0}, n);  // roof, +z
  m.faceTexture.assign(m.triangleCount(), kNoTexture);
  return m;
}

// V - E + F of chart `id` over welded vertices: 1 for a disc.
long euler(const Mesh& m, const Topology& t, const std::vector<std::uint32_t>& chartOf, std::uint32_t id) {
  std::set<std::uint32_t> vs;
  std::set<std::pair<std::uint32_t, std::uint32_t>> es;
  long faces = 0;
  for (std::size_t f = 0; f < m.triangleCount(); ++f) {
    if (chartOf[f] != id) continue;
    ++faces;
    for (int c = 0; c < 3; ++c) {
      auto a = t.weld[m.indices[3 * f + std::size_t(c)]], b = t.weld[m.indices[3 * f + std::size_t((c + 1) % 3)]];
      vs.insert(a);
      es.insert({std::min(a, b), std::max(a, b)});
    }
  }
  return long(vs.size()) - long(es.size()) + faces;
}

void expectPartitionOfDiscs(const Mesh& m, const Topology& t, const std::vector<std::uint32_t>& chartOf,
                            std::uint32_t count) {
  ASSERT_EQ(chartOf.size(), m.triangleCount());
  std::vector<std::size_t> size(count, 0);
  for (auto c : chartOf) {
    ASSERT_LT(c, count);
    ++size[c];
  }
  for (std::uint32_t c = 0; c < count; ++c) {
    EXPECT_GT(size[c], 0u) << "chart " << c << " is empty";
    EXPECT_EQ(euler(m, t, chartOf, c), 1) << "chart " << c << " is not a disc";
  }
}

}  // namespace

TEST(Segment, APlaneIsOneChart) {
  Mesh m;
  addGrid(m, {0, 0, 0}, {10, 0, 0}, {0, 10, 0}, 12);
  const Topology t = topology(m);
  std::uint32_t n = 0;
  const auto chartOf = retex::growCharts(m, t.weld, t.adj, {}, n);
  EXPECT_EQ(n, 1u);
  expectPartitionOfDiscs(m, t, chartOf, n);
}

TEST(Segment, ABoxBuildingIsOneChartPerWallOrFewerAndDeterministic) {
  const Mesh m = box(20, 12, 30);
  const Topology t = topology(m);
  std::uint32_t n = 0;
  const auto chartOf = retex::growCharts(m, t.weld, t.adj, {}, n);
  EXPECT_LE(n, 5u) << "four walls and a roof";
  expectPartitionOfDiscs(m, t, chartOf, n);
  // No chart crosses a crease of 90 degrees: each chart's faces share one normal.
  for (std::uint32_t c = 0; c < n; ++c) {
    std::set<int> sides;
    for (std::size_t f = 0; f < m.triangleCount(); ++f)
      if (chartOf[f] == c) sides.insert(int(f / (2 * 36)));
    EXPECT_EQ(sides.size(), 1u) << "chart " << c << " spans " << sides.size() << " sides of the box";
  }
  std::uint32_t n2 = 0;
  EXPECT_EQ(retex::growCharts(m, t.weld, t.adj, {}, n2), chartOf);
  EXPECT_EQ(n2, n);
}

TEST(Segment, ACylinderIsCutIntoDiscs) {
  // A closed tube (no caps) can never be one disc: the growth must stop before closing it.
  Mesh m;
  const int around = 24, up = 4;
  for (int j = 0; j <= up; ++j)
    for (int i = 0; i < around; ++i) {
      const double a = 2 * 3.141592653589793 * i / around;
      m.positions.insert(m.positions.end(), {5 * std::cos(a), 5 * std::sin(a), 2.0 * j});
    }
  for (int j = 0; j < up; ++j)
    for (int i = 0; i < around; ++i) {
      const auto a = std::uint32_t(j * around + i), b = std::uint32_t(j * around + (i + 1) % around);
      const auto c = b + std::uint32_t(around), d = a + std::uint32_t(around);
      m.indices.insert(m.indices.end(), {a, b, c, a, c, d});
    }
  const Topology t = topology(m);
  retex::SegmentOptions o;
  o.coneDegrees = 179;  // nothing but the disc rule stops the growth
  std::uint32_t n = 0;
  const auto chartOf = retex::growCharts(m, t.weld, t.adj, o, n);
  EXPECT_GE(n, 1u);
  expectPartitionOfDiscs(m, t, chartOf, n);
}
