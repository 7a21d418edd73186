#!/bin/bash
# One device call for the pack benchmark (GPU machine with CUDA, CMake and ninja only):
#   run from the repository root; writes logs to $OUT (or /tmp/pack-out).
#   bash bench/pack/run_device.sh [quick]   (quick: no per-atlas tables)
set -o pipefail
OUT=${OUT:-/tmp/pack-out}
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,driver_version,clocks.max.sm --format=csv,noheader; lscpu | grep "Model name"; nproc; date -u
cmake -S stages/pack -B /tmp/b -G Ninja -DCMAKE_BUILD_TYPE=Release -DCMAKE_CUDA_ARCHITECTURES=90 >"$OUT/cmake.log" 2>&1 &&
  ninja -C /tmp/b >"$OUT/build.log" 2>&1 || { tail -30 "$OUT/build.log"; exit 1; }
B=/tmp/b/bench-pack
date -u
timeout 150 $B/pack_selfcheck 2>&1 | tee "$OUT/selfcheck.txt"
if [ "$1" = quick ]; then
  timeout 100 $B/bench_pack 2>&1 | tee "$OUT/bench.txt"
else
  timeout 200 $B/bench_pack --per-atlas 2>&1 | tee "$OUT/bench.txt"
fi
for f in tile012_parent_r025 tile013_parent_r025; do
  timeout 60 $B/bench_pack bench/pack/data/$f.charts 2>&1 | tee "$OUT/$f.txt"
done
# Tuning flags (CITYLOD_PACK_CUDA_FLAGS, see pack_cuda.cu; none changes the placements), GPU path
# alone on the largest set (seconds, charts in to placements out), and the counters.
for fl in ${FLAGS:-0 512 0}; do
  echo "flags $fl: $(CITYLOD_PACK_CUDA_FLAGS=$fl timeout 60 $B/bench_pack --gpu-only | grep '^gpu  ' | awk '{print $(NF-5)}')" | tee -a "$OUT/flags.txt"
done
CITYLOD_PACK_CUDA_STATS=1 timeout 60 $B/bench_pack --gpu-only 2>&1 | grep 'pack cuda' | tail -2 | tee -a "$OUT/stats.txt"
# The pre-filter variant (flag 512) changes the search's item order only: its placements too.
CITYLOD_PACK_CUDA_FLAGS=512 timeout 150 $B/pack_selfcheck 2>&1 | tee -a "$OUT/selfcheck.txt"
date -u
