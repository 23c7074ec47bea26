#!/usr/bin/env bash
# `revdmp sweep --slurm` on a real Slurm: starts a single-node cluster
# (scripts/slurm_local.sh, its own directory and ports), runs the checks below,
# and stops the cluster on exit, also when a check fails. Exit status non-zero
# if any check failed; the last line is "N passed, M failed".
#
# The sweep: experiments/configs/sweep_rdmp_gains.toml with one more basis
# count (6 x 4 = 24 points) on the shipped data (data/*.csv). Result sets are
# compared with `diff -r`, excluding only provenance.json (run times, command
# line, host and job ids: they differ between any two runs) and slurm/ (the
# scripts, logs and job record, which a local run does not have).
set -uo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
REVDMP="${REVDMP_BIN:-$ROOT/build/bin/revdmp}"
[ -x "$REVDMP" ] || { echo "test_slurm: $REVDMP not built" >&2; exit 1; }

T=$(mktemp -d /tmp/revdmp-test-slurm.XXXXXX)
export REVDMP_SLURM_DIR="$T/cluster"
export REVDMP_SLURM_PORT="${REVDMP_SLURM_PORT:-6837}"
cleanup() {
  scripts/slurm_local.sh stop >/dev/null 2>&1 || true
  rm -rf "$T"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

passed=0 failed=0
pass() { echo "PASS: $1"; passed=$((passed + 1)); }
fail() { echo "FAIL: $1"; shift; for f in "$@"; do [ -f "$f" ] && sed 's/^/    | /' "$f" | tail -n 30; done; failed=$((failed + 1)); }

scripts/slurm_local.sh start >"$T/start.out" || { cat "$T/start.out"; echo "0 passed, 1 failed"; exit 1; }
. "$REVDMP_SLURM_DIR/env.sh"
export SLURM_CONF

CFG="$T/sweep.toml"
sed 's/^"rdmp.basis_count" = \[10, 20, 30, 50, 80\]$/"rdmp.basis_count" = [10, 15, 20, 30, 50, 80]/' \
  experiments/configs/sweep_rdmp_gains.toml >"$CFG"
grep -q '"rdmp.basis_count" = \[10, 15, 20, 30, 50, 80\]' "$CFG" || { echo "test_slurm: could not derive the 24-point config"; exit 1; }
DATA=(--data "$ROOT/data")
# The highest job id the scheduler knows (a submission adds a higher one; --test-only adds none).
jobs_known() { squeue -h -r --states=all -o %A | sort -n | tail -n 1; }
same_results() { diff -r -x provenance.json -x slurm "$1" "$2" >"$T/diff.out" 2>&1; }

# The reference: the local run on 2 threads.
"$REVDMP" sweep "$CFG" "${DATA[@]}" --out "$T/local" --jobs 2 >"$T/local.out" 2>&1 || { cat "$T/local.out"; exit 1; }
[ "$(ls "$T/local/points" | wc -l)" = 24 ] || { echo "test_slurm: the reference run has not 24 points"; exit 1; }

# 1. 4 array tasks with --wait equal the local run file for file.
if "$REVDMP" sweep "$CFG" "${DATA[@]}" --out "$T/s1" --slurm 4 --wait >"$T/s1.out" 2>&1 &&
   grep -q "tasks 0-3 of 4" "$T/s1.out" && same_results "$T/local" "$T/s1" &&
   [ -s "$T/s1/slurm/shard-3.log" ] && grep -q '"array_task_id": "3"' "$T/s1/provenance.json"; then
  pass "24 points as 4 array tasks with --wait: identical to the local --jobs 2 run, per-task logs, shard provenance"
else
  fail "sweep --slurm 4 --wait vs the local run" "$T/s1.out" "$T/diff.out"
fi

# 2. One task cancelled while running, then the same command again.
export REVDMP_FAULT_SWEEP_POINT_DELAY_MS=400  # 6 points of a task take >= 2.4 s: time to catch it part-way
"$REVDMP" sweep "$CFG" "${DATA[@]}" --out "$T/s2" --slurm 4 --wait >"$T/s2a.out" 2>&1 &
waiter=$!
array="" cancelled=0
for _ in $(seq 1 240); do
  [ -z "$array" ] && array=$(sed -n 's/^submitted array job \([0-9]*\) .*/\1/p' "$T/s2a.out")
  if [ -n "$array" ] && [ "$(squeue -h -j "${array}_1" -o %T 2>/dev/null)" = RUNNING ] &&
     [ -n "$(ls "$T/s2/points" 2>/dev/null | grep -E '^p0000(01|05|09)\.csv$')" ]; then
    scancel "${array}_1" && cancelled=1
    break
  fi
  sleep 0.25
done
wait "$waiter"; rc_a=$?
n_points_after_cancel=$(ls "$T/s2/points" | grep -c '^p.*\.csv$')
"$REVDMP" sweep status "$T/s2" >"$T/s2status.out" 2>&1
unset REVDMP_FAULT_SWEEP_POINT_DELAY_MS
if [ "$cancelled" = 1 ] && [ "$rc_a" -ne 0 ] && grep -q "task ${array}_1 (shard 1/4): CANCELLED; log $T/s2/slurm/shard-1.log" "$T/s2a.out" &&
   [ "$n_points_after_cancel" -lt 24 ] && grep -Eq "^1/4 +6 +[0-5] +${array}_1 +CANCELLED" "$T/s2status.out"; then
  pass "scancel of task ${array}_1 while running: --wait exits $rc_a naming it and its log; status shows it ($n_points_after_cancel/24 points)"
else
  fail "cancelled task reported (cancelled=$cancelled, --wait exit $rc_a, $n_points_after_cancel points)" "$T/s2a.out" "$T/s2status.out"
fi
if "$REVDMP" sweep "$CFG" "${DATA[@]}" --out "$T/s2" --slurm 4 --wait >"$T/s2b.out" 2>&1 &&
   grep -q "tasks 1 of 4" "$T/s2b.out" && same_results "$T/local" "$T/s2" &&
   [ -z "$(find "$T/s2" -name '.*tmp*')" ]; then
  pass "the same command again submits only task 1 and ends with the identical full set"
else
  fail "resubmission after scancel" "$T/s2b.out" "$T/diff.out"
fi

# 3. An injected failing task (point 6 is in shard 2 of 4).
if REVDMP_FAULT_SWEEP_FAIL_POINT=6 "$REVDMP" sweep "$CFG" "${DATA[@]}" --out "$T/s3" --slurm 4 --wait >"$T/s3.out" 2>&1; then
  fail "--wait exited 0 with a failing task" "$T/s3.out"
elif grep -Eq "task [0-9]+_2 \(shard 2/4\): FAILED; log $T/s3/slurm/shard-2.log" "$T/s3.out" &&
     grep -q "injected fault" "$T/s3/slurm/shard-2.log" && [ ! -e "$T/s3/sweep.csv" ]; then
  pass "a failing task: --wait exits non-zero naming the task, its state and its log; no sweep.csv"
else
  fail "failing task report" "$T/s3.out"
fi
if "$REVDMP" sweep "$CFG" "${DATA[@]}" --out "$T/s3" --slurm 4 --wait >"$T/s3b.out" 2>&1 &&
   grep -q "tasks 2 of 4" "$T/s3b.out" && same_results "$T/local" "$T/s3"; then
  pass "after the failure, the same command resubmits only task 2 and ends identical"
else
  fail "resubmission after a failure" "$T/s3b.out" "$T/diff.out"
fi

# 4. Refusals before anything is submitted: nothing queued, nothing written.
refused() {  # name expected-message-regex out-dir command...
  local name=$1 re=$2 dir=$3; shift 3
  local before after
  before=$(jobs_known)
  if "$@" >"$T/refused.out" 2>&1; then fail "$name: exit 0" "$T/refused.out"; return; fi
  after=$(jobs_known)
  if grep -Eq "$re" "$T/refused.out" && [ "$before" = "$after" ] && [ ! -e "$dir/slurm" ]; then
    pass "$name: refused ($(grep -Eo "$re" "$T/refused.out" | head -1)), nothing submitted"
  else
    fail "$name (jobs before $before, after $after)" "$T/refused.out"
  fi
}
refused "a bad sbatch option" "sbatch: error: invalid partition specified: nosuchpartition" "$T/s4" \
  "$REVDMP" sweep "$CFG" "${DATA[@]}" --out "$T/s4" --slurm 4 --slurm-option=--partition=nosuchpartition
refused "an option sbatch cannot parse" "sbatch: error: .*(mem|memory)" "$T/s4" \
  "$REVDMP" sweep "$CFG" "${DATA[@]}" --out "$T/s4" --slurm 4 --slurm-option=--mem=lots
mkdir -p "$T/nobin"
refused "no sbatch on PATH" "no sbatch on PATH" "$T/s4" \
  env PATH="$T/nobin" "$REVDMP" sweep "$CFG" "${DATA[@]}" --out "$T/s4" --slurm 4
refused "N < 1" "the number of array tasks must be >= 1" "$T/s4" \
  "$REVDMP" sweep "$CFG" "${DATA[@]}" --out "$T/s4" --slurm 0
refused "more shards than points" "more array tasks than the sweep's 24 points" "$T/s4" \
  "$REVDMP" sweep "$CFG" "${DATA[@]}" --out "$T/s4" --slurm 25
sed 's/^rtol = 1e-7$/rtol = "tight"/' "$CFG" >"$T/bad.toml"
refused "a config that does not validate" "key 'rollout.rtol' must be a number" "$T/s4" \
  "$REVDMP" sweep "$T/bad.toml" "${DATA[@]}" --out "$T/s4" --slurm 4
touch "$T/afile"
refused "a DIR that cannot be written" "is not a directory|not writable" "$T/afile/s4" \
  "$REVDMP" sweep "$CFG" "${DATA[@]}" --out "$T/afile/s4" --slurm 4

# 5. A finished sweep: the same command submits nothing.
before=$(jobs_known)
if "$REVDMP" sweep "$CFG" "${DATA[@]}" --out "$T/s1" --slurm 4 --wait >"$T/s5.out" 2>&1 &&
   grep -q "nothing to submit" "$T/s5.out" && [ "$(jobs_known)" = "$before" ]; then
  pass "a complete sweep: nothing submitted"
else
  fail "re-run on a complete sweep" "$T/s5.out"
fi

# 6. --dry-run submits nothing; its submit.sh, run by hand, gives the same set.
before=$(jobs_known)
if "$REVDMP" sweep "$CFG" "${DATA[@]}" --out "$T/s6" --slurm 3 --dry-run >"$T/s6.out" 2>&1 &&
   [ "$(jobs_known)" = "$before" ] && bash "$T/s6/slurm/submit.sh" >"$T/s6submit.out" 2>&1; then
  for _ in $(seq 1 240); do [ -e "$T/s6/sweep.csv" ] && break; sleep 0.25; done
  if same_results "$T/local" "$T/s6" && "$REVDMP" sweep status "$T/s6" >"$T/s6status.out" 2>&1 &&
     grep -q "24 of 24 points done; sweep.csv written" "$T/s6status.out"; then
    pass "--dry-run submits nothing; its submit.sh by hand gives the identical set; status reports it complete"
  else
    fail "dry-run scripts submitted by hand" "$T/s6submit.out" "$T/diff.out" "$T/s6status.out"
  fi
else
  fail "--dry-run" "$T/s6.out" "$T/s6submit.out"
fi

echo "$passed passed, $failed failed"
[ "$failed" -eq 0 ]
