// Classic discrete DMP (Ijspeert et al., Neural Computation 2013), eqs. (1)-(5):
// the baseline (docs/formulation.md §2).
//
//   tau dv/dt = lambda [alpha_y (beta_y (g - y) - v) + f(x)]      (1), v = tau dy/dt
//   tau dy/dt = lambda v
//   tau dx/dt = -lambda alpha_x x                                 (2), x(0) = 1
//   f(x)      = Phi(x) . w * x * A                                (3)
//   f_target  = tau^2 ydd - alpha_y (beta_y (g - y) - tau yd)     (5)
//
// tau = T (the demonstrated duration); alpha_x = -ln(x_end) so that x(T) =
// x_end (default 0.01); beta_y = alpha_y / 4 (critically damped). The signed
// speed lambda divides tau: lambda = 2 is twice as fast, lambda = 0 halts,
// lambda = -1 is the *naive reversal* (tau negated), whose damping becomes
// negative: it is unstable, and is kept as the baseline that shows it.
// A = S * A_d, the per-DOF amplitude of amplitude.hpp (with amplitude mode
// "displacement" A = g - y0 exactly as in (3)). State x = [x, y_1..y_D, v_1..v_D].
//
// After T (x < x_end) the normalised basis no longer decays and (3) keeps
// pushing (docs/formulation.md §2.3). With forcing_ends_at_T (the default)
// f = 0 for x < x_end, so after T the system is the critically damped
// spring-damper towards g; the switch is a root of the system (x = x_end), so
// CVODE restarts there. false restores (3) unchanged.
#pragma once

#include <string>
#include <vector>

#include "revdmp/amplitude.hpp"
#include "revdmp/basis.hpp"
#include "revdmp/demonstration.hpp"
#include "revdmp/learning.hpp"
#include "revdmp/movement_system.hpp"
#include "revdmp/rdmp.hpp"  // LearnInfo

namespace revdmp {

struct DmpOptions {
  int basis_count = 0;        // 0 = DefaultBasisCount
  double alpha_y = 25.0;      // spring-damper gain
  double beta_y = 0.0;        // 0 = alpha_y / 4 (critical damping)
  double x_end = 0.01;        // phase value at t = T: alpha_x = -ln(x_end)
  /// Forcing switched off once the phase passes x_end (after T); see above.
  bool forcing_ends_at_T = true;
  AmplitudeOptions amplitude;
  RegressionOptions regression;
  VelocitySource velocities = VelocitySource::kAuto;
  /// Half-window (samples) of the local quadratic fits that differentiate
  /// noisy recordings; 0 = three-point finite differences.
  int smoothing = 0;
  bool IsValid(std::string* error) const;
};

struct DmpModel {
  DmpOptions options;  // resolved (basis_count, beta_y)
  std::vector<std::string> dof_names;
  double duration = 0.0;  // tau = T
  double alpha_x = 0.0;
  GaussianBasis basis;  // on x
  std::vector<DofAmplitude> amplitude;
  Eigen::MatrixXd w;  // D x N
  /// Demonstrated velocity at t = 0 (size D): a second-order system must
  /// start with it to reproduce a demonstration that starts in motion.
  Eigen::VectorXd initial_velocity;
  LearnInfo info;
  int dofs() const { return static_cast<int>(dof_names.size()); }
  void Validate() const;
};

DmpModel LearnDmp(const Demonstration& demo, const DmpOptions& options);

class DmpSystem : public MovementSystem {
 public:
  explicit DmpSystem(const DmpModel& model);
  explicit DmpSystem(const DmpModel&&) = delete;  // it refers to the model: no temporaries
  int state_size() const override { return 1 + 2 * dofs_; }
  void Derivatives(double t, const ConstVecRef& x, VecRef xdot) override;
  bool HasJacobian() const override { return true; }
  void Jacobian(double t, const ConstVecRef& x, MatRef J) override;
  void StateScale(VecRef scale) const override;
  int num_roots() const override { return 1; }
  /// g(0) = x - x_end: the forcing switches off (forcing_ends_at_T).
  void Roots(double t, const ConstVecRef& x, VecRef g) override;
  std::string CheckState(double t, const ConstVecRef& x) const override;

  int dofs() const override { return dofs_; }
  const std::vector<std::string>& dof_names() const override { return model_.dof_names; }
  double nominal_duration() const override { return model_.duration; }
  void SetSpeed(double lambda) override { lambda_ = lambda; }
  double speed() const override { return lambda_; }
  void SetStart(const ConstVecRef& y0) override;
  void SetGoal(const ConstVecRef& g) override;
  const VectorXd& start() const override { return start_; }
  const VectorXd& goal() const override { return goal_; }
  void InitialState(VecRef x) const override;
  void FinalState(VecRef x) const override;
  void PositionsOf(const ConstVecRef& x, VecRef y) const override { y = x.segment(1, dofs_); }
  double PhaseOf(const ConstVecRef& x) const override { return x(0); }
  const DmpModel& model() const { return model_; }

 private:
  void UpdateMaps();
  bool ForcingOff(double phase) const { return model_.options.forcing_ends_at_T && phase < model_.options.x_end; }
  const DmpModel& model_;
  int dofs_;
  double lambda_ = 1.0;
  VectorXd start_, goal_;
  std::vector<DofMap> maps_;
  VectorXd phi_, dphi_, f_, df_;
};

}  // namespace revdmp
