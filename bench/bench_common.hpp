// Shared set-up of the benchmark suite: synthetic demonstrations, cached
// models, LASA data. Everything here runs outside the timed loops.
//
// Synthetic demonstrations ("sums of sines"): D DOFs, K samples uniform on
// [0, T], T = 2.45 s (the Angle demonstration's duration). DOF j is a ramp
// from 0 to 1 + 0.1 j (so that every DOF is spatially scaled, not degenerate)
// plus three sines whose frequencies, amplitudes and phases depend on j:
//   y_j(t) = (1 + 0.1 j) u + sum_{r=1..3} a_r sin(pi r u + phi_rj),  u = t / T,
//   a_r = 0.3 / r,  phi_rj = 0.7 r + 1.3 j  (minus its value at u = 0),
// i.e. a smooth curve with several direction changes, like a LASA shape. The
// N/DOF scaling benchmarks learn their models from these.
#pragma once

#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdlib>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <tuple>
#include <vector>

#include "revdmp/demonstration.hpp"
#include "revdmp/dmp.hpp"
#include "revdmp/rdmp.hpp"

#define REVDMP_BENCH_NOINLINE __attribute__((noinline))

namespace revdmp::bench {

constexpr double kSyntheticDuration = 2.45;
/// Real-time control period of the step benchmarks: 1 kHz.
constexpr double kStep = 0.001;

inline Demonstration SineDemo(int dofs, int samples, double T = kSyntheticDuration) {
  Demonstration d;
  d.source = "synthetic-sines";
  d.t.resize(samples);
  d.y.resize(samples, dofs);
  for (int j = 0; j < dofs; ++j) d.dof_names.push_back("q" + std::to_string(j));
  for (int k = 0; k < samples; ++k) {
    const double u = static_cast<double>(k) / (samples - 1);
    d.t(k) = T * u;
    for (int j = 0; j < dofs; ++j) {
      double y = (1.0 + 0.1 * j) * u;
      for (int r = 1; r <= 3; ++r) {
        const double ph = 0.7 * r + 1.3 * j;
        y += 0.3 / r * (std::sin(M_PI * r * u + ph) - std::sin(ph));
      }
      d.y(k, j) = y;
    }
  }
  return d;
}

inline RdmpOptions RdmpOpts(int basis, RegressionMethod m = RegressionMethod::kLeastSquares) {
  RdmpOptions o;
  o.basis_count = basis;
  o.regression.method = m;
  return o;
}

inline DmpOptions DmpOpts(int basis, RegressionMethod m = RegressionMethod::kLeastSquares) {
  DmpOptions o;
  o.basis_count = basis;
  o.regression.method = m;
  return o;
}

/// Models learned once per (dofs, basis) from a 1000-sample sine demo and
/// kept for the whole run (systems reference them).
inline const RdmpModel& SineRdmp(int dofs, int basis) {
  static std::mutex mu;
  static std::map<std::pair<int, int>, std::unique_ptr<RdmpModel>> cache;
  std::lock_guard<std::mutex> lock(mu);
  auto& p = cache[{dofs, basis}];
  if (!p) p = std::make_unique<RdmpModel>(LearnRdmp(SineDemo(dofs, std::max(1000, 4 * basis)), RdmpOpts(basis)));
  return *p;
}

inline const DmpModel& SineDmp(int dofs, int basis) {
  static std::mutex mu;
  static std::map<std::pair<int, int>, std::unique_ptr<DmpModel>> cache;
  std::lock_guard<std::mutex> lock(mu);
  auto& p = cache[{dofs, basis}];
  if (!p) p = std::make_unique<DmpModel>(LearnDmp(SineDemo(dofs, std::max(1000, 4 * basis)), DmpOpts(basis)));
  return *p;
}

/// Links this file's static set-up (the CLI's allocator policy, the
/// contexts) into a benchmark program that uses only the inline helpers
/// below: a static archive's member is linked only when referenced. True.
bool CliMemoryPolicy();

/// $REVDMP_DATA_DIR (empty if unset).
inline std::string DataDir() {
  const char* d = std::getenv("REVDMP_DATA_DIR");
  return d ? d : "";
}

/// The 30 LASA shapes.
const std::vector<std::string>& LasaShapes();

/// LASA demonstration `index` of `shape` (prepared as the tests do), cached.
/// Returns nullptr if REVDMP_DATA_DIR is unset or the file is missing.
const Demonstration* LasaDemo(const std::string& shape, int index = 0);

}  // namespace revdmp::bench
