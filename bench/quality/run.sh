#!/usr/bin/env bash
# Rendered fidelity per level on production5 (issue 3, item 5): regenerates bench/quality/RESULTS.md.
#
#   bench/quality/run.sh [OUT_DIR]        (default out/quality; needs build/bin/citylod)
#   DEFAULTS=1 bench/quality/run.sh       the configs' merge and colour stages as they are
#                                         -> RESULTS-defaults.md
#   CONFIG_C=configs/production5-quality.yaml bench/quality/run.sh OUT_DIR
#                                         build (c) from this config (default configs/production5.yaml)
#   CONFIG_B=FILE                         build (b) from this config (default configs/production5.yaml)
#   SET="stitch.enabled=false ..."        set these keys (section.key=YAML value) in both derived configs
#   SET_B="lod.jpeg_quality=90 ..."       ... and these in (b)'s only
#   RESULTS=FILE                          write the table here (default RESULTS.md / RESULTS-defaults.md)
#   CITYLOD_BIN=FILE                      the citylod binary (default build/bin/citylod)
#   BIN_DESC="..."                        how the table names the binary (default: the tree's commit)
#   SKIP_BUILD=1 ...                      score the outputs already in OUT_DIR
#   SUPERSAMPLE=N                         samples per pixel side of every render (default 4;
#                                         1 = one sample per pixel, the textures' mip levels decide)
#
# Builds (a) ContextCapture's own levels (`citylod convert`), (b) `lod.texture: downscale`
# (CONFIG_B with input/output replaced and lod.texture set to downscale), (c) `lod.texture:
# rebuild` (CONFIG_C with input/output replaced; it must not ask for downscale), then scores every
# level with `citylod compare` against the OSGB input's finest level (L19, read by the ingest
# reader). All three are rendered from the same viewpoints: those of (c)'s levels (distance from
# (c)'s geometricError per level at 16 px). (a) has 6 levels (L14..L19) and ours 4: each of our
# levels is matched to the coarsest CC level whose bytes are >= (c)'s bytes at that level (so
# "(c) better" means better at equal or fewer bytes) and to the finest CC level with bytes <= (c)'s
# (PSNR interpolated at (c)'s bytes). CC's levels are also scored at their own declared errors.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
BIN=${CITYLOD_BIN:-$ROOT/build/bin/citylod}
DATA=$(cd "${CITYLOD_DATA_DIR:-$ROOT/../shared/data}/cc-osgb-production5" && pwd)
OUT=$(mkdir -p "${1:-$ROOT/out/quality}" && cd "${1:-$ROOT/out/quality}" && pwd)
CFG_B=$(realpath "${CONFIG_B:-$ROOT/configs/production5.yaml}")
CFG_C=$(realpath "${CONFIG_C:-$ROOT/configs/production5.yaml}")
DST=${RESULTS:-$HERE/RESULTS${DEFAULTS:+-defaults}.md}
N="nice -n 10"
SS=${SUPERSAMPLE:-4}
T0=$(date +%s)

# derive SRC DST OUTPUT TEXTURE: a copy of config SRC with input/output replaced (store, report,
# trace dropped: they default under OUTPUT) and lod.texture set; without DEFAULTS also no sibling
# merge (it collapses downscale's levels) and no colour balancing (it rewrites the leaf textures),
# so that the table isolates the texture method.
derive() {
  local extra=${SET:-}
  [ "$4" = downscale ] && extra="$extra ${SET_B:-}"
  python3 - "$1" "$2" "$3" "$4" "$DATA" "${DEFAULTS:-}" $extra <<'PY'
import sys, yaml
src, dst, out, tex, data, defaults = sys.argv[1:7]
c = yaml.safe_load(open(src))
for kv in sys.argv[7:]:
    k, v = kv.split("=", 1)
    s, kk = k.split(".")
    c.setdefault(s, {})[kk] = yaml.safe_load(v)
c["input"], c["output"] = data, out
for k in ("store", "report", "trace"):
    c.pop(k, None)
lod = c.setdefault("lod", {})
if tex == "rebuild" and lod.get("texture", "rebuild") != "rebuild":
    sys.exit(f"{src}: (c) must be built with lod.texture: rebuild, not {lod['texture']}")
lod["texture"] = tex
if not defaults:
    c["pipeline"] = [s for s in c.get("pipeline", ["ingest", "lod", "export"]) if s != "colour"]
    c.setdefault("merge", {})["enabled"] = False
    c.setdefault("colour", {})["enabled"] = False
with open(dst, "w") as f:
    f.write(f"# derived by bench/quality/run.sh from {src}" + (f" with {' '.join(sys.argv[7:])}" if sys.argv[7:] else "") + "\n")
    yaml.safe_dump(c, f, sort_keys=False)
PY
}

if [ -z "${SKIP_BUILD:-}" ]; then
echo "== (a) convert"
rm -rf "$OUT/a"
/usr/bin/time -f "%e s" $N "$BIN" convert "$DATA" "$OUT/a" >/dev/null
for v in "b:downscale:$CFG_B" "c:rebuild:$CFG_C"; do
  name=${v%%:*} rest=${v#*:}; tex=${rest%%:*} cfg=${rest#*:}
  echo "== ($name) build, texture: $tex, from $cfg"
  rm -rf "$OUT/$name"
  derive "$cfg" "$OUT/$name.yaml" "$OUT/$name" "$tex"
  /usr/bin/time -f "%e s" $N "$BIN" build -c "$OUT/$name.yaml" >/dev/null 2>"$OUT/$name.log" || { tail "$OUT/$name.log"; exit 1; }
done

fi
echo "== compare (c)"
$N "$BIN" compare "$DATA" "$OUT/c" --supersample "$SS" --json "$OUT/c.json" | tee "$OUT/c.txt"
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
  $N "$BIN" compare "$DATA" "$OUT/$dir" --levels "$levels" --view-errors "$ERRS" --supersample "$SS" --json "$OUT/$name.json" | tee "$OUT/$name.txt"
done
echo "== compare (a) every level at its own error"
$N "$BIN" compare "$DATA" "$OUT/a" --supersample "$SS" --json "$OUT/a_own.json" | tee "$OUT/a_own.txt"
T1=$(date +%s)
if [ -z "${BIN_DESC:-}" ]; then
  BIN_DESC="$(basename "$BIN") built from commit $(git -C "$ROOT" log -1 --format=%h)"
  [ -z "$(git -C "$ROOT" status --short -- engine stages storage tools)" ] || BIN_DESC+=" with uncommitted changes"
fi

SETD=${SET:+ with ${SET}}
SETBD="${SET:-} ${SET_B:-}"; SETBD=$(echo $SETBD); SETBD=${SETBD:+ with ${SETBD}}
python3 - "$OUT" "$DST" "$((T1 - T0))" "${CFG_B#$ROOT/}$SETBD" "${CFG_C#$ROOT/}$SETD" "$BIN_DESC" <<'PY'
import json, sys, subprocess, datetime, math, yaml
out, dst, secs, cfg_b, cfg_c, bin_desc = sys.argv[1:]
L = lambda n: json.load(open(f"{out}/{n}.json"))
a, b, c, own, alo = L("a"), L("b"), L("c"), L("a_own"), L("a_lo")
def fl(x): return float("inf") if x == "inf" else (float("nan") if x is None else x)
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
def ps2(x): return "-" if x is None else ("inf" if x == float("inf") else f"{x:.2f}")
o = c["options"]
def resolved(name):
    r = yaml.safe_load(open(f"{out}/{name}/config.resolved.yaml"))
    keys = [("pipeline", None), ("lod", "texture"), ("lod", "target_ratio"), ("lod", "max_error_fraction"),
            ("lod", "max_atlas_size"), ("lod", "jpeg_quality"), ("lod", "packer"), ("stitch", "enabled"),
            ("export", "position_bits"), ("export", "texcoord_bits"), ("export", "draco_speed"), ("merge", "enabled"), ("colour", "enabled")]
    parts = []
    for s, k in keys:
        v = r.get(s) if k is None else (r.get(s) or {}).get(k)
        if v is None: continue
        if isinstance(v, list): v = "[" + ", ".join(map(str, v)) + "]"
        if isinstance(v, bool): v = str(v).lower()
        if isinstance(v, float): v = f"{v:g}"
        parts.append(f"{s if k is None else s + '.' + k} {v}")
    return ", ".join(parts)
def verdict_a(ra, rc):
    if fl(rc["psnr"]) == fl(ra["psnr"]) and rc["bytes"] == ra["bytes"]: return "tie (same tiles)"
    if rc["bytes"] > ra["bytes"]: return "no (more bytes)"
    return "yes" if fl(rc["psnr"]) > fl(ra["psnr"]) else "no (lower PSNR)"
def verdict_b(rb, rc):
    ok_psnr = fl(rc["psnr"]) > fl(rb["psnr"])
    if fl(rc["psnr"]) == fl(rb["psnr"]) and rc["bytes"] == rb["bytes"]: return "tie (same tiles)"
    if rc["bytes"] > rb["bytes"]: return "no (more bytes" + ("" if ok_psnr else ", lower PSNR") + ")"
    return "yes" if ok_psnr else "no (lower PSNR)"
lines = [
 "# Rendered fidelity per level: production5", "",
 f"Generated by `bench/quality/run.sh` on {datetime.datetime.utcnow():%Y-%m-%d %H:%M} UTC, {cpu}, {ncpu} CPUs"
 f" (shared with other work), Release build ({bin_desc}), {secs} s for the script.", "",
 f"Reference: the OSGB input's finest level (L19, {c['referenceTriangles']:,} triangles) read by the ingest reader."
 f" Renders {o['width']}x{o['height']} px" + (f" ({o['supersample']}x{o['supersample']} samples per pixel, box-filtered: the"
   " textures' mip levels do not decide the colour)" if o.get('supersample', 1) > 1 else " (one sample per pixel, trilinear mip-mapping)") + f", fovY {o['fovYDeg']:.0f} deg; per level up to {o['maxTargets']} look-at points x"
 f" (nadir + {o['azimuths']} azimuths at {o['elevationDeg']:.0f} deg), distance = viewError x {o['height']} /"
 f" (2 tan(fovY/2) x {o['sse']:.0f} px), i.e. where (c)'s level is displayed at 16 px screen-space error;"
 f" viewError 0 (leaves) is clamped to {o['zeroErrorClamp']:.3f} m. PSNR over RGB and SSIM on luma over the pixels"
 " both renders cover; `cov` = both-covered / reference-covered pixels. Bytes = content files (texture = image"
 " bufferViews, geometry = the rest); `tris` = triangles of the level.", "",
 "(a) ContextCapture's own level (`citylod convert`) with bytes >= (c)'s at that level (CC level name in brackets);"
 " (b) `texture: downscale`, matched depth for depth (level number in brackets); (c) `texture: rebuild`."
 " All three from the same viewpoints.", "",
 f"- (b): `{cfg_b}` with input, output and `lod.texture` replaced; as resolved: {resolved('b')}.",
 f"- (c): `{cfg_c}` with input and output replaced; as resolved: {resolved('c')}.", "",
 "| level | view error m | dist m | (a) CC | (a) tris | (a) MB geom/tex | (a) PSNR | (a) SSIM | (b) level | (b) tris | (b) MB geom/tex | (b) PSNR | (b) SSIM | (c) tris | (c) MB geom/tex | (c) PSNR | (c) SSIM | (c) beats (a) at <= bytes | (c) beats (b) at <= bytes |",
 "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
rows2 = ["", "Rate bracket of (a): its finest level with bytes <= (c)'s and its PSNR interpolated at (c)'s bytes (log bytes), same views:", "",
 "| level | (c) MB | (c) PSNR | (a) lower CC | (a) lower MB | (a) lower PSNR | (a) upper CC | (a) upper MB | (a) upper PSNR | (a) PSNR at (c)'s bytes | (c) - (a) dB |",
 "|---|---|---|---|---|---|---|---|---|---|---|"]
for ra, rb, rc in zip(a["levels"], b["levels"], c["levels"]):
    lines.append(f"| {rc['level']} | {rc['viewError']:.3f} | {rc['distance']:.1f} | {ra['level']} ({cc(ra['level'])}) | {ra['triangles']:,} |"
                 f" {mb(ra['geometryBytes'])} / {mb(ra['textureBytes'])} | {ps(ra['psnr'])} | {ss(ra['ssim'])} |"
                 f" {rb['level']} | {rb['triangles']:,} | {mb(rb['geometryBytes'])} / {mb(rb['textureBytes'])} | {ps(rb['psnr'])} | {ss(rb['ssim'])} |"
                 f" {rc['triangles']:,} | {mb(rc['geometryBytes'])} / {mb(rc['textureBytes'])} | {ps(rc['psnr'])} | {ss(rc['ssim'])} |"
                 f" {verdict_a(ra, rc)} | {verdict_b(rb, rc)} |")
for ra, rl, rc in zip(a["levels"], alo["levels"], c["levels"]):
    ip = interp(rl, ra, rc["bytes"])
    rows2.append(f"| {rc['level']} | {mb(rc['bytes'])} | {ps(rc['psnr'])} | {cc(rl['level'])} | {mb(rl['bytes'])} | {ps(rl['psnr'])} |"
                 f" {cc(ra['level'])} | {mb(ra['bytes'])} | {ps(ra['psnr'])} | {ps2(ip)} | {ps2(None if ip is None else fl(rc['psnr']) - ip)} |")
lines += rows2
lines += ["", "Coverage (both-covered / reference-covered pixels) per level, (a) / (b) / (c): " +
          "; ".join(f"{rc['level']}: {ra['coverage']:.3f} / {rb['coverage']:.3f} / {rc['coverage']:.3f}"
                    for ra, rb, rc in zip(a["levels"], b["levels"], c["levels"])) + "."]
lines += ["", "ContextCapture's levels, each at its own declared geometricError (from `convert`: 2 r x 16 / pixelRange):", "",
          "| depth | CC level | nodes | triangles | MB geom/tex | view error m | dist m | PSNR | SSIM | cov |", "|---|---|---|---|---|---|---|---|---|---|"]
for r in own["levels"]:
    lines.append(f"| {r['level']} | {cc(r['level'])} | {r['nodes']} | {r['triangles']:,} | {mb(r['geometryBytes'])} / {mb(r['textureBytes'])} |"
                 f" {r['viewError']:.3f} | {r['distance']:.1f} | {ps(r['psnr'])} | {ss(r['ssim'])} | {r['coverage']:.3f} |")
lines += ["", "Raw reports: `OUT/{a,a_lo,b,c,a_own}.json` (per view: eye, target, PSNR, SSIM, coverage); derived configs `OUT/{b,c}.yaml`.", ""]
open(dst, "w").write("\n".join(lines))
print("\n".join(lines))
PY
