#!/usr/bin/env bash
# Subtree jobs on a real Slurm (issue 9): starts a one-node Slurm cluster on loopback from
# Debian's packages (munged, slurmctld, slurmd; config in a temp folder, no cgroups), plans a
# 4-tile crop of production5 as 2 jobs, submits the array with sbatch, kills one array task
# midway (scancel) and requeues it (scontrol requeue), merges through Slurm after the array,
# compares every content file and tileset.json with a single-machine build, stops the daemons.
#   run_slurm_test.sh CITYLOD DATA_DIR TMP_DIR
# Exit 77 (CTest: skipped) when Slurm or munge is not installed or we are not root.
set -uo pipefail
BIN=${1:?citylod binary}
DATA=${2:?data dir}
T=${3:?scratch dir}
PATH=$PATH:/usr/sbin:/sbin

for p in slurmctld slurmd munged mungekey sbatch scontrol squeue scancel; do
  if ! command -v "$p" >/dev/null; then
    echo "SKIP: $p is not installed (apt install slurm-wlm munge; ./run deps does)"
    exit 77
  fi
done
if [ "$(id -u)" != 0 ]; then echo "SKIP: the one-node Slurm cluster needs root"; exit 77; fi
if [ ! -f "$DATA/cc-osgb-production5/metadata.xml" ]; then echo "SKIP: no production5 in $DATA"; exit 77; fi

rm -rf "$T"
mkdir -p "$T"/{munge,state,spool,crop/Data}
T=$(cd "$T" && pwd)
fail() { echo "FAIL: $*"; for f in "$T"/slurmctld.log "$T"/slurmd.log "$T"/plan/logs/*.log; do [ -f "$f" ] && { echo "--- $f"; tail -n 25 "$f"; }; done; exit 1; }

MUNGE_PID= CTLD_PID= SLURMD_PID=
stop_daemons() {
  # Our own daemons only, by the pids they wrote.
  [ -n "$SLURMD_PID" ] && kill "$SLURMD_PID" 2>/dev/null
  [ -n "$CTLD_PID" ] && kill "$CTLD_PID" 2>/dev/null
  sleep 1
  [ -n "$SLURMD_PID" ] && kill -9 "$SLURMD_PID" 2>/dev/null
  [ -n "$CTLD_PID" ] && kill -9 "$CTLD_PID" 2>/dev/null
  [ -n "$MUNGE_PID" ] && kill "$MUNGE_PID" 2>/dev/null
  true
}
trap stop_daemons EXIT

# ---- the input: a 4-tile crop of production5 (symlinks), and its single-machine build -----
ln -s "$DATA/cc-osgb-production5/metadata.xml" "$T/crop/metadata.xml"
for t in 012 013 014 015; do ln -s "$DATA/cc-osgb-production5/Data/Tile_+000_+$t" "$T/crop/Data/Tile_+000_+$t"; done
for name in single merged; do
  printf 'input: %s\noutput: %s\npipeline: [ingest, lod, export]\nlod:\n  texture: downscale\n' \
    "$T/crop" "$T/$name" > "$T/$name.yaml"
done
t0=$(date +%s.%N)
"$BIN" build -c "$T/single.yaml" > "$T/single.log" 2>&1 || { cat "$T/single.log"; fail "single-machine build"; }
echo "single-machine build: $(echo "$(date +%s.%N) - $t0" | bc) s"
"$BIN" plan "$T/merged.yaml" --jobs 2 --out "$T/plan" --cpus-per-task 1 --mem 1000M --citylod "$BIN" \
  > "$T/plan.log" 2>&1 || { cat "$T/plan.log"; fail "plan"; }
grep -q -- '--array=0-1' "$T/plan/citylod.sbatch" || fail "the array script has no --array=0-1"

# ---- a one-node cluster on loopback ----------------------------------------------------------
HOST=$(hostname -s)
PORT=$((20000 + RANDOM % 20000))
MEM=$(slurmd -C 2>/dev/null | sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p')
[ -n "$MEM" ] || MEM=2000
mungekey -c -k "$T/munge/munge.key" >/dev/null 2>&1 || dd if=/dev/urandom of="$T/munge/munge.key" bs=1024 count=1 2>/dev/null
chmod 0400 "$T/munge/munge.key"
munged --force --socket="$T/munge/munge.socket" --key-file="$T/munge/munge.key" --pid-file="$T/munge/munged.pid" \
  --log-file="$T/munge/munged.log" --seed-file="$T/munge/munge.seed" || fail "munged did not start"
MUNGE_PID=$(cat "$T/munge/munged.pid")
cat > "$T/slurm.conf" <<CONF
ClusterName=citylodtest
SlurmctldHost=$HOST(127.0.0.1)
SlurmctldPort=$PORT
SlurmdPort=$((PORT + 1))
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$T/munge/munge.socket
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$T/state
SlurmdSpoolDir=$T/spool
SlurmctldPidFile=$T/slurmctld.pid
SlurmdPidFile=$T/slurmd.pid
SlurmctldLogFile=$T/slurmctld.log
SlurmdLogFile=$T/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/builtin
SwitchType=switch/none
MpiDefault=none
JobCompType=jobcomp/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
ReturnToService=2
MinJobAge=600
KillWait=2
SlurmctldTimeout=30
SlurmdTimeout=30
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$(nproc) RealMemory=$MEM State=UNKNOWN
PartitionName=citylod Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF="$T/slurm.conf"
slurmctld -f "$SLURM_CONF" -i || fail "slurmctld did not start"
for _ in $(seq 50); do [ -s "$T/slurmctld.pid" ] && break; sleep 0.2; done
CTLD_PID=$(cat "$T/slurmctld.pid" 2>/dev/null)
slurmd -f "$SLURM_CONF" -N "$HOST" || fail "slurmd did not start"
for _ in $(seq 50); do [ -s "$T/slurmd.pid" ] && break; sleep 0.2; done
SLURMD_PID=$(cat "$T/slurmd.pid" 2>/dev/null)
for _ in $(seq 150); do
  scontrol show node "$HOST" 2>/dev/null | grep -q 'State=IDLE' && break
  sleep 0.2
done
scontrol show node "$HOST" | grep -q 'State=IDLE' || fail "the node did not come up idle"
echo "slurm: one node ($HOST, $(nproc) CPUs) on 127.0.0.1:$PORT"

state() { scontrol show job "$1" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | head -1; }

# ---- the array; task 0 killed midway and requeued ---------------------------------------------
t0=$(date +%s.%N)
JID=$(sbatch --parsable "$T/plan/citylod.sbatch") || fail "sbatch"
JID=${JID%%;*}
echo "submitted array job $JID"
# Midway: task 0 running and its first tile committed to its store (a tile is ~7 MB there).
DB="$T/plan/parts/job-0/.store/data.mdb"
for _ in $(seq 1200); do
  [ "$(state "${JID}_0")" = RUNNING ] && [ "$(stat -c %s "$DB" 2>/dev/null || echo 0)" -gt 4000000 ] && break
  sleep 0.05
done
[ "$(state "${JID}_0")" = RUNNING ] || fail "task 0 was not running with a tile done (state $(state "${JID}_0"))"
scancel "${JID}_0" || fail "scancel"
for _ in $(seq 100); do [ "$(state "${JID}_0")" = CANCELLED ] && break; sleep 0.2; done
echo "task 0 after scancel: $(state "${JID}_0")"
[ "$(state "${JID}_0")" = CANCELLED ] || fail "task 0 was not cancelled"
scontrol requeue "${JID}_0" || fail "scontrol requeue"
echo "task 0 requeued: $(state "${JID}_0"), $(scontrol show job "${JID}_0" | grep -o 'EligibleTime=[^ ]*')"
# Slurm holds a requeued job back (its eligible time is about two minutes ahead); let it go now.
scontrol update JobId="${JID}_0" StartTime=now || fail "scontrol update StartTime=now"
# The merge runs through Slurm too, once every task of the array has ended.
MID=$(sbatch --parsable --dependency=afterany:"$JID" "$T/plan/merge.sbatch") || fail "sbatch merge"
for _ in $(seq 1500); do
  [ -z "$(squeue -h -j "$JID,$MID" 2>/dev/null)" ] && break
  sleep 0.2
done
[ -z "$(squeue -h -j "$JID,$MID")" ] || fail "the jobs did not end in 300 s"
echo "array + merge through Slurm: $(echo "$(date +%s.%N) - $t0" | bc) s"
for t in 0 1; do
  s=$(state "${JID}_$t")
  echo "task $t: $s"
  [ "$s" = COMPLETED ] || fail "task $t ended $s"
done
[ "$(state "$MID")" = COMPLETED ] || fail "the merge job ended $(state "$MID")"
[ "$(grep -c '^== .* part 0 ' "$T/plan/logs/part-0.log")" -ge 2 ] || fail "task 0 did not run twice"
grep -q 'restart 1' "$T/plan/logs/part-0.log" || fail "task 0's second run is not a restart"
# The requeued run resumed: it found the tiles done before the kill (the report's first
# "skipped" is the ingest stage's).
skipped=$(grep -o '"skipped": [0-9]*' "$T/plan/parts/job-0/report.json" | head -1 | grep -o '[0-9]*$')
echo "task 0's second run: ${skipped:-?} of 2 tiles already ingested (resumed)"
[ "${skipped:-0}" -ge 1 ] || fail "the requeued task did not resume from its store"

# ---- the merged tileset equals the single-machine build ------------------------------------
[ -f "$T/merged/tileset.json" ] || fail "no merged tileset"
(cd "$T/single" && find tileset.json tiles -type f | sort) > "$T/single.files"
(cd "$T/merged" && find tileset.json tiles -type f | sort) > "$T/merged.files"
diff "$T/single.files" "$T/merged.files" || fail "the merged build has other files"
n=0
while read -r f; do
  cmp -s "$T/single/$f" "$T/merged/$f" || fail "$f differs"
  n=$((n + 1))
done < "$T/single.files"
echo "PASS: $n files (tileset.json and every content) byte-identical to the single-machine build"
exit 0
