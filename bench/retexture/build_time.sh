#!/usr/bin/env bash
# The retexture / lod stage's speed, a "before" binary against an "after" one, in the same run on
# the same machine (issue 19, build time), and whether their outputs are byte-identical.
#
#   bench/retexture/build_time.sh BEFORE_CITYLOD AFTER_CITYLOD [REPEAT (3)] [OUT_DIR (/tmp/retex-build-time)]
#
# 1. `citylod build DATA OUT --force` (the default config of production5) with each binary,
#    alternated REPEAT times, fresh output folders: wall, process CPU (user + system, all threads)
#    and the lod / ingest stages' CPU from report.json; the medians and after/before ratios.
# 2. Every output file of the last two builds compared with cmp (tileset.json, tiles/**.glb;
#    report.json and config.resolved.yaml hold timings and paths, so they are not compared).
# 3. With BENCH_LOD_BEFORE / BENCH_LOD_AFTER set (two builds of build/bin/bench_lod, the lod
#    stage alone, no engine): the same alternation at --threads 1 (CPU time without TBB's
#    spinning), and their --dump outputs compared with cmp.
# On a shared box CPU time is the steadier figure; RESULTS.md has the recorded runs.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
BEFORE=${1:?before citylod binary}
AFTER=${2:?after citylod binary}
REPEAT=${3:-3}
OUT=$(mkdir -p "${4:-/tmp/retex-build-time}" && cd "${4:-/tmp/retex-build-time}" && pwd)
DATA=$(cd "${CITYLOD_DATA_DIR:-$ROOT/../shared/data}/cc-osgb-production5" && pwd)
THREADS=${THREADS:-2}

median() { tr ' ' '\n' | grep . | sort -g | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR+1)/2] : (a[NR/2] + a[NR/2+1]) / 2}'; }
stagecpu() { python3 -c "import json,sys; r=json.load(open(sys.argv[1])); print(sum(s['cpu_seconds'] for s in r['stages'] if s['name']==sys.argv[2]))" "$1" "$2"; }
cputicks() { awk '{print $14 + $15 + $16 + $17}' /proc/$$/stat; }  # this shell's + its waited-for children's CPU ticks

echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'), load $(cut -d' ' -f1-3 /proc/loadavg), $(date -u '+%F %T UTC')"
declare -A wall cpu lod ingest
for ((i = 1; i <= REPEAT; i++)); do
  for name in before after; do
    bin=$BEFORE
    [[ $name == after ]] && bin=$AFTER
    rm -rf "${OUT:?}/$name"
    t0=$(date +%s.%N)
    c0=$(cputicks)
    "$bin" build "$DATA" "$OUT/$name" --force --threads "$THREADS" >"$OUT/$name.log" 2>&1
    t=$(echo "$(date +%s.%N) - $t0" | bc)
    c=$(echo "scale=2; ($(cputicks) - $c0) / $(getconf CLK_TCK)" | bc)
    l=$(stagecpu "$OUT/$name/report.json" lod)
    g=$(stagecpu "$OUT/$name/report.json" ingest)
    wall[$name]="${wall[$name]:-} $t"
    cpu[$name]="${cpu[$name]:-} $c"
    lod[$name]="${lod[$name]:-} $l"
    ingest[$name]="${ingest[$name]:-} $g"
    printf 'build %d %-6s: %6.2f s wall, %6.2f s cpu, lod stage %6.2f s cpu, ingest stage %5.2f s cpu (load %s)\n' \
      "$i" "$name" "$t" "$c" "$l" "$g" "$(cut -d' ' -f1 /proc/loadavg)"
  done
done
for k in wall cpu lod ingest; do
  declare -n arr=$k
  b=$(echo "${arr[before]}" | median)
  a=$(echo "${arr[after]}" | median)
  printf 'median %-6s: before %6.2f s, after %6.2f s, after/before %.3f\n' "$k" "$b" "$a" "$(echo "scale=4; $a / $b" | bc)"
done
ndiff=0
nfiles=0
while IFS= read -r f; do
  nfiles=$((nfiles + 1))
  cmp -s "$OUT/before/$f" "$OUT/after/$f" || { echo "DIFFERS: $f"; ndiff=$((ndiff + 1)); }
done < <(cd "$OUT/before" && find tileset.json tiles -type f | sort)
[[ $(cd "$OUT/after" && find tileset.json tiles -type f | wc -l) == "$nfiles" ]] || { echo "DIFFERS: file count"; ndiff=$((ndiff + 1)); }
echo "outputs: $nfiles files (tileset.json + tiles), $ndiff differ"

if [[ -n "${BENCH_LOD_BEFORE:-}" && -n "${BENCH_LOD_AFTER:-}" ]]; then
  declare -A lcpu
  for ((i = 1; i <= REPEAT; i++)); do
    for name in before after; do
      bin=$BENCH_LOD_BEFORE
      [[ $name == after ]] && bin=$BENCH_LOD_AFTER
      dump=()
      ((i == 1)) && { rm -rf "${OUT:?}/dump-$name"; dump=(--dump "$OUT/dump-$name"); }
      "$bin" --production "$DATA" --threads 1 "${dump[@]}" >"$OUT/bench_lod-$name.log" 2>&1
      line=$(grep '^mean of' "$OUT/bench_lod-$name.log")
      c=$(echo "$line" | sed -E 's/.*lod cpu ([0-9.]+) s.*/\1/')
      lcpu[$name]="${lcpu[$name]:-} $c"
      echo "bench_lod $i $name (1 thread): $line"
      grep -E '^\| 1 \| L[0-9]' "$OUT/bench_lod-$name.log" | sed 's/^/    /'
    done
  done
  b=$(echo "${lcpu[before]}" | median)
  a=$(echo "${lcpu[after]}" | median)
  printf 'bench_lod median lod cpu (1 thread): before %.2f s, after %.2f s, after/before %.3f\n' "$b" "$a" "$(echo "scale=4; $a / $b" | bc)"
  if diff -rq "$OUT/dump-before" "$OUT/dump-after" >/dev/null; then
    echo "bench_lod dumps: $(find "$OUT/dump-before" -type f | wc -l) files, identical"
  else
    echo "bench_lod dumps DIFFER:"
    diff -rq "$OUT/dump-before" "$OUT/dump-after" || true
  fi
fi
