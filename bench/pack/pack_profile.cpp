// pack_profile [CHARTS]: where the GPU search's work goes, modelled on the CPU (no GPU needed).
// Builds the CPU packer's internals into this file (#include of pack.cpp, CUDA path off), packs
// the set with the CPU placement loop and, per chart, counts the GPU's work items (bottom row b,
// template t) up to the winner's bottom and which of its filters each one passes: the key row's
// longest free run, the 32-row test, the free-square row word masks (candidate words), per
// candidate word the square and probe bits, the key-row run and the sampled runs. Also times the
// chart preparation per stage (single thread). Diagnostics only.
#include <chrono>

#include "stages/pack/pack.cpp"
#include "bench/pack/chart_file.h"

namespace {
using namespace citylod::pack;
using detail::Mask;
using detail::PageGrid;

std::uint64_t bitsAt(const std::vector<std::uint64_t>& map, int stride, int row, int col) {
  const std::uint64_t* r = &map[std::size_t(row) * std::size_t(stride)];
  const int i = col >> 6, sh = col & 63;
  const std::uint64_t lo = i < stride ? r[i] : 0, hi = i + 1 < stride ? r[i + 1] : 0;
  return sh ? (lo >> sh) | (hi << (64 - sh)) : lo;
}

struct Counts {
  double items = 0, passKey = 0, pass32 = 0, candNZ = 0, keyCand = 0, words = 0, wordsKeyOnly = 0, sqPass = 0,
         sqOnlyPass = 0, keyRunPass = 0, sampledPass = 0, exactPass = 0, rowsScanned = 0;
};
}  // namespace

int main(int argc, char** argv) {
  const std::string path = argc > 1 ? argv[1] : CITYLOD_PACK_DEFAULT_CHARTS;
  std::vector<Chart> all;
  std::string err;
  if (!bench::readAllCharts(path, all, err)) {
    std::fprintf(stderr, "%s\n", err.c_str());
    return 1;
  }
  PackOptions o;
  // Preparation stages, one thread.
  {
    double tr = 0, td = 0, trest = 0;
    std::size_t tris = 0, bbox = 0;
    for (const Chart& c : all) {
      if (c.triangles.empty()) continue;
      const Frame f = chartFrame(c, 1);
      const auto t0 = std::chrono::steady_clock::now();
      const auto raw = rasterize(c, f);
      const auto t1 = std::chrono::steady_clock::now();
      const auto dil = dilate(raw, f.w, f.h, o.gutter);
      const auto t2 = std::chrono::steady_clock::now();
      bool s = false;
      const Prepared p = prepare(c, o, s);
      const auto t3 = std::chrono::steady_clock::now();
      tr += std::chrono::duration<double>(t1 - t0).count();
      td += std::chrono::duration<double>(t2 - t1).count();
      trest += std::chrono::duration<double>(t3 - t2).count();
      tris += c.triangles.size();
      bbox += std::size_t(f.w) * std::size_t(f.h);
      (void)p;
    }
    std::printf("prep (1 thread): rasterize %.3f s, dilate %.3f s, whole prepare() %.3f s; %zu triangles, %zu box texels\n",
                tr, td, trest, tris, bbox);
  }
  const auto base = prepareBase(all, o, 2);
  Job job{base, pageWidths(*base, o, 0), 0};
  const auto& prep = base->prep;
  const auto& order = base->order;
  std::vector<PageGrid> pages;
  Counts c;
  std::vector<double> perChartItems;
  for (std::size_t k = 0; k < order.size(); ++k) {
    const Prepared& p = prep[order[k]];
    const int nt = int(p.test.size());
    std::uint64_t best = detail::kNoKey;
    std::size_t pi = 0;
    for (; pi <= pages.size(); ++pi) {
      if (pi == pages.size()) pages.push_back(newPage(job.newPageW[k], o.maxPageSize));
      const PageGrid& g = pages[pi];
      best = detail::kNoKey;
      for (int t = 0; t < nt; ++t) best = std::min(best, searchTemplate(g, p.test[std::size_t(t)], t, g.hlimit));
      // The GPU's items on this page: b from bmin up to the winner's bottom (all rows if none).
      int bmin = g.hlimit;
      for (const Mask& m : p.test) bmin = std::min(bmin, m.h);
      const int bEnd = best == detail::kNoKey ? g.hlimit : detail::keyBottom(best);
      const int aw = (g.stride + 63) / 64;
      double itemsHere = 0;
      for (int b = bmin; b <= bEnd; ++b)
        for (int t = 0; t < nt; ++t) {
          const Mask& m = p.test[std::size_t(t)];
          const int y = b - m.h, xMax = g.wlimit - m.w;
          if (y < 0 || xMax < 0) continue;
          ++c.items;
          ++itemsHere;
          const bool key = g.maxRun[std::size_t(y + m.keyRow)] >= m.keyLen;
          bool r32 = true;
          for (int lane = 0; lane < 32 && lane < m.h; ++lane) {
            const int r = m.h <= 32 ? lane : lane == 31 ? m.keyRow : int((long long)lane * (m.h - 1) / 30);
            int rl = 0;
            for (const std::uint64_t R : m.runs)
              if (int(R & 0xFFFF) == r) rl = std::max(rl, int(R >> 32));
            r32 = r32 && g.maxRun[std::size_t(y + r)] >= rl;
          }
          c.passKey += key;
          c.pass32 += r32;
          if (!m.sq || aw != 1) continue;
          const int lvl = std::countr_zero(unsigned(m.sq)) - 2;
          auto wm = [&](int lv, int px, int py) {
            const std::uint64_t M = g.sqWords[lv][std::size_t(y + py)];
            const int d = px >> 6;
            return (M >> d) | (d + 1 < 64 ? M >> (d + 1) : 0);
          };
          const int nW = xMax / 64 + 1;
          std::uint64_t candSq = wm(lvl, m.sqX, m.sqY);
          std::uint64_t cand = candSq;
          for (const auto& pr : m.probes) cand &= wm(pr.level, pr.x, pr.y);
          if (nW < 64) cand &= (std::uint64_t(1) << nW) - 1, candSq &= (std::uint64_t(1) << nW) - 1;
          c.candNZ += cand != 0;
          c.keyCand += key && cand;
          if (!r32) continue;
          c.words += std::popcount(cand);
          c.wordsKeyOnly += std::popcount(candSq);
          for (std::uint64_t rest = cand; rest; rest &= rest - 1) {
            const int x0 = 64 * std::countr_zero(rest);
            std::uint64_t v = bitsAt(g.freeSq[lvl], g.stride, y + m.sqY, x0 + m.sqX);
            if (xMax - x0 < 63) v &= (std::uint64_t(1) << (xMax - x0 + 1)) - 1;
            c.sqOnlyPass += v != 0;
            for (const auto& pr : m.probes) v &= bitsAt(g.freeSq[pr.level], g.stride, y + pr.y, x0 + pr.x);
            if (!v) continue;
            ++c.sqPass;
            // key row run (first 64 columns of it)
            {
              const std::uint64_t* row = &g.occ[std::size_t(y + m.keyRow) * g.stride];
              const int pp = x0 + m.keyOff, w0 = pp >> 6, s = pp & 63, len = std::min(64, m.keyLen);
              const std::uint64_t f0 = w0 < g.stride ? ~row[w0] : 0, f1 = w0 + 1 < g.stride ? ~row[w0 + 1] : 0,
                                  f2 = w0 + 2 < g.stride ? ~row[w0 + 2] : 0;
              std::uint64_t lo = f0, hi = f1;
              if (s) lo = (f0 >> s) | (f1 << (64 - s)), hi = (f1 >> s) | (f2 << (64 - s));
              v &= detail::erodeWindow(lo, hi, len);
            }
            if (!v) continue;
            ++c.keyRunPass;
            const std::uint64_t e = exactWord(g, m, x0, y, v);
            c.exactPass += e != 0;
          }
        }
      perChartItems.push_back(itemsHere);
      c.rowsScanned += bEnd - bmin + 1;
      if (best != detail::kNoKey) break;
    }
    const int t = detail::keyTemplate(best);
    const Mask& cm = p.commit[std::size_t(t)];
    commit(pages[pi], cm, detail::keyX(best), detail::keyBottom(best) - cm.h);
  }
  const double n = double(order.size());
  std::printf("%zu charts, %zu pages; per chart: rows scanned %.0f, items %.0f, past key-row test %.0f, past 32-row test %.0f,\n"
              "  word masks non-zero %.0f (with key-row test %.0f); for items past the 32-row test: candidate words %.0f (square "
              "alone %.0f), words past the square %.0f, past square+probes %.0f, past key-row run %.0f, exact fits %.1f\n",
              order.size(), pages.size(), c.rowsScanned / n, c.items / n, c.passKey / n, c.pass32 / n, c.candNZ / n,
              c.keyCand / n, c.words / n, c.wordsKeyOnly / n, c.sqOnlyPass / n, c.sqPass / n, c.keyRunPass / n,
              c.exactPass / n);
  std::sort(perChartItems.begin(), perChartItems.end());
  if (!perChartItems.empty())
    std::printf("items per chart: median %.0f, p10 %.0f, p90 %.0f, max %.0f\n", perChartItems[perChartItems.size() / 2],
                perChartItems[perChartItems.size() / 10], perChartItems[perChartItems.size() * 9 / 10], perChartItems.back());
  return 0;
}
