// Experiment drivers: `revdmp experiment CONFIG [--out DIR]`.
//
// A config (experiment_config.hpp) names a driver (experiment.kind) and the
// models to compare (experiment.models):
//
//   dmp          classic DMP (DmpModel), forward only
//   dmp_naive    the same DMP reversed by negating time (lambda = -1)
//   dmp_pair     the two-primitive practice: a second DMP learned on the
//                time-reversed demonstration (TimeReversed) plays the way back,
//                from wherever the forward one stopped, to the start
//   rdmp_single  reversible DMP, one forcing term (RdmpOptions::forcing_terms = kSingle)
//   rdmp_two     reversible DMP, two forcing terms (kTwo)
//   sd           Sidiropoulos & Doulgeri (ICRA 2021), SdDmpModel
//
// Drivers (each model takes part where it applies; all errors are in % of
// each DOF's demonstrated range, "worst DOF" unless a column says otherwise):
//
//   accuracy        reproduction of every demonstration (forward: dmp, rdmp_*,
//                   sd) and of the time-reversed demonstration starting at rest
//                   at the goal (backward: dmp_naive, dmp_pair, rdmp_*, sd):
//                   RMSE, max and end-point error per DOF.
//   generalisation  new goals: rings at generalisation.ring_radii of the range
//                   around the demonstrated goal and goals scaling the
//                   amplitude by generalisation.amplitude_scales. End-point
//                   error (after settling), deviation from the affinely
//                   transformed demonstration, overshoot beyond its bounding
//                   box, peak-speed ratio.
//   reversibility   reverse at reversibility.fractions of the forward run:
//                   retrace error (max distance of the backward path from the
//                   forward path: geometric and time-matched), final distance
//                   to y0, and how far the path leaves the demonstration's box.
//                   Integrator failures (the naive reversal's divergence) are
//                   recorded as results.
//   perturbation    a push of perturbation.push x range during the forward and
//                   during the backward run: recovery time, peak, RMS and end
//                   deviation from the unpushed run.
//   speed           a smooth lambda(t) that slows, halts, reverses and
//                   resumes (RK4, lambda updated before every step): time-
//                   scaling invariance error against the nominal run at the
//                   accumulated phase time, drift while halted.
//   recovery        the simulated insertion with jams (contact_sim.hpp).
//   figures         the paper's Fig. 1 and 2: the LDE and the stabilised LDE
//                   (g, y0 from [figures]) from a zero-weight RDMP.
//
// Results directory (written into DIR.tmp-<pid>, then renamed to DIR, each file
// with WriteFileAtomically; an interrupted run leaves no DIR):
//   config.toml        the resolved config (every key)
//   provenance.json    git commit and dirty flag, compiler and flags, library
//                      versions, seed, date, run time, command line
//   notes.txt          data notes (skipped sources, repaired glitches)
//   metrics/<kind>.csv per-run rows; metrics/summary.csv aggregated per model
//   trajectories/*.csv paths of the first experiment.trajectories demonstrations
// Metric, trajectory, notes and config files hold no timestamps: re-running a
// config gives identical bytes.
#pragma once

#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "revdmp/demonstration.hpp"
#include "revdmp/experiments/experiment_config.hpp"

namespace revdmp {

/// A CSV table: a header and rows of preformatted cells.
struct Table {
  std::string name;
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  /// Throws std::logic_error if the row's size differs from the header's.
  void Add(std::vector<std::string> row);
  std::string ToCsv() const;
};

/// Number formatting of every metric file: %.6g, "nan", "inf", "-inf".
std::string Num(double v);

struct ExperimentOutput {
  std::vector<Table> metrics;       // metrics/<name>.csv
  Table summary;                    // metrics/summary.csv (and the sweep's rows)
  std::vector<Table> trajectories;  // trajectories/<name>.csv
  std::vector<std::string> notes;   // notes.txt
};

/// One demonstration of the experiment's data.
struct DemoItem {
  std::string name;  // "lasa/Angle.mat#0": relative to its data.paths entry, independent of where the data lives
  Demonstration demo;
  std::vector<std::string> notes;  // glitch handling
};

/// An experiment kind (experiment.kind): a plugin. `params` are the keys of
/// its own config section ([name]: each ParamSpec's key without the section),
/// added to the schema; `run` gets the resolved config and the loaded data
/// (empty if !needs_data) and returns the metric tables. A kind checks its
/// parameters in `run` (or `check`, called before the data is loaded) and
/// throws InputError naming the key. docs/extending.md shows how to add one.
/// What a kind's run gets besides the config and the data.
struct ExperimentContext {
  int jobs = 1;            // threads
  std::string config_dir;  // relative paths of the config (scenes, files) resolve against it
};

struct ExperimentKind {
  std::string name;
  std::string description;
  std::vector<ParamSpec> params;  // keys relative to the section, e.g. "push"
  bool needs_data = true;
  std::function<void(const ParamSet&)> check;  // optional
  std::function<ExperimentOutput(const ParamSet&, const std::vector<DemoItem>&, const ExperimentContext&)> run;
  /// Libraries the kind uses beyond the framework's (name, version): added to
  /// provenance.json's "libraries" (optional; e.g. recovery_mujoco's MuJoCo).
  std::function<std::vector<std::pair<std::string, std::string>>()> libraries;
  /// Takes the demonstrations with an orientation (columns qw,qx,qy,qz or
  /// rx,ry,rz: poses, for the pose models) instead of the position-only
  /// ones; the others are skipped with a note.
  bool poses = false;
};

/// Adds a kind; throws std::invalid_argument if the name is taken, it has
/// no `run`, or one of its keys is malformed.
void RegisterExperimentKind(ExperimentKind kind);
/// Every kind, the built-in ones first.
std::vector<const ExperimentKind*> RegisteredExperimentKinds();
/// Throws InputError listing the registered kinds.
const ExperimentKind& FindExperimentKind(const std::string& name);

/// Runs the driver named by params["experiment.kind"] on `jobs` threads.
/// Relative data paths resolve against `config_dir`. Throws InputError for a
/// bad config (naming the key), never for a numerical failure of a model
/// (that is a row with a status).
ExperimentOutput RunExperimentKind(const ParamSet& params, const std::string& config_dir, int jobs);

/// Provenance as JSON text (pretty-printed); "libraries" includes those of
/// the kind named by params["experiment.kind"] (ExperimentKind::libraries).
std::string ProvenanceJson(const ParamSet& params, const std::string& config_path, int jobs, double run_time_s,
                           const std::string& command_line);

/// Runs a config (which must have no [sweep]) and writes the results
/// directory. `data_override`, if non-empty, replaces data.paths;
/// `overrides` are applied with ApplyOverride. Returns 0.
int RunExperimentCommand(const std::string& config_path, const std::string& out_dir, int jobs,
                         const std::vector<std::string>& data_override, const std::string& command_line,
                         const std::vector<std::string>& overrides = {});

/// Makes a directory and its parents (mkdir -p). Throws InputError.
void MakeDirectories(const std::string& path);

/// Checks, before any work, that results can be written into `dir` (created
/// if missing): a probe file is written atomically (temporary file, fsync,
/// rename) and removed, and the file system must have `needed_bytes` free
/// (statvfs f_bavail; the environment variable REVDMP_FAULT_FREE_BYTES, a
/// test hook, replaces what statvfs reports). Throws InputError naming the
/// directory and the cause (read-only, permission denied, only N MB free).
void CheckOutputDirectory(const std::string& dir, unsigned long long needed_bytes);

/// Removes a directory tree (best effort; used for replaced results).
void RemoveTree(const std::string& path);

}  // namespace revdmp
