// The main job. See showcase.hpp.
#include "revdmp/experiments/showcase.hpp"

#include <dirent.h>
#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "revdmp/models/registry.hpp"
#include "revdmp/orientation.hpp"
#include "revdmp/workflow/prepare.hpp"
#include "revdmp/error.hpp"

namespace revdmp {

namespace {

std::vector<std::string> ExpandPaths(const std::vector<std::string>& paths) {
  std::vector<std::string> files;
  for (const auto& p : paths) {
    struct stat st {};
    if (stat(p.c_str(), &st) != 0) throw InputError("'" + p + "' does not exist");
    if (S_ISDIR(st.st_mode)) {
      DIR* d = opendir(p.c_str());
      if (!d) throw InputError("cannot read directory '" + p + "'");
      std::vector<std::string> found;
      while (dirent* e = readdir(d)) {
        const std::string name = e->d_name;
        auto ends = [&](const char* ext) {
          const std::string x = ext;
          return name.size() > x.size() && name.compare(name.size() - x.size(), x.size(), x) == 0;
        };
        if (ends(".csv") || ends(".mat")) found.push_back(p + "/" + name);
      }
      closedir(d);
      std::sort(found.begin(), found.end());
      files.insert(files.end(), found.begin(), found.end());
    } else {
      files.push_back(p);
    }
  }
  return files;
}

double Worst(const std::vector<DofErrors>& e, double (DofErrors::*f)() const) {
  double w = 0.0;
  for (const auto& d : e) w = std::max(w, (d.*f)());
  return w;
}

}  // namespace

ShowcaseRow MeasurePrimitive(const Primitive& p, const Demonstration& demo) {
  ShowcaseRow row;
  row.model = p.kind();
  auto sys = p.MakeSystem();
  const Eigen::VectorXd range = DofRanges(demo);
  const int D = demo.dofs();
  RolloutOptions cv;  // CVODE BDF, rtol 1e-8
  const auto rep = ReproductionErrors(*sys, demo, cv);
  row.rmse = Worst(rep, &DofErrors::rmse_pct);
  row.max = Worst(rep, &DofErrors::max_pct);
  RolloutOptions rk;
  rk.integrator = IntegratorKind::kRk4;
  rk.step = 0.001;
  row.rmse_rk4 = Worst(ReproductionErrors(*sys, demo, rk), &DofErrors::rmse_pct);

  // Reversal: forward for T, then lambda = -1 for T.
  const double T = demo.duration();
  const int n = 1000;
  RolloutOptions rv;
  rv.dt = T / n;
  rv.duration = 2.0 * T;
  rv.schedule = SpeedSchedule({{0.0, 1.0}, {T, -1.0}});
  rv.cvode.max_num_steps = 20000;
  try {
    const Trajectory tr = Rollout(*sys, rv);
    double retrace = 0.0;
    for (int k = 0; k <= n; ++k) {
      for (int j = 0; j < D; ++j) {
        retrace = std::max(retrace, std::abs(tr.y(2 * n - k, j) - tr.y(k, j)) / range(j));
      }
    }
    row.retrace = 100.0 * retrace;
    double back = 0.0;
    for (int j = 0; j < D; ++j) back = std::max(back, std::abs(tr.y(2 * n, j) - demo.y(0, j)) / range(j));
    row.back_to_start = 100.0 * back;
  } catch (const NumericalError& e) {
    row.failure = std::string("reversal failed: ") + e.what();
    row.retrace = row.back_to_start = INFINITY;
  }

  // Goal generalisation: every goal moved by +10 % of its DOF's range; run to 2T.
  Eigen::VectorXd g = demo.y.row(demo.samples() - 1).transpose() + 0.1 * range;
  RolloutOptions gg;
  gg.dt = T / 100.0;
  gg.duration = 2.0 * T;
  gg.goal = g;
  gg.start = demo.y.row(0).transpose();
  try {
    const Trajectory tr = Rollout(*sys, gg);
    double end = 0.0;
    for (int j = 0; j < D; ++j) end = std::max(end, std::abs(tr.y(tr.y.rows() - 1, j) - g(j)) / range(j));
    row.goal_end = 100.0 * end;
  } catch (const NumericalError& e) {
    row.failure += std::string(row.failure.empty() ? "" : "; ") + "new goal failed: " + e.what();
    row.goal_end = INFINITY;
  }
  return row;
}

int RunShowcase(const ShowcaseOptions& options, std::ostream& out) {
  const std::vector<std::string> files = ExpandPaths(options.paths);
  if (files.empty()) throw InputError("no .csv or .mat files found");
  PrepareOptions prep;
  if (!FromString(options.glitches, &prep.glitches)) throw InputError("--glitches: unknown value '" + options.glitches + "'");
  char line[512];
  std::snprintf(line, sizeof line, "%-34s %-5s %9s %9s %9s %10s %10s %10s\n", "demonstration (first)", "model", "RMSE%",
                "max%", "RMSE%rk4", "retrace%", "back@y0%", "goal+10%");
  out << "Errors in % of each DOF's range (worst DOF). RMSE/max: reproduction (CVODE BDF, rtol 1e-8);\n"
         "RMSE%rk4: RK4 at 1 ms; retrace: forward for T then lambda = -1 for T, max distance to the\n"
         "forward path; back@y0: distance to the start after it; goal+10%: endpoint error at 2T for\n"
         "goals shifted by 10% of the range. dmp's reversal is the naive one (tau negated).\n\n"
      << line;
  int failures = 0;
  for (const auto& f : files) {
    std::vector<std::string> notes;
    Demonstration demo;
    try {
      prep.load.index = 0;
      const bool is_csv = f.size() > 4 && (f.substr(f.size() - 4) == ".csv" || f.substr(f.size() - 4) == ".CSV");
      prep.load.rate_hz = is_csv ? options.csv_rate : options.mat_rate;
      demo = PrepareDemonstration(f, prep, &notes);
    } catch (const InputError& e) {
      out << "  " << f << ": cannot load: " << e.what() << "\n";
      ++failures;
      continue;
    }
    std::string name = f.substr(f.find_last_of('/') == std::string::npos ? 0 : f.find_last_of('/') + 1);
    if (HasOrientationColumns(demo.dof_names)) {  // not position DOFs: the pose models' (revdmp experiment orientation)
      out << "  " << name << ": skipped: orientation columns (a pose; learn it with --model pose)\n";
      continue;
    }
    for (const char* kind : {"rdmp", "dmp"}) {
      try {
        const Primitive p = Learn(kind, {demo});
        ShowcaseRow r = MeasurePrimitive(p, demo);
        std::snprintf(line, sizeof line, "%-34s %-5s %9.4f %9.4f %9.4f %10.4g %10.4g %10.4f\n", name.c_str(), r.model.c_str(),
                      r.rmse, r.max, r.rmse_rk4, r.retrace, r.back_to_start, r.goal_end);
        out << line;
        if (!r.failure.empty()) out << "      (" << r.failure << ")\n";
      } catch (const std::exception& e) {
        out << "  " << name << " " << kind << ": failed: " << e.what() << "\n";
        ++failures;
      }
    }
    for (const auto& n : notes) out << "      note: " << n << "\n";
  }
  out.flush();
  return failures == 0 ? 0 : 1;
}

}  // namespace revdmp
