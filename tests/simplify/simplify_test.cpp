// Tests of stages/simplify: exact tests on small hand-built meshes.
#include "stages/simplify/simplify.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <functional>
#include <map>
#include <set>
#include <tuple>

namespace citylod {
namespace {

using HeightFn = std::function<double(double, double)>;

double flat(double, double) { return 0.0; }
double bumpy(double x, double y) { return 0.35 * std::sin(1.3 * x) * std::cos(0.9 * y) + 0.08 * std::sin(3.7 * x + 2.1 * y); }

// Regular grid of nx*ny unit cells over [x0, x0+nx] x [0, ny], two CCW triangles per cell:
//
//   (i,j+1) +----+ (i+1,j+1)
//           | \  |
//           |  \ |
//     (i,j) +----+ (i+1,j)
//
// UV = (uOffset + x * uScale, y * uScale); every triangle gets faceTexture 0 and faceChart `chart`.
Mesh makeGrid(int nx, int ny, const HeightFn& z, double x0 = 0, float uOffset = 0, float uScale = 0.01f,
              std::uint32_t chart = 0) {
  Mesh m;
  for (int j = 0; j <= ny; ++j)
    for (int i = 0; i <= nx; ++i) {
      const double x = x0 + i, y = j;
      m.positions.insert(m.positions.end(), {x, y, z(x, y)});
      m.uvs.insert(m.uvs.end(), {uOffset + float(x) * uScale, float(y) * uScale});
    }
  auto id = [nx](int i, int j) { return std::uint32_t(j * (nx + 1) + i); };
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      m.indices.insert(m.indices.end(), {id(i, j), id(i + 1, j), id(i, j + 1)});
      m.indices.insert(m.indices.end(), {id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)});
      m.faceTexture.insert(m.faceTexture.end(), {0, 0});
      m.faceChart.insert(m.faceChart.end(), {chart, chart});
    }
  return m;
}

// Drops the triangles of cells [h0, h1) x [h0, h1): a square hole inside the grid.
void punchHole(Mesh& m, int nx, int h0, int h1) {
  Mesh out = m;
  out.indices.clear();
  out.faceTexture.clear();
  out.faceChart.clear();
  for (std::size_t t = 0; t < m.triangleCount(); ++t) {
    const int cell = int(t / 2), i = cell % nx, j = cell / nx;
    if (i >= h0 && i < h1 && j >= h0 && j < h1) continue;
    out.indices.insert(out.indices.end(), m.indices.begin() + long(3 * t), m.indices.begin() + long(3 * t + 3));
    out.faceTexture.push_back(m.faceTexture[t]);
    out.faceChart.push_back(m.faceChart[t]);
  }
  m = std::move(out);
}

const double* P(const Mesh& m, std::uint32_t v) { return &m.positions[3 * std::size_t(v)]; }

std::array<double, 3> normalOf(const Mesh& m, std::size_t t) {
  const double *a = P(m, m.indices[3 * t]), *b = P(m, m.indices[3 * t + 1]), *c = P(m, m.indices[3 * t + 2]);
  const double e1[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, e2[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
  return {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]};
}

// Closest distance from p to triangle abc (Ericson, Real-Time Collision Detection 5.1.5).
double pointTriangleDistance(const double* p, const double* a, const double* b, const double* c) {
  auto sub = [](const double* u, const double* v) { return std::array<double, 3>{u[0] - v[0], u[1] - v[1], u[2] - v[2]}; };
  auto dot = [](const std::array<double, 3>& u, const std::array<double, 3>& v) { return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]; };
  const auto ab = sub(b, a), ac = sub(c, a), ap = sub(p, a);
  std::array<double, 3> q;
  auto at = [&](double v, double w) {
    return std::array<double, 3>{a[0] + ab[0] * v + ac[0] * w, a[1] + ab[1] * v + ac[1] * w, a[2] + ab[2] * v + ac[2] * w};
  };
  const double d1 = dot(ab, ap), d2 = dot(ac, ap);
  const auto bp = sub(p, b);
  const double d3 = dot(ab, bp), d4 = dot(ac, bp);
  const auto cp = sub(p, c);
  const double d5 = dot(ab, cp), d6 = dot(ac, cp);
  const double vc = d1 * d4 - d3 * d2, vb = d5 * d2 - d1 * d6, va = d3 * d6 - d5 * d4;
  if (d1 <= 0 && d2 <= 0) q = at(0, 0);
  else if (d3 >= 0 && d4 <= d3) q = at(1, 0);
  else if (vc <= 0 && d1 >= 0 && d3 <= 0) q = at(d1 / (d1 - d3), 0);
  else if (d6 >= 0 && d5 <= d6) q = at(0, 1);
  else if (vb <= 0 && d2 >= 0 && d6 <= 0) q = at(0, d2 / (d2 - d6));
  else if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    q = at(1 - w, w);
  } else {
    const double den = 1 / (va + vb + vc);
    q = at(vb * den, vc * den);
  }
  const double d[3] = {p[0] - q[0], p[1] - q[1], p[2] - q[2]};
  return std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
}

// Largest distance of the input's vertices and triangle centroids to the output surface.
double sampledDistance(const Mesh& in, const Mesh& out) {
  double worst = 0;
  auto probe = [&](const double* p) {
    double best = HUGE_VAL;
    for (std::size_t t = 0; t < out.triangleCount(); ++t)
      best = std::min(best, pointTriangleDistance(p, P(out, out.indices[3 * t]), P(out, out.indices[3 * t + 1]),
                                                  P(out, out.indices[3 * t + 2])));
    worst = std::max(worst, best);
  };
  for (std::size_t v = 0; v < in.vertexCount(); ++v) probe(P(in, std::uint32_t(v)));
  for (std::size_t t = 0; t < in.triangleCount(); ++t) {
    double c[3];
    for (int k = 0; k < 3; ++k)
      c[k] = (P(in, in.indices[3 * t])[k] + P(in, in.indices[3 * t + 1])[k] + P(in, in.indices[3 * t + 2])[k]) / 3;
    probe(c);
  }
  return worst;
}

using PosKey = std::tuple<double, double, double>;
PosKey key(const Mesh& m, std::uint32_t v) { return {P(m, v)[0], P(m, v)[1], P(m, v)[2]}; }

// Positions on edges used by one triangle (by position).
std::set<PosKey> openBorderPositions(const Mesh& m) {
  std::map<std::pair<PosKey, PosKey>, int> uses;
  for (std::size_t t = 0; t < m.triangleCount(); ++t)
    for (int k = 0; k < 3; ++k) {
      PosKey a = key(m, m.indices[3 * t + k]), b = key(m, m.indices[3 * t + (k + 1) % 3]);
      if (b < a) std::swap(a, b);
      ++uses[{a, b}];
    }
  std::set<PosKey> out;
  for (const auto& [e, n] : uses)
    if (n == 1) {
      out.insert(e.first);
      out.insert(e.second);
    }
  return out;
}

std::string checkValid(const Mesh& m) {
  if (m.indices.size() % 3) return "indices not a multiple of 3";
  if (m.uvs.size() != 2 * m.vertexCount()) return "uv count";
  if (m.faceTexture.size() != m.triangleCount() || m.faceChart.size() != m.triangleCount()) return "face arrays";
  std::vector<char> used(m.vertexCount(), 0);
  for (auto v : m.indices) {
    if (v >= m.vertexCount()) return "index out of range";
    used[v] = 1;
  }
  if (std::find(used.begin(), used.end(), 0) != used.end()) return "unused vertex";
  for (std::size_t t = 0; t < m.triangleCount(); ++t) {
    const auto a = key(m, m.indices[3 * t]), b = key(m, m.indices[3 * t + 1]), c = key(m, m.indices[3 * t + 2]);
    if (a == b || b == c || a == c) return "degenerate triangle";
  }
  return {};
}

TEST(Simplify, FlatGridCollapsesToFewTrianglesWithNearZeroError) {
  Mesh m = makeGrid(10, 10, flat);
  SimplifyOptions o;
  o.targetRatio = 0.0;
  o.maxError = 1e-6;
  const SimplifyResult r = simplifyMesh(m, o);
  EXPECT_EQ(r.inputTriangles, 200u);
  EXPECT_EQ(checkValid(m), "");
  EXPECT_LE(r.outputTriangles, 8u) << "a flat square needs 2 triangles";
  EXPECT_EQ(r.outputTriangles, m.triangleCount());
  EXPECT_LT(r.maxError, 1e-9) << "every collapse on a flat straight-bordered grid is exact";
  // The four corners cannot move without changing the outline: they must survive.
  const auto border = openBorderPositions(m);
  for (PosKey c : {PosKey{0, 0, 0}, PosKey{10, 0, 0}, PosKey{0, 10, 0}, PosKey{10, 10, 0}})
    EXPECT_TRUE(border.count(c)) << "corner " << std::get<0>(c) << "," << std::get<1>(c) << " lost";
}

TEST(Simplify, LockedFootprintBorderKeepsPositionsBitForBit) {
  Mesh m = makeGrid(16, 16, bumpy);
  const Mesh in = m;
  SimplifyOptions o;
  o.targetRatio = 0.05;
  o.locked = lockFootprintBorder(m, 0, 0, 16, 16, 1e-9);
  const auto lockedCount = std::count(o.locked.begin(), o.locked.end(), 1);
  EXPECT_EQ(lockedCount, 64) << "the 4*16 vertices of the grid outline";
  const SimplifyResult r = simplifyMesh(m, o);
  EXPECT_EQ(checkValid(m), "");
  EXPECT_LT(r.outputTriangles, in.triangleCount() / 2);
  std::set<std::array<std::uint64_t, 3>> outBits;
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    std::array<std::uint64_t, 3> b;
    std::memcpy(b.data(), P(m, std::uint32_t(v)), 24);
    outBits.insert(b);
  }
  for (std::size_t v = 0; v < in.vertexCount(); ++v) {
    if (!o.locked[v]) continue;
    std::array<std::uint64_t, 3> b;
    std::memcpy(b.data(), P(in, std::uint32_t(v)), 24);
    EXPECT_TRUE(outBits.count(b)) << "locked vertex " << v << " moved or vanished";
  }
  // No crack: the outline of the output is exactly the locked vertices.
  EXPECT_EQ(openBorderPositions(m), openBorderPositions(in));
}

TEST(Simplify, HoleBorderMovesWhileFootprintBorderIsLocked) {
  // 16x16 flat grid with an 8x8-cell hole in the middle:
  //   +----------------+
  //   |    +------+    |
  //   |    | hole |    |
  //   |    +------+    |
  //   +----------------+
  Mesh m = makeGrid(16, 16, flat);
  punchHole(m, 16, 4, 12);
  const Mesh in = m;
  SimplifyOptions o;
  o.targetRatio = 0.0;
  o.maxError = 1e-6;
  o.locked = lockFootprintBorder(m, 0, 0, 16, 16, 1e-9);
  // Exactly the outer outline is locked; the 32 hole-border vertices are not.
  std::size_t lockedCount = 0;
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    const double x = P(m, std::uint32_t(v))[0], y = P(m, std::uint32_t(v))[1];
    const bool outline = x == 0 || y == 0 || x == 16 || y == 16;
    EXPECT_EQ(o.locked[v] != 0, outline) << "vertex " << v << " at " << x << "," << y;
    lockedCount += o.locked[v];
  }
  EXPECT_EQ(lockedCount, 64u);
  const auto holeBorder = [](const Mesh& mesh) {
    std::size_t n = 0;
    for (const auto& p : openBorderPositions(mesh)) {
      const double x = std::get<0>(p), y = std::get<1>(p);
      n += x > 0 && y > 0 && x < 16 && y < 16;
    }
    return n;
  };
  EXPECT_EQ(holeBorder(in), 32u);
  simplifyMesh(m, o);
  EXPECT_EQ(checkValid(m), "");
  EXPECT_LE(holeBorder(m), 8u) << "straight hole sides simplify down to (about) their corners";
  EXPECT_GE(holeBorder(m), 4u) << "the hole keeps its corners: it did not close or shrink";
  const auto outlineIn = openBorderPositions(in);
  const auto outlineOut = openBorderPositions(m);
  for (const auto& p : outlineIn) {
    const double x = std::get<0>(p), y = std::get<1>(p);
    if (x == 0 || y == 0 || x == 16 || y == 16) {
      EXPECT_TRUE(outlineOut.count(p)) << "outline vertex lost";
    }
  }
}

// Two charts side by side sharing the positions of column x = 8 with different UVs:
//   chart 0: x in [0,8], u = 0.01 x      chart 1: x in [8,16], u = 0.5 + 0.01 x
Mesh makeTwoCharts(const HeightFn& z) {
  Mesh a = makeGrid(8, 12, z, 0, 0.0f, 0.01f, 0);
  Mesh b = makeGrid(8, 12, z, 8, 0.5f, 0.01f, 1);
  a.append(std::move(b));
  return a;
}

TEST(Simplify, SeamVerticesKeepExactUvsAndSeamsAreNeverCrossed) {
  for (const HeightFn& z : {HeightFn(flat), HeightFn(bumpy)}) {
    Mesh m = makeTwoCharts(z);
    EXPECT_EQ(weldExact(m), 0u) << "different UVs: the seam column stays two wedges";
    const Mesh in = m;
    std::set<std::tuple<double, double, double, float, float, std::uint32_t>> inPairs;  // + chart
    std::set<PosKey> seamIn;
    for (std::size_t t = 0; t < in.triangleCount(); ++t)
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t v = in.indices[3 * t + k];
        inPairs.insert({P(in, v)[0], P(in, v)[1], P(in, v)[2], in.uvs[2 * v], in.uvs[2 * v + 1], in.faceChart[t]});
        if (P(in, v)[0] == 8) seamIn.insert(key(in, v));
      }
    SimplifyOptions o;
    o.targetRatio = 0.0;
    o.locked = lockFootprintBorder(m, 0, 0, 16, 12, 1e-9);
    const SimplifyResult r = simplifyMesh(m, o);
    EXPECT_EQ(checkValid(m), "");
    EXPECT_LT(r.outputTriangles, in.triangleCount() / 3);
    std::set<PosKey> seamOut;
    for (std::size_t t = 0; t < m.triangleCount(); ++t) {
      bool left = false, right = false;
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t v = m.indices[3 * t + k];
        const double x = P(m, v)[0];
        EXPECT_TRUE(inPairs.count({x, P(m, v)[1], P(m, v)[2], m.uvs[2 * v], m.uvs[2 * v + 1], m.faceChart[t]}))
            << "triangle " << t << " corner " << k << ": (position, uv, chart) not in the input";
        left |= x < 8;
        right |= x > 8;
        if (x == 8) seamOut.insert(key(m, v));
      }
      EXPECT_FALSE(left && right) << "triangle " << t << " spans the seam";
    }
    EXPECT_LT(seamOut.size(), seamIn.size()) << "the seam simplifies along itself";
    EXPECT_TRUE(seamOut.count({8, 0, z(8, 0)}) && seamOut.count({8, 12, z(8, 12)})) << "seam ends stay";
  }
}

TEST(Simplify, IgnoreSeamsWeldsWedgesOfOnePosition) {
  Mesh kept = makeTwoCharts(bumpy);
  Mesh welded = kept;
  SimplifyOptions o;
  o.targetRatio = 0.1;
  o.locked = lockFootprintBorder(kept, 0, 0, 16, 12, 1e-9);
  const SimplifyResult rk = simplifyMesh(kept, o);
  o.ignoreSeams = true;
  const SimplifyResult rw = simplifyMesh(welded, o);
  EXPECT_EQ(checkValid(welded), "");
  std::set<PosKey> positions;
  for (std::size_t v = 0; v < welded.vertexCount(); ++v) positions.insert(key(welded, std::uint32_t(v)));
  EXPECT_EQ(positions.size(), welded.vertexCount()) << "one vertex per position";
  bool crosses = false;
  for (std::size_t t = 0; t < welded.triangleCount(); ++t) {
    bool left = false, right = false;
    for (int k = 0; k < 3; ++k) {
      const double x = P(welded, welded.indices[3 * t + k])[0];
      left |= x < 8;
      right |= x > 8;
    }
    crosses |= left && right;
  }
  EXPECT_TRUE(crosses) << "with seams ignored, collapses cross the old seam";
  EXPECT_LE(rw.outputTriangles, rk.outputTriangles);
}

TEST(Simplify, NoNormalFlipsOnBumpySurface) {
  // A height field of ridges and hash noise with its outline locked, simplified as far as it
  // goes: every input normal points up, so a normal pointing down is a fold.
  Mesh m = makeGrid(40, 40, [](double x, double y) {
    const std::uint32_t h = std::uint32_t(x * 73856093.0) ^ std::uint32_t(y * 19349663.0);
    return 1.5 * std::sin(0.5 * x) * std::cos(0.4 * y) + 0.45 * double((h * 2654435761u) >> 24) / 255.0;
  });
  for (std::size_t t = 0; t < m.triangleCount(); ++t) ASSERT_GT(normalOf(m, t)[2], 0);
  SimplifyOptions o;
  o.targetRatio = 0.0;
  o.minTriangleQuality = 0;  // the flip check alone must prevent folds
  o.locked = lockFootprintBorder(m, 0, 0, 40, 40, 1e-9);
  const SimplifyResult r = simplifyMesh(m, o);
  EXPECT_EQ(checkValid(m), "");
  EXPECT_LT(r.outputTriangles, 400u);
  std::size_t folded = 0;
  // Walls standing on the locked outline (normal horizontal) are allowed; facing down is not.
  for (std::size_t t = 0; t < m.triangleCount(); ++t) {
    const auto n = normalOf(m, t);
    folded += n[2] < -1e-9 * std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  }
  EXPECT_EQ(folded, 0u) << "triangles folded over";
}

TEST(Simplify, TargetRatioIsRespected) {
  for (double ratio : {0.5, 0.25, 0.1}) {
    Mesh m = makeGrid(40, 40, bumpy);
    SimplifyOptions o;
    o.targetRatio = ratio;
    const SimplifyResult r = simplifyMesh(m, o);
    const double target = ratio * 3200;
    EXPECT_FALSE(r.stalled);
    EXPECT_LE(double(r.outputTriangles), target) << "ratio " << ratio;
    EXPECT_GE(double(r.outputTriangles), target - 0.01 * 3200) << "ratio " << ratio << ": overshoot";
    EXPECT_EQ(checkValid(m), "");
  }
}

TEST(Simplify, MaxErrorStopsEarly) {
  Mesh loose = makeGrid(30, 30, bumpy), tight = loose;
  SimplifyOptions o;
  o.targetRatio = 0.0;
  const SimplifyResult rl = simplifyMesh(loose, o);
  o.maxError = 0.02;
  const SimplifyResult rt = simplifyMesh(tight, o);
  EXPECT_TRUE(rt.reachedMaxError);
  EXPECT_FALSE(rt.stalled);
  EXPECT_LE(rt.maxError, 0.02);
  EXPECT_GT(rl.maxError, 0.02);
  EXPECT_GT(rt.outputTriangles, rl.outputTriangles);
}

TEST(Simplify, Deterministic) {
  Mesh a = makeTwoCharts(bumpy), b = a;
  SimplifyOptions o;
  o.targetRatio = 0.2;
  o.locked = lockFootprintBorder(a, 0, 0, 16, 12, 1e-9);
  simplifyMesh(a, o);
  simplifyMesh(b, o);
  EXPECT_EQ(a.positions, b.positions);
  EXPECT_EQ(a.uvs, b.uvs);
  EXPECT_EQ(a.indices, b.indices);
  EXPECT_EQ(a.faceTexture, b.faceTexture);
  EXPECT_EQ(a.faceChart, b.faceChart);
}

TEST(Simplify, ReportedErrorBoundsSampledDistance) {
  for (double ratio : {0.3, 0.1, 0.03}) {
    Mesh m = makeGrid(24, 24, bumpy);
    const Mesh in = m;
    SimplifyOptions o;
    o.targetRatio = ratio;
    o.locked = lockFootprintBorder(m, 0, 0, 24, 24, 1e-9);
    const SimplifyResult r = simplifyMesh(m, o);
    const double measured = sampledDistance(in, m);
    EXPECT_GT(measured, 1e-3) << "the surface did change";
    EXPECT_GE(r.maxError, measured) << "ratio " << ratio << ": declared error below the measured one";
  }
}

TEST(Simplify, CarriesFaceArraysDropsDegenerateAndUnused) {
  // Two quads with their own texture, an unused vertex (4) and a zero-area triangle (0,1,1'):
  //   3 --- 2   7 --- 6
  //   |  /  |   |  /  |
  //   0 --- 1   5 --- 8      vertex 9 repeats vertex 1's position and UV
  Mesh m;
  m.positions = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 9, 9, 9, 2, 0, 0, 3, 1, 0, 2, 1, 0, 3, 0, 0, 1, 0, 0};
  m.uvs = {0, 0, .1f, 0, .1f, .1f, 0, .1f, 0, 0, .5f, 0, .6f, .1f, .5f, .1f, .6f, 0, .1f, 0};
  m.indices = {0, 1, 2, 0, 2, 3, 5, 8, 6, 5, 6, 7, 0, 1, 9};
  m.faceTexture = {0, 0, 1, 1, 0};
  m.faceChart = {10, 10, 20, 20, 10};
  SimplifyOptions o;
  o.targetRatio = 1.0;
  const SimplifyResult r = simplifyMesh(m, o);
  EXPECT_EQ(r.outputTriangles, 4u);
  EXPECT_EQ(checkValid(m), "");
  EXPECT_EQ(m.vertexCount(), 8u) << "vertices 4 (unused) and 9 (only in the dropped triangle) gone";
  EXPECT_EQ(m.faceTexture, (std::vector<std::uint32_t>{0, 0, 1, 1}));
  EXPECT_EQ(m.faceChart, (std::vector<std::uint32_t>{10, 10, 20, 20}));
  for (std::size_t t = 0; t < 4; ++t)
    for (int k = 0; k < 3; ++k)
      EXPECT_EQ(P(m, m.indices[3 * t + k])[0] >= 2, m.faceTexture[t] == 1) << "triangle " << t << " mixed up";
}

TEST(WeldExact, WeldsEqualWedgesOnly) {
  // Two triangles sharing edge (1,2) through duplicated vertices 3 (= 1) and 4 (= 2 but other UV),
  // and a degenerate triangle (0, 0', 2) with 5 = copy of 0:
  //   2/4 +----+ 6
  //       |  / |
  //     0 +----+ 1/3
  Mesh m;
  m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 0, 0, 0, 1, 0, 0, 0, 0, 1, 1, 0};
  m.uvs = {0, 0, 1, 0, 0, 1, 1, 0, 0.5f, 0.5f, 0, 0, 1, 1};
  m.indices = {0, 1, 2, 3, 6, 4, 0, 5, 2};
  m.faceTexture = {0, 0, 0};
  m.faceChart = {1, 2, 3};
  EXPECT_EQ(weldExact(m), 2u) << "7 vertices: 3 and 5 welded, 4 stays (its UV differs)";
  EXPECT_EQ(m.vertexCount(), 5u);
  EXPECT_EQ(m.indices, (std::vector<std::uint32_t>{0, 1, 2, 1, 3, 4}));
  EXPECT_EQ(m.faceChart, (std::vector<std::uint32_t>{1, 2}));
  // Same position and UV but another texture: kept apart.
  Mesh t;
  t.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
  t.uvs = {0, 0, 1, 0, 0, 1, 1, 0, 1, 1, 0, 1};
  t.indices = {0, 1, 2, 3, 4, 5};
  t.faceTexture = {0, 1};
  EXPECT_EQ(weldExact(t), 0u);
  EXPECT_EQ(t.vertexCount(), 6u);
}

TEST(LockFootprintBorder, LocksOnlyOpenVerticesOnOrOutsideTheSides) {
  // 3x1 strip from x=0 to 3, footprint [0.5, 2.5] x [-1, 2]: the open border runs along y=0
  // and y=1 (on no side of the footprint) and x=0, x=3 (outside it).
  Mesh m = makeGrid(3, 1, flat);
  const auto lock = lockFootprintBorder(m, 0.5, -1, 2.5, 2, 1e-6);
  // vertices: 0..3 at y=0 (x=0..3), 4..7 at y=1.
  EXPECT_EQ(lock, (std::vector<std::uint8_t>{1, 0, 0, 1, 1, 0, 0, 1}));
  const auto lock2 = lockFootprintBorder(m, 0, 0, 3, 1, 1e-6);
  EXPECT_EQ(std::count(lock2.begin(), lock2.end(), 1), 8) << "all on the sides";
  // Interior vertices (no open edge) whose triangles cross the side line do not lock.
  Mesh g = makeGrid(2, 2, flat);
  const auto lock3 = lockFootprintBorder(g, 1, 1, 5, 5, 1e-6);  // centre vertex (1,1) sits on a corner
  EXPECT_EQ(lock3[4], 0);
  EXPECT_EQ(lock3[0], 1) << "outside";
}

TEST(LockFootprintBorder, VertexClosedByATriangleInTheSidePlaneLocks) {
  // A 2x2 grid in its footprint [0, 2] x [0, 2] and two slivers standing in the side plane
  // x = 2 over the grid's side edges at (2, 1): that vertex is on no open edge any more, yet the
  // neighbour across x = 2 may have it on its open border (re-tiled Mars, the stitch's snap).
  Mesh m = makeGrid(2, 2, flat);
  // Vertex ids: (i, j) -> 3 j + i; (2,1) = 5, (2,0) = 2, (2,2) = 8.
  const std::uint32_t top = std::uint32_t(m.vertexCount());  // (2, 1, 0.5): apex in the side plane
  m.positions.insert(m.positions.end(), {2.0, 1.0, 0.5});
  m.uvs.insert(m.uvs.end(), {0.02f, 0.01f});
  // Slivers in the plane x = 2 closing the grid's open edges (2,0)-(2,1) and (2,1)-(2,2):
  m.indices.insert(m.indices.end(), {5, 2, top, 8, 5, top});
  m.faceTexture.insert(m.faceTexture.end(), {0, 0});
  m.faceChart.insert(m.faceChart.end(), {0, 0});
  const auto lock = lockFootprintBorder(m, 0, 0, 2, 2, 1e-6);
  EXPECT_EQ(lock[5], 1) << "(2,1): closed by the slivers, on the side";
  EXPECT_EQ(lock[top], 1) << "open, on the side";
  EXPECT_EQ(lock[4], 0) << "interior";
  // The same vertex with the grid reaching beyond x = 2 is ordinary surface.
  Mesh wide = makeGrid(3, 2, flat);
  const auto lock2 = lockFootprintBorder(wide, 0, 0, 2, 2, 1e-6);
  EXPECT_EQ(lock2[6], 0) << "(2,1) of the wider grid: its triangles cross the side";
}

TEST(Simplify, SmallPiecesAreKeptWhenLocked) {
  // A bumpy 20 x 20 ground and, 3 m above it, a floating fragment of 2 x 2 cells (8 faces, as
  // a reconstruction leaves of a cable or a canopy). Simplified freely, the fragment goes
  // first; with lockSmallComponents it stays exactly as it was.
  Mesh ground = makeGrid(20, 20, bumpy);
  Mesh piece = makeGrid(2, 2, [](double, double) { return 3.0; }, 30);
  const std::vector<double> piecePositions = piece.positions;
  ground.append(std::move(piece));
  std::vector<std::uint8_t> locked;
  EXPECT_EQ(lockSmallComponents(ground, 16, locked), 8u);
  ASSERT_EQ(locked.size(), ground.vertexCount());
  std::size_t lockedVertices = 0;
  for (std::size_t v = 0; v < ground.vertexCount(); ++v) {
    lockedVertices += locked[v];
    EXPECT_EQ(locked[v] != 0, ground.positions[3 * v] >= 30) << "vertex " << v;
  }
  EXPECT_EQ(lockedVertices, 9u);
  EXPECT_EQ(lockSmallComponents(ground, 0, locked), 0u) << "0 = off";

  for (const bool keep : {false, true}) {
    Mesh m = ground;
    SimplifyOptions o;
    o.targetRatio = 0.05;
    if (keep) lockSmallComponents(m, 16, o.locked);
    simplifyMesh(m, o);
    EXPECT_EQ(checkValid(m), "");
    std::size_t pieceFaces = 0;
    for (std::size_t t = 0; t < m.triangleCount(); ++t) pieceFaces += m.positions[3 * m.indices[3 * t]] >= 30;
    if (keep) {
      EXPECT_EQ(pieceFaces, 8u) << "the locked fragment is kept whole";
      std::vector<double> kept;
      for (std::size_t v = 0; v < m.vertexCount(); ++v)
        if (m.positions[3 * v] >= 30) kept.insert(kept.end(), &m.positions[3 * v], &m.positions[3 * v] + 3);
      EXPECT_EQ(kept.size(), piecePositions.size());
    } else {
      EXPECT_LT(pieceFaces, 8u) << "unlocked, the simplifier takes the fragment apart";
    }
  }
}

TEST(LockFootprintBorder, FreeSidesStayUnlocked) {
  // 3x1 strip = footprint [0, 3] x [0, 1]; minX and minY free (no neighbour across): the row
  // y = 0 goes free except (3, 0), which is on maxX; the row y = 1 is on maxY, locked.
  Mesh m = makeGrid(3, 1, flat);
  EXPECT_EQ(lockFootprintBorder(m, 0, 0, 3, 1, 1e-6, 1 | 4), (std::vector<std::uint8_t>{0, 0, 0, 1, 1, 1, 1, 1}));
  EXPECT_EQ(lockFootprintBorder(m, 0, 0, 3, 1, 1e-6, 15), std::vector<std::uint8_t>(8, 0));
  const auto plan = planFootprintBorder(m, 0, 0, 3, 1, 1e-6, 1.0, 15);
  EXPECT_EQ(plan.locked, std::vector<std::uint8_t>(8, 0));
  EXPECT_EQ(plan.remove, std::vector<std::uint8_t>(8, 0)) << "nothing on a side to decimate";
}

/// The open-border positions of `m` on the plane x = `x`.
std::set<PosKey> onSide(const Mesh& m, double x) {
  std::set<PosKey> out;
  for (const auto& p : openBorderPositions(m))
    if (std::get<0>(p) == x) out.insert(p);
  return out;
}

// Two nodes sharing the side x = 16, simplified apart with their side decimated
// (planFootprintBorder + SimplifyOptions::mustRemove): the same vertices on the side, bit for bit,
// although their triangles differ (B's diagonals the other way) and B has a piece of its own on
// the side (facing a hole of A), and far fewer than with the side locked. Every kept vertex is in
// the output, and nothing moved off its input position.
TEST(FootprintBorder, NeighboursKeepTheSameSideVertices) {
  auto wavy = [](double x, double y) { return 0.6 * std::sin(0.7 * y) + 0.25 * std::cos(1.9 * y) + 0.02 * x; };
  Mesh a = makeGrid(16, 24, wavy, 0);
  Mesh b = makeGrid(16, 24, wavy, 16);
  // B's diagonals the other way: each cell (p0 p1 p2) (p1 p3 p2) -> (p0 p1 p3) (p0 p3 p2).
  for (std::size_t t = 0; t < b.triangleCount(); t += 2) {
    const std::uint32_t p0 = b.indices[3 * t], p1 = b.indices[3 * t + 1], p2 = b.indices[3 * t + 2],
                        p3 = b.indices[3 * t + 4];
    const std::uint32_t cell[6] = {p0, p1, p3, p0, p3, p2};
    std::copy(cell, cell + 6, b.indices.begin() + long(3 * t));
  }
  {  // B's own piece on the side, 4 m up (facing a hole of A), in cells of its own
    const std::uint32_t base = std::uint32_t(b.vertexCount());
    for (const auto& q : {std::array<double, 3>{16, 10.3, 4}, {16, 13.5, 4}, {17, 11, 4.5}}) {
      b.positions.insert(b.positions.end(), q.begin(), q.end());
      b.uvs.insert(b.uvs.end(), {0.f, 0.f});
    }
    b.indices.insert(b.indices.end(), {base, base + 2, base + 1});
    b.faceTexture.push_back(0);
    b.faceChart.push_back(0);
  }
  const std::set<PosKey> before = onSide(a, 16);
  ASSERT_EQ(before.size(), 25u);
  auto simplifySide = [](Mesh m, double minX, double maxX, bool decimate) {
    SimplifyOptions o;
    o.targetRatio = 0.05;
    o.ignoreSeams = true;
    const double deviation = 3.0;
    if (decimate) {
      FootprintBorderPlan plan = planFootprintBorder(m, minX, 0, maxX, 24, 1e-6, deviation);
      EXPECT_GT(plan.removePositions, 0u);
      o.locked = plan.locked;
      o.mustRemove = plan.remove;
      const Mesh in = m;
      const SimplifyResult r = simplifyMesh(m, o);
      EXPECT_EQ(r.mustRemoveLeft, 0u);
      EXPECT_EQ(r.mustRemove, plan.removePositions);
      // Every kept (locked) input vertex is still there; every output position is an input one.
      std::set<PosKey> out;
      for (std::uint32_t v = 0; v < m.vertexCount(); ++v) out.insert(key(m, v));
      for (std::uint32_t v = 0; v < in.vertexCount(); ++v)
        if (plan.locked[v]) {
          EXPECT_TRUE(out.count(key(in, v))) << "locked vertex " << v << " vanished";
        }
      std::set<PosKey> all;
      for (std::uint32_t v = 0; v < in.vertexCount(); ++v) all.insert(key(in, v));
      for (const auto& p : out) EXPECT_TRUE(all.count(p));
    } else {
      o.locked = lockFootprintBorder(m, minX, 0, maxX, 24, 1e-6);
      simplifyMesh(m, o);
    }
    EXPECT_EQ(checkValid(m), "");
    return m;
  };
  const Mesh sa = simplifySide(a, 0, 16, true), sb = simplifySide(b, 16, 32, true);
  std::set<PosKey> sideA = onSide(sa, 16), sideB = onSide(sb, 16);
  std::erase_if(sideB, [](const PosKey& p) { return std::get<2>(p) >= 4; });  // B's own piece
  EXPECT_EQ(sideA, sideB);
  EXPECT_LT(sideA.size(), 19u) << "decimated";
  EXPECT_GE(sideA.size(), 8u) << "one per 3 m cell along 24 m, more where the height crosses a cell";
  for (const auto& p : sideA) EXPECT_TRUE(before.count(p));
  EXPECT_EQ(onSide(simplifySide(a, 0, 16, false), 16).size(), 25u) << "locked: all kept";
  // The decision is the same whichever way round the mesh is stored (positions only).
  Mesh r = a;
  std::reverse(r.indices.begin(), r.indices.end());  // also flips every triangle
  const auto pa = planFootprintBorder(a, 0, 0, 16, 24, 1e-6, 3.0), pr = planFootprintBorder(r, 0, 0, 16, 24, 1e-6, 3.0);
  EXPECT_EQ(pa.remove, pr.remove);
  EXPECT_EQ(pa.cells, pr.cells);
}

// A locked vertex keeps a triangle: a double-sided pair (two triangles on the same three
// corners, facing away from each other) with a locked corner is not collapsed away, where any
// collapse in it takes both triangles.
TEST(Simplify, LockedVertexKeepsItsLastTriangles) {
  Mesh m = makeGrid(6, 6, bumpy);
  const std::uint32_t base = std::uint32_t(m.vertexCount());
  for (const auto& q : {std::array<double, 3>{2, 2, 5}, {3, 2, 5.1}, {2.5, 3, 5.2}}) {
    m.positions.insert(m.positions.end(), q.begin(), q.end());
    m.uvs.insert(m.uvs.end(), {0.f, 0.f});
  }
  m.indices.insert(m.indices.end(), {base, base + 1, base + 2, base, base + 2, base + 1});
  m.faceTexture.insert(m.faceTexture.end(), {0, 0});
  m.faceChart.insert(m.faceChart.end(), {0, 0});
  SimplifyOptions o;
  o.targetRatio = 0;
  o.ignoreSeams = true;
  o.locked.assign(m.vertexCount(), 0);
  o.locked[base + 1] = 1;
  const PosKey lockedAt{3, 2, 5.1};
  simplifyMesh(m, o);
  std::set<PosKey> out;
  for (std::uint32_t v = 0; v < m.vertexCount(); ++v) out.insert(key(m, v));
  EXPECT_TRUE(out.count(lockedAt));
  EXPECT_EQ(checkValid(m), "");
}

// Aspect quality 4√3·area / Σ edge² of triangle t (1 = equilateral).
double qualityOf(const Mesh& m, std::size_t t) {
  const auto n = normalOf(m, t);
  double s = 0;
  for (int k = 0; k < 3; ++k) {
    const double *a = P(m, m.indices[3 * t + k]), *b = P(m, m.indices[3 * t + (k + 1) % 3]);
    s += (a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]);
  }
  return s > 0 ? 2 * std::sqrt(3.0) * std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) / s : 0;
}

double worstQuality(const Mesh& m) {
  double q = HUGE_VAL;
  for (std::size_t t = 0; t < m.triangleCount(); ++t) q = std::min(q, qualityOf(m, t));
  return q;
}

// A grid cut every `period` cells by lines just past a vertex column and row, as the re-cut of a
// re-tiled input leaves them: each line a row of slivers (quality ~0.002).
Mesh makeSliverGrid(int n, int period, const HeightFn& z) {
  Mesh m = makeGrid(n, n, z);
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    double* p = &m.positions[3 * v];
    for (int k = 0; k < 2; ++k) {
      const int i = int(std::lround(p[k]));
      if (i % period == 1 && i < n) p[k] = i - 1 + 0.001;
    }
    p[2] = z(p[0], p[1]);
  }
  return m;
}

TEST(Simplify, AspectCheckKeepsNewTrianglesAboveTheBound) {
  // A clean bumpy grid simplified hard: no output triangle below the bound; without the check
  // some are (so the check is what holds it).
  Mesh m = makeGrid(48, 48, bumpy);
  ASSERT_GT(worstQuality(m), 0.5);
  Mesh unchecked = m;
  SimplifyOptions o;
  o.targetRatio = 0.02;
  o.locked = lockFootprintBorder(m, 0, 0, 48, 48, 1e-9);
  simplifyMesh(m, o);
  EXPECT_GE(worstQuality(m), o.minTriangleQuality);
  o.minTriangleQuality = 0;
  simplifyMesh(unchecked, o);
  EXPECT_LT(worstQuality(unchecked), 0.05);
}

TEST(Simplify, SliversDoNotFreezeTheCollapsesAroundThem) {
  // Re-cut lines every 4 cells: a sliver in nearly every one-ring. A collapse may make a bad
  // triangle no worse than the worst of its ring (measured: 348 triangles of 4,608 at target
  // 0.05; the rule "no worse than its own old triangle" stopped at 938, no check at 230), and
  // never makes the mesh's worst triangle worse.
  Mesh m = makeSliverGrid(48, 4, bumpy);
  const double before = worstQuality(m);
  ASSERT_LT(before, 0.01);
  SimplifyOptions o;
  o.targetRatio = 0.05;
  o.locked = lockFootprintBorder(m, 0, 0, 48, 48, 1e-9);
  const SimplifyResult r = simplifyMesh(m, o);
  EXPECT_EQ(checkValid(m), "");
  EXPECT_LE(double(r.outputTriangles), 0.1 * double(r.inputTriangles));
  EXPECT_GE(worstQuality(m), before * (1 - 1e-9));
}

}  // namespace
}  // namespace citylod
