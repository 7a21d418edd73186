// OSGB layouts from other producers (issue 21 item 3) and the georeference options (items 3-4):
// every fixture is made here from production5 tiles (copies and symlinks under CITYLOD_TEST_TMP)
// in the variant layout, and planned with planInput as `citylod build` plans it. The reference is
// the same tiles in ContextCapture's own layout: every variant must put every tile in the same
// quadtree cell of the same frame.
#include "stages/ingest/ingest.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>

#include "stages/ingest/metadata_xml.h"
#include "stages/ingest/tile_grid.h"

namespace fs = std::filesystem;
using namespace citylod;

namespace {
const fs::path kP5 = fs::path(CITYLOD_DATA_DIR) / "cc-osgb-production5";
const char* kTiles[] = {"Tile_+000_+012", "Tile_+000_+013", "Tile_+000_+014"};

fs::path tmpDir(const std::string& name) {
  const fs::path d = fs::path(CITYLOD_TEST_TMP) / "ingest_layouts" / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

/// Copies tile `t`'s root file (its children absent: the root is the finest level, ~3k triangles)
/// to `to`.
void copyRoot(const std::string& t, const fs::path& to) {
  fs::create_directories(to.parent_path());
  fs::copy_file(kP5 / "Data" / t / (t + ".osgb"), to, fs::copy_options::overwrite_existing);
}

/// Symlinks every file of tile `t`'s pyramid into `dir`.
void linkPyramid(const std::string& t, const fs::path& dir) {
  fs::create_directories(dir);
  for (const auto& f : fs::directory_iterator(kP5 / "Data" / t)) fs::create_symlink(f.path(), dir / f.path().filename());
}

IngestOptions withOrigin() {
  IngestOptions o;
  o.georef.origin = std::array<double, 3>{22.49514, 113.37999, 0};
  return o;
}

/// The reference: the three root files in ContextCapture's layout, with metadata.xml. In a folder
/// of the first test that asks for it: ctest runs the tests as processes side by side, and a
/// shared folder was removed and refilled under another test's feet.
const IngestPlan& reference() {
  static const IngestPlan p = [] {
    const auto* test = ::testing::UnitTest::GetInstance()->current_test_info();
    const fs::path d = tmpDir(std::string("reference_") + (test ? test->name() : "none"));
    fs::copy_file(kP5 / "metadata.xml", d / "metadata.xml");
    for (const char* t : kTiles) copyRoot(t, d / "Data" / t / (std::string(t) + ".osgb"));
    return planInput(d.string(), IngestOptions{});
  }();
  return p;
}

/// Key of the tile whose (first) file has the same bytes as `file`'s tile in the reference;
/// tiles are matched by the size of their finest files.
std::map<std::uintmax_t, TileKey> keysBySize(const IngestPlan& p) {
  std::map<std::uintmax_t, TileKey> m;
  for (const auto& s : p.sources) m[fs::file_size(s.files.front())] = s.key;
  return m;
}

/// Every tile of `p` sits where the reference puts the same tile, in the same frame.
void expectSamePlacement(const IngestPlan& p) {
  const IngestPlan& ref = reference();
  ASSERT_FALSE(ref.diagnostics.hasErrors()) << ref.diagnostics.summary();
  ASSERT_EQ(ref.sources.size(), 3u);
  ASSERT_FALSE(p.diagnostics.hasErrors()) << p.diagnostics.summary();
  ASSERT_EQ(p.sources.size(), 3u) << p.diagnostics.summary();
  EXPECT_NEAR(p.frame.originX, ref.frame.originX, 1e-6);
  EXPECT_NEAR(p.frame.originY, ref.frame.originY, 1e-6);
  EXPECT_NEAR(p.frame.rootSize, ref.frame.rootSize, 1e-6);
  EXPECT_EQ(p.frame.leafLevel, ref.frame.leafLevel);
  EXPECT_EQ(keysBySize(p), keysBySize(ref));
}

bool hasError(const Diagnostics& d, const std::string& words) {
  for (const auto& it : d.items)
    if (it.severity == Severity::Error && it.message.find(words) != std::string::npos) return true;
  return false;
}
}  // namespace

TEST(OsgbLayouts, ReferenceIsTheContextCaptureGrid) {
  const IngestPlan& ref = reference();
  ASSERT_EQ(ref.sources.size(), 3u) << ref.diagnostics.summary();
  EXPECT_TRUE(ref.georef.valid);
  EXPECT_EQ(ref.frame.rootSize, 400.0);  // 100 m tiles, 3 rows: leaf level 2
  EXPECT_EQ(ref.frame.leafLevel, 2);
}

TEST(OsgbLayouts, SequentialNamesTile1Tile5ArePlacedByBounds) {
  // Tile_1, Tile_5, Tile_11: numbers that are no grid position; no metadata.xml (--origin given).
  const fs::path d = tmpDir("sequential");
  const char* names[] = {"Tile_1", "Tile_5", "Tile_11"};
  for (int i = 0; i < 3; ++i) copyRoot(kTiles[i], d / "Data" / names[i] / (std::string(names[i]) + ".osgb"));
  const IngestPlan p = planInput(d.string(), withOrigin());
  expectSamePlacement(p);
  EXPECT_TRUE(p.georef.valid);
}

TEST(OsgbLayouts, UnsignedAndLowerCaseGridNames) {
  for (const auto& [label, fmt] : std::map<std::string, std::string>{{"unsigned", "Tile_%03d_%03d"},
                                                                      {"lower", "tile_%d_%d"},
                                                                      {"dash", "Tile-%d-%d"}}) {
    SCOPED_TRACE(label);
    const fs::path d = tmpDir("names_" + label);
    fs::copy_file(kP5 / "metadata.xml", d / "metadata.xml");
    for (int i = 0; i < 3; ++i) {
      char name[64];
      std::snprintf(name, sizeof name, fmt.c_str(), 0, 12 + i);
      copyRoot(kTiles[i], d / "Data" / name / (std::string(name) + ".osgb"));
    }
    const IngestPlan p = planInput(d.string(), IngestOptions{});
    expectSamePlacement(p);
    for (const auto& it : p.diagnostics.items) EXPECT_EQ(it.message.find("placed by"), std::string::npos) << it.message;
  }
}

TEST(OsgbLayouts, SignedNamesWithNegativeIndices) {
  // Tile_-001_+002 ...: the grid shifted to negative indices; the names are the positions.
  const fs::path d = tmpDir("negative");
  fs::copy_file(kP5 / "metadata.xml", d / "metadata.xml");
  const char* names[] = {"Tile_-001_+002", "Tile_-001_+003", "Tile_-001_+004"};
  for (int i = 0; i < 3; ++i) copyRoot(kTiles[i], d / "Data" / names[i] / (std::string(names[i]) + ".osgb"));
  const IngestPlan p = planInput(d.string(), IngestOptions{});
  expectSamePlacement(p);
}

TEST(OsgbLayouts, NamesThatAreNotTheirPlacesArePlacedByBounds) {
  // The names of two tiles swapped: their bounds say otherwise, so the bounds win.
  const fs::path d = tmpDir("swapped");
  fs::copy_file(kP5 / "metadata.xml", d / "metadata.xml");
  const char* names[] = {"Tile_+000_+014", "Tile_+000_+013", "Tile_+000_+012"};
  for (int i = 0; i < 3; ++i) copyRoot(kTiles[i], d / "Data" / names[i] / (std::string(names[i]) + ".osgb"));
  const IngestPlan p = planInput(d.string(), IngestOptions{});
  expectSamePlacement(p);
  bool said = false;
  for (const auto& it : p.diagnostics.items) said = said || it.message.find("names are not grid positions") != std::string::npos;
  EXPECT_TRUE(said) << p.diagnostics.summary();
}

TEST(OsgbLayouts, MixedNamedAndUnnamedFolders) {
  const fs::path d = tmpDir("mixed");
  fs::copy_file(kP5 / "metadata.xml", d / "metadata.xml");
  copyRoot(kTiles[0], d / "Data" / "Tile_+000_+012" / "Tile_+000_+012.osgb");
  copyRoot(kTiles[1], d / "Data" / "Tile_5" / "Tile_5.osgb");
  copyRoot(kTiles[2], d / "Data" / "Block_A" / "Block_A.osgb");
  const IngestPlan p = planInput(d.string(), IngestOptions{});
  expectSamePlacement(p);
}

TEST(OsgbLayouts, TileFoldersWithoutData) {
  const fs::path d = tmpDir("nodata");
  fs::copy_file(kP5 / "metadata.xml", d / "metadata.xml");
  for (const char* t : kTiles) copyRoot(t, d / t / (std::string(t) + ".osgb"));
  expectSamePlacement(planInput(d.string(), IngestOptions{}));
}

TEST(OsgbLayouts, FlatFolderOfTileFiles) {
  // *.osgb directly in the folder, no Data/, no metadata.xml; names with no grid position.
  const fs::path d = tmpDir("flat");
  const char* names[] = {"a.osgb", "b.osgb", "c.osgb"};
  for (int i = 0; i < 3; ++i) copyRoot(kTiles[i], d / names[i]);
  const IngestPlan p = planInput(d.string(), withOrigin());
  expectSamePlacement(p);
  EXPECT_EQ(p.format, "osgb");
}

TEST(OsgbLayouts, FlatDataFolderOfWholePyramids) {
  // Data/*.osgb: two tiles' whole pyramids in one folder; the roots are the files no other file
  // names as a child, and each tile's input is its finest level present (L19), as in Data/Tile_*/.
  const fs::path d = tmpDir("flat_pyramids");
  fs::copy_file(kP5 / "metadata.xml", d / "metadata.xml");
  for (const char* t : {"Tile_+000_+012", "Tile_+000_+013"}) linkPyramid(t, d / "Data");
  const IngestPlan p = planInput(d.string(), IngestOptions{});
  ASSERT_FALSE(p.diagnostics.hasErrors()) << p.diagnostics.summary();
  ASSERT_EQ(p.sources.size(), 2u) << p.diagnostics.summary();
  const std::map<std::string, std::size_t> kL19Files = {{"Tile_+000_+012", 4}, {"Tile_+000_+013", 8}};
  for (const auto& s : p.sources) {
    SCOPED_TRACE(s.name);
    ASSERT_TRUE(kL19Files.count(s.name));
    EXPECT_EQ(s.files.size(), kL19Files.at(s.name));
    for (const auto& f : s.files) EXPECT_NE(f.find(s.name + "_L19_"), std::string::npos) << f;
  }
  EXPECT_NE(p.sources[0].key, p.sources[1].key);
}

TEST(OsgbLayouts, SingleOsgbFile) {
  const fs::path d = tmpDir("single");
  linkPyramid("Tile_+000_+013", d);
  const IngestPlan p = planInput((d / "Tile_+000_+013.osgb").string(), withOrigin());
  ASSERT_FALSE(p.diagnostics.hasErrors()) << p.diagnostics.summary();
  ASSERT_EQ(p.sources.size(), 1u);
  EXPECT_EQ(p.sources[0].files.size(), 8u);
}

TEST(OsgbLayouts, UnreadableLayoutNamesThePathAndTheLayouts) {
  const fs::path d = tmpDir("unreadable");
  fs::create_directories(d / "Data" / "Tile_+000_+000");
  std::ofstream(d / "Data" / "Tile_+000_+000" / "readme.txt") << "no osgb here\n";
  IngestOptions o;
  o.format = "osgb";
  const IngestPlan p = planInput(d.string(), o);
  EXPECT_TRUE(p.sources.empty());
  bool named = false;
  for (const auto& it : p.diagnostics.items)
    named = named || (it.severity == Severity::Error && it.file.find(d.string()) == 0 &&
                      it.message.find("expected one of") != std::string::npos &&
                      it.message.find("flat folder") != std::string::npos &&
                      it.message.find("Data/<tile>/*.osgb") != std::string::npos);
  EXPECT_TRUE(named) << p.diagnostics.summary();
  // Auto-detection says the same.
  const IngestPlan q = planInput(d.string(), IngestOptions{});
  EXPECT_TRUE(hasError(q.diagnostics, "expected one of")) << q.diagnostics.summary();
}

// ---- no metadata.xml: --srs / --origin, or a clear error -------------------------------------

TEST(OsgbGeoref, NoMetadataWithoutOptionsIsAnError) {
  const fs::path d = tmpDir("nometa");
  for (const char* t : kTiles) copyRoot(t, d / "Data" / t / (std::string(t) + ".osgb"));
  const IngestPlan p = planInput(d.string(), IngestOptions{});
  EXPECT_TRUE(p.sources.empty()) << "no tile is read: no silent ungeoreferenced output";
  EXPECT_TRUE(hasError(p.diagnostics, "no metadata.xml")) << p.diagnostics.summary();
  EXPECT_TRUE(hasError(p.diagnostics, "--srs")) << p.diagnostics.summary();
  EXPECT_TRUE(hasError(p.diagnostics, "--origin LAT,LON,H")) << p.diagnostics.summary();
  EXPECT_TRUE(hasError(p.diagnostics, "georef.srs")) << p.diagnostics.summary();
}

TEST(OsgbGeoref, NoMetadataWithOriginIsEnuThere) {
  const fs::path d = tmpDir("nometa_origin");
  for (const char* t : kTiles) copyRoot(t, d / "Data" / t / (std::string(t) + ".osgb"));
  IngestOptions o;
  o.georef.origin = std::array<double, 3>{22.49514, 113.37999, 12.5};
  const IngestPlan p = planInput(d.string(), o);
  ASSERT_FALSE(p.diagnostics.hasErrors()) << p.diagnostics.summary();
  ASSERT_TRUE(p.georef.valid);
  EXPECT_EQ(p.georef.source, "options");
  EXPECT_DOUBLE_EQ(p.georef.latitudeDeg, 22.49514);
  EXPECT_DOUBLE_EQ(p.georef.longitudeDeg, 113.37999);
  EXPECT_DOUBLE_EQ(p.georef.height, 12.5);
  EXPECT_EQ(p.georef.ecefFromLocal, enuToEcef(113.37999, 22.49514, 12.5));
}

TEST(OsgbGeoref, NoMetadataWithSrsFileAndOriginEqualsMetadata) {
  // --srs <WKT file> --origin: the production5 WKT (whose EPSG code lies) and the lat/lon that
  // metadata.xml's SRSOrigin is at give the frame metadata.xml gives, to a millimetre.
  const fs::path d = tmpDir("nometa_srs");
  for (const char* t : kTiles) copyRoot(t, d / "Data" / t / (std::string(t) + ".osgb"));
  ProductionMetadata md;
  Diagnostics dd;
  ASSERT_TRUE(parseMetadataXml((kP5 / "metadata.xml").string(), md, dd));
  std::ofstream(d / "srs.wkt") << md.srs;
  const Georeference& ref = reference().georef;
  IngestOptions o;
  o.georef.srs = (d / "srs.wkt").string();
  o.georef.origin = std::array<double, 3>{ref.latitudeDeg, ref.longitudeDeg, ref.height};
  const IngestPlan p = planInput(d.string(), o);
  ASSERT_FALSE(p.diagnostics.hasErrors()) << p.diagnostics.summary();
  ASSERT_TRUE(p.georef.valid);
  EXPECT_EQ(p.georef.srs, md.srs);
  for (int i = 12; i < 15; ++i) EXPECT_NEAR(p.georef.ecefFromLocal[i], ref.ecefFromLocal[i], 1e-3);
  EXPECT_NEAR(ref.longitudeDeg, 113.37999, 1e-5) << "the WKT's parameters, not its EPSG code (114.01)";
  // An SRS PROJ cannot read is an error, not a silent ENU frame.
  o.georef.srs = "EPSG:999999";
  EXPECT_TRUE(planInput(d.string(), o).sources.empty());
}

TEST(OsgbGeoref, SrsAloneWithoutMetadataTakesAbsoluteCoordinates) {
  // Coordinates absolute in the SRS (no SRSOrigin anywhere): the frame's origin is the centre of
  // the quadtree root, every position is read relative to it, and the tiles land where
  // metadata.xml (SRS + SRSOrigin) puts them. The fixture: production5's root files with the
  // SRSOrigin added to every vertex is what such a producer writes; instead of rewriting the
  // files, the test checks the shift and the frame against the reference's.
  const fs::path d = tmpDir("nometa_srs_only");
  for (const char* t : kTiles) copyRoot(t, d / "Data" / t / (std::string(t) + ".osgb"));
  IngestOptions o;
  o.georef.srs = "EPSG:4547";
  const IngestPlan p = planInput(d.string(), o);
  ASSERT_FALSE(p.diagnostics.hasErrors()) << p.diagnostics.summary();
  ASSERT_TRUE(p.georef.valid);
  const QuadtreeFrame& rf = reference().frame;
  EXPECT_DOUBLE_EQ(p.datasetShift[0], std::round(rf.originX + rf.rootSize / 2));
  EXPECT_DOUBLE_EQ(p.datasetShift[1], std::round(rf.originY + rf.rootSize / 2));
  EXPECT_DOUBLE_EQ(p.frame.originX, rf.originX - p.datasetShift[0]);
  EXPECT_DOUBLE_EQ(p.frame.originY, rf.originY - p.datasetShift[1]);
  EXPECT_EQ(p.georef.srsOrigin, p.datasetShift);
  ASSERT_EQ(p.sources.size(), 3u);
  IngestOptions ro = o;
  ro.fillPadding = false;
  const IngestResult shifted = readTile(p.sources[0], p, ro);
  const IngestResult plain = readTile(reference().sources[0], reference(), ro);
  ASSERT_EQ(shifted.mesh.positions.size(), plain.mesh.positions.size());
  for (std::size_t i = 0; i < plain.mesh.positions.size(); i += 997)
    EXPECT_DOUBLE_EQ(shifted.mesh.positions[i], plain.mesh.positions[i] - p.datasetShift[i % 3]);
}

TEST(OsgbGeoref, MetadataWithEnuAndEpsgAsToday) {
  // With metadata.xml and no options: the WKT whole (113.37999 E, not EPSG:4547's 114.01).
  const Georeference& g = reference().georef;
  ASSERT_TRUE(g.valid);
  EXPECT_EQ(g.source, "metadata.xml");
  EXPECT_NEAR(g.longitudeDeg, 113.37999, 1e-5);
  EXPECT_NEAR(g.latitudeDeg, 22.49514, 1e-5);
  EXPECT_EQ(g.verticalDatum, "ellipsoidal");
  EXPECT_EQ(g.geoidUndulation, 0.0);
  // ENU:lat,lon in metadata.xml.
  const fs::path d = tmpDir("enu");
  std::ofstream(d / "metadata.xml") << "<ModelMetadata version=\"1\"><SRS>ENU:22.5,113.38</SRS>"
                                       "<SRSOrigin>0,0,0</SRSOrigin></ModelMetadata>";
  for (const char* t : kTiles) copyRoot(t, d / "Data" / t / (std::string(t) + ".osgb"));
  const IngestPlan p = planInput(d.string(), IngestOptions{});
  ASSERT_FALSE(p.diagnostics.hasErrors()) << p.diagnostics.summary();
  EXPECT_EQ(p.georef.ecefFromLocal, enuToEcef(113.38, 22.5, 0));
}

// ---- heights: georef.height_offset and georef.vertical ---------------------------------------

// EGM96 undulations computed independently with PROJ 9.1.1's command line (proj-bin), from
// orthometric height 0 on EGM96 (EPSG:5773) to WGS84 ellipsoidal (EPSG:4979):
//   echo "22.49514 113.37999 0" | cs2cs -f %.4f EPSG:4326+5773 EPSG:4979   ->  -5.3715
//   echo "0 0 0"                | cs2cs -f %.4f EPSG:4326+5773 EPSG:4979   ->  17.1616
//   echo "47.3769 8.5417 0"     | cs2cs -f %.4f EPSG:4326+5773 EPSG:4979   ->  47.3396
// (N(0, 0) = 17.16 m is also the value the EGM96 literature quotes.)
TEST(OsgbGeoref, Egm96UndulationAtKnownPoints) {
  double n = 0;
  std::string err, grid;
  ASSERT_TRUE(egm96Undulation(22.49514, 113.37999, n, err, &grid)) << err;
  EXPECT_NEAR(n, -5.3715, 0.005) << grid;
  ASSERT_TRUE(egm96Undulation(0, 0, n, err)) << err;
  EXPECT_NEAR(n, 17.1616, 0.005);
  ASSERT_TRUE(egm96Undulation(47.3769, 8.5417, n, err)) << err;
  EXPECT_NEAR(n, 47.3396, 0.005);
}

TEST(OsgbGeoref, HeightOffsetAndEgm96MoveTheRootAlongUp) {
  const fs::path d = tmpDir("heights");
  fs::copy_file(kP5 / "metadata.xml", d / "metadata.xml");
  for (const char* t : kTiles) copyRoot(t, d / "Data" / t / (std::string(t) + ".osgb"));
  const Georeference base = planInput(d.string(), IngestOptions{}).georef;
  ASSERT_TRUE(base.valid);
  const std::array<double, 3> up{base.ecefFromLocal[8], base.ecefFromLocal[9], base.ecefFromLocal[10]};
  auto movedBy = [&](const Georeference& g) {  // signed move along up; asserts it is along up
    double along = 0, off2 = 0;
    for (int i = 0; i < 3; ++i) along += (g.ecefFromLocal[std::size_t(12 + i)] - base.ecefFromLocal[std::size_t(12 + i)]) * up[std::size_t(i)];
    for (int i = 0; i < 3; ++i) {
      const double r = g.ecefFromLocal[std::size_t(12 + i)] - base.ecefFromLocal[std::size_t(12 + i)] - along * up[std::size_t(i)];
      off2 += r * r;
    }
    EXPECT_LT(std::sqrt(off2), 1e-6);
    for (int i = 0; i < 12; ++i) EXPECT_EQ(g.ecefFromLocal[std::size_t(i)], base.ecefFromLocal[std::size_t(i)]);
    return along;
  };
  IngestOptions o;
  o.georef.heightOffset = 37.25;
  const Georeference off = planInput(d.string(), o).georef;
  ASSERT_TRUE(off.valid);
  EXPECT_NEAR(movedBy(off), 37.25, 1e-6);
  EXPECT_NEAR(off.height, base.height + 37.25, 1e-9);
  EXPECT_EQ(off.heightOffset, 37.25);

  o.georef.heightOffset = 0;
  o.georef.vertical = "egm96";
  const Georeference geo = planInput(d.string(), o).georef;
  ASSERT_TRUE(geo.valid);
  EXPECT_EQ(geo.verticalDatum, "egm96");
  EXPECT_NEAR(geo.geoidUndulation, -5.3715, 0.005);  // cs2cs, above
  EXPECT_NEAR(movedBy(geo), geo.geoidUndulation, 1e-6);

  o.georef.heightOffset = 10;
  const Georeference both = planInput(d.string(), o).georef;
  EXPECT_NEAR(movedBy(both), 10 - 5.3715, 0.005);

  o.georef.vertical = "navd88";
  const IngestPlan bad = planInput(d.string(), o);
  EXPECT_TRUE(bad.sources.empty());
  EXPECT_TRUE(hasError(bad.diagnostics, "georef.vertical")) << bad.diagnostics.summary();
}

TEST(TileNames, AnyGridNamePatterns) {
  int x = 0, y = 0;
  EXPECT_TRUE(parseAnyTileGridName("Tile_+011_+005", x, y));
  EXPECT_EQ(x, 11);
  EXPECT_EQ(y, 5);
  EXPECT_TRUE(parseAnyTileGridName("Tile_-001_+002", x, y));
  EXPECT_EQ(x, -1);
  EXPECT_EQ(y, 2);
  EXPECT_TRUE(parseAnyTileGridName("Tile_011_005", x, y));
  EXPECT_EQ(x, 11);
  EXPECT_EQ(y, 5);
  EXPECT_TRUE(parseAnyTileGridName("tile_11_5", x, y));
  EXPECT_TRUE(parseAnyTileGridName("TILE-3-4", x, y));
  EXPECT_EQ(x, 3);
  EXPECT_EQ(y, 4);
  EXPECT_TRUE(parseAnyTileGridName("Tile_+000_+012_L19_0uuuu0", x, y));
  EXPECT_EQ(y, 12);
  EXPECT_FALSE(parseAnyTileGridName("Tile_11", x, y));
  EXPECT_FALSE(parseAnyTileGridName("Tile_5", x, y));
  EXPECT_FALSE(parseAnyTileGridName("Tile_11_L19_0", x, y));
  EXPECT_FALSE(parseAnyTileGridName("Tile_1_2x", x, y));
  EXPECT_FALSE(parseAnyTileGridName("Block_1_2", x, y));
  EXPECT_FALSE(parseAnyTileGridName("Tile__1_2", x, y));
}
