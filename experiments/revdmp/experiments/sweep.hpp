// Parameter sweeps: `revdmp sweep CONFIG [--jobs N] [--out DIR] [--resume]
// [--shard i/n]` and `revdmp sweep merge DIR... --out DIR`.
//
// The [sweep] table of a config (experiment_config.hpp) spans a grid of
// points (the Cartesian product of its axes, last key varying fastest); each
// point is the config with those values, run by its driver on one thread.
//
// Sweep directory:
//   config.toml        the resolved config, [sweep] as explicit lists
//   sweep.json         manifest: config hash, point count, axes (no dates)
//   provenance.json    as for an experiment, plus shard and resume counts
//   points/pNNNNNN.csv one file per finished point, written atomically
//                      (temporary file, fsync, rename): the point's summary
//                      rows, prefixed by the point id and its swept values
//   sweep.csv          every point's rows in point order, written once all
//                      points are present (the merge of points/)
//
// Kill and resume: a point's file exists only once the point is complete, so
// a sweep killed at any moment loses at most the points in progress;
// `--resume` checks that the directory holds the same config (hash), removes
// stale temporary files (in the directory and in points/) and runs only the
// missing points. No point is lost or duplicated: the merge keys rows by point
// id. sweep.json is written first, so a run killed before it leaves only
// temporary files, which --resume accepts as a fresh directory. (Two sweeps
// into one directory at the same time are not supported.)
//
// Before any work the directory is probed (a file written atomically and
// removed) and must have 1 MB + 8 KB per point free: a read-only, unwritable
// or full output directory is an error before the first point. A disk that
// fills during the sweep fails the point being written (its temporary file is
// removed), stops the sweep with the cause, and --resume completes it.
//
// Shards: `--shard i/n` (0 <= i < n) runs the points whose index is i modulo
// n. `revdmp sweep merge A B ... --out C` combines shard directories of the
// same config into C (points/ and sweep.csv) after checking that they agree on
// the config, that no point differs between two directories, and that every
// point is present: C/sweep.csv equals the unsharded run's sweep.csv byte for
// byte.
//
// Slurm: `--slurm N` (slurm.hpp) runs the shards as an array job into one
// directory. Its tasks run with `slurm_task`: the submitter has prepared the
// directory (manifest, config, points/), so a task only checks it, leaves the
// other tasks' temporary files alone, writes its provenance (with host and
// Slurm job and task ids) to slurm/shard-I.json, and does not merge (the merge
// job does).
//
// Fault injection for the tests: REVDMP_FAULT_SWEEP_FAIL_POINT=K makes point K
// fail (as a driver error would: the run stops with an error naming it), and
// REVDMP_FAULT_SWEEP_POINT_DELAY_MS=M sleeps M ms before each point (to catch a
// run part-way).
//
// Progress: a bar with the ETA on stderr, only when stderr is a terminal.
#pragma once

#include <string>
#include <vector>

#include "revdmp/experiments/experiment_config.hpp"

namespace revdmp {

struct SweepOptions {
  std::string config;
  std::string out;  // default results/<name>-sweep
  int jobs = 1;
  bool resume = false;
  int shard_index = 0, shard_count = 1;
  std::vector<std::string> data_override;  // replaces data.paths (relative to the working directory)
  std::vector<std::string> overrides;      // section.key=value, applied with ApplyOverride (part of the config's hash)
  std::string command_line;
  bool slurm_task = false;  // a task of a `--slurm` array job (see above)
};

/// A sweep's config loaded and checked (data override applied, every point's
/// values valid), with its output directory, resolved TOML and hash.
struct SweepPlan {
  ExperimentConfig cfg;
  std::string out, name, resolved, hash;
  std::size_t total = 0;
};

/// Loads and checks the config of `options`. Throws InputError.
SweepPlan PlanSweep(const SweepOptions& options);

/// Makes plan.out a sweep directory of plan's config: refuses a directory of
/// another config (or any sweep without `resume`) or one holding other files
/// (except `allowed_subdir`), checks that it is writable and has room, removes
/// stale temporary files and writes sweep.json, config.toml and points/.
void PrepareSweepDirectory(const SweepPlan& plan, bool resume, const std::string& allowed_subdir = "");

/// Which of the `total` points have their file in dir/points.
std::vector<bool> SweepPointsPresent(const std::string& dir, std::size_t total);

/// provenance.json of a run of `options` (experiment provenance plus the sweep's
/// hash, points, shard, resumed and run counts).
std::string SweepProvenanceJson(const SweepPlan& plan, const SweepOptions& options, double run_time_s,
                                std::size_t resumed, std::size_t run_now);

/// Writes dir/sweep.csv from dir/points. Throws InputError if a point is missing.
void MergeSweepDirectory(const std::string& dir, std::size_t total);

/// Parses "i/n" with 0 <= i < n. Throws InputError naming the flag.
void ParseShard(const std::string& text, int* index, int* count);

/// "p000007".
std::string SweepPointId(std::size_t index);

/// Runs (or resumes) a sweep. Returns 0 when this shard's points are all done.
int RunSweepCommand(const SweepOptions& options);

/// Merges sweep directories into `out`. Throws InputError on disagreement or
/// a missing point.
int MergeSweepCommand(const std::vector<std::string>& dirs, const std::string& out);

}  // namespace revdmp
