// End-to-end tests: run the citylod CLI on the real productions of ../shared/data and
// validate every tileset with the project's own 3D Tiles checks and with the Khronos
// gltf-validator (on the glb files and on their Draco-decoded twins).
#include <gtest/gtest.h>

#include "tests/common/run_command.h"

#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "tools/check/check.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

const fs::path kData = CITYLOD_DATA_DIR;
const fs::path kTmp = fs::path(CITYLOD_TEST_TMP) / "cli";
const fs::path kBin = fs::path(CITYLOD_BIN_DIR) / "citylod";
const fs::path kSrc = CITYLOD_SOURCE_DIR;

using citylod::test_support::CmdResult;
using citylod::test_support::q;
using citylod::test_support::run;

json readJson(const fs::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}

/// Our checks (zero errors) plus gltf-validator on the contents and their decoded twins.
void expectValid(const fs::path& tileset, std::size_t minDepth) {
  citylod::TilesetCheckOptions o;
  o.writeDecodedTo = (tileset.parent_path() / "_decoded").string();
  const auto rep = citylod::checkTileset(tileset.string(), o);
  EXPECT_FALSE(rep.diagnostics.hasErrors()) << rep.diagnostics.summary();
  EXPECT_GE(std::size_t(rep.depth), minDepth);
  EXPECT_GT(rep.contents, 0u);
  if (!fs::exists(kSrc / "node_modules" / "gltf-validator")) {
    ADD_FAILURE() << "gltf-validator is not installed: run ./run deps (npm ci)";
    return;
  }
  const CmdResult v = run("node " + q(kSrc / "tools/check/validate_gltf.mjs") + " " + q(tileset.parent_path()));
  EXPECT_EQ(v.code, 0) << v.out;
}

/// Longitude/latitude (degrees) of a root transform's translation (WGS84).
std::array<double, 2> lonLat(const json& transform) {
  const double x = transform[12], y = transform[13], z = transform[14];
  const double a = 6378137.0, f = 1 / 298.257223563, e2 = f * (2 - f);
  const double lon = std::atan2(y, x), p = std::hypot(x, y);
  double lat = std::atan2(z, p * (1 - e2));
  for (int i = 0; i < 5; ++i) {
    const double n = a / std::sqrt(1 - e2 * std::sin(lat) * std::sin(lat));
    lat = std::atan2(z + e2 * n * std::sin(lat), p);
  }
  return {lon * 180 / M_PI, lat * 180 / M_PI};
}

}  // namespace

class Cli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { fs::create_directories(kTmp); }
};

TEST_F(Cli, BuildsProduction5AsGeoreferencedValidTileset) {
  const fs::path out = kTmp / "p5";
  fs::remove_all(out);
  const CmdResult r = run(q(kBin) + " build " + q(kData / "cc-osgb-production5") + " " + q(out) + " --memory 2GiB");
  ASSERT_EQ(r.code, 0) << r.out;
  const json ts = readJson(out / "tileset.json");
  ASSERT_TRUE(ts["root"].contains("transform"));
  const auto ll = lonLat(ts["root"]["transform"]);
  EXPECT_NEAR(ll[0], 113.38, 0.01) << "longitude from the WKT's own parameters, not its EPSG code";
  EXPECT_NEAR(ll[1], 22.495, 0.01);
  const json rep = readJson(out / "report.json");
  EXPECT_GE(rep["levels"].size(), 4u) << rep["levels"].dump();
  EXPECT_EQ(rep["input"]["tiles"], 6);
  EXPECT_TRUE(rep["failures"].empty()) << rep["failures"].dump();
  EXPECT_LE(rep["peak_in_flight_bytes"].get<std::size_t>(), rep["budget_bytes"].get<std::size_t>());
  expectValid(out / "tileset.json", 4);

  // Resume: a second run skips every finished item and rewrites the same tileset.
  const std::string before = [&] { std::ifstream in(out / "tileset.json"); std::stringstream s; s << in.rdbuf(); return s.str(); }();
  const CmdResult again = run(q(kBin) + " build " + q(kData / "cc-osgb-production5") + " " + q(out) + " --memory 2GiB");
  ASSERT_EQ(again.code, 0) << again.out;
  const json rep2 = readJson(out / "report.json");
  for (const auto& st : rep2["stages"]) EXPECT_EQ(st["items"], 0) << st.dump();
  std::ifstream in(out / "tileset.json");
  std::stringstream s;
  s << in.rdbuf();
  EXPECT_EQ(s.str(), before);

  // inspect prints per-level counts for the input and the output.
  const CmdResult ii = run(q(kBin) + " inspect " + q(kData / "cc-osgb-production5"));
  ASSERT_EQ(ii.code, 0) << ii.out;
  EXPECT_NE(ii.out.find("282642"), std::string::npos) << "L19 triangle total of SOURCE.md:\n" << ii.out;
  const CmdResult io = run(q(kBin) + " inspect --json " + q(out));
  ASSERT_EQ(io.code, 0) << io.out;
  EXPECT_GE(json::parse(io.out)["levels"].size(), 4u);
}

TEST_F(Cli, ConvertsProduction5AsIs) {
  const fs::path out = kTmp / "p5-convert";
  fs::remove_all(out);
  const CmdResult r = run(q(kBin) + " convert " + q(kData / "cc-osgb-production5") + " " + q(out));
  ASSERT_EQ(r.code, 0) << r.out;
  expectValid(out / "tileset.json", 6);
  const CmdResult io = run(q(kBin) + " inspect --json " + q(out));
  ASSERT_EQ(io.code, 0) << io.out;
  const json lv = json::parse(io.out)["levels"];
  std::uint64_t tris = 0;
  for (const auto& l : lv) tris += l["triangles"].get<std::uint64_t>();
  // Every level of SOURCE.md, as is; the exporter drops only triangles with a repeated index.
  const std::uint64_t source = 20922u + 29004u + 46360u + 80034u + 150939u + 282642u;
  EXPECT_LE(tris, source);
  EXPECT_GE(tris, source - source / 5000) << "at most 0.02% degenerate triangles dropped";
}

TEST_F(Cli, BuildsHelsinkiPly) {
  const fs::path out = kTmp / "helsinki";
  fs::remove_all(out);
  const CmdResult r = run(q(kBin) + " build " + q(kData / "helsinki-sum-tile" / "tiny_test_c.ply") + " " + q(out));
  ASSERT_EQ(r.code, 0) << r.out;
  expectValid(out / "tileset.json", 1);
}

TEST_F(Cli, BuildsMars3dTiles) {
  const fs::path out = kTmp / "mars";
  fs::remove_all(out);
  const CmdResult r = run(q(kBin) + " build " + q(kData / "mars-jpl-landform-3dtiles" / "tileset.json") + " " + q(out));
  ASSERT_EQ(r.code, 0) << r.out;
  const json rep = readJson(out / "report.json");
  EXPECT_EQ(rep["input"]["tiles"], 220);
  expectValid(out / "tileset.json", 3);
}

TEST_F(Cli, BuildsSyntheticCity) {
  const fs::path city = kTmp / "synth-city", out = kTmp / "synth-out";
  fs::remove_all(city);
  fs::remove_all(out);
  CmdResult r = run(q(kBin) + " synth " + q(city) + " --tiles-x 3 --tiles-y 2 --seed 3 --texture-size 512");
  ASSERT_EQ(r.code, 0) << r.out;
  r = run(q(kBin) + " build " + q(city) + " " + q(out));
  ASSERT_EQ(r.code, 0) << r.out;
  expectValid(out / "tileset.json", 3);
}

TEST_F(Cli, BadTileIsReportedAndTheOthersAreBuilt) {
  // A copy of production5 (symlinks) with one L19 file truncated.
  const fs::path in = kTmp / "p5-broken", out = kTmp / "p5-broken-out";
  fs::remove_all(in);
  fs::remove_all(out);
  const fs::path src = kData / "cc-osgb-production5";
  fs::path victim;
  fs::create_directories(in);
  for (const auto& e : fs::recursive_directory_iterator(src)) {
    const fs::path rel = fs::relative(e.path(), src);
    if (e.is_directory()) {
      fs::create_directories(in / rel);
      continue;
    }
    if (victim.empty() && rel.string().find("Tile_+000_+014_L19") != std::string::npos) {
      victim = in / rel;
      std::ifstream f(e.path(), std::ios::binary);
      std::vector<char> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
      std::ofstream o(victim, std::ios::binary);
      o.write(bytes.data(), std::streamsize(bytes.size() / 3));
      continue;
    }
    fs::create_symlink(e.path(), in / rel);
  }
  ASSERT_FALSE(victim.empty());
  const CmdResult r = run(q(kBin) + " build " + q(in) + " " + q(out));
  EXPECT_EQ(r.code, 1) << "exit code says a tile failed\n" << r.out;
  EXPECT_NE(r.out.find(victim.filename().string()), std::string::npos) << "the diagnostic names the file\n" << r.out;
  const json rep = readJson(out / "report.json");
  ASSERT_EQ(rep["failures"].size(), 1u) << rep["failures"].dump();
  EXPECT_EQ(rep["failures"][0]["stage"], "ingest");
  EXPECT_NE(rep["failures"][0]["message"].get<std::string>().find(victim.filename().string()), std::string::npos);
  expectValid(out / "tileset.json", 4);
  const auto chk = citylod::checkTileset((out / "tileset.json").string(), {});
  EXPECT_GT(chk.contents, 5u) << "the other five tiles and their parents were built";
}

TEST_F(Cli, BadObjTilesAreReportedAndTheOthersAreBuilt) {
  // A synthetic city with one OBJ whose face indices are out of range and one tile whose
  // texture is missing; the run reports both, by file, and builds the other four tiles.
  const fs::path city = kTmp / "synth-bad", out = kTmp / "synth-bad-out";
  fs::remove_all(city);
  fs::remove_all(out);
  CmdResult r = run(q(kBin) + " synth " + q(city) + " --tiles-x 3 --tiles-y 2 --seed 4 --texture-size 256");
  ASSERT_EQ(r.code, 0) << r.out;
  const fs::path badObj = city / "Data/Tile_+001_+000/Tile_+001_+000.obj";
  const fs::path goneJpg = city / "Data/Tile_+002_+001/Tile_+002_+001_0.jpg";
  ASSERT_TRUE(fs::exists(badObj));
  ASSERT_TRUE(fs::remove(goneJpg));
  std::ofstream(badObj, std::ios::app) << "f 999999/1 2/2 3/3\n";
  r = run(q(kBin) + " build " + q(city) + " " + q(out));
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_NE(r.out.find("Tile_+001_+000.obj"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("Tile_+002_+001_0.jpg"), std::string::npos) << r.out;
  const json rep = readJson(out / "report.json");
  ASSERT_EQ(rep["failures"].size(), 2u) << rep["failures"].dump();
  expectValid(out / "tileset.json", 2);
  EXPECT_EQ(rep["levels"].back()["nodes"], 4) << "the four good leaves were built: " << rep["levels"].dump();
}

TEST_F(Cli, ConfigFileRunWritesB3dmAndResolvedConfig) {
  const fs::path city = kTmp / "synth-b3dm", out = kTmp / "synth-b3dm-out", cfg = kTmp / "b3dm.yaml";
  fs::remove_all(city);
  fs::remove_all(out);
  CmdResult r = run(q(kBin) + " synth " + q(city) + " --tiles-x 2 --tiles-y 2 --seed 5 --texture-size 256");
  ASSERT_EQ(r.code, 0) << r.out;
  std::ofstream(cfg) << "input: synth-b3dm\noutput: synth-b3dm-out\nbudget: {memory: 256MiB, threads: 2}\n"
                        "export: {b3dm: true}\ntrace: synth-b3dm-out/trace.json\n";
  r = run(q(kBin) + " build -c " + q(cfg));
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_TRUE(fs::exists(out / "config.resolved.yaml"));
  const json ts = readJson(out / "tileset.json");
  EXPECT_EQ(ts["asset"]["version"], "1.0");
  bool sawB3dm = false;
  for (const auto& e : fs::recursive_directory_iterator(out))
    if (e.path().extension() == ".b3dm") sawB3dm = true;
  EXPECT_TRUE(sawB3dm);
  const auto chk = citylod::checkTileset((out / "tileset.json").string(), {});
  EXPECT_FALSE(chk.diagnostics.hasErrors()) << chk.diagnostics.summary();
  const json trace = readJson(out / "trace.json");
  ASSERT_TRUE(trace.contains("traceEvents"));
  std::size_t items = 0;
  for (const auto& e : trace["traceEvents"]) {
    const std::string ph = e.value("ph", "");
    EXPECT_TRUE(ph == "X" || ph == "M" || ph == "C") << "work items, thread names, memory counters: " << e.dump();
    if (ph != "X") continue;
    ++items;
    EXPECT_GE(e["dur"].get<double>(), 0.0);
  }
  EXPECT_GT(items, 8u) << "one event per work item";
}

TEST_F(Cli, ConfigErrorsNameTheirPlace) {
  fs::create_directories(kTmp);
  const fs::path cfg = kTmp / "bad.yaml";
  std::ofstream(cfg) << "input: x\noutput: y\nlod:\n  targte_ratio: 0.5\n";
  const CmdResult r = run(q(kBin) + " build -c " + q(cfg));
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("bad.yaml:4:3: lod.targte_ratio: unknown key"), std::string::npos) << r.out;
}

// Command-line errors exit 2 as README "Exit codes" says (CLI11's own codes are 104-109);
// --help and --version exit 0.
TEST(CliArgs, ErrorsExit2HelpAndVersionExit0) {
  const CmdResult v = run(q(kBin) + " --version");
  EXPECT_EQ(v.code, 0) << v.out;
  EXPECT_NE(v.out.find("citylod 0."), std::string::npos) << v.out;
  EXPECT_EQ(run(q(kBin) + " --help").code, 0);
  EXPECT_EQ(run(q(kBin) + " build --help").code, 0);
  for (const char* bad : {" build --no-such-flag", " no-such-command", " build --threads many a b",
                          " inspect", " compare onlyone"}) {
    const CmdResult r = run(q(kBin) + bad);
    EXPECT_EQ(r.code, 2) << "citylod" << bad << ":\n" << r.out;
  }
}

// Issue 22 item 6: a missing input is named before anything is created; an output that cannot
// be written says so; a complete rerun says there is nothing to do; a key given twice is an error.
TEST(CliArgs, MissingInputUnwritableOutputNothingToDo) {
  const fs::path dir = kTmp / "args";
  fs::remove_all(dir);
  fs::create_directories(dir);
  CmdResult r = run(q(kBin) + " build " + q(dir / "no-such-production") + " " + q(dir / "out"));
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("no such file or folder: " + (dir / "no-such-production").string()), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(dir / "out")) << "nothing is created for a missing input";

  r = run(q(kBin) + " synth " + q(dir / "city") + " --tiles-x 2 --tiles-y 1 --seed 2 --texture-size 64");
  ASSERT_EQ(r.code, 0) << r.out;
  // An output folder below a regular file cannot be created.
  std::ofstream(dir / "a-file") << "x";
  r = run(q(kBin) + " build " + q(dir / "city") + " " + q(dir / "a-file" / "out"));
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("cannot create the output folder " + (dir / "a-file" / "out").string()), std::string::npos)
      << r.out;

  r = run(q(kBin) + " build " + q(dir / "city") + " " + q(dir / "out") + " --threads 2");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_EQ(r.out.find("nothing to do"), std::string::npos) << r.out;
  r = run(q(kBin) + " build " + q(dir / "city") + " " + q(dir / "out") + " --threads 2");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("nothing to do: " + (dir / "out").string() + " is up to date"), std::string::npos) << r.out;

  std::ofstream(dir / "twice.yaml") << "input: city\noutput: out\nlod:\n  jpeg_quality: 70\n  jpeg_quality: 75\n";
  r = run(q(kBin) + " build -c " + q(dir / "twice.yaml"));
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("twice.yaml:5:3: lod.jpeg_quality: key given twice (first on line 4)"), std::string::npos) << r.out;
}
