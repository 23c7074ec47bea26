// The values of a reversible DMP that a fit may vary, as views into arrays of
// a scalar type T (double, or ceres::Jet for automatic differentiation).
#pragma once

namespace revdmp::rdmp_kernel {

template <typename T>
struct Params {
  const T* centres = nullptr;      // N basis centres on z
  const T* widths = nullptr;       // N widths h_i > 0
  const T* weights_fwd = nullptr;  // D x N, column-major: W(j, i) = w[j + D i]
  const T* weights_rev = nullptr;  // D x N
  T alpha_y{}, alpha_z{}, gating_m{};
  /// Phase end s_end of the phase-end gating as a T (the gain tuning varies
  /// it); nullptr: the model's -s_start (a double).
  const T* phase_end = nullptr;
};

}  // namespace revdmp::rdmp_kernel
