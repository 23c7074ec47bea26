// Properties checked by the libFuzzer targets in fuzz/ and, on the inputs kept
// in tests/fuzz_regressions/, by tests/test_fuzz_regressions.cpp.
//
// Every Check*() feeds one input to one parser and returns kAccepted or
// kRejected (the parser threw revdmp::InputError). Anything else the parser
// promises not to do is reported by throwing Violation:
//   - an exception of another type (std::bad_alloc included: the parsers
//     refuse oversized inputs with an InputError before allocating);
//   - an accepted result that breaks the parser's documented postconditions
//     (sizes, finite values, strictly increasing time, round trips).
// Crashes, sanitizer reports and hangs are caught by the harness around it
// (libFuzzer / ASan / UBSan, or the gtest binary dying).
//
// Header-only so that the gtest build (GCC, no sanitizers) and the fuzz build
// (clang, -fsanitize=fuzzer,address,undefined) share exactly the same checks.
#pragma once

#include <cxxabi.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <typeinfo>
#include <utility>
#include <vector>

#include "revdmp/experiments/experiment_config.hpp"
#include "revdmp/workflow/rollout.hpp"
#include "revdmp/io/demo_io.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/error.hpp"
#include "revdmp/primitive.hpp"

namespace revdmp::fuzz {

/// A broken promise of a parser (not a rejected input).
class Violation : public std::logic_error {
 public:
  using std::logic_error::logic_error;
};

enum class Outcome { kRejected, kAccepted };

inline const char* ToString(Outcome o) { return o == Outcome::kAccepted ? "accepted" : "rejected"; }

// ------------------------------------------------------------- helpers ---

inline std::string Demangled(const std::type_info& ti) {
  int status = 0;
  std::unique_ptr<char, void (*)(void*)> p(abi::__cxa_demangle(ti.name(), nullptr, nullptr, &status),
                                          std::free);
  return status == 0 && p ? std::string(p.get()) : std::string(ti.name());
}

/// Runs `fn`; true if it returned, false if it threw InputError; any other
/// exception becomes a Violation naming `what` and the exception's type.
template <class Fn>
bool Attempt(const std::string& what, Fn&& fn) {
  try {
    fn();
    return true;
  } catch (const InputError&) {
    return false;
  } catch (const Violation&) {
    throw;
  } catch (const std::exception& e) {
    throw Violation(what + ": threw " + Demangled(typeid(e)) + " instead of revdmp::InputError: " +
                    e.what());
  } catch (...) {
    throw Violation(what + ": threw a non-std exception instead of revdmp::InputError");
  }
}

inline void Require(bool ok, const std::string& what) {
  if (!ok) throw Violation(what);
}

/// A per-process scratch directory (under $TMPDIR or /tmp), removed at exit.
inline const std::string& ScratchDir() {
  static const std::string dir = [] {
    const char* base = std::getenv("TMPDIR");
    std::string tmpl = std::string(base && *base ? base : "/tmp") + "/revdmp-fuzz-XXXXXX";
    if (!::mkdtemp(tmpl.data())) {
      std::perror("revdmp fuzz: mkdtemp");
      std::abort();
    }
    static std::string to_remove;
    to_remove = tmpl;
    std::atexit([] {
      // Only the files this process writes (see WriteScratch).
      for (const char* f : {"/input.csv", "/input.mat", "/input.json"}) {
        ::unlink((to_remove + f).c_str());
      }
      ::rmdir(to_remove.c_str());
    });
    return tmpl;
  }();
  return dir;
}

/// Writes `size` bytes to ScratchDir()/name (name: input.csv/.mat/.json).
inline std::string WriteScratch(const char* name, const uint8_t* data, size_t size) {
  const std::string path = ScratchDir() + "/" + name;
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) {
    std::perror(("revdmp fuzz: " + path).c_str());
    std::abort();
  }
  if (size > 0 && std::fwrite(data, 1, size, f) != size) std::abort();
  if (std::fclose(f) != 0) std::abort();
  return path;
}

/// Postconditions of every demonstration loader (ValidateDemonstration(d, 2)).
inline void CheckDemonstration(const Demonstration& d, const std::string& what) {
  const long n = d.t.size(), D = d.y.cols();
  Require(D >= 1, what + ": accepted with no DOF");
  Require(static_cast<long>(d.dof_names.size()) == D, what + ": " + std::to_string(d.dof_names.size()) +
                                                          " DOF names for " + std::to_string(D) + " DOFs");
  Require(n >= 2, what + ": accepted with " + std::to_string(n) + " samples");
  Require(d.y.rows() == n, what + ": y has " + std::to_string(d.y.rows()) + " rows for " +
                               std::to_string(n) + " time stamps");
  for (long k = 0; k < n; ++k) {  // messages built only on failure: n may be millions
    if (!std::isfinite(d.t(k))) Require(false, what + ": time stamp " + std::to_string(k) + " not finite");
    if (k > 0 && !(d.t(k) > d.t(k - 1)))
      Require(false, what + ": time not strictly increasing at " + std::to_string(k));
  }
  Require(d.y.allFinite(), what + ": positions not finite");
  if (d.yd.size() > 0) {
    Require(d.yd.rows() == n && d.yd.cols() == D, what + ": velocities have the wrong shape");
    Require(d.yd.allFinite(), what + ": velocities not finite");
  }
  for (const auto& name : d.dof_names) Require(!name.empty(), what + ": empty DOF name");
}

inline bool SameDemonstration(const Demonstration& a, const Demonstration& b) {
  return a.dof_names == b.dof_names && a.t.size() == b.t.size() && a.t == b.t &&
         a.y.rows() == b.y.rows() && a.y.cols() == b.y.cols() && a.y == b.y &&
         a.yd.rows() == b.yd.rows() && a.yd.cols() == b.yd.cols() && a.yd == b.yd;
}

// ------------------------------------------------------------------- CSV ---

/// LoadCsv without a rate and with 100 Hz. A file accepted without a rate has
/// a time column, so the rate must not change the result. index 1 is always
/// an error for a CSV.
inline Outcome CheckCsvFile(const std::string& path) {
  Demonstration d0, d100;
  DemoLoadOptions o0, o100;
  o100.rate_hz = 100.0;
  const bool ok0 = Attempt("LoadCsv(rate 0)", [&] { d0 = LoadCsv(path, o0); });
  const bool ok100 = Attempt("LoadCsv(rate 100)", [&] { d100 = LoadCsv(path, o100); });
  if (ok0) CheckDemonstration(d0, "LoadCsv(rate 0)");
  if (ok100) CheckDemonstration(d100, "LoadCsv(rate 100)");
  if (ok0) {
    Require(ok100, "LoadCsv: accepted without a rate but rejected with --rate 100");
    Require(SameDemonstration(d0, d100), "LoadCsv: the rate changed a file that has a time column");
  }
  if (ok100) {
    for (const auto& name : d100.dof_names) {
      Require(name != "t" && name != "time", "LoadCsv: time column `" + name + "` returned as a DOF");
    }
  }
  DemoLoadOptions bad;
  bad.index = 1;
  bad.rate_hz = 100.0;
  Require(!Attempt("LoadCsv(index 1)", [&] { LoadCsv(path, bad); }), "LoadCsv accepted index 1");
  return ok0 || ok100 ? Outcome::kAccepted : Outcome::kRejected;
}

inline Outcome CheckCsv(const uint8_t* data, size_t size) {
  return CheckCsvFile(WriteScratch("input.csv", data, size));
}

// ------------------------------------------------------------------- MAT ---

/// CountDemonstrations, then LoadMat for index 0..2 and rate 0 / 100 Hz.
/// A demonstration loaded must satisfy the loaders' postconditions, lie
/// inside the count, and not depend on the rate when it loads without one.
inline Outcome CheckMatFile(const std::string& path) {
  int count = -1;
  const bool counted = Attempt("CountDemonstrations", [&] { count = CountDemonstrations(path); });
  if (counted) Require(count >= 0, "CountDemonstrations returned " + std::to_string(count));
  bool any = false;
  for (int index = 0; index <= 2; ++index) {
    Demonstration d[2];
    bool ok[2];
    for (int r = 0; r < 2; ++r) {
      DemoLoadOptions o;
      o.index = index;
      o.rate_hz = r == 0 ? 0.0 : 100.0;
      const std::string what = "LoadMat(index " + std::to_string(index) + ", rate " +
                               (r == 0 ? "0" : "100") + ")";
      ok[r] = Attempt(what, [&] { d[r] = LoadMat(path, o); });
      if (!ok[r]) continue;
      any = true;
      CheckDemonstration(d[r], what);
      Require(d[r].dof_names.size() <= 3, what + ": more than 3 DOFs");
      static const char* kNames[] = {"x", "y", "z"};
      for (size_t j = 0; j < d[r].dof_names.size(); ++j) {
        Require(d[r].dof_names[j] == kNames[j], what + ": DOF " + std::to_string(j) + " named `" +
                                                    d[r].dof_names[j] + "`");
      }
      Require(d[r].source == path + "#" + std::to_string(index), what + ": source is " + d[r].source);
      Require(counted, what + ": loaded, but CountDemonstrations rejected the file");
      Require(index < count, what + ": loaded, but CountDemonstrations says " + std::to_string(count));
    }
    if (ok[0]) {
      Require(ok[1], "LoadMat(index " + std::to_string(index) + "): accepted without a rate, rejected with one");
      Require(SameDemonstration(d[0], d[1]),
              "LoadMat(index " + std::to_string(index) + "): a rate changed a file that has time stamps");
    }
  }
  return any ? Outcome::kAccepted : Outcome::kRejected;
}

inline Outcome CheckMat(const uint8_t* data, size_t size) {
  return CheckMatFile(WriteScratch("input.mat", data, size));
}

// ------------------------------------------------------------ model JSON ---

/// Every member of `out` (what ModelToJson wrote) equals the member of the
/// same name in `in` (the accepted input), arrays element by element:
/// loading loses or alters nothing (members it does not read may be extra).
inline void CheckSubset(const nlohmann::json& out, const nlohmann::json& in, const std::string& path) {
  if (out.is_object()) {
    Require(in.is_object(), "model round trip: '" + path + "' is an object in the output only");
    for (auto it = out.begin(); it != out.end(); ++it) {
      const std::string p = path.empty() ? it.key() : path + "." + it.key();
      auto f = in.find(it.key());
      Require(f != in.end(), "model round trip: output field '" + p + "' missing from the accepted input");
      CheckSubset(*it, *f, p);
    }
    return;
  }
  if (out.is_array() && in.is_array() && out.size() == in.size()) {  // element by element: entries are objects too
    for (size_t i = 0; i < out.size(); ++i) CheckSubset(out[i], in[i], path + "[" + std::to_string(i) + "]");
    return;
  }
  Require(out == in, "model round trip: field '" + path + "' is " + out.dump() + " in the output but " +
                         in.dump().substr(0, 200) + " in the input");
}

/// Evaluates the system's functions at a state (they must not crash).
inline void Exercise(MovementSystem& s, const Eigen::VectorXd& x) {
  const int n = s.state_size();
  Eigen::VectorXd xdot(n), g(std::max(0, s.num_roots())), scale(n), y(s.dofs());
  s.Derivatives(0.0, x, xdot);
  if (s.num_roots() > 0) s.Roots(0.0, x, g);
  s.StateScale(scale);
  (void)s.CheckState(0.0, x);
  s.PositionsOf(x, y);
  (void)s.PhaseOf(x);
  if (s.HasJacobian() && n <= 256) {  // (1 + 2D)^2 doubles: bounded for speed
    Eigen::MatrixXd J(n, n);
    s.Jacobian(0.0, x, J);
  }
}

inline Outcome CheckModelJsonText(const std::string& text) {
  Primitive p;
  if (!Attempt("ModelFromJson", [&] { p = ModelFromJson(text, "fuzz.json"); })) return Outcome::kRejected;

  // Round trip: the written model is read back to the same model.
  std::string out1, out2;
  Primitive p2;
  Require(Attempt("ModelToJson", [&] { out1 = ModelToJson(p); }), "ModelToJson threw InputError");
  Require(Attempt("ModelFromJson(ModelToJson(p))", [&] { p2 = ModelFromJson(out1, "roundtrip.json"); }),
          "ModelFromJson rejected what ModelToJson wrote");
  Require(Attempt("ModelToJson(p2)", [&] { out2 = ModelToJson(p2); }), "ModelToJson threw InputError");
  nlohmann::json j1, j2, jin;
  try {
    j1 = nlohmann::json::parse(out1);
    j2 = nlohmann::json::parse(out2);
    jin = nlohmann::json::parse(text);
  } catch (const std::exception& e) {
    throw Violation(std::string("model round trip: output is not JSON: ") + e.what());
  }
  Require(j1 == j2, "model round trip: ModelToJson(ModelFromJson(ModelToJson(p))) differs from ModelToJson(p)");
  CheckSubset(j1, jin, "");

  // The accepted model must be executable.
  std::unique_ptr<MovementSystem> sys;
  Require(Attempt("MakeSystem", [&] { sys = p.MakeSystem(); }), "MakeSystem rejected an accepted model");
  Require(sys && sys->state_size() >= 1 && sys->dofs() == static_cast<int>(p.dof_names().size()),
          "MakeSystem: inconsistent system");
  Eigen::VectorXd x(sys->state_size());
  sys->InitialState(x);
  Require(x.allFinite(), "InitialState not finite");
  Exercise(*sys, x);
  sys->SetSpeed(-1.0);
  sys->FinalState(x);
  Exercise(*sys, x);
  sys->SetSpeed(0.0);
  Exercise(*sys, x);
  return Outcome::kAccepted;
}

inline Outcome CheckModelJson(const uint8_t* data, size_t size) {
  return CheckModelJsonText(std::string(reinterpret_cast<const char*>(data), size));
}

// -------------------------------------------------------- speed schedule ---

inline Outcome CheckSpeedScheduleText(const std::string& text) {
  SpeedSchedule s;
  if (!Attempt("SpeedSchedule::Parse", [&] { s = SpeedSchedule::Parse(text); })) return Outcome::kRejected;
  const auto& p = s.pieces();
  Require(!p.empty(), "SpeedSchedule::Parse accepted an empty schedule");
  Require(p.front().first == 0.0, "SpeedSchedule::Parse: first time is not 0");
  for (size_t i = 0; i < p.size(); ++i) {
    Require(std::isfinite(p[i].first) && std::isfinite(p[i].second), "SpeedSchedule: entry not finite");
    Require(i == 0 || p[i].first > p[i - 1].first, "SpeedSchedule: times not increasing");
  }
  Require(s.At(0.0) == p.front().second, "SpeedSchedule::At(0) is not the first speed");
  Require(s.At(p.back().first) == p.back().second, "SpeedSchedule::At(last switch) is not the last speed");
  SpeedSchedule back;
  const std::string str = s.ToString();
  Require(Attempt("SpeedSchedule::Parse(ToString())", [&] { back = SpeedSchedule::Parse(str); }),
          "SpeedSchedule::Parse rejected its own ToString() '" + str + "'");
  Require(back.pieces() == p, "SpeedSchedule: ToString() '" + str + "' does not round-trip");
  return Outcome::kAccepted;
}

inline Outcome CheckSpeedSchedule(const uint8_t* data, size_t size) {
  return CheckSpeedScheduleText(std::string(reinterpret_cast<const char*>(data), size));
}

// ----------------------------------------------- experiment / sweep config ---

/// ParseExperimentConfig (the TOML of `revdmp experiment` / `revdmp sweep`).
/// An accepted config has 1..10^6 points, every point's parameters resolve
/// (the values were checked at parse time), and its resolved TOML (what a
/// sweep writes as config.toml and hashes) parses back to the same resolved
/// TOML and point count.
inline Outcome CheckExperimentConfigText(const std::string& text) {
  ExperimentConfig cfg;
  if (!Attempt("ParseExperimentConfig", [&] { cfg = ParseExperimentConfig(text, "fuzz.toml", "/nonexistent"); }))
    return Outcome::kRejected;
  const std::size_t n = cfg.PointCount();
  Require(n >= 1 && n <= 1000000, "ParseExperimentConfig accepted a sweep of " + std::to_string(n) + " points");
  for (const auto& a : cfg.sweep) Require(!a.values.empty(), "sweep axis '" + a.key + "' has no values");
  for (std::size_t i : {std::size_t{0}, n / 2, n - 1}) {
    Require(Attempt("PointParams", [&] { cfg.PointParams(i); }),
            "PointParams(" + std::to_string(i) + ") rejected a point of an accepted config");
  }
  std::string resolved, again;
  Require(Attempt("ResolvedToml", [&] { resolved = cfg.ResolvedToml(); }), "ResolvedToml threw InputError");
  ExperimentConfig back;
  Require(Attempt("ParseExperimentConfig(ResolvedToml())",
                  [&] { back = ParseExperimentConfig(resolved, "resolved.toml", "/nonexistent"); }),
          "ParseExperimentConfig rejected the resolved TOML of an accepted config:\n" + resolved.substr(0, 2000));
  again = back.ResolvedToml();
  Require(again == resolved, "resolved TOML does not round-trip:\n" + resolved.substr(0, 2000) + "\n---\n" +
                                 again.substr(0, 2000));
  Require(back.PointCount() == n, "resolved TOML has another point count");
  return Outcome::kAccepted;
}

inline Outcome CheckExperimentConfig(const uint8_t* data, size_t size) {
  return CheckExperimentConfigText(std::string(reinterpret_cast<const char*>(data), size));
}

// -------------------------------------------------------------- registry ---

using CheckFn = Outcome (*)(const uint8_t*, size_t);

struct Target {
  const char* name;  // also the directory name under tests/fuzz_regressions/
  CheckFn check;
};

inline const std::vector<Target>& Targets() {
  static const std::vector<Target> targets = {
      {"csv", &CheckCsv},
      {"mat", &CheckMat},
      {"model_json", &CheckModelJson},
      {"speed_schedule", &CheckSpeedSchedule},
      {"experiment_config", &CheckExperimentConfig},
  };
  return targets;
}

/// libFuzzer entry: a Violation is a finding; report it and abort so that
/// libFuzzer saves the input.
inline int RunFuzzOne(CheckFn check, const uint8_t* data, size_t size) {
  try {
    check(data, size);
  } catch (const Violation& v) {
    std::fprintf(stderr, "\n==revdmp-fuzz== PROPERTY VIOLATION: %s\n", v.what());
    std::fflush(stderr);
    std::abort();
  }
  return 0;
}

}  // namespace revdmp::fuzz
