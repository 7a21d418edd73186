// metadata.xml parsing and georeferencing (PROJ), on the real production and small fixtures.
#include "stages/ingest/metadata_xml.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

namespace fs = std::filesystem;
using namespace citylod;

namespace {
const std::string kMetaProd = std::string(CITYLOD_DATA_DIR) + "/cc-osgb-production5";

std::string writeTmp(const std::string& name, const std::string& text) {
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "ingest_osgb_meta";
  fs::create_directories(dir);
  const fs::path p = dir / name;
  std::ofstream(p) << text;
  return p.string();
}

/// ECEF of the local origin from the matrix's translation column.
std::array<double, 3> origin(const Georeference& g) { return {g.ecefFromLocal[12], g.ecefFromLocal[13], g.ecefFromLocal[14]}; }
}  // namespace

TEST(MetadataXml, ParsesProduction5) {
  ProductionMetadata md;
  Diagnostics d;
  ASSERT_TRUE(parseMetadataXml(kMetaProd + "/metadata.xml", md, d)) << d.summary();
  EXPECT_TRUE(md.hasOrigin);
  EXPECT_NEAR(md.srsOrigin[0], 501027.524, 1e-6);
  EXPECT_NEAR(md.srsOrigin[1], 2488718.808, 1e-6);
  EXPECT_EQ(md.srsOrigin[2], 0.0);
  EXPECT_EQ(md.srs.rfind("PROJCS[", 0), 0u) << "SRS should be the WKT, comments stripped";
  EXPECT_NE(md.srs.find("113.37"), std::string::npos);
}

TEST(MetadataXml, Production5WktParametersWinOverAuthorityCode) {
  ProductionMetadata md;
  Diagnostics d;
  ASSERT_TRUE(parseMetadataXml(kMetaProd + "/metadata.xml", md, d));
  const Georeference g = georeferenceFrom(md, "metadata.xml", d);
  ASSERT_TRUE(g.valid) << d.summary();
  EXPECT_FALSE(d.hasErrors()) << d.summary();
  EXPECT_NEAR(g.longitudeDeg, 113.37999, 0.001);
  EXPECT_NEAR(g.latitudeDeg, 22.49514, 0.001);
  EXPECT_NEAR(g.height, 0.0, 1.0);
  const auto ref = enuToEcef(g.longitudeDeg, g.latitudeDeg, g.height);
  for (int i = 0; i < 16; ++i) EXPECT_DOUBLE_EQ(g.ecefFromLocal[std::size_t(i)], ref[std::size_t(i)]);

  // The authority code alone would put the origin 65 km east: proves the WKT is used.
  ProductionMetadata byCode = md;
  byCode.srs = "EPSG:4547";
  Diagnostics d2;
  const Georeference wrong = georeferenceFrom(byCode, "code", d2);
  ASSERT_TRUE(wrong.valid) << d2.summary();
  EXPECT_NEAR(wrong.longitudeDeg, 114.00999, 0.001);
  EXPECT_GT(std::abs(wrong.longitudeDeg - g.longitudeDeg), 0.6);
}

TEST(MetadataXml, EnuSrs) {
  const std::string p = writeTmp("enu.xml",
                                 "<?xml version=\"1.0\"?>\n<ModelMetadata version=\"1\">\n"
                                 "<!-- <SRS>EPSG:1</SRS> -->\n<SRS>ENU:47.5,8.25</SRS>\n"
                                 "<SRSOrigin>0,0,0</SRSOrigin>\n</ModelMetadata>\n");
  ProductionMetadata md;
  Diagnostics d;
  ASSERT_TRUE(parseMetadataXml(p, md, d)) << d.summary();
  EXPECT_EQ(md.srs, "ENU:47.5,8.25");
  const Georeference g = georeferenceFrom(md, p, d);
  ASSERT_TRUE(g.valid) << d.summary();
  EXPECT_DOUBLE_EQ(g.latitudeDeg, 47.5);
  EXPECT_DOUBLE_EQ(g.longitudeDeg, 8.25);

  // A 100 m east offset moves the ECEF origin by 100 m along the east axis.
  md.srsOrigin = {100, 0, 0};
  Diagnostics d2;
  const Georeference s = georeferenceFrom(md, p, d2);
  ASSERT_TRUE(s.valid) << d2.summary();
  const auto a = origin(g), b = origin(s);
  const double dist = std::hypot(b[0] - a[0], b[1] - a[1], b[2] - a[2]);
  EXPECT_NEAR(dist, 100.0, 1e-6);
  EXPECT_GT(s.longitudeDeg, 8.25);
  EXPECT_NEAR(s.latitudeDeg, 47.5, 1e-5);
}

TEST(MetadataXml, EpsgUtmAndEntities) {
  // UTM 32N, a known point: 8.25E 47.5N is about E 443,440 N 5,261,200.
  const std::string p = writeTmp("utm.xml",
                                 "<ModelMetadata><SRS>EPSG:32632</SRS><SRSOrigin>443440.0,5261200.0,400"
                                 "</SRSOrigin></ModelMetadata>");
  ProductionMetadata md;
  Diagnostics d;
  ASSERT_TRUE(parseMetadataXml(p, md, d)) << d.summary();
  const Georeference g = georeferenceFrom(md, p, d);
  ASSERT_TRUE(g.valid) << d.summary();
  EXPECT_NEAR(g.longitudeDeg, 8.25, 0.01);
  EXPECT_NEAR(g.latitudeDeg, 47.5, 0.01);
  EXPECT_NEAR(g.height, 400.0, 1.0) << "SRSOrigin z passes through as height";
}

TEST(MetadataXml, UnknownSrsIsAnErrorNamingTheFile) {
  ProductionMetadata md;
  md.srs = "EPSG:999999";
  Diagnostics d;
  const Georeference g = georeferenceFrom(md, "/some/metadata.xml", d);
  EXPECT_FALSE(g.valid);
  ASSERT_TRUE(d.hasErrors());
  EXPECT_EQ(d.items[0].file, "/some/metadata.xml");

  md.srs = "ENU:north,east";
  Diagnostics d2;
  EXPECT_FALSE(georeferenceFrom(md, "x.xml", d2).valid);
  EXPECT_TRUE(d2.hasErrors());

  md.srs = "PROJCS[\"broken\", GEOGCS[";
  Diagnostics d3;
  EXPECT_FALSE(georeferenceFrom(md, "x.xml", d3).valid);
  EXPECT_TRUE(d3.hasErrors());
}

TEST(MetadataXml, MissingOrMalformedFile) {
  ProductionMetadata md;
  Diagnostics d;
  EXPECT_FALSE(parseMetadataXml("/nonexistent/metadata.xml", md, d));
  ASSERT_TRUE(d.hasErrors());
  EXPECT_EQ(d.items[0].file, "/nonexistent/metadata.xml");

  const std::string p = writeTmp("noorigin.xml", "<ModelMetadata><SRS>EPSG:4547</SRS><SRSOrigin>abc</SRSOrigin></ModelMetadata>");
  Diagnostics d2;
  EXPECT_FALSE(parseMetadataXml(p, md, d2));
  EXPECT_TRUE(d2.hasErrors());
}
