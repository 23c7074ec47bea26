// Options several models share (basis size, regression, velocities,
// amplitude), added to a model's OptionTable in one line each, and the model
// file's generic "options" entries for options that have no field of their
// own in the file format (a new option is then stored without a line here).
#pragma once

#include <set>
#include <string>

#include <nlohmann/json.hpp>

#include "revdmp/amplitude.hpp"
#include "revdmp/learning.hpp"
#include "revdmp/models/json_reader.hpp"
#include "revdmp/options.hpp"

namespace revdmp::model_options {

template <typename Opts>
void AddBasisCount(OptionTable<Opts>& t) {
  t.template Add<int>("basis_count", [](Opts& o) -> int& { return o.basis_count; },
                      "Number of basis functions (0 = 15 per second of demonstration, 10..100)", 0, 100000)
      .Alias("--basis");
}

template <typename Opts>
void AddRidge(OptionTable<Opts>& t) {
  t.template Add<double>("ridge", [](Opts& o) -> double& { return o.regression.ridge; },
                         "Least-squares regularisation, relative to the normal matrix", 0.0);
}

template <typename Opts>
void AddVelocities(OptionTable<Opts>& t) {
  t.AddChoice("velocities", [](Opts& o) -> VelocitySource& { return o.velocities; },
              std::vector<VelocitySource>{VelocitySource::kAuto, VelocitySource::kSupplied, VelocitySource::kFiniteDifference},
              "auto (supplied if consistent with the positions, else finite differences), supplied or fd");
  t.template Add<int>("smoothing", [](Opts& o) -> int& { return o.smoothing; },
                      "Differentiate by local quadratic fits over 2*H+1 samples (noisy recordings); 0 = finite "
                      "differences", 0, 1000)
      .Alias("--smooth");
}

template <typename Opts>
void AddAmplitude(OptionTable<Opts>& t) {
  t.AddChoice("amplitude", [](Opts& o) -> AmplitudeMode& { return o.amplitude.mode; },
              std::vector<AmplitudeMode>{AmplitudeMode::kRange, AmplitudeMode::kDisplacement},
              "Forcing amplitude: range (robust default) or displacement (g - y0) (FORMULATION C)");
  t.template Add<double>("degenerate_threshold", [](Opts& o) -> double& { return o.amplitude.degenerate_threshold; },
                         "A DOF with |g - y0| below this fraction of its range is translated, not scaled", 0.0, 1.0);
  t.template Add<double>("min_scale", [](Opts& o) -> double& { return o.amplitude.min_scale; },
                         "Smallest spatial scale |S| for a new goal", 0.0, 1.0, true, false);
}

/// Writes the options of `t` that `stored` (the names the file format
/// stores in fields of its own) does not cover into j["options"][name].
template <typename Opts>
void WriteOtherOptions(const OptionTable<Opts>& t, const Opts& o, const std::set<std::string>& stored,
                       nlohmann::json* j) {
  for (const auto& f : t.fields()) {
    if (stored.count(f.spec.name)) continue;
    const OptionValue v = f.get(o);
    std::visit([&](const auto& x) { (*j)["options"][f.spec.name] = x; }, v);
  }
}

/// Reads them back; absent entries (files written before the option
/// existed) keep the default.
template <typename Opts>
void ReadOtherOptions(const OptionTable<Opts>& t, const JsonReader& options, const std::set<std::string>& stored,
                      const std::string& model, Opts* o) {
  for (const auto& f : t.fields()) {
    if (stored.count(f.spec.name) || !options.Has(f.spec.name)) continue;
    const JsonReader r = options.At(f.spec.name);
    OptionValue v;
    switch (f.spec.type) {
      case OptionType::kBool: v = r.Bool(); break;
      case OptionType::kInt: v = static_cast<long long>(r.Int()); break;
      case OptionType::kFloat: v = r.Number(); break;
      case OptionType::kChoice: v = r.String(); break;
    }
    const std::string err = f.spec.Check(v);
    if (!err.empty()) r.Fail("is invalid for model '" + model + "': " + err);
    f.set(*o, v);
  }
}

}  // namespace revdmp::model_options
