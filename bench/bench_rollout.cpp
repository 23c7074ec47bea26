// Whole rollouts of the Angle demonstration (LASA demo 0, 2 DOF, 1000
// samples, 2.45 s; N = 50) per integrator, with outputs at the demonstration's
// own time stamps (Rollout(), trajectory stored), and the sweep throughput:
// learn + CVODE rollout + ReproductionErrors per point, over the 30 LASA
// shapes x basis counts, with 1 or 2 std::thread workers.
#include <benchmark/benchmark.h>

#include <atomic>
#include <thread>

#include "revdmp/workflow/metrics.hpp"
#include "revdmp/workflow/prepare.hpp"
#include "revdmp/workflow/rollout.hpp"
#include "bench_common.hpp"

namespace revdmp::bench {
namespace {

REVDMP_BENCH_NOINLINE void CallRollout(MovementSystem& sys, const RolloutOptions& o, IntegratorStats* stats) {
  Trajectory tr = Rollout(sys, o);
  benchmark::DoNotOptimize(tr.y.data());
  benchmark::ClobberMemory();
  *stats = tr.stats;
}

enum Kind : int64_t { kCvodeBdf = 0, kCvodeAdams = 1, kRk4 = 2, kEuler = 3 };
const char* KindName(int64_t k) {
  switch (k) {
    case kCvodeBdf: return "cvode-bdf rtol=1e-8";
    case kCvodeAdams: return "cvode-adams rtol=1e-8";
    case kRk4: return "rk4 h=1ms";
    default: return "euler h=1ms";
  }
}
RolloutOptions OptionsFor(int64_t kind) {
  RolloutOptions o;  // CVODE BDF, rtol 1e-8, atol 1e-10 (the defaults)
  if (kind == kCvodeAdams) o.cvode.method = CvodeOptions::Method::kAdams;
  if (kind == kRk4) o.integrator = IntegratorKind::kRk4;
  if (kind == kEuler) o.integrator = IntegratorKind::kEuler;
  o.step = 0.001;
  return o;
}

template <typename System, typename Model>
void RolloutBench(benchmark::State& state, const Demonstration& demo, const Model& model) {
  System sys(model);
  RolloutOptions o = OptionsFor(state.range(0));
  o.output_times = demo.t.array() - demo.t(0);
  IntegratorStats stats;
  for (auto _ : state) CallRollout(sys, o, &stats);
  state.SetLabel(KindName(state.range(0)));
  state.counters["rhs"] = static_cast<double>(stats.rhs_evaluations);
  state.counters["steps"] = static_cast<double>(stats.steps);
  state.counters["jac"] = static_cast<double>(stats.jacobian_evaluations);
  state.counters["roots"] = static_cast<double>(stats.root_returns);
  // Reproduction error (max over DOFs of the RMSE, % of range).
  const std::vector<DofErrors> e = ReproductionErrors(sys, demo, o);
  double rmse = 0.0;
  for (const auto& d : e) rmse = std::max(rmse, d.rmse_pct());
  state.counters["rmse_pct"] = rmse;
}

void BM_RolloutRdmpAngle(benchmark::State& state) {
  const Demonstration* demo = LasaDemo("Angle");
  if (!demo) return state.SkipWithError("REVDMP_DATA_DIR/lasa/Angle.mat not found");
  static const RdmpModel model = LearnRdmp(*demo, RdmpOpts(50));
  RolloutBench<RdmpSystem>(state, *demo, model);
}
BENCHMARK(BM_RolloutRdmpAngle)->ArgName("integrator")->DenseRange(0, 3)->Unit(benchmark::kMicrosecond);

void BM_RolloutDmpAngle(benchmark::State& state) {
  const Demonstration* demo = LasaDemo("Angle");
  if (!demo) return state.SkipWithError("REVDMP_DATA_DIR/lasa/Angle.mat not found");
  static const DmpModel model = LearnDmp(*demo, DmpOpts(50));
  RolloutBench<DmpSystem>(state, *demo, model);
}
BENCHMARK(BM_RolloutDmpAngle)->ArgName("integrator")->DenseRange(0, 3)->Unit(benchmark::kMicrosecond);

// ------------------------------------------------------------------ sweep --

constexpr int kSweepPoints = 1000;

/// Point p: shape p % 30, basis count 10 + 2 (p / 30) (10 ... 76).
struct SweepPoint {
  const Demonstration* demo;
  int basis;
};

std::vector<SweepPoint> SweepPoints() {
  std::vector<SweepPoint> pts;
  const auto& shapes = LasaShapes();
  for (int p = 0; p < kSweepPoints; ++p) {
    const Demonstration* d = LasaDemo(shapes[static_cast<size_t>(p) % shapes.size()]);
    if (!d) return {};
    pts.push_back({d, 10 + 2 * (p / static_cast<int>(shapes.size()))});
  }
  return pts;
}

/// One sweep point: learn, roll out through CVODE (BDF, rtol 1e-8) at the
/// demonstration's time stamps, errors. Returns the worst RMSE [% of range].
REVDMP_BENCH_NOINLINE double SweepPointWork(const SweepPoint& p) {
  const RdmpModel model = LearnRdmp(*p.demo, RdmpOpts(p.basis));
  RdmpSystem sys(model);
  const std::vector<DofErrors> e = ReproductionErrors(sys, *p.demo, RolloutOptions{});
  double worst = 0.0;
  for (const auto& d : e) worst = std::max(worst, d.rmse_pct());
  benchmark::DoNotOptimize(worst);
  return worst;
}

/// Runs all points on `threads` workers that take the next point from a
/// shared counter (demonstrations are shared read-only; every worker learns
/// its own models and owns its systems and integrators).
double RunSweep(const std::vector<SweepPoint>& pts, int threads, std::atomic<int>* failures) {
  std::atomic<int> next{0};
  std::vector<double> worst(static_cast<size_t>(threads), 0.0);
  auto work = [&](int id) {
    for (int i; (i = next.fetch_add(1)) < static_cast<int>(pts.size());) {
      try {
        worst[static_cast<size_t>(id)] = std::max(worst[static_cast<size_t>(id)], SweepPointWork(pts[static_cast<size_t>(i)]));
      } catch (const std::exception&) {
        failures->fetch_add(1);
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(work, t);
  work(0);
  for (auto& th : pool) th.join();
  double w = 0.0;
  for (double v : worst) w = std::max(w, v);
  return w;
}

void BM_Sweep(benchmark::State& state) {
  const std::vector<SweepPoint> pts = SweepPoints();
  if (pts.empty()) return state.SkipWithError("REVDMP_DATA_DIR/lasa not found");
  const int threads = static_cast<int>(state.range(0));
  std::atomic<int> failures{0};
  double worst = 0.0;
  for (auto _ : state) worst = RunSweep(pts, threads, &failures);
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(pts.size()));
  state.counters["points"] = static_cast<double>(pts.size());
  state.counters["workers"] = threads;
  state.counters["failures"] = failures.load();
  state.counters["worst_rmse_pct"] = worst;
}
// One iteration = the whole 1000-point sweep (seconds); wall-clock time.
BENCHMARK(BM_Sweep)->ArgName("workers")->Arg(1)->Arg(2)->Iterations(1)->UseRealTime()->Unit(benchmark::kMillisecond);

/// Loading and preparing the 30 LASA files (demo 0), for the sweep's total:
/// done once before the workers start.
void BM_LoadLasa30(benchmark::State& state) {
  if (DataDir().empty()) return state.SkipWithError("REVDMP_DATA_DIR not set");
  for (auto _ : state) {
    for (const auto& s : LasaShapes()) {
      PrepareOptions prep;
      std::vector<std::string> notes;
      Demonstration d = PrepareDemonstration(DataDir() + "/lasa/" + s + ".mat", prep, &notes);
      benchmark::DoNotOptimize(d.y.data());
    }
  }
}
BENCHMARK(BM_LoadLasa30)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace revdmp::bench
