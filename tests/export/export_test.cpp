// Export: encodeNode (glb/b3dm), contentPath, buildTilesetJson.
#include "stages/export/export.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cstring>
#include <map>
#include <set>

#include <draco/compression/decode.h>
#include <nlohmann/json.hpp>

#include "stages/export/glb.h"
#include "tests/export/fixtures.h"

namespace citylod {
namespace {

using json = nlohmann::json;
using citylod::testing::makeGrid;
using citylod::testing::makeTexture;
using citylod::testing::nodeFor;

/// One primitive read back from a glb, positions in the dataset frame (Z up).
struct ReadPrimitive {
  std::vector<double> positions;
  std::vector<float> uvs;
  std::vector<std::uint32_t> indices;
  int material = -1;
  std::vector<std::uint8_t> image;  ///< embedded image bytes (empty when untextured)
};

/// A reader independent of the checker: GLB chunks, Draco or plain accessors, node
/// translation, glTF Y-up back to Z-up.
struct ReadGlb {
  json gltf;
  std::vector<ReadPrimitive> prims;
};

ReadGlb readGlb(const std::vector<std::uint8_t>& bytes) {
  ReadGlb r;
  GlbView v;
  std::string err;
  EXPECT_TRUE(parseGlb(bytes.data(), bytes.size(), v, err)) << err;
  r.gltf = json::parse(v.json);
  const json& g = r.gltf;
  auto view = [&](std::size_t i) {
    const auto& bv = g["bufferViews"][i];
    return std::make_pair(v.bin + bv.value("byteOffset", 0), bv["byteLength"].get<std::size_t>());
  };
  const auto& t = g["nodes"][0]["translation"];
  const double tx = t[0], ty = t[1], tz = t[2];
  for (const auto& p : g["meshes"][0]["primitives"]) {
    ReadPrimitive rp;
    rp.material = p["material"];
    std::vector<float> pos;
    if (p.contains("extensions")) {
      const auto& ext = p["extensions"]["KHR_draco_mesh_compression"];
      auto [data, len] = view(ext["bufferView"]);
      draco::DecoderBuffer in;
      in.Init(reinterpret_cast<const char*>(data), len);
      draco::Decoder dec;
      auto res = dec.DecodeMeshFromBuffer(&in);
      EXPECT_TRUE(res.ok());
      auto m = std::move(res).value();
      const auto* pa = m->GetAttributeByUniqueId(ext["attributes"]["POSITION"]);
      pos.resize(m->num_points() * 3);
      for (std::uint32_t i = 0; i < m->num_points(); ++i)
        pa->ConvertValue<float>(pa->mapped_index(draco::PointIndex(i)), 3, &pos[3 * i]);
      if (ext["attributes"].contains("TEXCOORD_0")) {
        const auto* ua = m->GetAttributeByUniqueId(ext["attributes"]["TEXCOORD_0"]);
        rp.uvs.resize(m->num_points() * 2);
        for (std::uint32_t i = 0; i < m->num_points(); ++i)
          ua->ConvertValue<float>(ua->mapped_index(draco::PointIndex(i)), 2, &rp.uvs[2 * i]);
      }
      for (std::uint32_t f = 0; f < m->num_faces(); ++f)
        for (int k = 0; k < 3; ++k) rp.indices.push_back(m->face(draco::FaceIndex(f))[k].value());
    } else {
      const auto& pa = g["accessors"][p["attributes"]["POSITION"].get<std::size_t>()];
      auto [pd, pl] = view(pa["bufferView"]);
      pos.resize(pa["count"].get<std::size_t>() * 3);
      EXPECT_EQ(pl, pos.size() * 4);
      std::memcpy(pos.data(), pd, pos.size() * 4);
      if (p["attributes"].contains("TEXCOORD_0")) {
        const auto& ua = g["accessors"][p["attributes"]["TEXCOORD_0"].get<std::size_t>()];
        auto [ud, ul] = view(ua["bufferView"]);
        rp.uvs.resize(ua["count"].get<std::size_t>() * 2);
        EXPECT_EQ(ul, rp.uvs.size() * 4);
        std::memcpy(rp.uvs.data(), ud, rp.uvs.size() * 4);
      }
      const auto& ia = g["accessors"][p["indices"].get<std::size_t>()];
      auto [id, il] = view(ia["bufferView"]);
      const int ct = ia["componentType"];
      const std::size_t size = ct == 5121 ? 1 : ct == 5123 ? 2 : 4;
      for (std::size_t i = 0; i < ia["count"].get<std::size_t>(); ++i) {
        std::uint32_t x = 0;
        std::memcpy(&x, id + i * size, size);
        rp.indices.push_back(x);
      }
      EXPECT_EQ(il, ia["count"].get<std::size_t>() * size);
    }
    for (std::size_t i = 0; i < pos.size(); i += 3) {  // glTF (x, y, z) -> dataset (x, -z, y)
      rp.positions.insert(rp.positions.end(), {pos[i] + tx, -(pos[i + 2] + tz), pos[i + 1] + ty});
    }
    const auto& mat = g["materials"][rp.material];
    if (mat["pbrMetallicRoughness"].contains("baseColorTexture")) {
      const auto& tex = g["textures"][mat["pbrMetallicRoughness"]["baseColorTexture"]["index"].get<std::size_t>()];
      const std::size_t src = tex.contains("source") ? tex["source"].get<std::size_t>()
                                                     : tex["extensions"]["EXT_texture_webp"]["source"].get<std::size_t>();
      auto [d, l] = view(g["images"][src]["bufferView"]);
      rp.image.assign(d, d + l);
    }
    r.prims.push_back(std::move(rp));
  }
  return r;
}

/// Every read-back triangle matches a source triangle of the same texture (same corners, same
/// winding, positions within `posTol`, UVs within `uvTol`), and the counts agree.
void expectSameGeometry(const Mesh& src, const ReadGlb& r, double posTol, double uvTol) {
  std::map<std::string, std::uint32_t> texOfImage;  // image bytes -> source texture
  for (std::uint32_t t = 0; t < src.textures.size(); ++t)
    texOfImage[std::string(src.textures[t].bytes.begin(), src.textures[t].bytes.end())] = t;
  // Untextured primitives carry no UVs, so their wedges that share a position are one vertex:
  // name every source vertex by the first vertex with the same position.
  std::vector<std::uint32_t> posCanon(src.vertexCount());
  for (std::uint32_t s = 0; s < src.vertexCount(); ++s) {
    posCanon[s] = s;
    for (std::uint32_t q = 0; q < s; ++q)
      if (std::equal(&src.positions[3 * s], &src.positions[3 * s + 3], &src.positions[3 * q])) {
        posCanon[s] = q;
        break;
      }
  }
  std::multiset<std::array<std::uint32_t, 4>> expected, got;
  for (std::size_t t = 0; t < src.triangleCount(); ++t) {
    std::array<std::uint32_t, 3> c{src.indices[3 * t], src.indices[3 * t + 1], src.indices[3 * t + 2]};
    if (src.faceTexture[t] == kNoTexture)
      for (auto& v : c) v = posCanon[v];
    std::rotate(c.begin(), std::min_element(c.begin(), c.end()), c.end());
    expected.insert({src.faceTexture[t], c[0], c[1], c[2]});
  }
  for (const auto& p : r.prims) {
    const std::uint32_t tex = p.image.empty() ? kNoTexture : texOfImage.at(std::string(p.image.begin(), p.image.end()));
    // Nearest source vertex of each read vertex (brute force: the meshes are tiny).
    std::vector<std::uint32_t> match(p.positions.size() / 3);
    for (std::size_t i = 0; i < match.size(); ++i) {
      double best = 1e300;
      for (std::uint32_t s = 0; s < src.vertexCount(); ++s) {
        double d = 0;
        for (int k = 0; k < 3; ++k) d = std::max(d, std::abs(p.positions[3 * i + k] - src.positions[3 * s + k]));
        if (!p.uvs.empty())
          for (int k = 0; k < 2; ++k) d = std::max(d, std::abs(p.uvs[2 * i + k] - src.uvs[2 * s + k]) * posTol / uvTol);
        if (d < best) {
          best = d;
          match[i] = s;
        }
      }
      ASSERT_LE(best, posTol) << "read vertex " << i << " is not near any source vertex";
      if (p.uvs.empty()) match[i] = posCanon[match[i]];
    }
    for (std::size_t t = 0; t < p.indices.size(); t += 3) {
      std::array<std::uint32_t, 3> c{match[p.indices[t]], match[p.indices[t + 1]], match[p.indices[t + 2]]};
      std::rotate(c.begin(), std::min_element(c.begin(), c.end()), c.end());
      got.insert({tex, c[0], c[1], c[2]});
    }
  }
  EXPECT_EQ(got, expected) << "triangles, their textures or their winding changed";
}

TEST(Export, DracoGlbRoundTripsPositionsAndUvsWithinQuantization) {
  const Mesh m = makeGrid(1000.0, 2000.0, 50.0, 40.0, 6);
  Diagnostics d;
  ExportOptions o;
  const auto glb = encodeNode(m, o, d);
  ASSERT_FALSE(d.hasErrors()) << d.summary();
  const ReadGlb r = readGlb(glb);
  // 16 bits over a 40 m box: half a step is 0.3 mm; UVs 14 bits over [0.1, 0.9].
  expectSameGeometry(m, r, 40.0 / 65535.0 + 1e-4, 1.0 / 16383.0 + 1e-6);
  EXPECT_EQ(r.gltf["extensionsRequired"], json({"KHR_draco_mesh_compression"}));
}

TEST(Export, PlainGlbRoundTripsPositionsToFloatPrecision) {
  const Mesh m = makeGrid(-300.0, 12.0, 5.0, 10.0, 3);
  Diagnostics d;
  ExportOptions o;
  o.draco = false;
  const ReadGlb r = readGlb(encodeNode(m, o, d));
  ASSERT_FALSE(d.hasErrors()) << d.summary();
  expectSameGeometry(m, r, 1e-5, 1e-7);
  EXPECT_FALSE(r.gltf.contains("extensionsRequired"));
}

TEST(Export, NodeTranslationIsContentCentreInYUp) {
  const Mesh m = makeGrid(1000.0, 2000.0, 50.0, 40.0, 4);
  Diagnostics d;
  const ReadGlb r = readGlb(encodeNode(m, ExportOptions{}, d));
  const auto c = m.bounds().center();
  const auto& t = r.gltf["nodes"][0]["translation"];
  EXPECT_DOUBLE_EQ(t[0].get<double>(), c[0]);
  EXPECT_DOUBLE_EQ(t[1].get<double>(), c[2]);
  EXPECT_DOUBLE_EQ(t[2].get<double>(), -c[1]);
}

TEST(Export, IsDeterministic) {
  const Mesh m = makeGrid(10.0, 20.0, 0.0, 30.0, 5);
  Mesh copy = m;
  Diagnostics d;
  for (bool b3dm : {false, true}) {
    ExportOptions o;
    o.b3dm = b3dm;
    const auto a = encodeNode(m, o, d);
    const auto b = encodeNode(copy, o, d);
    ASSERT_FALSE(a.empty());
    EXPECT_EQ(a, b) << "two encodings of the same mesh differ (b3dm=" << b3dm << ")";
  }
}

TEST(Export, OnePrimitivePerTextureWithUnlitMaterialsAndClampSampler) {
  const Mesh m = makeGrid(0.0, 0.0, 0.0, 8.0, 4, 2, true);  // 2 textures + untextured row
  Diagnostics d;
  const ReadGlb r = readGlb(encodeNode(m, ExportOptions{}, d));
  const json& g = r.gltf;
  ASSERT_EQ(g["meshes"][0]["primitives"].size(), 3u);
  ASSERT_EQ(g["materials"].size(), 3u);
  std::set<int> materials;
  int untextured = 0;
  for (const auto& p : g["meshes"][0]["primitives"]) materials.insert(p["material"].get<int>());
  EXPECT_EQ(materials.size(), 3u) << "each primitive needs its own material";
  for (const auto& mat : g["materials"]) {
    EXPECT_TRUE(mat["extensions"].contains("KHR_materials_unlit"));
    if (!mat["pbrMetallicRoughness"].contains("baseColorTexture")) ++untextured;
  }
  EXPECT_EQ(untextured, 1);
  EXPECT_NE(std::find(g["extensionsUsed"].begin(), g["extensionsUsed"].end(), "KHR_materials_unlit"),
            g["extensionsUsed"].end());
  ASSERT_EQ(g["samplers"].size(), 1u);
  EXPECT_EQ(g["samplers"][0]["wrapS"], 33071);
  EXPECT_EQ(g["samplers"][0]["wrapT"], 33071);
  EXPECT_EQ(g["samplers"][0]["magFilter"], 9729);
  EXPECT_EQ(g["samplers"][0]["minFilter"], 9987);
  // The untextured primitive carries no TEXCOORD_0 (nothing samples it).
  for (const auto& p : r.prims)
    if (p.image.empty()) {
      EXPECT_TRUE(p.uvs.empty());
    }
}

TEST(Export, MaterialsAreDoubleSidedWhereTheMeshIs) {
  // Mesh::doubleSided (the source draws both sides): every material says so; a single-sided
  // mesh writes no key (glTF's default false).
  for (const bool sides : {true, false}) {
    Mesh m = makeGrid(0.0, 0.0, 0.0, 8.0, 4, 2, true);
    m.doubleSided = sides;
    Diagnostics d;
    const ReadGlb r = readGlb(encodeNode(m, ExportOptions{}, d));
    ASSERT_EQ(r.gltf["materials"].size(), 3u);
    for (const auto& mat : r.gltf["materials"]) {
      EXPECT_EQ(mat.contains("doubleSided"), sides) << mat.dump();
      if (sides) {
        EXPECT_EQ(mat["doubleSided"], true);
      }
    }
  }
}

TEST(Export, SourceJpegIsEmbeddedUntouched) {
  const Mesh m = makeGrid(0.0, 0.0, 0.0, 8.0, 2, 1, false);
  Diagnostics d;
  const ReadGlb r = readGlb(encodeNode(m, ExportOptions{}, d));
  ASSERT_EQ(r.prims.size(), 1u);
  EXPECT_EQ(r.prims[0].image, m.textures[0].bytes);
  EXPECT_EQ(r.gltf["images"][0]["mimeType"], "image/jpeg");
}

TEST(Export, PngTextureIsReencodedAsJpeg) {
  const Mesh m = makeGrid(0.0, 0.0, 0.0, 8.0, 2, 1, false, ".png");
  ASSERT_EQ(m.textures[0].format, ImageFormat::Png);
  Diagnostics d;
  const ReadGlb r = readGlb(encodeNode(m, ExportOptions{}, d));
  ASSERT_EQ(r.prims.size(), 1u);
  const auto& img = r.prims[0].image;
  EXPECT_EQ(sniffImageFormat(img.data(), img.size()), ImageFormat::Jpeg);
  EXPECT_EQ(r.gltf["images"][0]["mimeType"], "image/jpeg");
  const cv::Mat decoded = cv::imdecode(img, cv::IMREAD_COLOR);
  EXPECT_EQ(decoded.cols, 64);
  EXPECT_EQ(decoded.rows, 32);
}

TEST(Export, WebpUsesExtTextureWebpAsRequired) {
  if (!cv::haveImageWriter(".webp")) GTEST_SKIP() << "OpenCV built without WebP";
  const Mesh m = makeGrid(0.0, 0.0, 0.0, 8.0, 2, 1, false);
  Diagnostics d;
  ExportOptions o;
  o.imageFormat = "webp";
  const ReadGlb r = readGlb(encodeNode(m, o, d));
  ASSERT_FALSE(d.hasErrors()) << d.summary();
  const json& g = r.gltf;
  EXPECT_NE(std::find(g["extensionsRequired"].begin(), g["extensionsRequired"].end(), "EXT_texture_webp"),
            g["extensionsRequired"].end());
  EXPECT_FALSE(g["textures"][0].contains("source"));
  EXPECT_EQ(g["images"][0]["mimeType"], "image/webp");
  const auto& img = r.prims[0].image;
  EXPECT_EQ(sniffImageFormat(img.data(), img.size()), ImageFormat::Webp);
}

TEST(Export, PositionMinMaxAreThoseOfTheDecodedData) {
  const Mesh m = makeGrid(123.456, -789.01, 33.3, 17.7, 5);
  Diagnostics d;
  for (bool draco : {true, false}) {
    ExportOptions o;
    o.draco = draco;
    o.dracoPositionBits = 11;  // coarse, so quantization moves the extremes visibly
    const auto glb = encodeNode(m, o, d);
    const ReadGlb r = readGlb(glb);
    const auto& t = r.gltf["nodes"][0]["translation"];
    for (std::size_t pi = 0; pi < r.prims.size(); ++pi) {
      const auto& acc = r.gltf["accessors"][r.gltf["meshes"][0]["primitives"][pi]["attributes"]["POSITION"].get<std::size_t>()];
      const auto& p = r.prims[pi].positions;
      EXPECT_EQ(acc["count"].get<std::size_t>(), p.size() / 3);
      // Back to glTF-local float values: (x, y, z)_dataset -> (x, z, -y) - translation.
      std::array<float, 3> lo{1e30f, 1e30f, 1e30f}, hi{-1e30f, -1e30f, -1e30f};
      for (std::size_t i = 0; i < p.size(); i += 3) {
        const float g[3] = {float(p[i] - t[0].get<double>()), float(p[i + 2] - t[1].get<double>()),
                            float(-p[i + 1] - t[2].get<double>())};
        for (int k = 0; k < 3; ++k) {
          lo[k] = std::min(lo[k], g[k]);
          hi[k] = std::max(hi[k], g[k]);
        }
      }
      for (int k = 0; k < 3; ++k) {
        EXPECT_NEAR(acc["min"][k].get<double>(), lo[k], 1e-5) << "draco=" << draco << " axis " << k;
        EXPECT_NEAR(acc["max"][k].get<double>(), hi[k], 1e-5) << "draco=" << draco << " axis " << k;
      }
    }
  }
}

TEST(Export, IndexComponentTypeIsTheSmallestThatFits) {
  for (auto [n, expected] : {std::pair{3, 5121}, std::pair{10, 5123}, std::pair{130, 5125}}) {
    // n x n quads with 4 wedge vertices each: 36, 400, 67600 vertices.
    const Mesh m = makeGrid(0.0, 0.0, 0.0, 10.0, n, 1, false);
    for (bool draco : {true, false}) {
      ExportOptions o;
      o.draco = draco;
      Diagnostics d;
      const ReadGlb r = readGlb(encodeNode(m, o, d));
      const auto& acc = r.gltf["accessors"][r.gltf["meshes"][0]["primitives"][0]["indices"].get<std::size_t>()];
      EXPECT_EQ(acc["componentType"], expected) << n << "x" << n << " quads, draco=" << draco;
    }
  }
}

TEST(Export, B3dmHasA28ByteHeaderAndAlignedSections) {
  const Mesh m = makeGrid(0.0, 0.0, 0.0, 8.0, 2);
  ExportOptions o;
  o.b3dm = true;
  Diagnostics d;
  const auto b = encodeNode(m, o, d);
  ASSERT_GE(b.size(), 28u);
  EXPECT_EQ(std::memcmp(b.data(), "b3dm", 4), 0);
  auto u32 = [&](std::size_t at) {
    std::uint32_t v;
    std::memcpy(&v, &b[at], 4);
    return v;
  };
  EXPECT_EQ(u32(4), 1u);
  EXPECT_EQ(u32(8), b.size());
  const std::uint32_t ft = u32(12);
  EXPECT_EQ((28 + ft) % 8, 0u);
  EXPECT_EQ(u32(16), 0u);
  EXPECT_EQ(u32(20), 0u);
  EXPECT_EQ(u32(24), 0u);
  EXPECT_EQ(json::parse(std::string(b.begin() + 28, b.begin() + 28 + ft)), json({{"BATCH_LENGTH", 0}}));
  EXPECT_EQ(b.size() % 8, 0u);
  const std::vector<std::uint8_t> glb(b.begin() + 28 + ft, b.end());
  EXPECT_EQ(std::memcmp(glb.data(), "glTF", 4), 0);
  B3dmView v;
  std::string err, warn;
  EXPECT_TRUE(parseB3dm(b.data(), b.size(), v, err, warn)) << err;
  EXPECT_TRUE(warn.empty()) << warn;
  EXPECT_EQ(v.glbSize, glb.size());
  ExportOptions plain;
  EXPECT_EQ(glb, encodeNode(m, plain, d)) << "the b3dm must embed exactly the glb";
}

TEST(Export, GlbLayoutIsStrict) {
  const Mesh m = makeGrid(0.0, 0.0, 0.0, 8.0, 2);
  Diagnostics d;
  const auto glb = encodeNode(m, ExportOptions{}, d);
  GlbView v;
  std::string err;
  ASSERT_TRUE(parseGlb(glb.data(), glb.size(), v, err)) << err;
  EXPECT_EQ(glb.size() % 8, 0u);
  const json g = json::parse(v.json);
  EXPECT_EQ(g["buffers"][0]["byteLength"].get<std::size_t>(), v.binSize);
  for (const auto& bv : g["bufferViews"]) EXPECT_EQ(bv["byteOffset"].get<std::size_t>() % 4, 0u);
  // A truncated copy must be rejected by the parser.
  const std::vector<std::uint8_t> cut(glb.begin(), glb.end() - 8);
  EXPECT_FALSE(parseGlb(cut.data(), cut.size(), v, err));
}

TEST(Export, BadInputIsDiagnosedNotThrown) {
  Diagnostics d;
  EXPECT_TRUE(encodeNode(Mesh{}, ExportOptions{}, d).empty());
  EXPECT_TRUE(d.hasErrors());
  Mesh m = makeGrid(0.0, 0.0, 0.0, 8.0, 2);
  m.positions[4] = std::nan("");
  Diagnostics d2;
  EXPECT_TRUE(encodeNode(m, ExportOptions{}, d2).empty());
  EXPECT_TRUE(d2.hasErrors());
  Mesh bad = makeGrid(0.0, 0.0, 0.0, 8.0, 2, 1, false);
  bad.textures[0].bytes = {1, 2, 3, 4, 5};
  bad.textures[0].format = ImageFormat::Unknown;
  Diagnostics d3;
  EXPECT_TRUE(encodeNode(bad, ExportOptions{}, d3).empty());
  EXPECT_TRUE(d3.hasErrors()) << "an undecodable texture must be an error";
  ExportOptions o;
  o.imageFormat = "gif";
  Diagnostics d4;
  EXPECT_TRUE(encodeNode(makeGrid(0.0, 0.0, 0.0, 8.0, 2), o, d4).empty());
  EXPECT_TRUE(d4.hasErrors());
}

TEST(Export, ContentPathNamesLevelAndKey) {
  ExportOptions o;
  EXPECT_EQ(contentPath(TileKey{3, 0, 5}, o), "tiles/L3/L3_0_5.glb");
  o.b3dm = true;
  EXPECT_EQ(contentPath(TileKey{3, 0, 5}, o), "tiles/L3/L3_0_5.b3dm");
}

// ---- tileset.json --------------------------------------------------------------------------

/// A 3-level tree: root (0,0,0), children (1,0,0) and (1,1,0), grandchildren under (1,0,0):
/// (2,0,0) and (2,1,1). Errors given deliberately non-monotonic: (1,1,0) has 9 > root's 4.
std::vector<NodeInfo> threeLevelNodes() {
  auto box = [](double x0, double y0, double x1, double y1) {
    Box3 b;
    const double lo[3] = {x0, y0, 0}, hi[3] = {x1, y1, 10};
    b.extend(lo);
    b.extend(hi);
    return b;
  };
  auto node = [&](TileKey k, double err, Box3 b, std::uint64_t tris) {
    NodeInfo n;
    n.key = k;
    n.geometricError = err;
    n.contentBounds = b;
    n.subtreeBounds = b;
    n.triangles = tris;
    return n;
  };
  std::vector<NodeInfo> v;
  // Given out of order on purpose.
  v.push_back(node({2, 1, 1}, 0.5, box(50, 50, 100, 100), 10));
  v.push_back(node({1, 1, 0}, 9.0, box(200, 0, 400, 200), 10));
  v.push_back(node({0, 0, 0}, 4.0, box(0, 0, 400, 400), 10));
  v.push_back(node({1, 0, 0}, 2.0, box(0, 0, 200, 200), 0));  // no content of its own
  v.push_back(node({2, 0, 0}, 1.0, box(0, 0, 100, 100), 10));
  // Subtree bounds: a child's vertices reach outside its parent's own content box.
  v[2].subtreeBounds = box(0, 0, 400, 400);
  v[3].subtreeBounds = box(0, 0, 200, 200);
  v[4].subtreeBounds = box(0, 0, 100, 100);
  v[0].subtreeBounds = box(50, 50, 100, 100);
  v[0].contentBounds.max[2] = 25;  // a leaf above everyone else's top
  v[0].subtreeBounds.max[2] = 25;
  return v;
}

struct BoxJ {
  std::array<double, 3> c, h;
};
BoxJ boxOf(const json& bv) {
  const auto& b = bv["box"];
  EXPECT_EQ(b.size(), 12u);
  EXPECT_EQ(b[4], 0.0);
  EXPECT_EQ(b[5], 0.0);
  EXPECT_EQ(b[6], 0.0);
  EXPECT_EQ(b[8], 0.0);
  EXPECT_EQ(b[9], 0.0);
  EXPECT_EQ(b[10], 0.0);
  return {{b[0], b[1], b[2]}, {b[3], b[7], b[11]}};
}
bool contains(const BoxJ& outer, const BoxJ& inner) {
  for (int k = 0; k < 3; ++k)
    if (inner.c[k] - inner.h[k] < outer.c[k] - outer.h[k] - 1e-9 || inner.c[k] + inner.h[k] > outer.c[k] + outer.h[k] + 1e-9)
      return false;
  return true;
}

void walk(const json& tile, const json* parent, int depth, int& maxDepth, int& tiles) {
  ++tiles;
  maxDepth = std::max(maxDepth, depth);
  if (parent) {
    EXPECT_LE(tile["geometricError"].get<double>(), (*parent)["geometricError"].get<double>());
    EXPECT_TRUE(contains(boxOf((*parent)["boundingVolume"]), boxOf(tile["boundingVolume"])))
        << "child box not inside the parent box";
  }
  if (tile.contains("content")) {
    EXPECT_TRUE(contains(boxOf(tile["boundingVolume"]), boxOf(tile["content"]["boundingVolume"])));
  }
  if (tile.contains("children"))
    for (const auto& c : tile["children"]) walk(c, &tile, depth + 1, maxDepth, tiles);
}

TEST(Tileset, ThreeLevelTreeIsMonotonicContainedAndOrdered) {
  const auto nodes = threeLevelNodes();
  const json ts = json::parse(buildTilesetJson(nodes, Georeference{}, ExportOptions{}));
  EXPECT_EQ(ts["asset"]["version"], "1.1");
  const json& root = ts["root"];
  EXPECT_EQ(root["refine"], "REPLACE");
  EXPECT_FALSE(root.contains("transform")) << "no georeference: no transform";
  EXPECT_GE(ts["geometricError"].get<double>(), root["geometricError"].get<double>());
  // Root error raised from 4 to its child's 9.
  EXPECT_DOUBLE_EQ(root["geometricError"].get<double>(), 9.0);
  int depth = 0, tiles = 0;
  walk(root, nullptr, 1, depth, tiles);
  EXPECT_EQ(depth, 3);
  EXPECT_EQ(tiles, 5);
  // Children by child index: (1,0,0) is child 0, (1,1,0) child 1; grandchildren 0 then 3.
  ASSERT_EQ(root["children"].size(), 2u);
  EXPECT_EQ(root["children"][0]["children"][0]["content"]["uri"], "tiles/L2/L2_0_0.glb");
  EXPECT_EQ(root["children"][0]["children"][1]["content"]["uri"], "tiles/L2/L2_1_1.glb");
  EXPECT_EQ(root["children"][1]["content"]["uri"], "tiles/L1/L1_1_0.glb");
  EXPECT_FALSE(root["children"][0].contains("content")) << "a node without triangles has no content";
  // The root box holds the leaf that rises to z = 25.
  const BoxJ rb = boxOf(root["boundingVolume"]);
  EXPECT_GE(rb.c[2] + rb.h[2], 25.0);
}

TEST(Tileset, ExplicitOutputTreeSkipsALevel) {
  // The merge pass's output: the root carries the L1 content (key L0, error of L1) and its
  // children are the L2 nodes, two levels below its key.
  auto nodes = threeLevelNodes();
  std::vector<OutputTile> tiles;
  for (const auto& n : nodes) {
    if (n.key.level == 1) continue;
    OutputTile t;
    t.info = n;
    if (n.key.level == 2) t.parent = TileKey{0, 0, 0};
    tiles.push_back(t);
  }
  const json ts = json::parse(buildTilesetJson(tiles, Georeference{}, ExportOptions{}));
  const json& root = ts["root"];
  int depth = 0, count = 0;
  walk(root, nullptr, 1, depth, count);
  EXPECT_EQ(depth, 2);
  ASSERT_EQ(root["children"].size(), 2u);
  EXPECT_EQ(root["children"][0]["content"]["uri"], "tiles/L2/L2_0_0.glb");
  EXPECT_EQ(root["children"][1]["content"]["uri"], "tiles/L2/L2_1_1.glb");
  // The implicit-parent overload gives the same text for the same tree.
  std::vector<OutputTile> implicit;
  for (const auto& n : nodes) {
    OutputTile t;
    t.info = n;
    if (n.key.level > 0) t.parent = n.key.parent();
    implicit.push_back(t);
  }
  EXPECT_EQ(buildTilesetJson(implicit, Georeference{}, ExportOptions{}), buildTilesetJson(nodes, Georeference{}, ExportOptions{}));
}

TEST(Tileset, RootCarriesTheGeoreferenceTransform) {
  Georeference g;
  g.valid = true;
  g.ecefFromLocal = enuToEcef(108.9, 34.2, 400.0);
  const json ts = json::parse(buildTilesetJson(threeLevelNodes(), g, ExportOptions{}));
  ASSERT_TRUE(ts["root"].contains("transform"));
  ASSERT_EQ(ts["root"]["transform"].size(), 16u);
  for (std::size_t i = 0; i < 16; ++i) EXPECT_DOUBLE_EQ(ts["root"]["transform"][i].get<double>(), g.ecefFromLocal[i]);
  EXPECT_FALSE(ts["root"]["children"][0].contains("transform"));
}

TEST(Tileset, IsDeterministicWhateverTheNodeOrder) {
  auto nodes = threeLevelNodes();
  const std::string a = buildTilesetJson(nodes, Georeference{}, ExportOptions{});
  std::reverse(nodes.begin(), nodes.end());
  EXPECT_EQ(a, buildTilesetJson(nodes, Georeference{}, ExportOptions{}));
}

TEST(Tileset, B3dmOptionWritesVersion10AndB3dmUris) {
  ExportOptions o;
  o.b3dm = true;
  const json ts = json::parse(buildTilesetJson(threeLevelNodes(), Georeference{}, o));
  EXPECT_EQ(ts["asset"]["version"], "1.0");
  EXPECT_EQ(ts["root"]["content"]["uri"], "tiles/L0/L0_0_0.b3dm");
}

}  // namespace
}  // namespace citylod
