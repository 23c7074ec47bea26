// Fixed-step explicit integrators (classic RK4, forward Euler) for real-time
// control loops (125 Hz - 1 kHz). Buffers are sized in Reset(); Step() and
// IntegrateTo() never allocate (tested). Accuracy on the models:
// docs/formulation.md §10.3.
//
// Real-time use:
//   FixedStepIntegrator rk4(FixedStepMethod::kRk4, 0.008);
//   rk4.Reset(system, 0.0, x0);
//   loop { system.SetSpeed(lambda); system.SetGoal(g); rk4.Step(0.008); use rk4.state(); }
// The inputs may change between steps: a one-step method needs no restart.
#pragma once

#include <string>

#include "revdmp/integrator.hpp"

namespace revdmp {

enum class FixedStepMethod { kRk4, kEuler };
std::string ToString(FixedStepMethod m);
bool FromString(const std::string& s, FixedStepMethod* m);

class FixedStepIntegrator final : public Integrator {
 public:
  /// `max_step` [s] > 0: IntegrateTo() divides each interval into the fewest
  /// equal steps no longer than max_step, so outputs land exactly.
  FixedStepIntegrator(FixedStepMethod method, double max_step);

  std::string name() const override { return ToString(method_); }
  void Reset(OdeSystem& system, double t0, const ConstVecRef& x0) override;
  IntegratorStatus IntegrateTo(double t_out, VecRef x) override;
  void NotifyDiscontinuity() override { ++stats_.restarts; }
  double time() const override { return t_; }
  const IntegratorStats& stats() const override { return stats_; }

  /// One step of size dt (> 0) from the current state. Returns false (and
  /// leaves the state unchanged) if the new state is not finite.
  bool Step(double dt);
  const VectorXd& state() const { return x_; }
  double max_step() const { return max_step_; }

 private:
  FixedStepMethod method_;
  double max_step_;
  OdeSystem* system_ = nullptr;
  double t_ = 0.0;
  VectorXd x_, k1_, k2_, k3_, k4_, tmp_;
  IntegratorStats stats_;
};

}  // namespace revdmp
