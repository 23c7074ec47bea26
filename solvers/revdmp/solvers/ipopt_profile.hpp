// The speed-profile problem of speed_profile.hpp as a direct transcription
// solved by Ipopt: a second, independent method on the same grid and the
// same constraints, for comparison with reachability analysis
// (docs/formulation.md §12).
//
// Variables lambda_i >= 0 at the n + 1 grid points (u = lambda^2 linear in
// phase time on each interval, x_i = (lambda_{i+1}^2 - lambda_i^2) / 2h);
// minimise sum_i 2h / (lambda_i + lambda_{i+1}) (the exact traversal time of
// that parametrisation) subject to lambda_i |ybar'_j| <= vmax_j and
// |x_i ybar'_j + lambda^2 ybar''_j| <= amax_j at both ends of every interval.
// Exact first and second derivatives (the problem is a smooth NLP).
#pragma once

#include <Eigen/Core>
#include <limits>
#include <string>

#include "revdmp/speed_profile.hpp"

namespace revdmp {

struct IpoptProfileOptions {
  double tolerance = 1e-10;  // Ipopt's tol
  int max_iterations = 3000;
  int print_level = 0;
};

struct IpoptProfileResult {
  bool converged = false;
  std::string message = "not solved";
  double traversal_time = 0.0;
  Eigen::VectorXd lambda;  // |lambda| at the grid points
  int iterations = 0;
  double seconds = 0.0;
};

/// geometry: a planner's PathGeometry (fine grid); intervals: the coarse
/// grid's n (geometry rows - 1 must be a multiple of it). Limits as
/// SpeedProfilePlanner::SetLimits; max_speed caps lambda as
/// SpeedProfileOptions::max_speed. Throws InputError for inconsistent sizes.
IpoptProfileResult SolveProfileIpopt(const PathGeometry& geometry, int intervals, const ProfileLimits& limits,
                                     double initial_speed, bool end_at_rest, const IpoptProfileOptions& options,
                                     double max_speed = std::numeric_limits<double>::infinity());

}  // namespace revdmp
