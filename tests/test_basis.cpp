// The Gaussian basis' fast paths against their references:
// - GaussianBasis::Window (candidate range by bisection on the kernels'
//   reach) returns exactly what the full scan GaussianKernelWindow returns:
//   the same window, the same kernels and the same sum, bit for bit, for
//   increasing, decreasing and unordered centres, equal and unequal widths,
//   phases inside, at and far beyond the centres, and non-finite phases.
// - NormalisedWindows (all phases at once, the exponentials in one pass)
//   equals Window() and the division at every phase, bit for bit.
// - Evaluate equals the template NormalisedGaussianWeights (the formula used
//   for automatic differentiation) to round-off.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "revdmp/basis.hpp"

namespace revdmp {
namespace {

/// Centres evenly spaced in time mapped to the RDMP phase z = tanh(s),
/// s in [-s_end, s_end] (the layout LearnRdmp uses).
GaussianBasis TanhBasis(int n, double epsilon) {
  const double s_end = std::atanh(1.0 - epsilon);
  Eigen::VectorXd c(n);
  for (int i = 0; i < n; ++i) c(i) = std::tanh(-s_end + 2.0 * s_end * i / (n - 1));
  return GaussianBasis::FromCentres(c);
}

/// Decreasing centres exp(-a t_i) on [0, 1] (the classic DMP's layout).
GaussianBasis ExpBasis(int n) {
  Eigen::VectorXd c(n);
  for (int i = 0; i < n; ++i) c(i) = std::exp(-4.0 * i / (n - 1));
  return GaussianBasis::FromCentres(c);
}

/// Increasing centres with random gaps and random widths (a Ceres fit's
/// output can look like this): the reach differs from kernel to kernel.
GaussianBasis RandomBasis(int n, unsigned seed, bool ordered) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> gap(0.002, 0.2), logw(std::log(10.0), std::log(1e6));
  Eigen::VectorXd c(n), h(n);
  double x = -1.0;
  for (int i = 0; i < n; ++i) {
    x += gap(rng);
    c(i) = x;
    h(i) = std::exp(logw(rng));
  }
  if (!ordered) std::shuffle(c.data(), c.data() + n, rng);
  return GaussianBasis(c, h);
}

std::vector<double> Phases(const GaussianBasis& b) {
  const double lo = b.centres().minCoeff(), hi = b.centres().maxCoeff();
  const double span = hi - lo;
  std::vector<double> q;
  for (int k = 0; k <= 2000; ++k) q.push_back(lo - 0.3 * span + 1.6 * span * k / 2000.0);
  for (int i = 0; i < b.size(); ++i) {
    const double c = b.centres()(i);
    q.push_back(c);
    q.push_back(std::nextafter(c, -1e9));
    q.push_back(std::nextafter(c, 1e9));
    if (i + 1 < b.size()) q.push_back(0.5 * (c + b.centres()(i + 1)));
  }
  for (const double far : {1e3, -1e3, 1e300, -1e300, 1.0, -1.0, 0.0}) q.push_back(far);
  return q;
}

void ExpectWindowEqualsFullScan(const GaussianBasis& b, const std::string& name) {
  const int n = b.size();
  std::vector<double> full(static_cast<size_t>(n)), fast(static_cast<size_t>(n)), hinted(static_cast<size_t>(n));
  // A hint carried along the phases: sweeps in order, jumps between them.
  GaussianBasis::WindowHint hint;
  int checked = 0;
  for (const double q : Phases(b)) {
    int lo_f, hi_f, lo, hi;
    const double sum_f = GaussianKernelWindow(b.centres().data(), b.widths().data(), n, q, full.data(), full.data(),
                                              &lo_f, &hi_f);
    const double sum = b.Window(q, fast.data(), &lo, &hi);
    ASSERT_EQ(lo, lo_f) << name << " q = " << q;
    ASSERT_EQ(hi, hi_f) << name << " q = " << q;
    if (std::isnan(sum_f)) {  // |q| ~ 1e300: the exponents overflow (inf - inf) in both
      ASSERT_TRUE(std::isnan(sum)) << name << " q = " << q;
      continue;
    }
    ASSERT_EQ(sum, sum_f) << name << " q = " << q;  // bit for bit
    for (int i = lo; i <= hi; ++i) ASSERT_EQ(fast[static_cast<size_t>(i)], full[static_cast<size_t>(i)]) << name << " q = " << q << " i = " << i;
    int lo_h, hi_h;
    const double sum_h = b.Window(q, hinted.data(), &lo_h, &hi_h, &hint);
    ASSERT_EQ(lo_h, lo_f) << name << " (hinted) q = " << q;
    ASSERT_EQ(hi_h, hi_f) << name << " (hinted) q = " << q;
    ASSERT_EQ(sum_h, sum_f) << name << " (hinted) q = " << q;
    for (int i = lo; i <= hi; ++i) ASSERT_EQ(hinted[static_cast<size_t>(i)], full[static_cast<size_t>(i)]) << name << " (hinted) q = " << q;
    ++checked;
  }
  EXPECT_GT(checked, 2000) << name;
}

TEST(GaussianBasis, WindowEqualsTheFullScanBitForBit) {
  for (const int n : {2, 3, 10, 50, 100, 500}) {
    ExpectWindowEqualsFullScan(TanhBasis(n, 1e-3), "tanh N=" + std::to_string(n));
    ExpectWindowEqualsFullScan(TanhBasis(n, 1e-8), "tanh eps=1e-8 N=" + std::to_string(n));
    ExpectWindowEqualsFullScan(ExpBasis(n), "exp (decreasing) N=" + std::to_string(n));
  }
  for (unsigned seed = 1; seed <= 20; ++seed) {
    ExpectWindowEqualsFullScan(RandomBasis(40, seed, true), "random ordered seed " + std::to_string(seed));
    ExpectWindowEqualsFullScan(RandomBasis(40, seed, false), "random unordered seed " + std::to_string(seed));
  }
  Eigen::VectorXd c1(1), h1(1);
  c1 << 0.3;
  h1 << 50.0;
  ExpectWindowEqualsFullScan(GaussianBasis(c1, h1), "one kernel");
}

/// NormalisedWindows at the phases q (every 5th skipped) appended after
/// three values already in the buffer, against Window() and the division
/// at each phase, bit for bit.
void ExpectNormalisedWindowsEqualWindow(const GaussianBasis& b, const std::vector<double>& q, const std::string& name) {
  const int n = static_cast<int>(q.size()), N = b.size();
  std::vector<unsigned char> skip(q.size());
  for (size_t k = 0; k < q.size(); ++k) skip[k] = k % 5 == 2;
  DoubleBuffer values = {1.5, -2.0, 3.25};
  std::vector<int> first;
  std::vector<size_t> end = {3};
  ASSERT_EQ(b.NormalisedWindows(q.data(), n, skip.data(), &values, &first, &end), -1) << name;
  ASSERT_EQ(first.size(), q.size()) << name;
  ASSERT_EQ(end.size(), q.size() + 1) << name;
  EXPECT_EQ(values[0], 1.5);
  EXPECT_EQ(values[2], 3.25);
  EXPECT_EQ(end.back(), values.size()) << name;
  std::vector<double> psi(static_cast<size_t>(N));
  for (int k = 0; k < n; ++k) {
    const size_t at = end[static_cast<size_t>(k)], len = end[static_cast<size_t>(k) + 1] - at;
    if (skip[static_cast<size_t>(k)]) {
      ASSERT_EQ(len, 0u) << name << " k = " << k;
      ASSERT_EQ(first[static_cast<size_t>(k)], 0);
      continue;
    }
    int lo, hi;
    const double sum = b.Window(q[static_cast<size_t>(k)], psi.data(), &lo, &hi);
    ASSERT_EQ(first[static_cast<size_t>(k)], lo) << name << " q = " << q[static_cast<size_t>(k)];
    ASSERT_EQ(static_cast<int>(len), hi - lo + 1) << name << " q = " << q[static_cast<size_t>(k)];
    const double inv = 1.0 / sum;
    for (int i = lo; i <= hi; ++i)
      ASSERT_EQ(values[at + static_cast<size_t>(i - lo)], psi[static_cast<size_t>(i)] * inv)
          << name << " q = " << q[static_cast<size_t>(k)] << " i = " << i;
  }
}

TEST(GaussianBasis, NormalisedWindowsEqualWindowAtEveryPhaseBitForBit) {
  const auto finite_sum = [](const GaussianBasis& b) {  // Phases() without those whose exponents overflow
    std::vector<double> q, psi(static_cast<size_t>(b.size()));
    for (const double x : Phases(b)) {
      int lo, hi;
      if (std::isfinite(b.Window(x, psi.data(), &lo, &hi))) q.push_back(x);
    }
    return q;
  };
  for (const int n : {2, 3, 10, 50, 500}) {
    const GaussianBasis tanh_basis = TanhBasis(n, 1e-3), exp_basis = ExpBasis(n);
    ExpectNormalisedWindowsEqualWindow(tanh_basis, finite_sum(tanh_basis), "tanh N=" + std::to_string(n));
    ExpectNormalisedWindowsEqualWindow(exp_basis, finite_sum(exp_basis), "exp (decreasing) N=" + std::to_string(n));
  }
  for (unsigned seed = 1; seed <= 10; ++seed) {  // gaps (full-scan fall-backs) and unordered centres
    const GaussianBasis ordered = RandomBasis(40, seed, true), unordered = RandomBasis(40, seed, false);
    ExpectNormalisedWindowsEqualWindow(ordered, finite_sum(ordered), "random ordered seed " + std::to_string(seed));
    ExpectNormalisedWindowsEqualWindow(unordered, finite_sum(unordered), "random unordered seed " + std::to_string(seed));
  }
}

TEST(GaussianBasis, NormalisedWindowsStopAtTheFirstNonFinitePhase) {
  const GaussianBasis b = TanhBasis(50, 1e-3);
  const std::vector<double> q = {-0.5, 0.1, std::numeric_limits<double>::quiet_NaN(), 0.2};
  DoubleBuffer values;
  std::vector<int> first;
  std::vector<size_t> end = {0};
  EXPECT_EQ(b.NormalisedWindows(q.data(), 4, nullptr, &values, &first, &end), 2);
  EXPECT_EQ(first.size(), 2u);  // the rows before it, nothing for it or after it
  EXPECT_EQ(end.back(), values.size());
}

TEST(GaussianBasis, WindowOfANonFinitePhaseHasANaNSum) {
  const GaussianBasis b = TanhBasis(50, 1e-3);
  std::vector<double> psi(50);
  for (const double q : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity(),
                         -std::numeric_limits<double>::infinity()}) {
    int lo, hi;
    const double sum = b.Window(q, psi.data(), &lo, &hi);
    if (std::isnan(q)) {
      EXPECT_GT(lo, hi);  // empty; for +-inf every exponent is inf (and inf - inf = NaN)
    }
    EXPECT_TRUE(std::isnan(sum)) << q;
  }
}

TEST(GaussianBasis, EvaluateEqualsTheTemplateToRoundOff) {
  // The template (automatic differentiation) exponentiates every kernel;
  // the fast path drops kernels below e^-40 of the largest, 1/25 of the
  // round-off of the sum (>= 1): the normalised weights agree to a few ulps
  // of the exponents, whose rounding is relative to their size: e_min + 40
  // for the kernels that count (large beyond the centres).
  constexpr double kUlps = 8 * std::numeric_limits<double>::epsilon();
  for (const GaussianBasis& b : {TanhBasis(50, 1e-3), ExpBasis(30), RandomBasis(40, 7, true), RandomBasis(40, 7, false)}) {
    const int n = b.size();
    Eigen::VectorXd phi(n), ref(n);
    for (const double q : Phases(b)) {
      if (std::abs(q) > 1e100) continue;  // the template's exponents overflow there
      b.Evaluate(q, phi);
      // The template for T = double is shadowed by the fast overload; it is
      // used through long double (more precise: a stricter reference).
      std::vector<long double> cl(b.centres().data(), b.centres().data() + n), hl(b.widths().data(), b.widths().data() + n),
          pl(static_cast<size_t>(n));
      NormalisedGaussianWeights<long double>(cl.data(), hl.data(), n, static_cast<long double>(q), pl.data());
      const double emin = (b.widths().array() * (q - b.centres().array()).square()).minCoeff();
      const double tolerance = kUlps * (1.0 + emin + kNegligibleExponent);
      for (int i = 0; i < n; ++i) ASSERT_NEAR(phi(i), static_cast<double>(pl[static_cast<size_t>(i)]), tolerance) << "q = " << q << " i = " << i;
    }
  }
}

}  // namespace
}  // namespace revdmp
