// bench_pack [CHARTS | --sets F...] [--gutter N] [--shared-gutter] [--max-page N] [--per-atlas] [--no-threads2]
// [--no-all] [--trials N] [--gpu-only] [--variants F:B,F:B,... [--repeat R]]: packs a chart set (chart_file.h) with the CPU path on 1
// and 2 threads and the GPU path when present (--gpu-only: the GPU alone, for tuning runs), in one run, and reports net utilization (chart texels without gutter / page
// texels), gross (with gutter), pages, time and an FNV hash of the placements and page sizes (equal
// hashes from two builds = equal placements); checks that all runs gave the same placements.
// --per-atlas: also each source atlas alone (a markdown table) and all atlases as one queue
// (packChartSets) on CPU x1, CPU x2 and GPU.
// --sets F1 F2 ... (after the other options): each file is one atlas's chart set (e.g. the nodes of a
// build, pack_dump_charts --built); per set, all charts together with the options: charts,
// triangles, net utilization, its bound, gross, pages, CPU x1 / CPU x2 / GPU times (best of
// --repeat, default 3), the GPU's speed-up over CPU x2 and whether the placements are equal (a
// markdown table), then the overall figures.
// --variants: GPU tuning variants in one process (CITYLOD_PACK_CUDA_FLAGS=F, CITYLOD_PACK_CUDA_BLOCKS=B,
// B 0 = default grid; F d = the build's default flags), each run R times (default 3) on all charts together and compared bit for bit
// with one CPU x2 run of the same set; prints the CPU x2 time, per variant the times and the ratio.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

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

// FNV-1a of the placements and page sizes: equal hashes across builds = equal placements.
std::uint64_t placementHash(const PackResult& r) {
  std::uint64_t h = 1469598103934665603ull;
  auto mix = [&](std::uint64_t v) {
    for (int i = 0; i < 8; ++i) h = (h ^ ((v >> (8 * i)) & 0xFF)) * 1099511628211ull;
  };
  for (const Placement& p : r.placements) {
    std::uint32_t sb = 0;
    std::memcpy(&sb, &p.scale, 4);
    mix(p.page), mix(std::uint32_t(p.x)), mix(std::uint32_t(p.y)), mix(p.rotation), mix(sb);
  }
  for (const auto& ps : r.pageSizes) mix(std::uint32_t(ps[0])), mix(std::uint32_t(ps[1]));
  return h;
}

void print(const char* label, const PackResult& r, double s) {
  std::printf("%-10s net %6.2f%%  gross %6.2f%%  pages %2zu  chart texels %10zu  page texels %10zu  %8.3f s",
              label, 100 * r.stats.netUtilization, 100 * r.stats.grossUtilization, r.pageSizes.size(),
              r.stats.chartTexels, r.stats.pageTexels, s);
  std::printf("  bound %6.2f%%  sizes", 100 * r.stats.netBound);
  for (const auto& p : r.pageSizes) std::printf(" %dx%d", p[0], p[1]);
  if (r.stats.scaledCharts) std::printf("  (%zu charts scaled down)", r.stats.scaledCharts);
  std::printf("  placements %016llx\n", (unsigned long long)placementHash(r));
}
// --sets: one row per chart-set file (one atlas each), CPU x1, CPU x2 and GPU best of `repeat`.
int benchSets(const std::vector<std::string>& files, PackOptions o, int repeat) {
  const bool gpu = cudaAvailable();
  std::printf("bench_pack --sets: %zu sets; gutter %d%s, max page %d, rotations %d, width trials %d; best of %d%s\n\n",
              files.size(), o.gutter, o.sharedGutter ? " (shared)" : " (owned)", o.maxPageSize, o.rotations,
              o.widthTrials, repeat, gpu ? "" : "; no GPU in this build or machine");
  std::printf("| set | charts | triangles | net | bound | gross | pages | CPU x1 | CPU x2 | GPU | x2 / GPU | placements |\n"
              "|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  if (gpu) {
    PackOptions w = o;
    w.useCuda = true;
    double s = 0;
    timed({Chart{}}, w, s);  // context creation, not timed below
  }
  int rc = 0;
  double chart = 0, page = 0, own = 0, gross = 0, t1 = 0, t2 = 0, tg = 0;
  for (const std::string& f : files) {
    std::vector<Chart> all;
    std::string err;
    if (!bench::readAllCharts(f, all, err)) {
      std::fprintf(stderr, "bench_pack: %s\n", err.c_str());
      return 1;
    }
    std::size_t tris = 0;
    for (const auto& c : all) tris += c.triangles.size();
    auto best = [&](bool cuda, unsigned threads, PackResult& out) {
      PackOptions p = o;
      p.useCuda = cuda;
      p.threads = threads;
      double m = 1e300;
      for (int r = 0; r < repeat; ++r) {
        double s = 0;
        PackResult res = timed(all, p, s);
        m = std::min(m, s);
        if (r == 0) out = std::move(res);
      }
      return m;
    };
    PackResult r1, r2, rg;
    const double s1 = best(false, 1, r1), s2 = best(false, 2, r2);
    double sg = 0;
    if (gpu) {
      PackOptions w = o;  // one chart first: the GPU sat idle through the CPU runs
      w.useCuda = true;
      timed({all.empty() ? Chart{} : all[0]}, w, sg);
      sg = best(true, 2, rg);
    }
    if (!r1.error.empty() || !r2.error.empty() || (gpu && !rg.error.empty())) {
      std::fprintf(stderr, "bench_pack: %s: %s%s%s\n", f.c_str(), r1.error.c_str(), r2.error.c_str(), rg.error.c_str());
      return 1;
    }
    const bool eq = same(r1, r2) && (!gpu || same(r1, rg));
    if (!eq) rc = 1;
    std::string name = f.substr(f.find_last_of('/') + 1), pages;
    if (name.size() > 7 && name.compare(name.size() - 7, 7, ".charts") == 0) name.resize(name.size() - 7);
    for (const auto& p : r1.pageSizes) pages += (pages.empty() ? "" : " ") + std::to_string(p[0]) + "x" + std::to_string(p[1]);
    char g[32] = "-", x[32] = "-";
    if (gpu) {
      std::snprintf(g, sizeof g, "%.3f s", sg);
      std::snprintf(x, sizeof x, "%.2fx", s2 / sg);
    }
    std::printf("| %s | %zu | %zu | %.2f%% | %.2f%% | %.2f%% | %s | %.3f s | %.3f s | %s | %s | %s %016llx |\n", name.c_str(),
                all.size(), tris, 100 * r1.stats.netUtilization, 100 * r1.stats.netBound,
                100 * r1.stats.grossUtilization, pages.c_str(), s1, s2, g, x,
                eq ? (gpu ? "EQUAL" : "x1 = x2") : "DIFFER", (unsigned long long)placementHash(r1));
    std::fflush(stdout);
    chart += double(r1.stats.chartTexels);
    gross += double(r1.stats.grossTexels);
    page += double(r1.stats.pageTexels);
    if (r1.stats.netBound > 0) own += double(r1.stats.chartTexels) / r1.stats.netBound;
    t1 += s1, t2 += s2, tg += sg;
  }
  std::printf("\nall sets: net %.2f%% (bound %.2f%%), gross %.2f%%; sum of times CPU x1 %.3f s, CPU x2 %.3f s", 100 * chart / page,
              100 * chart / own, 100 * gross / page, t1, t2);
  if (gpu) std::printf(", GPU %.3f s (%.2fx)", tg, t2 / tg);
  std::printf("; placements %s\n", rc ? "DIFFER somewhere" : gpu ? "EQUAL on every set" : "x1 = x2 on every set");
  return rc;
}
}  // namespace

int main(int argc, char** argv) {
  std::string path = CITYLOD_PACK_DEFAULT_CHARTS;
  PackOptions o;
  bool perAtlas = false, skip2 = false, skipAll = false, gpuOnly = false;
  std::string variants;
  std::vector<std::string> setFiles;
  int repeat = 3;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--gutter") && i + 1 < argc) o.gutter = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--max-page") && i + 1 < argc) o.maxPageSize = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--per-atlas")) perAtlas = true;
    else if (!std::strcmp(argv[i], "--shared-gutter")) o.sharedGutter = true;
    else if (!std::strcmp(argv[i], "--no-threads2")) skip2 = true;
    else if (!std::strcmp(argv[i], "--no-all")) skipAll = true;
    else if (!std::strcmp(argv[i], "--gpu-only")) gpuOnly = true;
    else if (!std::strcmp(argv[i], "--trials") && i + 1 < argc) o.widthTrials = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--variants") && i + 1 < argc) variants = argv[++i];
    else if (!std::strcmp(argv[i], "--repeat") && i + 1 < argc) repeat = std::max(1, std::atoi(argv[++i]));
    else if (!std::strcmp(argv[i], "--sets")) {
      while (i + 1 < argc) setFiles.push_back(argv[++i]);
    } else path = argv[i];
  }
  if (!setFiles.empty()) return benchSets(setFiles, o, repeat);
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
  std::printf("bench_pack: %s: %zu atlases, %zu charts, %zu triangles; gutter %d%s, max page %d, rotations %d, width trials %d\n",
              path.c_str(), atlases.size(), all.size(), tris, o.gutter, o.sharedGutter ? " (shared)" : " (owned)",
              o.maxPageSize, o.rotations, o.widthTrials);
  int rc = 0;
  if (cudaAvailable()) {
    // Warm-up: the first call creates the CUDA context (not part of the packing time).
    PackOptions w = o;
    w.useCuda = true;
    double s = 0;
    timed({all.empty() ? Chart{} : all[0]}, w, s);
    std::printf("gpu warm-up (context creation) %.3f s\n", s);
  }
  if (!variants.empty() && cudaAvailable()) {
    // Tuning variants, each checked against one CPU x2 run (flags and grid never change placements).
    double s2 = 0;
    o.threads = 2;
    const PackResult r2 = timed(all, o, s2);
    print("cpu x2", r2, s2);
    o.useCuda = true;
    o.threads = 0;
    int bad = 0;
    for (std::size_t p = 0; p < variants.size();) {
      std::size_t e = variants.find(',', p);
      if (e == std::string::npos) e = variants.size();
      const std::string v = variants.substr(p, e - p);
      p = e + 1;
      const std::size_t c = v.find(':');
      const std::string fl = v.substr(0, c), bl = c == std::string::npos ? "0" : v.substr(c + 1);
      if (fl == "d") unsetenv("CITYLOD_PACK_CUDA_FLAGS");  // the build's default flags
      else setenv("CITYLOD_PACK_CUDA_FLAGS", fl.c_str(), 1);
      setenv("CITYLOD_PACK_CUDA_BLOCKS", bl.c_str(), 1);
      std::vector<double> ts;
      bool eq = true;
      std::string verr;
      for (int r = 0; r < repeat; ++r) {
        double sg = 0;
        const PackResult rg = timed(all, o, sg);
        if (!rg.error.empty()) verr = rg.error;
        eq = eq && rg.error.empty() && same(r2, rg);
        ts.push_back(sg);
      }
      std::sort(ts.begin(), ts.end());
      std::printf("variant flags %-6s blocks %-4s min %.3f s  median %.3f s  max %.3f s  x2/min %.2fx  placements %s%s\n",
                  fl.c_str(), bl.c_str(), ts.front(), ts[ts.size() / 2], ts.back(), s2 / ts.front(),
                  eq ? "EQUAL cpu" : "DIFFER", verr.empty() ? "" : (" error: " + verr).c_str());
      std::fflush(stdout);
      if (!eq) bad = 1;
    }
    unsetenv("CITYLOD_PACK_CUDA_FLAGS");
    unsetenv("CITYLOD_PACK_CUDA_BLOCKS");
    return bad;
  }
  if (gpuOnly && cudaAvailable()) {
    // GPU time alone (tuning runs, e.g. with CITYLOD_PACK_CUDA_BLOCKS); equality is checked above
    // by a full run.
    double sg = 0;
    o.useCuda = true;
    const PackResult rg = timed(all, o, sg);
    if (!rg.error.empty()) {
      std::printf("gpu: %s\n", rg.error.c_str());
      return 1;
    }
    print("gpu", rg, sg);
    return 0;
  }
  if (!skipAll) {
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
      // The GPU sat idle through the CPU runs: one chart first, so the timed runs start warm (as
      // in a pipeline that packs node after node). "gpu": the host prepares the charts on 2
      // threads (as the CPU x2 run); "gpu hostall": on all the host's threads (the default).
      double sw = 0, sg2 = 0;
      timed({all.empty() ? Chart{} : all[0]}, o, sw);
      o.threads = 2;
      const PackResult rg = timed(all, o, sg);
      o.threads = 0;
      const PackResult rg2 = timed(all, o, sg2);
      o.useCuda = false;
      if (!rg.error.empty() || !rg2.error.empty()) {
        std::printf("gpu: %s%s\n", rg.error.c_str(), rg2.error.c_str());
        rc = 1;
      } else {
        print("gpu", rg, sg);
        print("gpu hostall", rg2, sg2);
        const bool eq = same(r1, rg) && same(r1, rg2);
        std::printf("gpu placements %s cpu placements; speed-up vs cpu x2: %.2fx (host on all threads: %.2fx)\n",
                    eq ? "EQUAL" : "DIFFER FROM", s2 / sg, s2 / sg2);
        if (!eq) rc = 1;
      }
    } else {
      std::printf("gpu: not available in this build or machine (skipped)\n");
    }
  }
  if (perAtlas) {
    // Each source atlas alone (CPU 1 thread and GPU), then all atlases as one queue
    // (packChartSets: the CPU runs sets in parallel on its threads, the GPU in one launch).
    std::vector<std::vector<Chart>> sets;
    for (const auto& a : atlases) sets.push_back(a.charts);
    const bool gpu = cudaAvailable();
    std::printf("per source atlas (each alone):\n\n| atlas | charts | net | bound | gross | page | CPU x1 | GPU |\n|---|---|---|---|---|---|---|---|\n");
    double net = 0, area = 0, gross = 0, own = 0, t1 = 0, tg = 0;
    std::vector<PackResult> alone;
    for (std::size_t i = 0; i < sets.size(); ++i) {
      double s = 0, sgpu = 0;
      o.useCuda = false;
      o.threads = 1;
      const PackResult r = timed(sets[i], o, s);
      std::string gcol = "-";
      if (gpu) {
        o.useCuda = true;
        const PackResult g = timed(sets[i], o, sgpu);
        o.useCuda = false;
        char buf[64];
        std::snprintf(buf, sizeof buf, "%.3f s%s", sgpu, same(r, g) ? "" : " DIFFERS");
        gcol = buf;
        if (!same(r, g)) rc = 1;
        tg += sgpu;
      }
      t1 += s;
      std::string page;
      for (const auto& p : r.pageSizes) page += (page.empty() ? "" : " ") + std::to_string(p[0]) + "x" + std::to_string(p[1]);
      std::printf("| %zu | %zu | %.2f%% | %.2f%% | %.2f%% | %s | %.3f s | %s |\n", i, sets[i].size(),
                  100 * r.stats.netUtilization, 100 * r.stats.netBound, 100 * r.stats.grossUtilization, page.c_str(), s,
                  gcol.c_str());
      if (r.stats.netBound > 0) own += double(r.stats.chartTexels) / r.stats.netBound;
      net += double(r.stats.chartTexels);
      gross += double(r.stats.grossTexels);
      area += double(r.stats.pageTexels);
      alone.push_back(r);
    }
    std::printf("\nper-atlas overall net %.2f%% (bound %.2f%%), gross %.2f%%; sum of times: CPU x1 %.3f s",
                100 * net / area, 100 * net / own, 100 * gross / area, t1);
    if (gpu) std::printf(", GPU (one set per call) %.3f s", tg);
    std::printf("\n");
    auto queue = [&](const char* label, bool cuda, unsigned threads) {
      o.useCuda = cuda;
      o.threads = threads;
      const auto t0 = std::chrono::steady_clock::now();
      const std::vector<PackResult> q = packChartSets(sets, o);
      const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      bool eq = true;
      for (std::size_t i = 0; i < q.size(); ++i) eq = eq && q[i].error.empty() && same(q[i], alone[i]);
      std::printf("queue (%zu sets in one packChartSets call) %-8s %8.3f s  placements %s each set alone\n", sets.size(),
                  label, s, eq ? "EQUAL to" : "DIFFER from");
      if (!eq) rc = 1;
      o.useCuda = false;
      return s;
    };
    const double q1 = queue("cpu x1", false, 1), q2 = queue("cpu x2", false, 2);
    (void)q1;
    if (gpu) {
      const double qg = queue("gpu", true, 2);
      std::printf("queue speed-up gpu vs cpu x2: %.2fx\n", q2 / qg);
    }
  }
  return rc;
}
