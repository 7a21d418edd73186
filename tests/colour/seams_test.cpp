// The seams tool on real inputs, through its CLI entry (planInput + readTile).
#include <gtest/gtest.h>

#include <filesystem>

#include "tools/seams/seams.h"

using namespace citylod;

TEST(SeamsCli, ReportsMarsBordersAsJsonAndText) {
  const std::string path = std::string(CITYLOD_DATA_DIR) + "/mars-jpl-landform-3dtiles/tileset.json";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "no " << path;
  const seams::SeamsResult r = seams::runSeams(path, path);
  ASSERT_EQ(r.exitCode, 0) << r.text;
  EXPECT_EQ(r.json["tiles"], 220);
  EXPECT_GT(r.json["deltaE2000"]["mean"].get<double>(), 1.0) << "Mars has real brightness jumps";
  EXPECT_GT(r.json["deltaE2000"]["p95"].get<double>(), 4.0) << "Mars has real brightness jumps";
  EXPECT_NEAR(r.json["highPassSsim"]["mean"].get<double>(), 1.0, 1e-9) << "an input against itself";
  EXPECT_EQ(r.json["worstBorders"].size(), 10u);
  EXPECT_NE(r.text.find("seam CIEDE2000"), std::string::npos);
}

TEST(SeamsCli, UnusableInputIsExitCodeOne) {
  const seams::SeamsResult r = seams::runSeams("/nonexistent/tileset.json", "");
  EXPECT_EQ(r.exitCode, 1);
}
