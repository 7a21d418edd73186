// bench_retexture: speed of `texture: rebuild` on real ContextCapture tiles.
//
// Usage: bench_retexture [--production DIR] [--tile NAME]... [--ratio R] [--repeat N] [--threads LIST]
//                        [--reuse LIST] [--samples N] [--budget F] [--taps N] [--charts source|grow]
// For each tile (default Tile_+000_+012 and Tile_+000_+013 of ../shared/data/cc-osgb-production5):
// read with citylod's OSGB reader, weld, simplify to R (default 0.25, seams ignored as buildParent
// does), then retexture() at the default density (half the finer median) for each thread count,
// best of N, once per source-UV reuse setting (--reuse on,ray,off: RetextureOptions::reuseSourceUv;
// "on" bakes reused charts from the source texture where it can (bakeReusedFromSource), "ray"
// keeps the ray bake for them); --taps N: RetextureOptions::bakeFootprintTaps (default 4, 1 = one
// bilinear lookup per texel); --charts grow with --cone, --raw-cone, --rings, --compactness, --seam,
// --seg-merge, --max-cone, --max-curv,
// --max-border, --vmerge, --vrounds: retex::SegmentOptions (stages/retexture/segment.h). The comment line after each run
// gives charts, faces per chart, utilization and the exact UV coverage (output triangles' UV area
// in texels over the page texels).
// Reported per run: bake texels/s per core (baked texels / bake wall / threads), the
// whole retexture() per input (finer) triangle, speedup against 1 thread, charts that reused
// their source UVs / all charts, the surface fidelity PSNR against the finer mesh
// (measureTextureFidelity, N samples, seed 3; first thread count only), and the texel-density
// distribution of the rebuilt charts (texels per metre of surface per chart, area-weighted
// percentiles, and the max/min ratio over charts of at least 1 m^2). --budget F caps the page
// texels at F times the finer textures' texels (RetextureOptions::maxTexels; buildParent uses
// 0.5); default 0 = no cap.
#include <tbb/global_control.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include <limits>

#include <time.h>

#include "stages/ingest/ingest.h"
#include "stages/retexture/retexture.h"
#include "stages/simplify/simplify.h"

using namespace citylod;

namespace {

struct Density {
  double p5 = 0, p50 = 0, p95 = 0, minChart = 0, maxChart = 0;
  std::size_t charts = 0;
};

/// Texels per metre of every chart of a rebuilt mesh: sqrt(chart UV area in texels / chart 3D area).
Density chartDensity(const Mesh& m) {
  std::map<std::uint32_t, std::pair<double, double>> chart;  // id -> (3D area, texel area)
  for (std::size_t f = 0; f < m.triangleCount(); ++f) {
    const std::uint32_t t = m.faceTexture[f];
    if (t == kNoTexture) continue;
    const std::uint32_t* I = &m.indices[3 * f];
    const double* a = &m.positions[3 * I[0]];
    const double* b = &m.positions[3 * I[1]];
    const double* c = &m.positions[3 * I[2]];
    const double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    const double n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
    const double area = 0.5 * std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    const float* p = &m.uvs[2 * I[0]];
    const float* q = &m.uvs[2 * I[1]];
    const float* s = &m.uvs[2 * I[2]];
    const double W = m.textures[t].width, H = m.textures[t].height;
    const double texels = 0.5 * std::abs(double(q[0] - p[0]) * (s[1] - p[1]) - double(s[0] - p[0]) * (q[1] - p[1])) * W * H;
    auto& e = chart[m.faceChart.empty() ? t : m.faceChart[f]];
    e.first += area;
    e.second += texels;
  }
  std::vector<std::pair<double, double>> d;  // (density, area)
  double total = 0;
  Density r;
  r.minChart = 1e300;
  for (const auto& [id, e] : chart) {
    if (e.first <= 0) continue;
    const double dens = std::sqrt(e.second / e.first);
    d.push_back({dens, e.first});
    total += e.first;
    if (e.first >= 1.0) {
      r.minChart = std::min(r.minChart, dens);
      r.maxChart = std::max(r.maxChart, dens);
    }
  }
  std::sort(d.begin(), d.end());
  double acc = 0;
  for (const auto& [dens, area] : d) {
    const double before = acc / total;
    acc += area;
    const double after = acc / total;
    if (before <= 0.05 && after > 0.05) r.p5 = dens;
    if (before <= 0.50 && after > 0.50) r.p50 = dens;
    if (before <= 0.95 && after > 0.95) r.p95 = dens;
  }
  r.charts = d.size();
  return r;
}

const char* const kReuse[3] = {"off", "on", "ray"};  // --reuse values by index

double cpuSeconds() {  // process CPU time (robust to other load on the machine)
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

double secondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

int main(int argc, char** argv) {
  std::string prod = "../shared/data/cc-osgb-production5";
  std::vector<std::string> tiles;
  std::vector<int> threads{1, 2};
  double ratio = 0.25;
  int repeat = 2;
  std::vector<int> reuse{1, 0};
  std::uint32_t samples = 100000;
  double budget = 0;
  int taps = RetextureOptions{}.bakeFootprintTaps;
  std::string charts = RetextureOptions{}.charts;  // --charts source|grow
  retex::SegmentOptions seg;                         // --cone --raw-cone --rings --compactness --seam --seg-merge
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--production") prod = next();
    else if (a == "--tile") tiles.push_back(next());
    else if (a == "--ratio") ratio = std::atof(next().c_str());
    else if (a == "--repeat") repeat = std::max(1, std::atoi(next().c_str()));
    else if (a == "--budget") budget = std::atof(next().c_str());
    else if (a == "--taps") taps = std::clamp(std::atoi(next().c_str()), 1, 8);
    else if (a == "--charts") charts = next();
    else if (a == "--cone") seg.coneDegrees = std::atof(next().c_str());
    else if (a == "--raw-cone") seg.rawConeDegrees = std::atof(next().c_str());
    else if (a == "--max-cone") seg.maxConeDegrees = std::atof(next().c_str());
    else if (a == "--max-curv") seg.maxCurvatureDegrees = std::atof(next().c_str());
    else if (a == "--max-border") seg.maxBorderAngleDegrees = std::atof(next().c_str());
    else if (a == "--vmerge") seg.verifiedMergeBelowFaces = std::uint32_t(std::atoi(next().c_str()));
    else if (a == "--vrounds") seg.verifiedMergeRounds = std::atoi(next().c_str());
    else if (a == "--rings") seg.smoothRings = std::atoi(next().c_str());
    else if (a == "--compactness") seg.compactness = std::atof(next().c_str());
    else if (a == "--seam") seg.seamWeight = std::atof(next().c_str());
    else if (a == "--seg-merge") seg.mergeBelowFaces = std::uint32_t(std::atoi(next().c_str()));
    else if (a == "--samples") samples = std::uint32_t(std::max(0, std::atoi(next().c_str())));
    else if (a == "--reuse") {
      reuse.clear();
      const std::string list = next();
      for (std::size_t p = 0; p < list.size();) {
        const std::size_t e = list.find(',', p);
        const std::string v = list.substr(p, e - p);
        if (v != "on" && v != "off" && v != "ray") {
          std::fprintf(stderr, "--reuse: on, ray and/or off, comma-separated\n");
          return 2;
        }
        reuse.push_back(v == "on" ? 1 : v == "ray" ? 2 : 0);
        p = e == std::string::npos ? list.size() : e + 1;
      }
    }
    else if (a == "--threads") {
      threads.clear();
      const std::string list = next();
      for (std::size_t p = 0; p < list.size();) {
        const std::size_t e = list.find(',', p);
        threads.push_back(std::max(1, std::atoi(list.substr(p, e - p).c_str())));
        p = e == std::string::npos ? list.size() : e + 1;
      }
    } else {
      std::fprintf(stderr,
                   "usage: bench_retexture [--production DIR] [--tile NAME]... [--ratio R] [--repeat N] [--threads 1,2] "
                   "[--reuse on,off] [--samples N] [--budget F] [--taps N] [--charts source|grow] [--cone D] "
                   "[--raw-cone D] [--rings N] [--compactness W] [--seam W] [--seg-merge N] [--max-cone D] "
                   "[--max-curv D] [--max-border D] [--vmerge N] [--vrounds N]\n");
      return 2;
    }
  }
  if (tiles.empty()) tiles = {"Tile_+000_+012", "Tile_+000_+013"};
  const IngestPlan plan = planInput(prod, IngestOptions{});
  if (plan.sources.empty()) {
    std::fprintf(stderr, "%s: no tiles\n%s", prod.c_str(), plan.diagnostics.summary().c_str());
    return 1;
  }
  std::printf("| tile | reuse | threads | finer tris | simplified tris | charts | reused (faces) | pages | page texels | "
              "baked texels (direct) | param s | bake s | bake Mtexels/s/core | retexture s | us / input tri | cpu s | speedup | PSNR dB |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  std::vector<std::string> densityLines;
  for (const auto& name : tiles) {
    const SourceRecord* src = nullptr;
    for (const auto& s : plan.sources)
      if (s.name == name) src = &s;
    if (!src) {
      std::fprintf(stderr, "%s: no tile %s\n", prod.c_str(), name.c_str());
      return 1;
    }
    IngestResult in = readTile(*src, plan, IngestOptions{});
    if (in.diagnostics.hasErrors()) {
      std::fprintf(stderr, "%s", in.diagnostics.summary().c_str());
      return 1;
    }
    Mesh finer = std::move(in.mesh);
    for (auto& t : finer.textures)  // sizes may be unknown in the reader's records
      if (t.width == 0) {
        const cv::Mat img = cv::imdecode(t.bytes, cv::IMREAD_COLOR);
        t.width = std::uint32_t(img.cols);
        t.height = std::uint32_t(img.rows);
      }
    std::uint64_t finerTexels = 0;
    for (const auto& t : finer.textures) finerTexels += std::uint64_t(t.width) * t.height;
    Mesh simplified = finer;
    weldExact(simplified);
    SimplifyOptions so;
    so.targetRatio = ratio;
    so.ignoreSeams = true;
    simplifyMesh(simplified, so);
    for (int ru : reuse) {
      double base = 0;
      for (int th : threads) {
        tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(th));
        RetextureResult best;
        double bestWall = 1e300, bestCpu = 1e300;
        for (int r = 0; r < repeat; ++r) {
          const auto t0 = std::chrono::steady_clock::now();
          const double c0 = cpuSeconds();
          RetextureOptions ro;
          ro.reuseSourceUv = ru != 0;
          ro.bakeReusedFromSource = ru == 1;
          ro.bakeFootprintTaps = taps;
          ro.charts = charts;
          ro.segment = seg;
          if (budget > 0) ro.maxTexels = std::max<std::uint64_t>(std::uint64_t(budget * double(finerTexels)), 64 * 64);
          RetextureResult rr = retexture(simplified, finer, ro);
          const double wall = secondsSince(t0);
          bestCpu = std::min(bestCpu, cpuSeconds() - c0);
          if (rr.diagnostics.hasErrors()) {
            std::fprintf(stderr, "%s", rr.diagnostics.summary().c_str());
            return 1;
          }
          if (wall < bestWall) {
            bestWall = wall;
            best = std::move(rr);
          }
        }
        if (th == threads.front()) base = bestWall * th;
        const auto& s = best.stats;
        double psnr = std::numeric_limits<double>::quiet_NaN();
        if (th == threads.front() && samples > 0) {
          const FidelityResult f = measureTextureFidelity(best.mesh, finer, FidelityOptions{samples, 3});
          if (!f.diagnostics.hasErrors()) psnr = f.psnr;
        }
        std::printf("| %s | %s | %d | %zu | %zu | %llu | %llu (%.0f%%) | %llu | %llu | %llu (%.0f%%) | %.2f | %.2f | %.2f | %.2f | %.1f | %.2f | %.2fx | %.2f |\n",
                    name.c_str(), kReuse[ru], th, finer.triangleCount(), simplified.triangleCount(),
                    (unsigned long long)s.charts, (unsigned long long)s.reusedCharts,
                    100.0 * double(s.reusedFaces) / double(simplified.triangleCount()), (unsigned long long)s.pages,
                    (unsigned long long)s.texels, (unsigned long long)s.bakedTexels,
                    100.0 * double(s.directTexels) / double(std::max<std::uint64_t>(1, s.bakedTexels)), s.paramSeconds, s.bakeSeconds,
                    double(s.bakedTexels) / s.bakeSeconds / th / 1e6, bestWall, bestWall * 1e6 / double(finer.triangleCount()),
                    bestCpu, base / (bestWall * threads.front()), psnr);
        if (th == threads.front()) {
          const Density d = chartDensity(best.mesh);
          char line[512];
          std::snprintf(line, sizeof line,
                        "| %s | %s | %.1f | %.1f | %zu | %.1f | %.1f | %.1f | %.1f | %.1f | %.2f |", name.c_str(), kReuse[ru],
                        s.finerTexelsPerMetre, s.texelsPerMetre, d.charts, d.p5, d.p50, d.p95, d.minChart, d.maxChart,
                        d.maxChart / d.minChart);
          densityLines.push_back(line);
          // Exact UV coverage: the output triangles' UV area in texels over the page texels.
          double uvTexels = 0;
          const Mesh& om = best.mesh;
          for (std::size_t f = 0; f < om.triangleCount(); ++f) {
            const std::uint32_t t = om.faceTexture.empty() ? kNoTexture : om.faceTexture[f];
            if (t == kNoTexture || t >= om.textures.size() || !om.hasUvs()) continue;
            const float* a = &om.uvs[2 * std::size_t(om.indices[3 * f])];
            const float* b = &om.uvs[2 * std::size_t(om.indices[3 * f + 1])];
            const float* c = &om.uvs[2 * std::size_t(om.indices[3 * f + 2])];
            uvTexels += 0.5 * std::abs(double(b[0] - a[0]) * double(c[1] - a[1]) - double(c[0] - a[0]) * double(b[1] - a[1])) *
                        double(om.textures[t].width) * double(om.textures[t].height);
          }
          std::printf("<!-- %s charts %s: %llu charts, %.1f faces/chart, utilization %.3f, coverage %.3f, %llu page texels -->\n",
                      name.c_str(), charts.c_str(), (unsigned long long)s.charts,
                      double(simplified.triangleCount()) / double(std::max<std::uint64_t>(1, s.charts)), s.utilization,
                      s.texels ? uvTexels / double(s.texels) : 0.0, (unsigned long long)s.texels);
          std::printf("<!-- split %llu source charts %llu -->\n", (unsigned long long)s.splitCharts, (unsigned long long)s.sourceCharts);
        }
      }
    }
  }
  std::printf("\nTexel density of the rebuilt charts (texels per metre; percentiles weighted by surface area; "
              "min/max over charts of at least 1 m^2):\n\n");
  std::printf("| tile | reuse | finer median | target | charts | p5 | p50 | p95 | min chart | max chart | max/min |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const auto& l : densityLines) std::printf("%s\n", l.c_str());
  return 0;
}
