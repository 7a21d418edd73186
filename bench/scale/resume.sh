#!/usr/bin/env bash
# Kill-and-resume on a large city: build CITY into OUT/resume-NAME, SIGKILL the build KILLS
# times at random moments (between MIN_S and MAX_S seconds after each start), let the last
# run finish, then compare the output file by file with an uninterrupted build REF of the same
# input and config (tileset.json and every tile content, byte for byte; report.json,
# config.resolved.yaml, the trace and the store are not output).
#
#   bench/scale/resume.sh CITY REF_TILESET NAME [TEXTURE] [THREADS]
#   e.g. bench/scale/resume.sh out/scale/city-1x out/scale/mem-1x/tileset 1x downscale 2
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
BIN=${BIN:-$ROOT/build/bin/citylod}
OUT=${OUT:-$ROOT/out/scale}
BUDGET=${BUDGET:-1GiB}
KILLS=${KILLS:-3}
MIN_S=${MIN_S:-15}
MAX_S=${MAX_S:-90}
SEED=${SEED:-$RANDOM}
city=$(cd "$1" && pwd) ref=$(cd "$2" && pwd) name=$3 tex=${4:-downscale} threads=${5:-2}
dir=$OUT/resume-$name
rm -rf "$dir"
mkdir -p "$dir"
cat >"$dir/config.yaml" <<EOF
input: '$city'
output: '$dir/tileset'
budget: {memory: $BUDGET, threads: $threads}
ingest: {format: obj}
lod: {texture: $tex}
EOF
RANDOM=$SEED
log=$dir/resume.txt
echo "kill-and-resume: $city, $KILLS kills between ${MIN_S} and ${MAX_S} s, random seed $SEED, reference $ref" | tee "$log"
for k in $(seq 1 "$KILLS"); do
  delay=$((MIN_S + RANDOM % (MAX_S - MIN_S + 1)))
  nice -n 10 "$BIN" build -c "$dir/config.yaml" >"$dir/build-$k.log" 2>&1 &
  pid=$!
  sleep "$delay"
  if kill -0 "$pid" 2>/dev/null; then
    kill -9 "$pid"
    wait "$pid" 2>/dev/null || true
    echo "$(date -u +%H:%M:%S) run $k: SIGKILL after ${delay} s; $(grep -o 'progress: .*' "$dir/build-$k.log" | tail -1)" | tee -a "$log"
  else
    wait "$pid" || true
    echo "$(date -u +%H:%M:%S) run $k finished before the kill at ${delay} s" | tee -a "$log"
    break
  fi
done
start=$(date +%s)
/usr/bin/time -v -o "$dir/final.time" nice -n 10 "$BIN" build -c "$dir/config.yaml" >"$dir/build-final.log" 2>&1
echo "$(date -u +%H:%M:%S) final run: exit 0 after $(( $(date +%s) - start )) s; $(grep -iE 'redo|skipp|resum' "$dir/build-final.log" | head -3 | tr '\n' ' ')" | tee -a "$log"
python3 - "$dir/tileset" "$ref" >>"$log" <<'PY'
import filecmp, os, sys
a, b = sys.argv[1:]
skip = {"report.json", "config.resolved.yaml", "trace.json"}
def files(root):
    out = set()
    for d, dirs, fs in os.walk(root):
        dirs[:] = [x for x in dirs if x != ".store"]
        for f in fs:
            rel = os.path.relpath(os.path.join(d, f), root)
            if rel not in skip: out.add(rel)
    return out
fa, fb = files(a), files(b)
diff = [f for f in sorted(fa & fb) if not filecmp.cmp(os.path.join(a, f), os.path.join(b, f), shallow=False)]
ok = fa == fb and not diff
print("compare with the uninterrupted build: %d files vs %d; only in resumed %d, only in reference %d, different %d: %s"
      % (len(fa), len(fb), len(fa - fb), len(fb - fa), len(diff), "IDENTICAL" if ok else "DIFFERENT " + str((sorted(fa - fb)[:5], sorted(fb - fa)[:5], diff[:5]))))
sys.exit(0 if ok else 1)
PY
tail -1 "$log"
grep -E "Elapsed|Maximum resident" "$dir/final.time" | tee -a "$log"
