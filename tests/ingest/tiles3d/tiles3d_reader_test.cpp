// Tests of the 3D Tiles reader: the JPL Mars landform tileset (real data) and small
// hand-built b3dm/glb files, good and broken, written under CITYLOD_TEST_TMP.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <set>

#include <nlohmann/json.hpp>

#ifdef CITYLOD_HAVE_DRACO
#include <draco/compression/encode.h>
#include <draco/mesh/triangle_soup_mesh_builder.h>
#endif

#include "stages/ingest/tiles3d/tiles3d_reader.h"
#include "stages/ingest/tiles3d/tileset.h"

namespace fs = std::filesystem;
using namespace citylod;

namespace {

const fs::path kMars = fs::path(CITYLOD_DATA_DIR) / "mars-jpl-landform-3dtiles";

std::vector<std::uint8_t> readBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}
void writeBytes(const fs::path& p, const std::vector<std::uint8_t>& b) {
  std::ofstream out(p, std::ios::binary);
  out.write(reinterpret_cast<const char*>(b.data()), std::streamsize(b.size()));
}
void put32(std::vector<std::uint8_t>& v, std::uint32_t x) {
  for (int i = 0; i < 4; ++i) v.push_back(std::uint8_t(x >> (8 * i)));
}

// A GLB holding `json` and `bin` (each padded as the spec asks).
std::vector<std::uint8_t> makeGlb(std::string json, std::vector<std::uint8_t> bin) {
  while (json.size() % 4) json.push_back(' ');
  while (bin.size() % 4) bin.push_back(0);
  std::vector<std::uint8_t> g = {'g', 'l', 'T', 'F'};
  put32(g, 2);
  put32(g, std::uint32_t(12 + 8 + json.size() + (bin.empty() ? 0 : 8 + bin.size())));
  put32(g, std::uint32_t(json.size()));
  put32(g, 0x4E4F534A);
  g.insert(g.end(), json.begin(), json.end());
  if (!bin.empty()) {
    put32(g, std::uint32_t(bin.size()));
    put32(g, 0x004E4942);
    g.insert(g.end(), bin.begin(), bin.end());
  }
  return g;
}

// One triangle (1,2,3) (2,2,3) (1,3,3) in glTF coordinates; `third` is its third index;
// `extra` is spliced into the top-level JSON object.
std::vector<std::uint8_t> triangleGlb(std::uint16_t third = 2, const std::string& material = "",
                                      const std::string& extra = "") {
  const float p[9] = {1, 2, 3, 2, 2, 3, 1, 3, 3};
  const std::uint16_t idx[3] = {0, 1, third};
  std::vector<std::uint8_t> bin(44, 0);
  std::memcpy(bin.data(), p, 36);
  std::memcpy(bin.data() + 36, idx, 6);
  const std::string json = std::string(R"({"asset":{"version":"2.0"},"scene":0,"scenes":[{"nodes":[0]}],)") +
                           R"("nodes":[{"mesh":0}],"meshes":[{"primitives":[{"attributes":{"POSITION":0},"indices":1)" +
                           (material.empty() ? "" : ",\"material\":0") + R"(}]}],)" +
                           R"("buffers":[{"byteLength":44}],"bufferViews":[{"buffer":0,"byteOffset":0,"byteLength":36},)" +
                           R"({"buffer":0,"byteOffset":36,"byteLength":6}],"accessors":[{"bufferView":0,"componentType":5126,)" +
                           R"("count":3,"type":"VEC3","min":[1,2,3],"max":[2,3,3]},{"bufferView":1,"componentType":5123,"count":3,"type":"SCALAR"}])" +
                           material + extra + "}";
  return makeGlb(json, bin);
}

// A b3dm around `glb` with feature table JSON `ft`.
std::vector<std::uint8_t> makeB3dm(const std::vector<std::uint8_t>& glb, std::string ft = R"({"BATCH_LENGTH":0})") {
  while ((28 + ft.size()) % 8) ft.push_back(' ');
  std::vector<std::uint8_t> b = {'b', '3', 'd', 'm'};
  put32(b, 1);
  put32(b, std::uint32_t(28 + ft.size() + glb.size()));
  put32(b, std::uint32_t(ft.size()));
  put32(b, 0);
  put32(b, 0);
  put32(b, 0);
  b.insert(b.end(), ft.begin(), ft.end());
  b.insert(b.end(), glb.begin(), glb.end());
  return b;
}

// A folder under CITYLOD_TEST_TMP with a one-tile tileset naming `content` (written too).
fs::path oneTileTileset(const std::string& test, const std::string& content, const std::vector<std::uint8_t>& bytes,
                        const std::string& rootExtra = "") {
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "tiles3d" / test;
  fs::remove_all(dir);
  fs::create_directories(dir);
  writeBytes(dir / content, bytes);
  std::ofstream(dir / "tileset.json")
      << R"({"asset":{"version":"1.0"},"geometricError":1,"root":{"boundingVolume":{"box":[0,0,0,10,0,0,0,10,0,0,0,10]},)"
      << rootExtra << R"("geometricError":0,"content":{"uri":")" << content << R"("}}})";
  return dir;
}

// Plans and reads the single tile of `dir`.
IngestResult readOnly(const fs::path& dir, IngestPlan* planOut = nullptr) {
  IngestOptions opt;
  IngestPlan plan = planTiles3d(dir.string(), opt);
  EXPECT_FALSE(plan.diagnostics.hasErrors()) << plan.diagnostics.summary();
  EXPECT_EQ(plan.sources.size(), 1u);
  if (plan.sources.size() != 1) return {};
  IngestResult r = readTiles3dTile(plan.sources[0], plan, opt);
  if (planOut) *planOut = plan;
  return r;
}

bool hasErrorNaming(const Diagnostics& d, const fs::path& file, const std::string& words) {
  for (const auto& i : d.items)
    if (i.severity == Severity::Error && i.file == file.string() && i.message.find(words) != std::string::npos)
      return true;
  return false;
}

bool isAncestor(const TileKey& a, const TileKey& b) {  // a strictly above b
  if (a.level >= b.level) return false;
  const int s = b.level - a.level;
  return (b.x >> s) == a.x && (b.y >> s) == a.y;
}

// Axis-aligned boxes (tileset frame) of every content in the Mars tileset.json, parsed here
// independently of the reader.
std::map<std::string, Box3> marsBoxes() {
  std::map<std::string, Box3> out;
  std::ifstream in(kMars / "tileset.json");
  const auto doc = nlohmann::json::parse(in);
  std::function<void(const nlohmann::json&)> walk = [&](const nlohmann::json& t) {
    if (t.contains("content")) {
      const auto& b = t["boundingVolume"]["box"];
      Box3 box;
      for (int k = 0; k < 3; ++k) {
        double ext = 0;
        for (int a = 0; a < 3; ++a) ext += std::abs(b[std::size_t(3 + 3 * a + k)].get<double>());
        box.min[std::size_t(k)] = b[std::size_t(k)].get<double>() - ext;
        box.max[std::size_t(k)] = b[std::size_t(k)].get<double>() + ext;
      }
      out[t["content"]["uri"].get<std::string>()] = box;
    }
    if (t.contains("children"))
      for (const auto& c : t["children"]) walk(c);
  };
  walk(doc["root"]);
  return out;
}

Box3 boundsIn(const Mesh& m, const Mat4& frameFromDataset) {
  Box3 b;
  for (std::size_t i = 0; i < m.vertexCount(); ++i) {
    const auto p = transformPoint(frameFromDataset, &m.positions[3 * i]);
    b.extend(p.data());
  }
  return b;
}

bool inside(const Box3& inner, const Box3& outer, double tol) {
  for (std::size_t k = 0; k < 3; ++k)
    if (inner.min[k] < outer.min[k] - tol || inner.max[k] > outer.max[k] + tol) return false;
  return true;
}

}  // namespace

TEST(Tiles3dMars, PlanHas220LeavesWithUniqueNonNestedKeys) {
  const IngestPlan plan = planTiles3d(kMars.string(), IngestOptions{});
  ASSERT_FALSE(plan.diagnostics.hasErrors()) << plan.diagnostics.summary();
  EXPECT_EQ(plan.sources.size(), 220u) << "SOURCE.md counts 220 leaf tiles";
  EXPECT_FALSE(plan.georef.valid) << "identity root transform: local coordinates";
  std::set<TileKey> keys;
  std::set<std::string> names;
  for (const auto& s : plan.sources) {
    EXPECT_EQ(s.format, "3dtiles");
    ASSERT_FALSE(s.files.empty());
    EXPECT_EQ(s.files[0], (kMars / s.name).lexically_normal().string()) << "files[0] is the absolute content path";
    EXPECT_TRUE(fs::is_regular_file(s.files[0])) << s.files[0];
    EXPECT_GT(s.inputBytes, 0u) << s.name;
    EXPECT_TRUE(keys.insert(s.key).second) << "duplicate key " << s.key.name() << " for " << s.name;
    names.insert(s.name);
    EXPECT_LE(int(s.key.level), plan.frame.leafLevel);
  }
  EXPECT_EQ(names.size(), 220u);
  EXPECT_EQ(names.count("root.b3dm"), 0u) << "the root has children: not a leaf";
  EXPECT_EQ(names.count("0123.b3dm"), 1u);
  for (const auto& a : keys)
    for (const auto& b : keys) EXPECT_FALSE(isAncestor(a, b)) << a.name() << " is above " << b.name();
}

TEST(Tiles3dMars, LeavesHold177950TrianglesAndOneGreyJpegEach) {
  const IngestPlan plan = planTiles3d(kMars.string(), IngestOptions{});
  ASSERT_EQ(plan.sources.size(), 220u);
  std::size_t triangles = 0;
  for (const auto& s : plan.sources) {
    const IngestResult r = readTiles3dTile(s, plan, IngestOptions{});
    ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
    EXPECT_EQ(r.mesh.validate(), "") << s.name;
    triangles += r.mesh.triangleCount();
    ASSERT_EQ(r.mesh.textures.size(), 1u) << s.name;
    const Texture& t = r.mesh.textures[0];
    EXPECT_EQ(t.format, ImageFormat::Jpeg) << s.name;
    EXPECT_EQ(t.width, 256u) << s.name;
    EXPECT_EQ(t.height, 256u) << s.name;
    EXPECT_EQ(t.channels, 1u) << s.name << ": landform textures are grayscale";
    EXPECT_TRUE(r.mesh.hasUvs()) << s.name;
    for (auto ft : r.mesh.faceTexture) ASSERT_EQ(ft, 0u) << s.name << ": every face samples the texture";
  }
  EXPECT_EQ(triangles, 177950u) << "SOURCE.md counts 177,950 leaf triangles";
}

// gltfUpAxis "Z": the glTF is in the tile frame as is. Each tile's vertices must then lie in
// its own tileset.json box; reading it as Y-up (turning it) puts them outside.
TEST(Tiles3dMars, VerticesLieInsideTheirTilesetBoxes) {
  const auto boxes = marsBoxes();
  const tiles3d::Tileset ts = tiles3d::loadTileset(kMars.string());
  ASSERT_FALSE(ts.diagnostics.hasErrors());
  const Mat4 tilesetFromDataset = rigidInverse(ts.datasetFromTileset);
  const IngestPlan plan = planTiles3d(kMars.string(), IngestOptions{});
  ASSERT_EQ(plan.sources.size(), 220u);
  for (const auto& s : plan.sources) {
    const IngestResult r = readTiles3dTile(s, plan, IngestOptions{});
    ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
    ASSERT_EQ(boxes.count(s.name), 1u) << s.name;
    const Box3 b = boundsIn(r.mesh, tilesetFromDataset);
    EXPECT_TRUE(inside(b, boxes.at(s.name), 1e-3)) << s.name << " vertices leave its tileset.json box";
    // The plan's dataset-frame bounds (used for placement) hold the vertices too.
    Box3 planned;
    for (const auto& l : ts.leaves)
      if (l.name == s.name) planned = l.bounds;
    EXPECT_TRUE(inside(r.mesh.bounds(), planned, 1e-3)) << s.name;
  }
  // The wrong reading (Y-up glTF) of a tile lands outside its box.
  SourceRecord s0 = plan.sources[0];
  s0.files.resize(1);  // resolve the placement from the tileset...
  const IngestResult right = readTiles3dTile(s0, plan, IngestOptions{});
  ASSERT_FALSE(right.diagnostics.hasErrors()) << right.diagnostics.summary();
  Box3 turned;  // ...and turn the glTF as if it were Y-up: (x, y, z) -> (x, -z, y) in the tile frame
  const Box3 asRead = boundsIn(right.mesh, tilesetFromDataset);
  for (std::size_t i = 0; i < right.mesh.vertexCount(); ++i) {
    const auto p = transformPoint(tilesetFromDataset, &right.mesh.positions[3 * i]);
    const double q[3] = {p[0], -p[2], p[1]};
    turned.extend(q);
  }
  EXPECT_TRUE(inside(asRead, boxes.at(s0.name), 1e-3));
  EXPECT_FALSE(inside(turned, boxes.at(s0.name), 1e-3)) << "the box test must tell the two readings apart";
}

// The landform tileset is tiled in X-Z with +Y as height; the dataset frame turns it Z-up,
// so terrain faces point up (+Z) and the quadtree runs over the ground.
TEST(Tiles3dMars, DatasetFrameIsZUpTerrain) {
  const tiles3d::Tileset ts = tiles3d::loadTileset(kMars.string());
  EXPECT_TRUE(ts.tilesetYUp);
  const IngestPlan plan = planTiles3d(kMars.string(), IngestOptions{});
  ASSERT_FALSE(plan.sources.empty());
  double n[3] = {0, 0, 0};
  for (std::size_t k = 0; k < plan.sources.size(); k += 17) {
    const IngestResult r = readTiles3dTile(plan.sources[k], plan, IngestOptions{});
    ASSERT_FALSE(r.diagnostics.hasErrors());
    const auto& P = r.mesh.positions;
    for (std::size_t t = 0; t < r.mesh.triangleCount(); ++t) {
      const double* a = &P[3 * r.mesh.indices[3 * t]];
      const double* b = &P[3 * r.mesh.indices[3 * t + 1]];
      const double* c = &P[3 * r.mesh.indices[3 * t + 2]];
      const double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
      n[0] += u[1] * v[2] - u[2] * v[1];
      n[1] += u[2] * v[0] - u[0] * v[2];
      n[2] += u[0] * v[1] - u[1] * v[0];
    }
  }
  const double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  ASSERT_GT(len, 0);
  EXPECT_GT(n[2] / len, 0.9) << "counter-clockwise faces of terrain must face +Z";
  // Ground extent 323 m x 242 m in X-Y, height 64 m in Z (SOURCE.md half-axes 161.6/120.9/32.2).
  Box3 all;
  for (const auto& l : ts.leaves) all.extend(l.bounds);
  EXPECT_NEAR(all.max[0] - all.min[0], 323.15, 0.5);
  EXPECT_NEAR(all.max[1] - all.min[1], 241.89, 0.5);
  EXPECT_NEAR(all.max[2] - all.min[2], 64.34, 0.5);
}

TEST(Tiles3dSmall, YUpGlbIsTurnedAndRtcCenterApplied) {
  const fs::path dir = oneTileTileset("yup", "t.b3dm", makeB3dm(triangleGlb(), R"({"BATCH_LENGTH":0,"RTC_CENTER":[5,0,0]})"));
  const IngestResult r = readOnly(dir);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  ASSERT_EQ(r.mesh.vertexCount(), 3u);
  // glTF (1,2,3) -> tile (1,-3,2) -> + RTC (5,0,0).
  EXPECT_DOUBLE_EQ(r.mesh.positions[0], 6);
  EXPECT_DOUBLE_EQ(r.mesh.positions[1], -3);
  EXPECT_DOUBLE_EQ(r.mesh.positions[2], 2);
  EXPECT_FALSE(r.mesh.hasUvs());
  ASSERT_EQ(r.mesh.faceTexture.size(), 1u);
  EXPECT_EQ(r.mesh.faceTexture[0], kNoTexture);
}

TEST(Tiles3dSmall, EcefRootTransformGivesEnuDatasetFrame) {
  const auto m = enuToEcef(10.0, 50.0, 100.0);
  std::string t = "\"transform\":[";
  for (std::size_t i = 0; i < 16; ++i) {
    if (i > 0) t += ",";
    t += nlohmann::json(m[i]).dump();
  }
  t += "],";
  const fs::path dir = oneTileTileset("ecef", "t.glb", triangleGlb(), t);
  IngestPlan plan;
  const IngestResult r = readOnly(dir, &plan);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  ASSERT_TRUE(plan.georef.valid);
  EXPECT_NEAR(plan.georef.longitudeDeg, 10.0, 1e-9);
  EXPECT_NEAR(plan.georef.latitudeDeg, 50.0, 1e-9);
  EXPECT_NEAR(plan.georef.height, 100.0, 1e-4);
  ASSERT_EQ(r.mesh.vertexCount(), 3u);
  EXPECT_NEAR(r.mesh.positions[0], 1, 1e-6);
  EXPECT_NEAR(r.mesh.positions[1], -3, 1e-6);
  EXPECT_NEAR(r.mesh.positions[2], 2, 1e-6);
}

TEST(Tiles3dBad, TruncatedB3dmNamesTheFile) {
  auto b = readBytes(kMars / "0000.b3dm");
  ASSERT_GT(b.size(), 1000u);
  b.resize(b.size() / 2);
  const fs::path dir = oneTileTileset("truncated", "t.b3dm", b);
  const IngestResult r = readOnly(dir);
  EXPECT_TRUE(hasErrorNaming(r.diagnostics, dir / "t.b3dm", "truncated")) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.triangleCount(), 0u);
}

TEST(Tiles3dBad, WrongMagicNamesTheFile) {
  auto b = readBytes(kMars / "0000.b3dm");
  b[0] = 'x';
  const fs::path dir = oneTileTileset("magic", "t.b3dm", b);
  const IngestResult r = readOnly(dir);
  EXPECT_TRUE(hasErrorNaming(r.diagnostics, dir / "t.b3dm", "magic")) << r.diagnostics.summary();
}

TEST(Tiles3dBad, ByteLengthMismatchNamesTheFile) {
  auto b = readBytes(kMars / "0000.b3dm");
  b.insert(b.end(), 8, 0);  // header still says the old length
  const fs::path dir = oneTileTileset("bytelength", "t.b3dm", b);
  const IngestResult r = readOnly(dir);
  EXPECT_TRUE(hasErrorNaming(r.diagnostics, dir / "t.b3dm", "byteLength")) << r.diagnostics.summary();
}

TEST(Tiles3dBad, FeatureTableLengthOutOfRange) {
  auto b = readBytes(kMars / "0000.b3dm");
  const std::uint32_t huge = 0x10000000;
  std::memcpy(b.data() + 16, &huge, 4);  // featureTableBinaryByteLength
  const fs::path dir = oneTileTileset("ftlength", "t.b3dm", b);
  const IngestResult r = readOnly(dir);
  EXPECT_TRUE(hasErrorNaming(r.diagnostics, dir / "t.b3dm", "run past the end")) << r.diagnostics.summary();
}

TEST(Tiles3dBad, TruncatedGlbInsideB3dm) {
  auto glb = triangleGlb();
  const std::uint32_t longer = std::uint32_t(glb.size() + 400);
  std::memcpy(glb.data() + 8, &longer, 4);
  const fs::path dir = oneTileTileset("glblength", "t.b3dm", makeB3dm(glb));
  const IngestResult r = readOnly(dir);
  EXPECT_TRUE(hasErrorNaming(r.diagnostics, dir / "t.b3dm", "truncated glTF")) << r.diagnostics.summary();
}

TEST(Tiles3dBad, IndexOutOfRangeNamesTheFile) {
  const fs::path dir = oneTileTileset("index", "t.glb", triangleGlb(7));
  const IngestResult r = readOnly(dir);
  EXPECT_TRUE(hasErrorNaming(r.diagnostics, dir / "t.glb", "out of range")) << r.diagnostics.summary();
}

TEST(Tiles3dBad, MissingImageNamesTheFile) {
  const std::string mat =
      R"(,"materials":[{"pbrMetallicRoughness":{"baseColorTexture":{"index":0}}}],"textures":[{"source":0}],)"
      R"("images":[{"uri":"missing.jpg"}])";
  const fs::path dir = oneTileTileset("image", "t.glb", triangleGlb(2, mat));
  const IngestResult r = readOnly(dir);
  EXPECT_TRUE(hasErrorNaming(r.diagnostics, dir / "t.glb", "missing")) << r.diagnostics.summary();
}

TEST(Tiles3dBad, AccessorPastBufferViewNamesTheFile) {
  // bufferView 0 shrunk to 24 bytes: three VEC3 floats (36 bytes) no longer fit.
  auto glb = triangleGlb();
  std::string s(glb.begin(), glb.end());
  const auto at = s.find("\"byteLength\":36");
  ASSERT_NE(at, std::string::npos);
  s.replace(at, 15, "\"byteLength\":24");
  const fs::path dir = oneTileTileset("accessor", "t.glb", std::vector<std::uint8_t>(s.begin(), s.end()));
  const IngestResult r = readOnly(dir);
  EXPECT_TRUE(hasErrorNaming(r.diagnostics, dir / "t.glb", "run past the end")) << r.diagnostics.summary();
}

TEST(Tiles3dBad, EveryPrefixOfARealTileFailsCleanly) {
  // Any cut of a real b3dm (with its header patched to the cut length) is an error, never a crash.
  const auto full = readBytes(kMars / "0000.b3dm");
  for (std::size_t cut : {std::size_t(0), std::size_t(27), std::size_t(40), std::size_t(60), full.size() / 3,
                          full.size() - 100, full.size() - 1}) {
    std::vector<std::uint8_t> b(full.begin(), full.begin() + std::ptrdiff_t(cut));
    if (b.size() >= 12) {
      const auto n = std::uint32_t(b.size());
      std::memcpy(b.data() + 8, &n, 4);
    }
    const fs::path d = oneTileTileset("prefix" + std::to_string(cut), "t.b3dm", b);
    const IngestResult r = readOnly(d);
    EXPECT_TRUE(r.diagnostics.hasErrors()) << "cut at " << cut;
  }
}

TEST(Tiles3dBad, MissingTilesetIsAPlanError) {
  const IngestPlan plan = planTiles3d((fs::path(CITYLOD_TEST_TMP) / "tiles3d" / "nowhere").string(), IngestOptions{});
  EXPECT_TRUE(plan.diagnostics.hasErrors());
  EXPECT_TRUE(plan.sources.empty());
}

// Leaves of different depths all sit at one level, each in the quadtree cell under the centre
// of its ground footprint (the tiling's X-Z ground is the dataset frame's X-Y).
TEST(Tiles3dMars, PlacementFollowsTheGround) {
  const IngestPlan plan = planTiles3d(kMars.string(), IngestOptions{});
  const tiles3d::Tileset ts = tiles3d::loadTileset(kMars.string());
  ASSERT_EQ(plan.sources.size(), 220u);
  ASSERT_EQ(ts.leaves.size(), 220u);
  for (std::size_t i = 0; i < plan.sources.size(); ++i) {
    const auto& s = plan.sources[i];
    ASSERT_EQ(ts.leaves[i].name, s.name);
    EXPECT_EQ(int(s.key.level), plan.frame.leafLevel) << s.name;
    const auto c = ts.leaves[i].bounds.center();
    const auto f = plan.frame.footprint(s.key);
    EXPECT_TRUE(c[0] >= f[0] && c[0] <= f[2] && c[1] >= f[1] && c[1] <= f[3])
        << s.name << " centre (" << c[0] << ", " << c[1] << ") outside " << s.key.name();
  }
}

#ifdef CITYLOD_HAVE_DRACO
// KHR_draco_mesh_compression: two triangles encoded with Draco decode to the same positions
// (glTF Y-up turned Z-up) and UVs.
TEST(Tiles3dSmall, DracoCompressedPrimitiveDecodes) {
  draco::TriangleSoupMeshBuilder mb;
  mb.Start(2);
  const int pos = mb.AddAttribute(draco::GeometryAttribute::POSITION, 3, draco::DT_FLOAT32);
  const int tex = mb.AddAttribute(draco::GeometryAttribute::TEX_COORD, 2, draco::DT_FLOAT32);
  const float p[2][9] = {{0, 0, 0, 1, 0, 0, 0, 0, -1}, {1, 0, 0, 1, 0, -1, 0, 0, -1}};
  const float t[2][6] = {{0, 1, 1, 1, 0, 0}, {1, 1, 1, 0, 0, 0}};
  for (int f = 0; f < 2; ++f) {
    mb.SetAttributeValuesForFace(pos, draco::FaceIndex(f), &p[f][0], &p[f][3], &p[f][6]);
    mb.SetAttributeValuesForFace(tex, draco::FaceIndex(f), &t[f][0], &t[f][2], &t[f][4]);
  }
  auto dm = mb.Finalize();
  ASSERT_TRUE(dm);
  draco::Encoder enc;
  draco::EncoderBuffer buf;
  ASSERT_TRUE(enc.EncodeMeshToBuffer(*dm, &buf).ok());
  const std::vector<std::uint8_t> bin(buf.data(), buf.data() + buf.size());
  const std::string json =
      std::string(R"({"asset":{"version":"2.0"},"extensionsUsed":["KHR_draco_mesh_compression"],)") +
      R"("extensionsRequired":["KHR_draco_mesh_compression"],"scene":0,"scenes":[{"nodes":[0]}],"nodes":[{"mesh":0}],)" +
      R"("meshes":[{"primitives":[{"attributes":{"POSITION":0,"TEXCOORD_0":1},"indices":2,"extensions":)" +
      R"({"KHR_draco_mesh_compression":{"bufferView":0,"attributes":{"POSITION":)" +
      std::to_string(dm->attribute(pos)->unique_id()) + R"(,"TEXCOORD_0":)" +
      std::to_string(dm->attribute(tex)->unique_id()) + R"(}}}}]}],"buffers":[{"byteLength":)" +
      std::to_string(bin.size()) + R"(}],"bufferViews":[{"buffer":0,"byteOffset":0,"byteLength":)" +
      std::to_string(bin.size()) + R"(}],"accessors":[{"componentType":5126,"count":4,"type":"VEC3","min":[0,0,-1],)" +
      R"("max":[1,0,0]},{"componentType":5126,"count":4,"type":"VEC2"},{"componentType":5125,"count":6,"type":"SCALAR"}]})";
  const fs::path dir = oneTileTileset("draco", "t.glb", makeGlb(json, bin));
  const IngestResult r = readOnly(dir);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  ASSERT_EQ(r.mesh.triangleCount(), 2u);
  ASSERT_TRUE(r.mesh.hasUvs());
  // glTF (x, y, z) -> (x, -z, y): the quad lies in the dataset X-Y plane at z = 0, y in [0, 1].
  const Box3 b = r.mesh.bounds();
  EXPECT_NEAR(b.min[0], 0, 1e-3);
  EXPECT_NEAR(b.max[0], 1, 1e-3);
  EXPECT_NEAR(b.min[1], 0, 1e-3);
  EXPECT_NEAR(b.max[1], 1, 1e-3);
  EXPECT_NEAR(b.max[2] - b.min[2], 0, 1e-6);
  for (std::size_t i = 0; i < r.mesh.vertexCount(); ++i) {
    // uv (u, v) was chosen so that u = x and v = 1 - y_dataset.
    EXPECT_NEAR(r.mesh.uvs[2 * i], r.mesh.positions[3 * i], 1e-3);
    EXPECT_NEAR(r.mesh.uvs[2 * i + 1], 1 - r.mesh.positions[3 * i + 1], 1e-3);
  }
}
#endif

namespace {

// Bytes of a minimal PNG header (signature + IHDR) of w x h RGB: enough for readImageHeader.
std::vector<std::uint8_t> pngHeaderBytes(std::uint32_t w, std::uint32_t h) {
  std::vector<std::uint8_t> p = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n', 0, 0, 0, 13, 'I', 'H', 'D', 'R'};
  for (std::uint32_t v : {w, h})
    for (int s = 24; s >= 0; s -= 8) p.push_back(std::uint8_t(v >> s));
  p.insert(p.end(), {8, 2, 0, 0, 0, 0, 0, 0, 0});  // depth 8, RGB, then a (dummy) CRC
  return p;
}

std::string base64(const std::vector<std::uint8_t>& in) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  for (std::size_t i = 0; i < in.size(); i += 3) {
    const std::uint32_t n = std::uint32_t(in[i]) << 16 | (i + 1 < in.size() ? std::uint32_t(in[i + 1]) << 8 : 0u) |
                            (i + 2 < in.size() ? std::uint32_t(in[i + 2]) : 0u);
    out += k[(n >> 18) & 63];
    out += k[(n >> 12) & 63];
    out += i + 1 < in.size() ? k[(n >> 6) & 63] : '=';
    out += i + 2 < in.size() ? k[n & 63] : '=';
  }
  return out;
}

}  // namespace

// KHR_mesh_quantization: SHORT positions and normalized USHORT uvs interleaved in one strided
// bufferView, drawn as a non-indexed triangle strip under a scaled parent node; the texture is
// a PNG kept raw from a bufferView; KHR_texture_transform is warned about and ignored.
TEST(Tiles3dSmall, QuantizedInterleavedStripUnderNodeHierarchy) {
  const std::int16_t pos[4][3] = {{0, 0, 0}, {1, 0, 0}, {0, 0, -1}, {1, 0, -1}};
  const std::uint16_t uv[4][2] = {{0, 65535}, {65535, 65535}, {0, 0}, {65535, 0}};
  std::vector<std::uint8_t> bin(48, 0);  // stride 12: 6 bytes position, 2 padding, 4 uv
  for (int i = 0; i < 4; ++i) {
    std::memcpy(bin.data() + 12 * i, pos[i], 6);
    std::memcpy(bin.data() + 12 * i + 8, uv[i], 4);
  }
  const auto png = pngHeaderBytes(64, 32);
  bin.insert(bin.end(), png.begin(), png.end());
  const std::string json =
      R"({"asset":{"version":"2.0"},"extensionsUsed":["KHR_mesh_quantization","KHR_texture_transform"],)"
      R"("extensionsRequired":["KHR_mesh_quantization"],"scene":0,"scenes":[{"nodes":[0]}],)"
      R"("nodes":[{"scale":[2,2,2],"children":[1]},{"translation":[10,0,0],"mesh":0}],)"
      R"("meshes":[{"primitives":[{"attributes":{"POSITION":0,"TEXCOORD_0":1},"mode":5,"material":0}]}],)"
      R"("materials":[{"pbrMetallicRoughness":{"baseColorTexture":{"index":0,"extensions":)"
      R"({"KHR_texture_transform":{"scale":[2,2]}}}}}],"textures":[{"source":0}],)"
      R"("images":[{"bufferView":1,"mimeType":"image/png"}],"buffers":[{"byteLength":)" +
      std::to_string(bin.size()) + R"(}],"bufferViews":[{"buffer":0,"byteOffset":0,"byteLength":48,"byteStride":12},)"
      R"({"buffer":0,"byteOffset":48,"byteLength":)" + std::to_string(png.size()) +
      R"(}],"accessors":[{"bufferView":0,"componentType":5122,"count":4,"type":"VEC3","min":[0,0,-1],"max":[1,0,0]},)"
      R"({"bufferView":0,"byteOffset":8,"componentType":5123,"normalized":true,"count":4,"type":"VEC2"}]})";
  const fs::path dir = oneTileTileset("quantized", "t.glb", makeGlb(json, bin));
  const IngestResult r = readOnly(dir);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  bool warned = false;
  for (const auto& i : r.diagnostics.items)
    warned = warned || i.message.find("KHR_texture_transform") != std::string::npos;
  EXPECT_TRUE(warned) << r.diagnostics.summary();
  ASSERT_EQ(r.mesh.vertexCount(), 4u);
  ASSERT_EQ(r.mesh.triangleCount(), 2u);
  // glTF p -> parent * child = 2 * (p + (10,0,0)) -> Z-up (x, -z, y).
  const double want[4][3] = {{20, 0, 0}, {22, 0, 0}, {20, 2, 0}, {22, 2, 0}};
  for (std::size_t i = 0; i < 4; ++i)
    for (std::size_t k = 0; k < 3; ++k) EXPECT_DOUBLE_EQ(r.mesh.positions[3 * i + k], want[i][k]) << i << "," << k;
  ASSERT_TRUE(r.mesh.hasUvs());
  for (std::size_t i = 0; i < 4; ++i) {
    EXPECT_FLOAT_EQ(r.mesh.uvs[2 * i], uv[i][0] / 65535.f);
    EXPECT_FLOAT_EQ(r.mesh.uvs[2 * i + 1], uv[i][1] / 65535.f);
  }
  ASSERT_EQ(r.mesh.textures.size(), 1u);
  EXPECT_EQ(r.mesh.textures[0].format, ImageFormat::Png);
  EXPECT_EQ(r.mesh.textures[0].width, 64u);
  EXPECT_EQ(r.mesh.textures[0].height, 32u);
  EXPECT_EQ(r.mesh.textures[0].bytes, png) << "image bytes are kept as they are";
  for (auto ft : r.mesh.faceTexture) EXPECT_EQ(ft, 0u);
  // Strip winding alternates so both faces keep the first one's orientation.
  const auto& ix = r.mesh.indices;
  auto normalZ = [&](std::size_t t) {
    const double* a = &r.mesh.positions[3 * ix[3 * t]];
    const double* b = &r.mesh.positions[3 * ix[3 * t + 1]];
    const double* c = &r.mesh.positions[3 * ix[3 * t + 2]];
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
  };
  EXPECT_GT(normalZ(0) * normalZ(1), 0);
}

// Buffers outside the GLB: a base64 data: URI and a percent-encoded external .bin file.
TEST(Tiles3dSmall, DataUriAndExternalBuffers) {
  const float p[9] = {1, 2, 3, 2, 2, 3, 1, 3, 3};
  std::vector<std::uint8_t> posBytes(36);
  std::memcpy(posBytes.data(), p, 36);
  const std::uint32_t idx[3] = {0, 1, 2};
  std::vector<std::uint8_t> idxBytes(12);
  std::memcpy(idxBytes.data(), idx, 12);
  const std::string json =
      R"({"asset":{"version":"2.0"},"nodes":[{"mesh":0}],"meshes":[{"primitives":[{"attributes":{"POSITION":0},"indices":1}]}],)"
      R"("buffers":[{"byteLength":36,"uri":"data:application/octet-stream;base64,)" + base64(posBytes) +
      R"("},{"byteLength":12,"uri":"geo%20metry.bin"}],"bufferViews":[{"buffer":0,"byteLength":36},{"buffer":1,"byteLength":12}],)"
      R"("accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3"},)"
      R"({"bufferView":1,"componentType":5125,"count":3,"type":"SCALAR"}]})";
  const fs::path dir = oneTileTileset("uris", "t.glb", makeGlb(json, {}));
  writeBytes(dir / "geo metry.bin", idxBytes);
  const IngestResult r = readOnly(dir);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  ASSERT_EQ(r.mesh.triangleCount(), 1u);
  EXPECT_DOUBLE_EQ(r.mesh.positions[0], 1);  // no scene: the root node is read; (1,2,3) -> (1,-3,2)
  EXPECT_DOUBLE_EQ(r.mesh.positions[1], -3);
  EXPECT_DOUBLE_EQ(r.mesh.positions[2], 2);

  fs::remove(dir / "geo metry.bin");
  const IngestResult missing = readOnly(dir);
  EXPECT_TRUE(hasErrorNaming(missing.diagnostics, dir / "t.glb", "missing")) << missing.diagnostics.summary();
}

// Broken references inside the glTF JSON (same-length edits of a good file) are errors naming
// the file, never reads out of bounds.
TEST(Tiles3dBad, BrokenGltfReferencesNameTheFile) {
  const std::vector<std::pair<std::pair<std::string, std::string>, std::string>> edits = {
      {{R"("byteOffset":36)", R"("byteOffset":40)"}, "outside its buffer"},
      {{R"("count":3,"type":"SCALAR")", R"("count":9,"type":"SCALAR")"}, "run past the end"},
      {{R"("buffer":0,"byteOffset":36)", R"("buffer":7,"byteOffset":36)"}, "buffer 7 does not exist"},
      {{R"("bufferView":1,)", R"("bufferView":5,)"}, "bufferView 5 does not exist"},
      {{R"("nodes":[{"mesh":0}])", R"("nodes":[{"mesh":9}])"}, "mesh 9 does not exist"},
      {{R"("componentType":5123)", R"("componentType":5124)"}, "component type"},
      {{R"("byteLength":44)", R"("byteLength":99)"}, "BIN chunk"},
      {{R"({"asset")", R"(["asset")"}, "could not be parsed"},
  };
  int n = 0;
  for (const auto& [edit, words] : edits) {
    const auto glb = triangleGlb();
    std::string s(glb.begin(), glb.end());
    const auto at = s.find(edit.first);
    ASSERT_NE(at, std::string::npos) << edit.first;
    s.replace(at, edit.first.size(), edit.second);
    const fs::path dir = oneTileTileset("refs" + std::to_string(n++), "t.glb", std::vector<std::uint8_t>(s.begin(), s.end()));
    const IngestResult r = readOnly(dir);
    EXPECT_TRUE(hasErrorNaming(r.diagnostics, dir / "t.glb", words)) << edit.second << ": " << r.diagnostics.summary();
    EXPECT_EQ(r.mesh.triangleCount(), 0u) << edit.second;
  }
}

// ---- producer quirks (issue 21): read as meant, one warning per kind and file, counted -----

#include "stages/gltf/glb.h"
#include "stages/ingest/tiles3d/content.h"
#include "stages/ingest/tiles3d/quirks.h"

namespace {

using nlohmann::json;

// The JSON and BIN chunk of a GLB.
struct GlbParts {
  json doc;
  std::vector<std::uint8_t> bin;
};
GlbParts splitGlb(const std::uint8_t* data, std::size_t size) {
  GlbView v;
  std::string err, warn;
  EXPECT_TRUE(parseGlb(data, size, v, err, warn)) << err;
  GlbParts p;
  p.doc = json::parse(v.json);
  if (v.bin != nullptr) p.bin.assign(v.bin, v.bin + v.binSize);
  return p;
}
GlbParts splitGlb(const std::vector<std::uint8_t>& glb) { return splitGlb(glb.data(), glb.size()); }

// A b3dm's feature table JSON and its GLB.
struct B3dmParts {
  std::string featureTable;
  std::vector<std::uint8_t> glb;
};
B3dmParts splitB3dm(const std::vector<std::uint8_t>& b) {
  B3dmView v;
  std::string err, warn;
  EXPECT_TRUE(parseB3dm(b.data(), b.size(), v, err, warn)) << err;
  return {v.featureTableJson, std::vector<std::uint8_t>(b.begin() + std::ptrdiff_t(v.glbOffset),
                                                        b.begin() + std::ptrdiff_t(v.glbOffset + v.glbSize))};
}

// Every integer of `j` written as a float (what CesiumLab does): 0 -> 0.0, 5126 -> 5126.0.
void floatify(json& j) {
  if (j.is_number_integer())
    j = double(j.get<std::int64_t>());
  else if (j.is_structured())
    for (auto& v : j) floatify(v);
}

// A real Mars leaf whose glTF JSON `edit` rewrites (the binary chunk is kept).
std::vector<std::uint8_t> marsTileWith(const std::function<void(json&)>& edit) {
  const B3dmParts b = splitB3dm(readBytes(kMars / "0000.b3dm"));
  GlbParts g = splitGlb(b.glb);
  edit(g.doc);
  return makeB3dm(writeGlb(g.doc.dump(), g.bin), b.featureTable);  // writeGlb pads to 8: an aligned b3dm
}

// `glb`'s JSON text with `from` replaced by `to` (first occurrence), rewrapped.
std::vector<std::uint8_t> replacedInGlb(const std::vector<std::uint8_t>& glb, const std::string& from,
                                        const std::string& to) {
  GlbView v;
  std::string err, warn;
  EXPECT_TRUE(parseGlb(glb.data(), glb.size(), v, err, warn)) << err;
  std::string text = v.json;
  const auto at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  if (at != std::string::npos) text.replace(at, from.size(), to);
  while (!text.empty() && text.back() == ' ') text.pop_back();
  return makeGlb(text, std::vector<std::uint8_t>(v.bin, v.bin + v.binSize));
}

// The tolerated-quirk warnings of `d` whose kind is `kind`.
std::vector<std::string> quirkWarnings(const Diagnostics& d, const std::string& kind) {
  std::vector<std::string> out;
  for (const auto& i : d.items)
    if (tiles3d::toleratedKind(i) == kind) out.push_back(i.file + ": " + i.message);
  return out;
}

bool sameMesh(const Mesh& a, const Mesh& b) {
  return a.positions == b.positions && a.indices == b.indices && a.uvs == b.uvs && a.faceTexture == b.faceTexture &&
         a.textures.size() == b.textures.size() && (a.textures.empty() || a.textures[0].bytes == b.textures[0].bytes);
}

}  // namespace

// CesiumLab writes every integer of its glTF JSON as a float ("texCoord":0.0, "index":0.0,
// "componentType":5126.0, ...). The tile reads exactly as the original, with one warning that
// names the fields, counted once.
TEST(Tiles3dQuirks, IntegersWrittenAsFloatsReadAsTheOriginal) {
  const fs::path good = oneTileTileset("float-ints-orig", "t.b3dm", readBytes(kMars / "0000.b3dm"));
  const IngestResult want = readOnly(good);
  ASSERT_FALSE(want.diagnostics.hasErrors()) << want.diagnostics.summary();
  ASSERT_GT(want.mesh.triangleCount(), 0u);

  const auto quirky = marsTileWith([](json& g) {
    g["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["texCoord"] = 0;
    floatify(g);
  });
  const std::string text(quirky.begin(), quirky.end());
  ASSERT_NE(text.find("\"texCoord\":0.0"), std::string::npos);
  ASSERT_NE(text.find("\"index\":0.0"), std::string::npos);
  ASSERT_NE(text.find("\"componentType\":5126.0"), std::string::npos);
  const fs::path dir = oneTileTileset("float-ints", "t.b3dm", quirky);
  const IngestResult r = readOnly(dir);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  EXPECT_TRUE(sameMesh(r.mesh, want.mesh)) << "read as the integers they are";
  const auto w = quirkWarnings(r.diagnostics, "integer_as_float");
  ASSERT_EQ(w.size(), 1u) << "one warning per kind and file:\n" << r.diagnostics.summary();
  EXPECT_NE(w[0].find((dir / "t.b3dm").string()), std::string::npos) << w[0];
  for (const char* field : {"texCoord", "index", "componentType", "bufferView", "byteLength", "count"})
    EXPECT_NE(w[0].find(field), std::string::npos) << field << " not named in: " << w[0];
  EXPECT_EQ(tiles3d::toleratedQuirks(r.diagnostics), (std::map<std::string, std::size_t>{{"integer_as_float", 1}}))
      << r.diagnostics.summary();
}

// Exactly the two floats of the issue, one at a time: each alone is named.
TEST(Tiles3dQuirks, TexCoordAndIndexAsFloatsAreNamed) {
  for (const auto& [field, edit] :
       std::vector<std::pair<std::string, std::function<void(json&)>>>{
           {"texCoord", [](json& g) { g["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["texCoord"] = 0.0; }},
           {"index", [](json& g) { g["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["index"] = 0.0; }}}) {
    SCOPED_TRACE(field);
    const fs::path dir = oneTileTileset("float-" + field, "t.b3dm", marsTileWith(edit));
    const IngestResult r = readOnly(dir);
    ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
    ASSERT_EQ(r.mesh.textures.size(), 1u);
    for (auto ft : r.mesh.faceTexture) ASSERT_EQ(ft, 0u) << "the texture is still used";
    const auto w = quirkWarnings(r.diagnostics, "integer_as_float");
    ASSERT_EQ(w.size(), 1u) << r.diagnostics.summary();
    EXPECT_NE(w[0].find("material 0 baseColorTexture '" + field + "' is written as the float 0.0"), std::string::npos)
        << w[0];
  }
}

// Exponent notation (3.6e1 = 36, 1e0 = 1) is an integer too.
TEST(Tiles3dQuirks, IntegersInExponentNotationAreRead) {
  auto glb = replacedInGlb(triangleGlb(), R"("byteOffset":36)", R"("byteOffset":3.6e1)");
  glb = replacedInGlb(glb, R"("bufferView":1,)", R"("bufferView":1e0,)");
  const fs::path dir = oneTileTileset("exp-ints", "t.glb", glb);
  const IngestResult r = readOnly(dir);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.triangleCount(), 1u);
  const auto w = quirkWarnings(r.diagnostics, "integer_as_float");
  ASSERT_EQ(w.size(), 1u) << r.diagnostics.summary();
  EXPECT_NE(w[0].find("2 times"), std::string::npos) << w[0];
  EXPECT_NE(w[0].find("byteOffset"), std::string::npos) << w[0];
  EXPECT_NE(w[0].find("bufferView"), std::string::npos) << w[0];
}

// A fraction or an out-of-range value is no integer: the tile fails, the error names the field.
TEST(Tiles3dQuirks, NonIntegralOrOutOfRangeIntegersStayErrors) {
  const std::string mat = R"(,"materials":[{"pbrMetallicRoughness":{"baseColorTexture":{"index":0,"texCoord":0}}}],)"
                          R"("textures":[{"source":0}],"images":[{"uri":"i.png"}])";
  const std::vector<std::tuple<std::string, std::string, std::string>> cases = {
      {R"("texCoord":0)", R"("texCoord":0.5)", "'texCoord' is 0.5, not an integer"},
      {R"("index":0)", R"("index":-1)", "'index' is -1, out of range"},
      {R"("componentType":5126)", R"("componentType":5126.5)", "'componentType' is 5126.5, not an integer"},
      {R"("count":3,"type":"VEC3")", R"("count":1e30,"type":"VEC3")", "'count' is 1e+30, out of range"},
      {R"("byteOffset":36)", R"("byteOffset":"36")", "'byteOffset' is \"36\", not an integer"},
      {R"("nodes":[0])", R"("nodes":[0.25])", "'nodes' is 0.25, not an integer"},
  };
  int n = 0;
  for (const auto& [from, to, words] : cases) {
    SCOPED_TRACE(to);
    const fs::path dir = oneTileTileset("bad-int" + std::to_string(n++), "t.glb",
                                        replacedInGlb(triangleGlb(2, mat), from, to));
    writeBytes(dir / "i.png", pngHeaderBytes(4, 4));
    const IngestResult r = readOnly(dir);
    EXPECT_TRUE(hasErrorNaming(r.diagnostics, dir / "t.glb", words)) << r.diagnostics.summary();
    EXPECT_EQ(r.mesh.triangleCount(), 0u);
  }
}

// b3dm byteLength and table lengths off the 8-byte grid, an unpadded GLB at the end, and GLB
// chunk lengths that are not multiples of 4: read as they are, with a warning each.
TEST(Tiles3dQuirks, MisalignedB3dmAndGlbAreReadWithAWarning) {
  // GLB whose JSON chunk is not padded (length 4k+1) and whose BIN chunk follows at once.
  const auto good = splitGlb(triangleGlb());
  std::string js = good.doc.dump();
  while (js.size() % 4 != 1) js.push_back(' ');
  std::vector<std::uint8_t> glb = {'g', 'l', 'T', 'F'};
  put32(glb, 2);
  put32(glb, std::uint32_t(12 + 8 + js.size() + 8 + good.bin.size()));
  put32(glb, std::uint32_t(js.size()));
  put32(glb, 0x4E4F534A);
  glb.insert(glb.end(), js.begin(), js.end());
  put32(glb, std::uint32_t(good.bin.size()));
  put32(glb, 0x004E4942);
  glb.insert(glb.end(), good.bin.begin(), good.bin.end());
  // b3dm: feature table JSON of 18 bytes (ends at 46), no padding anywhere; total length odd.
  const std::string ft = R"({"BATCH_LENGTH":0})";
  std::vector<std::uint8_t> b = {'b', '3', 'd', 'm'};
  put32(b, 1);
  put32(b, std::uint32_t(28 + ft.size() + glb.size()));
  put32(b, std::uint32_t(ft.size()));
  put32(b, 0);
  put32(b, 0);
  put32(b, 0);
  b.insert(b.end(), ft.begin(), ft.end());
  b.insert(b.end(), glb.begin(), glb.end());
  ASSERT_NE(b.size() % 8, 0u);

  const fs::path dir = oneTileTileset("misaligned", "t.b3dm", b);
  const IngestResult r = readOnly(dir);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  ASSERT_EQ(r.mesh.triangleCount(), 1u);
  EXPECT_DOUBLE_EQ(r.mesh.positions[0], 1);
  const auto wb = quirkWarnings(r.diagnostics, "b3dm_misaligned");
  ASSERT_EQ(wb.size(), 1u) << r.diagnostics.summary();
  EXPECT_NE(wb[0].find("feature table JSON ends at byte 46"), std::string::npos) << wb[0];
  EXPECT_NE(wb[0].find("byteLength " + std::to_string(b.size()) + " is not a multiple of 8"), std::string::npos) << wb[0];
  const auto wg = quirkWarnings(r.diagnostics, "glb_chunk_misaligned");
  ASSERT_EQ(wg.size(), 1u) << r.diagnostics.summary();
  EXPECT_NE(wg[0].find("not a multiple of 4"), std::string::npos) << wg[0];

  // Real data: the Mars set ships 0001.b3dm with byteLength 18916 (the GLB is not padded).
  const auto mars = readBytes(kMars / "0001.b3dm");
  Mesh m;
  Diagnostics d;
  ASSERT_TRUE(tiles3d::readContent(mars.data(), mars.size(), "0001.b3dm", kMars.string(), {}, IngestOptions{}, m, d))
      << d.summary();
  const auto wm = quirkWarnings(d, "b3dm_misaligned");
  ASSERT_EQ(wm.size(), 1u) << d.summary();
  EXPECT_NE(wm[0].find("byteLength 18916 is not a multiple of 8"), std::string::npos) << wm[0];
}

// A root tile without `refine` reads as REPLACE; a child inherits; an external tileset's root
// without one inherits the referring tile's; lower-case values are read as meant.
TEST(Tiles3dQuirks, MissingRefineIsInherited) {
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "tiles3d" / "refine";
  fs::remove_all(dir);
  fs::create_directories(dir);
  writeBytes(dir / "a.glb", triangleGlb());
  writeBytes(dir / "b.glb", triangleGlb());
  const std::string box = R"("boundingVolume":{"box":[0,0,0,10,0,0,0,10,0,0,0,10]})";
  auto tileset = [&](const std::string& rootRefine) {
    std::ofstream(dir / "tileset.json") << R"({"asset":{"version":"1.0"},"geometricError":2,"root":{)" << box
                                        << R"(,"geometricError":1,)" << rootRefine
                                        << R"("content":{"uri":"a.glb"},"children":[{)" << box
                                        << R"(,"geometricError":0,"content":{"uri":"b.glb"}}]}})";
  };
  tileset("");
  IngestPlan plan = planTiles3d(dir.string(), IngestOptions{});
  ASSERT_FALSE(plan.diagnostics.hasErrors()) << plan.diagnostics.summary();
  ASSERT_EQ(plan.sources.size(), 1u) << "REPLACE: the root's content is not input";
  EXPECT_EQ(plan.sources[0].name, "b.glb");
  const auto w = quirkWarnings(plan.diagnostics, "refine_missing");
  ASSERT_EQ(w.size(), 1u) << plan.diagnostics.summary();
  EXPECT_NE(w[0].find("read as REPLACE"), std::string::npos) << w[0];
  EXPECT_EQ(w[0].rfind((dir / "tileset.json").string(), 0), 0u) << "names the tileset file: " << w[0];

  tileset(R"("refine":"add",)");
  plan = planTiles3d(dir.string(), IngestOptions{});
  EXPECT_EQ(plan.sources.size(), 2u) << "ADD (inherited by the child): both contents are input";
  EXPECT_TRUE(tiles3d::toleratedQuirks(plan.diagnostics).empty()) << plan.diagnostics.summary();

  tileset(R"("refine":"MERGE",)");  // no such refinement: the default (REPLACE) is read
  plan = planTiles3d(dir.string(), IngestOptions{});
  EXPECT_EQ(plan.sources.size(), 1u);
  const auto wi = quirkWarnings(plan.diagnostics, "refine_invalid");
  ASSERT_EQ(wi.size(), 1u) << plan.diagnostics.summary();
  EXPECT_NE(wi[0].find("tile root has refine \"MERGE\""), std::string::npos) << wi[0];

  // External tileset: its root has no refine and inherits ADD from the referring tile.
  std::ofstream(dir / "ext.json") << R"({"asset":{"version":"1.0"},"geometricError":1,"root":{)" << box
                                  << R"(,"geometricError":1,"content":{"uri":"a.glb"},"children":[{)" << box
                                  << R"(,"geometricError":0,"content":{"uri":"b.glb"}}]}})";
  std::ofstream(dir / "tileset.json") << R"({"asset":{"version":"1.0"},"geometricError":2,"root":{)" << box
                                      << R"(,"geometricError":1,"refine":"ADD","content":{"uri":"ext.json"}}})";
  plan = planTiles3d(dir.string(), IngestOptions{});
  ASSERT_FALSE(plan.diagnostics.hasErrors()) << plan.diagnostics.summary();
  EXPECT_EQ(plan.sources.size(), 2u) << plan.diagnostics.summary();
  const auto we = quirkWarnings(plan.diagnostics, "refine_missing");
  ASSERT_EQ(we.size(), 1u) << plan.diagnostics.summary();
  EXPECT_NE(we[0].find((dir / "ext.json").string()), std::string::npos) << we[0];
  EXPECT_NE(we[0].find("read as ADD"), std::string::npos) << we[0];
}

// 3D Tiles 1.0 pre-release `url` and an empty `children` array.
TEST(Tiles3dQuirks, ContentUrlAndEmptyChildrenAreRead) {
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "tiles3d" / "url";
  fs::remove_all(dir);
  fs::create_directories(dir);
  writeBytes(dir / "t.glb", triangleGlb());
  std::ofstream(dir / "tileset.json")
      << R"({"asset":{"version":"0.0"},"geometricError":1,"root":{"refine":"REPLACE","boundingVolume":{"box":[0,0,0,10,0,0,0,10,0,0,0,10]},)"
      << R"("geometricError":0,"content":{"url":"t.glb"},"children":[]}})";
  IngestPlan plan;
  const IngestResult r = readOnly(dir, &plan);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.triangleCount(), 1u);
  EXPECT_EQ(quirkWarnings(plan.diagnostics, "content_url").size(), 1u) << plan.diagnostics.summary();
  const auto w = quirkWarnings(plan.diagnostics, "empty_children");
  ASSERT_EQ(w.size(), 1u) << plan.diagnostics.summary();
  EXPECT_NE(w[0].find("tile root has an empty children array"), std::string::npos) << w[0];
}

// Point clouds and other contents that are no mesh input are skipped, counted, and the tile
// beside them is read; a .b3dm that is really a point cloud fails naming what it is.
TEST(Tiles3dQuirks, NonMeshContentsAreSkippedAndCounted) {
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "tiles3d" / "pnts";
  fs::remove_all(dir);
  fs::create_directories(dir);
  writeBytes(dir / "t.glb", triangleGlb());
  std::vector<std::uint8_t> pnts = {'p', 'n', 't', 's'};
  put32(pnts, 1);
  put32(pnts, 28);
  pnts.resize(28, 0);
  for (const char* f : {"a.pnts", "b.pnts", "c.i3dm", "d.cmpt"}) writeBytes(dir / f, pnts);
  const std::string box = R"("boundingVolume":{"box":[0,0,0,10,0,0,0,10,0,0,0,10]},"geometricError":0)";
  std::ofstream(dir / "tileset.json")
      << R"({"asset":{"version":"1.0"},"geometricError":1,"root":{"refine":"ADD",)" << box
      << R"(,"content":{"uri":"t.glb"},"children":[{)" << box << R"(,"content":{"uri":"a.pnts"}},{)" << box
      << R"(,"content":{"uri":"b.pnts"}},{)" << box << R"(,"content":{"uri":"c.i3dm"}},{)" << box
      << R"(,"content":{"uri":"d.cmpt"}}]}})";
  IngestPlan plan;
  const IngestResult r = readOnly(dir, &plan);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.triangleCount(), 1u);
  const auto w = quirkWarnings(plan.diagnostics, "point_cloud_content");
  ASSERT_EQ(w.size(), 1u) << plan.diagnostics.summary();
  EXPECT_NE(w[0].find("2 times"), std::string::npos) << w[0];
  const auto u = quirkWarnings(plan.diagnostics, "unsupported_content");
  ASSERT_EQ(u.size(), 1u) << plan.diagnostics.summary();
  EXPECT_NE(u[0].find(".i3dm"), std::string::npos) << u[0];
  EXPECT_NE(u[0].find(".cmpt"), std::string::npos) << u[0];
  EXPECT_EQ(tiles3d::toleratedQuirks(plan.diagnostics),
            (std::map<std::string, std::size_t>{{"point_cloud_content", 1}, {"unsupported_content", 1}}));

  const fs::path fake = oneTileTileset("pnts-as-b3dm", "t.b3dm", pnts);
  const IngestResult f = readOnly(fake);
  EXPECT_TRUE(hasErrorNaming(f.diagnostics, fake / "t.b3dm", "point cloud (pnts)")) << f.diagnostics.summary();
}

// KHR_materials_unlit used but not declared in extensionsUsed: read, noted once.
TEST(Tiles3dQuirks, UndeclaredUnlitIsToleratedWithAWarning) {
  const std::string mat = R"(,"materials":[{"extensions":{"KHR_materials_unlit":{}}}])";
  const fs::path dir = oneTileTileset("unlit", "t.glb", triangleGlb(2, mat));
  const IngestResult r = readOnly(dir);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.triangleCount(), 1u);
  const auto w = quirkWarnings(r.diagnostics, "undeclared_extension");
  ASSERT_EQ(w.size(), 1u) << r.diagnostics.summary();
  EXPECT_NE(w[0].find("KHR_materials_unlit is used (materials[0]) but not listed in extensionsUsed"), std::string::npos)
      << w[0];
  // Declared: nothing to say (the Mars tiles declare it).
  const fs::path ok = oneTileTileset("unlit-declared", "t.glb",
                                     triangleGlb(2, mat, R"(,"extensionsUsed":["KHR_materials_unlit"])"));
  const IngestResult rd = readOnly(ok);
  ASSERT_FALSE(rd.diagnostics.hasErrors()) << rd.diagnostics.summary();
  EXPECT_TRUE(tiles3d::toleratedQuirks(rd.diagnostics).empty()) << rd.diagnostics.summary();
}

// A bufferView target that disagrees with its use (ARRAY_BUFFER on indices, ELEMENT_ARRAY_BUFFER
// on positions) is read by its use, with a warning; matching targets say nothing.
TEST(Tiles3dQuirks, BufferViewTargetThatDisagreesIsReadByUse) {
  auto glb = replacedInGlb(triangleGlb(), R"("byteOffset":36,"byteLength":6)", R"("byteOffset":36,"byteLength":6,"target":34962)");
  glb = replacedInGlb(glb, R"("byteOffset":0,"byteLength":36)", R"("byteOffset":0,"byteLength":36,"target":34963)");
  const fs::path dir = oneTileTileset("target", "t.glb", glb);
  const IngestResult r = readOnly(dir);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.triangleCount(), 1u);
  const auto w = quirkWarnings(r.diagnostics, "buffer_view_target");
  ASSERT_EQ(w.size(), 1u) << r.diagnostics.summary();
  EXPECT_NE(w[0].find("2 times"), std::string::npos) << w[0];
  EXPECT_NE(w[0].find("bufferView"), std::string::npos) << w[0];

  auto right = replacedInGlb(triangleGlb(), R"("byteOffset":36,"byteLength":6)", R"("byteOffset":36,"byteLength":6,"target":34963)");
  right = replacedInGlb(right, R"("byteOffset":0,"byteLength":36)", R"("byteOffset":0,"byteLength":36,"target":34962)");
  const IngestResult rr = readOnly(oneTileTileset("target-ok", "t.glb", right));
  ASSERT_FALSE(rr.diagnostics.hasErrors()) << rr.diagnostics.summary();
  EXPECT_TRUE(quirkWarnings(rr.diagnostics, "buffer_view_target").empty()) << rr.diagnostics.summary();
}

// ---- material sidedness ---------------------------------------------------------------------

// Mesh::doubleSided from the glTF materials: true when any primitive's material is
// doubleSided, false when all are single-sided (glTF's default, also without a material).
TEST(Tiles3dSmall, DoubleSidedFollowsTheMaterials) {
  struct Case {
    std::string name, material;
    bool want;
  };
  for (const Case& c : std::vector<Case>{{"none", "", false},
                                         {"default", R"(,"materials":[{}])", false},
                                         {"single", R"(,"materials":[{"doubleSided":false}])", false},
                                         {"double", R"(,"materials":[{"doubleSided":true}])", true},
                                         {"number", R"(,"materials":[{"doubleSided":1}])", true}}) {
    SCOPED_TRACE(c.name);
    const IngestResult r = readOnly(oneTileTileset("sided-" + c.name, "t.glb", triangleGlb(2, c.material)));
    ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
    EXPECT_EQ(r.mesh.doubleSided, c.want);
    EXPECT_EQ(quirkWarnings(r.diagnostics, "double_sided_not_boolean").size(), c.name == "number" ? 1u : 0u)
        << r.diagnostics.summary();
  }
  // Two primitives, one double-sided and one without a material: the mesh draws both sides.
  auto twoPrims = [](const std::string& second) {
    return replacedInGlb(triangleGlb(2, R"(,"materials":[{"doubleSided":false},{"doubleSided":true}])"),
                         R"("material":0})", R"("material":0},{"attributes":{"POSITION":0},"indices":1)" + second + "}");
  };
  const IngestResult mixed = readOnly(oneTileTileset("sided-mixed", "t.glb", twoPrims(R"(,"material":1)")));
  ASSERT_FALSE(mixed.diagnostics.hasErrors()) << mixed.diagnostics.summary();
  EXPECT_EQ(mixed.mesh.triangleCount(), 2u);
  EXPECT_TRUE(mixed.mesh.doubleSided);
  const IngestResult single = readOnly(oneTileTileset("sided-single2", "t.glb", twoPrims("")));
  ASSERT_FALSE(single.diagnostics.hasErrors()) << single.diagnostics.summary();
  EXPECT_EQ(single.mesh.triangleCount(), 2u);
  EXPECT_FALSE(single.mesh.doubleSided) << "material 0 single-sided, the second primitive has the default material";
  // The Mars landform materials say nothing: single-sided terrain.
  const IngestResult mars = readOnly(oneTileTileset("sided-mars", "t.b3dm", readBytes(kMars / "0000.b3dm")));
  ASSERT_FALSE(mars.diagnostics.hasErrors()) << mars.diagnostics.summary();
  EXPECT_FALSE(mars.mesh.doubleSided);
}
