// Normalised Gaussian radial basis. See basis.hpp.
#include "revdmp/basis.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace revdmp {

GaussianBasis::GaussianBasis(Eigen::VectorXd centres, Eigen::VectorXd widths)
    : centres_(std::move(centres)), widths_(std::move(widths)) {
  if (centres_.size() != widths_.size()) {
    throw std::invalid_argument("GaussianBasis: " + std::to_string(centres_.size()) +
                                " centres but " + std::to_string(widths_.size()) + " widths");
  }
  if (centres_.size() < 1) throw std::invalid_argument("GaussianBasis: needs at least one centre");
  for (int i = 0; i < widths_.size(); ++i) {
    if (!(widths_(i) > 0.0) || !std::isfinite(widths_(i)) || !std::isfinite(centres_(i))) {
      throw std::invalid_argument("GaussianBasis: width " + std::to_string(i) +
                                  " must be positive and finite");
    }
  }
}

GaussianBasis GaussianBasis::FromCentres(const Eigen::VectorXd& centres) {
  const int n = static_cast<int>(centres.size());
  Eigen::VectorXd widths(n);
  if (n == 1) {
    widths(0) = 1.0;
  } else {
    for (int i = 0; i < n; ++i) {
      const double d = (i + 1 < n) ? centres(i + 1) - centres(i) : centres(i) - centres(i - 1);
      if (!(std::abs(d) > 0.0)) {
        throw std::invalid_argument("GaussianBasis: centres " + std::to_string(i) +
                                    " and its neighbour coincide");
      }
      widths(i) = 4.0 * std::log(2.0) / (d * d);
    }
  }
  return GaussianBasis(centres, widths);
}

// Fast path for double (execution and learning). Same formula as the
// template NormalisedGaussianWeights in basis.hpp (which serves automatic
// differentiation), with one difference: a kernel whose exponent exceeds the
// smallest one by more than kNegligibleExponent contributes psi_i / max psi <
// e^-70 < 2^-100 and is set to exactly 0 instead of being exponentiated
// (most of them would underflow to 0 anyway: with neighbouring kernels
// crossing at 1/2, only about 10 kernels around q are above the cut-off,
// whatever N). That is 47 binary orders of magnitude below the round-off of
// the sum (>= 1), so phi changes by < 1e-30 absolute; the exponentials and the
// divisions are done only on the window [lo, hi] of kernels above it.
// NaN / inf in q still give NaN (0 / 0), so integrators see a non-finite
// right-hand side as before.
// NormalisedGaussianWeights(const double*, ...) below is the non-template
// overload of the template for T = double: once declared in basis.hpp it is
// what the reversible DMP's kernel (rdmp_kernel.hpp) calls for execution.
namespace {

constexpr double kNegligibleExponent = 70.0;

/// Writes phi (size n) and returns the window [*lo, *hi] outside which phi
/// is 0 (empty, *lo > *hi, for a non-finite q, when phi is NaN).
void Weights(const double* c, const double* h, int n, double q, double* phi, int* lo, int* hi) {
  // Exponents e_i = h_i (q - c_i)^2 and their minimum (vectorised by Eigen).
  Eigen::Map<Eigen::ArrayXd> e(phi, n);
  e = Eigen::Map<const Eigen::ArrayXd>(h, n) * (q - Eigen::Map<const Eigen::ArrayXd>(c, n)).square();
  const double emin = e.minCoeff();
  const double cut = emin + kNegligibleExponent;
  // The window: from the first to the last kernel at or under the cut-off
  // (for centres in order, every kernel inside it is; the test below keeps
  // any order exact). A NaN (non-finite q) is never under it.
  int first = 0, last = n - 1;
  while (first < n && !(phi[first] <= cut)) phi[first++] = 0.0;
  if (first == n) {  // q not finite: NaN like the plain formula (0 / 0)
    const double nan = std::numeric_limits<double>::quiet_NaN();
    for (int i = 0; i < n; ++i) phi[i] = nan;
    *lo = n;
    *hi = -1;
    return;
  }
  while (!(phi[last] <= cut)) phi[last--] = 0.0;
  double sum = 0.0;
  for (int i = first; i <= last; ++i) {
    const double p = phi[i] <= cut ? std::exp(emin - phi[i]) : 0.0;
    phi[i] = p;
    sum += p;
  }
  for (int i = first; i <= last; ++i) phi[i] /= sum;
  *lo = first;
  *hi = last;
}

}  // namespace

void NormalisedGaussianWeights(const double* c, const double* h, int N, const double& q, double* phi) {
  int lo, hi;
  Weights(c, h, N, q, phi, &lo, &hi);
}

void GaussianBasis::Evaluate(double q, Eigen::Ref<Eigen::VectorXd> phi) const {
  int lo, hi;
  Weights(centres_.data(), widths_.data(), size(), q, phi.data(), &lo, &hi);
}

void GaussianBasis::EvaluateWithDerivative(double q, Eigen::Ref<Eigen::VectorXd> phi,
                                           Eigen::Ref<Eigen::VectorXd> dphi) const {
  // psi_i' = -2 h_i (q - c_i) psi_i ;  Phi_i' = (psi_i' - Phi_i sum psi') / sum psi
  const int n = size();
  int lo, hi;
  Weights(centres_.data(), widths_.data(), n, q, phi.data(), &lo, &hi);
  if (hi < lo) {
    dphi.setConstant(std::numeric_limits<double>::quiet_NaN());
    return;
  }
  double* dp = dphi.data();
  const double* p = phi.data();
  const double* c = centres_.data();
  const double* h = widths_.data();
  for (int i = 0; i < lo; ++i) dp[i] = 0.0;
  for (int i = hi + 1; i < n; ++i) dp[i] = 0.0;
  double s = 0.0;
  for (int i = lo; i <= hi; ++i) {
    dp[i] = -2.0 * h[i] * (q - c[i]) * p[i];
    s += dp[i];
  }
  for (int i = lo; i <= hi; ++i) dp[i] -= p[i] * s;
}

}  // namespace revdmp
