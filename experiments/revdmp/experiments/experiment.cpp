// Experiment drivers: shared machinery and the results directory. See
// experiment.hpp; the drivers are in experiment_drivers.cpp and contact_sim.cpp.
#include "revdmp/experiments/experiment.hpp"

#include <dirent.h>
#include <matio_pubconf.h>
#include <sundials/sundials_config.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <sys/utsname.h>
#include <toml++/impl/version.h>
#include <unistd.h>

#include <CLI/Version.hpp>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <exception>
#include <iostream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "revdmp/experiments/experiment_internal.hpp"
#include "revdmp/workflow/metrics.hpp"
#include "revdmp/workflow/prepare.hpp"
#include "revdmp/io/demo_io.hpp"
#include "revdmp/error.hpp"
#include "revdmp/orientation.hpp"

namespace revdmp {

// ---------------------------------------------------------------------------
// Tables

void Table::Add(std::vector<std::string> row) {
  if (row.size() != header.size())
    throw std::logic_error("table '" + name + "': row has " + std::to_string(row.size()) + " cells, header " +
                           std::to_string(header.size()));
  rows.push_back(std::move(row));
}

namespace {
std::string CsvCell(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) {
    if (c == '"') q += '"';
    q += c == '\n' ? ' ' : c;
  }
  return q + "\"";
}
}  // namespace

std::string Table::ToCsv() const {
  std::string s;
  for (size_t i = 0; i < header.size(); ++i) s += (i ? "," : "") + CsvCell(header[i]);
  s += "\n";
  for (const auto& r : rows) {
    for (size_t i = 0; i < r.size(); ++i) s += (i ? "," : "") + CsvCell(r[i]);
    s += "\n";
  }
  return s;
}

std::string Num(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char b[32];
  std::snprintf(b, sizeof b, "%.6g", v);
  return b;
}

// ---------------------------------------------------------------------------
// Files

void MakeDirectories(const std::string& path) {
  if (path.empty()) return;
  std::string cur;
  std::stringstream ss(path);
  std::string part;
  if (path[0] == '/') cur = "/";
  while (std::getline(ss, part, '/')) {
    if (part.empty()) continue;
    cur += (cur.empty() || cur.back() == '/' ? "" : "/") + part;
    struct stat st {};
    if (stat(cur.c_str(), &st) == 0) {
      if (!S_ISDIR(st.st_mode)) throw InputError("'" + cur + "' exists and is not a directory");
      continue;
    }
    if (mkdir(cur.c_str(), 0777) != 0 && errno != EEXIST) {
      const int err = errno;
      throw InputError("cannot create directory '" + cur + "': " + std::strerror(err));
    }
  }
}

void CheckOutputDirectory(const std::string& dir, unsigned long long needed_bytes) {
  MakeDirectories(dir);
  const std::string probe = dir + "/.revdmp-write-probe." + std::to_string(getpid());
  try {
    WriteFileAtomically(probe, "revdmp write probe\n");
  } catch (const InputError& e) {
    throw InputError(std::string("output directory '") + dir + "' is not writable: " + e.what());
  }
  ::unlink(probe.c_str());
  unsigned long long free_bytes = 0;
  if (const char* fault = std::getenv("REVDMP_FAULT_FREE_BYTES"); fault && *fault) {
    free_bytes = std::strtoull(fault, nullptr, 10);
  } else {
    struct statvfs vfs {};
    if (statvfs(dir.c_str(), &vfs) != 0) return;  // unknown: the atomic writes still report a full disk
    free_bytes = static_cast<unsigned long long>(vfs.f_bavail) * static_cast<unsigned long long>(vfs.f_frsize);
  }
  if (free_bytes < needed_bytes) {
    char msg[160];
    std::snprintf(msg, sizeof msg, "only %.1f MB free, the results need about %.1f MB", free_bytes / 1048576.0,
                  needed_bytes / 1048576.0);
    throw InputError("output directory '" + dir + "': " + msg + " (file system full?)");
  }
}

void RemoveTree(const std::string& path) {
  struct stat st {};
  if (lstat(path.c_str(), &st) != 0) return;
  if (S_ISDIR(st.st_mode)) {
    if (DIR* d = opendir(path.c_str())) {
      while (dirent* e = readdir(d)) {
        const std::string n = e->d_name;
        if (n == "." || n == "..") continue;
        RemoveTree(path + "/" + n);
      }
      closedir(d);
    }
    rmdir(path.c_str());
  } else {
    unlink(path.c_str());
  }
}

namespace {

bool IsDirectory(const std::string& p) {
  struct stat st {};
  return stat(p.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}
bool Exists(const std::string& p) {
  struct stat st {};
  return stat(p.c_str(), &st) == 0;
}
std::string BaseName(std::string p) {
  while (p.size() > 1 && p.back() == '/') p.pop_back();
  const auto s = p.find_last_of('/');
  return s == std::string::npos ? p : p.substr(s + 1);
}
std::string Stem(const std::string& file) {
  const std::string b = BaseName(file);
  const auto d = b.find_last_of('.');
  return d == std::string::npos ? b : b.substr(0, d);
}
bool HasExtension(const std::string& name, const char* ext) {
  const std::string e = ext;
  if (name.size() <= e.size()) return false;
  std::string tail = name.substr(name.size() - e.size());
  std::transform(tail.begin(), tail.end(), tail.begin(), [](unsigned char c) { return std::tolower(c); });
  return tail == e;
}

std::string ReplaceAll(std::string s, const std::string& from, const std::string& to) {
  if (from.empty()) return s;
  for (size_t pos = 0; (pos = s.find(from, pos)) != std::string::npos; pos += to.size()) s.replace(pos, from.size(), to);
  return s;
}

// ${VAR} substitution; returns false (naming the variable) if one is unset.
bool Substitute(const std::string& in, std::string* out, std::string* missing) {
  std::string s;
  for (size_t i = 0; i < in.size();) {
    if (in.compare(i, 2, "${") == 0) {
      const size_t end = in.find('}', i + 2);
      if (end == std::string::npos) throw InputError("data.paths entry '" + in + "': unterminated ${");
      const std::string var = in.substr(i + 2, end - i - 2);
      const char* v = std::getenv(var.c_str());
      if (!v || !*v) {
        *missing = var;
        return false;
      }
      s += v;
      i = end + 1;
    } else {
      s += in[i++];
    }
  }
  *out = s;
  return true;
}

std::mutex& LoadMutex() {
  static std::mutex m;
  return m;
}

}  // namespace

// ---------------------------------------------------------------------------
// Data

std::vector<DemoItem> LoadExperimentData(const ParamSet& p, const std::string& config_dir, std::vector<std::string>* notes,
                                         bool poses) {
  PrepareOptions prep;
  if (!FromString(p.Str("data.glitches"), &prep.glitches)) throw std::logic_error("glitch policy");
  prep.glitch_detection.ratio_threshold = p.Float("data.glitch_ratio");
  if (!(prep.glitch_detection.ratio_threshold > 0.0)) throw InputError("config: data.glitch_ratio must be > 0");
  const double csv_rate = p.Float("data.csv_rate"), mat_rate = p.Float("data.mat_rate");
  if (!(csv_rate > 0.0) || !(mat_rate > 0.0)) throw InputError("config: data.csv_rate and data.mat_rate must be > 0");
  const int max_files = p.NonNegativeInt("data.max_files");
  const int max_demos = p.NonNegativeInt("data.max_demos_per_file");
  const std::vector<std::string>& keep = p.StrList("data.files");

  std::vector<DemoItem> out;
  for (const std::string& entry : p.StrList("data.paths")) {
    std::string path, missing;
    if (!Substitute(entry, &path, &missing)) {
      notes->push_back("data.paths entry '" + entry + "' skipped: environment variable " + missing + " is not set");
      continue;
    }
    if (path.empty() || path[0] != '/') path = config_dir + "/" + path;
    if (!Exists(path)) throw InputError("data.paths entry '" + entry + "' (" + path + ") does not exist");
    std::vector<std::pair<std::string, std::string>> files;  // path, display name
    if (IsDirectory(path)) {
      DIR* d = opendir(path.c_str());
      if (!d) throw InputError("cannot read directory '" + path + "'");
      std::vector<std::string> names;
      while (dirent* e = readdir(d)) {
        const std::string n = e->d_name;
        if (n[0] != '.' && (HasExtension(n, ".csv") || HasExtension(n, ".mat"))) names.push_back(n);
      }
      closedir(d);
      std::sort(names.begin(), names.end());
      const std::string base = BaseName(path);
      for (const auto& n : names) files.emplace_back(path + "/" + n, base + "/" + n);
    } else {
      files.emplace_back(path, BaseName(path));
    }
    int taken = 0;
    for (const auto& [file, display] : files) {
      if (!keep.empty() && std::find(keep.begin(), keep.end(), Stem(file)) == keep.end()) continue;
      if (max_files > 0 && taken >= max_files) break;
      ++taken;
      std::lock_guard<std::mutex> lock(LoadMutex());  // matio is not known to be thread-safe
      const int count = CountDemonstrations(file);
      const int n = max_demos > 0 ? std::min(count, max_demos) : count;
      const bool csv = HasExtension(file, ".csv");
      for (int i = 0; i < n; ++i) {
        DemoItem item;
        item.name = display + "#" + std::to_string(i);
        prep.load.index = i;
        prep.load.rate_hz = csv ? csv_rate : mat_rate;
        std::vector<std::string> raw_notes;
        item.demo = PrepareDemonstration(file, prep, &raw_notes);
        item.demo.source = item.name;
        if (HasOrientationColumns(item.demo.dof_names) != poses) {
          notes->push_back(item.name + " skipped: " +
                           (poses ? std::string("no orientation columns (qw,qx,qy,qz or rx,ry,rz); this kind compares pose models")
                                  : std::string("orientation columns (qw,qx,qy,qz or rx,ry,rz): a pose, for the pose "
                                                "models (experiment kind orientation), not position DOFs")));
          continue;
        }
        for (auto& note : raw_notes) {
          note = ReplaceAll(note, file + "#" + std::to_string(i), item.name);
          note = ReplaceAll(note, file, display);
          item.notes.push_back(note);
        }
        out.push_back(std::move(item));
      }
    }
  }
  if (out.empty()) throw InputError("config: no demonstration loaded (data.paths is empty or every entry was skipped)");
  return out;
}

// ---------------------------------------------------------------------------
// Models

std::vector<ModelId> SelectedModels(const ParamSet& p) {
  std::vector<ModelId> out;
  for (const auto& s : p.StrList("experiment.models")) {
    const ModelId m(FindStrategy(s));
    if (std::find(out.begin(), out.end(), m) == out.end()) out.push_back(m);
  }
  if (out.empty()) throw InputError("config: experiment.models is empty");
  return out;
}

bool IsReversibleModel(ModelId m) { return RetracesItsPath(*m); }

LearnRequest ModelOptionsFrom(const ParamSet& p, const Strategy& s) {
  const ModelDescriptor& d = FindModel(s.model);
  LearnRequest r;
  for (const OptionSpec& o : d.options) {
    const ParamValue& v = p.Get(d.name + "." + o.name);
    OptionValue ov;
    if (const long long* i = std::get_if<long long>(&v)) ov = *i;
    else if (const double* x = std::get_if<double>(&v)) ov = *x;
    else if (const bool* b = std::get_if<bool>(&v)) ov = *b;
    else ov = std::get<std::string>(v);
    const std::string err = o.Check(o.Convert(ov));
    if (!err.empty()) throw InputError("config [" + d.name + "]: " + err);
    r.options.Set(o.name, ov);
  }
  for (const auto& [name, value] : s.overrides.values()) r.options.Set(name, value);
  if (FindParam(d.name + ".fit")) {
    FitMethod m;
    if (!FromString(p.Str(d.name + ".fit"), &m)) throw std::logic_error("schema choices out of sync for " + d.name + ".fit");
    r.fit.method = m;
  }
  return r;
}

namespace {

template <typename E>
E Enum(const ParamSet& p, const std::string& key) {
  E e{};
  if (!FromString(p.Str(key), &e)) throw std::logic_error("schema choices out of sync for " + key);
  return e;
}

}  // namespace

RolloutOptions RolloutOptionsFrom(const ParamSet& p) {
  RolloutOptions o;
  o.integrator = Enum<IntegratorKind>(p, "rollout.integrator");
  CvodeOptions::Method m;
  if (!CvodeOptions::FromString(p.Str("rollout.method"), &m)) throw std::logic_error("cvode method");
  o.cvode.method = m;
  o.cvode.rtol = p.Float("rollout.rtol");
  o.cvode.atol = p.Float("rollout.atol");
  o.cvode.max_step = p.Float("rollout.max_step");
  const long long steps = p.Int("rollout.max_num_steps");
  if (steps < 1) throw InputError("config [rollout]: max_num_steps = " + std::to_string(steps) + ". Violated constraint: max_num_steps > 0");
  o.cvode.max_num_steps = steps;
  std::string err;
  if (!o.cvode.IsValid(&err)) throw InputError("config [rollout]: " + err);
  o.step = p.Float("rollout.step");
  if (!(o.step > 0.0) || !std::isfinite(o.step))
    throw InputError("config [rollout]: step = " + Num(o.step) + ". Violated constraint: step > 0");
  const long long samples = p.Int("rollout.samples");
  if (samples < 10 || samples > 1000000)
    throw InputError("config [rollout]: samples = " + std::to_string(samples) + ". Violated constraint: 10 <= samples <= 10^6");
  return o;
}

namespace {
// Strategies that learn the same model with the same options share it.
std::string LearnKey(const Strategy& s) {
  std::string k = s.model;
  for (const auto& [name, value] : s.overrides.values()) k += ";" + name + "=" + FormatOptionValue(value);
  return k;
}
}  // namespace

ModelSet ModelSet::Learn(const Demonstration& demo, const ParamSet& p, const std::vector<ModelId>& models) {
  ModelSet s;
  for (const ModelId& m : models) {
    const std::string key = LearnKey(*m);
    s.key_[m->name] = key;
    LearnRequest r = ModelOptionsFrom(p, *m);  // throws InputError for a bad config
    r.demos = {demo};
    if (!s.learned_.count(key) && !s.errors_.count(key)) {
      try {
        s.learned_[key] = revdmp::Learn(m->model, r);
      } catch (const std::exception& e) {  // InputError (e.g. a degenerate DOF) or NumericalError: a result
        s.errors_[key] = std::string("learning failed: ") + e.what();
      }
    }
    if (m->reversal == Reversal::kPair && !s.reversed_.count(key) && !s.errors_.count(key + "#rev")) {
      r.demos = {TimeReversed(demo)};
      try {
        s.reversed_[key] = revdmp::Learn(m->model, r);
      } catch (const std::exception& e) {
        s.errors_[key + "#rev"] = std::string("learning failed: ") + e.what();
      }
    }
  }
  return s;
}

std::string ModelSet::Error(ModelId m) const {
  auto k = key_.find(m->name);
  if (k == key_.end()) return "not learned";
  if (auto e = errors_.find(k->second); e != errors_.end()) return e->second;
  if (!learned_.count(k->second)) return "not learned";
  if (m->reversal == Reversal::kPair) {
    if (auto e = errors_.find(k->second + "#rev"); e != errors_.end()) return e->second;
    if (!reversed_.count(k->second)) return "not learned";
  }
  return "";
}

std::unique_ptr<MovementSystem> ModelSet::Forward(ModelId m) const {
  const std::string err = Error(m);
  if (!err.empty()) throw NumericalError(err);
  return learned_.at(key_.at(m->name)).MakeSystem();
}

std::unique_ptr<MovementSystem> ModelSet::BackwardPrimitive(ModelId m) const {
  if (m->reversal != Reversal::kPair) throw std::logic_error("BackwardPrimitive: " + m->name + " is not a pair");
  const std::string err = Error(m);
  if (!err.empty()) throw NumericalError(err);
  return reversed_.at(key_.at(m->name)).MakeSystem();
}

const Primitive* ModelSet::Model(ModelId m) const {
  if (!Error(m).empty()) return nullptr;
  return &learned_.at(key_.at(m->name));
}

// ---------------------------------------------------------------------------
// Simulation

PlanResult RunPlan(MovementSystem& sys, const Eigen::VectorXd& x0, double lambda0, std::vector<PlanEvent> events,
                   const Eigen::VectorXd& times, const RolloutOptions& integ) {
  std::stable_sort(events.begin(), events.end(), [](const PlanEvent& a, const PlanEvent& b) { return a.t < b.t; });
  const int n = sys.state_size(), D = sys.dofs();
  const Eigen::Index K = times.size();
  PlanResult r;
  r.t = times;
  r.y = Eigen::MatrixXd::Constant(K, D, NAN);
  r.state = Eigen::MatrixXd::Constant(K, n, NAN);
  Eigen::VectorXd x = x0, y(D);
  sys.PositionsOf(x, y);
  if ((y - x.segment(1, D)).cwiseAbs().maxCoeff() != 0.0)
    throw std::logic_error("RunPlan: positions are not x.segment(1, D) for this system");
  std::unique_ptr<Integrator> integrator = MakeIntegrator(integ);
  sys.SetSpeed(lambda0);
  integrator->Reset(sys, 0.0, x);
  double t_now = 0.0;
  size_t ev = 0;
  auto advance = [&](double t) -> bool {
    if (!(t > t_now)) return true;
    const IntegratorStatus st = integrator->IntegrateTo(t, x);
    if (!st.ok) {
      r.failure = integrator->name() + ": " + st.message;
      return false;
    }
    t_now = t;
    return true;
  };
  try {
    for (Eigen::Index k = 0; k < K; ++k) {
      const double t_out = times(k);
      while (ev < events.size() && events[ev].t <= t_out) {
        if (!advance(events[ev].t)) return r;
        const PlanEvent& e = events[ev];
        if (e.lambda) sys.SetSpeed(*e.lambda);
        if (e.push.size() > 0) {
          x.segment(1, D) += e.push;
          integrator->Reset(sys, t_now, x);
        } else {
          integrator->NotifyDiscontinuity();
        }
        ++ev;
      }
      if (!advance(t_out)) return r;
      sys.PositionsOf(x, y);
      r.y.row(k) = y.transpose();
      r.state.row(k) = x.transpose();
      r.valid = k + 1;
    }
  } catch (const NumericalError& e) {
    r.failure = e.what();
  } catch (const std::invalid_argument& e) {  // e.g. CVODE refusing a non-finite pushed state
    r.failure = e.what();
  }
  return r;
}

PlanResult RunForwardThenBack(const ModelSet& set, ModelId m, const Demonstration& demo, int n_fwd, int n_back,
                              double dt, const RolloutOptions& integ, const std::optional<PlanEvent>& fwd_push,
                              const std::optional<PlanEvent>& back_push) {
  const int D = demo.dofs();
  const int rows = n_fwd + n_back + 1;
  PlanResult out;
  out.t.resize(rows);
  for (int k = 0; k < rows; ++k) out.t(k) = dt * k;
  out.y = Eigen::MatrixXd::Constant(rows, D, NAN);
  try {
    const double t_rev = dt * n_fwd;
    if (m->reversal == Reversal::kPair) {
      auto fwd = set.Forward(m);
      Eigen::VectorXd x0(fwd->state_size());
      fwd->InitialState(x0);
      std::vector<PlanEvent> ev;
      if (fwd_push) ev.push_back(*fwd_push);
      const PlanResult a = RunPlan(*fwd, x0, 1.0, ev, out.t.head(n_fwd + 1), integ);
      out.y.topRows(a.valid) = a.y.topRows(a.valid);
      out.valid = a.valid;
      out.state = Eigen::MatrixXd::Constant(rows, a.state.cols(), NAN);
      out.state.topRows(a.valid) = a.state.topRows(a.valid);
      if (!a.ok()) {
        out.failure = "forward: " + a.failure;
        return out;
      }
      auto back = set.BackwardPrimitive(m);
      back->SetStart(a.y.row(n_fwd).transpose());
      back->SetGoal(demo.y.row(0).transpose());
      Eigen::VectorXd xb(back->state_size());
      back->InitialState(xb);
      std::vector<PlanEvent> evb;
      if (back_push) evb.push_back(*back_push);
      Eigen::VectorXd tb(n_back + 1);
      for (int k = 0; k <= n_back; ++k) tb(k) = dt * k;
      const PlanResult b = RunPlan(*back, xb, 1.0, evb, tb, integ);
      if (b.valid > 1) {
        out.y.middleRows(n_fwd + 1, b.valid - 1) = b.y.middleRows(1, b.valid - 1);
        out.state.middleRows(n_fwd + 1, b.valid - 1) = b.state.middleRows(1, b.valid - 1);
      }
      out.valid = n_fwd + b.valid;
      if (!b.ok()) out.failure = "backward primitive: " + b.failure;
      return out;
    }
    auto sys = set.Forward(m);
    Eigen::VectorXd x0(sys->state_size());
    sys->InitialState(x0);
    std::vector<PlanEvent> ev;
    PlanEvent rev;
    rev.t = t_rev;
    rev.lambda = -1.0;
    ev.push_back(rev);
    if (fwd_push) ev.push_back(*fwd_push);
    if (back_push) {
      PlanEvent b = *back_push;
      b.t += t_rev;
      ev.push_back(b);
    }
    PlanResult r = RunPlan(*sys, x0, 1.0, ev, out.t, integ);
    return r;
  } catch (const NumericalError& e) {  // the model was not learned
    out.failure = e.what();
    out.state.resize(rows, 0);
    return out;
  }
}

// ---------------------------------------------------------------------------
// Helpers

void ParallelFor(int n, int jobs, const std::function<void(int)>& fn) {
  if (n <= 0) return;
  std::vector<std::exception_ptr> errors(static_cast<size_t>(n));
  if (jobs <= 1 || n == 1) {
    for (int i = 0; i < n; ++i) {
      try {
        fn(i);
      } catch (...) {
        errors[static_cast<size_t>(i)] = std::current_exception();
        break;
      }
    }
  } else {
    std::atomic<int> next{0};
    std::atomic<bool> stop{false};
    std::vector<std::thread> threads;
    const int nt = std::min(jobs, n);
    for (int k = 0; k < nt; ++k) {
      threads.emplace_back([&] {
        for (;;) {
          const int i = next.fetch_add(1);
          if (i >= n || stop.load()) return;
          try {
            fn(i);
          } catch (...) {
            errors[static_cast<size_t>(i)] = std::current_exception();
            stop = true;
          }
        }
      });
    }
    for (auto& t : threads) t.join();
  }
  for (auto& e : errors)
    if (e) std::rethrow_exception(e);
}

Eigen::VectorXd Ranges(const Demonstration& demo) { return DofRanges(demo); }

Stats Summarise(std::vector<double> v) {
  Stats s;
  std::vector<double> f;
  for (double x : v) {
    if (std::isnan(x)) ++s.nonfinite;
    else f.push_back(x);
    if (std::isinf(x)) ++s.nonfinite;
  }
  s.n = static_cast<int>(v.size());
  if (f.empty()) return s;
  std::sort(f.begin(), f.end());
  const size_t m = f.size();
  s.median = m % 2 ? f[m / 2] : 0.5 * (f[m / 2 - 1] + f[m / 2]);
  if (std::isnan(s.median)) s.median = f[m / 2];  // inf + -inf
  double sum = 0.0;
  for (double x : f) sum += x;
  s.mean = sum / static_cast<double>(m);
  s.p90 = f[static_cast<size_t>(std::ceil(0.9 * static_cast<double>(m))) - 1];
  s.max = f.back();
  return s;
}

void AddStatsHeader(std::vector<std::string>* header, const std::string& prefix) {
  for (const char* s : {"_median", "_p90", "_max"}) header->push_back(prefix + s);
}

void AddStatsCells(std::vector<std::string>* row, const Stats& s) {
  row->push_back(Num(s.median));
  row->push_back(Num(s.p90));
  row->push_back(Num(s.max));
}

// ---------------------------------------------------------------------------
// Dispatch, provenance, results directory

ExperimentOutput RunExperimentKind(const ParamSet& p, const std::string& config_dir, int jobs) {
  const ExperimentKind& kind = FindExperimentKind(p.Str("experiment.kind"));
  for (ModelId m : SelectedModels(p)) ModelOptionsFrom(p, *m);  // non-empty, options within their bounds
  RolloutOptionsFrom(p);  // validates [rollout]
  if (p.Int("experiment.trajectories") < 0) throw InputError("config: experiment.trajectories must be >= 0");
  if (kind.check) kind.check(p);
  std::vector<std::string> notes;
  std::vector<DemoItem> data;
  if (kind.needs_data) data = LoadExperimentData(p, config_dir, &notes, kind.poses);
  ExperimentContext context;
  context.jobs = jobs;
  context.config_dir = config_dir;
  ExperimentOutput out = kind.run(p, data, context);
  if (!kind.needs_data) return out;
  std::vector<std::string> all = notes;
  all.push_back("demonstrations: " + std::to_string(data.size()));
  for (const auto& d : data)
    for (const auto& n : d.notes) all.push_back(d.name + ": " + n);
  all.insert(all.end(), out.notes.begin(), out.notes.end());
  out.notes = std::move(all);
  return out;
}

namespace {

std::string RunCommand(const std::string& cmd) {
  std::string out;
  if (FILE* f = popen(cmd.c_str(), "r")) {
    char buf[256];
    while (fgets(buf, sizeof buf, f)) out += buf;
    pclose(f);
  }
  while (!out.empty() && (out.back() == '\n' || out.back() == '\r')) out.pop_back();
  return out;
}

// The source tree this file was compiled from: CMake's REVDMP_SOURCE_TREE
// (__FILE__ is relative under ccache's base_dir), else three levels above
// __FILE__.
std::string SourceTree() {
#ifdef REVDMP_SOURCE_TREE
  return REVDMP_SOURCE_TREE;
#else
  std::string f = __FILE__;
  for (int i = 0; i < 3; ++i) {
    const auto s = f.find_last_of('/');
    if (s == std::string::npos) return ".";
    f = f.substr(0, s);
  }
  return f.empty() ? "/" : f;
#endif
}

std::string UtcNow() {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char b[32];
  std::strftime(b, sizeof b, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return b;
}

}  // namespace

std::string ProvenanceJson(const ParamSet& params, const std::string& config_path, int jobs, double run_time_s,
                           const std::string& command_line) {
  nlohmann::ordered_json j;
  const std::string tree = SourceTree();
  const std::string q = "'" + ReplaceAll(tree, "'", "'\\''") + "'";
  const std::string commit = RunCommand("git -C " + q + " rev-parse HEAD 2>/dev/null");
  const std::string status = RunCommand("git -C " + q + " status --porcelain --untracked-files=no 2>/dev/null");
  const std::string untracked = RunCommand("git -C " + q + " status --porcelain 2>/dev/null | grep -c '^[?][?]'");
  j["git"] = {{"source_tree", tree},
              {"commit", commit.empty() ? "unknown" : commit},
              {"dirty", !status.empty()},
              {"modified_files", status.empty() ? 0 : static_cast<int>(std::count(status.begin(), status.end(), '\n') + 1)},
              {"untracked_files", untracked.empty() ? 0 : std::atoi(untracked.c_str())}};
#if defined(__clang__)
  const std::string compiler = std::string("clang ") + __clang_version__;
#elif defined(__GNUC__)
  const std::string compiler = std::string("gcc ") + __VERSION__;
#else
  const std::string compiler = "unknown";
#endif
  nlohmann::ordered_json build;
  build["compiler"] = compiler;
  build["cplusplus"] = static_cast<long>(__cplusplus);
#ifdef REVDMP_BUILD_FLAGS
  build["flags"] = REVDMP_BUILD_FLAGS;
#else
  build["flags"] = "not recorded by the build (add REVDMP_BUILD_FLAGS, see experiments/README.md)";
#endif
#ifdef __OPTIMIZE__
  build["optimized"] = true;
#else
  build["optimized"] = false;
#endif
#ifdef NDEBUG
  build["ndebug"] = true;
#else
  build["ndebug"] = false;
#endif
#if defined(__SANITIZE_ADDRESS__)
  build["sanitizers"] = "address";
#else
  build["sanitizers"] = "none";
#endif
  j["build"] = build;
  j["libraries"] = {
      {"eigen", std::to_string(EIGEN_WORLD_VERSION) + "." + std::to_string(EIGEN_MAJOR_VERSION) + "." +
                    std::to_string(EIGEN_MINOR_VERSION)},
      {"sundials", SUNDIALS_VERSION},
      {"matio", MATIO_VERSION_STR},
      {"nlohmann_json", std::to_string(NLOHMANN_JSON_VERSION_MAJOR) + "." + std::to_string(NLOHMANN_JSON_VERSION_MINOR) +
                            "." + std::to_string(NLOHMANN_JSON_VERSION_PATCH)},
      {"tomlplusplus", std::to_string(TOML_LIB_MAJOR) + "." + std::to_string(TOML_LIB_MINOR) + "." +
                           std::to_string(TOML_LIB_PATCH)},
      {"cli11", CLI11_VERSION}};
  // The kind's own libraries (an unregistered kind has none: the config was checked before).
  for (const ExperimentKind* k : RegisteredExperimentKinds())
    if (k->name == params.Str("experiment.kind") && k->libraries)
      for (const auto& [name, version] : k->libraries()) j["libraries"][name] = version;
  j["seed"] = params.Int("experiment.seed");
  j["config"] = config_path;
  j["command"] = command_line;
  j["jobs"] = jobs;
  j["date_utc"] = UtcNow();
  j["run_time_s"] = run_time_s;
  struct utsname u {};
  if (uname(&u) == 0) j["host"] = {{"system", u.sysname}, {"release", u.release}, {"machine", u.machine}};
  j["hardware_threads"] = std::thread::hardware_concurrency();
  return j.dump(2) + "\n";
}

namespace {

void PrintSummary(const Table& t, std::ostream& os) {
  std::vector<size_t> w(t.header.size(), 0);
  for (size_t i = 0; i < t.header.size(); ++i) w[i] = t.header[i].size();
  for (const auto& r : t.rows)
    for (size_t i = 0; i < r.size(); ++i) w[i] = std::max(w[i], r[i].size());
  auto line = [&](const std::vector<std::string>& r) {
    for (size_t i = 0; i < r.size(); ++i) {
      os << (i ? "  " : "  ") << r[i] << std::string(w[i] - r[i].size(), ' ');
    }
    os << "\n";
  };
  line(t.header);
  for (const auto& r : t.rows) line(r);
}

}  // namespace

// Free space an experiment's results directory needs at least (its tables
// and trajectories are a few MB at most).
constexpr unsigned long long kExperimentOutputBytes = 16ull << 20;

int RunExperimentCommand(const std::string& config_path, const std::string& out_dir_in, int jobs,
                         const std::vector<std::string>& data_override, const std::string& command_line,
                         const std::vector<std::string>& overrides) {
  const auto t0 = std::chrono::steady_clock::now();
  ExperimentConfig cfg = LoadExperimentConfig(config_path);
  for (const auto& o : overrides) ApplyOverride(&cfg, o);
  if (!cfg.sweep.empty())
    throw InputError(config_path + " has a [sweep] table (" + std::to_string(cfg.PointCount()) +
                     " points): run it with `revdmp sweep`");
  if (!data_override.empty()) {
    if (cfg.params.Bool("data.fixed"))
      throw InputError("--data: " + config_path + " keeps its own data (data.fixed = true)");
    std::vector<std::string> abs;
    char cwd[4096];
    const std::string here = getcwd(cwd, sizeof cwd) ? std::string(cwd) : std::string(".");
    for (const auto& d : data_override) abs.push_back(!d.empty() && d[0] == '/' ? d : here + "/" + d);
    cfg.params.Set("data.paths", abs, "--data");
  }
  if (jobs < 1) throw InputError("--jobs must be >= 1");
  const std::string out_dir = out_dir_in.empty() ? "results/" + cfg.params.Str("experiment.name") : out_dir_in;
  std::string out = out_dir;
  while (out.size() > 1 && out.back() == '/') out.pop_back();
  const auto slash = out.find_last_of('/');
  // Before the work: the results directory is written next to `out`.
  CheckOutputDirectory(slash == std::string::npos ? std::string(".") : (slash == 0 ? std::string("/") : out.substr(0, slash)),
                       kExperimentOutputBytes);

  const ExperimentOutput res = RunExperimentKind(cfg.params, cfg.dir, jobs);

  const std::string tmp = out + ".tmp-" + std::to_string(getpid());
  RemoveTree(tmp);
  MakeDirectories(tmp + "/metrics");
  WriteFileAtomically(tmp + "/config.toml", cfg.ResolvedToml());
  for (const auto& t : res.metrics) WriteFileAtomically(tmp + "/metrics/" + t.name + ".csv", t.ToCsv());
  WriteFileAtomically(tmp + "/metrics/summary.csv", res.summary.ToCsv());
  if (!res.trajectories.empty()) {
    MakeDirectories(tmp + "/trajectories");
    for (const auto& t : res.trajectories) WriteFileAtomically(tmp + "/trajectories/" + t.name + ".csv", t.ToCsv());
  }
  std::string notes;
  for (const auto& n : res.notes) notes += n + "\n";
  WriteFileAtomically(tmp + "/notes.txt", notes);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  WriteFileAtomically(tmp + "/provenance.json", ProvenanceJson(cfg.params, config_path, jobs, secs, command_line));
  if (Exists(out)) {
    const std::string old = out + ".old-" + std::to_string(getpid());
    if (std::rename(out.c_str(), old.c_str()) != 0) throw InputError("cannot replace '" + out + "'");
    if (std::rename(tmp.c_str(), out.c_str()) != 0) throw InputError("cannot rename '" + tmp + "' to '" + out + "'");
    RemoveTree(old);
  } else if (std::rename(tmp.c_str(), out.c_str()) != 0) {
    throw InputError("cannot rename '" + tmp + "' to '" + out + "'");
  }
  std::cout << cfg.params.Str("experiment.name") << " (" << cfg.params.Str("experiment.kind") << "): summary\n";
  PrintSummary(res.summary, std::cout);
  std::printf("wrote %s (%.1f s)\n", out.c_str(), secs);
  return 0;
}

}  // namespace revdmp
