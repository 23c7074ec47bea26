// Error types. User and data errors are exceptions carrying a message that
// names the problem (file, line, column, DOF, sample where they apply); the
// CLI turns them into a message on stderr and a non-zero exit.
#pragma once

#include <stdexcept>
#include <string>

namespace revdmp {

/// Bad input: a file, a value or an option supplied by the user.
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A numerical failure that the user must know about (integrator failure,
/// finite escape, singular regression).
class NumericalError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace revdmp
