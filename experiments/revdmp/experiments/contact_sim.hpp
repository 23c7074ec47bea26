// Error recovery in a simulated insertion, the reversible DMP's motivating
// case: a peg is inserted into a hole along a taught path; a seeded random
// jam raises the contact force; on a threshold the controller backs off
// along the taught path and retries with a small lateral offset.
//
// Contact model (deliberately simple; all lengths in the demonstration's
// units, metres for the shipped insertion data):
//  * The vertical DOF is named by recovery.z_dof; the others are lateral.
//    The hole's surface is at z_s = z_goal + depth, where z_goal is the
//    demonstrated end; the hole follows the taught path: its centre line is
//    the demonstrated path below z_s (smoothed by a centred 15-sample moving
//    average against sensor noise), shifted laterally by the trial's hole
//    offset delta (uniform in a disc of radius hole_offset). Its bottom is
//    1 mm below z_goal.
//  * The peg tip follows the commanded position (stiff position control);
//    forces come from the commanded position's penetration of the geometry,
//    with one contact stiffness k:
//      - above the surface: no force;
//      - crossing the surface: the peg enters if its distance d to the
//        centre line is <= clearance; otherwise it is on the rim:
//        F = k (z_s - z);
//      - inside: walls F_w = k max(0, d - clearance), the bottom, and, if
//        the attempt jams, an obstruction at the depth z_j: k max(0, z_j - z);
//        F = |(F_w, F_vertical)|.
//  * Each attempt jams with probability jam_probability at a depth uniform
//    in [0.2, 0.8] of the hole's depth (a burr, a wedged chip).
//  * Randomness: a counter-based generator (SplitMix64 of seed, trial,
//    attempt, stream), so every strategy meets the same hole offset and the
//    same jams in trial i: the comparison is paired.
//
// Controller (recovery.rate Hz; FixedStepIntegrator::Step, RK4):
//  * forward at lambda = 1; success when the peg is inside the hole and
//    within 0.5 mm of z_goal;
//  * F > threshold: a back-off. Reversible models (rdmp_single, rdmp_two,
//    sd) and dmp_naive set lambda = -1 on the running system until the tip
//    is `retreat` above the surface and out of contact, then lambda = 1.
//    dmp_pair (the two-primitive practice) starts its second primitive,
//    learned on the time-reversed demonstration, from the current position
//    to the start, plays it to the end, and restarts the forward primitive.
//  * Each retry adds the next lateral offset of a Vogel spiral,
//    o_k = spiral_step sqrt(k) (cos k phi, sin k phi), phi the golden angle,
//    to the commanded position, blended in over `ramp` seconds (minimum
//    jerk). The controller does not know the hole offset.
//  * The trial fails on F > max_force (damage), after max_attempts, at the
//    time limit, or if the integrator fails (recorded, not thrown).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "revdmp/demonstration.hpp"

namespace revdmp {

struct ContactOptions {
  int z_dof = 2;                 // index of the vertical DOF
  double depth = 0.02;           // hole depth above the demonstrated goal [m]
  double clearance = 1e-3;       // radial clearance [m]
  double stiffness = 5000.0;     // contact stiffness [N/m]
  bool IsValid(std::string* error) const;
};

/// The hole of one trial. Force() is stateful: it tracks whether the peg
/// entered the hole when it crossed the surface.
class InsertionContact {
 public:
  /// The centre line is taken from `demo` (see above); `hole_offset` is
  /// the lateral offset delta (size D, zero in the z DOF). Throws
  /// InputError if the demonstration does not descend below the surface.
  InsertionContact(const Demonstration& demo, const ContactOptions& options, const Eigen::VectorXd& hole_offset);

  /// Sets the jam of the current attempt (jam_z = NaN: none).
  void SetJam(double jam_z) { jam_z_ = jam_z; }
  /// Contact force [N] at the commanded tip position p (size D).
  double Force(const Eigen::VectorXd& p);
  bool inside() const { return inside_; }
  double surface() const { return z_s_; }
  double goal_z() const { return z_goal_; }
  /// Distance from p to the (offset) centre line.
  double DistanceToCentreLine(const Eigen::VectorXd& p) const;

 private:
  ContactOptions o_;
  Eigen::MatrixXd line_;  // centre line points (rows), including the offset
  double z_s_ = 0.0, z_goal_ = 0.0, z_bottom_ = 0.0;
  double jam_z_ = NAN;
  bool inside_ = false;
};

/// Deterministic uniform number in [0, 1) for (seed, trial, attempt, stream).
double CounterUniform(std::uint64_t seed, std::uint64_t trial, std::uint64_t attempt, std::uint64_t stream);

}  // namespace revdmp
