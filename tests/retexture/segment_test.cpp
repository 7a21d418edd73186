// Charts grown on the simplified mesh (stages/retexture/segment.h, issue 20): deterministic,
// every face in exactly one chart, charts are edge-connected discs, a box building splits into
// one chart per wall (or fewer), a plane stays one chart, a noisy plane (per-vertex jitter that
// folds a third of its edges by more than 45 degrees) stays a few charts; and through
// retexture() (lod.charts: grow): no flipped triangle, the stretch bound held, every face in
// one disc chart, the same atlas twice (on all threads and on one).
#include "stages/retexture/segment.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <tbb/global_control.h>

#include "stages/retexture/lscm.h"
#include "stages/retexture/retexture.h"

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
  std::uint32_t n2 = 0;
  EXPECT_EQ(retex::growCharts(m, t.weld, t.adj, {}, n2), chartOf);
  EXPECT_EQ(n2, n);
}

TEST(Segment, ABoxBuildingWithARawConeHasSeamsOnItsCreases) {
  const Mesh m = box(20, 12, 30);
  const Topology t = topology(m);
  retex::SegmentOptions o;
  o.rawConeDegrees = 80;  // a face's own normal within 80 degrees of its chart's
  std::uint32_t n = 0;
  const auto chartOf = retex::growCharts(m, t.weld, t.adj, o, n);
  EXPECT_LE(n, 5u) << "four walls and a roof";
  expectPartitionOfDiscs(m, t, chartOf, n);
  // No chart crosses a crease of 90 degrees: each chart's faces share one normal.
  for (std::uint32_t c = 0; c < n; ++c) {
    std::set<int> sides;
    for (std::size_t f = 0; f < m.triangleCount(); ++f)
      if (chartOf[f] == c) sides.insert(int(f / (2 * 36)));
    EXPECT_EQ(sides.size(), 1u) << "chart " << c << " spans " << sides.size() << " sides of the box";
  }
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

namespace {

// A 24 x 24 quad grid of 1 m quads on z = 0 with every vertex moved up or down by up to
// `jitter` metres (a fixed hash of its grid position: the same mesh on every platform).
Mesh noisyPlane(double jitter, int n = 24) {
  Mesh m;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      std::uint32_t h = std::uint32_t(i) * 73856093u ^ std::uint32_t(j) * 19349663u;
      h ^= h >> 13;
      h *= 0x5bd1e995u;
      h ^= h >> 15;
      const double r = double(h % 10007u) / 10006.0 * 2 - 1;  // -1 .. 1
      m.positions.insert(m.positions.end(), {double(i), double(j), jitter * r});
    }
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const auto a = std::uint32_t(j * (n + 1) + i), b = a + 1, c = a + std::uint32_t(n + 1), d = c + 1;
      m.indices.insert(m.indices.end(), {a, b, d, a, d, c});
    }
  m.faceTexture.assign(m.triangleCount(), kNoTexture);
  return m;
}

// Fraction of interior edges whose two faces' normals differ by more than `degrees`.
double foldedFraction(const Mesh& m, const Topology& t, double degrees) {
  auto normal = [&](std::size_t f) {
    std::array<double, 3> p[3];
    for (int k = 0; k < 3; ++k)
      for (int d = 0; d < 3; ++d) p[k][std::size_t(d)] = m.positions[3 * m.indices[3 * f + std::size_t(k)] + std::size_t(d)];
    const double u[3] = {p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]};
    const double v[3] = {p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]};
    std::array<double, 3> n{u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
    const double l = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    for (auto& x : n) x /= l;
    return n;
  };
  std::size_t edges = 0, folded = 0;
  for (std::size_t f = 0; f < m.triangleCount(); ++f)
    for (int c = 0; c < 3; ++c) {
      const std::uint32_t g = t.adj[3 * f + std::size_t(c)];
      if (g == kNoTexture || g < f) continue;
      const auto a = normal(f), b = normal(g);
      ++edges;
      if (a[0] * b[0] + a[1] * b[1] + a[2] * b[2] < std::cos(degrees * M_PI / 180)) ++folded;
    }
  return double(folded) / double(edges);
}

}  // namespace

TEST(Segment, ANoisyPlaneIsFewCharts) {
  const Mesh m = noisyPlane(0.7);
  const Topology t = topology(m);
  const double folded = foldedFraction(m, t, 45);
  ASSERT_GT(folded, 0.25) << "the jitter must fold the plane as photogrammetry does";
  std::uint32_t n = 0;
  const auto chartOf = retex::growCharts(m, t.weld, t.adj, {}, n);
  expectPartitionOfDiscs(m, t, chartOf, n);
  EXPECT_LE(n, 24u) << m.triangleCount() << " faces, " << folded * 100 << "% of the edges folded > 45 degrees";
  // The same options on the faces' own normals (no smoothing, no curvature budget: a normal
  // cone on single faces, the first slice of issue 20) fall apart into many more.
  retex::SegmentOptions raw;
  raw.smoothRings = 0;
  raw.coneDegrees = 40;
  raw.maxConeDegrees = raw.maxCurvatureDegrees = 1e9;
  raw.mergeBelowFaces = 0;
  std::uint32_t nRaw = 0;
  retex::growCharts(m, t.weld, t.adj, raw, nRaw);
  EXPECT_GT(nRaw, 4 * n);
  std::uint32_t n2 = 0;
  EXPECT_EQ(retex::growCharts(m, t.weld, t.adj, {}, n2), chartOf);
}

namespace {

// The mesh with planar UVs (x, y over its extent) on one grey-gradient PNG page.
Mesh textured(Mesh m) {
  double lo[2] = {1e300, 1e300}, hi[2] = {-1e300, -1e300};
  for (std::size_t v = 0; v < m.vertexCount(); ++v)
    for (int k = 0; k < 2; ++k) {
      lo[k] = std::min(lo[k], m.positions[3 * v + std::size_t(k)]);
      hi[k] = std::max(hi[k], m.positions[3 * v + std::size_t(k)]);
    }
  m.uvs.clear();
  for (std::size_t v = 0; v < m.vertexCount(); ++v)
    for (int k = 0; k < 2; ++k)
      m.uvs.push_back(float(0.02 + 0.96 * (m.positions[3 * v + std::size_t(k)] - lo[k]) / (hi[k] - lo[k])));
  const int side = 256;
  cv::Mat img(side, side, CV_8UC3);
  for (int y = 0; y < side; ++y)
    for (int x = 0; x < side; ++x) img.at<cv::Vec3b>(y, x) = cv::Vec3b(uchar(x), uchar(y), uchar((x * y) % 251));
  std::vector<unsigned char> buf;
  cv::imencode(".png", img, buf);
  Texture tex;
  tex.format = ImageFormat::Png;
  tex.width = tex.height = side;
  tex.channels = 3;
  tex.bytes.assign(buf.begin(), buf.end());
  m.textures = {std::move(tex)};
  m.faceTexture.assign(m.triangleCount(), 0);
  return m;
}

// Per output chart (faceChart): no flipped triangle (one sign of UV area in the chart), stretch
// within `bound` after the chart's own area normalization, a disc over the chart's own output
// vertices (a chart cut inside by a hinge merge has two copies of a position along its seam);
// every face in exactly one chart.
void expectCleanCharts(const Mesh& out, double bound) {
  ASSERT_EQ(out.faceChart.size(), out.triangleCount());
  std::map<std::uint32_t, std::vector<std::uint32_t>> charts;
  for (std::size_t f = 0; f < out.triangleCount(); ++f) charts[out.faceChart[f]].push_back(std::uint32_t(f));
  std::size_t faces = 0;
  for (const auto& [id, fs] : charts) {
    faces += fs.size();
    const std::uint32_t page = out.faceTexture[fs[0]];
    const double W = out.textures[page].width, H = out.textures[page].height;
    std::vector<std::array<double, 3>> P;
    std::vector<std::array<std::uint32_t, 3>> tris;
    std::vector<std::array<double, 2>> uv;
    std::map<std::uint32_t, std::uint32_t> local;  // output vertex -> chart-local
    double signedArea = 0;
    for (std::uint32_t f : fs) {
      std::array<std::uint32_t, 3> tri{};
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t v = out.indices[3 * std::size_t(f) + std::size_t(k)];
        const std::array<double, 3> p{out.positions[3 * v], out.positions[3 * v + 1], out.positions[3 * v + 2]};
        auto [it, inserted] = local.emplace(v, std::uint32_t(P.size()));
        if (inserted) {
          P.push_back(p);
          uv.push_back({double(out.uvs[2 * v]) * W, double(out.uvs[2 * v + 1]) * H});
        }
        tri[std::size_t(k)] = it->second;
      }
      tris.push_back(tri);
      const auto &a = uv[tri[0]], &b = uv[tri[1]], &c = uv[tri[2]];
      signedArea += (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
    }
    if (signedArea < 0)
      for (auto& p : uv) p[1] = -p[1];  // glTF's v runs down: the whole chart mirrored
    // Area-normalize as the parameterization does (UV area = surface area).
    double a3 = 0, au = 0;
    for (const auto& t : tris) {
      const double e1[3] = {P[t[1]][0] - P[t[0]][0], P[t[1]][1] - P[t[0]][1], P[t[1]][2] - P[t[0]][2]};
      const double e2[3] = {P[t[2]][0] - P[t[0]][0], P[t[2]][1] - P[t[0]][1], P[t[2]][2] - P[t[0]][2]};
      const double n[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]};
      a3 += 0.5 * std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
      au += 0.5 * std::abs((uv[t[1]][0] - uv[t[0]][0]) * (uv[t[2]][1] - uv[t[0]][1]) -
                           (uv[t[2]][0] - uv[t[0]][0]) * (uv[t[1]][1] - uv[t[0]][1]));
    }
    ASSERT_GT(au, 0);
    const double s = std::sqrt(a3 / au);
    for (auto& p : uv) p = {p[0] * s, p[1] * s};
    const auto q = retex::paramQuality(P, tris, uv);
    EXPECT_EQ(q.flipped, 0u) << "chart " << id << " (" << fs.size() << " faces)";
    EXPECT_LE(q.maxStretch, bound * 1.01) << "chart " << id << " (" << fs.size() << " faces)";
    // A disc: V - E + F = 1 over the chart's own vertices.
    std::set<std::pair<std::uint32_t, std::uint32_t>> edges;
    for (const auto& t : tris)
      for (int k = 0; k < 3; ++k)
        edges.insert({std::min(t[std::size_t(k)], t[std::size_t((k + 1) % 3)]), std::max(t[std::size_t(k)], t[std::size_t((k + 1) % 3)])});
    EXPECT_EQ(long(P.size()) - long(edges.size()) + long(tris.size()), 1) << "chart " << id << " is not a disc";
  }
  EXPECT_EQ(faces, out.triangleCount());
}

}  // namespace

TEST(Segment, GrownChartsThroughRetextureAreCleanDiscsAndDeterministic) {
  for (const Mesh& shape : {noisyPlane(0.7), box(20, 12, 30)}) {
    const Mesh finer = textured(shape);
    Mesh simplified = shape;  // retexture() ignores its UVs
    RetextureOptions o;
    o.charts = "grow";
    o.texelsPerMetre = 8;
    const RetextureResult r = retexture(simplified, finer, o);
    ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
    expectCleanCharts(r.mesh, o.maxChartDistortion);
    EXPECT_LE(r.stats.charts, shape.triangleCount() / 25) << "charts of 25 faces or more on average";
    RetextureResult again;
    {
      tbb::global_control one(tbb::global_control::max_allowed_parallelism, 1);  // and on one thread
      again = retexture(simplified, finer, o);
    }
    EXPECT_EQ(again.mesh.uvs, r.mesh.uvs);
    EXPECT_EQ(again.mesh.faceChart, r.mesh.faceChart);
  }
}

namespace {

// A Gaussian bump (height `h` m, width 2 m) over a 10 x 10 m grid of n x n quads: a bumpy disc
// whose conformal map's scale varies several-fold between its top and its foot.
void gaussianBump(double h, int n, std::vector<std::array<double, 3>>& P,
                  std::vector<std::array<std::uint32_t, 3>>& T) {
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      const double x = -5 + 10.0 * i / n, y = -5 + 10.0 * j / n;
      P.push_back({x, y, h * std::exp(-(x * x + y * y) / 4)});
    }
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const auto a = std::uint32_t(j * (n + 1) + i), b = a + 1, c = a + std::uint32_t(n + 1), d = c + 1;
      T.push_back({a, b, d});
      T.push_back({a, d, c});
    }
}

}  // namespace

// lscm.h arap: from LSCM's start on a bump (LSCM's worst stretch 4.2) one ARAP pass comes close
// to the bound 2 (2.02), the reweighted passes get under it (1.78), no flip, area normalized; a
// developable fold (two planes at 90 degrees) comes out isometric; the same map twice.
TEST(Segment, ArapBringsABumpUnderTheStretchBoundLscmMisses) {
  std::vector<std::array<double, 3>> P;
  std::vector<std::array<std::uint32_t, 3>> T;
  gaussianBump(4, 16, P, T);
  std::vector<std::array<double, 2>> conformal;
  ASSERT_TRUE(retex::lscm(P, T, conformal));
  const auto ql = retex::paramQuality(P, T, conformal);
  EXPECT_GT(ql.maxStretch, 2.0) << "the cap must be beyond LSCM's bound for the test to mean anything";
  std::vector<std::array<double, 2>> onePass = conformal;
  ASSERT_TRUE(retex::arap(P, T, onePass, 10));
  const auto q1 = retex::paramQuality(P, T, onePass);
  EXPECT_LT(q1.maxStretch, ql.maxStretch);
  std::vector<std::array<double, 2>> uv = conformal;
  ASSERT_TRUE(retex::arap(P, T, uv, 10, 2.0, 8));
  const auto qa = retex::paramQuality(P, T, uv);
  EXPECT_LE(qa.maxStretch, q1.maxStretch);
  EXPECT_EQ(qa.flipped, 0u);
  EXPECT_LE(qa.maxStretch, 2.0) << "LSCM's " << ql.maxStretch << ", one pass " << q1.maxStretch;
  double a3 = 0, au = 0;
  for (const auto& t : T) {
    const auto &p = P[t[0]], &q = P[t[1]], &r = P[t[2]];
    const double u[3] = {q[0] - p[0], q[1] - p[1], q[2] - p[2]}, v[3] = {r[0] - p[0], r[1] - p[1], r[2] - p[2]};
    a3 += 0.5 * std::sqrt(std::pow(u[1] * v[2] - u[2] * v[1], 2) + std::pow(u[2] * v[0] - u[0] * v[2], 2) +
                          std::pow(u[0] * v[1] - u[1] * v[0], 2));
    au += 0.5 * ((uv[t[1]][0] - uv[t[0]][0]) * (uv[t[2]][1] - uv[t[0]][1]) -
                 (uv[t[2]][0] - uv[t[0]][0]) * (uv[t[1]][1] - uv[t[0]][1]));
  }
  EXPECT_NEAR(au / a3, 1.0, 1e-9) << "UV area = surface area";
  std::vector<std::array<double, 2>> again = conformal;
  ASSERT_TRUE(retex::arap(P, T, again, 10, 2.0, 8));
  EXPECT_EQ(again, uv);

  // A fold: a 4 x 4 grid on z = 0 and one on x = 0 sharing the edge x = 0.
  std::vector<std::array<double, 3>> F;
  std::vector<std::array<std::uint32_t, 3>> FT;
  const int n = 4;
  for (int j = 0; j <= n; ++j)
    for (int i = -n; i <= n; ++i) F.push_back({i < 0 ? 0.0 : double(i), double(j), i < 0 ? double(-i) : 0.0});
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < 2 * n; ++i) {
      const auto a = std::uint32_t(j * (2 * n + 1) + i), b = a + 1, c = a + std::uint32_t(2 * n + 1), d = c + 1;
      FT.push_back({a, b, d});
      FT.push_back({a, d, c});
    }
  std::vector<std::array<double, 2>> fuv;
  ASSERT_TRUE(retex::lscm(F, FT, fuv));
  ASSERT_TRUE(retex::arap(F, FT, fuv, 10, 2.0, 8));
  const auto qf = retex::paramQuality(F, FT, fuv);
  EXPECT_EQ(qf.flipped, 0u);
  EXPECT_LE(qf.maxStretch, 1.001);
}

// The verified merge of any chart size (segment.verifiedMergeBelowFaces, default all) with the
// ARAP retry: on the noisy plane and on the box building through retexture(), no more charts
// than with the old settings (charts under 16 faces, three rounds, LSCM only), the box one chart
// per wall or fewer, every chart clean (no flip, stretch bound, a disc), deterministic.
TEST(Segment, VerifiedMergesOfAnySizeGiveFewerCleanCharts) {
  for (const Mesh& shape : {noisyPlane(1.0), box(20, 12, 30)}) {
    const Mesh finer = textured(shape);
    Mesh simplified = shape;
    RetextureOptions o;
    o.charts = "grow";
    o.texelsPerMetre = 8;
    RetextureOptions old = o;
    old.segment.verifiedMergeBelowFaces = 16;
    old.segment.verifiedMergeRounds = 3;
    old.segment.arapIterations = 0;
    const RetextureResult r = retexture(simplified, finer, o);
    const RetextureResult r0 = retexture(simplified, finer, old);
    ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
    ASSERT_FALSE(r0.diagnostics.hasErrors()) << r0.diagnostics.summary();
    expectCleanCharts(r.mesh, o.maxChartDistortion);
    EXPECT_LE(r.stats.charts, r0.stats.charts);
    EXPECT_GE(double(shape.triangleCount()) / double(r.stats.charts), 30.0)
        << r.stats.charts << " charts (old settings: " << r0.stats.charts << ")";
    if (shape.triangleCount() == box(20, 12, 30).triangleCount()) {
      EXPECT_LE(r.stats.charts, 5u) << "four walls and a roof";
    }
    const RetextureResult again = retexture(simplified, finer, o);
    EXPECT_EQ(again.mesh.uvs, r.mesh.uvs);
    EXPECT_EQ(again.mesh.faceChart, r.mesh.faceChart);
    std::printf("%zu faces: %llu charts (old settings %llu)\n", shape.triangleCount(),
                static_cast<unsigned long long>(r.stats.charts), static_cast<unsigned long long>(r0.stats.charts));
  }
}

// A double layer (a triangle and its coincident twin of opposite winding: a closed two-face
// surface, so no chart over welded vertices holds both) joins a chart by a hinge merge across
// one edge (a seam inside the chart) and only so; a fin folded back over the plane (joined along
// one edge) joins a chart either way (its union maps whole: LSCM unfolds it); the charts stay clean.
TEST(Segment, HingeMergesJoinDoubleLayersAndFoldedFins) {  // segment.hingeMerges (lod.chart_hinges)
  Mesh shape;
  addGrid(shape, {0, 0, 0}, {10, 0, 0}, {0, 10, 0}, 8);
  const std::uint32_t twin = std::uint32_t(shape.triangleCount());
  const std::uint32_t* t = &shape.indices[3 * 119];  // on the grid's far side (y = 10)
  const std::array<std::uint32_t, 3> tw{t[0], t[2], t[1]};
  shape.indices.insert(shape.indices.end(), tw.begin(), tw.end());
  // The fin: on the border edge (0,0)-(1.25,0), folded back over the plane (170 degrees).
  const std::uint32_t fin = std::uint32_t(shape.triangleCount());
  const auto apex = std::uint32_t(shape.vertexCount());
  const double a = 170.0 * M_PI / 180.0;
  shape.positions.insert(shape.positions.end(), {0.625, -std::cos(a) * 1.0, std::sin(a) * 1.0});
  shape.indices.insert(shape.indices.end(), {1u, 0u, apex});
  shape.faceTexture.assign(shape.triangleCount(), kNoTexture);
  const Mesh finer = textured(shape);
  Mesh simplified = shape;
  RetextureOptions o;
  o.charts = "grow";
  o.texelsPerMetre = 16;
  o.segment.hingeMerges = true;
  const RetextureResult r = retexture(simplified, finer, o);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  expectCleanCharts(r.mesh, o.maxChartDistortion);
  std::map<std::uint32_t, int> size;
  for (std::uint32_t c : r.mesh.faceChart) ++size[c];
  EXPECT_GT(size[r.mesh.faceChart[twin]], 1) << "the double layer's twin is a chart of its own";
  EXPECT_GT(size[r.mesh.faceChart[fin]], 1) << "the folded fin is a chart of its own";
  // Without hinges the twin cannot join any chart (no union with it is a disc).
  RetextureOptions off = o;
  off.segment.hingeMerges = false;
  const RetextureResult r0 = retexture(simplified, finer, off);
  expectCleanCharts(r0.mesh, o.maxChartDistortion);
  EXPECT_EQ(std::count(r0.mesh.faceChart.begin(), r0.mesh.faceChart.end(), r0.mesh.faceChart[twin]), 1);
  EXPECT_GT(std::count(r0.mesh.faceChart.begin(), r0.mesh.faceChart.end(), r0.mesh.faceChart[fin]), 1);
  const RetextureResult again = retexture(simplified, finer, o);
  EXPECT_EQ(again.mesh.uvs, r.mesh.uvs);
  EXPECT_EQ(again.mesh.faceChart, r.mesh.faceChart);
}
