// CUDA twin of the packer's candidate search (see pack.cpp). For a band of page rows, one
// thread per (template, y, x) tests the template against the page occupancy with bitwise ANDs
// of packed 64-bit rows and offers its key (bottom, x, template) to an atomicMin. The minimum
// of a total order does not depend on the order of the atomics, so the result equals the CPU's.
// Bands go top-down until no unvisited row can beat the best key. Commits happen on the host,
// which uploads the changed rows.
#include <cuda_runtime.h>

#include <algorithm>
#include <cstdlib>
#include <string>
#include <vector>

#include "stages/pack/pack_internal.h"

namespace citylod::pack::detail {
namespace {

constexpr int kMaxTemplates = 4;
// Rows per launch. Later rows' threads mostly exit on the key test once a fit is found, so one
// large band per chart beats many synchronised small ones. CITYLOD_PACK_CUDA_BAND overrides
// (tuning only: the result does not depend on it).
constexpr int kBandRows = 4096;
constexpr int kThreads = 128;

struct DevMask {
  int w, h, words, keyRow, keyOff, keyLen;
  long long offset;  // first word in the template buffer
};
struct MaskSet {
  DevMask m[kMaxTemplates];
  int n;
};

__device__ bool fitsRowDev(const unsigned long long* occ, int stride, const unsigned long long* mb, int words,
                           int x, int row) {
  const unsigned long long* o = occ + (long long)row * stride;
  for (int k = 0; k < words; ++k) {
    const unsigned long long b = mb[k];
    if (!b) continue;
    const int pos = x + 64 * k, wi = pos >> 6, s = pos & 63;
    if (o[wi] & (b << s)) return false;
    if (s) {
      const unsigned long long hi = b >> (64 - s);
      if (hi && (o[wi + 1] & hi)) return false;
    }
  }
  return true;
}

__global__ void evalBand(const unsigned long long* occ, const int* maxRun, int stride, int wlimit, int hlimit,
                         const unsigned long long* bits, MaskSet ms, int y0, unsigned long long* best) {
  const int x = blockIdx.x * blockDim.x + threadIdx.x;
  const int y = y0 + (int)blockIdx.y;
  const int t = (int)blockIdx.z;
  if (t >= ms.n) return;
  const DevMask m = ms.m[t];
  if (x + m.w > wlimit || y + m.h > hlimit) return;
  if (maxRun[y + m.keyRow] < m.keyLen) return;
  const unsigned long long key = ((unsigned long long)(unsigned)(y + m.h) << 32) |
                                 ((unsigned long long)(unsigned)x << 8) | (unsigned long long)t;
  if (key >= *(volatile unsigned long long*)best) return;  // stale reads are only larger: safe
  const unsigned long long* mb = bits + m.offset;
  if (!fitsRowDev(occ, stride, mb + (long long)m.keyRow * m.words, m.words, x, y + m.keyRow)) return;
  for (int r = 0; r < m.h; ++r)
    if (r != m.keyRow && !fitsRowDev(occ, stride, mb + (long long)r * m.words, m.words, x, y + r)) return;
  atomicMin(best, key);
}

struct DevPage {
  unsigned long long* occ = nullptr;
  int* maxRun = nullptr;
};

}  // namespace

struct CudaSearch::Impl {
  std::vector<DevPage> pages;
  unsigned long long* bits = nullptr;
  std::size_t bitsCap = 0;
  unsigned long long* best = nullptr;
  std::string err;
  bool check(cudaError_t e, const char* what) {
    if (e == cudaSuccess) return true;
    if (err.empty()) err = std::string(what) + ": " + cudaGetErrorString(e);
    return false;
  }
};

CudaSearch::CudaSearch() : impl_(std::make_unique<Impl>()) {}
CudaSearch::~CudaSearch() {
  for (auto& p : impl_->pages) {
    cudaFree(p.occ);
    cudaFree(p.maxRun);
  }
  cudaFree(impl_->bits);
  cudaFree(impl_->best);
}

std::string CudaSearch::init() {
  if (!cudaDevicePresent()) return "no CUDA device";
  if (!impl_->check(cudaMalloc(&impl_->best, sizeof(unsigned long long)), "cudaMalloc")) return impl_->err;
  return {};
}

std::string CudaSearch::error() const { return impl_->err; }

bool CudaSearch::addPage(const PageGrid& page) {
  DevPage d;
  const std::size_t words = std::size_t(page.stride) * page.hlimit;
  if (!impl_->check(cudaMalloc(&d.occ, words * 8), "cudaMalloc page") ||
      !impl_->check(cudaMalloc(&d.maxRun, std::size_t(page.hlimit) * 4), "cudaMalloc page")) {
    cudaFree(d.occ);
    return false;
  }
  impl_->pages.push_back(d);
  return updateRows(int(impl_->pages.size()) - 1, page, 0, page.hlimit);
}

bool CudaSearch::updateRows(int index, const PageGrid& page, int y0, int n) {
  const DevPage& d = impl_->pages[std::size_t(index)];
  const std::size_t off = std::size_t(y0) * page.stride, cnt = std::size_t(n) * page.stride;
  return impl_->check(cudaMemcpy(d.occ + off, page.occ.data() + off, cnt * 8, cudaMemcpyHostToDevice), "upload") &&
         impl_->check(cudaMemcpy(d.maxRun + y0, page.maxRun.data() + y0, std::size_t(n) * 4, cudaMemcpyHostToDevice),
                      "upload");
}

std::uint64_t CudaSearch::findBest(int index, const PageGrid& page, const Mask* masks, int count) {
  if (count > kMaxTemplates) count = kMaxTemplates;
  MaskSet ms{};
  ms.n = count;
  std::vector<unsigned long long> host;
  int hmin = page.hlimit, maxW = 0;
  for (int t = 0; t < count; ++t) {
    const Mask& m = masks[t];
    ms.m[t] = DevMask{m.w, m.h, m.words, m.keyRow, m.keyOff, m.keyLen, (long long)host.size()};
    host.insert(host.end(), m.bits.begin(), m.bits.end());
    hmin = std::min(hmin, m.h);
    maxW = std::max(maxW, m.w);
  }
  (void)maxW;
  if (host.size() > impl_->bitsCap) {
    cudaFree(impl_->bits);
    impl_->bitsCap = std::max(host.size(), impl_->bitsCap * 2);
    if (!impl_->check(cudaMalloc(&impl_->bits, impl_->bitsCap * 8), "cudaMalloc templates")) return kNoKey;
  }
  if (!impl_->check(cudaMemcpy(impl_->bits, host.data(), host.size() * 8, cudaMemcpyHostToDevice), "upload"))
    return kNoKey;
  // First row any template could use (a pruning only: rows before it fail the maxRun test).
  int yStart = page.hlimit;
  for (int y = 0; y < page.hlimit && yStart == page.hlimit; ++y)
    for (int t = 0; t < count; ++t) {
      const Mask& m = masks[t];
      if (y + m.h <= page.hlimit && page.maxRun[std::size_t(y + m.keyRow)] >= m.keyLen) {
        yStart = y;
        break;
      }
    }
  unsigned long long best = kNoKey;
  if (!impl_->check(cudaMemcpy(impl_->best, &best, 8, cudaMemcpyHostToDevice), "upload")) return kNoKey;
  const DevPage& d = impl_->pages[std::size_t(index)];
  static const int band = [] {
    const char* e = std::getenv("CITYLOD_PACK_CUDA_BAND");
    return e && std::atoi(e) > 0 ? std::min(std::atoi(e), 65535) : kBandRows;
  }();
  for (int y0 = yStart; y0 + hmin <= page.hlimit; y0 += band) {
    if (best != kNoKey && keyBottom(best) < y0 + hmin) break;
    const int rows = std::min(band, page.hlimit - hmin - y0 + 1);
    const dim3 grid(unsigned((page.wlimit + kThreads - 1) / kThreads), unsigned(rows), unsigned(count));
    evalBand<<<grid, kThreads>>>(d.occ, d.maxRun, page.stride, page.wlimit, page.hlimit, impl_->bits, ms, y0,
                                 impl_->best);
    if (!impl_->check(cudaGetLastError(), "evalBand") ||
        !impl_->check(cudaMemcpy(&best, impl_->best, 8, cudaMemcpyDeviceToHost), "download"))
      return kNoKey;
  }
  return best;
}

bool cudaDevicePresent() {
  static const bool present = [] {
    int n = 0;
    return cudaGetDeviceCount(&n) == cudaSuccess && n > 0;
  }();
  return present;
}

}  // namespace citylod::pack::detail
