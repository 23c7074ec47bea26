// The reversible DMP of Sidiropoulos & Doulgeri, "A Reversible Dynamic
// Movement Primitive formulation", ICRA 2021 (docs/formulation.md §4):
// the second reversible design, implemented as a model of its own so that the
// two reversible designs can be compared on the same data.
//
// Per DOF j, a reference trajectory y_d(x) on a linear phase, tracked by a
// second-order system with feed-forward of the reference's acceleration:
//
//   phase         x = t/T in [0, 1],  dx/dt = lambda / T      (lambda = +-1 in the paper;
//                 any signed speed here: 0 halts, 2 is twice as fast)
//   reference     y_d(x) = S (b(x) - y0_d) + y0 + Delta sigma(x)
//                 b(x)   = Phi(x) . w                        (W phi(x) of the paper)
//                 S      = (g - y0) / (g_d - y0_d)           (K_s of the paper)
//   tracking      ydd = ydd_d + D (yd_d - yd) + K (y_d - y)
//                 yd_d  = dy_d/dx * dx_c/dt,   ydd_d = d2y_d/dx2 * (dx_c/dt)^2
//
// Choices of revdmp (the paper leaves them open or they are needed for the
// degenerate DOFs of real data):
//  * The weights fit the demonstrated *positions* directly: b(x_k) = y_demo(t_k)
//    by regularised least squares on a normalised Gaussian basis with centres
//    evenly spaced on [0, 1], wider than the other models' (kernel_overlap).
//  * S and Delta come from the shared per-DOF amplitude treatment of
//    amplitude.hpp (MakeDofAmplitude / MakeDofMap): for a DOF whose demonstrated
//    displacement |g_d - y0_d| is under degenerate_threshold x its range, the
//    paper's K_s = (g - y0)/(g_d - y0_d) would divide by ~0; such a DOF is
//    translated (S = 1) and the part Delta of the new displacement that
//    scaling cannot express is carried along sigma(x) = 10x^3 - 15x^4 + 6x^5
//    (minimum jerk: zero velocity and acceleration at both ends, so the
//    feed-forward stays smooth). Delta = 0 for spatially scaled DOFs: there the
//    model is exactly the paper's.
//  * The phase state integrates freely (dx/dt = lambda/T always); the reference
//    uses the clamped phase x_c = min(max(x, 0), 1) and dx_c/dt = lambda/T only
//    while 0 < x < 1 (0 outside): after the end (or before the start) the
//    reference holds at y_d(1) (y_d(0)). x = 0 and x = 1 are kinks of the
//    right-hand side, declared as root functions.
//  * K = stiffness and D = damping (default 2 sqrt(K), critically damped) are
//    the same for every DOF. With exact initial conditions the tracking error
//    stays zero, so K and D only act on perturbations and on the velocity jump
//    at a reversal (yd_d flips sign instantly; yd cannot).
//  * InitialState: x = 0, y = start, yd = yd_d(0) at lambda = 1 (a
//    demonstration that starts in motion is reproduced). FinalState: x = 1,
//    y = goal, at rest.
//
// State x = [x, y_1..y_D, yd_1..yd_D].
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

struct SdDmpOptions {
  /// Number of basis functions; 0 = DefaultBasisCount(duration, samples).
  int basis_count = 0;
  /// Kernel overlap: each Gaussian's value half-way to its neighbouring
  /// centre, in (0, 1): h_i = -4 ln(overlap) / d_i^2 for centre spacing d_i
  /// (0.8 gives h_i ~ 0.89 / d_i^2). Wider than the other models' 0.5: the
  /// positions are fitted directly here (docs/formulation.md §6.13).
  double kernel_overlap = 0.8;
  /// Tracking stiffness K [1/s^2], > 0.
  double stiffness = 100.0;
  /// Tracking damping D [1/s]; 0 = 2 sqrt(K) (critical damping).
  double damping = 0.0;
  AmplitudeOptions amplitude;
  RegressionOptions regression;

  /// Names the violated constraint and the value (Ceres style).
  bool IsValid(std::string* error) const;
};

struct SdDmpModel {
  SdDmpOptions options;  // resolved: basis_count, damping filled in
  std::vector<std::string> dof_names;
  double duration = 0.0;  // T [s]
  GaussianBasis basis;    // on x in [0, 1]
  std::vector<DofAmplitude> amplitude;
  Eigen::MatrixXd w;  // D x N
  LearnInfo info;     // target_rms: RMS of the positions about their mean; residual_rms: fit residual

  int dofs() const { return static_cast<int>(dof_names.size()); }
  /// Throws InputError naming the first inconsistency.
  void Validate() const;
};

/// Learns from one demonstration. Throws InputError / NumericalError.
SdDmpModel LearnSdDmp(const Demonstration& demo, const SdDmpOptions& options);

/// Executes an SdDmpModel; one per thread. Derivatives(), Jacobian(),
/// Roots() and the setters never allocate.
class SdDmpSystem : public MovementSystem {
 public:
  explicit SdDmpSystem(const SdDmpModel& model);
  explicit SdDmpSystem(const SdDmpModel&&) = delete;  // it refers to the model: no temporaries

  int state_size() const override { return 1 + 2 * dofs_; }
  void Derivatives(double t, const ConstVecRef& x, VecRef xdot) override;
  bool HasJacobian() const override { return true; }
  void Jacobian(double t, const ConstVecRef& x, MatRef J) override;
  int num_roots() const override { return 2; }
  void Roots(double t, const ConstVecRef& x, VecRef g) override;
  void StateScale(VecRef scale) const override;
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

  const SdDmpModel& model() const { return model_; }
  const DofMap& map(int j) const { return maps_[static_cast<size_t>(j)]; }
  /// Reference y_d and its first three derivatives with respect to the
  /// phase, at phase x (clamped to [0, 1]). Allocation-free; each output
  /// has size dofs().
  void Reference(double x, VecRef yd, VecRef dyd, VecRef d2yd, VecRef d3yd) const;

 private:
  void UpdateMaps();
  const SdDmpModel& model_;
  int dofs_;
  double lambda_ = 1.0;
  VectorXd start_, goal_;
  std::vector<DofMap> maps_;
  // scratch (mutable: Reference() is logically const)
  mutable VectorXd psi_, a_;
  mutable VectorXd r0_, r1_, r2_, r3_;
};

/// The normalised basis b(x) = Phi(x).w and its first three derivatives for
/// every row of W (each output size W.rows()). `psi`, `a`: scratch of size
/// basis.size(). Allocation-free. Exposed for tests.
void NormalisedBasisDerivatives(const GaussianBasis& basis, const Eigen::MatrixXd& W, double x,
                                VecRef psi, VecRef a, VecRef b0, VecRef b1, VecRef b2, VecRef b3);

}  // namespace revdmp
