#include "tools/synth/synth.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <bit>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "stages/ingest/obj/obj_reader.h"

namespace fs = std::filesystem;
using namespace citylod;

namespace {

fs::path tmpDir(const std::string& name) {
  const fs::path d = fs::path(CITYLOD_TEST_TMP) / "synth" / name;
  fs::remove_all(d);
  return d;
}

std::string readAll(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

/// FNV-1a over every file's relative path and content, in path order.
std::uint64_t hashTree(const fs::path& root, std::size_t* files = nullptr) {
  std::map<std::string, fs::path> all;
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_regular_file()) all[fs::relative(e.path(), root).generic_string()] = e.path();
  std::uint64_t h = 1469598103934665603ull;
  auto eat = [&](const std::string& s) {
    for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
  };
  for (const auto& [rel, p] : all) {
    eat(rel);
    eat(readAll(p));
  }
  if (files) *files = all.size();
  return h;
}

SynthOptions smallCity() {
  SynthOptions o;
  o.tilesX = 2;
  o.tilesY = 2;
  o.groundCells = 16;
  o.textureSize = 256;
  o.buildingsPerTile = 5;
  o.seed = 7;
  return o;
}

std::size_t countFaceLines(const fs::path& obj) {
  std::ifstream f(obj);
  std::string line;
  std::size_t n = 0;
  while (std::getline(f, line))
    if (line.rfind("f ", 0) == 0) ++n;
  return n;
}

using PosKey = std::array<std::uint64_t, 3>;
PosKey key(const double* p) {
  return {std::bit_cast<std::uint64_t>(p[0]), std::bit_cast<std::uint64_t>(p[1]), std::bit_cast<std::uint64_t>(p[2])};
}

/// Positions of `m` lying exactly on the plane coordinate[axis] == value.
std::set<PosKey> onPlane(const Mesh& m, int axis, double value) {
  std::set<PosKey> s;
  for (std::size_t v = 0; v < m.vertexCount(); ++v)
    if (m.positions[3 * v + std::size_t(axis)] == value) s.insert(key(&m.positions[3 * v]));
  return s;
}

struct ReadCity {
  IngestPlan plan;
  std::map<std::string, Mesh> tiles;
};

ReadCity readCity(const fs::path& root) {
  ReadCity c;
  c.plan = planObj(root.string(), {});
  EXPECT_FALSE(c.plan.diagnostics.hasErrors()) << c.plan.diagnostics.summary();
  for (const auto& s : c.plan.sources) {
    IngestResult r = readObjTile(s, c.plan, {});
    EXPECT_FALSE(r.diagnostics.hasErrors()) << s.name << ": " << r.diagnostics.summary();
    c.tiles[s.name] = std::move(r.mesh);
  }
  return c;
}

}  // namespace

TEST(Synth, SameSeedGivesByteIdenticalFilesAndAnotherSeedDoesNot) {
  const SynthOptions o = smallCity();
  const fs::path a = tmpDir("det_a"), b = tmpDir("det_b"), c = tmpDir("det_c");
  ASSERT_FALSE(synthesizeCity(a.string(), o, nullptr).hasErrors());
  ASSERT_FALSE(synthesizeCity(b.string(), o, nullptr).hasErrors());
  SynthOptions o2 = o;
  o2.seed = 8;
  ASSERT_FALSE(synthesizeCity(c.string(), o2, nullptr).hasErrors());
  std::size_t na = 0, nb = 0;
  const auto ha = hashTree(a, &na), hb = hashTree(b, &nb);
  EXPECT_EQ(na, 1u + 4u * 3u) << "metadata.xml + obj, mtl, jpg per tile";
  EXPECT_EQ(na, nb);
  EXPECT_EQ(ha, hb) << "same options, same bytes";
  EXPECT_NE(hashTree(c), ha) << "the seed changes the city";
  EXPECT_NE(readAll(a / "Data/Tile_+000_+000/Tile_+000_+000.obj"), readAll(a / "Data/Tile_+001_+000/Tile_+001_+000.obj"))
      << "tiles differ from each other";
}

TEST(Synth, ThreadCountDoesNotChangeTheFilesOrTheStats) {
  // Tiles are generated concurrently (one tile per worker, streamed to disk); the files and
  // the stats (row-major order) must not depend on how many workers there are.
  SynthOptions o = smallCity();
  o.tilesX = 3;
  o.tilesY = 2;
  o.colourDrift = 0.3;
  const fs::path one = tmpDir("threads_1"), many = tmpDir("threads_4");
  o.threads = 1;
  SynthStats s1, s4;
  ASSERT_FALSE(synthesizeCity(one.string(), o, &s1).hasErrors());
  o.threads = 4;
  ASSERT_FALSE(synthesizeCity(many.string(), o, &s4).hasErrors());
  std::size_t n1 = 0, n4 = 0;
  EXPECT_EQ(hashTree(one, &n1), hashTree(many, &n4));
  EXPECT_EQ(n1, 1u + 6u * 3u);
  EXPECT_EQ(n1, n4);
  ASSERT_EQ(s1.tiles.size(), 6u);
  ASSERT_EQ(s4.tiles.size(), 6u);
  EXPECT_EQ(s1.triangles, s4.triangles);
  for (std::size_t i = 0; i < 6; ++i) {
    EXPECT_EQ(s4.tiles[i].ix, int(i % 3)) << "row-major order, y outer";
    EXPECT_EQ(s4.tiles[i].iy, int(i / 3));
    EXPECT_EQ(s4.tiles[i].name, s1.tiles[i].name);
    EXPECT_EQ(s4.tiles[i].gain, s1.tiles[i].gain);
  }
  o.threads = -1;
  EXPECT_TRUE(synthesizeCity(tmpDir("threads_bad").string(), o, nullptr).hasErrors());
}

TEST(Synth, WritesTheContextCaptureLayoutWithMetadata) {
  const fs::path root = tmpDir("layout");
  SynthOptions o = smallCity();
  o.tilesX = 3;
  o.tilesY = 1;
  ASSERT_FALSE(synthesizeCity(root.string(), o, nullptr).hasErrors());
  for (int ix = 0; ix < 3; ++ix) {
    const std::string n = synthTileName(ix, 0);
    for (const char* ext : {".obj", ".mtl", "_0.jpg"})
      EXPECT_TRUE(fs::is_regular_file(root / "Data" / n / (n + ext))) << n << ext;
  }
  EXPECT_EQ(synthTileName(2, 0), "Tile_+002_+000");
  EXPECT_EQ(synthTileName(-1, 12), "Tile_-001_+012");
  const std::string meta = readAll(root / "metadata.xml");
  EXPECT_NE(meta.find("<SRS>ENU:22.5,113.38</SRS>"), std::string::npos) << meta;
  EXPECT_NE(meta.find("<SRSOrigin>0,0,0</SRSOrigin>"), std::string::npos) << meta;
  const cv::Mat atlas = cv::imread((root / "Data/Tile_+000_+000/Tile_+000_+000_0.jpg").string());
  ASSERT_FALSE(atlas.empty());
  EXPECT_EQ(atlas.cols, 256);
  EXPECT_EQ(atlas.rows, 256);
}

TEST(Synth, ObjReaderReadsBackTheExpectedTriangles) {
  const fs::path root = tmpDir("readback");
  const SynthOptions o = smallCity();
  SynthStats stats;
  ASSERT_FALSE(synthesizeCity(root.string(), o, &stats).hasErrors());
  ASSERT_EQ(stats.tiles.size(), 4u);
  const ReadCity city = readCity(root);
  ASSERT_EQ(city.tiles.size(), 4u);
  std::uint64_t total = 0;
  for (const auto& t : stats.tiles) {
    SCOPED_TRACE(t.name);
    EXPECT_EQ(t.groundTriangles, 2u * 16u * 16u);
    EXPECT_EQ(t.buildings, 5);
    // Each building has at least 10 triangles (box: 4 walls + roof), at most 22 (octagon).
    EXPECT_GE(t.buildingTriangles, 5u * 10u);
    EXPECT_LE(t.buildingTriangles, 5u * 22u);
    const Mesh& m = city.tiles.at(t.name);
    EXPECT_EQ(m.validate(), "");
    EXPECT_EQ(m.triangleCount(), t.groundTriangles + t.buildingTriangles);
    EXPECT_EQ(m.triangleCount(), countFaceLines(root / "Data" / t.name / (t.name + ".obj")));
    ASSERT_EQ(m.textures.size(), 1u);
    EXPECT_EQ(m.textures[0].format, ImageFormat::Jpeg);
    EXPECT_EQ(m.textures[0].width, 256u);
    EXPECT_TRUE(std::all_of(m.faceTexture.begin(), m.faceTexture.end(), [](auto x) { return x == 0; }));
    for (float uv : m.uvs) {
      EXPECT_GT(uv, 0.f);
      EXPECT_LT(uv, 1.f);
    }
    // Everything inside the tile's footprint (buildings never cross the tile planes).
    const Box3 b = m.bounds();
    EXPECT_EQ(b.min[0], t.ix * o.tileSize);
    EXPECT_EQ(b.max[0], (t.ix + 1) * o.tileSize);
    EXPECT_EQ(b.min[1], t.iy * o.tileSize);
    EXPECT_EQ(b.max[1], (t.iy + 1) * o.tileSize);
    EXPECT_GT(b.max[2] - b.min[2], 5.0) << "buildings rise above the ground";
    total += m.triangleCount();
  }
  EXPECT_EQ(total, stats.triangles);
}

TEST(Synth, GroundHasUvSeamsBetweenCharts) {
  const fs::path root = tmpDir("seams");
  SynthOptions o = smallCity();
  o.tilesX = o.tilesY = 1;
  o.buildingsPerTile = 0;
  ASSERT_FALSE(synthesizeCity(root.string(), o, nullptr).hasErrors());
  const ReadCity city = readCity(root);
  const Mesh& m = city.tiles.at("Tile_+000_+000");
  ASSERT_EQ(m.triangleCount(), 2u * 16u * 16u);
  // 17x17 grid points; the chart borders at the middle row and column are doubled
  // (2x2 charts): 17*17 + 17 + 17 + 1 (the centre is in 4 charts) = 324 wedges.
  EXPECT_EQ(m.vertexCount(), 324u);
}

TEST(Synth, NeighbourTilesShareBitIdenticalBorderVertices) {
  const fs::path root = tmpDir("borders");
  SynthOptions o = smallCity();
  o.tileSize = 37.3;  // not a power of two: the cut planes must still be exact
  o.groundCells = 13;
  const ReadCity city = [&] {
    EXPECT_FALSE(synthesizeCity(root.string(), o, nullptr).hasErrors());
    return readCity(root);
  }();
  ASSERT_EQ(city.tiles.size(), 4u);
  const Mesh& t00 = city.tiles.at("Tile_+000_+000");
  const Mesh& t10 = city.tiles.at("Tile_+001_+000");
  const Mesh& t01 = city.tiles.at("Tile_+000_+001");
  const Mesh& t11 = city.tiles.at("Tile_+001_+001");
  const double s = o.tileSize;
  const auto east = onPlane(t00, 0, s), west = onPlane(t10, 0, s);
  EXPECT_EQ(east.size(), 14u) << "groundCells+1 border vertices";
  EXPECT_EQ(east, west) << "x = tileSize plane";
  const auto north = onPlane(t00, 1, s), south = onPlane(t01, 1, s);
  EXPECT_EQ(north.size(), 14u);
  EXPECT_EQ(north, south) << "y = tileSize plane";
  EXPECT_EQ(onPlane(t01, 0, s), onPlane(t11, 0, s));
  EXPECT_EQ(onPlane(t10, 1, s), onPlane(t11, 1, s));
}

TEST(Synth, ColourDriftScalesEachTileByItsGain) {
  const fs::path plain = tmpDir("drift0"), drift = tmpDir("drift5");
  SynthOptions o = smallCity();
  SynthStats s0, s1;
  ASSERT_FALSE(synthesizeCity(plain.string(), o, &s0).hasErrors());
  o.colourDrift = 0.5;
  ASSERT_FALSE(synthesizeCity(drift.string(), o, &s1).hasErrors());
  EXPECT_NE(hashTree(plain / "Data/Tile_+000_+000"), hashTree(drift / "Data/Tile_+000_+000")) << "drift changes the atlas";
  bool someGainDiffers = false;
  for (std::size_t i = 0; i < s1.tiles.size(); ++i) {
    const auto& t = s1.tiles[i];
    for (double g : s0.tiles[i].gain) EXPECT_EQ(g, 1.0);
    for (double g : t.gain) {
      EXPECT_GE(g, 0.75);
      EXPECT_LE(g, 1.25);
      someGainDiffers |= std::abs(g - 1.0) > 0.02;
    }
    const std::string jpg = "Data/" + t.name + "/" + t.name + "_0.jpg";
    const cv::Scalar m0 = cv::mean(cv::imread((plain / jpg).string()));
    const cv::Scalar m1 = cv::mean(cv::imread((drift / jpg).string()));
    for (int c = 0; c < 3; ++c)  // BGR means against the R, G, B gains (a few bright texels saturate)
      EXPECT_NEAR(m1[c] / m0[c], t.gain[std::size_t(2 - c)], 0.05) << t.name << " channel " << c;
  }
  EXPECT_TRUE(someGainDiffers);
}

TEST(Synth, InvalidOptionsAreErrorsAndWriteNothing) {
  const fs::path root = tmpDir("invalid");
  SynthOptions o = smallCity();
  o.tilesX = 0;
  EXPECT_TRUE(synthesizeCity(root.string(), o, nullptr).hasErrors());
  o = smallCity();
  o.colourDrift = 1.5;
  EXPECT_TRUE(synthesizeCity(root.string(), o, nullptr).hasErrors());
  o = smallCity();
  o.textureSize = 8;
  EXPECT_TRUE(synthesizeCity(root.string(), o, nullptr).hasErrors());
  EXPECT_FALSE(fs::exists(root));
}

TEST(Synth, TooManyChartsForTheAtlasIsAnError) {
  const fs::path root = tmpDir("crowded");
  SynthOptions o = smallCity();
  o.tilesX = o.tilesY = 1;
  o.textureSize = 64;
  o.buildingsPerTile = 256;
  const Diagnostics d = synthesizeCity(root.string(), o, nullptr);
  ASSERT_TRUE(d.hasErrors());
  EXPECT_NE(d.summary().find("cannot hold"), std::string::npos) << d.summary();
}
