// Gain tuning (the library behind `revdmp tune`): gains of the reversible DMP tuned under velocity (and
// acceleration) limits with Ipopt, or NLopt's algorithms on the same problem.
//
// The program is solvers/revdmp/solvers/gain_problem.hpp; the adapters are
// solvers/revdmp/solvers/ipopt_gain_solver.hpp and solvers/revdmp/solvers/nlopt_gain_solver.hpp.
// This file holds the driver around them:
//
//  1. solve the program (free gains, weights refitted by least squares) from
//     the base gains;
//  2. build the tuned model and check the limits on a dense CVODE rollout of
//     the stored model (`Rollout`, as `revdmp rollout` executes it) at every
//     output sample: forward to T (1 + tail), the reversal (forward for T, then
//     lambda = -1), and both for every goal. If the dense maximum exceeds the
//     limit by more than `verify_tolerance` (relative) although the program's
//     sample points satisfy it, the program's margin is tightened by the excess
//     and the program solved again from the last point (at most
//     `max_refinements` times; with lambda free, from that point slowed by
//     the exact time scaling until it is feasible for the tightened program,
//     which is kept if the optimiser returns no feasible point);
//  3. if no feasible point was found at the demonstrated timing, the limit is
//     reported as infeasible there, and the program is solved once more with the
//     time scale lambda free (from a feasible start: the best gains slowed by
//     the limit's excess). Its lambda* is the time scale that makes the limit
//     feasible, and v_max / lambda* (per DOF: the peak speeds of that model at
//     the demonstrated timing) the smallest limit found feasible at the
//     demonstrated timing. The slowed model is written only with
//     allow_slowdown; otherwise no model is made (the CLI exits with status 5).
#pragma once

#include <string>
#include <vector>

#include "revdmp/solvers/gain_problem.hpp"
#include "revdmp/solvers/ipopt_gain_solver.hpp"
#include "revdmp/solvers/nlopt_gain_solver.hpp"
#include "revdmp/demonstration.hpp"
#include "revdmp/rdmp.hpp"

namespace revdmp {

enum class TuneSolver { kIpopt, kNloptSlsqp, kNloptMma, kNloptCobyla };
std::string ToString(TuneSolver s);  // "ipopt", "nlopt-slsqp", "nlopt-mma", "nlopt-cobyla"
bool FromString(const std::string& s, TuneSolver* v);

struct TuneOptions {
  tuning::GainProblemOptions problem;
  TuneSolver solver = TuneSolver::kIpopt;
  tuning::IpoptGainOptions ipopt;
  /// Used for the nlopt-* solvers (its `algorithm` is set from `solver`).
  tuning::NloptGainOptions nlopt;
  /// Output spacing [s] of the dense check; 0 = min(1 ms, sample spacing / 5).
  double verify_dt = 0.0;
  /// The limit holds if max |v| / v_max <= 1 + verify_tolerance at every
  /// output sample of the dense rollout.
  double verify_tolerance = 1e-6;
  /// Re-solves with a tightened margin after a failed dense check. >= 0.
  int max_refinements = 3;
  /// Constraint screening: each solve gives the optimiser only the sample
  /// points whose |v| / v_max is at least `screen` at its starting point
  /// (0 = every sample point). A solution that violates the limit at a point
  /// left out adds those points and is solved again (up to 5 times); the dense
  /// check then covers every output sample. Far-from-active points only slow
  /// the optimisers down (NLopt's MMA solves a dual problem in as many
  /// variables as there are constraints). 0 <= screen < 1.
  double screen = 0.5;
  /// Of the screened points, only those within peak_window samples of a
  /// local maximum of |v| / v_max along their run (per DOF) at the starting
  /// point: the peaks, where the active constraints are; a re-solve after a
  /// violation adds the peaks of its solution. -1: every screened point.
  int peak_window = 4;
  /// Write the slowed model when the limit is infeasible at the demonstrated timing.
  bool allow_slowdown = false;

  bool IsValid(std::string* error) const;
};

/// The limits checked on a dense rollout of a model.
struct LimitCheck {
  double velocity_ratio = 0.0;      // max over runs, samples, DOFs of |v_j| / v_max,j
  double acceleration_ratio = 0.0;  // the same for |a_j| / a_max,j (0 without a_max)
  std::string where;                // run, DOF and time of the velocity maximum
  Eigen::VectorXd peak_speed;       // per DOF: max |v_j| over all runs
  long samples = 0;                 // output samples checked (per DOF)
};

/// Rolls `model` out with CVODE (rtol 1e-8) at spacing dt (forward to
/// T (1 + tail); forward for T then lambda = -1 for T (1 + tail) if
/// options.reverse; the same for every goal) and evaluates the velocity (the
/// right-hand side) and acceleration (its Jacobian times the velocity) at
/// every output sample. Throws NumericalError if the integration fails.
LimitCheck CheckLimits(const RdmpModel& model, const tuning::GainProblemOptions& options, double dt);

enum class TuneStatus {
  kFeasible,        // the limits hold on the dense rollout; model written
  kFeasibleSlowed,  // infeasible at the demonstrated timing; slowed model written (allow_slowdown)
  kInfeasible,      // no feasible point at the demonstrated timing (see suggested_time_scale)
  kFailure,         // the optimiser or the evaluation failed (message)
};
std::string ToString(TuneStatus s);

struct TuneSummary {
  TuneStatus status = TuneStatus::kFailure;
  std::string message = "Tune was not called.";
  std::string solver;
  std::string source;
  std::vector<std::string> dof_names;
  Eigen::VectorXd v_max, a_max;
  std::vector<std::string> free;
  tuning::GainValues initial_gains, final_gains;
  double initial_objective = 0.0, final_objective = 0.0;
  double initial_rmse_pct = 0.0, final_rmse_pct = 0.0;  // the program's forward reproduction RMSE (% of range)
  double final_cvode_rmse_pct = 0.0;                    // worst DOF, dense CVODE rollout at the demo's times
  LimitCheck initial_check, final_check;                // dense checks of the base and the tuned model
  double max_violation = 0.0;                           // max(0, final velocity/acceleration ratio - 1)
  int iterations = 0;
  long function_evaluations = 0, gradient_evaluations = 0;
  double wall_seconds = 0.0;
  int refinements = 0;
  double final_margin = 0.0;
  int constraints = 0;      // sample-point constraints the optimiser saw in the last solve
  int all_constraints = 0;  // sample-point constraints of the program (all)
  /// Infeasible at the demonstrated timing: the time scale found feasible
  /// (0 if not computed) and the smallest limit found feasible at the
  /// demonstrated timing (per DOF).
  double suggested_time_scale = 0.0;
  Eigen::VectorXd smallest_feasible_vmax;
  /// Infeasible: the smallest max |c| (velocity / limit) found at the
  /// demonstrated timing (program sample points); 0 otherwise.
  double best_ratio_demonstrated_timing = 0.0;
  std::vector<tuning::SolverRunSummary> runs;

  std::string BriefReport() const;
  std::string FullReport() const;
  std::string ToJson() const;
};

/// Output spacing [s] of the dense check: options.verify_dt, or min(1 ms,
/// the demonstration's mean sample spacing / 5).
double DenseCheckSpacing(const Demonstration& demo, const TuneOptions& options);

/// Tunes. `tuned` receives the model for kFeasible and kFeasibleSlowed (it is
/// left unchanged otherwise). Throws InputError for invalid options or input
/// (sizes, a limit for the wrong number of DOFs); optimiser failures and
/// infeasibility are statuses.
TuneSummary TuneGains(const Demonstration& demo, const RdmpOptions& base, const TuneOptions& options, RdmpModel* tuned);

/// Adds the `tune` subcommand.
}  // namespace revdmp
