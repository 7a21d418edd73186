// checkTileset: passes what export writes, and catches each injected violation.
#include "tools/check/check.h"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <functional>

#include <nlohmann/json.hpp>

#include "stages/export/export.h"
#include "stages/export/glb.h"
#include "tests/export/fixtures.h"

namespace citylod {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace citylod::testing;

/// A fresh folder under the test tmp dir, named after the running test.
fs::path freshDir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const fs::path d = fs::path(CITYLOD_TEST_TMP) / "check" / (std::string(info->test_suite_name()) + "." + info->name());
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

/// Exports a 3-level tree into `dir` (tileset.json + content): root over [0,80]^2, four
/// children over the quadrants, two grandchildren under child 0. Returns the triangle total.
std::size_t exportTree(const fs::path& dir, const ExportOptions& o, bool georeferenced = true) {
  struct Spec {
    TileKey key;
    double x0, y0, size, error;
    int n;
  };
  const std::vector<Spec> specs = {
      {{0, 0, 0}, 0, 0, 80, 8, 2},   {{1, 0, 0}, 0, 0, 40, 4, 3},  {{1, 1, 0}, 40, 0, 40, 4, 3},
      {{1, 0, 1}, 0, 40, 40, 4, 3},  {{1, 1, 1}, 40, 40, 40, 4, 3}, {{2, 0, 0}, 0, 0, 20, 0, 4},
      {{2, 1, 0}, 20, 0, 20, 0, 4}};
  std::vector<NodeInfo> nodes;
  std::size_t triangles = 0;
  for (const auto& s : specs) {
    const Mesh m = makeGrid(s.x0, s.y0, 100.0 - 10 * s.key.level, s.size, s.n);
    Diagnostics d;
    const auto bytes = encodeNode(m, o, d);
    EXPECT_FALSE(d.hasErrors()) << d.summary();
    writeFile(dir / contentPath(s.key, o), bytes);
    nodes.push_back(nodeFor(s.key, m, s.error));
    triangles += m.triangleCount();
  }
  // Subtree bounds: each node's box grows by its descendants'.
  for (auto& n : nodes)
    for (const auto& other : nodes)
      if (other.key.level > n.key.level && (other.key.x >> (other.key.level - n.key.level)) == n.key.x &&
          (other.key.y >> (other.key.level - n.key.level)) == n.key.y)
        n.subtreeBounds.extend(other.contentBounds);
  Georeference g;
  if (georeferenced) {
    g.valid = true;
    g.ecefFromLocal = enuToEcef(108.95, 34.27, 410.0);
  }
  writeText(dir / "tileset.json", buildTilesetJson(nodes, g, o));
  return triangles;
}

void editJson(const fs::path& p, const std::function<void(json&)>& edit) {
  json j = json::parse(readText(p));
  edit(j);
  writeText(p, j.dump(2));
}

bool hasErrorContaining(const TilesetCheckReport& r, const std::string& text) {
  for (const auto& d : r.diagnostics.items)
    if (d.severity == Severity::Error && d.message.find(text) != std::string::npos) return true;
  return false;
}

TEST(Check, ExportedGlbTilesetHasNoIssues) {
  const fs::path dir = freshDir();
  const std::size_t triangles = exportTree(dir, ExportOptions{});
  const auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(r.diagnostics.items.empty()) << r.diagnostics.summary();
  EXPECT_EQ(r.tiles, 7u);
  EXPECT_EQ(r.contents, 7u);
  EXPECT_EQ(r.triangles, triangles);
  EXPECT_EQ(r.depth, 3);
}

TEST(Check, ExportedB3dmTilesetHasNoIssues) {
  const fs::path dir = freshDir();
  ExportOptions o;
  o.b3dm = true;
  const std::size_t triangles = exportTree(dir, o, false);
  const auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(r.diagnostics.items.empty()) << r.diagnostics.summary();
  EXPECT_EQ(r.contents, 7u);
  EXPECT_EQ(r.triangles, triangles);
}

TEST(Check, MissingContentFileIsAnError) {
  const fs::path dir = freshDir();
  exportTree(dir, ExportOptions{});
  fs::remove(dir / "tiles/L2/L2_1_0.glb");
  const auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(hasErrorContaining(r, "does not exist")) << r.diagnostics.summary();
}

TEST(Check, ChildGeometricErrorLargerThanParentIsAnError) {
  const fs::path dir = freshDir();
  exportTree(dir, ExportOptions{});
  editJson(dir / "tileset.json", [](json& j) { j["root"]["children"][0]["children"][1]["geometricError"] = 5.0; });
  const auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(hasErrorContaining(r, "larger than its parent")) << r.diagnostics.summary();
}

TEST(Check, NegativeGeometricErrorIsAnError) {
  const fs::path dir = freshDir();
  exportTree(dir, ExportOptions{});
  editJson(dir / "tileset.json", [](json& j) { j["root"]["children"][0]["children"][1]["geometricError"] = -1.0; });
  const auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(hasErrorContaining(r, "negative")) << r.diagnostics.summary();
}

TEST(Check, VerticesOutsideTheTileBoxAreAnError) {
  const fs::path dir = freshDir();
  exportTree(dir, ExportOptions{});
  // A leaf whose box is flattened to half its height (still inside its parent) and whose
  // content box is gone: only the vertex test can notice.
  editJson(dir / "tileset.json", [](json& j) {
    json& leaf = j["root"]["children"][0]["children"][0];
    leaf["content"].erase("boundingVolume");
    leaf["boundingVolume"]["box"][11] = leaf["boundingVolume"]["box"][11].get<double>() * 0.5;
  });
  const auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(hasErrorContaining(r, "vertices lie outside the tile bounding volume")) << r.diagnostics.summary();
  EXPECT_EQ(r.diagnostics.items.size(), 1u) << r.diagnostics.summary();
}

TEST(Check, VerticesOutsideTheContentBoxAreAnError) {
  const fs::path dir = freshDir();
  exportTree(dir, ExportOptions{});
  editJson(dir / "tileset.json", [](json& j) {
    json& box = j["root"]["children"][1]["content"]["boundingVolume"]["box"];
    box[3] = box[3].get<double>() * 0.9;
  });
  const auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(hasErrorContaining(r, "vertices lie outside the content bounding volume")) << r.diagnostics.summary();
}

TEST(Check, ChildBoxOutsideItsParentIsAnError) {
  const fs::path dir = freshDir();
  exportTree(dir, ExportOptions{});
  editJson(dir / "tileset.json", [](json& j) {
    json& box = j["root"]["children"][2]["boundingVolume"]["box"];
    box[7] = box[7].get<double>() * 3;  // grows north beyond the root
  });
  const auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(hasErrorContaining(r, "not inside its parent's bounding volume")) << r.diagnostics.summary();
}

TEST(Check, TruncatedGlbIsAnError) {
  const fs::path dir = freshDir();
  exportTree(dir, ExportOptions{});
  const fs::path f = dir / "tiles/L1/L1_1_1.glb";
  auto bytes = readFile(f);
  bytes.resize(bytes.size() / 2);
  writeFile(f, bytes);
  const auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(hasErrorContaining(r, "differs from the file size")) << r.diagnostics.summary();
}

TEST(Check, TruncatedB3dmIsAnError) {
  const fs::path dir = freshDir();
  ExportOptions o;
  o.b3dm = true;
  exportTree(dir, o);
  const fs::path f = dir / "tiles/L1/L1_1_1.b3dm";
  auto bytes = readFile(f);
  bytes.resize(bytes.size() - 16);
  writeFile(f, bytes);
  const auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(hasErrorContaining(r, "b3dm byteLength")) << r.diagnostics.summary();
}

TEST(Check, PositionMinMaxNotMatchingTheDataIsAnError) {
  const fs::path dir = freshDir();
  ExportOptions o;
  o.draco = false;
  exportTree(dir, o);
  const fs::path f = dir / "tiles/L0/L0_0_0.glb";
  const auto bytes = readFile(f);
  GlbView v;
  std::string err;
  ASSERT_TRUE(parseGlb(bytes.data(), bytes.size(), v, err)) << err;
  json g = json::parse(v.json);
  g["accessors"][0]["max"][0] = g["accessors"][0]["max"][0].get<double>() + 0.5;
  writeFile(f, writeGlb(g.dump(), std::vector<std::uint8_t>(v.bin, v.bin + v.binSize)));
  const auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(hasErrorContaining(r, "min/max")) << r.diagnostics.summary();
}

TEST(Check, MalformedBoundingVolumesAreErrors) {
  const fs::path dir = freshDir();
  exportTree(dir, ExportOptions{});
  editJson(dir / "tileset.json", [](json& j) {
    j["root"]["children"][0]["boundingVolume"]["box"].erase(11);
    j["root"]["children"][1]["boundingVolume"] = {{"sphere", {0, 0, 0, -1}}};
    j["root"]["children"][2]["boundingVolume"] = {{"region", {0.1, 0.6, 0.2, 0.5, 0, 10}}};
    j["root"]["children"][3]["boundingVolume"] = json::object();
  });
  const auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(hasErrorContaining(r, "box must be an array of 12")) << r.diagnostics.summary();
  EXPECT_TRUE(hasErrorContaining(r, "radius is negative")) << r.diagnostics.summary();
  EXPECT_TRUE(hasErrorContaining(r, "south is greater than north")) << r.diagnostics.summary();
  EXPECT_TRUE(hasErrorContaining(r, "none of box, region, sphere")) << r.diagnostics.summary();
}

TEST(Check, RefineIsRequiredOnTheRootAndMustBeValid) {
  const fs::path dir = freshDir();
  exportTree(dir, ExportOptions{});
  editJson(dir / "tileset.json", [](json& j) { j["root"].erase("refine"); });
  auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(hasErrorContaining(r, "refine is required")) << r.diagnostics.summary();
  editJson(dir / "tileset.json", [](json& j) { j["root"]["children"][0]["refine"] = "MERGE"; j["root"]["refine"] = "ADD"; });
  r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(hasErrorContaining(r, "refine must be")) << r.diagnostics.summary();
  EXPECT_FALSE(hasErrorContaining(r, "refine is required"));
}

TEST(Check, RequiredTopLevelPropertiesAreChecked) {
  const fs::path dir = freshDir();
  exportTree(dir, ExportOptions{});
  editJson(dir / "tileset.json", [](json& j) {
    j.erase("asset");
    j.erase("geometricError");
    j["root"]["children"][1].erase("geometricError");
    j["root"]["children"][3].erase("boundingVolume");
  });
  const auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(hasErrorContaining(r, "asset.version is required")) << r.diagnostics.summary();
  EXPECT_TRUE(hasErrorContaining(r, "root.children[1]: geometricError is required")) << r.diagnostics.summary();
  EXPECT_TRUE(hasErrorContaining(r, "root.children[3]: boundingVolume is required")) << r.diagnostics.summary();
  EXPECT_TRUE(hasErrorContaining(r, "geometricError is required and must be a finite number"));
}

TEST(Check, ExternalTilesetsAreFollowed) {
  const fs::path dir = freshDir();
  exportTree(dir / "part", ExportOptions{}, false);
  const json inner = json::parse(readText(dir / "part/tileset.json"));
  json outer;
  outer["asset"]["version"] = "1.1";
  outer["geometricError"] = 1000.0;
  outer["root"]["boundingVolume"] = inner["root"]["boundingVolume"];
  outer["root"]["geometricError"] = 100.0;
  outer["root"]["refine"] = "REPLACE";
  outer["root"]["content"]["uri"] = "part/tileset.json";
  writeText(dir / "tileset.json", outer.dump(2));
  auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(r.diagnostics.items.empty()) << r.diagnostics.summary();
  EXPECT_EQ(r.tiles, 8u);
  EXPECT_EQ(r.contents, 7u);
  EXPECT_EQ(r.depth, 4);
  // The external root's error may not exceed the referring tile's.
  editJson(dir / "tileset.json", [](json& j) { j["root"]["geometricError"] = 1.0; });
  r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(hasErrorContaining(r, "larger than its parent")) << r.diagnostics.summary();
}

// ---- gltf-validator -------------------------------------------------------------------------

bool haveValidator() {
  return fs::exists(fs::path(CITYLOD_SOURCE_DIR) / "node_modules/gltf-validator/package.json") &&
         std::system("node --version > /dev/null 2>&1") == 0;
}

int runValidator(const std::string& args, const fs::path& log) {
  const std::string cmd = "cd '" + std::string(CITYLOD_SOURCE_DIR) + "' && node tools/check/validate_gltf.mjs " + args +
                          " > '" + log.string() + "' 2>&1";
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

TEST(Check, ExportAndDecodedTwinsPassTheGltfValidator) {
  if (!haveValidator()) GTEST_SKIP() << "node or node_modules/gltf-validator missing (run npm ci)";
  const fs::path dir = freshDir();
  const std::size_t triangles = exportTree(dir / "out", ExportOptions{});
  TilesetCheckOptions o;
  o.writeDecodedTo = (dir / "decoded").string();
  const auto r = checkTileset((dir / "out/tileset.json").string(), o);
  ASSERT_TRUE(r.diagnostics.items.empty()) << r.diagnostics.summary();
  ASSERT_TRUE(fs::exists(dir / "decoded/tiles/L2/L2_1_0.glb"));
  // The twins are plain glTF: no Draco left.
  const auto twin = readFile(dir / "decoded/tiles/L2/L2_1_0.glb");
  EXPECT_EQ(std::string(twin.begin(), twin.end()).find("KHR_draco_mesh_compression"), std::string::npos);
  // The twins hold the same geometry: the tileset checks against them too.
  fs::copy_file(dir / "out/tileset.json", dir / "decoded/tileset.json");
  const auto rt = checkTileset((dir / "decoded/tileset.json").string(), TilesetCheckOptions{});
  EXPECT_TRUE(rt.diagnostics.items.empty()) << rt.diagnostics.summary();
  EXPECT_EQ(rt.triangles, triangles);

  const fs::path log = dir / "validator.log";
  const int rc = runValidator("'" + (dir / "out").string() + "' '" + (dir / "decoded").string() + "'", log);
  EXPECT_EQ(rc, 0) << readText(log);
  const std::string text = readText(log);
  EXPECT_NE(text.find("14 files, 0 failing; 0 errors, 0 warnings"), std::string::npos) << text;
}

TEST(Check, WebpExportPassesTheGltfValidator) {
  if (!haveValidator()) GTEST_SKIP() << "node or node_modules/gltf-validator missing (run npm ci)";
  if (!cv::haveImageWriter(".webp")) GTEST_SKIP() << "OpenCV built without WebP";
  const fs::path dir = freshDir();
  ExportOptions eo;
  eo.imageFormat = "webp";
  exportTree(dir / "out", eo);
  TilesetCheckOptions o;
  o.writeDecodedTo = (dir / "decoded").string();
  ASSERT_TRUE(checkTileset((dir / "out/tileset.json").string(), o).diagnostics.items.empty());
  const fs::path log = dir / "validator.log";
  EXPECT_EQ(runValidator("'" + dir.string() + "'", log), 0) << readText(log);
}

TEST(Check, ValidatorScriptFailsOnAnInvalidGlb) {
  if (!haveValidator()) GTEST_SKIP() << "node or node_modules/gltf-validator missing (run npm ci)";
  const fs::path dir = freshDir();
  ExportOptions o;
  o.draco = false;
  const Mesh m = makeGrid(0.0, 0.0, 0.0, 8.0, 2);
  Diagnostics d;
  const auto bytes = encodeNode(m, o, d);
  GlbView v;
  std::string err;
  ASSERT_TRUE(parseGlb(bytes.data(), bytes.size(), v, err)) << err;
  json g = json::parse(v.json);
  g["accessors"][0]["max"][1] = 1000.0;  // ACCESSOR_MAX_MISMATCH
  writeFile(dir / "bad.glb", writeGlb(g.dump(), std::vector<std::uint8_t>(v.bin, v.bin + v.binSize)));
  const fs::path log = dir / "validator.log";
  EXPECT_EQ(runValidator("'" + dir.string() + "'", log), 1) << readText(log);
  EXPECT_NE(readText(log).find("ACCESSOR_MAX_MISMATCH"), std::string::npos) << readText(log);
}


// Issue 21: a tileset in which no tile has content passes every per-tile rule, and a viewer
// shows nothing: an error.
TEST(Check, TilesetWithoutAnyContentIsAnError) {
  const fs::path dir = freshDir();
  exportTree(dir, ExportOptions{});
  std::function<void(json&)> strip = [&](json& t) {
    t.erase("content");
    if (t.contains("children"))
      for (auto& c : t["children"]) strip(c);
  };
  editJson(dir / "tileset.json", [&](json& j) { strip(j["root"]); });
  const auto r = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  EXPECT_EQ(r.contents, 0u);
  EXPECT_TRUE(hasErrorContaining(r, "no tile has content")) << r.diagnostics.summary();
  // A lone root without content (what an empty build would have written).
  writeText(dir / "tileset.json",
            R"({"asset":{"version":"1.1"},"geometricError":0,"root":{"boundingVolume":{"box":[0,0,0,1,0,0,0,1,0,0,0,1]},)"
            R"("geometricError":0,"refine":"REPLACE"}})");
  const auto lone = checkTileset((dir / "tileset.json").string(), TilesetCheckOptions{});
  ASSERT_EQ(lone.diagnostics.items.size(), 1u) << lone.diagnostics.summary();
  EXPECT_TRUE(hasErrorContaining(lone, "no tile has content")) << lone.diagnostics.summary();
}

}  // namespace
}  // namespace citylod
