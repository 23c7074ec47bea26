// The right-hand side of an RdmpSystem along paths of one speed, for path
// planners that roll the model out many times (speed_profile.hpp): the same
// values as RdmpSystem::Derivatives, ::Jacobian and ::Roots, bit for bit
// (tested, test_rdmp.cpp), with the part that depends on the phase state s
// alone memoised per s.
//
// A reversible DMP's phase does not depend on the positions (ds/dt =
// lambda alpha_z), so every path rolled out from the same phase state with
// the same steps visits the same phase states, whatever its start, goal or
// start position. The phase part - z and w (one expm1), the gating (one
// pow), the kernels of the basis' window and the forcing terms p_j =
// c(lambda) f_j(z) v(z) A_j, and for the path's second derivative dp_j/ds
// from the same window's kernels - is most of an evaluation's cost;
// the DOFs' transformation systems (rdmp_kernel::DofRate, a few flops per
// DOF) are the rest. A re-plan after a new goal or start, or from a start
// off the previous path, then evaluates only the latter.
//
// Memory: `capacity` entries (8 + 2 D values each, and an index on the bits
// of s and lambda) allocated at construction. When they are all used the
// memo is emptied (a generation counter: O(1)), so the evaluator never
// allocates afterwards, and its results never depend on what it holds.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <string>

#include "revdmp/ode_system.hpp"
#include "revdmp/rdmp.hpp"

namespace revdmp {

class RdmpPathEvaluator final : public OdeSystem {
 public:
  /// The system must outlive the evaluator; its start and goal may change
  /// at any time (the memo holds no DOF map). capacity >= 16, rounded up to
  /// a power of two.
  RdmpPathEvaluator(RdmpSystem& system, int capacity);

  RdmpSystem& system() { return system_; }
  /// The speed of the evaluator and of its system.
  void SetSpeed(double lambda);
  double speed() const { return lambda_; }

  int state_size() const override { return system_.state_size(); }
  /// = RdmpSystem::Derivatives.
  void Derivatives(double t, const ConstVecRef& x, VecRef xdot) override;
  /// xdot = F(x) and the path's second derivative per DOF, ddy[j] =
  /// (dF/dx F)_{1+j} = RdmpSystem::Jacobian(x).row(1 + j).dot(xdot) (the
  /// Jacobian's row has two nonzeros: the same sum).
  void PathDerivatives(const ConstVecRef& x, VecRef xdot, double* ddy);
  int num_roots() const override { return system_.num_roots(); }
  /// = RdmpSystem::Roots.
  void Roots(double t, const ConstVecRef& x, VecRef g) override;
  void StateScale(VecRef scale) const override { system_.StateScale(scale); }
  std::string CheckState(double t, const ConstVecRef& x) const override { return system_.CheckState(t, x); }

  /// Phase states found in the memo, and computed (since construction).
  long hits() const { return hits_; }
  long misses() const { return misses_; }

 private:
  // The entry of phase state s at the current speed (computed if absent;
  // with its phase derivatives if `derivative`): layout in rdmp_path.cpp.
  const double* Phase(double s, bool derivative);
  void ComputePhase(double s, double* e);
  void ComputePhaseDerivative(double s, double* e);
  // inv_S_(j) = 1 / S and kappa_alpha_(j) = alpha_y kappa of DOF j for the
  // system's current map (called when its S is not last_S_(j)).
  void RefreshDofConstants(int j);

  RdmpSystem& system_;
  const RdmpModel& model_;
  int D_;
  double lambda_ = 1.0;
  FastGating gating_;
  GaussianBasis::WindowHint hint_;
  // The kernels' window of phase state window_s_ (bits) in psi_.
  void ComputeWindow(double s, double z, double v);
  Eigen::VectorXd psi_, scratch_, xdot_;
  int window_lo_ = 1, window_hi_ = 0;
  double window_sum_ = 1.0;
  std::uint64_t window_s_ = 0;
  bool window_valid_ = false;
  Eigen::MatrixXd jac_;  // non-finite states: the system's own Jacobian
  // The memo: a log of capacity_ entries of stride_ values (key and data)
  // in the order they were computed, used_ of them valid, and an index of
  // 2 capacity_ slots (open addressing; a slot is in use if its generation
  // is the current one) to their positions. last_: the last lookup's entry;
  // cursor_: the entry after it in the log, the next lookup's first guess
  // (a rollout that repeats an earlier one reads the log in order).
  int capacity_ = 0, stride_ = 0;
  std::uint64_t used_ = 0, last_ = 0, cursor_ = 0;
  std::uint32_t generation_ = 1;
  std::unique_ptr<double[]> entries_;
  // A slot: the bits of its entry's s (compared before the entry is read:
  // one memory access per probe), its generation and the entry's position.
  struct Slot {
    std::uint64_t s_bits;
    std::uint32_t generation, index;
  };
  std::unique_ptr<Slot[]> slots_;
  // The S per DOF the constants are for, and the constants.
  Eigen::VectorXd last_S_, inv_S_, kappa_alpha_;
  long hits_ = 0, misses_ = 0;
};

}  // namespace revdmp
