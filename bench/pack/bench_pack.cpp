// bench_pack [CHARTS] [--gutter N] [--max-page N] [--per-atlas]: packs a chart set (chart_file.h)
// with the CPU path on 1 and 2 threads and the GPU path when present, in one run, and reports
// net utilization (chart texels without gutter / page texels), gross (with gutter), pages and
// time; checks that all runs gave the same placements.
#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>

#include "bench/pack/chart_file.h"

using namespace citylod::pack;

namespace {
bool same(const PackResult& a, const PackResult& b) {
  if (a.placements.size() != b.placements.size() || a.pageSizes != b.pageSizes) return false;
  for (std::size_t i = 0; i < a.placements.size(); ++i) {
    const Placement &p = a.placements[i], &q = b.placements[i];
    if (p.page != q.page || p.x != q.x || p.y != q.y || p.rotation != q.rotation || p.scale != q.scale) return false;
  }
  return true;
}

PackResult timed(const std::vector<Chart>& charts, PackOptions o, double& seconds) {
  const auto t0 = std::chrono::steady_clock::now();
  PackResult r = packCharts(charts, o);
  seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

void print(const char* label, const PackResult& r, double s) {
  std::printf("%-10s net %6.2f%%  gross %6.2f%%  pages %2zu  chart texels %10zu  page texels %10zu  %8.3f s",
              label, 100 * r.stats.netUtilization, 100 * r.stats.grossUtilization, r.pageSizes.size(),
              r.stats.chartTexels, r.stats.pageTexels, s);
  std::printf("  sizes");
  for (const auto& p : r.pageSizes) std::printf(" %dx%d", p[0], p[1]);
  if (r.stats.scaledCharts) std::printf("  (%zu charts scaled down)", r.stats.scaledCharts);
  std::printf("\n");
}
}  // namespace

int main(int argc, char** argv) {
  std::string path = CITYLOD_PACK_DEFAULT_CHARTS;
  PackOptions o;
  bool perAtlas = false, skip2 = false;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--gutter") && i + 1 < argc) o.gutter = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--max-page") && i + 1 < argc) o.maxPageSize = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--per-atlas")) perAtlas = true;
    else if (!std::strcmp(argv[i], "--shared-gutter")) o.sharedGutter = true;
    else if (!std::strcmp(argv[i], "--no-threads2")) skip2 = true;
    else path = argv[i];
  }
  std::vector<bench::ChartAtlas> atlases;
  std::string err;
  if (!bench::readChartFile(path, atlases, err)) {
    std::fprintf(stderr, "bench_pack: %s\n", err.c_str());
    return 1;
  }
  std::vector<Chart> all;
  std::size_t tris = 0;
  for (const auto& a : atlases)
    for (const auto& c : a.charts) {
      all.push_back(c);
      tris += c.triangles.size();
    }
  std::printf("bench_pack: %s: %zu atlases, %zu charts, %zu triangles; gutter %d%s, max page %d, rotations %d\n",
              path.c_str(), atlases.size(), all.size(), tris, o.gutter, o.sharedGutter ? " (shared)" : " (owned)",
              o.maxPageSize, o.rotations);
  int rc = 0;
  double s1 = 0, s2 = 0, sg = 0;
  o.threads = 1;
  const PackResult r1 = timed(all, o, s1);
  o.threads = 2;
  const PackResult r2 = skip2 ? r1 : timed(all, o, s2);
  if (!r1.error.empty() || !r2.error.empty()) {
    std::fprintf(stderr, "bench_pack: %s%s\n", r1.error.c_str(), r2.error.c_str());
    return 1;
  }
  std::printf("all charts together:\n");
  print("cpu x1", r1, s1);
  if (!skip2) print("cpu x2", r2, s2);
  if (!same(r1, r2)) {
    std::printf("MISMATCH: 1 and 2 threads gave different placements\n");
    rc = 1;
  }
  if (cudaAvailable()) {
    o.useCuda = true;
    const PackResult rg = timed(all, o, sg);
    o.useCuda = false;
    if (!rg.error.empty()) {
      std::printf("gpu: %s\n", rg.error.c_str());
      rc = 1;
    } else {
      print("gpu", rg, sg);
      const bool eq = same(r1, rg);
      std::printf("gpu placements %s cpu placements; speed-up vs cpu x2: %.2fx\n", eq ? "EQUAL" : "DIFFER FROM",
                  s2 / sg);
      if (!eq) rc = 1;
    }
  } else {
    std::printf("gpu: not available in this build or machine (skipped)\n");
  }
  if (perAtlas) {
    std::printf("per source atlas (cpu x2):\n");
    double net = 0, area = 0;
    for (std::size_t i = 0; i < atlases.size(); ++i) {
      double s = 0;
      const PackResult r = timed(atlases[i].charts, o, s);
      char label[32];
      std::snprintf(label, sizeof label, "atlas %zu", i);
      print(label, r, s);
      net += double(r.stats.chartTexels);
      area += double(r.stats.pageTexels);
    }
    std::printf("per-atlas overall net %.2f%%\n", 100 * net / area);
  }
  return rc;
}
