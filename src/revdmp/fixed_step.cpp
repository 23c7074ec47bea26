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
  // Plain loops over the state (the same coefficient-wise arithmetic as the
  // Eigen expressions they replace, in the same order: identical bits),
  // without the expressions' per-call set-up: the state has 2-50 entries.
  OdeSystem& sys = *system_;
  const Eigen::Index n = x_.size();
  const double* x = x_.data();
  double* t = tmp_.data();
  bool finite = true;
  if (method_ == FixedStepMethod::kEuler) {
    sys.Derivatives(t_, x_, k1_);
    const double* a = k1_.data();
    for (Eigen::Index i = 0; i < n; ++i) t[i] = x[i] + h * a[i];
    stats_.rhs_evaluations += 1;
  } else {
    const double hh = 0.5 * h, h6 = h / 6.0;
    const double *a = k1_.data(), *b = k2_.data(), *c = k3_.data(), *d = k4_.data();
    sys.Derivatives(t_, x_, k1_);
    for (Eigen::Index i = 0; i < n; ++i) t[i] = x[i] + hh * a[i];
    sys.Derivatives(t_ + hh, tmp_, k2_);
    for (Eigen::Index i = 0; i < n; ++i) t[i] = x[i] + hh * b[i];
    sys.Derivatives(t_ + hh, tmp_, k3_);
    for (Eigen::Index i = 0; i < n; ++i) t[i] = x[i] + h * c[i];
    sys.Derivatives(t_ + h, tmp_, k4_);
    for (Eigen::Index i = 0; i < n; ++i) t[i] = x[i] + h6 * (a[i] + 2.0 * b[i] + 2.0 * c[i] + d[i]);
    stats_.rhs_evaluations += 4;
  }
  for (Eigen::Index i = 0; i < n; ++i) finite = finite && std::isfinite(t[i]);
  if (!finite) return false;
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
