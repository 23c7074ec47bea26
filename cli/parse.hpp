// Parsing helpers shared by the subcommands.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdlib>
#include <sstream>
#include <string>
#include <vector>

#include "revdmp/error.hpp"

namespace revdmp {

/// "v1,v2,...": finite numbers; an InputError names `flag` and the item.
/// With `trim_blanks`, blanks around an item are ignored (lines of a file).
inline Eigen::VectorXd ParseVector(const std::string& flag, const std::string& text, bool trim_blanks = false) {
  std::vector<double> v;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    if (trim_blanks) {
      const auto b = item.find_first_not_of(" \t\r");
      const auto e = item.find_last_not_of(" \t\r");
      item = b == std::string::npos ? std::string() : item.substr(b, e - b + 1);
    }
    char* end = nullptr;
    const double d = std::strtod(item.c_str(), &end);
    if (item.empty() || end != item.c_str() + item.size() || !std::isfinite(d))
      throw InputError(flag + ": '" + item + "' is not a finite number");
    v.push_back(d);
  }
  if (v.empty()) throw InputError(flag + ": no values given");
  return Eigen::Map<Eigen::VectorXd>(v.data(), static_cast<Eigen::Index>(v.size()));
}

}  // namespace revdmp
