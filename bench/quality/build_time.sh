#!/usr/bin/env bash
# Wall time of the default production5 build against the previous default's (issue 19: "production5
# default build wall time within 1.25x of today's in the same run"). Alternates the two builds
# REPEAT times (fresh output folders each time) and prints each wall time and CPU time (user +
# system, all threads) and the ratios of the medians; on a shared box the CPU time is the steadier
# figure. The previous default = the options this session changed, set back:
#   lod.target_ratio 0.25, lod.jpeg_quality 90, lod.keep_pieces_below 0, ingest.fill_padding false,
#   merge.max_ratio 0.66.
# With CITYLOD_BASELINE_BIN set, the baseline is instead that binary with its own default config
# (input and output only): e.g. the binary of the commit where the issue was filed (07d8b6b),
# the acceptance as written ("within 1.25x of today's").
#   bench/quality/build_time.sh [REPEAT (3)] [OUT_DIR (out/build-time)]
#   git worktree add /tmp/wt-07d8b6b 07d8b6b && cmake -S /tmp/wt-07d8b6b -B /tmp/wt-07d8b6b/build -G Ninja \
#     -DCMAKE_BUILD_TYPE=Release -DCITYLOD_BUILD_TESTS=OFF && cmake --build /tmp/wt-07d8b6b/build --target citylod
#   CITYLOD_BASELINE_BIN=/tmp/wt-07d8b6b/build/bin/citylod bench/quality/build_time.sh 3
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
BIN=${CITYLOD_BIN:-$ROOT/build/bin/citylod}
DATA=$(cd "${CITYLOD_DATA_DIR:-$ROOT/../shared/data}/cc-osgb-production5" && pwd)
REPEAT=${1:-3}
OUT=$(mkdir -p "${2:-$ROOT/out/build-time}" && cd "${2:-$ROOT/out/build-time}" && pwd)
BASE_BIN=${CITYLOD_BASELINE_BIN:-$BIN}
if [[ -n ${CITYLOD_BASELINE_BIN:-} ]]; then
  printf 'input: %s\noutput: %s\n' "$DATA" "$OUT/previous" >"$OUT/previous.yaml"
  echo "baseline: $BASE_BIN with its default config"
else
  cat >"$OUT/previous.yaml" <<YAML
input: $DATA
output: $OUT/previous
ingest: {fill_padding: false}
lod: {target_ratio: 0.25, jpeg_quality: 90, keep_pieces_below: 0}
merge: {max_ratio: 0.66}
YAML
fi
printf 'input: %s\noutput: %s\n' "$DATA" "$OUT/default" >"$OUT/default.yaml"
declare -A times cpus
for ((i = 1; i <= REPEAT; i++)); do
  for name in previous default; do
    rm -rf "${OUT:?}/$name"
    t0=$(date +%s.%N)
    c0=$(awk '{print $14 + $15 + $16 + $17}' /proc/$$/stat)  # this shell's and its waited-for children's CPU ticks
    bin=$BIN
    [[ $name == previous ]] && bin=$BASE_BIN
    "$bin" build -c "$OUT/$name.yaml" >"$OUT/$name.log" 2>&1
    t=$(echo "$(date +%s.%N) - $t0" | bc)
    c1=$(awk '{print $14 + $15 + $16 + $17}' /proc/$$/stat)
    c=$(echo "scale=2; ($c1 - $c0) / $(getconf CLK_TCK)" | bc)
    times[$name]="${times[$name]:-} $t"
    cpus[$name]="${cpus[$name]:-} $c"
    echo "run $i $name: $t s wall, $c s cpu"
  done
done
median() { tr ' ' '\n' | grep . | sort -g | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR+1)/2] : (a[NR/2] + a[NR/2+1]) / 2}'; }
p=$(echo "${times[previous]}" | median)
d=$(echo "${times[default]}" | median)
pc=$(echo "${cpus[previous]}" | median)
dc=$(echo "${cpus[default]}" | median)
echo "median: previous default $p s, default $d s, ratio $(echo "scale=3; $d / $p" | bc)"
echo "median cpu: previous default $pc s, default $dc s, ratio $(echo "scale=3; $dc / $pc" | bc)"
