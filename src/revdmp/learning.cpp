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

void BandedRows::Reserve(int rows, int width) {
  lo.reserve(static_cast<size_t>(rows));
  offset.reserve(static_cast<size_t>(rows) + 1);
  values.reserve(static_cast<size_t>(rows) * static_cast<size_t>(width));
}

void BandedRows::AppendBasis(const GaussianBasis& basis, double q, double* scratch, GaussianBasis::WindowHint* hint,
                             const std::string& what, int sample) {
  int first, last;
  const double sum = basis.Window(q, scratch, &first, &last, hint);
  if (!(last >= first) || !std::isfinite(sum))
    throw NumericalError(what + ": phase not finite at sample " + std::to_string(sample + 1));
  Append(first, last - first + 1, scratch + first, 1.0 / sum);
}

void BandedRows::Append(int first, int n, const double* v, double scale) {
  lo.push_back(n > 0 ? first : 0);
  const size_t at = values.size();
  values.resize(at + static_cast<size_t>(n));
  double* out = values.data() + at;
  for (int i = 0; i < n; ++i) out[i] = v[i] * scale;
  offset.push_back(values.size());
}

BandedRows BandedRows::FromDense(const Eigen::MatrixXd& m) {
  BandedRows r(static_cast<int>(m.cols()));
  const Eigen::Index N = m.cols();
  std::vector<double> row(static_cast<size_t>(N));
  for (Eigen::Index k = 0; k < m.rows(); ++k) {
    Eigen::Index a = 0, b = N - 1;
    while (a < N && m(k, a) == 0.0) ++a;
    while (b > a && m(k, b) == 0.0) --b;
    for (Eigen::Index i = a; i <= b && a < N; ++i) row[static_cast<size_t>(i - a)] = m(k, i);
    r.Append(static_cast<int>(a), a < N ? static_cast<int>(b - a + 1) : 0, row.data(), 1.0);
  }
  return r;
}

Eigen::MatrixXd BandedRows::Dense() const {
  Eigen::MatrixXd m = Eigen::MatrixXd::Zero(rows(), cols);
  for (int k = 0; k < rows(); ++k)
    for (int i = 0; i < width(k); ++i) m(k, lo[static_cast<size_t>(k)] + i) = row(k)[i];
  return m;
}

SharedPhaseRegression::SharedPhaseRegression(const Eigen::MatrixXd& phi, const Eigen::VectorXd& phase_factor,
                                             const RegressionOptions& options, const std::string& what)
    : SharedPhaseRegression(BandedRows::FromDense(phi), phase_factor, options, what) {}

SharedPhaseRegression::SharedPhaseRegression(BandedRows phi, const Eigen::VectorXd& phase_factor,
                                             const RegressionOptions& options, const std::string& what)
    : options_(options), phi_(std::move(phi)), factor_(phase_factor) {
  const int K = phi_.rows(), N = phi_.cols;
  if (phase_factor.size() != K)
    throw std::invalid_argument("SharedPhaseRegression: expected " + std::to_string(K) + " phase factors, got " +
                                std::to_string(phase_factor.size()));
  if (!phase_factor.allFinite()) throw NumericalError(what + ": phase factor not finite");
  if (options.method == RegressionMethod::kLwr) {
    lwr_den_ = Eigen::VectorXd::Zero(N);
    for (int k = 0; k < K; ++k) {
      const double f2 = factor_(k) * factor_(k);
      const double* r = phi_.row(k);
      double* d = lwr_den_.data() + phi_.lo[static_cast<size_t>(k)];
      for (int i = 0; i < phi_.width(k); ++i) d[i] += r[i] * f2;
    }
    return;
  }
  // Least squares: G = B' B with B = diag(phase_factor) Phi, from each row's
  // window (sum_k w_k^2 / 2 products instead of K N^2 / 2), unless the
  // windows are so wide that the dense rank update (blocked, several times
  // faster per product) wins: banded while its products are at most a
  // quarter of the dense ones.
  int widest = 0;
  double banded_work = 0.0;
  for (int k = 0; k < K; ++k) {
    const int w = phi_.width(k);
    widest = std::max(widest, w);
    banded_work += 0.5 * w * (w + 1.0);
  }
  Eigen::MatrixXd G = Eigen::MatrixXd::Zero(N, N);
  if (banded_work <= 0.25 * 0.5 * K * N * (N + 1.0)) {
    std::vector<double> b(static_cast<size_t>(widest));
    double* bb = b.data();
    for (int k = 0; k < K; ++k) {
      const int a = phi_.lo[static_cast<size_t>(k)], w = phi_.width(k);
      const double* r = phi_.row(k);
      const double fk = factor_(k);
      for (int i = 0; i < w; ++i) bb[i] = fk * r[i];
      for (int c = 0; c < w; ++c) {
        const double bc = bb[c];
        double* Gc = G.col(a + c).data() + a;
        for (int i = c; i < w; ++i) Gc[i] += bb[i] * bc;  // lower triangle
      }
    }
  } else {
    Eigen::MatrixXd Bt = Eigen::MatrixXd::Zero(N, K);  // (diag(factor) Phi)'
    for (int k = 0; k < K; ++k)
      for (int i = 0; i < phi_.width(k); ++i) Bt(phi_.lo[static_cast<size_t>(k)] + i, k) = factor_(k) * phi_.row(k)[i];
    G.selfadjointView<Eigen::Lower>().rankUpdate(Bt);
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
  const int K = phi_.rows(), N = phi_.cols;
  if (target.size() != K)
    throw std::invalid_argument("SharedPhaseRegression::Fit: expected " + std::to_string(K) + " targets, got " +
                                std::to_string(target.size()));
  for (Eigen::Index k = 0; k < K; ++k)
    if (!std::isfinite(target(k))) throw NumericalError(what + ": learning target not finite at sample " + std::to_string(k + 1));
  if (!(amplitude != 0.0) || !std::isfinite(amplitude)) throw NumericalError(what + ": amplitude must be finite and non-zero");
  Eigen::VectorXd w(N);
  if (options_.method == RegressionMethod::kLwr) {
    // w_i = sum_k m_k psi_ik f_k / sum_k m_k^2 psi_ik with m = factor * amplitude.
    Eigen::VectorXd num = Eigen::VectorXd::Zero(N);
    for (int k = 0; k < K; ++k) {
      const double ft = factor_(k) * target(k);
      const double* r = phi_.row(k);
      double* n = num.data() + phi_.lo[static_cast<size_t>(k)];
      for (int i = 0; i < phi_.width(k); ++i) n[i] += r[i] * ft;
    }
    for (int i = 0; i < N; ++i) w(i) = lwr_den_(i) > 1e-300 ? num(i) / (amplitude * lwr_den_(i)) : 0.0;
  } else if (zero_) {
    w.setZero();
  } else {
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(N);
    for (int k = 0; k < K; ++k) {
      const double fk = factor_(k), tk = target(k);
      const double* r = phi_.row(k);
      double* h = rhs.data() + phi_.lo[static_cast<size_t>(k)];
      const int w = phi_.width(k);
      for (int i = 0; i < w; ++i) h[i] += (fk * r[i]) * tk;
    }
    w = llt_.solve(rhs) / amplitude;
  }
  if (!w.allFinite()) throw NumericalError(what + ": fitted weights are not finite");
  return w;
}

Eigen::VectorXd SharedPhaseRegression::Predict(double amplitude, const Eigen::VectorXd& w) const {
  const int K = phi_.rows();
  Eigen::VectorXd out(K);
  for (int k = 0; k < K; ++k) {
    const double* r = phi_.row(k);
    const double* wk = w.data() + phi_.lo[static_cast<size_t>(k)];
    double acc = 0.0;
    const int width = phi_.width(k);
    for (int i = 0; i < width; ++i) acc += r[i] * wk[i];
    out(k) = acc * factor_(k) * amplitude;
  }
  return out;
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
