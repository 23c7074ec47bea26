// Integrator interface. Integrators own the stepping of an OdeSystem
// (docs/formulation.md §10.1).
//
// Usage:
//   integrator.Reset(system, t0, x0);
//   for (t_out : output times) { status = integrator.IntegrateTo(t_out, x); }
// Between two IntegrateTo calls a caller may change the system's inputs
// (speed, goal): it must then call NotifyDiscontinuity() so that a multistep
// method restarts instead of stepping across the jump.
//
// Expected numerical failure (too many steps, error-test failures, a
// non-finite right-hand side, an inadmissible state) is a returned Status;
// misuse (wrong sizes, integrating without Reset) throws std::invalid_argument.
#pragma once

#include <string>

#include "revdmp/ode_system.hpp"

namespace revdmp {

struct IntegratorStatus {
  bool ok = true;
  std::string message;  // empty when ok
  static IntegratorStatus Ok() { return {}; }
  static IntegratorStatus Failure(std::string msg) { return {false, std::move(msg)}; }
};

/// Counters common to all integrators (CVODE fills more of them).
struct IntegratorStats {
  long steps = 0;               // internal steps taken
  long rhs_evaluations = 0;     // calls of Derivatives()
  long jacobian_evaluations = 0;
  long error_test_failures = 0;
  long nonlinear_iterations = 0;
  long nonlinear_convergence_failures = 0;
  long root_returns = 0;        // kinks located and restarted at
  long restarts = 0;            // NotifyDiscontinuity() + root restarts
  double last_step = 0.0;
};

class Integrator {
 public:
  virtual ~Integrator() = default;
  virtual std::string name() const = 0;
  /// Binds the system and sets the initial condition. The system must outlive
  /// the integrator's use of it.
  virtual void Reset(OdeSystem& system, double t0, const ConstVecRef& x0) = 0;
  /// Advances to t_out (t_out >= current time) and writes the state into x.
  virtual IntegratorStatus IntegrateTo(double t_out, VecRef x) = 0;
  /// The system's inputs changed discontinuously at the current time.
  virtual void NotifyDiscontinuity() = 0;
  virtual double time() const = 0;
  virtual const IntegratorStats& stats() const = 0;
};

}  // namespace revdmp
