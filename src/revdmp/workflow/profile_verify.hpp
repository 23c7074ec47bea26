// Off-line verification of a speed profile (docs/profile.md "Verified
// plans", issue 19): the profile executed densely by CVODE, every limit
// checked at every output sample from the model's own right-hand side, and
// the grid refined until every sample is within the tolerance. The on-line
// path (SpeedProfilePlanner::Plan with reuse_geometry, ProfileFollower) does
// not use it: it needs an ODE solve per plan (0.1-0.5 s at n = 1000).
#pragma once

#include <Eigen/Core>
#include <limits>
#include <string>

#include "revdmp/speed_profile.hpp"

namespace revdmp {

/// The dense execution check of a profile.
struct ProfileExecutionOptions {
  /// Output samples per grid interval of the profile (uniform in time over
  /// the traversal: samples_per_interval * n + 1 outputs), as many as the
  /// planner's check points. Constraint: >= 1. Fewer find fewer excesses:
  /// on the profile experiment's 590 first plans (n = 1000) 2 per interval
  /// found 9 above 1e-6, 4 found 15, 16 found 61 (up to 1.7e-3).
  int samples_per_interval = 16;
  /// CVODE's tolerances. At rtol 1e-10 the state's error near the phase's
  /// end (where ybar'' varies fastest) moved acceleration ratios by up to
  /// 4.9e-6 (measured on 3D_viapoint_1 #1, 3D_Cshape_top #8, Sharpc #3
  /// against rtol 1e-13); at 1e-12 by < 1e-8.
  double rtol = 1e-12;
  double atol = 1e-14;
};

struct ProfileExecution {
  /// The largest |v| / vmax and |a| / amax over the output samples (a on
  /// both sides of a knot, where lambda_dot jumps); 0 for a kind of limit
  /// not given.
  double velocity_ratio = 0.0, acceleration_ratio = 0.0;
  int samples = 0;  // outputs
  /// Phase z of the sample with the largest ratio.
  double worst_phase = std::numeric_limits<double>::quiet_NaN();
  double worst() const { return velocity_ratio > acceleration_ratio ? velocity_ratio : acceleration_ratio; }
};

/// Executes `p` (planned for `model` with the given start and goal) with
/// CVODE, lambda(t) in the profile's own form (piecewise linear through its
/// knots, or the cubic Hermite of a jerk-limited profile), and evaluates
/// |v| / vmax and |a| / amax at each output sample (a = lambda_dot ybar' +
/// lambda^2 ybar'' from the model's right-hand side and Jacobian at the
/// sample's state). Rows of `trace` (if given): t, lambda, then per DOF the
/// velocity ratio, then per DOF the acceleration ratio (0 without amax).
/// Throws NumericalError if the integration fails, InputError for bad
/// options or a profile that is not ok().
ProfileExecution ExecuteProfile(const RdmpModel& model, const Eigen::VectorXd& start, const Eigen::VectorXd& goal,
                                const SpeedProfile& p, const ProfileLimits& lim, const ProfileExecutionOptions& o,
                                Eigen::MatrixXd* trace = nullptr);

struct ProfileVerifyOptions {
  ProfileExecutionOptions execution;
  /// Largest admissible ratio - 1 at any sample (the 1e-6). > 0.
  double tolerance = 1e-6;
  /// Grid doublings allowed (n, 2 n, ..., 2^max_refinements n). >= 0.
  int max_refinements = 3;
  /// false: no execution; only a plan whose own dense check ends kInexact
  /// is refined (the planner's check, not CVODE's).
  bool execute = true;
};

struct VerifiedProfile {
  /// The last plan (on the final grid). status kInexact with the reason in
  /// message if the verification failed at the cap; kInfeasible if a plan
  /// was (failed_phase, message).
  SpeedProfile profile;
  bool verified = false;  // within the tolerance at every sample (or the planner's check, execute = false)
  int refinements = 0;    // grid doublings made
  int intervals = 0;      // the final grid's n
  ProfileExecution execution;  // of the final plan (samples = 0 if not executed)
  /// The largest ratio of the first check that failed (the execution's, or
  /// the planner's own for an inexact plan): the excess the refinements
  /// removed. NaN if the first plan passed.
  double first_worst = std::numeric_limits<double>::quiet_NaN();
  /// Wall-clock times [ms]: the first plan (the caller's planner), the plans
  /// on refined grids (planner construction included), the executions.
  double plan_ms = 0.0, refine_ms = 0.0, execute_ms = 0.0;
  std::string message;
};

/// Sets `lim` on `planner` and plans with it (its system's start and goal)
/// from x_from at |lambda| = initial_speed, executes the profile
/// (ExecuteProfile), and while a sample exceeds a limit by more than the
/// tolerance (or the plan ends kInexact) re-plans on the grid refined by 2
/// with a planner of the same options, up to max_refinements. The planner
/// itself is left with its first plan. Throws InputError for bad options.
VerifiedProfile PlanVerified(SpeedProfilePlanner& planner, const ProfileLimits& lim, ProfileDirection direction,
                             const Eigen::VectorXd& x_from, double initial_speed, const ProfileVerifyOptions& o);

}  // namespace revdmp
