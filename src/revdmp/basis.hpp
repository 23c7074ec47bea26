// Normalised Gaussian radial basis on a scalar phase variable
// (docs/formulation.md §7.1).
//
//   psi_i(q) = exp(-h_i (q - c_i)^2)                      (4)
//   Phi_i(q) = psi_i(q) / sum_k psi_k(q)                  (normalised weights)
//   Phi(q)·w = sum_i psi_i w_i / sum_i psi_i              (as in (3) and (19))
//
// The normalisation is invariant to a common factor, so Evaluate() subtracts
// the smallest exponent before exponentiating: the sum never underflows, even
// far outside the span of the centres.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <memory>
#include <type_traits>
#include <utility>
#include <vector>

namespace revdmp {

/// Normalised Gaussian weights phi (size N) at q for centres c and widths h,
/// shifted by the smallest exponent so the sum never underflows. A template
/// so that automatic differentiation (ceres::Jet) uses the same formula.
template <typename T>
void NormalisedGaussianWeights(const T* c, const T* h, int N, const T& q, T* phi) {
  using std::exp;
  T emin = h[0] * (q - c[0]) * (q - c[0]);
  for (int i = 0; i < N; ++i) {
    const T d = q - c[i];
    phi[i] = h[i] * d * d;
    if (phi[i] < emin) emin = phi[i];
  }
  T sum = T(0.0);
  for (int i = 0; i < N; ++i) {
    phi[i] = exp(emin - phi[i]);
    sum += phi[i];
  }
  for (int i = 0; i < N; ++i) phi[i] /= sum;
}

/// Double fast path (basis.cpp) for execution and learning. Writes the
/// unnormalised kernels psi_i = exp(e_min - e_i), e_i = h_i (q - c_i)^2, on the
/// window [*lo, *hi] of kernels whose exponent is within kNegligibleExponent
/// of the smallest (entries outside it are left untouched; they are < e^-40
/// of the largest and below the round-off of the sum >= 1), and returns their
/// sum: Phi_i = psi_i / sum. `scratch` (size n) receives the exponents (it
/// may be psi itself; entries outside the window then hold exponents). A
/// non-finite q returns NaN with an empty window (*lo > *hi).
double GaussianKernelWindow(const double* c, const double* h, int n, double q, double* psi, double* scratch, int* lo,
                            int* hi);

/// Kernels whose exponent exceeds the smallest by more than this are
/// negligible (basis.cpp): psi_i / max psi < e^-40 = 4.2e-18.
constexpr double kNegligibleExponent = 40.0;

/// The template above for T = double, through the fast path (the kernels
/// outside the window set to 0). Overload resolution picks it for double.
void NormalisedGaussianWeights(const double* c, const double* h, int N, const double& q, double* phi);

/// std::allocator whose value-initialisation is default-initialisation:
/// resize() leaves new doubles unwritten (for buffers written right after).
template <typename T>
struct DefaultInitAllocator : std::allocator<T> {
  template <typename U>
  struct rebind {
    using other = DefaultInitAllocator<U>;
  };
  using std::allocator<T>::allocator;
  template <typename U>
  void construct(U* p) noexcept(std::is_nothrow_default_constructible<U>::value) {
    ::new (static_cast<void*>(p)) U;
  }
  template <typename U, typename... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }
};
using DoubleBuffer = std::vector<double, DefaultInitAllocator<double>>;

class GaussianBasis {
 public:
  GaussianBasis() = default;
  GaussianBasis(Eigen::VectorXd centres, Eigen::VectorXd widths);

  /// Centres placed at the phase values `centres` (increasing or decreasing),
  /// widths h_i = 4 ln 2 / d_i^2 where d_i is the distance to the next centre
  /// (the previous one for the last): neighbouring kernels cross at 1/2.
  static GaussianBasis FromCentres(const Eigen::VectorXd& centres);

  int size() const { return static_cast<int>(centres_.size()); }
  const Eigen::VectorXd& centres() const { return centres_; }
  const Eigen::VectorXd& widths() const { return widths_; }

  /// phi = normalised weights at q (size N). Allocation-free.
  void Evaluate(double q, Eigen::Ref<Eigen::VectorXd> phi) const;
  /// phi and dphi/dq. Allocation-free.
  void EvaluateWithDerivative(double q, Eigen::Ref<Eigen::VectorXd> phi,
                              Eigen::Ref<Eigen::VectorXd> dphi) const;

  /// GaussianKernelWindow on this basis, with the same result (tested
  /// bit-for-bit), but exponents computed only on a candidate range found by
  /// bisection when the centres are monotone: psi (size N) receives the
  /// unnormalised kernels on [*lo, *hi] (entries outside are unspecified),
  /// the return value is their sum. Allocation-free.
  ///
  /// Candidate range: kernel i's exponent is below kReachExponent =
  /// kNegligibleExponent + kWindowMinCap only for |q - c_i| < r_i =
  /// sqrt(kReachExponent / h_i) (the reach). With prefix maxima of c_i + r_i
  /// and suffix minima of c_i - r_i (both monotone, so searchable by
  /// bisection) every kernel outside [a, b] has an exponent >= kReachExponent.
  /// If the smallest exponent on [a, b] is <= kWindowMinCap, every kernel
  /// outside exceeds it by > kNegligibleExponent: the window lies inside
  /// [a, b] and the minimum is the global one, so the result equals the full
  /// scan's. Otherwise (q far outside the centres, or a basis with gaps)
  /// the full scan runs. O(log N + window) instead of O(N).
  ///
  /// `hint` (optional, the caller's; the basis stays immutable and shareable
  /// between threads) remembers the last candidate range: for a phase that
  /// moved little since the last call (consecutive samples, integrator
  /// stages) the bisection is replaced by one or two comparisons. The result
  /// does not depend on the hint.
  struct WindowHint {
    int a = -1, b = -1;  // first index of the range, one past its end
  };
  double Window(double q, double* psi, int* lo, int* hi, WindowHint* hint = nullptr) const;

  /// The normalised basis at n phases q[0..n) as banded rows: for each
  /// phase, the kernels of Window()'s window [lo, hi], each times 1 / sum,
  /// are appended to `values`, lo to `first` and values' new size to `end`.
  /// A phase with skip[k] set (skip may be null) gets an empty row (first 0,
  /// nothing appended). The same bits as Window() and the division at every
  /// phase (tested), faster: the exponentials of all windows are computed
  /// in one vectorised pass (no lanes wasted on a window's ends, no call per
  /// window). Returns the first phase whose window is empty or whose sum is
  /// not finite (nothing is appended for it or after it), or -1.
  int NormalisedWindows(const double* q, int n, const unsigned char* skip, DoubleBuffer* values,
                        std::vector<int>* first, std::vector<size_t>* end) const;

  /// Exponent margin of the candidate range (see Window).
  static constexpr double kWindowMinCap = 8.0;

 private:
  void BuildIndex();
  /// Window()'s fast path up to the exponents: the candidate range [*a, *b]
  /// (by bisection or the hint), e[i] = h_i (q - c_i)^2 on it and its
  /// smallest, *emin. False if the fast path does not apply (centres not
  /// monotone, q not finite, an empty range or a minimum above
  /// kWindowMinCap): then the full scan decides.
  bool Candidates(double q, double* e, int* a, int* b, double* emin, WindowHint* hint) const;
  Eigen::VectorXd centres_;
  Eigen::VectorXd widths_;
  // Window() index: 0 none (centres not monotone: always the full scan),
  // +1 increasing, -1 decreasing centres. For increasing centres reach_lo_
  // holds prefix maxima of c_i + r_i and reach_hi_ suffix minima of c_i - r_i
  // (both non-decreasing); for decreasing ones prefix minima of c_i - r_i and
  // suffix maxima of c_i + r_i (both non-increasing).
  int order_ = 0;
  Eigen::VectorXd reach_lo_, reach_hi_;
};

}  // namespace revdmp
