// Regression of forcing-term weights. See learning.hpp.
#include "revdmp/learning.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "revdmp/error.hpp"

namespace revdmp {

std::string ToString(RegressionMethod m) {
  switch (m) {
    case RegressionMethod::kLwr: return "lwr";
    case RegressionMethod::kLeastSquares: return "ls";
  }
  return "unknown";
}

bool FromString(const std::string& s, RegressionMethod* m) {
  if (s == "lwr") { *m = RegressionMethod::kLwr; return true; }
  if (s == "ls") { *m = RegressionMethod::kLeastSquares; return true; }
  return false;
}

Eigen::VectorXd FitWeights(const Eigen::MatrixXd& phi, const Eigen::VectorXd& multiplier,
                           const Eigen::VectorXd& target, const RegressionOptions& options,
                           const std::string& what) {
  const Eigen::Index K = phi.rows(), N = phi.cols();
  if (multiplier.size() != K || target.size() != K) {
    throw std::invalid_argument("FitWeights: expected " + std::to_string(K) + " samples, got " +
                                std::to_string(multiplier.size()) + " multipliers and " +
                                std::to_string(target.size()) + " targets");
  }
  for (Eigen::Index k = 0; k < K; ++k) {
    if (!std::isfinite(target(k)) || !std::isfinite(multiplier(k))) {
      throw NumericalError(what + ": learning target not finite at sample " + std::to_string(k + 1));
    }
  }
  Eigen::VectorXd w(N);
  if (options.method == RegressionMethod::kLwr) {
    // w_i = sum_k m_k psi_ik f_k / sum_k m_k^2 psi_ik: each kernel fits the
    // target locally, weighted by its own activation.
    const Eigen::VectorXd mf = multiplier.cwiseProduct(target);
    const Eigen::VectorXd m2 = multiplier.cwiseAbs2();
    const Eigen::VectorXd num = phi.transpose() * mf;
    const Eigen::VectorXd den = phi.transpose() * m2;
    for (Eigen::Index i = 0; i < N; ++i) {
      w(i) = den(i) > 1e-300 ? num(i) / den(i) : 0.0;
    }
  } else {
    // A = diag(m) Phi; (A'A + rho I) w = A'f.
    const Eigen::MatrixXd A = multiplier.asDiagonal() * phi;
    Eigen::MatrixXd AtA = A.transpose() * A;
    const double mean_diag = AtA.trace() / static_cast<double>(N);
    if (!(mean_diag > 0.0)) {
      // No sample excites the forcing term: the target must be explained by
      // zero weights (e.g. a constant DOF).
      w.setZero();
      return w;
    }
    AtA.diagonal().array() += std::max(options.ridge, 0.0) * mean_diag + 1e-300;
    Eigen::LLT<Eigen::MatrixXd> llt(AtA);
    if (llt.info() != Eigen::Success) {
      throw NumericalError(what + ": least-squares normal matrix is singular; increase the "
                                  "regularisation (ridge) or reduce the basis count");
    }
    w = llt.solve(A.transpose() * target);
  }
  if (!w.allFinite()) {
    throw NumericalError(what + ": fitted weights are not finite");
  }
  return w;
}

std::string ToString(VelocitySource v) {
  switch (v) {
    case VelocitySource::kAuto: return "auto";
    case VelocitySource::kSupplied: return "supplied";
    case VelocitySource::kFiniteDifference: return "fd";
  }
  return "unknown";
}

bool FromString(const std::string& s, VelocitySource* v) {
  for (VelocitySource x : {VelocitySource::kAuto, VelocitySource::kSupplied, VelocitySource::kFiniteDifference}) {
    if (s == ToString(x)) {
      *v = x;
      return true;
    }
  }
  return false;
}

Eigen::MatrixXd SmoothedDerivative(const Eigen::VectorXd& t, const Eigen::MatrixXd& y, int h) {
  if (h <= 0) return FiniteDifferenceVelocities(t, y);
  const Eigen::Index K = t.size(), D = y.cols();
  Eigen::MatrixXd d(K, D);
  for (Eigen::Index k = 0; k < K; ++k) {
    const Eigen::Index a = std::max<Eigen::Index>(0, k - h), b = std::min<Eigen::Index>(K - 1, k + h);
    // Least squares y ~ c0 + c1 (t - t_k) + c2 (t - t_k)^2 on [a, b], scaled
    // by the window's half-width for conditioning.
    const double scale = std::max(t(b) - t(k), t(k) - t(a));
    Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
    Eigen::MatrixXd r = Eigen::MatrixXd::Zero(3, D);
    for (Eigen::Index i = a; i <= b; ++i) {
      const double u = (t(i) - t(k)) / scale;
      const Eigen::Vector3d phi(1.0, u, u * u);
      M += phi * phi.transpose();
      r += phi * y.row(i);
    }
    const Eigen::MatrixXd c = M.ldlt().solve(r);
    d.row(k) = c.row(1) / scale;
  }
  return d;
}

Eigen::MatrixXd LearningVelocities(const Demonstration& demo, VelocitySource source, std::vector<std::string>* notes,
                                   int smoothing) {
  const bool supplied = demo.yd.size() > 0;
  if (source == VelocitySource::kSupplied) {
    if (!supplied) throw InputError(demo.source + ": no velocities supplied (use velocity source 'fd' or 'auto')");
    return demo.yd;
  }
  Eigen::MatrixXd fd = SmoothedDerivative(demo.t, demo.y, smoothing);
  if (source == VelocitySource::kFiniteDifference || !supplied) return fd;
  // Largest drift of the integrated supplied velocities from the positions.
  double drift = 0.0;
  std::string worst;
  for (int j = 0; j < demo.dofs(); ++j) {
    const double range = demo.y.col(j).maxCoeff() - demo.y.col(j).minCoeff();
    if (!(range > 0.0)) continue;
    double acc = demo.y(0, j);
    for (int k = 1; k < demo.samples(); ++k) {
      acc += 0.5 * (demo.t(k) - demo.t(k - 1)) * (demo.yd(k, j) + demo.yd(k - 1, j));
      const double d = std::abs(acc - demo.y(k, j)) / range;
      if (d > drift) {
        drift = d;
        worst = demo.dof_names[static_cast<size_t>(j)];
      }
    }
  }
  if (drift > kVelocityConsistency) {
    if (notes) {
      char buf[256];
      std::snprintf(buf, sizeof buf,
                    "supplied velocities are inconsistent with the positions (their integral drifts by "
                    "%.3g%% of the range in DOF '%s'); learning from finite differences",
                    100.0 * drift, worst.c_str());
      notes->push_back(buf);
    }
    return fd;
  }
  return demo.yd;
}

int DefaultBasisCount(double duration, int samples) {
  int n = static_cast<int>(std::ceil(15.0 * duration));
  n = std::max(10, std::min(100, n));
  n = std::min(n, std::max(2, samples / 4));
  return n;
}

}  // namespace revdmp
