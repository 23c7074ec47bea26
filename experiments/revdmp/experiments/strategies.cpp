// Execution strategies. See strategies.hpp.
#include "revdmp/experiments/strategies.hpp"

#include <mutex>
#include <stdexcept>

#include "revdmp/error.hpp"
#include "revdmp/models/registry.hpp"

namespace revdmp {

namespace {

std::mutex& Mutex() {
  static std::mutex m;
  return m;
}
std::vector<Strategy>& Registered() {
  static std::vector<Strategy> s = {
      {"dmp", "DMP", "dmp", {}, Reversal::kNone, true},
      {"dmp_naive", "DMP naive", "dmp", {}, Reversal::kSpeed, false},
      {"dmp_pair", "DMP pair", "dmp", {}, Reversal::kPair, false},
      {"rdmp_single", "RDMP-1", "rdmp", {{"forcing_terms", std::string("single")}}, Reversal::kSpeed, true},
      {"rdmp_two", "RDMP-2", "rdmp", {{"forcing_terms", std::string("two")}}, Reversal::kSpeed, true},
      {"sd", "SD-DMP", "sd", {}, Reversal::kSpeed, true},
  };
  return s;
}

}  // namespace

void RegisterStrategy(Strategy s) {
  FindModel(s.model);  // throws if unknown
  std::lock_guard<std::mutex> lock(Mutex());
  for (const Strategy& t : Registered())
    if (t.name == s.name) throw std::invalid_argument("RegisterStrategy: '" + s.name + "' is already registered");
  Registered().push_back(std::move(s));
}

std::vector<Strategy> Strategies() {
  std::vector<Strategy> out;
  {
    std::lock_guard<std::mutex> lock(Mutex());
    out = Registered();
  }
  for (const ModelDescriptor* d : RegisteredModels()) {
    bool used = false;
    for (const Strategy& s : out) used = used || s.model == d->name || s.name == d->name;
    if (!used) out.push_back({d->name, d->label, d->name, {}, d->reversible ? Reversal::kSpeed : Reversal::kNone, true});
  }
  return out;
}

Strategy FindStrategy(const std::string& name) {
  std::string valid;
  for (const Strategy& s : Strategies()) {
    if (s.name == name) return s;
    valid += (valid.empty() ? "" : ", ") + s.name;
  }
  throw InputError("unknown model '" + name + "' in experiment.models (valid: " + valid + ")");
}

bool RetracesItsPath(const Strategy& s) { return s.reversal == Reversal::kSpeed && FindModel(s.model).reversible; }

nlohmann::json DescribeStrategies() {
  nlohmann::json out = nlohmann::json::array();
  for (const Strategy& s : Strategies()) {
    nlohmann::json o = nlohmann::json::object();
    for (const auto& [k, v] : s.overrides.values()) o[k] = FormatOptionValue(v);
    const char* rev = s.reversal == Reversal::kNone ? "none" : s.reversal == Reversal::kSpeed ? "speed" : "pair";
    out.push_back({{"name", s.name}, {"label", s.label}, {"model", s.model}, {"overrides", o},
                   {"reversal", rev}, {"forward", s.forward}, {"retraces", RetracesItsPath(s)}});
  }
  return out;
}

}  // namespace revdmp
