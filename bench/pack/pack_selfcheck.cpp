// pack_selfcheck [CHARTS [MORE...]]: for the GPU machine (no GoogleTest there). Packs the benchmark
// chart set (CHARTS, default data/tile012_L19: all its charts together, owned and shared gutter, and
// each of its atlases as a set of the queue), further chart sets (MORE, default the default build's
// grown-chart sets data/p5grow_*: each owned and shared gutter, and as a set of the queue) and
// synthetic sets with the CPU path and the CUDA path and compares placements bit for bit.
// Exit 0: all equal; 1: a difference or an error; 3: no usable GPU in this build or machine.
#include <chrono>
#include <cstdio>
#include <random>
#include <string>

#include "bench/pack/chart_file.h"

using namespace citylod::pack;

namespace {
int compare(const char* name, const std::vector<Chart>& charts, PackOptions o) {
  o.useCuda = false;
  o.threads = 2;
  auto t0 = std::chrono::steady_clock::now();
  const PackResult c = packCharts(charts, o);
  auto t1 = std::chrono::steady_clock::now();
  o.useCuda = true;
  const PackResult g = packCharts(charts, o);
  auto t2 = std::chrono::steady_clock::now();
  if (!c.error.empty() || !g.error.empty()) {
    std::printf("%-28s ERROR cpu '%s' gpu '%s'\n", name, c.error.c_str(), g.error.c_str());
    return 1;
  }
  std::size_t diff = 0;
  for (std::size_t i = 0; i < charts.size(); ++i) {
    const Placement &p = c.placements[i], &q = g.placements[i];
    if (p.page != q.page || p.x != q.x || p.y != q.y || p.rotation != q.rotation || p.scale != q.scale) {
      if (diff == 0)
        std::printf("  first difference: chart %zu cpu (%u %d %d r%u) gpu (%u %d %d r%u)\n", i, p.page, p.x, p.y,
                    p.rotation, q.page, q.x, q.y, q.rotation);
      ++diff;
    }
  }
  const bool ok = diff == 0 && c.pageSizes == g.pageSizes;
  std::printf("%-28s %6zu charts  %s  net %.2f%%  cpu %.3f s  gpu %.3f s  (%zu differ)\n", name, charts.size(),
              ok ? "EQUAL" : "DIFFER", 100 * c.stats.netUtilization, std::chrono::duration<double>(t1 - t0).count(),
              std::chrono::duration<double>(t2 - t1).count(), diff);
  return ok ? 0 : 1;
}

std::vector<Chart> randomCharts(unsigned seed, int n) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0, 1);
  std::vector<Chart> cs;
  for (int i = 0; i < n; ++i) {
    Chart c;
    const float w = 2 + 60 * u(rng), h = 2 + 60 * u(rng), ox = 1000 * u(rng), oy = 1000 * u(rng);
    if (i % 2) {
      c.triangles.push_back({ox, oy, ox + w, oy, ox + w, oy + h});
      c.triangles.push_back({ox, oy, ox + w, oy + h, ox, oy + h});
    } else {
      c.triangles.push_back({ox, oy, ox + w, oy + h * u(rng), ox + w * u(rng), oy + h});
    }
    cs.push_back(c);
  }
  return cs;
}
}  // namespace

int main(int argc, char** argv) {
  if (!cudaAvailable()) {
    std::printf("pack_selfcheck: no CUDA path in this build or no GPU on this machine\n");
    return 3;
  }
  int rc = 0;
  PackOptions o;
  o.maxPageSize = 512;
  rc |= compare("random, gutter 2, 512 pages", randomCharts(1, 600), o);
  {
    PackOptions t = o;
    t.widthTrials = 3;
    rc |= compare("random, 3 width trials", randomCharts(4, 400), t);
  }
  o.gutter = 0;
  o.rotations = 1;
  rc |= compare("random, gutter 0, no rotation", randomCharts(2, 600), o);
  std::vector<bench::ChartAtlas> atlases;
  std::string err;
  const std::string path = argc > 1 ? argv[1] : CITYLOD_PACK_DEFAULT_CHARTS;
  if (!bench::readChartFile(path, atlases, err)) {
    std::printf("pack_selfcheck: %s\n", err.c_str());
    return 1;
  }
  std::vector<Chart> all;
  for (const auto& a : atlases) all.insert(all.end(), a.charts.begin(), a.charts.end());
  rc |= compare("production, gutter 2", all, PackOptions{});
  PackOptions sh;
  sh.sharedGutter = true;
  rc |= compare("production, shared gutter 2", all, sh);
  // The further sets (default: the grown charts of the default build's nodes, one atlas each).
  std::vector<std::string> more;
  for (int i = 2; i < argc; ++i) more.push_back(argv[i]);
  if (argc <= 2)
    more = {CITYLOD_PACK_DATA_DIR "/p5grow_L1_largest.charts", CITYLOD_PACK_DATA_DIR "/p5grow_L0_root.charts"};
  std::vector<std::vector<Chart>> moreSets;
  for (const std::string& f : more) {
    std::vector<Chart> cs;
    if (!bench::readAllCharts(f, cs, err)) {
      std::printf("pack_selfcheck: %s\n", err.c_str());
      return 1;
    }
    std::string name = f.substr(f.find_last_of('/') + 1);
    name = name.substr(0, name.find('.'));
    rc |= compare((name + ", gutter 2").c_str(), cs, PackOptions{});
    rc |= compare((name + ", shared 2").c_str(), cs, sh);
    moreSets.push_back(std::move(cs));
  }
  // The queue: every atlas's charts as its own set, the further sets, all in one packChartSets
  // call (one GPU launch, sets on concurrent block groups), against each set packed alone on the CPU.
  std::vector<std::vector<Chart>> sets;
  for (const auto& a : atlases) sets.push_back(a.charts);
  for (auto& m : moreSets) sets.push_back(std::move(m));
  sets.push_back(randomCharts(3, 300));
  sets.push_back({});
  PackOptions q;
  q.threads = 1;
  std::size_t diff = 0;
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<PackResult> cpu;
  for (const auto& set : sets) cpu.push_back(packCharts(set, q));
  const auto t1 = std::chrono::steady_clock::now();
  q.useCuda = true;
  const std::vector<PackResult> gpu = packChartSets(sets, q);
  const auto t2 = std::chrono::steady_clock::now();
  for (std::size_t i = 0; i < sets.size(); ++i) {
    bool eq = gpu[i].error.empty() && cpu[i].pageSizes == gpu[i].pageSizes &&
              cpu[i].placements.size() == gpu[i].placements.size();
    for (std::size_t c = 0; eq && c < sets[i].size(); ++c) {
      const Placement &p = cpu[i].placements[c], &g = gpu[i].placements[c];
      eq = p.page == g.page && p.x == g.x && p.y == g.y && p.rotation == g.rotation && p.scale == g.scale;
    }
    if (!eq) {
      if (!diff) std::printf("  first differing set: %zu (%s)\n", i, gpu[i].error.c_str());
      ++diff;
    }
  }
  std::printf("%-28s %6zu sets    %s  cpu x1 %.3f s  gpu %.3f s  (%zu sets differ)\n", "queue: atlases, sets, random",
              sets.size(), diff ? "DIFFER" : "EQUAL", std::chrono::duration<double>(t1 - t0).count(),
              std::chrono::duration<double>(t2 - t1).count(), diff);
  rc |= diff ? 1 : 0;
  std::printf("pack_selfcheck: %s\n", rc ? "FAILED" : "all CPU and GPU placements equal");
  return rc;
}
