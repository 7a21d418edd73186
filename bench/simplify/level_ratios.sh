#!/usr/bin/env bash
# Level ratios and cracks of re-tiled productions (issue 21): every input built with five configs
# at target 0.25 (stitch on; merge off but in the last two) and checked with `citylod cracks`:
# default error bound; relaxed bound (max_error_fraction 0.05, keep_pieces_below 0); relaxed +
# simplify_borders; relaxed with the merge pass on at max_ratio 0.6 (a level barely simpler than
# the one below merges away); relaxed + simplify_borders + merge at 0.6 (whole levels merged).
#
#   [CONFIGS='relaxed ...'] bench/simplify/level_ratios.sh [OUT_DIR (/tmp/citylod-level-ratios)] [NAME=INPUT ...]
#
# Without NAME=INPUT pairs: production5 and Mars as they are, and the re-tilings the measurement
# tests of tests/recut write (made here when missing, into OUT_DIR/inputs):
#   RECUT_MEASURE_DIR=D build/bin/test_recut --gtest_also_run_disabled_tests \
#       --gtest_filter='Recut.DISABLED_MeasureTiles3dRetiled'      (p5-rotated-in, p5-rotated-obj-in,
#                                                                   p5-offset-in, mars-{rotated,offset}-in)
#   RECUT_MEASURE_DIR=D build/bin/test_recut --gtest_also_run_disabled_tests \
#       --gtest_filter='Recut.DISABLED_MeasureProduction5Retiled'  (OBJ of 70 m on an offset grid: offset-in)
# Prints one line per build: triangles per depth of the output tileset (`citylod inspect`, root
# first), each depth over the one below, the run report's simplify_borders counts, vertices without
# twin per rebuilt depth, folded area per rebuilt depth, cracks and geometric error ok/FAILED.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
BIN=${CITYLOD:-$ROOT/build/bin/citylod}
DATA=$(cd "${CITYLOD_DATA_DIR:-$ROOT/../shared/data}" && pwd)
OUT=$(mkdir -p "${1:-/tmp/citylod-level-ratios}" && cd "${1:-/tmp/citylod-level-ratios}" && pwd)
shift || true
declare -a INPUTS=("$@")
if [[ ${#INPUTS[@]} -eq 0 ]]; then
  B3=$OUT/inputs/b3dm OBJ=$OUT/inputs/obj
  if [[ ! -d $B3/mars-rotated-in ]]; then
    RECUT_MEASURE_DIR=$B3 RECUT_MEASURE_LOD='lod: {target_ratio: 0.25}' "$ROOT/build/bin/test_recut" \
      --gtest_also_run_disabled_tests --gtest_filter='Recut.DISABLED_MeasureTiles3dRetiled' >"$OUT/inputs-b3dm.log" 2>&1
  fi
  if [[ ! -d $OBJ/offset-in ]]; then
    RECUT_MEASURE_DIR=$OBJ RECUT_MEASURE_LOD='lod: {target_ratio: 0.25}' "$ROOT/build/bin/test_recut" \
      --gtest_also_run_disabled_tests --gtest_filter='Recut.DISABLED_MeasureProduction5Retiled' >"$OUT/inputs-obj.log" 2>&1
  fi
  INPUTS=("p5=$DATA/cc-osgb-production5" "p5-rotated-b3dm=$B3/p5-rotated-in" "p5-rotated-obj=$B3/p5-rotated-obj-in"
          "p5-offset-b3dm=$B3/p5-offset-in" "p5-offset-obj=$OBJ/offset-in" "mars=$DATA/mars-jpl-landform-3dtiles"
          "mars-rotated=$B3/mars-rotated-in" "mars-offset=$B3/mars-offset-in")
fi
RELAXED=", max_error_fraction: 0.05, keep_pieces_below: 0"
echo "machine: $(nproc) cores, $(date -u '+%F %T UTC'), $("$BIN" --version 2>&1 | head -1), commit $(git -C "$ROOT" rev-parse --short HEAD)"
for pair in "${INPUTS[@]}"; do
  name=${pair%%=*} input=${pair#*=}
  for cfg in ${CONFIGS:-default relaxed relaxed+simplify_borders relaxed+merge0.6 relaxed+simplify_borders+merge0.6}; do
    merge="enabled: false"
    case $cfg in
      default) extra="" ;;
      relaxed) extra=$RELAXED ;;
      relaxed+simplify_borders) extra="$RELAXED, simplify_borders: true" ;;
      relaxed+merge0.6) extra=$RELAXED merge="enabled: true, max_ratio: 0.6" ;;
      relaxed+simplify_borders+merge0.6) extra="$RELAXED, simplify_borders: true" merge="enabled: true, max_ratio: 0.6" ;;
      *) echo "unknown config $cfg" >&2; exit 2 ;;
    esac
    dir=$OUT/$name-$cfg
    rm -rf "$dir"
    mkdir -p "$dir"
    cat >"$dir.yaml" <<EOC
input: $input
output: $dir
pipeline: [ingest, lod, export]
stitch: {enabled: true}
lod: {texture: rebuild, target_ratio: 0.25$extra}
merge: {$merge}
EOC
    rc=0
    "$BIN" build --config "$dir.yaml" >"$dir.log" 2>&1 || rc=$?
    "$BIN" inspect "$dir/tileset.json" >"$dir.inspect" 2>&1 || true
    levels=$(python3 -c "
import json, re, sys
r = json.load(open(sys.argv[1]))
t = [int(m.group(1)) for m in (re.match(r'^\d+\s+\d+\s+(\d+)\s', l) for l in open(sys.argv[2])) if m]
print(t, [round(t[i] / t[i + 1], 3) for i in range(len(t) - 1)], r.get('simplify_borders') or '')" "$dir/report.json" "$dir.inspect")
    cracks=$("$BIN" cracks "$dir/tileset.json" 2>&1 || true)
    twins=$(grep 'rebuilt pairs' <<<"$cracks" | sed -E 's/.*checked, ([0-9]+) without twin.*/\1/' | tr '\n' ' ')
    folds=$(grep -E '^  depth [0-9]+: [0-9]+ tiles, declared' <<<"$cracks" | sed -E 's/.*folded ([0-9.e+-]+)%.*/\1/' | tr '\n' ' ')
    echo "$name $cfg rc=$rc $levels | without twin per depth: $twins| folded % per depth: $folds| $(grep -E '^cracks:' <<<"$cracks")"
  done
done
