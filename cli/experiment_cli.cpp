// Experiment and sweep subcommands (experiments/revdmp/experiments/experiment_cli.hpp):
//   revdmp experiment CONFIG [--out DIR] [--jobs N] [--data PATH...]
//   revdmp sweep CONFIG [--out DIR] [--jobs N] [--resume] [--shard i/n] [--data PATH...]
//   revdmp sweep CONFIG --out DIR --slurm N [--slurm-option OPT]... [--wait] [--dry-run]
//   revdmp sweep merge DIR... --out DIR
//   revdmp sweep status DIR
#include "experiment_cli.hpp"

#include <memory>
#include <thread>

#include "revdmp/experiments/experiment.hpp"
#include "revdmp/experiments/slurm.hpp"
#include "revdmp/experiments/sweep.hpp"
#include "revdmp/error.hpp"

namespace revdmp {

namespace {

struct ExperimentFlags {
  std::string config, out;
  int jobs = 0;
  std::vector<std::string> data, set;
};

struct SweepFlags {
  std::string config, out, shard = "0/1";
  int jobs = 0;
  bool resume = false;
  std::vector<std::string> data, set;
  std::vector<std::string> merge_dirs;
  std::string merge_out;
  int slurm = 0;  // 0: run here
  std::vector<std::string> slurm_options;
  bool wait = false, dry_run = false, slurm_task = false, slurm_merge = false;
  std::string status_dir;
};

int DefaultJobs(int jobs) {
  if (jobs > 0) return jobs;
  const unsigned n = std::thread::hardware_concurrency();
  return n > 0 ? static_cast<int>(n) : 1;
}

std::string CommandLine(const CLI::App& app) {
  // CLI11 keeps no argv; name the subcommand and its parsed options.
  std::string s = "revdmp";
  for (const CLI::App* sub : app.get_subcommands()) {
    s += " " + sub->get_name();
    for (const CLI::App* sub2 : sub->get_subcommands()) s += " " + sub2->get_name();
  }
  return s;
}

}  // namespace

void AddExperimentCommands(CLI::App& app, SubcommandHooks* hooks) {
  auto ef = std::make_shared<ExperimentFlags>();
  CLI::App* exp = app.add_subcommand("experiment", "Run an experiment config (experiments/configs/*.toml) into a results directory");
  exp->add_option("config", ef->config, "Experiment config (TOML)")->required();
  exp->add_option("-o,--out", ef->out, "Results directory (default: results/<name>)");
  exp->add_option("-j,--jobs", ef->jobs, "Threads (default: all cores)")->check(CLI::NonNegativeNumber);
  exp->add_option("--data", ef->data, "Data files or directories replacing the config's data.paths");
  exp->add_option("--set", ef->set, "Override a config value: section.key=value (repeatable; recorded in the "
                  "resolved config.toml), e.g. --set recovery.trials=20 --set experiment.models=rdmp_two,sd");

  auto sf = std::make_shared<SweepFlags>();
  CLI::App* sweep = app.add_subcommand("sweep", "Run a config's [sweep] grid: resumable, shardable, one file per point");
  sweep->add_option("config", sf->config, "Sweep config (TOML with a [sweep] table)");
  sweep->add_option("-o,--out", sf->out, "Sweep directory (default: results/<name>-sweep)");
  sweep->add_option("-j,--jobs", sf->jobs, "Points run in parallel (default: all cores)")->check(CLI::NonNegativeNumber);
  sweep->add_flag("--resume", sf->resume, "Continue a killed sweep in --out (same config), running only the missing points");
  sweep->add_option("--shard", sf->shard, "Run shard i of n (0 <= i < n): the points with index i mod n")->capture_default_str();
  sweep->add_option("--data", sf->data, "Data files or directories replacing the config's data.paths");
  sweep->add_option("--set", sf->set, "Override a config value: section.key=value (repeatable; in the resolved "
                    "config.toml and its hash: --resume needs the same values), e.g. --set recovery_mujoco.trials=24");
  sweep->add_option("--slurm", sf->slurm,
                    "Run on Slurm as an array job of N tasks (shard i/N each) plus a merge job; on a part-way --out, "
                    "submit only the missing shards (docs/cluster.md)");
  sweep->add_option("--slurm-option", sf->slurm_options,
                    "With --slurm: an sbatch option, passed through (repeatable; write --slurm-option=--time=2:00:00)")
      ->allow_extra_args(false);
  sweep->add_flag("--wait", sf->wait, "With --slurm: wait for the merge job; non-zero if a task or the merge failed");
  sweep->add_flag("--dry-run", sf->dry_run, "With --slurm: write the batch scripts into DIR/slurm/ without submitting");
  // Used by the scripts --slurm writes (slurm.hpp), not by hand.
  sweep->add_flag("--slurm-task", sf->slurm_task, "(internal: an array task of --slurm)")->group("");
  sweep->add_flag("--slurm-merge", sf->slurm_merge, "(internal: the merge job of --slurm)")->group("");
  CLI::App* status = sweep->add_subcommand("status", "Points done per shard and the Slurm state of a --slurm sweep");
  status->add_option("dir", sf->status_dir, "Sweep directory")->required();
  CLI::App* merge = sweep->add_subcommand("merge", "Combine sweep (shard) directories of one config into --out");
  merge->add_option("dirs", sf->merge_dirs, "Sweep directories")->required();
  merge->add_option("-o,--out", sf->merge_out, "Merged sweep directory")->required();

  // The merge entry comes first: `sweep` is parsed as well when `sweep merge` is.
  hooks->commands.emplace_back(merge, [sf] { return MergeSweepCommand(sf->merge_dirs, sf->merge_out); });
  hooks->commands.emplace_back(status, [sf] { return SlurmSweepStatus(sf->status_dir); });
  hooks->commands.emplace_back(exp, [ef, &app] {
    std::string cmd = CommandLine(app) + " " + ef->config;
    for (const auto& a : ef->set) cmd += " --set " + a;
    return RunExperimentCommand(ef->config, ef->out, DefaultJobs(ef->jobs), ef->data, cmd, ef->set);
  });
  hooks->commands.emplace_back(sweep, [sf, sweep, &app] {
    if (sf->config.empty()) throw InputError("sweep: a CONFIG is required (or `revdmp sweep merge DIR... --out DIR`)");
    SweepOptions o;
    o.config = sf->config;
    o.out = sf->out;
    o.jobs = DefaultJobs(sf->jobs);
    o.resume = sf->resume;
    ParseShard(sf->shard, &o.shard_index, &o.shard_count);
    o.data_override = sf->data;
    o.overrides = sf->set;
    o.command_line = CommandLine(app) + " " + sf->config + (sf->resume ? " --resume" : "") + " --shard " + sf->shard;
    for (const auto& a : sf->set) o.command_line += " --set " + a;
    const bool slurm_only = sf->wait || sf->dry_run || !sf->slurm_options.empty();
    if (sf->slurm == 0 && slurm_only) throw InputError("sweep: --wait, --dry-run and --slurm-option need --slurm N");
    if (sf->slurm != 0 || sweep->count("--slurm") > 0) {
      if (sf->resume || sf->shard != "0/1" || sf->slurm_task || sf->slurm_merge)
        throw InputError("sweep: --slurm N chooses the shards itself and resumes a part-way --out; drop --resume and --shard");
      if (sf->out.empty()) throw InputError("sweep --slurm: --out DIR is required (on a filesystem the nodes share)");
      if (!sf->set.empty())
        throw InputError("sweep --slurm: --set is not passed on to the cluster's tasks; write the values into the config");
      if (sf->jobs > 0)
        throw InputError("sweep --slurm: threads per task come from Slurm; use --slurm-option=--cpus-per-task=K, not --jobs");
      SlurmSweepOptions so;
      so.sweep = o;
      so.sweep.command_line = CommandLine(app) + " " + sf->config + " --slurm " + std::to_string(sf->slurm);
      so.tasks = sf->slurm;
      so.sbatch_options = sf->slurm_options;
      so.wait = sf->wait;
      so.dry_run = sf->dry_run;
      return SubmitSlurmSweep(so);
    }
    if (sf->slurm_merge) {
      o.command_line = CommandLine(app) + " " + sf->config + " --slurm-merge";
      return MergeSlurmSweep(o);
    }
    o.slurm_task = sf->slurm_task;
    if (o.slurm_task) o.command_line += " --slurm-task";
    return RunSweepCommand(o);
  });
}

}  // namespace revdmp
