// Vector kernels, compiled twice (baseline and AVX2) from one body. See
// simd.hpp. This file is compiled with -ffp-contract=off (CMakeLists.txt):
// a fused multiply-add would round differently from the baseline.
#include "revdmp/simd.hpp"

#include <cstdlib>
#include <limits>
#include <cstring>

#pragma GCC diagnostic ignored "-Wpsabi"  // 32-byte vectors in always-inline helpers only

namespace revdmp {
namespace simd {
namespace {

typedef double v4d __attribute__((vector_size(32)));
typedef long long v4i __attribute__((vector_size(32)));

#define REVDMP_INLINE inline __attribute__((always_inline))

REVDMP_INLINE v4d Load(const double* p) {
  v4d v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
REVDMP_INLINE void Store(double* p, v4d v) { std::memcpy(p, &v, sizeof v); }

/// The reduction shared by Exp4 and Expm14, for x in [-700, 0] (clamped;
/// NaN stays NaN): x = k ln2 + r, |r| <= ln2 / 2 (Cody-Waite); returns
/// expm1(r) = r + r^2 u(r), u = 1/2 + r/6 + ... + r^11/13! by Estrin's scheme
/// (pairs, then r^2, r^4, r^8: a dependency chain of 5 multiply-adds instead
/// of Horner's 12); *t holds k in its low bits, *k is k.
REVDMP_INLINE v4d ReducedExpm1(v4d* x, v4d* t, v4d* k) {
  const v4d lo = {-700.0, -700.0, -700.0, -700.0};
  *x = *x < lo ? lo : *x;                            // NaN compares false: stays NaN
  constexpr double kShift = 0x1.8p52;                // adding it rounds to an integer
  constexpr double kLog2e = 1.4426950408889634;
  constexpr double kLn2Hi = 6.93147180369123816490e-01;  // 32 trailing zero bits: k kLn2Hi exact
  constexpr double kLn2Lo = 1.90821492927058770002e-10;
  *t = *x * kLog2e + kShift;                         // low bits: k = round(x / ln2)
  *k = *t - kShift;
  const v4d r = (*x - *k * kLn2Hi) - *k * kLn2Lo;    // |r| <= ln2 / 2 (+ rounding)
  const v4d r2 = r * r, r4 = r2 * r2, r8 = r4 * r4;
  const v4d q0 = 0.5 + r * (1.0 / 6.0), q1 = 1.0 / 24.0 + r * (1.0 / 120.0);
  const v4d q2 = 1.0 / 720.0 + r * (1.0 / 5040.0), q3 = 1.0 / 40320.0 + r * (1.0 / 362880.0);
  const v4d q4 = 1.0 / 3628800.0 + r * (1.0 / 39916800.0), q5 = 1.0 / 479001600.0 + r * (1.0 / 6227020800.0);
  const v4d u = ((q0 + r2 * q1) + r4 * (q2 + r2 * q3)) + r8 * (q4 + r2 * q5);
  return r + r2 * u;
}

/// exp(x) for x in [-700, 0]; see ExpNonPositive. 1 + expm1(r), the 1 added
/// last (the rest is < 0.42 in magnitude: its rounding errors count less
/// than one half-ulp of p), then 2^k p through the exponent field (k >=
/// -1010: no subnormal).
REVDMP_INLINE v4d Exp4(v4d x) {
  v4d t, k;
  const v4d p = 1.0 + ReducedExpm1(&x, &t, &k);      // in [0.70, 1.42]
  const v4d y = (v4d)((v4i)p + ((v4i)t << 52));
  return x == x ? y : x;                             // NaN in, NaN out
}

/// exp(x) - 1 for x in [-700, 0] without cancellation: e = expm1(r); k = 0:
/// e; else (2^k - 1) + 2^k e (2^k - 1 exact for k >= -53, 2^k e exact).
REVDMP_INLINE v4d Expm14(v4d x) {
  v4d t, k;
  const v4d e = ReducedExpm1(&x, &t, &k);
  const v4d one = {1.0, 1.0, 1.0, 1.0};
  const v4d scale = (v4d)((v4i)one + ((v4i)t << 52));  // 2^k
  const v4d y = k == 0.0 ? e : (scale - 1.0) + scale * e;
  return x == x ? y : x;
}

/// log(x) for x > 0 finite (subnormals scaled first): x = 2^k m, m in
/// [sqrt(1/2), sqrt(2)), f = m - 1 (exact), s = f / (2 + f), log m = f -
/// f^2/2 + s (f^2/2 + R(s^2)) with fdlibm's minimax R (e_log.c, error <
/// 2^-58.45), log x = k ln2_hi - ((f^2/2 - (s (f^2/2 + R) + k ln2_lo)) - f).
REVDMP_INLINE v4d Log4(v4d x) {
  const v4d tiny = {0x1p-1022, 0x1p-1022, 0x1p-1022, 0x1p-1022};
  const v4i small = x < tiny;
  x = small ? x * 0x1p54 : x;
  const v4i bits = (v4i)x;
  v4i ki = (bits >> 52) - 1023 - (small & 54);
  const v4i mant = (bits & 0x000fffffffffffffLL) | 0x3ff0000000000000LL;  // m in [1, 2)
  v4d m = (v4d)mant;
  const v4i big = m > 1.4142135623730951;
  m = big ? m * 0.5 : m;
  ki = ki - big;  // big is -1 where true
  constexpr double kMagic = 0x1.8p52;  // k as a double: bits of kMagic + k, minus kMagic
  const v4d kd = (v4d)((v4i)(v4d{kMagic, kMagic, kMagic, kMagic}) + ki) - kMagic;
  const v4d f = m - 1.0;
  const v4d s = f / (2.0 + f);
  const v4d z = s * s, w = z * z;
  const v4d t1 = w * (3.999999999940941908e-01 + w * (2.222219843214978396e-01 + w * 1.531383769920937332e-01));
  const v4d t2 = z * (6.666666666666735130e-01 +
                      w * (2.857142874366239149e-01 + w * (1.818357216161805012e-01 + w * 1.479819860511658591e-01)));
  const v4d R = t2 + t1;
  const v4d hfsq = 0.5 * f * f;
  return kd * 6.93147180369123816490e-01 - ((hfsq - (s * (hfsq + R) + kd * 1.90821492927058770002e-10)) - f);
}

/// Column j of a Gram block from chunk c0 on, NC chunks of 4 entries: each
/// row's X[r][j] broadcast once for all chunks; every entry's sum in row
/// order.
template <int NC>
REVDMP_INLINE void GramColumn(const double* X, int stride, int j, int c0, double* out) {
  v4d acc[NC];
  for (int t = 0; t < NC; ++t) acc[t] = v4d{0.0, 0.0, 0.0, 0.0};
  for (int r = 0; r < kGramRows; ++r) {
    const double* row = X + r * stride;
    const double b = row[j];
    for (int t = 0; t < NC; ++t) acc[t] += Load(row + c0 + 4 * t) * b;
  }
  for (int t = 0; t < NC; ++t) Store(out + 4 * t, acc[t]);
}

/// Applies F::Apply (always inlined: a lambda's call operator would not be
/// compiled for the caller's instruction set) to n elements in vectors of 4
/// (a last vector overlapping the one before, loaded before anything is
/// stored: y may alias x).
template <typename F>
REVDMP_INLINE void MapBody(const double* x, double* y, int n, double p) {
  if (n <= 0) return;
  if (n < 4) {
    double buf[4] = {x[0], n > 1 ? x[1] : x[0], n > 2 ? x[2] : x[0], x[0]};
    Store(buf, F::Apply(Load(buf), p));
    for (int j = 0; j < n; ++j) y[j] = buf[j];
    return;
  }
  const v4d tail = Load(x + n - 4);
  int i = 0;
  for (; i + 4 <= n; i += 4) Store(y + i, F::Apply(Load(x + i), p));
  if (i < n) Store(y + n - 4, F::Apply(tail, p));
}

struct ExpOp {
  static REVDMP_INLINE v4d Apply(v4d v, double) { return Exp4(v); }
};
struct Expm1Op {
  static REVDMP_INLINE v4d Apply(v4d v, double) { return Expm14(v); }
};
struct ExpFlooredOp {
  static REVDMP_INLINE v4d Apply(v4d v, double floor) {
    const v4d p = Exp4(v);
    return p < floor ? v4d{0.0, 0.0, 0.0, 0.0} : p;  // as WindowBody
  }
};
struct PowOp {
  static REVDMP_INLINE v4d Apply(v4d v, double p) { return Exp4(Log4(v) * p); }
};

REVDMP_INLINE void ExpBody(const double* x, double* y, int n) { MapBody<ExpOp>(x, y, n, 0.0); }
REVDMP_INLINE void Expm1Body(const double* x, double* y, int n) { MapBody<Expm1Op>(x, y, n, 0.0); }
REVDMP_INLINE void PowBody(const double* x, double p, double* y, int n) { MapBody<PowOp>(x, y, n, p); }

REVDMP_INLINE void GramBody(const double* X, int stride, int W, int a, double* G, int ld, double* Gb) {
  const int W4 = (W + 3) & ~3;
  for (int j = 0; j < W; ++j) {
    int c = j & ~3, chunks = (W4 - c) >> 2;
    double* out = Gb + j * W4;
    for (; chunks >= 4; chunks -= 4, c += 16) GramColumn<4>(X, stride, j, c, out + c);
    switch (chunks) {
      case 3: GramColumn<3>(X, stride, j, c, out + c); break;
      case 2: GramColumn<2>(X, stride, j, c, out + c); break;
      case 1: GramColumn<1>(X, stride, j, c, out + c); break;
      default: break;
    }
  }
  for (int j = 0; j < W; ++j) {
    double* g = G + static_cast<long>(a + j) * ld + a;
    const double* b = Gb + j * W4;
    for (int i = j; i < W; ++i) g[i] += b[i];
  }
}

REVDMP_INLINE double WindowBody(const double* e, int m, double emin, double floor, double* psi) {
  const v4d zero = {0.0, 0.0, 0.0, 0.0};
  v4d sum = zero;
  if (m < 4) {
    double buf[4] = {0.0, 0.0, 0.0, 0.0};  // the missing lanes: exp(0) = 1, then dropped
    for (int j = 0; j < m; ++j) buf[j] = emin - e[j];
    v4d p = Exp4(Load(buf));
    p = p < floor ? zero : p;
    Store(buf, p);
    for (int j = 0; j < m; ++j) psi[j] = buf[j];
    for (int j = m; j < 4; ++j) buf[j] = 0.0;
    sum = Load(buf);
  } else {
    const v4d tail = Load(e + m - 4);  // before anything is stored: psi may alias e
    int i = 0;
    for (; i + 4 <= m; i += 4) {
      v4d p = Exp4(emin - Load(e + i));
      p = p < floor ? zero : p;
      Store(psi + i, p);
      sum += p;
    }
    if (i < m) {  // the last vector overlaps the one before: its new lanes only enter the sum
      v4d p = Exp4(emin - tail);
      p = p < floor ? zero : p;
      Store(psi + m - 4, p);
      const v4d lane = {0.0, 1.0, 2.0, 3.0};
      sum += lane >= static_cast<double>(4 - (m - i)) ? p : zero;
    }
  }
  return (sum[0] + sum[1]) + (sum[2] + sum[3]);
}

REVDMP_INLINE double ExponentsBody(const double* c, const double* h, double q, int m, double* e) {
  if (m < 4) {
    double emin = std::numeric_limits<double>::infinity();
    for (int i = 0; i < m; ++i) {
      const double d = q - c[i];
      e[i] = h[i] * (d * d);
      emin = e[i] < emin ? e[i] : emin;
    }
    return emin;
  }
  const double inf = std::numeric_limits<double>::infinity();
  v4d vmin = {inf, inf, inf, inf};
  // The last vector may overlap the one before (the same values again).
  for (int i = 0;; i += 4) {
    if (i + 4 > m) i = m - 4;
    const v4d d = q - Load(c + i);
    const v4d v = Load(h + i) * (d * d);
    Store(e + i, v);
    vmin = v < vmin ? v : vmin;
    if (i + 4 >= m) break;
  }
  const double m01 = vmin[0] < vmin[1] ? vmin[0] : vmin[1], m23 = vmin[2] < vmin[3] ? vmin[2] : vmin[3];
  return m01 < m23 ? m01 : m23;
}

REVDMP_INLINE void RhsBody(int K, const int* lo, const size_t* offset, const double* values, const double* factor,
                           const double* t, int ldt, bool lwr, double* H, int ldh) {
  for (int k = 0; k < K; ++k) {
    const size_t begin = offset[k], end = offset[k + 1];
    if (begin == end) continue;
    const double fk = factor[k];
    const v4d tk = lwr ? fk * Load(t + static_cast<size_t>(k) * ldt) : Load(t + static_cast<size_t>(k) * ldt);
    double* h = H + static_cast<size_t>(lo[k]) * ldh;
    for (size_t i = begin; i < end; ++i, h += ldh) {
      const double b = lwr ? values[i] : fk * values[i];
      Store(h, Load(h) + b * tk);
    }
  }
}

REVDMP_INLINE void PredictBody(int K, const int* lo, const size_t* offset, const double* values, const double* factor,
                               const double* amplitude4, const double* W, int ldw, double* out, int ldo) {
  const v4d amp = Load(amplitude4);
  for (int k = 0; k < K; ++k) {
    v4d acc = {0.0, 0.0, 0.0, 0.0};
    const double* w = W + static_cast<size_t>(lo[k]) * ldw;
    for (size_t i = offset[k]; i < offset[k + 1]; ++i, w += ldw) acc += values[i] * Load(w);
    Store(out + static_cast<size_t>(k) * ldo, acc * factor[k] * amp);
  }
}

}  // namespace

namespace detail {

// Both compilations of every kernel from the bodies above.
#define REVDMP_SIMD_VARIANTS(SUFFIX, ATTR)                                                                          \
  ATTR void ExpNonPositive##SUFFIX(const double* x, double* y, int n) { ExpBody(x, y, n); }                        \
  ATTR void AddGramBlock##SUFFIX(const double* X, int stride, int W, int a, double* G, int ld, double* scratch) {  \
    GramBody(X, stride, W, a, G, ld, scratch);                                                                     \
  }                                                                                                                \
  ATTR void Expm1NonPositive##SUFFIX(const double* x, double* y, int n) { Expm1Body(x, y, n); }                   \
  ATTR void PowPositive##SUFFIX(const double* x, double p, double* y, int n) { PowBody(x, p, y, n); }             \
  ATTR void ExpFloored##SUFFIX(const double* x, double floor, double* y, int n) {                                  \
    MapBody<ExpFlooredOp>(x, y, n, floor);                                                                         \
  }                                                                                                                \
  ATTR double KernelExponents##SUFFIX(const double* c, const double* h, double q, int m, double* e) {              \
    return ExponentsBody(c, h, q, m, e);                                                                           \
  }                                                                                                                \
  ATTR double WindowKernels##SUFFIX(const double* e, int m, double emin, double floor, double* psi) {              \
    return WindowBody(e, m, emin, floor, psi);                                                                     \
  }                                                                                                                \
  ATTR void BandedRhs4##SUFFIX(int K, const int* lo, const size_t* offset, const double* values,                   \
                               const double* factor, const double* t, int ldt, bool lwr, double* H, int ldh) {     \
    RhsBody(K, lo, offset, values, factor, t, ldt, lwr, H, ldh);                                                   \
  }                                                                                                                \
  ATTR void BandedPredict4##SUFFIX(int K, const int* lo, const size_t* offset, const double* values,               \
                                   const double* factor, const double* amplitude4, const double* W, int ldw,       \
                                   double* out, int ldo) {                                                         \
    PredictBody(K, lo, offset, values, factor, amplitude4, W, ldw, out, ldo);                                      \
  }

REVDMP_SIMD_VARIANTS(Baseline, )
#if defined(__x86_64__) && defined(__GNUC__)
REVDMP_SIMD_VARIANTS(Avx2, __attribute__((target("avx2"))))
#else
REVDMP_SIMD_VARIANTS(Avx2, )  // never chosen: Avx2Supported() is false
#endif
#undef REVDMP_SIMD_VARIANTS

}  // namespace detail

namespace {

struct Dispatch {
  bool avx2;
  decltype(&detail::ExpNonPositiveBaseline) exp;
  decltype(&detail::AddGramBlockBaseline) gram;
  decltype(&detail::Expm1NonPositiveBaseline) expm1;
  decltype(&detail::PowPositiveBaseline) pow;
  decltype(&detail::KernelExponentsBaseline) exponents;
  decltype(&detail::WindowKernelsBaseline) window;
  decltype(&detail::BandedRhs4Baseline) rhs;
  decltype(&detail::BandedPredict4Baseline) predict;
  decltype(&detail::ExpFlooredBaseline) exp_floored;
};

const Dispatch& Active() {
  static const Dispatch d = [] {
    const char* force = std::getenv("REVDMP_SIMD");
    const bool avx2 = Avx2Supported() && !(force && std::strcmp(force, "baseline") == 0);
    using namespace detail;
    return avx2 ? Dispatch{true, ExpNonPositiveAvx2, AddGramBlockAvx2, Expm1NonPositiveAvx2, PowPositiveAvx2,
                           KernelExponentsAvx2, WindowKernelsAvx2, BandedRhs4Avx2, BandedPredict4Avx2, ExpFlooredAvx2}
                : Dispatch{false, ExpNonPositiveBaseline, AddGramBlockBaseline, Expm1NonPositiveBaseline,
                           PowPositiveBaseline, KernelExponentsBaseline, WindowKernelsBaseline, BandedRhs4Baseline,
                           BandedPredict4Baseline, ExpFlooredBaseline};
  }();
  return d;
}

}  // namespace

bool Avx2Supported() {
#if defined(__x86_64__) && defined(__GNUC__)
  return __builtin_cpu_supports("avx2");
#else
  return false;
#endif
}

const char* ActiveIsa() { return Active().avx2 ? "avx2" : "baseline"; }

void ExpNonPositive(const double* x, double* y, int n) { Active().exp(x, y, n); }

void AddGramBlock(const double* X, int stride, int W, int a, double* G, int ld, double* scratch) {
  Active().gram(X, stride, W, a, G, ld, scratch);
}

double KernelExponents(const double* c, const double* h, double q, int m, double* e) {
  return Active().exponents(c, h, q, m, e);
}

void ExpFloored(const double* x, double floor, double* y, int n) { Active().exp_floored(x, floor, y, n); }

void Expm1NonPositive(const double* x, double* y, int n) { Active().expm1(x, y, n); }

void PowPositive(const double* x, double p, double* y, int n) { Active().pow(x, p, y, n); }

double WindowKernels(const double* e, int m, double emin, double floor, double* psi) {
  return Active().window(e, m, emin, floor, psi);
}

void BandedRhs4(int K, const int* lo, const size_t* offset, const double* values, const double* factor,
                const double* t, int ldt, bool lwr, double* H, int ldh) {
  Active().rhs(K, lo, offset, values, factor, t, ldt, lwr, H, ldh);
}

void BandedPredict4(int K, const int* lo, const size_t* offset, const double* values, const double* factor,
                    const double* amplitude4, const double* W, int ldw, double* out, int ldo) {
  Active().predict(K, lo, offset, values, factor, amplitude4, W, ldw, out, ldo);
}

}  // namespace simd
}  // namespace revdmp
