// The bad-input catalogue of issue 8 (stages/ingest/README.md has the table): one case per kind
// of bad input, each built from real or synthetic data in the test, each asserting that the
// diagnostic names the file and the problem and that the tile fails (or is repaired, and the
// repair is reported). The Whole* cases run `citylod build` and check that the other tiles are
// built, the failures are in report.json and the exit code is 1.
#include <gtest/gtest.h>

#include "tests/common/run_command.h"

#include <osg/Geode>
#include <osg/Geometry>
#include <osg/PagedLOD>
#include <osgDB/Options>
#include <osgDB/WriteFile>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <regex>
#include <set>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "stages/gltf/glb.h"
#include "stages/ingest/ingest.h"
#include "stages/ingest/jpeg_check.h"
#include "stages/ingest/mesh_repair.h"
#include "stages/ingest/osgb/osgb_file.h"
#include "stages/ingest/tiles3d/content.h"
#include "tools/synth/synth.h"

namespace fs = std::filesystem;
using namespace citylod;

namespace {

const fs::path kData = CITYLOD_DATA_DIR;
const fs::path kP5 = kData / "cc-osgb-production5";
const fs::path kBin = fs::path(CITYLOD_BIN_DIR) / "citylod";

fs::path tmpDir(const std::string& name) {
  const fs::path d = fs::path(CITYLOD_TEST_TMP) / "badinput" / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

std::string readText(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}
void writeText(const fs::path& p, const std::string& s) {
  fs::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << s;
}

/// A small synthetic OBJ production: tiles Tile_+00X_+000, X = 0..n-1.
fs::path synthCity(const fs::path& dir, int tiles) {
  SynthOptions o;
  o.tilesX = tiles;
  o.tilesY = 1;
  o.groundCells = 6;
  o.textureSize = 128;
  o.buildingsPerTile = 2;
  o.seed = 11;
  o.threads = 1;
  const Diagnostics d = synthesizeCity(dir.string(), o);
  EXPECT_FALSE(d.hasErrors()) << d.summary();
  return dir;
}
fs::path tileDir(const fs::path& city, int x) { return city / "Data" / synthTileName(x, 0); }
fs::path tileObj(const fs::path& city, int x) { return tileDir(city, x) / (synthTileName(x, 0) + ".obj"); }
fs::path tileJpg(const fs::path& city, int x) { return tileDir(city, x) / (synthTileName(x, 0) + "_0.jpg"); }

/// True when some diagnostic of `severity` names `file` and its message contains `what`.
bool has(const Diagnostics& d, Severity severity, const fs::path& file, const std::string& what) {
  for (const auto& i : d.items)
    if (i.severity == severity && fs::path(i.file) == file && i.message.find(what) != std::string::npos) return true;
  return false;
}

struct TileRead {
  IngestPlan plan;
  IngestResult result;
};
/// Plans `input` and reads the source named `tile`.
TileRead readOne(const fs::path& input, const std::string& tile, const IngestOptions& o = {}) {
  TileRead t;
  t.plan = planInput(input.string(), o);
  EXPECT_FALSE(t.plan.diagnostics.hasErrors()) << t.plan.diagnostics.summary();
  for (const auto& s : t.plan.sources)
    if (s.name == tile) t.result = readTile(s, t.plan, o);
  return t;
}

/// Replaces the first line starting with `prefix` by `line` (or appends when prefix is empty).
void editObj(const fs::path& obj, const std::string& prefix, const std::string& line) {
  std::string s = readText(obj);
  if (prefix.empty()) {
    s += line + "\n";
  } else {
    const std::size_t p = s.find("\n" + prefix);
    ASSERT_NE(p, std::string::npos) << prefix;
    const std::size_t e = s.find('\n', p + 1);
    s.replace(p + 1, e - p - 1, line);
  }
  writeText(obj, s);
}

/// Drops every line of `obj` starting with `prefix`.
void dropLines(const fs::path& obj, const std::string& prefix) {
  std::istringstream in(readText(obj));
  std::string out, line;
  while (std::getline(in, line))
    if (line.rfind(prefix, 0) != 0) out += line + "\n";
  writeText(obj, out);
}

using citylod::test_support::CmdResult;
using citylod::test_support::q;
using citylod::test_support::run;

/// Copies the root files of production5's tiles `tiles` (their L15 children absent: the root
/// file is the finest level) with metadata.xml into `dir`.
fs::path rootOnlyProduction(const fs::path& dir, const std::vector<std::string>& tiles) {
  fs::create_directories(dir / "Data");
  fs::copy_file(kP5 / "metadata.xml", dir / "metadata.xml");
  for (const auto& t : tiles) {
    fs::create_directories(dir / "Data" / t);
    fs::copy_file(kP5 / "Data" / t / (t + ".osgb"), dir / "Data" / t / (t + ".osgb"));
    fs::permissions(dir / "Data" / t / (t + ".osgb"), fs::perms::owner_read | fs::perms::owner_write);
  }
  return dir;
}

}  // namespace

// ---- OSGB ---------------------------------------------------------------------------------

TEST(BadInput, TruncatedOsgbFailsTheTileNamingTheFile) {
  const fs::path prod = rootOnlyProduction(tmpDir("osgb_truncated"), {"Tile_+000_+012"});
  const fs::path f = prod / "Data/Tile_+000_+012/Tile_+000_+012.osgb";
  const std::string bytes = readText(f);
  for (double frac : {0.0, 0.01, 0.3, 0.9, 0.999}) {
    SCOPED_TRACE(frac);
    writeText(f, bytes.substr(0, std::size_t(double(bytes.size()) * frac)));
    const IngestOptions o;
    const IngestPlan plan = planInput(prod.string(), o);
    ASSERT_EQ(plan.sources.size(), 1u) << "a tile whose root file cannot be read is still planned (by its name)";
    const IngestResult r = readTile(plan.sources[0], plan, o);
    EXPECT_TRUE(r.diagnostics.hasErrors());
    bool named = false;
    for (const auto& d : r.diagnostics.items) named = named || (d.severity == Severity::Error && fs::path(d.file) == f);
    EXPECT_TRUE(named) << r.diagnostics.summary();
    EXPECT_EQ(r.mesh.triangleCount(), 0u);
  }
}

TEST(BadInput, CorruptedOsgbHeaderFailsTheTileNamingTheFile) {
  // Corruption of the header (magic, version); of the scene graph and the embedded JPEGs: the
  // next tests.
  const fs::path prod = rootOnlyProduction(tmpDir("osgb_corrupt"), {"Tile_+000_+013"});
  const fs::path f = prod / "Data/Tile_+000_+013/Tile_+000_+013.osgb";
  const std::string bytes = readText(f);
  for (std::size_t at : {std::size_t(0), std::size_t(4), std::size_t(8)}) {
    SCOPED_TRACE(at);
    std::string bad = bytes;
    for (std::size_t i = at; i < at + 4; ++i) bad[i] = char(0xA5);
    writeText(f, bad);
    const IngestOptions o;
    const IngestPlan plan = planInput(prod.string(), o);
    ASSERT_EQ(plan.sources.size(), 1u);
    const IngestResult r = readTile(plan.sources[0], plan, o);
    EXPECT_TRUE(r.diagnostics.hasErrors());
    bool named = false;
    for (const auto& d : r.diagnostics.items) named = named || (d.severity == Severity::Error && fs::path(d.file) == f);
    EXPECT_TRUE(named) << r.diagnostics.summary();
  }
}

// Regressions (tests/fuzz/known_failures/osgb): timeout-*: a corrupted string length inside the
// scene graph made OpenSceneGraph's own binary iterator resize a std::string to gigabytes (a 10 s
// fuzzer timeout, minutes outside the fuzzer); our bounds-checked iterator (osgb_stream.h) fails
// the file at the length. crash-5d09*: a header type word outside OSG's enum (UBSan); crash-64a0*:
// an image id naming a PagedLOD (OSG static_casts it to osg::Image); crash-4ec5*: a node id naming
// its own ancestor (a cycle: stack overflow); slow-unit-*: a DrawArrays count of billions.
TEST(BadInput, OsgbKnownFuzzFailuresFailFastNamingTheFile) {
  const fs::path known = fs::path(CITYLOD_SOURCE_DIR) / "tests/fuzz/known_failures/osgb";
  std::vector<fs::path> inputs;
  for (const auto& e : fs::directory_iterator(known)) inputs.push_back(e.path());
  ASSERT_FALSE(inputs.empty());
  const fs::path dir = tmpDir("osgb_known_failures");
  for (const auto& in : inputs) {
    SCOPED_TRACE(in.filename().string());
    const fs::path f = dir / "Tile_+000_+000.osgb";
    fs::copy_file(in, f, fs::copy_options::overwrite_existing);
    osgb::FileContent c;
    Diagnostics d;
    const auto t0 = std::chrono::steady_clock::now();
    const bool ok = osgb::readFile(f.string(), c, d);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    EXPECT_LT(s, 1.0) << "reading took " << s << " s";
    EXPECT_FALSE(ok);
    const bool timeout = in.filename().string().rfind("timeout-", 0) == 0;
    EXPECT_TRUE(has(d, Severity::Error, f, timeout ? "OpenSceneGraph cannot read the file: corrupt OSG binary: string of" : ""))
        << d.summary();
  }
}

// Scene-graph corruption: 4-byte words all through a real root file (structure, arrays,
// embedded JPEG) overwritten with huge, negative and zero counts. Every read ends quickly,
// and either fails naming the file or yields a valid mesh; the string, count and array cases
// must be among the failures.
TEST(BadInput, CorruptedOsgbSceneGraphFailsFastOrReadsValid) {
  const fs::path src = kP5 / "Data/Tile_+000_+013/Tile_+000_+013.osgb";
  const std::string bytes = readText(src);
  ASSERT_GT(bytes.size(), 4096u);
  const fs::path f = tmpDir("osgb_scene_corrupt") / "Tile_+000_+013.osgb";
  std::size_t failed = 0, read = 0;
  double worst = 0;
  // Dense over the first 2 KiB (header, class names, counts), then a stride over the rest.
  std::vector<std::size_t> at;
  for (std::size_t i = 20; i < 2048; i += 12) at.push_back(i);
  for (std::size_t i = 2048; i + 4 < bytes.size(); i += bytes.size() / 40) at.push_back(i);
  for (std::size_t pos : at)
    for (std::uint32_t v : {0x7fffffffu, 0xffffffffu, 0x00ffffffu, 0u}) {
      std::string bad = bytes;
      std::memcpy(bad.data() + pos, &v, 4);
      writeText(f, bad);
      osgb::FileContent c;
      Diagnostics d;
      const auto t0 = std::chrono::steady_clock::now();
      const bool ok = osgb::readFile(f.string(), c, d);
      worst = std::max(worst, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      if (ok) {
        ++read;
        EXPECT_EQ(c.mesh.validate(), "") << "byte " << pos << " value " << v;
      } else {
        ++failed;
        bool named = false;
        for (const auto& i : d.items) named = named || (i.severity == Severity::Error && fs::path(i.file) == f);
        EXPECT_TRUE(named) << "byte " << pos << " value " << v << ": " << d.summary();
      }
    }
  EXPECT_LT(worst, 2.0) << "slowest corrupted read " << worst << " s";
  EXPECT_GT(failed, at.size()) << "failed " << failed << ", read " << read;
  std::printf("corrupted osgb: %zu reads failed, %zu read, slowest %.3f s\n", failed, read, worst);
}

TEST(BadInput, OsgbEmbeddedJpegThatFailsToDecodeFailsTheTile) {
  const fs::path prod = rootOnlyProduction(tmpDir("osgb_jpeg"), {"Tile_+000_+014"});
  const fs::path f = prod / "Data/Tile_+000_+014/Tile_+000_+014.osgb";
  std::string bytes = readText(f);
  const auto jpegs = osgb::findEmbeddedJpegs(bytes);
  ASSERT_FALSE(jpegs.empty());
  // Zero a run of entropy-coded data in the middle of the first JPEG (markers stay intact).
  const auto& j = jpegs.front();
  for (std::size_t i = j.offset + j.size / 2; i < j.offset + j.size / 2 + 256; ++i) bytes[i] = 0;
  writeText(f, bytes);
  const TileRead t = readOne(prod, "Tile_+000_+014");
  EXPECT_TRUE(has(t.result.diagnostics, Severity::Error, f, "cannot be decoded")) << t.result.diagnostics.summary();
  EXPECT_EQ(t.result.mesh.triangleCount(), 0u);
}

namespace {
/// An OSGB tile written by OpenSceneGraph itself (not ContextCapture): a PagedLOD with an
/// inline Geode and one child file; `triangles` = 0 makes the inline geometry empty.
void writeOsgTile(const fs::path& file, int triangles, const std::string& childFile,
                  const std::string& osgOptions = "") {
  osg::ref_ptr<osg::PagedLOD> lod = new osg::PagedLOD;
  osg::ref_ptr<osg::Geode> geode = new osg::Geode;
  if (triangles > 0) {
    osg::ref_ptr<osg::Geometry> g = new osg::Geometry;
    osg::ref_ptr<osg::Vec3Array> v = new osg::Vec3Array;
    for (int i = 0; i < triangles; ++i) {
      v->push_back({float(i), 0, 0});
      v->push_back({float(i) + 1, 0, 0});
      v->push_back({float(i), 1, 1});
    }
    g->setVertexArray(v);
    g->addPrimitiveSet(new osg::DrawArrays(GL_TRIANGLES, 0, GLsizei(v->size())));
    geode->addDrawable(g);
  }
  lod->addChild(geode, 0, 1e30f);
  if (!childFile.empty()) lod->setFileName(1, childFile);
  lod->setRange(1, 0, 1);
  lod->setCenterMode(osg::LOD::USER_DEFINED_CENTER);
  lod->setCenter({0, 0, 0});
  lod->setRadius(10);
  fs::create_directories(file.parent_path());
  osg::ref_ptr<osgDB::Options> o = new osgDB::Options(osgOptions);
  ASSERT_TRUE(osgDB::writeNodeFile(*lod, file.string(), o.get()));
}
}  // namespace

// A compressed .osgb (OSG's zlib compressor) is refused by name: OSG would inflate the rest of
// the file with no bound on its size.
TEST(BadInput, CompressedOsgbFailsTheTileNamingTheFile) {
  const fs::path f = tmpDir("osgb_compressed") / "Tile_+000_+000.osgb";
  writeOsgTile(f, 4, "", "Compressor=zlib");
  osgb::FileContent c;
  Diagnostics d;
  EXPECT_FALSE(osgb::readFile(f.string(), c, d));
  EXPECT_TRUE(has(d, Severity::Error, f, "compressed OSG binary files are not supported (compressor \"zlib\")"))
      << d.summary();
  // The same scene uncompressed reads.
  writeOsgTile(f, 4, "");
  osgb::FileContent c2;
  Diagnostics d2;
  EXPECT_TRUE(osgb::readFile(f.string(), c2, d2)) << d2.summary();
  EXPECT_EQ(c2.mesh.triangleCount(), 4u);
}

TEST(BadInput, OsgbFromOtherProducersIsReadOrNamed) {
  const fs::path prod = tmpDir("osgb_other");
  fs::copy_file(kP5 / "metadata.xml", prod / "metadata.xml");
  // 1. written by OSG, not ContextCapture; its one child file is missing (tolerated: normal).
  writeOsgTile(prod / "Data/Tile_+000_+000/Tile_+000_+000.osgb", 4, "Tile_+000_+000_L16_0.osgb");
  // 2. another naming scheme inside a Tile_ folder: no root file, levels named freely.
  writeOsgTile(prod / "Data/Tile_+001_+000/block_level3.osgb", 2, "");
  // 3. an empty root (no geometry, no children).
  writeOsgTile(prod / "Data/Tile_+002_+000/Tile_+002_+000.osgb", 0, "");
  // 4. a folder that is not Tile_<x>_<y> at all: read too, placed by its bounds (issue 21 item 3).
  writeOsgTile(prod / "Data/Block_A/Block_A.osgb", 2, "");
  // 5. a folder without .osgb files: left out, named.
  fs::create_directories(prod / "Data/Tile_+003_+000");

  const IngestOptions o;
  const IngestPlan plan = planInput(prod.string(), o);
  ASSERT_EQ(plan.format, "osgb");
  ASSERT_FALSE(plan.diagnostics.hasErrors()) << plan.diagnostics.summary();
  EXPECT_TRUE(has(plan.diagnostics, Severity::Warning, prod / "Data/Tile_+001_+000/Tile_+001_+000.osgb",
                  "tile root file missing"))
      << plan.diagnostics.summary();
  EXPECT_TRUE(has(plan.diagnostics, Severity::Warning, prod / "Data/Tile_+003_+000", "no .osgb file"))
      << plan.diagnostics.summary();
  ASSERT_EQ(plan.sources.size(), 4u) << plan.diagnostics.summary();
  for (const auto& s : plan.sources) {
    SCOPED_TRACE(s.name);
    const IngestResult r = readTile(s, plan, o);
    if (s.name == "Tile_+002_+000") {
      EXPECT_TRUE(has(r.diagnostics, Severity::Error, s.files.front(), "no triangles")) << r.diagnostics.summary();
    } else {
      EXPECT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
      EXPECT_EQ(r.mesh.triangleCount(), s.name == "Tile_+000_+000" ? 4u : 2u);
    }
  }
}

TEST(BadInput, WholeRunWithABrokenOsgbTileBuildsTheOthersAndExits1) {
  const fs::path dir = tmpDir("osgb_run");
  const fs::path prod = rootOnlyProduction(dir / "in", {"Tile_+000_+012", "Tile_+000_+013"});
  const fs::path bad = prod / "Data/Tile_+000_+013/Tile_+000_+013.osgb";
  const std::string bytes = readText(bad);
  writeText(bad, bytes.substr(0, bytes.size() / 2));
  writeText(dir / "run.yaml", "input: in\noutput: out\nlod:\n  texture: downscale\nexport:\n  draco: false\n");
  const CmdResult r = run(q(kBin) + " build -c " + q(dir / "run.yaml"));
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_NE(r.out.find(bad.string()), std::string::npos) << "the log names the file:\n" << r.out;
  const auto report = nlohmann::json::parse(readText(dir / "out/report.json"));
  ASSERT_EQ(report["failures"].size(), 1u) << report["failures"].dump(1);
  EXPECT_EQ(report["failures"][0]["stage"], "ingest");
  EXPECT_NE(report["failures"][0]["message"].get<std::string>().find(bad.string()), std::string::npos);
  EXPECT_FALSE(report["ok"].get<bool>());
  std::size_t leaves = 0;
  for (const auto& e : fs::recursive_directory_iterator(dir / "out/tiles")) leaves += e.path().extension() == ".glb";
  EXPECT_GE(leaves, 1u) << "the good tile is built";
}

// ---- OBJ ----------------------------------------------------------------------------------

TEST(BadInput, ObjIndexOutOfRangeFailsTheTile) {
  const fs::path city = synthCity(tmpDir("obj_index"), 1);
  editObj(tileObj(city, 0), "", "f 1/1 2/2 99999/3");
  const TileRead t = readOne(city, synthTileName(0, 0));
  EXPECT_TRUE(has(t.result.diagnostics, Severity::Error, tileObj(city, 0), "refers to vertex 99999"))
      << t.result.diagnostics.summary();
  EXPECT_EQ(t.result.mesh.triangleCount(), 0u);
}

TEST(BadInput, ObjMissingMtlFailsTheTile) {
  const fs::path city = synthCity(tmpDir("obj_mtl"), 1);
  fs::remove(tileDir(city, 0) / (synthTileName(0, 0) + ".mtl"));
  const TileRead t = readOne(city, synthTileName(0, 0));
  EXPECT_TRUE(has(t.result.diagnostics, Severity::Error, tileObj(city, 0), "material library missing"))
      << t.result.diagnostics.summary();
  EXPECT_EQ(t.result.mesh.triangleCount(), 0u);
}

TEST(BadInput, ObjMissingTextureFailsTheTile) {
  const fs::path city = synthCity(tmpDir("obj_tex"), 1);
  fs::remove(tileJpg(city, 0));
  const TileRead t = readOne(city, synthTileName(0, 0));
  EXPECT_TRUE(has(t.result.diagnostics, Severity::Error, tileJpg(city, 0), "texture file not found"))
      << t.result.diagnostics.summary();
  EXPECT_EQ(t.result.mesh.triangleCount(), 0u);
}

TEST(BadInput, ObjWithoutVtLinesFailsTheTile) {
  const fs::path city = synthCity(tmpDir("obj_vt"), 1);
  dropLines(tileObj(city, 0), "vt ");
  const TileRead t = readOne(city, synthTileName(0, 0));
  EXPECT_TRUE(has(t.result.diagnostics, Severity::Error, tileObj(city, 0), "texture coordinate"))
      << t.result.diagnostics.summary();
  EXPECT_EQ(t.result.mesh.triangleCount(), 0u);
}

// ---- PLY ----------------------------------------------------------------------------------

TEST(BadInput, PlyWithWrongCountsFailsTheTile) {
  const fs::path dir = tmpDir("ply_counts");
  const std::string ply = readText(kData / "helsinki-sum-tile/tiny_test_c.ply");
  const std::regex vertexCount("element vertex ([0-9]+)"), faceCount("element face ([0-9]+)");
  std::smatch mv, mf;
  ASSERT_TRUE(std::regex_search(ply, mv, vertexCount));
  ASSERT_TRUE(std::regex_search(ply, mf, faceCount));
  const long nv = std::stol(mv[1]), nf = std::stol(mf[1]);
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"more_vertices.ply", std::regex_replace(ply, vertexCount, "element vertex " + std::to_string(nv + 5))},
      {"more_faces.ply", std::regex_replace(ply, faceCount, "element face " + std::to_string(nf + 5))},
      {"huge_count.ply", std::regex_replace(ply, faceCount, "element face 4000000000")},
      {"fewer_vertices.ply", std::regex_replace(ply, vertexCount, "element vertex " + std::to_string(nv / 2))},
  };
  for (const auto& [name, text] : cases) {
    SCOPED_TRACE(name);
    const fs::path p = dir / name;
    writeText(p, text);
    fs::copy_file(kData / "helsinki-sum-tile/Tile_+1990_+2690_0.jpg", dir / "Tile_+1990_+2690_0.jpg",
                  fs::copy_options::skip_existing);
    const IngestOptions o;
    const IngestPlan plan = planInput(p.string(), o);
    if (plan.diagnostics.hasErrors()) {  // found while planning: also fine, if it names the file
      EXPECT_TRUE(has(plan.diagnostics, Severity::Error, p, "")) << plan.diagnostics.summary();
      continue;
    }
    ASSERT_EQ(plan.sources.size(), 1u);
    const IngestResult r = readTile(plan.sources[0], plan, o);
    EXPECT_TRUE(has(r.diagnostics, Severity::Error, p, "")) << r.diagnostics.summary();
    EXPECT_EQ(r.mesh.triangleCount(), 0u);
  }
}

// ---- 3D Tiles contents ------------------------------------------------------------------

TEST(BadInput, B3dmAndGlbWithBadHeadersOrLengthsFail) {
  const fs::path dir = tmpDir("b3dm");
  const std::string real = readText(kData / "mars-jpl-landform-3dtiles/0.b3dm");
  ASSERT_GT(real.size(), 28u);
  auto le32 = [](std::string& s, std::size_t at, std::uint32_t v) {
    for (int i = 0; i < 4; ++i) s[at + std::size_t(i)] = char((v >> (8 * i)) & 0xFF);
  };
  std::uint32_t ftj = 0;
  for (int i = 0; i < 4; ++i) ftj |= std::uint32_t(std::uint8_t(real[12 + std::size_t(i)])) << (8 * i);
  std::uint32_t ftb = 0, btj = 0, btb = 0;
  for (int i = 0; i < 4; ++i) {
    ftb |= std::uint32_t(std::uint8_t(real[16 + std::size_t(i)])) << (8 * i);
    btj |= std::uint32_t(std::uint8_t(real[20 + std::size_t(i)])) << (8 * i);
    btb |= std::uint32_t(std::uint8_t(real[24 + std::size_t(i)])) << (8 * i);
  }
  const std::size_t glbAt = 28 + ftj + ftb + btj + btb;
  ASSERT_EQ(real.substr(glbAt, 4), "glTF");
  std::vector<std::pair<std::string, std::string>> cases;
  {
    std::string s = real;
    s[0] = 'x';
    cases.push_back({"magic.b3dm", s});
  }
  {
    std::string s = real;
    le32(s, 4, 7);
    cases.push_back({"version.b3dm", s});
  }
  {
    std::string s = real;
    le32(s, 8, std::uint32_t(real.size() + 100));
    cases.push_back({"bytelength.b3dm", s});
  }
  {
    std::string s = real;
    le32(s, 12, 0xFFFFFFF0u);
    cases.push_back({"featuretable.b3dm", s});
  }
  {
    std::string s = real;
    le32(s, glbAt + 8, 0x7FFFFFFFu);  // GLB length
    cases.push_back({"glblength.b3dm", s});
  }
  {
    std::string s = real;
    le32(s, glbAt + 12, 0xFFFFFF00u);  // JSON chunk length
    cases.push_back({"chunklength.b3dm", s});
  }
  {
    std::string s = real.substr(glbAt);
    s.resize(s.size() - 9);
    cases.push_back({"truncated.glb", s});
  }
  {
    std::string s = real.substr(glbAt);
    s[glbAt - glbAt + 16] = 'X';  // chunk type of the JSON chunk
    cases.push_back({"chunktype.glb", s});
  }
  for (const auto& [name, bytes] : cases) {
    SCOPED_TRACE(name);
    const fs::path p = dir / name;
    writeText(p, bytes);
    Mesh m;
    Diagnostics d;
    EXPECT_FALSE(tiles3d::readContentFile(p.string(), {}, IngestOptions{}, m, d));
    EXPECT_TRUE(has(d, Severity::Error, p, "")) << d.summary();
  }
}

// ---- images -------------------------------------------------------------------------------

TEST(BadInput, JpegThatFailsToDecodeFailsTheTile) {
  const fs::path city = synthCity(tmpDir("jpeg"), 1);
  const fs::path jpg = tileJpg(city, 0);
  const std::string good = readText(jpg);
  std::uint32_t w = 0, h = 0;
  ASSERT_EQ(checkJpegDecodes(reinterpret_cast<const std::uint8_t*>(good.data()), good.size(), w, h), "");
  EXPECT_EQ(w, 128u);
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"garbage markers in the scan data",
       good.substr(0, good.size() / 2) + std::string(64, '\xFF') + good.substr(good.size() / 2 + 64)},
      {"truncated", good.substr(0, good.size() * 2 / 3)},
      {"header only", good.substr(0, 40)},
  };
  for (const auto& [what, bytes] : cases) {
    SCOPED_TRACE(what);
    writeText(jpg, bytes);
    const TileRead t = readOne(city, synthTileName(0, 0));
    EXPECT_TRUE(has(t.result.diagnostics, Severity::Error, jpg, "")) << t.result.diagnostics.summary();
    EXPECT_EQ(t.result.mesh.triangleCount(), 0u);
  }
}

TEST(BadInput, ImageLargerThanTheConfiguredMaximumFailsTheTile) {
  const fs::path city = synthCity(tmpDir("bigimage"), 1);
  IngestOptions o;
  o.maxTextureSize = 100;  // the synthetic atlas is 128 pixels
  const TileRead t = readOne(city, synthTileName(0, 0), o);
  EXPECT_TRUE(has(t.result.diagnostics, Severity::Error, tileJpg(city, 0), "larger than maxTextureSize 100"))
      << t.result.diagnostics.summary();
  EXPECT_EQ(t.result.mesh.triangleCount(), 0u);
}

// ---- geometry -----------------------------------------------------------------------------

TEST(BadInput, NanAndInfiniteCoordinatesFailTheTile) {
  for (const std::string v : {"nan", "inf", "-inf", "1e999"}) {
    SCOPED_TRACE(v);
    const fs::path city = synthCity(tmpDir("nan_" + v), 1);
    editObj(tileObj(city, 0), "v ", "v 1 " + v + " 2");
    const TileRead t = readOne(city, synthTileName(0, 0));
    EXPECT_TRUE(has(t.result.diagnostics, Severity::Error, tileObj(city, 0), "vertex")) << t.result.diagnostics.summary();
    EXPECT_EQ(t.result.mesh.triangleCount(), 0u);
  }
}

TEST(BadInput, DegenerateAndDuplicateTrianglesAreDroppedAndReported) {
  const fs::path city = synthCity(tmpDir("degenerate"), 1);
  const TileRead before = readOne(city, synthTileName(0, 0));
  ASSERT_FALSE(before.result.diagnostics.hasErrors()) << before.result.diagnostics.summary();
  const std::size_t n = before.result.mesh.triangleCount();
  // A repeated corner, a zero-area triangle of two distinct vertices at one position (v line
  // appended, same coordinates as vertex 1), and a copy of the first face rotated.
  std::string obj = readText(tileObj(city, 0));
  const std::size_t v1 = obj.find("\nv ") + 1;
  const std::string firstV = obj.substr(v1, obj.find('\n', v1) - v1);
  const std::size_t f1 = obj.find("\nf ") + 1;
  std::istringstream face(obj.substr(f1 + 2, obj.find('\n', f1) - f1 - 2));
  std::string a, b, c;
  face >> a >> b >> c;
  obj += firstV + "\n";
  obj += "f " + a + " " + a + " " + b + "\n";
  obj += "f " + b + " " + c + " " + a + "\n";
  writeText(tileObj(city, 0), obj);
  const TileRead t = readOne(city, synthTileName(0, 0));
  ASSERT_FALSE(t.result.diagnostics.hasErrors()) << t.result.diagnostics.summary();
  EXPECT_EQ(t.result.mesh.triangleCount(), n) << "both extra faces dropped";
  EXPECT_TRUE(has(t.result.diagnostics, Severity::Warning, tileObj(city, 0), "repaired: dropped 1 degenerate and 1 duplicate"))
      << t.result.diagnostics.summary();

  // The repair itself, on a mesh drawn by hand:  0--1   triangles 012, 120 (same, rotated),
  //                                               | /    021 (back side: kept), 003 (repeated
  //                                               2      index), 024 (4 sits on 0: zero area).
  Mesh m;
  m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0, 5, 5, 5, 0, 0, 0};
  m.indices = {0, 1, 2, 1, 2, 0, 0, 2, 1, 0, 0, 3, 0, 2, 4};
  m.faceTexture = {0, 1, 2, 3, 4};
  m.textures.resize(5);
  const RepairCounts rc = repairTriangles(m);
  EXPECT_EQ(rc.degenerate, 2u);
  EXPECT_EQ(rc.duplicate, 1u);
  EXPECT_EQ(m.indices, (std::vector<std::uint32_t>{0, 1, 2, 0, 2, 1}));
  EXPECT_EQ(m.faceTexture, (std::vector<std::uint32_t>{0, 2})) << "per-face data follows its triangle";
}

TEST(BadInput, UvsOutsideTheUnitSquareAreToleratedAndNanUvsFail) {
  {
    const fs::path city = synthCity(tmpDir("uv_outside"), 1);
    editObj(tileObj(city, 0), "vt ", "vt 3.5 -2");
    const TileRead t = readOne(city, synthTileName(0, 0));
    EXPECT_FALSE(t.result.diagnostics.hasErrors()) << t.result.diagnostics.summary();
    EXPECT_GT(t.result.mesh.triangleCount(), 0u);
    EXPECT_TRUE(has(t.result.diagnostics, Severity::Warning, tileObj(city, 0), "outside [0, 1]"))
        << t.result.diagnostics.summary();
  }
  {
    const fs::path city = synthCity(tmpDir("uv_nan"), 1);
    editObj(tileObj(city, 0), "vt ", "vt nan 0.5");
    const TileRead t = readOne(city, synthTileName(0, 0));
    EXPECT_TRUE(has(t.result.diagnostics, Severity::Error, tileObj(city, 0), "non-finite"))
        << t.result.diagnostics.summary();
    EXPECT_EQ(t.result.mesh.triangleCount(), 0u);
  }
}

TEST(BadInput, EmptyTileFails) {
  const fs::path city = synthCity(tmpDir("empty"), 1);
  dropLines(tileObj(city, 0), "f ");
  const TileRead t = readOne(city, synthTileName(0, 0));
  EXPECT_TRUE(has(t.result.diagnostics, Severity::Error, tileObj(city, 0), "no triangles"))
      << t.result.diagnostics.summary();
  // Only degenerate faces: nothing left after the repair.
  editObj(tileObj(city, 0), "", "f 1/1 1/1 2/2");
  const TileRead t2 = readOne(city, synthTileName(0, 0));
  EXPECT_TRUE(has(t2.result.diagnostics, Severity::Error, tileObj(city, 0), "no triangles left after repair"))
      << t2.result.diagnostics.summary();
}

// ---- production level ---------------------------------------------------------------------

TEST(BadInput, UnknownOrUnsupportedSrsIsAnErrorNamingMetadataXml) {
  for (const std::string srs : {"EPSG:999999", "PROJCS[\"bogus\"]", "ENU:95,0", "WGS 84 / please guess"}) {
    SCOPED_TRACE(srs);
    const fs::path city = synthCity(tmpDir("srs"), 1);
    std::string meta = readText(city / "metadata.xml");
    meta = std::regex_replace(meta, std::regex("<SRS>[^<]*</SRS>"), "<SRS>" + srs + "</SRS>");
    writeText(city / "metadata.xml", meta);
    const IngestPlan plan = planInput(city.string(), IngestOptions{});
    EXPECT_TRUE(has(plan.diagnostics, Severity::Error, city / "metadata.xml", "")) << plan.diagnostics.summary();
    const CmdResult r = run(q(kBin) + " build " + q(city) + " " + q(city.parent_path() / "srs_out"));
    EXPECT_NE(r.code, 0) << r.out;
    EXPECT_NE(r.code, 1) << "not a tile failure: the input as a whole is unusable\n" << r.out;
    EXPECT_NE(r.out.find((city / "metadata.xml").string()), std::string::npos) << r.out;
  }
}

// One SRS rule across the readers with metadata.xml: the OSGB reader stops the run too (it used
// to go on, not georeferenced, on a warning).
TEST(BadInput, UnknownSrsInOsgbMetadataStopsTheRunToo) {
  for (const std::string srs : {"EPSG:999999", "WGS 84 / please guess"}) {
    SCOPED_TRACE(srs);
    const fs::path prod = rootOnlyProduction(tmpDir("osgb_srs"), {"Tile_+000_+012"});
    std::string meta = readText(prod / "metadata.xml");
    meta = std::regex_replace(meta, std::regex("<SRS>[^<]*</SRS>"), "<SRS>" + srs + "</SRS>");
    writeText(prod / "metadata.xml", meta);
    const IngestPlan plan = planInput(prod.string(), IngestOptions{});
    EXPECT_TRUE(has(plan.diagnostics, Severity::Error, prod / "metadata.xml", "SRS")) << plan.diagnostics.summary();
    EXPECT_TRUE(plan.sources.empty());
    const CmdResult r = run(q(kBin) + " build " + q(prod) + " " + q(prod.parent_path() / "osgb_srs_out"));
    EXPECT_NE(r.code, 0) << r.out;
    EXPECT_NE(r.code, 1) << "not a tile failure: the input as a whole is unusable\n" << r.out;
    EXPECT_NE(r.out.find((prod / "metadata.xml").string()), std::string::npos) << r.out;
  }
}

TEST(BadInput, TwoTilesWithTheSameNameOrCellAreNamed) {
  const fs::path city = synthCity(tmpDir("samename"), 2);
  // The same folder name under Data/ and at the top: the copy under Data/ is used.
  fs::copy(tileDir(city, 1), city / synthTileName(1, 0));
  // Another spelling of the same grid cell: left out, and said so (as the OSGB reader does).
  const fs::path other = city / "Data" / "Tile_+1_+0";
  fs::copy(tileDir(city, 1), other);
  const IngestPlan plan = planInput(city.string(), IngestOptions{});
  ASSERT_FALSE(plan.diagnostics.hasErrors()) << plan.diagnostics.summary();
  EXPECT_TRUE(has(plan.diagnostics, Severity::Warning, city / synthTileName(1, 0), "appears twice"))
      << plan.diagnostics.summary();
  EXPECT_TRUE(has(plan.diagnostics, Severity::Warning, other, "same grid cell")) << plan.diagnostics.summary();
  std::set<TileKey> keys;
  for (const auto& s : plan.sources) keys.insert(s.key);
  EXPECT_EQ(keys.size(), plan.sources.size()) << "keys stay unique";
  EXPECT_EQ(plan.sources.size(), 2u) << "the second spelling of a cell is left out";
}

// ---- whole run ----------------------------------------------------------------------------

TEST(BadInput, WholeRunFinishesTheGoodTilesAndExits1) {
  const fs::path dir = tmpDir("run");
  const fs::path city = synthCity(dir / "in", 4);
  editObj(tileObj(city, 1), "v ", "v nan 0 0");                       // fails
  {
    const std::string j = readText(tileJpg(city, 2));                 // fails
    writeText(tileJpg(city, 2), j.substr(0, j.size() / 2));
  }
  editObj(tileObj(city, 3), "", "f 1/1 1/1 2/2");                     // repaired
  writeText(dir / "run.yaml", "input: in\noutput: out\nlod:\n  texture: downscale\nexport:\n  draco: false\n");
  const CmdResult r = run(q(kBin) + " build -c " + q(dir / "run.yaml"));
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_NE(r.out.find(tileObj(city, 1).string()), std::string::npos) << r.out;
  EXPECT_NE(r.out.find(tileJpg(city, 2).string()), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("repaired: dropped 1 degenerate"), std::string::npos) << "the repair is in the log\n" << r.out;
  const auto report = nlohmann::json::parse(readText(dir / "out/report.json"));
  EXPECT_FALSE(report["ok"].get<bool>());
  ASSERT_EQ(report["failures"].size(), 2u) << report["failures"].dump(1);
  std::string all;
  for (const auto& f : report["failures"]) all += f["message"].get<std::string>();
  EXPECT_NE(all.find(tileObj(city, 1).string()), std::string::npos) << all;
  EXPECT_NE(all.find(tileJpg(city, 2).string()), std::string::npos) << all;
  // Tiles 0 and 3 are built: two leaves ingested, exported (small nodes may be merged into
  // their ancestors by the merge pass, so count the report's leaf level, not files).
  std::size_t ingested = 0, failedIngest = 0;
  for (const auto& st : report["stages"])
    if (st["name"] == "ingest") ingested = st["items"].get<std::size_t>(), failedIngest = st["failed"].get<std::size_t>();
  EXPECT_EQ(ingested, 4u);
  EXPECT_EQ(failedIngest, 2u);
  ASSERT_FALSE(report["levels"].empty());
  EXPECT_EQ(report["levels"].back()["nodes"].get<std::size_t>(), 2u) << report["levels"].dump();
  std::size_t glbs = 0;
  for (const auto& e : fs::recursive_directory_iterator(dir / "out/tiles")) glbs += e.path().extension() == ".glb";
  EXPECT_GE(glbs, 1u) << "the good tiles reach the output";
}

// Issue 21: a build in which no input tile can be read writes no tileset (an empty one would
// pass for a result, and a viewer shows nothing), exits 2 (unusable input) and names the first
// failures; report.json lists them all. The output of an earlier good run of the same folder
// goes too: it does not describe this input.
TEST(BadInput, WholeRunWhereEveryTileFailsWritesNoTilesetAndExits2) {
  const fs::path dir = tmpDir("allfail");
  const fs::path city = synthCity(dir / "in", 2);
  writeText(dir / "run.yaml", "input: in\noutput: out\nlod:\n  texture: downscale\nexport:\n  draco: false\n");
  const CmdResult good = run(q(kBin) + " build -c " + q(dir / "run.yaml"));
  ASSERT_EQ(good.code, 0) << good.out;
  ASSERT_TRUE(fs::exists(dir / "out/tileset.json"));

  editObj(tileObj(city, 0), "v ", "v nan 0 0");
  editObj(tileObj(city, 1), "f ", "f 1/1 2/2 99999/3");
  fs::remove_all(dir / "out/.store");  // the store would resume the good run (inputs are not hashed)
  const CmdResult r = run(q(kBin) + " build -c " + q(dir / "run.yaml"));
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("no input tile could be read"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find(tileObj(city, 0).string() + ": line"), std::string::npos) << "file and problem\n" << r.out;
  EXPECT_NE(r.out.find(tileObj(city, 1).string() + ": face"), std::string::npos) << "file and problem\n" << r.out;
  EXPECT_EQ(r.out.find("tileset: "), std::string::npos) << "no tileset to point at\n" << r.out;
  EXPECT_FALSE(fs::exists(dir / "out/tileset.json")) << "the earlier run's tileset is gone";
  std::size_t contents = 0;
  if (fs::exists(dir / "out/tiles"))
    for (const auto& e : fs::recursive_directory_iterator(dir / "out/tiles")) contents += e.is_regular_file();
  EXPECT_EQ(contents, 0u) << "no tiles either";
  const auto report = nlohmann::json::parse(readText(dir / "out/report.json"));
  EXPECT_FALSE(report["ok"].get<bool>());
  EXPECT_EQ(report["failures"].size(), 2u) << report["failures"].dump(1);
}

// Issue 21: a CesiumLab-made 3D Tiles 1.0 set writes every integer of its glTF JSON as a float
// ("texCoord":0.0, "index":0.0, "componentType":5126.0) and leaves out the root's refine. Four
// Mars leaves rewritten that way build, the output passes `citylod check`, and every leaf logs
// one warning per kind of quirk instead of failing.
TEST(BadInput, WholeRunOfACesiumLabStyleTilesetBuilds) {
  const fs::path dir = tmpDir("cesiumlab");
  const fs::path mars = kData / "mars-jpl-landform-3dtiles";
  std::function<void(nlohmann::json&)> floatify = [&](nlohmann::json& j) {
    if (j.is_number_integer())
      j = double(j.get<std::int64_t>());
    else if (j.is_structured())
      for (auto& v : j) floatify(v);
  };
  for (const char* name : {"000.b3dm", "0000.b3dm", "0001.b3dm", "0002.b3dm", "0003.b3dm"}) {
    const std::string b = readText(mars / name);
    B3dmView bv;
    GlbView gv;
    std::string err, warn;
    ASSERT_TRUE(parseB3dm(reinterpret_cast<const std::uint8_t*>(b.data()), b.size(), bv, err, warn)) << err;
    ASSERT_TRUE(parseGlb(reinterpret_cast<const std::uint8_t*>(b.data()) + bv.glbOffset, bv.glbSize, gv, err, warn))
        << err;
    auto g = nlohmann::json::parse(gv.json);
    g["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["texCoord"] = 0;
    floatify(g);
    const auto out = wrapB3dm(writeGlb(g.dump(), std::vector<std::uint8_t>(gv.bin, gv.bin + gv.binSize)));
    writeText(dir / "in" / name, std::string(out.begin(), out.end()));
  }
  // The Mars subtree of 000.b3dm (four leaves) as the whole tileset, its root without refine.
  auto ts = nlohmann::json::parse(readText(mars / "tileset.json"));
  std::function<const nlohmann::json*(const nlohmann::json&)> find = [&](const nlohmann::json& t) -> const nlohmann::json* {
    if (t.contains("content") && t["content"]["uri"] == "000.b3dm") return &t;
    if (t.contains("children"))
      for (const auto& c : t["children"])
        if (const auto* f = find(c)) return f;
    return nullptr;
  };
  const nlohmann::json* sub = find(ts["root"]);
  ASSERT_NE(sub, nullptr);
  nlohmann::json root = *sub;
  root.erase("refine");
  ts["root"] = root;
  writeText(dir / "in/tileset.json", ts.dump());
  writeText(dir / "run.yaml", "input: in/tileset.json\noutput: out\nlod:\n  texture: downscale\nexport:\n  draco: false\n");

  const CmdResult r = run(q(kBin) + " build -c " + q(dir / "run.yaml"));
  ASSERT_EQ(r.code, 0) << r.out;
  std::size_t floats = 0;
  for (std::size_t at = r.out.find("tolerated integer_as_float"); at != std::string::npos;
       at = r.out.find("tolerated integer_as_float", at + 1))
    ++floats;
  EXPECT_EQ(floats, 4u) << "one warning per leaf\n" << r.out;
  EXPECT_NE(r.out.find("tolerated refine_missing"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("texCoord"), std::string::npos) << r.out;
  const CmdResult c = run(q(kBin) + " check " + q(dir / "out/tileset.json"));
  EXPECT_EQ(c.code, 0) << c.out;
  const auto report = nlohmann::json::parse(readText(dir / "out/report.json"));
  EXPECT_TRUE(report["ok"].get<bool>());
  EXPECT_EQ(report["input"]["tiles"].get<std::size_t>(), 4u);
  // The run report counts the quirks: files per kind.
  EXPECT_EQ(report["tolerated"].value("integer_as_float", std::size_t(0)), 4u) << report["tolerated"].dump();
  EXPECT_GE(report["tolerated"].value("refine_missing", std::size_t(0)), 1u) << report["tolerated"].dump();
}
