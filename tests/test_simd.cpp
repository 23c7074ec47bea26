// Vector kernels (simd.hpp): the exponential within its derived ulp bound
// against long double on its whole domain; each element's bits independent
// of its position and of the length of the call; NaN propagated; and the
// two compilations (x86-64 baseline and AVX2) giving the same bits for every
// kernel, so that results do not depend on the machine.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "revdmp/rdmp.hpp"
#include "revdmp/simd.hpp"

namespace revdmp {
namespace {

using simd::kExpUlpBound;

/// |y - exact| in units in the last place of the exact value (rounded to
/// double): the error measure of kExpUlpBound.
double UlpError(double x, double y) {
  const long double exact = std::exp(static_cast<long double>(x));
  const double rounded = static_cast<double>(exact);
  const double ulp = std::nextafter(rounded, std::numeric_limits<double>::infinity()) - rounded;
  return static_cast<double>(std::fabs(static_cast<long double>(y) - exact) / ulp);
}

bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

/// Exponents as the window uses them (mostly in [-40, 0]), then the rest of
/// the domain, then special points: 0, -0, tiny, the Cody-Waite boundaries
/// (half-integer multiples of ln 2) and the ends.
std::vector<double> ExpArguments(int n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> window(-40.0, 0.0), domain(-700.0, 0.0);
  std::vector<double> x;
  for (int i = 0; i < n; ++i) x.push_back(i % 4 == 3 ? domain(rng) : window(rng));
  for (double v : {0.0, -0.0, -1e-300, -1e-17, -1e-8, -0.5, -1.0, -40.0, -699.999, -700.0}) x.push_back(v);
  for (int k = 1; k < 200; ++k) {
    const double b = -(k + 0.5) * std::log(2.0);
    x.push_back(b);
    x.push_back(std::nextafter(b, 0.0));
    x.push_back(std::nextafter(b, -1e9));
  }
  return x;
}

TEST(Simd, ExpIsWithinItsUlpBoundOnTheWholeDomain) {
  // Bound (simd.hpp): the Taylor truncation is < 5e-18 relative, the
  // reduction adds < 1e-19; the final 1 + t rounds once (0.5 ulp) and t =
  // r + r^2 u (|t| < 0.42) carries a few rounding errors of its own size,
  // below 1 ulp of a result in [0.70, 1.42]; scaling by 2^k is exact.
  const std::vector<double> x = ExpArguments(400000, 11);
  std::vector<double> y(x.size());
  simd::ExpNonPositive(x.data(), y.data(), static_cast<int>(x.size()));
  double worst = 0.0;
  for (size_t i = 0; i < x.size(); ++i) worst = std::max(worst, UlpError(x[i], y[i]));
  EXPECT_LE(worst, kExpUlpBound);
  EXPECT_GT(worst, 0.0);  // the measure is live: not every result is the rounded exact one
  // exp(0) is exactly 1, and the function is (weakly) monotone along a fine grid.
  double one;
  const double zero = 0.0;
  simd::ExpNonPositive(&zero, &one, 1);
  EXPECT_EQ(one, 1.0);
  std::vector<double> grid(20001), g(grid.size());
  for (size_t i = 0; i < grid.size(); ++i) grid[i] = -40.0 + 40.0 * static_cast<double>(i) / 20000.0;
  simd::ExpNonPositive(grid.data(), g.data(), static_cast<int>(grid.size()));
  for (size_t i = 1; i < grid.size(); ++i) EXPECT_LE(g[i - 1], g[i]) << grid[i];
}

TEST(Simd, ExpBitsDependOnTheArgumentOnlyAndNanStaysNan) {
  const std::vector<double> x = ExpArguments(1000, 3);
  std::vector<double> all(x.size());
  simd::ExpNonPositive(x.data(), all.data(), static_cast<int>(x.size()));
  // Every start and length 1..9 (the vector body and every tail length).
  for (size_t start = 0; start < 40; ++start) {
    for (int n = 1; n <= 9; ++n) {
      double part[9];
      simd::ExpNonPositive(x.data() + start, part, n);
      for (int i = 0; i < n; ++i) ASSERT_TRUE(SameBits(part[i], all[start + static_cast<size_t>(i)])) << start << " " << n;
    }
  }
  // In place (y aliasing x) gives the same.
  std::vector<double> in_place = x;
  simd::ExpNonPositive(in_place.data(), in_place.data(), static_cast<int>(in_place.size()));
  for (size_t i = 0; i < x.size(); ++i) ASSERT_TRUE(SameBits(in_place[i], all[i]));
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double args[5] = {-1.0, nan, -2.0, nan, -3.0};
  double out[5];
  simd::ExpNonPositive(args, out, 5);
  EXPECT_TRUE(std::isnan(out[1]) && std::isnan(out[3]));
  EXPECT_LE(UlpError(-1.0, out[0]), kExpUlpBound);
  // Below the domain: as -700 (tiny, positive, finite).
  const double far = -1e6;
  double y_far, y_700;
  const double m700 = -700.0;
  simd::ExpNonPositive(&far, &y_far, 1);
  simd::ExpNonPositive(&m700, &y_700, 1);
  EXPECT_EQ(y_far, y_700);
  EXPECT_GT(y_far, 0.0);
}

TEST(Simd, Expm1AndPowAreWithinTheirBounds) {
  std::mt19937_64 rng(21);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<double> x;
  for (int i = 0; i < 300000; ++i) x.push_back(i % 3 == 0 ? -12.0 * u(rng) : (i % 3 == 1 ? -1e-3 * u(rng) : -700.0 * u(rng)));
  for (double v : {0.0, -0.0, -1e-300, -1e-17, -0.34657359027997264, -0.3465735902799727, -0.6931471805599453, -37.0, -38.0})
    x.push_back(v);
  std::vector<double> y(x.size());
  simd::Expm1NonPositive(x.data(), y.data(), static_cast<int>(x.size()));
  double worst = 0.0;
  for (size_t i = 0; i < x.size(); ++i) {
    const long double exact = std::expm1(static_cast<long double>(x[i]));
    const double r = static_cast<double>(exact);
    const double ulp = r == 0.0 ? std::numeric_limits<double>::denorm_min()
                                : std::fabs(std::nextafter(r, 0.0) - r) * (r == -1.0 ? 0.5 : 1.0);
    worst = std::max(worst, static_cast<double>(std::fabs(static_cast<long double>(y[i]) - exact) / ulp));
  }
  EXPECT_LE(worst, simd::kExpm1UlpBound);
  // Powers: the bound grows with |p log x| (simd.hpp).
  std::vector<double> q;
  for (int i = 0; i < 200000; ++i) q.push_back(i % 2 ? u(rng) : std::pow(10.0, -300.0 * u(rng)));
  for (double v : {1.0, std::nextafter(1.0, 0.0), 0.5, 4e-320, 2.2250738585072014e-308}) q.push_back(v);
  std::vector<double> pw(q.size());
  for (const double p : {1.0 / 6.0, 0.5, 1.0 / 32.0, 1.0 / 5.0}) {
    simd::PowPositive(q.data(), p, pw.data(), static_cast<int>(q.size()));
    for (size_t i = 0; i < q.size(); ++i) {
      const long double exact = std::pow(static_cast<long double>(q[i]), static_cast<long double>(p));
      const double r = static_cast<double>(exact);
      const double ulp = std::nextafter(r, 2.0) - r;
      const double allowed = kExpUlpBound + 1.0 + 2.0 * std::fabs(p * std::log(q[i]));
      ASSERT_LE(static_cast<double>(std::fabs(static_cast<long double>(pw[i]) - exact) / ulp), allowed)
          << "x = " << q[i] << ", p = " << p;
    }
  }
}

TEST(Simd, BatchedGatingIsWithinItsBoundOfTheScalarOne) {
  // FastGating::Values against PhaseOfState + Value. z: both from e - 1
  // (expm1, each within 2 ulps), then the same division: |dz| <= 6 ulp(z).
  // v = q^(1/2m): dv/v = (dq/q) / 2m plus the power's error (simd.hpp); q
  // carries w_z's error, dw_z = 2 |z| |dz| / z_end^2 (phase-end support; w
  // itself for the asymptotic one).
  constexpr double u = std::numeric_limits<double>::epsilon() / 2.0;
  for (const GatingSupport support : {GatingSupport::kPhaseEnd, GatingSupport::kAsymptotic}) {
    for (const double m : {1.0, 2.0, 3.0, 2.5}) {
      RdmpOptions o;
      o.gating_support = support;
      o.gating_m = m;
      const double s_end = std::atanh(1.0 - o.epsilon);
      const FastGating gating(o, s_end);
      std::vector<double> s;
      for (int i = 0; i <= 4000; ++i) s.push_back(-s_end + 2.0 * s_end * i / 4000.0);
      for (double d : {1e-12, 1e-9, 1e-6, 1e-3}) {
        s.push_back(s_end * (1.0 - d));
        s.push_back(-s_end * (1.0 - d));
      }
      s.push_back(0.0);
      const int n = static_cast<int>(s.size());
      std::vector<double> z(s.size()), v(s.size());
      gating.Values(s.data(), n, z.data(), v.data());
      const double z_end = std::tanh(s_end);
      for (int k = 0; k < n; ++k) {
        double zr, w;
        PhaseOfState(s[static_cast<size_t>(k)], &zr, &w);
        const double vr = gating.Value(s[static_cast<size_t>(k)], zr, w);
        ASSERT_LE(std::fabs(z[static_cast<size_t>(k)] - zr), 6.0 * u * std::fabs(zr) + 1e-300) << s[static_cast<size_t>(k)];
        if (vr == 0.0) {
          ASSERT_EQ(v[static_cast<size_t>(k)], 0.0) << s[static_cast<size_t>(k)];
          continue;
        }
        const double wz = support == GatingSupport::kPhaseEnd ? 1.0 - (zr / z_end) * (zr / z_end) : w;
        // w = 4 (1 + e1) / (2 + e1)^2: 1 + e1 = e^-2|s| cancels, so e1's
        // error (2 ulps of each computation) is |e1| / (1 + e1) times larger
        // in w, in both computations alike.
        const double ee = std::exp(-2.0 * std::fabs(s[static_cast<size_t>(k)]));
        const double dw = (4.0 * u * (1.0 - ee) / ee + 6.0 * u) * w;
        const double dwz = support == GatingSupport::kPhaseEnd
                               ? 2.0 * std::fabs(zr) * 6.0 * u * std::fabs(zr) / (z_end * z_end) + 4.0 * u * wz
                               : dw;
        const double dq_rel = std::min(1.0, 2.0 * dwz / wz + 4.0 * u);  // (1 - (1 - w)^m) / w is smooth in w
        const double q = std::pow(vr, 2.0 * m);
        const double tol = vr * (dq_rel / (2.0 * m) + (kExpUlpBound + 2.0 + 2.0 * std::fabs(std::log(q)) / (2.0 * m)) * 2.0 * u);
        ASSERT_LE(std::fabs(v[static_cast<size_t>(k)] - vr), tol) << "s = " << s[static_cast<size_t>(k)] << " m = " << m;
      }
    }
  }
}

TEST(Simd, WindowKernelsAreTheFlooredExponentialsAndTheirSum) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(0.0, 45.0);
  for (int m = 1; m <= 23; ++m) {
    std::vector<double> e(static_cast<size_t>(m)), psi(static_cast<size_t>(m)), x(static_cast<size_t>(m)),
        ex(static_cast<size_t>(m));
    for (double& v : e) v = 3.0 + u(rng);
    const double emin = 3.0;
    const double floor = std::exp(-40.0);
    const double sum = simd::WindowKernels(e.data(), m, emin, floor, psi.data());
    for (int i = 0; i < m; ++i) x[static_cast<size_t>(i)] = emin - e[static_cast<size_t>(i)];
    simd::ExpNonPositive(x.data(), ex.data(), m);
    double s[4] = {0.0, 0.0, 0.0, 0.0};
    for (int i = 0; i < m; ++i) {
      const double expected = ex[static_cast<size_t>(i)] < floor ? 0.0 : ex[static_cast<size_t>(i)];
      EXPECT_TRUE(SameBits(psi[static_cast<size_t>(i)], expected)) << m << " " << i;
      const int full = m < 4 ? 0 : 4 * (m / 4);
      s[m < 4 ? i : (i < full ? i % 4 : i - (m - 4))] += expected;
    }
    EXPECT_TRUE(SameBits(sum, (s[0] + s[1]) + (s[2] + s[3]))) << m;
    // The same kernels from ExpFloored, the same sum from WindowSum (which
    // LearnRdmp's batched windows use).
    std::vector<double> pf(static_cast<size_t>(m));
    simd::ExpFloored(x.data(), floor, pf.data(), m);
    for (int i = 0; i < m; ++i) EXPECT_TRUE(SameBits(pf[static_cast<size_t>(i)], psi[static_cast<size_t>(i)])) << m << " " << i;
    EXPECT_TRUE(SameBits(simd::WindowSum(pf.data(), m), sum)) << m;
  }
}

/// Random banded rows (sliding windows of 1..width columns, some empty) as
/// the raw arrays of learning.hpp's BandedRows.
struct RawBanded {
  int K = 0, N = 0;
  std::vector<int> lo;
  std::vector<size_t> offset{0};
  std::vector<double> values, factor;
};

RawBanded RandomBanded(int K, int N, int width, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::uniform_int_distribution<int> wd(0, width);
  RawBanded b;
  b.K = K;
  b.N = N;
  for (int k = 0; k < K; ++k) {
    const int w = k % 11 == 5 ? 0 : std::max(1, wd(rng));
    const int first = std::min(N - w, (k * (N - w + 1)) / K);
    b.lo.push_back(w > 0 ? first : 0);
    for (int i = 0; i < w; ++i) b.values.push_back(u(rng));
    b.offset.push_back(b.values.size());
    b.factor.push_back(0.5 + 0.5 * u(rng));
  }
  return b;
}

TEST(Simd, BothCompilationsGiveTheSameBits) {
  if (!simd::Avx2Supported()) {
    // Nothing to compare on this machine: the dispatcher must then use the baseline.
    EXPECT_STREQ(simd::ActiveIsa(), "baseline");
    return;
  }
  using namespace simd::detail;
  // Exponential.
  const std::vector<double> x = ExpArguments(200000, 7);
  std::vector<double> a(x.size()), b(x.size());
  ExpNonPositiveBaseline(x.data(), a.data(), static_cast<int>(x.size()));
  ExpNonPositiveAvx2(x.data(), b.data(), static_cast<int>(x.size()));
  for (size_t i = 0; i < x.size(); ++i) ASSERT_TRUE(SameBits(a[i], b[i])) << x[i];
  std::vector<double> xm(x.size()), ym(x.size());
  Expm1NonPositiveBaseline(x.data(), xm.data(), static_cast<int>(x.size()));
  Expm1NonPositiveAvx2(x.data(), ym.data(), static_cast<int>(x.size()));
  for (size_t i = 0; i < x.size(); ++i) ASSERT_TRUE(SameBits(xm[i], ym[i])) << x[i];
  ExpFlooredBaseline(x.data(), 1e-30, xm.data(), static_cast<int>(x.size()));
  ExpFlooredAvx2(x.data(), 1e-30, ym.data(), static_cast<int>(x.size()));
  for (size_t i = 0; i < x.size(); ++i) ASSERT_TRUE(SameBits(xm[i], ym[i])) << x[i];
  for (size_t i = 0; i < x.size(); ++i) xm[i] = std::exp(x[i] / 7.0);  // in (0, 1]
  PowPositiveBaseline(xm.data(), 1.0 / 6.0, a.data(), static_cast<int>(x.size()));
  PowPositiveAvx2(xm.data(), 1.0 / 6.0, b.data(), static_cast<int>(x.size()));
  for (size_t i = 0; i < x.size(); ++i) ASSERT_TRUE(SameBits(a[i], b[i])) << xm[i];
  // Exponents and their minimum; window kernels and their sum.
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-1.0, 1.0), w(1.0, 500.0);
  for (int m = 1; m <= 30; ++m) {
    std::vector<double> c(static_cast<size_t>(m)), h(static_cast<size_t>(m)), ea(static_cast<size_t>(m)),
        eb(static_cast<size_t>(m)), pa(static_cast<size_t>(m)), pb(static_cast<size_t>(m));
    for (int i = 0; i < m; ++i) {
      c[static_cast<size_t>(i)] = u(rng);
      h[static_cast<size_t>(i)] = w(rng);
    }
    const double q = u(rng);
    const double mina = KernelExponentsBaseline(c.data(), h.data(), q, m, ea.data());
    const double minb = KernelExponentsAvx2(c.data(), h.data(), q, m, eb.data());
    ASSERT_TRUE(SameBits(mina, minb));
    const double sa = WindowKernelsBaseline(ea.data(), m, mina, 4.2e-18, pa.data());
    const double sb = WindowKernelsAvx2(eb.data(), m, minb, 4.2e-18, pb.data());
    ASSERT_TRUE(SameBits(sa, sb)) << m;
    for (int i = 0; i < m; ++i) {
      ASSERT_TRUE(SameBits(ea[static_cast<size_t>(i)], eb[static_cast<size_t>(i)]));
      ASSERT_TRUE(SameBits(pa[static_cast<size_t>(i)], pb[static_cast<size_t>(i)]));
    }
  }
  // Gram block, right-hand sides and predictions on banded rows.
  for (const int width : {1, 3, 9, 17}) {
    const RawBanded r = RandomBanded(300, 40, width, 100u + width);
    const int W = std::min(r.N, width + 6), W4 = (W + 3) & ~3;
    std::vector<double> X(static_cast<size_t>(simd::kGramRows) * W4, 0.0), scratch(static_cast<size_t>(W4) * W);
    for (int row = 0; row < simd::kGramRows; ++row)
      for (int i = 0; i < W; ++i) X[static_cast<size_t>(row) * W4 + i] = u(rng);
    std::vector<double> Ga(static_cast<size_t>(r.N) * r.N, 0.25), Gb = Ga;
    AddGramBlockBaseline(X.data(), W4, W, 3, Ga.data(), r.N, scratch.data());
    AddGramBlockAvx2(X.data(), W4, W, 3, Gb.data(), r.N, scratch.data());
    for (size_t i = 0; i < Ga.size(); ++i) ASSERT_TRUE(SameBits(Ga[i], Gb[i])) << i;
    std::vector<double> t(static_cast<size_t>(r.K) * 4);
    for (double& v : t) v = u(rng);
    for (const bool lwr : {false, true}) {
      std::vector<double> Ha(static_cast<size_t>(r.N) * 4, 0.0), Hb = Ha;
      BandedRhs4Baseline(r.K, r.lo.data(), r.offset.data(), r.values.data(), r.factor.data(), t.data(), 4, lwr, Ha.data(), 4);
      BandedRhs4Avx2(r.K, r.lo.data(), r.offset.data(), r.values.data(), r.factor.data(), t.data(), 4, lwr, Hb.data(), 4);
      for (size_t i = 0; i < Ha.size(); ++i) ASSERT_TRUE(SameBits(Ha[i], Hb[i]));
    }
    std::vector<double> Wt(static_cast<size_t>(r.N) * 4), amp = {1.5, -2.0, 0.3, 7.0};
    for (double& v : Wt) v = u(rng);
    std::vector<double> oa(static_cast<size_t>(r.K) * 4), ob(oa.size());
    BandedPredict4Baseline(r.K, r.lo.data(), r.offset.data(), r.values.data(), r.factor.data(), amp.data(), Wt.data(), 4,
                           oa.data(), 4);
    BandedPredict4Avx2(r.K, r.lo.data(), r.offset.data(), r.values.data(), r.factor.data(), amp.data(), Wt.data(), 4,
                       ob.data(), 4);
    for (size_t i = 0; i < oa.size(); ++i) ASSERT_TRUE(SameBits(oa[i], ob[i]));
  }
}

TEST(Simd, BandedKernelsEqualTheirOneColumnLoops) {
  // The order and rounding the header promises: each column as a scalar
  // loop over the rows in order would compute it.
  const RawBanded r = RandomBanded(500, 30, 9, 42);
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<double> t(static_cast<size_t>(r.K) * 4), Wt(static_cast<size_t>(r.N) * 4), amp = {0.5, 2.0, -1.0, 3.0};
  for (double& v : t) v = u(rng);
  for (double& v : Wt) v = u(rng);
  for (const bool lwr : {false, true}) {
    std::vector<double> H(static_cast<size_t>(r.N) * 4, 0.0);
    simd::BandedRhs4(r.K, r.lo.data(), r.offset.data(), r.values.data(), r.factor.data(), t.data(), 4, lwr, H.data(), 4);
    for (int c = 0; c < 4; ++c) {
      std::vector<double> h(static_cast<size_t>(r.N), 0.0);
      for (int k = 0; k < r.K; ++k) {
        const double fk = r.factor[static_cast<size_t>(k)], tk = t[static_cast<size_t>(k) * 4 + c];
        for (size_t i = r.offset[static_cast<size_t>(k)]; i < r.offset[static_cast<size_t>(k) + 1]; ++i) {
          const size_t col = static_cast<size_t>(r.lo[static_cast<size_t>(k)]) + (i - r.offset[static_cast<size_t>(k)]);
          h[col] += lwr ? r.values[i] * (fk * tk) : (fk * r.values[i]) * tk;
        }
      }
      for (int i = 0; i < r.N; ++i) ASSERT_TRUE(SameBits(H[static_cast<size_t>(i) * 4 + c], h[static_cast<size_t>(i)]));
    }
  }
  std::vector<double> out(static_cast<size_t>(r.K) * 4);
  simd::BandedPredict4(r.K, r.lo.data(), r.offset.data(), r.values.data(), r.factor.data(), amp.data(), Wt.data(), 4,
                       out.data(), 4);
  for (int k = 0; k < r.K; ++k) {
    for (int c = 0; c < 4; ++c) {
      double acc = 0.0;
      for (size_t i = r.offset[static_cast<size_t>(k)]; i < r.offset[static_cast<size_t>(k) + 1]; ++i) {
        const size_t col = static_cast<size_t>(r.lo[static_cast<size_t>(k)]) + (i - r.offset[static_cast<size_t>(k)]);
        acc += r.values[i] * Wt[col * 4 + c];
      }
      ASSERT_TRUE(SameBits(out[static_cast<size_t>(k) * 4 + c], acc * r.factor[static_cast<size_t>(k)] * amp[static_cast<size_t>(c)]));
    }
  }
}

}  // namespace
}  // namespace revdmp
