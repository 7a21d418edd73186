// CUDA twin of the packer's placement loop (see pack.cpp). The whole loop stays on the device:
// one persistent kernel per call places every chart of every job, without host round trips.
//
// A job (one chart set) runs on a group of thread blocks that are all resident at once
// (cooperative launch); the group synchronises with its own barrier (atomic counter +
// generation). Many jobs (the pack queue: many nodes' or atlases' chart sets) run at the same
// time on different groups; a group takes the next job from a counter when it finishes one.
//
// Per chart and page, the group's warps take work items (bottom row b, template t) in
// increasing b. One round of loads per item: the best key so far, the page rows' longest free
// runs for 32 template rows (a necessary condition) and the free-square maps' row word masks at
// the template's solid squares (the words where a placement can start). The candidate words go
// to the lanes (32 per round, in order); each lane tests its word's 64 placements at once (key
// row run erosion, the free-square maps at the squares, sampled runs for large templates), then
// the warp tests the surviving words one by one, exactly, lanes over the runs. The first fit
// goes to an atomicMin on the key (bottom, x, template); a warp stops once the best key's bottom
// is above its next item's. The minimum of a total order does not depend on the order of the
// atomics or on which warp ran what, so the result equals the CPU's minimum, bit for bit. After
// one group barrier every thread reads the winner; its commit (mask rows, rows' longest free
// runs, free-square maps and their word masks) runs during the next chart's search, whose exact
// tests OR the pending mask into what they read; its filters may see the maps before or after
// the commit, and both are necessary conditions (commits only clear free bits).
#include <cuda_runtime.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "stages/pack/pack_internal.h"

namespace citylod::pack::detail {
namespace {

constexpr int kThreads = 512;
constexpr unsigned long long kNone = ~0ull;
constexpr unsigned kFull = 0xffffffffu;
constexpr int kLaneRuns = 24;  // templates with at most this many row runs: one lane tests 64 x exactly

constexpr int kSampledRuns = 8;  // larger templates: runs each lane tests on its own before the warp's exact test

// A template as the search uses it: the test mask as runs of set bits per row (row | a << 16 |
// len << 32: row r of the mask is set over columns [a, a + len)), each row's longest run (for
// the longest-free-run pre-test) and the key row (the longest run of all).
// sqLvl/sqX/sqY: the mask's largest solid square (side 4 << sqLvl; sqLvl -1: none) and
// probes (level | x << 2 | y << 17): further solid squares; a placement needs each of them on a
// free square of the page (the free-square maps, as on the CPU path).
struct DevTmpl {
  int w, h, words, keyRow, keyOff, keyLen, nruns, pad;
  long long runOff, rowLenOff, commitOff;
  int sqLvl, sqX, sqY, nprobes;
  int probe[kGpuProbes];
};

// Optional counters (CITYLOD_PACK_CUDA_STATS=1): where the placement loop spends its time.
enum Stat { kItems, kItemsPassed, kWordTests, kCyclesSearch, kCyclesCommit, kCharts, kLaneTests, kCandWords, kWarpBusy, kStatCount };

struct DevJob {
  const DevTmpl* tmpl;
  const unsigned long long* runs;
  const int* rowLen;
  unsigned long long* stats;  // kStatCount counters or null
  int flags;                  // tuning (CITYLOD_PACK_CUDA_FLAGS): 1 = search reads through L1, 2 = no square
                              // filter, 4 = commit behind its own barrier, 8 = lane-exact tests, 16 = no
                              // row word masks, 32 = commit on the first warps (none changes the placements)
  const int* chartTmpl;
  const unsigned long long* bits;
  const int* newPageW;
  unsigned long long* occ;  // poolPages slots of maxStride * hlimit words
  unsigned long long* sq;   // poolPages slots of 4 levels * maxStride * hlimit words: free-square maps
  unsigned long long* sqw;  // poolPages slots of 4 levels * hlimit: bit w = word w of that map row is not 0
  int sqwOn;                // sqw kept and used (rows of at most 64 words)
  int* maxRun;              // poolPages * hlimit
  int* meta;                // per page: wlimit, stride, usedW, usedH
  int* state;               // pages opened, next chart, status (0 done, 1 out of page slots, 2 error)
  unsigned* outPage;
  unsigned long long* outKey;
  int n, hlimit, maxStride, poolPages;
};

struct Group {
  unsigned count, gen;
  int job, pad;
  unsigned long long best[3];
};

__device__ __forceinline__ unsigned long long ld(const unsigned long long* p) { return __ldcg(p); }
__device__ __forceinline__ int ld(const int* p) { return __ldcg(p); }
// Search-time reads of the occupancy: through L1 when `l1` (the group barrier's fence makes the
// previous commit visible), else L2 only.
__device__ __forceinline__ unsigned long long ldo(const unsigned long long* p, bool l1) { return l1 ? *p : __ldcg(p); }
__device__ __forceinline__ int ldo(const int* p, bool l1) { return l1 ? *p : __ldcg(p); }
__device__ __forceinline__ unsigned long long vload(const unsigned long long* p) {
  return *(const volatile unsigned long long*)p;
}

// Barrier over the nb blocks of one group.
__device__ void groupSync(Group* g, int nb) {
  __syncthreads();
  if (nb > 1 && threadIdx.x == 0) {
    volatile unsigned* vgen = &g->gen;
    const unsigned gen = *vgen;
    __threadfence();
    if (atomicAdd(&g->count, 1u) == unsigned(nb - 1)) {
      atomicExch(&g->count, 0u);
      __threadfence();
      atomicAdd(&g->gen, 1u);
    } else {
      while (*vgen == gen) {
      }
    }
    __threadfence();
  }
  __syncthreads();
}

__device__ __forceinline__ unsigned long long makeKeyDev(int bottom, int x, int t) {
  return ((unsigned long long)(unsigned)bottom << 32) | ((unsigned long long)(unsigned)x << 8) |
         (unsigned long long)t;
}

// Free-run summary of a run of columns: length, free run at its start, at its end, longest.
struct Runs {
  int len, pre, suf, best;
};
__device__ __forceinline__ Runs combine(Runs a, Runs b) {
  if (a.len == 0) return b;
  if (b.len == 0) return a;
  Runs r;
  r.len = a.len + b.len;
  r.pre = a.pre == a.len ? a.len + b.pre : a.pre;
  r.suf = b.suf == b.len ? b.len + a.suf : b.suf;
  r.best = max(max(a.best, b.best), a.suf + b.pre);
  return r;
}
__device__ __forceinline__ Runs wordRuns(unsigned long long occ) {
  if (occ == 0) return Runs{64, 64, 64, 64};
  Runs r{64, __ffsll((long long)occ) - 1, __clzll((long long)occ), 0};
  unsigned long long f = ~occ;
  int best = 0;
  while (f) {
    const int tz = __ffsll((long long)f) - 1;
    f >>= tz;
    const int ones = __ffsll((long long)~f) - 1;  // f has a zero above its ones (occ != 0 somewhere)
    const int run = ones < 0 ? 64 - tz : ones;
    best = max(best, run);
    if (ones < 0) break;
    f >>= ones;
  }
  r.best = best;
  return r;
}


// Page word w of a commit-mask row (`words` words, placed at column x, xw = x >> 6, s = x & 63).
__device__ __forceinline__ unsigned long long maskPageWord(const unsigned long long* cbRow, int words, int w, int xw,
                                                           int s) {
  const int jj = w - xw;
  unsigned long long v = jj >= 0 && jj < words ? __ldg(cbRow + jj) << s : 0ull;
  if (s && jj >= 1 && jj - 1 < words) v |= __ldg(cbRow + jj - 1) >> (64 - s);
  return v;
}

// The commit that runs while the next chart searches (see placeKernel): its mask (commit bits
// cb, `words` per row) at page column x (xw = x >> 6, s = x & 63), rows [y0, y0 + h). The exact
// tests treat its bits as occupied whether or not its commit has reached the page yet.
struct Overlay {
  const unsigned long long* cb;
  int words, xw, s, y0, h;
  bool on;
};

// Occupied bits of page word w of a row: the page's, plus the overlay's row ovRow (or -1).
__device__ __forceinline__ unsigned long long occWord(const unsigned long long* row, int stride, int w, bool l1,
                                                      const Overlay& ov, int ovRow) {
  if (w >= stride) return ~0ull;
  unsigned long long v = ldo(row + w, l1);
  if (ovRow >= 0) v |= maskPageWord(ov.cb + (long long)ovRow * ov.words, ov.words, w, ov.xw, ov.s);
  return v;
}

// v & (bit i: page columns [p + i, p + i + len) of `row` all free), 1 <= len <= 64; columns past
// the row's stride count as occupied; ovRow >= 0: the overlay's row ovRow counts as occupied too.
__device__ __forceinline__ unsigned long long runFree(const unsigned long long* row, int stride, int p, int len,
                                                      unsigned long long v, bool l1, const Overlay& ov, int ovRow) {
  const int w0 = p >> 6, s = p & 63;
  const unsigned long long f0 = ~occWord(row, stride, w0, l1, ov, ovRow);
  const unsigned long long f1 = ~occWord(row, stride, w0 + 1, l1, ov, ovRow);
  unsigned long long lo = f0, hi = f1;
  if (s) {
    // Window bits up to 62 + len are read: the third word only when they reach it.
    const unsigned long long f2 = s + len >= 66 ? ~occWord(row, stride, w0 + 2, l1, ov, ovRow) : 0ull;
    lo = (f0 >> s) | (f1 << (64 - s));
    hi = (f1 >> s) | (f2 << (64 - s));
  }
  return v & erodeWindow(lo, hi, len);
}

// Exact test of the 64 placements x0 + i (bits of v) of a template whose top row is page row y,
// over its runs first, first + step, ...: the bits of v whose placement is free on those runs.
__device__ unsigned long long exactRuns(const unsigned long long* occ, int stride, int y, const unsigned long long* runs,
                                        int first, int n, int step, int x0, unsigned long long v, bool l1,
                                        const Overlay& ov) {
  // kBatch runs at a time: their page words are loaded together (independent loads in flight),
  // then tested; the columns of a run longer than 64 past its first 64 are tested one by one.
  constexpr int kBatch = 4;
  for (int ri = first; ri < n && v; ri += kBatch * step) {
    unsigned long long f[kBatch][3];
    int sh[kBatch], ln[kBatch];
#ifdef __CUDACC__
#pragma unroll
#endif
    for (int u = 0; u < kBatch; ++u) {
      const int rj = ri + u * step;
      ln[u] = 0;
      sh[u] = 0;
      f[u][0] = f[u][1] = f[u][2] = 0;
      if (rj < n) {
        const unsigned long long R = __ldg(runs + rj);
        const int r = int(R & 0xFFFFu), p = x0 + int((R >> 16) & 0xFFFFu), w0 = p >> 6;
        const unsigned long long* row = occ + (long long)(y + r) * stride;
        const int ovRow = ov.on && y + r >= ov.y0 && y + r < ov.y0 + ov.h ? y + r - ov.y0 : -1;
        ln[u] = int(R >> 32);
        sh[u] = p & 63;
        f[u][0] = ~occWord(row, stride, w0, l1, ov, ovRow);
        f[u][1] = ~occWord(row, stride, w0 + 1, l1, ov, ovRow);
        f[u][2] = ~occWord(row, stride, w0 + 2, l1, ov, ovRow);
      }
    }
#ifdef __CUDACC__
#pragma unroll
#endif
    for (int u = 0; u < kBatch; ++u) {
      if (!ln[u]) continue;
      unsigned long long lo = f[u][0], hi = f[u][1];
      if (sh[u]) {
        lo = (f[u][0] >> sh[u]) | (f[u][1] << (64 - sh[u]));
        hi = (f[u][1] >> sh[u]) | (f[u][2] << (64 - sh[u]));
      }
      v &= erodeWindow(lo, hi, min(64, ln[u]));
      if (ln[u] > 64 && v) {
        const unsigned long long R = __ldg(runs + ri + u * step);
        const int r = int(R & 0xFFFFu), a = int((R >> 16) & 0xFFFFu);
        const unsigned long long* row = occ + (long long)(y + r) * stride;
        const int ovRow = ov.on && y + r >= ov.y0 && y + r < ov.y0 + ov.h ? y + r - ov.y0 : -1;
        for (int c0 = 64; c0 < ln[u] && v; c0 += 64)
          v = runFree(row, stride, x0 + a + c0, min(64, ln[u] - c0), v, l1, ov, ovRow);
      }
    }
  }
  return v;
}

// Bits [col, col + 64) of a row of `stride` words (zero past the row).
__device__ __forceinline__ unsigned long long bits64(const unsigned long long* row, int stride, int col, bool l1) {
  const int i = col >> 6, sh = col & 63;
  const unsigned long long lo = i < stride ? ldo(row + i, l1) : 0ull;
  if (!sh) return lo;
  const unsigned long long hi = i + 1 < stride ? ldo(row + i + 1, l1) : 0ull;
  return (lo >> sh) | (hi << (64 - sh));
}

// Candidates among the 64 placements x0 + i of template m with its top row on page row y:
// the key row's longest run must be free there (and, for a large template, a few sampled runs
// too: each lane on its own word, independent loads); placements past xMax are dropped.
__device__ __forceinline__ unsigned long long wordCandidates(const unsigned long long* occ, int stride, int y,
                                                             const DevTmpl& m, const unsigned long long* runs,
                                                             bool laneExact, int x0, int xMax, bool l1,
                                                             const unsigned long long* sq, long long levelWords,
                                                             bool useSq) {
  unsigned long long c =
      runFree(occ + (long long)(y + m.keyRow) * stride, stride, x0 + m.keyOff, min(m.keyLen, 64), ~0ull, l1, Overlay{}, -1);
  const int lim = xMax - x0;
  if (lim < 63) c &= (1ull << (lim + 1)) - 1;
  if (useSq && m.sqLvl >= 0) {
    // The solid squares must land on free squares (independent loads, all issued at once).
    unsigned long long s = bits64(sq + m.sqLvl * levelWords + (long long)(y + m.sqY) * stride, stride, x0 + m.sqX, l1);
#ifdef __CUDACC__
#pragma unroll
#endif
    for (int q = 0; q < kGpuProbes; ++q)
      if (q < m.nprobes) {
        const int P = m.probe[q], pl = P & 3, px = (P >> 2) & 0x7FFF, py = P >> 17;
        s &= bits64(sq + pl * levelWords + (long long)(y + py) * stride, stride, x0 + px, l1);
      }
    c &= s;
  }
  if (!laneExact && c) {
#ifdef __CUDACC__
#pragma unroll
#endif
    for (int q = 0; q < kSampledRuns; ++q) {
      const unsigned long long R = __ldg(runs + (long long)q * (m.nruns - 1) / (kSampledRuns - 1));
      const int r = int(R & 0xFFFFu), a = int((R >> 16) & 0xFFFFu), len = int(R >> 32);
      c = runFree(occ + (long long)(y + r) * stride, stride, x0 + a, min(len, 64), c, l1, Overlay{}, -1);
    }
  }
  return c;
}

// Commits chart k's template ti at key `best` on page pi (every thread of the group takes part):
// one warp per mask row (then the row's longest free run), the free-square maps, the page's
// used extent and the chart's result. Reads only the commit mask and the rows it writes, so
// it may run while the next chart searches (the search's filters only see fewer bits set).
__device__ void commitChart(const DevJob& J, int k, int ti, int pi, unsigned long long best, long long slotWords,
                            int warpInG, int nwarps, int lane, bool leader) {
  const int hl = J.hlimit;
  // Commit: one warp per mask row; then the row's longest free run.
  const int x = int((best >> 8) & 0xFFFFFF);
  const DevTmpl m = J.tmpl[ti];
  const int y = int(best >> 32) - m.h;
  int* meta = J.meta + 4 * pi;
  const int stride = ld(meta + 1);
  unsigned long long* occ = J.occ + (long long)pi * slotWords;
  const unsigned long long* cb = J.bits + m.commitOff;
  const int xw = x >> 6, s = x & 63, last = (x + m.w - 1) >> 6, q = (stride + 31) >> 5;
  for (int r = warpInG; r < m.h; r += nwarps) {
    unsigned long long* row = occ + (long long)(y + r) * stride;
    Runs acc{0, 0, 0, 0};
    const int wEnd = min(stride, (lane + 1) * q);
    for (int wi = lane * q; wi < wEnd; ++wi) {
      unsigned long long v = ld(row + wi);
      if (wi >= xw && wi <= last) {
        const int jj = wi - xw;
        unsigned long long add = jj < m.words ? __ldg(cb + (long long)r * m.words + jj) << s : 0ull;
        if (s && jj >= 1 && jj - 1 < m.words) add |= __ldg(cb + (long long)r * m.words + jj - 1) >> (64 - s);
        if (add) {
          v |= add;
          __stcg(row + wi, v);
        }
      }
      acc = combine(acc, wordRuns(v));
    }
    for (int off = 1; off < 32; off <<= 1) {
      Runs o;
      o.len = __shfl_down_sync(0xffffffffu, acc.len, off);
      o.pre = __shfl_down_sync(0xffffffffu, acc.pre, off);
      o.suf = __shfl_down_sync(0xffffffffu, acc.suf, off);
      o.best = __shfl_down_sync(0xffffffffu, acc.best, off);
      if ((lane & (2 * off - 1)) == 0 && lane + off < 32) acc = combine(acc, o);
    }
    if (lane == 0) __stcg(J.maxRun + (long long)pi * hl + y + r, acc.best);
  }
  // Free-square maps: a square is no longer free when it meets a committed bit (the maps only
  // lose bits), from the commit mask alone (no read of the rows being written).
  {
    unsigned long long* sqp = J.sq + (long long)pi * 4 * slotWords;
    int y0[4], nR[4], w0[4], nWd[4];
    for (int l = 0; l < 4; ++l) {
      const int side = 4 << l;
      y0[l] = max(0, y - side + 1);
      nR[l] = min(hl, y + m.h) - y0[l];
      w0[l] = max(0, x - side + 1) >> 6;
      nWd[l] = min(stride - 1, last) - w0[l] + 1;
    }
    // One warp per (level, row), lanes over the row's words that the chart can reach; the row's
    // word mask (sqw) from the words' new values (the other words did not change).
    long long rowsSq = 0;
    for (int l = 0; l < 4; ++l) rowsSq += nR[l];
    for (long long task = warpInG; task < rowsSq; task += nwarps) {
      long long rem = task;
      int l = 0;
      while (rem >= nR[l]) rem -= nR[l], ++l;
      const int side = 4 << l, Y = y0[l] + int(rem), wLast = w0[l] + nWd[l] - 1;
      unsigned long long nonzero = 0;
      for (int w = w0[l] + lane; w <= wLast; w += 32) {
        unsigned long long lo = 0, hi = 0;
        const int r1 = min(m.h - 1, Y - y + side - 1);
        for (int r = max(0, Y - y); r <= r1; ++r) {
          const unsigned long long* cbRow = cb + (long long)r * m.words;
          lo |= maskPageWord(cbRow, m.words, w, xw, s);
          hi |= maskPageWord(cbRow, m.words, w + 1, xw, s);
        }
        unsigned long long* p = sqp + l * slotWords + (long long)Y * stride + w;
        unsigned long long nv = ld(p);
        if (lo | hi) {
          nv &= erodeWindow(~lo, ~hi, side);
          __stcg(p, nv);
        }
        if (nv && w < 64) nonzero |= 1ull << w;
      }
      if (J.sqwOn) {
        for (int off = 16; off; off >>= 1) nonzero |= __shfl_xor_sync(kFull, nonzero, off);
        if (lane == 0) {
          unsigned long long* mw = J.sqw + (long long)pi * 4 * hl + (long long)l * hl + Y;
          const unsigned long long range = (wLast >= 63 ? ~0ull : (2ull << wLast) - 1) & ~((1ull << w0[l]) - 1);
          __stcg(mw, (ld(mw) & ~range) | nonzero);
        }
      }
    }
  }
  if (leader) {
    __stcg(meta + 2, max(ld(meta + 2), x + m.w));
    __stcg(meta + 3, max(ld(meta + 3), y + m.h));
    J.outPage[k] = unsigned(pi);
    J.outKey[k] = best;
  }
}

__global__ void __launch_bounds__(kThreads, 2)
    placeKernel(const DevJob* jobs, int njobs, int blocksPerGroup, Group* groups, int* jobCounter) {
  const int nb = blocksPerGroup;
  Group* G = groups + blockIdx.x / nb;
  const int bInG = int(blockIdx.x) % nb;
  const int lane = int(threadIdx.x) & 31;
  const int warpsPerBlock = int(blockDim.x) / 32;
  const int warpInG = bInG * warpsPerBlock + int(threadIdx.x) / 32, nwarps = nb * warpsPerBlock;
  const int tid = bInG * int(blockDim.x) + int(threadIdx.x), nthreads = nb * int(blockDim.x);
  const bool leader = tid == 0;
  for (;;) {
    if (leader) {
      atomicExch(&G->job, atomicAdd(jobCounter, 1));
      for (int s = 0; s < 3; ++s) G->best[s] = kNone;
    }
    groupSync(G, nb);
    const int j = ld(&G->job);
    if (j >= njobs) return;
    const DevJob J = jobs[j];
    const bool l1 = (J.flags & 1) != 0, useSq = (J.flags & 2) == 0;
    // Exact tests by the warp (lanes over the runs, one candidate word at a time); flag 8: templates
    // of at most kLaneRuns runs tested by each lane on its own word (slower on the H100: 0.84 vs 0.78 s).
    const int laneRuns = (J.flags & 8) ? kLaneRuns : 0;
    const bool useSqw = J.sqwOn && useSq && (J.flags & 16) == 0;
    int npages = J.state[0];
    const int hl = J.hlimit;
    const long long slotWords = (long long)J.maxStride * hl;
    unsigned attempt = 0;
    unsigned long long nItems = 0, nPassed = 0, nWordTests = 0, cyclesSearch = 0, cyclesCommit = 0, nCharts = 0;
    unsigned long long nLaneTests = 0, nCandWords = 0, warpBusy = 0;
    const bool serialCommit = (J.flags & 4) != 0;
    int pend = -1, pendT = 0, pendPage = 0;  // the chart whose commit is pending (-1: none)
    unsigned long long pendKey = 0;
    int status = 0, k = J.state[1];
    for (; k < J.n && status == 0; ++k) {
      const int tb = J.chartTmpl[k], nt = J.chartTmpl[k + 1] - tb;
      int bmin = hl;
      for (int t = 0; t < nt; ++t) bmin = min(bmin, J.tmpl[tb + t].h);
      unsigned long long best = kNone;
      const long long tSearch = J.stats ? clock64() : 0;
      int pi = 0;
      for (;; ++pi) {
        if (pi == npages) {
          if (npages == J.poolPages) {
            status = 1;
            break;
          }
          const int wl = J.newPageW[k], st = (wl + 63) >> 6;
          unsigned long long* occ = J.occ + (long long)pi * slotWords;
          const unsigned long long edge = (wl & 63) ? ~0ull << (wl & 63) : 0ull;
          for (long long i = tid; i < (long long)hl * st; i += nthreads)
            __stcg(occ + i, (int(i % st) == st - 1) ? edge : 0ull);
          for (int y = tid; y < hl; y += nthreads) __stcg(J.maxRun + (long long)pi * hl + y, wl);
          // Free-square maps of an empty page: bit (x, y) of level l when x + side <= wl, y + side <= hl.
          unsigned long long* sqp = J.sq + (long long)pi * 4 * slotWords;
          for (long long i = tid; i < 4LL * hl * st; i += nthreads) {
            const int l = int(i / ((long long)hl * st)), rem = int(i % ((long long)hl * st)), y = rem / st, w = rem % st;
            const int side = 4 << l, last = wl - side - 64 * w;  // last free x in this word, relative
            unsigned long long v = 0;
            if (y + side <= hl && last >= 0) v = last >= 63 ? ~0ull : (2ull << last) - 1;
            __stcg(sqp + l * slotWords + (long long)y * st + w, v);
          }
          if (J.sqwOn)
            for (int i = tid; i < 4 * hl; i += nthreads) {
              const int l = i / hl, y = i % hl, side = 4 << l;
              unsigned long long v = 0;
              if (y + side <= hl && wl >= side) {
                const int lastW = (wl - side) >> 6;  // words 0..lastW have free squares
                v = lastW >= 63 ? ~0ull : (2ull << lastW) - 1;
              }
              __stcg(J.sqw + (long long)pi * 4 * hl + i, v);
            }
          if (leader) {
            int* m = J.meta + 4 * pi;
            __stcg(m + 0, wl);
            __stcg(m + 1, st);
            __stcg(m + 2, 0);
            __stcg(m + 3, 0);
          }
          ++npages;
          groupSync(G, nb);
        }
        const int* meta = J.meta + 4 * pi;
        const int wl = ld(meta + 0), stride = ld(meta + 1);
        const unsigned long long* occ = J.occ + (long long)pi * slotWords;
        const unsigned long long* sq = J.sq + (long long)pi * 4 * slotWords;
        const unsigned long long* sqwPage = J.sqw + (long long)pi * 4 * hl;
        const int* mr = J.maxRun + (long long)pi * hl;
        unsigned long long* slot = &G->best[attempt % 3];
        // The pending commit (the previous chart) runs in this phase, and the exact tests see its
        // bits through the overlay; the filters (row runs, free squares) may still miss them,
        // which only lets more candidates through to the exact tests.
        Overlay ov{};
        if (pend >= 0) {
          // The last warps commit: their items (the highest rows of each wave) matter least (flag 32:
          // the first warps).
          commitChart(J, pend, pendT, pendPage, pendKey, slotWords, (J.flags & 32) ? warpInG : nwarps - 1 - warpInG,
                      nwarps, lane, leader);
          if (pendPage == pi) {
            const DevTmpl pm = J.tmpl[pendT];
            const int px = int((pendKey >> 8) & 0xFFFFFF);
            ov = Overlay{J.bits + pm.commitOff, pm.words, px >> 6, px & 63, int(pendKey >> 32) - pm.h, pm.h, true};
          }
        }
        // Search: items (b, t) in increasing b, spread over the group's warps.
        const long long tPhase = J.stats ? clock64() : 0;
        const long long total = (long long)(hl - bmin + 1) * nt;
        for (long long i = warpInG; i < total; i += nwarps) {
          const int b = bmin + int(i / nt), t = int(i % nt);
          // The best key so far, the template, the row test's and the word masks' loads are
          // issued together (one round trip), then checked.
          const unsigned long long curLane = vload(slot);
          const DevTmpl m = J.tmpl[tb + t];
          const int y = b - m.h, xMax = wl - m.w;
          // Necessary: the page rows have free runs as long as the template rows' longest; the
          // lanes check 32 rows at once (every row of a short template; spread rows and the key
          // row of a tall one).
          bool ok = true;
          unsigned long long wm = ~0ull;  // lane's square: words W whose placements it allows
          if (y >= 0 && xMax >= 0) {
            if (lane < m.h) {
              const int r = m.h <= 32 ? lane : lane == 31 ? m.keyRow : int((long long)lane * (m.h - 1) / 30);
              ok = ldo(mr + y + r, l1) >= __ldg(J.rowLen + m.rowLenOff + r);
            }
            if (useSqw && m.sqLvl >= 0 && lane <= m.nprobes) {
              int lv = m.sqLvl, px = m.sqX, py = m.sqY;
              if (lane > 0) {
                const int P = m.probe[lane - 1];
                lv = P & 3, px = (P >> 2) & 0x7FFF, py = P >> 17;
              }
              const unsigned long long M = ldo(sqwPage + (long long)lv * hl + y + py, l1);
              const int d = px >> 6;
              wm = (M >> d) | (d + 1 < 64 ? M >> (d + 1) : 0ull);
            }
          }
          unsigned long long cur = __shfl_sync(kFull, curLane, 0);
          if (cur != kNone && int(cur >> 32) < b) break;
          if (y < 0 || xMax < 0) continue;
          ++nItems;
          if (__ballot_sync(kFull, !ok)) continue;
          ++nPassed;
          const unsigned long long* runs = J.runs + m.runOff;
          const bool laneExact = m.nruns <= laneRuns;
          const int nW = xMax / 64 + 1;
          bool done = false;
          // Candidate words (x0 = 64 W) in windows of 64 words: with the row word masks (sqw),
          // only the words where the solid squares can land on free squares.
          for (int base = 0; base < nW && !done; base += 64) {
            unsigned long long cand = nW - base >= 64 ? ~0ull : (1ull << (nW - base)) - 1;
            if (useSqw && m.sqLvl >= 0) {  // sqwOn: nW <= 64, one window
              for (int off = 16; off; off >>= 1) wm &= __shfl_xor_sync(kFull, wm, off);
              cand &= wm;
            }
            nCandWords += (unsigned long long)__popcll(cand);
            // Rounds of up to 32 candidate words, in increasing order: lane i takes the i-th.
            for (unsigned long long rest = cand; rest && !done;) {
              if (makeKeyDev(b, 64 * (base + __ffsll((long long)rest) - 1), t) >= cur) {
                done = true;
                break;
              }
              unsigned long long mine = rest;
              for (int q = 0; q < lane && mine; ++q) mine &= mine - 1;
              const int W = mine ? base + __ffsll((long long)mine) - 1 : -1;
              const int Wlast = __shfl_sync(kFull, W, 31);
              rest = Wlast < 0 ? 0ull : rest & ~((2ull << (Wlast - base)) - 1);
              const int x0 = 64 * W;
              unsigned long long c =
                  W >= 0 ? wordCandidates(occ, stride, y, m, runs, laneExact, x0, xMax, l1, sq, slotWords, useSq) : 0ull;
              nLaneTests += c != 0;
              // A small template: every run, exactly, by each lane on its own word.
              if (laneExact && c) c = exactRuns(occ, stride, y, runs, 0, m.nruns, 1, x0, c, l1, ov);
              const unsigned ballot = __ballot_sync(kFull, c != 0);
              if (laneExact) {
                if (ballot) {
                  const int src = __ffs(int(ballot)) - 1;
                  const unsigned long long cs = __shfl_sync(kFull, c, src);
                  const int ws = __shfl_sync(kFull, W, src);
                  const unsigned long long key = makeKeyDev(b, 64 * ws + __ffsll((long long)cs) - 1, t);
                  if (lane == 0 && key < cur) atomicMin(slot, key);
                  done = true;
                }
                continue;
              }
              // A large template: the warp tests one word at a time, lanes over the runs.
              for (unsigned rb = ballot; rb; rb &= rb - 1) {
                const int src = __ffs(int(rb)) - 1, xw = 64 * __shfl_sync(kFull, W, src);
                cur = __shfl_sync(kFull, vload(slot), 0);
                if (makeKeyDev(b, xw, t) >= cur) {
                  done = true;
                  break;
                }
                ++nWordTests;
                unsigned long long v = __shfl_sync(kFull, c, src);
                v = exactRuns(occ, stride, y, runs, lane, m.nruns, 32, xw, v, l1, ov);
                for (int off = 16; off; off >>= 1) v &= __shfl_xor_sync(kFull, v, off);
                if (v) {
                  if (lane == 0) atomicMin(slot, makeKeyDev(b, xw + __ffsll((long long)v) - 1, t));
                  done = true;
                  break;
                }
              }
            }
          }
        }
        if (J.stats) warpBusy += (unsigned long long)(clock64() - tPhase);
        groupSync(G, nb);
        pend = -1;  // committed in this phase
        best = vload(slot);
        if (leader) G->best[(attempt + 2) % 3] = kNone;
        ++attempt;
        if (best != kNone) break;
        if (pi == npages - 1 && ld(meta + 2) == 0) {
          status = 2;  // does not fit an empty page (internal error)
          break;
        }
      }
      if (status) break;
      const long long tCommit = J.stats ? clock64() : 0;
      cyclesSearch += (unsigned long long)(tCommit - tSearch);
      ++nCharts;
      // Chart k's commit runs during chart k + 1's first search phase (one barrier per chart);
      // flag 4: commit now, behind its own barrier (the two-barrier loop, for comparison).
      pend = k, pendT = tb + int(best & 0xFF), pendPage = pi, pendKey = best;
      if (serialCommit) {
        commitChart(J, pend, pendT, pendPage, pendKey, slotWords, warpInG, nwarps, lane, leader);
        pend = -1;
        groupSync(G, nb);
        if (J.stats) cyclesCommit += (unsigned long long)(clock64() - tCommit);
      }
    }
    if (pend >= 0) {
      commitChart(J, pend, pendT, pendPage, pendKey, slotWords, warpInG, nwarps, lane, leader);
      pend = -1;
      groupSync(G, nb);
    }
    if (J.stats) {
      atomicAdd(J.stats + kLaneTests, nLaneTests);
      if (lane == 0) {
        atomicAdd(J.stats + kItems, nItems);
        atomicAdd(J.stats + kItemsPassed, nPassed);
        atomicAdd(J.stats + kWordTests, nWordTests);
        atomicAdd(J.stats + kCandWords, nCandWords);
        atomicAdd(J.stats + kWarpBusy, warpBusy);
      }
      if (leader) {
        atomicAdd(J.stats + kCyclesSearch, cyclesSearch);
        atomicAdd(J.stats + kCyclesCommit, cyclesCommit);
        atomicAdd(J.stats + kCharts, nCharts);
      }
    }
    if (leader) {
      J.state[0] = npages;
      J.state[1] = k;
      J.state[2] = status;
    }
    groupSync(G, nb);
  }
}

struct DevBuffers {
  DevTmpl* tmpl = nullptr;
  unsigned long long* runs = nullptr;
  int* rowLen = nullptr;
  int* chartTmpl = nullptr;
  unsigned long long* bits = nullptr;
  int* newPageW = nullptr;
  unsigned long long* occ = nullptr;
  unsigned long long* sq = nullptr;
  unsigned long long* sqw = nullptr;
  int* maxRun = nullptr;
  int* meta = nullptr;
  int* state = nullptr;
  unsigned* outPage = nullptr;
  unsigned long long* outKey = nullptr;
  void release() {
    cudaFree(tmpl);
    cudaFree(runs);
    cudaFree(rowLen);
    cudaFree(chartTmpl);
    cudaFree(bits);
    cudaFree(newPageW);
    cudaFree(occ);
    cudaFree(sq);
    cudaFree(sqw);
    cudaFree(maxRun);
    cudaFree(meta);
    cudaFree(state);
    cudaFree(outPage);
    cudaFree(outKey);
    *this = DevBuffers{};
  }
};

struct Checker {
  std::string err;
  bool operator()(cudaError_t e, const char* what) {
    if (e == cudaSuccess) return true;
    if (err.empty()) err = std::string(what) + ": " + cudaGetErrorString(e);
    return false;
  }
};

template <class T>
bool upload(Checker& ck, T*& dst, const T* src, std::size_t n) {
  if (!ck(cudaMalloc(&dst, std::max<std::size_t>(1, n) * sizeof(T)), "cudaMalloc")) return false;
  return n == 0 || ck(cudaMemcpy(dst, src, n * sizeof(T), cudaMemcpyHostToDevice), "upload");
}

// The search's view of a job's templates: row runs (Mask::runs, from the host), each row's
// longest run, the solid squares (see DevTmpl).
void searchTemplates(const GpuJob& J, std::vector<DevTmpl>& out, std::vector<int>& rowLen) {
  out.clear();
  rowLen.clear();
  for (const GpuTemplate& g : J.tmpl) {
    DevTmpl d{};
    d.w = g.w, d.h = g.h, d.words = g.words, d.keyRow = g.keyRow, d.keyOff = g.keyOff, d.keyLen = g.keyLen;
    d.commitOff = g.commitOff;
    d.runOff = g.runOff;
    d.nruns = g.nruns;
    d.rowLenOff = (long long)rowLen.size();
    rowLen.resize(rowLen.size() + std::size_t(g.h), 0);
    int* rl = rowLen.data() + d.rowLenOff;
    for (int k = 0; k < g.nruns; ++k) {
      const unsigned long long R = J.runs[std::size_t(g.runOff + k)];
      const int r = int(R & 0xFFFFu), len = int(R >> 32);
      rl[r] = std::max(rl[r], len);
    }
    d.sqLvl = -1;
    if (g.sq) {
      d.sqLvl = 0;
      while ((4 << d.sqLvl) < g.sq) ++d.sqLvl;
      d.sqX = g.sqX, d.sqY = g.sqY;
      d.nprobes = std::min(g.nprobes, kGpuProbes);
      for (int q = 0; q < d.nprobes; ++q) d.probe[q] = g.probe[q][0] | g.probe[q][1] << 2 | g.probe[q][2] << 17;
    }
    out.push_back(d);
  }
}

bool statsWanted() {
  static const bool on = [] {
    const char* e = std::getenv("CITYLOD_PACK_CUDA_STATS");  // diagnostics only
    return e && *e && *e != '0';
  }();
  return on;
}

}  // namespace

std::string cudaPlace(std::vector<GpuJob*>& jobs) {
  if (!cudaDevicePresent()) return "no CUDA device";
  const auto tStart = std::chrono::steady_clock::now();
  double kernelSeconds = 0;
  Checker ck;
  int dev = 0, sms = 0, coop = 0, bps = 0;
  if (!ck(cudaGetDevice(&dev), "cudaGetDevice") ||
      !ck(cudaDeviceGetAttribute(&sms, cudaDevAttrMultiProcessorCount, dev), "attribute") ||
      !ck(cudaDeviceGetAttribute(&coop, cudaDevAttrCooperativeLaunch, dev), "attribute") ||
      !ck(cudaOccupancyMaxActiveBlocksPerMultiprocessor(&bps, placeKernel, kThreads, 0), "occupancy"))
    return ck.err;
  bps = std::max(1, std::min(bps, 2));
  static const int blocksEnv = [] {
    const char* e = std::getenv("CITYLOD_PACK_CUDA_BLOCKS");  // tuning only: results do not depend on it
    return e ? std::atoi(e) : 0;
  }();
  // One block per SM by default (measured on the H100, largest set: 132 blocks 0.84 s, 264 blocks
  // 1.15 s): fewer warps overshoot the winner's row, and the group barrier is cheaper.
  int gridMax = sms;
  if (blocksEnv > 0) gridMax = std::min(sms * bps, blocksEnv);

  std::vector<DevBuffers> buf(jobs.size());
  std::vector<DevJob> dj(jobs.size());
  unsigned long long* stats = nullptr;
  auto cleanup = [&] {
    for (auto& b : buf) b.release();
    cudaFree(stats);
    stats = nullptr;
  };
  if (statsWanted() && (!ck(cudaMalloc(&stats, kStatCount * sizeof(unsigned long long)), "cudaMalloc") ||
                        !ck(cudaMemset(stats, 0, kStatCount * sizeof(unsigned long long)), "memset"))) {
    cleanup();
    return ck.err;
  }
  for (std::size_t i = 0; i < jobs.size(); ++i) {
    GpuJob& J = *jobs[i];
    DevBuffers& B = buf[i];
    const int n = int(J.newPageW.size());
    int maxW = 64;
    for (int w : J.newPageW) maxW = std::max(maxW, w);
    const int maxStride = (maxW + 63) / 64;
    double box = 0;
    for (int k = 0; k < n; ++k) box += double(J.tmpl[std::size_t(J.chartTmpl[k])].w) * J.tmpl[std::size_t(J.chartTmpl[k])].h;
    const double first = n ? double(J.newPageW[0]) * J.hlimit : 1;
    static const int poolEnv = [] {
      const char* e = std::getenv("CITYLOD_PACK_CUDA_PAGES");  // first page slots per set (tuning/tests only)
      return e ? std::atoi(e) : 0;
    }();
    const int pool = poolEnv > 0 ? poolEnv : std::max(1, std::min(n, 1 + int(box / (0.5 * first))));
    std::vector<DevTmpl> dt;
    std::vector<int> rowLen;
    searchTemplates(J, dt, rowLen);
    if (!upload(ck, B.tmpl, dt.data(), dt.size()) || !upload(ck, B.runs, reinterpret_cast<const unsigned long long*>(J.runs.data()), J.runs.size()) ||
        !upload(ck, B.rowLen, rowLen.data(), rowLen.size()) ||
        !upload(ck, B.chartTmpl, J.chartTmpl.data(), J.chartTmpl.size()) ||
        !upload(ck, B.bits, reinterpret_cast<const unsigned long long*>(J.bits.data()), J.bits.size()) ||
        !upload(ck, B.newPageW, J.newPageW.data(), J.newPageW.size()) ||
        !ck(cudaMalloc(&B.occ, std::size_t(pool) * maxStride * J.hlimit * 8), "cudaMalloc pages") ||
        !ck(cudaMalloc(&B.sq, std::size_t(pool) * 4 * maxStride * J.hlimit * 8), "cudaMalloc pages") ||
        !ck(cudaMalloc(&B.sqw, std::size_t(pool) * 4 * J.hlimit * 8), "cudaMalloc pages") ||
        !ck(cudaMalloc(&B.maxRun, std::size_t(pool) * J.hlimit * 4), "cudaMalloc pages") ||
        !ck(cudaMalloc(&B.meta, std::size_t(pool) * 16), "cudaMalloc pages") ||
        !ck(cudaMalloc(&B.state, 16), "cudaMalloc") || !ck(cudaMemset(B.state, 0, 16), "memset") ||
        !ck(cudaMalloc(&B.outPage, std::max(1, n) * sizeof(unsigned)), "cudaMalloc") ||
        !ck(cudaMalloc(&B.outKey, std::max(1, n) * sizeof(unsigned long long)), "cudaMalloc")) {
      cleanup();
      return ck.err;
    }
    static const int flagsEnv = [] {
      const char* e = std::getenv("CITYLOD_PACK_CUDA_FLAGS");  // tuning only: results do not depend on it
      return e ? std::atoi(e) : 0;
    }();
    dj[i] = DevJob{B.tmpl, B.runs, B.rowLen, stats, flagsEnv, B.chartTmpl, B.bits, B.newPageW, B.occ, B.sq, B.sqw, maxStride <= 64 ? 1 : 0, B.maxRun, B.meta, B.state,
                   B.outPage, B.outKey, n, J.hlimit, maxStride, pool};
  }
  DevJob* djDev = nullptr;
  Group* groups = nullptr;
  int* counter = nullptr;
  auto cleanupAll = [&] {
    cleanup();
    cudaFree(djDev);
    cudaFree(groups);
    cudaFree(counter);
  };
  if (!ck(cudaMalloc(&djDev, std::max<std::size_t>(1, dj.size()) * sizeof(DevJob)), "cudaMalloc") ||
      !ck(cudaMalloc(&groups, std::size_t(gridMax) * sizeof(Group)), "cudaMalloc") ||
      !ck(cudaMalloc(&counter, sizeof(int)), "cudaMalloc")) {
    cleanupAll();
    return ck.err;
  }
  std::vector<int> pending(jobs.size());
  for (std::size_t i = 0; i < jobs.size(); ++i) pending[i] = int(i);
  while (!pending.empty()) {
    std::vector<DevJob> launch;
    for (int i : pending) launch.push_back(dj[std::size_t(i)]);
    int njobs = int(launch.size());
    int perGroup = std::max(1, gridMax / njobs);
    const int ngroups = std::max(1, gridMax / perGroup);
    const int grid = ngroups * perGroup;
    if (!ck(cudaMemcpy(djDev, launch.data(), launch.size() * sizeof(DevJob), cudaMemcpyHostToDevice), "upload") ||
        !ck(cudaMemset(groups, 0, std::size_t(ngroups) * sizeof(Group)), "memset") ||
        !ck(cudaMemset(counter, 0, sizeof(int)), "memset")) {
      cleanupAll();
      return ck.err;
    }
    void* args[] = {&djDev, &njobs, &perGroup, &groups, &counter};
    const cudaError_t le = coop ? cudaLaunchCooperativeKernel((const void*)placeKernel, dim3(unsigned(grid)),
                                                              dim3(kThreads), args, 0, nullptr)
                                : cudaLaunchKernel((const void*)placeKernel, dim3(unsigned(grid)), dim3(kThreads),
                                                   args, 0, nullptr);
    const auto tLaunch = std::chrono::steady_clock::now();
    if (!ck(le, "placeKernel launch") || !ck(cudaDeviceSynchronize(), "placeKernel")) {
      cleanupAll();
      return ck.err;
    }
    kernelSeconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - tLaunch).count();
    std::vector<int> again;
    for (int i : pending) {
      int st[4] = {};
      DevBuffers& B = buf[std::size_t(i)];
      DevJob& D = dj[std::size_t(i)];
      if (!ck(cudaMemcpy(st, B.state, 16, cudaMemcpyDeviceToHost), "download")) {
        cleanupAll();
        return ck.err;
      }
      if (st[2] == 2) {
        cleanupAll();
        return "a chart does not fit an empty page (internal error)";
      }
      if (st[2] != 1) continue;
      // Out of page slots: double them, keep the pages so far, and resume at chart st[1].
      const int pool = D.poolPages * 2;
      unsigned long long *occ = nullptr, *sqm = nullptr, *sqw = nullptr;
      int *mr = nullptr, *meta = nullptr;
      const std::size_t slot = std::size_t(D.maxStride) * D.hlimit;
      if (!ck(cudaMalloc(&occ, std::size_t(pool) * slot * 8), "cudaMalloc pages") ||
          !ck(cudaMalloc(&sqm, std::size_t(pool) * 4 * slot * 8), "cudaMalloc pages") ||
          !ck(cudaMalloc(&sqw, std::size_t(pool) * 4 * D.hlimit * 8), "cudaMalloc pages") ||
          !ck(cudaMalloc(&mr, std::size_t(pool) * D.hlimit * 4), "cudaMalloc pages") ||
          !ck(cudaMalloc(&meta, std::size_t(pool) * 16), "cudaMalloc pages") ||
          !ck(cudaMemcpy(occ, B.occ, std::size_t(D.poolPages) * slot * 8, cudaMemcpyDeviceToDevice), "copy") ||
          !ck(cudaMemcpy(sqm, B.sq, std::size_t(D.poolPages) * 4 * slot * 8, cudaMemcpyDeviceToDevice), "copy") ||
          !ck(cudaMemcpy(sqw, B.sqw, std::size_t(D.poolPages) * 4 * D.hlimit * 8, cudaMemcpyDeviceToDevice), "copy") ||
          !ck(cudaMemcpy(mr, B.maxRun, std::size_t(D.poolPages) * D.hlimit * 4, cudaMemcpyDeviceToDevice), "copy") ||
          !ck(cudaMemcpy(meta, B.meta, std::size_t(D.poolPages) * 16, cudaMemcpyDeviceToDevice), "copy") ||
          !ck(cudaMemset(B.state + 2, 0, 4), "memset")) {
        cudaFree(occ);
        cudaFree(sqm);
        cudaFree(sqw);
        cudaFree(mr);
        cudaFree(meta);
        cleanupAll();
        return ck.err;
      }
      cudaFree(B.occ);
      cudaFree(B.sq);
      cudaFree(B.sqw);
      cudaFree(B.maxRun);
      cudaFree(B.meta);
      B.occ = D.occ = occ;
      B.sq = D.sq = sqm;
      B.sqw = D.sqw = sqw;
      B.maxRun = D.maxRun = mr;
      B.meta = D.meta = meta;
      D.poolPages = pool;
      again.push_back(i);
    }
    pending.swap(again);
  }
  for (std::size_t i = 0; i < jobs.size(); ++i) {
    GpuJob& J = *jobs[i];
    DevBuffers& B = buf[i];
    const std::size_t n = J.newPageW.size();
    int st[4] = {};
    J.page.assign(n, 0);
    J.key.assign(n, 0);
    if (!ck(cudaMemcpy(st, B.state, 16, cudaMemcpyDeviceToHost), "download") ||
        (n && !ck(cudaMemcpy(J.page.data(), B.outPage, n * 4, cudaMemcpyDeviceToHost), "download")) ||
        (n && !ck(cudaMemcpy(J.key.data(), B.outKey, n * 8, cudaMemcpyDeviceToHost), "download"))) {
      cleanupAll();
      return ck.err;
    }
    std::vector<int> meta(std::size_t(st[0]) * 4);
    if (st[0] && !ck(cudaMemcpy(meta.data(), B.meta, meta.size() * 4, cudaMemcpyDeviceToHost), "download")) {
      cleanupAll();
      return ck.err;
    }
    J.pages.clear();
    for (int p = 0; p < st[0]; ++p) J.pages.push_back({meta[std::size_t(p) * 4], meta[std::size_t(p) * 4 + 2], meta[std::size_t(p) * 4 + 3]});
  }
  if (stats) {
    unsigned long long c[kStatCount] = {};
    if (ck(cudaMemcpy(c, stats, sizeof(c), cudaMemcpyDeviceToHost), "download")) {
      const double n = c[kCharts] ? double(c[kCharts]) : 1.0;
      std::fprintf(stderr,
                   "pack cuda stats: %zu sets on %d blocks, %llu charts placed; per chart: %.0f items, %.0f past the "
                   "row test, %.0f candidate words, %.0f lane words past the filters, %.1f word tests (warp exact), %.0f search + %.0f commit cycles (group leader), "
                   "%.0f search cycles per warp (mean); cudaPlace %.3f s, of it kernel %.3f s\n",
                   jobs.size(), gridMax, c[kCharts], double(c[kItems]) / n, double(c[kItemsPassed]) / n,
                   double(c[kCandWords]) / n, double(c[kLaneTests]) / n, double(c[kWordTests]) / n, double(c[kCyclesSearch]) / n, double(c[kCyclesCommit]) / n,
                   double(c[kWarpBusy]) / n / (double(gridMax) * (kThreads / 32)),
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - tStart).count(), kernelSeconds);
    }
  }
  cleanupAll();
  return {};
}

bool cudaDevicePresent() {
  static const bool present = [] {
    int n = 0;
    return cudaGetDeviceCount(&n) == cudaSuccess && n > 0;
  }();
  return present;
}

}  // namespace citylod::pack::detail
