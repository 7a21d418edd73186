// pack_profile [CHARTS]: where the GPU search's work goes, modelled on the CPU (no GPU needed).
// Builds the CPU packer's internals into this file (#include of pack.cpp, CUDA path off), packs
// the set with the CPU placement loop and, per chart, counts the GPU's work items (bottom row b,
// template t) up to the winner's bottom and which of its filters each one passes: the key row's
// longest free run, the 32-row test, the free-square row word masks (candidate words), per
// candidate word the square and probe bits, the key-row run and the sampled runs. Also times the
// chart preparation per stage (single thread). Diagnostics only.
#include <array>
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

// --spec: the speculative search's model. Per chart j and lag L = 1..3: is chart j's best key on
// the state before chart j - L's commit (charts 0 .. j - L - 1 placed) its actual key? (It then
// stands on the GPU once charts j - L .. j - 1 commit: commits only remove candidates, so the old
// minimum is the new one iff it is still free.) And the pipelines that resolve up to d charts a
// phase (the first unresolved chart exactly, the next d - 1 on the same state, standing in order
// until the first one whose key changed): phases per chart, and the rows a re-search of a
// collided chart scans from its old key's bottom against a full search from its bmin.
// The set prepared as the packer does (default options, 2 threads) and its first width trial.
struct Prepped {
  PackOptions o;
  std::shared_ptr<Base> base;
  Job job;
  explicit Prepped(const std::vector<Chart>& all) : base(prepareBase(all, o, 2)), job{base, pageWidths(*base, o, 0), 0} {}
};

int specModel(const std::vector<Chart>& all) {
  const Prepped P(all);
  const PackOptions& o = P.o;
  const Job& job = P.job;
  const auto& prep = P.base->prep;
  const auto& order = P.base->order;
  const std::size_t n = order.size();
  constexpr int kLag = 4;
  std::vector<std::array<std::uint64_t, kLag>> spec(n);  // spec[j][L]: best on the state before chart j - L
  std::vector<std::uint64_t> actual(n, detail::kNoKey);
  std::vector<int> bminOf(n);
  std::vector<PageGrid> pages;
  auto bestOn = [&](const PageGrid& g, const Prepared& p) {
    std::uint64_t best = detail::kNoKey;
    for (int t = 0; t < int(p.test.size()); ++t) {
      const Mask& m = p.test[std::size_t(t)];
      const int yMax = best == detail::kNoKey ? g.hlimit : detail::keyBottom(best) - m.h;
      best = std::min(best, searchTemplate(g, m, t, yMax));
    }
    return best;
  };
  std::size_t multiPage = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const Prepared& p = prep[order[k]];
    int bm = 1 << 30;
    for (const Mask& m : p.test) bm = std::min(bm, m.h);
    bminOf[k] = bm;
    std::size_t pi = 0;
    std::uint64_t best = detail::kNoKey;
    for (; pi <= pages.size(); ++pi) {
      if (pi == pages.size()) pages.push_back(newPage(job.newPageW[k], o.maxPageSize));
      best = bestOn(pages[pi], p);
      if (best != detail::kNoKey) break;
    }
    if (pi) ++multiPage;
    actual[k] = best;
    spec[k][0] = best;
    // Charts k + 1 .. k + 3 on this state (before chart k commits), page pi only.
    for (int L = 1; L < kLag && k + std::size_t(L) < n; ++L)
      spec[k + std::size_t(L)][std::size_t(L)] = bestOn(pages[pi], prep[order[k + std::size_t(L)]]);
    const int t = detail::keyTemplate(best);
    const Mask& cm = p.commit[std::size_t(t)];
    commit(pages[pi], cm, detail::keyX(best), detail::keyBottom(best) - cm.h);
  }
  // Lag 1 with a cheaper test: the old key stands only when its test box misses the box of chart
  // j - 1's commit (no bitwise test of the masks).
  std::size_t boxFree = 0;
  for (std::size_t j = 1; j < n; ++j) {
    if (spec[j][1] != actual[j]) continue;
    const Prepared &a = prep[order[j]], &c = prep[order[j - 1]];
    const Mask& ma = a.test[std::size_t(detail::keyTemplate(actual[j]))];
    const Mask& mc = c.commit[std::size_t(detail::keyTemplate(actual[j - 1]))];
    const int ax = detail::keyX(actual[j]), ay = detail::keyBottom(actual[j]) - ma.h;
    const int cx = detail::keyX(actual[j - 1]), cy = detail::keyBottom(actual[j - 1]) - mc.h;
    boxFree += ax + ma.w <= cx || cx + mc.w <= ax || ay + ma.h <= cy || cy + mc.h <= ay;
  }
  std::printf("lag 1, boxes apart too: %.1f%% of charts\n", 100.0 * double(boxFree) / double(n));
  std::size_t same[kLag] = {};
  for (std::size_t j = 0; j < n; ++j)
    for (int L = 1; L < kLag && std::size_t(L) <= j; ++L) same[L] += spec[j][std::size_t(L)] == actual[j];
  std::printf("%zu charts, %zu pages, %zu charts not on page 0's first try\n", n, pages.size(), multiPage);
  for (int L = 1; L < kLag; ++L)
    std::printf("lag %d: best key on the state before chart j - %d's commit = the actual key for %.1f%% of charts\n", L, L,
                100.0 * double(same[L]) / double(n));
  // Pipelines of depth d: phase = the first unresolved chart P (exact) and P + 1 .. P + d - 1 on
  // P's state; P + i stands when P + 1 .. P + i - 1 stood and its key did not change (lag i).
  // A chart that did not stand is the next phase's P, searched from its old key's bottom.
  for (int d = 2; d <= kLag; ++d) {
    std::size_t phases = 0, P = 0;
    double rowsFull = 0, rowsBounded = 0, nBounded = 0;
    std::vector<std::uint64_t> lower(n, 0);
    while (P < n) {
      ++phases;
      // P's own search: from its lower bound (a previous phase's spec) or from bmin.
      const double rows = double(detail::keyBottom(actual[P]) - (lower[P] ? detail::keyBottom(lower[P]) : bminOf[P]) + 1);
      if (lower[P]) rowsBounded += rows, nBounded += 1;
      else rowsFull += rows;
      std::size_t i = 1;
      while (i < std::size_t(d) && P + i < n && spec[P + i][i] == actual[P + i]) {
        rowsFull += double(detail::keyBottom(actual[P + i]) - bminOf[P + i] + 1);
        ++i;
      }
      if (P + i < n && i < std::size_t(d)) lower[P + i] = spec[P + i][i];  // collided: its old key bounds it
      P += i;
    }
    std::printf("depth %d: %.3f phases a chart (%zu phases); rows scanned: full searches %.0f a chart, bounded re-searches "
                "%.0f each (%.0f of them, %.1f%% of the charts)\n",
                d, double(phases) / double(n), phases, rowsFull / double(n), nBounded ? rowsBounded / nBounded : 0.0, nBounded,
                100.0 * nBounded / double(n));
  }
  return 0;
}


// --dom: a lower bound from dominated charts. If chart i (placed earlier, on a freer page state)
// has a template contained in every template of chart j (as test masks, at some offset), every
// placement of j holds a placement of i with a bottom no lower, so j's winner is on i's page or
// later and, on i's page, its bottom is at least i's. Counts how many charts get such a bound
// from the last M charts and how many rows of their searches it would skip.
namespace {
bool containedAt(const Mask& a, const Mask& b, int dx, int dy) {  // a shifted by (dx, dy) within b
  for (int r = 0; r < a.h; ++r)
    for (int x = 0; x < a.w; ++x) {
      const bool ab = (a.bits[std::size_t(r) * a.words + (x >> 6)] >> (x & 63)) & 1u;
      if (!ab) continue;
      const int X = x + dx, Y = r + dy;
      if (!((b.bits[std::size_t(Y) * b.words + (X >> 6)] >> (X & 63)) & 1u)) return false;
    }
  return true;
}
bool contains(const Mask& b, const Mask& a) {  // a at some offset within b
  if (a.w > b.w || a.h > b.h) return false;
  for (int dy = 0; dy + a.h <= b.h; ++dy)
    for (int dx = 0; dx + a.w <= b.w; ++dx)
      if (containedAt(a, b, dx, dy)) return true;
  return false;
}
}  // namespace
int domModel(const std::vector<Chart>& all, int M) {
  const Prepped P(all);
  const auto& prep = P.base->prep;
  const auto& order = P.base->order;
  const std::size_t n = order.size();
  std::vector<PageGrid> pages;
  std::vector<std::uint32_t> pageOf(n);
  std::vector<std::uint64_t> keyOf(n);
  double rowsFull = 0, rowsBound = 0, nBound = 0, nSame = 0, checks = 0;
  const auto t0 = std::chrono::steady_clock::now();
  double tCheck = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const Prepared& p = prep[order[k]];
    int bm = 1 << 30;
    for (const Mask& m : p.test) bm = std::min(bm, m.h);
    // The bound: the latest (page, bottom) among the dominated charts of the last M.
    const auto c0 = std::chrono::steady_clock::now();
    std::uint32_t bPage = 0;
    int bBottom = 0;
    bool have = false;
    const Mask& tj = p.test[0];
    for (std::size_t i = k > std::size_t(M) ? k - std::size_t(M) : 0; i < k; ++i) {
      const Prepared& q = prep[order[i]];
      ++checks;
      bool dom = false;
      for (const Mask& ti : q.test) dom = dom || contains(tj, ti);
      if (!dom) continue;
      const std::uint32_t pg = pageOf[i];
      const int bt = detail::keyBottom(keyOf[i]);
      if (!have || pg > bPage || (pg == bPage && bt > bBottom)) bPage = pg, bBottom = bt;
      have = true;
      nSame += q.test.size() == p.test.size() && sameMask(q.test[0], tj);
    }
    tCheck += std::chrono::duration<double>(std::chrono::steady_clock::now() - c0).count();
    std::size_t pi = 0;
    std::uint64_t best = detail::kNoKey;
    for (; pi <= pages.size(); ++pi) {
      if (pi == pages.size()) pages.push_back(newPage(P.job.newPageW[k], P.o.maxPageSize));
      const PageGrid& g = pages[pi];
      best = detail::kNoKey;
      for (int t = 0; t < int(p.test.size()); ++t) {
        const Mask& m = p.test[std::size_t(t)];
        const int yMax = best == detail::kNoKey ? g.hlimit : detail::keyBottom(best) - m.h;
        best = std::min(best, searchTemplate(g, m, t, yMax));
      }
      const int bEnd = best == detail::kNoKey ? g.hlimit : detail::keyBottom(best);
      rowsFull += bEnd - bm + 1;
      if (have && pi < bPage) continue;  // skipped page
      rowsBound += bEnd - (have && pi == bPage ? std::max(bm, bBottom) : bm) + 1;
      if (have && pi == bPage && best != detail::kNoKey && detail::keyBottom(best) < bBottom) {
        std::printf("BOUND VIOLATED at chart %zu\n", k);
        return 1;
      }
      if (best != detail::kNoKey) break;
    }
    nBound += have;
    pageOf[k] = std::uint32_t(pi);
    keyOf[k] = best;
    const int t = detail::keyTemplate(best);
    const Mask& cm = p.commit[std::size_t(t)];
    commit(pages[pi], cm, detail::keyX(best), detail::keyBottom(best) - cm.h);
  }
  const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("M %d: %zu charts, %.1f%% with a bound (%.1f%% from an identical chart), rows scanned a chart %.0f -> %.0f "
              "(%.1f%%); dominance checks %.0f in %.3f s (whole model %.3f s)\n",
              M, n, 100 * nBound / double(n), 100 * nSame / double(n), rowsFull / double(n), rowsBound / double(n),
              100 * rowsBound / rowsFull, checks, tCheck, total);
  return 0;
}

int main(int argc, char** argv) {
  // pack_profile [CHARTS] | --spec [CHARTS] | --dom M [CHARTS]
  const std::string mode = argc > 1 ? argv[1] : "";
  const int pathArg = mode == "--dom" ? 3 : mode == "--spec" ? 2 : 1;
  if (mode == "--dom" && argc < 3) {
    std::fprintf(stderr, "usage: pack_profile --dom M [CHARTS]\n");
    return 2;
  }
  std::vector<Chart> all;
  std::string err;
  if (!bench::readAllCharts(argc > pathArg ? argv[pathArg] : CITYLOD_PACK_DEFAULT_CHARTS, all, err)) {
    std::fprintf(stderr, "%s\n", err.c_str());
    return 1;
  }
  if (mode == "--dom") return domModel(all, std::atoi(argv[2]));
  if (mode == "--spec") return specModel(all);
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
