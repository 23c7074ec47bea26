// Machine-speed calibration. This machine's speed drifts (the same binary
// ran 1.3-1.6x slower in some runs than in others, within an hour), which a
// single suite run cannot tell from a change of the code. Two fixed
// workloads, independent of revdmp's code, measure the two kinds of drift:
// - BM_CalibrationChain: kChainOps dependent multiply-adds (no memory, no
//   branches, nothing to vectorise: each waits for the one before), whose
//   time is the latency of a multiply and an add times the clock period;
// - BM_CalibrationPageFaults: kPages fresh pages of anonymous memory mapped,
//   touched once each and unmapped: the cost of a page fault, which on a
//   virtual machine depends on the hypervisor's load (learning and rollouts
//   that allocate pay it).
// scripts/bench.sh runs both before and after the suite (and the suite runs
// them once in its course); the report prints all three readings.
#include <benchmark/benchmark.h>
#include <sys/mman.h>
#include <unistd.h>

#include "bench_common.hpp"

namespace revdmp::bench {
namespace {

constexpr int kChainOps = 100000;
constexpr int kPages = 64;

REVDMP_BENCH_NOINLINE double DependentChain(double x, int n) {
  // Stays near 1 (no subnormals, no overflow). Without -ffast-math the
  // compiler may neither reassociate nor fold the chain.
  for (int i = 0; i < n; ++i) x = x * 0.9999999 + 1e-7;
  return x;
}

void BM_CalibrationChain(benchmark::State& state) {
  double x = 1.0;
  for (auto _ : state) x = DependentChain(x, kChainOps);
  benchmark::DoNotOptimize(x);
  state.counters["ops"] = kChainOps;
}
BENCHMARK(BM_CalibrationChain)->Unit(benchmark::kMicrosecond);

void BM_CalibrationPageFaults(benchmark::State& state) {
  const long page = sysconf(_SC_PAGESIZE);
  const size_t bytes = static_cast<size_t>(page) * kPages;
  for (auto _ : state) {
    void* p = mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) return state.SkipWithError("mmap failed");
    volatile char* c = static_cast<char*>(p);
    for (int i = 0; i < kPages; ++i) c[static_cast<size_t>(i) * static_cast<size_t>(page)] = 1;
    munmap(p, bytes);
  }
  state.counters["pages"] = kPages;
}
BENCHMARK(BM_CalibrationPageFaults)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace revdmp::bench
