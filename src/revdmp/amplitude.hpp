// Per-DOF amplitude and spatial generalisation (option C; docs/formulation.md §5).
//
// The printed formulation scales the forcing by (g - y0) and, with option A,
// divides the LDE term by it. For a DOF that ends where it started
// (g - y0 = 0, or tiny against the DOF's range) that scale vanishes: the
// forcing freezes, the learned weights explode, and the LDE degenerates.
//
// revdmp's treatment. Learning: each DOF j gets a demonstrated amplitude
//   A_d = sign(D) * max(|D|, r),  D = g_d - y0_d,  r = demonstrated range,
// (sign(0) = +1). A_d = D for a monotone movement (|D| = r): then the model is
// exactly the paper's with option A. A_d never vanishes.
//
// Execution with a new start y0 and goal g: the movement is the demonstrated
// one mapped by  y = y0 + S (ybar - y0_d) + Delta * sigma(phase),
//   S     = (g - y0) / D         if |D| >= threshold * r  (spatial scaling),
//   S     = 1                    otherwise                (translation),
//   |S| is floored at `min_scale` (keeping its sign, + for 0) so that a goal
//   commanded onto the start cannot collapse the map,
//   Delta = (g - y0) - S D       the part of the new displacement that
//                                scaling cannot express, applied along the
//                                phase-driven transition sigma (0 -> 1).
// For spatially scaled DOFs Delta = 0 and the mapping is the paper's scaling.
// A degenerate DOF keeps its demonstrated shape, is translated to the new
// start, and is carried to the new goal: it never freezes, never divides by
// zero and never ignores a goal.
#pragma once

#include <string>

namespace revdmp {

enum class AmplitudeMode {
  kRange,         // A_d = sign(D) max(|D|, r) + translation for degenerate DOFs (default)
  kDisplacement,  // A_d = D, always spatially scaled: the printed formulation; refuses degenerate DOFs
};
std::string ToString(AmplitudeMode mode);
bool FromString(const std::string& s, AmplitudeMode* mode);

/// What a model stores about one DOF at learning time.
struct DofAmplitude {
  double y0 = 0.0;       // demonstrated start
  double g = 0.0;        // demonstrated goal
  double range = 1.0;    // demonstrated range r (> 0; 1 for a constant DOF)
  double amplitude = 1.0;  // A_d (never 0)
  bool scaled = true;    // spatially scaled (true) or translated (degenerate)
};

struct AmplitudeOptions {
  AmplitudeMode mode = AmplitudeMode::kRange;
  /// A DOF is degenerate if |g - y0| < degenerate_threshold * range.
  double degenerate_threshold = 0.1;
  /// Floor of |S| for spatially scaled DOFs.
  double min_scale = 0.1;
};

/// Builds the learning-time amplitude. Throws InputError (naming `dof_name`)
/// for kDisplacement with |g - y0| too small to divide by.
DofAmplitude MakeDofAmplitude(double y0, double g, double range, const AmplitudeOptions& options,
                              const std::string& dof_name);

/// Execution-time map for a new start and goal (allocation-free).
struct DofMap {
  double S = 1.0;      // scale
  double delta = 0.0;  // residual displacement carried by the transition
  double y0 = 0.0;     // execution start
  double g = 0.0;      // execution goal
};
DofMap MakeDofMap(const DofAmplitude& a, double y0, double g, double min_scale);

}  // namespace revdmp
