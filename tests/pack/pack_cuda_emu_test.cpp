// The CUDA placement loop (stages/pack/pack_cuda.cu) compiled as C++ against a host emulation
// of CUDA (cuda_emu/cuda_runtime.h: blocks and lanes as std::threads), against the CPU path:
// checks the GPU algorithm (item order, key-row erosion, exact tests, atomicMin winner, commit
// and longest-free-run reduction, group barriers, page slots running out and the relaunch,
// several sets on concurrent block groups) where no GPU exists, e.g. in CI. The real GPU runs
// pack_selfcheck and test_pack's CudaMatchesCpuBitForBit.
#include <gtest/gtest.h>

#include <cstdlib>
#include <random>

#include "bench/pack/chart_file.h"
#include "stages/pack/pack.h"

using namespace citylod::pack;

namespace {

std::vector<Chart> charts(unsigned seed, int n, float maxSide) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0, 1);
  std::vector<Chart> cs;
  for (int i = 0; i < n; ++i) {
    Chart c;
    const float w = 1 + maxSide * u(rng), h = 1 + maxSide * u(rng), ox = 500 * u(rng), oy = 500 * u(rng);
    if (i % 2) {
      c.triangles.push_back({ox, oy, ox + w, oy, ox + w, oy + h});
      c.triangles.push_back({ox, oy, ox + w, oy + h, ox, oy + h});
    } else {
      c.triangles.push_back({ox, oy, ox + w, oy + h * u(rng), ox + w * u(rng), oy + h});
    }
    if (i % 11 == 5) c.triangles.clear();
    cs.push_back(c);
  }
  return cs;
}

void expectSame(const PackResult& a, const PackResult& b) {
  ASSERT_EQ(a.error, "");
  ASSERT_EQ(b.error, "");
  EXPECT_TRUE(b.stats.usedCuda);
  ASSERT_EQ(a.pageSizes, b.pageSizes);
  ASSERT_EQ(a.placements.size(), b.placements.size());
  for (std::size_t i = 0; i < a.placements.size(); ++i) {
    const Placement &p = a.placements[i], &q = b.placements[i];
    EXPECT_TRUE(p.page == q.page && p.x == q.x && p.y == q.y && p.rotation == q.rotation && p.scale == q.scale)
        << "chart " << i << ": cpu " << p.page << " " << p.x << " " << p.y << " r" << int(p.rotation) << ", gpu "
        << q.page << " " << q.x << " " << q.y << " r" << int(q.rotation);
  }
}

// CITYLOD_PACK_CUDA_FLAGS set for one scope (the variant under test), restored after.
class FlagsEnv {
 public:
  explicit FlagsEnv(int flags) {
    const char* old = std::getenv("CITYLOD_PACK_CUDA_FLAGS");
    had_ = old != nullptr;
    if (old) old_ = old;
    setenv("CITYLOD_PACK_CUDA_FLAGS", std::to_string(flags).c_str(), 1);
  }
  ~FlagsEnv() {
    if (had_) setenv("CITYLOD_PACK_CUDA_FLAGS", old_.c_str(), 1);
    else unsetenv("CITYLOD_PACK_CUDA_FLAGS");
  }
  FlagsEnv(const FlagsEnv&) = delete;
  FlagsEnv& operator=(const FlagsEnv&) = delete;

 private:
  bool had_ = false;
  std::string old_;
};

PackResult onGpu(const std::vector<Chart>& cs, PackOptions o, int sms, int threads) {
  setenv("EMU_SMS", std::to_string(sms).c_str(), 1);
  setenv("EMU_THREADS", std::to_string(threads).c_str(), 1);
  o.useCuda = true;
  return packCharts(cs, o);
}

}  // namespace

TEST(PackCudaEmu, OneWarpManyPagesAndPageSlotsRunningOut) {
  setenv("CITYLOD_PACK_CUDA_PAGES", "1", 1);  // read once: every set starts with 1 page slot
  const auto cs = charts(2, 30, 18);
  PackOptions o;
  o.maxPageSize = 40;
  const PackResult cpu = packCharts(cs, o);
  EXPECT_GE(cpu.pageSizes.size(), 3u) << "the case must need page slots beyond the first";
  expectSame(cpu, onGpu(cs, o, 1, 32));
}

TEST(PackCudaEmu, GroupOfTwoBlocksSharedGutterNoRotation) {
  const auto cs = charts(4, 24, 12);
  PackOptions o;
  o.maxPageSize = 48;
  o.sharedGutter = true;
  o.rotations = 1;
  expectSame(packCharts(cs, o), onGpu(cs, o, 2, 32));
}

TEST(PackCudaEmu, WideChartsAndSeveralWarpsPerBlock) {
  // Charts wider than 64 texels: multi-word masks and key runs clipped to 64 columns.
  auto cs = charts(5, 8, 90);
  const auto small = charts(6, 8, 8);
  cs.insert(cs.end(), small.begin(), small.end());
  PackOptions o;
  o.maxPageSize = 300;
  o.gutter = 3;
  expectSame(packCharts(cs, o), onGpu(cs, o, 1, 64));
}

TEST(PackCudaEmu, QueueOfSetsOnConcurrentGroupsEqualsEachSetAlone) {
  std::vector<std::vector<Chart>> sets;
  for (unsigned s = 0; s < 4; ++s) sets.push_back(charts(20 + s, 5 + 3 * int(s), 10));
  sets.push_back({});
  PackOptions o;
  o.maxPageSize = 64;
  o.widthTrials = 2;
  setenv("EMU_SMS", "3", 1);
  setenv("EMU_THREADS", "32", 1);
  o.useCuda = true;
  const std::vector<PackResult> q = packChartSets(sets, o);
  o.useCuda = false;
  ASSERT_EQ(q.size(), sets.size());
  for (std::size_t i = 0; i < sets.size(); ++i) expectSame(packCharts(sets[i], o), q[i]);
}

TEST(PackCudaEmu, PageRowsWiderThan2048Texels) {
  // Rows of more than 32 words: the search walks a row in chunks of 32 words (one per lane).
  std::vector<Chart> cs;
  auto rect = [&](float x, float y, float w, float h) {
    Chart c;
    c.triangles.push_back({x, y, x + w, y, x + w, y + h});
    c.triangles.push_back({x, y, x + w, y + h, x, y + h});
    cs.push_back(c);
  };
  rect(3, 5, 1900, 1900);  // the page gets ~2130 columns; the small charts go right of it
  for (int i = 0; i < 9; ++i) rect(float(i), 0, 18 + float(i % 3), 20);
  PackOptions o;
  o.maxPageSize = 2600;
  const PackResult cpu = packCharts(cs, o);
  bool far = false;
  for (const Placement& p : cpu.placements) far = far || p.x >= 2048;
  EXPECT_TRUE(far) << "the case must place a chart beyond column 2048";
  expectSame(cpu, onGpu(cs, o, 1, 64));
}

TEST(PackCudaEmu, PagesWiderThan4096TexelsEqualCpu) {
  // Rows of more than 64 words: the CPU search's row word masks take more than one word per map
  // row (its general path); small polygons (solid squares and probes) go right of column 4096.
  std::vector<Chart> cs;
  Chart big;
  big.triangles.push_back({0, 0, 4200, 0, 4200, 4200});
  big.triangles.push_back({0, 0, 4200, 4200, 0, 4200});
  cs.push_back(big);
  for (int i = 0; i < 6; ++i) {
    Chart c;  // two triangles, not box-like: tested by their shape (solid square and probes)
    const float s = 12 + float(i % 4) * 3;
    c.triangles.push_back({0, 0, s, 0, 0, s});
    c.triangles.push_back({0, s, s / 2, s, 0, 2 * s});
    cs.push_back(c);
  }
  PackOptions o;
  o.maxPageSize = 4400;
  const PackResult cpu = packCharts(cs, o);
  ASSERT_TRUE(cpu.error.empty()) << cpu.error;
  ASSERT_GT(cpu.pageSizes.at(0)[0], 4096);
  bool far = false;
  for (const Placement& p : cpu.placements) far = far || p.x >= 4100;
  EXPECT_TRUE(far) << "the case must place a chart beyond column 4096";
  expectSame(cpu, onGpu(cs, o, 1, 64));
}

TEST(PackCudaEmu, SeveralChartsAPhaseEqualCpu) {
  // Flags 262144 / 524288 (two / three charts a phase: charts k + 1, k + 2 searched on the state
  // before chart k's commit, kept when their boxes miss the earlier ones', else searched again from
  // their old keys, or from the next page when they found none): one page with many charts (three a
  // phase: further charts kept and searched again), and small pages (two a phase: the further
  // charts' page progress); each compared with the CPU path.
  {
    // Production charts (a tile's simplified level, every 60th chart): most further charts stand.
    const FlagsEnv f(524288 | 1024 | 8192);
    std::vector<Chart> all, cs;
    std::string err;
    ASSERT_TRUE(citylod::pack::bench::readAllCharts(CITYLOD_SOURCE_DIR "/bench/pack/data/tile013_parent_r025.charts", all, err)) << err;
    for (std::size_t i = 0; i < all.size(); i += 60) cs.push_back(all[i]);
    PackOptions o;
    o.maxPageSize = 192;
    const PackResult cpu = packCharts(cs, o);
    EXPECT_EQ(cpu.pageSizes.size(), 1u);
    expectSame(cpu, onGpu(cs, o, 1, 32));
  }
  {
    const FlagsEnv f(262144 | 1024 | 8192);
    const auto cs = charts(32, 30, 16);
    PackOptions o;
    o.maxPageSize = 44;
    o.sharedGutter = true;
    const PackResult cpu = packCharts(cs, o);
    EXPECT_GE(cpu.pageSizes.size(), 3u);
    expectSame(cpu, onGpu(cs, o, 1, 32));
  }
}

TEST(PackCudaEmu, PipelinedItemHeadsEqualCpu) {
  // Flag 2097152 runs the kernel instance whose warps issue the next item's head loads (best keys,
  // row runs, row word masks) during the current item; 4194304 turns the warps' places every wave.
  // With two charts a phase, on several pages and on two warps of one block (so each warp has many
  // items and the prefetched head is used after the best keys have moved), against the CPU path.
  const FlagsEnv f(2097152 | 4194304 | 262144 | 1024 | 8192);
  const auto cs = charts(7, 40, 18);
  PackOptions o;
  o.maxPageSize = 56;
  const PackResult cpu = packCharts(cs, o);
  EXPECT_GE(cpu.pageSizes.size(), 2u);
  expectSame(cpu, onGpu(cs, o, 1, 64));
}

TEST(PackCudaEmu, GrownChartsOfTheDefaultBuildEqualCpu) {
  // The chart sets the default build packs (lod.charts: grow; bench/pack/data/p5grow_*, from
  // pack_dump_charts --built): every 580th chart of the largest node's with the default flags on
  // one page, every 400th of the root's (its charts are the smallest, median 3 triangles) with a
  // shared gutter on small pages; each compared with the CPU path. Kept small: the emulation costs
  // ~0.3 s a chart (~10 s for this test on the 2-core development box). The whole sets:
  // pack_selfcheck on a GPU.
  std::string err;
  {
    std::vector<Chart> all, cs;
    ASSERT_TRUE(citylod::pack::bench::readAllCharts(CITYLOD_SOURCE_DIR "/bench/pack/data/p5grow_L1_largest.charts", all, err)) << err;
    ASSERT_EQ(all.size(), 8118u);
    for (std::size_t i = 0; i < all.size(); i += 580) cs.push_back(all[i]);
    const PackOptions o;
    const PackResult cpu = packCharts(cs, o);
    EXPECT_EQ(cpu.pageSizes.size(), 1u);
    expectSame(cpu, onGpu(cs, o, 1, 32));
  }
  {
    std::vector<Chart> all, cs;
    ASSERT_TRUE(citylod::pack::bench::readAllCharts(CITYLOD_SOURCE_DIR "/bench/pack/data/p5grow_L0_root.charts", all, err)) << err;
    ASSERT_EQ(all.size(), 5121u);
    for (std::size_t i = 0; i < all.size(); i += 400) cs.push_back(all[i]);
    PackOptions o;
    o.sharedGutter = true;
    o.maxPageSize = 32;
    const PackResult cpu = packCharts(cs, o);
    EXPECT_GE(cpu.pageSizes.size(), 2u);
    expectSame(cpu, onGpu(cs, o, 1, 32));
  }
}
