#!/usr/bin/env bash
# Jobs vs wall time (issue 9), on this machine, parts run one after another:
#   tests/jobs/measure_jobs.sh CITYLOD INPUT SCRATCH [N...]      (default N: 1 2 3 6)
# Prints, per N: plan, each part, the largest part, the merge, the sum, and the cluster model
# (N nodes: plan + largest part + merge) against a single-machine build of the same config.
# Every merged tileset is compared with the single-machine build, file by file.
# PIPELINE (default "[ingest, colour, lod, export]"): the configs' pipeline; with colour the plan
# includes the colour pass (every tile ingested once, every border sampled, the graph solved).
set -euo pipefail
BIN=${1:?citylod}; IN=${2:?input}; T=${3:?scratch}; shift 3
NS=("$@"); [ ${#NS[@]} -gt 0 ] || NS=(1 2 3 6)
PIPELINE=${PIPELINE:-"[ingest, colour, lod, export]"}
rm -rf "$T"; mkdir -p "$T"
now() { date +%s.%N; }
secs() { echo "$2 - $1" | bc; }
printf 'input: %s\noutput: %s\npipeline: %s\n' "$IN" "$T/single" "$PIPELINE" > "$T/single.yaml"
a=$(now); "$BIN" build -c "$T/single.yaml" > "$T/single.log" 2>&1; b=$(now)
single=$(secs "$a" "$b")
echo "single-machine build: $single s"
(cd "$T/single" && find tileset.json tiles -type f | sort | xargs md5sum) > "$T/single.md5"
printf '| jobs | cut level | plan s | parts s (each) | largest part s | merge s | sum s | model: plan + largest + merge s | identical |\n|---|---|---|---|---|---|---|---|---|\n' > "$T/table.md"
for n in "${NS[@]}"; do
  printf 'input: %s\noutput: %s\npipeline: %s\n' "$IN" "$T/merged-$n" "$PIPELINE" > "$T/jobs-$n.yaml"
  a=$(now); "$BIN" plan "$T/jobs-$n.yaml" --jobs "$n" --out "$T/plan-$n" > "$T/plan-$n.log" 2>&1; b=$(now)
  plan=$(secs "$a" "$b"); cut=$(grep -o '"cut_level": [0-9]*' "$T/plan-$n/manifest.json" | grep -o '[0-9]*$')
  each=""; largest=0; sum=$plan
  for k in $(seq 0 $((n - 1))); do
    a=$(now); "$BIN" build-job --manifest "$T/plan-$n/manifest.json" --job "$k" > "$T/part-$n-$k.log" 2>&1; b=$(now)
    s=$(secs "$a" "$b"); each="$each $(printf '%.1f' "$s")"; sum=$(echo "$sum + $s" | bc)
    largest=$(echo "if ($s > $largest) $s else $largest" | bc)
  done
  a=$(now); "$BIN" merge-jobs "$T/plan-$n/manifest.json" > "$T/merge-$n.log" 2>&1; b=$(now)
  merge=$(secs "$a" "$b"); sum=$(echo "$sum + $merge" | bc)
  (cd "$T/merged-$n" && find tileset.json tiles -type f | sort | xargs md5sum) > "$T/merged-$n.md5"
  same=no; cmp -s "$T/single.md5" "$T/merged-$n.md5" && same=yes
  printf '| %d | %s | %.1f | %s | %.1f | %.1f | %.1f | %.1f | %s |\n' "$n" "$cut" "$plan" "${each# }" "$largest" "$merge" "$sum" \
    "$(echo "$plan + $largest + $merge" | bc)" "$same" | tee -a "$T/table.md"
done
echo "single-machine build: $single s"; cat "$T/table.md"
