// CUDA twin of the packer's placement loop (see pack.cpp). The whole loop stays on the device:
// one persistent kernel per call places every chart of every job, without host round trips.
//
// A job (one chart set) runs on a group of thread blocks that are all resident at once
// (cooperative launch); the group synchronises with its own barrier (atomic counter +
// generation). Many jobs (the pack queue: many nodes' or atlases' chart sets) run at the same
// time on different groups; a group takes the next job from a counter when it finishes one.
//
// Per chart and page, the group's warps take work items (bottom row b, template t) in
// increasing b. A warp checks 32 of the template's rows at once against the page rows' longest
// free runs (a necessary condition), then each lane takes a 64-column word of the row and tests
// its 64 placements at once on the template's row runs (erosion of the page's free bits by each
// run's length: exact for small templates; for large ones a few sampled runs, then the warp tests
// the surviving words one by one, lanes over the runs). The first fit goes to an atomicMin on the
// key (bottom, x, template); a warp stops once the best key's bottom is above its next item's.
// The minimum of a total order does not depend on the order of the atomics or on which warp ran
// what, so the result equals the CPU's minimum, bit for bit. After a barrier every thread reads
// the winner; warps commit the mask rows and recompute the rows' longest free runs (warp
// reduction), and the next chart starts after a second barrier.
#include <cuda_runtime.h>

#include <algorithm>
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
struct DevTmpl {
  int w, h, words, keyRow, keyOff, keyLen, nruns, pad;
  long long runOff, rowLenOff, commitOff;
};

// Optional counters (CITYLOD_PACK_CUDA_STATS=1): where the placement loop spends its time.
enum Stat { kItems, kItemsPassed, kWordTests, kCyclesSearch, kCyclesCommit, kCharts, kStatCount };

struct DevJob {
  const DevTmpl* tmpl;
  const unsigned long long* runs;
  const int* rowLen;
  unsigned long long* stats;  // kStatCount counters or null
  int flags;                  // tuning (CITYLOD_PACK_CUDA_FLAGS): 1 = search reads through L1 (unmeasured)
  const int* chartTmpl;
  const unsigned long long* bits;
  const int* newPageW;
  unsigned long long* occ;  // poolPages slots of maxStride * hlimit words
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


// v & (bit i: page columns [p + i, p + i + len) of `row` all free), 1 <= len <= 64; columns past
// the row's stride count as occupied.
__device__ __forceinline__ unsigned long long runFree(const unsigned long long* row, int stride, int p, int len,
                                                      unsigned long long v, bool l1) {
  const int w0 = p >> 6, s = p & 63;
  const unsigned long long f0 = w0 < stride ? ~ldo(row + w0, l1) : 0ull;
  const unsigned long long f1 = w0 + 1 < stride ? ~ldo(row + w0 + 1, l1) : 0ull;
  unsigned long long lo = f0, hi = f1;
  if (s) {
    // Window bits up to 62 + len are read: the third word only when they reach it.
    const unsigned long long f2 = (s + len >= 66 && w0 + 2 < stride) ? ~ldo(row + w0 + 2, l1) : 0ull;
    lo = (f0 >> s) | (f1 << (64 - s));
    hi = (f1 >> s) | (f2 << (64 - s));
  }
  return v & erodeWindow(lo, hi, len);
}

// Exact test of the 64 placements x0 + i (bits of v) of a template whose top row is page row y,
// over its runs first, first + step, ...: the bits of v whose placement is free on those runs.
__device__ unsigned long long exactRuns(const unsigned long long* occ, int stride, int y, const unsigned long long* runs,
                                        int first, int n, int step, int x0, unsigned long long v, bool l1) {
  for (int ri = first; ri < n && v; ri += step) {
    const unsigned long long R = __ldg(runs + ri);
    const int r = int(R & 0xFFFFu), a = int((R >> 16) & 0xFFFFu), len = int(R >> 32);
    const unsigned long long* row = occ + (long long)(y + r) * stride;
    for (int c0 = 0; c0 < len && v; c0 += 64) v = runFree(row, stride, x0 + a + c0, min(64, len - c0), v, l1);
  }
  return v;
}

// Candidates among the 64 placements x0 + i of template m with its top row on page row y:
// the key row's longest run must be free there (and, for a large template, a few sampled runs
// too: each lane on its own word, independent loads); placements past xMax are dropped.
__device__ __forceinline__ unsigned long long wordCandidates(const unsigned long long* occ, int stride, int y,
                                                             const DevTmpl& m, const unsigned long long* runs,
                                                             bool laneExact, int x0, int xMax, bool l1) {
  unsigned long long c =
      runFree(occ + (long long)(y + m.keyRow) * stride, stride, x0 + m.keyOff, min(m.keyLen, 64), ~0ull, l1);
  const int lim = xMax - x0;
  if (lim < 63) c &= (1ull << (lim + 1)) - 1;
  if (!laneExact && c) {
#ifdef __CUDACC__
#pragma unroll
#endif
    for (int q = 0; q < kSampledRuns; ++q) {
      const unsigned long long R = __ldg(runs + (long long)q * (m.nruns - 1) / (kSampledRuns - 1));
      const int r = int(R & 0xFFFFu), a = int((R >> 16) & 0xFFFFu), len = int(R >> 32);
      c = runFree(occ + (long long)(y + r) * stride, stride, x0 + a, min(len, 64), c, l1);
    }
  }
  return c;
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
    const bool l1 = (J.flags & 1) != 0;
    int npages = J.state[0];
    const int hl = J.hlimit;
    const long long slotWords = (long long)J.maxStride * hl;
    unsigned attempt = 0;
    unsigned long long nItems = 0, nPassed = 0, nWordTests = 0, cyclesSearch = 0, cyclesCommit = 0, nCharts = 0;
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
        const int* mr = J.maxRun + (long long)pi * hl;
        unsigned long long* slot = &G->best[attempt % 3];
        // Search: items (b, t) in increasing b, spread over the group's warps.
        const long long total = (long long)(hl - bmin + 1) * nt;
        for (long long i = warpInG; i < total; i += nwarps) {
          const int b = bmin + int(i / nt), t = int(i % nt);
          unsigned long long cur = __shfl_sync(kFull, vload(slot), 0);
          if (cur != kNone && int(cur >> 32) < b) break;
          const DevTmpl m = J.tmpl[tb + t];
          const int y = b - m.h, xMax = wl - m.w;
          if (y < 0 || xMax < 0) continue;
          ++nItems;
          // Necessary: the page rows have free runs as long as the template rows' longest; the
          // lanes check 32 rows at once (every row of a short template; spread rows and the key
          // row of a tall one).
          {
            bool ok = true;
            if (lane < m.h) {
              const int r = m.h <= 32 ? lane : lane == 31 ? m.keyRow : int((long long)lane * (m.h - 1) / 30);
              ok = ldo(mr + y + r, l1) >= __ldg(J.rowLen + m.rowLenOff + r);
            }
            if (__ballot_sync(kFull, !ok)) continue;
          }
          ++nPassed;
          const unsigned long long* runs = J.runs + m.runOff;
          const bool laneExact = m.nruns <= kLaneRuns;
          const int nW = xMax / 64 + 1;
          bool done = false;
          // Each lane takes one 64-column word of the row: W0 + lane.
          for (int W0 = 0; W0 < nW && !done; W0 += 32) {
            if (makeKeyDev(b, 64 * W0, t) >= cur) break;
            const int x0 = 64 * (W0 + lane);
            unsigned long long c = W0 + lane < nW ? wordCandidates(occ, stride, y, m, runs, laneExact, x0, xMax, l1) : 0ull;
            // A small template: every run, exactly, by each lane on its own word.
            if (laneExact && c) c = exactRuns(occ, stride, y, runs, 0, m.nruns, 1, x0, c, l1);
            const unsigned ballot = __ballot_sync(kFull, c != 0);
            if (laneExact) {
              if (ballot) {
                const int src = __ffs(int(ballot)) - 1;
                const unsigned long long cs = __shfl_sync(kFull, c, src);
                const unsigned long long key = makeKeyDev(b, 64 * (W0 + src) + __ffsll((long long)cs) - 1, t);
                if (lane == 0 && key < cur) atomicMin(slot, key);
                done = true;
              }
              continue;
            }
            // A large template: the warp tests one word at a time, lanes over the runs.
            for (unsigned rest = ballot; rest; rest &= rest - 1) {
              const int src = __ffs(int(rest)) - 1, xw = 64 * (W0 + src);
              cur = __shfl_sync(kFull, vload(slot), 0);
              if (makeKeyDev(b, xw, t) >= cur) {
                done = true;
                break;
              }
              ++nWordTests;
              unsigned long long v = __shfl_sync(kFull, c, src);
              v = exactRuns(occ, stride, y, runs, lane, m.nruns, 32, xw, v, l1);
              for (int off = 16; off; off >>= 1) v &= __shfl_xor_sync(kFull, v, off);
              if (v) {
                if (lane == 0) atomicMin(slot, makeKeyDev(b, xw + __ffsll((long long)v) - 1, t));
                done = true;
                break;
              }
            }
          }
        }
        groupSync(G, nb);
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
      // Commit: one warp per mask row; then the row's longest free run.
      const int t = int(best & 0xFF), x = int((best >> 8) & 0xFFFFFF);
      const DevTmpl m = J.tmpl[tb + t];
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
      if (leader) {
        __stcg(meta + 2, max(ld(meta + 2), x + m.w));
        __stcg(meta + 3, max(ld(meta + 3), y + m.h));
        J.outPage[k] = unsigned(pi);
        J.outKey[k] = best;
      }
      groupSync(G, nb);
      if (J.stats) cyclesCommit += (unsigned long long)(clock64() - tCommit);
    }
    if (J.stats) {
      if (lane == 0) {
        atomicAdd(J.stats + kItems, nItems);
        atomicAdd(J.stats + kItemsPassed, nPassed);
        atomicAdd(J.stats + kWordTests, nWordTests);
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

// The search's view of a job's templates: runs per mask row, probe rows (see DevTmpl).
void searchTemplates(const GpuJob& J, std::vector<DevTmpl>& out, std::vector<unsigned long long>& runs,
                     std::vector<int>& rowLen) {
  out.clear();
  runs.clear();
  rowLen.clear();
  for (const GpuTemplate& g : J.tmpl) {
    DevTmpl d{};
    d.w = g.w, d.h = g.h, d.words = g.words, d.keyRow = g.keyRow, d.keyOff = g.keyOff, d.keyLen = g.keyLen;
    d.commitOff = g.commitOff;
    d.runOff = (long long)runs.size();
    d.rowLenOff = (long long)rowLen.size();
    for (int r = 0; r < g.h; ++r) {
      const std::uint64_t* row = J.bits.data() + g.testOff + std::int64_t(r) * g.words;
      int longest = 0;
      const int cols = g.words * 64;
      for (int c = 0; c < cols;) {
        if (!((row[c >> 6] >> (c & 63)) & 1u)) {
          ++c;
          continue;
        }
        const int a = c;
        while (c < cols && ((row[c >> 6] >> (c & 63)) & 1u)) ++c;
        runs.push_back((unsigned long long)r | ((unsigned long long)a << 16) | ((unsigned long long)(c - a) << 32));
        longest = std::max(longest, c - a);
      }
      rowLen.push_back(longest);
    }
    d.nruns = int((long long)runs.size() - d.runOff);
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
  int gridMax = sms * bps;
  if (blocksEnv > 0) gridMax = std::min(gridMax, blocksEnv);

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
    std::vector<unsigned long long> runs;
    std::vector<int> rowLen;
    searchTemplates(J, dt, runs, rowLen);
    if (!upload(ck, B.tmpl, dt.data(), dt.size()) || !upload(ck, B.runs, runs.data(), runs.size()) ||
        !upload(ck, B.rowLen, rowLen.data(), rowLen.size()) ||
        !upload(ck, B.chartTmpl, J.chartTmpl.data(), J.chartTmpl.size()) ||
        !upload(ck, B.bits, reinterpret_cast<const unsigned long long*>(J.bits.data()), J.bits.size()) ||
        !upload(ck, B.newPageW, J.newPageW.data(), J.newPageW.size()) ||
        !ck(cudaMalloc(&B.occ, std::size_t(pool) * maxStride * J.hlimit * 8), "cudaMalloc pages") ||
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
    dj[i] = DevJob{B.tmpl, B.runs, B.rowLen, stats, flagsEnv, B.chartTmpl, B.bits, B.newPageW, B.occ, B.maxRun, B.meta, B.state,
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
    if (!ck(le, "placeKernel launch") || !ck(cudaDeviceSynchronize(), "placeKernel")) {
      cleanupAll();
      return ck.err;
    }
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
      unsigned long long* occ = nullptr;
      int *mr = nullptr, *meta = nullptr;
      const std::size_t slot = std::size_t(D.maxStride) * D.hlimit;
      if (!ck(cudaMalloc(&occ, std::size_t(pool) * slot * 8), "cudaMalloc pages") ||
          !ck(cudaMalloc(&mr, std::size_t(pool) * D.hlimit * 4), "cudaMalloc pages") ||
          !ck(cudaMalloc(&meta, std::size_t(pool) * 16), "cudaMalloc pages") ||
          !ck(cudaMemcpy(occ, B.occ, std::size_t(D.poolPages) * slot * 8, cudaMemcpyDeviceToDevice), "copy") ||
          !ck(cudaMemcpy(mr, B.maxRun, std::size_t(D.poolPages) * D.hlimit * 4, cudaMemcpyDeviceToDevice), "copy") ||
          !ck(cudaMemcpy(meta, B.meta, std::size_t(D.poolPages) * 16, cudaMemcpyDeviceToDevice), "copy") ||
          !ck(cudaMemset(B.state + 2, 0, 4), "memset")) {
        cudaFree(occ);
        cudaFree(mr);
        cudaFree(meta);
        cleanupAll();
        return ck.err;
      }
      cudaFree(B.occ);
      cudaFree(B.maxRun);
      cudaFree(B.meta);
      B.occ = D.occ = occ;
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
                   "row test, %.1f word tests (warp exact), %.0f search + %.0f commit cycles (group leader)\n",
                   jobs.size(), gridMax, c[kCharts], double(c[kItems]) / n, double(c[kItemsPassed]) / n,
                   double(c[kWordTests]) / n, double(c[kCyclesSearch]) / n, double(c[kCyclesCommit]) / n);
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
