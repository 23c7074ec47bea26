// MovementSystem: an OdeSystem that executes a learned movement primitive.
//
// It adds the execution inputs every primitive shares: the signed speed
// lambda (>0 forward, <0 backward, 0 halted), the start y0 and the goal g of
// each DOF. Inputs may change between two integration steps without
// allocating. The state layout is model-specific; PositionsOf() extracts the
// DOF positions and PhaseOf() the phase.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "revdmp/ode_system.hpp"

namespace revdmp {

/// Output columns [first, first + size) that hold an orientation (the pose
/// models): size 3 a rotation vector, 4 a quaternion (w, x, y, z); size 0:
/// none (every output is a position).
struct OrientationOutput {
  int first = 0;
  int size = 0;
  bool any() const { return size > 0; }
};

class MovementSystem : public OdeSystem {
 public:
  virtual int dofs() const = 0;
  virtual const std::vector<std::string>& dof_names() const = 0;
  /// Demonstrated duration T [s]: at lambda = 1 the phase reaches its end at T.
  virtual double nominal_duration() const = 0;

  virtual void SetSpeed(double lambda) = 0;
  virtual double speed() const = 0;
  /// Start of the movement (y0 of each DOF). Size: dofs().
  virtual void SetStart(const ConstVecRef& y0) = 0;
  /// Goal of the movement (g of each DOF). Size: dofs().
  virtual void SetGoal(const ConstVecRef& g) = 0;
  virtual const VectorXd& start() const = 0;
  virtual const VectorXd& goal() const = 0;

  /// State at the beginning of a forward run: phase at its start, positions
  /// at start(), at rest.
  virtual void InitialState(VecRef x) const = 0;
  /// State at the phase's end with positions at goal(), at rest (where a
  /// backward run from the goal begins).
  virtual void FinalState(VecRef x) const = 0;
  virtual void PositionsOf(const ConstVecRef& x, VecRef y) const = 0;
  virtual double PhaseOf(const ConstVecRef& x) const = 0;
  /// The orientation among the outputs (rollouts keep it continuous, metrics
  /// report its error as an angle).
  virtual OrientationOutput orientation_output() const { return {}; }
};

}  // namespace revdmp
