// Step 3 of retexture(): chart layout on atlas pages (steps.h): scale to the density, pack with
// stages/pack (pack::packCharts, or the engine's pack queue through RetextureOptions::pack) or
// on shelves, page coordinates of every chart corner.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <numeric>

#include "stages/retexture/steps.h"

namespace citylod::retex::steps {

namespace {

/// Moves the chart's UV box minimum to the origin (reused source UVs keep their orientation:
/// the packers turn by right angles only, so the source texel grid's axes survive).
void chartToOrigin(std::vector<V2>& uv) {
  double lo[2] = {1e300, 1e300};
  for (const auto& p : uv) {
    lo[0] = std::min(lo[0], p[0]);
    lo[1] = std::min(lo[1], p[1]);
  }
  for (auto& p : uv) p = {p[0] - lo[0], p[1] - lo[1]};
}

/// Rotates the chart UVs to their principal axes (tighter boxes for a rectangle packer),
/// longer side horizontal, and moves the box minimum to the origin.
void orientChart(std::vector<V2>& uv) {
  double mx = 0, my = 0;
  for (const auto& p : uv) {
    mx += p[0];
    my += p[1];
  }
  mx /= double(uv.size());
  my /= double(uv.size());
  double sxx = 0, syy = 0, sxy = 0;
  for (const auto& p : uv) {
    sxx += (p[0] - mx) * (p[0] - mx);
    syy += (p[1] - my) * (p[1] - my);
    sxy += (p[0] - mx) * (p[1] - my);
  }
  const double ang = 0.5 * std::atan2(2 * sxy, sxx - syy);
  const double c = std::cos(ang), s = std::sin(ang);
  double lo[2] = {1e300, 1e300};
  for (auto& p : uv) {
    const double x = p[0] - mx, y = p[1] - my;
    p = {c * x + s * y, -s * x + c * y};
    lo[0] = std::min(lo[0], p[0]);
    lo[1] = std::min(lo[1], p[1]);
  }
  for (auto& p : uv) p = {p[0] - lo[0], p[1] - lo[1]};
}

}  // namespace

/// The "shelf" placement: rectangles (chart box + gutter), tallest first, on shelves of
/// near-square pages. Deterministic; fast, less dense than stages/pack.
pack::PackResult shelfPack(const std::vector<pack::Chart>& charts, const pack::PackOptions& o) {
  pack::PackResult r;
  const std::size_t n = charts.size();
  r.placements.resize(n);
  std::vector<std::array<int, 2>> size(n);
  double total = 0;
  int widest = 0;
  for (std::size_t i = 0; i < n; ++i) {
    float hx = 0, hy = 0;
    for (const auto& t : charts[i].triangles)
      for (int k = 0; k < 3; ++k) {
        hx = std::max(hx, t[std::size_t(2 * k)]);
        hy = std::max(hy, t[std::size_t(2 * k + 1)]);
      }
    size[i] = {int(std::ceil(hx)) + o.gutter, int(std::ceil(hy)) + o.gutter};
    total += double(size[i][0]) * size[i][1];
    widest = std::max(widest, size[i][0]);
  }
  const int side = std::min(o.maxPageSize, std::max(widest, int(std::ceil(std::sqrt(total * 1.1)))));
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), std::size_t(0));
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return size[a][1] != size[b][1] ? size[a][1] > size[b][1] : size[a][0] > size[b][0];
  });
  int page = -1, shelfY = 0, shelfH = 0, cursorX = 0;
  auto newPage = [&] {
    ++page;
    r.pageSizes.push_back({0, 0});
    shelfY = shelfH = cursorX = 0;
  };
  newPage();
  const int half = o.gutter / 2 + (o.gutter % 2);
  for (std::size_t i : order) {
    const int w = size[i][0], h = size[i][1];
    if (cursorX + w > side) {
      shelfY += shelfH;
      shelfH = 0;
      cursorX = 0;
    }
    if (shelfY + h > o.maxPageSize) newPage();
    r.placements[i].page = std::uint32_t(page);
    r.placements[i].x = cursorX + half;
    r.placements[i].y = shelfY + half;
    cursorX += w;
    shelfH = std::max(shelfH, h);
    auto& ps = r.pageSizes[std::size_t(page)];
    ps[0] = std::max(ps[0], cursorX + half);
    ps[1] = std::max(ps[1], shelfY + shelfH + half);
  }
  const int mul = std::max(1, o.pageMultiple);
  for (auto& ps : r.pageSizes) {
    ps[0] = std::min(o.maxPageSize, (ps[0] + mul - 1) / mul * mul);
    ps[1] = std::min(o.maxPageSize, (ps[1] + mul - 1) / mul * mul);
  }
  return r;
}

Layout layoutCharts(std::vector<Chart>& charts, double density, const RetextureOptions& options) {
  Layout r;
  const int gutter = std::max(1, options.gutter);
  for (auto& c : charts) c.reused ? chartToOrigin(c.uv) : orientChart(c.uv);
  pack::PackOptions po;
  po.gutter = gutter;
  po.maxPageSize = int(options.maxAtlasSize);
  const bool shelf = options.packer == "shelf";
  // The GPU path when built with CUDA and a device is present (same placements as the CPU's).
  po.useCuda = !shelf && options.useGpu && pack::cudaAvailable();
  pack::PackResult& packed = r.packed;
  std::vector<pack::Chart> pcharts(charts.size());
  for (int attempt = 0; attempt < 6; ++attempt) {
    for (std::size_t i = 0; i < charts.size(); ++i) {
      auto& pc = pcharts[i];
      pc.triangles.clear();
      for (const auto& t : charts[i].tris) {
        std::array<float, 6> tri{};
        for (int k = 0; k < 3; ++k) {
          tri[std::size_t(2 * k)] = float(charts[i].uv[t[std::size_t(k)]][0] * density);
          tri[std::size_t(2 * k + 1)] = float(charts[i].uv[t[std::size_t(k)]][1] * density);
        }
        pc.triangles.push_back(tri);
      }
    }
    if (const char* dump = std::getenv("CITYLOD_RETEXTURE_DUMP_CHARTS"); dump && attempt == 0) {
      // The charts of this parent node, in texels, for bench_pack (one file per call).
      static std::atomic<int> dumped{0};
      pack::writeChartSet(std::string(dump) + "." + std::to_string(dumped++) + ".charts", pcharts);
    }
    packed = shelf ? shelfPack(pcharts, po) : options.pack ? options.pack(pcharts, po) : pack::packCharts(pcharts, po);
    if (!packed.error.empty()) {
      r.error = packed.error;
      return r;
    }
    std::uint64_t texels = 0;
    for (const auto& ps : packed.pageSizes) texels += std::uint64_t(ps[0]) * std::uint64_t(ps[1]);
    if (options.maxTexels == 0 || texels <= options.maxTexels) break;
    density *= std::sqrt(double(options.maxTexels) / double(texels)) * 0.985;
  }
  r.density = density;
  r.packPath = shelf ? "shelf" : packed.stats.usedCuda ? "stages/pack (GPU)" : "stages/pack (CPU)";

  // Page coordinates of every chart corner.
  auto pagePoint = [&](std::size_t ci, float x, float y) -> std::array<float, 2> {
    const auto& pl = packed.placements[ci];
    if (!shelf) return pack::mapPoint(pcharts[ci], pl, x, y);
    return {x * pl.scale + float(pl.x), y * pl.scale + float(pl.y)};
  };
  auto& pageUv = r.pageUv;
  pageUv.resize(charts.size());
  for (std::size_t i = 0; i < charts.size(); ++i) {
    pageUv[i].resize(charts[i].uv.size());
    for (std::size_t v = 0; v < charts[i].uv.size(); ++v)
      pageUv[i][v] = pagePoint(i, float(charts[i].uv[v][0] * density), float(charts[i].uv[v][1] * density));
  }
  return r;
}

}  // namespace citylod::retex::steps
