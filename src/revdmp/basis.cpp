// Normalised Gaussian radial basis. See basis.hpp.
#include "revdmp/basis.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>

#include "revdmp/simd.hpp"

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
  BuildIndex();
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
// e^-40 = 4.2e-18, less than 1/25 of the round-off of the sum (>= 1, so half
// an ulp is 1.1e-16), and is not exponentiated (Phi_i = 0). With neighbouring
// kernels crossing at 1/2 (e_i = 4 ln 2 k^2 at k spacings) that leaves about
// 8 kernels around q, whatever N; the exponentials on the window are
// vectorised (simd::WindowKernels, within 1 ulp; the same bits on every
// machine). NaN / inf in q still give NaN, so
// integrators see a non-finite right-hand side as before.
namespace {

/// The window's exponentials and sum on [first, last] of exponents e
/// (already computed there) with the smallest exponent emin; see
/// GaussianKernelWindow. Returns the sum; sets the window.
/// Narrows [*first, *last] to the first and last exponent under the
/// cut-off emin + kNegligibleExponent (for ordered centres every kernel
/// between them is; the floor below keeps any order exact). A NaN
/// (non-finite q) is never under it. False if none is.
bool CutWindow(const double* e, double emin, int* first, int* last) {
  const double cut = emin + kNegligibleExponent;
  int a = *first, b = *last;
  while (a <= b && !(e[a] <= cut)) ++a;
  if (a > b) return false;
  while (!(e[b] <= cut)) --b;
  *first = a;
  *last = b;
  return true;
}

// Kernels inside the window but above the cut-off (only with unordered
// centres) are exactly 0, as outside: psi_i = exp(emin - e_i) < e^-40
// there. Each kernel's bits depend on its exponent only (simd.hpp), so
// every scan gives the same bits.
constexpr double kFloor = 4.248354255291589e-18;  // e^-40 = exp(-kNegligibleExponent)

double WindowFromExponents(const double* e, int first, int last, double emin, double* psi, int* lo, int* hi) {
  if (!CutWindow(e, emin, &first, &last)) {
    *lo = 1;
    *hi = 0;
    return std::numeric_limits<double>::quiet_NaN();
  }
  const int m = last - first + 1;
  const double sum = simd::WindowKernels(e + first, m, emin, kFloor, psi + first);  // psi may alias e
  // An end kernel whose exponent is at the cut-off can round below the
  // floor: the window ends at the last non-zero kernel on either side (the
  // smallest exponent's kernel is exp(0) = 1), so a window never starts or
  // ends with a zero.
  while (psi[first] == 0.0) ++first;
  while (psi[last] == 0.0) --last;
  *lo = first;
  *hi = last;
  return sum;
}

}  // namespace

double GaussianKernelWindow(const double* c, const double* h, int n, double q, double* psi, double* scratch, int* lo,
                            int* hi) {
  Eigen::Map<Eigen::ArrayXd> e(scratch, n);
  e = Eigen::Map<const Eigen::ArrayXd>(h, n) * (q - Eigen::Map<const Eigen::ArrayXd>(c, n)).square();
  const double emin = e.minCoeff();
  const double sum = WindowFromExponents(scratch, 0, n - 1, emin, psi, lo, hi);
  if (*hi < *lo) {
    *lo = n;
    *hi = -1;
  }
  return sum;
}

void GaussianBasis::BuildIndex() {
  const int n = size();
  bool inc = true, dec = true;
  for (int i = 1; i < n; ++i) {
    inc = inc && centres_(i) > centres_(i - 1);
    dec = dec && centres_(i) < centres_(i - 1);
  }
  order_ = n < 2 ? 0 : inc ? 1 : dec ? -1 : 0;
  if (order_ == 0) return;
  // Reach r_i = sqrt(E / h_i), E = kNegligibleExponent + kWindowMinCap, made
  // larger by 1e-9 (relative) so that the rounding of q - c_i, its square and
  // h_i (q - c_i)^2 (a few ulps) can never put an excluded kernel under E.
  constexpr double kReachExponent = kNegligibleExponent + kWindowMinCap;
  Eigen::ArrayXd r = (kReachExponent / widths_.array()).sqrt() * (1.0 + 1e-9);
  reach_lo_.resize(n);
  reach_hi_.resize(n);
  if (order_ > 0) {
    // Kernels k < a with max_{i<=k} (c_i + r_i) <= q: q - c_i >= r_i.
    // Kernels k > b with min_{i>=k} (c_i - r_i) >= q: c_i - q >= r_i.
    reach_lo_(0) = centres_(0) + r(0);
    for (int i = 1; i < n; ++i) reach_lo_(i) = std::max(reach_lo_(i - 1), centres_(i) + r(i));
    reach_hi_(n - 1) = centres_(n - 1) - r(n - 1);
    for (int i = n - 2; i >= 0; --i) reach_hi_(i) = std::min(reach_hi_(i + 1), centres_(i) - r(i));
  } else {
    // Decreasing: kernels k < a with min_{i<=k} (c_i - r_i) >= q, and k > b
    // with max_{i>=k} (c_i + r_i) <= q.
    reach_lo_(0) = centres_(0) - r(0);
    for (int i = 1; i < n; ++i) reach_lo_(i) = std::min(reach_lo_(i - 1), centres_(i) - r(i));
    reach_hi_(n - 1) = centres_(n - 1) + r(n - 1);
    for (int i = n - 2; i >= 0; --i) reach_hi_(i) = std::max(reach_hi_(i + 1), centres_(i) + r(i));
  }
}

namespace {

/// The first i in [0, n) with p(i) (n if none) for a predicate that is false
/// then true along i, starting from the guess g: g, g + 1 and g - 1 are
/// checked with one or two evaluations each, anything else by bisection.
/// The result is the same whatever the guess.
template <typename Pred>
int FirstTrue(int n, int g, Pred p) {
  if (g >= 0 && g <= n) {
    const bool at = g == n || p(g);
    const bool after_false = g == 0 || !p(g - 1);
    if (at && after_false) return g;
    if (!at && (g + 1 == n || p(g + 1))) return g + 1;                // !p(g): the answer is > g
    if (at && !after_false && (g - 1 == 0 || !p(g - 2))) return g - 1;  // p(g - 1): the answer is < g
  }
  int lo = 0, len = n;  // bisection (std::partition_point on indices)
  while (len > 0) {
    const int half = len / 2;
    if (!p(lo + half)) {
      lo += half + 1;
      len -= half + 1;
    } else {
      len = half;
    }
  }
  return lo;
}

}  // namespace

bool GaussianBasis::Candidates(double q, double* e, int* a, int* b, double* emin, WindowHint* hint) const {
  if (order_ == 0 || !std::isfinite(q)) return false;
  const int n = size();
  const double* L = reach_lo_.data();
  const double* H = reach_hi_.data();
  const int ga = hint ? hint->a : -1, gb = hint ? hint->b : -1;
  int b1;
  if (order_ > 0) {
    *a = FirstTrue(n, ga, [&](int i) { return L[i] > q; });    // first with c_i + r_i > q
    b1 = FirstTrue(n, gb, [&](int i) { return H[i] >= q; });   // one past the last with c_i - r_i < q
  } else {
    *a = FirstTrue(n, ga, [&](int i) { return L[i] < q; });    // first with c_i - r_i < q
    b1 = FirstTrue(n, gb, [&](int i) { return H[i] <= q; });   // one past the last with c_i + r_i > q
  }
  if (hint) {
    hint->a = *a;
    hint->b = b1;
  }
  *b = b1 - 1;
  if (*a > *b) return false;
  *emin = simd::KernelExponents(centres_.data() + *a, widths_.data() + *a, q, *b - *a + 1, e + *a);
  return *emin <= kWindowMinCap;
}

double GaussianBasis::Window(double q, double* psi, int* lo, int* hi, WindowHint* hint) const {
  int a, b;
  double emin;
  if (Candidates(q, psi, &a, &b, &emin, hint)) return WindowFromExponents(psi, a, b, emin, psi, lo, hi);
  return GaussianKernelWindow(centres_.data(), widths_.data(), size(), q, psi, psi, lo, hi);
}

int GaussianBasis::NormalisedWindows(const double* q, int n, const unsigned char* skip, DoubleBuffer* values,
                                     std::vector<int>* first, std::vector<size_t>* end) const {
  const int N = size();
  std::vector<double> e(static_cast<size_t>(N));
  // Pass 1: each phase's window; on the fast path its arguments emin - e_i
  // of the exponential, else (rare: q far outside the centres, unordered
  // centres) Window()'s normalised kernels, final. Runs of fast-path rows
  // are recorded as segments of `values` still to be exponentiated.
  struct Row {
    size_t at;
    int lo, m;  // m = 0: an empty row
    bool done;  // final values (not on the fast path)
  };
  std::vector<Row> rows(static_cast<size_t>(n));
  std::vector<std::pair<size_t, size_t>> pending;  // [begin, end) of values to exponentiate
  const size_t base = values->size();
  // values grows geometrically, its size beyond `used` unwritten (no call
  // per row); cut to what was used at the end.
  size_t used = base;
  const auto room = [&](int m) {
    const size_t need = used + static_cast<size_t>(m);
    if (need > values->size()) values->resize(std::max(need, base + 2 * (values->size() - base) + 64));
    return values->data() + used;
  };
  WindowHint hint;
  int bad = -1;
  for (int k = 0; k < n && bad < 0; ++k) {
    Row& r = rows[static_cast<size_t>(k)];
    r.at = used;
    r.lo = 0;
    r.m = 0;
    r.done = true;
    if (skip && skip[k]) continue;
    int a, b;
    double emin;
    if (Candidates(q[k], e.data(), &a, &b, &emin, &hint) && CutWindow(e.data(), emin, &a, &b)) {
      r.lo = a;
      r.m = b - a + 1;
      r.done = false;
      double* v = room(r.m);
      for (int i = 0; i < r.m; ++i) v[i] = emin - e[static_cast<size_t>(a + i)];
      if (!pending.empty() && pending.back().second == r.at) {
        pending.back().second += static_cast<size_t>(r.m);
      } else {
        pending.emplace_back(r.at, r.at + static_cast<size_t>(r.m));
      }
      used += static_cast<size_t>(r.m);
      continue;
    }
    int lo, hi;
    const double sum = Window(q[k], e.data(), &lo, &hi, &hint);
    if (!(hi >= lo) || !std::isfinite(sum)) {
      bad = k;
      break;
    }
    r.lo = lo;
    r.m = hi - lo + 1;
    double* v = room(r.m);
    const double inv = 1.0 / sum;
    for (int i = 0; i < r.m; ++i) v[i] = e[static_cast<size_t>(lo + i)] * inv;
    used += static_cast<size_t>(r.m);
  }
  const int rows_done = bad < 0 ? n : bad;
  // Pass 2: the floored exponentials (WindowKernels' kernels), one
  // vectorised run per segment.
  for (const auto& seg : pending)
    simd::ExpFloored(values->data() + seg.first, kFloor, values->data() + seg.first, static_cast<int>(seg.second - seg.first));
  // Pass 3: as WindowFromExponents: the sum (WindowSum: WindowKernels'
  // order), the window trimmed of zero ends, each kernel times 1 / sum,
  // written down over what trimming freed (out <= the row's start).
  double* v = values->data();
  size_t out = base;
  first->reserve(first->size() + static_cast<size_t>(rows_done));
  end->reserve(end->size() + static_cast<size_t>(rows_done));
  for (int k = 0; k < rows_done; ++k) {
    const Row& r = rows[static_cast<size_t>(k)];
    const double* w = v + r.at;
    int lo = r.lo, m = r.m;
    if (!r.done) {
      const double inv = 1.0 / simd::WindowSum(w, m);
      int a = 0, b = m - 1;
      while (w[a] == 0.0) ++a;  // the smallest exponent's kernel is exp(0) = 1
      while (w[b] == 0.0) --b;
      double* o = v + out;
      for (int i = a; i <= b; ++i) o[i - a] = w[i] * inv;
      lo += a;
      m = b - a + 1;
    } else if (out != r.at) {
      std::memmove(v + out, w, sizeof(double) * static_cast<size_t>(m));
    }
    first->push_back(m > 0 ? lo : 0);
    out += static_cast<size_t>(m);
    end->push_back(out);
  }
  values->resize(out);
  return bad;
}

namespace {

/// phi (size n): the window's kernels (in phi, sum `sum`) normalised, 0
/// outside the window; NaN everywhere for an empty window.
void Normalise(int n, double sum, double* phi, const int* lo, const int* hi) {
  if (*hi < *lo) {
    for (int i = 0; i < n; ++i) phi[i] = std::numeric_limits<double>::quiet_NaN();
    return;
  }
  for (int i = 0; i < *lo; ++i) phi[i] = 0.0;
  for (int i = *hi + 1; i < n; ++i) phi[i] = 0.0;
  const double inv = 1.0 / sum;
  for (int i = *lo; i <= *hi; ++i) phi[i] *= inv;
}

}  // namespace

void NormalisedGaussianWeights(const double* c, const double* h, int N, const double& q, double* phi) {
  int lo, hi;
  // The exponents are computed in phi itself (psi == scratch is allowed: the
  // window's exponentials are coefficient-wise).
  Normalise(N, GaussianKernelWindow(c, h, N, q, phi, phi, &lo, &hi), phi, &lo, &hi);
}

void GaussianBasis::Evaluate(double q, Eigen::Ref<Eigen::VectorXd> phi) const {
  int lo, hi;
  Normalise(size(), Window(q, phi.data(), &lo, &hi), phi.data(), &lo, &hi);
}

void GaussianBasis::EvaluateWithDerivative(double q, Eigen::Ref<Eigen::VectorXd> phi,
                                           Eigen::Ref<Eigen::VectorXd> dphi) const {
  // psi_i' = -2 h_i (q - c_i) psi_i ;  Phi_i' = (psi_i' - Phi_i sum psi') / sum psi
  const int n = size();
  int lo, hi;
  Normalise(n, Window(q, phi.data(), &lo, &hi), phi.data(), &lo, &hi);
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
