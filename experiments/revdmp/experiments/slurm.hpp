// Sweeps on a Slurm cluster: `revdmp sweep CONFIG --out DIR --slurm N
// [--slurm-option OPT]... [--wait] [--dry-run]` and `revdmp sweep status DIR`
// (docs/cluster.md).
//
// Submission writes DIR/slurm/shard.sh (an array job: task i runs shard i/N of
// the sweep into DIR, `revdmp sweep ... --resume --shard i/N`, with its log in
// DIR/slurm/shard-i.log, appended to on each run), DIR/slurm/merge.sh (merges
// DIR/points into DIR/sweep.csv and the shards' provenance into
// DIR/provenance.json, log DIR/slurm/merge.log) and DIR/slurm/submit.sh (the
// two sbatch calls, for reference or submission by hand), then submits the
// array with `sbatch --parsable` and the merge job with
// `--dependency=afterok:ARRAY --kill-on-invalid-dep=yes`, records both in
// DIR/slurm/jobs.json and prints their ids. User options (--slurm-option, one
// sbatch option each) follow revdmp's on both command lines, so they win.
//
// Resume: on a DIR that is part-way (tasks cancelled, killed, failed, timed
// out), the same command submits only the shards that have points missing
// (--array=1,3) and the merge job; with every point present only the merge
// job; with sweep.csv present nothing. Point files are written atomically and
// keyed by index, so the result is byte for byte that of an uninterrupted run.
// A DIR that jobs recorded in jobs.json are still queued or running for is
// refused (a merge job that can never run because a task of its array failed
// is cancelled instead).
//
// Errors before anything is submitted: N < 1 or more shards than points, a
// config that does not validate, DIR not writable or of another config, no
// sbatch on PATH, jobs of DIR still active, an option sbatch refuses (checked
// with `sbatch --test-only`, its message shown). If the merge submission fails
// after the array was accepted, the array is cancelled: nothing is left queued.
//
// --wait polls squeue (every 2 s, the interval growing to 30 s on long waits;
// sacct when squeue has forgotten a job) until the array's
// tasks and the merge job have ended; it returns 0 only when the merge job
// completed, else 1 naming each failed task or merge with its state and log.
//
// The scheduler's view: squeue (and sacct if accounting is enabled); the
// directory's view: the point files. status prints both.
#pragma once

#include <string>
#include <vector>

#include "revdmp/experiments/sweep.hpp"

namespace revdmp {

struct SlurmSweepOptions {
  SweepOptions sweep;  // config, out (required), data_override, command_line
  int tasks = 0;       // N: array tasks = shards
  std::vector<std::string> sbatch_options;
  bool wait = false;
  bool dry_run = false;
  double poll_seconds = 2.0;
  std::string executable;  // the revdmp the scripts run; default: this process's (/proc/self/exe)
};

/// Writes the scripts and submits what DIR is missing (see above). Returns the
/// exit status: 0 when submitted (or, with wait, when the merge completed).
int SubmitSlurmSweep(const SlurmSweepOptions& options);

/// The merge job: checks that every point is present, writes DIR/sweep.csv and
/// DIR/provenance.json (this run's provenance, with the shards' provenance
/// from DIR/slurm/shard-*.json under "slurm"). Returns 0.
int MergeSlurmSweep(const SweepOptions& options);

/// `revdmp sweep status DIR`: points done / total per shard, the Slurm state of
/// each shard's latest task if the scheduler still knows it, failed tasks with
/// their logs. Returns 0.
int SlurmSweepStatus(const std::string& dir);

/// The full path of `program` found on PATH (as execvp would), or "".
std::string FindOnPath(const std::string& program);

}  // namespace revdmp
