// Fitting time of ceres-trajectory (solvers/revdmp/solvers/ceres_fit.hpp), the figure
// in analysis/fit_report.md: a 3-DOF, 1000-sample demonstration with N = 50,
// default CeresFitOptions (all parameters free, at most 100 Levenberg-
// Marquardt iterations per stage, the stall test), 1 and 2 threads; and ls
// on the same demonstration for contrast. Demonstrations: the synthetic
// sums of sines of bench_common.hpp (3 DOF, K = 1000, T = 2.45 s) and, with
// REVDMP_DATA_DIR, the robot3d file 3D_viapoint_1.mat (first demonstration,
// 3 DOF, glitches repaired; its own samples), and the UR log of issue 20
// (ur_pose/task_down_2.csv, x, y, z). BM_FitTrajectoryToConvergence: the same
// fits without the stall test, until Ceres' own tests end them. BM_FitTrajectorySinesVariant:
// the alternatives of docs/benchmarks.md §8 on the sines (variant 1: the
// earlier Jet derivatives, 2: DENSE_NORMAL_CHOLESKY, 3: DENSE_QR, 4: residual
// blocks not compressed, the fit before the compression; also on robot3d).
//
// Gain tuning (src/revdmp/workflow/tuning.hpp, solvers/revdmp/solvers): the
// synthetic 2-DOF sums of sines (K = 200), velocity limit 90 % of the
// default-gain peak speed, free alpha_z, m, alpha_y, lambda, with Ipopt and
// NLopt's SLSQP (the two fastest of analysis/tune_report.md); the whole
// TuneGains call (solve, dense CVODE check, refinement).
//
// One fit or solve takes seconds, so each benchmark runs one iteration per
// repetition; wall-clock (UseRealTime) and process CPU time are reported,
// with counters for the Ceres iterations, the termination and the final RMS
// error of the rollout (% of range).
#include <benchmark/benchmark.h>

#include "revdmp/workflow/prepare.hpp"
#include "bench_common.hpp"
#include "revdmp/workflow/tuning.hpp"
#include "revdmp/solvers/ceres_fit.hpp"

namespace revdmp::bench {
namespace {

// The CLI's allocator policy, as in the other benchmark programs (before
// 2026-12-22 this program ran with glibc's default: nothing linked it).
[[maybe_unused]] const bool kPolicy = CliMemoryPolicy();

// A demonstration of REVDMP_DATA_DIR prepared as the CLI does (glitches
// repaired if asked), cached; null without the data.
const Demonstration* DataDemo(const std::string& file, bool repair) {
  static std::map<std::string, std::unique_ptr<Demonstration>> cache;
  auto it = cache.find(file);
  if (it != cache.end()) return it->second.get();
  std::unique_ptr<Demonstration> d;
  if (!DataDir().empty()) {
    PrepareOptions p;
    if (repair) p.glitches = GlitchPolicy::kRepair;
    std::vector<std::string> notes;
    try {
      d = std::make_unique<Demonstration>(PrepareDemonstration(DataDir() + "/" + file, p, &notes));
    } catch (const std::exception&) {
      d.reset();
    }
  }
  return (cache[file] = std::move(d)).get();
}

const Demonstration* RobotDemo() { return DataDemo("robot3d/3D_viapoint_1.mat", true); }

// The UR case of issue 20: the x, y, z columns of ur_pose/task_down_2.csv
// (880 samples), as `revdmp learn` reads a CSV of those columns.
const Demonstration* UrDemo() {
  static const Demonstration* demo = [] () -> const Demonstration* {
    const Demonstration* all = DataDemo("ur_pose/task_down_2.csv", false);
    if (!all) return nullptr;
    auto* d = new Demonstration(*all);
    d->y = d->y.leftCols(3).eval();
    if (d->yd.size()) d->yd = d->yd.leftCols(3).eval();
    d->dof_names.resize(3);
    return d;
  }();
  return demo;
}

const Demonstration& Sines() {
  static const Demonstration demo = SineDemo(3, 1000);
  return demo;
}

/// Variants of the fit (the second argument of the variant benchmarks).
enum Variant { kDefault = 0, kJets = 1, kDenseNormalCholesky = 2, kDenseQr = 3, kUncompressed = 4 };
const char* VariantName(int v) {
  switch (v) {
    case kJets: return "jet sensitivities";
    case kDenseNormalCholesky: return "DENSE_NORMAL_CHOLESKY";
    case kDenseQr: return "DENSE_QR";
    case kUncompressed: return "uncompressed residual blocks";
    default: return "default";
  }
}

void RunFit(benchmark::State& state, const Demonstration& demo, FitMethod method, int variant = kDefault,
            int max_iterations = 0) {
  RdmpOptions o;
  o.basis_count = 50;
  CeresFitOptions fo;
  fo.num_threads = static_cast<int>(state.range(0));
  if (max_iterations > 0) {  // to convergence by Ceres' own tests: no stall test
    fo.max_num_iterations = max_iterations;
    fo.stall_tolerance = 0.0;
  }
  if (variant == kJets) fo.jet_sensitivities = true;
  if (variant == kDenseNormalCholesky) fo.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;
  if (variant == kDenseQr) fo.linear_solver_type = ceres::DENSE_QR;
  if (variant == kUncompressed) fo.compress_residuals = false;
  CeresFitSummary s;
  for (auto _ : state) {
    RdmpModel m = FitRdmp(demo, o, method, fo, &s);
    benchmark::DoNotOptimize(m.w_fwd.data());
  }
  state.counters["K"] = demo.samples();
  state.counters["D"] = demo.dofs();
  state.counters["iterations"] = s.iterations;
  state.counters["converged"] = s.converged ? 1 : 0;
  state.counters["rms_pct_start"] = s.initial_error_pct;
  state.counters["rms_pct_final"] = s.final_error_pct;
  state.counters["cost_final"] = s.final_cost;
  state.SetLabel(ToString(method) + (variant == kDefault ? "" : std::string(", ") + VariantName(variant)));
}

void BM_FitTrajectorySines3x1000N50(benchmark::State& state) { RunFit(state, Sines(), FitMethod::kCeresTrajectory); }
void BM_FitTrajectoryRobot3dN50(benchmark::State& state) {
  const Demonstration* d = RobotDemo();
  if (!d) return state.SkipWithError("REVDMP_DATA_DIR/robot3d/3D_viapoint_1.mat not found");
  RunFit(state, *d, FitMethod::kCeresTrajectory);
}
// The robot3d case without the compression (issue 20's before/after in one binary).
void BM_FitTrajectoryRobot3dVariant(benchmark::State& state) {
  const Demonstration* d = RobotDemo();
  if (!d) return state.SkipWithError("REVDMP_DATA_DIR/robot3d/3D_viapoint_1.mat not found");
  RunFit(state, *d, FitMethod::kCeresTrajectory, static_cast<int>(state.range(1)));
}
BENCHMARK(BM_FitTrajectoryRobot3dVariant)->ArgNames({"threads", "variant"})->Args({1, kUncompressed})
    ->Args({2, kUncompressed})->Iterations(1)->Repetitions(2)->UseRealTime()->MeasureProcessCPUTime()
    ->Unit(benchmark::kSecond);
void BM_FitLsSines3x1000N50(benchmark::State& state) { RunFit(state, Sines(), FitMethod::kLeastSquares); }
void BM_FitTrajectoryUrN50(benchmark::State& state) {
  const Demonstration* d = UrDemo();
  if (!d) return state.SkipWithError("REVDMP_DATA_DIR/ur_pose/task_down_2.csv not found");
  RunFit(state, *d, FitMethod::kCeresTrajectory);
}
BENCHMARK(BM_FitTrajectoryUrN50)->ArgName("threads")->Arg(1)->Arg(2)->Iterations(1)->Repetitions(2)
    ->UseRealTime()->MeasureProcessCPUTime()->Unit(benchmark::kSecond);
// Issue 20's target: the fits run until Ceres' own tests end them (stall test
// off, at most 2000 iterations per stage); counter converged = 1 if they did.
// Cases: 0 the sines, 1 robot3d 3D_viapoint_1, 2 UR task_down_2 x, y, z.
void BM_FitTrajectoryToConvergence(benchmark::State& state) {
  const int c = static_cast<int>(state.range(1));
  const Demonstration* d = c == 0 ? &Sines() : c == 1 ? RobotDemo() : UrDemo();
  if (!d) return state.SkipWithError("REVDMP_DATA_DIR data not found");
  RunFit(state, *d, FitMethod::kCeresTrajectory, kDefault, 2000);
}
BENCHMARK(BM_FitTrajectoryToConvergence)->ArgNames({"threads", "case"})->Args({2, 0})->Args({2, 1})->Args({2, 2})
    ->Iterations(1)->UseRealTime()->MeasureProcessCPUTime()->Unit(benchmark::kSecond);

BENCHMARK(BM_FitTrajectorySines3x1000N50)->ArgName("threads")->Arg(1)->Arg(2)->Iterations(1)->Repetitions(2)
    ->UseRealTime()->MeasureProcessCPUTime()->Unit(benchmark::kSecond);
BENCHMARK(BM_FitTrajectoryRobot3dN50)->ArgName("threads")->Arg(1)->Arg(2)->Iterations(1)->Repetitions(2)
    ->UseRealTime()->MeasureProcessCPUTime()->Unit(benchmark::kSecond);
// The alternatives compared in docs/benchmarks.md (issue 20): derivative path and linear solver.
void BM_FitTrajectorySinesVariant(benchmark::State& state) {
  RunFit(state, Sines(), FitMethod::kCeresTrajectory, static_cast<int>(state.range(1)));
}
BENCHMARK(BM_FitTrajectorySinesVariant)->ArgNames({"threads", "variant"})->Args({1, kJets})
    ->Args({1, kDenseNormalCholesky})->Args({1, kDenseQr})->Args({1, kUncompressed})->Args({2, kUncompressed})->Iterations(1)->UseRealTime()->MeasureProcessCPUTime()
    ->Unit(benchmark::kSecond);
BENCHMARK(BM_FitLsSines3x1000N50)->ArgName("threads")->Arg(1)->UseRealTime()->Unit(benchmark::kMillisecond);

void RunTune(benchmark::State& state, TuneSolver solver) {
  const Demonstration demo = SineDemo(2, 200);
  tuning::GainProblemOptions probe;
  probe.v_max = Eigen::VectorXd::Ones(2);
  const Eigen::VectorXd peak = CheckLimits(LearnRdmp(demo, {}), probe, 5e-4).peak_speed;
  TuneOptions o;
  o.problem.v_max = 0.9 * peak;
  o.problem.free = tuning::ParseGainList("alpha_z,m,alpha_y,lambda");
  o.solver = solver;
  TuneSummary s;
  for (auto _ : state) {
    RdmpModel tuned;
    s = TuneGains(demo, {}, o, &tuned);
    benchmark::DoNotOptimize(tuned.w_fwd.data());
  }
  if (s.status != TuneStatus::kFeasible) state.SkipWithError("the tuning did not end feasible");
  state.counters["evaluations"] = static_cast<double>(s.function_evaluations);
  state.counters["iterations"] = s.iterations;
  state.counters["lambda"] = s.final_gains[tuning::Gain::kTimeScale];
  state.SetLabel(ToString(solver));
}
void BM_TuneIpoptSines2x200(benchmark::State& state) { RunTune(state, TuneSolver::kIpopt); }
void BM_TuneSlsqpSines2x200(benchmark::State& state) { RunTune(state, TuneSolver::kNloptSlsqp); }
BENCHMARK(BM_TuneIpoptSines2x200)->Iterations(1)->Repetitions(2)->UseRealTime()->MeasureProcessCPUTime()
    ->Unit(benchmark::kSecond);
BENCHMARK(BM_TuneSlsqpSines2x200)->Iterations(1)->Repetitions(2)->UseRealTime()->MeasureProcessCPUTime()
    ->Unit(benchmark::kSecond);

// Issue 20's tuning cases on real data (REVDMP_DATA_DIR): LASA Angle (first
// demonstration, 2 DOF, 1000 samples) under --vmax 20,20 and robot3d
// 3D_viapoint_1 (glitches repaired, 3 DOF) under --vmax 0.08,0.4,0.4, both
// with --free alpha_z,m,alpha_y,lambda and every other option at the CLI's
// defaults: the whole TuneGains call as `revdmp tune` makes it. Counters: the
// objective reached, the dense check's max |v|/v_max, the time scale, the
// optimiser's iterations and evaluations.
struct TuneCase {
  const char* file;
  bool repair;
  std::vector<double> v_max;
};
const TuneCase kAngle{"lasa/Angle.mat", false, {20.0, 20.0}};
const TuneCase kViapoint{"robot3d/3D_viapoint_1.mat", true, {0.08, 0.4, 0.4}};

void RunTuneCase(benchmark::State& state, const TuneCase& c, TuneSolver solver) {
  const Demonstration* demo = DataDemo(c.file, c.repair);
  if (!demo) return state.SkipWithError((std::string("REVDMP_DATA_DIR/") + c.file + " not found").c_str());
  TuneOptions o;
  o.problem.v_max = Eigen::Map<const Eigen::VectorXd>(c.v_max.data(), static_cast<Eigen::Index>(c.v_max.size()));
  o.problem.free = tuning::ParseGainList("alpha_z,m,alpha_y,lambda");
  o.solver = solver;
  TuneSummary s;
  for (auto _ : state) {
    RdmpModel tuned;
    s = TuneGains(*demo, {}, o, &tuned);
    benchmark::DoNotOptimize(tuned.w_fwd.data());
  }
  if (s.status != TuneStatus::kFeasible) state.SkipWithError("the tuning did not end feasible");
  state.counters["objective"] = s.final_objective;
  state.counters["dense_ratio"] = s.final_check.velocity_ratio;
  state.counters["lambda"] = s.final_gains[tuning::Gain::kTimeScale];
  state.counters["iterations"] = s.iterations;
  state.counters["evaluations"] = static_cast<double>(s.function_evaluations);
  state.counters["constraints"] = s.constraints;
  state.SetLabel(ToString(solver));
}
void BM_TuneIpoptAngle(benchmark::State& state) { RunTuneCase(state, kAngle, TuneSolver::kIpopt); }
void BM_TuneSlsqpAngle(benchmark::State& state) { RunTuneCase(state, kAngle, TuneSolver::kNloptSlsqp); }
void BM_TuneIpoptViapoint1(benchmark::State& state) { RunTuneCase(state, kViapoint, TuneSolver::kIpopt); }
void BM_TuneSlsqpViapoint1(benchmark::State& state) { RunTuneCase(state, kViapoint, TuneSolver::kNloptSlsqp); }
BENCHMARK(BM_TuneIpoptAngle)->Iterations(1)->Repetitions(2)->UseRealTime()->MeasureProcessCPUTime()
    ->Unit(benchmark::kSecond);
BENCHMARK(BM_TuneSlsqpAngle)->Iterations(1)->Repetitions(2)->UseRealTime()->MeasureProcessCPUTime()
    ->Unit(benchmark::kSecond);
BENCHMARK(BM_TuneIpoptViapoint1)->Iterations(1)->Repetitions(2)->UseRealTime()->MeasureProcessCPUTime()
    ->Unit(benchmark::kSecond);
BENCHMARK(BM_TuneSlsqpViapoint1)->Iterations(1)->Repetitions(2)->UseRealTime()->MeasureProcessCPUTime()
    ->Unit(benchmark::kSecond);

// One evaluation of the program on the Angle case (all sample points),
// values only and with derivatives, at points alternating between u = 0 and
// a small step (the problem caches on u): the per-evaluation cost behind the
// totals above.
void RunTuneEvaluate(benchmark::State& state, bool derivatives) {
  const Demonstration* demo = DataDemo(kAngle.file, kAngle.repair);
  if (!demo) return state.SkipWithError("REVDMP_DATA_DIR/lasa/Angle.mat not found");
  tuning::GainProblemOptions o;
  o.v_max = Eigen::Vector2d(20.0, 20.0);
  o.free = tuning::ParseGainList("alpha_z,m,alpha_y,lambda");
  tuning::GainProblem p(*demo, {}, o);
  Eigen::VectorXd u = p.InitialPoint();
  u(3) = -0.5;
  int k = 0;
  for (auto _ : state) {
    u(0) = (k++ % 2) ? 1e-3 : 0.0;
    benchmark::DoNotOptimize(p.Evaluate(u, derivatives).objective);
  }
  state.counters["constraints"] = p.num_all_constraints();
}
void BM_TuneEvaluateValueAngle(benchmark::State& state) { RunTuneEvaluate(state, false); }
void BM_TuneEvaluateDerivativesAngle(benchmark::State& state) { RunTuneEvaluate(state, true); }
BENCHMARK(BM_TuneEvaluateValueAngle)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_TuneEvaluateDerivativesAngle)->UseRealTime()->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace revdmp::bench
