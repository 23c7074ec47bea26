// Normalised Gaussian radial basis. See basis.hpp.
#include "revdmp/basis.hpp"

#include <cmath>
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

void GaussianBasis::Evaluate(double q, Eigen::Ref<Eigen::VectorXd> phi) const {
  NormalisedGaussianWeights(centres_.data(), widths_.data(), size(), q, phi.data());
}

void GaussianBasis::EvaluateWithDerivative(double q, Eigen::Ref<Eigen::VectorXd> phi,
                                           Eigen::Ref<Eigen::VectorXd> dphi) const {
  // psi_i' = -2 h_i (q - c_i) psi_i ;  Phi_i' = (psi_i' - Phi_i sum psi') / sum psi
  Evaluate(q, phi);
  const int n = size();
  double s = 0.0;
  for (int i = 0; i < n; ++i) {
    dphi(i) = -2.0 * widths_(i) * (q - centres_(i)) * phi(i);
    s += dphi(i);
  }
  for (int i = 0; i < n; ++i) dphi(i) -= phi(i) * s;
}

}  // namespace revdmp
