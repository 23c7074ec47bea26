// Error metrics. See metrics.hpp.
#include "revdmp/workflow/metrics.hpp"

#include <cmath>

#include "revdmp/error.hpp"

namespace revdmp {

Eigen::VectorXd DofRanges(const Demonstration& demo) {
  Eigen::VectorXd r(demo.dofs());
  for (int j = 0; j < demo.dofs(); ++j) {
    const double v = demo.y.col(j).maxCoeff() - demo.y.col(j).minCoeff();
    r(j) = v > 0.0 ? v : 1.0;
  }
  return r;
}

std::vector<DofErrors> CompareToDemonstration(const Demonstration& demo, const Eigen::MatrixXd& positions) {
  if (positions.rows() != demo.samples() || positions.cols() != demo.dofs())
    throw InputError("rollout has " + std::to_string(positions.rows()) + " x " + std::to_string(positions.cols()) +
                     " positions; the demonstration " + std::to_string(demo.samples()) + " x " + std::to_string(demo.dofs()));
  const Eigen::VectorXd r = DofRanges(demo);
  std::vector<DofErrors> out;
  const int K = demo.samples();
  for (int j = 0; j < demo.dofs(); ++j) {
    DofErrors e;
    e.name = demo.dof_names[static_cast<size_t>(j)];
    e.range = r(j);
    const Eigen::VectorXd d = positions.col(j) - demo.y.col(j);
    e.rmse = std::sqrt(d.squaredNorm() / K);
    e.max_abs = d.cwiseAbs().maxCoeff();
    e.end_abs = std::abs(d(K - 1));
    out.push_back(e);
  }
  return out;
}

std::vector<DofErrors> ReproductionErrors(MovementSystem& system, const Demonstration& demo, const RolloutOptions& base,
                                          double lambda) {
  if (!(lambda > 0.0) || !std::isfinite(lambda))
    throw InputError("reproduction speed lambda = " + std::to_string(lambda) + "; expected a finite lambda > 0");
  RolloutOptions o = base;
  o.output_times = demo.t.array() - demo.t(0);
  o.schedule = SpeedSchedule({{0.0, lambda}});
  o.start.reset();
  o.goal.reset();
  o.initial_state.reset();
  Eigen::VectorXd y0 = demo.y.row(0).transpose(), g = demo.y.row(demo.samples() - 1).transpose();
  system.SetStart(y0);
  system.SetGoal(g);
  const Trajectory tr = Rollout(system, o);
  return CompareToDemonstration(demo, tr.y);
}

}  // namespace revdmp
