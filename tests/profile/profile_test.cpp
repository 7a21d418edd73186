// The profiler (per-stage peak RSS, Chrome trace) and `citylod profile` on a real small build:
// the summary's numbers follow from the report, the build's --trace parses as Chrome trace
// event JSON and counts the same work items as the report.
#include "engine/profile.h"
#include "tools/profile/profile.h"

#include <gtest/gtest.h>

#include "tests/common/run_command.h"

#include <array>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sys/wait.h>

#include <nlohmann/json.hpp>

#include "tools/synth/synth.h"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace citylod;

namespace {

const fs::path kTmp = fs::path(CITYLOD_TEST_TMP) / "profile";
const fs::path kBin = fs::path(CITYLOD_BIN_DIR) / "citylod";

using citylod::test_support::CmdResult;
using citylod::test_support::q;
using citylod::test_support::run;

json readJson(const fs::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}

}  // namespace

TEST(Profiler, PeakRssCountsOnlyStagesWithJobsInFlight) {
  Profiler p({"a", "b"}, false);
  {
    Profiler::Scope sa(p, 0, "a 1");
    p.sampleRss(std::size_t(10) << 30);  // a is in flight, b is not
    sa.finish(1, 2, false, false);
  }
  {
    Profiler::Scope sb(p, 1, "b 1");
    p.sampleRss(std::size_t(3) << 30);
    sb.finish(0, 0, false, false);
  }
  p.sampleRss(std::size_t(20) << 30);  // nothing in flight: no stage takes it
  const auto st = p.stages();
  EXPECT_EQ(st[0].peakRssBytes, std::uint64_t(10) << 30);
  EXPECT_EQ(st[0].peakAnonRssBytes, std::uint64_t(10) << 30) << "a given sample counts as anonymous";
  EXPECT_GE(st[1].peakRssBytes, std::uint64_t(3) << 30);
  EXPECT_LT(st[1].peakRssBytes, std::uint64_t(10) << 30) << "b never ran while RSS was 10 GiB";
  EXPECT_EQ(st[0].maxConcurrent, 1u);
}

TEST(Profiler, PeakRssSeesARealAllocationOfTheStage) {
  Profiler p({"big", "small"}, false);
  {
    Profiler::Scope s(p, 0, "big");
    std::vector<char> block(std::size_t(96) << 20);
    std::memset(block.data(), 1, block.size());  // resident
    p.sampleRss();
    s.finish(block.size(), 0, false, false);
  }
  {
    Profiler::Scope s(p, 1, "small");
    s.finish(0, 0, false, false);
  }
  const auto st = p.stages();
  EXPECT_GT(st[0].peakRssBytes, st[1].peakRssBytes + (std::uint64_t(64) << 20))
      << "the 96 MiB block was resident only while 'big' ran (freed memory goes back to the OS)";
  EXPECT_GT(st[0].peakAnonRssBytes, st[1].peakAnonRssBytes + (std::uint64_t(64) << 20)) << "and it is anonymous memory";
  EXPECT_LE(st[0].peakAnonRssBytes, st[0].peakRssBytes);
}

TEST(Profiler, TraceIsChromeTraceJson) {
  Profiler p({"ingest", "lod"}, true);
  {
    Profiler::Scope s(p, 0, "ingest Tile_0");
    s.setTriangles(100);
    s.finish(10, 20, false, false);
  }
  {
    Profiler::Scope s(p, 1, "lod root");
    p.sampleRss(0, 12345);
    s.finish(5, 6, false, false);
  }
  {
    Profiler::Scope s(p, 1, "lod skipped");
    s.finish(0, 0, false, true);
  }
  const json t = p.traceJson();
  const auto c = profile::checkTrace(t);
  EXPECT_TRUE(c.valid) << (c.errors.empty() ? "" : c.errors.front());
  EXPECT_EQ(c.workItems, 2u) << "skipped items are not work";
  EXPECT_EQ(c.threads, 1u);
  bool threadName = false, counter = false;
  for (const auto& e : t["traceEvents"]) {
    if (e["ph"] == "M" && e["name"] == "thread_name" && e["args"]["name"] == "worker 1") threadName = true;
    if (e["ph"] == "C" && e["args"].contains("in_flight_MiB") && e["args"].contains("rss_anon_MiB")) counter = true;
  }
  EXPECT_TRUE(threadName);
  EXPECT_TRUE(counter);
  const auto st = p.stages();
  EXPECT_EQ(st[0].triangles, 100u);
  EXPECT_EQ(st[1].items, 1u);
  EXPECT_EQ(st[1].skipped, 1u);
  const json sj = p.stagesJson();
  ASSERT_EQ(sj.size(), 2u);
  EXPECT_EQ(sj[0]["bytes_out"], 20);
  EXPECT_TRUE(sj[1].contains("peak_rss_bytes"));
  EXPECT_GE(sj[1]["last_end_seconds"].get<double>(), sj[1]["first_start_seconds"].get<double>());
}

TEST(ProfileTrace, RejectsWhatIsNotChromeTrace) {
  EXPECT_FALSE(profile::checkTrace(json{{"events", json::array()}}).valid);
  EXPECT_FALSE(profile::checkTrace(json::parse(R"([{"name":"a","ph":"X","ts":0,"pid":1,"tid":1}])")).valid) << "no dur";
  EXPECT_FALSE(profile::checkTrace(json::parse(R"([{"name":"a","ph":"X","ts":0,"dur":-1,"pid":1,"tid":1}])")).valid);
  EXPECT_FALSE(profile::checkTrace(json::parse(R"([{"name":"a","ph":"X","ts":0,"dur":1,"pid":1,"tid":"w"}])")).valid);
  EXPECT_FALSE(profile::checkTrace(json::parse(R"([{"name":"m","ph":"C","ts":0,"pid":1,"tid":0,"args":{"x":"high"}}])")).valid);
  const auto ok = profile::checkTrace(json::parse(
      R"({"traceEvents":[{"name":"a","cat":"s","ph":"X","ts":0,"dur":2000000,"pid":1,"tid":1},
                         {"name":"b","cat":"s","ph":"X","ts":1000000,"dur":2000000,"pid":1,"tid":1},
                         {"name":"c","cat":"t","ph":"X","ts":0,"dur":1000000,"pid":1,"tid":2}]})"));
  EXPECT_TRUE(ok.valid);
  EXPECT_NEAR(ok.spanSeconds, 3.0, 1e-9);
  EXPECT_NEAR(ok.busySeconds, 3.0 + 1.0, 1e-9) << "overlapping items on one thread count once";
  ASSERT_EQ(ok.itemsPerCategory.size(), 2u);
  EXPECT_EQ(ok.itemsPerCategory[0], (std::pair<std::string, std::size_t>{"s", 2}));
}

TEST(ProfileReport, RealBuildSummaryAndTrace) {
  const fs::path city = kTmp / "city", out = kTmp / "out", trace = kTmp / "trace.json";
  fs::remove_all(kTmp);
  SynthOptions so;
  so.tilesX = 2;
  so.tilesY = 2;
  so.textureSize = 256;
  so.groundCells = 24;
  so.seed = 21;
  SynthStats stats;
  ASSERT_FALSE(synthesizeCity(city.string(), so, &stats).hasErrors());
  CmdResult r = run(q(kBin) + " build " + q(city) + " " + q(out) + " --threads 2 --memory 256MiB --trace " + q(trace));
  ASSERT_EQ(r.code, 0) << r.out;
  const json rep = readJson(out / "report.json");

  profile::ProfileOptions o;
  const json tr = readJson(trace);
  const auto s = profile::summarize(rep, &tr, o);
  EXPECT_EQ(s.exitCode, 0) << s.text;
  EXPECT_TRUE(s.json["trace"]["valid"].get<bool>()) << s.text;
  EXPECT_EQ(s.json["threads"], 2) << "from budget.threads of the resolved config";
  // The numbers follow from the report.
  double cpu = 0, slowestWall = -1;
  std::string slowest;
  for (const auto& st : rep["stages"]) {
    cpu += st["cpu_seconds"].get<double>();
    if (st["wall_seconds"].get<double>() > slowestWall) slowestWall = st["wall_seconds"], slowest = st["name"];
    EXPECT_NE(s.text.find("\n" + st["name"].get<std::string>() + " "), std::string::npos) << s.text;
    // Each item the report counts is one X event of the stage's category in the trace.
    EXPECT_EQ(s.json["trace"]["items_per_category"].value(st["name"].get<std::string>(), std::size_t(0)),
              st["items"].get<std::size_t>());
  }
  const double wall = rep["wall_seconds"];
  EXPECT_NEAR(s.json["parallel_efficiency"].get<double>(), cpu / (wall * 2), 1e-9);
  EXPECT_EQ(s.json["slowest_stage"], slowest);
  EXPECT_EQ(s.json["input_triangles"].get<std::uint64_t>(), stats.triangles) << "the synth's triangles are the input";
  EXPECT_GT(s.json["input_triangles_per_second"].get<double>(), 0);
  EXPECT_EQ(s.json["peak_rss_bytes"], rep["peak_rss_bytes"]);

  // The command: exit 0 and the table; a trace that lost an item disagrees with the report;
  // a truncated trace is not JSON.
  r = run(q(kBin) + " profile " + q(out) + " --trace " + q(trace) + " --json " + q(kTmp / "profile.json"));
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("parallel efficiency"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("trace: valid Chrome trace JSON"), std::string::npos) << r.out;
  EXPECT_EQ(readJson(kTmp / "profile.json")["slowest_stage"], slowest);

  json lost = tr;
  auto& ev = lost["traceEvents"];
  for (auto it = ev.begin(); it != ev.end(); ++it)
    if ((*it)["ph"] == "X") {
      ev.erase(it);
      break;
    }
  std::ofstream(kTmp / "lost.json") << lost.dump();
  r = run(q(kBin) + " profile " + q(out / "report.json") + " --trace " + q(kTmp / "lost.json"));
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_NE(r.out.find("mismatch"), std::string::npos) << r.out;

  const std::string text = tr.dump();
  std::ofstream(kTmp / "cut.json") << text.substr(0, text.size() / 2);
  r = run(q(kBin) + " profile " + q(out / "report.json") + " --trace " + q(kTmp / "cut.json"));
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_NE(r.out.find("not valid JSON"), std::string::npos) << r.out;
}
