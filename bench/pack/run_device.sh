#!/bin/bash
# One device call for the pack benchmark (GPU machine with CUDA, CMake and ninja only):
#   run from the repository root; writes logs to $OUT (or /tmp/pack-out).
#   bash bench/pack/run_device.sh [quick|tune]   (quick: no per-atlas tables; tune: only the
#   VARIANTS (first), SELFFLAGS and STATSFLAGS runs below)
# Environment (all optional):
#   SELFFLAGS="F ..."    pack_selfcheck (all its sets, CPU vs GPU bit for bit) again with each
#                        CITYLOD_PACK_CUDA_FLAGS value (the default always runs first)
#   VARIANTS="F:B,..."   bench_pack --variants: GPU tuning variants (flags F, grid B, 0 = default) on
#                        the largest set, REPEAT runs each (default 3), each compared bit for bit
#                        with one CPU x2 run in the same process
#   STATSFLAGS="F ..."   counters runs (CITYLOD_PACK_CUDA_STATS=1) with these flags (default: 0)
#   VARSET=FILE          the set of the VARIANTS and STATSFLAGS runs (default: bench_pack's default,
#                        data/tile012_L19)
#   SETS="F ..."         bench_pack --sets (per set: net, bound, CPU x1 / x2 / GPU best of 3, EQUAL)
#                        on these chart sets, one atlas each (default: the default build's grown-chart
#                        sets in data/, p5grow_*; all six of production5: pack_dump_charts --built)
set -o pipefail
OUT=${OUT:-/tmp/pack-out}
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,driver_version,clocks.max.sm --format=csv,noheader; lscpu | grep "Model name"; nproc; date -u
cmake -S stages/pack -B /tmp/b -G Ninja -DCMAKE_BUILD_TYPE=Release -DCMAKE_CUDA_ARCHITECTURES=90 -DCMAKE_CUDA_FLAGS=--split-compile=0 >"$OUT/cmake.log" 2>&1 &&
  ninja -C /tmp/b >"$OUT/build.log" 2>&1 || { tail -30 "$OUT/build.log"; exit 1; }
B=/tmp/b/bench-pack
date -u
# tune: the variants first (what a call cut short by the device budget should have done).
if [ "$1" = tune ] && [ -n "$VARIANTS" ]; then
  timeout 200 $B/bench_pack $VARSET --variants "$VARIANTS" --repeat "${REPEAT:-3}" 2>&1 | tee "$OUT/variants.txt"
fi
[ "$1" = tune ] || timeout 150 $B/pack_selfcheck 2>&1 | tee "$OUT/selfcheck.txt"
for fl in $SELFFLAGS; do
  echo "pack_selfcheck with CITYLOD_PACK_CUDA_FLAGS=$fl" | tee -a "$OUT/selfcheck.txt"
  CITYLOD_PACK_CUDA_FLAGS=$fl timeout 150 $B/pack_selfcheck 2>&1 | tee -a "$OUT/selfcheck.txt"
done
if [ "$1" = tune ]; then
  :
elif [ "$1" = quick ]; then
  timeout 100 $B/bench_pack 2>&1 | tee "$OUT/bench.txt"
else
  timeout 200 $B/bench_pack --per-atlas 2>&1 | tee "$OUT/bench.txt"
fi
[ "$1" = tune ] || for f in tile012_parent_r025 tile013_parent_r025 p5grow_L1_largest p5grow_L0_root; do
  timeout 60 $B/bench_pack bench/pack/data/$f.charts 2>&1 | grep -v "^gpu warm" | tee "$OUT/$f.txt"
done
# The default build's chart sets (lod.charts: grow), one atlas each: utilization, bound, times.
[ "$1" = tune ] || timeout 150 $B/bench_pack --sets ${SETS:-bench/pack/data/p5grow_L1_largest.charts bench/pack/data/p5grow_L0_root.charts} 2>&1 | tee "$OUT/sets.txt"
# Tuning variants (CITYLOD_PACK_CUDA_FLAGS bits, see pack_cuda.cu, and the grid; none changes the
# placements, each is checked against the CPU): GPU path alone on the largest set, charts in to
# placements out.
if [ -n "$VARIANTS" ] && [ "$1" != tune ]; then
  timeout 200 $B/bench_pack $VARSET --variants "$VARIANTS" --repeat "${REPEAT:-3}" 2>&1 | tee "$OUT/variants.txt"
fi
for fl in ${STATSFLAGS:-0}; do
  echo "stats flags $fl: $(CITYLOD_PACK_CUDA_FLAGS=$fl CITYLOD_PACK_CUDA_STATS=1 timeout 60 $B/bench_pack $VARSET --gpu-only 2>&1 | grep "pack cuda" | tail -3)" | tee -a "$OUT/stats.txt"
done
date -u
