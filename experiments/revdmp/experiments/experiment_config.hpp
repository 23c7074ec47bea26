// Experiment configuration: a TOML file with a fixed schema of typed
// parameters, each with a default, and an optional [sweep] table that gives
// lists or ranges for any of them.
//
//   [experiment]
//   kind   = "accuracy"              # which driver (see experiment.hpp)
//   models = ["dmp", "rdmp_two"]     # which models to compare
//   [data]
//   paths  = ["../../data", "${REVDMP_DATA_DIR}/lasa"]
//   [rdmp]
//   basis_count = 30
//   [sweep]                           # only for `revdmp sweep`
//   "rdmp.basis_count" = [10, 20, 40]
//   "rollout.rtol"     = { from = 1e-10, to = 1e-6, num = 5, scale = "log" }
//   "sd.stiffness"     = { from = 50, to = 200, step = 50 }
//
// Every key of the file must be in the schema (ExperimentSchema()); an
// unknown section or key, a value of the wrong type, a string outside its
// valid values and an empty sweep range are rejected with an InputError that
// names the file, the key and (where toml++ knows it) the line.
//
// Resolution: defaults, then the file, then sweep overrides. The resolved
// parameter set is written back as TOML (every key, schema order) into each
// results directory, and its FNV-1a hash identifies a sweep.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <variant>
#include <vector>

namespace revdmp {

enum class ParamType { kInt, kFloat, kBool, kString, kStringList, kFloatList };
std::string ToString(ParamType t);

/// One parameter value. Ints are 64-bit; lists hold strings or floats.
using ParamValue = std::variant<long long, double, bool, std::string, std::vector<std::string>, std::vector<double>>;

/// TOML text of a value ("1e-08", "\"cvode\"", "[0.1, 0.25]"). Floats use
/// the shortest text that reads back to the same double.
std::string FormatParamValue(const ParamValue& v);
/// A short form for CSV cells and point names: no quotes, lists joined by ';'.
std::string FormatParamCell(const ParamValue& v);

struct ParamSpec {
  std::string key;  // "section.name"
  ParamType type;
  ParamValue default_value;
  std::vector<std::string> choices;  // valid strings (kString / kStringList), empty = any
  std::string help;
};

/// Every parameter an experiment config may set, in canonical order.
const std::vector<ParamSpec>& ExperimentSchema();
/// nullptr if `key` is not in the schema.
const ParamSpec* FindParam(const std::string& key);

/// The resolved parameters of one experiment run. Getters throw
/// std::logic_error for a key not in the schema or of another type
/// (programmer error).
class ParamSet {
 public:
  ParamSet();  // the schema's defaults
  /// Type-checked assignment; throws InputError naming the key on a wrong
  /// type or a string outside the key's choices. An int is accepted for a
  /// float key.
  void Set(const std::string& key, const ParamValue& value, const std::string& origin = "");
  const ParamValue& Get(const std::string& key) const;
  long long Int(const std::string& key) const;
  double Float(const std::string& key) const;
  bool Bool(const std::string& key) const;
  const std::string& Str(const std::string& key) const;
  const std::vector<std::string>& StrList(const std::string& key) const;
  const std::vector<double>& FloatList(const std::string& key) const;
  /// Int read as a non-negative int, with an InputError naming the key otherwise.
  int NonNegativeInt(const std::string& key) const;

  /// Every key, section by section, as TOML.
  std::string ToToml() const;

 private:
  std::map<std::string, ParamValue> values_;
};

/// One swept parameter and its values (in sweep order).
struct SweepAxis {
  std::string key;
  std::vector<ParamValue> values;
};

struct ExperimentConfig {
  std::string origin;  // file path (for messages)
  std::string dir;     // directory of the file: relative data paths resolve against it
  ParamSet params;
  std::vector<SweepAxis> sweep;  // axes in key order; empty without [sweep]
  std::vector<std::string> overrides;  // --set assignments applied, in order

  /// Number of sweep points (product of the axes' sizes; 1 without a sweep).
  std::size_t PointCount() const;
  /// The overrides of point `index` (last axis varies fastest).
  std::vector<std::pair<std::string, ParamValue>> PointOverrides(std::size_t index) const;
  /// params with the overrides of point `index` applied.
  ParamSet PointParams(std::size_t index) const;
  /// The resolved config as TOML: ToToml() of params, then [sweep] with every
  /// axis as an explicit list.
  std::string ResolvedToml() const;
};

/// Parses TOML text (origin names it in messages; dir as above).
ExperimentConfig ParseExperimentConfig(const std::string& text, const std::string& origin, const std::string& dir);
/// Reads and parses a config file. Throws InputError.
ExperimentConfig LoadExperimentConfig(const std::string& path);

/// Applies "section.key=value" (the CLI's --set) to cfg->params: the value is
/// read as TOML of the key's type (a bare word is a string; "a,b" a list),
/// checked like the file's values, and recorded in cfg->overrides (the
/// resolved config then holds it). Throws InputError naming the assignment.
void ApplyOverride(ExperimentConfig* cfg, const std::string& assignment);

/// FNV-1a, 64 bit, as 16 hex digits.
std::string Fnv1a64Hex(const std::string& text);

}  // namespace revdmp
