#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <random>

#include "stages/colour/colour.h"
#include "stages/colour/lab.h"
#include "tests/colour/fixtures.h"
#include "tools/seams/seams.h"

using namespace citylod;
using namespace citylod::colour;

namespace {

double meanDeltaE(const BorderSamples& s) {
  double sum = 0;
  for (const auto& p : s.samples) sum += ciede2000(p.labA, p.labB);
  return s.samples.empty() ? 0 : sum / double(s.samples.size());
}

std::vector<BorderLink> linksOf(const std::vector<Mesh>& tiles, const BorderOptions& o = {}) {
  std::vector<Box3> b;
  for (const auto& m : tiles) b.push_back(m.bounds());
  return collectBorders(b, [&](std::uint32_t i) { return tiles[i]; }, o);
}

std::vector<Mesh> balanceAll(std::vector<Mesh> tiles, const ColourOptions& o = {}) {
  const auto links = linksOf(tiles, o.border);
  const auto graph = solveGraph(tiles.size(), links, o.graph);
  for (std::uint32_t i = 0; i < tiles.size(); ++i) balanceTile(tiles[i], i, graph, links, o);
  return tiles;
}

}  // namespace

TEST(Lab, Ciede2000MatchesSharmaTestData) {
  // Pairs 1, 7 and 17 of Sharma, Wu, Dalal (2005), table 1.
  EXPECT_NEAR(ciede2000({50, 2.6772f, -79.7751f}, {50, 0, -82.7485f}), 2.0425, 1e-3);
  EXPECT_NEAR(ciede2000({50, 0, 0}, {50, -1, 2}), 2.3669, 1e-3);
  EXPECT_NEAR(ciede2000({50, 2.5f, 0}, {73, 25, -18}), 27.1492, 1e-3);
}

TEST(Lab, RoundTripsGreyAndColour) {
  for (int v = 0; v < 256; v += 15) EXPECT_NEAR(lToGrey(greyToL(float(v) / 255.f)) * 255.f, float(v), 1e-2f) << v;
  const auto lab = srgbToLab(0.2f, 0.5f, 0.8f);
  const auto rgb = labToSrgb(lab);
  EXPECT_NEAR(rgb[0], 0.2f, 1e-4f);
  EXPECT_NEAR(rgb[1], 0.5f, 1e-4f);
  EXPECT_NEAR(rgb[2], 0.8f, 1e-4f);
}

TEST(Colour, SamplesSharedBorderOfTwoFlatTiles) {
  const Mesh a = test::flatTile(0, 1.0), b = test::flatTile(1, 1.0);
  const BorderSamples s = sampleBorder(a, b, 0.01);
  // 8 boundary edges on each side of x = 1, 9 points each, from both sides.
  EXPECT_EQ(s.samples.size(), 144u) << "samples along the shared edge only";
  for (const auto& p : s.samples) EXPECT_LE(p.distance, 1e-6f);
  EXPECT_LT(meanDeltaE(s), 0.3) << "same pattern and gain: seamless";
  const BorderSamples none = sampleBorder(a, test::flatTile(2.5, 1.0), 0.01);
  EXPECT_TRUE(none.samples.empty()) << "tiles 0.5 m apart share no border";
}

TEST(Colour, TwoTilesOfDifferentGainMeetAfterBalancing) {
  std::vector<Mesh> tiles{test::flatTile(0, 0.8), test::flatTile(1, 1.25)};
  const auto before = linksOf(tiles);
  ASSERT_EQ(before.size(), 1u);
  const double deBefore = meanDeltaE(before[0].samples);
  EXPECT_GT(deBefore, 10.0) << "the fixture must have a visible seam";
  const auto after = linksOf(balanceAll(tiles));
  ASSERT_EQ(after.size(), 1u);
  const double deAfter = meanDeltaE(after[0].samples);
  EXPECT_LT(deAfter, 0.1 * deBefore) << "seam must drop by 90%: before " << deBefore << " after " << deAfter;
  // ... in the middle: both sides end near the mean of the two sides before (not one side moved).
  auto meanL = [](const BorderSamples& s, bool a) {
    double sum = 0;
    for (const auto& p : s.samples) sum += a ? p.labA[0] : p.labB[0];
    return sum / double(s.samples.size());
  };
  const double middle = 0.5 * (meanL(before[0].samples, true) + meanL(before[0].samples, false));
  EXPECT_GT(std::abs(meanL(before[0].samples, true) - middle), 5.0) << "the fixture's sides are far from the middle";
  EXPECT_NEAR(meanL(after[0].samples, true), middle, 1.0);
  EXPECT_NEAR(meanL(after[0].samples, false), middle, 1.0);
}

TEST(Colour, ColourTilesWithWhiteBalanceShiftMeet) {
  std::vector<Mesh> tiles{test::flatTile(0, 1.0, 0, 3, 8, 64, {12, 0, -10}), test::flatTile(1, 1.0, 0, 3, 8, 64, {-8, 4, 10})};
  const double deBefore = meanDeltaE(linksOf(tiles)[0].samples);
  const double deAfter = meanDeltaE(linksOf(balanceAll(tiles))[0].samples);
  EXPECT_GT(deBefore, 5.0);
  EXPECT_LT(deAfter, 0.15 * deBefore) << "before " << deBefore << " after " << deAfter;
}

// ApplyOptions::jpegChroma444: the re-encoded JPEG keeps full-resolution chroma (every component's
// sampling factors 1x1 in the frame header), the default subsamples it 2x2 (luma 2x2).
TEST(Colour, JpegChroma444OptionKeepsFullChroma) {
  auto samplingOfLuma = [](const std::vector<std::uint8_t>& b) -> int {
    for (std::size_t i = 2; i + 11 < b.size(); ++i)
      if (b[i] == 0xFF && (b[i + 1] == 0xC0 || b[i + 1] == 0xC1 || b[i + 1] == 0xC2))
        return b[i + 11];  // SOFn: FF Cn, len(2), precision, height(2), width(2), count, id, HV of component 1
    return -1;
  };
  for (bool full : {false, true}) {
    std::vector<Mesh> tiles{test::flatTile(0, 1.0, 0, 3, 8, 64, {12, 0, -10}), test::flatTile(1, 1.0, 0, 3, 8, 64, {-8, 4, 10})};
    for (Mesh& t : tiles) {  // the fixtures are PNG, which stays PNG
      const cv::Mat img = cv::imdecode(cv::Mat(1, int(t.textures[0].bytes.size()), CV_8U, t.textures[0].bytes.data()), cv::IMREAD_COLOR);
      ASSERT_TRUE(cv::imencode(".jpg", img, t.textures[0].bytes, {cv::IMWRITE_JPEG_QUALITY, 95}));
      t.textures[0].format = ImageFormat::Jpeg;
    }
    ColourOptions o;
    o.apply.jpegChroma444 = full;
    const auto links = linksOf(tiles);
    const auto graph = solveGraph(tiles.size(), links, o.graph);
    Mesh m = tiles[0];
    balanceTile(m, 0, graph, links, o);
    ASSERT_NE(m.textures[0].bytes, tiles[0].textures[0].bytes);
    ASSERT_EQ(m.textures[0].format, ImageFormat::Jpeg);
    EXPECT_EQ(samplingOfLuma(m.textures[0].bytes), full ? 0x11 : 0x22) << "full chroma: " << full;
    const cv::Mat img = cv::imdecode(cv::Mat(1, int(m.textures[0].bytes.size()), CV_8U, m.textures[0].bytes.data()), cv::IMREAD_COLOR);
    EXPECT_EQ(img.cols, int(m.textures[0].width));
  }
}

TEST(Colour, TileWithoutNeighboursKeepsItsBytes) {
  std::vector<Mesh> tiles{test::flatTile(0, 0.8), test::flatTile(1, 1.25), test::flatTile(5, 0.5)};
  const auto out = balanceAll(tiles);
  EXPECT_EQ(out[2].textures[0].bytes, tiles[2].textures[0].bytes) << "an isolated tile is untouched";
  EXPECT_NE(out[0].textures[0].bytes, tiles[0].textures[0].bytes) << "a tile with a seam is changed";
}

TEST(Colour, SolveIsDeterministic) {
  std::vector<Mesh> tiles{test::flatTile(0, 0.8), test::flatTile(1, 1.25), test::flatTile(2, 1.0, 10)};
  const auto a = balanceAll(tiles), b = balanceAll(tiles);
  for (std::size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i].textures[0].bytes, b[i].textures[0].bytes) << i;
}

TEST(Colour, GraphSolveRecoversAKnownOffset) {
  // Two tiles, 10 L* apart on every sample: offsets must split the difference, +-5.
  BorderLink l;
  l.tileA = 0;
  l.tileB = 1;
  for (int i = 0; i < 20; ++i) {
    BorderSample s;
    s.labA = {40.f + float(i), 0, 0};
    s.labB = {50.f + float(i), 0, 0};
    l.samples.samples.push_back(s);
  }
  GraphOptions o;
  o.solveGains = false;
  const auto g = solveGraph(3, {l}, o);
  EXPECT_NEAR(g[0].offset[0], 5.0, 0.01);
  EXPECT_NEAR(g[1].offset[0], -5.0, 0.01);
  EXPECT_TRUE(g[2].identity()) << "a tile with no border keeps the identity";
}

TEST(Colour, LogRgbGraphUndoesAKnownGammaAndGainAndKeepsTheMean) {
  // Tile 1 shows tile 0's colours through v' = 0.85 v^1.2 (red x1.05): the log-RGB model can
  // express that exactly; the anchor keeps the mean gamma at 1 and the mean log gain at 0.
  BorderLink l;
  l.tileA = 0;
  l.tileB = 1;
  auto perturb = [](float v, double k) { return float(std::clamp(k * 0.85 * std::pow(double(v), 1.2), 0.0, 1.0)); };
  for (int i = 0; i < 200; ++i) {
    const float r = 0.15f + 0.7f * float(i % 10) / 9, g = 0.2f + 0.6f * float(i % 7) / 6, b = 0.1f + 0.8f * float(i % 13) / 12;
    BorderSample s;
    s.labA = srgbToLab(r, g, b);
    s.labB = srgbToLab(perturb(r, 1.05), perturb(g, 1), perturb(b, 1));
    l.samples.samples.push_back(s);
  }
  GraphOptions o;
  o.logGainWeight = 1e-4;
  ASSERT_EQ(o.model, GraphOptions::Model::Auto) << "colour samples pick LogRgb by themselves";
  const auto go = solveGraph(2, {l}, o);
  double worst = 0, mean = 0;
  for (const auto& s : l.samples.samples) {
    const double d = ciede2000(go[0].apply(s.labA), go[1].apply(s.labB));
    worst = std::max(worst, d), mean += d / double(l.samples.samples.size());
  }
  // Not exactly 0: the model is affine in log(v + 0.02), the perturbation in log(v).
  EXPECT_LT(mean, 0.3) << "both sides agree after the correction";
  EXPECT_LT(worst, 1.0);
  for (std::size_t c = 0; c < 3; ++c) {
    EXPECT_NEAR(go[0].rgbGamma[c] + go[1].rgbGamma[c], 2.0, 1e-6) << "mean gamma anchored";
    EXPECT_NEAR(go[0].rgbLogGain[c] + go[1].rgbLogGain[c], 0.0, 1e-6) << "mean log gain anchored";
    EXPECT_GT(go[0].rgbGamma[c], go[1].rgbGamma[c]) << "tile 1 (gamma 1.2) gets the smaller gamma";
  }
  o.model = GraphOptions::Model::LabGainOffset;
  const auto lab = solveGraph(2, {l}, o);
  double worstLab = 0;
  for (const auto& s : l.samples.samples) worstLab = std::max(worstLab, ciede2000(lab[0].apply(s.labA), lab[1].apply(s.labB)));
  EXPECT_GT(worstLab, 2 * worst) << "a Lab gain/offset cannot express a gamma";
  std::printf("known gamma: LogRgb mean %.3f worst %.3f; LabGainOffset worst %.3f\n", mean, worst, worstLab);
}

TEST(Seams, ZeroForSeamlessPairAndGrowsWithOffset) {
  seams::SeamsOptions o;
  auto report = [&](double offset) {
    std::vector<Mesh> tiles{test::flatTile(0, 1.0), test::flatTile(1, 1.0, offset)};
    seams::TileSet set{{"a", "b"}, [tiles](std::uint32_t i) { return tiles[i]; }};
    return seams::measureSeams(set, nullptr, o);
  };
  const auto r0 = report(0), r5 = report(5), r20 = report(20);
  ASSERT_EQ(r0.borders.size(), 1u);
  EXPECT_LT(r0.mean, 0.5) << "a seamless pair (8-bit, bilinear: not exactly 0)";
  EXPECT_GT(r5.mean, r0.mean + 1.0);
  EXPECT_GT(r20.mean, r5.mean + 3.0);
}

TEST(Seams, HighPassSsimIsOneForSameTextureAndLowerForBlur) {
  const Mesh a = test::flatTile(0, 1.0, 0, 1, 8, 64);
  EXPECT_NEAR(seams::highPassSsim(a.textures[0], a.textures[0], 3.0, &a, 0), 1.0, 1e-9);
  const Mesh brighter = test::flatTile(0, 1.0, 15, 1, 8, 64);
  EXPECT_GT(seams::highPassSsim(a.textures[0], brighter.textures[0], 3.0, &a, 0), 0.97) << "an offset keeps detail";
  const Mesh flatter = test::flatTile(0, 0.3, 77, 1, 8, 64);
  EXPECT_LT(seams::highPassSsim(a.textures[0], flatter.textures[0], 3.0, &a, 0), 0.9) << "losing contrast is seen";
}

// Real data: JPL landform terrain, 220 leaf tiles with strong brightness jumps between neighbours.
TEST(ColourRealData, MarsSeamsShrinkAndDetailStays) {
  const std::string path = std::string(CITYLOD_DATA_DIR) + "/mars-jpl-landform-3dtiles/tileset.json";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "no " << path;
  const auto t0 = std::chrono::steady_clock::now();
  Diagnostics diag;
  const seams::TileSet input = seams::openTiles(path, diag);
  ASSERT_FALSE(diag.hasErrors()) << diag.summary();
  ASSERT_EQ(input.names.size(), 220u);
  std::vector<Mesh> tiles;
  for (std::uint32_t i = 0; i < input.names.size(); ++i) tiles.push_back(input.read(i));
  const seams::TileSet original{input.names, [&](std::uint32_t i) { return tiles[i]; }};
  const seams::SeamReport before = seams::measureSeams(original, nullptr);
  const auto t1 = std::chrono::steady_clock::now();
  const ColourOptions options;
  const std::vector<Mesh> balanced = balanceAll(tiles, options);
  const auto t2 = std::chrono::steady_clock::now();
  const seams::TileSet out{input.names, [&](std::uint32_t i) { return balanced[i]; }};
  const seams::SeamReport after = seams::measureSeams(out, &original);
  const auto t3 = std::chrono::steady_clock::now();
  auto sec = [](auto a, auto b) { return std::chrono::duration<double>(b - a).count(); };
  std::printf("Mars before: mean %.3f p95 %.3f (%zu borders, %zu samples)\n", before.mean, before.p95, before.borders.size(), before.samples);
  std::printf("Mars after:  mean %.3f p95 %.3f; high-pass SSIM mean %.4f min %.4f\n", after.mean, after.p95, after.detailMean, after.detailMin);
  std::printf("Mars: read+measure %.2f s, balance %.2f s, measure+ssim %.2f s\n", sec(t0, t1), sec(t1, t2), sec(t2, t3));
  EXPECT_GT(before.borders.size(), 300u) << "the leaf tiles form a connected quadtree";
  // Measured with the defaults (border band solve): mean 1.368 -> 0.232 (-83%; issue 5 asks -70%),
  // p95 5.31 -> 0.71 (-87%; asks -60%), high-pass SSIM mean 0.993 (asks 0.97), min 0.961.
  EXPECT_LE(after.mean, 0.30 * before.mean) << "mean seam dE down >= 70%";
  EXPECT_LE(after.p95, 0.40 * before.p95) << "p95 seam dE down >= 60%";
  EXPECT_GE(after.detailMean, 0.97) << "interior high-pass SSIM";
  EXPECT_GE(after.detailMin, 0.93) << "no tile loses its detail";
}
