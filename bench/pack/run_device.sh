#!/bin/bash
# One device call for the pack benchmark (GPU machine with CUDA, CMake and ninja only):
#   run from the repository root; writes logs to $OUT (or /tmp/pack-out).
#   bash bench/pack/run_device.sh
set -o pipefail
OUT=${OUT:-/tmp/pack-out}
mkdir -p "$OUT"
nvidia-smi -L; lscpu | grep "Model name"; date -u
cmake -S stages/pack -B /tmp/b -G Ninja -DCMAKE_BUILD_TYPE=Release -DCMAKE_CUDA_ARCHITECTURES=90 >"$OUT/cmake.log" 2>&1 &&
  ninja -C /tmp/b >"$OUT/build.log" 2>&1 || { tail -30 "$OUT/build.log"; exit 1; }
B=/tmp/b/bench-pack
timeout 150 $B/pack_selfcheck 2>&1 | tee "$OUT/selfcheck.txt"
timeout 200 $B/bench_pack --per-atlas 2>&1 | tee "$OUT/bench.txt"
for f in tile012_parent_r025 tile013_parent_r025; do
  timeout 60 $B/bench_pack bench/pack/data/$f.charts 2>&1 | tee "$OUT/$f.txt"
done
# Grid size sweep on the largest set (tuning only: placements do not depend on it).
for nb in 16 33 66 132 264; do
  echo "blocks $nb: $(CITYLOD_PACK_CUDA_BLOCKS=$nb timeout 60 $B/bench_pack --gpu-only | grep '^gpu  ')" | tee -a "$OUT/blocks.txt"
done
# Tuning flags (CITYLOD_PACK_CUDA_FLAGS, see pack_cuda.cu; none changes the placements): 0 default,
# 4 commit behind its own barrier, 8 lane-exact tests, 16 no row word masks, 2 no square filter,
# 32 commit on the first warps.
for fl in 0 4 8 16 2 32 0; do
  echo "flags $fl: $(CITYLOD_PACK_CUDA_FLAGS=$fl timeout 60 $B/bench_pack --gpu-only | grep '^gpu  ')" | tee -a "$OUT/flags.txt"
done
CITYLOD_PACK_CUDA_STATS=1 timeout 60 $B/bench_pack --gpu-only 2>&1 | grep 'stats' | tail -1 | tee "$OUT/stats.txt"
date -u
