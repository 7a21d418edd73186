#include "stages/ingest/obj/obj_reader.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <filesystem>
#include <fstream>

#include "stages/ingest/ingest.h"
#include "tools/synth/synth.h"

namespace fs = std::filesystem;
using namespace citylod;

namespace {

fs::path tmpDir(const std::string& name) {
  const fs::path d = fs::path(CITYLOD_TEST_TMP) / "obj" / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

void writeText(const fs::path& p, const std::string& s) {
  fs::create_directories(p.parent_path());
  std::ofstream f(p, std::ios::binary);
  f << s;
}

void writeJpeg(const fs::path& p, int w, int h) {
  fs::create_directories(p.parent_path());
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(40, 90, 200));
  ASSERT_TRUE(cv::imwrite(p.string(), img));
}

bool hasError(const Diagnostics& d, const fs::path& file, const std::string& what) {
  for (const auto& i : d.items)
    if (i.severity == Severity::Error && fs::path(i.file) == file && i.message.find(what) != std::string::npos)
      return true;
  return false;
}

// A 2 m square (one quad, textured) plus one untextured triangle up to (1,1,1):
//
//   4 ---- 3        vt (OBJ, v up) equal to x/2, y/2
//   |      |
//   1 ---- 2        5 = (1, 1, 1), face 1 2 5 uses material "plain" (no map_Kd)
const char* kObj =
    "# hand-written\nmtllib Tile_+000_+000.mtl\n"
    "v 0 0 0\nv 2 0 0\nv 2 2 0\nv 0 2 0\nv 1 1 1\n"
    "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
    "usemtl textured\nf 1/1 2/2 3/3 4/4\n"
    "usemtl plain\nf 1 2 5\n";
const char* kMtl = "newmtl textured\nKd 1 1 1\nmap_Kd Tile_+000_+000_0.jpg\n\nnewmtl plain\nKd 1 0 0\n";

fs::path writeHandTile(const fs::path& root, const std::string& obj = kObj, const std::string& mtl = kMtl,
                       bool texture = true) {
  const fs::path dir = root / "Data" / "Tile_+000_+000";
  writeText(dir / "Tile_+000_+000.obj", obj);
  writeText(dir / "Tile_+000_+000.mtl", mtl);
  if (texture) writeJpeg(dir / "Tile_+000_+000_0.jpg", 32, 16);
  return dir / "Tile_+000_+000.obj";
}

IngestResult planAndReadFirst(const fs::path& root, IngestPlan* planOut = nullptr) {
  IngestPlan plan = planObj(root.string(), {});
  IngestResult r;
  if (plan.sources.empty()) {
    r.diagnostics = plan.diagnostics;
  } else {
    r = readObjTile(plan.sources.front(), plan, {});
  }
  if (planOut) *planOut = std::move(plan);
  return r;
}

}  // namespace

TEST(ObjReader, HandWrittenTileReadsTexturedAndUntexturedFaces) {
  const fs::path root = tmpDir("hand");
  const fs::path obj = writeHandTile(root);
  IngestPlan plan;
  const IngestResult r = planAndReadFirst(root, &plan);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  ASSERT_EQ(plan.sources.size(), 1u);
  EXPECT_EQ(plan.sources[0].name, "Tile_+000_+000");
  EXPECT_EQ(plan.sources[0].format, "obj");
  ASSERT_EQ(plan.sources[0].files.size(), 3u) << "obj, mtl and texture";
  EXPECT_EQ(fs::path(plan.sources[0].files[0]), obj);
  EXPECT_EQ(plan.sources[0].inputBytes, fs::file_size(obj) + fs::file_size(obj.parent_path() / "Tile_+000_+000.mtl") +
                                            fs::file_size(obj.parent_path() / "Tile_+000_+000_0.jpg"));
  EXPECT_FALSE(plan.georef.valid) << "no metadata.xml";

  const Mesh& m = r.mesh;
  EXPECT_EQ(m.validate(), "");
  ASSERT_EQ(m.triangleCount(), 3u) << "quad fanned into 2, plus 1";
  EXPECT_EQ(m.faceTexture, (std::vector<std::uint32_t>{0, 0, kNoTexture}));
  ASSERT_EQ(m.textures.size(), 1u);
  EXPECT_EQ(m.textures[0].format, ImageFormat::Jpeg);
  EXPECT_EQ(m.textures[0].width, 32u);
  EXPECT_EQ(m.textures[0].height, 16u);
  EXPECT_EQ(m.textures[0].bytes.size(), fs::file_size(obj.parent_path() / "Tile_+000_+000_0.jpg"));
  // Quad corners: 4 wedges with v flipped; the untextured triangle's corners get uv (0,0),
  // which differs from the quad's, so 3 more wedges.
  ASSERT_EQ(m.vertexCount(), 7u);
  for (std::size_t c = 0; c < 6; ++c) {
    const std::uint32_t v = m.indices[c];
    const double x = m.positions[3 * v], y = m.positions[3 * v + 1];
    EXPECT_FLOAT_EQ(m.uvs[2 * v], float(x / 2)) << "corner " << c;
    EXPECT_FLOAT_EQ(m.uvs[2 * v + 1], float(1 - y / 2)) << "corner " << c << ": v flipped";
  }
  EXPECT_EQ(m.positions[3 * m.indices[8] + 2], 1.0);
}

TEST(ObjReader, InwardWoundBoxIsDoubleSidedUnlessTheConfigSaysOtherwise) {
  // A closed box whose faces all wind clockwise seen from outside (normals inwards), as parts of
  // ContextCapture's façades do. OBJ says nothing about culling: `ingest.double_sided: auto`
  // draws both sides (a viewer then shows the walls from outside), `false` culls the backs.
  const char* box =
      "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n"
      "f 1 2 3 4\nf 5 8 7 6\nf 1 5 6 2\nf 2 6 7 3\nf 3 7 8 4\nf 4 8 5 1\n";
  const fs::path root = tmpDir("inward");
  writeHandTile(root, box, "", false);
  const IngestPlan plan = planObj(root.string(), {});
  ASSERT_EQ(plan.sources.size(), 1u) << plan.diagnostics.summary();
  for (const auto& [option, want] : std::vector<std::pair<std::string, bool>>{{"auto", true}, {"true", true}, {"false", false}}) {
    IngestOptions o;
    o.doubleSided = option;
    const IngestResult r = readTile(plan.sources.front(), plan, o);
    ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
    ASSERT_EQ(r.mesh.triangleCount(), 12u);
    EXPECT_EQ(r.mesh.doubleSided, want) << "ingest.double_sided: " << option;
    // The winding is kept as written (inwards): the geometry is not "fixed".
    const auto& p = r.mesh.positions;
    const auto* i = &r.mesh.indices[0];
    const double ax = p[3 * i[1]] - p[3 * i[0]], ay = p[3 * i[1] + 1] - p[3 * i[0] + 1];
    const double bx = p[3 * i[2]] - p[3 * i[0]], by = p[3 * i[2] + 1] - p[3 * i[0] + 1];
    EXPECT_GT(ax * by - ay * bx, 0) << "the bottom face (z = 0) winds counter-clockwise seen from above: inwards";
  }
}

TEST(ObjReader, FinestLodFileOfAFolderIsChosen) {
  const fs::path root = tmpDir("lod");
  const fs::path dir = root / "Tile_+001_+002";  // directly under the root, no Data/
  const std::string mtl = "newmtl m\nmap_Kd t.jpg\n";
  writeJpeg(dir / "t.jpg", 8, 8);
  writeText(dir / "m.mtl", mtl);
  writeText(dir / "Tile_+001_+002_L18.obj", "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nusemtl m\nf 1/1 2/1 3/1\n");
  writeText(dir / "Tile_+001_+002_L19.obj",
            "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nusemtl m\nf 1/1 2/1 3/1\nf 2/1 4/1 3/1\n");
  IngestPlan plan;
  const IngestResult r = planAndReadFirst(root, &plan);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  ASSERT_EQ(plan.sources.size(), 1u);
  EXPECT_EQ(plan.sources[0].name, "Tile_+001_+002");
  EXPECT_EQ(fs::path(plan.sources[0].files[0]).filename(), "Tile_+001_+002_L19.obj");
  EXPECT_EQ(std::count_if(plan.sources[0].files.begin(), plan.sources[0].files.end(),
                          [](const std::string& f) { return fs::path(f).extension() == ".obj"; }),
            1);
  EXPECT_EQ(r.mesh.triangleCount(), 2u);
}

TEST(ObjReader, GridTilesArePlacedByTheirNamesAndGeoreferencedFromMetadata) {
  const fs::path root = tmpDir("synth_plan");
  SynthOptions o;
  o.tilesX = 3;
  o.tilesY = 2;
  o.groundCells = 4;
  o.textureSize = 128;
  o.buildingsPerTile = 2;
  SynthStats stats;
  const Diagnostics sd = synthesizeCity(root.string(), o, &stats);
  ASSERT_FALSE(sd.hasErrors()) << sd.summary();
  const IngestPlan plan = planObj(root.string(), {});
  ASSERT_FALSE(plan.diagnostics.hasErrors()) << plan.diagnostics.summary();
  ASSERT_EQ(plan.sources.size(), 6u);
  EXPECT_EQ(plan.frame.leafLevel, 2) << "3 columns need 4 cells";
  EXPECT_DOUBLE_EQ(plan.frame.rootSize, 400.0);
  EXPECT_DOUBLE_EQ(plan.frame.originX, 0.0);
  EXPECT_DOUBLE_EQ(plan.frame.originY, 0.0);
  for (const auto& s : plan.sources) {
    int ix = -1, iy = -1;
    ASSERT_EQ(std::sscanf(s.name.c_str(), "Tile_%d_%d", &ix, &iy), 2) << s.name;
    EXPECT_EQ(s.key, (TileKey{2, std::uint32_t(ix), std::uint32_t(iy)})) << s.name;
    ASSERT_EQ(s.files.size(), 3u);
  }
  // metadata.xml says ENU:22.5,113.38 with origin 0,0,0.
  EXPECT_TRUE(plan.georef.valid) << plan.diagnostics.summary();
  EXPECT_NEAR(plan.georef.latitudeDeg, 22.5, 1e-9);
  EXPECT_NEAR(plan.georef.longitudeDeg, 113.38, 1e-9);
}

TEST(ObjReader, BrokenMetadataIsAnErrorOfThePlan) {
  const fs::path root = tmpDir("bad_meta");
  writeHandTile(root);
  writeText(root / "metadata.xml", "<ModelMetadata><SRS>EPSG:999999</SRS><SRSOrigin>0,0,0</SRSOrigin></ModelMetadata>");
  const IngestPlan plan = planObj(root.string(), {});
  EXPECT_TRUE(plan.diagnostics.hasErrors()) << "an unknown SRS must not be ignored";
}

TEST(ObjReader, EmptyFolderIsAnError) {
  const fs::path root = tmpDir("empty");
  const IngestPlan plan = planObj(root.string(), {});
  EXPECT_TRUE(hasError(plan.diagnostics, root, "no Tile_"));
  EXPECT_TRUE(plan.sources.empty());
}

struct BadObj {
  const char* name;
  std::string obj;
  std::string mtl;
  bool texture;
  const char* expect;
};

TEST(ObjReader, BadInputGivesDiagnosticsNamingTheFile) {
  const std::string head = "mtllib Tile_+000_+000.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nusemtl textured\n";
  const std::vector<BadObj> cases = {
      {"vertex_out_of_range", head + "f 1/1 2/2 9/3\n", kMtl, true, "refers to vertex 9"},
      {"negative_vertex_out_of_range", head + "f 1/1 2/2 -7/3\n", kMtl, true, "refers to vertex"},
      {"vt_out_of_range", head + "f 1/1 2/2 3/8\n", kMtl, true, "refers to texture coordinate 8"},
      {"missing_vt", head + "f 1 2 3\n", kMtl, true, "no texture coordinate (vt)"},
      {"zero_index", head + "f 0/1 1/1 2/2\n", kMtl, true, "cannot parse OBJ"},
      {"nan_vertex", "mtllib Tile_+000_+000.mtl\nv nan 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nusemtl textured\nf 1/1 2/1 3/1\n",
       kMtl, true, "non-finite"},
      {"garbage_vertex", "mtllib Tile_+000_+000.mtl\nv 0 zero 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nusemtl textured\nf 1/1 2/1 3/1\n",
       kMtl, true, "cannot parse vertex"},
      {"nan_texcoord", "mtllib Tile_+000_+000.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 nan\nusemtl textured\nf 1/1 2/1 3/1\n",
       kMtl, true, "texture has a non-finite"},
      {"unknown_material", "mtllib Tile_+000_+000.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nusemtl nosuch\nf 1/1 2/1 3/1\n",
       kMtl, true, "not found"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const fs::path root = tmpDir(std::string("bad_") + c.name);
    const fs::path obj = writeHandTile(root, c.obj, c.mtl, c.texture);
    const IngestResult r = planAndReadFirst(root);
    EXPECT_TRUE(hasError(r.diagnostics, obj, c.expect)) << r.diagnostics.summary();
    EXPECT_EQ(r.mesh.triangleCount(), 0u);
  }
}

TEST(ObjReader, MissingMtlFailsTheTile) {
  const fs::path root = tmpDir("missing_mtl");
  const fs::path obj = writeHandTile(root);
  fs::remove(obj.parent_path() / "Tile_+000_+000.mtl");
  const IngestResult r = planAndReadFirst(root);
  EXPECT_TRUE(hasError(r.diagnostics, obj, "material library missing")) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.triangleCount(), 0u);
}

TEST(ObjReader, MissingTextureFailsTheTile) {
  const fs::path root = tmpDir("missing_texture");
  const fs::path obj = writeHandTile(root, kObj, kMtl, /*texture=*/false);
  const IngestResult r = planAndReadFirst(root);
  EXPECT_TRUE(hasError(r.diagnostics, obj.parent_path() / "Tile_+000_+000_0.jpg", "not found")) << r.diagnostics.summary();
  EXPECT_TRUE(hasError(r.diagnostics, obj, "cannot be used")) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.triangleCount(), 0u);
}

TEST(ObjReader, TextureLargerThanMaxTextureSizeFailsTheTile) {
  const fs::path root = tmpDir("big_texture");
  const fs::path obj = writeHandTile(root);
  const IngestPlan plan = planObj(root.string(), {});
  ASSERT_EQ(plan.sources.size(), 1u);
  IngestOptions opt;
  opt.maxTextureSize = 31;  // the texture is 32x16
  const IngestResult r = readObjTile(plan.sources[0], plan, opt);
  EXPECT_TRUE(hasError(r.diagnostics, obj.parent_path() / "Tile_+000_+000_0.jpg", "maxTextureSize"))
      << r.diagnostics.summary();
  opt.maxTextureSize = 32;
  EXPECT_FALSE(readObjTile(plan.sources[0], plan, opt).diagnostics.hasErrors());
}
