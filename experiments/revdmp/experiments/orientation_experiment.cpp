// The orientation experiment (kind "orientation"): pose models (by default
// the reversible pose model against the classic quaternion DMP of Ude et al.
// 2014 and its naive reversal) on demonstrations with an orientation
// (docs/experiments.md, docs/orientation.md).
#include <algorithm>
#include <cmath>

#include "revdmp/error.hpp"
#include "revdmp/experiments/experiment_internal.hpp"
#include "revdmp/orientation.hpp"
#include "revdmp/workflow/metrics.hpp"

namespace revdmp {

namespace {

constexpr double kDeg = M_PI / 180.0;
constexpr long kBackwardSteps = 2000;

// Values of a part that failed stay +inf (and count so in the summary).
struct PoseRow {
  double pos_rmse = INFINITY, pos_max = INFINITY, rmse = INFINITY, max = INFINITY, retrace = INFINITY,
         back = INFINITY, rev_rmse = INFINITY, rev_max = INFINITY;
  std::vector<double> goal;  // per goal angle: the worst over the axes [deg]
  std::string failure;
};

std::string Status(const std::string& failure) { return failure.empty() ? "ok" : failure; }

/// A rollout whose outputs are no longer finite (the naive reversal's
/// divergence, when the integrator did not stop it) is a numerical failure.
void CheckFinite(const Trajectory& tr) {
  if (!tr.y.allFinite()) throw NumericalError("the outputs are no longer finite (the state diverged)");
}

/// Forward for T, then lambda = -1 for T (a reversible model's reversal; the
/// naive one of any other) on a uniform grid of n steps per part: the
/// largest angle between the backward path at T + t and the forward one at
/// T - t, and the angle to the start at 2T [rad].
void Retrace(MovementSystem& sys, const RolloutOptions& integ, int n, OrientationOutput o, double* retrace,
             double* back) {
  const double T = sys.nominal_duration();
  RolloutOptions ro = integ;
  ro.output_times = Eigen::VectorXd::LinSpaced(2 * n + 1, 0.0, 2.0 * T);
  ro.schedule = SpeedSchedule({{0.0, 1.0}, {T, -1.0}});
  const Trajectory tr = Rollout(sys, ro);
  CheckFinite(tr);
  *retrace = 0.0;
  for (int k = 0; k <= n; ++k)
    *retrace = std::max(*retrace, QuatAngle(OutputOrientation(tr.y, n - k, o, "forward"),
                                            OutputOrientation(tr.y, n + k, o, "backward")));
  *back = QuatAngle(OutputOrientation(tr.y, 2 * n, o, "backward"), OutputOrientation(tr.y, 0, o, "forward"));
}

PoseRow Measure(const Primitive& p, const std::string& model, const Demonstration& demo, const RolloutOptions& integ,
                const std::vector<double>& goal_angles, std::vector<std::vector<std::string>>* goal_rows,
                const std::string& name) {
  PoseRow row;
  std::unique_ptr<MovementSystem> sys = p.MakeSystem();
  const OrientationOutput o = sys->orientation_output();
  if (!o.any())
    throw InputError("experiment.models: '" + model + "' (model '" + p.kind() + "') has no orientation; the orientation "
                     "kind compares pose models (pose, quaternion-dmp)");
  try {
    const Reproduction r = Reproduce(*sys, demo, integ);
    row.pos_rmse = row.pos_max = 0.0;
    for (int j = 0; j < o.first; ++j) {
      row.pos_rmse = std::max(row.pos_rmse, r.dofs[static_cast<size_t>(j)].rmse_pct());
      row.pos_max = std::max(row.pos_max, r.dofs[static_cast<size_t>(j)].max_pct());
    }
    row.rmse = r.orientation->rmse_deg;
    row.max = r.orientation->max_deg;
  } catch (const NumericalError& e) {
    row.failure = std::string("reproduction failed: ") + e.what();
  }
  try {
    sys = p.MakeSystem();  // demonstrated start and goal
    double retrace = 0.0, back = 0.0;
    Retrace(*sys, integ, demo.samples() - 1, o, &retrace, &back);
    row.retrace = retrace / kDeg;
    row.back = back / kDeg;
  } catch (const NumericalError& e) {
    row.failure += std::string(row.failure.empty() ? "" : "; ") + "reversal failed: " + e.what();
  }
  // Backwards from rest at the goal (lambda = -1): the time-reversed
  // demonstration, as the accuracy kind's backward direction. The naive
  // reversal diverges here; CVODE follows the blow-up until its step budget
  // is spent, so the budget is kBackwardSteps per output interval (the
  // demonstration's sample spacing, ~10 ms: a converging run takes a few).
  try {
    const Demonstration rev = TimeReversed(demo);
    sys = p.MakeSystem();
    Eigen::VectorXd x(sys->state_size());
    sys->FinalState(x);
    RolloutOptions ro = integ;
    ro.output_times = rev.t.array() - rev.t(0);
    ro.schedule = SpeedSchedule({{0.0, -1.0}});
    ro.initial_state = x;
    ro.cvode.max_num_steps = std::min(ro.cvode.max_num_steps, kBackwardSteps);
    const Trajectory tr = Rollout(*sys, ro);
    CheckFinite(tr);
    const OrientationErrors e = CompareOrientation(rev, tr.y, o);
    row.rev_rmse = e.rmse_deg;
    row.rev_max = e.max_deg;
  } catch (const NumericalError& e) {
    row.failure += std::string(row.failure.empty() ? "" : "; ") + "backward from the goal failed: " + e.what();
  }
  // New goal orientations: the demonstrated goal turned by each angle about
  // each axis of its own frame, the positions' goal unchanged; the angle to
  // the new goal at T.
  const Eigen::Index K = demo.samples();
  const Quat qg = OutputOrientation(demo.y, K - 1, o, name + ": last sample");
  const Eigen::Vector3d rg = demo.y.row(K - 1).segment(o.first, 3).transpose();
  const auto rep = o.size == 4 ? OrientationRepresentation::kQuaternion : OrientationRepresentation::kRotationVector;
  for (const double deg : goal_angles) {
    double worst = 0.0;
    for (int axis = 0; axis < 3; ++axis) {
      const Quat target = QuatMultiply(qg, QuatExp(deg * kDeg * Eigen::Vector3d::Unit(axis)));
      Eigen::VectorXd goal = demo.y.row(K - 1).transpose();
      EncodeOrientation(rep, target, qg, rg, goal.data() + o.first);
      RolloutOptions ro = integ;
      ro.output_times = Eigen::Vector2d(0.0, p.duration());
      ro.goal = goal;
      std::string failure;
      double at_t = INFINITY;
      try {
        std::unique_ptr<MovementSystem> s = p.MakeSystem();
        const Trajectory tr = Rollout(*s, ro);
        CheckFinite(tr);
        at_t = QuatAngle(OutputOrientation(tr.y, 1, o, "new goal"), target) / kDeg;
      } catch (const NumericalError& e) {
        failure = e.what();
      }
      worst = std::max(worst, at_t);
      goal_rows->push_back({name, model, Num(deg), std::string(1, "xyz"[axis]), Num(at_t), Status(failure)});
    }
    row.goal.push_back(worst);
  }
  return row;
}

}  // namespace

ExperimentOutput RunOrientation(const ParamSet& p, const std::vector<DemoItem>& data, int jobs) {
  const std::vector<double>& goal_angles = p.FloatList("orientation.goal_angles");
  for (const double a : goal_angles)
    if (!(a > 0.0 && a < 180.0)) throw InputError("config: orientation.goal_angles: " + Num(a) + " is not in (0, 180) degrees");
  const std::vector<ModelId> models = SelectedModels(p);
  const RolloutOptions integ = RolloutOptionsFrom(p);
  const int N = static_cast<int>(data.size());
  const int M = static_cast<int>(models.size());
  std::vector<std::vector<PoseRow>> rows(static_cast<size_t>(N), std::vector<PoseRow>(static_cast<size_t>(M)));
  std::vector<std::vector<std::vector<std::string>>> goal_rows(static_cast<size_t>(N));
  ParallelFor(N, jobs, [&](int i) {
    const DemoItem& item = data[static_cast<size_t>(i)];
    const ModelSet set = ModelSet::Learn(item.demo, p, models);
    for (int m = 0; m < M; ++m) {
      const ModelId id = models[static_cast<size_t>(m)];
      PoseRow& r = rows[static_cast<size_t>(i)][static_cast<size_t>(m)];
      if (const Primitive* prim = set.Model(id)) {
        r = Measure(*prim, ToString(id), item.demo, integ, goal_angles, &goal_rows[static_cast<size_t>(i)], item.name);
      } else {
        r.failure = set.Error(id);
        r.goal.assign(goal_angles.size(), INFINITY);
      }
    }
  });

  ExperimentOutput out;
  Table acc;
  acc.name = "orientation";
  acc.header = {"demo", "model", "pos_rmse_pct", "pos_max_pct", "orient_rmse_deg", "orient_max_deg", "retrace_deg",
                "back_at_start_deg", "backward_rmse_deg", "backward_max_deg", "status"};
  Table goals;
  goals.name = "orientation_goals";
  goals.header = {"demo", "model", "goal_angle_deg", "axis", "angle_at_T_deg", "status"};
  for (int i = 0; i < N; ++i) {
    for (int m = 0; m < M; ++m) {
      const PoseRow& r = rows[static_cast<size_t>(i)][static_cast<size_t>(m)];
      acc.Add({data[static_cast<size_t>(i)].name, ToString(models[static_cast<size_t>(m)]), Num(r.pos_rmse), Num(r.pos_max), Num(r.rmse),
               Num(r.max), Num(r.retrace), Num(r.back), Num(r.rev_rmse), Num(r.rev_max), Status(r.failure)});
    }
    for (auto& g : goal_rows[static_cast<size_t>(i)]) goals.Add(std::move(g));
  }
  out.metrics.push_back(std::move(acc));
  out.metrics.push_back(std::move(goals));

  out.summary.name = "summary";
  out.summary.header = {"model", "demos", "failed"};
  for (const char* h : {"pos_rmse_pct", "orient_rmse_deg", "orient_max_deg", "retrace_deg", "back_at_start_deg",
                        "backward_rmse_deg", "backward_max_deg"})
    AddStatsHeader(&out.summary.header, h);
  for (const double a : goal_angles) AddStatsHeader(&out.summary.header, "goal_" + Num(a) + "_deg");
  for (int m = 0; m < M; ++m) {
    constexpr size_t kCols = 7;
    std::vector<std::vector<double>> cols(kCols + goal_angles.size());
    int failed = 0;
    for (int i = 0; i < N; ++i) {
      const PoseRow& r = rows[static_cast<size_t>(i)][static_cast<size_t>(m)];
      failed += !r.failure.empty();
      const double v[kCols] = {r.pos_rmse, r.rmse, r.max, r.retrace, r.back, r.rev_rmse, r.rev_max};
      for (size_t c = 0; c < kCols; ++c) cols[c].push_back(v[c]);
      for (size_t g = 0; g < goal_angles.size(); ++g) cols[kCols + g].push_back(r.goal[g]);
    }
    std::vector<std::string> row = {ToString(models[static_cast<size_t>(m)]), std::to_string(N), std::to_string(failed)};
    for (auto& c : cols) AddStatsCells(&row, Summarise(std::move(c)));
    out.summary.Add(std::move(row));
  }
  return out;
}

}  // namespace revdmp
