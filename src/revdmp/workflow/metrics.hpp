// Error metrics of a rollout against a demonstration, per DOF, in the DOF's
// units and in % of the DOF's demonstrated range.
#pragma once

#include <string>
#include <vector>

#include "revdmp/workflow/rollout.hpp"
#include "revdmp/demonstration.hpp"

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

/// Rolls `system` out at the demonstration's own time stamps (constant speed
/// `lambda`, demonstrated start and goal) and compares. `base` supplies the
/// integrator. lambda = T_model / T_demo reproduces a demonstration of another
/// duration than the model's (one model for several demonstrations).
std::vector<DofErrors> ReproductionErrors(MovementSystem& system, const Demonstration& demo,
                                          const RolloutOptions& base, double lambda = 1.0);

}  // namespace revdmp
