#!/usr/bin/env bash
# City-scale benchmark: bounded memory (1x, 4x, 16x synthetic cities under one budget) and
# throughput (1 and 2 threads, synthetic city and the real production5).
#
#   bench/scale/run.sh PHASE...
#     gen1 gen4 gen16       generate the 1x / 4x / 16x synthetic cities (tile by tile)
#     mem1 mem4 mem16       build each under BUDGET with MEM_TEXTURE, MEM_THREADS threads
#     mem16-resume          run the (killed) 16x build again: it resumes; one more row
#     tput-synth            1x city: rebuild at 1 and 2 threads, downscale at 1 thread
#     tput-prod             ../shared/data/cc-osgb-production5, rebuild at 1 and 2 threads
#     gensmall tput-small   a 6 x 6 city, rebuild at 1 and 2 threads (minutes, not hours)
#     record:RUN:INPUT:THREADS:TEXTURE   a row for a build already in $OUT/RUN
#     clean1 clean4 clean16 remove a city's input and build (after its rows are recorded)
#
# Every build runs under /usr/bin/time -v and `nice -n 10` (RssAnon / RssFile sampled each
# second by rss_sampler.sh), killed after MAXSEC seconds
# (a killed build is recorded with status "killed" and resumes if run again). One row per
# build is appended to $OUT/results.tsv; `citylod profile` prints each report's table into
# $OUT/<run>/profile.txt. Generated data stays under $OUT (default out/scale, git-ignored).
#
# Sizes: a tile is GROUND_CELLS^2*2 ground triangles plus BUILDINGS buildings (about 97k
# triangles with the defaults) and one TEXTURE^2 atlas. 1x = SIDE^2 tiles, 4x = (2 SIDE)^2,
# 16x = (4 SIDE)^2; with SIDE=12 the 16x city has 2304 tiles = 9.7 Gtexels, 29 GB of RGB
# textures alone once decoded (more than the 24 GiB of the reference machine).
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
BIN=${BIN:-$ROOT/build/bin/citylod}
PROFILE_BIN=${PROFILE_BIN:-$BIN}
# The generator: bench_scale_synth (same files as `citylod synth`, all cores), else the CLI.
SYNTH_BIN=${SYNTH_BIN:-$ROOT/build/bin/bench_scale_synth}
GEN_THREADS=${GEN_THREADS:-0}
OUT=${OUT:-$ROOT/out/scale}
BUDGET=${BUDGET:-1GiB}
SIDE=${SIDE:-12}
SEED=${SEED:-11}
GROUND_CELLS=${GROUND_CELLS:-220}
TEXTURE=${TEXTURE:-2048}
BUILDINGS=${BUILDINGS:-64}
DRIFT=${DRIFT:-0.15}
MEM_TEXTURE=${MEM_TEXTURE:-downscale}
MEM_THREADS=${MEM_THREADS:-2}
MAXSEC=${MAXSEC:-1200}
PROD=${PROD:-$ROOT/../shared/data/cc-osgb-production5}
RES=$OUT/results.tsv
mkdir -p "$OUT"
[ -f "$RES" ] || printf 'date\trun\tinput\ttiles\tthreads\ttexture\tbudget\tstatus\twall_s\tuser_s\tsys_s\tmax_rss_kb\tinput_triangles\tinput_texels\tdecoded_input_bytes\tinput_disk_bytes\tstore_bytes\toutput_bytes\ttri_per_s\tstages\tload_1_5_15\tmax_anon_kb\tmax_file_kb\n' >"$RES"

free_bytes() { df -B1 --output=avail "$OUT" | tail -1 | tr -d ' '; }
need() {  # need BYTES WHAT
  local f; f=$(free_bytes)
  if [ "$f" -lt "$1" ]; then echo "not enough disk for $2: need $1 bytes, $f free under $OUT" >&2; exit 1; fi
}

gen() {  # gen MULT
  local m=$1 s
  case $m in small) s=6 ;; 1) s=$SIDE ;; 4) s=$((2 * SIDE)) ;; 16) s=$((4 * SIDE)) ;; esac
  local dir=$OUT/city-${m}x tiles=$((s * s))
  # About 7.5 MB of OBJ+JPEG per tile, about 7 MB more for the store and the output.
  need $((tiles * 16 * 1000 * 1000)) "city-${m}x ($tiles tiles)"
  if [ -f "$dir/.complete" ]; then echo "city-${m}x exists"; return; fi
  rm -rf "$dir"
  echo "generating city-${m}x: ${s}x${s} tiles"
  local gen=("$BIN" synth) extra=()
  if [ -x "$SYNTH_BIN" ]; then gen=("$SYNTH_BIN"); extra=(--threads "$GEN_THREADS"); fi
  /usr/bin/time -v -o "$OUT/gen-${m}x.time" nice -n 10 "${gen[@]}" "$dir" --tiles-x $s --tiles-y $s \
    --ground-cells "$GROUND_CELLS" --texture-size "$TEXTURE" --buildings "$BUILDINGS" --seed "$SEED" \
    --colour-drift "$DRIFT" "${extra[@]}" >"$OUT/gen-${m}x.log" 2>&1
  touch "$dir/.complete"
  grep -E 'Elapsed|Maximum resident' "$OUT/gen-${m}x.time"
  du -sh "$dir"
}

record() {  # record DIR RUN INPUT THREADS TEXTURE STATUS: one row of results.tsv
  local dir=$1 run=$2 input=$3 threads=$4 tex=$5 status=$6
  if [ -f "$dir/tileset/report.json" ]; then "$PROFILE_BIN" profile "$dir/tileset/report.json" --trace "$dir/trace.json" \
    >"$dir/profile.txt" 2>&1 || true; fi
  python3 - "$dir" "$run" "$input" "$threads" "$tex" "$BUDGET" "$status" >>"$RES" <<'PY'
import json, os, re, subprocess, sys, datetime
d, run, inp, threads, tex, budget, status = sys.argv[1:]
t = open(os.path.join(d, "time.txt")).read() if os.path.exists(os.path.join(d, "time.txt")) else ""
def tv(key, conv=float):
    m = re.search(re.escape(key) + r":\s*(\S+)", t)
    return conv(m.group(1)) if m else None
def secs(s):
    if s is None: return None
    p = [float(x) for x in s.split(":")]
    return p[0] * 3600 + p[1] * 60 + p[2] if len(p) == 3 else p[0] * 60 + p[1]
def du(p):
    try: return int(subprocess.check_output(["du", "-sb", p]).split()[0])
    except Exception: return 0
wall = secs(tv("Elapsed (wall clock) time (h:mm:ss or m:ss)", str))
rss = {}
if os.path.exists(os.path.join(d, "rss.txt")):
    rss = dict(kv.split("=") for kv in open(os.path.join(d, "rss.txt")).read().split())
rep = {}
rp = os.path.join(d, "tileset", "report.json")
if os.path.exists(rp):
    rep = json.load(open(rp))
    wall_r = rep.get("wall_seconds")
ins = json.loads(subprocess.check_output([os.environ.get("BIN_INSPECT", "citylod"), "inspect", inp, "--json"])) \
    if os.environ.get("BIN_INSPECT") else {"levels": []}
# The input is its finest level (an OSGB production also holds its own coarser levels).
fin = [l for l in ins["levels"] if l["level"] == max(x["level"] for x in ins["levels"])] if ins["levels"] else []
tris = sum(l["triangles"] for l in fin)
texels = sum(l["texels"] for l in fin)
# Decoded in memory: RGB texels + per triangle 12 index bytes + about half a vertex (24 B position, 8 B uv).
decoded = texels * 3 + tris * (12 + 16)
store = du(os.path.join(d, "tileset", ".store"))
outb = du(os.path.join(d, "tileset")) - store
stages = ";".join("%s:%d items %.1fs wall %.1fs cpu %.1fs wait" % (s["name"], s["items"], s["wall_seconds"], s["cpu_seconds"], s["wait_seconds"])
                  for s in rep.get("stages", []))
tiles = rep.get("input", {}).get("tiles", "")
tps = (tris / wall) if (wall and status == "ok") else ""
print("\t".join(str(x) for x in [datetime.datetime.utcnow().strftime("%Y-%m-%dT%H:%MZ"), run, inp, tiles, threads, tex, budget, status,
      wall, tv("User time (seconds)"), tv("System time (seconds)"), tv("Maximum resident set size (kbytes)", int), tris, texels,
      decoded, du(inp), store, outb, ("%.0f" % tps) if tps != "" else "", stages, "%.1f/%.1f/%.1f" % os.getloadavg(), rss.get("max_anon_kb", ""), rss.get("max_file_kb", "")]))
PY
}

build() {  # build RUN INPUT THREADS TEXTURE FORMAT [resume]
  local run=$1 input=$2 threads=$3 tex=$4 fmt=$5 resume=${6:-}
  local dir=$OUT/$run
  if [ -n "$resume" ] && [ -f "$dir/config.yaml" ]; then
    # Run again over the killed build: it resumes; one more row (RUN+N).
    local n=1
    while [ -f "$dir/time-$n.txt" ]; do n=$((n + 1)); done
    mv "$dir/time.txt" "$dir/time-$n.txt"
    mv "$dir/build.log" "$dir/build-$n.log"
    run="$run+$n"
  else
  rm -rf "$dir"
  mkdir -p "$dir"
  cat >"$dir/config.yaml" <<EOF
input: '$input'
output: '$dir/tileset'
trace: '$dir/trace.json'
budget: {memory: $BUDGET, threads: $threads}
ingest: {format: $fmt}
lod: {texture: $tex}
EOF
  fi
  echo "$(date -u +%H:%M:%S) build $run ($threads threads, lod.texture $tex, budget $BUDGET)"
  local status=ok
  set +e
  # time outside timeout: the killed build's usage still reaches time through timeout.
  /usr/bin/time -v -o "$dir/time.txt" timeout -s KILL "$MAXSEC" nice -n 10 "$BIN" build -c "$dir/config.yaml" \
    >"$dir/build.log" 2>&1 &
  local tpid=$! bpid=""
  # RSS split (anonymous vs file-backed) of the build process, sampled every second.
  for _ in $(seq 1 50); do
    bpid=$(pgrep -f "^$BIN build -c $dir/config.yaml" | head -1 || true)
    [ -n "$bpid" ] && break
    sleep 0.2
  done
  [ -n "$bpid" ] && "$HERE/rss_sampler.sh" "$bpid" "$dir/rss.txt" &
  wait $tpid
  local rc=$?
  set -e
  if [ $rc -eq 137 ] || [ $rc -eq 124 ]; then status=killed; elif [ $rc -ne 0 ]; then status="exit$rc"; fi
  record "$dir" "$run" "$input" "$threads" "$tex" "$status"
  tail -1 "$RES" | cut -f2,4,5,8,9,12,19
}

export BIN_INSPECT=$BIN
for phase in "$@"; do
  case $phase in
    record:*)  # record:RUN:INPUT:THREADS:TEXTURE  a row for a build run by hand in $OUT/RUN
      IFS=: read -r _ r i th tx <<<"$phase"; record "$OUT/$r" "$r" "$i" "$th" "$tx" ok ;;
    gen1) gen 1 ;; gen4) gen 4 ;; gen16) gen 16 ;;
    mem1) build mem-1x "$OUT/city-1x" "$MEM_THREADS" "$MEM_TEXTURE" obj ;;
    mem4) build mem-4x "$OUT/city-4x" "$MEM_THREADS" "$MEM_TEXTURE" obj ;;
    mem16) build mem-16x "$OUT/city-16x" "$MEM_THREADS" "$MEM_TEXTURE" obj ;;
    mem16-resume) build mem-16x "$OUT/city-16x" "$MEM_THREADS" "$MEM_TEXTURE" obj resume ;;
    gensmall) gen small ;;
    tput-small)  # a 6 x 6 city: rebuild at 1 and 2 threads in a few minutes each
      build tput-small-rebuild-t1 "$OUT/city-smallx" 1 rebuild obj
      build tput-small-rebuild-t2 "$OUT/city-smallx" 2 rebuild obj ;;
    tput-synth)
      # (downscale at MEM_THREADS threads is the mem1 run)
      build tput-synth-rebuild-t1 "$OUT/city-1x" 1 rebuild obj
      build tput-synth-rebuild-t2 "$OUT/city-1x" 2 rebuild obj
      build tput-synth-downscale-t1 "$OUT/city-1x" 1 downscale obj ;;
    tput-prod)
      for th in 1 2; do build tput-prod-rebuild-t$th "$PROD" $th rebuild osgb; done ;;
    clean1) rm -rf "$OUT/city-1x" "$OUT"/mem-1x/tileset/.store ;;
    clean4) rm -rf "$OUT/city-4x" "$OUT"/mem-4x/tileset/.store ;;
    clean16) rm -rf "$OUT/city-16x" "$OUT"/mem-16x/tileset/.store ;;
    *) echo "unknown phase $phase" >&2; exit 2 ;;
  esac
done
