// Options as data. See options.hpp.
#include "revdmp/options.hpp"

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>

namespace revdmp {

namespace {

std::string Shortest(double d) {
  if (std::isnan(d)) return "nan";
  if (std::isinf(d)) return d > 0 ? "inf" : "-inf";
  char buf[40];
  for (int p = 1; p <= 17; ++p) {
    std::snprintf(buf, sizeof buf, "%.*g", p, d);
    if (std::strtod(buf, nullptr) == d) break;
  }
  return buf;
}

std::string TypeName(OptionType t) {
  switch (t) {
    case OptionType::kBool: return "true or false";
    case OptionType::kInt: return "an integer";
    case OptionType::kFloat: return "a number";
    case OptionType::kChoice: return "a string";
  }
  return "?";
}

}  // namespace

std::string ToString(OptionType t) {
  switch (t) {
    case OptionType::kBool: return "bool";
    case OptionType::kInt: return "int";
    case OptionType::kFloat: return "float";
    case OptionType::kChoice: return "choice";
  }
  return "?";
}

std::string FormatOptionValue(const OptionValue& v) {
  if (const bool* b = std::get_if<bool>(&v)) return *b ? "true" : "false";
  if (const long long* i = std::get_if<long long>(&v)) return std::to_string(*i);
  if (const double* d = std::get_if<double>(&v)) return Shortest(*d);
  return std::get<std::string>(v);
}

std::string OptionSpec::BoundsText() const {
  switch (type) {
    case OptionType::kBool: return "true|false";
    case OptionType::kChoice: {
      std::string s;
      for (const auto& c : choices) s += (s.empty() ? "" : "|") + c;
      return s;
    }
    default:
      return std::string(lower_open || std::isinf(lower) ? "(" : "[") + Shortest(lower) + ", " + Shortest(upper) +
             (upper_open || std::isinf(upper) ? ")" : "]");
  }
}

std::string OptionSpec::Flag() const {
  std::string f = "--" + name;
  for (char& c : f)
    if (c == '_') c = '-';
  return f;
}

std::string OptionSpec::Check(const OptionValue& v) const {
  const std::string shown = name + " = " + FormatOptionValue(v);
  switch (type) {
    case OptionType::kBool:
      if (!std::holds_alternative<bool>(v)) return name + " must be true or false";
      return {};
    case OptionType::kChoice: {
      if (!std::holds_alternative<std::string>(v)) return name + " must be one of " + BoundsText();
      for (const auto& c : choices)
        if (c == std::get<std::string>(v)) return {};
      return shown + ": unknown value (valid: " + BoundsText() + ")";
    }
    case OptionType::kInt:
    case OptionType::kFloat: {
      double x;
      if (type == OptionType::kInt) {
        if (!std::holds_alternative<long long>(v)) return name + " must be an integer";
        x = static_cast<double>(std::get<long long>(v));
      } else {
        if (!std::holds_alternative<double>(v)) return name + " must be a number";
        x = std::get<double>(v);
      }
      const bool ok = std::isfinite(x) && (lower_open ? x > lower : x >= lower) && (upper_open ? x < upper : x <= upper);
      if (!ok) return shown + ": must be in " + BoundsText();
      return {};
    }
  }
  return {};
}

OptionValue OptionSpec::Convert(const OptionValue& v) const {
  if (const std::string* s = std::get_if<std::string>(&v); s && type != OptionType::kChoice) return Parse(*s);
  switch (type) {
    case OptionType::kBool:
      if (std::holds_alternative<bool>(v)) return v;
      break;
    case OptionType::kInt:
      if (std::holds_alternative<long long>(v)) return v;
      if (const double* d = std::get_if<double>(&v); d && std::isfinite(*d) && *d == std::floor(*d) && std::abs(*d) < 9e15)
        return static_cast<long long>(*d);
      break;
    case OptionType::kFloat:
      if (std::holds_alternative<double>(v)) return v;
      if (const long long* i = std::get_if<long long>(&v)) return static_cast<double>(*i);
      break;
    case OptionType::kChoice:
      if (std::holds_alternative<std::string>(v)) return v;
      break;
  }
  throw InputError("option " + name + " must be " + TypeName(type) + ", got " + FormatOptionValue(v));
}

OptionValue OptionSpec::Parse(const std::string& text) const {
  auto bad = [&]() -> OptionValue {
    throw InputError("option " + name + " must be " + TypeName(type) + ", got '" + text + "'");
  };
  switch (type) {
    case OptionType::kBool:
      if (text == "true" || text == "1" || text == "yes" || text == "on") return true;
      if (text == "false" || text == "0" || text == "no" || text == "off") return false;
      return bad();
    case OptionType::kInt: {
      errno = 0;
      char* end = nullptr;
      const long long i = std::strtoll(text.c_str(), &end, 10);
      if (text.empty() || *end != '\0' || errno == ERANGE) return bad();
      return i;
    }
    case OptionType::kFloat: {
      errno = 0;
      char* end = nullptr;
      const double d = std::strtod(text.c_str(), &end);
      if (text.empty() || *end != '\0' || errno == ERANGE) return bad();
      return d;
    }
    case OptionType::kChoice:
      return text;
  }
  return bad();
}

}  // namespace revdmp
