// `citylod inspect` and `citylod build` agree (issue 21 acceptance): for every test input (the
// OSGB layout variants, a production5 crop, a PLY, a 3D Tiles set with a content the reader
// rejects), the triangles inspect says build reads equal the triangles build's ingest stage
// stored (report.json), and inspect's per-level listing counts what the readers read. Also the
// command line of the georeference: no metadata.xml without --srs / --origin exits 2 saying so;
// --height-offset moves the tileset's root transform by as much along the up axis; --vertical
// egm96 reports the undulation.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>

#include <nlohmann/json.hpp>

#include "tests/common/run_command.h"

namespace fs = std::filesystem;
using nlohmann::json;
using citylod::test_support::run;

namespace {
const fs::path kBin = fs::path(CITYLOD_BIN_DIR) / "citylod";
const fs::path kData = fs::path(CITYLOD_DATA_DIR);
const fs::path kP5 = kData / "cc-osgb-production5";
const char* kOrigin = " --origin 22.49514,113.37999,0";

fs::path tmpDir(const std::string& name) {
  const fs::path d = fs::path(CITYLOD_TEST_TMP) / "inspect_agree" / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

void copyRoot(const std::string& t, const fs::path& to) {
  fs::create_directories(to.parent_path());
  fs::copy_file(kP5 / "Data" / t / (t + ".osgb"), to, fs::copy_options::overwrite_existing);
}

/// tmpDir(name) / "in", created.
fs::path inDir(const std::string& name) {
  const fs::path d = tmpDir(name) / "in";
  fs::create_directories(d);
  return d;
}

json readJson(const fs::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}

struct Agreement {
  std::uint64_t inspectTriangles = 0, inspectFailed = 0, inspectLevelTriangles = 0, inspectLevelFailed = 0;
  std::uint64_t buildTriangles = 0, buildLeafTriangles = 0, buildFailures = 0;
  int buildCode = -1;
};

/// inspect --json on `input`, then build [ingest] of it into `out`; the figures of both.
Agreement inspectAndBuild(const fs::path& input, const fs::path& out, const std::string& buildFlags = "") {
  Agreement a;
  const auto ins = run(kBin.string() + " inspect --json '" + input.string() + "' 2>/dev/null");
  EXPECT_EQ(ins.code, 0) << ins.out;
  const json ij = json::parse(ins.out, nullptr, false);
  EXPECT_FALSE(ij.is_discarded()) << ins.out;
  if (ij.is_discarded()) return a;
  a.inspectTriangles = ij["ingest"]["triangles"].get<std::uint64_t>();
  a.inspectFailed = ij["ingest"]["failed"].get<std::uint64_t>();
  for (const auto& l : ij["levels"]) {
    a.inspectLevelTriangles += l["triangles"].get<std::uint64_t>();
    a.inspectLevelFailed += l["failed"].get<std::uint64_t>();
  }
  fs::remove_all(out);
  fs::create_directories(out);
  std::ofstream(out.string() + ".yaml") << "input: '" << input.string() << "'\noutput: '" << out.string()
                                        << "'\npipeline: [ingest]\n";
  const auto b = run(kBin.string() + " build -c '" + out.string() + ".yaml'" + buildFlags);
  a.buildCode = b.code;
  if (!fs::exists(out / "report.json")) {
    ADD_FAILURE() << "no report: " << b.out;
    return a;
  }
  const json r = readJson(out / "report.json");
  for (const auto& s : r["stages"])
    if (s["name"] == "ingest") a.buildTriangles = s["triangles"].get<std::uint64_t>();
  for (const auto& l : r["levels"]) a.buildLeafTriangles += l["triangles"].get<std::uint64_t>();
  a.buildFailures = r["failures"].size();
  return a;
}

void expectAgree(const Agreement& a, bool levelsAreWhatBuildReads = true) {
  EXPECT_GT(a.buildTriangles, 0u);
  EXPECT_EQ(a.inspectTriangles, a.buildTriangles) << "inspect says build reads, build's ingest stage stored";
  // (report.json `levels` is not compared: only the triangles that ingest read.)
  EXPECT_GT(a.buildLeafTriangles, 0u);
  EXPECT_EQ(a.inspectFailed, a.buildFailures);
  if (levelsAreWhatBuildReads) {
    EXPECT_EQ(a.inspectLevelTriangles, a.inspectTriangles);
  }
}
}  // namespace

TEST(InspectAgrees, SequentialTileNamesWithoutMetadata) {
  const fs::path d = inDir("seq");
  const char* tiles[] = {"Tile_+000_+012", "Tile_+000_+013", "Tile_+000_+014"};
  const char* names[] = {"Tile_1", "Tile_5", "Tile_11"};
  for (int i = 0; i < 3; ++i) copyRoot(tiles[i], d / "Data" / names[i] / (std::string(names[i]) + ".osgb"));
  const Agreement a = inspectAndBuild(d, d.parent_path() / "out", kOrigin);
  EXPECT_EQ(a.buildCode, 0);
  expectAgree(a, false);  // inspect's levels: the OSGB pyramid as stored (before repair)
  EXPECT_GT(a.inspectLevelTriangles, 0u);
}

TEST(InspectAgrees, FlatFolderAndLowerCaseNames) {
  const fs::path flat = inDir("flat");
  copyRoot("Tile_+000_+015", flat / "x.osgb");
  copyRoot("Tile_+000_+016", flat / "y.osgb");
  Agreement a = inspectAndBuild(flat, flat.parent_path() / "out", kOrigin);
  EXPECT_EQ(a.buildCode, 0);
  expectAgree(a, false);

  const fs::path lower = inDir("lower");
  fs::copy_file(kP5 / "metadata.xml", lower / "metadata.xml");
  copyRoot("Tile_+000_+016", lower / "tile_0_16" / "tile_0_16.osgb");
  copyRoot("Tile_+000_+017", lower / "tile_0_17" / "tile_0_17.osgb");
  a = inspectAndBuild(lower, lower.parent_path() / "out");
  EXPECT_EQ(a.buildCode, 0);
  expectAgree(a, false);
}

TEST(InspectAgrees, TileFolderWithoutRootFile) {
  // The case inspect read 0 triangles from: no <tile>.osgb, only finest-level files.
  const fs::path d = inDir("noroot");
  fs::copy_file(kP5 / "metadata.xml", d / "metadata.xml");
  fs::create_directories(d / "Data" / "Tile_+000_+015");
  for (const char* f : {"Tile_+000_+015_L19_0uuuu3.osgb", "Tile_+000_+015_L19_0uuuu6.osgb"})
    fs::copy_file(kP5 / "Data" / "Tile_+000_+015" / f, d / "Data" / "Tile_+000_+015" / f);
  const Agreement a = inspectAndBuild(d, d.parent_path() / "out");
  EXPECT_EQ(a.buildCode, 0);
  expectAgree(a, false);
  EXPECT_GT(a.inspectLevelTriangles, 0u) << "the pyramid listing reads the folder's files too";
}

TEST(InspectAgrees, Production5Crop) {
  // One tile whole (its L19 is the input) and one tile's root file alone.
  const fs::path d = inDir("p5crop");
  fs::copy_file(kP5 / "metadata.xml", d / "metadata.xml");
  fs::create_directories(d / "Data" / "Tile_+000_+013");
  for (const auto& f : fs::directory_iterator(kP5 / "Data" / "Tile_+000_+013"))
    fs::create_symlink(f.path(), d / "Data" / "Tile_+000_+013" / f.path().filename());
  copyRoot("Tile_+000_+014", d / "Data" / "Tile_+000_+014" / "Tile_+000_+014.osgb");
  const Agreement a = inspectAndBuild(d, d.parent_path() / "out");
  EXPECT_EQ(a.buildCode, 0);
  expectAgree(a, false);
  EXPECT_GT(a.buildTriangles, 38807u) << "Tile_+000_+013's L19 (SOURCE.md: 38,807) plus a root";
}

TEST(InspectAgrees, Ply) {
  const fs::path ply = kData / "helsinki-sum-tile";
  if (!fs::exists(ply)) GTEST_SKIP() << "no " << ply;
  fs::path file;
  for (const auto& f : fs::directory_iterator(ply))
    if (f.path().extension() == ".ply") file = f.path();
  ASSERT_FALSE(file.empty());
  const Agreement a = inspectAndBuild(file, tmpDir("ply") / "out");
  EXPECT_EQ(a.buildCode, 0);
  expectAgree(a);
}

TEST(InspectAgrees, TilesetWithARejectedContent) {
  // A crop of the Mars set (tile "0" and its subtree), one leaf replaced by a point cloud's
  // bytes under its .b3dm name: the 3D Tiles reader rejects it, in build and in inspect alike.
  const fs::path mars = kData / "mars-jpl-landform-3dtiles";
  if (!fs::exists(mars / "tileset.json")) GTEST_SKIP() << "no " << mars;
  const fs::path d = inDir("tileset");
  json ts = readJson(mars / "tileset.json");
  json sub = ts["root"]["children"][0];
  sub["transform"] = ts["root"].value("transform", json::array({1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1}));
  std::vector<std::string> leaves;
  std::function<void(const json&)> copyContents = [&](const json& t) {
    const std::string uri = t["content"].value("uri", t["content"].value("url", ""));
    if (!uri.empty()) fs::copy_file(mars / uri, d / uri);
    if (!t.contains("children") || t["children"].empty()) leaves.push_back(uri);
    for (const auto& c : t.value("children", json::array())) copyContents(c);
  };
  copyContents(sub);
  ASSERT_GE(leaves.size(), 4u);
  // The rejected one: a .pnts header and body under the leaf's .b3dm name.
  {
    std::ofstream o(d / leaves[1], std::ios::binary | std::ios::trunc);
    const std::string ftJson = R"({"POINTS_LENGTH":1,"POSITION":{"byteOffset":0}})" "    ";
    std::vector<std::uint8_t> b(28, 0);
    const std::uint32_t total = std::uint32_t(28 + ftJson.size() + 12);
    auto put = [&](std::size_t at, std::uint32_t v) {
      for (int i = 0; i < 4; ++i) b[at + std::size_t(i)] = std::uint8_t(v >> (8 * i));
    };
    std::memcpy(b.data(), "pnts", 4);
    put(4, 1);
    put(8, total);
    put(12, std::uint32_t(ftJson.size()));
    put(16, 12);
    o.write(reinterpret_cast<const char*>(b.data()), std::streamsize(b.size()));
    o << ftJson;
    o.write("\0\0\0\0\0\0\0\0\0\0\0\0", 12);
  }
  json out = {{"asset", ts["asset"]}, {"geometricError", ts["geometricError"]}, {"root", sub}};
  std::ofstream(d / "tileset.json") << out.dump(1);
  const Agreement a = inspectAndBuild(d / "tileset.json", d.parent_path() / "out");
  EXPECT_EQ(a.buildCode, 1) << "one tile failed, the others built";
  EXPECT_EQ(a.buildFailures, 1u);
  expectAgree(a, false);  // inspect's levels: every depth of the tileset, not the leaves only
  EXPECT_EQ(a.inspectLevelFailed, 1u) << "the per-depth listing rejects the same content";
}

// ---- the georeference on the command line -----------------------------------------------------

TEST(GeorefCli, NoMetadataWithoutSrsOrOriginExits2SayingSo) {
  const fs::path d = inDir("nometa");
  copyRoot("Tile_+000_+012", d / "Data" / "Tile_1" / "Tile_1.osgb");
  const auto r = run(kBin.string() + " build '" + d.string() + "' '" + (d.parent_path() / "out").string() + "'");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("no metadata.xml"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("--srs"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("--origin LAT,LON,H"), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(d.parent_path() / "out" / "tileset.json"));
  const auto bad = run(kBin.string() + " build '" + d.string() + "' '" + (d.parent_path() / "out").string() +
                       "' --origin 22.5");
  EXPECT_EQ(bad.code, 2) << bad.out;
  EXPECT_NE(bad.out.find("--origin"), std::string::npos) << bad.out;
}

TEST(GeorefCli, HeightOffsetShiftsTheRootTransformAndEgm96IsReported) {
  const fs::path in = inDir("heights");
  const fs::path base = in.parent_path();
  fs::copy_file(kP5 / "metadata.xml", in / "metadata.xml");
  copyRoot("Tile_+000_+012", in / "Data" / "Tile_+000_+012" / "Tile_+000_+012.osgb");
  copyRoot("Tile_+000_+013", in / "Data" / "Tile_+000_+013" / "Tile_+000_+013.osgb");
  auto build = [&](const std::string& name, const std::string& flags) {
    const fs::path out = base / name;
    std::ofstream(out.string() + ".yaml") << "input: '" << in.string() << "'\noutput: '" << out.string()
                                          << "'\npipeline: [ingest, export]\n";
    const auto r = run(kBin.string() + " build -c '" + out.string() + ".yaml'" + flags);
    EXPECT_EQ(r.code, 0) << r.out;
    return std::make_pair(readJson(out / "tileset.json")["root"]["transform"], readJson(out / "report.json"));
  };
  const auto [t0, r0] = build("plain", "");
  const auto [t1, r1] = build("offset", " --height-offset 25");
  const auto [t2, r2] = build("egm96", " --vertical egm96 --height-offset 25");
  ASSERT_EQ(t0.size(), 16u);
  ASSERT_EQ(t1.size(), 16u);
  const double up[3] = {t0[8].get<double>(), t0[9].get<double>(), t0[10].get<double>()};
  const json plain = t0;  // a copy: clang before 16 cannot capture a structured binding
  auto along = [&](const json& t) {
    double a = 0, rest = 0;
    for (int i = 0; i < 3; ++i) a += (t[12 + i].get<double>() - plain[12 + i].get<double>()) * up[i];
    for (int i = 0; i < 3; ++i) {
      const double r = t[12 + i].get<double>() - plain[12 + i].get<double>() - a * up[i];
      rest += r * r;
    }
    EXPECT_LT(std::sqrt(rest), 1e-6) << "the move is along the origin's up axis";
    return a;
  };
  EXPECT_NEAR(along(t1), 25.0, 1e-6);
  EXPECT_NEAR(along(t2), 25.0 - 5.3715, 0.005);  // EGM96 N at 22.49514 N 113.37999 E: cs2cs -5.3715
  EXPECT_EQ(r0["georeference"]["vertical_datum"], "ellipsoidal");
  EXPECT_EQ(r0["georeference"]["geoid_undulation"].get<double>(), 0.0);
  EXPECT_EQ(r1["georeference"]["height_offset"].get<double>(), 25.0);
  EXPECT_EQ(r2["georeference"]["vertical_datum"], "egm96");
  EXPECT_NEAR(r2["georeference"]["geoid_undulation"].get<double>(), -5.3715, 0.005);
  EXPECT_NEAR(r2["georeference"]["height"].get<double>() - r0["georeference"]["height"].get<double>(), 25 - 5.3715, 0.005);
}
