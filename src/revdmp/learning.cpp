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

void CheckDesignSize(long long samples, long long basis, const std::string& what) {
  if (samples > 0 && basis > 0 && samples > kMaxDesignEntries / basis) {
    throw InputError(what + ": " + std::to_string(samples) + " samples x " + std::to_string(basis) +
                     " basis functions is a design matrix of more than " + std::to_string(kMaxDesignEntries) +
                     " entries (200 MB), the limit that bounds learning's memory; use fewer basis functions (--basis " +
                     std::to_string(std::max<long long>(1, kMaxDesignEntries / samples)) +
                     " or less) or a downsampled demonstration");
  }
}

Eigen::VectorXd FitWeights(const Eigen::MatrixXd& phi, const Eigen::VectorXd& multiplier,
                           const Eigen::VectorXd& target, const RegressionOptions& options,
                           const std::string& what) {
  if (multiplier.size() != phi.rows() || target.size() != phi.rows()) {
    throw std::invalid_argument("FitWeights: expected " + std::to_string(phi.rows()) + " samples, got " +
                                std::to_string(multiplier.size()) + " multipliers and " +
                                std::to_string(target.size()) + " targets");
  }
  return SharedPhaseRegression(phi, multiplier, options, what).Fit(1.0, target, what);
}

SharedPhaseRegression::SharedPhaseRegression(const Eigen::MatrixXd& phi, const Eigen::VectorXd& phase_factor,
                                             const RegressionOptions& options, const std::string& what)
    : options_(options), factor_(phase_factor) {
  const Eigen::Index K = phi.rows(), N = phi.cols();
  if (phase_factor.size() != K)
    throw std::invalid_argument("SharedPhaseRegression: expected " + std::to_string(K) + " phase factors, got " +
                                std::to_string(phase_factor.size()));
  if (!phase_factor.allFinite()) throw NumericalError(what + ": phase factor not finite");
  if (options.method == RegressionMethod::kLwr) {
    B_ = phi;
    lwr_den_ = phi.transpose() * phase_factor.cwiseAbs2();
    return;
  }
  // Least squares works on Bt = (diag(phase_factor) Phi)' (N x K): one
  // sample's row is a contiguous column.
  B_ = (phase_factor.asDiagonal() * phi).transpose();
  // The rows' non-zero windows; banded when they are narrow.
  lo_.resize(static_cast<size_t>(K));
  hi_.resize(static_cast<size_t>(K));
  Eigen::Index widest = 0;
  for (Eigen::Index k = 0; k < K; ++k) {
    const double* row = B_.col(k).data();
    Eigen::Index a = 0, b = N - 1;
    while (a < N && row[a] == 0.0) ++a;
    while (b > a && row[b] == 0.0) --b;
    if (a == N) b = a - 1;  // an all-zero row
    lo_[static_cast<size_t>(k)] = static_cast<int>(a);
    hi_[static_cast<size_t>(k)] = static_cast<int>(b);
    widest = std::max(widest, b - a + 1);
  }
  Eigen::MatrixXd G = Eigen::MatrixXd::Zero(N, N);
  if (2 * widest <= N) {
    for (Eigen::Index k = 0; k < K; ++k) {
      const double* row = B_.col(k).data();
      const int a = lo_[static_cast<size_t>(k)], b = hi_[static_cast<size_t>(k)];
      for (int c = a; c <= b; ++c) {
        const double bc = row[c];
        double* Gc = G.col(c).data();
        for (int r = c; r <= b; ++r) Gc[r] += row[r] * bc;  // lower triangle
      }
    }
  } else {
    lo_.clear();
    hi_.clear();
    G.selfadjointView<Eigen::Lower>().rankUpdate(B_);
  }
  G = G.selfadjointView<Eigen::Lower>();
  const double mean_diag = G.trace() / static_cast<double>(N);
  if (!(mean_diag > 0.0)) {
    zero_ = true;  // no sample excites the forcing term (e.g. a constant DOF)
    return;
  }
  G.diagonal().array() += std::max(options.ridge, 0.0) * mean_diag + 1e-300;
  llt_.compute(G);
  if (llt_.info() != Eigen::Success) {
    throw NumericalError(what + ": least-squares normal matrix is singular; increase the "
                                "regularisation (ridge) or reduce the basis count");
  }
}

Eigen::VectorXd SharedPhaseRegression::Fit(double amplitude, const Eigen::VectorXd& target, const std::string& what) const {
  const bool lwr = options_.method == RegressionMethod::kLwr;
  const Eigen::Index K = lwr ? B_.rows() : B_.cols(), N = lwr ? B_.cols() : B_.rows();
  if (target.size() != K)
    throw std::invalid_argument("SharedPhaseRegression::Fit: expected " + std::to_string(K) + " targets, got " +
                                std::to_string(target.size()));
  for (Eigen::Index k = 0; k < K; ++k)
    if (!std::isfinite(target(k))) throw NumericalError(what + ": learning target not finite at sample " + std::to_string(k + 1));
  if (!(amplitude != 0.0) || !std::isfinite(amplitude)) throw NumericalError(what + ": amplitude must be finite and non-zero");
  Eigen::VectorXd w(N);
  if (options_.method == RegressionMethod::kLwr) {
    // w_i = sum_k m_k psi_ik f_k / sum_k m_k^2 psi_ik with m = factor * amplitude.
    const Eigen::VectorXd num = B_.transpose() * factor_.cwiseProduct(target);
    for (Eigen::Index i = 0; i < N; ++i) w(i) = lwr_den_(i) > 1e-300 ? num(i) / (amplitude * lwr_den_(i)) : 0.0;
  } else if (zero_) {
    w.setZero();
  } else {
    Eigen::VectorXd rhs;
    if (lo_.empty()) {
      rhs = B_ * target;
    } else {
      rhs = Eigen::VectorXd::Zero(N);
      for (Eigen::Index k = 0; k < K; ++k) {
        const double* row = B_.col(k).data();
        const double tk = target(k);
        for (int i = lo_[static_cast<size_t>(k)]; i <= hi_[static_cast<size_t>(k)]; ++i) rhs(i) += row[i] * tk;
      }
    }
    w = llt_.solve(rhs) / amplitude;
  }
  if (!w.allFinite()) throw NumericalError(what + ": fitted weights are not finite");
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
