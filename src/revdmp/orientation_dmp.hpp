// The classic (non-reversible) quaternion DMP of Ude, Nemec, Petric and
// Morimoto (ICRA 2014), the orientation baseline, with the classic DMP
// (dmp.hpp) for the position DOFs and one shared phase x:
//
//   tau deta/dt = lambda [alpha_y (beta_y 2 log(q_g * conj(q)) - eta) + f(x)]
//   tau dq/dt   = lambda 1/2 eta * q          (eta = tau omega, world frame)
//   f(x)        = Phi(x) . W x                (3 components, rad/s^0: no D_o
//                                              scaling, which vanishes per
//                                              component for small rotations)
//   f_target    = tau deta_demo/dt - alpha_y (beta_y 2 log(q_g * conj(q_demo)) - eta_demo)
//
// lambda < 0 is the naive reversal (tau negated): the damping turns negative
// and the system does not retrace the demonstration. The quaternion is
// parameterised as q = exp(xi) * q_s (xi a world-frame rotation vector,
// dxi/dt = J_l^-1(xi) omega), so it has unit norm to round-off. State
// [x, y (P), v (P), xi (3), eta (3)].
#pragma once

#include <string>
#include <vector>

#include "revdmp/dmp.hpp"
#include "revdmp/movement_system.hpp"
#include "revdmp/orientation.hpp"

namespace revdmp {

struct QuaternionDmpOptions {
  DmpOptions dmp;  // positions; its gains, phase and basis serve the orientation too
  OrientationColumns columns;
};

struct QuaternionDmpModel {
  QuaternionDmpOptions options;
  OrientationRepresentation representation = OrientationRepresentation::kRotationVector;
  std::vector<std::string> position_names, orientation_names, dof_names;
  DmpModel dmp;               // positions (P >= 1)
  Eigen::MatrixXd w;          // 3 x N on dmp.basis
  Eigen::Vector3d eta0 = Eigen::Vector3d::Zero();  // demonstrated tau omega at t = 0
  Quat q0 = QuatIdentity(), qg = QuatIdentity();
  Eigen::Vector3d r0 = Eigen::Vector3d::Zero();
  double duration = 0.0;  // T [s]
  /// The inner model's learning record; notes: the orientation's (flips,
  /// normalisations) first.
  LearnInfo info;
  int flips = 0;
  int positions() const { return static_cast<int>(position_names.size()); }
  int dofs() const { return static_cast<int>(dof_names.size()); }
  void Validate() const;
};

QuaternionDmpModel LearnQuaternionDmp(const Demonstration& demo, const QuaternionDmpOptions& options);

class QuaternionDmpSystem : public MovementSystem {
 public:
  explicit QuaternionDmpSystem(const QuaternionDmpModel& model);
  int state_size() const override { return 1 + 2 * P_ + 6; }
  void Derivatives(double t, const ConstVecRef& x, VecRef xdot) override;
  int num_roots() const override { return dmp_.num_roots(); }
  void Roots(double t, const ConstVecRef& x, VecRef g) override { dmp_.Roots(t, x.head(1 + 2 * P_), g); }
  std::string CheckState(double t, const ConstVecRef& x) const override;

  int dofs() const override { return model_.dofs(); }
  const std::vector<std::string>& dof_names() const override { return model_.dof_names; }
  double nominal_duration() const override { return model_.dmp.duration; }
  void SetSpeed(double lambda) override { lambda_ = lambda; dmp_.SetSpeed(lambda); }
  double speed() const override { return lambda_; }
  void SetStart(const ConstVecRef& y0) override;
  void SetGoal(const ConstVecRef& g) override;
  const VectorXd& start() const override { return start_; }
  const VectorXd& goal() const override { return goal_; }
  void InitialState(VecRef x) const override;
  /// The goal at rest (where a naive reversal starts).
  void FinalState(VecRef x) const override;
  void PositionsOf(const ConstVecRef& x, VecRef y) const override;
  double PhaseOf(const ConstVecRef& x) const override { return x(0); }
  OrientationOutput orientation_output() const override {
    return {P_, OrientationSize(model_.representation)};
  }
  Quat OrientationOf(const ConstVecRef& x) const;

 private:
  const QuaternionDmpModel& model_;
  int P_;
  DmpSystem dmp_;
  double lambda_ = 1.0;
  VectorXd start_, goal_;
  Quat qs_, qg_;
  Eigen::Vector3d r_ref_;
  VectorXd phi_;
};

}  // namespace revdmp
