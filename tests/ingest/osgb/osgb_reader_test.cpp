// The ContextCapture OSGB reader on the real production (../shared/data/cc-osgb-production5,
// counts from its SOURCE.md) and on damaged copies written under CITYLOD_TEST_TMP.
#include "stages/ingest/osgb/osgb_reader.h"

#include <gtest/gtest.h>
#include <osgDB/ReadFile>
#include <osg/PagedLOD>

#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <thread>

#include "stages/ingest/osgb/osgb_file.h"

namespace fs = std::filesystem;
using namespace citylod;

namespace {
const std::string kProd = std::string(CITYLOD_DATA_DIR) + "/cc-osgb-production5";

struct Expected {
  const char* name;
  std::size_t tris, verts, files;
};
// SOURCE.md, L19 per tile.
const Expected kL19[] = {{"Tile_+000_+012", 54687, 68720, 4}, {"Tile_+000_+013", 38807, 50018, 8},
                         {"Tile_+000_+014", 53542, 73429, 8}, {"Tile_+000_+015", 45534, 59263, 8},
                         {"Tile_+000_+016", 46382, 61798, 4}, {"Tile_+000_+017", 43690, 57613, 4}};

const IngestPlan& plan() {
  static const IngestPlan p = [] {
    const auto t0 = std::chrono::steady_clock::now();
    IngestPlan r = planOsgb(kProd, IngestOptions{});
    std::printf("[plan] %.1f ms\n", std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    return r;
  }();
  return p;
}

const SourceRecord* find(const std::string& name) {
  for (const auto& s : plan().sources)
    if (s.name == name) return &s;
  return nullptr;
}

fs::path tmpDir(const std::string& name) {
  const fs::path d = fs::path(CITYLOD_TEST_TMP) / "ingest_osgb" / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

void copyTruncated(const fs::path& from, const fs::path& to, double fraction) {
  std::ifstream in(from, std::ios::binary);
  std::string b((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  b.resize(std::size_t(double(b.size()) * fraction));
  std::ofstream(to, std::ios::binary) << b;
}
}  // namespace

TEST(OsgbPlan, FindsSixTilesWithDistinctKeysAndFittingFrame) {
  const IngestPlan& p = plan();
  EXPECT_FALSE(p.diagnostics.hasErrors()) << p.diagnostics.summary();
  ASSERT_EQ(p.sources.size(), 6u) << p.diagnostics.summary();
  EXPECT_TRUE(p.georef.valid);
  EXPECT_NEAR(p.georef.longitudeDeg, 113.38, 0.001);
  EXPECT_NEAR(p.georef.latitudeDeg, 22.495, 0.001);
  std::set<TileKey> keys;
  for (const auto& s : p.sources) {
    EXPECT_EQ(s.format, "osgb");
    EXPECT_TRUE(keys.insert(s.key).second) << s.name << " shares a key";
    EXPECT_EQ(s.key.level, p.frame.leafLevel);
  }
  // Every tile's finest mesh lies within its footprint and thus in the root, up to the
  // overlap ContextCapture leaves across the cut planes (measured: 0.10 m, at most 0.17 m).
  double overlap = 0;
  for (const auto& s : p.sources) {
    const IngestResult r = readOsgbTile(s, p, IngestOptions{});
    ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
    const Box3 b = r.mesh.bounds();
    const auto fp = p.frame.footprint(s.key);
    EXPECT_GE(b.min[0], fp[0] - 0.25) << s.name;
    EXPECT_GE(b.min[1], fp[1] - 0.25) << s.name;
    EXPECT_LE(b.max[0], fp[2] + 0.25) << s.name;
    EXPECT_LE(b.max[1], fp[3] + 0.25) << s.name;
    // ...and reaches each cut plane: the footprint is the tile, not a neighbour's cell.
    EXPECT_LE(b.min[0], fp[0] + 0.25) << s.name;
    EXPECT_LE(b.min[1], fp[1] + 0.25) << s.name;
    EXPECT_GE(b.max[0], fp[2] - 0.25) << s.name;
    EXPECT_GE(b.max[1], fp[3] - 0.25) << s.name;
    overlap = std::max({overlap, fp[0] - b.min[0], fp[1] - b.min[1], b.max[0] - fp[2], b.max[1] - fp[3]});
    std::printf("[grid] %s key %s footprint [%.3f %.3f]-[%.3f %.3f] mesh [%.4f %.4f %.4f]-[%.4f %.4f %.4f]\n",
                s.name.c_str(), s.key.name().c_str(), fp[0], fp[1], fp[2], fp[3], b.min[0], b.min[1], b.min[2],
                b.max[0], b.max[1], b.max[2]);
  }
  std::printf("[grid] largest reach past a cut plane %.4f m\n", overlap);
  std::printf("[grid] frame origin (%.3f, %.3f) rootSize %.3f leafLevel %d\n", p.frame.originX, p.frame.originY,
              p.frame.rootSize, p.frame.leafLevel);
}

TEST(OsgbPlan, FinestLevelIsL19) {
  for (const auto& e : kL19) {
    const SourceRecord* s = find(e.name);
    ASSERT_NE(s, nullptr) << e.name;
    EXPECT_EQ(s->files.size(), e.files) << e.name;
    EXPECT_TRUE(std::is_sorted(s->files.begin(), s->files.end()));
    std::uint64_t bytes = 0;
    for (const auto& f : s->files) {
      EXPECT_TRUE(fs::path(f).is_absolute()) << f;
      EXPECT_NE(f.find("_L19_"), std::string::npos) << f;
      bytes += fs::file_size(f);
    }
    EXPECT_EQ(s->inputBytes, bytes);
  }
}

TEST(OsgbPlan, ChildNameScanAgreesWithOsg) {
  // The planner's byte scan for PagedLOD child names must give what OSG's parser gives.
  std::size_t files = 0;
  for (const auto& d : fs::directory_iterator(kProd + "/Data"))
    for (const auto& f : fs::directory_iterator(d.path())) {
      std::string bytes;
      Diagnostics diag;
      ASSERT_TRUE(osgb::readBytes(f.path().string(), bytes, diag));
      osgb::FileContent fc;
      osgb::ReadOptions ro;
      ro.textures = false;
      ASSERT_TRUE(osgb::readFile(f.path().string(), fc, diag, ro)) << diag.summary();
      EXPECT_EQ(osgb::scanChildNames(bytes), fc.childFiles) << f.path();
      ++files;
    }
  EXPECT_EQ(files, 66u);
}

TEST(OsgbRead, L19CountsMatchSourceMd) {
  const auto t0 = std::chrono::steady_clock::now();
  std::size_t tris = 0, textures = 0;
  for (const auto& e : kL19) {
    const SourceRecord* s = find(e.name);
    ASSERT_NE(s, nullptr);
    const auto t1 = std::chrono::steady_clock::now();
    const IngestResult r = readOsgbTile(*s, plan(), IngestOptions{});
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t1).count();
    ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
    EXPECT_EQ(r.mesh.triangleCount(), e.tris) << e.name;
    EXPECT_EQ(r.mesh.vertexCount(), e.verts) << e.name;
    EXPECT_EQ(r.mesh.validate(), "");
    EXPECT_EQ(r.mesh.uvs.size(), 2 * r.mesh.vertexCount()) << "every vertex has a UV";
    for (auto ft : r.mesh.faceTexture) ASSERT_NE(ft, kNoTexture) << e.name << ": every face is textured";
    for (float uv : r.mesh.uvs) {
      ASSERT_GE(uv, 0.0f) << e.name;
      ASSERT_LE(uv, 1.0f) << e.name;
    }
    const Box3 b = r.mesh.bounds();
    EXPECT_GT(b.min[2], -10.0);
    EXPECT_LT(b.max[2], 60.0) << "local metres, Z up";
    tris += r.mesh.triangleCount();
    textures += r.mesh.textures.size();
    std::printf("[read] %s %zu files %zu tris %zu verts %zu textures %.1f ms\n", e.name, s->files.size(),
                r.mesh.triangleCount(), r.mesh.vertexCount(), r.mesh.textures.size(), ms);
  }
  EXPECT_EQ(tris, 282642u);
  std::printf("[read] all L19: %zu textures, %.1f ms\n", textures,
              std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
}

TEST(OsgbRead, TexturesAreTheEmbeddedJpegsAndDecode) {
  const SourceRecord* s = find("Tile_+000_+013");
  ASSERT_NE(s, nullptr);
  const IngestResult r = readOsgbTile(*s, plan(), IngestOptions{});
  ASSERT_FALSE(r.diagnostics.hasErrors());
  ASSERT_FALSE(r.mesh.textures.empty());
  for (const auto& d : r.diagnostics.items) EXPECT_EQ(d.message.find("re-encoded"), std::string::npos) << d.message;
  for (const auto& t : r.mesh.textures) {
    ASSERT_EQ(t.format, ImageFormat::Jpeg);
    ASSERT_EQ(sniffImageFormat(t.bytes.data(), t.bytes.size()), ImageFormat::Jpeg);
    const cv::Mat img = cv::imdecode(t.bytes, cv::IMREAD_COLOR);
    ASSERT_FALSE(img.empty());
    EXPECT_EQ(std::uint32_t(img.cols), t.width);
    EXPECT_EQ(std::uint32_t(img.rows), t.height);
    EXPECT_EQ(t.channels, 3);
  }
  // The bytes are the file's own: the first texture occurs verbatim in the first file.
  std::ifstream in(s->files.front(), std::ios::binary);
  const std::string file((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string first(r.mesh.textures[0].bytes.begin(), r.mesh.textures[0].bytes.end());
  EXPECT_NE(file.find(first), std::string::npos);
}

TEST(OsgbRead, EmbeddedJpegMatchesOsgDecodedPixels) {
  // Pixel check of the byte mapping and the row order: the JPEG's first row is OSG's last (t=1).
  const std::string f = kProd + "/Data/Tile_+000_+012/Tile_+000_+012_L19_0uuuu0.osgb";
  osg::ref_ptr<osg::Node> node = osgDB::readRefNodeFile(f);
  ASSERT_TRUE(node);
  auto* lod = dynamic_cast<osg::Group*>(node.get())->getChild(0)->asGroup();
  ASSERT_NE(lod, nullptr);
  const osg::Geometry* g = lod->getChild(0)->asGroup()->getChild(0)->asGeometry();
  ASSERT_NE(g, nullptr);
  const auto* tex = dynamic_cast<const osg::Texture*>(g->getStateSet()->getTextureAttribute(0, osg::StateAttribute::TEXTURE));
  const osg::Image* img = tex->getImage(0);
  osgb::FileContent fc;
  Diagnostics d;
  ASSERT_TRUE(osgb::readFile(f, fc, d)) << d.summary();
  const Texture& t = fc.mesh.textures.at(fc.mesh.faceTexture.at(0));
  const cv::Mat m = cv::imdecode(t.bytes, cv::IMREAD_COLOR);
  ASSERT_EQ(m.cols, img->s());
  ASSERT_EQ(m.rows, img->t());
  double diff = 0;
  for (int y = 0; y < m.rows; y += 7)
    for (int x = 0; x < m.cols; x += 5) {
      const unsigned char* p = img->data(x, img->t() - 1 - y);
      const auto& q = m.at<cv::Vec3b>(y, x);
      diff += std::abs(int(p[0]) - q[2]) + std::abs(int(p[1]) - q[1]) + std::abs(int(p[2]) - q[0]);
    }
  EXPECT_LT(diff / (m.rows / 7.0 * m.cols / 5.0), 1.0) << "same decoder, same pixels";
}

TEST(OsgbRead, ConcurrentReadsGiveTheSameResult) {
  std::vector<IngestResult> serial;
  for (const auto& s : plan().sources) serial.push_back(readOsgbTile(s, plan(), IngestOptions{}));
  std::vector<IngestResult> par(plan().sources.size());
  std::vector<std::thread> threads;
  for (std::size_t i = 0; i < par.size(); ++i)
    threads.emplace_back([&, i] { par[i] = readOsgbTile(plan().sources[i], plan(), IngestOptions{}); });
  for (auto& t : threads) t.join();
  for (std::size_t i = 0; i < par.size(); ++i) {
    EXPECT_FALSE(par[i].diagnostics.hasErrors()) << par[i].diagnostics.summary();
    EXPECT_EQ(par[i].mesh.positions, serial[i].mesh.positions);
    EXPECT_EQ(par[i].mesh.indices, serial[i].mesh.indices);
    ASSERT_EQ(par[i].mesh.textures.size(), serial[i].mesh.textures.size());
    for (std::size_t k = 0; k < par[i].mesh.textures.size(); ++k)
      EXPECT_EQ(par[i].mesh.textures[k].bytes, serial[i].mesh.textures[k].bytes);
  }
}

TEST(OsgbRead, TruncatedFileIsAnErrorNamingIt) {
  const fs::path dir = tmpDir("truncated");
  const SourceRecord* s = find("Tile_+000_+016");
  ASSERT_NE(s, nullptr);
  for (double frac : {0.5, 0.97, 0.001}) {
    SourceRecord bad = *s;
    const fs::path copy = dir / ("cut_" + std::to_string(int(frac * 1000)) + "_" + fs::path(s->files[1]).filename().string());
    copyTruncated(s->files[1], copy, frac);
    bad.files[1] = copy.string();
    const IngestResult r = readOsgbTile(bad, plan(), IngestOptions{});
    ASSERT_TRUE(r.diagnostics.hasErrors()) << "fraction " << frac;
    bool named = false;
    for (const auto& d : r.diagnostics.items) named = named || (d.severity == Severity::Error && d.file == copy.string());
    EXPECT_TRUE(named) << r.diagnostics.summary();
    EXPECT_EQ(r.mesh.triangleCount(), 0u) << "a failed tile has no mesh";
  }
}

TEST(OsgbRead, MissingAndGarbageFilesAreErrors) {
  const fs::path dir = tmpDir("garbage");
  const fs::path junk = dir / "junk.osgb";
  std::ofstream(junk, std::ios::binary) << std::string(1000, 'x');
  SourceRecord s;
  s.name = "Tile_+000_+099";
  s.format = "osgb";
  s.files = {(dir / "absent.osgb").string(), junk.string()};
  const IngestResult r = readOsgbTile(s, plan(), IngestOptions{});
  ASSERT_GE(r.diagnostics.items.size(), 2u);
  EXPECT_EQ(r.diagnostics.items[0].file, s.files[0]);
  EXPECT_EQ(r.diagnostics.items[1].file, s.files[1]);
}

TEST(OsgbRead, TextureLargerThanLimitFails) {
  IngestOptions o;
  o.maxTextureSize = 256;
  const IngestResult r = readOsgbTile(*find("Tile_+000_+012"), plan(), o);
  EXPECT_TRUE(r.diagnostics.hasErrors());
}

TEST(OsgbPlan, ToleratesBadFolders) {
  // A production with one good tile (symlinked files), a bad name, an empty tile and no metadata.
  const fs::path root = tmpDir("badprod");
  fs::create_directories(root / "Data" / "Tile_+000_+012");
  fs::create_directories(root / "Data" / "Tile_garbage");
  fs::create_directories(root / "Data" / "Tile_+001_+012");
  for (const auto& f : fs::directory_iterator(kProd + "/Data/Tile_+000_+012"))
    fs::create_symlink(f.path(), root / "Data" / "Tile_+000_+012" / f.path().filename());
  // Uneven depth: a tile whose pyramid stops at L18 (no L19 file at all).
  fs::create_directories(root / "Data" / "Tile_+000_+013");
  for (const auto& f : fs::directory_iterator(kProd + "/Data/Tile_+000_+013"))
    if (f.path().filename().string().find("_L19_") == std::string::npos)
      fs::create_symlink(f.path(), root / "Data" / "Tile_+000_+013" / f.path().filename());
  const IngestPlan p = planOsgb(root.string(), IngestOptions{});
  EXPECT_FALSE(p.diagnostics.hasErrors()) << p.diagnostics.summary();
  EXPECT_FALSE(p.georef.valid);
  ASSERT_EQ(p.sources.size(), 2u) << p.diagnostics.summary();
  std::size_t warnings = 0;
  for (const auto& d : p.diagnostics.items) warnings += d.severity == Severity::Warning;
  EXPECT_GE(warnings, 2u) << p.diagnostics.summary();  // two folders without .osgb (no metadata.xml: planInput's error)
  EXPECT_EQ(p.sources[0].files.size(), 4u);
  const auto& f13 = p.sources[1].files;
  ASSERT_EQ(f13.size(), 1u);
  EXPECT_NE(f13[0].find("_L18_"), std::string::npos) << "finest present there is L18";
}

TEST(OsgbPlan, PartlyMissingChildrenWarn) {
  const fs::path root = tmpDir("partial");
  fs::create_directories(root / "Data" / "Tile_+000_+013");
  for (const auto& f : fs::directory_iterator(kProd + "/Data/Tile_+000_+013"))
    if (f.path().filename().string().find("_L19_0uuuu7") == std::string::npos)
      fs::create_symlink(f.path(), root / "Data" / "Tile_+000_+013" / f.path().filename());
  const IngestPlan p = planOsgb(root.string(), IngestOptions{});
  ASSERT_EQ(p.sources.size(), 1u);
  EXPECT_EQ(p.sources[0].files.size(), 7u);
  bool warned = false;
  for (const auto& d : p.diagnostics.items)
    warned = warned || (d.severity == Severity::Warning && d.file.find("_L18_") != std::string::npos);
  EXPECT_TRUE(warned) << p.diagnostics.summary();
}

TEST(OsgbPyramid, LevelsRootToL19WithSourceMdTotals) {
  const std::map<int, std::size_t> kTris = {{14, 20922}, {15, 29004}, {16, 46360}, {17, 80034}, {18, 150939}, {19, 282642}};
  const std::map<int, std::size_t> kVerts = {{14, 41966}, {15, 55169}, {16, 81852}, {17, 128305}, {18, 218499}, {19, 370841}};
  std::map<int, std::size_t> tris, verts;
  std::size_t textures = 0;
  for (const auto& s : plan().sources) {
    Diagnostics d;
    const auto nodes = readOsgbPyramid(s, fs::path(s.files.front()).parent_path().string(), d);
    ASSERT_FALSE(d.hasErrors()) << d.summary();
    ASSERT_FALSE(nodes.empty());
    EXPECT_EQ(nodes[0].lodLevel, 14) << s.name;
    EXPECT_EQ(nodes[0].file.find(s.name + ".osgb") + s.name.size() + 5, nodes[0].file.size());
    std::size_t leaves = 0;
    for (std::size_t i = 0; i < nodes.size(); ++i) {
      const auto& n = nodes[i];
      tris[n.lodLevel] += n.mesh.triangleCount();
      verts[n.lodLevel] += n.mesh.vertexCount();
      textures += n.mesh.textures.size();
      EXPECT_EQ(n.mesh.validate(), "") << n.file;
      for (auto c : n.children) {
        EXPECT_GT(c, i) << "breadth first";
        EXPECT_EQ(nodes[c].lodLevel, n.lodLevel + 1);
      }
      if (n.children.empty()) {
        ++leaves;
        EXPECT_EQ(n.lodLevel, 19) << n.file;
      } else {
        EXPECT_GT(n.pixelRange, 0.0) << n.file;
      }
      EXPECT_GT(n.boundingRadius, 0.0);
      EXPECT_FALSE(n.bounds.empty());
    }
    EXPECT_EQ(leaves, s.files.size()) << s.name;
  }
  EXPECT_EQ(tris, kTris);
  EXPECT_EQ(verts, kVerts);
  EXPECT_EQ(textures, 242u) << "SOURCE.md: 242 embedded JPEG atlases";
}
