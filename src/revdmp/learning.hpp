// Linear regression of forcing-term weights (learning targets (5) and (22);
// docs/formulation.md §7.2, options §6.9-6.10).
//
// Both models' forcing terms have the form  f(q_k) = Phi(q_k)·w · m_k  with
// normalised basis weights Phi (K x N), a known per-sample multiplier m_k
// (gating times amplitude, or x times amplitude) and a target f_k.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "revdmp/basis.hpp"
#include "revdmp/demonstration.hpp"

namespace revdmp {

enum class RegressionMethod {
  kLwr,           // locally weighted regression (Ijspeert et al. 2013, eq. 2.14)
  kLeastSquares,  // regularised batch least squares on the normalised basis
};
std::string ToString(RegressionMethod m);
bool FromString(const std::string& s, RegressionMethod* m);

struct RegressionOptions {
  RegressionMethod method = RegressionMethod::kLeastSquares;
  /// Tikhonov regularisation for least squares, relative to the mean
  /// diagonal of the normal matrix: (A'A + ridge * tr(A'A)/N I) w = A'f.
  /// The default removes the null space of basis functions that no sample
  /// excites without measurably biasing the fit.
  double ridge = 1e-9;
};

/// Fits w (size N). `phi`: K x N normalised basis values, `multiplier` and
/// `target`: size K. Throws NumericalError if the system is singular or the
/// solution is not finite, naming `what`.
Eigen::VectorXd FitWeights(const Eigen::MatrixXd& phi, const Eigen::VectorXd& multiplier,
                           const Eigen::VectorXd& target, const RegressionOptions& options,
                           const std::string& what);

/// Where learning takes the demonstration's velocities from.
enum class VelocitySource {
  kAuto,              // supplied ones if consistent with the positions, else finite differences
  kSupplied,          // the supplied ones (an error if none)
  kFiniteDifference,  // finite differences of the positions
};
std::string ToString(VelocitySource v);
bool FromString(const std::string& s, VelocitySource* v);

/// Supplied velocities count as consistent with the positions if their
/// trapezoidal integral stays within this fraction of each DOF's range of the
/// positions over the whole demonstration. The models are judged on
/// positions, and reproduce them to ~0.02 % of the range from consistent
/// velocities: a drift above 0.05 % would dominate the error
/// (docs/formulation.md §6.10).
constexpr double kVelocityConsistency = 5e-4;

/// Velocities for learning (K x D). `notes` receives a line explaining a
/// fallback to finite differences. With `smoothing` > 0 the differentiated
/// velocities come from local quadratic least-squares fits over 2*smoothing+1
/// samples (a Savitzky-Golay filter for non-uniform time stamps) instead of
/// three-point differences: for noisy recordings, whose finite differences
/// amplify the noise by 1/dt (and accelerations by 1/dt^2).
Eigen::MatrixXd LearningVelocities(const Demonstration& demo, VelocitySource source,
                                   std::vector<std::string>* notes, int smoothing = 0);

/// First derivative of y (K x D) with respect to t by local quadratic fits
/// over the samples k-h..k+h (clipped at the ends). h = 0: three-point finite
/// differences. Exact for quadratics.
Eigen::MatrixXd SmoothedDerivative(const Eigen::VectorXd& t, const Eigen::MatrixXd& y, int h);

/// Largest design matrix (samples x basis functions) a regression may have:
/// 2.5e7 entries, 200 MB of doubles. Learning stores only each row's window
/// (BandedRows), and the dense matrix only when the windows are wide.
constexpr long long kMaxDesignEntries = 25'000'000;

/// Throws InputError (naming `what`, the sizes and the ways out) if a
/// regression of `samples` x `basis` would exceed kMaxDesignEntries, before
/// anything of that size is allocated.
void CheckDesignSize(long long samples, long long basis, const std::string& what);

/// A design matrix (samples x basis functions) stored by rows, each row
/// non-zero only on a window of consecutive columns (a Gaussian basis'
/// kernel window: about 8-20 of N columns). Row k holds values[offset[k] ..
/// offset[k+1]) for columns lo[k], lo[k] + 1, ...; an empty row is all zero.
struct BandedRows {
  int cols = 0;
  std::vector<int> lo;
  std::vector<size_t> offset{0};
  DoubleBuffer values;

  explicit BandedRows(int columns = 0) : cols(columns) {}
  int rows() const { return static_cast<int>(lo.size()); }
  int width(int k) const { return static_cast<int>(offset[static_cast<size_t>(k) + 1] - offset[static_cast<size_t>(k)]); }
  const double* row(int k) const { return values.data() + offset[static_cast<size_t>(k)]; }
  /// Values per row to reserve for a Gaussian basis window: kernels that
  /// cross at 1/2 have exponents 4 ln2 d^2 at d spacings, under the cut-off
  /// kNegligibleExponent = 40 for |d| < 3.8: 8 or 9 kernels, a few more
  /// where the spacing in the phase varies. Reserving for that, not for the
  /// widest case, keeps the buffer small (a row beyond it only makes the
  /// vector grow).
  static constexpr int kTypicalWindow = 12;
  /// Room for `rows` rows of about `width` values.
  void Reserve(int rows, int width);
  /// Appends v[0..n) * scale at columns first..first+n-1 (n = 0: an empty row).
  void Append(int first, int n, const double* v, double scale);
  /// Appends the normalised basis at the n phases q, each row its window
  /// only (GaussianBasis::NormalisedWindows: Window() at each phase, the
  /// kernels times 1 / sum); a phase with skip[k] set (skip may be null)
  /// gets an empty row. Throws NumericalError naming `what` and the sample
  /// (1-based) if a phase is not finite.
  void AppendBasis(const GaussianBasis& basis, const double* q, int n, const unsigned char* skip,
                   const std::string& what);
  /// The rows of a dense matrix, each from its first to its last non-zero.
  static BandedRows FromDense(const Eigen::MatrixXd& m);
  Eigen::MatrixXd Dense() const;
};

/// Cholesky factorisation G = L L' of a symmetric positive definite matrix
/// whose entries vanish more than `bandwidth` places off the diagonal (the
/// normal matrix of rows with windows of at most bandwidth + 1 columns):
/// O(N p^2) work for bandwidth p instead of O(N^3). Unblocked, in the order
/// of the textbook algorithm (each entry's inner product over k ascending),
/// so that its backward error is Cholesky's with the inner-product length p +
/// 1 in place of N (Higham, Accuracy and Stability, Thm 10.3/10.4).
class BandedCholesky {
 public:
  /// Factorises the lower triangle of `g` (N x N; the upper triangle is not
  /// read). Returns false if a pivot is not positive beyond its rounding
  /// error: the computed pivot g_jj - sum_k L_jk^2 carries an error up to
  /// gamma_(p+1) g_jj (the subtracted sum is at most g_jj for a positive
  /// definite matrix), so a pivot at or below PivotTolerance(p) g_jj is
  /// indistinguishable from zero (numerically singular). NaN is refused.
  bool Factorize(const Eigen::MatrixXd& g, int bandwidth);
  /// Solves G X = B in place for M right-hand sides: B is N x M, row-major
  /// with row stride ldb (forward substitution with L, then backward with
  /// L'). Each column's result is that of solving it alone.
  void Solve(double* b, int ldb, int m) const;
  int size() const { return static_cast<int>(u_.cols()); }
  int bandwidth() const { return p_; }
  /// The factor L (N x N, lower triangular).
  Eigen::MatrixXd L() const;
  /// gamma_(p+1) = (p+1) u / (1 - (p+1) u), u = 2^-53: the relative rounding
  /// bound of an inner product of p + 1 terms.
  static double PivotTolerance(int bandwidth);

 private:
  Eigen::MatrixXd u_;  // U = L' in the upper triangle (column j holds row j of L: contiguous inner products)
  int p_ = 0;
};

/// Regression of the forcing weights of several DOFs that share one phase.
/// DOF j's multiplier is phase_factor_k * amplitude_j, so its normal matrix
/// Phi' diag(m^2) Phi is the same for every DOF up to amplitude_j^2: it is
/// formed and factorised once, and each DOF costs one solve. Results equal
/// FitWeights(phi, phase_factor * amplitude_j, target_j, options) exactly in
/// exact arithmetic (the relative ridge is invariant to the amplitude).
class SharedPhaseRegression {
 public:
  /// Throws NumericalError naming `what` if the normal matrix is singular or
  /// a phase factor is not finite.
  SharedPhaseRegression(const Eigen::MatrixXd& phi, const Eigen::VectorXd& phase_factor,
                        const RegressionOptions& options, const std::string& what);
  /// The same from banded rows (no dense K x N matrix: O(K w^2) work and
  /// O(K w) memory for windows of w columns). Equal results (the dense
  /// constructor goes through this one).
  SharedPhaseRegression(BandedRows phi, const Eigen::VectorXd& phase_factor, const RegressionOptions& options,
                        const std::string& what);
  /// Weights (size N) for one DOF. Throws NumericalError naming `what` and
  /// the sample if the target is not finite.
  Eigen::VectorXd Fit(double amplitude, const Eigen::VectorXd& target, const std::string& what) const;
  /// Weights (N x M) for M targets (K x M) at once, column m with
  /// amplitudes(m): one pass over the rows for all right-hand sides. Column
  /// m equals Fit(amplitudes(m), targets.col(m), what[m]) bit for bit (each
  /// right-hand side is summed in the same order).
  Eigen::MatrixXd FitMany(const Eigen::VectorXd& amplitudes, const Eigen::MatrixXd& targets,
                          const std::vector<std::string>& what) const;
  /// The fitted forcing at every sample: phase_factor_k * amplitude * Phi_k w.
  Eigen::VectorXd Predict(double amplitude, const Eigen::VectorXd& w) const;
  /// The same for M weight vectors (N x M) at once (K x M); column m equals
  /// Predict(amplitudes(m), weights.col(m)) bit for bit.
  Eigen::MatrixXd PredictMany(const Eigen::VectorXd& amplitudes, const Eigen::MatrixXd& weights) const;
  /// The least-squares normal matrix Phi' diag(phase_factor^2) Phi (N x N,
  /// before the ridge); for LWR the same, formed on request (tests).
  Eigen::MatrixXd NormalMatrix() const;

 private:
  RegressionOptions options_;
  BandedRows phi_;             // Phi (K x N, banded)
  Eigen::VectorXd factor_;     // phase factors
  Eigen::VectorXd lwr_den_;    // LWR: Phi' factor^2
  BandedCholesky chol_;        // least squares: the regularised normal matrix' factor
  bool zero_ = false;          // nothing excites the forcing term
};

/// Default number of basis functions for a demonstration of `duration`
/// seconds with `samples` samples: 15 per second, at least 10, at most 100,
/// and at most one per 4 samples.
int DefaultBasisCount(double duration, int samples);

}  // namespace revdmp
