// Reversible pose model: position DOFs and one orientation, one shared phase
// (docs/formulation.md §11 has the formulation, the two candidates and their
// measurements).
//
// Positions are the reversible DMP of rdmp.hpp. The orientation is a unit
// quaternion q = q_s * exp(xi) parameterised by a rotation vector xi relative
// to the execution start q_s: the state is [s, y_1..y_P, xi], so q has unit
// norm to round-off along every rollout (no quaternion is integrated in R^4).
//
// Candidate (a), OrientationForm::kLogComponents: the reversible DMP on the
// three components of the demonstrated xi_d = log(q_0d^-1 q_d) (start 0, goal
// xi_gd), learned together with the positions in one RdmpModel (shared phase,
// gains, two forcing terms, option B): every property of the reversible DMP
// holds for xi, and so for q. A new start/goal maps the demonstration frame
// xibar (where the RDMP runs with its demonstrated start and goal) to the
// executed xi by one map of the whole vector (not per component):
//   xi = M xibar + Delta sigma(s),  xi_g = log(q_s^-1 q_g)
//   sigma: minimum-jerk in the phase state s from 0 at t = 0 to 1 at t = T
//   (s is linear in time), constant outside: the new displacement is carried
//   exactly within the demonstrated duration, with no kink at either end
//   kRotateTranslate (default): M = R, Delta = xi_g - R xi_gd
//   kScaleRotate:               M = (|xi_g| / |xi_gd|) R, Delta = 0
// R the smallest rotation taking xi_gd onto xi_g's direction (I if |xi_gd| <
// degenerate_threshold * max_k |xi_d|; then kScaleRotate translates too).
// The state holds xi itself (the RDMP's convention: a goal change moves no state).
//
// Candidate (b), OrientationForm::kAngularVelocity: a quaternion DMP in the
// style of Ude et al. 2014 / Koutras & Doulgeri 2020 with the reversible
// DMP's logistic structure, written for the body angular velocity omega:
//   e     = log(q_g^-1 q)  (goal-relative),  d = |e|,  D = angle(q_s, q_g)
//   L(e)  = -alpha_y e (D - d) / A            logistic in the geodesic angle:
//           d' = -alpha_y d (D - d) / A along the geodesic (10, option A)
//   omega = lambda phi L(e) + lambda S R f_dir(z),  phi = -1 for d > D when
//           lambda >= 0 (outside R_fwd), +1 otherwise (13)-(15)
//   f_dir = Phi(z) . W_dir v(z) A_d           3 components, fwd / rev (21)
//   dxi/dt = J_r^-1(xi) omega
// A_d = max(D_d, r_d) (r_d: the largest angle of the demonstration from its
// start or goal; 1 rad if it never turns); for a new start/goal S = D / D_d
// (|S| >= min_scale) and R rotates the demonstrated start-from-goal axis onto
// the new one when D_d >= degenerate_threshold * r_d, else S = 1, R = I.
#pragma once

#include <string>
#include <vector>

#include "revdmp/movement_system.hpp"
#include "revdmp/orientation.hpp"
#include "revdmp/rdmp.hpp"

namespace revdmp {

enum class OrientationForm { kLogComponents, kAngularVelocity };
std::string ToString(OrientationForm f);
bool FromString(const std::string& s, OrientationForm* f);
/// How kLogComponents maps the demonstration to a new start/goal (above).
enum class OrientationGoalMap { kRotateTranslate, kScaleRotate };
std::string ToString(OrientationGoalMap m);
bool FromString(const std::string& s, OrientationGoalMap* m);

struct PoseOptions {
  RdmpOptions rdmp;  // positions (and, for kLogComponents, the orientation)
  OrientationForm form = OrientationForm::kLogComponents;
  OrientationGoalMap goal_map = OrientationGoalMap::kRotateTranslate;
  OrientationColumns columns;
};

struct PoseModel {
  PoseOptions options;
  OrientationRepresentation representation = OrientationRepresentation::kRotationVector;
  std::vector<std::string> position_names, orientation_names;
  /// Output columns: the positions, then the orientation (input names).
  std::vector<std::string> dof_names;
  /// kLogComponents: the positions and 3 DOFs of xi (named "<first>.log0"..);
  /// kAngularVelocity: the positions only.
  RdmpModel rdmp;
  Quat q0 = QuatIdentity(), qg = QuatIdentity();  // demonstrated start and goal
  Eigen::Vector3d r0 = Eigen::Vector3d::Zero();   // the input's start rotation vector (continuous output)
  // kLogComponents: xi_gd and max_k |xi_d| (the degenerate test of the goal map).
  Eigen::Vector3d log_goal = Eigen::Vector3d::Zero();
  double log_range = 1.0;
  // kAngularVelocity only.
  Eigen::MatrixXd w_fwd, w_rev;  // 3 x N on rdmp.basis
  double angle = 0.0;            // D_d = angle(q0, qg) [rad]
  double angle_range = 1.0;      // r_d [rad]
  double angle_amplitude = 1.0;  // A_d
  Eigen::Vector3d start_axis = Eigen::Vector3d::Zero();  // log(qg^-1 q0)
  double duration = 0.0;  // T [s]
  /// The inner model's learning record; notes: the orientation's (flips,
  /// normalisations) first.
  LearnInfo info;
  int flips = 0;

  int positions() const { return static_cast<int>(position_names.size()); }
  int dofs() const { return static_cast<int>(dof_names.size()); }
  void Validate() const;
};

/// Learns from a demonstration whose orientation columns are recognised by
/// name (orientation.hpp). Throws InputError with a clear message.
PoseModel LearnPose(const Demonstration& demo, const PoseOptions& options);

/// Executes a PoseModel. State [s, y_1..y_P, xi_1..xi_3]. The "DOFs" of the
/// MovementSystem interface (start, goal, PositionsOf) are the output columns:
/// positions then the orientation in the model's representation. Derivatives(),
/// Roots() and the setters never allocate.
class PoseSystem : public MovementSystem {
 public:
  explicit PoseSystem(const PoseModel& model);

  int state_size() const override { return 4 + P_; }
  void Derivatives(double t, const ConstVecRef& x, VecRef xdot) override;
  int num_roots() const override { return rdmp_.num_roots() + 1; }
  void Roots(double t, const ConstVecRef& x, VecRef g) override;
  void StateScale(VecRef scale) const override;
  std::string CheckState(double t, const ConstVecRef& x) const override;

  int dofs() const override { return model_.dofs(); }
  const std::vector<std::string>& dof_names() const override { return model_.dof_names; }
  double nominal_duration() const override { return model_.rdmp.duration; }
  void SetSpeed(double lambda) override;
  double speed() const override { return lambda_; }
  void SetStart(const ConstVecRef& y0) override;
  void SetGoal(const ConstVecRef& g) override;
  const VectorXd& start() const override { return start_; }
  const VectorXd& goal() const override { return goal_; }
  void InitialState(VecRef x) const override;
  void FinalState(VecRef x) const override;
  void PositionsOf(const ConstVecRef& x, VecRef y) const override;
  double PhaseOf(const ConstVecRef& x) const override { return std::tanh(x(0)); }
  OrientationOutput orientation_output() const override {
    return {P_, OrientationSize(model_.representation)};
  }

  /// The orientation at state x (unit to round-off).
  Quat OrientationOf(const ConstVecRef& x) const;
  const Quat& start_orientation() const { return qs_; }
  const Quat& goal_orientation() const { return qg_; }
  const PoseModel& model() const { return model_; }

 private:
  void Update();
  const PoseModel& model_;
  int P_;
  RdmpSystem rdmp_;
  double lambda_ = 1.0;
  VectorXd start_, goal_;        // output representation
  VectorXd rdmp_start_, rdmp_goal_;  // scratch for the inner system
  Quat qs_, qg_;
  Eigen::Vector3d r_ref_;        // rotation vector of the execution start (output continuity)
  Eigen::Vector3d xi_goal_ = Eigen::Vector3d::Zero();  // log(q_s^-1 q_g), the representative used
  // kLogComponents: xi = M xibar + Delta sigma.
  Eigen::Matrix3d M_ = Eigen::Matrix3d::Identity(), Minv_ = Eigen::Matrix3d::Identity();
  Eigen::Vector3d delta_ = Eigen::Vector3d::Zero();
  VectorXd xbar_, xbar_dot_;     // scratch: the inner state in the demonstration frame
  void ToDemoFrame(const ConstVecRef& x, VecRef xbar) const;
  /// sigma(s) and dsigma/ds (kLogComponents).
  double Transition(double s, double* dsigma_ds) const;
  // kAngularVelocity: execution constants.
  double D_ = 0.0, A_ = 1.0, S_ = 1.0;
  Eigen::Matrix3d SR_ = Eigen::Matrix3d::Identity();  // S R
  FastGating gating_;
  VectorXd psi_;
  GaussianBasis::WindowHint hint_;
};

}  // namespace revdmp
