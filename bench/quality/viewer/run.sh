#!/usr/bin/env bash
# Viewer fidelity benchmark on production5 (issue 19): what a browser draws, measured.
#
#   bench/quality/viewer/run.sh [OUT_DIR [CONFIG...]]
#       OUT_DIR default out/viewer-bench; CONFIG... the candidates' run configs (default: the
#       default config, i.e. `citylod build INPUT OUT` with no config, and
#       configs/production5-quality.yaml); the word `default` stands for the default config
#   SKIP_BUILD=1 ...        only render and score the outputs already in OUT_DIR
#   ETS=16,8,32             error targets of every candidate (default 16,8,32)
#   QUICK=1                 a nadir and one oblique per distance (6 views instead of 27)
#   RESULTS=FILE PLOT=FILE  where the table and the plot go (default bench/quality/RESULTS-viewer.md,
#                           docs/images/viewer-rd-production5.png)
#   CITYLOD_BIN=FILE        the citylod binary (default build/bin/citylod)
#   WIDTH=1280 HEIGHT=720 SUPERSAMPLE=4
#
# Builds (a) `citylod convert` of production5 (ContextCapture's pyramid as is) into OUT_DIR/cc and
# one flat tileset per level (OUT_DIR/cc/tileset_L14.json ... L19), (b) each candidate with
# `citylod build` (a CONFIG is copied to OUT_DIR/<name>.yaml with input and output replaced), then
# renders the reference (L19 flat, 4x4 supersampled, anisotropy 16, double-sided), CC's levels and
# every candidate at every error target from the same 27 views in headless chromium (one cold
# start per view) and scores them: viewer_bench.mjs, README "Viewer fidelity".
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../../.." && pwd)
BIN=${CITYLOD_BIN:-$ROOT/build/bin/citylod}
DATA=$(cd "${CITYLOD_DATA_DIR:-$ROOT/../shared/data}/cc-osgb-production5" && pwd)
OUT=$(mkdir -p "${1:-$ROOT/out/viewer-bench}" && cd "${1:-$ROOT/out/viewer-bench}" && pwd)
shift || true
CONFIGS=("$@")
USER_CFGS="$*"
[ ${#CONFIGS[@]} -gt 0 ] || CONFIGS=(default "$ROOT/configs/production5-quality.yaml")
ETS=${ETS:-16,8,32}
N="nice -n 10"
T0=$(date +%s)

name_of() { if [ "$1" = default ]; then echo default; else basename "$1" .yaml; fi; }

if [ -z "${SKIP_BUILD:-}" ]; then
  echo "== convert (ContextCapture's levels)"
  rm -rf "$OUT/cc"
  /usr/bin/time -f "%e s" $N "$BIN" convert "$DATA" "$OUT/cc" >/dev/null
  node "$HERE/viewer_bench.mjs" flatten "$OUT/cc"
  for cfg in "${CONFIGS[@]}"; do
    name=$(name_of "$cfg")
    rm -rf "${OUT:?}/$name"
    if [ "$cfg" = default ]; then
      echo "== build $name: citylod build INPUT OUT (no config)"
      /usr/bin/time -f "%e s" $N "$BIN" build "$DATA" "$OUT/$name" >/dev/null 2>"$OUT/$name.log" || { tail "$OUT/$name.log"; exit 1; }
    else
      cfg=$(realpath "$cfg")
      echo "== build $name: citylod build -c $OUT/$name.yaml (from ${cfg#$ROOT/}, input/output replaced)"
      {
        echo "# derived by bench/quality/viewer/run.sh from ${cfg#$ROOT/}: input and output replaced"
        grep -v -e '^input:' -e '^output:' "$cfg"
        echo "input: $DATA"
        echo "output: $OUT/$name"
      } >"$OUT/$name.yaml"
      /usr/bin/time -f "%e s" $N "$BIN" build -c "$OUT/$name.yaml" >/dev/null 2>"$OUT/$name.log" || { tail "$OUT/$name.log"; exit 1; }
    fi
    tail -1 "$OUT/$name.log"
  done
fi

ARGS=(--out "$OUT" --ref "$OUT/cc/tileset_L19.json"
  --width "${WIDTH:-1280}" --height "${HEIGHT:-720}" --supersample "${SUPERSAMPLE:-4}"
  --results "${RESULTS:-$ROOT/bench/quality/RESULTS-viewer.md}" --plot "${PLOT:-$ROOT/docs/images/viewer-rd-production5.png}"
  --title "production5")
[ -z "${QUICK:-}" ] || ARGS+=(--quick 1)
for l in 14 15 16 17 18 19; do ARGS+=(--anchor "L$l=$OUT/cc/tileset_L$l.json"); done
DESC=""
for cfg in "${CONFIGS[@]}"; do
  name=$(name_of "$cfg")
  ARGS+=(--cand "$name=$OUT/$name/tileset.json@$ETS")
  if [ "$cfg" = default ]; then DESC+="; \`$name\` = \`citylod build INPUT OUT\` (no config)"
  else DESC+="; \`$name\` = \`citylod build -c OUT/$name.yaml\` (${cfg#$ROOT/} with input/output replaced)"; fi
done
REL=${OUT#$ROOT/}
CMDLINE="\`${SKIP_BUILD:+SKIP_BUILD=1 }${QUICK:+QUICK=1 }ETS=$ETS bench/quality/viewer/run.sh $REL${USER_CFGS:+ $USER_CFGS}\`"
echo "== render and score"
$N node "$HERE/viewer_bench.mjs" bench "${ARGS[@]}" \
  --commands "$CMDLINE$DESC; binary $(basename "$BIN") of commit $(git -C "$ROOT" log -1 --format=%h)$( [ -z "$(git -C "$ROOT" status --short -- engine stages storage tools)" ] || echo ' with uncommitted changes of others in the tree'); $(( $(date +%s) - T0 )) s for the builds before the renders" \
  2>&1 | tee "$OUT/bench.log"
echo "== done in $(( $(date +%s) - T0 )) s"
