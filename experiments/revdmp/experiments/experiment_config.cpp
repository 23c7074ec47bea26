// Experiment configuration. See experiment_config.hpp.
#include "revdmp/experiments/experiment_config.hpp"

#include <toml++/toml.h>

#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <algorithm>
#include <limits>
#include <mutex>
#include <optional>
#include <set>
#include <sstream>
#include <stdexcept>

#include "revdmp/error.hpp"
#include "revdmp/experiments/experiment.hpp"
#include "revdmp/experiments/strategies.hpp"
#include "revdmp/models/registry.hpp"

namespace revdmp {

std::string ToString(ParamType t) {
  switch (t) {
    case ParamType::kInt: return "an integer";
    case ParamType::kFloat: return "a number";
    case ParamType::kBool: return "a boolean";
    case ParamType::kString: return "a string";
    case ParamType::kStringList: return "a list of strings";
    case ParamType::kFloatList: return "a list of numbers";
  }
  return "unknown";
}

namespace {

std::string FormatDouble(double d) {
  if (std::isnan(d)) return "nan";
  if (std::isinf(d)) return d > 0 ? "inf" : "-inf";
  char buf[40];
  for (int p = 1; p <= 17; ++p) {
    std::snprintf(buf, sizeof buf, "%.*g", p, d);
    if (std::strtod(buf, nullptr) == d) break;
  }
  std::string s = buf;
  if (s.find_first_of(".e") == std::string::npos) s += ".0";
  return s;
}

// A TOML basic string. Control characters (U+0000-U+001F, U+007F) may not
// appear raw in one: they are written as \uXXXX (\n as \n), so that any string
// toml++ accepted is written back readable.
std::string QuoteToml(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    const unsigned char u = static_cast<unsigned char>(c);
    if (c == '"' || c == '\\') out += '\\';
    if (c == '\n') { out += "\\n"; continue; }
    if (u < 0x20 || u == 0x7f) {
      char esc[8];
      std::snprintf(esc, sizeof esc, "\\u%04X", static_cast<unsigned>(u));
      out += esc;
      continue;
    }
    out += c;
  }
  return out + "\"";
}

// Shorthands for the schema.
ParamSpec I(const char* key, long long def, const char* help) { return {key, ParamType::kInt, def, {}, help}; }
ParamSpec F(const char* key, double def, const char* help) { return {key, ParamType::kFloat, def, {}, help}; }
ParamSpec B(const char* key, bool def, const char* help) { return {key, ParamType::kBool, def, {}, help}; }
ParamSpec S(const char* key, const char* def, std::vector<std::string> choices, const char* help) {
  return {key, ParamType::kString, std::string(def), std::move(choices), help};
}
ParamSpec SL(const char* key, std::vector<std::string> def, std::vector<std::string> choices, const char* help) {
  return {key, ParamType::kStringList, std::move(def), std::move(choices), help};
}

// A model's section: its closed-form fit method and every option of its
// descriptor, with the descriptor's defaults and choices.
void AppendModelSection(const ModelDescriptor& d, std::vector<ParamSpec>* schema) {
  std::vector<std::string> fits;
  for (FitMethod m : {FitMethod::kLeastSquares, FitMethod::kLwr})
    if (std::find(d.fit_methods.begin(), d.fit_methods.end(), m) != d.fit_methods.end()) fits.push_back(ToString(m));
  for (const OptionSpec& o : d.options) {
    ParamSpec q;
    q.key = d.name + "." + o.name;
    q.help = o.help + " (" + o.BoundsText() + ")";
    switch (o.type) {
      case OptionType::kBool: q.type = ParamType::kBool; q.default_value = std::get<bool>(o.default_value); break;
      case OptionType::kInt: q.type = ParamType::kInt; q.default_value = std::get<long long>(o.default_value); break;
      case OptionType::kFloat: q.type = ParamType::kFloat; q.default_value = std::get<double>(o.default_value); break;
      case OptionType::kChoice:
        q.type = ParamType::kString;
        q.default_value = std::get<std::string>(o.default_value);
        q.choices = o.choices;
        break;
    }
    schema->push_back(std::move(q));
  }
  if (!fits.empty()) schema->push_back(S((d.name + ".fit").c_str(), fits.front().c_str(), fits, "Regression"));
}

std::vector<ParamSpec> BuildSchema() {
  std::vector<std::string> kModels, kKinds;
  for (const Strategy& st : Strategies()) kModels.push_back(st.name);
  for (const ExperimentKind* k : RegisteredExperimentKinds()) kKinds.push_back(k->name);
  std::vector<ParamSpec> schema = {
      S("experiment.name", "", {}, "Name of the experiment (default: the config file's stem)"),
      S("experiment.kind", "accuracy", kKinds, "Which driver runs (an experiment kind)"),
      SL("experiment.models", std::vector<std::string>(kModels.begin(), kModels.begin() + 6), kModels,
         "Models to compare: dmp (classic DMP), dmp_naive (classic DMP reversed by lambda = -1), dmp_pair "
         "(a second DMP learned on the time-reversed demonstration), rdmp_single, rdmp_two (reversible DMP with "
         "one or two forcing terms), sd (Sidiropoulos & Doulgeri 2021)"),
      I("experiment.seed", 1, "Seed of every random choice (recovery trials)"),
      I("experiment.trajectories", 2, "Save trajectories (for plots) of the first N demonstrations"),

      SL("data.paths", {}, {},
         "Demonstration files or directories (.csv, .mat); ${VAR} is replaced by the environment variable (an "
         "entry with an unset variable is skipped, with a note); relative paths resolve against the config file"),
      SL("data.files", {}, {}, "Keep only files whose name without extension is in this list (empty: all)"),
      I("data.max_files", 0, "At most this many files per path entry (0: all)"),
      I("data.max_demos_per_file", 0, "At most this many demonstrations per MAT-file (0: all)"),
      F("data.csv_rate", 125.0, "Rate [Hz] of CSV files without a t column"),
      F("data.mat_rate", 100.0, "Rate [Hz] of MAT-files without dt (robot3d Cshape)"),
      S("data.glitches", "repair", {"error", "repair", "exclude", "ignore"}, "Glitch policy (see revdmp learn --help)"),
      F("data.glitch_ratio", 20.0, "A glitch departs from its neighbours by more than this many typical steps"),
      B("data.fixed", false, "data.paths belongs to the experiment (a scene's own demonstration): --data is refused"),

    };
  for (const ModelDescriptor* d : RegisteredModels()) AppendModelSection(*d, &schema);
  schema.insert(schema.end(), {
      S("rollout.integrator", "cvode", {"cvode", "rk4", "euler"}, "Integrator"),
      S("rollout.method", "bdf", {"bdf", "adams"}, "CVODE method"),
      F("rollout.rtol", 1e-8, "CVODE relative tolerance"),
      F("rollout.atol", 1e-10, "CVODE absolute tolerance (times each state's scale)"),
      F("rollout.max_step", 0.0, "CVODE largest step [s] (0: unlimited)"),
      I("rollout.max_num_steps", 100000, "CVODE steps per output interval"),
      F("rollout.step", 0.001, "rk4/euler step [s]"),
      I("rollout.samples", 1000, "Output samples per demonstrated duration T (all drivers but accuracy)"),

  });
  for (const ExperimentKind* k : RegisteredExperimentKinds())
    for (const ParamSpec& q : k->params) {
      ParamSpec full = q;
      full.key = k->name + "." + q.key;
      schema.push_back(std::move(full));
    }
  return schema;
}

// The sections of the schema, in order.
std::vector<std::string> Sections() {
  std::vector<std::string> s;
  for (const auto& p : ExperimentSchema()) {
    const std::string sec = p.key.substr(0, p.key.find('.'));
    if (s.empty() || s.back() != sec) s.push_back(sec);
  }
  return s;
}

bool TypeMatches(ParamType t, const ParamValue& v) {
  switch (t) {
    case ParamType::kInt: return std::holds_alternative<long long>(v);
    case ParamType::kFloat: return std::holds_alternative<double>(v);
    case ParamType::kBool: return std::holds_alternative<bool>(v);
    case ParamType::kString: return std::holds_alternative<std::string>(v);
    case ParamType::kStringList: return std::holds_alternative<std::vector<std::string>>(v);
    case ParamType::kFloatList: return std::holds_alternative<std::vector<double>>(v);
  }
  return false;
}

std::string ValueTypeName(const ParamValue& v) {
  switch (v.index()) {
    case 0: return "an integer";
    case 1: return "a number";
    case 2: return "a boolean";
    case 3: return "a string";
    case 4: return "a list of strings";
    default: return "a list of numbers";
  }
}

std::string Where(const std::string& origin, const toml::node& n) {
  const auto& src = n.source();
  std::string w = origin;
  if (src.begin.line > 0) w += ":" + std::to_string(src.begin.line);
  return w;
}

std::string TomlTypeName(const toml::node& n) {
  if (n.is_integer()) return "an integer";
  if (n.is_floating_point()) return "a floating-point number";
  if (n.is_boolean()) return "a boolean";
  if (n.is_string()) return "a string";
  if (n.is_array()) return "an array";
  if (n.is_table()) return "a table";
  return "a date/time";
}

// Converts a TOML node to a value of type t, or throws naming key and line.
// `label` names the value in messages ("key 'rdmp.basis_count'").
ParamValue FromToml(const toml::node& n, ParamType t, const std::string& label, const std::string& where) {
  auto bad = [&]() -> ParamValue {
    throw InputError(where + ": " + label + " must be " + ToString(t) + ", got " + TomlTypeName(n));
  };
  switch (t) {
    case ParamType::kInt:
      if (n.is_integer()) return static_cast<long long>(n.as_integer()->get());
      return bad();
    case ParamType::kFloat:
      if (n.is_floating_point()) return n.as_floating_point()->get();
      if (n.is_integer()) return static_cast<double>(n.as_integer()->get());
      return bad();
    case ParamType::kBool:
      if (n.is_boolean()) return n.as_boolean()->get();
      return bad();
    case ParamType::kString:
      if (n.is_string()) return n.as_string()->get();
      return bad();
    case ParamType::kStringList: {
      if (!n.is_array()) return bad();
      std::vector<std::string> v;
      size_t i = 0;
      for (const auto& e : *n.as_array()) {
        ++i;
        if (!e.is_string())
          throw InputError(where + ": " + label + " must be a list of strings; element " + std::to_string(i) +
                           " is " + TomlTypeName(e));
        v.push_back(e.as_string()->get());
      }
      return v;
    }
    case ParamType::kFloatList: {
      if (!n.is_array()) return bad();
      std::vector<double> v;
      size_t i = 0;
      for (const auto& e : *n.as_array()) {
        ++i;
        if (e.is_floating_point()) v.push_back(e.as_floating_point()->get());
        else if (e.is_integer()) v.push_back(static_cast<double>(e.as_integer()->get()));
        else
          throw InputError(where + ": " + label + " must be a list of numbers; element " + std::to_string(i) +
                           " is " + TomlTypeName(e));
      }
      return v;
    }
  }
  return bad();
}

std::string ValidKeysOf(const std::string& section) {
  std::string s;
  for (const auto& p : ExperimentSchema())
    if (p.key.compare(0, section.size() + 1, section + ".") == 0) s += (s.empty() ? "" : ", ") + p.key.substr(section.size() + 1);
  return s;
}

std::string SectionList() {
  std::string s;
  for (const auto& sec : Sections()) s += (s.empty() ? "" : ", ") + sec;
  return s + ", sweep";
}

// A sweep range table: { from, to, step } or { from, to, num [, scale] }.
std::vector<ParamValue> ExpandRange(const toml::table& t, const ParamSpec& spec, const std::string& where) {
  const std::string& key = spec.key;
  if (spec.type != ParamType::kInt && spec.type != ParamType::kFloat)
    throw InputError(where + ": sweep '" + key + "': a range { from, to, ... } needs a numeric key; give a list");
  for (auto&& [k, v] : t) {
    const std::string ks(k.str());
    if (ks != "from" && ks != "to" && ks != "step" && ks != "num" && ks != "scale")
      throw InputError(where + ": sweep '" + key + "': unknown range key '" + ks + "' (valid: from, to, step, num, scale)");
  }
  auto number = [&](const char* name, bool required) -> std::optional<double> {
    const toml::node* n = t.get(name);
    if (!n) {
      if (required) throw InputError(where + ": sweep '" + key + "': range needs '" + name + "'");
      return std::nullopt;
    }
    if (spec.type == ParamType::kInt && std::string(name) != "num") {
      if (!n->is_integer()) throw InputError(where + ": sweep '" + key + "': range '" + name + "' must be an integer");
      return static_cast<double>(n->as_integer()->get());
    }
    if (std::string(name) == "num") {
      if (!n->is_integer()) throw InputError(where + ": sweep '" + key + "': range 'num' must be an integer");
      return static_cast<double>(n->as_integer()->get());
    }
    if (n->is_integer()) return static_cast<double>(n->as_integer()->get());
    if (n->is_floating_point()) return n->as_floating_point()->get();
    throw InputError(where + ": sweep '" + key + "': range '" + name + "' must be a number");
  };
  const double from = *number("from", true), to = *number("to", true);
  const auto step = number("step", false);
  const auto num = number("num", false);
  std::string scale = "linear";
  if (const toml::node* s = t.get("scale")) {
    if (!s->is_string()) throw InputError(where + ": sweep '" + key + "': range 'scale' must be a string");
    scale = s->as_string()->get();
    if (scale != "linear" && scale != "log")
      throw InputError(where + ": sweep '" + key + "': range 'scale' = '" + scale + "' (valid: linear, log)");
  }
  if (step.has_value() == num.has_value())
    throw InputError(where + ": sweep '" + key + "': a range needs exactly one of 'step' and 'num'");
  if (!std::isfinite(from) || !std::isfinite(to))
    throw InputError(where + ": sweep '" + key + "': range bounds must be finite");
  std::vector<double> vals;
  if (step) {
    if (scale == "log") throw InputError(where + ": sweep '" + key + "': scale 'log' needs 'num', not 'step'");
    if (!(*step != 0.0) || !std::isfinite(*step)) throw InputError(where + ": sweep '" + key + "': range 'step' must be non-zero");
    const double n = std::floor((to - from) / *step * (1.0 + 1e-12) + 1e-9);
    if (n < 0.0)
      throw InputError(where + ": sweep '" + key + "': empty range (from " + FormatDouble(from) + " to " +
                       FormatDouble(to) + " step " + FormatDouble(*step) + ")");
    if (n > 100000) throw InputError(where + ": sweep '" + key + "': range has more than 100000 values");
    for (long i = 0; i <= static_cast<long>(n); ++i) vals.push_back(from + *step * static_cast<double>(i));
  } else {
    const long n = static_cast<long>(*num);
    if (n < 1) throw InputError(where + ": sweep '" + key + "': empty range (num = " + std::to_string(n) + ")");
    if (n > 100000) throw InputError(where + ": sweep '" + key + "': range has more than 100000 values");
    if (scale == "log" && !(from > 0.0 && to > 0.0))
      throw InputError(where + ": sweep '" + key + "': a log range needs from > 0 and to > 0");
    for (long i = 0; i < n; ++i) {
      const double a = n == 1 ? 0.0 : static_cast<double>(i) / static_cast<double>(n - 1);
      double v = scale == "log" ? std::pow(10.0, std::log10(from) + a * (std::log10(to) - std::log10(from)))
                                : from + a * (to - from);
      if (i == n - 1 && n > 1) v = to;  // exact end point
      if (i == 0) v = from;
      vals.push_back(v);
    }
  }
  std::vector<ParamValue> out;
  for (double v : vals) {
    // 15 significant digits: 0.1 + 2 * 0.1 is 0.3, 10^-8 from a log range is 1e-08.
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.15g", v);
    v = std::strtod(buf, nullptr);
    if (spec.type == ParamType::kInt) {
      const double r = std::round(v);
      if (std::abs(r - v) > 1e-9 * (1.0 + std::abs(v)))
        throw InputError(where + ": sweep '" + key + "': range value " + FormatDouble(v) + " is not an integer");
      // Beyond 2^53 a double no longer holds every integer (and beyond 2^63
      // the conversion is undefined).
      if (!(std::abs(r) <= 9007199254740992.0))
        throw InputError(where + ": sweep '" + key + "': range value " + FormatDouble(v) +
                         " is too large for an integer range (|value| <= 2^53)");
      out.emplace_back(static_cast<long long>(r));
    } else {
      out.emplace_back(v);
    }
  }
  return out;
}

void ParseSweepNode(const toml::node& node, const std::string& path, const std::string& origin,
                    std::map<std::string, SweepAxis>* axes, ParamSet* check) {
  const std::string where = Where(origin, node);
  const ParamSpec* spec = FindParam(path);
  if (!spec) {
    // A dotted TOML key (rdmp.basis_count = [...] inside [sweep]) arrives as
    // nested tables: recurse into a section name.
    bool is_section = false;
    for (const auto& s : Sections()) is_section |= (s == path);
    if (node.is_table() && is_section) {
      for (auto&& [k, v] : *node.as_table()) ParseSweepNode(v, path + "." + std::string(k.str()), origin, axes, check);
      return;
    }
    throw InputError(where + ": unknown sweep key '" + path + "' (a sweep key is a parameter such as 'rdmp.basis_count')");
  }
  if (path == "experiment.kind" || path == "experiment.name")
    throw InputError(where + ": sweep key '" + path + "' cannot be swept (one driver and one name per sweep)");
  if (axes->count(path)) throw InputError(where + ": sweep key '" + path + "' given twice");
  SweepAxis axis;
  axis.key = path;
  if (node.is_table()) {
    axis.values = ExpandRange(*node.as_table(), *spec, where);
  } else if (node.is_array()) {
    const toml::array& arr = *node.as_array();
    if (arr.empty()) throw InputError(where + ": sweep '" + path + "': empty list");
    size_t i = 0;
    for (const auto& e : arr) {
      ++i;
      axis.values.push_back(
          FromToml(e, spec->type, "sweep value " + std::to_string(i) + " of '" + path + "'", where));
      check->Set(path, axis.values.back(), where);  // choices
    }
  } else {
    throw InputError(where + ": sweep '" + path + "' must be a list of values or a range table { from, to, step | num }, got " +
                     TomlTypeName(node));
  }
  (*axes)[path] = std::move(axis);
}

}  // namespace

std::string FormatParamValue(const ParamValue& v) {
  switch (v.index()) {
    case 0: return std::to_string(std::get<long long>(v));
    case 1: return FormatDouble(std::get<double>(v));
    case 2: return std::get<bool>(v) ? "true" : "false";
    case 3: return QuoteToml(std::get<std::string>(v));
    case 4: {
      std::string s = "[";
      for (const auto& e : std::get<std::vector<std::string>>(v)) s += (s.size() > 1 ? ", " : "") + QuoteToml(e);
      return s + "]";
    }
    default: {
      std::string s = "[";
      for (double e : std::get<std::vector<double>>(v)) s += (s.size() > 1 ? ", " : "") + FormatDouble(e);
      return s + "]";
    }
  }
}

std::string FormatParamCell(const ParamValue& v) {
  switch (v.index()) {
    case 0: return std::to_string(std::get<long long>(v));
    case 1: return FormatDouble(std::get<double>(v));
    case 2: return std::get<bool>(v) ? "true" : "false";
    case 3: return std::get<std::string>(v);
    case 4: {
      std::string s;
      for (const auto& e : std::get<std::vector<std::string>>(v)) s += (s.empty() ? "" : ";") + e;
      return s;
    }
    default: {
      std::string s;
      for (double e : std::get<std::vector<double>>(v)) s += (s.empty() ? "" : ";") + FormatDouble(e);
      return s;
    }
  }
}

namespace {

// The schema depends on the registered models, strategies and experiment
// kinds; it is rebuilt when one is added. Earlier versions are kept (never
// freed), so references handed out stay valid.
struct SchemaVersion {
  size_t registered = 0;
  std::vector<ParamSpec> specs;
  std::map<std::string, const ParamSpec*> index;
};

const SchemaVersion& CurrentSchema() {
  static std::mutex mutex;
  static const SchemaVersion* current = nullptr;
  const size_t registered = RegisteredModels().size() + Strategies().size() + RegisteredExperimentKinds().size();
  std::lock_guard<std::mutex> lock(mutex);
  if (!current || current->registered != registered) {
    auto* v = new SchemaVersion;
    v->registered = registered;
    v->specs = BuildSchema();
    for (const auto& p : v->specs) v->index[p.key] = &p;
    current = v;
  }
  return *current;
}

}  // namespace

const std::vector<ParamSpec>& ExperimentSchema() { return CurrentSchema().specs; }

const ParamSpec* FindParam(const std::string& key) {
  const auto& index = CurrentSchema().index;
  auto it = index.find(key);
  return it == index.end() ? nullptr : it->second;
}

ParamSet::ParamSet() {
  for (const auto& p : ExperimentSchema()) values_[p.key] = p.default_value;
}

void ParamSet::Set(const std::string& key, const ParamValue& value, const std::string& origin) {
  const ParamSpec* spec = FindParam(key);
  const std::string where = origin.empty() ? std::string() : origin + ": ";
  if (!spec) throw InputError(where + "unknown key '" + key + "'");
  ParamValue v = value;
  if (spec->type == ParamType::kFloat && std::holds_alternative<long long>(v))
    v = static_cast<double>(std::get<long long>(v));
  if (spec->type == ParamType::kFloatList && std::holds_alternative<std::vector<std::string>>(v) &&
      std::get<std::vector<std::string>>(v).empty())
    v = std::vector<double>{};
  if (!TypeMatches(spec->type, v))
    throw InputError(where + "key '" + key + "' must be " + ToString(spec->type) + ", got " + ValueTypeName(v));
  if (!spec->choices.empty()) {
    auto check = [&](const std::string& s) {
      for (const auto& c : spec->choices)
        if (c == s) return;
      std::string valid;
      for (const auto& c : spec->choices) valid += (valid.empty() ? "" : ", ") + c;
      throw InputError(where + "key '" + key + "': unknown value '" + s + "' (valid: " + valid + ")");
    };
    if (spec->type == ParamType::kString) check(std::get<std::string>(v));
    if (spec->type == ParamType::kStringList)
      for (const auto& s : std::get<std::vector<std::string>>(v)) check(s);
  }
  values_[key] = v;
}

const ParamValue& ParamSet::Get(const std::string& key) const {
  auto it = values_.find(key);
  if (it == values_.end()) throw std::logic_error("ParamSet: no key '" + key + "'");
  return it->second;
}

#define REVDMP_PARAM_GETTER(NAME, TYPE)                                              \
  const TYPE& ParamSet_##NAME(const ParamValue& v, const std::string& key) {         \
    if (const TYPE* p = std::get_if<TYPE>(&v)) return *p;                            \
    throw std::logic_error("ParamSet: key '" + key + "' is not of type " #TYPE);     \
  }
namespace {
REVDMP_PARAM_GETTER(Int, long long)
REVDMP_PARAM_GETTER(Float, double)
REVDMP_PARAM_GETTER(Bool, bool)
REVDMP_PARAM_GETTER(Str, std::string)
REVDMP_PARAM_GETTER(StrList, std::vector<std::string>)
REVDMP_PARAM_GETTER(FloatList, std::vector<double>)
}  // namespace
#undef REVDMP_PARAM_GETTER

long long ParamSet::Int(const std::string& key) const { return ParamSet_Int(Get(key), key); }
double ParamSet::Float(const std::string& key) const { return ParamSet_Float(Get(key), key); }
bool ParamSet::Bool(const std::string& key) const { return ParamSet_Bool(Get(key), key); }
const std::string& ParamSet::Str(const std::string& key) const { return ParamSet_Str(Get(key), key); }
const std::vector<std::string>& ParamSet::StrList(const std::string& key) const { return ParamSet_StrList(Get(key), key); }
const std::vector<double>& ParamSet::FloatList(const std::string& key) const { return ParamSet_FloatList(Get(key), key); }

int ParamSet::NonNegativeInt(const std::string& key) const {
  const long long v = Int(key);
  if (v < 0 || v > 1000000000) throw InputError("config: " + key + " = " + std::to_string(v) + ". Violated constraint: 0 <= " + key + " <= 10^9");
  return static_cast<int>(v);
}

std::string ParamSet::ToToml() const {
  std::ostringstream os;
  std::string section;
  for (const auto& p : ExperimentSchema()) {
    const std::string sec = p.key.substr(0, p.key.find('.'));
    if (sec != section) {
      os << (section.empty() ? "" : "\n") << "[" << sec << "]\n";
      section = sec;
    }
    os << p.key.substr(sec.size() + 1) << " = " << FormatParamValue(Get(p.key)) << "\n";
  }
  return os.str();
}

std::size_t ExperimentConfig::PointCount() const {
  // Saturates instead of wrapping: six axes of 100000 values are 10^30 points
  // (which ParseExperimentConfig refuses), not that number modulo 2^64.
  std::size_t n = 1;
  for (const auto& a : sweep) {
    const std::size_t k = a.values.size();
    if (k != 0 && n > std::numeric_limits<std::size_t>::max() / k) return std::numeric_limits<std::size_t>::max();
    n *= k;
  }
  return n;
}

std::vector<std::pair<std::string, ParamValue>> ExperimentConfig::PointOverrides(std::size_t index) const {
  std::vector<std::pair<std::string, ParamValue>> out(sweep.size());
  for (size_t i = sweep.size(); i-- > 0;) {
    const auto& a = sweep[i];
    out[i] = {a.key, a.values[index % a.values.size()]};
    index /= a.values.size();
  }
  return out;
}

ParamSet ExperimentConfig::PointParams(std::size_t index) const {
  ParamSet p = params;
  for (const auto& [k, v] : PointOverrides(index)) p.Set(k, v, origin);
  return p;
}

std::string ExperimentConfig::ResolvedToml() const {
  std::string s;
  for (const auto& o : overrides) s += "# --set " + o + "\n";
  if (!overrides.empty()) s += "\n";
  s += params.ToToml();
  if (!sweep.empty()) {
    s += "\n[sweep]\n";
    for (const auto& a : sweep) {
      std::string list = "[";
      for (const auto& v : a.values) list += (list.size() > 1 ? ", " : "") + FormatParamValue(v);
      s += "\"" + a.key + "\" = " + list + "]\n";
    }
  }
  return s;
}

namespace {

// toml++ 3.3.0 (Debian 12) enters parse_key() from a table header whose key
// does not start with a key character ("[\0", "[[[1]]]", "[[="): an assertion
// in debug builds and __builtin_assume, i.e. undefined behaviour, in release
// builds (found by fuzz_experiment_config; upstream marzer/tomlplusplus#301).
// Such text is refused before toml++ sees it, as are control characters,
// which TOML allows nowhere but tab. (A line of a multi-line string starting
// with such a "header" is refused too: no config key holds one.)
// Non-ASCII characters outside strings and comments are a syntax error in
// TOML 1.0 (bare keys and all other values are ASCII) — and toml++ 3.3's
// generated whitespace test reaches TOML_UNREACHABLE (undefined behaviour) for
// U+00A1..U+0499, U+2CEE..U+30E7 and U+FB26..U+FEFE (found by
// fuzz_experiment_config). So they are refused before toml++ sees them: a
// small lexer tracks comments and the four kinds of strings; after a
// line-ending backslash in a multi-line basic string (where toml++ skips
// whitespace) the first character must be ASCII too. And toml++ scans a bare
// value (number, date, boolean, inf, nan) with that whitespace test up to a
// value terminator, through quotes (`x = 0a'''` and U+0494 reached it; found by
// fuzz_experiment_config), so such a value must be ASCII up to its terminator.
void PrecheckNonAscii(const std::string& text, const std::string& origin) {
  enum class St { kNormal, kComment, kBasic, kLiteral, kMlBasic, kMlLiteral } st = St::kNormal;
  long line = 1;
  const size_t n = text.size();
  // Brackets of values (after '=' or inside an array / inline table): a
  // closer of the wrong kind (`[1, }`) makes toml++ 3.3 call parse_value on a
  // value terminator, an assumption that is undefined behaviour in release
  // builds (found by fuzz_experiment_config). Table headers are not values.
  std::string open;  // stack of '[' and '{'
  bool in_value = false;
  bool expect_value = false;  // after '=', and after '[' or ',' in an array: a value starts next
  auto blank = [](char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n'; };
  auto bad_closer = [&](char c) {
    throw InputError(origin + ":" + std::to_string(line) + ": TOML syntax error: unexpected '" + std::string(1, c) +
                     "'" + (open.empty() ? std::string() : " (expected '" + std::string(1, open.back() == '[' ? ']' : '}') + "')"));
  };
  auto starts = [&](size_t i, const char* s3) { return i + 2 < n && text.compare(i, 3, s3) == 0; };
  for (size_t i = 0; i < n; ++i) {
    const char c = text[i];
    if (c == '\n') ++line;
    switch (st) {
      case St::kNormal:
        if (static_cast<unsigned char>(c) >= 0x80)
          throw InputError(origin + ":" + std::to_string(line) +
                           ": TOML syntax error: a non-ASCII character outside a string or comment");
        if (expect_value && !blank(c)) {
          expect_value = false;
          if (std::strchr("\"'[{]},#", c) == nullptr) {  // a bare value
            for (size_t j = i; j < n && !blank(text[j]) && std::strchr("]},#", text[j]) == nullptr; ++j)
              if (static_cast<unsigned char>(text[j]) >= 0x80)
                throw InputError(origin + ":" + std::to_string(line) +
                                 ": TOML syntax error: a non-ASCII character in a value (strings are quoted)");
          }
        }
        if (c == '=') expect_value = true;
        if (c == ',' && !open.empty() && open.back() == '[') expect_value = true;
        if (c == '\n' && open.empty()) in_value = false;
        if (c == '=' && open.empty()) in_value = true;
        if ((c == '[' || c == '{') && (in_value || !open.empty())) {
          open.push_back(c);
          expect_value = c == '[';
        }
        if (c == ']' && !open.empty()) {
          if (open.back() != '[') bad_closer(c);
          open.pop_back();
        }
        if (c == '}' && (in_value || !open.empty())) {
          if (open.empty() || open.back() != '{') bad_closer(c);
          open.pop_back();
        }
        if (c == '#') st = St::kComment;
        else if (starts(i, "\"\"\"")) { st = St::kMlBasic; i += 2; }
        else if (starts(i, "'''")) { st = St::kMlLiteral; i += 2; }
        else if (c == '"') st = St::kBasic;
        else if (c == '\'') st = St::kLiteral;
        break;
      case St::kComment:
        if (c == '\n') st = St::kNormal;
        break;
      case St::kBasic:
        if (c == '\\' && i + 1 < n && text[i + 1] != '\n') ++i;
        else if (c == '"' || c == '\n') st = St::kNormal;
        break;
      case St::kLiteral:
        if (c == '\'' || c == '\n') st = St::kNormal;
        break;
      case St::kMlBasic:
        if (c == '\\' && i + 1 < n) {
          size_t j = i + 1;
          if (text[j] == ' ' || text[j] == '\t' || text[j] == '\r' || text[j] == '\n') {
            while (j < n && (text[j] == ' ' || text[j] == '\t' || text[j] == '\r' || text[j] == '\n')) {
              if (text[j] == '\n') ++line;
              ++j;
            }
            if (j < n && static_cast<unsigned char>(text[j]) >= 0x80)
              throw InputError(origin + ":" + std::to_string(line) +
                               ": a non-ASCII character right after a line-ending backslash is not accepted");
            i = j - 1;
          } else {
            ++i;  // an escape
          }
        } else if (starts(i, "\"\"\"")) {
          st = St::kNormal;
          i += 2;
          for (int q = 0; q < 2 && i + 1 < n && text[i + 1] == '"'; ++q) ++i;  //  and " end in quotes
        }
        break;
      case St::kMlLiteral:
        if (starts(i, "'''")) {
          st = St::kNormal;
          i += 2;
          for (int q = 0; q < 2 && i + 1 < n && text[i + 1] == '\''; ++q) ++i;
        }
        break;
    }
  }
}

void PrecheckToml(const std::string& text, const std::string& origin) {
  PrecheckNonAscii(text, origin);
  long line = 1;
  size_t line_start = 0;
  for (size_t i = 0; i <= text.size(); ++i) {
    if (i == text.size() || text[i] == '\n') {
      size_t j = line_start;
      while (j < i && (text[j] == ' ' || text[j] == '\t')) ++j;
      if (j < i && text[j] == '[') {
        ++j;
        if (j < i && text[j] == '[') ++j;
        while (j < i && (text[j] == ' ' || text[j] == '\t')) ++j;
        const char c = j < i ? text[j] : '\n';
        const bool key_start = std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '"' || c == '\'';
        if (!key_start)
          throw InputError(origin + ":" + std::to_string(line) + ": TOML syntax error: a table header must start with a key");
      }
      ++line;
      line_start = i + 1;
      continue;
    }
    const unsigned char u = static_cast<unsigned char>(text[i]);
    if ((u < 0x20 && u != '\t' && u != '\r') || u == 0x7f) {
      char code[8];
      std::snprintf(code, sizeof code, "%04X", static_cast<unsigned>(u));
      throw InputError(origin + ":" + std::to_string(line) + ": TOML syntax error: control character U+" + code +
                       " (write it as \\u" + code + " inside a string)");
    }
  }
}

}  // namespace

ExperimentConfig ParseExperimentConfig(const std::string& text, const std::string& origin, const std::string& dir) {
  PrecheckToml(text, origin);
  toml::table root;
  try {
    root = toml::parse(text, origin);
  } catch (const toml::parse_error& e) {
    std::ostringstream os;
    os << origin << ":" << e.source().begin.line << ":" << e.source().begin.column << ": TOML syntax error: " << e.description();
    throw InputError(os.str());
  }
  ExperimentConfig cfg;
  cfg.origin = origin;
  cfg.dir = dir;
  const std::vector<std::string> sections = Sections();
  std::map<std::string, SweepAxis> axes;
  for (auto&& [k, node] : root) {
    const std::string sec(k.str());
    const std::string where = Where(origin, node);
    if (sec == "sweep") {
      if (!node.is_table()) throw InputError(where + ": 'sweep' must be a table");
      ParamSet check;
      for (auto&& [sk, sv] : *node.as_table()) ParseSweepNode(sv, std::string(sk.str()), origin, &axes, &check);
      continue;
    }
    bool known = false;
    for (const auto& s : sections) known |= (s == sec);
    if (!known) {
      if (node.is_table()) throw InputError(where + ": unknown section [" + sec + "] (valid: " + SectionList() + ")");
      throw InputError(where + ": unknown key '" + sec + "' outside any section (valid sections: " + SectionList() + ")");
    }
    if (!node.is_table()) throw InputError(where + ": '" + sec + "' must be a section ([" + sec + "])");
    for (auto&& [kk, v] : *node.as_table()) {
      const std::string key = sec + "." + std::string(kk.str());
      const std::string w = Where(origin, v);
      const ParamSpec* spec = FindParam(key);
      if (!spec) throw InputError(w + ": unknown key '" + key + "' (valid keys in [" + sec + "]: " + ValidKeysOf(sec) + ")");
      cfg.params.Set(key, FromToml(v, spec->type, "key '" + key + "'", w), w);
    }
  }
  for (auto& [key, axis] : axes) cfg.sweep.push_back(std::move(axis));
  if (cfg.PointCount() > 1000000) throw InputError(origin + ": the sweep has more than 10^6 points");
  if (cfg.params.Str("experiment.name").empty()) {
    std::string stem = origin.substr(origin.find_last_of('/') == std::string::npos ? 0 : origin.find_last_of('/') + 1);
    if (stem.find('.') != std::string::npos) stem = stem.substr(0, stem.find_last_of('.'));
    cfg.params.Set("experiment.name", stem.empty() ? std::string("experiment") : stem);
  }
  return cfg;
}

ExperimentConfig LoadExperimentConfig(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError("cannot read config file '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  const auto slash = path.find_last_of('/');
  const std::string dir = slash == std::string::npos ? "." : (slash == 0 ? "/" : path.substr(0, slash));
  return ParseExperimentConfig(ss.str(), path, dir);
}

std::string Fnv1a64Hex(const std::string& text) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : text) {
    h ^= c;
    h *= 1099511628211ull;
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

}  // namespace revdmp

namespace revdmp {

void ApplyOverride(ExperimentConfig* cfg, const std::string& assignment) {
  const auto eq = assignment.find('=');
  const std::string where = "--set " + assignment;
  if (eq == std::string::npos || eq == 0)
    throw InputError(where + ": expected section.key=value (e.g. recovery.trials=20)");
  const std::string key = assignment.substr(0, eq), text = assignment.substr(eq + 1);
  const ParamSpec* spec = FindParam(key);
  if (!spec) {
    const std::string sec = key.substr(0, key.find('.'));
    throw InputError(where + ": unknown key '" + key + "' (valid keys in [" + sec + "]: " + ValidKeysOf(sec) + ")");
  }
  if (key == "sweep" || key.rfind("sweep.", 0) == 0) throw InputError(where + ": the [sweep] table cannot be set");
  // The value as TOML; a bare word is a string, and "a,b" a list.
  std::string toml_text = text;
  const bool list = spec->type == ParamType::kStringList || spec->type == ParamType::kFloatList;
  if (list && (text.empty() || text.front() != '[')) {
    toml_text = "[";
    size_t start = 0;
    while (start <= text.size() && !text.empty()) {
      const size_t comma = text.find(',', start);
      const std::string item = text.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
      toml_text += (toml_text.size() > 1 ? ", " : "") +
                   (spec->type == ParamType::kStringList ? QuoteToml(item) : item);
      if (comma == std::string::npos) break;
      start = comma + 1;
    }
    toml_text += "]";
  } else if (spec->type == ParamType::kString && (text.empty() || text.front() != '"')) {
    toml_text = QuoteToml(text);
  }
  PrecheckToml("v = " + toml_text, where);
  toml::table t;
  try {
    t = toml::parse("v = " + toml_text, where);
  } catch (const toml::parse_error& e) {
    throw InputError(where + ": not a valid value (" + std::string(e.description()) + ")");
  }
  const ParamValue v = FromToml(*t.get("v"), spec->type, "key '" + key + "'", where);
  cfg->params.Set(key, v, where);
  cfg->overrides.push_back(assignment);
}

}  // namespace revdmp
