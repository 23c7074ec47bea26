// A reversible-DMP rollout templated on the scalar type: classic RK4 over
// rdmp_kernel::Derivatives, landing exactly on requested output times. With
// T = ceres::Jet this differentiates the integrated trajectory with respect
// to the kernel's parameters (weights, centres, widths, alpha_y, alpha_z, m)
// — the derivative of the discrete integrator, exact to round-off.
#pragma once

#include <cmath>
#include <stdexcept>
#include <vector>

#include "revdmp/rdmp_kernel.hpp"

namespace revdmp::rdmp_kernel {

/// Scratch for RolloutRk4, sized once.
template <typename T>
struct Rk4Scratch {
  std::vector<T> x, k1, k2, k3, k4, tmp, phi;
  void Resize(int n, int N) {
    x.resize(static_cast<size_t>(n));
    k1.resize(static_cast<size_t>(n));
    k2.resize(static_cast<size_t>(n));
    k3.resize(static_cast<size_t>(n));
    k4.resize(static_cast<size_t>(n));
    tmp.resize(static_cast<size_t>(n));
    phi.resize(static_cast<size_t>(N));
  }
};

/// Integrates from state x0 (size 1 + D, [s, y]) at t = 0 with constant
/// speed `lambda`, writing the positions at `times` (increasing, >= 0) into
/// y_out (times.size() x D, row-major: y_out[k * D + j]). Each interval is
/// split into the fewest equal RK4 steps no longer than max_step.
template <typename T>
void RolloutRk4(const RdmpModel& model, const DofMap* maps, double lambda, const Params<T>& p, const T* x0,
                const std::vector<double>& times, double max_step, T* y_out, Rk4Scratch<T>* scratch) {
  if (!(max_step > 0.0)) throw std::invalid_argument("RolloutRk4: max_step must be > 0");
  const int D = model.dofs();
  const int n = 1 + D;
  Rk4Scratch<T>& w = *scratch;
  w.Resize(n, model.basis.size());
  for (int i = 0; i < n; ++i) w.x[static_cast<size_t>(i)] = x0[i];
  double t = 0.0;
  for (size_t k = 0; k < times.size(); ++k) {
    const double span = times[k] - t;
    if (span < 0.0) throw std::invalid_argument("RolloutRk4: times must increase");
    if (span > 0.0) {
      const long steps = std::max(1L, static_cast<long>(std::ceil(span / max_step * (1.0 - 1e-12))));
      const double h = span / static_cast<double>(steps);
      for (long s = 0; s < steps; ++s) {
        Derivatives(model, maps, lambda, p, w.x.data(), w.k1.data(), w.phi.data());
        for (int i = 0; i < n; ++i) w.tmp[i] = w.x[i] + (0.5 * h) * w.k1[i];
        Derivatives(model, maps, lambda, p, w.tmp.data(), w.k2.data(), w.phi.data());
        for (int i = 0; i < n; ++i) w.tmp[i] = w.x[i] + (0.5 * h) * w.k2[i];
        Derivatives(model, maps, lambda, p, w.tmp.data(), w.k3.data(), w.phi.data());
        for (int i = 0; i < n; ++i) w.tmp[i] = w.x[i] + h * w.k3[i];
        Derivatives(model, maps, lambda, p, w.tmp.data(), w.k4.data(), w.phi.data());
        for (int i = 0; i < n; ++i) w.x[i] += (h / 6.0) * (w.k1[i] + 2.0 * w.k2[i] + 2.0 * w.k3[i] + w.k4[i]);
      }
      t = times[k];
    }
    for (int j = 0; j < D; ++j) y_out[k * static_cast<size_t>(D) + static_cast<size_t>(j)] = w.x[static_cast<size_t>(1 + j)];
  }
}

}  // namespace revdmp::rdmp_kernel
