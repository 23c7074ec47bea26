// Parameter sweeps with resume, shards and merge. See sweep.hpp.
#include "revdmp/experiments/sweep.hpp"

#include <dirent.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "revdmp/experiments/experiment.hpp"
#include "revdmp/experiments/experiment_config.hpp"
#include "revdmp/io/demo_io.hpp"
#include "revdmp/error.hpp"

namespace revdmp {

namespace {

constexpr const char* kManifestFormat = "revdmp-sweep";
constexpr int kManifestVersion = 1;

bool FileExists(const std::string& p) {
  struct stat st {};
  return stat(p.c_str(), &st) == 0;
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError("cannot read '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<std::string> ListDir(const std::string& dir) {
  std::vector<std::string> names;
  if (DIR* d = opendir(dir.c_str())) {
    while (dirent* e = readdir(d)) {
      const std::string n = e->d_name;
      if (n != "." && n != "..") names.push_back(n);
    }
    closedir(d);
  }
  std::sort(names.begin(), names.end());
  return names;
}

// "p000123.csv" -> 123; -1 for anything else.
long PointIndexOf(const std::string& name) {
  if (name.size() != 11 || name[0] != 'p' || name.compare(7, 4, ".csv") != 0) return -1;
  long v = 0;
  for (size_t i = 1; i < 7; ++i) {
    if (name[i] < '0' || name[i] > '9') return -1;
    v = v * 10 + (name[i] - '0');
  }
  return v;
}

// Free space a sweep needs before it starts: a margin for the manifest,
// config and provenance, and per point its file (one or two 4 KB blocks) and
// its rows in sweep.csv.
constexpr unsigned long long kSweepBaseBytes = 1ull << 20;
constexpr unsigned long long kSweepBytesPerPoint = 8ull << 10;

// A temporary file of WriteFileAtomically (".NAME.tmp.PID.N") or the write
// probe of CheckOutputDirectory, left behind by a killed run.
bool IsStaleTemporary(const std::string& name) {
  return name.size() > 1 && name[0] == '.' &&
         (name.find(".tmp.") != std::string::npos || name.rfind(".revdmp-write-probe.", 0) == 0);
}

void RemoveStaleTemporaries(const std::string& dir) {
  for (const auto& name : ListDir(dir))
    if (IsStaleTemporary(name)) unlink((dir + "/" + name).c_str());
}

std::string Manifest(const ExperimentConfig& cfg, const std::string& hash) {
  nlohmann::ordered_json j;
  j["format"] = kManifestFormat;
  j["version"] = kManifestVersion;
  j["name"] = cfg.params.Str("experiment.name");
  j["kind"] = cfg.params.Str("experiment.kind");
  j["config_hash"] = hash;
  j["points"] = cfg.PointCount();
  nlohmann::ordered_json axes = nlohmann::ordered_json::array();
  for (const auto& a : cfg.sweep) {
    nlohmann::ordered_json values = nlohmann::ordered_json::array();
    for (const auto& v : a.values) values.push_back(FormatParamCell(v));
    axes.push_back({{"key", a.key}, {"values", values}});
  }
  j["axes"] = axes;
  return j.dump(2) + "\n";
}

struct ManifestInfo {
  std::string hash;
  std::size_t points = 0;
};

ManifestInfo ReadManifest(const std::string& dir) {
  const std::string path = dir + "/sweep.json";
  if (!FileExists(path)) throw InputError("'" + dir + "' is not a sweep directory (no sweep.json)");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(ReadFile(path));
  } catch (const nlohmann::json::exception& e) {
    throw InputError(path + ": not valid JSON: " + e.what());
  }
  if (!j.is_object() || j.value("format", "") != kManifestFormat)
    throw InputError(path + ": not a revdmp sweep manifest");
  if (j.value("version", 0) != kManifestVersion)
    throw InputError(path + ": sweep manifest version " + std::to_string(j.value("version", 0)) + "; this revdmp reads version " +
                     std::to_string(kManifestVersion));
  ManifestInfo m;
  m.hash = j.value("config_hash", "");
  m.points = j.value("points", static_cast<std::size_t>(0));
  if (m.hash.empty() || m.points == 0) throw InputError(path + ": manifest lacks config_hash or points");
  return m;
}

// The CSV of one finished point.
std::string PointCsv(const ExperimentConfig& cfg, std::size_t index, const Table& summary) {
  Table t;
  t.name = SweepPointId(index);
  t.header = {"point"};
  for (const auto& a : cfg.sweep) t.header.push_back(a.key);
  t.header.insert(t.header.end(), summary.header.begin(), summary.header.end());
  const auto over = cfg.PointOverrides(index);
  for (const auto& r : summary.rows) {
    std::vector<std::string> row = {t.name};
    for (const auto& [k, v] : over) row.push_back(FormatParamCell(v));
    row.insert(row.end(), r.begin(), r.end());
    t.Add(std::move(row));
  }
  return t.ToCsv();
}

std::string FormatDuration(double s) {
  if (!std::isfinite(s) || s < 0) return "--:--";
  const long t = static_cast<long>(s + 0.5);
  char b[32];
  if (t >= 3600) std::snprintf(b, sizeof b, "%ld:%02ld:%02ld", t / 3600, (t / 60) % 60, t % 60);
  else std::snprintf(b, sizeof b, "%ld:%02ld", t / 60, t % 60);
  return b;
}

void DrawProgress(std::size_t done, std::size_t total, std::size_t done_here, double elapsed) {
  const int width = 30;
  const double f = total ? static_cast<double>(done) / static_cast<double>(total) : 1.0;
  const int fill = static_cast<int>(f * width);
  std::string bar(static_cast<size_t>(fill), '#');
  bar += std::string(static_cast<size_t>(width - fill), '.');
  const double rate = elapsed > 0 ? static_cast<double>(done_here) / elapsed : 0.0;
  const double eta = rate > 0 ? static_cast<double>(total - done) / rate : NAN;
  std::fprintf(stderr, "\r[%s] %zu/%zu %3.0f%%  elapsed %s  ETA %s ", bar.c_str(), done, total, 100.0 * f,
               FormatDuration(elapsed).c_str(), FormatDuration(eta).c_str());
  std::fflush(stderr);
}

// Writes <out>/sweep.csv from the point files of `dirs` (and copies them into
// <out>/points unless out is one of dirs). Returns the number of points.
std::size_t MergePoints(const std::vector<std::string>& dirs, const std::string& out, std::size_t total) {
  std::map<long, std::pair<std::string, std::string>> points;  // index -> (content, dir)
  for (const auto& d : dirs) {
    for (const auto& name : ListDir(d + "/points")) {
      const long idx = PointIndexOf(name);
      if (idx < 0) continue;  // temporary files of a killed run, anything else
      if (static_cast<std::size_t>(idx) >= total)
        throw InputError(d + "/points/" + name + ": point index beyond the sweep's " + std::to_string(total) + " points");
      std::string content = ReadFile(d + "/points/" + name);
      auto it = points.find(idx);
      if (it != points.end()) {
        if (it->second.first != content)
          throw InputError("point " + SweepPointId(static_cast<std::size_t>(idx)) + " differs between '" + it->second.second +
                           "' and '" + d + "'");
        continue;
      }
      points.emplace(idx, std::make_pair(std::move(content), d));
    }
  }
  if (points.size() != total) {
    std::string missing;
    int shown = 0;
    for (std::size_t i = 0; i < total && shown < 5; ++i)
      if (!points.count(static_cast<long>(i))) {
        missing += (shown ? ", " : "") + SweepPointId(i);
        ++shown;
      }
    throw InputError(std::to_string(total - points.size()) + " of " + std::to_string(total) + " points are missing (" +
                     missing + (total - points.size() > 5 ? ", ..." : "") + ")");
  }
  std::string header, body;
  for (const auto& [idx, pc] : points) {
    const std::string& c = pc.first;
    const auto nl = c.find('\n');
    if (nl == std::string::npos) throw InputError("point " + SweepPointId(static_cast<std::size_t>(idx)) + ": empty file");
    const std::string h = c.substr(0, nl + 1);
    if (header.empty()) header = h;
    else if (h != header)
      throw InputError("point " + SweepPointId(static_cast<std::size_t>(idx)) + " has another header than the first point");
    body += c.substr(nl + 1);
  }
  const bool copy = std::find(dirs.begin(), dirs.end(), out) == dirs.end();
  MakeDirectories(out);
  if (copy) {
    MakeDirectories(out + "/points");
    for (const auto& [idx, pc] : points)
      WriteFileAtomically(out + "/points/" + SweepPointId(static_cast<std::size_t>(idx)) + ".csv", pc.first);
  }
  WriteFileAtomically(out + "/sweep.csv", header + body);
  return points.size();
}

}  // namespace

void ParseShard(const std::string& text, int* index, int* count) {
  const auto slash = text.find('/');
  auto bad = [&]() { throw InputError("--shard '" + text + "': expected i/n with 0 <= i < n (e.g. 0/4)"); };
  if (slash == std::string::npos || slash == 0 || slash + 1 >= text.size()) bad();
  auto num = [&](const std::string& s) {
    if (s.empty() || s.size() > 9 || s.find_first_not_of("0123456789") != std::string::npos) bad();
    return std::atoi(s.c_str());
  };
  const int i = num(text.substr(0, slash)), n = num(text.substr(slash + 1));
  if (n < 1 || i >= n) bad();
  *index = i;
  *count = n;
}

std::string SweepPointId(std::size_t index) {
  char b[32];
  std::snprintf(b, sizeof b, "p%06zu", index);
  return b;
}

SweepPlan PlanSweep(const SweepOptions& opt) {
  SweepPlan plan;
  plan.cfg = LoadExperimentConfig(opt.config);
  ExperimentConfig& cfg = plan.cfg;
  for (const auto& o : opt.overrides) ApplyOverride(&cfg, o);
  if (!opt.data_override.empty()) {
    std::vector<std::string> abs;
    char cwd[4096];
    const std::string here = getcwd(cwd, sizeof cwd) ? std::string(cwd) : std::string(".");
    for (const auto& d : opt.data_override) abs.push_back(!d.empty() && d[0] == '/' ? d : here + "/" + d);
    cfg.params.Set("data.paths", abs, "--data");
  }
  plan.total = cfg.PointCount();
  if (plan.total > 999999)
    throw InputError(opt.config + ": a sweep of " + std::to_string(plan.total) + " points is more than 999999");
  // Every point's values must be valid for its key (choices): fail before any work.
  for (std::size_t i = 0; i < plan.total; ++i) cfg.PointParams(i);
  plan.resolved = cfg.ResolvedToml();
  plan.hash = Fnv1a64Hex(plan.resolved);
  plan.name = cfg.params.Str("experiment.name");
  plan.out = opt.out.empty() ? "results/" + plan.name + "-sweep" : opt.out;
  while (plan.out.size() > 1 && plan.out.back() == '/') plan.out.pop_back();
  return plan;
}

void PrepareSweepDirectory(const SweepPlan& plan, bool resume, const std::string& allowed_subdir) {
  const std::string& out = plan.out;
  if (FileExists(out + "/sweep.json")) {
    const ManifestInfo m = ReadManifest(out);
    if (!resume) throw InputError("'" + out + "' already holds a sweep; use --resume to continue it, or another --out");
    if (m.hash != plan.hash)
      throw InputError("'" + out + "' holds a sweep of another config (hash " + m.hash + ", this config " + plan.hash +
                       "); use another --out");
  } else if (FileExists(out)) {
    // A run killed before it wrote sweep.json leaves at most its temporary files.
    for (const auto& name : ListDir(out))
      if (!IsStaleTemporary(name) && name != allowed_subdir)
        throw InputError("'" + out + "' exists and is not a sweep directory");
  }
  // Before any work: the directory is writable and has room for every point
  // file and sweep.csv (a read-only or full disk is reported now, not after
  // the first point).
  CheckOutputDirectory(out, kSweepBaseBytes + kSweepBytesPerPoint * static_cast<unsigned long long>(plan.total));
  // Stale temporary files of a killed run (of a point, the manifest, the merge).
  RemoveStaleTemporaries(out);
  RemoveStaleTemporaries(out + "/points");
  // The manifest first: from then on the directory is a resumable sweep.
  WriteFileAtomically(out + "/sweep.json", Manifest(plan.cfg, plan.hash));
  WriteFileAtomically(out + "/config.toml", plan.resolved);
  MakeDirectories(out + "/points");
}

std::vector<bool> SweepPointsPresent(const std::string& dir, std::size_t total) {
  std::vector<bool> present(total, false);
  for (const auto& name : ListDir(dir + "/points")) {
    const long idx = PointIndexOf(name);
    if (idx >= 0 && static_cast<std::size_t>(idx) < total) present[static_cast<std::size_t>(idx)] = true;
  }
  return present;
}

std::string SweepProvenanceJson(const SweepPlan& plan, const SweepOptions& opt, double secs, std::size_t resumed,
                                std::size_t run_now) {
  nlohmann::ordered_json j =
      nlohmann::ordered_json::parse(ProvenanceJson(plan.cfg.params, opt.config, opt.jobs, secs, opt.command_line));
  j["sweep"] = {{"config_hash", plan.hash},
                {"points", plan.total},
                {"shard", std::to_string(opt.shard_index) + "/" + std::to_string(opt.shard_count)},
                {"resumed_with_points_done", resumed},
                {"points_run_now", run_now}};
  return j.dump(2) + "\n";
}

void MergeSweepDirectory(const std::string& dir, std::size_t total) { MergePoints({dir}, dir, total); }

int RunSweepCommand(const SweepOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  if (opt.jobs < 1) throw InputError("--jobs must be >= 1");
  if (opt.shard_count < 1 || opt.shard_index < 0 || opt.shard_index >= opt.shard_count)
    throw InputError("--shard: expected 0 <= i < n");
  const SweepPlan plan = PlanSweep(opt);
  const ExperimentConfig& cfg = plan.cfg;
  const std::size_t total = plan.total;
  const std::string& out = plan.out;
  if (opt.slurm_task) {
    // Shards of one array job share the directory, which the submitter has
    // prepared: check it, but leave the manifest and the other shards'
    // temporary files alone.
    const ManifestInfo m = ReadManifest(out);
    if (m.hash != plan.hash)
      throw InputError("'" + out + "' holds a sweep of another config (hash " + m.hash + ", this config " + plan.hash + ")");
    CheckOutputDirectory(out, kSweepBaseBytes + kSweepBytesPerPoint * static_cast<unsigned long long>(total));
  } else {
    PrepareSweepDirectory(plan, opt.resume);
  }

  // Fault injection for the tests (sweep.hpp): a point that fails, a delay per point.
  long fail_point = -1, delay_ms = 0;
  if (const char* v = std::getenv("REVDMP_FAULT_SWEEP_FAIL_POINT"); v && *v) fail_point = std::atol(v);
  if (const char* v = std::getenv("REVDMP_FAULT_SWEEP_POINT_DELAY_MS"); v && *v) delay_ms = std::atol(v);

  std::vector<std::size_t> todo;
  std::size_t already = 0;
  for (std::size_t i = static_cast<std::size_t>(opt.shard_index); i < total; i += static_cast<std::size_t>(opt.shard_count)) {
    if (FileExists(out + "/points/" + SweepPointId(i) + ".csv")) ++already;
    else todo.push_back(i);
  }
  const std::size_t mine = already + todo.size();
  const bool tty = isatty(STDERR_FILENO) != 0;

  std::atomic<std::size_t> next{0}, done{0};
  std::atomic<bool> stop{false};
  std::mutex mu;
  std::condition_variable cv;
  std::string error;
  auto worker = [&] {
    for (;;) {
      const std::size_t k = next.fetch_add(1);
      if (k >= todo.size() || stop.load()) break;
      const std::size_t idx = todo[k];
      try {
        if (delay_ms > 0) std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms));
        if (fail_point >= 0 && idx == static_cast<std::size_t>(fail_point))
          throw InputError("injected fault (REVDMP_FAULT_SWEEP_FAIL_POINT=" + std::to_string(fail_point) + ")");
        const ParamSet params = cfg.PointParams(idx);
        const ExperimentOutput res = RunExperimentKind(params, cfg.dir, 1);
        WriteFileAtomically(out + "/points/" + SweepPointId(idx) + ".csv", PointCsv(cfg, idx, res.summary));
      } catch (const std::exception& e) {
        std::lock_guard<std::mutex> lock(mu);
        if (error.empty()) {
          std::string where;
          for (const auto& [key, v] : cfg.PointOverrides(idx)) where += (where.empty() ? "" : ", ") + key + " = " + FormatParamCell(v);
          error = "point " + SweepPointId(idx) + (where.empty() ? "" : " (" + where + ")") + ": " + e.what();
        }
        stop = true;
      }
      done.fetch_add(1);
      cv.notify_all();
    }
  };
  const int nt = static_cast<int>(std::min<std::size_t>(static_cast<std::size_t>(opt.jobs), std::max<std::size_t>(todo.size(), 1)));
  std::vector<std::thread> threads;
  for (int i = 0; i < nt; ++i) threads.emplace_back(worker);
  {
    std::unique_lock<std::mutex> lock(mu);
    while (done.load() < todo.size() && !stop.load()) {
      cv.wait_for(lock, std::chrono::milliseconds(250));
      if (tty) {
        const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        DrawProgress(already + done.load(), mine, done.load(), el);
      }
    }
  }
  for (auto& t : threads) t.join();
  if (tty) {
    const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    DrawProgress(already + done.load(), mine, done.load(), el);
    std::fprintf(stderr, "\n");
  }
  if (!error.empty()) throw InputError(error);

  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::string prov = SweepProvenanceJson(plan, opt, secs, already, todo.size());
  if (opt.slurm_task) {
    // This shard's provenance, with where it ran; the merge job collects them.
    nlohmann::ordered_json j = nlohmann::ordered_json::parse(prov);
    auto env = [](const char* k) { const char* v = std::getenv(k); return std::string(v ? v : ""); };
    char host[256] = {0};
    gethostname(host, sizeof host - 1);
    j["slurm"] = {{"host", host},
                  {"job_id", env("SLURM_JOB_ID")},
                  {"array_job_id", env("SLURM_ARRAY_JOB_ID")},
                  {"array_task_id", env("SLURM_ARRAY_TASK_ID")},
                  {"cluster", env("SLURM_CLUSTER_NAME")},
                  {"partition", env("SLURM_JOB_PARTITION")}};
    MakeDirectories(out + "/slurm");
    WriteFileAtomically(out + "/slurm/shard-" + std::to_string(opt.shard_index) + ".json", j.dump(2) + "\n");
    std::printf("sweep %s, shard %d/%d: %zu of its %zu points done (%zu run now) in %s (%.1f s)\n", plan.name.c_str(),
                opt.shard_index, opt.shard_count, already + todo.size(), mine, todo.size(), out.c_str(), secs);
    return 0;
  }
  WriteFileAtomically(out + "/provenance.json", prov);
  std::size_t present = 0;
  for (const auto& name : ListDir(out + "/points")) present += PointIndexOf(name) >= 0;
  if (present == total) {
    MergePoints({out}, out, total);
    std::printf("sweep %s: %zu points (%zu run now, %zu resumed) -> %s/sweep.csv (%.1f s)\n",
                plan.name.c_str(), total, todo.size(), already, out.c_str(), secs);
  } else {
    std::printf("sweep %s, shard %d/%d: %zu of its %zu points done (%zu run now) in %s; merge the shards with "
                "`revdmp sweep merge DIR... --out DIR` (%.1f s)\n",
                plan.name.c_str(), opt.shard_index, opt.shard_count, already + todo.size(), mine,
                todo.size(), out.c_str(), secs);
  }
  return 0;
}

int MergeSweepCommand(const std::vector<std::string>& dirs_in, const std::string& out_in) {
  if (dirs_in.empty()) throw InputError("sweep merge: no directories given");
  std::vector<std::string> dirs;
  for (std::string d : dirs_in) {
    while (d.size() > 1 && d.back() == '/') d.pop_back();
    dirs.push_back(d);
  }
  std::string out = out_in;
  while (out.size() > 1 && out.back() == '/') out.pop_back();
  const ManifestInfo first = ReadManifest(dirs[0]);
  for (size_t i = 1; i < dirs.size(); ++i) {
    const ManifestInfo m = ReadManifest(dirs[i]);
    if (m.hash != first.hash || m.points != first.points)
      throw InputError("'" + dirs[i] + "' holds a sweep of another config than '" + dirs[0] + "' (hash " + m.hash + " vs " +
                       first.hash + ")");
  }
  if (FileExists(out + "/sweep.json")) {
    const ManifestInfo m = ReadManifest(out);
    if (m.hash != first.hash) throw InputError("'" + out + "' holds a sweep of another config");
  } else if (FileExists(out) && !ListDir(out).empty() && std::find(dirs.begin(), dirs.end(), out) == dirs.end()) {
    throw InputError("'" + out + "' exists and is not a sweep directory");
  }
  const std::size_t n = MergePoints(dirs, out, first.points);
  if (std::find(dirs.begin(), dirs.end(), out) == dirs.end()) {
    WriteFileAtomically(out + "/config.toml", ReadFile(dirs[0] + "/config.toml"));
    WriteFileAtomically(out + "/sweep.json", ReadFile(dirs[0] + "/sweep.json"));
  }
  std::printf("merged %zu points from %zu directories -> %s/sweep.csv\n", n, dirs.size(), out.c_str());
  return 0;
}

}  // namespace revdmp
