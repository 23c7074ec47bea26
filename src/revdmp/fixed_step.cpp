// Fixed-step RK4 and Euler. See fixed_step.hpp.
#include "revdmp/fixed_step.hpp"

#include <cmath>
#include <stdexcept>

namespace revdmp {

std::string ToString(FixedStepMethod m) { return m == FixedStepMethod::kRk4 ? "rk4" : "euler"; }
bool FromString(const std::string& s, FixedStepMethod* m) {
  if (s == "rk4") { *m = FixedStepMethod::kRk4; return true; }
  if (s == "euler") { *m = FixedStepMethod::kEuler; return true; }
  return false;
}

FixedStepIntegrator::FixedStepIntegrator(FixedStepMethod method, double max_step)
    : method_(method), max_step_(max_step) {
  if (!(max_step > 0.0) || !std::isfinite(max_step)) {
    throw std::invalid_argument("step = " + std::to_string(max_step) + ". Violated constraint: step > 0");
  }
}

void FixedStepIntegrator::Reset(OdeSystem& system, double t0, const ConstVecRef& x0) {
  const int n = system.state_size();
  if (x0.size() != n) {
    throw std::invalid_argument("initial state: expected " + std::to_string(n) + " values, got " +
                                std::to_string(x0.size()));
  }
  system_ = &system;
  t_ = t0;
  x_ = x0;
  k1_.resize(n);
  k2_.resize(n);
  k3_.resize(n);
  k4_.resize(n);
  tmp_.resize(n);
  stats_ = IntegratorStats{};
}

bool FixedStepIntegrator::Step(double h) {
  OdeSystem& sys = *system_;
  if (method_ == FixedStepMethod::kEuler) {
    sys.Derivatives(t_, x_, k1_);
    tmp_ = x_ + h * k1_;
    stats_.rhs_evaluations += 1;
  } else {
    sys.Derivatives(t_, x_, k1_);
    tmp_ = x_ + (0.5 * h) * k1_;
    sys.Derivatives(t_ + 0.5 * h, tmp_, k2_);
    tmp_ = x_ + (0.5 * h) * k2_;
    sys.Derivatives(t_ + 0.5 * h, tmp_, k3_);
    tmp_ = x_ + h * k3_;
    sys.Derivatives(t_ + h, tmp_, k4_);
    tmp_ = x_ + (h / 6.0) * (k1_ + 2.0 * k2_ + 2.0 * k3_ + k4_);
    stats_.rhs_evaluations += 4;
  }
  if (!tmp_.allFinite()) return false;
  x_.swap(tmp_);
  t_ += h;
  stats_.steps += 1;
  stats_.last_step = h;
  return true;
}

IntegratorStatus FixedStepIntegrator::IntegrateTo(double t_out, VecRef x) {
  if (!system_) throw std::logic_error("FixedStepIntegrator: IntegrateTo before Reset");
  if (x.size() != x_.size()) {
    throw std::invalid_argument("output state: expected " + std::to_string(x_.size()) + " values, got " +
                                std::to_string(x.size()));
  }
  if (!(t_out >= t_)) throw std::invalid_argument("IntegrateTo: t_out is before the current time");
  const double span = t_out - t_;
  if (span > 0.0) {
    const long n = std::max(1L, static_cast<long>(std::ceil(span / max_step_ * (1.0 - 1e-12))));
    const double h = span / static_cast<double>(n);
    const double t_start = t_;
    for (long i = 0; i < n; ++i) {
      if (!Step(h)) {
        return IntegratorStatus::Failure("state not finite after a step at t = " + std::to_string(t_));
      }
      t_ = t_start + h * static_cast<double>(i + 1);  // no drift
    }
    t_ = t_out;
  }
  x = x_;
  std::string msg = system_->CheckState(t_, x_);
  if (!msg.empty()) return IntegratorStatus::Failure(std::move(msg));
  return IntegratorStatus::Ok();
}

}  // namespace revdmp
