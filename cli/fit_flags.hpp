// Command-line flags of the fitting methods (--fit and the Ceres options of
// solvers/revdmp/solvers/ceres_fit.hpp), shared by `learn` and `fit-report`.
#pragma once

#include <CLI/CLI.hpp>

#include <string>
#include <utility>
#include <vector>

#include "revdmp/solvers/ceres_fit.hpp"
#include "revdmp/learning.hpp"

namespace revdmp {

/// --fit and the options of the Ceres methods. The defaults are
/// CeresFitOptions' own. A Ceres option given with a closed-form method (lwr,
/// ls) is refused rather than silently ignored.
struct FitFlags {
  std::string fit = "ls";
  std::string start = "ls";
  std::string free;
  std::string linear_solver;
  CeresFitOptions o;

  /// Adds the Ceres options, and --fit / --fit-start if `with_method`.
  void Add(CLI::App* app, bool with_method = true);

  /// --fit. Throws InputError naming the valid values.
  FitMethod Method() const;
  /// The regression of lwr / ls, or the start of a Ceres method (--fit-start).
  RegressionMethod StartRegression() const;
  /// Validated Ceres options for Method(); a Ceres option given with lwr / ls
  /// is an InputError naming it.
  CeresFitOptions Options() const;
  /// Validated Ceres options whatever the method; a bad value is an
  /// InputError naming its flag ("--threads: num_threads = 0. Violated
  /// constraint: num_threads > 0").
  CeresFitOptions CeresOptions() const;

 private:
  std::vector<std::pair<CLI::Option*, std::string>> ceres_only_;  // option, CeresFitOptions field
  CLI::Option* start_option_ = nullptr;
};

}  // namespace revdmp
