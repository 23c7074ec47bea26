// `revdmp tune`: flags, then the library's TuneGains (src/revdmp/workflow/tuning.hpp).
#include "tune_cli.hpp"

#include "parse.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "revdmp/workflow/metrics.hpp"
#include "revdmp/workflow/prepare.hpp"
#include "revdmp/workflow/rollout.hpp"
#include "revdmp/io/demo_io.hpp"
#include "revdmp/models/builtin.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/error.hpp"
#include "revdmp/workflow/tuning.hpp"

namespace revdmp {

using tuning::Gain;
using tuning::GainProblemOptions;

// ---------------------------------------------------------------------------
// Command line

namespace {

// Blanks around a value are allowed (goal files are written by hand).
Eigen::VectorXd ParseValues(const std::string& what, const std::string& text) {
  return ParseVector(what, text, /*trim_blanks=*/true);
}

// One goal per line, values comma-separated; '#' comments and blank lines ignored.
std::vector<Eigen::VectorXd> ReadGoals(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError("--goals: cannot open '" + path + "'");
  std::vector<Eigen::VectorXd> goals;
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    const auto b = line.find_first_not_of(" \t\r");
    if (b == std::string::npos || line[b] == '#') continue;
    goals.push_back(ParseValues(path + " line " + std::to_string(n), line));
  }
  if (goals.empty()) throw InputError("--goals: '" + path + "' has no goal");
  return goals;
}

// "alpha_z=0.5:2,m=1:8" (the gains' own units).
void ParseBounds(const std::string& text, std::array<tuning::GainBound, tuning::kNumGains>* bounds) {
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    const auto eq = item.find('='), colon = item.find(':');
    if (eq == std::string::npos || colon == std::string::npos || colon < eq)
      throw InputError("--bounds: '" + item + "' is not of the form gain=lower:upper");
    Gain g;
    if (!tuning::FromString(item.substr(0, eq), &g))
      throw InputError("--bounds: unknown gain '" + item.substr(0, eq) + "' (valid: alpha_z, m, alpha_y, epsilon, lambda)");
    const Eigen::VectorXd lo = ParseValues("--bounds " + item, item.substr(eq + 1, colon - eq - 1));
    const Eigen::VectorXd hi = ParseValues("--bounds " + item, item.substr(colon + 1));
    (*bounds)[static_cast<size_t>(g)] = {lo(0), hi(0)};
  }
}

void CheckOutputDir(const std::string& path) {
  const auto slash = path.find_last_of('/');
  const std::string dir = slash == std::string::npos ? "." : (slash == 0 ? "/" : path.substr(0, slash));
  if (access(dir.c_str(), W_OK) != 0) throw InputError("output directory '" + dir + "' does not exist or is not writable");
}

template <typename E>
E ParseChoice(const std::string& flag, const std::string& value, std::initializer_list<E> all) {
  E e{};
  if (FromString(value, &e)) return e;
  std::string valid;
  for (E v : all) valid += (valid.empty() ? "" : ", ") + ToString(v);
  throw InputError(flag + ": unknown value '" + value + "' (valid: " + valid + ")");
}

struct TuneFlags {
  std::string demo, output, vmax, amax, solver = "ipopt", free = "alpha_z,m,alpha_y", goals_file, bounds, summary;
  std::vector<std::string> goals;
  int index = 0;
  double rate = 0.0, glitch_ratio = 20.0;
  std::string glitches = "error";
  int basis = 0;
  double ridge = 1e-9, alpha_z = 0.0, alpha_y = 0.0, epsilon = 1e-2, gating_m = 3.0;
  std::string gating_support = "phase-end", forcing_terms = "two";
  bool no_reverse = false, allow_slowdown = false, derivative_test = false, dry_run = false;
  double tail = 0.25, margin = 1e-4, reverse_weight = 0.0, smoothness_weight = 0.0, duration_weight = 1.0;
  double verify_dt = 0.0, max_step = 0.0, screen = 0.5;
  int max_iter = 200, max_evals = 400, print_level = 0, peak_window = 4;
  std::vector<std::string> ipopt_options;
};

int RunTune(const TuneFlags& f) {
  CheckOutputDir(f.output);
  if (!f.summary.empty()) CheckOutputDir(f.summary);
  TuneOptions o;
  o.solver = ParseChoice("--solver", f.solver,
                         {TuneSolver::kIpopt, TuneSolver::kNloptSlsqp, TuneSolver::kNloptMma, TuneSolver::kNloptCobyla});
  o.problem.free = tuning::ParseGainList(f.free);
  o.problem.v_max = ParseValues("--vmax", f.vmax);
  if (!f.amax.empty()) o.problem.a_max = ParseValues("--amax", f.amax);
  if (!f.goals_file.empty()) o.problem.goals = ReadGoals(f.goals_file);
  for (const auto& g : f.goals) o.problem.goals.push_back(ParseValues("--goal", g));
  if (!f.bounds.empty()) ParseBounds(f.bounds, &o.problem.bounds);
  o.problem.reverse = !f.no_reverse;
  o.problem.tail = f.tail;
  o.problem.margin = f.margin;
  o.problem.max_step = f.max_step;
  o.problem.reverse_weight = f.reverse_weight;
  o.problem.smoothness_weight = f.smoothness_weight;
  o.problem.duration_weight = f.duration_weight;
  o.ipopt.max_iterations = f.max_iter;
  o.ipopt.print_level = f.print_level;
  o.ipopt.derivative_test = f.derivative_test;
  for (const auto& kv : f.ipopt_options) {
    const auto eq = kv.find('=');
    if (eq == std::string::npos || eq == 0) throw InputError("--ipopt-option: '" + kv + "' is not of the form name=value");
    o.ipopt.extra_options.emplace_back(kv.substr(0, eq), kv.substr(eq + 1));
  }
  o.nlopt.max_evaluations = f.max_evals;
  o.verify_dt = f.verify_dt;
  o.screen = f.screen;
  o.peak_window = f.peak_window;
  o.allow_slowdown = f.allow_slowdown;

  RdmpOptions base;
  base.basis_count = f.basis;
  base.regression.ridge = f.ridge;
  base.alpha_z = f.alpha_z;
  base.alpha_y = f.alpha_y;
  base.epsilon = f.epsilon;
  base.gating_m = f.gating_m;
  base.gating_support = ParseChoice("--gating-support", f.gating_support, {GatingSupport::kPhaseEnd, GatingSupport::kAsymptotic});
  base.forcing_terms = ParseChoice("--forcing-terms", f.forcing_terms, {ForcingTerms::kSingle, ForcingTerms::kTwo});

  PrepareOptions prep;
  prep.load.index = f.index;
  prep.load.rate_hz = f.rate;
  prep.glitches = ParseChoice("--glitches", f.glitches,
                              {GlitchPolicy::kError, GlitchPolicy::kRepair, GlitchPolicy::kExclude, GlitchPolicy::kIgnore});
  prep.glitch_detection.ratio_threshold = f.glitch_ratio;
  std::vector<std::string> notes;
  const Demonstration demo = PrepareDemonstration(f.demo, prep, &notes);
  if (o.problem.v_max.size() != demo.dofs()) {
    throw InputError("--vmax has " + std::to_string(o.problem.v_max.size()) + " values; " + demo.source + " has " +
                     std::to_string(demo.dofs()) + " DOFs");
  }
  if (o.problem.a_max.size() != 0 && o.problem.a_max.size() != demo.dofs()) {
    throw InputError("--amax: acceleration limit has " + std::to_string(o.problem.a_max.size()) + " values; " +
                     demo.source + " has " + std::to_string(demo.dofs()) + " DOFs");
  }

  if (f.dry_run) {
    // The base model against the limits, without solving: the same checks of
    // the input as a solve, the dense check of the default gains.
    std::string err;
    if (!o.IsValid(&err)) throw InputError("tune options: " + err);
    const tuning::GainProblem p(demo, base, o.problem);
    const LimitCheck c = CheckLimits(p.base_model(), o.problem, DenseCheckSpacing(demo, o));
    for (const auto& n : notes) std::printf("note: %s\n", n.c_str());
    std::printf("default gains (%s): max |v|/v_max = %.9g (%s); peak speed per DOF:", p.ReferenceGains().ToString().c_str(),
                c.velocity_ratio, c.where.c_str());
    for (Eigen::Index j = 0; j < c.peak_speed.size(); ++j) std::printf("%s%.9g", j ? "," : " ", c.peak_speed(j));
    std::printf(" (dense CVODE rollout, %ld samples per DOF; --dry-run: nothing solved or written)\n", c.samples);
    if (!f.summary.empty()) {
      nlohmann::json j;
      j["status"] = "dry-run";
      j["source"] = demo.source;
      j["dof_names"] = demo.dof_names;
      j["initial_peak_speed"] = std::vector<double>(c.peak_speed.data(), c.peak_speed.data() + c.peak_speed.size());
      j["initial_velocity_ratio"] = c.velocity_ratio;
      j["initial_acceleration_ratio"] = c.acceleration_ratio;
      j["where"] = c.where;
      j["dense_samples"] = c.samples;
      WriteFileAtomically(f.summary, j.dump(2) + "\n");
    }
    return 0;
  }

  RdmpModel model;
  const TuneSummary s = TuneGains(demo, base, o, &model);
  for (const auto& n : notes) std::printf("note: %s\n", n.c_str());
  std::fputs(s.FullReport().c_str(), stdout);
  if (!f.summary.empty()) WriteFileAtomically(f.summary, s.ToJson() + "\n");
  if (s.status == TuneStatus::kFeasible || s.status == TuneStatus::kFeasibleSlowed) {
    model.info.notes.insert(model.info.notes.begin(), notes.begin(), notes.end());
    const Primitive p = MakePrimitive(model);
    SaveModel(f.output, p);
    std::printf("wrote %s\n", f.output.c_str());
    return 0;
  }
  std::fprintf(stderr, "revdmp tune: %s: %s\n", ToString(s.status).c_str(), s.message.c_str());
  return s.status == TuneStatus::kInfeasible ? 5 : 6;
}

}  // namespace

void AddTuneCommand(CLI::App& app, SubcommandHooks* hooks) {
  auto flags = std::make_shared<TuneFlags>();
  CLI::App* t = app.add_subcommand(
      "tune",
      "Tune the reversible DMP's gains under velocity (and acceleration) limits with Ipopt or NLopt; weights are "
      "refitted by least squares for every candidate. Exit status: 0 written, 2 bad input, 5 limits infeasible at the "
      "demonstrated timing (no model written unless --allow-slowdown), 6 optimiser failure");
  TuneFlags& f = *flags;
  t->add_option("demo", f.demo, "Demonstration file (.csv or .mat)")->required();
  t->add_option("-o,--output", f.output, "Tuned model file to write (JSON)")->required();
  t->add_option("--vmax", f.vmax, "Velocity limit per DOF [units/s]: v1,v2,...")->required();
  t->add_option("--amax", f.amax, "Acceleration limit per DOF [units/s^2]: a1,a2,... (sample points; see tune_report.md)");
  t->add_option("--solver", f.solver, "ipopt, nlopt-slsqp, nlopt-mma or nlopt-cobyla")->capture_default_str();
  t->add_option("--free", f.free, "Free gains: any of alpha_z, m, alpha_y, epsilon, lambda (time scale)")->capture_default_str();
  t->add_option("--goals", f.goals_file, "File of new goals (one per line: v1,v2,...) whose runs must respect the limits");
  t->add_option("--goal", f.goals, "A new goal v1,v2,... (repeatable)");
  t->add_option("--bounds", f.bounds, "Bounds gain=lower:upper,... in the gains' units (defaults: alpha_z 0.5..2 x, m 0.5..12, "
                                      "alpha_y 0.1..10 x, epsilon 1e-4..0.1, lambda 0.05..1)");
  t->add_flag("--no-reverse", f.no_reverse, "Do not constrain the reversal (forward for T, then lambda = -1)");
  t->add_flag("--allow-slowdown", f.allow_slowdown, "If infeasible at the demonstrated timing, write the slowed model");
  t->add_option("--tail", f.tail, "Runs continue for tail * T beyond T")->capture_default_str();
  t->add_option("--margin", f.margin, "Relative tightening of the limits at the sample points")->capture_default_str();
  t->add_option("--max-step", f.max_step, "RK4 step [s] of the optimiser's rollouts (0 = sample spacing)")->capture_default_str();
  t->add_option("--reverse-weight", f.reverse_weight, "Weight of the reversal's error in the objective")->capture_default_str();
  t->add_option("--smoothness-weight", f.smoothness_weight, "Weight of the mean squared normalised acceleration")->capture_default_str();
  t->add_option("--duration-weight", f.duration_weight, "Weight of the squared lengthening 100 (1/lambda - 1)")->capture_default_str();
  t->add_option("--screen", f.screen, "Give the optimiser only sample points with |v|/v_max >= this at its start (0 = all)")
      ->capture_default_str();
  t->add_option("--peak-window", f.peak_window,
                "Of those, only the points within this many samples of a peak of |v|/v_max (-1 = all)")
      ->capture_default_str();
  t->add_option("--verify-dt", f.verify_dt, "Output spacing [s] of the dense check (0 = min(1 ms, spacing/5))")->capture_default_str();
  t->add_option("--max-iter", f.max_iter, "Ipopt iteration limit")->capture_default_str();
  t->add_option("--max-evals", f.max_evals, "NLopt evaluation limit")->capture_default_str();
  t->add_option("--print-level", f.print_level, "Ipopt print level (0 = silent)")->capture_default_str();
  t->add_flag("--derivative-test", f.derivative_test, "Run Ipopt's first-order derivative test");
  t->add_flag("--dry-run", f.dry_run,
              "Only check the default gains against the limits (dense rollout: ratio, peak speed per DOF); solve and "
              "write nothing but --summary");
  t->add_option("--ipopt-option", f.ipopt_options, "Any Ipopt option name=value (repeatable), e.g. mu_strategy=monotone");
  t->add_option("--summary", f.summary, "Write the summary as JSON to this file");
  t->add_option("--index", f.index, "Demonstration index inside a MAT-file (0-based)")->check(CLI::NonNegativeNumber);
  t->add_option("--rate", f.rate, "Sampling rate [Hz] for files without time stamps")->check(CLI::PositiveNumber);
  t->add_option("--glitches", f.glitches, "error, repair, exclude or ignore (see learn --help)")->capture_default_str();
  t->add_option("--glitch-ratio", f.glitch_ratio, "Glitch threshold in typical steps")->capture_default_str();
  t->add_option("--basis", f.basis, "Number of basis functions (0 = default)")->check(CLI::NonNegativeNumber);
  t->add_option("--ridge", f.ridge, "Least-squares regularisation")->capture_default_str();
  t->add_option("--alpha-z", f.alpha_z, "Starting phase rate [1/s] (0 = 2 atanh(1 - epsilon) / T)");
  t->add_option("--alpha-y", f.alpha_y, "Starting LDE gain [1/s] (0 = 4 / T)");
  t->add_option("--epsilon", f.epsilon, "Starting phase offset")->capture_default_str();
  t->add_option("--gating-m", f.gating_m, "Starting gating exponent")->capture_default_str();
  t->add_option("--gating-support", f.gating_support, "phase-end or asymptotic")->capture_default_str();
  t->add_option("--forcing-terms", f.forcing_terms, "single or two")->capture_default_str();
  hooks->commands.emplace_back(t, [flags] { return RunTune(*flags); });
}

}  // namespace revdmp
