// revdmp — reversible Dynamic Movement Primitives.
//
// OdeSystem: the one interface between models and integrators (Drake's
// system/integrator split). A system computes time derivatives of its state,
// optionally an analytic Jacobian and root (event) functions; it never steps.
// Integrators (src/revdmp/integrator.hpp, solvers/revdmp/solvers/) own the stepping
// (docs/formulation.md §1.2).
//
// A system is a *per-rollout* object: it references an immutable, learned
// model and owns the execution inputs (speed lambda, start, goal) and all
// scratch buffers, sized once at construction, so that Derivatives() never
// allocates. Many systems (one per thread) may share one model.
#pragma once

#include <Eigen/Core>
#include <string>

namespace revdmp {

using Eigen::MatrixXd;
using Eigen::VectorXd;
using ConstVecRef = Eigen::Ref<const Eigen::VectorXd>;
using VecRef = Eigen::Ref<Eigen::VectorXd>;
using MatRef = Eigen::Ref<Eigen::MatrixXd>;

class OdeSystem {
 public:
  virtual ~OdeSystem() = default;

  /// Dimension of the state vector x.
  virtual int state_size() const = 0;

  /// xdot = F(t, x). Must not allocate. Sizes: x, xdot: state_size().
  virtual void Derivatives(double t, const ConstVecRef& x, VecRef xdot) = 0;

  /// True if Jacobian() is implemented analytically.
  virtual bool HasJacobian() const { return false; }

  /// J = dF/dx (state_size() x state_size()). Only called if HasJacobian().
  virtual void Jacobian(double /*t*/, const ConstVecRef& /*x*/, MatRef /*J*/) {}

  /// Number of root (event) functions: places where F is not smooth
  /// (kinks), at which an adaptive integrator must stop and restart.
  virtual int num_roots() const { return 0; }

  /// Root functions g(t, x), size num_roots(). A sign change marks a kink.
  virtual void Roots(double /*t*/, const ConstVecRef& /*x*/, VecRef /*g*/) {}

  /// Typical magnitude of each state component (for absolute tolerances:
  /// atol_i = atol * scale_i). Default: ones.
  virtual void StateScale(VecRef scale) const { scale.setOnes(); }

  /// Checks a state reached by an integrator. Returns an empty string if the
  /// state is admissible, otherwise a message naming the problem (e.g. the
  /// raw LDE's finite escape). Called by integrators after each output.
  virtual std::string CheckState(double /*t*/, const ConstVecRef& /*x*/) const {
    return {};
  }
};

}  // namespace revdmp
