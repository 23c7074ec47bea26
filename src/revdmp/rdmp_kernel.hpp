// The reversible DMP's equations (docs/formulation.md §3), each defined once,
// templated on the scalar type: execution (double: RdmpSystem, PoseSystem,
// learning) and automatic differentiation (ceres::Jet: the fitting and tuning
// solvers) call these functions; RdmpSystem::Derivatives only adds caching and
// the basis window around them. The parameters a fit may vary (basis centres
// and widths, weights, alpha_y, alpha_z, m) come as scalars of type T; the
// structure (options, amplitudes, the execution map) is fixed.
#pragma once

#include <cmath>
#include <type_traits>

#include "revdmp/amplitude.hpp"
#include "revdmp/basis.hpp"
#include "revdmp/rdmp.hpp"
#include "revdmp/rdmp_params.hpp"

namespace revdmp::rdmp_kernel {

// --- Gating (20): v = (1 - |zeta|^(2m))^(1/(2m)), zeta = z / z_end -----------

/// Below this w_z the phase-end argument is computed from sinh(s_end - |s|):
/// (z_end - |z|) loses the relative accuracy of w_z there (its absolute error
/// ~1e-16 is 1e-12 of w_z = 1e-4), which the gating's cusp
/// (s_end - |s|)^(1/(2m)) carries into v and the finite differences of the
/// tuning program saw.
constexpr double kGatingArgumentSinhBelow = 1e-4;

/// The gating's argument w_z = 1 - zeta^2: w = 1 - z^2 for the asymptotic
/// support, (z_end - |z|)(z_end + |z|) / z_end^2 for the phase-end one, or
/// near its end the same as sinh(s_end - |s|) sinh(s_end + |s|) w / sinh^2 s_end.
/// false where the gating is 0 (outside the phase-end support,
/// kPhaseEndTolerance).
template <typename T, typename S>
bool GatingArgument(const BasicGatingEnd<S>& e, const T& s, const T& z, const T& w, T* wz) {
  using std::sinh;
  if (e.asymptotic) {
    *wz = w;
    return true;
  }
  const T as = s < T(0.0) ? -s : s;
  if (!(as < T(e.s_end * (1.0 - kPhaseEndTolerance)))) return false;
  const T az = z < T(0.0) ? -z : z;
  *wz = (T(e.z_end) - az) * (T(e.z_end) + az) * T(e.inv_z_end_sq);
  if (*wz < T(kGatingArgumentSinhBelow)) *wz = sinh(T(e.s_end) - as) * sinh(T(e.s_end) + as) * w * T(e.inv_sinh_end_sq);
  return true;
}

/// q = 1 - (1 - w_z)^m = 1 - |zeta|^(2m), so that v = q^(1/(2m)); 0 where the
/// gating is 0. For an integer m given as a constant (integer_m > 0),
/// q = w_z sum_{k<m} (1 - w_z)^k (no cancellation, no logarithm); otherwise
/// -expm1(m log1p(-w_z)) (m may be a variable of differentiation).
template <typename T, typename M>
T GatingBase(const T& wz, const M& m, int integer_m) {
  using std::expm1;
  using std::log1p;
  if (!(wz > T(0.0))) return T(0.0);
  const T wc = wz > T(1.0) ? T(1.0) : wz;  // rounding; 1 - zeta^2 <= 1
  if (integer_m > 0) {
    const T u = T(1.0) - wc;
    T sum = T(1.0);
    for (int k = 1; k < integer_m; ++k) sum = T(1.0) + u * sum;
    return wc * sum;
  }
  return -expm1(m * log1p(-wc));
}

/// m as the integer the base's finite sum uses (1..16), or 0.
inline int IntegerExponent(double m) {
  return m >= 1.0 && m <= 16.0 && m == std::round(m) ? static_cast<int>(m) : 0;
}

/// v = q^(1/(2m)) from the base q.
template <typename T, typename M>
T GatingFromBase(const T& q, const M& m) {
  using std::pow;
  return q > T(0.0) ? pow(q, M(1.0) / (M(2.0) * m)) : T(0.0);
}

/// dv/ds from v, q and the phase (w = 1 - z^2 = dz/ds): with
/// dq/dw_z = m |zeta|^(2m - 2), dw_z/ds = -2 z w / z_end^2,
///   dv/ds = -v z w |zeta|^(2m-2) / (q z_end^2),
/// 0 where the gating is 0 and at z = 0 (for m < 1/2 the one-sided
/// derivatives there are infinite; the kink is a root of no system).
/// integer_m: IntegerExponent(m) (the power by products), or 0.
inline double GatingDerivative(double v, double q, double z, double w, double m, int integer_m, double inv_z_end_sq) {
  if (!(q > 0.0) || z == 0.0) return 0.0;
  const double zeta_sq = z * z * inv_z_end_sq;
  double p = 1.0;
  if (integer_m > 0) {
    for (int k = 1; k < integer_m; ++k) p *= zeta_sq;
  } else {
    p = std::pow(zeta_sq, m - 1.0);
  }
  return -v * z * w * p * inv_z_end_sq / q;
}

/// The gating at phase state s (z, w from PhaseOfState(s)) for the options'
/// support, with m of type T (as a constant integer exponent for T = double).
template <typename T, typename S>
T GatingAt(const BasicGatingEnd<S>& e, const T& s, const T& z, const T& w, const T& m) {
  int im = 0;
  if constexpr (std::is_same_v<T, double>) im = IntegerExponent(m);
  T wz;
  if (!GatingArgument(e, s, z, w, &wz)) return T(0.0);
  return GatingFromBase(GatingBase(wz, m, im), m);
}

/// The gating at phase state s.
template <typename T>
T PhaseGatingValue(GatingSupport support, const T& s, double s_end, const T& m) {
  T z, w;
  PhaseOfState(s, &z, &w);
  return GatingAt(MakeGatingEnd(support, s_end), s, z, w, m);
}

// --- Transformation system (10), (13)-(15), (17), (19), (21) ------------------

/// LDE coefficient kappa (option A; rdmp.hpp).
inline double Kappa(LdeForm form, double amplitude, double S) {
  return form == LdeForm::kNormalised ? 1.0 / amplitude : S / std::abs(amplitude);
}

/// Sign flip of the stabilised LDE (13)-(15): +1 inside the stable region.
template <typename T>
double Flip(Stabilisation st, double lambda, const T& ybar, double y0, double g, double amplitude) {
  if (st == Stabilisation::kRaw) return 1.0;
  const double sa = amplitude < 0.0 ? -1.0 : 1.0;
  if (lambda >= 0.0) return (ybar - y0) * sa >= T(0.0) ? 1.0 : -1.0;
  return (ybar - g) * sa <= T(0.0) ? 1.0 : -1.0;
}

/// The demonstration-frame position ybar = y0_d + (y - y0 - Delta sigma) / S
/// of an executed position y (amplitude.hpp), sigma = (1 + z) / 2.
template <typename T>
T DemoFrame(const DofAmplitude& a, const DofMap& m, double inv_S, const T& y, const T& sigma) {
  return a.y0 + (y - m.y0 - m.delta * sigma) * inv_S;
}

/// The LDE term (10): L = alpha_y kappa (g_d - ybar)(ybar - y0_d), with
/// kappa_alpha = alpha_y kappa.
template <typename T, typename K>
T Lde(const K& kappa_alpha, const DofAmplitude& a, const T& ybar) {
  return kappa_alpha * (a.g - ybar) * (ybar - a.y0);
}

/// dL/dybar.
template <typename T, typename K>
T LdeSlope(const K& kappa_alpha, const DofAmplitude& a, const T& ybar) {
  return kappa_alpha * (a.g + a.y0 - 2.0 * ybar);
}

/// dy/dt of one DOF: S (lambda phi L(ybar) + p) + Delta offset_rate, with the
/// forcing term p = c(lambda) f_dir(z) v(z) A_d (17), (19), (21) and
/// offset_rate = lambda alpha_z (1 - z^2) / 2 = d/dt sigma.
template <typename T, typename K>
T DofRate(Stabilisation st, double lambda, const DofAmplitude& a, const DofMap& m, double inv_S, const K& kappa_alpha,
          const T& y, const T& sigma, const T& p, const T& offset_rate) {
  const T ybar = DemoFrame(a, m, inv_S, y, sigma);
  const T F = lambda * Flip(st, lambda, ybar, a.y0, a.g, a.amplitude) * Lde(kappa_alpha, a, ybar);
  return m.S * (F + p) + m.delta * offset_rate;
}

/// xdot = F(x) for state x = [s, y_1..y_D]. `maps`: one DofMap per DOF (the
/// execution start and goal); `phi`: scratch of size N. Allocation-free.
template <typename T>
void Derivatives(const RdmpModel& model, const DofMap* maps, double lambda, const Params<T>& p, const T* x, T* xdot,
                 T* phi) {
  const RdmpOptions& o = model.options;
  const int D = model.dofs();
  const int N = model.basis.size();
  const T s = x[0];
  T z, w;
  PhaseOfState(s, &z, &w);
  const T v = p.phase_end ? GatingAt(MakeGatingEnd(o.gating_support, *p.phase_end), s, z, w, p.gating_m)
                          : GatingAt(MakeGatingEnd(o.gating_support, -model.s_start), s, z, w, p.gating_m);
  NormalisedGaussianWeights(p.centres, p.widths, N, z, phi);
  const bool fwd = lambda >= 0.0 || o.forcing_terms == ForcingTerms::kSingle;
  const T* W = fwd ? p.weights_fwd : p.weights_rev;
  const double cl = o.speed_scales_forcing ? lambda : 1.0;
  const T sigma = T(0.5) * (T(1.0) + z);
  const T offset_rate = lambda * p.alpha_z * T(0.5) * w;
  xdot[0] = T(lambda) * p.alpha_z;
  for (int j = 0; j < D; ++j) {
    const DofAmplitude& a = model.amplitude[static_cast<size_t>(j)];
    const DofMap& m = maps[j];
    T f = T(0.0);
    for (int i = 0; i < N; ++i) f += W[j + D * i] * phi[i];
    const T kappa_alpha = p.alpha_y * Kappa(o.lde_form, a.amplitude, m.S);
    xdot[1 + j] = DofRate(o.stabilisation, lambda, a, m, 1.0 / m.S, kappa_alpha, x[1 + j], sigma,
                          T(cl * (f * v * a.amplitude)), offset_rate);
  }
}

/// Params viewing the model's own values (T = double).
inline Params<double> ModelParams(const RdmpModel& m) {
  Params<double> p;
  p.centres = m.basis.centres().data();
  p.widths = m.basis.widths().data();
  p.weights_fwd = m.w_fwd.data();
  p.weights_rev = m.w_rev.data();
  p.alpha_y = m.options.alpha_y;
  p.alpha_z = m.options.alpha_z;
  p.gating_m = m.options.gating_m;
  return p;
}

}  // namespace revdmp::rdmp_kernel
