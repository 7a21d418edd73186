// Host emulation of the CUDA subset that stages/pack/pack_cuda.cu uses, for test_pack_cuda_emu:
// every thread of every block is a std::thread (all resident, as a cooperative launch
// guarantees), __syncthreads is a block barrier, lane shuffles exchange through a warp barrier,
// atomics are GCC atomics, cudaMalloc is malloc. EMU_SMS (multiprocessors, 1 block each) and
// EMU_THREADS (threads per block, a multiple of 32) shape the launch. Correctness only: slow.
#pragma once
#include <algorithm>
#include <atomic>
#include <barrier>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <memory>
#include <thread>
#include <vector>
#define __global__
#define __device__
#define __forceinline__ inline
#define __launch_bounds__(a, b)
struct dim3 { unsigned x, y, z; dim3(unsigned a = 1, unsigned b = 1, unsigned c = 1) : x(a), y(b), z(c) {} };
struct Idx { unsigned x = 0, y = 0, z = 0; };
inline thread_local Idx threadIdx, blockIdx;
inline thread_local dim3 blockDim, gridDim;
struct EmuBlock {
  std::unique_ptr<std::barrier<>> bar;
  struct Warp { std::unique_ptr<std::barrier<>> bar; unsigned long long v[32]; };
  std::vector<Warp> warps;
};
inline thread_local EmuBlock* emuBlock = nullptr;
inline void __syncthreads() { emuBlock->bar->arrive_and_wait(); }
inline void __threadfence() { std::atomic_thread_fence(std::memory_order_seq_cst); }
template <class T> T emuShfl(T v, int src) {
  auto& w = emuBlock->warps[threadIdx.x / 32];
  unsigned long long u = 0;
  std::memcpy(&u, &v, sizeof(T));
  w.v[threadIdx.x % 32] = u;
  w.bar->arrive_and_wait();
  unsigned long long r = w.v[src];
  w.bar->arrive_and_wait();
  T out;
  std::memcpy(&out, &r, sizeof(T));
  return out;
}
template <class T> T __shfl_sync(unsigned, T v, int src) { return emuShfl(v, src); }
template <class T> T __shfl_down_sync(unsigned, T v, int off) {
  int src = int(threadIdx.x % 32) + off;
  if (src > 31) src = int(threadIdx.x % 32);
  return emuShfl(v, src);
}
template <class T> T __shfl_xor_sync(unsigned, T v, int mask) { return emuShfl(v, int(threadIdx.x % 32) ^ mask); }
inline unsigned __ballot_sync(unsigned, int pred) {
  auto& w = emuBlock->warps[threadIdx.x / 32];
  w.v[threadIdx.x % 32] = pred ? 1u : 0u;
  w.bar->arrive_and_wait();
  unsigned r = 0;
  for (int i = 0; i < 32; ++i) r |= unsigned(w.v[i] != 0) << i;
  w.bar->arrive_and_wait();
  return r;
}
inline unsigned __reduce_and_sync(unsigned, unsigned v) {
  auto& w = emuBlock->warps[threadIdx.x / 32];
  w.v[threadIdx.x % 32] = v;
  w.bar->arrive_and_wait();
  unsigned r = ~0u;
  for (int i = 0; i < 32; ++i) r &= unsigned(w.v[i]);
  w.bar->arrive_and_wait();
  return r;
}
inline long long clock64() { return 0; }
inline int __ffs(int v) { return v ? __builtin_ctz(unsigned(v)) + 1 : 0; }
template <class T> T __ldg(const T* p) { return *p; }
template <class T> T __ldcg(const T* p) { return __atomic_load_n(p, __ATOMIC_RELAXED); }
template <class T> void __stcg(T* p, T v) { __atomic_store_n(p, v, __ATOMIC_RELAXED); }
inline int __popcll(unsigned long long v) { return __builtin_popcountll(v); }
inline int __ffsll(long long v) { return v ? __builtin_ctzll((unsigned long long)v) + 1 : 0; }
inline int __clzll(long long v) { return v ? __builtin_clzll((unsigned long long)v) : 64; }
template <class T> T atomicAdd(T* p, T v) { return __atomic_fetch_add(p, v, __ATOMIC_SEQ_CST); }
template <class T> T atomicExch(T* p, T v) { return __atomic_exchange_n(p, v, __ATOMIC_SEQ_CST); }
inline unsigned long long atomicMin(unsigned long long* p, unsigned long long v) {
  unsigned long long o = __atomic_load_n(p, __ATOMIC_SEQ_CST);
  while (v < o && !__atomic_compare_exchange_n(p, &o, v, false, __ATOMIC_SEQ_CST, __ATOMIC_SEQ_CST)) {}
  return o;
}
using std::max;
using std::min;
typedef int cudaError_t;
constexpr int cudaSuccess = 0;
enum cudaMemcpyKind { cudaMemcpyHostToDevice, cudaMemcpyDeviceToHost, cudaMemcpyDeviceToDevice };
enum cudaDeviceAttr { cudaDevAttrMultiProcessorCount, cudaDevAttrCooperativeLaunch };
inline const char* cudaGetErrorString(int) { return "emu error"; }
template <class T> int cudaMalloc(T** p, std::size_t n) { *p = (T*)std::malloc(n); return 0; }
inline int cudaFree(void* p) { std::free(p); return 0; }
inline int cudaMemcpy(void* d, const void* s, std::size_t n, cudaMemcpyKind) { std::memcpy(d, s, n); return 0; }
inline int cudaMemset(void* d, int v, std::size_t n) { std::memset(d, v, n); return 0; }
inline int cudaGetDeviceCount(int* n) { *n = 1; return 0; }
inline int cudaGetDevice(int* d) { *d = 0; return 0; }
inline int emuSms() { const char* e = std::getenv("EMU_SMS"); return e ? std::atoi(e) : 2; }
inline int cudaDeviceGetAttribute(int* v, cudaDeviceAttr a, int) { *v = a == cudaDevAttrMultiProcessorCount ? emuSms() : 1; return 0; }
template <class F> int cudaOccupancyMaxActiveBlocksPerMultiprocessor(int* n, F, int, int) { *n = 1; return 0; }
inline int cudaDeviceSynchronize() { return 0; }
inline void emuLaunch(dim3 grid, dim3, const std::function<void()>& body) {
  const char* e = std::getenv("EMU_THREADS");
  const unsigned bt = e ? unsigned(std::atoi(e)) : 64;
  std::vector<EmuBlock> blocks(grid.x);
  for (auto& b : blocks) {
    b.bar = std::make_unique<std::barrier<>>(bt);
    b.warps.resize(bt / 32);
    for (auto& w : b.warps) w.bar = std::make_unique<std::barrier<>>(32);
  }
  std::vector<std::thread> ts;
  for (unsigned bi = 0; bi < grid.x; ++bi)
    for (unsigned t = 0; t < bt; ++t)
      ts.emplace_back([&, bi, t] {
        emuBlock = &blocks[bi];
        blockIdx.x = bi;
        threadIdx.x = t;
        blockDim = dim3(bt);
        gridDim = grid;
        body();
      });
  for (auto& t : ts) t.join();
}
#define cudaLaunchCooperativeKernel(f, g, b, args, sm, st) \
  (emuLaunch(g, b, [&] { (f == (const void*)placeKernel<true, false>   ? placeKernel<true, false>  \
   : f == (const void*)placeKernel<false, true>  ? placeKernel<false, true>  \
                                                 : placeKernel<false, false>)(*(const DevJob**)args[0], *(int*)args[1], *(int*)args[2], *(Group**)args[3], *(int**)args[4]); }), 0)
#define cudaLaunchKernel cudaLaunchCooperativeKernel
