// Rollout: runs a MovementSystem through an integrator under a speed schedule
// and collects the trajectory at output times. The driver only wires: the
// model computes derivatives, the integrator steps.
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "revdmp/solvers/cvode_integrator.hpp"
#include "revdmp/fixed_step.hpp"
#include "revdmp/movement_system.hpp"

namespace revdmp {

/// Signed speed over time. Text form "t0:l0,t1:l1,..." with t0 = 0 < t1 < ...
/// Piecewise constant (default): lambda(t) = l_i for t_i <= t < t_{i+1}
/// (e.g. "0:1,3:-1": forward for 3 s, then backwards). Piecewise linear
/// ("linear:" prefix, e.g. "linear:0:1,1:1,2:0,3:-1"): lambda interpolates
/// between the knots and stays at the last value after the last knot — a
/// speed that slows, halts and reverses smoothly. Cubic (jerk-limited speed
/// profiles; constructed from knots and rates, no text form): the cubic
/// Hermite through (t_i, l_i) with d lambda / dt = r_i at the knots.
/// Default: lambda = 1.
class SpeedSchedule {
 public:
  enum class Interpolation { kStep, kLinear, kCubic };
  SpeedSchedule() : pieces_{{0.0, 1.0}} {}
  explicit SpeedSchedule(std::vector<std::pair<double, double>> pieces, Interpolation interp = Interpolation::kStep);
  /// Cubic Hermite: one rate per knot.
  SpeedSchedule(std::vector<std::pair<double, double>> pieces, std::vector<double> rates);
  /// Throws InputError naming the bad entry.
  static SpeedSchedule Parse(const std::string& text);
  double At(double t) const;
  const std::vector<std::pair<double, double>>& pieces() const { return pieces_; }
  Interpolation interpolation() const { return interp_; }
  std::string ToString() const;

 private:
  std::vector<std::pair<double, double>> pieces_;
  std::vector<double> rates_;  // kCubic
  Interpolation interp_ = Interpolation::kStep;
};

enum class IntegratorKind { kCvode, kRk4, kEuler };
std::string ToString(IntegratorKind k);
bool FromString(const std::string& s, IntegratorKind* k);

struct RolloutOptions {
  /// Output spacing [s]; also the step of rk4/euler unless `step` is set.
  double dt = 0.001;
  /// Length [s]; 0 = default: the nominal duration after the last switch of
  /// the schedule, divided by |lambda| there (T if lambda = 0 there).
  double duration = 0.0;
  /// Explicit output times (relative to the start, increasing, >= 0); if
  /// non-empty, dt and duration are ignored for output.
  Eigen::VectorXd output_times;
  SpeedSchedule schedule;
  std::optional<Eigen::VectorXd> start, goal;  // per DOF; default: demonstrated
  /// Full initial state (model-specific layout); default InitialState().
  std::optional<Eigen::VectorXd> initial_state;
  IntegratorKind integrator = IntegratorKind::kCvode;
  CvodeOptions cvode;
  double step = 0.0;  // fixed-step size for rk4/euler; 0 = dt
};

struct Trajectory {
  std::vector<std::string> dof_names;
  Eigen::VectorXd t;       // K output times
  Eigen::MatrixXd y;       // K x D positions (an orientation among them continuous along the rollout)
  Eigen::VectorXd phase;   // K phase values (z for rdmp, x for dmp)
  Eigen::VectorXd lambda;  // K speeds in force at each output (after a switch)
  Eigen::MatrixXd state;   // K x state_size
  IntegratorStats stats;
  std::string integrator;
};

/// Output times implied by the options for a system of nominal duration T.
Eigen::VectorXd OutputTimes(const RolloutOptions& options, double T);

/// Makes the integrator the options ask for.
std::unique_ptr<Integrator> MakeIntegrator(const RolloutOptions& options);

/// Speed profile files (speed_profile.hpp; declared, not included, so that
/// this header does not bring the profile types into every rollout user).
struct SpeedProfileFile;
/// Atomic write. Throws InputError if the profile is not ok().
void SaveSpeedProfile(const std::string& path, const SpeedProfileFile& file);
/// Throws InputError naming the file and the bad field.
SpeedProfileFile LoadSpeedProfile(const std::string& path);
/// Sets the options to execute the profile exactly: lambda(t) piecewise
/// linear through the knots, or the cubic Hermite through knots and rates
/// for a jerk-limited profile (the profile's own form), the path's start state
/// as the initial state, its start and goal, and the traversal time as the
/// duration (unless `options` already has a duration or output times).
void UseSpeedProfile(const SpeedProfileFile& file, RolloutOptions* options);

/// Runs the rollout. Throws InputError for bad options (sizes, values) and
/// NumericalError naming the cause if the integration fails (no partial
/// trajectory is returned).
Trajectory Rollout(MovementSystem& system, const RolloutOptions& options);

}  // namespace revdmp
