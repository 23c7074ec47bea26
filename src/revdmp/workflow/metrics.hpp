// Error metrics of a rollout against a demonstration, per DOF, in the DOF's
// units and in % of the DOF's demonstrated range; for a pose model also the
// orientation's, as the angle of q_demo^-1 q in degrees.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "revdmp/workflow/rollout.hpp"
#include "revdmp/demonstration.hpp"
#include "revdmp/quaternion.hpp"

namespace revdmp {

struct DofErrors {
  std::string name;
  double range = 0.0;
  double rmse = 0.0, max_abs = 0.0, end_abs = 0.0;
  double rmse_pct() const { return 100.0 * rmse / range; }
  double max_pct() const { return 100.0 * max_abs / range; }
  double end_pct() const { return 100.0 * end_abs / range; }
};

/// Demonstrated range of each DOF (max - min; 1 if constant).
Eigen::VectorXd DofRanges(const Demonstration& demo);

/// `positions` holds the rollout at the demonstration's time stamps (K x D).
std::vector<DofErrors> CompareToDemonstration(const Demonstration& demo, const Eigen::MatrixXd& positions);

/// Orientation error of a rollout: the angle of q_demo^-1 q per sample
/// (sign-invariant, accurate near 0 and pi) [deg].
struct OrientationErrors {
  std::string name;  // the columns, e.g. "rx..rz"
  double rmse_deg = 0.0, max_deg = 0.0, end_deg = 0.0;
};

/// Compares the orientation in columns `o` of `positions` (K x D, at the
/// demonstration's time stamps) with the demonstration's. A demonstrated
/// quaternion off unit norm by more than 1e-3 (the loader's tolerance) throws
/// InputError naming the sample.
/// The orientation in columns `o` of row k of `y` (a demonstration's or a
/// rollout's outputs), normalised; InputError naming `what` if a quaternion
/// is off unit norm by more than 1e-3.
Quat OutputOrientation(const Eigen::MatrixXd& y, Eigen::Index k, OrientationOutput o, const std::string& what);

OrientationErrors CompareOrientation(const Demonstration& demo, const Eigen::MatrixXd& positions, OrientationOutput o);

struct Reproduction {
  std::vector<DofErrors> dofs;                     // every output column
  std::optional<OrientationErrors> orientation;    // if the system has one
};

/// Rolls `system` out at the demonstration's own time stamps (constant speed
/// `lambda`, demonstrated start and goal) and compares. `base` supplies the
/// integrator. lambda = T_model / T_demo reproduces a demonstration of another
/// duration than the model's (one model for several demonstrations).
Reproduction Reproduce(MovementSystem& system, const Demonstration& demo, const RolloutOptions& base,
                       double lambda = 1.0);
/// Reproduce(...).dofs.
std::vector<DofErrors> ReproductionErrors(MovementSystem& system, const Demonstration& demo,
                                          const RolloutOptions& base, double lambda = 1.0);

}  // namespace revdmp
