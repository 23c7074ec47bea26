// Central-difference Jacobian of an OdeSystem, for checking analytic ones.
#pragma once

#include <Eigen/Core>

#include "revdmp/ode_system.hpp"

namespace revdmp::testing {

/// (f(x + h e_c) - f(x - h e_c)) / 2h column by column; error O(h^2 f''').
inline Eigen::MatrixXd CentralDifferenceJacobian(OdeSystem& sys, const Eigen::VectorXd& x, double h) {
  const Eigen::Index n = x.size();
  Eigen::MatrixXd J(n, n);
  Eigen::VectorXd fp(n), fm(n);
  for (Eigen::Index c = 0; c < n; ++c) {
    Eigen::VectorXd xp = x, xm = x;
    xp(c) += h;
    xm(c) -= h;
    sys.Derivatives(0.0, xp, fp);
    sys.Derivatives(0.0, xm, fm);
    J.col(c) = (fp - fm) / (2.0 * h);
  }
  return J;
}

}  // namespace revdmp::testing
