#!/usr/bin/env bash
# Rendered fidelity per level on production5 (issue 3, item 5): regenerates bench/quality/RESULTS.md.
#
#   bench/quality/run.sh [OUT_DIR]        (default out/quality; needs build/bin/citylod)
#   DEFAULTS=1 bench/quality/run.sh       the config's defaults as they are (merge and colour
#                                         stages on) -> RESULTS-defaults.md
#   SKIP_BUILD=1 ...                      score the outputs already in OUT_DIR
#
# Builds (a) ContextCapture's own levels (`citylod convert`), (b) `lod.texture: downscale`,
# (c) `lod.texture: rebuild` (configs/production5.yaml with input/output/texture replaced), then
# scores every level with `citylod compare` against the OSGB input's finest level (L19, read by
# the ingest reader). All three are rendered from the same viewpoints: those of (c)'s levels
# (distance from (c)'s geometricError per level at 16 px). (a) has 6 levels (L14..L19) and ours 4:
# each of our levels is matched to the coarsest CC level whose bytes are >= (c)'s bytes at that
# level (so "(c) better" means better at equal or fewer bytes). CC's levels are also scored at
# their own declared errors (second table).
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
BIN=${CITYLOD_BIN:-$ROOT/build/bin/citylod}
DATA=$(cd "${CITYLOD_DATA_DIR:-$ROOT/../shared/data}/cc-osgb-production5" && pwd)
OUT=$(mkdir -p "${1:-$ROOT/out/quality}" && cd "${1:-$ROOT/out/quality}" && pwd)
N="nice -n 10"
T0=$(date +%s)

if [ -z "${SKIP_BUILD:-}" ]; then
echo "== (a) convert"
rm -rf "$OUT/a"
/usr/bin/time -f "%e s" $N "$BIN" convert "$DATA" "$OUT/a" >/dev/null
for v in b:downscale c:rebuild; do
  name=${v%%:*} tex=${v#*:}
  echo "== ($name) build, texture: $tex"
  rm -rf "$OUT/$name"
  sed -e "s#^input:.*#input: $DATA#" -e "s#^output:.*#output: $OUT/$name#" \
      -e "s#texture: rebuild#texture: $tex#" "$ROOT/configs/production5.yaml" > "$OUT/$name.yaml"
  grep -q "texture: $tex" "$OUT/$name.yaml"
  if [ -z "${DEFAULTS:-}" ]; then
    # Isolate the texture method: no sibling merge (it collapses downscale's levels) and no colour
    # balancing (it rewrites the leaf textures too). DEFAULTS=1 keeps the config's defaults.
    ! grep -qE "^(merge|colour):" "$OUT/$name.yaml"
    printf 'merge:\n  enabled: false\ncolour:\n  enabled: false\n' >> "$OUT/$name.yaml"
  fi
  /usr/bin/time -f "%e s" $N "$BIN" build -c "$OUT/$name.yaml" >/dev/null 2>"$OUT/$name.log" || { tail "$OUT/$name.log"; exit 1; }
done

fi
echo "== compare (c)"
$N "$BIN" compare "$DATA" "$OUT/c" --json "$OUT/c.json" | tee "$OUT/c.txt"
ERRS=$(python3 -c 'import json,sys; print(",".join(repr(r["viewError"]) for r in json.load(open(sys.argv[1]))["levels"]))' "$OUT/c.json")
# Level matching. (a) has 6 levels (L14..L19), ours 4: for each of (c)'s levels, (a)'s coarsest
# level whose bytes are >= (c)'s ("a", so (c) is at equal or fewer bytes) and (a)'s finest level
# whose bytes are <= (c)'s ("a_lo"); (a)'s PSNR at exactly (c)'s bytes is interpolated between the
# two in log(bytes). (b) is matched depth for depth when it has as many levels as (c), else like
# "a" (the sibling merge stage, on by default, can collapse downscale's levels).
match() {  # match BYTES_JSON ge|le
  python3 - "$1" "$OUT/c.json" "$2" <<'PY'
import json, sys
a = json.load(open(sys.argv[1]))["levels"]; c = json.load(open(sys.argv[2]))["levels"]; mode = sys.argv[3]
out = []
for r in c:
    if mode == "ge":
        ok = [x for x in a if x["bytes"] >= r["bytes"]]
        out.append(str(min(ok, key=lambda x: x["bytes"])["level"] if ok else a[-1]["level"]))
    elif mode == "le":
        ok = [x for x in a if x["bytes"] <= r["bytes"]]
        out.append(str(max(ok, key=lambda x: x["bytes"])["level"] if ok else a[0]["level"]))
    else:
        out.append(str(r["level"]) if len(a) == len(c) else None)
print(",".join(out) if None not in out else "")
PY
}
for v in a b; do
  $N "$BIN" compare "$DATA" "$OUT/$v" --bytes-only --json "$OUT/${v}_bytes.json" >/dev/null
done
LA=$(match "$OUT/a_bytes.json" ge)
LALO=$(match "$OUT/a_bytes.json" le)
LB=$(match "$OUT/b_bytes.json" same)
[ -n "$LB" ] || LB=$(match "$OUT/b_bytes.json" ge)
for run in "a:$LA" "a_lo:$LALO" "b:$LB"; do
  name=${run%%:*} levels=${run#*:} dir=${name%_lo}
  echo "== compare ($name) levels $levels at (c)'s view errors $ERRS"
  $N "$BIN" compare "$DATA" "$OUT/$dir" --levels "$levels" --view-errors "$ERRS" --json "$OUT/$name.json" | tee "$OUT/$name.txt"
done
echo "== compare (a) every level at its own error"
$N "$BIN" compare "$DATA" "$OUT/a" --json "$OUT/a_own.json" | tee "$OUT/a_own.txt"
T1=$(date +%s)

python3 - "$OUT" "$HERE/RESULTS${DEFAULTS:+-defaults}.md" "$((T1 - T0))" <<'PY'
import json, sys, subprocess, datetime, platform
out, dst, secs = sys.argv[1], sys.argv[2], sys.argv[3]
L = lambda n: json.load(open(f"{out}/{n}.json"))
a, b, c, own, alo = L("a"), L("b"), L("c"), L("a_own"), L("a_lo")
import math
def interp(lo, hi, bytes_):
    if lo["bytes"] > bytes_ or hi["bytes"] < bytes_ or fl(lo["psnr"]) != fl(lo["psnr"]) or fl(hi["psnr"]) != fl(hi["psnr"]):
        return None
    if hi["bytes"] == lo["bytes"]: return fl(hi["psnr"])
    t = (math.log(bytes_) - math.log(lo["bytes"])) / (math.log(hi["bytes"]) - math.log(lo["bytes"]))
    return fl(lo["psnr"]) + t * (fl(hi["psnr"]) - fl(lo["psnr"]))
cpu = subprocess.run("lscpu | sed -n 's/^Model name: *//p'", shell=True, capture_output=True, text=True).stdout.strip()
ncpu = subprocess.run("nproc", capture_output=True, text=True).stdout.strip()
def cc(level): return f"L{14 + level}"
def mb(x): return f"{x / 1e6:.2f}"
def ps(x): return "inf" if x == "inf" else ("-" if x is None else f"{x:.2f}")
def ss(x): return "-" if x is None else f"{x:.4f}"
def fl(x): return float("inf") if x == "inf" else (float("nan") if x is None else x)
def ps2(x): return "-" if x is None else ("inf" if x == float("inf") else f"{x:.2f}")
o = c["options"]
res = {}
sec = ""
for line in open(f"{out}/c/config.resolved.yaml"):
    if not line.startswith(" ") and line.rstrip().endswith(":"): sec = line.strip()[:-1]
    elif line.startswith("  ") and ":" in line:
        k, v = line.strip().split(":", 1); res[f"{sec}.{k}"] = v.strip()
lines = [
 "# Rendered fidelity per level: production5", "",
 f"Generated by `bench/quality/run.sh` on {datetime.datetime.utcnow():%Y-%m-%d %H:%M} UTC, {cpu}, {ncpu} CPUs"
 f" (shared with other work), Release build, {secs} s for the script.", "",
 f"Reference: the OSGB input's finest level (L19, {c['referenceTriangles']:,} triangles) read by the ingest reader."
 f" Renders {o['width']}x{o['height']} px, fovY {o['fovYDeg']:.0f} deg; per level {o['maxTargets']} look-at points x"
 f" (nadir + {o['azimuths']} azimuths at {o['elevationDeg']:.0f} deg), distance = viewError x {o['height']} /"
 f" (2 tan(fovY/2) x {o['sse']:.0f} px), i.e. where (c)'s level is displayed at 16 px screen-space error;"
 f" viewError 0 (leaves) is clamped to {o['zeroErrorClamp']:.3f} m. PSNR over RGB and SSIM on luma over the pixels"
 " both renders cover; `cov` = both-covered / reference-covered pixels. Bytes = content files (texture = image"
 " bufferViews, geometry = the rest).", "",
 "(a) ContextCapture's own level (`citylod convert`) with bytes >= (c)'s at that level (CC level name in brackets);"
 " (b) `texture: downscale`, its level matched the same way (level number in brackets); (c) `texture: rebuild`"
 " (default). All three from the same viewpoints. Configs: `configs/production5.yaml` with input, output and"
 f" `lod.texture` replaced; as resolved: merge.enabled {res.get('merge.enabled')}, colour.enabled {res.get('colour.enabled')}.", "",
 "| level | view error m | dist m | (a) CC | (a) MB geom/tex | (a) PSNR | (a) SSIM | (a) cov | (b) level | (b) MB geom/tex | (b) PSNR | (b) SSIM | (b) cov | (c) MB geom/tex | (c) PSNR | (c) SSIM | (c) cov | (c) beats a and b at <= bytes |",
 "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
rows2 = ["", "Rate bracket of (a): its finest level with bytes <= (c)'s and its PSNR interpolated at (c)'s bytes (log bytes), same views:", "",
 "| level | (c) MB | (c) PSNR | (a) lower CC | (a) lower MB | (a) lower PSNR | (a) upper CC | (a) upper MB | (a) upper PSNR | (a) PSNR at (c)'s bytes | (c) - (a) dB |",
 "|---|---|---|---|---|---|---|---|---|---|---|"]
for ra, rb, rc in zip(a["levels"], b["levels"], c["levels"]):
    win = (fl(rc["psnr"]) > fl(ra["psnr"]) and fl(rc["psnr"]) > fl(rb["psnr"]) and rc["bytes"] <= ra["bytes"] and rc["bytes"] <= rb["bytes"])
    lines.append(f"| {rc['level']} | {rc['viewError']:.3f} | {rc['distance']:.1f} | {ra['level']} ({cc(ra['level'])}) |"
                 f" {mb(ra['geometryBytes'])} / {mb(ra['textureBytes'])} | {ps(ra['psnr'])} | {ss(ra['ssim'])} | {ra['coverage']:.3f} |"
                 f" {rb['level']} | {mb(rb['geometryBytes'])} / {mb(rb['textureBytes'])} | {ps(rb['psnr'])} | {ss(rb['ssim'])} | {rb['coverage']:.3f} |"
                 f" {mb(rc['geometryBytes'])} / {mb(rc['textureBytes'])} | {ps(rc['psnr'])} | {ss(rc['ssim'])} | {rc['coverage']:.3f} |"
                 f" {'yes' if win else 'no'} |")
for ra, rl, rc in zip(a["levels"], alo["levels"], c["levels"]):
    ip = interp(rl, ra, rc["bytes"])
    rows2.append(f"| {rc['level']} | {mb(rc['bytes'])} | {ps(rc['psnr'])} | {cc(rl['level'])} | {mb(rl['bytes'])} | {ps(rl['psnr'])} |"
                 f" {cc(ra['level'])} | {mb(ra['bytes'])} | {ps(ra['psnr'])} | {ps2(ip)} | {ps2(None if ip is None else fl(rc['psnr']) - ip)} |")
lines += rows2
lines += ["", "ContextCapture's levels, each at its own declared geometricError (from `convert`: 2 r x 16 / pixelRange):", "",
          "| depth | CC level | nodes | triangles | MB geom/tex | view error m | dist m | PSNR | SSIM | cov |", "|---|---|---|---|---|---|---|---|---|---|"]
for r in own["levels"]:
    lines.append(f"| {r['level']} | {cc(r['level'])} | {r['nodes']} | {r['triangles']:,} | {mb(r['geometryBytes'])} / {mb(r['textureBytes'])} |"
                 f" {r['viewError']:.3f} | {r['distance']:.1f} | {ps(r['psnr'])} | {ss(r['ssim'])} | {r['coverage']:.3f} |")
lines += ["", "Raw reports: `OUT/{a,a_lo,b,c,a_own}.json` (per view: eye, target, PSNR, SSIM, coverage).", ""]
open(dst, "w").write("\n".join(lines))
print("\n".join(lines))
PY
