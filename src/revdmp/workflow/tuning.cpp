// Gain tuning. See tuning.hpp.
#include "revdmp/workflow/tuning.hpp"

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

namespace revdmp {

using tuning::Gain;
using tuning::GainProblem;
using tuning::GainProblemOptions;
using tuning::SolverRunSummary;
using tuning::SolverStatus;

std::string ToString(TuneSolver s) {
  switch (s) {
    case TuneSolver::kIpopt: return "ipopt";
    case TuneSolver::kNloptSlsqp: return "nlopt-slsqp";
    case TuneSolver::kNloptMma: return "nlopt-mma";
    case TuneSolver::kNloptCobyla: return "nlopt-cobyla";
  }
  return "unknown";
}

bool FromString(const std::string& s, TuneSolver* v) {
  for (TuneSolver t : {TuneSolver::kIpopt, TuneSolver::kNloptSlsqp, TuneSolver::kNloptMma, TuneSolver::kNloptCobyla}) {
    if (s == ToString(t)) {
      *v = t;
      return true;
    }
  }
  return false;
}

std::string ToString(TuneStatus s) {
  switch (s) {
    case TuneStatus::kFeasible: return "feasible";
    case TuneStatus::kFeasibleSlowed: return "feasible-slowed";
    case TuneStatus::kInfeasible: return "infeasible";
    case TuneStatus::kFailure: return "failure";
  }
  return "unknown";
}

bool TuneOptions::IsValid(std::string* error) const {
  auto bad = [&](const char* name, double v, const char* c) {
    if (error) {
      std::ostringstream os;
      os << name << " = " << v << ". Violated constraint: " << c;
      *error = os.str();
    }
    return false;
  };
  if (!problem.IsValid(error)) return false;
  if (!ipopt.IsValid(error)) return false;
  if (!nlopt.IsValid(error)) return false;
  if (!(verify_dt >= 0.0) || !std::isfinite(verify_dt)) return bad("verify_dt", verify_dt, "verify_dt >= 0");
  if (!(verify_tolerance >= 0.0) || !std::isfinite(verify_tolerance))
    return bad("verify_tolerance", verify_tolerance, "verify_tolerance >= 0");
  if (!(max_refinements >= 0)) return bad("max_refinements", max_refinements, "max_refinements >= 0");
  if (!(screen >= 0.0 && screen < 1.0)) return bad("screen", screen, "0 <= screen < 1");
  if (!(peak_window >= -1)) return bad("peak_window", peak_window, "peak_window >= -1");
  return true;
}

// ---------------------------------------------------------------------------
// Dense check

LimitCheck CheckLimits(const RdmpModel& model, const GainProblemOptions& o, double dt) {
  RdmpSystem sys(model);
  const int D = model.dofs();
  const double T = model.duration;
  if (o.v_max.size() != D)
    throw InputError("velocity limit has " + std::to_string(o.v_max.size()) + " values; the model has " +
                     std::to_string(D) + " DOFs");
  const bool acc = o.a_max.size() > 0;
  if (acc && o.a_max.size() != D)
    throw InputError("acceleration limit has " + std::to_string(o.a_max.size()) + " values; the model has " +
                     std::to_string(D) + " DOFs");
  Eigen::VectorXd y0(D), g0(D);
  for (int j = 0; j < D; ++j) {
    y0(j) = model.amplitude[static_cast<size_t>(j)].y0;
    g0(j) = model.amplitude[static_cast<size_t>(j)].g;
  }
  std::vector<Eigen::VectorXd> goals{g0};
  goals.insert(goals.end(), o.goals.begin(), o.goals.end());
  LimitCheck c;
  c.peak_speed = Eigen::VectorXd::Zero(D);
  const int n = sys.state_size();
  Eigen::VectorXd x(n), xd(n), a(n);
  Eigen::MatrixXd J(n, n);
  auto scan = [&](const Trajectory& tr, const std::string& run, double t_from) {
    for (Eigen::Index k = 0; k < tr.t.size(); ++k) {
      if (tr.t(k) < t_from) continue;
      sys.SetSpeed(tr.lambda(k));
      x = tr.state.row(k).transpose();
      sys.Derivatives(tr.t(k), x, xd);
      if (acc) {
        sys.Jacobian(tr.t(k), x, J);
        a.noalias() = J * xd;
      }
      ++c.samples;
      for (int j = 0; j < D; ++j) {
        const double v = std::abs(xd(1 + j));
        c.peak_speed(j) = std::max(c.peak_speed(j), v);
        const double r = v / o.v_max(j);
        if (r > c.velocity_ratio) {
          c.velocity_ratio = r;
          std::ostringstream os;
          os.precision(6);
          os << run << ", DOF '" << model.dof_names[static_cast<size_t>(j)] << "', t = " << tr.t(k) << " s";
          c.where = os.str();
        }
        if (acc) c.acceleration_ratio = std::max(c.acceleration_ratio, std::abs(a(1 + j)) / o.a_max(j));
      }
    }
  };
  for (size_t gi = 0; gi < goals.size(); ++gi) {
    const std::string suffix = gi == 0 ? "" : " (goal " + std::to_string(gi) + ")";
    RolloutOptions f;
    f.dt = dt;
    f.duration = T * (1.0 + o.tail);
    f.start = y0;
    f.goal = goals[gi];
    f.cvode.max_num_steps = 100000;
    scan(Rollout(sys, f), "forward" + suffix, 0.0);
    if (o.reverse) {
      RolloutOptions r = f;
      r.duration = T + T * (1.0 + o.tail);
      r.schedule = SpeedSchedule({{0.0, 1.0}, {T, -1.0}});
      scan(Rollout(sys, r), "reverse" + suffix, T);
    }
  }
  return c;
}

// ---------------------------------------------------------------------------
// Driver

namespace {

SolverRunSummary RunSolver(GainProblem& p, const TuneOptions& o, const Eigen::VectorXd& u0) {
  if (o.solver == TuneSolver::kIpopt) return tuning::SolveWithIpopt(p, o.ipopt, u0);
  tuning::NloptGainOptions n = o.nlopt;
  n.algorithm = o.solver == TuneSolver::kNloptMma      ? tuning::NloptAlgorithm::kMma
                : o.solver == TuneSolver::kNloptCobyla ? tuning::NloptAlgorithm::kCobyla
                                                       : tuning::NloptAlgorithm::kSlsqp;
  return tuning::SolveWithNlopt(p, n, u0);
}

struct Attempt {
  Eigen::VectorXd u;
  bool evaluated = false;
  bool program_feasible = false;  // max |c| <= 1 at the program's points
  double program_ratio = 0.0;
  bool dense_ok = false;
  RdmpModel model;
  LimitCheck check;
  std::string failure;
};

double DenseRatio(const LimitCheck& c) { return std::max(c.velocity_ratio, c.acceleration_ratio); }

// Solves, builds the model, checks it densely; tightens the margin and solves
// again while the dense check fails.
// Adds to the optimiser's constraints the sample points with |c| >= screen at
// u that lie within `window` samples of a local maximum of |c| along their run
// (per DOF; velocities and accelerations apart): the peaks, where the active
// constraints are. window < 0: every point with |c| >= screen; that and
// screen <= 0: all of them. Returns the number added.
int Screen(GainProblem& p, const Eigen::VectorXd& u, double screen, int window) {
  if (screen <= 0.0 && window < 0) {
    const int before = p.num_constraints();
    p.SelectAllConstraints();
    return p.num_constraints() - before;
  }
  const tuning::Evaluation e = p.Evaluate(u, false);
  std::vector<int> sel = p.selection();
  const size_t before = sel.size();
  const int D = p.dofs();
  const int kinds = p.options().a_max.size() ? 2 : 1;
  for (const tuning::RunInfo& run : p.runs()) {
    const int S = run.samples;
    for (int kind = 0; kind < kinds; ++kind) {
      for (int j = 0; j < D; ++j) {
        const int first = run.first_constraint + kind * S * D + j;
        auto c = [&](int i) { return std::abs(e.constraints(first + i * D)); };
        for (int i = 0; i < S; ++i) {
          if (c(i) < screen) continue;
          if (window < 0) {
            sel.push_back(first + i * D);
            continue;
          }
          if ((i > 0 && c(i) < c(i - 1)) || (i + 1 < S && c(i) < c(i + 1))) continue;
          for (int k = std::max(0, i - window); k <= std::min(S - 1, i + window); ++k) sel.push_back(first + k * D);
        }
      }
    }
  }
  p.SelectConstraints(std::move(sel));
  return static_cast<int>(p.selection().size() - before);
}

// Index of the time scale among the free gains, -1 if it is not free.
int TimeScaleIndex(const GainProblem& p) {
  const auto& f = p.free();
  const auto it = std::find(f.begin(), f.end(), Gain::kTimeScale);
  return it == f.end() ? -1 : static_cast<int>(it - f.begin());
}

// Re-solves after a solution that violates the limit only at points the
// optimiser did not see (each adds the peaks there).
constexpr int kMaxRescreens = 10;

// With the time scale free (index lambda_index >= 0): slows u down by the
// exact time scaling (option B: every velocity constraint scales with lambda,
// every acceleration constraint with lambda^2) so that its largest |c|,
// `ratio`, falls just inside the program's limit. Returns whether u is then
// feasible (false: lambda not free, or its lower bound is in the way).
bool SlowToFeasible(const GainProblem& p, int lambda_index, double ratio, Eigen::VectorXd* u) {
  if (ratio <= p.limit()) return true;
  if (lambda_index < 0) return false;
  const double ul = (*u)(lambda_index) + std::log(p.limit() / ratio * (1.0 - 1e-9));
  if (ul < p.lower()(lambda_index)) return false;
  (*u)(lambda_index) = ul;
  return true;
}

Attempt SolveVerified(GainProblem& p, const TuneOptions& o, Eigen::VectorXd u0, double dt, TuneSummary* s) {
  Attempt a;
  if (o.screen > 0.0 || o.peak_window >= 0) p.SelectConstraints({});
  const int lambda_index = TimeScaleIndex(p);
  // A re-solve starts from a point feasible for the program where the time
  // scale can make it so (a warm start: the optimiser then only improves on
  // it); if the optimiser returns a point that is not (SLSQP can stop at once
  // with many nearly parallel active constraints), that start is kept.
  bool start_feasible = false;
  const Eigen::VectorXd first_start = u0;
  Screen(p, u0, o.screen, o.peak_window);
  int rescreens = 0, dense_refinements = 0;
  bool recovered = false;
  for (;;) {
    SolverRunSummary run = RunSolver(p, o, u0);
    s->iterations += run.iterations;
    s->function_evaluations += run.function_evaluations;
    s->gradient_evaluations += run.gradient_evaluations;
    s->runs.push_back(run);
    a = Attempt();
    a.u = run.u.size() == p.num_variables() ? run.u : u0;
    double selected_ratio = 0.0;
    try {
      auto selected = [&](const Eigen::VectorXd& u) {
        const tuning::Evaluation& e = p.Evaluate(u, false);
        double r = 0.0;
        for (int i : p.selection()) r = std::max(r, std::abs(e.constraints(i)));
        return r;
      };
      // Infeasible for its own constraints from a feasible start: keep the start.
      if (start_feasible && selected(a.u) > 1.0) a.u = u0;
      selected_ratio = selected(a.u);
      const tuning::Evaluation& e = p.Evaluate(a.u, false);
      a.evaluated = true;
      a.program_ratio = e.max_ratio;
      a.program_feasible = e.max_ratio <= 1.0;
    } catch (const NumericalError& e) {
      a.failure = std::string("the solver's point cannot be evaluated: ") + e.what() + " (" + run.message + ")";
      return a;
    }
    s->constraints = p.num_constraints();
    if (selected_ratio > 1.0 && !start_feasible && !recovered &&
        SlowToFeasible(p, lambda_index, a.program_ratio, &a.u)) {
      // Ended outside its own constraints from an infeasible start (SLSQP's
      // ROUNDOFF_LIMITED): once more from that point slowed onto the limit.
      recovered = true;
      ++s->refinements;
      u0 = a.u;
      start_feasible = true;
      continue;
    }
    if (!a.program_feasible && selected_ratio <= 1.0 && rescreens < kMaxRescreens) {
      // Violated only at sample points the optimiser did not see: add them.
      Screen(p, a.u, o.screen, o.peak_window);
      ++rescreens;
      ++s->refinements;
      // From the first start again: SLSQP stops at once from a point outside
      // the enlarged program, and from that point slowed onto its boundary.
      u0 = first_start;
      start_feasible = false;
      continue;
    }
    if (!a.program_feasible) {
      if (run.status == SolverStatus::kFailure) a.failure = run.message;
      return a;
    }
    a.model = p.BuildModel(a.u);
    a.check = CheckLimits(a.model, p.options(), dt);
    const double ratio = DenseRatio(a.check);
    a.dense_ok = ratio <= 1.0 + o.verify_tolerance;
    s->final_margin = p.margin();
    if (a.dense_ok || dense_refinements >= o.max_refinements) return a;
    ++dense_refinements;
    // The dense maximum exceeds the sampled one: tighten by the excess (and a
    // little more) and solve again from here.
    const double excess = ratio / std::max(a.program_ratio, 1e-12);
    const double bound = std::min(p.limit(), 1.0 / excess) * (1.0 - 1e-5);
    p.SetMargin(std::min(0.49, 1.0 - bound));
    ++s->refinements;
    u0 = a.u;
    start_feasible = SlowToFeasible(p, lambda_index, a.program_ratio, &u0);
  }
}

void Fill(const GainProblem& p, const Attempt& a, TuneSummary* s) {
  s->final_gains = p.Gains(a.u);
  GainProblem& q = const_cast<GainProblem&>(p);
  const tuning::Evaluation& e = q.Evaluate(a.u, false);
  s->final_objective = e.objective;
  s->final_rmse_pct = e.reproduction_rmse_pct;
  s->final_check = a.check;
  s->max_violation = std::max(0.0, DenseRatio(a.check) - 1.0);
  s->final_margin = p.margin();
}

double WorstCvodeRmse(const RdmpModel& m, const Demonstration& demo) {
  RdmpSystem sys(m);
  RolloutOptions o;
  // The tuned model may be slowed: compare at the re-timed samples.
  Demonstration d = demo;
  const double scale = m.duration / demo.duration();
  d.t = demo.t(0) + (demo.t.array() - demo.t(0)) * scale;
  double worst = 0.0;
  for (const auto& e : ReproductionErrors(sys, d, o)) worst = std::max(worst, e.rmse_pct());
  return worst;
}

}  // namespace

double DenseCheckSpacing(const Demonstration& demo, const TuneOptions& options) {
  const double spacing = demo.duration() / (demo.samples() - 1);
  return options.verify_dt > 0.0 ? options.verify_dt : std::min(1e-3, spacing / 5.0);
}

TuneSummary TuneGains(const Demonstration& demo, const RdmpOptions& base, const TuneOptions& options, RdmpModel* tuned) {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("tune options: " + err);
  const tuning::Stopwatch clock;
  TuneSummary s;
  s.solver = ToString(options.solver);
  s.source = demo.source;
  s.dof_names = demo.dof_names;
  s.v_max = options.problem.v_max;
  s.a_max = options.problem.a_max;
  for (Gain g : options.problem.free) s.free.push_back(tuning::ToString(g));

  GainProblem p(demo, base, options.problem);
  s.all_constraints = p.num_all_constraints();
  const double dt = DenseCheckSpacing(demo, options);
  const Eigen::VectorXd u0 = p.InitialPoint();
  s.initial_gains = p.Gains(u0);
  {
    const tuning::Evaluation& e0 = p.Evaluate(u0, false);
    s.initial_objective = e0.objective;
    s.initial_rmse_pct = e0.reproduction_rmse_pct;
  }
  s.initial_check = CheckLimits(p.base_model(), options.problem, dt);

  Attempt a = SolveVerified(p, options, u0, dt, &s);
  std::ostringstream msg;
  msg.precision(6);
  const bool solver_failed = !s.runs.empty() && s.runs.back().status == SolverStatus::kFailure;
  if (a.program_feasible && a.dense_ok && solver_failed) {
    // A failed optimiser (diverging iterates, restoration failure, NaN in a
    // step): its last point is not written even if it meets the limits.
    Fill(p, a, &s);
    s.status = TuneStatus::kFailure;
    const SolverRunSummary& last = s.runs.back();
    msg << "the optimiser failed (" << last.message << "); its last point meets the limits on the dense rollout (max ratio "
        << DenseRatio(a.check) << ") but is not written";
  } else if (a.program_feasible && a.dense_ok) {
    Fill(p, a, &s);
    s.status = TuneStatus::kFeasible;
    msg << "the limits hold on the dense rollout (max ratio " << DenseRatio(a.check) << ")";
    const SolverRunSummary& last = s.runs.back();
    if (last.status != SolverStatus::kConverged && last.status != SolverStatus::kAcceptable)
      msg << "; the optimiser stopped early (" << tuning::ToString(last.status) << ": " << last.message
          << "): the point it returned is feasible but may not be optimal";
    s.final_cvode_rmse_pct = WorstCvodeRmse(a.model, demo);
    if (tuned) *tuned = a.model;
  } else if (a.program_feasible) {
    Fill(p, a, &s);
    s.status = TuneStatus::kFailure;
    msg << "the limits hold at the program's sample points but the dense rollout exceeds them (max ratio "
        << DenseRatio(a.check) << " at " << a.check.where << ") after " << s.refinements << " refinements";
  } else if (!a.evaluated || !a.failure.empty()) {
    s.status = TuneStatus::kFailure;
    msg << a.failure;
    if (a.evaluated) s.final_gains = p.Gains(a.u);
  } else {
    // No feasible point at the demonstrated timing.
    s.final_gains = p.Gains(a.u);
    const tuning::Evaluation e = p.Evaluate(a.u, false);  // a copy: the cache is reused below
    s.final_objective = e.objective;
    s.final_rmse_pct = e.reproduction_rmse_pct;
    s.max_violation = e.max_ratio - 1.0;
    s.best_ratio_demonstrated_timing = std::min(e.max_ratio, p.Evaluate(u0, false).max_ratio);
    const bool lambda_free = std::find(options.problem.free.begin(), options.problem.free.end(), Gain::kTimeScale) !=
                             options.problem.free.end();
    const double lambda_now = s.final_gains[Gain::kTimeScale];
    if (lambda_free) {
      s.status = TuneStatus::kInfeasible;
      s.suggested_time_scale = lambda_now * p.limit() / e.max_ratio;
      msg << "no feasible point found even with the time scale free (lambda >= "
          << options.problem.bounds[static_cast<size_t>(Gain::kTimeScale)].lower << " or the default 0.05): max |v|/v_max = "
          << e.max_ratio << " at lambda = " << lambda_now << "; lambda = " << s.suggested_time_scale
          << " would satisfy the limit with these gains (lower the bound of lambda)";
    } else {
      GainProblemOptions o2 = p.options();
      o2.free.push_back(Gain::kTimeScale);
      GainProblem p2(demo, base, o2);
      p2.SetMargin(p.margin());
      // Start from whichever of the base gains and the solver's point is
      // closer to feasible, slowed just enough to be feasible (exact scaling).
      const double r0 = p.Evaluate(u0, false).max_ratio;
      const Eigen::VectorXd& ustart = r0 < e.max_ratio ? u0 : a.u;
      const double rstart = std::min(r0, e.max_ratio);
      Eigen::VectorXd u2(p2.num_variables());
      u2.head(p.num_variables()) = ustart;
      const double lo = std::exp(p2.lower()(p2.num_variables() - 1));
      const double lambda0 = std::clamp(p.limit() / rstart * (1.0 - 1e-3), lo, 1.0);
      u2(p2.num_variables() - 1) = std::log(lambda0);
      TuneSummary s2 = s;
      Attempt a2 = SolveVerified(p2, options, u2, dt, &s2);
      s.runs = s2.runs;
      s.iterations = s2.iterations;
      s.function_evaluations = s2.function_evaluations;
      s.gradient_evaluations = s2.gradient_evaluations;
      s.refinements = s2.refinements;
      if (a2.program_feasible && a2.dense_ok) {
        const tuning::GainValues g2 = p2.Gains(a2.u);
        s.suggested_time_scale = g2[Gain::kTimeScale];
        s.smallest_feasible_vmax = a2.check.peak_speed / s.suggested_time_scale;
        s.final_check = a2.check;
        msg << "infeasible at the demonstrated timing: max |v|/v_max = " << s.best_ratio_demonstrated_timing
            << " at best; feasible with time scale lambda = " << s.suggested_time_scale
            << " (duration " << demo.duration() / s.suggested_time_scale << " s instead of " << demo.duration()
            << " s); the smallest limit found feasible at the demonstrated timing is";
        for (Eigen::Index j = 0; j < s.smallest_feasible_vmax.size(); ++j)
          msg << (j ? "," : " ") << s.smallest_feasible_vmax(j);
        if (options.allow_slowdown) {
          Fill(p2, a2, &s);
          s.status = TuneStatus::kFeasibleSlowed;
          s.final_cvode_rmse_pct = WorstCvodeRmse(a2.model, demo);
          msg << "; made the slowed model (allow_slowdown)";
          if (tuned) *tuned = a2.model;
        } else {
          s.status = TuneStatus::kInfeasible;
          msg << "; no model written (use --allow-slowdown, or --free ...,lambda, to write the slowed one)";
        }
      } else {
        s.status = TuneStatus::kInfeasible;
        s.suggested_time_scale = lambda0;
        msg << "infeasible at the demonstrated timing: max |v|/v_max = " << s.best_ratio_demonstrated_timing
            << "; slowing down by lambda = " << lambda0 << " would satisfy it with these gains (the time-scale "
            << "solve did not confirm it: " << (a2.failure.empty() ? "dense check failed" : a2.failure) << ")";
      }
    }
  }
  s.message = msg.str();
  s.wall_seconds = clock.seconds();
  return s;
}

// ---------------------------------------------------------------------------
// Reports

namespace {

std::string Vec(const Eigen::VectorXd& v) {
  std::ostringstream os;
  os.precision(6);
  for (Eigen::Index i = 0; i < v.size(); ++i) os << (i ? "," : "") << v(i);
  return os.str();
}

}  // namespace

std::string TuneSummary::BriefReport() const {
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "revdmp tune: %s (%s): objective %.6g -> %.6g, RMSE %.4g%% -> %.4g%%, max |v|/v_max %.6g -> %.9g, "
                "%d iterations, %ld evaluations (%ld with gradients), %.3g s",
                ToString(status).c_str(), solver.c_str(), initial_objective, final_objective, initial_rmse_pct,
                final_rmse_pct, initial_check.velocity_ratio, final_check.velocity_ratio, iterations,
                function_evaluations, gradient_evaluations, wall_seconds);
  return buf;
}

std::string TuneSummary::FullReport() const {
  std::ostringstream os;
  os.precision(6);
  os << "Tuning summary (" << solver << ") for " << source << "\n";
  os << "  status              " << ToString(status) << ": " << message << "\n";
  os << "  limits              v_max = " << Vec(v_max);
  if (a_max.size()) os << ", a_max = " << Vec(a_max);
  os << "\n  free gains          ";
  for (size_t i = 0; i < free.size(); ++i) os << (i ? "," : "") << free[i];
  os << "\n  initial gains       " << initial_gains.ToString() << "\n";
  os << "  final gains         " << final_gains.ToString() << "\n";
  os << "  objective           " << initial_objective << " -> " << final_objective << "  (RMSE " << initial_rmse_pct
     << " % -> " << final_rmse_pct << " % of range";
  if (final_cvode_rmse_pct > 0.0) os << "; CVODE worst DOF " << final_cvode_rmse_pct << " %";
  os << ")\n";
  os << "  max |v|/v_max       " << initial_check.velocity_ratio << " (default gains, " << initial_check.where << ")";
  if (final_check.samples > 0) {
    os << " -> " << final_check.velocity_ratio << " (" << (status == TuneStatus::kFeasible ? "tuned" : "slowed") << ", "
       << final_check.where << ")";
  }
  os << "\n";
  if (best_ratio_demonstrated_timing > 0.0)
    os << "  at demonstrated timing the best max |v|/v_max found is " << best_ratio_demonstrated_timing << "\n";
  if (a_max.size())
    os << "  max |a|/a_max       " << initial_check.acceleration_ratio << " -> " << final_check.acceleration_ratio << "\n";
  if (final_check.samples > 0)
    os << "  max violation       " << max_violation << " (relative, dense CVODE rollout, " << final_check.samples
       << " samples per DOF)\n";
  else
    os << "  max violation       " << max_violation << " (relative, the program's sample points)\n";
  os << "  program             " << constraints << " of " << all_constraints << " sample-point constraints (screen), final margin " << final_margin
     << ", " << refinements << " refinement(s)\n";
  os << "  effort              " << iterations << " iterations, " << function_evaluations << " evaluations ("
     << gradient_evaluations << " with gradients), " << wall_seconds << " s\n";
  if (suggested_time_scale > 0.0) os << "  time scale          " << suggested_time_scale << " makes the limits feasible\n";
  if (smallest_feasible_vmax.size()) os << "  smallest feasible   v_max = " << Vec(smallest_feasible_vmax) << " at the demonstrated timing\n";
  for (const auto& r : runs) {
    os << "  solve               " << r.solver << ": " << tuning::ToString(r.status) << " (" << r.message << "), "
       << r.iterations << " it, " << r.function_evaluations << " ev, objective " << r.objective << ", violation "
       << r.max_violation << ", " << r.wall_seconds << " s\n";
  }
  return os.str();
}

std::string TuneSummary::ToJson() const {
  nlohmann::json j;
  auto vec = [](const Eigen::VectorXd& v) { return std::vector<double>(v.data(), v.data() + v.size()); };
  auto gains = [](const tuning::GainValues& g) {
    nlohmann::json o;
    for (int i = 0; i < tuning::kNumGains; ++i) o[tuning::ToString(static_cast<Gain>(i))] = g.v[static_cast<size_t>(i)];
    return o;
  };
  j["status"] = ToString(status);
  j["message"] = message;
  j["solver"] = solver;
  j["source"] = source;
  j["dof_names"] = dof_names;
  j["v_max"] = vec(v_max);
  j["a_max"] = vec(a_max);
  j["free"] = free;
  j["initial_gains"] = gains(initial_gains);
  j["final_gains"] = gains(final_gains);
  j["initial_objective"] = initial_objective;
  j["final_objective"] = final_objective;
  j["initial_rmse_pct"] = initial_rmse_pct;
  j["final_rmse_pct"] = final_rmse_pct;
  j["final_cvode_rmse_pct"] = final_cvode_rmse_pct;
  j["initial_velocity_ratio"] = initial_check.velocity_ratio;
  j["final_velocity_ratio"] = final_check.velocity_ratio;
  j["initial_peak_speed"] = vec(initial_check.peak_speed);
  j["final_peak_speed"] = vec(final_check.peak_speed);
  j["final_acceleration_ratio"] = final_check.acceleration_ratio;
  j["dense_samples"] = final_check.samples;
  j["max_violation"] = max_violation;
  j["iterations"] = iterations;
  j["function_evaluations"] = function_evaluations;
  j["gradient_evaluations"] = gradient_evaluations;
  j["wall_seconds"] = wall_seconds;
  j["refinements"] = refinements;
  j["final_margin"] = final_margin;
  j["constraints"] = constraints;
  j["all_constraints"] = all_constraints;
  j["suggested_time_scale"] = suggested_time_scale;
  j["best_ratio_demonstrated_timing"] = best_ratio_demonstrated_timing;
  j["smallest_feasible_vmax"] = vec(smallest_feasible_vmax);
  nlohmann::json runs_j = nlohmann::json::array();
  for (const auto& r : runs) {
    runs_j.push_back({{"solver", r.solver},
                      {"status", tuning::ToString(r.status)},
                      {"message", r.message},
                      {"objective", r.objective},
                      {"max_violation", r.max_violation},
                      {"iterations", r.iterations},
                      {"function_evaluations", r.function_evaluations},
                      {"gradient_evaluations", r.gradient_evaluations},
                      {"wall_seconds", r.wall_seconds}});
  }
  j["runs"] = runs_j;
  return j.dump(2);
}

}  // namespace revdmp
