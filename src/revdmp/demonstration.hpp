// A demonstration: positions of D degrees of freedom (DOFs) at N time stamps.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

namespace revdmp {

struct Demonstration {
  std::vector<std::string> dof_names;  // D names (CSV header, or "x","y","z"...)
  Eigen::VectorXd t;                   // N time stamps [s], strictly increasing
  Eigen::MatrixXd y;                   // N x D positions
  Eigen::MatrixXd yd;                  // N x D velocities, or 0 x 0 if not supplied
  std::string source;                  // e.g. "data/lasa/Angle.mat#0" (0-based index), for messages

  int samples() const { return static_cast<int>(t.size()); }
  int dofs() const { return static_cast<int>(y.cols()); }
  double duration() const { return t.size() ? t(t.size() - 1) - t(0) : 0.0; }
};

/// Throws InputError naming the problem (source, sample, DOF) unless: at
/// least `min_samples` samples, t strictly increasing and finite, y (and yd if
/// present) finite with matching sizes, dof_names.size() == D, D >= 1.
void ValidateDemonstration(const Demonstration& demo, int min_samples = 3);

/// Velocities by finite differences on a possibly non-uniform grid:
/// second-order central differences inside, second-order one-sided at the ends.
Eigen::MatrixXd FiniteDifferenceVelocities(const Eigen::VectorXd& t, const Eigen::MatrixXd& y);

/// Glitch detection: docs/formulation.md §7.4.
/// A single-sample glitch: sample `sample` of DOF `dof` jumps away from and
/// back to its neighbours by `jump`, `ratio` times the DOF's typical step.
struct Glitch {
  std::string source;
  int dof = 0;
  std::string dof_name;
  int sample = 0;        // 0-based index
  double jump = 0.0;     // size of the jump in the DOF's units
  double typical_step = 0.0;  // median |y[k+1]-y[k]| of that DOF
  double ratio = 0.0;    // jump / typical_step
  std::string ToString() const;
};

struct GlitchOptions {
  /// A sample is a glitch if it departs from the interpolation of its two
  /// neighbours by more than `ratio_threshold` times the DOF's median step and
  /// the neighbours themselves are consistent with each other.
  double ratio_threshold = 20.0;
};

/// Looks at positions only; the first and last samples are judged against the
/// extrapolation of their two inner neighbours. Throws InputError (as
/// ValidateDemonstration) on non-finite or inconsistent data.
std::vector<Glitch> DetectGlitches(const Demonstration& demo, const GlitchOptions& options = {});

/// Replaces every glitched sample by linear interpolation (in time) of its
/// neighbours, in positions and (if present) velocities.
Demonstration RepairGlitches(const Demonstration& demo, const std::vector<Glitch>& glitches);

/// Removes the glitched samples (all DOFs of that sample).
Demonstration ExcludeGlitches(const Demonstration& demo, const std::vector<Glitch>& glitches);

/// A discontinuity: the step from sample `sample - 1` to sample `sample` of
/// DOF `dof` is `ratio` times the DOF's typical step while the steps just
/// before and after it are ordinary: the trajectory jumps to a new place and
/// goes on from there (a gap in the recording), unlike a Glitch, which comes
/// back (as in the robot3d recordings). Single-sample repair cannot fix it.
struct Discontinuity {
  std::string source;
  int dof = 0;
  std::string dof_name;
  int sample = 0;             // 0-based index of the first sample after the step
  double step = 0.0;          // |y[sample] - y[sample-1]|
  double typical_step = 0.0;  // median |y[k+1]-y[k]| of that DOF
  double ratio = 0.0;         // step / typical_step
  std::string ToString() const;
};

/// Steps larger than `options.ratio_threshold` x the DOF's median step whose
/// neighbouring steps are both under a quarter of it (so that a genuine fast
/// motion, which takes several large steps in a row, is not reported).
std::vector<Discontinuity> DetectDiscontinuities(const Demonstration& demo,
                                                 const GlitchOptions& options = {});

/// Time-inverted demonstration: y_rev(t') = y(T - t'), yd_rev = -yd.
Demonstration TimeReversed(const Demonstration& demo);

}  // namespace revdmp
