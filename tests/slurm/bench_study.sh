#!/usr/bin/env bash
# The cluster benchmark of issue #19 (a benchmark, not a test; `make bench-slurm`): one Monte
# Carlo study run twice on this machine,
#   (a) cradle run --processes 2 --threads 2             (one machine, two processes)
#   (b) cradle slurm submit --tasks $TASKS --cpus-per-task 1
#       on the single-node test cluster (tests/slurm/cluster.sh), from sbatch to the end of the
#       merge job,
# then checks that every result file of (b) equals (a)'s (run.json aside, which lists the
# shards) and reports: the wall times and their ratio, the peak resident memory of (a) and of
# `cradle merge` of the $TASKS shards (run again under /usr/bin/time: the test cluster keeps no
# accounting), and the sizes of the results.
#
#   tests/slurm/bench_study.sh [WORKDIR]      (default target/bench-study)
#   SCENARIO=two_roi_fc_ob TRIALS=100000 TASKS=20 CRADLE=target/release/cradle
#
# 100,000 trials take some 10 minutes per run on a 2-core machine, and 2 GB of disk.
# Needs root, slurm-wlm and munge (make deps), /usr/bin/time; fails with the reason without.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cradle=$(realpath "${CRADLE:-$root/target/release/cradle}")
W=$(realpath -m "${1:-$root/target/bench-study}")
SCENARIO=${SCENARIO:-two_roi_fc_ob}
TRIALS=${TRIALS:-100000}
TASKS=${TASKS:-20}
export PATH="$PATH:/usr/sbin:/sbin"
[ -x "$cradle" ] || { echo "error: $cradle is not built (make build)" >&2; exit 1; }
[ -x /usr/bin/time ] || { echo "error: /usr/bin/time is missing (apt-get install time)" >&2; exit 1; }
table="$root/scenarios/thesis.csv"
ssd="$root/scenarios/system.ssd"
rm -rf "$W"
mkdir -p "$W"
now() { date +%s.%N; }
seconds() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }

echo "(a) cradle run --processes 2: $SCENARIO, $TRIALS trials"
t0=$(now)
/usr/bin/time -f "%M" -o "$W/one.rss" "$cradle" run --scenarios "$table" --system "$ssd" \
  --only "$SCENARIO" --trials "$TRIALS" --processes 2 --threads 2 --out "$W/one" > "$W/one.log"
t1=$(now)
one=$(seconds "$t0" "$t1")

echo "(b) cradle slurm submit --tasks $TASKS on the test cluster"
bash "$root/tests/slurm/cluster.sh" start "$W/cluster" > /dev/null
export SLURM_CONF="$W/cluster/slurm.conf"
trap 'scancel --user "$(id -un)" 2>/dev/null || true; bash "$root/tests/slurm/cluster.sh" stop "$W/cluster"' EXIT
t0=$(now)
"$cradle" slurm submit --scenarios "$table" --system "$ssd" --only "$SCENARIO" \
  --trials "$TRIALS" --tasks "$TASKS" --cpus-per-task 1 --out "$W/study" > "$W/submit.log"
merge=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["merge_job"])' \
  "$W/study/slurm/study.json")
# squeue lists a job until it has ended.
while [ -n "$(squeue -h -j "$merge" -o %T 2>/dev/null)" ]; do sleep 0.5; done
t1=$(now)
cluster=$(seconds "$t0" "$t1")
state=$(scontrol show job "$merge" | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p')
if [ "$state" != COMPLETED ]; then
  echo "error: the merge job $merge ended $state; logs in $W/study/slurm/logs" >&2
  "$cradle" slurm status "$W/study" >&2 || true
  exit 1
fi

# The merged results are those of one machine.
diff -r -q -x run.json "$W/one/$SCENARIO" "$W/study/results/$SCENARIO"
echo "identical: every file of $W/study/results/$SCENARIO but run.json equals $W/one/$SCENARIO"

# The merge alone, again, for its memory.
shards=()
for k in $(seq 1 "$TASKS"); do shards+=("$W/study/shards/$k"); done
t0=$(now)
/usr/bin/time -f "%M" -o "$W/merge.rss" "$cradle" merge "${shards[@]}" --out "$W/remerge" > /dev/null
t1=$(now)
diff -r -q -x run.json "$W/one/$SCENARIO" "$W/remerge/$SCENARIO"

cat <<REPORT
$SCENARIO, $TRIALS trials, this machine ($(nproc) cores):
  (a) cradle run --processes 2          ${one} s wall, peak RSS $(( $(cat "$W/one.rss") / 1024 )) MiB (the supervisor and its merge)
  (b) slurm submit --tasks $TASKS           ${cluster} s wall (sbatch to the end of the merge job): $(awk -v a="$one" -v b="$cluster" 'BEGIN { printf "%.3f", b / a }') x (a)
  cradle merge of the $TASKS shards       $(seconds "$t0" "$t1") s wall, peak RSS $(( $(cat "$W/merge.rss") / 1024 )) MiB
  results: trials.csv $(du -h "$W/one/$SCENARIO/trials.csv" | cut -f1), shard records $(du -ch "$W"/study/shards/*/"$SCENARIO"/records.txt | tail -1 | cut -f1)
REPORT
