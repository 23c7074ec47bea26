// revdmp — reversible Dynamic Movement Primitives.
//
// CvodeIntegrator: adaptive variable-order multistep integration of an
// OdeSystem with SUNDIALS CVODE (BDF for stiff, Adams for non-stiff problems;
// docs/formulation.md §10.2).
//
//   CvodeOptions options;
//   options.rtol = 1e-8;
//   CvodeIntegrator integrator(options);          // throws on invalid options
//   integrator.Reset(system, t0, x0);
//   for (double t : output_times) {
//     IntegratorStatus status = integrator.IntegrateTo(t, x);
//     if (!status.ok) { ... status.message ... }
//   }
//
// Kinks. If the system declares root functions (OdeSystem::num_roots() > 0)
// and options.stop_at_roots is set, CVODE locates each sign change of a root
// function, the integrator stops there and restarts the multistep method
// (CVodeReInit) so that no step straddles the kink.
//
// Errors.
//  * Misuse (wrong sizes, t_out before the current time, IntegrateTo before
//    Reset, invalid options) throws std::invalid_argument.
//  * Numerical failure (too many steps, repeated error-test or convergence
//    failures, a right-hand side that stays non-finite, an inadmissible state
//    reported by OdeSystem::CheckState) is a returned IntegratorStatus whose
//    message names the CVODE flag, the time reached, and CVODE's own message.
//    After a failure the integrator refuses further IntegrateTo calls until
//    Reset.
//  * A non-finite right-hand side (or Jacobian) is reported to CVODE as a
//    recoverable failure, so that it retries with a smaller step (a trial
//    step may leave the region where the system is defined). Once CVODE's
//    step has shrunk below round-off of t ("t + h = t") in the same call, the
//    failure is made unrecoverable: the message then reads "right-hand side
//    not finite (NaN/inf) at t = ..., component i". With BDF the flag is
//    CV_RHSFUNC_FAIL; with Adams it is CV_CONV_FAILURE, because SUNDIALS'
//    fixed-point solver reports every RHS failure as a convergence failure.
//  * Sliding modes (a state that should stay on a kink, x' pointing towards
//    the surface from both sides) are not supported: no step can cross the
//    kink, no root is returned, and CVODE ends with CV_TOO_MUCH_WORK.
//  * An exception thrown by the system inside a CVODE callback (Derivatives,
//    Jacobian, Roots) never crosses the C library: it is caught, CVODE is
//    stopped, and the same exception is rethrown from IntegrateTo once CVode()
//    has returned. The integrator is then in the failed state.
//
// Performance. All SUNDIALS memory is allocated in Reset (and reused by the
// next Reset of a system of the same size); the callbacks wrap CVODE's vectors
// and matrices with Eigen::Map and never allocate.
//
// The header does not include any SUNDIALS header (pimpl).
#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>

#include "revdmp/integrator.hpp"
#include "revdmp/ode_system.hpp"

namespace revdmp {

struct CvodeOptions {
  enum class Method {
    // Backward differentiation formulas (orders 1-5) with Newton iteration and
    // a dense direct linear solver (SUNDenseMatrix + SUNLinSol_Dense). Uses
    // the system's analytic Jacobian if it has one and use_analytic_jacobian
    // is set, otherwise CVODE's internal difference-quotient Jacobian. For
    // stiff problems.
    kBdf,
    // Adams-Moulton (orders 1-12) with fixed-point (functional) iteration
    // (SUNNonlinSol_FixedPoint, no Anderson acceleration, no Jacobian). For
    // non-stiff problems; on a stiff problem its step size is limited by
    // stability, not accuracy.
    kAdams,
  };

  // Linear multistep method. Default: kBdf.
  Method method = Method::kBdf;

  // Relative tolerance of the local error test. Default: 1e-8.
  // Constraint: 0 < rtol < 1.
  double rtol = 1e-8;

  // Absolute tolerance. Component i uses atol * scale_i where scale is
  // OdeSystem::StateScale() (default ones). Default: 1e-10.
  // Constraint: atol >= 0 (and finite).
  double atol = 1e-10;

  // Largest step size; 0 means unlimited. Default: 0.
  // Constraint: max_step >= 0.
  double max_step = 0.0;

  // First step size to try; 0 means CVODE's own estimate. Default: 0.
  // Constraint: initial_step >= 0 (and finite).
  double initial_step = 0.0;

  // Maximum number of internal steps per IntegrateTo call (summed over the
  // segments between root restarts within that call). Default: 100000.
  // Constraint: max_num_steps > 0.
  long max_num_steps = 100000;

  // Maximum method order; 0 means the method's default and maximum (5 for
  // BDF, 12 for Adams). Default: 0.
  // Constraint: 0 <= max_order <= 5 (BDF) or 12 (Adams).
  int max_order = 0;

  // BDF only: use OdeSystem::Jacobian() when OdeSystem::HasJacobian().
  // Default: true.
  bool use_analytic_jacobian = true;

  // Locate the sign changes of the system's root functions (kinks of the
  // right-hand side), stop there and restart the method. Default: true.
  bool stop_at_roots = true;

  // Maximum number of root restarts per IntegrateTo call: a guard against a
  // state chattering on a kink. Exceeding it is a Failure. Default: 100000.
  // Constraint: max_root_restarts >= 0.
  int max_root_restarts = 100000;

  // Returns true if the options are valid. Otherwise returns false and, if
  // error is not null, writes a message naming the violated constraint and
  // the offending value, e.g. "rtol = -1. Violated constraint: rtol > 0".
  bool IsValid(std::string* error) const;

  // "bdf", "adams".
  static std::string ToString(Method method);
  // Case-insensitive inverse of ToString. Returns false (and leaves *method
  // unchanged) for an unknown name.
  static bool FromString(const std::string& name, Method* method);
};

class CvodeIntegrator final : public Integrator {
 public:
  // Throws std::invalid_argument with IsValid()'s message for invalid options.
  explicit CvodeIntegrator(CvodeOptions options = {});
  ~CvodeIntegrator() override;

  CvodeIntegrator(const CvodeIntegrator&) = delete;
  CvodeIntegrator& operator=(const CvodeIntegrator&) = delete;
  // A moved-from integrator may only be destroyed or assigned to; any other
  // use throws std::logic_error.
  CvodeIntegrator(CvodeIntegrator&&) noexcept;
  CvodeIntegrator& operator=(CvodeIntegrator&&) noexcept;

  // "cvode-bdf" or "cvode-adams".
  std::string name() const override;

  // Binds the system (which must outlive the integration) and sets the
  // initial condition. Throws std::invalid_argument if x0.size() !=
  // system.state_size() ("expected N, got M"), if t0 or x0 is not finite, or
  // if a StateScale() component is not finite and positive. Clears the
  // failed state and all statistics.
  void Reset(OdeSystem& system, double t0, const ConstVecRef& x0) override;

  // Advances to t_out and writes the state at t_out into x (CVODE steps past
  // t_out internally and interpolates). Calls system.CheckState(t_out, x).
  // On failure x is not written and time() is the time CVODE reached.
  // Throws std::invalid_argument before Reset, for x.size() != state_size()
  // and for t_out < time() (or t_out not finite).
  IntegratorStatus IntegrateTo(double t_out, VecRef x) override;

  // Restarts the method (CVodeReInit) at the last returned (time(), x): the
  // system's inputs changed discontinuously. Counted in stats().restarts.
  // Throws std::invalid_argument before Reset; a no-op in the failed state.
  void NotifyDiscontinuity() override;

  // Time of the last returned state (t0 after Reset).
  double time() const override;

  // Counters accumulated since Reset across all restarts (CVODE's own
  // counters restart at every CVodeReInit). rhs_evaluations counts every call
  // of Derivatives(), including those of the difference-quotient Jacobian.
  const IntegratorStats& stats() const override;

  // One line: "steps=... rhs=... jac=... err_test_fails=... ...".
  std::string StatsReport() const;

  const CvodeOptions& options() const;

  // Time of the last root (kink) located since Reset; NaN if none.
  double last_root_time() const;

  // CVODE's own error message from the last CVode() call (empty if that
  // call succeeded); it is also part of the failure message.
  std::string last_solver_message() const;

 private:
  struct Impl;  // defined in cvode_integrator.cpp
  Impl& impl();
  const Impl& impl() const;
  std::unique_ptr<Impl> impl_;
};

// Convenience: integrator.Reset(system, t0, x0), then IntegrateTo each
// t_out(i) in turn; X is resized to t_out.size() x state_size() and row i
// receives the state at t_out(i). On failure the rows from the failed output
// on are NaN and the returned message is prefixed with
// "output i of n (t = ...): ". Throws std::invalid_argument if X is null or
// t_out is not finite and non-decreasing with t_out(0) >= t0.
IntegratorStatus IntegrateOutputs(Integrator& integrator, OdeSystem& system,
                                  double t0, const ConstVecRef& x0,
                                  const Eigen::VectorXd& t_out,
                                  Eigen::MatrixXd* X);

}  // namespace revdmp
