// export.rebake_leaves (issue 20 item 2): a leaf re-atlased from its own textures keeps its picture
// (texture fidelity against the leaf as read), never has more page texels, and a build with it
// reruns like any other option: switched on or off on a finished build, the output equals a fresh one.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include <nlohmann/json.hpp>
#include <spdlog/sinks/null_sink.h>
#include <spdlog/spdlog.h>

#include "engine/config.h"
#include "engine/pipeline.h"
#include "stages/ingest/ingest.h"
#include "stages/lod/lod.h"
#include "stages/retexture/retexture.h"
#include "tools/synth/synth.h"

namespace fs = std::filesystem;

namespace {

std::string readFile(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::map<std::string, std::string> outputFiles(const fs::path& out) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(out / "tiles"))
    if (e.is_regular_file()) files[fs::relative(e.path(), out).string()] = readFile(e.path());
  files["tileset.json"] = readFile(out / "tileset.json");
  return files;
}

fs::path synthCity(const std::string& name) {
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / name;
  fs::remove_all(dir);
  citylod::SynthOptions so;
  so.tilesX = 2;
  so.tilesY = 2;
  so.groundCells = 24;
  so.textureSize = 512;
  so.buildingsPerTile = 3;
  so.seed = 11;
  EXPECT_FALSE(citylod::synthesizeCity((dir / "city").string(), so).hasErrors());
  return dir;
}

}  // namespace

TEST(RebakeLeaves, KeepsThePictureWithNoMoreTexels) {
  const fs::path dir = synthCity("rebake-leaf");
  citylod::IngestOptions io;
  const auto plan = citylod::planInput((dir / "city").string(), io);
  ASSERT_FALSE(plan.sources.empty());
  const auto tile = citylod::readTile(plan.sources.front(), plan, io);
  ASSERT_FALSE(tile.diagnostics.hasErrors()) << tile.diagnostics.summary();
  const citylod::Mesh& leaf = tile.mesh;
  std::uint64_t before = 0;
  for (const auto& t : leaf.textures) before += std::uint64_t(t.width) * t.height;

  citylod::LodOptions lo;
  lo.jpegQuality = 85;  // export.jpeg_quality, as the build passes it
  citylod::Diagnostics d;
  citylod::LodResult::Atlas atlas;
  const citylod::Mesh again = citylod::rebakeLeaf(leaf, lo, d, &atlas);
  EXPECT_FALSE(d.hasErrors()) << d.summary();
  EXPECT_TRUE(again.validate().empty()) << again.validate();
  EXPECT_EQ(again.triangleCount(), leaf.triangleCount());
  EXPECT_EQ(again.doubleSided, leaf.doubleSided);
  std::uint64_t after = 0;
  for (const auto& t : again.textures) after += std::uint64_t(t.width) * t.height;
  EXPECT_GT(after, 0u);
  EXPECT_LE(after, before);
  EXPECT_EQ(atlas.texels, after);
  EXPECT_GT(atlas.charts, 0u);
  // The picture: colours on the re-atlased leaf against the leaf as read (same surface). The
  // synthetic atlases are noise-like and 75% used: 29.6 dB at JPEG 85 (29.2 at 80, 30.0 at 95).
  const auto f = citylod::measureTextureFidelity(again, leaf);
  EXPECT_FALSE(f.diagnostics.hasErrors()) << f.diagnostics.summary();
  EXPECT_GT(f.psnr, 28.0) << "rmse " << f.rmse << " texels " << before << " -> " << after << " coverage " << atlas.coverage << " net " << atlas.net;
  EXPECT_LT(f.meanDistance, 1e-6);
  // Deterministic.
  citylod::Diagnostics d2;
  const citylod::Mesh third = citylod::rebakeLeaf(leaf, lo, d2);
  ASSERT_EQ(third.textures.size(), again.textures.size());
  for (std::size_t i = 0; i < third.textures.size(); ++i) EXPECT_EQ(third.textures[i].bytes, again.textures[i].bytes);
  EXPECT_EQ(third.uvs, again.uvs);
}

TEST(RebakeLeaves, SwitchedOnAndOffOnAFinishedBuildEqualsFresh) {
  const fs::path dir = synthCity("rebake-build");
  auto log = std::make_shared<spdlog::logger>("rebake-test", std::make_shared<spdlog::sinks::null_sink_mt>());
  auto build = [&](const std::string& out, bool rebake) {
    const std::string yaml = "input: " + (dir / "city").string() + "\noutput: " + (dir / out).string() +
                             "\nbudget:\n  threads: 2\nexport:\n  rebake_leaves: " + (rebake ? "true" : "false") + "\n";
    const auto cfg = citylod::parseConfig(yaml, out + ".yaml", dir.string());
    const auto s = citylod::runBuild(cfg, log);
    EXPECT_TRUE(s.ok);
    return nlohmann::json::parse(readFile(dir / out / "report.json"));
  };
  build("off", false);
  const auto on = build("on", true);
  const auto& r = on["rebake_leaves"];
  ASSERT_TRUE(r.is_object()) << on.dump();
  EXPECT_EQ(r["leaves"].size(), 4u);  // every leaf, also one merged into a parent's tile
  EXPECT_LE(r["texels"].get<std::uint64_t>(), r["texels_before"].get<std::uint64_t>());
  EXPECT_NE(outputFiles(dir / "on"), outputFiles(dir / "off"));
  // The "off" build switched on: equals the fresh "on"; and back.
  build("off", true);
  EXPECT_EQ(outputFiles(dir / "off"), outputFiles(dir / "on"));
  build("on", false);
  build("fresh-off", false);
  EXPECT_EQ(outputFiles(dir / "on"), outputFiles(dir / "fresh-off"));
}
