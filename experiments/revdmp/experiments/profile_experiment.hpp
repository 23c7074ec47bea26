// The speed-profile experiment (kind "profile", docs/experiments.md,
// docs/profile.md): the fastest speed profile (speed_profile.hpp) against the
// constant slow-down of `revdmp tune` on every demonstration. The pieces a
// test checks on their own are declared here.
#pragma once

#include <Eigen/Core>

#include "revdmp/speed_profile.hpp"

namespace revdmp {


/// The constant speed lambda a run may keep from rest to rest along the path
/// under the limits: at constant lambda v = lambda ybar' and a = lambda^2
/// ybar'', so the largest such lambda is exact from the geometry (no search):
///   lambda_v = min_j vmax_j / max |ybar'_j|,  lambda_a = min_j sqrt(amax_j / max |ybar''_j|).
/// This is the time scale `revdmp tune` ends at when only it is free (the
/// weights refitted to the same demonstration reproduce the same path; test
/// ProfileExperiment.ConstantSpeedIsTunesTimeScale), capped at 1 like tune's.
struct ConstantSpeed {
  /// Velocity limits on the whole path, acceleration limits on its middle
  /// 90 % (where their peak is defined): the baseline of the time saved.
  double lambda = 1.0;
  /// Every limit on every point of the geometry, the gating's onset
  /// included (ybar'' grows without bound there: this lambda shrinks as the
  /// geometry is refined, and a constant speed meets no acceleration limit
  /// exactly).
  double lambda_everywhere = 1.0;
  /// The largest |v|/vmax, |a|/amax over the whole geometry of a run at
  /// `lambda` (1 with velocity limits only; above 1 where the acceleration
  /// limit cannot hold at the onset).
  double ratio_everywhere = 0.0;
};
/// `g`: the path's geometry on the fine grid (CheckGeometry::kRollout).
/// `lim.amax` may be empty. Infinite limits are ignored.
ConstantSpeed ConstantSpeedUnder(const PathGeometry& g, const ProfileLimits& lim);

// The CVODE check of the executed profiles: ExecuteProfile and
// PlanVerified (revdmp/workflow/profile_verify.hpp).

}  // namespace revdmp
