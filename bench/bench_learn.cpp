// Learning: the whole LearnRdmp / LearnDmp per fit method (ls, lwr), on the
// Angle demonstration (LASA, 1000 samples, 2 DOF) and, for the scaling in the
// number of samples K, on synthetic sums-of-sines demonstrations (2 DOF,
// T = 2.45 s, K = 100 ... 100,000). Stages: the K x N basis matrix and one
// FitWeights call.
#include <benchmark/benchmark.h>

#include <cmath>

#include "bench_common.hpp"
#include "revdmp/learning.hpp"

namespace revdmp::bench {
namespace {

REVDMP_BENCH_NOINLINE void CallLearnRdmp(const Demonstration& demo, const RdmpOptions& o) {
  RdmpModel m = LearnRdmp(demo, o);
  benchmark::DoNotOptimize(m.w_fwd.data());
  benchmark::ClobberMemory();
}

REVDMP_BENCH_NOINLINE void CallLearnDmp(const Demonstration& demo, const DmpOptions& o) {
  DmpModel m = LearnDmp(demo, o);
  benchmark::DoNotOptimize(m.w.data());
  benchmark::ClobberMemory();
}

REVDMP_BENCH_NOINLINE void CallFit(const Eigen::MatrixXd& phi, const Eigen::VectorXd& mult,
                                   const Eigen::VectorXd& target, const RegressionOptions& o) {
  Eigen::VectorXd w = FitWeights(phi, mult, target, o, "bench");
  benchmark::DoNotOptimize(w.data());
  benchmark::ClobberMemory();
}

REVDMP_BENCH_NOINLINE void CallBasisMatrix(const GaussianBasis& b, const Eigen::VectorXd& q, Eigen::MatrixXd& phi,
                                           Eigen::VectorXd& row) {
  for (Eigen::Index k = 0; k < q.size(); ++k) {
    b.Evaluate(q(k), row);
    phi.row(k) = row.transpose();
  }
  benchmark::DoNotOptimize(phi.data());
  benchmark::ClobberMemory();
}

RegressionMethod Method(int64_t i) { return i == 0 ? RegressionMethod::kLeastSquares : RegressionMethod::kLwr; }
const char* MethodName(int64_t i) { return i == 0 ? "ls" : "lwr"; }

// -------------------------------------------------------- Angle (LASA) --

void BM_LearnRdmpAngle(benchmark::State& state) {
  const Demonstration* demo = LasaDemo("Angle");
  if (!demo) return state.SkipWithError("REVDMP_DATA_DIR/lasa/Angle.mat not found");
  const RdmpOptions o = RdmpOpts(static_cast<int>(state.range(1)), Method(state.range(0)));
  for (auto _ : state) CallLearnRdmp(*demo, o);
  state.SetLabel(MethodName(state.range(0)));
  state.counters["K"] = demo->samples();
  state.counters["N"] = static_cast<double>(state.range(1));
}
BENCHMARK(BM_LearnRdmpAngle)->ArgNames({"ls0_lwr1", "N"})->Args({0, 50})->Args({1, 50})->Unit(benchmark::kMicrosecond);

void BM_LearnDmpAngle(benchmark::State& state) {
  const Demonstration* demo = LasaDemo("Angle");
  if (!demo) return state.SkipWithError("REVDMP_DATA_DIR/lasa/Angle.mat not found");
  const DmpOptions o = DmpOpts(static_cast<int>(state.range(1)), Method(state.range(0)));
  for (auto _ : state) CallLearnDmp(*demo, o);
  state.SetLabel(MethodName(state.range(0)));
  state.counters["K"] = demo->samples();
  state.counters["N"] = static_cast<double>(state.range(1));
}
BENCHMARK(BM_LearnDmpAngle)->ArgNames({"ls0_lwr1", "N"})->Args({0, 50})->Args({1, 50})->Unit(benchmark::kMicrosecond);

// -------------------------------------------- synthetic: scaling in K --

void BM_LearnRdmpSamples(benchmark::State& state) {
  const int K = static_cast<int>(state.range(1));
  const Demonstration demo = SineDemo(2, K);
  const RdmpOptions o = RdmpOpts(50, Method(state.range(0)));
  for (auto _ : state) CallLearnRdmp(demo, o);
  state.SetLabel(MethodName(state.range(0)));
  state.counters["K"] = K;
  state.counters["N"] = 50;
}
BENCHMARK(BM_LearnRdmpSamples)
    ->ArgNames({"ls0_lwr1", "K"})
    ->ArgsProduct({{0, 1}, {100, 300, 1000, 3000, 10000, 30000, 100000}})
    ->Unit(benchmark::kMicrosecond);

void BM_LearnDmpSamples(benchmark::State& state) {
  const int K = static_cast<int>(state.range(1));
  const Demonstration demo = SineDemo(2, K);
  const DmpOptions o = DmpOpts(50, Method(state.range(0)));
  for (auto _ : state) CallLearnDmp(demo, o);
  state.SetLabel(MethodName(state.range(0)));
  state.counters["K"] = K;
  state.counters["N"] = 50;
}
BENCHMARK(BM_LearnDmpSamples)
    ->ArgNames({"ls0_lwr1", "K"})
    ->ArgsProduct({{0}, {100, 1000, 10000, 100000}})
    ->Unit(benchmark::kMicrosecond);

// ------------------------------------------------------------- stages --

/// The K x N matrix of normalised basis values at the samples' phases.
void BM_LearnStageBasisMatrix(benchmark::State& state) {
  const int K = static_cast<int>(state.range(0)), N = static_cast<int>(state.range(1));
  const RdmpModel& m = SineRdmp(2, N);
  Eigen::VectorXd q(K), row(N);
  for (int k = 0; k < K; ++k) q(k) = std::tanh(m.s_start + m.options.alpha_z * m.duration * k / (K - 1));
  Eigen::MatrixXd phi(K, N);
  for (auto _ : state) CallBasisMatrix(m.basis, q, phi, row);
  state.counters["K"] = K;
  state.counters["N"] = N;
}
BENCHMARK(BM_LearnStageBasisMatrix)->ArgNames({"K", "N"})->Args({1000, 50})->Unit(benchmark::kMicrosecond);

/// One FitWeights call (one DOF, one direction) with a rdmp-like multiplier.
void BM_LearnStageFitWeights(benchmark::State& state) {
  const int K = static_cast<int>(state.range(1)), N = static_cast<int>(state.range(2));
  const RdmpModel& m = SineRdmp(2, N);
  Eigen::VectorXd row(N), mult(K), target(K);
  Eigen::MatrixXd phi(K, N);
  for (int k = 0; k < K; ++k) {
    const double u = static_cast<double>(k) / (K - 1);
    const double s = m.s_start + m.options.alpha_z * m.duration * u;
    m.basis.Evaluate(std::tanh(s), row);
    phi.row(k) = row.transpose();
    double z, w;
    PhaseOfState(s, &z, &w);
    const double v = FastGating(m.options, -m.s_start).Value(s, z, w);
    mult(k) = 1.3 * v;
    target(k) = std::sin(5.0 * u) * v;
  }
  RegressionOptions o;
  o.method = Method(state.range(0));
  for (auto _ : state) CallFit(phi, mult, target, o);
  state.SetLabel(MethodName(state.range(0)));
  state.counters["K"] = K;
  state.counters["N"] = N;
}
BENCHMARK(BM_LearnStageFitWeights)
    ->ArgNames({"ls0_lwr1", "K", "N"})
    ->Args({0, 1000, 50})
    ->Args({1, 1000, 50})
    ->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace revdmp::bench
