// `citylod cracks`: hand-made two-tile tilesets (shared border, deliberate gap, dishonest
// geometric error) and a measurement on the synthetic city's build.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "engine/core/georef.h"
#include "engine/core/mesh.h"
#include "engine/core/node.h"
#include "stages/export/export.h"
#include "tools/inspect/inspect.h"
#include "tools/cracks/cracks.h"

namespace fs = std::filesystem;
using namespace citylod;

namespace {

/// A flat grid of n x n cells over [x0, x0 + size] x [y0, y0 + size] at height z(x, y).
template <class Height>
Mesh gridMesh(double x0, double y0, double size, int n, Height z) {
  Mesh m;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      const double x = x0 + size * i / n, y = y0 + size * j / n;
      m.positions.insert(m.positions.end(), {x, y, z(x, y)});
    }
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const auto a = std::uint32_t(j * (n + 1) + i), b = a + 1, c = a + std::uint32_t(n + 1), d = c + 1;
      m.indices.insert(m.indices.end(), {a, b, d, a, d, c});
      m.faceTexture.insert(m.faceTexture.end(), {kNoTexture, kNoTexture});
    }
  return m;
}

double flat(double, double) { return 0.0; }
double wavy(double x, double y) { return 0.5 * std::sin(x * 0.3) * std::cos(y * 0.2); }

/// Writes a tileset: root (level 0, `rootMesh`, error `rootError`) over two leaves `a` and `b`.
/// With `parents`, an intermediate level of two non-leaf tiles (a and b again, error `midError`) is
/// inserted above two leaf copies, so that the a/b pair is a rebuilt (non-leaf) pair.
std::string writeTileset(const std::string& name, const Mesh& rootMesh, const Mesh& a, const Mesh& b, double rootError,
                         double midError, bool parents) {
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "cracks" / name;
  fs::remove_all(dir);
  ExportOptions eo;
  Diagnostics diag;
  std::vector<NodeInfo> nodes;
  auto add = [&](const TileKey& key, const Mesh& m, double err) {
    const fs::path file = dir / contentPath(key, eo);
    fs::create_directories(file.parent_path());
    const auto bytes = encodeNode(m, eo, diag);
    std::ofstream(file, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
    NodeInfo n;
    n.key = key;
    n.contentBounds = m.bounds();
    n.subtreeBounds = m.bounds();
    n.triangles = m.triangleCount();
    n.geometricError = err;
    nodes.push_back(n);
  };
  add(TileKey{0, 0, 0}, rootMesh, rootError);
  if (parents) {
    add(TileKey{1, 0, 0}, a, midError);
    add(TileKey{1, 1, 0}, b, midError);
    add(TileKey{2, 0, 0}, a, 0);
    add(TileKey{2, 2, 0}, b, 0);
  } else {
    add(TileKey{1, 0, 0}, a, 0);
    add(TileKey{1, 1, 0}, b, 0);
  }
  // Subtree bounds hold the children.
  for (auto& n : nodes)
    for (const auto& c : nodes)
      if (c.key.level > n.key.level && (c.key.x >> (c.key.level - n.key.level)) == n.key.x &&
          (c.key.y >> (c.key.level - n.key.level)) == n.key.y)
        n.subtreeBounds.extend(c.contentBounds);
  EXPECT_FALSE(diag.hasErrors()) << diag.summary();
  std::ofstream(dir / "tileset.json") << buildTilesetJson(nodes, Georeference{}, eo);
  return (dir / "tileset.json").string();
}

Mesh merged(Mesh a, Mesh b) {
  a.append(std::move(b));
  return a;
}

}  // namespace

TEST(Cracks, SharedBorderHasNoCracks) {
  const Mesh a = gridMesh(0, 0, 10, 20, wavy), b = gridMesh(10, 0, 10, 20, wavy);
  const auto path = writeTileset("shared", merged(a, b), a, b, 1.0, 0.5, true);
  const auto r = cracks::runCracks(path);
  ASSERT_EQ(r.exitCode, 0) << r.text;
  ASSERT_EQ(r.depths.size(), 3u) << r.text;
  const auto& mid = r.depths[1];
  EXPECT_EQ(mid.rebuilt.pairs, 1u) << r.text;
  EXPECT_EQ(mid.rebuilt.checked, 42u) << r.text;  // 21 border vertices each side on x = 10
  EXPECT_EQ(mid.rebuilt.withoutTwin, 0u) << r.text;
  EXPECT_GT(mid.positionStep, 0.0);
  EXPECT_LT(mid.positionStep, 1e-3);
  EXPECT_LE(mid.rebuilt.maxTwinDistance, 1e-3 + std::sqrt(3.0) * mid.positionStep) << r.text;
  EXPECT_EQ(r.depths[2].leaf.withoutTwin, 0u) << r.text;
  EXPECT_TRUE(r.cracksOk);
  EXPECT_TRUE(r.errorOk) << r.text;
  EXPECT_EQ(r.errorFlagged, 0u);
}

TEST(Cracks, GapIsDetectedWithItsSize) {
  // b starts 3 cm east of a's border (different vertex columns, flat so the gap is horizontal).
  const double gap = 0.03;
  const Mesh a = gridMesh(0, 0, 10, 20, flat), b = gridMesh(10 + gap, 0, 10, 20, flat);
  const auto path = writeTileset("gap", merged(a, b), a, b, 1.0, 0.5, true);
  const auto r = cracks::runCracks(path);
  ASSERT_EQ(r.depths.size(), 3u) << r.text;
  const auto& mid = r.depths[1];
  EXPECT_EQ(mid.rebuilt.pairs, 1u) << r.text;
  EXPECT_EQ(mid.rebuilt.withoutTwin, 42u) << r.text;
  EXPECT_NEAR(mid.rebuilt.maxGap, gap, 1e-3) << r.text;
  // Where: the first vertices without twin, on one of the two borders (x = 10 or 10.03).
  ASSERT_EQ(mid.worst.size(), 1u);
  ASSERT_EQ(mid.worst[0].withoutTwinAt.size(), cracks::kWhereWithoutTwin);
  for (const auto& at : mid.worst[0].withoutTwinAt)
    EXPECT_TRUE(std::abs(at[0] - 10) < 1e-3 || std::abs(at[0] - 10 - gap) < 1e-3) << at[0];
  EXPECT_FALSE(r.cracksOk);
  EXPECT_EQ(r.exitCode, 1);
  // Leaves are reported but do not fail.
  EXPECT_EQ(r.depths[2].leaf.withoutTwin, 42u) << r.text;
  EXPECT_EQ(r.depths[2].rebuilt.pairs, 0u);
  // Draco quantization step alone would not explain it: a larger tolerance does.
  cracks::CracksOptions o;
  o.matchTolerance = 0.05;
  EXPECT_EQ(cracks::runCracks(path, o).depths[1].rebuilt.withoutTwin, 0u);
}

TEST(Cracks, LeafGapDoesNotFail) {
  const Mesh a = gridMesh(0, 0, 10, 20, flat), b = gridMesh(10.02, 0, 10, 20, flat);
  const auto path = writeTileset("leafgap", merged(a, b), a, b, 1.0, 0.5, false);
  const auto r = cracks::runCracks(path);
  ASSERT_EQ(r.depths.size(), 2u) << r.text;
  EXPECT_EQ(r.depths[1].leaf.withoutTwin, 42u) << r.text;
  EXPECT_NEAR(r.depths[1].leaf.maxGap, 0.02, 1e-3);
  EXPECT_TRUE(r.cracksOk) << r.text;
}

TEST(Cracks, DishonestGeometricErrorIsFlagged) {
  // The root is the leaves lifted by 0.4 m but declares 0.1 m.
  const Mesh a = gridMesh(0, 0, 10, 20, flat), b = gridMesh(10, 0, 10, 20, flat);
  auto up = [](double, double) { return 0.4; };
  const Mesh lifted = merged(gridMesh(0, 0, 10, 10, up), gridMesh(10, 0, 10, 10, up));
  const auto path = writeTileset("dishonest", lifted, a, b, 0.1, 0, false);
  const auto r = cracks::runCracks(path);
  ASSERT_EQ(r.errors.size(), 1u) << r.text;
  EXPECT_TRUE(r.errors[0].flagged);
  EXPECT_NEAR(r.errors[0].tileToLeaves, 0.4, 2e-3) << r.text;
  EXPECT_NEAR(r.errors[0].leavesToTile, 0.4, 2e-3) << r.text;
  EXPECT_EQ(r.errorFlagged, 1u);
  EXPECT_FALSE(r.errorOk);
  EXPECT_EQ(r.exitCode, 1);
  // Honest: declared 0.5 >= 0.4.
  const auto honest = cracks::runCracks(writeTileset("honest", lifted, a, b, 0.5, 0, false));
  EXPECT_EQ(honest.errorFlagged, 0u) << honest.text;
  EXPECT_TRUE(honest.errorOk);
}

TEST(Cracks, SynthCityBuild) {
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "cracks" / "synth";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string bin = std::string(CITYLOD_BIN_DIR) + "/citylod";
  ASSERT_EQ(std::system((bin + " synth " + (dir / "in").string() + " --tiles-x 3 --tiles-y 3 --texture-size 256 > " +
                         (dir / "synth.log").string() + " 2>&1").c_str()), 0);
  ASSERT_EQ(std::system((bin + " build " + (dir / "in").string() + " " + (dir / "out").string() + " > " +
                         (dir / "build.log").string() + " 2>&1").c_str()), 0);
  cracks::CracksOptions o;
  o.errorSamples = 5000;
  const auto r = cracks::runCracks((dir / "out" / "tileset.json").string(), o);
  std::cout << r.text;
  std::ofstream(dir / "cracks.json") << r.json.dump(2) << "\n";
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.text;
  ASSERT_GE(r.depths.size(), 2u) << r.text;
  for (const auto& d : r.depths) {
    EXPECT_EQ(d.rebuilt.withoutTwin, 0u) << "depth " << d.depth << "\n" << r.text;
    EXPECT_EQ(d.leaf.withoutTwin, 0u) << "depth " << d.depth << " (synth leaves share bit-identical borders)\n" << r.text;
  }
  EXPECT_GT(r.depths.back().leaf.checked, 0u) << r.text;
  EXPECT_EQ(r.errorIncreases, 0u);
  EXPECT_EQ(r.errorFlagged, 0u) << r.text;
}

// Measurement on any tileset (e.g. the production's build): CITYLOD_CRACKS_TILESET=path/tileset.json.
// Prints the report; fails only on cracks between rebuilt (non-leaf) tiles and on dishonest errors.
TEST(Cracks, MeasureTilesetFromEnvironment) {
  const char* path = std::getenv("CITYLOD_CRACKS_TILESET");
  if (!path) GTEST_SKIP() << "set CITYLOD_CRACKS_TILESET to a tileset.json";
  const auto r = cracks::runCracks(path);
  std::cout << r.text;
  if (const char* j = std::getenv("CITYLOD_CRACKS_JSON")) std::ofstream(j) << r.json.dump(2) << "\n";
  EXPECT_TRUE(r.cracksOk);
  EXPECT_TRUE(r.errorOk);
}

// ---- honest geometric error: `citylod inspect --check-error` (issue 6 item 2) ------------------

TEST(Cracks, InspectCheckErrorCatchesUnderDeclaredAndIncreases) {
  // A leaf holds a 3 m spike the root lacks: the root is close to the leaves (root -> leaves
  // ~0), but the leaves are 3 m from the root. Declaring 0.5 m is dishonest.
  auto spike = [](double x, double y) { return x == 5.0 && y == 5.0 ? 3.0 : 0.0; };
  const Mesh a = gridMesh(0, 0, 10, 20, spike), b = gridMesh(10, 0, 10, 20, flat);
  const Mesh root = merged(gridMesh(0, 0, 10, 5, flat), gridMesh(10, 0, 10, 5, flat));
  const auto dishonest = writeTileset("underdeclared", root, a, b, 0.5, 0, false);
  const InspectReport r = inspectAny(dishonest, InspectOptions{true, 5000});
  EXPECT_EQ(r.exitCode, 1) << r.text;
  ASSERT_TRUE(r.json.contains("checkError")) << r.text;
  EXPECT_EQ(r.json["checkError"]["dishonest"], 1) << r.text;
  EXPECT_NE(r.text.find("DISHONEST depth 0"), std::string::npos) << r.text;
  const auto& lvl = r.json["checkError"]["levels"][0];
  EXPECT_EQ(lvl["depth"], 0);
  EXPECT_NEAR(lvl["measuredMax"].get<double>(), 3.0, 1e-3) << r.text;
  EXPECT_NEAR(lvl["declaredMax"].get<double>(), 0.5, 1e-9);
  // The same through the CLI: exit code 1.
  const std::string bin = std::string(CITYLOD_BIN_DIR) + "/citylod";
  EXPECT_NE(std::system((bin + " inspect --check-error " + dishonest + " > /dev/null").c_str()), 0);
  // Declaring 3.2 m is honest.
  const auto honest = writeTileset("overdeclared", root, a, b, 3.2, 0, false);
  const InspectReport ok = inspectAny(honest, InspectOptions{true, 5000});
  EXPECT_EQ(ok.exitCode, 0) << ok.text;
  EXPECT_EQ(ok.json["checkError"]["dishonest"], 0);
  EXPECT_EQ(std::system((bin + " inspect --check-error " + honest + " > /dev/null").c_str()), 0);
  // A child declaring more than its parent fails even when every node is honest.
  const Mesh aa = gridMesh(0, 0, 10, 20, flat);
  const auto increase = writeTileset("increase", merged(aa, b), aa, b, 1.0, 0.5, true);
  {  // The exporter keeps errors monotone: edit the root's down to 0.2 by hand.
    nlohmann::json ts;
    std::ifstream(increase) >> ts;
    ts["root"]["geometricError"] = 0.2;
    std::ofstream(increase) << ts.dump(2);
  }
  const InspectReport inc = inspectAny(increase, InspectOptions{true, 5000});
  EXPECT_EQ(inc.json["checkError"]["dishonest"], 0) << inc.text;
  EXPECT_EQ(inc.json["checkError"]["increases"], 2) << inc.text;
  EXPECT_EQ(inc.exitCode, 1) << inc.text;
  // Without --check-error, nothing is measured and inspect succeeds.
  EXPECT_EQ(inspectAny(dishonest).exitCode, 0);
  EXPECT_FALSE(inspectAny(dishonest).json.contains("checkError"));
}

// Production5, cropped to three adjacent tiles (symlinks) and built end to end: every rebuilt
// node's declared geometricError covers the sampled Hausdorff distance to the leaves below it
// (both ways, measured by tools/cracks, independent of the LOD stage's own Embree sampler), and
// no child declares more than its parent.
TEST(Cracks, Production5CropErrorsAreHonestAndMonotone) {
  const fs::path data = fs::path(CITYLOD_DATA_DIR) / "cc-osgb-production5";
  if (!fs::exists(data / "metadata.xml")) GTEST_SKIP() << "no " << data;
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "cracks" / "p5crop";
  fs::remove_all(dir);
  fs::create_directories(dir / "in" / "Data");
  fs::create_symlink(data / "metadata.xml", dir / "in" / "metadata.xml");
  for (const char* t : {"Tile_+000_+013", "Tile_+000_+014", "Tile_+000_+015"})
    fs::create_directory_symlink(data / "Data" / t, dir / "in" / "Data" / t);
  const std::string bin = std::string(CITYLOD_BIN_DIR) + "/citylod";
  ASSERT_EQ(std::system((bin + " build " + (dir / "in").string() + " " + (dir / "out").string() + " > " +
                         (dir / "build.log").string() + " 2>&1").c_str()), 0)
      << "see " << (dir / "build.log");
  cracks::CracksOptions o;
  o.errorSamples = 20000;
  const auto r = cracks::runCracks((dir / "out" / "tileset.json").string(), o);
  std::cout << r.text;
  std::ofstream(dir / "cracks.json") << r.json.dump(2) << "\n";
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.text;
  ASSERT_GE(r.errors.size(), 2u) << "at least two rebuilt levels\n" << r.text;
  for (const auto& e : r.errors) {
    EXPECT_FALSE(e.flagged) << e.tile << ": declared " << e.declared << " m < measured " << e.measured() << " m";
    EXPECT_GT(e.leaves, 0u);
    EXPECT_GT(e.measured(), 0.0) << "a simplified node is never exactly the input";
  }
  EXPECT_EQ(r.errorFlagged, 0u) << r.text;
  EXPECT_EQ(r.errorIncreases, 0u) << r.text;
  EXPECT_TRUE(r.errorOk);
  // The CLI agrees (exit 0).
  EXPECT_EQ(std::system((bin + " inspect --check-error " + (dir / "out").string() + " > " + (dir / "inspect.txt").string())
                            .c_str()),
            0);
}

// Folds: the share of a tile's area whose triangles face against the leaves' closest triangle.
// A root equal to its leaves has none; with one half's triangles turned over, about half.
TEST(Cracks, FoldedAreaIsMeasured) {
  const Mesh a = gridMesh(0, 0, 10, 20, wavy), b = gridMesh(10, 0, 10, 20, wavy);
  const auto same = cracks::runCracks(writeTileset("folds-none", merged(a, b), a, b, 1.0, 0, false));
  ASSERT_EQ(same.errors.size(), 1u) << same.text;
  EXPECT_EQ(same.errors[0].folded, 0u) << same.text;
  EXPECT_GT(same.errors[0].foldSamples, 10000u);
  Mesh turned = b;
  for (std::size_t t = 0; t < turned.triangleCount(); ++t) std::swap(turned.indices[3 * t + 1], turned.indices[3 * t + 2]);
  const auto r = cracks::runCracks(writeTileset("folds-half", merged(a, turned), a, b, 1.0, 0, false));
  ASSERT_EQ(r.errors.size(), 1u) << r.text;
  const double share = double(r.errors[0].folded) / double(r.errors[0].foldSamples);
  EXPECT_NEAR(share, 0.5, 0.03) << r.text;
  EXPECT_NE(r.text.find("% of the area"), std::string::npos) << r.text;  // "folded x% of the area"
  ASSERT_TRUE(r.json["perDepth"][0].contains("foldedFraction")) << r.json.dump();
  EXPECT_NEAR(r.json["perDepth"][0]["foldedFraction"].get<double>(), share, 1e-12);
  EXPECT_TRUE(r.errorOk) << "a measurement, not a check";
}
