// The reversible DMP's right-hand side as a template on the scalar type, so
// that one formula serves execution (double, RdmpSystem::Derivatives) and
// automatic differentiation (ceres::Jet) in the fitting and tuning solvers.
// Equations: rdmp.hpp. The parameters a fit may vary (basis centres and
// widths, weights, alpha_y, alpha_z, m) come as scalars of type T; the
// structure (options, amplitudes, the execution map) is fixed.
#pragma once

#include <cmath>
#include <type_traits>

#include "revdmp/amplitude.hpp"
#include "revdmp/basis.hpp"
#include "revdmp/rdmp.hpp"
#include "revdmp/rdmp_params.hpp"

namespace revdmp::rdmp_kernel {

/// Gating (20) v(z) from w = 1 - z^2 (no cancellation), for w in (0, 1].
template <typename T>
T GatingValue(const T& w, const T& m) {
  using std::expm1;
  using std::log1p;
  using std::pow;
  if (!(w > T(0.0))) return T(0.0);
  const T wc = w > T(1.0) ? T(1.0) : w;
  const T q = -expm1(m * log1p(-wc));
  return pow(q, T(1.0) / (T(2.0) * m));
}

/// The gating as a function of s = atanh z for the chosen support. `s_end`:
/// a double, or a T where a solver varies the phase end (Params::phase_end).
template <typename T, typename S = double>
T PhaseGatingValue(GatingSupport support, const T& s, const S& s_end, const T& m) {
  using std::abs;
  using std::cosh;
  using std::sinh;
  const T c = cosh(s);
  if (support == GatingSupport::kAsymptotic) return GatingValue(T(1.0) / (c * c), m);
  if (!(abs(s) < T(s_end * (1.0 - kPhaseEndTolerance)))) return T(0.0);  // see rdmp.hpp
  const S sh = sinh(s_end);
  // 1 - (z/z1)^2 = sinh(s_end - s) sinh(s_end + s) / (sinh^2 s_end cosh^2 s)
  const T wz = sinh(T(s_end) - s) * sinh(T(s_end) + s) / (T(sh * sh) * c * c);
  return GatingValue(wz, m);
}

/// LDE coefficient kappa (rdmp.hpp).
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

/// xdot = F(x) for state x = [s, y_1..y_D]. `maps`: one DofMap per DOF (the
/// execution start and goal); `phi`: scratch of size N. Allocation-free.
template <typename T>
void Derivatives(const RdmpModel& model, const DofMap* maps, double lambda, const Params<T>& p, const T* x, T* xdot,
                 T* phi) {
  using std::cosh;
  using std::tanh;
  const RdmpOptions& o = model.options;
  const int D = model.dofs();
  const int N = model.basis.size();
  const T s = x[0];
  const T z = tanh(s);
  const T c = cosh(s);
  const T w = T(1.0) / (c * c);  // 1 - z^2 without cancellation
  const T v = p.phase_end ? PhaseGatingValue(o.gating_support, s, *p.phase_end, p.gating_m)
                          : PhaseGatingValue(o.gating_support, s, -model.s_start, p.gating_m);
  NormalisedGaussianWeights(p.centres, p.widths, N, z, phi);
  const bool fwd = lambda >= 0.0 || o.forcing_terms == ForcingTerms::kSingle;
  const T* W = fwd ? p.weights_fwd : p.weights_rev;
  const double cl = o.speed_scales_forcing ? lambda : 1.0;
  const T sigma = T(0.5) * (T(1.0) + z);
  xdot[0] = T(lambda) * p.alpha_z;
  for (int j = 0; j < D; ++j) {
    const DofAmplitude& a = model.amplitude[static_cast<size_t>(j)];
    const DofMap& m = maps[j];
    T f = T(0.0);
    for (int i = 0; i < N; ++i) f += W[j + D * i] * phi[i];
    const T ybar = a.y0 + (x[1 + j] - m.y0 - m.delta * sigma) / m.S;
    const T L = p.alpha_y * Kappa(o.lde_form, a.amplitude, m.S) * (a.g - ybar) * (ybar - a.y0);
    const T F = lambda * Flip(o.stabilisation, lambda, ybar, a.y0, a.g, a.amplitude) * L;
    const T force = cl * f * v * a.amplitude;
    xdot[1 + j] = m.S * (F + force) + m.delta * lambda * p.alpha_z * T(0.5) * w;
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
