// NLopt adapter. See nlopt_gain_solver.hpp.
#include "revdmp/solvers/nlopt_gain_solver.hpp"

#include <nlopt.h>

#include <cmath>
#include <exception>
#include <limits>
#include <memory>
#include <sstream>

#include "revdmp/error.hpp"

namespace revdmp::tuning {

std::string ToString(NloptAlgorithm a) {
  switch (a) {
    case NloptAlgorithm::kSlsqp: return "slsqp";
    case NloptAlgorithm::kMma: return "mma";
    case NloptAlgorithm::kCobyla: return "cobyla";
  }
  return "unknown";
}

bool FromString(const std::string& s, NloptAlgorithm* a) {
  for (NloptAlgorithm v : {NloptAlgorithm::kSlsqp, NloptAlgorithm::kMma, NloptAlgorithm::kCobyla}) {
    if (s == ToString(v)) {
      *a = v;
      return true;
    }
  }
  return false;
}

bool NloptGainOptions::IsValid(std::string* error) const {
  auto bad = [&](const char* name, double v, const char* c) {
    if (error) {
      std::ostringstream os;
      os << name << " = " << v << ". Violated constraint: " << c;
      *error = os.str();
    }
    return false;
  };
  if (!(max_evaluations > 0)) return bad("max_evaluations", max_evaluations, "max_evaluations > 0");
  if (!(xtol_rel >= 0.0)) return bad("xtol_rel", xtol_rel, "xtol_rel >= 0");
  if (!(ftol_rel >= 0.0)) return bad("ftol_rel", ftol_rel, "ftol_rel >= 0");
  if (!(constraint_tolerance >= 0.0)) return bad("constraint_tolerance", constraint_tolerance, "constraint_tolerance >= 0");
  if (!(initial_step > 0.0)) return bad("initial_step", initial_step, "initial_step > 0");
  if (!(max_seconds > 0.0)) return bad("max_seconds", max_seconds, "max_seconds > 0");
  if (!(mma_dual_ftol_rel >= 0.0)) return bad("mma_dual_ftol_rel", mma_dual_ftol_rel, "mma_dual_ftol_rel >= 0");
  if (!(mma_dual_max_evaluations > 0)) return bad("mma_dual_max_evaluations", mma_dual_max_evaluations, "mma_dual_max_evaluations > 0");
  return true;
}

namespace {

constexpr int kSlsqpRestarts = 5;

struct OptDeleter {
  void operator()(nlopt_opt o) const { nlopt_destroy(o); }
};

// Callback context: the problem, the error recorded in a callback, the best
// feasible point seen.
struct Context {
  GainProblem* problem = nullptr;
  nlopt_opt opt = nullptr;
  std::exception_ptr error;
  std::string numerical_error;
  long calls = 0;
  Eigen::VectorXd x;
  Eigen::VectorXd best_u;
  double best_objective = std::numeric_limits<double>::infinity();

  const Evaluation& Eval(unsigned n, const double* u, bool derivatives) {
    x = Eigen::Map<const Eigen::VectorXd>(u, n);
    const Evaluation& e = problem->Evaluate(x, derivatives);
    if (e.max_ratio <= problem->limit() && e.objective < best_objective) {
      best_objective = e.objective;
      best_u = x;
    }
    return e;
  }
  void Record() {
    try {
      throw;
    } catch (const NumericalError& e) {
      numerical_error = e.what();
    } catch (...) {
      error = std::current_exception();
    }
    nlopt_force_stop(opt);
  }
};

double Objective(unsigned n, const double* u, double* grad, void* data) {
  auto* c = static_cast<Context*>(data);
  try {
    ++c->calls;
    const Evaluation& e = c->Eval(n, u, grad != nullptr);
    if (grad) {
      for (unsigned i = 0; i < n; ++i) grad[i] = e.gradient(i);
    }
    return e.objective;
  } catch (...) {
    c->Record();
    return std::numeric_limits<double>::quiet_NaN();
  }
}

// result_i = c_i^2 / b^2 - 1; grad (row-major m x n) = 2 c_i / b^2 dc_i/du.
void Constraints(unsigned m, double* result, unsigned n, const double* u, double* grad, void* data) {
  auto* c = static_cast<Context*>(data);
  try {
    const Evaluation& e = c->Eval(n, u, grad != nullptr);
    const double b2 = c->problem->limit() * c->problem->limit();
    const std::vector<int>& sel = c->problem->selection();
    for (unsigned i = 0; i < m; ++i) {
      const int k = sel[i];
      const double ci = e.constraints(k);
      result[i] = ci * ci / b2 - 1.0;
      if (grad) {
        for (unsigned q = 0; q < n; ++q) grad[static_cast<size_t>(i) * n + q] = 2.0 * ci / b2 * e.jacobian(k, q);
      }
    }
  } catch (...) {
    c->Record();
    for (unsigned i = 0; i < m; ++i) result[i] = std::numeric_limits<double>::quiet_NaN();
  }
}

SolverStatus MapStatus(nlopt_result r) {
  switch (r) {
    case NLOPT_SUCCESS:
    case NLOPT_STOPVAL_REACHED:
    case NLOPT_FTOL_REACHED:
    case NLOPT_XTOL_REACHED: return SolverStatus::kConverged;
    case NLOPT_ROUNDOFF_LIMITED: return SolverStatus::kAcceptable;
    case NLOPT_MAXEVAL_REACHED: return SolverStatus::kIterationLimit;
    case NLOPT_MAXTIME_REACHED: return SolverStatus::kTimeLimit;
    default: return SolverStatus::kFailure;
  }
}

}  // namespace

SolverRunSummary SolveWithNlopt(GainProblem& problem, const NloptGainOptions& options, const Eigen::VectorXd& u0) {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("NLopt options: " + err);
  const int n = problem.num_variables();
  if (u0.size() != n)
    throw InputError("starting point has " + std::to_string(u0.size()) + " values; expected " + std::to_string(n));
  SolverRunSummary s;
  s.solver = "nlopt-" + ToString(options.algorithm);
  const Stopwatch clock;
  const EvaluationStats before = problem.stats();

  nlopt_algorithm alg = NLOPT_LD_SLSQP;
  if (options.algorithm == NloptAlgorithm::kMma) alg = NLOPT_LD_MMA;
  if (options.algorithm == NloptAlgorithm::kCobyla) alg = NLOPT_LN_COBYLA;
  std::unique_ptr<nlopt_opt_s, OptDeleter> opt(nlopt_create(alg, static_cast<unsigned>(n)));
  if (!opt) throw std::bad_alloc();
  Context ctx;
  ctx.problem = &problem;
  ctx.opt = opt.get();
  const Eigen::VectorXd lo = problem.lower(), hi = problem.upper();
  Eigen::VectorXd x = u0.cwiseMax(lo).cwiseMin(hi);
  const int m = problem.num_constraints();
  const std::vector<double> tol(static_cast<size_t>(m), options.constraint_tolerance);
  const Eigen::VectorXd step = Eigen::VectorXd::Constant(n, options.initial_step);
  bool ok = nlopt_set_lower_bounds(opt.get(), lo.data()) > 0 && nlopt_set_upper_bounds(opt.get(), hi.data()) > 0 &&
            nlopt_set_min_objective(opt.get(), Objective, &ctx) > 0 &&
            (m == 0 || nlopt_add_inequality_mconstraint(opt.get(), static_cast<unsigned>(m), Constraints, &ctx, tol.data()) > 0) &&
            nlopt_set_maxeval(opt.get(), options.max_evaluations) > 0 &&
            nlopt_set_xtol_rel(opt.get(), options.xtol_rel) > 0 && nlopt_set_ftol_rel(opt.get(), options.ftol_rel) > 0 &&
            nlopt_set_maxtime(opt.get(), options.max_seconds) > 0 &&
            nlopt_set_initial_step(opt.get(), step.data()) > 0;
  if (ok && options.algorithm == NloptAlgorithm::kMma) {
    // MMA's dual problem (as many variables as constraints) is solved to
    // 1e-14 by default with up to 1e5 evaluations: bound it.
    ok = nlopt_set_param(opt.get(), "dual_ftol_rel", options.mma_dual_ftol_rel) > 0 &&
         nlopt_set_param(opt.get(), "dual_maxeval", options.mma_dual_max_evaluations) > 0;
  }
  if (!ok) {
    s.status = SolverStatus::kFailure;
    s.message = std::string("NLopt refused the problem set-up: ") + (nlopt_get_errmsg(opt.get()) ? nlopt_get_errmsg(opt.get()) : "");
    return s;
  }
  double f = 0.0;
  nlopt_result r = nlopt_optimize(opt.get(), x.data(), &f);
  int numevals = nlopt_get_numevals(opt.get());
  // SLSQP stops with ROUNDOFF_LIMITED when its line search fails on a stale
  // quasi-Newton matrix (the objective's curvature grows by orders of
  // magnitude as the time scale drops): restart from its point with a fresh
  // one while that improves the objective by more than ftol_rel.
  for (int restart = 0; restart < kSlsqpRestarts && r == NLOPT_ROUNDOFF_LIMITED && !ctx.error &&
                        ctx.numerical_error.empty() && options.algorithm == NloptAlgorithm::kSlsqp &&
                        numevals < options.max_evaluations;
       ++restart) {
    const double before_f = f;
    nlopt_set_maxeval(opt.get(), options.max_evaluations - numevals);
    r = nlopt_optimize(opt.get(), x.data(), &f);
    numevals += nlopt_get_numevals(opt.get());
    if (!(f < before_f - options.ftol_rel * std::abs(before_f))) break;
  }
  s.wall_seconds = clock.seconds();
  if (ctx.error) std::rethrow_exception(ctx.error);
  s.status = MapStatus(r);
  s.message = std::string("NLopt ") + ToString(options.algorithm) + ": " + nlopt_result_to_string(r);
  if (r < 0 && nlopt_get_errmsg(opt.get())) s.message += std::string(" (") + nlopt_get_errmsg(opt.get()) + ")";
  if (!ctx.numerical_error.empty()) {
    s.status = SolverStatus::kFailure;
    s.message += "; evaluation failed: " + ctx.numerical_error;
  }
  s.iterations = numevals;
  s.u = x.cwiseMax(lo).cwiseMin(hi);
  try {
    const Evaluation& e = problem.Evaluate(s.u, false);
    if (e.max_ratio > problem.limit() && ctx.best_u.size() == n) {
      s.u = ctx.best_u;
      s.message += "; returned the best feasible point evaluated";
    }
    const Evaluation& b = problem.Evaluate(s.u, false);
    s.objective = b.objective;
    s.max_violation = std::max(0.0, b.max_ratio / problem.limit() - 1.0);
  } catch (const NumericalError& e) {
    s.status = SolverStatus::kFailure;
    s.message += std::string("; the final point cannot be evaluated: ") + e.what();
  }
  const EvaluationStats& after = problem.stats();
  s.function_evaluations = after.value_evaluations + after.derivative_evaluations - before.value_evaluations -
                           before.derivative_evaluations;
  s.gradient_evaluations = after.derivative_evaluations - before.derivative_evaluations;
  return s;
}

}  // namespace revdmp::tuning
