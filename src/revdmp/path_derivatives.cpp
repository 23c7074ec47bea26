// The path's derivatives in a second-order Taylor scalar. See path_derivatives.hpp.
#include "revdmp/path_derivatives.hpp"

#include <cmath>

#include "revdmp/rdmp_kernel.hpp"

namespace revdmp {

namespace {
// f(a) to second order from f, f', f'' at a.v.
Taylor2 Chain(const Taylor2& a, double f, double f1, double f2) {
  return Taylor2(f, f1 * a.d1, f2 * a.d1 * a.d1 + f1 * a.d2);
}
}  // namespace

Taylor2& Taylor2::operator*=(const Taylor2& b) {
  *this = *this * b;
  return *this;
}
Taylor2& Taylor2::operator/=(const Taylor2& b) {
  *this = *this / b;
  return *this;
}
Taylor2 operator-(const Taylor2& a) { return Taylor2(-a.v, -a.d1, -a.d2); }
Taylor2 operator+(const Taylor2& a, const Taylor2& b) { return Taylor2(a.v + b.v, a.d1 + b.d1, a.d2 + b.d2); }
Taylor2 operator-(const Taylor2& a, const Taylor2& b) { return Taylor2(a.v - b.v, a.d1 - b.d1, a.d2 - b.d2); }
Taylor2 operator*(const Taylor2& a, const Taylor2& b) {
  return Taylor2(a.v * b.v, a.d1 * b.v + a.v * b.d1, a.d2 * b.v + 2.0 * a.d1 * b.d1 + a.v * b.d2);
}
Taylor2 operator/(const Taylor2& a, const Taylor2& b) {
  const double r = 1.0 / b.v;
  return a * Chain(b, r, -r * r, 2.0 * r * r * r);
}
Taylor2 exp(const Taylor2& a) {
  const double e = std::exp(a.v);
  return Chain(a, e, e, e);
}
Taylor2 expm1(const Taylor2& a) {
  const double e = std::exp(a.v);
  return Chain(a, std::expm1(a.v), e, e);
}
Taylor2 log(const Taylor2& a) { return Chain(a, std::log(a.v), 1.0 / a.v, -1.0 / (a.v * a.v)); }
Taylor2 log1p(const Taylor2& a) {
  const double r = 1.0 / (1.0 + a.v);
  return Chain(a, std::log1p(a.v), r, -r * r);
}
Taylor2 sinh(const Taylor2& a) {
  const double s = std::sinh(a.v);
  return Chain(a, s, std::cosh(a.v), s);
}
Taylor2 tanh(const Taylor2& a) {
  const double t = std::tanh(a.v), d = 1.0 - t * t;
  return Chain(a, t, d, -2.0 * t * d);
}
Taylor2 sqrt(const Taylor2& a) {
  const double s = std::sqrt(a.v);
  return Chain(a, s, 0.5 / s, -0.25 / (s * a.v));
}
Taylor2 pow(const Taylor2& a, const Taylor2& b) {
  if (b.d1 == 0.0 && b.d2 == 0.0) {  // a constant exponent: no logarithm of a
    const double p = b.v;
    return Chain(a, std::pow(a.v, p), p * std::pow(a.v, p - 1.0), p * (p - 1.0) * std::pow(a.v, p - 2.0));
  }
  return exp(b * log(a));
}

PathDerivatives::PathDerivatives(const RdmpSystem& system) : system_(system), D_(system.dofs()) {
  const RdmpModel& m = system.model();
  const int N = m.basis.size();
  centres_.resize(static_cast<size_t>(N));
  widths_.resize(static_cast<size_t>(N));
  phi_.resize(static_cast<size_t>(N));
  wf_.resize(static_cast<size_t>(m.w_fwd.size()));
  wr_.resize(static_cast<size_t>(m.w_rev.size()));
  for (int i = 0; i < N; ++i) {
    centres_[static_cast<size_t>(i)] = m.basis.centres()(i);
    widths_[static_cast<size_t>(i)] = m.basis.widths()(i);
  }
  for (Eigen::Index i = 0; i < m.w_fwd.size(); ++i) wf_[static_cast<size_t>(i)] = m.w_fwd.data()[i];
  for (Eigen::Index i = 0; i < m.w_rev.size(); ++i) wr_[static_cast<size_t>(i)] = m.w_rev.data()[i];
  xs_.resize(static_cast<size_t>(1 + D_));
  xd_.resize(static_cast<size_t>(1 + D_));
  maps_.resize(static_cast<size_t>(D_));
  f_.resize(static_cast<size_t>(1 + D_));
  jf_.resize(static_cast<size_t>(1 + D_));
}

void PathDerivatives::Evaluate(double direction, const ConstVecRef& x, const double* c1, const double* c2) {
  const RdmpModel& m = system_.model();
  rdmp_kernel::Params<Taylor2> p;
  p.centres = centres_.data();
  p.widths = widths_.data();
  p.weights_fwd = wf_.data();
  p.weights_rev = wr_.empty() ? wf_.data() : wr_.data();
  p.alpha_y = m.options.alpha_y;
  p.alpha_z = m.options.alpha_z;
  p.gating_m = m.options.gating_m;
  for (int k = 0; k <= D_; ++k)
    xs_[static_cast<size_t>(k)] = Taylor2(x(k), c1 ? c1[k] : 0.0, c2 ? c2[k] : 0.0);
  rdmp_kernel::Derivatives(m, maps_.data(), direction, p, xs_.data(), xd_.data(), phi_.data());
}

void PathDerivatives::At(double direction, const ConstVecRef& x, double* dy, double* ddy, double* dddy) {
  for (int j = 0; j < D_; ++j) maps_[static_cast<size_t>(j)] = system_.map(j);
  Evaluate(direction, x, nullptr, nullptr);
  for (int k = 0; k <= D_; ++k) f_[static_cast<size_t>(k)] = xd_[static_cast<size_t>(k)].v;
  Evaluate(direction, x, f_.data(), nullptr);  // d1 = J F
  for (int k = 0; k <= D_; ++k) jf_[static_cast<size_t>(k)] = xd_[static_cast<size_t>(k)].d1;
  if (dddy) Evaluate(direction, x, f_.data(), jf_.data());  // d2 = F''[F, F] + J J F
  for (int j = 0; j < D_; ++j) {
    if (dy) dy[j] = f_[static_cast<size_t>(1 + j)];
    if (ddy) ddy[j] = jf_[static_cast<size_t>(1 + j)];
    if (dddy) dddy[j] = xd_[static_cast<size_t>(1 + j)].d2;
  }
}

Eigen::VectorXd PathJerkPeak(const RdmpSystem& system, const Eigen::MatrixXd& states, double dir) {
  const int D = system.dofs();
  const Eigen::Index M = states.rows();
  Eigen::VectorXd peak = Eigen::VectorXd::Zero(D), d3(D), x(1 + D);
  PathDerivatives pd(system);
  for (Eigen::Index k = M / 20; k < M - M / 20; ++k) {
    x = states.row(k).transpose();
    pd.At(dir, x, nullptr, nullptr, d3.data());
    peak = peak.cwiseMax(d3.cwiseAbs());
  }
  return peak;
}

}  // namespace revdmp
