// Sweeps on Slurm: scripts, submission, waiting, status, merge. See slurm.hpp.
#include "revdmp/experiments/slurm.hpp"

#include <dirent.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <thread>

#include "revdmp/error.hpp"
#include "revdmp/experiments/experiment.hpp"
#include "revdmp/io/demo_io.hpp"

namespace revdmp {

namespace {

bool FileExists(const std::string& p) {
  struct stat st {};
  return stat(p.c_str(), &st) == 0;
}

std::string ReadFileOr(const std::string& path, const std::string& fallback) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return fallback;
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string Cwd() {
  char b[4096];
  return getcwd(b, sizeof b) ? std::string(b) : std::string(".");
}

std::string Absolute(const std::string& p) { return !p.empty() && p[0] == '/' ? p : Cwd() + "/" + p; }

// This process's executable (the revdmp the scripts run).
std::string SelfExecutable() {
  char b[4096];
  const ssize_t k = readlink("/proc/self/exe", b, sizeof b - 1);
  if (k <= 0) throw InputError("cannot determine the revdmp executable (/proc/self/exe)");
  return std::string(b, static_cast<size_t>(k));
}

std::string Trim(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == '\r' || s.back() == ' ')) s.pop_back();
  size_t i = 0;
  while (i < s.size() && (s[i] == ' ' || s[i] == '\n')) ++i;
  return s.substr(i);
}

// 'text' for sh, with embedded single quotes escaped.
std::string ShellQuote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

std::string Join(const std::vector<std::string>& v, const std::string& sep) {
  std::string s;
  for (size_t i = 0; i < v.size(); ++i) s += (i ? sep : "") + v[i];
  return s;
}

struct ProcessResult {
  int code = -1;  // exit status; -1 if it could not be started or was killed
  std::string out, err;
};

// Runs argv (no shell) with stdout and stderr captured through temporary files.
ProcessResult RunProcess(const std::vector<std::string>& argv) {
  ProcessResult r;
  char out_t[] = "/tmp/revdmp-slurm-out-XXXXXX", err_t[] = "/tmp/revdmp-slurm-err-XXXXXX";
  const int fo = mkstemp(out_t), fe = mkstemp(err_t);
  if (fo < 0 || fe < 0) {
    if (fo >= 0) close(fo), unlink(out_t);
    if (fe >= 0) close(fe), unlink(err_t);
    r.err = "cannot create temporary files in /tmp";
    return r;
  }
  std::fflush(stdout);
  std::fflush(stderr);
  const pid_t pid = fork();
  if (pid == 0) {
    const int devnull = open("/dev/null", O_RDONLY);
    if (devnull >= 0) dup2(devnull, 0);
    dup2(fo, 1);
    dup2(fe, 2);
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    execvp(args[0], args.data());
    std::fprintf(stderr, "cannot run %s: %s\n", args[0], std::strerror(errno));
    _exit(127);
  }
  int status = 0;
  if (pid > 0) {
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  } else {
    r.err = std::string("fork failed: ") + std::strerror(errno);
  }
  close(fo);
  close(fe);
  r.out = ReadFileOr(out_t, "");
  r.err += ReadFileOr(err_t, "");
  unlink(out_t);
  unlink(err_t);
  return r;
}

// One submission recorded in DIR/slurm/jobs.json.
struct Submission {
  std::string array_job;  // empty when only the merge job was submitted
  std::vector<int> tasks;
  int shard_count = 0;
  std::string merge_job;
};

std::vector<Submission> ReadJobs(const std::string& out) {
  std::vector<Submission> subs;
  const std::string path = out + "/slurm/jobs.json";
  if (!FileExists(path)) return subs;
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(ReadFileOr(path, ""));
    for (const auto& s : j.at("submissions")) {
      Submission x;
      x.array_job = s.value("array_job", "");
      x.tasks = s.value("tasks", std::vector<int>{});
      x.shard_count = s.value("shard_count", 0);
      x.merge_job = s.value("merge_job", "");
      subs.push_back(x);
    }
  } catch (const nlohmann::json::exception& e) {
    throw InputError(path + ": not a revdmp job record: " + e.what());
  }
  return subs;
}

void WriteJobs(const std::string& out, const std::vector<Submission>& subs) {
  nlohmann::ordered_json list = nlohmann::ordered_json::array();
  for (const auto& s : subs)
    list.push_back({{"array_job", s.array_job}, {"tasks", s.tasks}, {"shard_count", s.shard_count}, {"merge_job", s.merge_job}});
  nlohmann::ordered_json j;
  j["format"] = "revdmp-slurm-jobs";
  j["submissions"] = list;
  WriteFileAtomically(out + "/slurm/jobs.json", j.dump(2) + "\n");
}

std::string TaskId(const std::string& array_job, int task) { return array_job + "_" + std::to_string(task); }

struct JobState {
  std::string state;   // COMPLETED, RUNNING, ...; empty if the scheduler does not know the job
  std::string reason;  // squeue's reason (PENDING: Dependency, DependencyNeverSatisfied, ...)
};

bool IsActive(const std::string& s) {
  static const std::set<std::string> active = {"PENDING",   "RUNNING",  "CONFIGURING", "COMPLETING", "SUSPENDED",
                                               "REQUEUED",  "REQUEUE_FED", "REQUEUE_HOLD", "RESIZING", "SIGNALING",
                                               "STAGE_OUT", "STOPPED",  "RESV_DEL_HOLD", "SPECIAL_EXIT"};
  return active.count(s) > 0;
}

// "12_[1,3-5%2]" -> 12_1, 12_3, 12_4, 12_5 (squeue's form of pending array tasks).
std::vector<std::string> ExpandArrayId(const std::string& id) {
  const auto lb = id.find("_[");
  if (lb == std::string::npos) return {id};
  const std::string base = id.substr(0, lb);
  std::string spec = id.substr(lb + 2);
  spec = spec.substr(0, spec.find(']'));
  spec = spec.substr(0, spec.find('%'));
  std::vector<std::string> ids;
  std::stringstream ss(spec);
  std::string part;
  while (std::getline(ss, part, ',')) {
    const auto dash = part.find('-');
    const int a = std::atoi(part.c_str()), b = dash == std::string::npos ? a : std::atoi(part.c_str() + dash + 1);
    for (int t = a; t <= b && t - a < 1000000; ++t) ids.push_back(base + "_" + std::to_string(t));
  }
  return ids;
}

// The scheduler's state of the jobs (and array tasks, "A_i") in `ids`: squeue,
// which knows jobs until MinJobAge after they end, then sacct (if accounting
// is enabled) for the rest.
std::map<std::string, JobState> QueryStates(const std::set<std::string>& ids) {
  std::map<std::string, JobState> m;
  if (ids.empty()) return m;
  std::set<std::string> bases;
  for (const auto& id : ids) bases.insert(id.substr(0, id.find('_')));
  const std::string squeue = FindOnPath("squeue");
  if (!squeue.empty()) {
    // This user's jobs, filtered here (squeue -j fails on a job id it no longer knows).
    const ProcessResult r = RunProcess({squeue, "--me", "-h", "-r", "--states=all", "-o", "%i|%T|%r"});
    if (r.code == 0) {
      std::stringstream ss(r.out);
      std::string line;
      while (std::getline(ss, line)) {
        const auto a = line.find('|'), b = line.find('|', a + 1);
        if (a == std::string::npos || b == std::string::npos) continue;
        for (const auto& id : ExpandArrayId(Trim(line.substr(0, a))))
          if (ids.count(id)) m[id] = {Trim(line.substr(a + 1, b - a - 1)), Trim(line.substr(b + 1))};
      }
    }
  }
  if (m.size() < ids.size()) {
    const std::string sacct = FindOnPath("sacct");
    if (!sacct.empty()) {
      std::vector<std::string> b(bases.begin(), bases.end());
      const ProcessResult r = RunProcess({sacct, "-n", "-P", "-X", "-j", Join(b, ","), "-o", "JobID,State"});
      if (r.code == 0) {
        std::stringstream ss(r.out);
        std::string line;
        while (std::getline(ss, line)) {
          const auto a = line.find('|');
          if (a == std::string::npos) continue;
          std::string state = Trim(line.substr(a + 1));
          state = state.substr(0, state.find(' '));  // "CANCELLED by 0"
          for (const auto& id : ExpandArrayId(Trim(line.substr(0, a))))
            if (ids.count(id) && !m.count(id)) m[id] = {state, ""};
        }
      }
    }
  }
  return m;
}

std::string ShardLog(const std::string& out, int shard) { return out + "/slurm/shard-" + std::to_string(shard) + ".log"; }

// The last `n` lines of a log file, indented, for error messages.
std::string LogTail(const std::string& path, int n) {
  const std::string text = ReadFileOr(path, "");
  if (text.empty()) return "";
  std::vector<std::string> lines;
  std::stringstream ss(text);
  std::string line;
  while (std::getline(ss, line)) lines.push_back(line);
  std::string s;
  for (size_t i = lines.size() > static_cast<size_t>(n) ? lines.size() - static_cast<size_t>(n) : 0; i < lines.size(); ++i)
    s += "      | " + lines[i] + "\n";
  return s;
}

// Refuses to submit while jobs recorded for `out` are queued or running; a
// merge job that can never run (a task of its array failed) is cancelled.
void CheckNoActiveJobs(const std::string& out, const std::vector<Submission>& subs) {
  std::set<std::string> ids;
  for (const auto& s : subs) {
    for (int t : s.tasks) ids.insert(TaskId(s.array_job, t));
    if (!s.merge_job.empty()) ids.insert(s.merge_job);
  }
  const auto states = QueryStates(ids);
  std::vector<std::string> active;
  for (const auto& s : subs) {
    bool tasks_active = false;
    for (int t : s.tasks) {
      auto it = states.find(TaskId(s.array_job, t));
      if (it != states.end() && IsActive(it->second.state)) {
        tasks_active = true;
        active.push_back(it->first + " " + it->second.state);
      }
    }
    auto it = states.find(s.merge_job);
    if (it == states.end() || !IsActive(it->second.state)) continue;
    if (!tasks_active && it->second.state == "PENDING" && it->second.reason == "DependencyNeverSatisfied") {
      const std::string scancel = FindOnPath("scancel");
      if (!scancel.empty() && RunProcess({scancel, s.merge_job}).code == 0) {
        std::printf("cancelled merge job %s: its dependency can never be satisfied (a task of array job %s failed)\n",
                    s.merge_job.c_str(), s.array_job.c_str());
        continue;
      }
    }
    active.push_back(s.merge_job + " (merge) " + it->second.state);
  }
  if (!active.empty())
    throw InputError("jobs of the sweep in '" + out + "' are still queued or running (" + Join(active, ", ") +
                     "); wait for them (`revdmp sweep status " + out + "`) or scancel them, then run this again");
}

// Our sbatch options, then the user's (which therefore win).
std::vector<std::string> SbatchArgs(const std::vector<std::string>& ours, const std::vector<std::string>& user) {
  std::vector<std::string> v = ours;
  v.insert(v.end(), user.begin(), user.end());
  return v;
}

std::string ParseJobId(const std::string& parsable) {
  std::string id = Trim(parsable);
  id = id.substr(0, id.find(';'));
  if (id.empty() || id.find_first_not_of("0123456789") != std::string::npos) return "";
  return id;
}

std::string ArraySpec(const std::vector<int>& tasks) {
  // Consecutive runs as ranges: 0-3, or 1,3,5-7.
  std::string s;
  for (size_t i = 0; i < tasks.size();) {
    size_t j = i;
    while (j + 1 < tasks.size() && tasks[j + 1] == tasks[j] + 1) ++j;
    s += (s.empty() ? "" : ",") + std::to_string(tasks[i]) + (j > i ? "-" + std::to_string(tasks[j]) : "");
    i = j + 1;
  }
  return s;
}

std::string SweepArgs(const std::string& exe, const std::string& config, const std::string& out,
                      const std::vector<std::string>& data) {
  std::string s = "exec " + ShellQuote(exe) + " sweep " + ShellQuote(config) + " --out " + ShellQuote(out);
  for (const auto& d : data) s += " --data " + ShellQuote(d);
  return s;
}

bool IsFailedState(const std::string& s) { return !s.empty() && s != "COMPLETED" && !IsActive(s); }

// --wait: polls until the tasks of `sub` and its merge job have ended.
int WaitForSubmission(const std::string& out, const Submission& sub, double poll_seconds) {
  std::set<std::string> ids;
  for (int t : sub.tasks) ids.insert(TaskId(sub.array_job, t));
  ids.insert(sub.merge_job);
  std::map<std::string, JobState> last;
  int unknown_polls = 0;
  const auto t0 = std::chrono::steady_clock::now();
  // The poll interval grows with the time waited (up to 30 s), to spare the controller on long sweeps.
  auto pause = [&] {
    const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::this_thread::sleep_for(std::chrono::duration<double>(std::min(30.0, poll_seconds * (1.0 + waited / 60.0))));
  };
  for (;;) {
    auto states = QueryStates(ids);
    bool tasks_active = false, any_unknown = false;
    for (int t : sub.tasks) {
      auto it = states.find(TaskId(sub.array_job, t));
      if (it == states.end()) any_unknown = true;
      else if (IsActive(it->second.state)) tasks_active = true;
    }
    for (auto& [id, st] : states) last[id] = st;
    auto m = states.find(sub.merge_job);
    const bool merge_known = m != states.end();
    if (!merge_known) any_unknown = true;
    // Unknown to the scheduler (forgotten, or not yet visible right after submission): retry a few times.
    if (any_unknown && ++unknown_polls < 5) {
      pause();
      continue;
    }
    const bool merge_active = merge_known && IsActive(m->second.state);
    if (!tasks_active && merge_active && m->second.state == "PENDING" && m->second.reason == "DependencyNeverSatisfied") {
      if (const std::string scancel = FindOnPath("scancel"); !scancel.empty()) RunProcess({scancel, sub.merge_job});
      last[sub.merge_job] = {"CANCELLED", "DependencyNeverSatisfied"};
      break;
    }
    if (!tasks_active && !merge_active) break;
    pause();
  }
  const std::string merge_state = last.count(sub.merge_job) ? last[sub.merge_job].state : "";
  if (merge_state == "COMPLETED" && FileExists(out + "/sweep.csv")) {
    std::printf("sweep done: merge job %s completed -> %s/sweep.csv\n", sub.merge_job.c_str(), out.c_str());
    return 0;
  }
  if (merge_state.empty() && FileExists(out + "/sweep.csv")) {
    std::printf("sweep done: %s/sweep.csv (merge job %s no longer known to the scheduler)\n", out.c_str(), sub.merge_job.c_str());
    return 0;
  }
  std::string msg = "sweep in '" + out + "' did not complete:\n";
  bool task_failed = false;
  for (int t : sub.tasks) {
    const std::string id = TaskId(sub.array_job, t);
    const std::string st = last.count(id) ? last[id].state : "";
    if (st == "COMPLETED") continue;
    task_failed = true;
    const std::string log = ShardLog(out, t);
    msg += "  task " + id + " (shard " + std::to_string(t) + "/" + std::to_string(sub.shard_count) +
           "): " + (st.empty() ? "unknown to the scheduler" : st) + "; log " + log + "\n" + LogTail(log, 3);
  }
  if (!task_failed) {
    const std::string log = out + "/slurm/merge.log";
    msg += "  merge job " + sub.merge_job + ": " + (merge_state.empty() ? "unknown to the scheduler" : merge_state) + "; log " +
           log + "\n" + LogTail(log, 3);
  } else {
    msg += "  merge job " + sub.merge_job + ": " + (merge_state.empty() ? "unknown to the scheduler" : merge_state) +
           " (it runs only after every task completed)\n";
  }
  msg += "run the same command again to submit only what is missing";
  std::fprintf(stderr, "revdmp: %s\n", msg.c_str());
  return 1;
}

}  // namespace

std::string FindOnPath(const std::string& program) {
  if (program.find('/') != std::string::npos) return access(program.c_str(), X_OK) == 0 ? program : "";
  const char* path = std::getenv("PATH");
  std::stringstream ss(path ? path : "/usr/bin:/bin");
  std::string dir;
  while (std::getline(ss, dir, ':')) {
    const std::string p = (dir.empty() ? "." : dir) + "/" + program;
    struct stat st {};
    if (stat(p.c_str(), &st) == 0 && S_ISREG(st.st_mode) && access(p.c_str(), X_OK) == 0) return p;
  }
  return "";
}

int SubmitSlurmSweep(const SlurmSweepOptions& opt) {
  if (opt.tasks < 1) throw InputError("--slurm " + std::to_string(opt.tasks) + ": the number of array tasks must be >= 1");
  // Options revdmp sets itself: another value would break the shard <-> task mapping or the merge's dependency.
  for (const auto& o : opt.sbatch_options) {
    const std::string name = o.substr(0, o.find('='));
    if (name == "--array" || name == "--dependency" || name == "--wrap" || name == "--parsable" || name == "--test-only" ||
        o.rfind("-a", 0) == 0 || o.rfind("-d", 0) == 0)
      throw InputError("--slurm-option " + o + ": revdmp sets " + (name.size() > 2 ? name : o.substr(0, 2)) +
                       " itself (the array is one task per shard, N = --slurm; the merge job depends on it)");
  }
  SweepOptions so = opt.sweep;
  so.config = Absolute(so.config);
  for (auto& d : so.data_override) d = Absolute(d);
  SweepPlan plan = PlanSweep(so);  // throws for a config that does not validate
  if (static_cast<std::size_t>(opt.tasks) > plan.total)
    throw InputError("--slurm " + std::to_string(opt.tasks) + ": more array tasks than the sweep's " +
                     std::to_string(plan.total) + " points");
  plan.out = Absolute(plan.out);
  const std::string& out = plan.out;
  const int n = opt.tasks;

  std::string sbatch;
  std::vector<Submission> subs = ReadJobs(out);
  if (!opt.dry_run) {
    sbatch = FindOnPath("sbatch");
    if (sbatch.empty())
      throw InputError("--slurm: no sbatch on PATH (is this a Slurm login node? use --dry-run to only write the scripts)");
  }
  // Also for --dry-run: preparing DIR removes temporary files, which would be those of running tasks.
  if (!subs.empty() && (!opt.dry_run || !FindOnPath("squeue").empty())) CheckNoActiveJobs(out, subs);

  // Which shards have points missing (of what the directory holds now).
  std::vector<int> missing;
  bool merged = false;
  if (FileExists(out + "/sweep.json")) {
    const std::vector<bool> present = SweepPointsPresent(out, plan.total);
    for (int s = 0; s < n; ++s)
      for (std::size_t i = static_cast<std::size_t>(s); i < plan.total; i += static_cast<std::size_t>(n))
        if (!present[i]) {
          missing.push_back(s);
          break;
        }
    merged = missing.empty() && FileExists(out + "/sweep.csv");
  } else {
    for (int s = 0; s < n; ++s) missing.push_back(s);
  }

  const std::string exe = opt.executable.empty() ? SelfExecutable() : Absolute(opt.executable);
  const std::string job_name = "revdmp-" + plan.name;
  const std::vector<std::string> array_ours = {"--job-name=" + job_name, "--chdir=" + Cwd(),
                                               "--output=" + out + "/slurm/shard-%a.log", "--open-mode=append"};
  const std::vector<std::string> merge_ours = {"--job-name=" + job_name + "-merge", "--chdir=" + Cwd(),
                                               "--output=" + out + "/slurm/merge.log", "--open-mode=append",
                                               "--kill-on-invalid-dep=yes"};

  // sbatch's verdict on the options before anything is written or submitted.
  if (!opt.dry_run && !merged) {
    std::vector<std::string> test = {sbatch, "--test-only"};
    for (const auto& a : SbatchArgs(missing.empty() ? merge_ours : array_ours, opt.sbatch_options)) test.push_back(a);
    if (!missing.empty()) test.push_back("--array=" + ArraySpec(missing));
    test.push_back("--wrap=true");
    const ProcessResult r = RunProcess(test);
    if (r.code != 0)
      throw InputError("sbatch refused the options (" + Join(opt.sbatch_options, " ") + "), nothing submitted:\n" + Trim(r.err));
  }

  PrepareSweepDirectory(plan, /*resume=*/true, "slurm");
  MakeDirectories(out + "/slurm");

  // The scripts: fixed for the sweep (which tasks run is sbatch's --array).
  const std::string header = "#!/bin/bash\n# Generated by `revdmp sweep --slurm` for sweep " + plan.name + " (" +
                             std::to_string(plan.total) + " points, config hash " + plan.hash + ").\n";
  std::string shard_sh = header + "# Task i of the array job runs shard i/" + std::to_string(n) +
                         " into the sweep directory; submitted by submit.sh.\n"
                         "echo \"revdmp: shard ${SLURM_ARRAY_TASK_ID}/" + std::to_string(n) +
                         ", job ${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID} on $(hostname), $(date -u +%FT%TZ)\"\n" +
                         SweepArgs(exe, so.config, out, so.data_override) + " --resume --slurm-task --shard \"${SLURM_ARRAY_TASK_ID}/" +
                         std::to_string(n) + "\" --jobs \"${SLURM_CPUS_PER_TASK:-1}\"\n";
  std::string merge_sh = header + "# Merges points/ into sweep.csv and the shards' provenance into provenance.json.\n"
                                  "echo \"revdmp: merge, job ${SLURM_JOB_ID} on $(hostname), $(date -u +%FT%TZ)\"\n" +
                         SweepArgs(exe, so.config, out, so.data_override) + " --slurm-merge\n";
  const std::string shard_path = out + "/slurm/shard.sh", merge_path = out + "/slurm/merge.sh";
  auto command = [&](const std::vector<std::string>& args) {
    std::string s = "sbatch --parsable";
    for (const auto& a : args) s += " " + ShellQuote(a);
    return s;
  };
  std::vector<std::string> array_args = SbatchArgs(array_ours, opt.sbatch_options);
  array_args.push_back("--array=" + ArraySpec(missing));
  array_args.push_back(shard_path);
  std::vector<std::string> merge_args = SbatchArgs(merge_ours, opt.sbatch_options);
  merge_args.push_back(merge_path);
  std::string submit_sh = header + "# Submits the shards missing when it was written (" +
                          (missing.empty() ? std::string("none") : ArraySpec(missing)) + ") and the merge job.\nset -euo pipefail\n";
  if (!missing.empty())
  {
    std::vector<std::string> m = merge_args;
    m.pop_back();  // the script last, after the dependency
    submit_sh += "array=$(" + command(array_args) + ")\necho \"array job ${array%%;*}\"\n" + command(m) +
                 " --dependency=afterok:${array%%;*} " + ShellQuote(merge_path) + "\n";
  }
  else
    submit_sh += command(merge_args) + "\n";
  WriteFileAtomically(shard_path, shard_sh);
  WriteFileAtomically(merge_path, merge_sh);
  WriteFileAtomically(out + "/slurm/submit.sh", submit_sh);
  chmod(shard_path.c_str(), 0755);
  chmod(merge_path.c_str(), 0755);
  chmod((out + "/slurm/submit.sh").c_str(), 0755);

  const std::size_t done = [&] {
    std::size_t k = 0;
    for (bool b : SweepPointsPresent(out, plan.total)) k += b;
    return k;
  }();
  if (merged) {
    std::printf("sweep %s in %s is complete (%zu points, sweep.csv present): nothing to submit\n", plan.name.c_str(),
                out.c_str(), plan.total);
    return 0;
  }
  if (opt.dry_run) {
    std::printf("dry run: wrote %s/slurm/{shard.sh,merge.sh,submit.sh}; %zu of %zu points done; would submit %s\n",
                out.c_str(), done, plan.total,
                missing.empty() ? "the merge job only" : ("array tasks " + ArraySpec(missing) + " of " + std::to_string(n) + " and the merge job").c_str());
    return 0;
  }

  Submission sub;
  sub.shard_count = n;
  sub.tasks = missing;
  if (!missing.empty()) {
    std::vector<std::string> a = {sbatch, "--parsable"};
    a.insert(a.end(), array_args.begin(), array_args.end());
    const ProcessResult r = RunProcess(a);
    sub.array_job = r.code == 0 ? ParseJobId(r.out) : "";
    if (sub.array_job.empty())
      throw InputError("sbatch refused the array job, nothing submitted:\n" + Trim(r.err + r.out));
    merge_args.insert(merge_args.end() - 1, "--dependency=afterok:" + sub.array_job);
  }
  {
    std::vector<std::string> a = {sbatch, "--parsable"};
    a.insert(a.end(), merge_args.begin(), merge_args.end());
    const ProcessResult r = RunProcess(a);
    sub.merge_job = r.code == 0 ? ParseJobId(r.out) : "";
    if (sub.merge_job.empty()) {
      std::string undo;
      if (!sub.array_job.empty()) {
        const std::string scancel = FindOnPath("scancel");
        const bool ok = !scancel.empty() && RunProcess({scancel, sub.array_job}).code == 0;
        undo = ok ? "; array job " + sub.array_job + " cancelled, nothing left queued"
                  : "; array job " + sub.array_job + " could NOT be cancelled: scancel it";
      }
      throw InputError("sbatch refused the merge job" + undo + ":\n" + Trim(r.err + r.out));
    }
  }
  subs.push_back(sub);
  WriteJobs(out, subs);
  if (!sub.array_job.empty())
    std::printf("submitted array job %s (tasks %s of %d; %zu of %zu points already done) and merge job %s "
                "(afterok:%s) for sweep %s into %s\n",
                sub.array_job.c_str(), ArraySpec(missing).c_str(), n, done, plan.total, sub.merge_job.c_str(),
                sub.array_job.c_str(), plan.name.c_str(), out.c_str());
  else
    std::printf("all %zu points present: submitted merge job %s for sweep %s into %s\n", plan.total, sub.merge_job.c_str(),
                plan.name.c_str(), out.c_str());
  std::fflush(stdout);
  if (!opt.wait) return 0;
  return WaitForSubmission(out, sub, opt.poll_seconds);
}

int MergeSlurmSweep(const SweepOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  const SweepPlan plan = PlanSweep(opt);
  const std::string& out = plan.out;
  const std::string manifest = ReadFileOr(out + "/sweep.json", "");
  if (manifest.empty()) throw InputError("'" + out + "' is not a sweep directory (no sweep.json)");
  if (ReadFileOr(out + "/config.toml", "") != plan.resolved)
    throw InputError("'" + out + "' holds a sweep of another config than " + opt.config);
  const std::vector<bool> present = SweepPointsPresent(out, plan.total);
  const std::size_t have = static_cast<std::size_t>(std::count(present.begin(), present.end(), true));
  if (have != plan.total)
    throw InputError(std::to_string(plan.total - have) + " of " + std::to_string(plan.total) + " points are missing in '" + out +
                     "/points'; run the --slurm command again to resubmit their shards");
  // The shards' provenance, in shard order.
  std::map<long, nlohmann::ordered_json> shards;
  if (DIR* d = opendir((out + "/slurm").c_str())) {
    while (dirent* e = readdir(d)) {
      const std::string name = e->d_name;
      if (name.rfind("shard-", 0) != 0 || name.size() < 12 || name.compare(name.size() - 5, 5, ".json") != 0) continue;
      const std::string num = name.substr(6, name.size() - 11);
      if (num.empty() || num.find_first_not_of("0123456789") != std::string::npos) continue;
      try {
        nlohmann::ordered_json j = nlohmann::ordered_json::parse(ReadFileOr(out + "/slurm/" + name, ""));
        nlohmann::ordered_json s = j.value("slurm", nlohmann::ordered_json::object());
        s["shard"] = j["sweep"].value("shard", "");
        s["points_run_now"] = j["sweep"].value("points_run_now", 0);
        s["resumed_with_points_done"] = j["sweep"].value("resumed_with_points_done", 0);
        s["run_time_s"] = j.value("run_time_s", 0.0);
        shards[std::atol(num.c_str())] = s;
      } catch (const nlohmann::json::exception& e) {
        throw InputError(out + "/slurm/" + name + ": not valid shard provenance: " + e.what());
      }
    }
    closedir(d);
  }
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  nlohmann::ordered_json j = nlohmann::ordered_json::parse(SweepProvenanceJson(plan, opt, secs, plan.total, 0));
  j["sweep"]["shard"] = "merge";
  auto env = [](const char* k) { const char* v = std::getenv(k); return std::string(v ? v : ""); };
  char host[256] = {0};
  gethostname(host, sizeof host - 1);
  nlohmann::ordered_json list = nlohmann::ordered_json::array();
  for (auto& [k, s] : shards) list.push_back(s);
  j["slurm"] = {{"merge", {{"host", host}, {"job_id", env("SLURM_JOB_ID")}}}, {"shards", list}};
  // provenance.json before sweep.csv: sweep.csv is the sign of a finished sweep.
  WriteFileAtomically(out + "/provenance.json", j.dump(2) + "\n");
  MergeSweepDirectory(out, plan.total);
  std::printf("merged %zu points of sweep %s (%zu shards' provenance) -> %s/sweep.csv\n", plan.total, plan.name.c_str(),
              shards.size(), out.c_str());
  return 0;
}

int SlurmSweepStatus(const std::string& dir_in) {
  std::string dir = dir_in;
  while (dir.size() > 1 && dir.back() == '/') dir.pop_back();
  const std::string manifest_text = ReadFileOr(dir + "/sweep.json", "");
  if (manifest_text.empty()) throw InputError("'" + dir + "' is not a sweep directory (no sweep.json)");
  std::size_t total = 0;
  std::string name;
  try {
    const auto m = nlohmann::json::parse(manifest_text);
    total = m.value("points", static_cast<std::size_t>(0));
    name = m.value("name", "");
  } catch (const nlohmann::json::exception& e) {
    throw InputError(dir + "/sweep.json: not valid JSON: " + e.what());
  }
  if (total == 0) throw InputError(dir + "/sweep.json: no point count");
  const std::vector<bool> present = SweepPointsPresent(dir, total);
  const std::size_t have = static_cast<std::size_t>(std::count(present.begin(), present.end(), true));
  const std::vector<Submission> subs = ReadJobs(dir);
  const bool merged = FileExists(dir + "/sweep.csv");
  std::printf("sweep %s in %s: %zu of %zu points done; sweep.csv %s\n", name.c_str(), dir.c_str(), have, total,
              merged ? "written" : "not yet written");
  if (subs.empty()) {
    std::printf("no Slurm submissions recorded (%s/slurm/jobs.json)\n", dir.c_str());
    return 0;
  }
  const int n = subs.back().shard_count > 0 ? subs.back().shard_count : 1;
  // The latest task of each shard (submissions with the current shard count).
  std::map<int, std::string> task_of;
  std::set<std::string> ids;
  for (const auto& s : subs) {
    if (s.shard_count != n) continue;
    for (int t : s.tasks) task_of[t] = TaskId(s.array_job, t);
  }
  for (auto& [t, id] : task_of) ids.insert(id);
  if (!subs.back().merge_job.empty()) ids.insert(subs.back().merge_job);
  const auto states = QueryStates(ids);
  std::printf("%-8s %7s %7s  %-12s %s\n", "shard", "points", "done", "task", "state");
  std::vector<std::string> failed;
  for (int s = 0; s < n; ++s) {
    std::size_t pts = 0, dn = 0;
    for (std::size_t i = static_cast<std::size_t>(s); i < total; i += static_cast<std::size_t>(n)) {
      ++pts;
      dn += present[i];
    }
    const std::string id = task_of.count(s) ? task_of[s] : "-";
    auto it = states.find(id);
    const std::string st = it != states.end() ? it->second.state : (id == "-" ? "-" : "(forgotten by the scheduler)");
    std::printf("%-8s %7zu %7zu  %-12s %s\n", (std::to_string(s) + "/" + std::to_string(n)).c_str(), pts, dn, id.c_str(),
                st.c_str());
    if (it != states.end() && IsFailedState(st)) failed.push_back(id + " " + st + ": log " + ShardLog(dir, s));
  }
  const Submission& last = subs.back();
  auto m = states.find(last.merge_job);
  std::printf("merge job %s: %s%s; log %s/slurm/merge.log\n", last.merge_job.c_str(),
              m != states.end() ? m->second.state.c_str() : "(forgotten by the scheduler)",
              m != states.end() && !m->second.reason.empty() && m->second.reason != "None" ? (" (" + m->second.reason + ")").c_str() : "",
              dir.c_str());
  if (!failed.empty()) {
    std::printf("failed tasks (run the --slurm command again to resubmit their shards):\n");
    for (const auto& f : failed) std::printf("  %s\n", f.c_str());
  }
  return 0;
}

}  // namespace revdmp
