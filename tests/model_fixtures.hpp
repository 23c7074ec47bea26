// Synthetic demonstrations and small helpers shared by the model tests.
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include "revdmp/workflow/rollout.hpp"
#include "revdmp/demonstration.hpp"

namespace revdmp::testing {

inline double MinJerk(double u) {
  u = std::min(1.0, std::max(0.0, u));
  return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
}

/// Samples f(t) (returning one value per DOF) at K uniform times on [0, T].
template <typename F>
Demonstration SampleDemo(const std::vector<std::string>& names, double T, int K, F f) {
  Demonstration d;
  d.dof_names = names;
  d.source = "synthetic";
  d.t.resize(K);
  d.y.resize(K, static_cast<Eigen::Index>(names.size()));
  for (int k = 0; k < K; ++k) {
    d.t(k) = T * k / (K - 1);
    const std::vector<double> v = f(d.t(k));
    for (size_t j = 0; j < names.size(); ++j) d.y(k, static_cast<Eigen::Index>(j)) = v[j];
  }
  return d;
}

/// 1 DOF, minimum jerk from y0 to g: stays inside [y0, g].
inline Demonstration MonotoneDemo(double y0 = 1.0, double g = 5.0, double T = 2.0, int K = 400) {
  return SampleDemo({"q"}, T, K, [&](double t) { return std::vector<double>{y0 + (g - y0) * MinJerk(t / T)}; });
}

/// 2 DOFs, both monotone (inside [y0, g]): "a" minimum jerk from 1 to 3, "b"
/// from 3 to 1.5 along minimum jerk in (t / T)^2.
inline Demonstration MonotoneTwoDofDemo(double T = 2.0, int K = 400) {
  return SampleDemo({"a", "b"}, T, K, [&](double t) {
    const double u = t / T;
    return std::vector<double>{1.0 + 2.0 * MinJerk(u), 3.0 - 1.5 * MinJerk(u * u)};
  });
}

/// 2 DOFs: "a" overshoots its goal by 30 % and comes back (leaves [y0, g]);
/// "b" moves against its goal first (below y0), then to g < y0.
inline Demonstration LeavingDemo(double T = 2.0, int K = 400) {
  return SampleDemo({"a", "b"}, T, K, [&](double t) {
    const double u = t / T;
    const double a = 1.3 * MinJerk(u / 0.7) - 0.3 * MinJerk((u - 0.7) / 0.3);
    const double b = 2.0 + 0.4 * std::sin(M_PI * MinJerk(u)) * (1.0 - u) - 1.5 * MinJerk(u);
    return std::vector<double>{a, b};
  });
}

/// 3 DOFs like an insertion, noise-free: x scaled, y ends where it started
/// (degenerate), z with g < y0.
inline Demonstration InsertionDemo(double T = 4.0, int K = 501) {
  return SampleDemo({"x", "y", "z"}, T, K, [&](double t) {
    const double u = t / T;
    return std::vector<double>{0.40 + 0.15 * MinJerk(u), 0.10 + 0.04 * std::pow(std::sin(M_PI * MinJerk(u)), 2),
                               0.30 - 0.18 * MinJerk(u)};
  });
}

/// Options for a tight CVODE run.
inline RolloutOptions TightCvode(double rtol = 1e-10) {
  RolloutOptions o;
  o.integrator = IntegratorKind::kCvode;
  o.cvode.rtol = rtol;
  o.cvode.atol = rtol * 1e-2;
  o.cvode.max_num_steps = 1000000;
  return o;
}

inline RolloutOptions Rk4(double h) {
  RolloutOptions o;
  o.integrator = IntegratorKind::kRk4;
  o.step = h;
  return o;
}

}  // namespace revdmp::testing
