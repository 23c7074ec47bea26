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
// Progress: a bar with the ETA on stderr, only when stderr is a terminal.
#pragma once

#include <string>
#include <vector>

namespace revdmp {

struct SweepOptions {
  std::string config;
  std::string out;  // default results/<name>-sweep
  int jobs = 1;
  bool resume = false;
  int shard_index = 0, shard_count = 1;
  std::vector<std::string> data_override;  // replaces data.paths (relative to the working directory)
  std::string command_line;
};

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
