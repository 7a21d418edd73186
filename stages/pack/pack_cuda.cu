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
// the commit, and both are necessary conditions (commits only clear free bits). With flags
// 262144 / 524288 a phase also searches the next one or two charts on the same state; each stands
// when the earlier charts of the phase stood and its box misses their commits (a commit only
// removes candidates), so one barrier may resolve up to three charts (see placeKernel).
//
// The charts' templates are made on the device too (cudaPrepare, prepKernel: one block per chart,
// the same raster, dilation, rotations, key runs, row runs and solid squares as pack.cpp's
// prepare(), bit for bit) and stay there for the placement kernel.
#include <cuda_runtime.h>

#include <algorithm>
#include <cmath>
#ifndef __CUDACC__
#include <map>
#include <mutex>
#endif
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
constexpr int kFirstRound = 4;
// The search variants on by default (DevJob::flags; CITYLOD_PACK_CUDA_FLAGS replaces the whole value).
// Measured on the H100 (RESULTS.md, seventh session): 1024 | 8192 | 262144 (two charts a phase)
// 0.362 s against 0.450 s for 1024 | 8192 (the sixth session's default), placements equal.
constexpr int kDefaultFlags = 1024 | 8192 | 262144;
constexpr int kMaxPhase = 3;   // charts one search phase may resolve (flags 262144, 524288)
constexpr int kTmplBufs = 16;  // per-block template buffers, by chart % 16 (pending, searched, next)
constexpr int kSurvWords = 512;  // pre-filtered items per chart at most 32 * kSurvWords (16 per lane)   // candidate words the lanes take in an item's first round (then 32 a round)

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

#ifndef __CUDACC__
// Host emulation (tests/pack/cuda_emu): a block's shared scratch, one buffer per emulated block.
template <class T>
T* emuBlockShared(std::size_t n) {
  static std::mutex mu;
  static std::map<const void*, std::vector<unsigned char>> bufs;
  std::lock_guard<std::mutex> l(mu);
  std::vector<unsigned char>& b = bufs[emuBlock];
  if (b.size() < n * sizeof(T)) b.resize(n * sizeof(T));
  return reinterpret_cast<T*>(b.data());
}
template <class T>
T __shfl_up_sync(unsigned, T v, int off) {
  const int l = int(threadIdx.x % 32);
  return emuShfl(v, l >= off ? l - off : l);
}
inline int __popc(unsigned v) { return __builtin_popcount(v); }
#endif

// Optional counters (CITYLOD_PACK_CUDA_STATS=1): where the placement loop spends its time.
enum Stat { kItems, kItemsPassed, kWordTests, kCyclesSearch, kCyclesCommit, kCharts, kLaneTests, kCandWords, kWarpBusy,
            kPhaseMax, kCommitBusy, kPhases, kCycHead, kCycCand, kCycExact, kCommitMax, kItemMax, kItemsMax,
            kPairTries, kPairHits, kDecile0, kStatCount = kDecile0 + 20 };  // kDecile0 + 2d: leader cycles / charts of chart decile d

struct DevJob {
  const DevTmpl* tmpl;
  const unsigned long long* runs;
  const int* rowLen;
  unsigned long long* stats;  // kStatCount counters or null
  int flags;                  // tuning (CITYLOD_PACK_CUDA_FLAGS): 1 = exact tests read through L1, 2 = no square
                              // filter, 4 = commit behind its own barrier, 8 = lane-exact tests, 16 = no
                              // row word masks, 32 = commit on the first warps, 64 = first round of 32
                              // candidate words, 128 = filters read L2, 256 = no usedH bound, 512 = the
                              // next chart's pre-filter, 1024 = the best key re-read every round of
                              // candidate words, 2048 = items taken from a counter (dynamic), 4096 = the best
                              // key's re-read before a warp word test overlapped with the test, 8192 = first
                              // round of 32 words in rows below the used height (with 65536: 16), 131072 = grouped
                              // word tests, 262144 = two charts a phase, 524288 = three (none changes the placements)
  const int* chartTmpl;  // per chart: first template, templates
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
  unsigned* surv;  // 2 x kSurvWords: per chart parity, the items past the pre-filter (bit per item)
};

// One lane's loads for an item's head (placeKernel): the best keys of the phase's charts, a page
// row's longest free run and the template row's it must hold, a free-square row word mask.
struct HeadLoads {
  unsigned long long cur[3] = {~0ull, ~0ull, ~0ull};
  int run = 1, need = 0;
  unsigned long long sqw = ~0ull;
};

struct Group {
  unsigned count, gen;
  int job, pad;
  unsigned long long best[3];
  unsigned long long bestS[kMaxPhase - 1][3];  // flags 262144 / 524288: the further charts' best keys, as best
  unsigned next[3];          // flag 2048: the phase's next item (past the first wave), by phase parity as best
  unsigned long long phaseMax[3], commitMax[3], itemMax[3], itemsMax[3];  // counters: the phase's longest warp, longest commit (cycles)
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
// The runs of a whole row from each lane's runs of its words (lanes in word order): a tree of
// combines over the warp; lane 0 holds the result.
__device__ __forceinline__ Runs warpCombineRuns(Runs acc, int lane) {
  for (int off = 1; off < 32; off <<= 1) {
    Runs o;
    o.len = __shfl_down_sync(0xffffffffu, acc.len, off);
    o.pre = __shfl_down_sync(0xffffffffu, acc.pre, off);
    o.suf = __shfl_down_sync(0xffffffffu, acc.suf, off);
    o.best = __shfl_down_sync(0xffffffffu, acc.best, off);
    if ((lane & (2 * off - 1)) == 0 && lane + off < 32) acc = combine(acc, o);
  }
  return acc;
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

// The commits that run while the next chart searches (see placeKernel; up to kMaxPhase when the
// phase before resolved several charts, flags 262144 / 524288): each one's mask (commit bits cb, `words` per row)
// at page column x (xw = x >> 6, s = x & 63), rows [y0, y0 + h). The exact tests treat their bits as
// occupied whether or not the commit has reached the page yet.
struct Overlay {
  const unsigned long long* cb[kMaxPhase];
  int words[kMaxPhase], xw[kMaxPhase], s[kMaxPhase], y0[kMaxPhase], h[kMaxPhase];
  int n;  // entries in use
};
__device__ __forceinline__ void overlayAdd(Overlay& ov, const unsigned long long* cb, int words, int x, int y0, int h) {
  const int e = ov.n++;
  ov.cb[e] = cb, ov.words[e] = words, ov.xw[e] = x >> 6, ov.s[e] = x & 63, ov.y0[e] = y0, ov.h[e] = h;
}

// Occupied bits of page word w of page row Y: the page's, plus the overlays' (Y = -1: none).
__device__ __forceinline__ unsigned long long occWord(const unsigned long long* row, int stride, int w, bool l1,
                                                      const Overlay& ov, int Y) {
  if (w >= stride) return ~0ull;
  unsigned long long v = ldo(row + w, l1);
  if (Y >= 0)
    for (int e = 0; e < ov.n; ++e) {
      const int r = Y - ov.y0[e];
      if (r >= 0 && r < ov.h[e]) v |= maskPageWord(ov.cb[e] + (long long)r * ov.words[e], ov.words[e], w, ov.xw[e], ov.s[e]);
    }
  return v;
}

// v & (bit i: page columns [p + i, p + i + len) of `row` all free), 1 <= len <= 64; columns past
// the row's stride count as occupied; ovRow >= 0 (the page row): the overlays' bits count as occupied too.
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
        const int ovRow = ov.n ? y + r : -1;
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
        const int ovRow = ov.n ? y + r : -1;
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
// Warps a commit of template m with its top row on page row y keeps busy (commitChart's tasks).
__device__ __forceinline__ int commitTasks(const DevTmpl& m, int y, int hl) {
  int rowsSq = 0;
  for (int l = 0; l < 4; ++l) rowsSq += min(hl, y + m.h) - max(0, y - (4 << l) + 1);
  return max(m.h, rowsSq);
}

// Free-square map word p (page word w of a row of level side 4 << l, old value `old`) after a
// commit whose bits in page words w, w + 1 of the rows the squares reach are lo, hi: the squares
// starting in word w that meet a committed bit are cleared (stored only when the commit reaches
// the word); bit w of `nonzero` (w < 64) set when the word keeps a free square.
__device__ __forceinline__ void sqWordCommit(unsigned long long* p, unsigned long long old, unsigned long long lo,
                                             unsigned long long hi, int side, int w, unsigned long long& nonzero) {
  unsigned long long nv = old;
  if (lo | hi) {
    nv &= erodeWindow(~lo, ~hi, side);
    __stcg(p, nv);
  }
  if (nv && w < 64) nonzero |= 1ull << w;
}

// The words of a free-square row that still hold a free square after a commit (`nonzero`, one
// bit per word, each lane its own words) merged over the warp into the row's word mask `mw`:
// bits wFirst..wLast replaced, the others kept from `oldMask`.
__device__ __forceinline__ void sqwMaskCommit(unsigned long long* mw, unsigned long long oldMask,
                                              unsigned long long nonzero, int wFirst, int wLast, int lane) {
  for (int off = 16; off; off >>= 1) nonzero |= __shfl_xor_sync(kFull, nonzero, off);
  if (lane == 0) {
    const unsigned long long range = (wLast >= 63 ? ~0ull : (2ull << wLast) - 1) & ~((1ull << wFirst) - 1);
    __stcg(mw, (oldMask & ~range) | nonzero);
  }
}
// OR of a word pair over each group of lpw lanes (lpw a power of two).
__device__ __forceinline__ void groupOr(unsigned long long& lo, unsigned long long& hi, int lpw) {
  for (int off = 1; off < lpw; off <<= 1) {
    lo |= __shfl_xor_sync(kFull, lo, off);
    hi |= __shfl_xor_sync(kFull, hi, off);
  }
}

// m: the chart's template (shared memory), stride: page pi's row words. oldSq (flag 32768): the
// free-square maps' update with lanes over words only (the rows of each word one by one).
__device__ void commitChart(const DevJob& J, int k, const DevTmpl& m, int pi, unsigned long long best,
                            long long slotWords, int stride, int warpInG, int nwarps, int lane, bool leader,
                            bool oldSq) {
  const int hl = J.hlimit;
  // Commit: one warp per mask row; then the row's longest free run.
  const int x = int((best >> 8) & 0xFFFFFF);
  const int y = int(best >> 32) - m.h;
  int* meta = J.meta + 4 * pi;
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
    acc = warpCombineRuns(acc, lane);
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
      if (!oldSq) {
        // Lanes in groups of lpw (a power of 2) per word: group lanes take the mask rows in turn
        // (independent loads), an OR over the group; the word's old value loaded first.
        const int nw = wLast - w0[l] + 1;
        int lpw = 1;
        while (lpw < 32 && lpw * 2 * nw <= 32) lpw *= 2;
        const int g = lane & (lpw - 1), wi = lane / lpw, r0 = max(0, Y - y), r1 = min(m.h - 1, Y - y + side - 1);
        unsigned long long* mw = J.sqw + (long long)pi * 4 * hl + (long long)l * hl + Y;
        const unsigned long long oldMask = J.sqwOn && lane == 0 ? ld(mw) : 0ull;
        for (int wb = w0[l]; wb <= wLast; wb += 32 / lpw) {
          const int w = wb + wi;
          const bool mine = w <= wLast;
          unsigned long long* p = sqp + l * slotWords + (long long)Y * stride + w;
          const unsigned long long old = mine && g == 0 ? ld(p) : 0ull;
          unsigned long long lo = 0, hi = 0;
          if (mine) {
#ifdef __CUDACC__
#pragma unroll 4
#endif
            for (int r = r0 + g; r <= r1; r += lpw) {
              const unsigned long long* cbRow = cb + (long long)r * m.words;
              lo |= maskPageWord(cbRow, m.words, w, xw, s);
              hi |= maskPageWord(cbRow, m.words, w + 1, xw, s);
            }
          }
          groupOr(lo, hi, lpw);
          if (mine && g == 0) sqWordCommit(p, old, lo, hi, side, w, nonzero);
        }
        if (J.sqwOn) sqwMaskCommit(mw, oldMask, nonzero, w0[l], wLast, lane);
        continue;
      }
      for (int w = w0[l] + lane; w <= wLast; w += 32) {
        unsigned long long lo = 0, hi = 0;
        const int r1 = min(m.h - 1, Y - y + side - 1);
        for (int r = max(0, Y - y); r <= r1; ++r) {
          const unsigned long long* cbRow = cb + (long long)r * m.words;
          lo |= maskPageWord(cbRow, m.words, w, xw, s);
          hi |= maskPageWord(cbRow, m.words, w + 1, xw, s);
        }
        unsigned long long* p = sqp + l * slotWords + (long long)Y * stride + w;
        sqWordCommit(p, ld(p), lo, hi, side, w, nonzero);
      }
      if (J.sqwOn) {
        unsigned long long* mw = J.sqw + (long long)pi * 4 * hl + (long long)l * hl + Y;
        sqwMaskCommit(mw, lane == 0 ? ld(mw) : 0ull, nonzero, w0[l], wLast, lane);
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

// Flags 262144 / 524288: commits n (2 .. kMaxPhase) charts resolved in one phase at once on page pi
// (charts k0 .. k0 + n - 1, templates M[e] at keys K[e]). Their masks may share page words, so one
// task per page row and per free-square map row takes every mask's bits there, as commitChart
// does for one.
__device__ void commitMany(const DevJob& J, int k0, int n, const DevTmpl* const* M, const unsigned long long* K, int pi,
                           long long slotWords, int stride, int warpInG, int nwarps, int lane, bool leader) {
  const int hl = J.hlimit;
  int X[kMaxPhase], Y[kMaxPhase], XW[kMaxPhase], S[kMaxPhase], Last[kMaxPhase], H[kMaxPhase], Wd[kMaxPhase];
  const unsigned long long* CB[kMaxPhase];
  for (int e = 0; e < n; ++e) {
    X[e] = int((K[e] >> 8) & 0xFFFFFF);
    H[e] = M[e]->h;
    Wd[e] = M[e]->words;
    Y[e] = int(K[e] >> 32) - H[e];
    XW[e] = X[e] >> 6;
    S[e] = X[e] & 63;
    Last[e] = (X[e] + M[e]->w - 1) >> 6;
    CB[e] = J.bits + M[e]->commitOff;
  }
  int* meta = J.meta + 4 * pi;
  unsigned long long* occ = J.occ + (long long)pi * slotWords;
  const int q = (stride + 31) >> 5;
  // Page rows: each chart's rows that no earlier chart of the list covers.
  int rowsBefore[kMaxPhase + 1];
  rowsBefore[0] = 0;
  for (int e = 0; e < n; ++e) rowsBefore[e + 1] = rowsBefore[e] + H[e];
  for (int task = warpInG; task < rowsBefore[n]; task += nwarps) {
    int e0 = 0;
    while (task >= rowsBefore[e0 + 1]) ++e0;
    const int Yr = Y[e0] + task - rowsBefore[e0];
    bool earlier = false;
    for (int e = 0; e < e0; ++e) earlier = earlier || (Yr >= Y[e] && Yr < Y[e] + H[e]);
    if (earlier) continue;
    unsigned long long* row = occ + (long long)Yr * stride;
    Runs acc{0, 0, 0, 0};
    const int wEnd = min(stride, (lane + 1) * q);
    for (int wi = lane * q; wi < wEnd; ++wi) {
      unsigned long long v = ld(row + wi), add = 0;
      for (int e = 0; e < n; ++e) {
        const int r = Yr - Y[e];
        if (r >= 0 && r < H[e] && wi >= XW[e] && wi <= Last[e])
          add |= maskPageWord(CB[e] + (long long)r * Wd[e], Wd[e], wi, XW[e], S[e]);
      }
      if (add) {
        v |= add;
        __stcg(row + wi, v);
      }
      acc = combine(acc, wordRuns(v));
    }
    acc = warpCombineRuns(acc, lane);
    if (lane == 0) __stcg(J.maxRun + (long long)pi * hl + Yr, acc.best);
  }
  // Free-square maps: per chart and level, the rows it reaches that no earlier chart reaches; per
  // row the words from the lowest to the highest any chart reaching it reaches.
  unsigned long long* sqp = J.sq + (long long)pi * 4 * slotWords;
  int y0[kMaxPhase][4], nR[kMaxPhase][4], w0[kMaxPhase][4], wL[kMaxPhase][4];
  long long sqBefore[kMaxPhase + 1];
  sqBefore[0] = 0;
  for (int e = 0; e < n; ++e) {
    sqBefore[e + 1] = sqBefore[e];
    for (int l = 0; l < 4; ++l) {
      const int side = 4 << l;
      y0[e][l] = max(0, Y[e] - side + 1);
      nR[e][l] = min(hl, Y[e] + H[e]) - y0[e][l];
      w0[e][l] = max(0, X[e] - side + 1) >> 6;
      wL[e][l] = min(stride - 1, Last[e]);
      sqBefore[e + 1] += nR[e][l];
    }
  }
  for (long long task = warpInG; task < sqBefore[n]; task += nwarps) {
    int e0 = 0;
    while (task >= sqBefore[e0 + 1]) ++e0;
    long long rem = task - sqBefore[e0];
    int l = 0;
    while (rem >= nR[e0][l]) rem -= nR[e0][l], ++l;
    const int side = 4 << l, Yq = y0[e0][l] + int(rem);
    bool earlier = false;
    for (int e = 0; e < e0; ++e) earlier = earlier || (Yq >= y0[e][l] && Yq < y0[e][l] + nR[e][l]);
    if (earlier) continue;  // an earlier chart's task
    unsigned cov = 0;
    int wA = 1 << 30, wB = -1;
    for (int e = 0; e < n; ++e)
      if (Yq >= y0[e][l] && Yq < y0[e][l] + nR[e][l]) cov |= 1u << e, wA = min(wA, w0[e][l]), wB = max(wB, wL[e][l]);
    const int nw = wB - wA + 1;
    int lpw = 1;
    while (lpw < 32 && lpw * 2 * nw <= 32) lpw *= 2;
    const int g = lane & (lpw - 1), wi = lane / lpw;
    unsigned long long* mw = J.sqw + (long long)pi * 4 * hl + (long long)l * hl + Yq;
    const unsigned long long oldMask = J.sqwOn && lane == 0 ? ld(mw) : 0ull;
    unsigned long long nonzero = 0;
    for (int wb = wA; wb <= wB; wb += 32 / lpw) {
      const int w = wb + wi;
      const bool mine = w <= wB;
      unsigned long long* p = sqp + l * slotWords + (long long)Yq * stride + w;
      const unsigned long long old = mine && g == 0 ? ld(p) : 0ull;
      unsigned long long lo = 0, hi = 0;
      if (mine)
        for (int e = 0; e < n; ++e)
          if (cov >> e & 1u) {
            const int r1 = min(H[e] - 1, Yq - Y[e] + side - 1);
            for (int r = max(0, Yq - Y[e]) + g; r <= r1; r += lpw) {
              const unsigned long long* cbRow = CB[e] + (long long)r * Wd[e];
              lo |= maskPageWord(cbRow, Wd[e], w, XW[e], S[e]);
              hi |= maskPageWord(cbRow, Wd[e], w + 1, XW[e], S[e]);
            }
          }
      groupOr(lo, hi, lpw);
      if (mine && g == 0) sqWordCommit(p, old, lo, hi, side, w, nonzero);
    }
    if (J.sqwOn) sqwMaskCommit(mw, oldMask, nonzero, wA, wB, lane);
  }
  if (leader) {
    int uw = ld(meta + 2), uh = ld(meta + 3);
    for (int e = 0; e < n; ++e) {
      uw = max(uw, X[e] + M[e]->w);
      uh = max(uh, Y[e] + H[e]);
      J.outPage[k0 + e] = unsigned(pi);
      J.outKey[k0 + e] = K[e];
    }
    __stcg(meta + 2, uw);
    __stcg(meta + 3, uh);
  }
}

// The pending commits: charts pend .. pend + pendN - 1 at keys pendK, on page `page`.
__device__ __forceinline__ void commitPending(const DevJob& J, const DevTmpl (*sT)[4], int pend, int pendN,
                                              const unsigned long long* pendK, int page, long long slotWords, int stride,
                                              int warpIdx, int nwarps, int lane, bool leader, bool oldSq) {
  if (pendN > 1) {
    const DevTmpl* M[kMaxPhase];
    for (int e = 0; e < pendN; ++e) M[e] = &sT[(pend + e) % kTmplBufs][pendK[e] & 0xFF];
    commitMany(J, pend, pendN, M, pendK, page, slotWords, stride, warpIdx, nwarps, lane, leader);
  } else {
    commitChart(J, pend, sT[pend % kTmplBufs][pendK[0] & 0xFF], page, pendK[0], slotWords, stride, warpIdx, nwarps, lane,
                leader, oldSq);
  }
}

// Template a at key ka and template c at key kc: their boxes do not meet.
__device__ __forceinline__ bool boxesApart(const DevTmpl& a, unsigned long long ka, const DevTmpl& c, unsigned long long kc) {
  const int ax = int((ka >> 8) & 0xFFFFFF), ay = int(ka >> 32) - a.h, cx = int((kc >> 8) & 0xFFFFFF), cy = int(kc >> 32) - c.h;
  return ax + a.w <= cx || cx + c.w <= ax || ay + a.h <= cy || cy + c.h <= ay;
}

// Charts from .. to's templates into the block's buffers (by chart % kTmplBufs).
__device__ __forceinline__ void loadTemplates(DevTmpl (*sT)[4], const DevJob& J, int from, int to) {
  for (int i = int(threadIdx.x); i < 4 * (to - from + 1); i += int(blockDim.x)) {
    const int c = from + i / 4, t = i % 4;
    if (t < J.chartTmpl[2 * c + 1]) sT[c % kTmplBufs][t] = J.tmpl[J.chartTmpl[2 * c] + t];
  }
}

// The pre-filter of chart kc's items on page 0, one item per thread (run during the previous chart's
// search, on that state: its filters can only let more through than on any later state): the
// key row's longest free run and the free-square row word masks (as the search's first round).
// Bit i of the result words: item i = (b - bmin) * nt + t may hold a placement. False when the
// chart has more items than the words hold.
__device__ bool prefilter(const DevJob& J, int kc, int warpInG, int nwarps, int lane, bool lf, bool useSqw) {
  const int tb = J.chartTmpl[2 * kc], nt = J.chartTmpl[2 * kc + 1], hl = J.hlimit;
  int bmin = hl;
  for (int t = 0; t < nt; ++t) bmin = min(bmin, J.tmpl[tb + t].h);
  const long long total = (long long)(hl - bmin + 1) * nt;
  if (total > 32LL * kSurvWords) return false;
  const int wl = ld(J.meta + 0);
  const int* mr = J.maxRun;
  const unsigned long long* sqw = J.sqw;
  unsigned* out = J.surv + (kc & 1) * kSurvWords;
  // Chunks of 32 items, spread over the group's blocks (warps stride apart).
  const int nChunks = int((total + 31) / 32), stride = max(1, nwarps / max(1, nChunks));
  if (warpInG % stride) return true;
  for (long long i0 = 32LL * (warpInG / stride); i0 < total; i0 += 32LL * (nwarps / stride)) {
    const long long i = i0 + lane;
    bool alive = false;
    if (i < total) {
      const int b = bmin + int(i / nt), t = int(i % nt);
      const DevTmpl& m = J.tmpl[tb + t];
      const int y = b - m.h, xMax = wl - m.w;
      alive = y >= 0 && xMax >= 0 && ldo(mr + y + m.keyRow, lf) >= m.keyLen;
      if (alive && useSqw && m.sqLvl >= 0) {
        const int nW = xMax / 64 + 1;
        unsigned long long cand = nW >= 64 ? ~0ull : (1ull << nW) - 1;
        for (int q = 0; q <= m.nprobes; ++q) {
          int lv = m.sqLvl, px = m.sqX, py = m.sqY;
          if (q > 0) {
            const int P = m.probe[q - 1];
            lv = P & 3, px = (P >> 2) & 0x7FFF, py = P >> 17;
          }
          const unsigned long long M = ldo(sqw + (long long)lv * hl + y + py, lf);
          const int d = px >> 6;
          cand &= (M >> d) | (d + 1 < 64 ? M >> (d + 1) : 0ull);
        }
        alive = cand != 0;
      }
    }
    const unsigned bal = __ballot_sync(kFull, alive);
    if (lane == 0 && i0 < total) __stcg(out + i0 / 32, bal);
  }
  return true;
}

// Counters only: the longest warp of a phase.
__device__ __forceinline__ void statMax(unsigned long long* p, unsigned long long v) {
#ifdef __CUDACC__
  atomicMax(p, v);
#else
  unsigned long long o = __atomic_load_n(p, __ATOMIC_SEQ_CST);
  while (v > o && !__atomic_compare_exchange_n(p, &o, v, false, __ATOMIC_SEQ_CST, __ATOMIC_SEQ_CST)) {
  }
#endif
}

template <bool kStats, bool kPipe>
__global__ void __launch_bounds__(kThreads, 1)
    placeKernel(const DevJob* jobs, int njobs, int blocksPerGroup, Group* groups, int* jobCounter) {
  const int nb = blocksPerGroup;
  Group* G = groups + blockIdx.x / nb;
  const int bInG = int(blockIdx.x) % nb;
  const int lane = int(threadIdx.x) & 31;
  const int warpsPerBlock = int(blockDim.x) / 32;
  const int warpInG = bInG * warpsPerBlock + int(threadIdx.x) / 32, nwarps = nb * warpsPerBlock;
  const int tid = bInG * int(blockDim.x) + int(threadIdx.x), nthreads = nb * int(blockDim.x);
  const bool leader = tid == 0;
  // The templates of the chart being searched and of the next one (by chart parity), per block:
  // the items read them from shared memory (no dependent global load per item).
  // With the pre-filter (flag 512): the chart's survivor words and their prefix counts, per block.
  struct Shared {
    DevTmpl sT[kTmplBufs][4];  // by chart % kTmplBufs: the pending commits', the searched charts', the next ones
    unsigned survW[kSurvWords];
    int survP[kSurvWords + 1];
  };
#ifdef __CUDACC__
  __shared__ Shared sh;
#else
  Shared& sh = *emuBlockShared<Shared>(1);
#endif
  DevTmpl(*sT)[4] = sh.sT;
  for (;;) {
    if (leader) {
      atomicExch(&G->job, atomicAdd(jobCounter, 1));
      for (int s = 0; s < 3; ++s) G->best[s] = kNone, G->bestS[0][s] = G->bestS[1][s] = kNone, G->next[s] = 0u, G->phaseMax[s] = 0ull, G->commitMax[s] = 0ull,
                                 G->itemMax[s] = 0ull, G->itemsMax[s] = 0ull;
    }
    groupSync(G, nb);
    const int j = ld(&G->job);
    if (j >= njobs) return;
    const DevJob J = jobs[j];
    // The counters (CITYLOD_PACK_CUDA_STATS) exist only in placeKernel<true>: in the kernel that
    // runs by default none of them holds a register.
    unsigned long long* const stp = kStats ? J.stats : nullptr;
    const bool l1 = (J.flags & 1) != 0, useSq = (J.flags & 2) == 0;
    // Filters (rows' longest free runs, row word masks, free-square maps, key-row and sampled runs)
    // read through L1: a stale value is an older page state, which only lets more through (commits
    // only clear free bits). The exact tests read L2 (or L1 with flag 1). Flag 128: filters via L2.
    const bool lf = l1 || (J.flags & 128) == 0;
    // First round of an item's candidate words: kFirstRound lanes (flag 64: 32), then 32 a round;
    // items in open rows (past the winner's row) fit at their first words.
    const int firstRound = (J.flags & 64) ? 32 : kFirstRound;
    // Exact tests by the warp (lanes over the runs, one candidate word at a time); flag 8: templates
    // of at most kLaneRuns runs tested by each lane on its own word (slower on the H100: 0.84 vs 0.78 s).
    const int laneRuns = (J.flags & 8) ? kLaneRuns : 0;
    const bool useSqw = J.sqwOn && useSq && (J.flags & 16) == 0;
    int npages = J.state[0];
    const int hl = J.hlimit;
    const long long slotWords = (long long)J.maxStride * hl;
    unsigned attempt = 0;
    unsigned long long nItems = 0, nPassed = 0, nWordTests = 0, cyclesSearch = 0, cyclesCommit = 0, nCharts = 0;
    unsigned long long nLaneTests = 0, nCandWords = 0, warpBusy = 0, phaseMaxSum = 0, commitBusy = 0, nPhases = 0;
    unsigned long long cycHead = 0, cycCand = 0, cycExact = 0, commitMaxSum = 0, itemMaxSum = 0, itemsMaxSum = 0;
    unsigned long long nPairTries = 0, nPairHits = 0;
    // Flag 1024: the best key re-read every round of candidate words (issued with the round's loads,
    // so an item above the winner's row stops after the round in flight). Flag 4096: the re-read
    // before a warp word test issued with the test's loads instead of before them. Flag 2048: after
    // the first wave, items from the phase's counter (prefetched one item ahead), so warps that
    // commit or meet costly items do not hold back items of the rows that follow. Flag 8192: items
    // below the used height take 32 candidate words in their first round.
    const bool reRound = (J.flags & 1024) != 0, rePipe = (J.flags & 4096) != 0, dyn = (J.flags & 2048) != 0;
    const bool wideBelow = (J.flags & 8192) != 0;
    // Flag 16384: the warps that commit take no search items (the others share them). Flag 32768:
    // the free-square maps' commit with lanes over words only (the previous version).
    const bool commitOnly = (J.flags & 16384) != 0, oldSq = (J.flags & 32768) != 0;
    const bool groupedExact = (J.flags & 131072) != 0;
    const bool serialCommit = (J.flags & 4) != 0;
    // Flags 262144 (two) / 524288 (three): several charts a phase. Charts k + 1 (.. k + 2) are
    // searched in chart k's phase, on the same page and page state (before chart k's commit).
    // Commits only remove candidates, so a chart's minimum on that state is its minimum after the
    // earlier charts' commits whenever it is still free there: when every earlier chart of the
    // phase was resolved and its box misses their commit boxes, it is resolved too (and they all
    // commit together in the next phase). A chart that is not resolved keeps what its search proved:
    // no free candidate below its key on that page (its next search starts at that key's row), or
    // none at all there (its next search starts on the next page).
    const int depth = (J.flags & 524288) ? 3 : (J.flags & 262144) ? 2 : 1;
    int pend = -1, pendN = 0, pendPage = 0;  // charts pend .. pend + pendN - 1 commit in the next phase
    unsigned long long pendK[kMaxPhase] = {};
    // The chart whose pre-filtered items (page 0) are ready (-1: none). Flag 512: pre-filter the next
    // chart's items during the current chart's search (slower on the H100: 0.76 s vs 0.41 s).
    int specFor = -1;
    const bool specOn = (J.flags & 512) != 0 && depth == 1 && J.sqwOn && (long long)J.hlimit * 4 <= 32LL * kSurvWords;
    int status = 0, k = J.state[1];
    // Per chart k + i: pages before pg[i] fit it nowhere; on page pg[i] no free candidate has a key
    // below low[i] (0: nothing known). Chart k is searched on page pg[0] next.
    int pg[kMaxPhase] = {}, pi = 0;
    unsigned long long low[kMaxPhase] = {};
    int loaded = min(J.n - 1, k + depth - 1);  // templates in shared memory up to this chart
    loadTemplates(sT, J, k, loaded);
    __syncthreads();
    long long tSearch = stp ? clock64() : 0;
    while (k < J.n && status == 0) {
      pi = pg[0];
      // The phase's charts: k, and (flags 262144 / 524288) k + 1, k + 2 while each is known to fit
      // no earlier page than pi.
      int nAct = 1;
      while (nAct < depth && k + nAct < J.n && pg[nAct] == pi) ++nAct;
      const DevTmpl* TA[kMaxPhase];
      int ntA[kMaxPhase], bLowA[kMaxPhase];
#ifdef __CUDACC__
#pragma unroll
#endif
      for (int i = 0; i < kMaxPhase; ++i) {
        TA[i] = sT[(k + i) % kTmplBufs];
        ntA[i] = i < nAct ? J.chartTmpl[2 * (k + i) + 1] : 0;
        int bm = hl;
        for (int t = 0; t < ntA[i]; ++t) bm = min(bm, TA[i][t].h);
        bLowA[i] = low[i] ? max(bm, int(low[i] >> 32)) : bm;  // the chart's lowest bottom row to search
      }
      unsigned long long best = kNone, bestA[kMaxPhase] = {kNone, kNone, kNone};
      do {  // one search phase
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
        unsigned long long* slotA[kMaxPhase] = {&G->best[attempt % 3], &G->bestS[0][attempt % 3], &G->bestS[1][attempt % 3]};
        // The pending commit (the previous chart) runs in this phase, and the exact tests see its
        // bits through the overlay; the filters (row runs, free squares) may still miss them,
        // which only lets more candidates through to the exact tests.
        Overlay ov{};
        const long long tWarp = stp ? clock64() : 0;
        // The warps that search: all, or (flag 16384) those the pending commit leaves free.
        int sw = warpInG, nsw = nwarps;
        if (commitOnly && pend >= 0) {
          const DevTmpl& pm = sT[pend % kTmplBufs][pendK[0] & 0xFF];
          const int Cs = min(commitTasks(pm, int(pendK[0] >> 32) - pm.h, hl), nwarps / 2);
          nsw = nwarps - Cs;
          sw = (J.flags & 32) ? warpInG - Cs : warpInG;
        }
        if (pend >= 0) {
          // The last warps commit: their items (the highest rows of each wave) matter least (flag 32:
          // the first warps).
          const int pstride = pendPage == pi ? stride : ld(J.meta + 4 * pendPage + 1);
          commitPending(J, sT, pend, pendN, pendK, pendPage, slotWords, pstride,
                        (J.flags & 32) ? warpInG : nwarps - 1 - warpInG, nwarps, lane, leader, oldSq);
          if (pendPage == pi)
            for (int e = 0; e < pendN; ++e) {
              const unsigned long long pk = pendK[e];
              const DevTmpl& pm = sT[(pend + e) % kTmplBufs][pk & 0xFF];
              overlayAdd(ov, J.bits + pm.commitOff, pm.words, int((pk >> 8) & 0xFFFFFF), int(pk >> 32) - pm.h, pm.h);
            }
          if (stp) {
            const unsigned long long cc = (unsigned long long)(clock64() - tWarp);
            commitBusy += cc;
            if (lane == 0) statMax(&G->commitMax[attempt % 3], cc);
          }
        }
        // A valid candidate known before the search: every page row from usedH on is free (commits
        // are the only occupied texels left of wlimit; the pending commit counts), so a template
        // fits at (0, usedH). Its key bounds the winner's (the minimum does not change), so the
        // warps stop at its row instead of scanning the free rows below the winner (flag 256: off).
        unsigned long long initA[kMaxPhase] = {kNone, kNone, kNone};
        int uh = ld(meta + 3);
        if (pend >= 0 && pendPage == pi)
          for (int e = 0; e < pendN; ++e) uh = max(uh, int(pendK[e] >> 32));
        if ((J.flags & 256) == 0) {
#ifdef __CUDACC__
#pragma unroll
#endif
          for (int i = 0; i < kMaxPhase; ++i) {
            for (int t = 0; t < ntA[i]; ++t)
              if (TA[i][t].w <= wl && uh + TA[i][t].h <= hl) initA[i] = min(initA[i], makeKeyDev(uh + TA[i][t].h, 0, t));
            if (leader && initA[i] != kNone) atomicMin(slotA[i], initA[i]);
          }
        }

        // Search: items (b, t) in increasing b, spread over the group's warps (with a second chart:
        // per row b its templates after chart k's, t = nt ..).
        const long long tPhase = stp ? clock64() : 0;
        const int ntc = ntA[0] + ntA[1] + ntA[2], bAll = min(bLowA[0], nAct > 1 ? min(bLowA[1], nAct > 2 ? bLowA[2] : hl) : hl);
        const long long total = (long long)(hl - bAll + 1) * ntc;
        // With this chart's pre-filter (page 0): only the items past it, by rank in item order, so
        // every warp gets its share of the live items (lane L holds words 16L .. 16L + 15).
        const bool spec = specFor == k && pi == 0;
        long long nIt = total;
        const int nWords = int((total + 31) / 32);
        if (spec) {
          // The block's first warp loads the survivor words and their prefix counts into shared memory.
          if (threadIdx.x < 32) {
            const unsigned* sv = J.surv + (k & 1) * kSurvWords;
            int carry = 0;
            for (int w0 = 0; w0 < nWords; w0 += 32) {
              const unsigned v = w0 + lane < nWords ? __ldcg(sv + w0 + lane) : 0u;
              int inc = __popc(v);
              for (int off = 1; off < 32; off <<= 1) {
                const int o = __shfl_up_sync(kFull, inc, off);
                if (lane >= off) inc += o;
              }
              if (w0 + lane < nWords) sh.survW[w0 + lane] = v, sh.survP[w0 + lane] = carry + inc - __popc(v);
              carry += __shfl_sync(kFull, inc, 31);
            }
            if (lane == 0) sh.survP[nWords] = carry;
          }
          __syncthreads();
          nIt = sh.survP[nWords];
        }
        unsigned* nextSlot = &G->next[attempt % 3];
        unsigned nxt = 0;
        long long tPrev = 0;
        unsigned long long itemLong = 0, itemsHere = 0;
        // An item's head loads (the best keys, the page rows' longest free runs and the template
        // rows' for the row test, the row word masks of the free squares). Flag 2097152: issued one
        // item ahead (during the previous item's candidate rounds), so an item starts without a
        // round trip; the values are then one item older, which only lets more through (the best
        // keys only fall and the page only fills), and the candidate rounds re-read the best key.
        // Flag 2097152 runs placeKernel<false, true> (its registers are spent there only); the
        // counting kernel (placeKernel<true, .>, one instance) reads the flag.
        const bool pipeHead = (kStats ? (J.flags & 2097152) != 0 : kPipe) && !dyn && !spec;
        HeadLoads hNext;
        auto headLoad = [&](long long itx, HeadLoads& h) {
          h = HeadLoads{};
          if (itx >= nIt) return;
          const int hb = bAll + int(itx) / ntc;  // 32-bit: items are fewer than 2^31
          int ht = int(itx) % ntc, hci = 0;
          if (ht >= ntA[0]) {
            ht -= ntA[0], hci = 1;
            if (ht >= ntA[1]) ht -= ntA[1], hci = 2;
          }
          if (hb < (hci == 0 ? bLowA[0] : hci == 1 ? bLowA[1] : bLowA[2])) return;  // the item is skipped
          h.cur[0] = vload(slotA[0]);
          if (nAct > 1) h.cur[1] = vload(slotA[1]);
          if (nAct > 2) h.cur[2] = vload(slotA[2]);
          const DevTmpl& hm = (hci == 0 ? TA[0] : hci == 1 ? TA[1] : TA[2])[ht];
          const int hy = hb - hm.h;
          if (hy < 0 || wl - hm.w < 0) return;
          if (lane < hm.h) {
            const int r = hm.h <= 32 ? lane : lane == 31 ? hm.keyRow : int((long long)lane * (hm.h - 1) / 30);
            h.run = ldo(mr + hy + r, lf);
            h.need = __ldg(J.rowLen + hm.rowLenOff + r);
          }
          if (useSqw && hm.sqLvl >= 0 && lane <= hm.nprobes) {
            int lv = hm.sqLvl, py = hm.sqY;
            if (lane > 0) lv = hm.probe[lane - 1] & 3, py = hm.probe[lane - 1] >> 17;
            h.sqw = ldo(sqwPage + (long long)lv * hl + hy + py, lf);
          }
        };
        // The warp's item in wave jw (items jw * nsw .. jw * nsw + nsw - 1, any order within a wave).
        // Flag 4194304: the warps' places in a wave turn by 5 every wave, so a warp does not meet the
        // same template of the same chart in every wave (without it, when nsw is a multiple of a row's
        // items, warp w takes template w % ntc in every wave).
        const bool skew = (J.flags & 4194304) != 0 && !dyn;
        auto staticItem = [&](long long jw) { return jw * nsw + (skew ? (sw + int(jw) * 5) % nsw : sw); };
        long long wave = 0;
        if (pipeHead && sw >= 0 && sw < nsw) headLoad(staticItem(0), hNext);
        for (long long it = staticItem(0); sw >= 0 && sw < nsw && it < nIt;
             it = dyn ? nsw + (long long)__shfl_sync(kFull, nxt, 0) : staticItem(++wave)) {
          if (dyn && lane == 0) nxt = atomicAdd(nextSlot, 1u);  // the warp's next item (used at this one's end)
          // This item's head: loaded one item ago (pipeHead, then the next one's issued now), or now.
          HeadLoads hd;
          if (pipeHead) {
            hd = hNext;
            headLoad(staticItem(wave + 1), hNext);
          }
          long long i = it;
          if (spec) {
            // The item of rank `it`: the word holding it (binary search of the prefix counts), then the bit.
            int lo = 0, hi = nWords - 1;
            while (lo < hi) {
              const int mid = (lo + hi + 1) >> 1;
              if (sh.survP[mid] <= it) lo = mid;
              else hi = mid - 1;
            }
            unsigned v = sh.survW[lo];
            for (long long z = sh.survP[lo]; z < it; ++z) v &= v - 1;
            i = 32LL * lo + __ffs(int(v)) - 1;
          }
          const int b = bAll + int(i) / ntc;
          int t = int(i) % ntc, ci = 0;  // the item's chart (k + ci) and template
          if (t >= ntA[0]) {
            t -= ntA[0], ci = 1;
            if (t >= ntA[1]) t -= ntA[1], ci = 2;
          }
          if (b < (ci == 0 ? bLowA[0] : ci == 1 ? bLowA[1] : bLowA[2])) continue;  // below the chart's lower bound
          const long long tItem = stp ? clock64() : 0;
          if (stp) {
            if (tPrev) itemLong = max(itemLong, (unsigned long long)(tItem - tPrev));
            tPrev = tItem;
            ++itemsHere;
          }
          // The best key so far, the template, the row test's and the word masks' loads are
          // issued together (one round trip), then checked.
          unsigned long long* const slotc = ci == 0 ? slotA[0] : ci == 1 ? slotA[1] : slotA[2];  // the chart's best key
          const unsigned long long initc = ci == 0 ? initA[0] : ci == 1 ? initA[1] : initA[2];
          if (!pipeHead) headLoad(i, hd);
          const unsigned long long curLane = hd.cur[0], curLane1 = hd.cur[1], curLane2 = hd.cur[2];
          const DevTmpl& m = (ci == 0 ? TA[0] : ci == 1 ? TA[1] : TA[2])[t];
          const int y = b - m.h, xMax = wl - m.w;
          // Necessary: the page rows have free runs as long as the template rows' longest; the
          // lanes check 32 rows at once (every row of a short template; spread rows and the key
          // row of a tall one).
          const bool ok = hd.run >= hd.need;
          unsigned long long wm = ~0ull;  // lane's square: words W whose placements it allows
          if (y >= 0 && xMax >= 0 && useSqw && m.sqLvl >= 0 && lane <= m.nprobes) {
            const int px = lane > 0 ? (m.probe[lane - 1] >> 2) & 0x7FFF : m.sqX, d = px >> 6;
            wm = (hd.sqw >> d) | (d + 1 < 64 ? hd.sqw >> (d + 1) : 0ull);
          }
          const unsigned long long cur0 = min(initA[0], __shfl_sync(kFull, curLane, 0));
          const unsigned long long cur1 = min(initA[1], __shfl_sync(kFull, curLane1, 0));
          const unsigned long long cur2 = min(initA[2], __shfl_sync(kFull, curLane2, 0));
          const bool done0 = cur0 != kNone && int(cur0 >> 32) < b;
          const bool done1 = nAct < 2 || (cur1 != kNone && int(cur1 >> 32) < b);
          const bool done2 = nAct < 3 || (cur2 != kNone && int(cur2 >> 32) < b);
          if (done0 && done1 && done2) break;
          if (ci == 0 ? done0 : ci == 1 ? done1 : done2) continue;
          unsigned long long cur = ci == 0 ? cur0 : ci == 1 ? cur1 : cur2;
          if (y < 0 || xMax < 0) continue;
          ++nItems;
          const bool rowFail = __ballot_sync(kFull, !ok) != 0;
          if (stp) cycHead += (unsigned long long)(clock64() - tItem);
          if (rowFail) continue;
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
#if defined(__CUDA_ARCH__) && __CUDA_ARCH__ < 800
              for (int off = 16; off; off >>= 1) wm &= __shfl_xor_sync(kFull, wm, off);
              cand &= wm;
#else
              cand &= (unsigned long long)__reduce_and_sync(kFull, unsigned(wm >> 32)) << 32 |
                      __reduce_and_sync(kFull, unsigned(wm));  // the AND over the lanes (sm_80 on)
#endif
            }
            nCandWords += (unsigned long long)__popcll(cand);
            // Rounds of up to 32 candidate words, in increasing order: lane i takes the i-th.
            const int width0 = wideBelow && y + m.h <= uh ? ((J.flags & 65536) ? 16 : 32) : firstRound;
            for (unsigned long long rest = cand, width = width0; rest && !done; width = 32) {
              if (makeKeyDev(b, 64 * (base + __ffsll((long long)rest) - 1), t) >= cur) {
                done = true;
                break;
              }
              unsigned long long mine = lane < int(width) ? rest : 0ull;
              for (int q = 0; q < lane && mine; ++q) mine &= mine - 1;
              const int W = mine ? base + __ffsll((long long)mine) - 1 : -1;
              const int Wlast = __shfl_sync(kFull, W, int(width) - 1);
              rest = Wlast < 0 ? 0ull : rest & ~((2ull << (Wlast - base)) - 1);
              const int x0 = 64 * W;
              const unsigned long long reLane = reRound ? vload(slotc) : kNone;
              const long long tCand = stp ? clock64() : 0;
              unsigned long long c =
                  W >= 0 ? wordCandidates(occ, stride, y, m, runs, laneExact, x0, xMax, lf, sq, slotWords, useSq) : 0ull;
              if (reRound) cur = min(cur, __shfl_sync(kFull, reLane, 0));
              nLaneTests += c != 0;
              // A small template: every run, exactly, by each lane on its own word.
              if (laneExact && c) c = exactRuns(occ, stride, y, runs, 0, m.nruns, 1, x0, c, l1, ov);
              const unsigned ballot = __ballot_sync(kFull, c != 0);
              if (stp) cycCand += (unsigned long long)(clock64() - tCand);
              if (laneExact) {
                if (ballot) {
                  const int src = __ffs(int(ballot)) - 1;
                  const unsigned long long cs = __shfl_sync(kFull, c, src);
                  const int ws = __shfl_sync(kFull, W, src);
                  const unsigned long long key = makeKeyDev(b, 64 * ws + __ffsll((long long)cs) - 1, t);
                  if (lane == 0 && key < cur) atomicMin(slotc, key);
                  done = true;
                }
                continue;
              }
              // Flag 131072: templates of at most 64 runs test several candidate words at once, a group of
              // gsz lanes per word (each lane at most 4 runs: one batch of loads); the lowest group that
              // fits gives the item's key (words in increasing order, lowest group first).
              if (groupedExact && m.nruns <= 64 && ballot) {
                int gsz = 1;
                while (gsz * 4 < m.nruns) gsz *= 2;
                const int gpb = 32 / gsz, g = lane / gsz, gl = lane & (gsz - 1);
                for (unsigned rb = ballot; rb && !done;) {
                  unsigned tmp = rb;
                  for (int q = 0; q < g && tmp; ++q) tmp &= tmp - 1;
                  const int src = tmp ? __ffs(int(tmp)) - 1 : -1, first = __ffs(int(rb)) - 1;
                  for (int q = 0; q < gpb && rb; ++q) rb &= rb - 1;
                  const int xwFirst = 64 * __shfl_sync(kFull, W, first);
                  cur = min(initc, __shfl_sync(kFull, vload(slotc), 0));
                  if (makeKeyDev(b, xwFirst, t) >= cur) {
                    done = true;
                    break;
                  }
                  ++nWordTests;
                  const long long tEx = stp ? clock64() : 0;
                  const int xwG = 64 * __shfl_sync(kFull, W, src >= 0 ? src : 0);
                  unsigned long long v = __shfl_sync(kFull, c, src >= 0 ? src : 0);
                  if (src < 0) v = 0;
                  if (v) v = exactRuns(occ, stride, y, runs, gl, m.nruns, gsz, xwG, v, l1, ov);
                  for (int off = 1; off < gsz; off <<= 1) v &= __shfl_xor_sync(kFull, v, off);
                  if (stp) cycExact += (unsigned long long)(clock64() - tEx);
                  const unsigned fit = __ballot_sync(kFull, gl == 0 && v != 0);
                  if (fit) {
                    const int L = __ffs(int(fit)) - 1;
                    const unsigned long long vL = __shfl_sync(kFull, v, L);
                    const int xwL = __shfl_sync(kFull, xwG, L);
                    if (lane == 0) atomicMin(slotc, makeKeyDev(b, xwL + __ffsll((long long)vL) - 1, t));
                    done = true;
                  }
                }
                continue;
              }
              // A large template: the warp tests one word at a time, lanes over the runs.
              for (unsigned rb = ballot; rb; rb &= rb - 1) {
                const int src = __ffs(int(rb)) - 1, xw = 64 * __shfl_sync(kFull, W, src);
                if (!rePipe) cur = min(initc, __shfl_sync(kFull, vload(slotc), 0));
                if (makeKeyDev(b, xw, t) >= cur) {
                  done = true;
                  break;
                }
                ++nWordTests;
                const long long tEx = stp ? clock64() : 0;
                const unsigned long long reW = rePipe ? vload(slotc) : kNone;
                unsigned long long v = __shfl_sync(kFull, c, src);
                v = exactRuns(occ, stride, y, runs, lane, m.nruns, 32, xw, v, l1, ov);
                if (rePipe) cur = min(cur, __shfl_sync(kFull, reW, 0));
                for (int off = 16; off; off >>= 1) v &= __shfl_xor_sync(kFull, v, off);
                if (stp) cycExact += (unsigned long long)(clock64() - tEx);
                if (v) {
                  if (lane == 0) atomicMin(slotc, makeKeyDev(b, xw + __ffsll((long long)v) - 1, t));
                  done = true;
                  break;
                }
              }
            }
          }
        }
        if (stp) {
          warpBusy += (unsigned long long)(clock64() - tPhase);
          if (tPrev) itemLong = max(itemLong, (unsigned long long)(clock64() - tPrev));
          if (lane == 0) {
            statMax(&G->phaseMax[attempt % 3], (unsigned long long)(clock64() - tWarp));
            statMax(&G->itemMax[attempt % 3], itemLong);
            statMax(&G->itemsMax[attempt % 3], itemsHere);
          }
        }
        // The next chart's pre-filter on page 0, in this phase's idle time (after this warp's items).
        if (specOn && npages > 0 && k + 1 < J.n && specFor != k + 1)
          specFor = prefilter(J, k + 1, warpInG, nwarps, lane, lf, useSqw) ? k + 1 : specFor;
        // The next chart's templates into the other buffer (visible after the barrier's __syncthreads;
        // nobody reads that buffer in this phase).
        {
          const int upTo = min(J.n - 1, k + 2 * depth - 1);
          if (upTo > loaded) loadTemplates(sT, J, loaded + 1, upTo);
          loaded = max(loaded, upTo);
        }
        groupSync(G, nb);
        pend = -1, pendN = 0;  // committed in this phase
        for (int i = 0; i < nAct; ++i) bestA[i] = vload(slotA[i]);
        best = bestA[0];
        if (leader) {
          G->best[(attempt + 2) % 3] = kNone;
          G->bestS[0][(attempt + 2) % 3] = G->bestS[1][(attempt + 2) % 3] = kNone;
          G->next[(attempt + 2) % 3] = 0u;
          if (stp) {
            phaseMaxSum += vload(&G->phaseMax[attempt % 3]);
            commitMaxSum += vload(&G->commitMax[attempt % 3]);
            itemMaxSum += vload(&G->itemMax[attempt % 3]);
            itemsMaxSum += vload(&G->itemsMax[attempt % 3]);
            G->itemMax[(attempt + 2) % 3] = 0ull;
            G->itemsMax[(attempt + 2) % 3] = 0ull;
            ++nPhases;
            G->phaseMax[(attempt + 2) % 3] = 0ull;
            G->commitMax[(attempt + 2) % 3] = 0ull;
          }
        }
        ++attempt;
        if (best == kNone && pi == npages - 1 && ld(meta + 2) == 0) status = 2;  // does not fit an empty page (internal error)
      } while (false);
      if (status) break;
      // What the phase's other charts' searches proved (charts that stay unresolved keep it).
      for (int i = 1; i < nAct; ++i) {
        if (bestA[i] == kNone) pg[i] = pi + 1, low[i] = 0;
        else low[i] = bestA[i];
      }
      if (best == kNone) {  // chart k fits page pi nowhere: the next page
        pg[0] = pi + 1, low[0] = 0;
        continue;
      }
      const long long tCommit = stp ? clock64() : 0;
      cyclesSearch += (unsigned long long)(tCommit - tSearch);
      if (stp && leader) {
        const int d = int(10LL * k / J.n);
        atomicAdd(stp + kDecile0 + 2 * d, (unsigned long long)(tCommit - tSearch));
        atomicAdd(stp + kDecile0 + 2 * d + 1, 1ull);
      }
      ++nCharts;
      // The resolved charts commit during the next search phase (one barrier per phase);
      // flag 4: commit now, behind its own barrier (the two-barrier loop, for comparison).
      // Chart k is resolved; k + i too while each earlier one was and its box misses theirs.
      pend = k, pendPage = pi, pendK[0] = best, pendN = 1;
      nPairTries += nAct > 1;
      for (int i = 1; i < nAct && pendN == i && bestA[i] != kNone; ++i) {
        const DevTmpl& mi = TA[i][bestA[i] & 0xFF];
        bool apart = true;
        for (int e = 0; e < i; ++e) apart = apart && boxesApart(mi, bestA[i], TA[e][pendK[e] & 0xFF], pendK[e]);
        if (apart) pendK[pendN++] = bestA[i];
      }
      nCharts += (unsigned long long)(pendN - 1), nPairHits += (unsigned long long)(pendN - 1);
      k += pendN;
      for (int i = 0; i < kMaxPhase; ++i) {
        pg[i] = i + pendN < kMaxPhase ? pg[i + pendN] : 0;
        low[i] = i + pendN < kMaxPhase ? low[i + pendN] : 0ull;
      }
      tSearch = stp ? clock64() : 0;
      if (serialCommit) {
        commitPending(J, sT, pend, pendN, pendK, pendPage, slotWords, ld(J.meta + 4 * pendPage + 1), warpInG, nwarps, lane,
                      leader, oldSq);
        pend = -1, pendN = 0;
        groupSync(G, nb);
        if (stp) cyclesCommit += (unsigned long long)(clock64() - tCommit);
      }
    }
    if (pend >= 0) {
      commitPending(J, sT, pend, pendN, pendK, pendPage, slotWords, ld(J.meta + 4 * pendPage + 1), warpInG, nwarps, lane,
                    leader, oldSq);
      pend = -1, pendN = 0;
      groupSync(G, nb);
    }
    if (stp) {
      atomicAdd(stp + kLaneTests, nLaneTests);
      if (lane == 0) {
        atomicAdd(stp + kItems, nItems);
        atomicAdd(stp + kItemsPassed, nPassed);
        atomicAdd(stp + kWordTests, nWordTests);
        atomicAdd(stp + kCandWords, nCandWords);
        atomicAdd(stp + kWarpBusy, warpBusy);
        atomicAdd(stp + kCommitBusy, commitBusy);
        atomicAdd(stp + kCycHead, cycHead);
        atomicAdd(stp + kCycCand, cycCand);
        atomicAdd(stp + kCycExact, cycExact);
      }
      if (leader) {
        atomicAdd(stp + kCyclesSearch, cyclesSearch);
        atomicAdd(stp + kCyclesCommit, cyclesCommit);
        atomicAdd(stp + kCharts, nCharts);
        atomicAdd(stp + kPhaseMax, phaseMaxSum);
        atomicAdd(stp + kPhases, nPhases);
        atomicAdd(stp + kCommitMax, commitMaxSum);
        atomicAdd(stp + kItemMax, itemMaxSum);
        atomicAdd(stp + kItemsMax, itemsMaxSum);
        atomicAdd(stp + kPairTries, nPairTries);
        atomicAdd(stp + kPairHits, nPairHits);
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

// ---- Chart preparation on the device (cudaPrepare): pack.cpp's prepare() for many charts at once.
// One block per chart; every step mirrors the CPU function named in its comment, bit for bit (the
// triangle test in double precision with explicit roundings, so no contraction changes a result).

struct PrepChart {
  int w, h, degX, degY;
  long long tri0, tri1;            // triangles [tri0, tri1)
  long long raw, dil;              // scratch: raw raster (h rows), dilated (h + 2g rows)
  long long stat;                  // scratch ints: 4 per row of the largest template
  long long test[4], commit[4];    // per rotation: test mask (scratch), commit mask (output bits)
  long long rowLen[4];             // per rotation: each row's longest run (output)
};

struct PrepArgs {
  const PrepChart* charts;
  const double* p;
  const int* box;
  const long long* tbox;           // per triangle + 1: prefix of bounding-box texels
  unsigned long long* scratch;
  int* stat;
  unsigned long long* bits;
  int* rowLen;
  unsigned long long* runs;
  unsigned long long runCap;
  unsigned long long* runCount;
  DevTmpl* tmpl;                   // 4 slots per chart
  unsigned long long* counts;      // 3 per chart: texels, gross, own
  unsigned char* kept;             // 5 per chart
  int gutter, shared, nrot, nCharts, first;
};

#ifdef __CUDACC__
__device__ __forceinline__ double dmul(double a, double b) { return __dmul_rn(a, b); }
__device__ __forceinline__ double dadd(double a, double b) { return __dadd_rn(a, b); }
__device__ __forceinline__ void aor64(unsigned long long* p, unsigned long long v) { atomicOr(p, v); }
__device__ __forceinline__ void amin64(unsigned long long* p, unsigned long long v) { atomicMin(p, v); }
__device__ __forceinline__ void amax64(unsigned long long* p, unsigned long long v) { atomicMax(p, v); }
#else
inline double dmul(double a, double b) { return a * b; }
inline double dadd(double a, double b) { return a + b; }
inline void aor64(unsigned long long* p, unsigned long long v) { __atomic_fetch_or(p, v, __ATOMIC_SEQ_CST); }
inline void amin64(unsigned long long* p, unsigned long long v) { atomicMin(p, v); }
inline void amax64(unsigned long long* p, unsigned long long v) {
  unsigned long long o = __atomic_load_n(p, __ATOMIC_SEQ_CST);
  while (v > o && !__atomic_compare_exchange_n(p, &o, v, false, __ATOMIC_SEQ_CST, __ATOMIC_SEQ_CST)) {
  }
}
#endif
/// The next run of set bits of a bitmap row of `ow` bits (`owd` words) at or after x: its
/// start in a, x just past its end (clamped to ow); false when there is none.
__device__ __forceinline__ bool nextRun(const unsigned long long* row, int ow, int owd, int& x, int& a) {
  while (x < ow) {
    const unsigned long long v = row[x >> 6] >> (x & 63);  // next set bit at or after x
    if (!v) {
      x = (x | 63) + 1;
      continue;
    }
    x += __ffsll((long long)v) - 1;
    if (x >= ow) return false;
    a = x;
    for (;;) {  // next clear bit
      const unsigned long long u = ~row[x >> 6] >> (x & 63);
      if (u) {
        x += __ffsll((long long)u) - 1;
        break;
      }
      x = (x | 63) + 1;
      if (x >= 64 * owd) break;
    }
    x = min(x, ow);
    return true;
  }
  return false;
}
__device__ __forceinline__ double dmin(double a, double b) { return b < a ? b : a; }
__device__ __forceinline__ double dmax(double a, double b) { return a < b ? b : a; }

// pack.cpp triOverlapsTexel.
__device__ bool triOverlapsDev(const double* p, int i, int j) {
  const double e = 1e-6;
  const double cx = i + 0.5, cy = j + 0.5, hb = 0.5 - e;
  const double mnx = dmin(dmin(p[0], p[2]), p[4]), mxx = dmax(dmax(p[0], p[2]), p[4]);
  const double mny = dmin(dmin(p[1], p[3]), p[5]), mxy = dmax(dmax(p[1], p[3]), p[5]);
  if (mxx < cx - hb || mnx > cx + hb || mxy < cy - hb || mny > cy + hb) return false;
  for (int k = 0; k < 3; ++k) {
    const double ax = p[2 * k], ay = p[2 * k + 1];
    const double bx = p[2 * ((k + 1) % 3)], by = p[2 * ((k + 1) % 3) + 1];
    const double nx = by - ay, ny = ax - bx;
    if (nx == 0 && ny == 0) continue;
    double lo = 1e300, hi = -1e300;
    for (int m = 0; m < 3; ++m) {
      const double d = dadd(dmul(nx, p[2 * m]), dmul(ny, p[2 * m + 1]));
      lo = dmin(lo, d);
      hi = dmax(hi, d);
    }
    const double c = dadd(dmul(nx, cx), dmul(ny, cy)), r = dmul(dadd(fabs(nx), fabs(ny)), hb);
    if (hi < c - r || lo > c + r) return false;
  }
  return true;
}

// 64 bits of a row of n words starting at column col (any integer; outside the row: 0).
__device__ __forceinline__ unsigned long long rowBits(const unsigned long long* row, int n, int col) {
  const int i = col >= 0 ? col >> 6 : -((63 - col) >> 6), sh = col - 64 * i;
  const unsigned long long lo = i >= 0 && i < n ? row[i] : 0ull;
  if (!sh) return lo;
  const unsigned long long hi = i + 1 >= 0 && i + 1 < n ? row[i + 1] : 0ull;
  return (lo >> sh) | (hi << (64 - sh));
}
__device__ __forceinline__ int bitAt(const unsigned long long* img, int words, int x, int y) {
  return int((img[(long long)y * words + (x >> 6)] >> (x & 63)) & 1ull);
}
// Word wd of row Y of the raw raster (w x h, rw words a row) dilated by span = 2 * gutter (pack.cpp
// dilate: bit (X, Y) = any raw bit in [X - span, X] x [Y - span, Y]).
__device__ unsigned long long dilWord(const unsigned long long* raw, int rw, int h, int span, int Y, int wd) {
  unsigned long long v = 0;
  for (int y = max(0, Y - span); y <= min(h - 1, Y); ++y)
    for (int k = 0; k <= span; ++k) v |= rowBits(raw + (long long)y * rw, rw, 64 * wd - k);
  return v;
}
__device__ __forceinline__ unsigned long long erodeWordDev(unsigned long long lo, unsigned long long hi, int side) {
  for (int k = 1; k < side; k *= 2) {
    lo &= (lo >> k) | (hi << (64 - k));
    hi &= hi >> k;
  }
  return lo;
}

__global__ void __launch_bounds__(128, 4) prepKernel(PrepArgs A) {
  const int c = A.first + int(blockIdx.x);
  const int tid = int(threadIdx.x), nt = int(blockDim.x);
#ifdef __CUDACC__
  __shared__ unsigned long long sred[8];
  __shared__ int spart[128];
#else
  unsigned long long* sred = emuBlockShared<unsigned long long>(8 + 64);
  int* spart = reinterpret_cast<int*>(sred + 8);
#endif
  if (c >= A.nCharts) return;
  const PrepChart C = A.charts[c];
  if (C.w == 0) {
    if (tid == 0) A.kept[5LL * c] = 0;
    return;
  }
  const int g = A.gutter, w = C.w, h = C.h, rw = (w + 63) >> 6;
  const int W = w + 2 * g, H = h + 2 * g, dw = (W + 63) >> 6;
  unsigned long long* raw = A.scratch + C.raw;
  unsigned long long* dil = A.scratch + C.dil;
  int* stat = A.stat + C.stat;
  // rasterize: every (triangle, texel of its box), the conservative test.
  for (int i = tid; i < h * rw; i += nt) raw[i] = 0;
  if (tid < 8) sred[tid] = 0;
  __syncthreads();
  {
    const long long b0 = A.tbox[C.tri0], total = A.tbox[C.tri1] - b0;
    for (long long q = tid; q < total; q += nt) {
      long long lo = C.tri0, hi = C.tri1 - 1;
      while (lo < hi) {
        const long long mid = (lo + hi + 1) >> 1;
        if (A.tbox[mid] - b0 <= q) lo = mid;
        else hi = mid - 1;
      }
      const int* bx = A.box + 4 * lo;
      const long long r = q - (A.tbox[lo] - b0);
      const int bw = bx[1] - bx[0] + 1;
      const int i = bx[0] + int(r % bw), j = bx[2] + int(r / bw);
      if (triOverlapsDev(A.p + 6 * lo, i, j)) aor64(raw + (long long)j * rw + (i >> 6), 1ull << (i & 63));
    }
  }
  __syncthreads();
  {
    unsigned long long n = 0;
    for (int i = tid; i < h * rw; i += nt) n += (unsigned long long)__popcll(raw[i]);
    if (n) atomicAdd(&sred[0], n);
  }
  __syncthreads();
  if (sred[0] == 0) {
    if (tid == 0) raw[(long long)C.degY * rw + (C.degX >> 6)] |= 1ull << (C.degX & 63);
    __syncthreads();
    if (tid == 0) sred[0] = 1;
  }
  // dilate (and the counts: gross, own).
  for (int i = tid; i < H * dw; i += nt) {
    const unsigned long long v = dilWord(raw, rw, h, 2 * g, i / dw, i % dw);
    dil[i] = v;
    if (v) atomicAdd(&sred[1], (unsigned long long)__popcll(v));
  }
  if (A.shared && g >= 2) {
    const int gh = g / 2, W2 = w + 2 * gh, H2 = h + 2 * gh, dw2 = (W2 + 63) >> 6;
    for (int i = tid; i < H2 * dw2; i += nt) {
      const unsigned long long v = dilWord(raw, rw, h, 2 * gh, i / dw2, i % dw2);
      if (v) atomicAdd(&sred[2], (unsigned long long)__popcll(v));
    }
  }
  __syncthreads();
  const unsigned long long texels = sred[0], gross = sred[1];
  const unsigned long long own = !A.shared || g < 2 ? (A.shared ? texels : gross) : sred[2];
  const bool rect = double(texels) >= 0.90 * double(w) * double(h);
  __syncthreads();
  int nKept = 0;
  int keptRot[4] = {0, 0, 0, 0};
  for (int r = 0; r < A.nrot; ++r) {
    const int ow = (r & 1) ? H : W, oh = (r & 1) ? W : H, owd = (ow + 63) >> 6;
    unsigned long long* test = A.scratch + C.test[r];
    unsigned long long* cm = A.bits + C.commit[r];
    // rotate (pack.cpp rotate: output (x, y) of the W x H image turned r quarter turns).
    for (int i = tid; i < oh * owd; i += nt) {
      const int y = i / owd, wd = i % owd;
      unsigned long long tv = 0, cv = 0;
      if (r == 0 && !A.shared) {  // no turn: the dilated words themselves (same width, same rows)
        const unsigned long long last = ow - 64 * wd >= 64 ? ~0ull : (1ull << (ow - 64 * wd)) - 1;
        test[i] = rect ? last : dil[i];
        cm[i] = dil[i];
        continue;
      }
      for (int b = 0; b < 64; ++b) {
        const int x = 64 * wd + b;
        if (x >= ow) break;
        int si = x, sj = y;
        if (r == 1) si = W - 1 - y, sj = x;
        else if (r == 2) si = W - 1 - x, sj = H - 1 - y;
        else if (r == 3) si = y, sj = H - 1 - x;
        const unsigned long long d = (unsigned long long)bitAt(dil, dw, si, sj);
        unsigned long long cb = d;
        if (A.shared) {
          const int ri = si - g, rj = sj - g;
          cb = ri >= 0 && ri < w && rj >= 0 && rj < h ? (unsigned long long)bitAt(raw, rw, ri, rj) : 0ull;
        }
        tv |= (rect ? 1ull : d) << b;
        cv |= cb << b;
      }
      test[i] = tv;
      cm[i] = cv;
    }
    __syncthreads();
    // sameMask against the templates kept so far.
    bool dup = false;
    for (int t = 0; t < nKept && !dup; ++t) {
      const int rt = keptRot[t];
      if (((rt & 1) ? H : W) != ow || ((rt & 1) ? W : H) != oh) continue;
      const unsigned long long* other = A.scratch + C.test[rt];
      if (tid == 0) sred[3] = 0;
      __syncthreads();
      for (int i = tid; i < oh * owd; i += nt)
        if (test[i] != other[i]) sred[3] = 1;
      __syncthreads();
      dup = sred[3] == 0;
      __syncthreads();
    }
    if (dup) continue;
    // toMask's key run and maskRuns' row runs: per row its runs, longest run (first of that length).
    if (tid < 8) sred[tid] = tid == 4 ? ~0ull : 0ull;
    __syncthreads();
    const int chunk = (oh + nt - 1) / nt;
    {
      int part = 0;
      for (int y = tid * chunk; y < min(oh, (tid + 1) * chunk); ++y) {
        const unsigned long long* row = test + (long long)y * owd;
        int cnt = 0, best = 0, bestOff = 0;
        for (int x = 0, a = 0; nextRun(row, ow, owd, x, a);) {
          ++cnt;
          if (x - a > best) best = x - a, bestOff = a;
        }
        stat[4 * y] = cnt;
        stat[4 * y + 1] = best;
        stat[4 * y + 2] = bestOff;
        A.rowLen[C.rowLen[r] + y] = best;
        part += cnt;
        if (best) amax64(&sred[0], ((unsigned long long)best << 32) | (0xFFFFFFFFull - (unsigned long long)y));
      }
      spart[tid] = part;
    }
    __syncthreads();
    if (tid == 0) {
      int acc = 0;
      for (int i = 0; i < nt; ++i) {
        const int v = spart[i];
        spart[i] = acc;
        acc += v;
      }
      sred[1] = (unsigned long long)acc;
      const unsigned long long base = atomicAdd(A.runCount, (unsigned long long)acc);
      sred[2] = base;
    }
    __syncthreads();
    const int keyLen = int(sred[0] >> 32);
    const int keyRow = keyLen ? int(0xFFFFFFFFull - (sred[0] & 0xFFFFFFFFull)) : 0;
    const int keyOff = keyLen ? stat[4 * keyRow + 2] : 0;
    const int nruns = int(sred[1]);
    const unsigned long long runBase = sred[2];
    const bool fits = runBase + (unsigned long long)nruns <= A.runCap;
    if (fits) {
      const int keyCnt = stat[4 * keyRow];
      int excl = spart[tid];
      for (int y = tid * chunk; y < min(oh, (tid + 1) * chunk); ++y) {
        const int cnt = stat[4 * y];
        const int pos = y == keyRow ? 0 : keyCnt + excl - (y > keyRow ? keyCnt : 0);
        excl += cnt;
        if (!cnt) continue;
        const unsigned long long* row = test + (long long)y * owd;
        unsigned long long* out = A.runs + runBase + pos;
        int n = 0;
        for (int x = 0, a = 0; n < cnt && nextRun(row, ow, owd, x, a);) {
          out[n++] = (unsigned long long)y | ((unsigned long long)a << 16) | ((unsigned long long)(x - a) << 32);
        }
      }
    }
    // findSquare: per side 32..4, the first, last, leftmost and rightmost solid squares.
    int sq = 0, sqX = 0, sqY = 0, np = 0, probe[kGpuProbes] = {};
    bool first = true;
    for (int l = 3; l >= 0; --l) {
      const int side = 4 << l;
      if (ow < side || oh < side) continue;
      if (!first && l != 0) continue;  // besides the largest side, probe only with the smallest
      __syncthreads();
      if (tid == 0) sred[3] = ~0ull, sred[4] = 0, sred[5] = ~0ull, sred[6] = 0;
      __syncthreads();
      for (int y = tid; y + side <= oh; y += nt) {
        int mn = -1, mx = -1;
        for (int wd = 0; wd < owd; ++wd) {
          unsigned long long lo = ~0ull, hi = wd + 1 < owd ? ~0ull : 0ull;
          for (int d = 0; d < side; ++d) {
            lo &= test[(long long)(y + d) * owd + wd];
            if (wd + 1 < owd) hi &= test[(long long)(y + d) * owd + wd + 1];
          }
          const unsigned long long v = erodeWordDev(lo, hi, side);
          if (!v) continue;
          if (mn < 0) mn = 64 * wd + __ffsll((long long)v) - 1;
          mx = 64 * wd + 63 - __clzll((long long)v);
        }
        if (mn < 0) continue;
        const unsigned long long Y = (unsigned long long)y;
        amin64(&sred[3], (Y << 32) | (unsigned long long)mn);                          // first
        amax64(&sred[4], (Y << 32) | (unsigned long long)mx);                          // last
        amin64(&sred[5], ((unsigned long long)mn << 32) | Y);                          // leftmost
        amax64(&sred[6], ((unsigned long long)mx << 32) | (0xFFFFFFFFull - Y));        // rightmost
      }
      __syncthreads();
      if (sred[3] == ~0ull) continue;
      const int fy = int(sred[3] >> 32), fx = int(sred[3] & 0xFFFFFFFFull);
      const int ly = int(sred[4] >> 32), lx = int(sred[4] & 0xFFFFFFFFull);
      const int minx = int(sred[5] >> 32), minxy = int(sred[5] & 0xFFFFFFFFull);
      const int maxx = int(sred[6] >> 32), maxxy = int(0xFFFFFFFFull - (sred[6] & 0xFFFFFFFFull));
      if (first) {
        sq = side, sqX = fx, sqY = fy;
        first = false;
      }
      const int pr[3][2] = {{lx, ly}, {minx, minxy}, {maxx, maxxy}};
      for (int q = 0; q < 3; ++q)
        if (np < kGpuProbes) probe[np++] = l | pr[q][0] << 2 | pr[q][1] << 17;
    }
    if (tid == 0) {
      DevTmpl d{};
      d.w = ow, d.h = oh, d.words = owd, d.keyRow = keyRow, d.keyOff = keyOff, d.keyLen = keyLen;
      d.nruns = nruns;
      d.runOff = (long long)runBase;
      d.rowLenOff = C.rowLen[r];
      d.commitOff = C.commit[r];
      d.sqLvl = -1;
      if (sq) {
        d.sqLvl = 0;
        while ((4 << d.sqLvl) < sq) ++d.sqLvl;
        d.sqX = sqX, d.sqY = sqY;
        d.nprobes = np;
        for (int q = 0; q < np; ++q) d.probe[q] = probe[q];
      }
      A.tmpl[4LL * c + nKept] = d;
      A.kept[5LL * c + 1 + nKept] = (unsigned char)r;
    }
    keptRot[nKept++] = r;
    __syncthreads();
  }
  if (tid == 0) {
    A.kept[5LL * c] = (unsigned char)nKept;
    A.counts[3LL * c] = texels;
    A.counts[3LL * c + 1] = gross;
    A.counts[3LL * c + 2] = own;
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
  unsigned* surv = nullptr;
  void release() {
    cudaFree(surv);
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

namespace {
// What cudaPrepare leaves on the device for cudaPlace (GpuPrepOut::dev).
struct DevPrep {
  DevTmpl* tmpl = nullptr;
  unsigned long long* runs = nullptr;
  unsigned long long* bits = nullptr;
  int* rowLen = nullptr;
  ~DevPrep() {
    cudaFree(tmpl);
    cudaFree(runs);
    cudaFree(bits);
    cudaFree(rowLen);
  }
};
}  // namespace

std::string cudaPrepare(const GpuPrepIn& in, GpuPrepOut& out) {
  if (!cudaDevicePresent()) return "no CUDA device";
  const auto tStart = std::chrono::steady_clock::now();
  double kernelSeconds = 0;
  const int n = int(in.w.size());
  out.texels.assign(std::size_t(n), 0);
  out.gross.assign(std::size_t(n), 0);
  out.own.assign(std::size_t(n), 0);
  out.kept.assign(std::size_t(n) * 5, 0);
  auto dp = std::make_shared<DevPrep>();
  out.dev = dp;
  if (n == 0) return {};
  // Layout (host): per chart its scratch, output masks and row arrays.
  const int g = in.gutter;
  std::vector<PrepChart> pc(static_cast<std::size_t>(n));
  long long scratch = 0, stat = 0, bits = 0, rows = 0;
  for (int c = 0; c < n; ++c) {
    PrepChart& C = pc[std::size_t(c)];
    C = PrepChart{};
    C.w = in.w[std::size_t(c)], C.h = in.h[std::size_t(c)];
    C.degX = in.degX[std::size_t(c)], C.degY = in.degY[std::size_t(c)];
    C.tri0 = in.tri[std::size_t(c)], C.tri1 = in.tri[std::size_t(c) + 1];
    if (C.w == 0) continue;
    const long long W = C.w + 2 * g, H = C.h + 2 * g;
    C.raw = scratch;
    scratch += (long long)C.h * ((C.w + 63) / 64);
    C.dil = scratch;
    scratch += H * ((W + 63) / 64);
    C.stat = stat;
    stat += 4 * std::max(W, H);
    for (int r = 0; r < in.nrot; ++r) {
      const long long ow = (r & 1) ? H : W, oh = (r & 1) ? W : H, words = oh * ((ow + 63) / 64);
      C.test[r] = scratch;
      scratch += words;
      C.commit[r] = bits;
      bits += words;
      C.rowLen[r] = rows;
      rows += oh;
    }
  }
  const std::size_t ntri = in.box.size() / 4;
  std::vector<long long> tbox(ntri + 1, 0);
  for (std::size_t t = 0; t < ntri; ++t) {
    const int* b = &in.box[4 * t];
    tbox[t + 1] = tbox[t] + (long long)(b[1] - b[0] + 1) * (b[3] - b[2] + 1);
  }
  Checker ck;
  PrepChart* dCharts = nullptr;
  double* dP = nullptr;
  int *dBox = nullptr, *dStat = nullptr;
  long long* dTbox = nullptr;
  unsigned long long *dScratch = nullptr, *dCounts = nullptr, *dRunCount = nullptr;
  unsigned char* dKept = nullptr;
  auto freeTemp = [&] {
    cudaFree(dCharts);
    cudaFree(dP);
    cudaFree(dBox);
    cudaFree(dStat);
    cudaFree(dTbox);
    cudaFree(dScratch);
    cudaFree(dCounts);
    cudaFree(dRunCount);
    cudaFree(dKept);
  };
  unsigned long long runCap = (unsigned long long)rows * 3 + 4096;
  if (!upload(ck, dCharts, pc.data(), pc.size()) || !upload(ck, dP, in.p.data(), in.p.size()) ||
      !upload(ck, dBox, in.box.data(), in.box.size()) || !upload(ck, dTbox, tbox.data(), tbox.size()) ||
      !ck(cudaMalloc(&dScratch, std::size_t(std::max(1LL, scratch)) * 8), "cudaMalloc") ||
      !ck(cudaMalloc(&dStat, std::size_t(std::max(1LL, stat)) * 4), "cudaMalloc") ||
      !ck(cudaMalloc(&dp->bits, std::size_t(std::max(1LL, bits)) * 8), "cudaMalloc") ||
      !ck(cudaMalloc(&dp->rowLen, std::size_t(std::max(1LL, rows)) * 4), "cudaMalloc") ||
      !ck(cudaMalloc(&dp->tmpl, std::size_t(n) * 4 * sizeof(DevTmpl)), "cudaMalloc") ||
      !ck(cudaMalloc(&dCounts, std::size_t(n) * 3 * 8), "cudaMalloc") ||
      !ck(cudaMalloc(&dKept, std::size_t(n) * 5), "cudaMalloc") ||
      !ck(cudaMalloc(&dRunCount, 8), "cudaMalloc")) {
    freeTemp();
    return ck.err;
  }
  for (int attempt = 0; attempt < 2; ++attempt) {
    cudaFree(dp->runs);
    dp->runs = nullptr;
    if (!ck(cudaMalloc(&dp->runs, std::size_t(runCap) * 8), "cudaMalloc") ||
        !ck(cudaMemset(dRunCount, 0, 8), "memset")) {
      freeTemp();
      return ck.err;
    }
    PrepArgs A{dCharts, dP, dBox, dTbox, dScratch, dStat, dp->bits, dp->rowLen, dp->runs, runCap, dRunCount,
               dp->tmpl, dCounts, dKept, g, in.shared ? 1 : 0, in.nrot, n, 0};
#ifdef __CUDACC__
    const auto tk = std::chrono::steady_clock::now();
    prepKernel<<<unsigned(n), 128>>>(A);
    if (!ck(cudaGetLastError(), "prepKernel launch") || !ck(cudaDeviceSynchronize(), "prepKernel")) {
      freeTemp();
      return ck.err;
    }
    kernelSeconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - tk).count();
#else
    for (int c0 = 0; c0 < n; c0 += 8) {  // emulation: a few blocks (threads) at a time
      A.first = c0;
      emuLaunch(dim3(unsigned(std::min(8, n - c0))), dim3(128), [&] { prepKernel(A); });
    }
#endif
    unsigned long long used = 0;
    if (!ck(cudaMemcpy(&used, dRunCount, 8, cudaMemcpyDeviceToHost), "download")) {
      freeTemp();
      return ck.err;
    }
    if (used <= runCap) break;
    runCap = used;  // the runs did not fit: again with room for all of them
    if (attempt == 1) {
      freeTemp();
      return "prepare: row runs overflow";
    }
  }
  std::vector<unsigned long long> counts(std::size_t(n) * 3);
  if (!ck(cudaMemcpy(counts.data(), dCounts, counts.size() * 8, cudaMemcpyDeviceToHost), "download") ||
      !ck(cudaMemcpy(out.kept.data(), dKept, out.kept.size(), cudaMemcpyDeviceToHost), "download")) {
    freeTemp();
    return ck.err;
  }
  for (int c = 0; c < n; ++c) {
    out.texels[std::size_t(c)] = counts[3 * std::size_t(c)];
    out.gross[std::size_t(c)] = counts[3 * std::size_t(c) + 1];
    out.own[std::size_t(c)] = counts[3 * std::size_t(c) + 2];
  }
  freeTemp();
  if (statsWanted())
    std::fprintf(stderr, "pack cuda prepare: %d charts, %zu triangles; cudaPrepare %.4f s, of it kernel %.4f s\n", n, ntri,
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - tStart).count(), kernelSeconds);
  return {};
}

std::string cudaPlace(std::vector<GpuJob*>& jobs) {
  if (!cudaDevicePresent()) return "no CUDA device";
  const auto tStart = std::chrono::steady_clock::now();
  double kernelSeconds = 0;
  Checker ck;
  int dev = 0, sms = 0, coop = 0, bps = 0;
  if (!ck(cudaGetDevice(&dev), "cudaGetDevice") ||
      !ck(cudaDeviceGetAttribute(&sms, cudaDevAttrMultiProcessorCount, dev), "attribute") ||
      !ck(cudaDeviceGetAttribute(&coop, cudaDevAttrCooperativeLaunch, dev), "attribute") ||
      !ck(cudaOccupancyMaxActiveBlocksPerMultiprocessor(&bps, placeKernel<false, false>, kThreads, 0), "occupancy"))
    return ck.err;
  bps = std::max(1, std::min(bps, 2));
  // Tuning only (results do not depend on them); read every call, so one process can time variants.
  const int blocksEnv = [] {
    const char* e = std::getenv("CITYLOD_PACK_CUDA_BLOCKS");
    return e ? std::atoi(e) : 0;
  }();
  // One block per SM (measured on the H100, largest set: 132 blocks 0.84 s, 264 blocks 1.15 s, fourth
  // session): fewer warps overshoot the winner's row, the group barrier is cheaper, and the kernel
  // may use 128 registers a thread (__launch_bounds__(kThreads, 1): fewer spills).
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
    double box = J.boxArea;
    if (!J.dev)
      for (int k = 0; k < n; ++k) box += double(J.tmpl[std::size_t(J.chartTmpl[k])].w) * J.tmpl[std::size_t(J.chartTmpl[k])].h;
    const double first = n ? double(J.newPageW[0]) * J.hlimit : 1;
    static const int poolEnv = [] {
      const char* e = std::getenv("CITYLOD_PACK_CUDA_PAGES");  // first page slots per set (tuning/tests only)
      return e ? std::atoi(e) : 0;
    }();
    const int pool = poolEnv > 0 ? poolEnv : std::max(1, std::min(n, 1 + int(box / (0.5 * first))));
    // Templates: from the device preparation (cudaPrepare), or from the host's (uploaded here).
    const DevTmpl* tmplD = nullptr;
    const unsigned long long *runsD = nullptr, *bitsD = nullptr;
    const int* rowLenD = nullptr;
    std::vector<int> pairs;
    bool ok = true;
    if (J.dev) {
      const DevPrep* P = static_cast<const DevPrep*>(J.dev.get());
      tmplD = P->tmpl, runsD = P->runs, bitsD = P->bits, rowLenD = P->rowLen;
      pairs = J.chartTmpl;
    } else {
      std::vector<DevTmpl> dt;
      std::vector<int> rowLen;
      searchTemplates(J, dt, rowLen);
      for (int k = 0; k < n; ++k) pairs.push_back(J.chartTmpl[k]), pairs.push_back(J.chartTmpl[k + 1] - J.chartTmpl[k]);
      ok = upload(ck, B.tmpl, dt.data(), dt.size()) &&
           upload(ck, B.runs, reinterpret_cast<const unsigned long long*>(J.runs.data()), J.runs.size()) &&
           upload(ck, B.rowLen, rowLen.data(), rowLen.size()) &&
           upload(ck, B.bits, reinterpret_cast<const unsigned long long*>(J.bits.data()), J.bits.size());
      tmplD = B.tmpl, runsD = B.runs, bitsD = B.bits, rowLenD = B.rowLen;
    }
    if (!ok || !upload(ck, B.chartTmpl, pairs.data(), pairs.size()) ||
        !upload(ck, B.newPageW, J.newPageW.data(), J.newPageW.size()) ||
        !ck(cudaMalloc(&B.occ, std::size_t(pool) * maxStride * J.hlimit * 8), "cudaMalloc pages") ||
        !ck(cudaMalloc(&B.sq, std::size_t(pool) * 4 * maxStride * J.hlimit * 8), "cudaMalloc pages") ||
        !ck(cudaMalloc(&B.sqw, std::size_t(pool) * 4 * J.hlimit * 8), "cudaMalloc pages") ||
        !ck(cudaMalloc(&B.maxRun, std::size_t(pool) * J.hlimit * 4), "cudaMalloc pages") ||
        !ck(cudaMalloc(&B.meta, std::size_t(pool) * 16), "cudaMalloc pages") ||
        !ck(cudaMalloc(&B.state, 16), "cudaMalloc") || !ck(cudaMemset(B.state, 0, 16), "memset") ||
        !ck(cudaMalloc(&B.outPage, std::max(1, n) * sizeof(unsigned)), "cudaMalloc") ||
        !ck(cudaMalloc(&B.outKey, std::max(1, n) * sizeof(unsigned long long)), "cudaMalloc") ||
        !ck(cudaMalloc(&B.surv, 2 * kSurvWords * sizeof(unsigned)), "cudaMalloc")) {
      cleanup();
      return ck.err;
    }
    const int flagsEnv = [] {
      const char* e = std::getenv("CITYLOD_PACK_CUDA_FLAGS");  // tuning only: results do not depend on it
      return e ? std::atoi(e) : kDefaultFlags;
    }();
    dj[i] = DevJob{tmplD, runsD, rowLenD, stats, flagsEnv, B.chartTmpl, bitsD, B.newPageW, B.occ, B.sq, B.sqw, maxStride <= 64 ? 1 : 0, B.maxRun, B.meta, B.state,
                   B.outPage, B.outKey, n, J.hlimit, maxStride, pool, B.surv};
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
    // The counting kernel when counters are wanted; flag 1048576: that kernel without counters
    // (the previous build's register use, for timing against the default in one process).
    // Flag 2097152: the kernel with the pipelined item heads (its registers are spent only there).
    const bool counting = stats || (launch[0].flags & 1048576) != 0, pipe = (launch[0].flags & 2097152) != 0;
    const void* kern = counting ? (const void*)placeKernel<true, false>
                                : (pipe ? (const void*)placeKernel<false, true> : (const void*)placeKernel<false, false>);
    const cudaError_t le = coop ? cudaLaunchCooperativeKernel(kern, dim3(unsigned(grid)), dim3(kThreads), args, 0, nullptr)
                                : cudaLaunchKernel(kern, dim3(unsigned(grid)), dim3(kThreads), args, 0, nullptr);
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
                   "%.0f search cycles per warp (mean); %.0f cycles the longest warp of a phase (commit included, %.0f "
                   "phases a chart), %.0f cycles the longest commit of a phase, %.0f commit cycles per warp (mean); per warp and chart (mean) %.0f cycles item heads, "
                   "%.0f candidate-word rounds, %.0f warp word tests; %.0f cycles the longest item of a phase, %.1f items "
                   "the most of a warp; cudaPlace %.3f s, of it kernel %.3f s\n",
                   jobs.size(), gridMax, c[kCharts], double(c[kItems]) / n, double(c[kItemsPassed]) / n,
                   double(c[kCandWords]) / n, double(c[kLaneTests]) / n, double(c[kWordTests]) / n, double(c[kCyclesSearch]) / n, double(c[kCyclesCommit]) / n,
                   double(c[kWarpBusy]) / n / (double(gridMax) * (kThreads / 32)),
                   double(c[kPhaseMax]) / double(c[kPhases] ? c[kPhases] : 1), double(c[kPhases]) / n,
                   double(c[kCommitMax]) / double(c[kPhases] ? c[kPhases] : 1),
                   double(c[kCommitBusy]) / n / (double(gridMax) * (kThreads / 32)),
                   double(c[kCycHead]) / n / (double(gridMax) * (kThreads / 32)),
                   double(c[kCycCand]) / n / (double(gridMax) * (kThreads / 32)),
                   double(c[kCycExact]) / n / (double(gridMax) * (kThreads / 32)),
                   double(c[kItemMax]) / double(c[kPhases] ? c[kPhases] : 1), double(c[kItemsMax]) / double(c[kPhases] ? c[kPhases] : 1),
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - tStart).count(), kernelSeconds);
      if (c[kPairTries])
        std::fprintf(stderr, "pack cuda several charts a phase: %llu phases searched more than one, %llu further charts resolved (%.1f%%), %llu phases\n",
                     c[kPairTries], c[kPairHits], 100.0 * double(c[kPairHits]) / double(c[kPairTries]), c[kPhases]);
      std::fprintf(stderr, "pack cuda deciles (chart order: leader cycles a chart, charts):");
      for (int d = 0; d < 10; ++d)
        std::fprintf(stderr, " %.0f/%llu", c[kDecile0 + 2 * d + 1] ? double(c[kDecile0 + 2 * d]) / double(c[kDecile0 + 2 * d + 1]) : 0.0,
                     c[kDecile0 + 2 * d + 1]);
      std::fprintf(stderr, "\n");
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
