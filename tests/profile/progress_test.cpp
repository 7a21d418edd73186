// Progress: rates and ETA over a sliding window on a fake clock, the plain line and the TTY bar.
#include "engine/progress.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

using namespace citylod;

namespace {

struct Fake {
  double t = 100;
  std::vector<std::pair<std::string, bool>> out;
};

ProgressOptions opts(Fake& f, int tty) {
  ProgressOptions o;
  o.clock = [&f] { return f.t; };
  o.write = [&f](const std::string& s, bool redraw) { f.out.emplace_back(s, redraw); };
  o.tty = tty;
  o.period = 10;
  o.redrawPeriod = 0.5;
  o.window = 30;
  o.width = 100;
  return o;
}

ProgressSample sample(std::vector<ProgressSample::Stage> st, std::uint64_t inFlight = 0, std::uint64_t rss = 0) {
  ProgressSample s;
  s.stages = std::move(st);
  s.inFlightBytes = inFlight;
  s.rssBytes = rss;
  return s;
}

}  // namespace

TEST(Progress, RateAndEtaFollowTheWindow) {
  Fake f;
  Progress p(nullptr, {"ingest", "lod"}, 1 << 30, nullptr, opts(f, 0));
  p.setTotal(0, 100);
  p.setTotal(1, 33);
  // 2 items/s for 20 s: ingest 40/100 -> 30 s left.
  for (int i = 0; i <= 20; ++i) {
    f.t = 100 + i;
    p.observe(sample({{std::uint64_t(2 * i), 0, std::uint64_t(2 * i) * 1000, 0}, {0, 0, 0, 0}}));
  }
  EXPECT_NEAR(p.itemRate(0), 2.0, 1e-9);
  EXPECT_NEAR(p.triangleRate(0), 2000.0, 1e-9);
  EXPECT_NEAR(p.stageEta(0), 30.0, 1e-9);
  EXPECT_LT(p.stageEta(1), 0) << "lod has not finished anything: no rate, no ETA";
  // The run's ETA falls back on the share done: 40 of 133 items in 20 s.
  EXPECT_NEAR(p.eta(), 20.0 * (1 - 40.0 / 133) / (40.0 / 133), 1e-6);
  // The rate speeds up to 4/s; after more than a window of it the old rate is forgotten.
  std::uint64_t done = 40;
  for (int i = 1; i <= 40; ++i) {
    f.t = 120 + i;
    done = std::min<std::uint64_t>(100, done + 4);
    p.observe(sample({{done, 0, 0, 0}, {std::uint64_t(i / 4), 0, 0, 0}}));
    if (done == 100) break;
  }
  EXPECT_EQ(p.stageEta(0), 0.0) << "a finished stage has nothing left";
  EXPECT_NEAR(p.itemRate(1), 3.0 / 30, 1e-9) << "3 lod items over the 30 s window";
  EXPECT_NEAR(p.eta(), p.stageEta(1), 1e-9) << "once every stage has a rate the slowest one decides";
  EXPECT_NEAR(p.stageEta(1), (33.0 - 3) / p.itemRate(1), 1e-9);
}

TEST(Progress, PlainLinesArePeriodicAndComplete) {
  Fake f;
  Progress p(nullptr, {"ingest", "lod", "export"}, 1024ull << 20, nullptr, opts(f, 0));
  p.setTotal(0, 144);
  p.setTotal(1, 48);
  p.setTotal(2, 0);  // not run: not shown
  for (int i = 0; i <= 25; ++i) {
    f.t = 100 + i;
    p.observe(sample({{std::uint64_t(i), 0, 0, 0}, {0, 0, 0, 0}, {0, 0, 0, 0}}, 512ull << 20, 900ull << 20));
  }
  // t = 100 (first), 110, 120: one line per 10 s period.
  ASSERT_EQ(f.out.size(), 3u);
  for (const auto& [s, redraw] : f.out) EXPECT_FALSE(redraw);
  const std::string l = p.line();
  EXPECT_EQ(l.rfind("progress 13%", 0), 0u) << l;  // 25 of 192
  EXPECT_NE(l.find("ingest 25/144 1/s"), std::string::npos) << l;
  EXPECT_NE(l.find("lod 0/48"), std::string::npos) << l;
  EXPECT_EQ(l.find("export"), std::string::npos) << l;
  EXPECT_NE(l.find("in flight 512/1024 MiB"), std::string::npos) << l;
  EXPECT_NE(l.find("rss 900 MiB |"), std::string::npos) << "no anonymous figure given, none shown: " << l;
  ProgressSample withAnon = sample({{25, 0, 0, 0}, {0, 0, 0, 0}, {0, 0, 0, 0}}, 0, 900ull << 20);
  withAnon.anonRssBytes = 300ull << 20;
  p.observe(withAnon);
  EXPECT_NE(p.line().find("rss 900 MiB (anon 300) |"), std::string::npos) << p.line();
  EXPECT_NE(l.find("00:25 elapsed"), std::string::npos) << l;
  p.finish();
  EXPECT_EQ(f.out.back().first.rfind("done: progress", 0), 0u) << f.out.back().first;
}

TEST(Progress, TtyBarIsRedrawnInPlaceWithinTheWidth) {
  Fake f;
  Progress p(nullptr, {"ingest", "lod", "export"}, 2048ull << 20, nullptr, opts(f, 1));
  p.setTotal(0, 10);
  p.setTotal(1, 3);
  p.setTotal(2, 13);
  for (int i = 0; i <= 10; ++i) {
    f.t = 100 + 0.25 * i;
    p.observe(sample({{std::uint64_t(i), 0, std::uint64_t(i) * 50000, 0}, {0, 0, 0, 0}, {std::uint64_t(i), 0, 0, 0}}));
  }
  // Redraws at most every 0.5 s: t = 100, 100.5, ..., 102.5.
  ASSERT_EQ(f.out.size(), 6u);
  for (const auto& [s, redraw] : f.out) {
    EXPECT_TRUE(redraw);
    EXPECT_EQ(s.front(), '\r');
    EXPECT_EQ(s.find('\n'), std::string::npos);
    EXPECT_EQ(s.substr(s.size() - 3), "\x1b[K");
  }
  const std::string b = p.bar(100);
  EXPECT_LE(b.size(), 100u);
  EXPECT_EQ(b.front(), '[');
  EXPECT_NE(b.find(" 76% "), std::string::npos) << b;  // 20 of 26
  // The rate shown is the running stage's: ingest is done, export has work left (10 in 2.5 s).
  EXPECT_NE(b.find("| export 4/s |"), std::string::npos) << b;
  EXPECT_NE(b.find("mem 0/2048 MiB"), std::string::npos) << b;
  EXPECT_LE(p.bar(50).size(), 50u);
  p.finish();
  EXPECT_EQ(f.out.back().first.back(), '\n') << "the final bar ends its line";
}

TEST(Progress, NeverGoesBackwardsAndShowsTheRunningStagesRate) {
  Fake f;
  Progress p(nullptr, {"ingest", "lod", "export"}, 1024ull << 20, nullptr, opts(f, 1));
  p.setTotal(0, 10);
  p.setTotal(1, 10);
  // ingest done, lod running (triangles counted).
  for (int i = 0; i <= 9; ++i) {
    f.t = 100 + i;
    p.observe(sample({{10, 0, 1000, 0}, {std::uint64_t(i), 0, std::uint64_t(i) * 5000, 0}, {0, 0, 0, 0}}));
  }
  EXPECT_EQ(p.runningStage(), 1u);
  EXPECT_NE(p.bar(120).find("| lod 5.00k tri/s |"), std::string::npos) << p.bar(120);
  EXPECT_NE(p.bar(120).find(" 95% "), std::string::npos) << p.bar(120);  // 19 of 20
  // Export starts: its 30 items become known; the share shown must not drop to 20 of 50.
  p.setTotal(2, 30);
  f.t = 110;
  p.observe(sample({{10, 0, 1000, 0}, {10, 0, 50000, 0}, {1, 0, 0, 0}}));
  EXPECT_NE(p.bar(120).find(" 95% "), std::string::npos) << p.bar(120);
  EXPECT_EQ(p.line().rfind("progress 95%", 0), 0u) << p.line();
  EXPECT_EQ(p.runningStage(), 2u);
  for (int i = 2; i <= 30; ++i) {
    f.t = 110 + i;
    p.observe(sample({{10, 0, 1000, 0}, {10, 0, 50000, 0}, {std::uint64_t(i), 0, 0, 0}}));
  }
  EXPECT_EQ(p.line().rfind("progress 100%", 0), 0u) << p.line();
}

TEST(Progress, Formats) {
  EXPECT_EQ(Progress::formatDuration(-1), "--:--");
  EXPECT_EQ(Progress::formatDuration(0), "00:00");
  EXPECT_EQ(Progress::formatDuration(125.4), "02:05");
  EXPECT_EQ(Progress::formatDuration(3723), "1:02:03");
  EXPECT_EQ(Progress::formatCount(950), "950");
  EXPECT_EQ(Progress::formatCount(2.5), "2.5");
  EXPECT_EQ(Progress::formatCount(12345), "12.3k");
  EXPECT_EQ(Progress::formatCount(4.56e6), "4.56M");
  EXPECT_EQ(Progress::formatCount(999.7), "1.00k");
}
