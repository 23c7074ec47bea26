// Re-planning a time-optimal speed profile (speed_profile.hpp): a new goal
// on the Angle demonstration (LASA demo 0, 2 DOF, N = 50), 1000-point grid,
// velocity limits at 70 % and acceleration limits at 50 % of the path's
// peaks. Arg 0: check points per interval c (1 = grid only, no check;
// 16 = the default dense check); arg 1: the check's geometry (0 = the
// rollout on the fine grid, the off-line default; 1 = interpolated, the
// online setting; 2 = interpolated and the previous plan's tightening
// reused). Plan() includes the path
// geometry (the RK4 rollout of the model's own right-hand side for the new
// goal), the reachability passes and the check. Also the Ipopt
// transcription of the same problem (grid only), for comparison.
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

void BM_ProfileReplan(benchmark::State& state) {
  SpeedProfileOptions so;
  so.intervals = 1000;
  so.check_subdivisions = static_cast<int>(state.range(0));
  so.check_geometry = state.range(1) == 0 ? CheckGeometry::kRollout : CheckGeometry::kInterpolated;
  so.reuse_tightening = state.range(1) == 2;
  SpeedProfilePlanner planner(AngleModel(), so);
  planner.SetLimits(LimitsFor(planner));
  const Eigen::VectorXd g0 = planner.system().goal();
  Eigen::VectorXd goal = g0;
  int k = 0;
  double tightenings = 0.0, rolled_out = 0.0, midpoint = 0.0, plans = 0.0;
  for (auto _ : state) {
    goal(0) = g0(0) * (1.0 + 0.01 * (k++ % 10));  // a new goal each time: a new path
    planner.system().SetGoal(goal);
    const SpeedProfile& p = planner.Plan(ProfileDirection::kForward);
    if (p.status != ProfileStatus::kOptimal) state.SkipWithError(p.message.c_str());
    tightenings += p.tightenings;
    rolled_out += p.rolled_out_intervals;
    midpoint += p.midpoint_intervals;
    plans += 1.0;
    benchmark::DoNotOptimize(p.traversal_time);
  }
  state.counters["tightenings"] = tightenings / std::max(1.0, plans);
  state.counters["rolled_out"] = rolled_out / std::max(1.0, plans);
  state.counters["midpoint"] = midpoint / std::max(1.0, plans);
  state.SetLabel(LasaDemo("Angle") ? "Angle, n=1000" : "synthetic 2-DOF (no REVDMP_DATA_DIR), n=1000");
}
BENCHMARK(BM_ProfileReplan)
    ->Args({1, 0})
    ->Args({4, 0})
    ->Args({16, 0})
    ->Args({16, 1})
    ->Args({16, 2})
    ->Unit(benchmark::kMicrosecond);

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
