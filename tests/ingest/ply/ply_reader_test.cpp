#include "stages/ingest/ply/ply_reader.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>

namespace fs = std::filesystem;
using namespace citylod;

namespace {

const std::string kHelsinki = std::string(CITYLOD_DATA_DIR) + "/helsinki-sum-tile/tiny_test_c.ply";

fs::path tmpDir(const std::string& name) {
  const fs::path d = fs::path(CITYLOD_TEST_TMP) / "ply" / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

void writeText(const fs::path& p, const std::string& s) {
  std::ofstream f(p, std::ios::binary);
  f << s;
}

/// A 16x8 PNG texture next to the test files.
void writePng(const fs::path& p, int w = 16, int h = 8) {
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(10, 200, 30));
  ASSERT_TRUE(cv::imwrite(p.string(), img));
}

IngestResult readFile(const fs::path& p, const IngestOptions& opt = {}) {
  IngestPlan plan = planPly(p.string(), opt);
  if (plan.sources.empty()) {
    IngestResult r;
    r.diagnostics = plan.diagnostics;
    return r;
  }
  return readPlyTile(plan.sources.front(), plan, opt);
}

/// True when some error names `file` and its message contains `what`.
bool hasError(const Diagnostics& d, const fs::path& file, const std::string& what) {
  for (const auto& i : d.items)
    if (i.severity == Severity::Error && fs::path(i.file) == file && i.message.find(what) != std::string::npos)
      return true;
  return false;
}

// The unit square as one quad (0,0) (1,0) (1,1) (0,1) with per-corner UVs equal to the
// positions (PLY v up): after reading, two triangles, 4 wedges, v flipped.
const char* kQuadHeader =
    "ply\nformat %s 1.0\ncomment TextureFile tex.png\nelement vertex 4\nproperty %s x\nproperty %s y\n"
    "property %s z\nelement face 1\nproperty list uchar int vertex_indices\nproperty list uchar float texcoord\n"
    "property int texnumber\nend_header\n";

std::string quadHeader(const char* format, const char* coordType) {
  char buf[512];
  std::snprintf(buf, sizeof buf, kQuadHeader, format, coordType, coordType, coordType);
  return buf;
}

const double kQuadPos[4][3] = {{0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}};
const float kQuadUv[8] = {0.f, 0.f, 1.f, 0.f, 1.f, 0.25f, 0.f, 0.25f};

template <class T>
void putBinary(std::string& s, T v, bool bigEndian) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  if (bigEndian) std::reverse(b, b + sizeof(T));
  s.append(b, sizeof(T));
}

std::string binaryQuad(bool bigEndian) {
  std::string s = quadHeader(bigEndian ? "binary_big_endian" : "binary_little_endian", "double");
  for (const auto& p : kQuadPos)
    for (double c : p) putBinary(s, c, bigEndian);
  s += char(4);
  for (int i = 0; i < 4; ++i) putBinary(s, std::int32_t(i), bigEndian);
  s += char(8);
  for (float u : kQuadUv) putBinary(s, u, bigEndian);
  putBinary(s, std::int32_t(0), bigEndian);
  return s;
}

std::string asciiQuad() {
  return quadHeader("ascii", "float") + "0 0 1\n1 0 1\n1 1 1\n0 1 1\n4 0 1 2 3 8 0 0 1 0 1 0.25 0 0.25 0\n";
}

void expectQuad(const IngestResult& r) {
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  const Mesh& m = r.mesh;
  EXPECT_EQ(m.validate(), "");
  ASSERT_EQ(m.triangleCount(), 2u) << "a quad is fanned into two triangles";
  ASSERT_EQ(m.vertexCount(), 4u) << "four distinct (position, uv) corners";
  ASSERT_EQ(m.textures.size(), 1u);
  EXPECT_EQ(m.textures[0].format, ImageFormat::Png);
  EXPECT_EQ(m.textures[0].width, 16u);
  EXPECT_EQ(m.textures[0].height, 8u);
  EXPECT_EQ(m.faceTexture, (std::vector<std::uint32_t>{0, 0}));
  // Fan from the first corner, counter-clockwise kept.
  EXPECT_EQ(m.indices, (std::vector<std::uint32_t>{0, 1, 2, 0, 2, 3}));
  for (std::size_t v = 0; v < 4; ++v) {
    for (int k = 0; k < 3; ++k) EXPECT_EQ(m.positions[3 * v + k], kQuadPos[v][k]) << "vertex " << v;
    EXPECT_EQ(m.uvs[2 * v], kQuadUv[2 * v]) << "u of vertex " << v;
    EXPECT_EQ(m.uvs[2 * v + 1], 1.0f - kQuadUv[2 * v + 1]) << "v of vertex " << v << " is flipped";
  }
}

}  // namespace

TEST(PlyReader, HelsinkiTilePlansOneSourceWithLocalFrame) {
  const IngestPlan plan = planPly(kHelsinki, {});
  ASSERT_FALSE(plan.diagnostics.hasErrors()) << plan.diagnostics.summary();
  ASSERT_EQ(plan.sources.size(), 1u);
  const SourceRecord& s = plan.sources[0];
  EXPECT_EQ(s.format, "ply");
  EXPECT_EQ(s.name, "tiny_test_c");
  EXPECT_EQ(s.key.level, 0);
  ASSERT_EQ(s.files.size(), 2u) << "the ply and its texture";
  EXPECT_EQ(fs::path(s.files[1]).filename(), "Tile_+1990_+2690_0.jpg");
  EXPECT_EQ(s.inputBytes, fs::file_size(kHelsinki) + fs::file_size(s.files[1]));
  EXPECT_FALSE(plan.georef.valid) << "no metadata: local coordinates";
  // The frame is the file's own (absolute-ish) coordinates: x 7717.07..7750.95, y 4728.24..
  EXPECT_NEAR(plan.frame.originX, 7717.07, 0.01);
  EXPECT_NEAR(plan.frame.originY, 4728.24, 0.01);
  EXPECT_NEAR(plan.frame.rootSize, 7750.95 - 7717.07, 0.01);
}

TEST(PlyReader, HelsinkiTileReadsAllTrianglesWithWedgeUvs) {
  const IngestResult r = readFile(kHelsinki);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  const Mesh& m = r.mesh;
  EXPECT_EQ(m.validate(), "");
  EXPECT_EQ(m.triangleCount(), 1973u);
  EXPECT_GE(m.vertexCount(), 1110u) << "wedges: at least one vertex per file vertex in use";
  ASSERT_EQ(m.textures.size(), 1u);
  EXPECT_EQ(m.textures[0].format, ImageFormat::Jpeg);
  EXPECT_EQ(m.textures[0].width, 4096u);
  EXPECT_EQ(m.textures[0].height, 4096u);
  EXPECT_EQ(m.textures[0].channels, 3);
  EXPECT_EQ(m.textures[0].bytes.size(), 1602562u) << "texture kept byte for byte";
  ASSERT_EQ(m.faceTexture.size(), 1973u);
  EXPECT_TRUE(std::all_of(m.faceTexture.begin(), m.faceTexture.end(), [](auto t) { return t == 0; }))
      << "every face has UVs on texture 0";
  ASSERT_TRUE(m.hasUvs());
  float umin = 9, umax = -9, vmin = 9, vmax = -9;
  for (std::size_t i = 0; i < m.vertexCount(); ++i) {
    umin = std::min(umin, m.uvs[2 * i]);
    umax = std::max(umax, m.uvs[2 * i]);
    vmin = std::min(vmin, m.uvs[2 * i + 1]);
    vmax = std::max(vmax, m.uvs[2 * i + 1]);
  }
  EXPECT_NEAR(umin, 0.038, 0.001);
  EXPECT_NEAR(umax, 0.993, 0.001);
  // File v range 0.315..0.826, flipped to glTF's v down.
  EXPECT_NEAR(vmin, 1 - 0.826, 0.001);
  EXPECT_NEAR(vmax, 1 - 0.315, 0.001);
  const Box3 b = m.bounds();
  EXPECT_NEAR(b.min[0], 7717.07, 0.01);
  EXPECT_NEAR(b.max[0], 7750.95, 0.01);
  EXPECT_NEAR(b.min[2], 2.14, 0.01);
  EXPECT_NEAR(b.max[2], 16.63, 0.01);
  // The first face of the file: 1 767 174 with UVs (0.736591 0.669415) (0.742212 0.666874) ...
  const double* p = &m.positions[3 * std::size_t(m.indices[0])];
  EXPECT_NEAR(p[0], 7750.86, 1e-9);
  EXPECT_NEAR(m.uvs[2 * std::size_t(m.indices[0])], 0.736591f, 1e-6);
  EXPECT_NEAR(m.uvs[2 * std::size_t(m.indices[0]) + 1], 1 - 0.669415f, 1e-6);
}

TEST(PlyReader, AsciiQuadIsFannedAndVFlipped) {
  const fs::path d = tmpDir("ascii_quad");
  writePng(d / "tex.png");
  writeText(d / "q.ply", asciiQuad());
  expectQuad(readFile(d / "q.ply"));
}

TEST(PlyReader, BinaryLittleAndBigEndianGiveTheSameMesh) {
  for (bool big : {false, true}) {
    const fs::path d = tmpDir(big ? "bin_big" : "bin_little");
    writePng(d / "tex.png");
    writeText(d / "q.ply", binaryQuad(big));
    SCOPED_TRACE(big ? "big endian" : "little endian");
    expectQuad(readFile(d / "q.ply"));
  }
}

TEST(PlyReader, SharedCornersWithEqualUvsAreOneWedgeAndSeamsAreTwo) {
  // Two triangles sharing the edge 1-2. Case A: same UVs on the shared corners -> 4 vertices.
  // Case B: the second triangle has other UVs on vertex 2 -> 5 vertices (a UV seam).
  const std::string head =
      "ply\nformat ascii 1.0\ncomment TextureFile tex.png\nelement vertex 4\nproperty double x\nproperty double y\n"
      "property double z\nelement face 2\nproperty list uchar int vertex_indices\nproperty list uchar float texcoord\n"
      "end_header\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n";
  const fs::path d = tmpDir("wedges");
  writePng(d / "tex.png");
  writeText(d / "a.ply", head + "3 0 1 2 6 0 0 1 0 0 1\n3 1 3 2 6 1 0 1 1 0 1\n");
  writeText(d / "b.ply", head + "3 0 1 2 6 0 0 1 0 0 1\n3 1 3 2 6 1 0 1 1 0.5 0.5\n");
  const IngestResult a = readFile(d / "a.ply");
  ASSERT_FALSE(a.diagnostics.hasErrors()) << a.diagnostics.summary();
  EXPECT_EQ(a.mesh.vertexCount(), 4u);
  EXPECT_EQ(a.mesh.indices, (std::vector<std::uint32_t>{0, 1, 2, 1, 3, 2}));
  const IngestResult b = readFile(d / "b.ply");
  ASSERT_FALSE(b.diagnostics.hasErrors()) << b.diagnostics.summary();
  EXPECT_EQ(b.mesh.vertexCount(), 5u);
  EXPECT_EQ(b.mesh.indices, (std::vector<std::uint32_t>{0, 1, 2, 1, 3, 4}));
  EXPECT_EQ(b.mesh.positions[3 * 4 + 1], 1.0) << "the seam copy keeps vertex 2's position";
}

TEST(PlyReader, PerVertexUvsAreRead) {
  const fs::path d = tmpDir("vertex_uv");
  writePng(d / "tex.png");
  writeText(d / "v.ply",
            "ply\nformat ascii 1.0\ncomment TextureFile tex.png\nelement vertex 3\nproperty float x\nproperty float y\n"
            "property float z\nproperty float s\nproperty float t\nelement face 1\nproperty list uchar uint vertex_index\n"
            "end_header\n0 0 0 0.1 0.2\n1 0 0 0.3 0.4\n0 1 0 0.5 0.6\n3 0 1 2\n");
  const IngestResult r = readFile(d / "v.ply");
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  ASSERT_EQ(r.mesh.vertexCount(), 3u);
  EXPECT_EQ(r.mesh.uvs[2], 0.3f);
  EXPECT_EQ(r.mesh.uvs[3], 1.0f - 0.4f);
  EXPECT_EQ(r.mesh.faceTexture[0], 0u);
}

TEST(PlyReader, UntexturedPlyHasNoUvs) {
  const fs::path d = tmpDir("untextured");
  writeText(d / "u.ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
  const IngestResult r = readFile(d / "u.ply");
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.triangleCount(), 1u);
  EXPECT_FALSE(r.mesh.hasUvs());
  EXPECT_EQ(r.mesh.faceTexture[0], kNoTexture);
  EXPECT_EQ(r.mesh.validate(), "");
}

struct BadPly {
  const char* name;
  std::string content;
  const char* expect;  ///< part of the error message
};

TEST(PlyReader, BadInputGivesDiagnosticsNamingTheFile) {
  const std::string textured =
      "ply\nformat ascii 1.0\ncomment TextureFile tex.png\nelement vertex 3\nproperty double x\nproperty double y\n"
      "property double z\nelement face 1\nproperty list uchar int vertex_indices\nproperty list uchar float texcoord\n"
      "property int texnumber\nend_header\n";
  std::string truncatedBinary = binaryQuad(false);
  truncatedBinary.resize(truncatedBinary.size() - 10);
  const std::vector<BadPly> cases = {
      {"not_ply.ply", "solid cube\nfacet normal 0 0 1\n", "not a PLY"},
      {"no_end_header.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n", "end_header"},
      {"bad_format.ply", "ply\nformat binary_middle_endian 1.0\nend_header\n", "unknown format"},
      {"too_few_vertices.ply", textured + "0 0 0\n1 0 0\n", "unexpected end of file"},
      {"count_exceeds_file.ply",
       "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty double x\nproperty double y\n"
       "property double z\nend_header\n",
       "declares"},
      {"truncated_binary.ply", truncatedBinary, "unexpected end of file"},
      {"index_out_of_range.ply", textured + "0 0 0\n1 0 0\n0 1 0\n3 0 1 3 6 0 0 1 0 0 1 0\n", "refers to vertex 3"},
      {"negative_index.ply", textured + "0 0 0\n1 0 0\n0 1 0\n3 0 -1 2 6 0 0 1 0 0 1 0\n", "refers to vertex -1"},
      {"nan_vertex.ply", textured + "0 0 0\nnan 0 0\n0 1 0\n3 0 1 2 6 0 0 1 0 0 1 0\n", "non-finite coordinate"},
      {"inf_uv.ply", textured + "0 0 0\n1 0 0\n0 1 0\n3 0 1 2 6 0 0 1 0 inf 1 0\n", "non-finite texture"},
      {"garbage_value.ply", textured + "0 0 0\n1 zero 0\n0 1 0\n3 0 1 2 6 0 0 1 0 0 1 0\n", "malformed value"},
      {"wrong_texcoord_count.ply", textured + "0 0 0\n1 0 0\n0 1 0\n3 0 1 2 4 0 0 1 0 0\n", "texcoord values"},
      {"two_corner_face.ply", textured + "0 0 0\n1 0 0\n0 1 0\n2 0 1 4 0 0 1 0 0\n", "has 2 vertices"},
      {"bad_texnumber.ply", textured + "0 0 0\n1 0 0\n0 1 0\n3 0 1 2 6 0 0 1 0 0 1 3\n", "texnumber 3"},
      {"no_faces.ply",
       "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
       "end_header\n0 0 0\n1 0 0\n0 1 0\n",
       "no faces"},
  };
  const fs::path d = tmpDir("bad");
  writePng(d / "tex.png");
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const fs::path p = d / c.name;
    writeText(p, c.content);
    const IngestResult r = readFile(p);
    EXPECT_TRUE(hasError(r.diagnostics, p, c.expect)) << r.diagnostics.summary();
    EXPECT_EQ(r.mesh.triangleCount(), 0u);
  }
}

TEST(PlyReader, MissingTextureFailsTheTile) {
  const fs::path d = tmpDir("missing_texture");
  std::string s = asciiQuad();
  s.replace(s.find("tex.png"), 7, "gone.jpg");
  writeText(d / "q.ply", s);
  const IngestResult r = readFile(d / "q.ply");
  EXPECT_TRUE(hasError(r.diagnostics, d / "gone.jpg", "not found")) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.triangleCount(), 0u);
}

TEST(PlyReader, TextureThatIsNotAnImageFailsTheTile) {
  const fs::path d = tmpDir("not_image");
  writeText(d / "tex.png", "this is no image");
  writeText(d / "q.ply", asciiQuad());
  const IngestResult r = readFile(d / "q.ply");
  EXPECT_TRUE(hasError(r.diagnostics, d / "tex.png", "not a JPEG")) << r.diagnostics.summary();
}

TEST(PlyReader, TextureLargerThanMaxTextureSizeFailsTheTile) {
  const fs::path d = tmpDir("too_big");
  writePng(d / "tex.png", 16, 8);
  writeText(d / "q.ply", asciiQuad());
  IngestOptions opt;
  opt.maxTextureSize = 15;
  const IngestResult r = readFile(d / "q.ply", opt);
  EXPECT_TRUE(hasError(r.diagnostics, d / "tex.png", "maxTextureSize")) << r.diagnostics.summary();
  opt.maxTextureSize = 16;
  EXPECT_FALSE(readFile(d / "q.ply", opt).diagnostics.hasErrors());
}

TEST(PlyReader, FolderOfPlysGivesOneSourcePerFileAndSkipsBadOnesWithAWarning) {
  const fs::path d = tmpDir("folder");
  writePng(d / "tex.png");
  std::string a = asciiQuad(), b = asciiQuad();
  b.replace(b.find("0 0 1\n1 0 1\n1 1 1\n0 1 1\n"), 24, "5 0 1\n6 0 1\n6 1 1\n5 1 1\n");
  writeText(d / "a.ply", a);
  writeText(d / "b.ply", b);
  writeText(d / "c.ply", "ply\nbroken\n");
  const IngestPlan plan = planPly(d.string(), {});
  ASSERT_FALSE(plan.diagnostics.hasErrors()) << plan.diagnostics.summary();
  ASSERT_EQ(plan.sources.size(), 2u);
  EXPECT_EQ(plan.sources[0].name, "a");
  EXPECT_EQ(plan.sources[1].name, "b");
  EXPECT_NE(plan.sources[0].key, plan.sources[1].key) << "distinct quadtree cells";
  bool warned = false;
  for (const auto& i : plan.diagnostics.items)
    warned |= i.severity == Severity::Warning && fs::path(i.file) == d / "c.ply";
  EXPECT_TRUE(warned) << plan.diagnostics.summary();
}
