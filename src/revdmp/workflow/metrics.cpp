// Error metrics. See metrics.hpp.
#include "revdmp/workflow/metrics.hpp"

#include <algorithm>
#include <cmath>

#include "revdmp/error.hpp"
#include "revdmp/orientation.hpp"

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

Quat OutputOrientation(const Eigen::MatrixXd& y, Eigen::Index k, OrientationOutput o, const std::string& what) {
  if ((o.size != 3 && o.size != 4) || o.first < 0 || o.first + o.size > y.cols() || k < 0 || k >= y.rows())
    throw InputError(what + ": no orientation in columns " + std::to_string(o.first) + ".." +
                     std::to_string(o.first + o.size - 1) + " of a " + std::to_string(y.rows()) + " x " +
                     std::to_string(y.cols()) + " table");
  double v[4];
  for (int c = 0; c < o.size; ++c) v[c] = y(k, o.first + c);
  const auto rep = o.size == 4 ? OrientationRepresentation::kQuaternion : OrientationRepresentation::kRotationVector;
  return DecodeOrientation(rep, v, OrientationColumns{}.norm_tolerance, what.c_str());
}

OrientationErrors CompareOrientation(const Demonstration& demo, const Eigen::MatrixXd& positions, OrientationOutput o) {
  if (positions.cols() != demo.dofs() || positions.rows() != demo.samples())
    throw InputError("rollout has " + std::to_string(positions.rows()) + " x " + std::to_string(positions.cols()) +
                     " outputs, the demonstration " + std::to_string(demo.samples()) + " x " +
                     std::to_string(demo.dofs()));
  OrientationErrors e;
  e.name = demo.dof_names[static_cast<size_t>(o.first)] + ".." + demo.dof_names[static_cast<size_t>(o.first + o.size - 1)];
  const int K = demo.samples();
  double sq = 0.0;
  for (int k = 0; k < K; ++k) {
    const Quat qd = OutputOrientation(demo.y, k, o, demo.source + ": sample " + std::to_string(k + 1));
    const Quat q = OutputOrientation(positions, k, o, "rollout sample " + std::to_string(k + 1));
    const double deg = QuatAngle(qd, q) * 180.0 / M_PI;
    sq += deg * deg;
    e.max_deg = std::max(e.max_deg, deg);
    if (k == K - 1) e.end_deg = deg;
  }
  e.rmse_deg = std::sqrt(sq / K);
  return e;
}

Reproduction Reproduce(MovementSystem& system, const Demonstration& demo, const RolloutOptions& base, double lambda) {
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
  Reproduction r;
  r.dofs = CompareToDemonstration(demo, tr.y);
  if (const OrientationOutput oo = system.orientation_output(); oo.any()) r.orientation = CompareOrientation(demo, tr.y, oo);
  return r;
}

std::vector<DofErrors> ReproductionErrors(MovementSystem& system, const Demonstration& demo, const RolloutOptions& base,
                                          double lambda) {
  return Reproduce(system, demo, base, lambda).dofs;
}

}  // namespace revdmp
