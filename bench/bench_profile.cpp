// Re-planning a time-optimal speed profile (speed_profile.hpp): a new goal
// on the Angle demonstration (LASA demo 0, 2 DOF, N = 50), 1000-point grid,
// velocity limits at 70 % and acceleration limits at 50 % of the path's
// peaks. Arg 0: check points per interval c (1 = grid only, no check;
// 16 = the default dense check); arg 1: the check's geometry (0 = the
// rollout on the fine grid, the off-line default; 1 = interpolated, the
// online setting; 2 = interpolated and the previous plan's tightening
// reused; 3 = as 2 and the reference path's geometry reused (the online
// setting; formulation §12.6); 4 = the rollout on the fine grid with both
// reused). Plan() includes the path geometry (the RK4 rollout of the model's
// own right-hand side for the new goal, or with reuse_geometry the
// reference path's mapped to it), the reachability passes and the check.
// BM_ProfileReplanStart: a new start each plan instead; BM_ProfileColdPlan:
// setting 3 with a key that never matches (a start off the path each plan:
// a fresh rollout, stored as the new reference); BM_ProfileReplanDegenerate:
// setting 3, a new goal of the degenerate DOF 1 each plan (its Delta
// changes: a fresh rollout too); BM_ProfileReplanMidRun: setting 3 from rest
// at a phase state no plan has started from (a point of the nominal path,
// moved along it by a different amount each plan): a fresh rollout whose
// phase states are all new, so the path evaluator's memo (rdmp_path.hpp)
// holds none of them. Also the Ipopt transcription of the same problem
// (grid only), for comparison.
#include <benchmark/benchmark.h>

#include "bench_common.hpp"
#include "revdmp/solvers/ipopt_profile.hpp"
#include "revdmp/speed_profile.hpp"

namespace revdmp::bench {
namespace {

const RdmpModel& AngleModel() {
  static const RdmpModel m = [] {
    const Demonstration* d = LasaDemo("Angle");
    return d ? LearnRdmp(*d, RdmpOpts(50)) : SineRdmp(2, 50);
  }();
  return m;
}

ProfileLimits LimitsFor(SpeedProfilePlanner& planner) {
  ProfileLimits lim;
  lim.vmax = Eigen::VectorXd::Constant(planner.system().dofs(), 1e9);
  planner.SetLimits(lim);
  planner.Plan(ProfileDirection::kForward);
  const PathGeometry& g = planner.geometry();
  const Eigen::Index M = g.dy.rows();
  lim.vmax = 0.7 * g.dy.cwiseAbs().colwise().maxCoeff().transpose();
  lim.amax = 0.5 * g.ddy.middleRows(M / 20, M - M / 10).cwiseAbs().colwise().maxCoeff().transpose();
  return lim;
}

SpeedProfileOptions ReplanOptions(int check_subdivisions, int setting) {
  SpeedProfileOptions so;
  so.intervals = 1000;
  so.check_subdivisions = check_subdivisions;
  so.check_geometry = setting == 0 || setting == 4 ? CheckGeometry::kRollout : CheckGeometry::kInterpolated;
  so.reuse_tightening = setting >= 2;
  so.reuse_geometry = setting >= 3;
  return so;
}

enum class Change { kGoal, kStart, kOffPath, kDegenerateGoal, kMidRun };

// Plans once per iteration after `change` (a cycle of ten values: a new
// path each time).
void Replan(benchmark::State& state, const SpeedProfileOptions& so, Change change) {
  SpeedProfilePlanner planner(AngleModel(), so);
  planner.SetLimits(LimitsFor(planner));
  RdmpSystem& sys = planner.system();
  const Eigen::VectorXd g0 = sys.goal(), y0 = sys.start();
  Eigen::VectorXd goal = g0, start = y0, x(1 + sys.dofs());
  // kMidRun: the nominal path's state at its middle grid point.
  const Eigen::VectorXd x_mid = planner.geometry().state.row(planner.geometry().state.rows() / 2).transpose();
  int k = 0;
  long plan_count = 0;
  double tightenings = 0.0, rolled_out = 0.0, midpoint = 0.0, reused = 0.0, reused_intervals = 0.0, plans = 0.0;
  for (auto _ : state) {
    const double f = 0.01 * (k++ % 10);
    if (change == Change::kGoal) {
      goal(0) = g0(0) + f * (g0(0) - y0(0));  // DOF 0 (scaled; LASA goals are 0: a relative change moves none)
      sys.SetGoal(goal);
    } else if (change == Change::kDegenerateGoal) {
      goal(1) = g0(1) + f * (g0(1) - y0(1));  // DOF 1 (degenerate on Angle: translated, Delta changes)
      sys.SetGoal(goal);
    } else if (change == Change::kMidRun) {
      ++plan_count;  // each plan from a phase state of its own (below)
    } else {
      start(0) = y0(0) + f * (g0(0) - y0(0));  // DOF 0 (scaled; DOF 1 is degenerate: Delta changes)
      sys.SetStart(start);
    }
    sys.InitialState(x);
    if (change == Change::kMidRun) {
      x = x_mid;
      x(0) += 1e-9 * static_cast<double>(plan_count) * std::abs(sys.model().s_start);
    }
    // Off the path: a start state 1e-6 of the displacement beside the
    // start (the demonstration-frame start differs: the key never matches).
    if (change == Change::kOffPath) x(1) += 1e-6 * (1.0 + k % 10) * (g0(0) - y0(0));
    const SpeedProfile& p = planner.Plan(ProfileDirection::kForward, x, 0.0);
    if (p.status != ProfileStatus::kOptimal) state.SkipWithError(p.message.c_str());
    tightenings += p.tightenings;
    rolled_out += p.rolled_out_intervals;
    midpoint += p.midpoint_intervals;
    reused += p.geometry_reused ? 1.0 : 0.0;
    reused_intervals += p.reused_intervals;
    plans += 1.0;
    benchmark::DoNotOptimize(p.traversal_time);
  }
  const double np = std::max(1.0, plans);
  state.counters["tightenings"] = tightenings / np;
  state.counters["rolled_out"] = rolled_out / np;
  state.counters["midpoint"] = midpoint / np;
  state.counters["reused"] = reused / np;
  state.counters["reused_intervals"] = reused_intervals / np;
  state.SetLabel(LasaDemo("Angle") ? "Angle, n=1000" : "synthetic 2-DOF (no REVDMP_DATA_DIR), n=1000");
}

void BM_ProfileReplan(benchmark::State& state) {
  Replan(state, ReplanOptions(static_cast<int>(state.range(0)), static_cast<int>(state.range(1))), Change::kGoal);
}
BENCHMARK(BM_ProfileReplan)
    ->Args({1, 0})
    ->Args({4, 0})
    ->Args({16, 0})
    ->Args({16, 1})
    ->Args({16, 2})
    ->Args({16, 3})
    ->Args({16, 4})
    ->Unit(benchmark::kMicrosecond);

void BM_ProfileReplanStart(benchmark::State& state) { Replan(state, ReplanOptions(16, 3), Change::kStart); }
BENCHMARK(BM_ProfileReplanStart)->Unit(benchmark::kMicrosecond);

void BM_ProfileColdPlan(benchmark::State& state) { Replan(state, ReplanOptions(16, 3), Change::kOffPath); }
BENCHMARK(BM_ProfileColdPlan)->Unit(benchmark::kMicrosecond);

void BM_ProfileReplanDegenerate(benchmark::State& state) { Replan(state, ReplanOptions(16, 3), Change::kDegenerateGoal); }
BENCHMARK(BM_ProfileReplanDegenerate)->Unit(benchmark::kMicrosecond);

void BM_ProfileReplanMidRun(benchmark::State& state) { Replan(state, ReplanOptions(16, 3), Change::kMidRun); }
BENCHMARK(BM_ProfileReplanMidRun)->Unit(benchmark::kMicrosecond);

void BM_ProfileIpopt(benchmark::State& state) {
  SpeedProfileOptions so;
  so.intervals = static_cast<int>(state.range(0));
  so.check_subdivisions = 1;
  SpeedProfilePlanner planner(AngleModel(), so);
  const ProfileLimits lim = LimitsFor(planner);
  planner.SetLimits(lim);
  planner.Plan(ProfileDirection::kForward);
  for (auto _ : state) {
    const IpoptProfileResult r = SolveProfileIpopt(planner.geometry(), so.intervals, lim, 0.0, true, IpoptProfileOptions{});
    if (!r.converged) state.SkipWithError(r.message.c_str());
    benchmark::DoNotOptimize(r.traversal_time);
  }
}
BENCHMARK(BM_ProfileIpopt)->Arg(1000)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace revdmp::bench
