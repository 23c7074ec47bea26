// The fastest speed profile lambda(t) of a reversible DMP along its own path
// under per-DOF velocity and acceleration limits (docs/formulation.md §12).
//
// With option B (p = lambda f(z)) the right-hand side is homogeneous in
// lambda: xdot = |lambda| F(x; sign lambda). A run at any |lambda(t)| > 0 in
// one direction therefore follows one path x(sigma), sigma the phase time
// (ds/dsigma = +-alpha_z), with dsigma/dt = |lambda|. On that path
//   v = lambda ybar'(sigma),   a = lambda_dot ybar' + lambda^2 ybar''
// (ybar' = F_y, ybar'' = (dF/dx F)_y from the model's own right-hand side and
// Jacobian), linear in (u, x) = (lambda^2, lambda_dot), u' = 2 x: the
// time-optimal parametrisation is found by reachability analysis (TOPP-RA,
// Pham & Pham, IEEE T-RO 2018): a backward pass of controllable sets K_i, a
// forward pass that takes the largest admissible x at every grid point.
//
// Model / data split: SpeedProfilePlanner is built once for a model and grid
// size (all memory allocated there); Plan() then never allocates (tested), so
// a new goal, start or phase can be re-planned inside a control loop. The
// model is evaluated through RdmpPathEvaluator (rdmp_path.hpp): the phase
// part of the right-hand side is computed once per phase state and kept, so
// a re-plan from a start phase planned from before (a new goal or start, a
// start off the previous path) evaluates only the DOFs' transformation
// systems; the same bits as the system's own evaluations. Its memory: about
// 2 (3 n s + 2 n) + 16384 entries (s = c with kRollout, 1 with kInterpolated;
// at most 2^17, rounded up to a power of two) of 9 + 2 D values: 3.4 MB for
// D = 2, n = 1000, kInterpolated.
#pragma once

#include <Eigen/Core>
#include <limits>
#include <string>
#include <vector>

#include "revdmp/fixed_step.hpp"
#include "revdmp/rdmp.hpp"
#include "revdmp/rdmp_path.hpp"

namespace revdmp {

enum class ProfileDirection { kForward, kBackward };
std::string ToString(ProfileDirection d);
bool FromString(const std::string& s, ProfileDirection* d);

enum class ProfileStatus {
  kOptimal,     // the profile is time-optimal on the grid and passes the dense check
  kInexact,     // optimal on the grid, but the dense check still exceeds a limit (see max_violation)
  kInfeasible,  // no profile satisfies the limits (message, failed_phase)
  kNotPlanned,  // Plan() was not called
};
std::string ToString(ProfileStatus s);

/// Where the dense check's geometry between grid points comes from
/// (docs/formulation.md §12.6).
enum class CheckGeometry {
  /// The RK4 rollout runs on the fine grid h / c: exact, c times the
  /// grid-only cost. The off-line default.
  kRollout,
  /// The online setting: the rollout runs on the grid; between grid points
  /// ybar' is the cubic Hermite interpolant of (ybar', ybar'') and ybar'' the
  /// cubic through the four nearest grid values. An interval whose
  /// interpolation error estimate (from the grid's third and fourth
  /// differences, times a safety factor) could move a ratio by more than
  /// tolerance / 10 is rolled out on the fine grid from its grid point
  /// instead (the gating's onset, the stabilised LDE's kinks); an interval
  /// whose ratios are bounded below the limits is not sampled at all.
  kInterpolated,
};
std::string ToString(CheckGeometry g);
bool FromString(const std::string& s, CheckGeometry* g);

struct SpeedProfileOptions {
  /// Grid intervals n (n + 1 points, uniform in phase time). Constraint: n >= 2.
  int intervals = 1000;
  /// Check points per interval at which the constraints are checked between
  /// grid points (geometry from the same RK4 rollout, steps of
  /// h / check_subdivisions), each local maximum refined by the vertex of
  /// the parabola through it and its neighbours. Where the estimated maximum
  /// exceeds a limit by more than tolerance / 10 the limits at that
  /// interval's two grid points are tightened by the excess and the profile
  /// re-planned (at most max_tightenings times). 1 = no dense check.
  /// Constraint: >= 1.
  int check_subdivisions = 16;
  double tolerance = 1e-6;  // relative, of every limit; > 0
  int max_tightenings = 30;
  CheckGeometry check_geometry = CheckGeometry::kRollout;
  /// Plan() starts from the limits as the previous Plan() tightened them
  /// (same grid) instead of the given ones: a re-plan for a nearby goal then
  /// rarely needs another tightening pass. The factors only shrink (each
  /// plan still passes the dense check), so the profile can be slower than a
  /// fresh plan's (measured: at most 1.9e-4 relative over a cycle of ten
  /// goals; test ReusedTighteningStaysWithinTheFreshPlansTime). SetLimits()
  /// and a change of direction start afresh.
  bool reuse_tightening = false;
  /// Plan() maps the path geometry of the last fresh rollout (grid and, with
  /// kInterpolated, every interval's midpoint / rolled-out check geometry,
  /// kept as it is computed) instead of integrating the model again when
  /// the path is the same in the demonstration's frame: same direction and
  /// start phase, and per DOF the same demonstration-frame start, goal
  /// offset Delta / S and LDE coefficient (docs/formulation.md §12.6). A new
  /// goal or start of spatially scaled DOFs then scales each DOF's geometry
  /// by S / S_ref; anything else (a degenerate DOF's new Delta, a printed
  /// LDE form's new S, a start off the path, a mid-run plan) rolls out
  /// afresh and becomes the direction's reference (one per direction; one
  /// from the path's end phase is replaced only by another). The profile
  /// equals a fresh plan's to round-off (test
  /// ReusedGeometryPlansEqualFreshPlans). Memory: about twice the
  /// geometry's and 4 (c + 1) n D values per direction. Assumes the model
  /// is not changed while the planner lives (as RdmpSystem does).
  bool reuse_geometry = false;
  /// Largest |lambda| (1 = never faster than demonstrated); inf = none.
  double max_speed = std::numeric_limits<double>::infinity();
  /// Rest at the path's end (lambda = 0), or free (any admissible speed).
  bool end_at_rest = true;

  bool IsValid(std::string* error) const;
};

/// Per-DOF limits in the execution frame. vmax: size D, each >= 0 (inf = no
/// limit). amax: size D or empty (no acceleration limit), each >= 0 or inf.
/// jmax (jerk): size D or empty; only the jerk-limited planner
/// (solvers/revdmp/solvers/jerk_profile.hpp) takes it: SpeedProfilePlanner
/// refuses a finite one (its profiles' jerk is impulsive, §12.8).
struct ProfileLimits {
  Eigen::VectorXd vmax, amax, jmax;
};

/// One piece of a cubic Hermite speed profile (jerk-limited profiles,
/// docs/formulation.md §12.8): on [0, dt] the speed is the cubic with values
/// l0, l1 and rates r0, r1 at the ends. At tau: the speed, and (if not null)
/// its first and second time derivatives.
double CubicHermiteSpeed(double dt, double l0, double l1, double r0, double r1, double tau, double* rate = nullptr,
                         double* accel = nullptr);
/// The largest value of a smooth function sampled at m + 1 equally spaced
/// points r[0..m]: the samples' maximum, refined at every interior local
/// maximum by the vertex of the parabola through it and its neighbours, and
/// (end_vertices) at an end sample by the vertex of the end triple's parabola
/// if it lies in the end sub-interval (formulation §12.6).
double SampledMax(const double* r, int m, bool end_vertices = true);
/// The integral of that cubic over [0, tau] (the phase time travelled, for
/// |lambda|).
double CubicHermiteIntegral(double dt, double l0, double l1, double r0, double r1, double tau);
/// The tau in [0, dt] at which the integral reaches ds (0 <= ds <= the
/// piece's whole integral), for a nonnegative speed (l0, l1, r0, r1 of
/// |lambda|): safeguarded Newton, to rounding.
double CubicHermiteTimeAt(double dt, double l0, double l1, double r0, double r1, double ds);

/// The planned profile: u = lambda^2 is linear in phase time sigma on each
/// grid interval and lambda_dot = x_i is constant there, so lambda(t) is
/// piecewise linear in time with knots (time(i), lambda(i)) - exact, not an
/// interpolation. Sizes are those of the planner's grid (n + 1 points).
/// A jerk-limited profile (jerk_profile.hpp) has `rate` (n + 1 values,
/// d lambda / dt at the knots): lambda(t) is then the cubic Hermite through
/// (time(i), lambda(i), rate(i)), continuous in speed and acceleration, and
/// lambda_dot holds each piece's mean slope.
struct SpeedProfile {
  ProfileStatus status = ProfileStatus::kNotPlanned;
  std::string message = "Plan() was not called";
  double failed_phase = std::numeric_limits<double>::quiet_NaN();  // z where infeasible

  ProfileDirection direction = ProfileDirection::kForward;
  double alpha_z = 1.0;
  Eigen::VectorXd start_state;  // x at sigma = 0 (phase state s, positions)
  double length = 0.0;          // sigma at the path's end [s of phase time]
  Eigen::VectorXd sigma;        // n + 1 grid points, uniform
  Eigen::VectorXd lambda;       // signed speed at each grid point (<= 0 backwards)
  Eigen::VectorXd lambda_dot;   // n: d|lambda|/dt on each interval, signed like lambda
  Eigen::VectorXd time;         // time stamp of each grid point, time(0) = 0
  Eigen::VectorXd rate;         // empty, or n + 1: d lambda / dt at each grid point (cubic Hermite in time)
  double traversal_time = 0.0;
  /// The last grid point the profile traverses: the path's end (points() - 1),
  /// or where a braking profile (PlanStop) comes to rest; lambda is 0 and
  /// the time constant after it.
  int end_point = 0;
  Eigen::VectorXd end_state;  // x at end_point
  /// Per grid point (rows) and DOF (columns): |v| / vmax and |a| / amax (the
  /// larger of the two sides of the point); 1 where the limit binds.
  Eigen::MatrixXd velocity_ratio, acceleration_ratio;
  /// Largest ratio at the dense check points (>= the grid's), and how many
  /// times the limits were tightened to bring it within tolerance.
  double max_violation = 0.0;
  int tightenings = 0;
  /// kInterpolated: intervals whose check geometry was rolled out on the fine
  /// grid (interpolation not accurate enough there).
  int rolled_out_intervals = 0;
  /// kInterpolated: intervals whose check geometry is the quintic through
  /// the exact midpoint (the others needed no exact geometry).
  int midpoint_intervals = 0;
  /// reuse_geometry: the path geometry was mapped from the reference path
  /// (no rollout), and how many intervals' check geometry came from it.
  bool geometry_reused = false;
  int reused_intervals = 0;

  bool ok() const { return status == ProfileStatus::kOptimal || status == ProfileStatus::kInexact; }
  int points() const { return static_cast<int>(sigma.size()); }
  bool cubic() const { return rate.size() > 0; }
  /// Phase state s at grid point i.
  double PhaseStateAt(int i) const;
  /// The signed speed at time t after the profile's start (lambda(t) held
  /// at the end value after traversal_time).
  double SpeedAtTime(double t) const;
  /// The signed speed at phase state s (sqrt of the interpolated u).
  double SpeedAtPhase(double s) const;
};

/// A speed profile file (JSON, written by `revdmp profile`; read and
/// written by revdmp/workflow/rollout.hpp): the profile's knots, the state
/// the path starts from, and the start, goal and limits it was planned for.
struct SpeedProfileFile {
  std::vector<std::string> dof_names;
  Eigen::VectorXd start, goal;  // per DOF
  ProfileLimits limits;
  SpeedProfile profile;
};

/// The path x(sigma): states, ybar' and ybar'' per DOF (rows: points), on the
/// fine grid (n * check_subdivisions + 1 points) with CheckGeometry::kRollout,
/// on the grid (n + 1 points) with kInterpolated.
struct PathGeometry {
  Eigen::MatrixXd state, dy, ddy;
  double step = 0.0;  // fine spacing in sigma
};

/// The path's peaks, the reference of limits given as fractions of them
/// (`revdmp profile --vmax P%`, the profile experiment): |ybar'| per DOF over
/// the whole path, |ybar''| over its middle 90 % (the gating's onset makes
/// ybar'' unbounded at the phase's ends).
void PathPeaks(const PathGeometry& g, Eigen::VectorXd* vpeak, Eigen::VectorXd* apeak);

class SpeedProfilePlanner {
 public:
  /// The model must outlive the planner (it and its system reference it).
  /// Throws InputError for invalid options or a model without option B
  /// (p = f(z): lambda is then no time scale and the path depends on it).
  SpeedProfilePlanner(const RdmpModel& model, const SpeedProfileOptions& options);

  const SpeedProfileOptions& options() const { return options_; }
  /// The execution system whose start and goal the path is planned for
  /// (SetStart / SetGoal on it; the planner sets the speed).
  RdmpSystem& system() { return system_; }

  /// Copies the limits (sizes checked: InputError "expected D, got M").
  void SetLimits(const ProfileLimits& limits);

  /// Plans from state x_from (phase state and positions; a backward path
  /// ends at the phase's start, a forward one at its end), starting at
  /// |lambda| = initial_speed. Allocation-free. The result stays valid until
  /// the next Plan().
  const SpeedProfile& Plan(ProfileDirection direction, const ConstVecRef& x_from, double initial_speed = 0.0);
  /// From rest at the path's beginning: InitialState() forward, FinalState()
  /// backward.
  const SpeedProfile& Plan(ProfileDirection direction);
  /// The fastest stop: from x_from at |lambda| = speed, the largest
  /// admissible deceleration at every grid point until lambda = 0 (on the
  /// path to the phase's end; infeasible if the limits cannot stop the
  /// motion before it). The profile ends at end_point, in end_state; a
  /// reversal plans the backward profile from there (Plan(backward,
  /// end_state)) and the follower chains the two (ProfileFollower::Chain).
  /// Same checks and guarantees as Plan(); allocation-free.
  const SpeedProfile& PlanStop(ProfileDirection direction, const ConstVecRef& x_from, double speed);

  const SpeedProfile& profile() const { return profile_; }
  const PathGeometry& geometry() const { return geometry_; }

 private:
  bool ComputeGeometry(ProfileDirection direction, const ConstVecRef& x_from);
  bool StepResolvingKinks(int k, double dt);
  // One step of rk4_ over dt in the interval at a phase end, by step doubling
  // to kEndStepTolerance (the path is singular there).
  bool EndStep(double dt);
  const SpeedProfile& Run(ProfileDirection direction, const ConstVecRef& x_from, double initial_speed, bool stop);
  bool Reachability(double u0, bool stop);
  void Finish(ProfileDirection direction);
  double DenseCheck(bool tighten);
  // The ratios of interval i, one of the kEndCheckIntervals at either end
  // of the path, on kEndCheckDensity times the check points, rolled out from its
  // grid point once per path (the singular onset: formulation §12.6).
  // Updates rv, ra.
  void EndIntervalRatios(int i, double* rv, double* ra);
  // kInterpolated: the fine geometry of interval i (rows i m .. (i + 1) m of
  // fdy_, fddy_) by the quintic through the grid points' and the midpoint's
  // (ybar', ybar''), or by the RK4 rollout from grid point i.
  // Returns the error indicator: |the quartic's ybar'' at the midpoint -
  // the exact| / amax (largest over the DOFs).
  double InterpolateInterval(int i);
  void RollOutInterval(int i);
  // reuse_geometry: interval i's check geometry of `kind` (1 the quintic's,
  // 2 the rollout's) from the reference path, scaled to this plan (false if
  // not cached); and stored into it.
  bool FineFromReference(int i, int kind);
  void FineToReference(int i, int kind);
  // Estimated largest interpolation error of interval i in ybar' (e1) and
  // ybar'' (e2) of DOF j.
  void InterpolationError(int i, int j, double* e1, double* e2) const;
  void Fail(double sigma, const char* fmt, ...);
  // reuse_geometry: the key of the path from x_from (key_*), the grid
  // geometry mapped from the reference path if the keys agree, and the
  // fresh rollout stored as the new reference.
  void PathKey(const ConstVecRef& x_from);
  bool MapReference(ProfileDirection direction, const ConstVecRef& x_from);
  void StoreReference(ProfileDirection direction, const ConstVecRef& x_from);

  const RdmpModel& model_;
  SpeedProfileOptions options_;
  RdmpSystem system_;
  // The model's right-hand side along the path with its phase part memoised
  // (rdmp_path.hpp): every rollout (the grid, the check's intervals, the
  // path's end intervals) from a start phase seen before evaluates only the
  // DOFs' transformation systems. Same bits as system_'s own evaluations.
  RdmpPathEvaluator path_;
  FixedStepIntegrator rk4_;
  int D_, n_, m_;
  int stride_;  // geometry rows per interval: m_ (kRollout) or 1
  Eigen::VectorXd vmax_, amax_;
  PathGeometry geometry_;
  // kInterpolated: the check geometry on the fine grid, filled per interval
  // (fine_state_: 0 not yet, 1 interpolated, 2 rolled out), and the
  // interpolation weights at the m + 1 check points: the cubic Hermite of
  // ybar' from the grid points, the cubics through four grid values of
  // ybar'' (for an interval at the start, inside, at the end), the quintic through the grid points' and
  // the midpoint's (ybar', ybar'') and its derivative.
  Eigen::MatrixXd fdy_, fddy_, hermite_, lagrange_[3], quintic_, dquintic_;
  Eigen::Matrix<double, 5, 1> quartic_mid_;
  Eigen::VectorXi fine_state_, kink_;  // kink_: a root of the system (a kink of its right-hand side) in interval i
  Eigen::VectorXd roots_, roots_next_, xprev_, tmp_, k2_, k3_, k4_;
  bool roots_ready_ = false;  // StepResolvingKinks: roots_next_ holds the roots at the current grid point
  Eigen::VectorXd end_x0_, end_a_, end_scale_;  // EndStep's workspace
  bool have_factors_ = false;
  // EndIntervalRatios' geometry, per onset interval (the first ones, then
  // the last ones).
  std::vector<Eigen::MatrixXd> end_dy_, end_ddy_;
  std::vector<char> end_ready_;
  Eigen::VectorXd end_w_;                   // its samples of one ratio
  double start_ratio_ = 0.0;  // PlanStop: the velocity ratio at the start (the motion's)
  ProfileDirection factor_direction_ = ProfileDirection::kForward;
  // Workspace of the reachability passes (sizes n + 1).
  Eigen::VectorXd ubar_, kmin_, kmax_, u_, x_, cv_, ca_;
  Eigen::VectorXd xdot_, xs_;  // state derivative and state scratch
  Eigen::VectorXd rv_, ra_;    // one interval's ratios at the check points
  Eigen::VectorXd theta_, uk_, sqrt_uk_;  // the check points' k / m, u there and its root (DenseCheck)
  Eigen::VectorXd ddy_;  // PathDerivatives' ybar'' (D)
  double h_ = 0.0;
  // reuse_geometry. A reference path per direction (the last fresh rollout
  // in it; one that starts at the path's end phase - the phase's start
  // forward, its end backward - is replaced only by another such): its
  // geometry, kinks, key (start phase s0, per DOF the scale S, offset
  // Delta / S, demonstration-frame start, kappa alpha_y and the executed
  // start position) and the check geometry of its intervals in its own
  // frame (rows i (m + 1) + k; fine bit 1: the quintic's, with the midpoint
  // indicator's per-DOF miss; bit 2: the rollout's).
  struct Reference {
    PathGeometry geometry;
    Eigen::VectorXi kink, fine;
    Eigen::MatrixXd qdy, qddy, rdy, rddy, miss;
    std::vector<Eigen::MatrixXd> edy, eddy;  // EndIntervalRatios' geometry, per onset interval
    std::vector<char> eready;
    Eigen::VectorXd S, q, ybar0, kappa, yfrom;
    double s0 = 0.0;
    bool valid = false, from_end = false;
  };
  Reference ref_[2];               // forward, backward
  Reference* plan_ref_ = nullptr;  // this plan's (mapped from or stored as), or none
  Eigen::VectorXd key_S_, key_q_, key_ybar0_, key_kappa_;
  Eigen::VectorXd scale_;  // this plan's S / S_ref per DOF
  SpeedProfile profile_;
};

/// Executes profiles on a system between fixed steps (FixedStepIntegrator):
/// the speed at time t is the current profile's lambda at (t - swap time +
/// the profile time of the phase at the swap). A profile is swapped in at
/// the phase the system has reached; planned from that state at the speed
/// in force there (Plan(direction, x, |lambda|)), the speed stays
/// continuous. Following by time rather than by phase feedback
/// (lambda = sqrt(u(sigma(x)))) because a start from rest has the spurious
/// solution sigma = 0 for ever under phase feedback (u(0) = 0).
/// A reversal mid-run: Swap() a braking profile (PlanStop), then Chain() the
/// backward profile planned from its end state: the follower runs the second
/// when the first has come to rest. Swap() and Chain() copy into storage
/// sized at construction: allocation-free.
class ProfileFollower final : public OdeSystem {
 public:
  /// capacity: the most grid points a profile may have.
  ProfileFollower(RdmpSystem& system, int capacity);

  /// Throws InputError if the profile is not ok() or has more points than
  /// the capacity. t_now: the integrator's time; s_now: the phase state.
  /// Drops a chained profile.
  void Swap(const SpeedProfile& profile, double t_now, double s_now);
  /// The profile to run when the current one ends: it must start at the
  /// phase and speed where the current one ends (InputError otherwise,
  /// e.g. a backward profile not planned from a braking profile's end_state).
  void Chain(const SpeedProfile& next);
  double SpeedAt(double t) const;

  int state_size() const override { return system_.state_size(); }
  void Derivatives(double t, const ConstVecRef& x, VecRef xdot) override;
  bool HasJacobian() const override { return true; }
  void Jacobian(double t, const ConstVecRef& x, MatRef J) override;
  int num_roots() const override { return system_.num_roots(); }
  void Roots(double t, const ConstVecRef& x, VecRef g) override;
  void StateScale(VecRef scale) const override { system_.StateScale(scale); }
  std::string CheckState(double t, const ConstVecRef& x) const override { return system_.CheckState(t, x); }

 private:
  // One profile's knots (the points up to its end_point) and where it ends.
  struct Slot {
    Eigen::VectorXd time, lambda, lambda_dot, rate;
    int n = 0;  // points
    bool cubic = false;
    double end_phase = 0.0;
    void Copy(const SpeedProfile& p);
    double SpeedAt(double tp) const;
  };
  RdmpSystem& system_;
  int capacity_;
  Slot current_, next_;
  double t_offset_ = 0.0;  // profile time = t - t_offset_
  bool active_ = false, chained_ = false;
};

}  // namespace revdmp
