// Regression of forcing-term weights. See learning.hpp.
#include "revdmp/learning.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "revdmp/error.hpp"
#include "revdmp/simd.hpp"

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

void BandedRows::AppendBasis(const GaussianBasis& basis, const double* q, int n, const unsigned char* skip,
                             const std::string& what) {
  const int bad = basis.NormalisedWindows(q, n, skip, &values, &lo, &offset);
  if (bad >= 0) throw NumericalError(what + ": phase not finite at sample " + std::to_string(bad + 1));
}

void BandedRows::Append(int first, int n, const double* v, double scale) {
  lo.push_back(n > 0 ? first : 0);
  const size_t at = values.size();
  values.resize(at + static_cast<size_t>(n));  // not zero-filled (DefaultInitAllocator)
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

namespace {

// The least-squares normal matrix from banded rows in blocks of up to
// simd::kGramRows consecutive rows whose windows' union is at most
// kBlockSlack columns wider than their widest window: each block is copied,
// scaled by its phase factors, into a zero-padded row-major buffer X and
// G += X' X is added on the union window (simd::AddGramBlock: every entry
// the block's sum in row order, then added to G; one read-modify-write of G
// per block and entry instead of one per row, and vectorised along G's
// column). The sum over a block and then over blocks is another order of the
// same K products per entry; its error bound is that of the plain sum
// (gamma_K times the sum of |products|, tested against a long-double
// reference).
constexpr int kBlockRows = simd::kGramRows;
constexpr int kBlockSlack = 4;

/// Lower triangle of Phi' diag(factor^2) Phi from the banded rows.
void BandedNormalMatrix(const BandedRows& phi, const Eigen::VectorXd& factor, Eigen::MatrixXd* G) {
  const int K = phi.rows(), N = phi.cols;
  const int stride = (N + 3) & ~3;
  std::vector<double> X(static_cast<size_t>(stride) * kBlockRows), scratch(static_cast<size_t>(stride) * N);
  int rows[kBlockRows];
  // Rows that contribute nothing (no window, or a zero phase factor, e.g.
  // where the gating is 0) are skipped, so the blocks, and with them the
  // bits of G, do not depend on how such rows are stored.
  const auto empty = [&](int r) { return phi.width(r) == 0 || factor(r) == 0.0; };
  int k = 0;
  while (k < K) {
    if (empty(k)) {
      ++k;
      continue;
    }
    int a = phi.lo[static_cast<size_t>(k)], b = a + phi.width(k) - 1, widest = phi.width(k);
    int n = 0;
    rows[n++] = k;
    int next = k + 1;
    for (; n < kBlockRows && next < K; ++next) {
      if (empty(next)) continue;
      const int w = phi.width(next);
      const int lo = phi.lo[static_cast<size_t>(next)];
      const int na = std::min(a, lo), nb = std::max(b, lo + w - 1), nw = std::max(widest, w);
      if (nb - na + 1 > nw + kBlockSlack) break;
      a = na;
      b = nb;
      widest = nw;
      rows[n++] = next;
    }
    // X (kBlockRows x W4, row stride W4): zero, then each row's window
    // scaled by its phase factor.
    const int W = b - a + 1, W4 = (W + 3) & ~3;
    std::fill_n(X.data(), static_cast<size_t>(W4) * kBlockRows, 0.0);
    for (int r = 0; r < n; ++r) {
      const int kk = rows[r];
      const double f = factor(kk);
      const double* v = phi.row(kk);
      double* x = X.data() + static_cast<size_t>(r) * W4 + (phi.lo[static_cast<size_t>(kk)] - a);
      for (int i = 0; i < phi.width(kk); ++i) x[i] = f * v[i];
    }
    simd::AddGramBlock(X.data(), W4, W, a, G->data(), N, scratch.data());
    k = next;
  }
}

/// The lower triangle of G = Phi' diag(factor^2) Phi (the upper one is
/// zero); *bandwidth receives the largest row width - 1 (G vanishes farther
/// off the diagonal: no row covers two columns farther apart).
Eigen::MatrixXd LowerNormalMatrix(const BandedRows& phi, const Eigen::VectorXd& factor, int* bandwidth) {
  const int K = phi.rows(), N = phi.cols;
  // Banded (blocked) unless the windows are so wide that the dense rank
  // update (blocked, several times faster per product) wins: banded while its
  // products are at most a quarter of the dense ones.
  double banded_work = 0.0;
  int widest = 1;
  for (int k = 0; k < K; ++k) {
    banded_work += 0.5 * phi.width(k) * (phi.width(k) + 1.0);
    widest = std::max(widest, phi.width(k));
  }
  *bandwidth = std::min(widest, std::max(N, 1)) - 1;
  Eigen::MatrixXd G = Eigen::MatrixXd::Zero(N, N);
  if (banded_work <= 0.25 * 0.5 * K * N * (N + 1.0)) {
    BandedNormalMatrix(phi, factor, &G);
  } else {
    Eigen::MatrixXd Bt = Eigen::MatrixXd::Zero(N, K);  // (diag(factor) Phi)'
    for (int k = 0; k < K; ++k)
      for (int i = 0; i < phi.width(k); ++i) Bt(phi.lo[static_cast<size_t>(k)] + i, k) = factor(k) * phi.row(k)[i];
    G.selfadjointView<Eigen::Lower>().rankUpdate(Bt);
    G.triangularView<Eigen::StrictlyUpper>().setZero();
  }
  return G;
}

using RowMajorMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

}  // namespace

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
  int bandwidth = 0;
  Eigen::MatrixXd G = LowerNormalMatrix(phi_, factor_, &bandwidth);
  const double mean_diag = G.trace() / static_cast<double>(N);
  if (!(mean_diag > 0.0)) {
    zero_ = true;  // no sample excites the forcing term (e.g. a constant DOF)
    return;
  }
  G.diagonal().array() += std::max(options.ridge, 0.0) * mean_diag + 1e-300;
  if (!chol_.Factorize(G, bandwidth)) {
    throw NumericalError(what + ": least-squares normal matrix is singular; increase the "
                                "regularisation (ridge) or reduce the basis count");
  }
}

Eigen::MatrixXd SharedPhaseRegression::NormalMatrix() const {
  int bandwidth = 0;
  Eigen::MatrixXd G = LowerNormalMatrix(phi_, factor_, &bandwidth);
  G = G.selfadjointView<Eigen::Lower>();
  return G;
}

double BandedCholesky::PivotTolerance(int bandwidth) {
  const double n = bandwidth + 1.0, u = std::ldexp(1.0, -53);
  return n * u / (1.0 - n * u);
}

bool BandedCholesky::Factorize(const Eigen::MatrixXd& g, int bandwidth) {
  const int N = static_cast<int>(g.rows());
  if (g.cols() != N) throw std::invalid_argument("BandedCholesky: the matrix is not square");
  p_ = std::max(0, std::min(bandwidth, N - 1));
  u_.setZero(N, N);
  const double tolerance = PivotTolerance(p_);
  // Row j of L (column j of U) from left to right: L_jk = (g_jk - sum_{i<k}
  // L_ji L_ki) / L_kk, then L_jj = sqrt(g_jj - sum_{i<j} L_ji^2); every sum
  // over the band only, i ascending.
  for (int j = 0; j < N; ++j) {
    const int k0 = std::max(0, j - p_);
    double* lj = u_.data() + static_cast<size_t>(j) * N;  // lj[i] = L_ji
    for (int k = k0; k < j; ++k) {
      const double* lk = u_.data() + static_cast<size_t>(k) * N;
      double s = g(j, k);
      for (int i = std::max(k0, k - p_); i < k; ++i) s -= lj[i] * lk[i];
      lj[k] = s / lk[k];
    }
    double d = g(j, j);
    for (int i = k0; i < j; ++i) d -= lj[i] * lj[i];
    if (!(d > tolerance * g(j, j))) return false;
    lj[j] = std::sqrt(d);
  }
  return true;
}

void BandedCholesky::Solve(double* b, int ldb, int m) const {
  const int N = size();
  const double* u = u_.data();
  const auto L = [&](int row, int col) { return u[static_cast<size_t>(row) * N + col]; };  // L_(row, col), col <= row
  for (int i = 0; i < N; ++i) {  // L y = b
    double* bi = b + static_cast<size_t>(i) * ldb;
    for (int c = 0; c < m; ++c) {
      double s = bi[c];
      for (int k = std::max(0, i - p_); k < i; ++k) s -= L(i, k) * b[static_cast<size_t>(k) * ldb + c];
      bi[c] = s / L(i, i);
    }
  }
  for (int i = N - 1; i >= 0; --i) {  // L' x = y
    double* bi = b + static_cast<size_t>(i) * ldb;
    for (int c = 0; c < m; ++c) {
      double s = bi[c];
      for (int k = i + 1; k <= std::min(N - 1, i + p_); ++k) s -= L(k, i) * b[static_cast<size_t>(k) * ldb + c];
      bi[c] = s / L(i, i);
    }
  }
}

Eigen::MatrixXd BandedCholesky::L() const { return u_.transpose().triangularView<Eigen::Lower>(); }

Eigen::VectorXd SharedPhaseRegression::Fit(double amplitude, const Eigen::VectorXd& target, const std::string& what) const {
  return FitMany(Eigen::VectorXd::Constant(1, amplitude), target, {what}).col(0);
}

Eigen::MatrixXd SharedPhaseRegression::FitMany(const Eigen::VectorXd& amplitudes, const Eigen::MatrixXd& targets,
                                               const std::vector<std::string>& what) const {
  const int K = phi_.rows(), N = phi_.cols;
  const int M = static_cast<int>(targets.cols());
  if (targets.rows() != K)
    throw std::invalid_argument("SharedPhaseRegression::Fit: expected " + std::to_string(K) + " targets, got " +
                                std::to_string(targets.rows()));
  if (amplitudes.size() != M || static_cast<int>(what.size()) != M)
    throw std::invalid_argument("SharedPhaseRegression::FitMany: " + std::to_string(M) + " targets but " +
                                std::to_string(amplitudes.size()) + " amplitudes and " + std::to_string(what.size()) +
                                " names");
  for (int m = 0; m < M; ++m) {
    for (Eigen::Index k = 0; k < K; ++k)
      if (!std::isfinite(targets(k, m)))
        throw NumericalError(what[static_cast<size_t>(m)] + ": learning target not finite at sample " + std::to_string(k + 1));
    if (!(amplitudes(m) != 0.0) || !std::isfinite(amplitudes(m)))
      throw NumericalError(what[static_cast<size_t>(m)] + ": amplitude must be finite and non-zero");
  }
  const bool lwr = options_.method == RegressionMethod::kLwr;
  Eigen::MatrixXd w(N, M);
  if (!lwr && zero_) {
    w.setZero();
    return w;
  }
  // Right-hand sides four columns at a time (simd::BandedRhs4; columns
  // padded to a multiple of 4 with zero targets).
  const int M4 = (M + 3) & ~3;
  RowMajorMatrix T = RowMajorMatrix::Zero(K, M4);
  T.leftCols(M) = targets;
  RowMajorMatrix H = RowMajorMatrix::Zero(N, M4);
  for (int m0 = 0; m0 < M; m0 += 4)
    simd::BandedRhs4(K, phi_.lo.data(), phi_.offset.data(), phi_.values.data(), factor_.data(), T.data() + m0, M4, lwr,
                     H.data() + m0, M4);
  if (!lwr) chol_.Solve(H.data(), M4, M);
  for (int m = 0; m < M; ++m) {
    const double amplitude = amplitudes(m);
    if (lwr) {
      // w_i = sum_k m_k psi_ik f_k / sum_k m_k^2 psi_ik with m = factor * amplitude.
      for (int i = 0; i < N; ++i) w(i, m) = lwr_den_(i) > 1e-300 ? H(i, m) / (amplitude * lwr_den_(i)) : 0.0;
    } else {
      w.col(m) = H.col(m) / amplitude;
    }
    if (!w.col(m).allFinite()) throw NumericalError(what[static_cast<size_t>(m)] + ": fitted weights are not finite");
  }
  return w;
}

Eigen::VectorXd SharedPhaseRegression::Predict(double amplitude, const Eigen::VectorXd& w) const {
  return PredictMany(Eigen::VectorXd::Constant(1, amplitude), w).col(0);
}

Eigen::MatrixXd SharedPhaseRegression::PredictMany(const Eigen::VectorXd& amplitudes, const Eigen::MatrixXd& weights) const {
  const int K = phi_.rows(), N = phi_.cols;
  const int M = static_cast<int>(weights.cols());
  if (weights.rows() != N || amplitudes.size() != M)
    throw std::invalid_argument("SharedPhaseRegression::Predict: expected " + std::to_string(N) + " x " +
                                std::to_string(amplitudes.size()) + " weights, got " + std::to_string(weights.rows()) +
                                " x " + std::to_string(M));
  const int M4 = (M + 3) & ~3;
  RowMajorMatrix W = RowMajorMatrix::Zero(N, M4);
  W.leftCols(M) = weights;
  Eigen::VectorXd amplitude4 = Eigen::VectorXd::Ones(M4);
  amplitude4.head(M) = amplitudes;
  RowMajorMatrix full(K, M4);
  for (int m0 = 0; m0 < M; m0 += 4)
    simd::BandedPredict4(K, phi_.lo.data(), phi_.offset.data(), phi_.values.data(), factor_.data(),
                         amplitude4.data() + m0, W.data() + m0, M4, full.data() + m0, M4);
  Eigen::MatrixXd out = full.leftCols(M);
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
  // Largest drift of the integrated supplied velocities from the positions,
  // relative to each DOF's range (the largest absolute deviation of a DOF,
  // divided once by its range).
  double drift = 0.0;
  std::string worst;
  const double* t = demo.t.data();
  for (int j = 0; j < demo.dofs(); ++j) {
    const double range = demo.y.col(j).maxCoeff() - demo.y.col(j).minCoeff();
    if (!(range > 0.0)) continue;
    const double* y = demo.y.col(j).data();
    const double* v = demo.yd.col(j).data();
    double acc = y[0], deviation = 0.0;
    for (int k = 1; k < demo.samples(); ++k) {
      acc += 0.5 * (t[k] - t[k - 1]) * (v[k] + v[k - 1]);
      deviation = std::max(deviation, std::abs(acc - y[k]));
    }
    const double d = deviation / range;
    if (d > drift) {
      drift = d;
      worst = demo.dof_names[static_cast<size_t>(j)];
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
