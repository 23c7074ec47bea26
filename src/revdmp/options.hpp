// Options as data (OMPL's parameter sets): each model declares its options
// once, as an OptionTable over its options struct. The table gives every
// front end what it needs — the CLI's flags and --help, the experiment
// configs' TOML keys, the Python keyword arguments, the documentation — and
// sets, reads and checks the struct's fields by name. Defaults are the
// struct's own member initialisers: a default is written in one place.
#pragma once

#include <functional>
#include <limits>
#include <map>
#include <string>
#include <utility>
#include <variant>
#include <vector>

#include "revdmp/error.hpp"

namespace revdmp {

/// The value of one option.
using OptionValue = std::variant<bool, long long, double, std::string>;

enum class OptionType { kBool, kInt, kFloat, kChoice };
std::string ToString(OptionType t);  // "bool", "int", "float", "choice"
/// "true", "12", "0.01" (shortest round-trip form), "phase-end".
std::string FormatOptionValue(const OptionValue& v);

/// One option: its name (snake_case: the TOML key and the Python keyword;
/// the CLI flag is --name with '-' for '_'), type, default, bounds or
/// choices, and help text (with units).
struct OptionSpec {
  std::string name;
  OptionType type = OptionType::kFloat;
  OptionValue default_value = 0.0;
  /// Numbers: value in [lower, upper]; an open end excludes the bound.
  double lower = -std::numeric_limits<double>::infinity();
  double upper = std::numeric_limits<double>::infinity();
  bool lower_open = false, upper_open = false;
  std::vector<std::string> choices;  // kChoice
  std::string help;
  /// CLI only: other flag names (e.g. "--basis" for basis_count) and, for a
  /// bool, flags that set a value ("--no-speed-scaling" sets false).
  std::vector<std::string> cli_aliases;
  std::vector<std::pair<std::string, bool>> cli_switches;

  /// "" if `v` is admissible, else a message naming the option, the value
  /// and the bounds or choices ("epsilon = 1.5: must be in (0, 1)").
  std::string Check(const OptionValue& v) const;
  /// "(0, 1)", "[0, inf)", "phase-end|asymptotic", "true|false".
  std::string BoundsText() const;
  /// The CLI flag: "--" + name with '_' replaced by '-'.
  std::string Flag() const;
  /// `v` converted to this option's type where that loses nothing (an
  /// integer for a float option; a whole float for an int option; "true" /
  /// "false" / numbers from text, as a command line gives them); throws
  /// InputError naming the option otherwise.
  OptionValue Convert(const OptionValue& v) const;
  /// Parses a command-line or TOML string value; throws InputError.
  OptionValue Parse(const std::string& text) const;
};

/// Option values by name (the ones set; the others keep their defaults).
class OptionValues {
 public:
  OptionValues() = default;
  OptionValues(std::initializer_list<std::pair<const std::string, OptionValue>> v) : values_(v) {}
  void Set(const std::string& name, OptionValue v) { values_[name] = std::move(v); }
  const OptionValue* Find(const std::string& name) const {
    auto it = values_.find(name);
    return it == values_.end() ? nullptr : &it->second;
  }
  bool empty() const { return values_.empty(); }
  const std::map<std::string, OptionValue>& values() const { return values_; }

 private:
  std::map<std::string, OptionValue> values_;
};

/// The options of one options struct `Opts`: specs plus typed access.
template <typename Opts>
class OptionTable {
 public:
  struct Field {
    OptionSpec spec;
    std::function<void(Opts&, const OptionValue&)> set;
    std::function<OptionValue(const Opts&)> get;
  };

  /// A number or bool field reached by `ref` (a lambda returning a reference
  /// to the member, e.g. [](RdmpOptions& o) -> double& { return o.epsilon; }).
  template <typename T, typename Ref>
  OptionTable& Add(std::string name, Ref ref, std::string help, double lower = -kInf, double upper = kInf,
                   bool lower_open = false, bool upper_open = false) {
    Field f;
    f.spec.name = std::move(name);
    f.spec.help = std::move(help);
    f.spec.lower = lower;
    f.spec.upper = upper;
    f.spec.lower_open = lower_open;
    f.spec.upper_open = upper_open;
    if constexpr (std::is_same_v<T, bool>) {
      f.spec.type = OptionType::kBool;
      f.set = [ref](Opts& o, const OptionValue& v) { ref(o) = std::get<bool>(v); };
      f.get = [ref](const Opts& o) { return OptionValue(ref(const_cast<Opts&>(o))); };
    } else if constexpr (std::is_integral_v<T>) {
      f.spec.type = OptionType::kInt;
      f.set = [ref](Opts& o, const OptionValue& v) { ref(o) = static_cast<T>(std::get<long long>(v)); };
      f.get = [ref](const Opts& o) { return OptionValue(static_cast<long long>(ref(const_cast<Opts&>(o)))); };
    } else {
      f.spec.type = OptionType::kFloat;
      f.set = [ref](Opts& o, const OptionValue& v) { ref(o) = std::get<double>(v); };
      f.get = [ref](const Opts& o) { return OptionValue(static_cast<double>(ref(const_cast<Opts&>(o)))); };
    }
    f.spec.default_value = f.get(Opts{});
    fields_.push_back(std::move(f));
    return *this;
  }

  /// An enum field; its choices are ToString(e) of `values`.
  template <typename E, typename Ref>
  OptionTable& AddChoice(std::string name, Ref ref, std::vector<E> values, std::string help) {
    Field f;
    f.spec.name = std::move(name);
    f.spec.type = OptionType::kChoice;
    f.spec.help = std::move(help);
    for (E e : values) f.spec.choices.push_back(ToString(e));
    f.set = [ref, values](Opts& o, const OptionValue& v) {
      for (E e : values)
        if (ToString(e) == std::get<std::string>(v)) ref(o) = e;
    };
    f.get = [ref](const Opts& o) { return OptionValue(ToString(ref(const_cast<Opts&>(o)))); };
    f.spec.default_value = f.get(Opts{});
    fields_.push_back(std::move(f));
    return *this;
  }

  /// Adds CLI aliases / switches to the last field added.
  OptionTable& Alias(std::string flag) {
    fields_.back().spec.cli_aliases.push_back(std::move(flag));
    return *this;
  }
  OptionTable& Switch(std::string flag, bool value) {
    fields_.back().spec.cli_switches.emplace_back(std::move(flag), value);
    return *this;
  }

  std::vector<OptionSpec> Specs() const {
    std::vector<OptionSpec> s;
    for (const auto& f : fields_) s.push_back(f.spec);
    return s;
  }
  const std::vector<Field>& fields() const { return fields_; }

  /// Opts{} with `values` applied. Throws InputError naming `context` (the
  /// model) and the option for an unknown name (listing the valid ones), a
  /// value of the wrong type, or a value outside its bounds or choices.
  Opts Make(const OptionValues& values, const std::string& context) const {
    Opts o;
    Apply(values, context, &o);
    return o;
  }
  void Apply(const OptionValues& values, const std::string& context, Opts* o) const {
    for (const auto& [name, value] : values.values()) {
      const Field* f = Find(name);
      if (!f) throw InputError(context + ": unknown option '" + name + "' (valid: " + Names() + ")");
      const OptionValue v = f->spec.Convert(value);
      const std::string err = f->spec.Check(v);
      if (!err.empty()) throw InputError(context + ": " + err);
      f->set(*o, v);
    }
  }
  /// Every option's value in `o`.
  OptionValues Read(const Opts& o) const {
    OptionValues v;
    for (const auto& f : fields_) v.Set(f.spec.name, f.get(o));
    return v;
  }
  const Field* Find(const std::string& name) const {
    for (const auto& f : fields_)
      if (f.spec.name == name) return &f;
    return nullptr;
  }
  std::string Names() const {
    std::string s;
    for (const auto& f : fields_) s += (s.empty() ? "" : ", ") + f.spec.name;
    return s;
  }

  static constexpr double kInf = std::numeric_limits<double>::infinity();

 private:
  std::vector<Field> fields_;
};

}  // namespace revdmp
