// `revdmp fit-report`: every fitting method on every demonstration. See
// fit_report.hpp.
#include "fit_report.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <mutex>
#include <sstream>
#include <thread>

#include "fit_flags.hpp"
#include "revdmp/workflow/metrics.hpp"
#include "revdmp/workflow/prepare.hpp"
#include "revdmp/io/demo_io.hpp"
#include "revdmp/error.hpp"

namespace revdmp {

namespace {

struct FitReportFlags {
  std::vector<std::string> files;
  std::string out;
  std::string basis = "10,20,50";
  std::string methods = "lwr,ls,ceres-target,ceres-trajectory";
  std::string demos = "all";
  bool multi = false, no_single = false;
  int jobs = 1;
  double rate = 0.0;
  std::string glitches = "error";
  FitFlags fit;
};

std::vector<std::string> SplitList(const std::string& text) {
  std::vector<std::string> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) out.push_back(item);
  return out;
}

std::vector<int> ParseBasis(const std::string& text) {
  std::vector<int> out;
  for (const std::string& item : SplitList(text)) {
    char* end = nullptr;
    const long v = std::strtol(item.c_str(), &end, 10);
    if (item.empty() || end != item.c_str() + item.size() || v < 2 || v > 1000)
      throw InputError("--basis: '" + item + "' is not a basis count in 2..1000");
    out.push_back(static_cast<int>(v));
  }
  if (out.empty()) throw InputError("--basis: no value given");
  return out;
}

std::vector<FitMethod> ParseMethods(const std::string& text) {
  std::vector<FitMethod> out;
  for (const std::string& item : SplitList(text)) {
    FitMethod m;
    if (!FromString(item, &m)) throw InputError("--methods: unknown method '" + item + "' (valid: " + ValidFitMethods() + ")");
    out.push_back(m);
  }
  if (out.empty()) throw InputError("--methods: no method given");
  return out;
}

/// "all", or 0-based indices "i,j,..." or a range "i-j" (inclusive): the
/// demonstrations of each file that are fitted; indices beyond a file's count
/// are refused.
std::vector<int> ParseDemoSelection(const std::string& text, int count, const std::string& file) {
  std::vector<int> out;
  if (text == "all") {
    for (int i = 0; i < count; ++i) out.push_back(i);
    return out;
  }
  auto index = [&](const std::string& item) {
    char* end = nullptr;
    const long v = std::strtol(item.c_str(), &end, 10);
    if (item.empty() || end != item.c_str() + item.size() || v < 0)
      throw InputError("--demos: '" + item + "' is not a 0-based index (give all, i,j,... or i-j)");
    if (v >= count)
      throw InputError("--demos: index " + item + " is out of range for " + file + ", which has " + std::to_string(count) +
                       " demonstration(s)");
    return static_cast<int>(v);
  };
  const auto dash = text.find('-');
  if (dash != std::string::npos) {
    const int a = index(text.substr(0, dash)), b = index(text.substr(dash + 1));
    if (b < a) throw InputError("--demos: empty range '" + text + "'");
    for (int i = a; i <= b; ++i) out.push_back(i);
    return out;
  }
  for (const std::string& item : SplitList(text)) {
    const int i = index(item);
    if (std::find(out.begin(), out.end(), i) != out.end()) throw InputError("--demos: index " + item + " given twice");
    out.push_back(i);
  }
  if (out.empty()) throw InputError("--demos: no index given");
  return out;
}

struct FileData {
  std::string path, name;  // name: the file name without directory
  std::vector<int> indices;  // of demos in the file
  std::vector<Demonstration> demos;
};

struct Task {
  int file = 0;
  int demo = -1;  // index into FileData::demos; -1: the multi-demonstration model
  int basis = 0;
  FitMethod method = FitMethod::kLeastSquares;
};

/// Evaluates `model` on `demo` with CVODE (the RolloutOptions defaults: BDF,
/// rtol 1e-8, atol 1e-10) at lambda = T / T_demo.
std::vector<DofErrors> Evaluate(const RdmpModel& model, const Demonstration& demo) {
  RdmpSystem sys(model);
  return ReproductionErrors(sys, demo, RolloutOptions{}, DemonstrationSpeed(model, demo));
}

std::string Csv(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

std::string Quote(const std::string& s) {
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c == '\n' ? ' ' : c);
  return q + "\"";
}

/// Rows of one task.
std::string RunTask(const Task& task, const std::vector<FileData>& files, const CeresFitOptions& fit_options) {
  const FileData& f = files[static_cast<size_t>(task.file)];
  RdmpOptions options;
  options.basis_count = task.basis;
  std::vector<int> evaluated;
  if (task.demo >= 0) evaluated.push_back(task.demo);
  else for (int i = 0; i < static_cast<int>(f.demos.size()); ++i) evaluated.push_back(i);
  std::string status = "ok";
  RdmpModel model;
  CeresFitSummary summary;
  const auto t0 = std::chrono::steady_clock::now();
  bool fitted = false;
  try {
    if (task.demo >= 0) model = FitRdmp(f.demos[static_cast<size_t>(task.demo)], options, task.method, fit_options, &summary);
    else model = FitRdmpToDemonstrations(f.demos, options, task.method, fit_options, &summary);
    fitted = true;
  } catch (const NumericalError& e) {
    status = std::string("fit failed: ") + e.what();
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::string rows;
  for (int i : evaluated) {
    const Demonstration& d = f.demos[static_cast<size_t>(i)];
    std::vector<DofErrors> errs;
    std::string st = status;
    if (fitted) {
      try {
        errs = Evaluate(model, d);
      } catch (const NumericalError& e) {
        st = std::string("rollout failed: ") + e.what();
      }
    }
    for (int j = 0; j < d.dofs(); ++j) {
      const bool have = j < static_cast<int>(errs.size());
      const FitInfo& fi = model.info.fit;
      rows += f.name + "," + (task.demo >= 0 ? "single" : "multi") + "," + std::to_string(f.indices[static_cast<size_t>(i)]) + "," +
              ToString(task.method) + "," + std::to_string(task.basis) + "," + d.dof_names[static_cast<size_t>(j)] +
              "," + Csv(have ? errs[static_cast<size_t>(j)].rmse_pct() : NAN) + "," +
              Csv(have ? errs[static_cast<size_t>(j)].max_pct() : NAN) + "," + Csv(seconds) + "," +
              (fitted && fi.converged ? "1" : "0") + "," + std::to_string(fitted ? fi.iterations : 0) + "," +
              Csv(fitted && IsCeresMethod(task.method) ? fi.final_error_pct : -1.0) + "," +
              Csv(fitted ? summary.step_check_error_pct : -1.0) + "," + Quote(st) + "\n";
    }
  }
  return rows;
}

int RunFitReport(const FitReportFlags& fl) {
  if (fl.jobs < 1) throw InputError("--jobs = " + std::to_string(fl.jobs) + "; expected >= 1");
  if (fl.no_single && !fl.multi) throw InputError("--no-single needs --multi (there would be nothing to fit)");
  const std::vector<int> bases = ParseBasis(fl.basis);
  const std::vector<FitMethod> methods = ParseMethods(fl.methods);
  const CeresFitOptions fit_options = fl.fit.CeresOptions();
  WriteFileAtomically(fl.out + ".check", "");  // the output directory is writable
  std::remove((fl.out + ".check").c_str());

  // Every input first: a bad file is refused before any fit.
  PrepareOptions prep;
  prep.load.rate_hz = fl.rate;
  if (!FromString(fl.glitches, &prep.glitches))
    throw InputError("--glitches: unknown value '" + fl.glitches + "' (valid: error, repair, exclude, ignore)");
  std::vector<FileData> files;
  for (const std::string& path : fl.files) {
    FileData f;
    f.path = path;
    const auto slash = path.find_last_of('/');
    f.name = slash == std::string::npos ? path : path.substr(slash + 1);
    f.indices = ParseDemoSelection(fl.demos, CountDemonstrations(path), path);
    for (int i : f.indices) {
      PrepareOptions p = prep;
      p.load.index = i;
      std::vector<std::string> notes;
      f.demos.push_back(PrepareDemonstration(path, p, &notes));
    }
    files.push_back(std::move(f));
  }

  std::vector<Task> tasks;
  for (int fi = 0; fi < static_cast<int>(files.size()); ++fi) {
    for (int N : bases) {
      for (FitMethod m : methods) {
        if (!fl.no_single)
          for (int i = 0; i < static_cast<int>(files[static_cast<size_t>(fi)].demos.size()); ++i) tasks.push_back({fi, i, N, m});
        if (fl.multi && m != FitMethod::kLwr) tasks.push_back({fi, -1, N, m});
      }
    }
  }
  // Longest first (trajectory fits, large N), for a balanced pool.
  std::stable_sort(tasks.begin(), tasks.end(), [](const Task& a, const Task& b) {
    const auto weight = [](const Task& t) {
      return (t.method == FitMethod::kCeresTrajectory ? 100 : 1) * t.basis * (t.demo < 0 ? 7 : 1);
    };
    return weight(a) > weight(b);
  });

  std::vector<std::string> rows(tasks.size());
  std::atomic<size_t> next{0}, done{0};
  std::mutex mu;
  std::exception_ptr error;
  const auto t0 = std::chrono::steady_clock::now();
  auto worker = [&] {
    for (size_t k = next++; k < tasks.size(); k = next++) {
      try {
        rows[k] = RunTask(tasks[k], files, fit_options);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mu);
        if (!error) error = std::current_exception();
        next = tasks.size();
        return;
      }
      const size_t n = ++done;
      std::lock_guard<std::mutex> lock(mu);
      const Task& t = tasks[k];
      std::fprintf(stderr, "[%zu/%zu %.0f s] %s %s %s N=%d\n", n, tasks.size(),
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(),
                   files[static_cast<size_t>(t.file)].name.c_str(),
                   t.demo < 0 ? "multi"
                              : ("#" + std::to_string(files[static_cast<size_t>(t.file)].indices[static_cast<size_t>(t.demo)])).c_str(),
                   ToString(t.method).c_str(), t.basis);
    }
  };
  std::vector<std::thread> pool;
  for (int j = 0; j < std::min<int>(fl.jobs, static_cast<int>(tasks.size())); ++j) pool.emplace_back(worker);
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);

  std::string csv = "file,model,demo,method,basis,dof,rmse_pct,max_pct,fit_seconds,converged,iterations,fit_error_pct,step_check_pct,status\n";
  for (const auto& r : rows) csv += r;
  WriteFileAtomically(fl.out, csv);
  std::printf("%zu fits on %zu file(s) in %.1f s -> %s\n", tasks.size(), files.size(),
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), fl.out.c_str());
  return 0;
}

}  // namespace

void AddFitReportCommand(CLI::App& app, SubcommandHooks* hooks) {
  auto fl = std::make_shared<FitReportFlags>();
  CLI::App* cmd = app.add_subcommand(
      "fit-report", "Fit every demonstration of the files with each method and N; CVODE rollout errors as CSV");
  cmd->add_option("files", fl->files, "Demonstration files (.mat, .csv)")->required();
  cmd->add_option("-o,--output", fl->out, "CSV to write")->required();
  cmd->add_option("--basis", fl->basis, "Basis counts N, comma-separated")->capture_default_str();
  cmd->add_option("--methods", fl->methods, "Methods, comma-separated")->capture_default_str();
  cmd->add_option("--demos", fl->demos, "Demonstrations of each file: all, 0-based indices i,j,... or a range i-j")
      ->capture_default_str();
  cmd->add_flag("--multi", fl->multi, "Also one model per file and N for all its selected demonstrations");
  cmd->add_flag("--no-single", fl->no_single, "With --multi: only the multi-demonstration models");
  cmd->add_option("-j,--jobs", fl->jobs, "Fits run in parallel")->capture_default_str();
  cmd->add_option("--rate", fl->rate, "Sampling rate [Hz] for files without time stamps");
  cmd->add_option("--glitches", fl->glitches, "Glitch policy (see learn --help)")->capture_default_str();
  fl->fit.Add(cmd, false);
  hooks->commands.emplace_back(cmd, [fl] { return RunFitReport(*fl); });
}

}  // namespace revdmp
