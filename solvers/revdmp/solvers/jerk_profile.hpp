// Jerk-limited time-optimal speed profiles (docs/formulation.md §12.8): the
// fastest lambda(t) along a reversible DMP's path under per-DOF velocity,
// acceleration and jerk limits, from rest (or from a given speed and rate)
// to rest, forwards or backwards, as a direct transcription solved by Ipopt.
//
// The profile class: lambda(t) is a cubic Hermite in time through knots at
// the grid's phase times sigma_i (speed mu_i = |lambda|, rate a_i = mu_dot),
// so speed and acceleration are continuous and the jerk
//   j = mu_ddot ybar' + 3 mu mu_dot ybar'' + mu^3 ybar'''
// finite (mu_ddot is linear in time on each piece). Variables mu_i, a_i and
// the pieces' durations dt_i; the path constraint of piece i (the phase
// time the cubic travels) is
//   dt_i (mu_i + mu_{i+1}) / 2 + dt_i^2 (a_i - a_{i+1}) / 12 = h_i,
// the objective sum dt_i (the traversal time, exact). Velocity limits bound
// mu_i, the acceleration limits hold at the knots, the jerk limits at both
// ends of every piece (mu_ddot jumps at the knots), all three at each
// piece's midpoint in time. Between knots the executed profile is checked
// at the fine grid's samples, maxima refined with the exact geometry, and
// the limits of a piece that exceeds one are tightened and the problem
// re-solved, as for the reachability planner (§12.5).
//
// Kink crossings: where the path crosses the stabilised LDE's kink, ybar''
// jumps; a continuous acceleration then needs mu = 0 there (unless the jump
// is parallel to ybar'), so each crossing is a knot at rest, its phase found
// exactly (the knots are then not uniform in sigma; SpeedProfile::sigma).
//
// The start: the reachability profile of the same grid (no jerk limit),
// brought to rest at the crossings, rates by central differences, scaled by
// c (mu -> c mu, a -> c^2 a, dt -> dt / c: the path constraint is invariant)
// until every limit holds at the knots. Ipopt with user scaling (rows in
// ratio units).
//
// A start in motion (formulation §12.8): mu_0 and a_0 fixed at the motion's
// speed and rate, checked against the limits first; the start's first
// knots blended from the motion's speed into the scaled profile; the
// monotone barrier strategy; the dense check's tightening per DOF.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "revdmp/speed_profile.hpp"

namespace revdmp {

struct JerkProfileOptions {
  double ipopt_tolerance = 1e-9;  // Ipopt's tol
  int max_iterations = 3000;      // per solve (measured: at most 333 in one solve of the test cases)
  int print_level = 0;
  int max_tightenings = 30;  // re-solves after the dense check
  /// Relative tolerance of every limit at the dense check (the planner's
  /// options' tolerance is not used).
  double tolerance = 1e-6;
};

struct JerkProfileResult {
  /// The profile (cubic: rate set) or kInfeasible with a message and the
  /// phase. velocity_ratio / acceleration_ratio at the knots; max_violation
  /// the largest ratio of any limit at the dense check.
  SpeedProfile profile;
  Eigen::MatrixXd jerk_ratio;  // knots x DOFs: |j| / jmax, the larger side
  /// The largest ratios at the dense check, per kind.
  double velocity_ratio = 0.0, acceleration_ratio = 0.0, jerk_ratio_max = 0.0;
  /// The reachability profile's time on the same grid (no jerk limit).
  double reachability_time = 0.0;
  int solves = 0, iterations = 0;  // Ipopt solves and their iterations
  /// Crossings of the stabilised LDE's kink (formulation §12.8): ybar''
  /// jumps there (kink_jumps: the crossing DOF's jump), so the profile
  /// comes to rest at each (a knot with mu = mu_dot = 0: the acceleration
  /// stays continuous), except where the step could not exceed
  /// tolerance / 2 of amax even at the reachability speed (kink_rests: the
  /// crossings stopped at). kink_phases: the phase z of each crossing.
  int kink_crossings = 0, kink_rests = 0;
  std::vector<double> kink_phases, kink_jumps;
  double seconds = 0.0;            // wall clock of the whole plan
};

/// Plans on `planner`'s path: its system's start and goal, its grid
/// (intervals, check_subdivisions >= 2, CheckGeometry::kRollout) and
/// max_speed; its limits are replaced by `limits` without the jerk part.
/// From rest at x_from (a backward path ends at the phase's start, a forward
/// one at its end) to rest. limits.jmax: size D, each >= 0 (inf = none).
/// Throws InputError for bad sizes or planner options.
JerkProfileResult PlanJerkProfile(SpeedProfilePlanner& planner, const ProfileLimits& limits, ProfileDirection direction,
                                  const ConstVecRef& x_from, const JerkProfileOptions& options = JerkProfileOptions());

/// The same from a motion in progress (formulation §12.8, "A start in
/// motion"): at x_from with |lambda| = initial_speed and d|lambda|/dt =
/// initial_rate (0: a motion cruising at constant speed; positive: speeding
/// up in the direction of travel), so the profile continues the motion's
/// speed and acceleration: lambda(0) = +-initial_speed, rate(0) =
/// +-initial_rate, the path acceleration at the start initial_rate ybar' +
/// initial_speed^2 ybar''. The jerk limit holds from the start on. A start
/// the limits exclude is kInfeasible at x_from's phase, with the reason:
/// |v| above vmax, |a| above amax (each beyond the tolerance), a DOF moving
/// outwards at |v| + a^2 / (2 jmax) > vmax (its acceleration cannot be
/// brought to 0 in time under its own jerk limit), no mu_ddot(0+) that keeps
/// every DOF's jerk within jmax (the motion fixes 3 lambda rate ybar'' +
/// lambda^3 ybar'''), a speed outside the reachability planner's
/// controllable set (the limits cannot be met even without the jerk limit),
/// or no solution (the message names the first kink crossing, where the
/// profile must be at rest). Throws InputError for
/// initial_speed < 0, a non-finite value, or initial_rate < 0 at
/// initial_speed = 0 (the speed would turn negative). (0, 0) is the plan
/// above.
JerkProfileResult PlanJerkProfile(SpeedProfilePlanner& planner, const ProfileLimits& limits, ProfileDirection direction,
                                  const ConstVecRef& x_from, double initial_speed, double initial_rate,
                                  const JerkProfileOptions& options = JerkProfileOptions());

}  // namespace revdmp
