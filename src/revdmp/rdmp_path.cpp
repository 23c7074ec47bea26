// RdmpPathEvaluator (rdmp_path.hpp). The DOF parts are RdmpSystem's own
// (rdmp_kernel::DofRate, rdmp_eval.hpp), the phase parts written as in
// RdmpSystem::Derivatives and ::Jacobian (rdmp.cpp), in the same order, so
// that the results are the same bits (test_rdmp.cpp compares them).
#include "revdmp/rdmp_path.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "revdmp/error.hpp"
#include "revdmp/rdmp_eval.hpp"
#include "revdmp/rdmp_kernel.hpp"

namespace revdmp {

namespace {
// Entry layout (rdmp_path.hpp): the key (s, lambda), z, w, sigma, offset
// rate, derivative flag, gating v, p (D), dp/ds (D): one record per lookup.
constexpr int kS = 0, kLambda = 1, kZ = 2, kW = 3, kSigma = 4, kOffsetRate = 5, kHasDerivative = 6, kV = 7, kP = 8;

std::uint64_t Bits(double x) {
  std::uint64_t b;
  std::memcpy(&b, &x, sizeof b);
  return b;
}
}  // namespace

RdmpPathEvaluator::RdmpPathEvaluator(RdmpSystem& system, int capacity)
    : system_(system), model_(system.model()), D_(system.dofs()), lambda_(system.speed()) {
  if (capacity < 16) throw InputError("path evaluator: capacity = " + std::to_string(capacity) + ". Violated constraint: >= 16");
  if (capacity > (1 << 24)) throw InputError("path evaluator: capacity = " + std::to_string(capacity) + " exceeds 2^24");
  capacity_ = 16;
  while (capacity_ < capacity) capacity_ *= 2;
  stride_ = kP + 2 * D_;
  slots_.reset(new Slot[2 * static_cast<size_t>(capacity_)]());  // generation 0: empty
  entries_.reset(new double[static_cast<size_t>(capacity_) * static_cast<size_t>(stride_)]);
  gating_ = FastGating(model_.options, -model_.s_start);
  const int N = model_.basis.size();
  psi_.resize(N);
  scratch_.resize(2 * D_);
  xdot_.resize(1 + D_);
  jac_.resize(1 + D_, 1 + D_);
  last_S_ = Eigen::VectorXd::Constant(D_, std::numeric_limits<double>::quiet_NaN());
  inv_S_.resize(D_);
  kappa_alpha_.resize(D_);
}

void RdmpPathEvaluator::SetSpeed(double lambda) {
  lambda_ = lambda;
  system_.SetSpeed(lambda);
}

void RdmpPathEvaluator::RefreshDofConstants(int j) {
  // As RdmpSystem::UpdateMaps.
  const RdmpOptions& o = model_.options;
  const double S = system_.map(j).S;
  last_S_(j) = S;
  inv_S_(j) = 1.0 / S;
  kappa_alpha_(j) = o.alpha_y * rdmp_kernel::Kappa(o.lde_form, model_.amplitude[static_cast<size_t>(j)].amplitude, S);
}

const double* RdmpPathEvaluator::Phase(double s, bool derivative) {
  const std::uint64_t bs = Bits(s), bl = Bits(lambda_);
  const auto match = [&](std::uint64_t i) -> double* {
    if (i >= used_) return nullptr;
    double* e = entries_.get() + i * static_cast<std::uint64_t>(stride_);
    return Bits(e[kS]) == bs && Bits(e[kLambda]) == bl ? e : nullptr;
  };
  // The same phase state as the last lookup (an RK4 step's two middle
  // stages; the roots and derivatives of one state), the one after it in the
  // log (a rollout repeating an earlier one's sequence), then the index.
  double* e = match(last_);
  if (!e && (e = match(cursor_))) last_ = cursor_++;
  const std::uint64_t mask = static_cast<std::uint64_t>(2 * capacity_) - 1;
  const std::uint64_t start = ((bs ^ (bl * 0x9E3779B97F4A7C15ull)) * 0xBF58476D1CE4E5B9ull) >> 32 & mask;
  std::uint64_t k = start;
  for (; !e && slots_[k].generation == generation_; k = (k + 1) & mask)
    if (slots_[k].s_bits == bs && (e = match(slots_[k].index))) {
      last_ = slots_[k].index;
      cursor_ = last_ + 1;
    }
  if (e) {
    ++hits_;
    if (derivative && e[kHasDerivative] == 0.0) ComputePhaseDerivative(s, e);
    return e;
  }
  ++misses_;  // k: the probe's first free slot
  if (used_ == static_cast<std::uint64_t>(capacity_)) {
    // The log is full: emptied.
    if (++generation_ == 0) {
      for (std::uint64_t q = 0; q <= mask; ++q) slots_[q].generation = 0;
      generation_ = 1;
    }
    used_ = 0;
    k = start;
  }
  slots_[k] = Slot{bs, generation_, static_cast<std::uint32_t>(used_)};
  last_ = used_++;
  cursor_ = used_;
  e = entries_.get() + last_ * static_cast<std::uint64_t>(stride_);
  e[kS] = s;
  e[kLambda] = lambda_;
  ComputePhase(s, e);
  if (derivative) ComputePhaseDerivative(s, e);
  return e;
}

// RdmpSystem::CachedPhase's window: the kernels at z into psi_ (none where
// the gating v is 0), kept for phase state s.
void RdmpPathEvaluator::ComputeWindow(double s, double z, double v) {
  window_lo_ = 1;
  window_hi_ = 0;
  window_sum_ = 1.0;
  if (!(v == 0.0 && z == z)) window_sum_ = model_.basis.Window(z, psi_.data(), &window_lo_, &window_hi_, &hint_);
  window_s_ = Bits(s);
  window_valid_ = true;
}

// RdmpSystem::Derivatives' phase part.
void RdmpPathEvaluator::ComputePhase(double s, double* e) {
  const RdmpOptions& o = model_.options;
  double z, w;
  PhaseOfState(s, &z, &w);
  const double v = gating_.Value(s, z, w);
  ComputeWindow(s, z, v);
  const int lo = window_lo_, hi = window_hi_;
  const bool fwd = lambda_ >= 0.0 || o.forcing_terms == ForcingTerms::kSingle;
  const double* W = (fwd ? model_.w_fwd : model_.w_rev).data();
  const double cl = o.speed_scales_forcing ? lambda_ : 1.0;
  const double gate = cl * v / window_sum_;
  for (int j = 0; j < D_; ++j) {
    double f = 0.0;  // the forcing sum of the window, in RdmpSystem's order
    for (int i = lo; i <= hi; ++i) f += W[D_ * i + j] * psi_(i);
    e[kP + j] = f * gate * model_.amplitude[static_cast<size_t>(j)].amplitude;
  }
  e[kZ] = z;
  e[kW] = w;
  e[kSigma] = 0.5 * (1.0 + z);
  e[kOffsetRate] = lambda_ * o.alpha_z * 0.5 * w;
  e[kHasDerivative] = 0.0;
  e[kV] = v;
}

// RdmpSystem::Jacobian's phase part: dp_j/ds, from the window of the same
// phase state when it is the last one computed (a grid point's end state,
// a midpoint: its right-hand side just evaluated).
void RdmpPathEvaluator::ComputePhaseDerivative(double s, double* e) {
  const double z = e[kZ], w = e[kW], v = e[kV];
  if (!(window_valid_ && window_s_ == Bits(s))) ComputeWindow(s, z, v);
  rdmp_eval::ForcingPhaseDerivative(model_, lambda_, z, w, v, gating_.Derivative(s, z, w, v), psi_.data(), window_lo_,
                                    window_hi_, window_sum_, scratch_.data(), e + kP + D_);
  e[kHasDerivative] = 1.0;
}

void RdmpPathEvaluator::Derivatives(double t, const ConstVecRef& x, VecRef xdot) {
  const double s = x(0);
  if (!std::isfinite(s)) {
    system_.Derivatives(t, x, xdot);
    return;
  }
  const double* e = Phase(s, false);
  const RdmpOptions& o = model_.options;
  xdot(0) = lambda_ * o.alpha_z;
  for (int j = 0; j < D_; ++j) {
    if (!(system_.map(j).S == last_S_(j))) RefreshDofConstants(j);
    const double inv_S = inv_S_(j), ka = kappa_alpha_(j);
    xdot(1 + j) = rdmp_kernel::DofRate(o.stabilisation, lambda_, model_.amplitude[static_cast<size_t>(j)], system_.map(j),
                                       inv_S, ka, x(1 + j), e[kSigma], e[kP + j], e[kOffsetRate]);
  }
}

void RdmpPathEvaluator::PathDerivatives(const ConstVecRef& x, VecRef xdot, double* ddy) {
  const double s = x(0);
  if (!std::isfinite(s)) {
    system_.Derivatives(0.0, x, xdot);
    system_.Jacobian(0.0, x, jac_);
    for (int j = 0; j < D_; ++j) ddy[j] = jac_.row(1 + j).dot(xdot);
    return;
  }
  const double* e = Phase(s, true);
  const RdmpOptions& o = model_.options;
  xdot(0) = lambda_ * o.alpha_z;
  for (int j = 0; j < D_; ++j) {
    const DofAmplitude& a = model_.amplitude[static_cast<size_t>(j)];
    const DofMap& m = system_.map(j);
    if (!(system_.map(j).S == last_S_(j))) RefreshDofConstants(j);
    const double inv_S = inv_S_(j), ka = kappa_alpha_(j);
    xdot(1 + j) = rdmp_kernel::DofRate(o.stabilisation, lambda_, a, m, inv_S, ka, x(1 + j), e[kSigma], e[kP + j],
                                       e[kOffsetRate]);
    double d_ds, d_dy;  // the Jacobian's row 1 + j
    rdmp_eval::DofJacobian(o, lambda_, a, m, inv_S, ka, x(1 + j), e[kSigma], e[kZ], e[kW], e[kP + D_ + j], &d_ds, &d_dy);
    ddy[j] = d_ds * xdot(0) + d_dy * xdot(1 + j);
  }
}

void RdmpPathEvaluator::Roots(double t, const ConstVecRef& x, VecRef g) {
  const double s = x(0);
  if (!std::isfinite(s)) {
    system_.Roots(t, x, g);
    return;
  }
  const double sigma = Phase(s, false)[kSigma];
  const RdmpOptions& o = model_.options;
  g(2 * D_) = x(0) + model_.s_start;
  g(2 * D_ + 1) = x(0) - model_.s_start;
  for (int j = 0; j < D_; ++j) {
    const DofAmplitude& a = model_.amplitude[static_cast<size_t>(j)];
    if (!(system_.map(j).S == last_S_(j))) RefreshDofConstants(j);
    rdmp_eval::DofRoots(o, a, rdmp_kernel::DemoFrame(a, system_.map(j), inv_S_(j), x(1 + j), sigma), &g(2 * j),
                        &g(2 * j + 1));
  }
}

}  // namespace revdmp
