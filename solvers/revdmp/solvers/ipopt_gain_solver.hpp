// Ipopt adapter for the gain-tuning program (gain_problem.hpp), in the style of
// Ipopt's hs071_cpp example: a TNLP subclass states the problem.
//
//   min_u  J(u)                                  (objective: reproduction error, ...)
//   s.t.   ln(lo/ref) <= u <= ln(hi/ref)          (bounds of the free gains)
//          -b <= c_i(u) <= b,  b = 1 - margin     (normalised velocities/accelerations
//                                                 at every sample point: one two-sided
//                                                 constraint each)
//   start  u = 0 (the base gains, clamped), known optimum: none in closed form.
//
// First derivatives: exact (forward-mode AD through the rollout, see
// gain_problem.hpp); the Jacobian is dense (m x n, n <= 5). Hessian:
// hessian_approximation = limited-memory (L-BFGS). Ipopt asks for f, grad f, g
// and the Jacobian separately: the GainProblem caches on x.
//
// Exceptions. An evaluation that fails numerically (NumericalError: a singular
// refit, a non-finite rollout at a trial point) is reported to Ipopt as a
// failed evaluation (the callback returns false), so that it backtracks. Any
// other exception is caught inside the callback, Ipopt is asked to stop (the
// intermediate callback returns false) and the exception is rethrown once
// OptimizeTNLP has returned: nothing crosses Ipopt's code.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "revdmp/solvers/gain_problem.hpp"

namespace revdmp::tuning {

struct IpoptGainOptions {
  /// Ipopt "max_iter". > 0.
  int max_iterations = 200;
  /// Ipopt "tol" (scaled NLP error). > 0.
  double tolerance = 1e-7;
  /// Ipopt "constr_viol_tol" (absolute, on the normalised constraints). > 0.
  double constraint_tolerance = 1e-9;
  /// Ipopt "acceptable_tol". > 0.
  double acceptable_tolerance = 1e-5;
  /// Ipopt "max_cpu_time" [s]. > 0.
  double max_seconds = 600.0;
  /// Ipopt "print_level" 0..12 (0: silent).
  int print_level = 0;
  /// Ipopt "limited_memory_max_history". > 0.
  int lbfgs_history = 6;
  /// Run Ipopt's first-order derivative test ("derivative_test" =
  /// "first-order") at the starting point; the number of errors it reports and
  /// its output are returned in the summary.
  bool derivative_test = false;
  /// Ipopt "derivative_test_tol" (relative error of a component). > 0.
  double derivative_test_tolerance = 1e-4;
  /// Ipopt "derivative_test_perturbation". > 0.
  double derivative_test_perturbation = 1e-7;
  /// Further Ipopt options by name, applied last (integer, number or string,
  /// as the value parses). An option Ipopt rejects makes the solve fail with
  /// Ipopt's message.
  std::vector<std::pair<std::string, std::string>> extra_options;

  bool IsValid(std::string* error) const;
};

/// Solves from u0 (size problem.num_variables(); clamped to the bounds).
/// Invalid options throw InputError; optimiser failures are statuses.
SolverRunSummary SolveWithIpopt(GainProblem& problem, const IpoptGainOptions& options, const Eigen::VectorXd& u0);

}  // namespace revdmp::tuning
