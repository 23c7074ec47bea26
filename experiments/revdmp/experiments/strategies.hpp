// The execution strategies an experiment compares (experiment.models): a
// registered model (models/registry.hpp) with fixed option values and a way
// of running backwards. The built-in ones are the paper's: the classic DMP
// forward only (dmp), reversed by negating time (dmp_naive) or by a second
// DMP learned on the time-reversed demonstration (dmp_pair), the reversible
// DMP with one or two forcing terms (rdmp_single, rdmp_two) and the
// Sidiropoulos & Doulgeri model (sd). Every other registered model is a
// strategy of its own name: run backwards by its speed if it is reversible.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "revdmp/options.hpp"

namespace revdmp {

/// How a strategy runs backwards.
enum class Reversal {
  kNone,   // it does not (forward runs only)
  kSpeed,  // lambda < 0 on the same system (a true reversal for reversible models, the naive one otherwise)
  kPair,   // a second primitive of the same model, learned on the time-reversed demonstration
};

struct Strategy {
  std::string name;   // experiment.models entry, results' "model" column
  std::string label;  // tables and figures
  std::string model;  // registered model name
  OptionValues overrides;  // applied over the config's [model] section
  Reversal reversal = Reversal::kSpeed;
  /// Takes part in forward runs (dmp_naive and dmp_pair share dmp's forward run).
  bool forward = true;
};

/// Adds a strategy; throws std::invalid_argument if the name is taken or the
/// model is not registered.
void RegisterStrategy(Strategy s);
/// Every strategy: the built-in ones, those registered, then one per other
/// registered model.
std::vector<Strategy> Strategies();
/// Throws InputError listing the valid names.
Strategy FindStrategy(const std::string& name);
/// A reversible model run backwards by its speed (its own path).
bool RetracesItsPath(const Strategy& s);
nlohmann::json DescribeStrategies();

}  // namespace revdmp
