// NLopt adapter for the gain-tuning program (solvers/revdmp/solvers/gain_problem.hpp):
// the identical problem (variables, bounds, objective, sample points) solved by
// NLopt's algorithms for comparison with Ipopt.
//
//   min_u J(u)  s.t.  lo <= u <= hi,   c_i(u)^2 / b^2 - 1 <= 0  (i = 1..m)
//
// The two-sided limit -b <= c_i <= b of the Ipopt program is one smooth
// inequality per sample point here (NLopt has no two-sided constraints): its
// zero set is the same, its gradient 2 c_i / b^2 grad c_i.
//
//   slsqp   NLOPT_LD_SLSQP: sequential quadratic programming (Kraft), exact gradients
//   mma     NLOPT_LD_MMA: method of moving asymptotes (Svanberg 2002), exact gradients
//   cobyla  NLOPT_LN_COBYLA: linear approximations in a trust region (Powell),
//           derivative-free, constraints handled by the algorithm itself
//
// NLopt has no iteration count: `iterations` is the number of objective calls
// (for SLSQP and MMA about one per major iteration plus line search). The
// returned point is the best feasible point evaluated (lowest objective among
// those with max_i |c_i| <= b), or NLopt's own point if none was feasible.
//
// Exceptions never cross NLopt's C code (as NLopt's own C++ wrapper,
// nlopt-in.hpp): every callback catches, records the exception, calls
// nlopt_force_stop and returns; a recorded NumericalError becomes a kFailure
// status with its message, any other exception is rethrown once
// nlopt_optimize has returned.
#pragma once

#include <string>

#include "revdmp/solvers/gain_problem.hpp"

namespace revdmp::tuning {

enum class NloptAlgorithm { kSlsqp, kMma, kCobyla };
std::string ToString(NloptAlgorithm a);   // "slsqp", "mma", "cobyla"
bool FromString(const std::string& s, NloptAlgorithm* a);

struct NloptGainOptions {
  NloptAlgorithm algorithm = NloptAlgorithm::kSlsqp;
  /// Largest number of objective calls. > 0.
  int max_evaluations = 400;
  /// Relative tolerance on u (NLopt xtol_rel). >= 0.
  double xtol_rel = 1e-6;
  /// Relative tolerance on the objective (NLopt ftol_rel). >= 0.
  double ftol_rel = 1e-10;
  /// Tolerance of each constraint (NLopt's per-constraint tol). >= 0.
  double constraint_tolerance = 1e-10;
  /// Initial step in u (COBYLA's trust radius; the others' first step). > 0.
  double initial_step = 0.1;
  /// Time limit [s]. > 0.
  double max_seconds = 600.0;
  /// MMA only: NLopt's "dual_ftol_rel" and "dual_maxeval" for the dual
  /// subproblem (NLopt's defaults 1e-14 and 100000 make each outer iteration
  /// cost seconds with a few hundred constraints).
  double mma_dual_ftol_rel = 1e-10;
  int mma_dual_max_evaluations = 2000;

  bool IsValid(std::string* error) const;
};

/// Solves from u0 (clamped to the bounds). Invalid options throw InputError;
/// optimiser failures are statuses.
SolverRunSummary SolveWithNlopt(GainProblem& problem, const NloptGainOptions& options, const Eigen::VectorXd& u0);

}  // namespace revdmp::tuning
