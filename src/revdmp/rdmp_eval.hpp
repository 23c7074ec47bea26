// Pieces of RdmpSystem's double evaluations (rdmp.cpp) that the path
// evaluator (rdmp_path.hpp) evaluates with the phase part memoised: one
// definition, so that the two give the same bits. Internal to the library.
#pragma once

#include <Eigen/Core>

#include "revdmp/rdmp.hpp"
#include "revdmp/rdmp_kernel.hpp"

namespace revdmp::rdmp_eval {

/// The phase derivative of the forcing terms, dp_j/ds = c(lambda) A_j (f_j'
/// v w + f_j dv/ds), of every DOF at phase state s into df (D values): z, w
/// from PhaseOfState(s), the gating v and dv/ds (FastGating), and the basis
/// window at z (GaussianBasis::Window: kernels psi on [lo, hi] and their sum;
/// an empty window where the gating is 0); scratch: 2 D values.
void ForcingPhaseDerivative(const RdmpModel& model, double lambda, double z, double w, double v, double dv_ds,
                            const double* psi, int lo, int hi, double sum, double* scratch, double* df);

/// Row 1 + j of the Jacobian (its two nonzeros): d/ds (*d_ds) and d/dy_j
/// (*d_dy) of dy_j/dt, at position y, sigma = (1 + z) / 2 and dp_ds from
/// ForcingPhaseDerivative.
inline void DofJacobian(const RdmpOptions& o, double lambda, const DofAmplitude& a, const DofMap& m, double inv_S,
                        double kappa_alpha, double y, double sigma, double z, double w, double dp_ds, double* d_ds,
                        double* d_dy) {
  const double ybar = rdmp_kernel::DemoFrame(a, m, inv_S, y, sigma);
  const double flip = rdmp_kernel::Flip(o.stabilisation, lambda, ybar, a.y0, a.g, a.amplitude);
  const double dF_dybar = lambda * flip * rdmp_kernel::LdeSlope(kappa_alpha, a, ybar);
  // d/dy: ybar' = 1/S, times the outer S.
  *d_dy = dF_dybar;
  // d/ds: through ybar (goal offset; dsigma/ds = w/2), the forcing, and the offset rate (dw/ds = -2 z w).
  const double dybar_ds = -m.delta * 0.5 * w * inv_S;
  *d_ds = m.S * (dF_dybar * dybar_ds + dp_ds) + m.delta * lambda * o.alpha_z * (-z * w);
}

/// Roots 2 j and 2 j + 1 of DOF j at demonstration-frame position ybar.
inline void DofRoots(const RdmpOptions& o, const DofAmplitude& a, double ybar, double* g0, double* g1) {
  if (o.stabilisation == Stabilisation::kStabilised) {
    // The kinks of (13) and (14): ybar = y0_d and ybar = g_d.
    *g0 = (ybar - a.y0) / a.range;
    *g1 = (ybar - a.g) / a.range;
  } else {
    // Raw LDE: the escape bounds on either side.
    const double mid = 0.5 * (a.y0 + a.g);
    *g0 = (ybar - mid) / a.range + o.escape_bound;
    *g1 = o.escape_bound - (ybar - mid) / a.range;
  }
}

}  // namespace revdmp::rdmp_eval
