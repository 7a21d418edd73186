// The pack queue stage (engine/pack_queue.h, issue 4): concurrent lod jobs' chart sets packed
// in one packChartSets call give each job what packCharts alone gives; a build with the queue
// on equals the build with it off, file for file, and its report counts the batches.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>
#include <spdlog/sinks/null_sink.h>
#include <spdlog/spdlog.h>

#include "engine/config.h"
#include "engine/pack_queue.h"
#include "engine/pipeline.h"
#include "tools/synth/synth.h"

namespace fs = std::filesystem;
using citylod::PackQueue;
using citylod::pack::Chart;

namespace {

std::vector<Chart> charts(unsigned seed, int n) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> side(8, 320);
  std::vector<Chart> cs;
  for (int i = 0; i < n; ++i) {
    const float w = float(side(rng)) / 8, h = float(side(rng)) / 8;
    Chart c;
    c.triangles.push_back({0, 0, w, 0, w, h});
    if (i % 3) c.triangles.push_back({0, 0, w, h, 0, h});  // every third chart a triangle
    cs.push_back(c);
  }
  return cs;
}

void expectSame(const citylod::pack::PackResult& a, const citylod::pack::PackResult& b) {
  ASSERT_EQ(a.error, b.error);
  ASSERT_EQ(a.placements.size(), b.placements.size());
  for (std::size_t i = 0; i < a.placements.size(); ++i) {
    EXPECT_EQ(a.placements[i].page, b.placements[i].page) << i;
    EXPECT_EQ(a.placements[i].x, b.placements[i].x) << i;
    EXPECT_EQ(a.placements[i].y, b.placements[i].y) << i;
    EXPECT_EQ(a.placements[i].rotation, b.placements[i].rotation) << i;
    EXPECT_EQ(a.placements[i].scale, b.placements[i].scale) << i;
  }
  EXPECT_EQ(a.pageSizes, b.pageSizes);
}

std::string readFile(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace

TEST(PackQueue, ConcurrentSetsBatchIntoOneCallAndEachGetsItsOwnPacking) {
  citylod::pack::PackOptions o;
  o.threads = 1;
  PackQueue queue(4, std::chrono::seconds(5));  // the batch fills long before the linger ends
  std::vector<std::vector<Chart>> sets;
  for (unsigned s = 0; s < 4; ++s) sets.push_back(charts(10 + s, 40 + 25 * int(s)));
  std::vector<citylod::pack::PackResult> got(4);
  std::vector<std::thread> ts;
  for (std::size_t i = 0; i < 4; ++i) ts.emplace_back([&, i] { got[i] = queue.pack(sets[i], o); });
  for (auto& t : ts) t.join();
  const auto st = queue.stats();
  EXPECT_EQ(st.batches, 1u);
  EXPECT_EQ(st.sets, 4u);
  EXPECT_EQ(st.largestBatch, 4u);
  for (std::size_t i = 0; i < 4; ++i) expectSame(got[i], citylod::pack::packCharts(sets[i], o));
}

TEST(PackQueue, DifferentOptionsGoToSeparateBatchesAndALoneCallerWaitsOnlyTheLinger) {
  citylod::pack::PackOptions a, b;
  a.threads = b.threads = 1;
  b.gutter = 4;
  PackQueue queue(8, std::chrono::milliseconds(50));
  const auto s1 = charts(1, 30), s2 = charts(2, 30);
  citylod::pack::PackResult r1, r2;
  std::thread t1([&] { r1 = queue.pack(s1, a); });
  std::thread t2([&] { r2 = queue.pack(s2, b); });
  t1.join();
  t2.join();
  EXPECT_EQ(queue.stats().sets, 2u);
  EXPECT_EQ(queue.stats().batches, 2u);
  expectSame(r1, citylod::pack::packCharts(s1, a));
  expectSame(r2, citylod::pack::packCharts(s2, b));
  const auto t0 = std::chrono::steady_clock::now();
  expectSame(queue.pack(s1, a), r1);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(5));
  EXPECT_TRUE(citylod::samePackOptions(a, a));
  EXPECT_FALSE(citylod::samePackOptions(a, b));
}

TEST(PackQueue, BuildWithTheQueueEqualsTheBuildWithoutIt) {
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "pack-queue";
  fs::remove_all(dir);
  citylod::SynthOptions so;
  so.tilesX = 4;
  so.tilesY = 2;
  so.groundCells = 24;
  so.textureSize = 256;
  so.buildingsPerTile = 3;
  so.seed = 5;
  ASSERT_FALSE(citylod::synthesizeCity((dir / "city").string(), so).hasErrors());
  auto log = std::make_shared<spdlog::logger>("pack-queue-test", std::make_shared<spdlog::sinks::null_sink_mt>());
  std::map<std::string, std::map<std::string, std::string>> files;
  std::map<std::string, nlohmann::json> reports;
  for (const std::string mode : {"on", "off"}) {
    const std::string yaml = "input: " + (dir / "city").string() + "\noutput: " + (dir / mode).string() +
                             "\nbudget:\n  threads: 2\npipeline: [ingest, lod, export]\nlod:\n  texture: rebuild\n  pack_queue: " +
                             mode + "\n";
    const auto cfg = citylod::parseConfig(yaml, mode + ".yaml", dir.string());
    const auto s = citylod::runBuild(cfg, log);
    ASSERT_TRUE(s.ok);
    for (const auto& e : fs::recursive_directory_iterator(dir / mode / "tiles"))
      if (e.is_regular_file()) files[mode][fs::relative(e.path(), dir / mode).string()] = readFile(e.path());
    files[mode]["tileset.json"] = readFile(dir / mode / "tileset.json");
    reports[mode] = nlohmann::json::parse(readFile(dir / mode / "report.json"));
  }
  EXPECT_GT(files["on"].size(), 4u);
  EXPECT_TRUE(files["on"] == files["off"]) << "the queue changed an output file";
  const auto& q = reports["on"]["pack"]["queue"];
  ASSERT_TRUE(q.is_object()) << reports["on"]["pack"].dump();
  std::size_t atlases = 0;
  for (const auto& [path, n] : reports["on"]["pack"]["atlases_by_path"].items()) atlases += n.get<std::size_t>();
  EXPECT_GE(q["sets"].get<std::size_t>(), atlases);  // each atlas packs once or more (density retries)
  EXPECT_GE(q["batches"].get<std::size_t>(), 1u);
  EXPECT_LE(q["largest_batch"].get<std::size_t>(), 2u);  // one set per lod worker at most
  EXPECT_TRUE(reports["off"]["pack"]["queue"].is_null());
  // Every rebuilt atlas with its net utilization, below its bound, equal with and without the queue.
  const auto& per = reports["on"]["pack"]["atlases"];
  ASSERT_EQ(per.size(), atlases) << reports["on"]["pack"].dump();
  EXPECT_EQ(per, reports["off"]["pack"]["atlases"]);
  for (const auto& a : per) {
    EXPECT_GT(a["net_utilization"].get<double>(), 0.2) << a.dump();
    EXPECT_LE(a["net_utilization"].get<double>(), a["net_bound"].get<double>() + 1e-12) << a.dump();
    EXPECT_LE(a["net_bound"].get<double>(), 1.0) << a.dump();
    EXPECT_GT(a["charts"].get<std::size_t>(), 0u);
  }
  const double overall = reports["on"]["pack"]["net_utilization"].get<double>();
  EXPECT_GT(overall, 0.2);
  EXPECT_LE(overall, reports["on"]["pack"]["net_bound"].get<double>());
}
