// Border stitching (stages/stitch, engine/stitch_phase): synthetic overlapping tiles come out
// clipped to their cells with bit-identical shared borders; a tile without neighbours is left as
// it is; the phase over a store is deterministic (threads, order), resumable and reversible; and
// production5's ContextCapture tiles, which overlap instead of sharing vertices, get borders with
// a twin for every vertex at every level of the built tileset (`citylod cracks`).
#include <gtest/gtest.h>
#include <spdlog/spdlog.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <random>
#include <set>

#include "engine/config.h"
#include "engine/stitch_phase.h"
#include "stages/ingest/ingest.h"
#include "stages/stitch/stitch.h"
#include "tools/cracks/cracks.h"

using namespace citylod;
namespace fs = std::filesystem;

namespace {

using Vec3 = std::array<double, 3>;

/// A textured grid of nx x ny cells over [x0, x1] x [y0, y1] at height z(x, y); UV = a linear
/// function of x and y, so interpolated UVs can be checked.
template <class Height>
Mesh gridMesh(double x0, double y0, double x1, double y1, int nx, int ny, Height z) {
  Mesh m;
  for (int j = 0; j <= ny; ++j)
    for (int i = 0; i <= nx; ++i) {
      const double x = x0 + (x1 - x0) * i / nx, y = y0 + (y1 - y0) * j / ny;
      m.positions.insert(m.positions.end(), {x, y, z(x, y)});
      m.uvs.insert(m.uvs.end(), {float(x / 64.0), float(y / 64.0)});
    }
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const auto a = std::uint32_t(j * (nx + 1) + i), b = a + 1, c = a + std::uint32_t(nx + 1), d = c + 1;
      m.indices.insert(m.indices.end(), {a, b, d, a, d, c});
      m.faceTexture.insert(m.faceTexture.end(), {0, 0});
      m.faceChart.insert(m.faceChart.end(), {std::uint32_t(i), std::uint32_t(i)});
    }
  Texture t;
  t.format = ImageFormat::Jpeg;
  t.width = t.height = 4;
  t.channels = 3;
  m.textures.push_back(t);
  return m;
}

double hill(double x, double y) { return 2.0 * std::sin(x * 0.37) * std::cos(y * 0.29) + 0.05 * x; }

/// A frame with leaves of `leaf` metres at level 2 from the origin.
QuadtreeFrame frameOf(double leaf) {
  QuadtreeFrame f;
  f.originX = 0;
  f.originY = 0;
  f.rootSize = 4 * leaf;
  f.leafLevel = 2;
  return f;
}

struct PosLess {
  bool operator()(const Vec3& a, const Vec3& b) const { return a < b; }
};

/// Open-border vertex positions (edges used by one triangle, welded by exact position).
std::set<Vec3, PosLess> borderPositions(const Mesh& m) {
  std::map<Vec3, std::uint32_t, PosLess> id;
  std::vector<std::uint32_t> w(m.vertexCount());
  std::vector<Vec3> pos;
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    const Vec3 p{m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]};
    auto [it, fresh] = id.emplace(p, std::uint32_t(pos.size()));
    if (fresh) pos.push_back(p);
    w[v] = it->second;
  }
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> edges;
  for (std::size_t t = 0; t < m.triangleCount(); ++t)
    for (int k = 0; k < 3; ++k) {
      const auto a = w[m.indices[3 * t + std::size_t(k)]], b = w[m.indices[3 * t + std::size_t((k + 1) % 3)]];
      ++edges[{std::min(a, b), std::max(a, b)}];
    }
  std::set<Vec3, PosLess> out;
  for (const auto& [e, n] : edges)
    if (n == 1) out.insert(pos[e.first]), out.insert(pos[e.second]);
  return out;
}

/// Border positions with coordinate `axis` exactly `value` (and the other in [lo, hi]).
std::set<Vec3, PosLess> onPlane(const std::set<Vec3, PosLess>& s, std::size_t axis, double value) {
  std::set<Vec3, PosLess> out;
  for (const auto& p : s)
    if (p[axis] == value) out.insert(p);
  return out;
}

double minCoord(const Mesh& m, std::size_t axis) {
  double v = 1e300;
  for (std::size_t i = 0; i < m.vertexCount(); ++i) v = std::min(v, m.positions[3 * i + axis]);
  return v;
}
double maxCoord(const Mesh& m, std::size_t axis) {
  double v = -1e300;
  for (std::size_t i = 0; i < m.vertexCount(); ++i) v = std::max(v, m.positions[3 * i + axis]);
  return v;
}

/// Two leaves of 10 m side by side (cells [0,10] and [10,20] in x), each overlapping the other's
/// cell by 0.15 m, with different triangulations and a slightly different reconstruction (z).
std::vector<std::pair<TileKey, Mesh>> overlappingPair() {
  std::vector<std::pair<TileKey, Mesh>> t;
  t.emplace_back(TileKey{2, 0, 0}, gridMesh(-0.15, -0.15, 10.15, 10.15, 23, 17, hill));
  t.emplace_back(TileKey{2, 1, 0}, gridMesh(9.85, -0.12, 20.13, 10.13, 29, 19,
                                            [](double x, double y) { return hill(x, y) + 0.03 * std::sin(3 * y); }));
  return t;
}

spdlog::logger& quietLog() {
  static auto log = std::make_shared<spdlog::logger>("stitch-test");
  return *log;
}

}  // namespace

TEST(Stitch, CellIsExactOnTheLeafGrid) {
  QuadtreeFrame f;
  f.originX = 1234.5678;
  f.originY = -987.125;
  f.rootSize = 800;
  f.leafLevel = 3;
  const auto a = stitch::cellOf(TileKey{3, 1, 5}, f);
  const auto b = stitch::cellOf(TileKey{3, 2, 5}, f);
  const auto p = stitch::cellOf(TileKey{2, 1, 2}, f);  // b's parent's cell: its west side is a's east
  EXPECT_EQ(a[2], b[0]);
  EXPECT_EQ(a[2], p[0]);
  EXPECT_EQ(a[1], b[1]);
  EXPECT_NEAR(a[2] - a[0], 100.0, 1e-9);
}

TEST(Stitch, OverlappingPairGetsOneCommonBorderAndNoOverlap) {
  auto tiles = overlappingPair();
  const auto frame = frameOf(10);
  stitch::StitchOptions o;
  o.enabled = true;
  const auto st = stitch::stitchTiles(tiles, frame, o);
  EXPECT_EQ(st.pairs, 1u);
  EXPECT_EQ(st.corners, 2u);
  EXPECT_GT(st.prepare.clippedTriangles, 0u);
  EXPECT_EQ(st.apply.missing, 0u);
  EXPECT_EQ(st.join.unmatched, 0u);
  EXPECT_GT(st.join.maxMove, 0.0);
  EXPECT_LT(st.join.maxMove, 0.1);
  const Mesh& a = tiles[0].second;
  const Mesh& b = tiles[1].second;
  EXPECT_EQ(a.validate(), "");
  EXPECT_EQ(b.validate(), "");
  // No overlap: each tile within its cell on the shared side; on the sides that face no other
  // tile the overrun (surface no other tile has) stays, as it was.
  EXPECT_LE(maxCoord(a, 0), 10.0);
  EXPECT_GE(minCoord(b, 0), 10.0);
  EXPECT_EQ(minCoord(a, 0), -0.15);
  EXPECT_EQ(maxCoord(b, 0), 20.13);
  EXPECT_EQ(minCoord(a, 1), -0.15);
  EXPECT_GE(maxCoord(b, 1), 10.13);  // (10.14: b's corner of the overrun joined to a's, 10.15)
  // The shared side: the same border vertex positions, bit for bit, and plenty of them, the two
  // overruns beyond the cells' outer corners (y < 0, y > 10) included.
  const auto sa = onPlane(borderPositions(a), 0, 10.0);
  const auto sb = onPlane(borderPositions(b), 0, 10.0);
  EXPECT_GE(sa.size(), 17u + 19u);
  EXPECT_EQ(sa, sb);
  EXPECT_LT(sa.begin()->at(1), 0.0);
  EXPECT_GT(sa.rbegin()->at(1), 10.0);
  // Every open-border vertex near the shared side lies on it (nothing just off it).
  for (const auto& p : borderPositions(a)) {
    if (p[0] > 9.9) {
      EXPECT_EQ(p[0], 10.0);
    }
  }
  // UVs of the clipped borders are interpolated (UV is linear in x, y; positions moved by a few cm).
  for (std::size_t v = 0; v < a.vertexCount(); ++v)
    if (a.positions[3 * v] == 10.0 && a.positions[3 * v + 1] > o.snap &&
        a.positions[3 * v + 1] < 10 - o.snap) {  // (corner-snapped vertices keep their UVs)
      EXPECT_NEAR(a.uvs[2 * v], a.positions[3 * v] / 64.0, 1e-5);
      EXPECT_NEAR(a.uvs[2 * v + 1], a.positions[3 * v + 1] / 64.0, 0.1 / 64.0);
    }
  // Faces keep their texture and chart.
  for (auto f : a.faceTexture) EXPECT_EQ(f, 0u);
  EXPECT_EQ(a.faceChart.size(), a.triangleCount());
}

TEST(Stitch, FourTilesShareTheirCorner) {
  std::vector<std::pair<TileKey, Mesh>> tiles;
  int n = 11;
  for (std::uint32_t y = 0; y < 2; ++y)
    for (std::uint32_t x = 0; x < 2; ++x) {
      const double jit = 0.01 * double(x + 2 * y);
      tiles.emplace_back(TileKey{2, x, y}, gridMesh(10.0 * x - 0.17 + jit, 10.0 * y - 0.13, 10.0 * x + 10.16, 10.0 * y + 10.2 - jit,
                                                    n + int(x) * 4 + int(y) * 3, n + int(y) * 5,
                                                    [&](double px, double py) { return hill(px, py) + 0.01 * double(x + y); }));
    }
  stitch::StitchOptions o;
  o.enabled = true;
  const auto st = stitch::stitchTiles(tiles, frameOf(10), o);
  EXPECT_EQ(st.pairs, 4u);
  EXPECT_EQ(st.corners, 5u);  // the middle one (4 tiles) and four where two tiles meet on the outside
  EXPECT_EQ(st.apply.missing, 0u);
  EXPECT_EQ(st.join.unmatched, 0u);
  std::vector<std::set<Vec3, PosLess>> border;
  for (const auto& [k, m] : tiles) {
    EXPECT_EQ(m.validate(), "");
    border.push_back(borderPositions(m));
  }
  // Sorted by key depth-first: (0,0), (1,0), (0,1), (1,1).
  EXPECT_EQ(onPlane(onPlane(border[0], 0, 10.0), 1, 10.0).size(), 1u);
  for (std::size_t i = 1; i < 4; ++i) EXPECT_EQ(onPlane(onPlane(border[i], 0, 10.0), 1, 10.0), onPlane(onPlane(border[0], 0, 10.0), 1, 10.0));
  auto side = [&](std::size_t t, std::size_t axis, double lo, double hi) {
    std::set<Vec3, PosLess> out;
    for (const auto& p : onPlane(border[t], axis, 10.0))
      if (p[1 - axis] >= lo && p[1 - axis] <= hi) out.insert(p);
    return out;
  };
  EXPECT_EQ(side(0, 0, 0, 10), side(1, 0, 0, 10));    // x = 10, south row
  EXPECT_EQ(side(2, 0, 10, 20), side(3, 0, 10, 20));  // x = 10, north row
  EXPECT_EQ(side(0, 1, 0, 10), side(2, 1, 0, 10));    // y = 10, west column
  EXPECT_EQ(side(1, 1, 10, 20), side(3, 1, 10, 20));  // y = 10, east column
  EXPECT_GT(side(0, 0, 0, 10).size(), 10u);
  // Beyond the outer corners the overruns of the two tiles are joined too (x = 10 south of y = 0,
  // y = 10 west of x = 0), and the outer sides keep them.
  EXPECT_EQ(side(0, 0, -1, 0), side(1, 0, -1, 0));
  EXPECT_FALSE(side(0, 0, -1, -1e-9).empty());
  EXPECT_EQ(side(0, 1, -1, 0), side(2, 1, -1, 0));
  EXPECT_FALSE(side(0, 1, -1, -1e-9).empty());
  EXPECT_LT(minCoord(tiles[0].second, 0), 0.0);
}

TEST(Stitch, NeighbourSidesAreTheSidesFacingAnotherCell) {
  // A 2 x 2 block without its north-east cell, a cell of the next level south of it, and one apart.
  const std::vector<std::array<double, 4>> cells{{0, 0, 10, 10},  {10, 0, 20, 10}, {0, 10, 10, 20},
                                                  {0, -5, 5, 0},   {40, 40, 50, 50}};
  const auto m = stitch::neighbourSides(cells);
  ASSERT_EQ(m.size(), cells.size());
  EXPECT_EQ(m[0], 0b1110);  // east (bit 1), south (bit 2: the small cell), north (bit 3); no west
  EXPECT_EQ(m[1], 0b0001);  // west
  EXPECT_EQ(m[2], 0b0100);  // south
  EXPECT_EQ(m[3], 0b1000);  // north
  EXPECT_EQ(m[4], 0b0000);
}

TEST(Stitch, TileWithoutNeighbourInsideItsCellIsUnchanged) {
  std::vector<std::pair<TileKey, Mesh>> tiles;
  tiles.emplace_back(TileKey{2, 1, 1}, gridMesh(10.5, 10.5, 19.5, 19.5, 13, 9, hill));
  const Mesh before = tiles[0].second;
  stitch::StitchOptions o;
  o.enabled = true;
  const auto st = stitch::stitchTiles(tiles, frameOf(10), o);
  EXPECT_EQ(st.pairs, 0u);
  EXPECT_EQ(st.prepare.clippedTriangles, 0u);
  EXPECT_EQ(tiles[0].second.positions, before.positions);
  EXPECT_EQ(tiles[0].second.indices, before.indices);
  EXPECT_EQ(tiles[0].second.uvs, before.uvs);
  // A neighbour that is far away changes nothing on this side either: its borders are left alone.
  tiles.emplace_back(TileKey{2, 2, 1}, gridMesh(25, 12, 29, 18, 5, 5, hill));
  tiles[0].second = before;
  const auto st2 = stitch::stitchTiles(tiles, frameOf(10), o);
  EXPECT_EQ(st2.pairs, 1u);
  EXPECT_EQ(st2.join.matched + st2.join.inserted, 0u);
  EXPECT_EQ(tiles[0].second.positions, before.positions);
  EXPECT_EQ(tiles[0].second.indices, before.indices);
}

TEST(Stitch, RecordsRoundTrip) {
  auto tiles = overlappingPair();
  stitch::StitchOptions o;
  const auto cell = stitch::cellOf(tiles[0].first, frameOf(10));
  stitch::prepareTile(tiles[0].second, cell, o);
  const auto s = stitch::extractSides(tiles[0].second, tiles[0].first, cell);
  const auto enc = stitch::encodeSides(s);
  const auto dec = stitch::decodeSides(enc);
  ASSERT_TRUE(dec);
  EXPECT_EQ(stitch::encodeSides(*dec), enc);
  EXPECT_FALSE(stitch::decodeSides(enc.substr(0, enc.size() - 3)));
  stitch::TileEdits e;
  e.moves.push_back({{1, 2, 3}, {4, 5, 6}});
  e.splits.push_back({{1, 2, 3}, {4, 5, 6}, 0.25, {7, 8, 9}});
  const auto ee = stitch::encodeEdits(e);
  ASSERT_TRUE(stitch::decodeEdits(ee));
  EXPECT_EQ(stitch::encodeEdits(*stitch::decodeEdits(ee)), ee);
  EXPECT_FALSE(stitch::decodeEdits(ee.substr(0, 20)));
}

namespace {

/// A 3 x 2 grid of overlapping synthetic leaves in a fresh store; returns their keys.
std::vector<TileKey> fillStore(TileStore& store, const std::vector<std::size_t>& order) {
  std::vector<std::pair<TileKey, Mesh>> t;
  for (std::uint32_t y = 0; y < 2; ++y)
    for (std::uint32_t x = 0; x < 3; ++x)
      t.emplace_back(TileKey{2, x, y}, gridMesh(10.0 * x - 0.15, 10.0 * y - 0.11, 10.0 * x + 10.14, 10.0 * y + 10.18,
                                                9 + int(x), 8 + int(y) * 3,
                                                [&](double px, double py) { return hill(px, py) + 0.02 * double(x); }));
  std::vector<TileKey> keys;
  for (auto i : order) {
    const TileKey& k = t[i].first;  // not a structured binding: clang 14 cannot capture one
    Mesh& m = t[i].second;
    m.textures[0].bytes.assign(16, std::uint8_t(i));
    NodeInfo info;
    info.key = k;
    info.contentBounds = info.subtreeBounds = m.bounds();
    info.triangles = info.sourceTriangles = m.triangleCount();
    info.textureCount = 1;
    store.write([&](WriteTxn& w) { w.putNode(info, m); });
    keys.push_back(k);
  }
  return keys;
}

std::map<TileKey, Mesh> meshes(TileStore& store, const std::vector<TileKey>& keys) {
  std::map<TileKey, Mesh> out;
  auto txn = store.read();
  for (const auto& k : keys) out[k] = *txn.getMesh(k, true);
  return out;
}

nlohmann::json runPhase(TileStore& store, const std::vector<TileKey>& keys, unsigned threads, bool enabled = true,
                        StitchGlobal* global = nullptr) {
  stitch::StitchOptions o;
  o.enabled = enabled;
  BudgetOptions b;
  b.threads = threads;
  b.memoryBytes = 64u << 20;
  Profiler prof({"stitch"}, false);
  return runStitchPhase(store, keys, frameOf(10), o, b, "test", prof, 0, quietLog(), global).report;
}

}  // namespace

TEST(Stitch, PhaseIsDeterministicResumableAndReversible) {
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "stitch" / "phase";
  fs::remove_all(dir);
  auto s1 = TileStore::open({(dir / "a").string()});
  auto s2 = TileStore::open({(dir / "b").string()});
  const auto keys1 = fillStore(*s1, {0, 1, 2, 3, 4, 5});
  const auto keys2 = fillStore(*s2, {5, 3, 1, 0, 4, 2});
  const auto originals = meshes(*s1, keys1);
  const auto r1 = runPhase(*s1, keys1, 1);
  const auto r2 = runPhase(*s2, keys2, 4);
  EXPECT_EQ(r1["pairs"], 7);
  EXPECT_EQ(r1["corners"], 8);  // 2 x 4 grid points where two or more cells meet
  EXPECT_EQ(r1["tilesChanged"], 6);
  EXPECT_EQ(r1["editsMissing"], 0);
  EXPECT_EQ(r1["verticesUnmatched"], 0);
  const auto m1 = meshes(*s1, keys1), m2 = meshes(*s2, keys1);
  for (const auto& [k, m] : m1) {
    EXPECT_EQ(m.positions, m2.at(k).positions) << k.name();
    EXPECT_EQ(m.indices, m2.at(k).indices) << k.name();
    EXPECT_EQ(m.uvs, m2.at(k).uvs) << k.name();
    EXPECT_EQ(m.textures[0].bytes, originals.at(k).textures[0].bytes) << "textures untouched";
    EXPECT_NE(m.positions, originals.at(k).positions);
    auto info = s1->read().getNode(k);
    EXPECT_EQ(info->triangles, m.triangleCount());
  }
  // Resumed: nothing to do, the same meshes.
  const auto again = runPhase(*s1, keys1, 2);
  EXPECT_EQ(again["tilesSkipped"], 6) << again.dump();
  EXPECT_EQ(again["sidesReused"], 6);
  EXPECT_EQ(again["joinsReused"], 15);
  for (const auto& [k, m] : meshes(*s1, keys1)) EXPECT_EQ(m.positions, m1.at(k).positions);
  // A lost completion record: the tile is stitched again from its original, to the same result.
  s1->write([&](WriteTxn& w) { w.eraseDone("stitch", keys1[2]); });
  const auto redo = runPhase(*s1, keys1, 2);
  EXPECT_EQ(redo["tilesSkipped"], 5);
  EXPECT_EQ(redo["tilesStitchedBefore"], 6);
  for (const auto& [k, m] : meshes(*s1, keys1)) EXPECT_EQ(m.positions, m1.at(k).positions) << k.name();
  // Off: the original geometry comes back, bit for bit.
  const auto off = runPhase(*s1, keys1, 2, false);
  EXPECT_EQ(off["restoredTiles"], 6);
  for (const auto& [k, m] : meshes(*s1, keys1)) {
    EXPECT_EQ(m.positions, originals.at(k).positions) << k.name();
    EXPECT_EQ(m.indices, originals.at(k).indices) << k.name();
  }
  // On again: stitched from the originals, the same as the first time.
  runPhase(*s1, keys1, 1);
  for (const auto& [k, m] : meshes(*s1, keys1)) EXPECT_EQ(m.positions, m1.at(k).positions) << k.name();
}

// The subtree-jobs design: the global share (side, pair and corner records) computed once over
// every tile; a part holding only some tiles imports it and stitches its own exactly as a single
// build does, with no crack at the cut.
TEST(Stitch, PartWithImportedRecordsMatchesTheSingleBuild) {
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "stitch" / "part";
  fs::remove_all(dir);
  auto single = TileStore::open({(dir / "single").string()});
  auto plan = TileStore::open({(dir / "plan").string()});
  auto part = TileStore::open({(dir / "part").string()});
  const auto keys = fillStore(*single, {0, 1, 2, 3, 4, 5});
  fillStore(*plan, {0, 1, 2, 3, 4, 5});
  const auto local = fillStore(*part, {0, 4});  // (0,0) and (1,1): their borders cross the cut
  runPhase(*single, keys, 2);
  StitchGlobal global;
  const auto pr = runPhase(*plan, keys, 2, true, &global);
  EXPECT_EQ(pr["pairs"], 7);
  EXPECT_EQ(global.records.size(), 6u + 7u + 8u);
  importStitchGlobal(*part, global);
  const auto r = runPhase(*part, keys, 2);
  EXPECT_EQ(r["tilesChanged"], 2) << r.dump();
  EXPECT_EQ(r["sidesComputed"], 0);
  EXPECT_EQ(r["joinsReused"], 15);
  const auto want = meshes(*single, local), got = meshes(*part, local);
  for (const auto& k : local) {
    EXPECT_EQ(got.at(k).positions, want.at(k).positions) << k.name();
    EXPECT_EQ(got.at(k).indices, want.at(k).indices) << k.name();
  }
}

TEST(Stitch, ConfigSectionParsesAndGoesIntoTheLodHash) {
  const RunConfig off = parseConfig("input: in\noutput: out\n", "t.yaml", "/tmp");
  EXPECT_FALSE(off.stitch.enabled);
  const RunConfig on = parseConfig("input: in\noutput: out\nstitch:\n  enabled: true\n  tolerance: 2.5\n  snap: 0.05\n", "t.yaml", "/tmp");
  EXPECT_TRUE(on.stitch.enabled);
  EXPECT_EQ(on.stitch.tolerance, 2.5);
  EXPECT_EQ(on.stitch.snap, 0.05);
  const RunConfig back = parseConfig(resolvedConfigYaml(on), "resolved", "/tmp");
  EXPECT_EQ(resolvedConfigYaml(back), resolvedConfigYaml(on));
  EXPECT_NE(stageConfigHash(on, "lod"), stageConfigHash(off, "lod"));
  EXPECT_NE(stageConfigHash(on, "export"), stageConfigHash(off, "export"));
  EXPECT_EQ(stageConfigHash(on, "ingest"), stageConfigHash(off, "ingest"));
  RunConfig other = on;
  other.stitch.tolerance = 3;
  EXPECT_NE(stageConfigHash(on, "lod"), stageConfigHash(other, "lod"));
  EXPECT_THROW(parseConfig("input: in\noutput: out\nstitch:\n  tolerance: -1\n", "t.yaml", "/tmp"), ConfigError);
  EXPECT_THROW(parseConfig("input: in\noutput: out\nstitch:\n  tolerence: 1\n", "t.yaml", "/tmp"), ConfigError);
}

// production5 crop (three ContextCapture tiles in a row, overlapping by 10-20 cm): after a build
// with stitching, every border vertex of every level has its twin on the neighbour.
TEST(Stitch, Production5CropHasNoCracksAtAnyLevel) {
  const fs::path data = fs::path(CITYLOD_DATA_DIR) / "cc-osgb-production5";
  if (!fs::exists(data / "metadata.xml")) GTEST_SKIP() << "no " << data;
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "stitch" / "p5crop";
  fs::remove_all(dir);
  fs::create_directories(dir / "in" / "Data");
  fs::create_symlink(data / "metadata.xml", dir / "in" / "metadata.xml");
  for (const char* t : {"Tile_+000_+013", "Tile_+000_+014", "Tile_+000_+015"})
    fs::create_directory_symlink(data / "Data" / t, dir / "in" / "Data" / t);
  std::ofstream(dir / "run.yaml") << "input: in\noutput: out\npipeline: [ingest, lod, export]\n"
                                     "lod:\n  texture: downscale\nmerge:\n  enabled: false\nstitch:\n  enabled: true\n";
  const std::string bin = std::string(CITYLOD_BIN_DIR) + "/citylod";
  ASSERT_EQ(std::system((bin + " build -c " + (dir / "run.yaml").string() + " > " + (dir / "build.log").string() + " 2>&1").c_str()), 0)
      << "see " << (dir / "build.log");
  std::ifstream rf(dir / "out" / "report.json");
  const auto report = nlohmann::json::parse(rf);
  ASSERT_TRUE(report.contains("stitch"));
  const auto& st = report["stitch"];
  std::cout << "stitch report: " << st.dump() << "\n";
  EXPECT_EQ(st["pairs"], 2);
  EXPECT_EQ(st["tilesChanged"], 3);
  EXPECT_EQ(st["editsMissing"], 0);
  EXPECT_GT(st["maxMoveMetres"].get<double>(), 0.0);
  EXPECT_LE(st["maxMoveMetres"].get<double>(), 0.5 * st["tolerance"].get<double>() + 1e-9);  // midpoints
  cracks::CracksOptions o;
  o.checkError = false;
  const auto r = cracks::runCracks((dir / "out" / "tileset.json").string(), o);
  std::cout << r.text;
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.text;
  ASSERT_GE(r.depths.size(), 3u) << r.text;
  std::size_t checked = 0;
  for (const auto& d : r.depths) {
    EXPECT_EQ(d.rebuilt.withoutTwin, 0u) << "depth " << d.depth << "\n" << r.text;
    EXPECT_EQ(d.leaf.withoutTwin, 0u) << "depth " << d.depth << " (leaves)\n" << r.text;
    checked += d.rebuilt.checked + d.leaf.checked;
    // Vertices facing a neighbour's hole (no geometry there to join) are few.
    EXPECT_LE(100 * (d.rebuilt.facingHole + d.leaf.facingHole), d.rebuilt.checked + d.leaf.checked) << r.text;
  }
  EXPECT_GT(r.depths.back().leaf.checked, 500u) << r.text;
  EXPECT_GT(checked, 1000u);
  EXPECT_TRUE(r.cracksOk);
}
