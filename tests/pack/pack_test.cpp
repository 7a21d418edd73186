// Tests of the atlas packer (stages/pack): exact cases on hand-made charts and properties over
// random chart families. The checker re-rasterizes every placed chart through mapPoint on the
// page grid with its own rasterizer, so it does not trust the packer's bitmaps.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "bench/pack/chart_file.h"
#include "stages/pack/pack.h"

using namespace citylod::pack;

namespace {

Chart rect(float x, float y, float w, float h) {
  Chart c;
  c.triangles.push_back({x, y, x + w, y, x + w, y + h});
  c.triangles.push_back({x, y, x + w, y + h, x, y + h});
  return c;
}

// Does the triangle overlap the open texel square (i, j)? Clipping-free test: a grid of sample
// points would miss slivers, so separate by the box axes and the edge normals.
bool overlaps(const double* p, int i, int j) {
  const double e = 1e-6, x0 = i + e, x1 = i + 1 - e, y0 = j + e, y1 = j + 1 - e;
  const double bx[4] = {x0, x1, x1, x0}, by[4] = {y0, y0, y1, y1};
  if (std::max({p[0], p[2], p[4]}) < x0 || std::min({p[0], p[2], p[4]}) > x1) return false;
  if (std::max({p[1], p[3], p[5]}) < y0 || std::min({p[1], p[3], p[5]}) > y1) return false;
  for (int k = 0; k < 3; ++k) {
    const double ax = p[2 * k], ay = p[2 * k + 1], cx = p[(2 * k + 2) % 6], cy = p[(2 * k + 3) % 6];
    const double nx = cy - ay, ny = ax - cx;
    if (nx == 0 && ny == 0) continue;
    double tlo = 1e300, thi = -1e300, blo = 1e300, bhi = -1e300;
    for (int m = 0; m < 3; ++m) {
      tlo = std::min(tlo, nx * p[2 * m] + ny * p[2 * m + 1]);
      thi = std::max(thi, nx * p[2 * m] + ny * p[2 * m + 1]);
    }
    for (int m = 0; m < 4; ++m) {
      blo = std::min(blo, nx * bx[m] + ny * by[m]);
      bhi = std::max(bhi, nx * bx[m] + ny * by[m]);
    }
    if (thi < blo || tlo > bhi) return false;
  }
  return true;
}

struct Check {
  std::size_t chartTexels = 0;
  std::size_t claimedTwice = 0, outside = 0, pointsOutside = 0;
};

// Claims, on each page, the texels of every chart (through mapPoint) and its gutter.
Check verify(const std::vector<Chart>& charts, const PackResult& r, int gutter, bool shared = false) {
  Check c;
  std::vector<std::vector<int>> owner(r.pageSizes.size());
  for (std::size_t p = 0; p < r.pageSizes.size(); ++p)
    owner[p].assign(std::size_t(r.pageSizes[p][0]) * r.pageSizes[p][1], -1);
  for (std::size_t ci = 0; ci < charts.size(); ++ci) {
    const Placement& pl = r.placements[ci];
    if (charts[ci].triangles.empty()) continue;
    const int W = r.pageSizes[pl.page][0], H = r.pageSizes[pl.page][1];
    std::vector<std::pair<int, int>> texels;
    for (const auto& t : charts[ci].triangles) {
      double p[6];
      for (int k = 0; k < 3; ++k) {
        const auto q = mapPoint(charts[ci], pl, t[2 * k], t[2 * k + 1]);
        p[2 * k] = q[0];
        p[2 * k + 1] = q[1];
        if (q[0] < 0 || q[1] < 0 || q[0] > float(W) || q[1] > float(H)) ++c.pointsOutside;
      }
      for (int j = int(std::floor(std::min({p[1], p[3], p[5]}))); j <= int(std::floor(std::max({p[1], p[3], p[5]}))); ++j)
        for (int i = int(std::floor(std::min({p[0], p[2], p[4]}))); i <= int(std::floor(std::max({p[0], p[2], p[4]}))); ++i)
          if (overlaps(p, i, j)) texels.emplace_back(i, j);
    }
    std::sort(texels.begin(), texels.end());
    texels.erase(std::unique(texels.begin(), texels.end()), texels.end());
    c.chartTexels += texels.size();
    std::vector<std::pair<int, int>> dil;
    for (auto [i, j] : texels)
      for (int dy = -gutter; dy <= gutter; ++dy)
        for (int dx = -gutter; dx <= gutter; ++dx) dil.emplace_back(i + dx, j + dy);
    std::sort(dil.begin(), dil.end());
    dil.erase(std::unique(dil.begin(), dil.end()), dil.end());
    for (auto [i, j] : dil) {
      if (i < 0 || j < 0 || i >= W || j >= H) {
        ++c.outside;
        continue;
      }
      if (shared) continue;
      int& o = owner[pl.page][std::size_t(j) * W + i];
      if (o >= 0) ++c.claimedTwice;
      o = int(ci);
    }
    if (!shared) continue;
    for (auto [i, j] : texels) {
      if (i < 0 || j < 0 || i >= W || j >= H) continue;
      int& o = owner[pl.page][std::size_t(j) * W + i];
      if (o >= 0) ++c.claimedTwice;
      o = int(ci);
    }
  }
  if (shared) {
    // Shared gutters: no texel of another chart within `gutter` texels (Chebyshev) of a chart texel.
    for (std::size_t p = 0; p < owner.size(); ++p) {
      const int W = r.pageSizes[p][0], H = r.pageSizes[p][1];
      for (int j = 0; j < H; ++j)
        for (int i = 0; i < W; ++i) {
          const int o = owner[p][std::size_t(j) * W + i];
          if (o < 0) continue;
          for (int dy = -gutter; dy <= gutter; ++dy)
            for (int dx = -gutter; dx <= gutter; ++dx) {
              const int x = i + dx, y = j + dy;
              if (x < 0 || y < 0 || x >= W || y >= H) continue;
              const int q = owner[p][std::size_t(y) * W + x];
              if (q >= 0 && q != o) ++c.claimedTwice;
            }
        }
    }
  }
  return c;
}

bool samePlacements(const PackResult& a, const PackResult& b) {
  if (a.placements.size() != b.placements.size() || a.pageSizes != b.pageSizes) return false;
  for (std::size_t i = 0; i < a.placements.size(); ++i) {
    const auto &p = a.placements[i], &q = b.placements[i];
    if (p.page != q.page || p.x != q.x || p.y != q.y || p.rotation != q.rotation || p.scale != q.scale) return false;
  }
  return true;
}

// Hand-made charts (texels): a right triangle 30 x 40.5; an L-shape of five 8x8 squares
// (3 tall, 3 wide at the foot); a sliver 0.25 texels wide running 40 texels diagonally (its
// raster is a thin staircase); a 17x9 box and a thin 3.5x30 box.
std::vector<Chart> handMade() {
  std::vector<Chart> cs;
  Chart tri;
  tri.triangles.push_back({100.5f, 20.25f, 130.5f, 20.25f, 100.5f, 60.75f});
  cs.push_back(tri);
  Chart l;
  const float s = 8;
  for (auto [x, y] : std::vector<std::pair<float, float>>{{0, 0}, {0, 1}, {0, 2}, {1, 2}, {2, 2}})
    for (const auto& t : rect(x * s + 3, y * s + 5, s, s).triangles) l.triangles.push_back(t);
  cs.push_back(l);
  Chart sliver;
  sliver.triangles.push_back({10, 10, 10.25f, 10, 40.125f, 37.5f});
  cs.push_back(sliver);
  cs.push_back(rect(0, 0, 17, 9));
  cs.push_back(rect(5.5f, 7.25f, 3.5f, 30));
  return cs;
}

// Random rectangles and random polygons (fans of 3..8 triangles around a centre), coordinates
// on a 1/8 texel grid so that mapped points are exact in float.
std::vector<Chart> randomCharts(unsigned seed, int n, bool polygons, float maxSide = 48) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> side(8, int(maxSide * 8)), pos(0, 8000), sides(3, 8);
  std::uniform_real_distribution<double> u(0.4, 1.0);
  std::vector<Chart> cs;
  for (int i = 0; i < n; ++i) {
    const float x = float(pos(rng)) / 8, y = float(pos(rng)) / 8, w = float(side(rng)) / 8, h = float(side(rng)) / 8;
    if (!polygons) {
      cs.push_back(rect(x, y, w, h));
      continue;
    }
    Chart c;
    const int k = sides(rng);
    std::vector<std::pair<float, float>> ring;
    for (int m = 0; m < k; ++m) {
      const double a = 2 * M_PI * m / k, rr = u(rng);
      ring.emplace_back(x + float(std::round(8 * (w / 2 + w / 2 * rr * std::cos(a)))) / 8,
                        y + float(std::round(8 * (h / 2 + h / 2 * rr * std::sin(a)))) / 8);
    }
    const float cx = x + float(std::round(4 * w)) / 8, cy = y + float(std::round(4 * h)) / 8;
    for (int m = 0; m < k; ++m)
      c.triangles.push_back({cx, cy, ring[m].first, ring[m].second, ring[(m + 1) % k].first, ring[(m + 1) % k].second});
    cs.push_back(c);
  }
  return cs;
}

void expectValid(const std::vector<Chart>& cs, const PackOptions& o, const PackResult& r) {
  const bool shared = o.sharedGutter;
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.placements.size(), cs.size());
  for (const auto& p : r.placements) ASSERT_LT(p.page, r.pageSizes.size());
  for (const auto& s : r.pageSizes) {
    EXPECT_LE(s[0], o.maxPageSize);
    EXPECT_LE(s[1], o.maxPageSize);
    EXPECT_EQ(s[0] % o.pageMultiple, 0) << "page sides are multiples of pageMultiple";
    EXPECT_EQ(s[1] % o.pageMultiple, 0);
  }
  const Check c = verify(cs, r, o.gutter, shared);
  EXPECT_EQ(c.claimedTwice, 0u) << (shared ? "chart texels of two charts are more than gutter apart"
                                           : "charts with their gutters never share a texel");
  EXPECT_EQ(c.outside, 0u) << "every chart texel and its gutter lie inside the page";
  EXPECT_EQ(c.pointsOutside, 0u) << "mapped vertices lie inside the page";
  EXPECT_EQ(c.chartTexels, r.stats.chartTexels) << "re-rasterized through mapPoint == the packer's raster";
}

}  // namespace

TEST(Pack, FourSquaresTileAPageExactly) {
  std::vector<Chart> cs;
  for (int i = 0; i < 4; ++i) cs.push_back(rect(float(37 * i), 11, 16, 16));
  PackOptions o;
  o.gutter = 0;
  o.pageMultiple = 1;
  const PackResult r = packCharts(cs, o);
  expectValid(cs, o, r);
  ASSERT_EQ(r.pageSizes.size(), 1u);
  EXPECT_EQ(r.pageSizes[0], (std::array<std::int32_t, 2>{32, 32}));
  EXPECT_DOUBLE_EQ(r.stats.netUtilization, 1.0);
  EXPECT_DOUBLE_EQ(r.stats.grossUtilization, 1.0);
  // With a 2-texel gutter each square owns 20x20: a 40x40 page, net 1024/1600.
  o.gutter = 2;
  const PackResult g = packCharts(cs, o);
  expectValid(cs, o, g);
  ASSERT_EQ(g.pageSizes.size(), 1u);
  EXPECT_EQ(g.pageSizes[0], (std::array<std::int32_t, 2>{40, 40}));
  EXPECT_DOUBLE_EQ(g.stats.netUtilization, 1024.0 / 1600.0);
  EXPECT_DOUBLE_EQ(g.stats.grossUtilization, 1.0);
  EXPECT_EQ(g.placements[0].x, 2) << "the chart box sits inside its gutter";
}

TEST(Pack, HandMadeChartsDoNotOverlapForEveryGutterAndRotationSet) {
  const auto cs = handMade();
  for (int gutter : {0, 1, 2, 4})
    for (int rot : {1, 2, 4}) {
      PackOptions o;
      o.gutter = gutter;
      o.rotations = rot;
      o.maxPageSize = 64;
      const PackResult r = packCharts(cs, o);
      SCOPED_TRACE("gutter " + std::to_string(gutter) + " rotations " + std::to_string(rot));
      expectValid(cs, o, r);
      for (const auto& p : r.placements) EXPECT_LT(p.rotation, rot) << "only the allowed rotations";
    }
}

TEST(Pack, RotationsMapTrianglesOntoTheirRaster) {
  // A page too narrow for the wide chart unrotated forces a quarter turn.
  std::vector<Chart> cs{rect(0.5f, 0.5f, 50, 5), rect(0, 0, 8, 56)};
  PackOptions o;
  o.gutter = 1;
  o.maxPageSize = 60;
  const PackResult r = packCharts(cs, o);
  expectValid(cs, o, r);
  bool turned = false;
  for (const auto& p : r.placements) turned = turned || (p.rotation & 1);
  EXPECT_TRUE(turned) << "a 60-texel page holds the two charts only with one of them turned";
  // Each rotation maps the chart's box corners onto the placement box.
  const Chart c = rect(3, 4, 10, 6);
  for (std::uint8_t rot = 0; rot < 4; ++rot) {
    Placement p;
    p.x = 100;
    p.y = 200;
    p.rotation = rot;
    const auto a = mapPoint(c, p, 3, 4), b = mapPoint(c, p, 13, 10);
    const float w = (rot & 1) ? 6 : 10, h = (rot & 1) ? 10 : 6;
    EXPECT_EQ(std::min(a[0], b[0]), 100) << int(rot);
    EXPECT_EQ(std::max(a[0], b[0]), 100 + w) << int(rot);
    EXPECT_EQ(std::min(a[1], b[1]), 200) << int(rot);
    EXPECT_EQ(std::max(a[1], b[1]), 200 + h) << int(rot);
  }
}

TEST(Pack, RandomRectanglesAndPolygonsPackValidlyAboveAFloor) {
  for (bool polygons : {false, true})
    for (unsigned seed : {1u, 2u, 3u}) {
      const auto cs = randomCharts(seed, 300, polygons);
      PackOptions o;
      o.maxPageSize = 512;
      o.gutter = 2;
      const PackResult r = packCharts(cs, o);
      SCOPED_TRACE(std::string(polygons ? "polygons" : "rectangles") + " seed " + std::to_string(seed));
      expectValid(cs, o, r);
      std::printf("[pack] %s seed %u: net %.1f%% gross %.1f%% pages %zu\n", polygons ? "polygons" : "rectangles", seed,
                  100 * r.stats.netUtilization, 100 * r.stats.grossUtilization, r.pageSizes.size());
      // Floors: measured (2026-12-13: rectangles net 71% gross 95%, polygons net 46-48% gross 83%)
      // minus a margin; a 2-texel gutter on charts of 1..48 texels costs much of the page.
      EXPECT_GT(r.stats.grossUtilization, polygons ? 0.75 : 0.90);
      EXPECT_GT(r.stats.netUtilization, polygons ? 0.40 : 0.65);
    }
}

TEST(Pack, SharedGutterKeepsChartsAGutterApartAndPacksDenser) {
  auto cs = randomCharts(5, 300, true);
  const auto hm = handMade();
  cs.insert(cs.end(), hm.begin(), hm.end());
  PackOptions o;
  o.maxPageSize = 512;
  const PackResult own = packCharts(cs, o);
  o.sharedGutter = true;
  const PackResult shared = packCharts(cs, o);
  expectValid(cs, o, shared);
  EXPECT_GT(shared.stats.netUtilization, own.stats.netUtilization + 0.05) << "sharing the gutter saves area";
  o.threads = 1;
  EXPECT_TRUE(samePlacements(shared, packCharts(cs, o)));
}

TEST(Pack, DeterministicAcrossRunsAndThreadCounts) {
  auto cs = randomCharts(7, 400, true);
  const auto hm = handMade();
  cs.insert(cs.end(), hm.begin(), hm.end());
  PackOptions o;
  o.maxPageSize = 256;
  o.threads = 1;
  const PackResult a = packCharts(cs, o);
  const PackResult b = packCharts(cs, o);
  o.threads = 2;
  const PackResult c = packCharts(cs, o);
  o.threads = 4;
  const PackResult d = packCharts(cs, o);
  ASSERT_EQ(a.error, "");
  EXPECT_TRUE(samePlacements(a, b)) << "same input, same output";
  EXPECT_TRUE(samePlacements(a, c)) << "1 and 2 threads agree";
  EXPECT_TRUE(samePlacements(a, d)) << "1 and 4 threads agree";
  expectValid(cs, o, c);
}

TEST(Pack, ChartLargerThanAPageIsScaledDownAndReported) {
  std::vector<Chart> cs{rect(0, 0, 300, 100), rect(0, 0, 10, 10)};
  PackOptions o;
  o.maxPageSize = 128;
  o.gutter = 2;
  const PackResult r = packCharts(cs, o);
  ASSERT_EQ(r.error, "");
  EXPECT_EQ(r.stats.scaledCharts, 1u);
  EXPECT_LT(r.placements[0].scale, 1.0f);
  EXPECT_EQ(r.placements[1].scale, 1.0f);
  const Check c = verify(cs, r, o.gutter);
  EXPECT_EQ(c.claimedTwice, 0u);
  EXPECT_EQ(c.outside, 0u);
  EXPECT_EQ(c.pointsOutside, 0u);
}

TEST(Pack, EmptyInputAndEmptyChartsGiveNoPages) {
  const PackResult r = packCharts({}, PackOptions{});
  EXPECT_EQ(r.error, "");
  EXPECT_TRUE(r.pageSizes.empty());
  const PackResult e = packCharts({Chart{}, rect(0, 0, 4, 4)}, PackOptions{});
  EXPECT_EQ(e.placements.size(), 2u);
  EXPECT_EQ(e.pageSizes.size(), 1u);
}

TEST(Pack, CudaRequestedWithoutGpuIsAnError) {
  if (cudaAvailable()) GTEST_SKIP() << "a GPU is present; see CudaMatchesCpuBitForBit";
  PackOptions o;
  o.useCuda = true;
  const PackResult r = packCharts({rect(0, 0, 4, 4)}, o);
  EXPECT_NE(r.error, "") << "asking for the GPU path where there is none must say so";
}

TEST(Pack, CudaMatchesCpuBitForBit) {
  if (!cudaAvailable()) GTEST_SKIP() << "no CUDA path in this build or no GPU on this machine";
  for (bool polygons : {false, true}) {
    auto cs = randomCharts(11, 500, polygons);
    const auto hm = handMade();
    cs.insert(cs.end(), hm.begin(), hm.end());
    PackOptions o;
    o.maxPageSize = 512;
    const PackResult cpu = packCharts(cs, o);
    o.useCuda = true;
    const PackResult gpu = packCharts(cs, o);
    ASSERT_EQ(gpu.error, "");
    EXPECT_TRUE(gpu.stats.usedCuda);
    EXPECT_TRUE(samePlacements(cpu, gpu));
  }
}

TEST(Pack, QueueOfSetsEqualsEachSetPackedAlone) {
  std::vector<std::vector<Chart>> sets;
  for (unsigned s = 0; s < 4; ++s) sets.push_back(randomCharts(40 + s, 60 + 40 * int(s), s % 2 == 1, 24));
  sets.push_back({});
  sets.push_back(handMade());
  PackOptions o;
  o.maxPageSize = 256;
  o.threads = 2;
  const std::vector<PackResult> q = packChartSets(sets, o);
  ASSERT_EQ(q.size(), sets.size());
  for (std::size_t i = 0; i < sets.size(); ++i) {
    o.threads = 1;
    const PackResult alone = packCharts(sets[i], o);
    EXPECT_TRUE(samePlacements(q[i], alone)) << "set " << i;
    expectValid(sets[i], o, q[i]);
  }
}

TEST(Pack, WidthTrialsPackValidlyAndNeverUseMoreArea) {
  const auto cs = randomCharts(77, 300, true, 32);
  PackOptions o;
  const PackResult one = packCharts(cs, o);
  o.widthTrials = 5;
  o.threads = 1;
  const PackResult five = packCharts(cs, o);
  expectValid(cs, o, five);
  EXPECT_LE(five.stats.pageTexels, one.stats.pageTexels) << "the first trial is the single-width packing";
  EXPECT_LE(five.stats.netUtilization, five.stats.netBound + 1e-12);
  o.threads = 3;
  EXPECT_TRUE(samePlacements(five, packCharts(cs, o))) << "trials are deterministic whatever the threads";
  if (cudaAvailable()) {
    o.useCuda = true;
    EXPECT_TRUE(samePlacements(five, packCharts(cs, o))) << "GPU trials equal the CPU's";
  }
}

TEST(Pack, GrownChartsOfTheDefaultBuildPackValidly) {
  // The root node's chart set of the default production5 build (lod.charts: grow;
  // bench/pack/data/p5grow_L0_root.charts, 5,121 charts of median 3 triangles), whole, owned and
  // shared 2-texel gutter: valid (re-rasterized), net within its bound, at the utilization measured
  // when the set was dumped (2026-12-24: owned net 37.62% bound 42.41%, one 924x828 page; figures
  // in bench/pack/RESULTS.md) less a margin.
  std::vector<Chart> cs;
  std::string err;
  ASSERT_TRUE(citylod::pack::bench::readAllCharts(CITYLOD_SOURCE_DIR "/bench/pack/data/p5grow_L0_root.charts", cs, err)) << err;
  ASSERT_EQ(cs.size(), 5121u);
  for (bool shared : {false, true}) {
    SCOPED_TRACE(shared ? "shared gutter" : "owned gutter");
    PackOptions o;
    o.sharedGutter = shared;
    const PackResult r = packCharts(cs, o);
    ASSERT_EQ(r.error, "");
    ASSERT_EQ(r.pageSizes.size(), 1u);
    // As expectValid, but the checker's raster of the float page points (mapPoint) may differ from
    // the packer's (chart frame, double) by a texel a vertex grazes: on this set 1 of 287,823 with
    // the shared gutter. Such a texel lies in the chart's own gutter (nothing claimed twice).
    const Check c = verify(cs, r, o.gutter, shared);
    EXPECT_EQ(c.claimedTwice, 0u);
    EXPECT_EQ(c.outside, 0u);
    EXPECT_EQ(c.pointsOutside, 0u);
    EXPECT_LE(std::abs(double(c.chartTexels) - double(r.stats.chartTexels)), 1e-4 * double(r.stats.chartTexels));
    EXPECT_LE(r.stats.netUtilization, r.stats.netBound);
    EXPECT_GT(r.stats.netUtilization, shared ? 0.40 : 0.35);
    std::printf("[pack] grown root set, %s gutter: net %.2f%% bound %.2f%% gross %.2f%% page %dx%d\n",
                shared ? "shared" : "owned", 100 * r.stats.netUtilization, 100 * r.stats.netBound,
                100 * r.stats.grossUtilization, r.pageSizes[0][0], r.pageSizes[0][1]);
  }
}
