// The executor against a synthetic tile source: the byte budget holds, and downstream work
// starts before upstream work finishes.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <map>
#include <mutex>
#include <thread>

#include "engine/scheduler.h"

using namespace citylod;

namespace {
struct Probe {
  std::atomic<std::size_t> inFlight{0};
  std::atomic<std::size_t> peak{0};
  void enter(std::size_t b) {
    const std::size_t now = inFlight += b;
    std::size_t p = peak.load();
    while (now > p && !peak.compare_exchange_weak(p, now)) {
    }
  }
  void leave(std::size_t b) { inFlight -= b; }
};
}  // namespace

TEST(Executor, InFlightBytesNeverExceedBudget) {
  // 64 source tiles of 10..40 MB each (1.6 GB in all) through a 100 MB budget, then a
  // "parent" per 4 tiles and an "export" per node.
  constexpr std::size_t kMB = 1 << 20, kBudget = 100 * kMB;
  Probe probe;
  std::vector<std::size_t> sizes;
  std::atomic<int> sourcesDone{0};
  std::atomic<int> firstParentAtSourcesDone{-1};
  std::mutex mu;
  std::map<std::uint32_t, int> pending;
  auto work = [&](const Job& j) {
    probe.enter(j.bytes);
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    probe.leave(j.bytes);
  };
  std::vector<StageSpec> stages{
      {"source", 0, [&](const Job& j) { work(j); ++sourcesDone; }},
      {"parent", 0, [&](const Job& j) {
         int expected = -1;
         firstParentAtSourcesDone.compare_exchange_strong(expected, sourcesDone.load());
         work(j);
       }},
      {"export", 0, work}};
  StreamingExecutor ex(stages, kBudget, 2);
  std::size_t completed = 0;
  ex.onComplete([&](const Job& j) {
    ++completed;
    std::vector<Job> next;
    if (j.stage < 2) next.push_back({2, j.key, 5 * kMB});
    if (j.stage == 0 && --pending[j.key.x / 4] == 0) next.push_back({1, TileKey{1, j.key.x / 4, 0}, 30 * kMB});
    return next;
  });
  std::vector<Job> initial;
  for (std::uint32_t i = 0; i < 64; ++i) {
    initial.push_back({0, TileKey{2, i, 0}, (10 + (i * 7) % 31) * kMB});
    ++pending[i / 4];
  }
  const ExecutorStats st = ex.run(initial);
  EXPECT_EQ(completed, 64u + 16u + 80u) << "every job and its follow-ups ran";
  EXPECT_LE(probe.peak.load(), kBudget) << "measured in-flight bytes stayed within the budget";
  EXPECT_LE(st.peakInFlightBytes, kBudget);
  EXPECT_GT(st.peakInFlightBytes, 40 * kMB) << "the budget was used for parallel work";
  ASSERT_GE(firstParentAtSourcesDone.load(), 0);
  EXPECT_LT(firstParentAtSourcesDone.load(), 64) << "a parent started before all sources were read";
}

TEST(Executor, JobLargerThanBudgetRunsAlone) {
  Probe probe;
  std::atomic<int> concurrentWithBig{0};
  std::atomic<bool> bigRunning{false};
  std::vector<StageSpec> stages{{"s", 0, [&](const Job& j) {
                                   if (j.bytes > 1000) {
                                     bigRunning = true;
                                     std::this_thread::sleep_for(std::chrono::milliseconds(20));
                                     bigRunning = false;
                                   } else {
                                     if (bigRunning) ++concurrentWithBig;
                                     std::this_thread::sleep_for(std::chrono::milliseconds(2));
                                   }
                                 }}};
  StreamingExecutor ex(stages, 1000, 2);
  std::vector<Job> jobs;
  for (std::uint32_t i = 0; i < 10; ++i) jobs.push_back({0, TileKey{4, i, 0}, i == 3 ? 5000u : 100u});
  ex.run(jobs);
  EXPECT_EQ(concurrentWithBig.load(), 0);
}

TEST(Executor, ExceptionStopsTheRunAndRethrows) {
  std::atomic<int> ran{0};
  std::vector<StageSpec> stages{{"s", 1, [&](const Job& j) {
                                   ++ran;
                                   if (j.key.x == 2) throw std::runtime_error("disk full");
                                 }}};
  StreamingExecutor ex(stages, 1 << 30, 1);
  std::vector<Job> jobs;
  for (std::uint32_t i = 0; i < 50; ++i) jobs.push_back({0, TileKey{6, i, 0}, 1});
  EXPECT_THROW(ex.run(jobs), std::runtime_error);
  EXPECT_LT(ran.load(), 50) << "no new work starts after the failure";
}
