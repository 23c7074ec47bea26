// Per-evaluation stages: basis evaluation, right-hand side (Derivatives),
// Jacobian, and one fixed-step integrator step (rk4 / euler), for the
// reversible DMP and the classic DMP. Arguments: /D/N (DOFs, basis count).
//
// Every measured call goes through a non-inlined wrapper and its outputs are
// passed to benchmark::DoNotOptimize + ClobberMemory, so the compiler can
// neither hoist nor drop the work. Models, systems, integrators and states are
// built once per benchmark run, outside the timed loop.
#include <benchmark/benchmark.h>

#include <cmath>
#include <vector>

#include "revdmp/workflow/rollout.hpp"
#include "bench_common.hpp"
#include "revdmp/fixed_step.hpp"

namespace revdmp::bench {
namespace {

// ---------------------------------------------------------------- wrappers --

REVDMP_BENCH_NOINLINE void CallEvaluate(const GaussianBasis& b, double q, Eigen::VectorXd& phi) {
  b.Evaluate(q, phi);
  benchmark::DoNotOptimize(phi.data());
  benchmark::ClobberMemory();
}

REVDMP_BENCH_NOINLINE void CallEvaluateWithDerivative(const GaussianBasis& b, double q, Eigen::VectorXd& phi,
                                                      Eigen::VectorXd& dphi) {
  b.EvaluateWithDerivative(q, phi, dphi);
  benchmark::DoNotOptimize(phi.data());
  benchmark::DoNotOptimize(dphi.data());
  benchmark::ClobberMemory();
}

REVDMP_BENCH_NOINLINE void CallDerivatives(OdeSystem& sys, const Eigen::VectorXd& x, Eigen::VectorXd& xdot) {
  sys.Derivatives(0.0, x, xdot);
  benchmark::DoNotOptimize(xdot.data());
  benchmark::ClobberMemory();
}

REVDMP_BENCH_NOINLINE void CallJacobian(OdeSystem& sys, const Eigen::VectorXd& x, Eigen::MatrixXd& J) {
  sys.Jacobian(0.0, x, J);
  benchmark::DoNotOptimize(J.data());
  benchmark::ClobberMemory();
}

REVDMP_BENCH_NOINLINE bool CallStep(FixedStepIntegrator& integ, double h) {
  const bool ok = integ.Step(h);
  benchmark::DoNotOptimize(integ.state().data());
  benchmark::ClobberMemory();
  return ok;
}

// ----------------------------------------------------------------- helpers --

/// Phase values the basis sees along a forward run at n uniform times.
std::vector<double> RdmpPhases(const RdmpModel& m, int n) {
  std::vector<double> q;
  for (int i = 0; i < n; ++i) q.push_back(std::tanh(m.s_start + m.options.alpha_z * m.duration * i / (n - 1)));
  return q;
}
std::vector<double> DmpPhases(const DmpModel& m, int n) {
  std::vector<double> q;
  for (int i = 0; i < n; ++i) q.push_back(std::exp(-m.alpha_x * static_cast<double>(i) / (n - 1)));
  return q;
}

/// States along a forward RK4 run (n of them, uniform in time).
std::vector<Eigen::VectorXd> StatesAlong(MovementSystem& sys, int n) {
  RolloutOptions o;
  o.integrator = IntegratorKind::kRk4;
  o.step = kStep;
  o.output_times = Eigen::VectorXd::LinSpaced(n, 0.0, sys.nominal_duration());
  const Trajectory tr = Rollout(sys, o);
  std::vector<Eigen::VectorXd> xs;
  for (int k = 0; k < n; ++k) xs.push_back(tr.state.row(k).transpose());
  return xs;
}

constexpr int kSamples = 64;  // phases / states cycled through (power of 2)

void Label(benchmark::State& state, int D, int N) {
  state.counters["D"] = D;
  state.counters["N"] = N;
}

// ------------------------------------------------------------------- basis --

void BM_BasisEvaluate(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  const RdmpModel& m = SineRdmp(2, N);
  const std::vector<double> qs = RdmpPhases(m, kSamples);
  Eigen::VectorXd phi(N);
  unsigned i = 0;
  for (auto _ : state) CallEvaluate(m.basis, qs[i++ & (kSamples - 1)], phi);
  Label(state, 0, N);
}
BENCHMARK(BM_BasisEvaluate)->ArgName("N")->Arg(10)->Arg(20)->Arg(50)->Arg(100)->Arg(200)->Arg(500);

void BM_BasisEvaluateWithDerivative(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  const RdmpModel& m = SineRdmp(2, N);
  const std::vector<double> qs = RdmpPhases(m, kSamples);
  Eigen::VectorXd phi(N), dphi(N);
  unsigned i = 0;
  for (auto _ : state) CallEvaluateWithDerivative(m.basis, qs[i++ & (kSamples - 1)], phi, dphi);
  Label(state, 0, N);
}
BENCHMARK(BM_BasisEvaluateWithDerivative)->ArgName("N")->Arg(10)->Arg(50)->Arg(100)->Arg(500);

void BM_DmpBasisEvaluate(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  const DmpModel& m = SineDmp(2, N);
  const std::vector<double> qs = DmpPhases(m, kSamples);
  Eigen::VectorXd phi(N);
  unsigned i = 0;
  for (auto _ : state) CallEvaluate(m.basis, qs[i++ & (kSamples - 1)], phi);
  Label(state, 0, N);
}
BENCHMARK(BM_DmpBasisEvaluate)->ArgName("N")->Arg(50);

// -------------------------------------------------- right-hand side, Jacobian --

template <typename System, typename Model>
void DerivativesBench(benchmark::State& state, const Model& model, int D, int N) {
  System sys(model);
  const std::vector<Eigen::VectorXd> xs = StatesAlong(sys, kSamples);
  Eigen::VectorXd xdot(sys.state_size());
  sys.SetSpeed(1.0);
  unsigned i = 0;
  for (auto _ : state) CallDerivatives(sys, xs[i++ & (kSamples - 1)], xdot);
  Label(state, D, N);
}

void BM_RdmpDerivatives(benchmark::State& state) {
  const int D = static_cast<int>(state.range(0)), N = static_cast<int>(state.range(1));
  DerivativesBench<RdmpSystem>(state, SineRdmp(D, N), D, N);
}
BENCHMARK(BM_RdmpDerivatives)->ArgNames({"D", "N"})->Args({2, 50})->Args({7, 50});

void BM_DmpDerivatives(benchmark::State& state) {
  const int D = static_cast<int>(state.range(0)), N = static_cast<int>(state.range(1));
  DerivativesBench<DmpSystem>(state, SineDmp(D, N), D, N);
}
BENCHMARK(BM_DmpDerivatives)->ArgNames({"D", "N"})->Args({2, 50})->Args({7, 50});

template <typename System, typename Model>
void JacobianBench(benchmark::State& state, const Model& model, int D, int N) {
  System sys(model);
  const std::vector<Eigen::VectorXd> xs = StatesAlong(sys, kSamples);
  Eigen::MatrixXd J(sys.state_size(), sys.state_size());
  unsigned i = 0;
  for (auto _ : state) CallJacobian(sys, xs[i++ & (kSamples - 1)], J);
  Label(state, D, N);
}

void BM_RdmpJacobian(benchmark::State& state) {
  const int D = static_cast<int>(state.range(0)), N = static_cast<int>(state.range(1));
  JacobianBench<RdmpSystem>(state, SineRdmp(D, N), D, N);
}
BENCHMARK(BM_RdmpJacobian)->ArgNames({"D", "N"})->Args({2, 50})->Args({7, 50});

void BM_DmpJacobian(benchmark::State& state) {
  const int D = static_cast<int>(state.range(0)), N = static_cast<int>(state.range(1));
  JacobianBench<DmpSystem>(state, SineDmp(D, N), D, N);
}
BENCHMARK(BM_DmpJacobian)->ArgNames({"D", "N"})->Args({2, 50});

// --------------------------------------------------------- fixed-step steps --

/// Fixture: one system and one integrator, reset to the initial state once
/// per nominal duration (T / h steps, at 1 kHz), so that the phase sweeps its
/// whole range as in a real rollout instead of running past its end (where
/// the gating is switched off and the step is cheaper). Reset does not
/// allocate (same sizes) and costs less than one step every ~2450.
template <typename System>
class StepFixture {
 public:
  template <typename Model>
  StepFixture(const Model& model, FixedStepMethod method)
      : sys_(model), integ_(method, kStep), x0_(sys_.state_size()) {
    sys_.InitialState(x0_);
    sys_.SetSpeed(1.0);
    integ_.Reset(sys_, 0.0, x0_);
    period_ = static_cast<long>(std::floor(sys_.nominal_duration() / kStep));
  }
  void Run(benchmark::State& state) {
    long k = 0;
    for (auto _ : state) {
      if (!CallStep(integ_, kStep)) {
        state.SkipWithError("step failed");
        break;
      }
      if (++k == period_) {
        k = 0;
        integ_.Reset(sys_, 0.0, x0_);
      }
    }
  }

 private:
  System sys_;
  FixedStepIntegrator integ_;
  Eigen::VectorXd x0_;
  long period_ = 1;
};

template <typename System, typename Model>
void StepBench(benchmark::State& state, const Model& model, FixedStepMethod method, int D, int N) {
  StepFixture<System> f(model, method);
  f.Run(state);
  Label(state, D, N);
}

#define REVDMP_STEP_ARGS ArgNames({"D", "N"})

void BM_RdmpStepRk4(benchmark::State& state) {
  const int D = static_cast<int>(state.range(0)), N = static_cast<int>(state.range(1));
  StepBench<RdmpSystem>(state, SineRdmp(D, N), FixedStepMethod::kRk4, D, N);
}
// Headline (2 and 7 DOF at N = 50), scaling in N at D = 2, scaling in D at N = 50.
BENCHMARK(BM_RdmpStepRk4)
    ->REVDMP_STEP_ARGS
    ->Args({2, 50})->Args({7, 50})
    ->Args({2, 10})->Args({2, 20})->Args({2, 100})->Args({2, 200})->Args({2, 500})
    ->Args({1, 50})->Args({3, 50})->Args({5, 50})->Args({10, 50})->Args({20, 50})->Args({50, 50});

void BM_RdmpStepEuler(benchmark::State& state) {
  const int D = static_cast<int>(state.range(0)), N = static_cast<int>(state.range(1));
  StepBench<RdmpSystem>(state, SineRdmp(D, N), FixedStepMethod::kEuler, D, N);
}
BENCHMARK(BM_RdmpStepEuler)->REVDMP_STEP_ARGS->Args({2, 50})->Args({7, 50});

void BM_DmpStepRk4(benchmark::State& state) {
  const int D = static_cast<int>(state.range(0)), N = static_cast<int>(state.range(1));
  StepBench<DmpSystem>(state, SineDmp(D, N), FixedStepMethod::kRk4, D, N);
}
BENCHMARK(BM_DmpStepRk4)
    ->REVDMP_STEP_ARGS
    ->Args({2, 50})->Args({7, 50})
    ->Args({2, 10})->Args({2, 100})->Args({2, 500})
    ->Args({1, 50})->Args({10, 50})->Args({50, 50});

void BM_DmpStepEuler(benchmark::State& state) {
  const int D = static_cast<int>(state.range(0)), N = static_cast<int>(state.range(1));
  StepBench<DmpSystem>(state, SineDmp(D, N), FixedStepMethod::kEuler, D, N);
}
BENCHMARK(BM_DmpStepEuler)->REVDMP_STEP_ARGS->Args({2, 50})->Args({7, 50});

/// The headline on real data: the Angle demonstration (LASA, 2 DOF), N = 50.
void BM_RdmpStepRk4Angle(benchmark::State& state) {
  const Demonstration* demo = LasaDemo("Angle");
  if (!demo) {
    state.SkipWithError("REVDMP_DATA_DIR/lasa/Angle.mat not found");
    return;
  }
  static const RdmpModel model = LearnRdmp(*demo, RdmpOpts(50));
  StepBench<RdmpSystem>(state, model, FixedStepMethod::kRk4, 2, 50);
}
BENCHMARK(BM_RdmpStepRk4Angle);

}  // namespace
}  // namespace revdmp::bench
