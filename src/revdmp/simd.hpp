// Vector kernels of the hot loops (kernel exponentials, the least-squares
// normal matrix) with ONE result whatever the machine: each is written once
// with GCC vector extensions on 4 doubles, using only element-wise IEEE
// operations (no fused multiply-add, no reduction across lanes), compiled
// for the x86-64 baseline (SSE2: two 2-wide operations per vector) and for
// AVX2, and chosen at run time by the CPU. Both compilations give the same
// bits (the element-wise operations are the same; tested), so results do
// not depend on the machine they were computed on, only the speed does
// (docs/formulation.md §7.3).
#pragma once

#include <cstddef>

namespace revdmp {
namespace simd {

/// The instruction set the dispatching kernels use on this machine:
/// "avx2" or "baseline". REVDMP_SIMD=baseline in the environment forces the
/// baseline (to compare; read once).
const char* ActiveIsa();
/// Whether this machine (CPU and OS) can run the AVX2 compilation.
bool Avx2Supported();

/// Bound on the error of ExpNonPositive, in units in the last place of the
/// exact value, on [-700, 0]: the final 1 + t rounds once (1/2 ulp), t =
/// r + r^2 u(r) (|t| < 0.42) carries rounding errors of a few units of its
/// own size (below 1 ulp of a result in [0.70, 1.42]); truncation (< 5e-18)
/// and reduction (< 1e-19) add almost nothing, scaling by 2^k is exact.
constexpr double kExpUlpBound = 1.5;

/// y[i] = exp(x[i]) for x[i] in [-700, 0] (below -700 as -700; NaN gives
/// NaN): x = k ln2 + r, |r| <= ln2 / 2 (Cody-Waite), exp(r) by its Taylor
/// polynomial of degree 13 (truncation < 5e-18 relative; Estrin's scheme:
/// a short dependency chain), scaled by 2^k
/// through the exponent bits. y may alias x. Each element's bits depend on
/// its own x only (not on n, alignment or position).
void ExpNonPositive(const double* x, double* y, int n);

/// G (column-major, leading dimension ld) entries (a + i, a + j) for
/// 0 <= j <= i < W (the lower triangle of a W x W block) += sum over the
/// rows r < kGramRows of X[r * stride + i] * X[r * stride + j], each sum
/// formed in row order from 0 and then added to G. X holds kGramRows rows
/// of stride >= W4 = W rounded up to a multiple of 4 values, zero beyond W.
/// `scratch` holds W4 * W doubles.
constexpr int kGramRows = 16;
void AddGramBlock(const double* X, int stride, int W, int a, double* G, int ld, double* scratch);

/// Banded rows (row k: values[offset[k] .. offset[k + 1]) at columns lo[k],
/// lo[k] + 1, ...; learning.hpp's BandedRows) against 4 columns at once.
/// Right-hand sides, H (N x 4, row stride ldh) += for every row k in order:
/// least squares (lwr = false) (f_k Phi_ki) t_kc, LWR Phi_ki (f_k t_kc),
/// with t (K x 4, row stride ldt). Each column's sums in the order and
/// rounding of a one-column loop.
void BandedRhs4(int K, const int* lo, const size_t* offset, const double* values, const double* factor,
                const double* t, int ldt, bool lwr, double* H, int ldh);
/// Predictions, out (K x 4, row stride ldo) = (sum_i Phi_ki W_ic) f_k a_c for
/// the weights W (N x 4, row stride ldw), each row's sum in column order.
void BandedPredict4(int K, const int* lo, const size_t* offset, const double* values, const double* factor,
                    const double* amplitude4, const double* W, int ldw, double* out, int ldo);

/// The Gaussian kernels of a window from their exponents e[0..m) (all >=
/// emin): psi[i] = exp(emin - e[i]) (ExpNonPositive), 0 where that is below
/// `floor`; returns their sum, formed as four partial sums combined as
/// (s0 + s1) + (s2 + s3): element i enters sum i mod 4, except, when m > 4
/// is not a multiple of 4, the last m mod 4 elements, which enter sums
/// i - (m - 4) (the lanes of a last vector over the final 4 elements); for
/// m < 4 element i enters sum i. psi may alias e.
double WindowKernels(const double* e, int m, double emin, double floor, double* psi);

/// y[i] = ExpNonPositive(x[i]), 0 where that is below `floor` (the kernels
/// of WindowKernels, with its bits, for many windows at once).
void ExpFloored(const double* x, double floor, double* y, int n);

/// The sum WindowKernels returns, of kernels psi[0..m) it has already
/// floored: the same partial sums in the same order (scalar code; for
/// kernels computed by ExpFloored over many windows).
inline double WindowSum(const double* psi, int m) {
  // WindowKernels' lanes: element i in sum i mod 4; when m > 4 is not a
  // multiple of 4 the last vector overlaps the one before and only its new
  // lanes (elements from the last full vector's end on) enter, element i
  // in sum i - (m - 4); for m < 4 element i is sum i.
  double s[4] = {0.0, 0.0, 0.0, 0.0};
  if (m < 4) {
    for (int j = 0; j < m; ++j) s[j] = psi[j];
  } else {
    int i = 0;
    for (; i + 4 <= m; i += 4) {
      s[0] += psi[i];
      s[1] += psi[i + 1];
      s[2] += psi[i + 2];
      s[3] += psi[i + 3];
    }
    for (int j = i; j < m; ++j) s[j - (m - 4)] += psi[j];
  }
  return (s[0] + s[1]) + (s[2] + s[3]);
}

/// y[i] = exp(x[i]) - 1 for x[i] in [-700, 0], without cancellation near 0
/// (the reduction and polynomial of ExpNonPositive; within kExpm1UlpBound).
void Expm1NonPositive(const double* x, double* y, int n);
/// Bound on Expm1NonPositive's error in ulps of the exact value: k = 0 is
/// the polynomial alone (about 1 ulp, as the exponential); otherwise
/// (2^k - 1) + 2^k e rounds once more and, for k = -1, e's error counts up
/// to 0.71 of a result ulp.
constexpr double kExpm1UlpBound = 2.0;

/// y[i] = x[i]^p = exp(p log x[i]) for x[i] > 0 finite with |p log x[i]| <=
/// 700: log by fdlibm's reduction and minimax polynomial, the exponential of
/// ExpNonPositive. The error relative to the exact power is within
/// (kExpUlpBound + 1 + 2 |p log x|) ulps: the logarithm's rounding (<= 1 ulp
/// of |log x|) becomes p |log x| ulps of the result through the
/// exponential, plus the rounding of p log x. (glibc's pow is correctly
/// rounded; this is the price of 4 at a time.)
void PowPositive(const double* x, double p, double* y, int n);

/// e[i] = h[i] (q - c[i])^2 for i < m (m >= 1); returns the smallest (for
/// inputs without NaN, which any order of comparison finds alike).
double KernelExponents(const double* c, const double* h, double q, int m, double* e);

namespace detail {
// The two compilations, for the tests (the AVX2 one only where supported).
void ExpNonPositiveBaseline(const double* x, double* y, int n);
void ExpNonPositiveAvx2(const double* x, double* y, int n);
void AddGramBlockBaseline(const double* X, int stride, int W, int a, double* G, int ld, double* scratch);
void AddGramBlockAvx2(const double* X, int stride, int W, int a, double* G, int ld, double* scratch);
void Expm1NonPositiveBaseline(const double* x, double* y, int n);
void Expm1NonPositiveAvx2(const double* x, double* y, int n);
void PowPositiveBaseline(const double* x, double p, double* y, int n);
void PowPositiveAvx2(const double* x, double p, double* y, int n);
void ExpFlooredBaseline(const double* x, double floor, double* y, int n);
void ExpFlooredAvx2(const double* x, double floor, double* y, int n);
double KernelExponentsBaseline(const double* c, const double* h, double q, int m, double* e);
double KernelExponentsAvx2(const double* c, const double* h, double q, int m, double* e);
double WindowKernelsBaseline(const double* e, int m, double emin, double floor, double* psi);
double WindowKernelsAvx2(const double* e, int m, double emin, double floor, double* psi);
void BandedRhs4Baseline(int K, const int* lo, const size_t* offset, const double* values, const double* factor,
                        const double* t, int ldt, bool lwr, double* H, int ldh);
void BandedRhs4Avx2(int K, const int* lo, const size_t* offset, const double* values, const double* factor,
                    const double* t, int ldt, bool lwr, double* H, int ldh);
void BandedPredict4Baseline(int K, const int* lo, const size_t* offset, const double* values, const double* factor,
                            const double* amplitude4, const double* W, int ldw, double* out, int ldo);
void BandedPredict4Avx2(int K, const int* lo, const size_t* offset, const double* values, const double* factor,
                        const double* amplitude4, const double* W, int ldw, double* out, int ldo);
}  // namespace detail

}  // namespace simd
}  // namespace revdmp
