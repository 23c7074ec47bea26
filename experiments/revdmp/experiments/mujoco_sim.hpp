// Error recovery in a MuJoCo peg-in-hole (docs/mujoco.md; scene:
// experiments/scenes/peg_in_hole.xml). The movement primitive produces the
// peg tip's reference position at the control rate; a Cartesian impedance
// pulls the simulated peg towards it; the contact force from MuJoCo, low-pass
// filtered like a wrist F/T sensor's, triggers the back-off.
//
// Split as in Drake's system/integrator and Pinocchio's model/data:
//  * PegScene: the loaded, checked mjModel (read-only, shared by threads);
//  * PegSim: one trial's physics (its own mjModel copy with the trial's hole
//    pose, and mjData), stepped one control period at a time;
//  * RunMujocoTrial: the recovery policy around one strategy;
//  * RunMujocoRecovery: the experiment driver (kind "recovery_mujoco").
//
// Physics per MuJoCo step (timestep h, default 0.5 ms; the scene's value
// unless mujoco.timestep overrides it):
//  * impedance wrench at the tip, applied through xfrc_applied:
//      F = K (r - p) + D (r' - p') + m g e_z     (gravity compensated)
//      tau = -K_r theta - D_r omega               (theta: rotation vector of
//                                                  the peg's orientation; the
//                                                  reference is upright)
//    D = 2 zeta sqrt(K m), D_r = 2 zeta sqrt(K_r I_tip) (critically damped at
//    zeta = 1; m, I_tip from the model). The reference r moves linearly from
//    one control sample to the next over the control period (r' its slope).
//  * measured force: the sum over the peg's contacts of MuJoCo's contact
//    force (mj_contactForce, world frame, acting on the peg), passed through
//    a first-order low-pass filter y += (1 - exp(-2 pi f_c h)) (x - y)
//    (f_c = mujoco.filter_hz), as a robot's F/T sensor with its filter.
//
// Control (mujoco.rate Hz, period T_c = n h with n an integer): at each
// tick the policy reads the filtered force and the measured tip, then the
// primitive makes one RK4 step (FixedStepIntegrator::Step) at speed lambda.
//  * forward (lambda = 1) until success (tip inside the hole and within 2 mm
//    of its bottom) or |F| > threshold;
//  * back-off: naive DMP, rdmp_single, rdmp_two, sd: lambda = -1 on the
//    running system; dmp_pair: its second primitive (learned on the
//    time-reversed demonstration, goal = the demonstrated start) started at
//    the current position, at rest, at the phase of the current progress. The
//    retreat lasts until the progress (integral of lambda dt: the taught time
//    reached) is back at the retreat's target (RetreatSpec);
//  * retry: lambda = 1 (dmp_pair: the forward primitive restarted at the
//    target's phase from the current position, at rest) with the next offset
//    of a Vogel spiral o_k = spiral_step sqrt(k) (cos k phi, sin k phi), phi
//    the golden angle, added to the reference and blended in over `ramp`
//    seconds (minimum jerk). The controller does not know the hole's pose.
//  * variants: open_loop, the primitive never told where the peg is; coupled,
//    the primitive's positions set to the measured tip (velocities to 0) at
//    every switch (start of a back-off, start of a retry).
//  * failure: |F| > max_force (damage: the trial stops), attempts exhausted,
//    time limit, reference outside the workspace (the demonstration's box
//    grown by 0.1 m: a diverged primitive), integrator or physics failure
//    (MuJoCo's warnings), all recorded, never thrown.
//
// Trials: the hole's pose per trial from CounterUniform(seed, trial, ...):
// lateral offset uniform in a disc of radius hole_offset, tilt uniform in
// [0, hole_tilt] about a horizontal axis of uniform direction, applied to the
// hole body's body_pos / body_quat; every strategy, variant and retreat meets
// the same holes. No random forces: jams come from the contact physics.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "revdmp/experiments/experiment_internal.hpp"

struct mjModel_;
struct mjData_;

namespace revdmp {

/// Which scene objects the driver uses and how the scene may be changed.
struct SceneOptions {
  std::string peg_body = "peg", hole_body = "hole";
  double timestep = 0.0;   // > 0: replaces the scene's timestep [s]
  double clearance = 0.0;  // > 0: moves each side's geoms so the radial clearance is this [m]
};

/// A loaded and checked scene. Load() throws InputError (missing file,
/// MuJoCo's parse or compile message, unknown body, missing side geoms, a
/// clearance <= 0, timestep <= 0).
class PegScene {
 public:
  static PegScene Load(const std::string& path, const SceneOptions& options = {});
  PegScene(PegScene&&) noexcept;
  PegScene& operator=(PegScene&&) noexcept;
  ~PegScene();

  const mjModel_* model() const { return model_; }
  int peg_body() const { return peg_body_; }
  int hole_body() const { return hole_body_; }
  double peg_mass() const { return peg_mass_; }
  double peg_inertia_tip() const { return inertia_tip_; }  // about a horizontal axis through the tip
  double clearance() const { return clearance_; }         // radial [m]
  double hole_half_width() const { return hole_half_; }   // peg half-width + clearance
  double depth() const { return depth_; }                 // top surface to bottom [m]
  double timestep() const;
  const std::string& path() const { return path_; }

 private:
  PegScene() = default;
  mjModel_* model_ = nullptr;
  std::string path_;
  int peg_body_ = -1, hole_body_ = -1;
  double peg_mass_ = 0.0, inertia_tip_ = 0.0, clearance_ = 0.0, hole_half_ = 0.0, depth_ = 0.0;
};

/// The hole's pose: its top surface centre and a tilt (angle about a
/// horizontal axis at angle `tilt_axis` from x).
struct HolePose {
  Eigen::Vector3d top = Eigen::Vector3d::Zero();
  double tilt = 0.0, tilt_axis = 0.0;  // [rad]
};

struct ImpedanceGains {
  double stiffness = 2000.0;     // K [N/m]
  double rot_stiffness = 2.0;    // K_r [N m/rad]
  double damping_ratio = 1.0;    // zeta
  bool gravity_compensation = true;
  bool IsValid(std::string* error) const;
};

/// One trial's physics.
class PegSim {
 public:
  /// Copies the scene's model, sets the hole's pose and puts the peg tip at
  /// `tip` (upright, at rest). filter_hz > 0.
  PegSim(const PegScene& scene, const HolePose& hole, const ImpedanceGains& gains, double filter_hz,
         const Eigen::Vector3d& tip);
  PegSim(const PegSim&) = delete;
  PegSim& operator=(const PegSim&) = delete;
  ~PegSim();

  /// Advances `n` MuJoCo steps while the reference moves linearly from
  /// `from` to `to`. `impedance` false: no controller wrench (free body).
  /// Returns false if MuJoCo reported an instability (the state is then
  /// not to be trusted).
  bool Advance(int n, const Eigen::Vector3d& from, const Eigen::Vector3d& to, bool impedance = true);

  Eigen::Vector3d tip() const;            // measured tip position (world)
  Eigen::Vector3d force() const { return f_filtered_; }  // filtered contact force on the peg (world) [N]
  Eigen::Vector3d raw_force() const;       // unfiltered, at the current state
  /// Tip in the hole's frame (origin at the top surface centre, z along the axis).
  Eigen::Vector3d TipInHole() const;
  /// Largest penetration depth among the peg's contacts (>= 0) [m].
  double MaxPenetration() const;
  double time() const;
  double timestep() const;
  mjData_* data() { return data_; }

 private:
  const PegScene* scene_;
  mjModel_* model_ = nullptr;
  mjData_* data_ = nullptr;
  ImpedanceGains gains_;
  double damping_ = 0.0, rot_damping_ = 0.0, filter_a_ = 0.0;
  Eigen::Vector3d f_filtered_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d hole_top_;
  Eigen::Matrix3d hole_rot_;
};

/// Where a back-off ends, as a taught time (the progress of the primitive).
/// Parsed from "<x>mm" (x mm of the taught path's arc length back from where
/// the back-off starts), "via" (the taught path's via point: the sample
/// farthest from the straight start-goal segment), "<p>%" (p % of the
/// path's arc length from the start) or "start".
struct RetreatSpec {
  enum class Kind { kDistance, kVia, kFraction, kStart } kind = Kind::kDistance;
  double value = 0.0;  // metres (kDistance) or fraction (kFraction)
  std::string label;
  /// Throws InputError naming the text.
  static RetreatSpec Parse(const std::string& text);
};

/// The taught path for retreat targets and deviations: the demonstration
/// smoothed by a centred 15-sample moving average (against sensor noise),
/// its cumulative arc length and via point.
struct TaughtPath {
  Eigen::VectorXd t, s;  // times, arc length
  Eigen::MatrixXd y;     // smoothed positions (rows)
  double via_time = 0.0;
  explicit TaughtPath(const Demonstration& demo);
  /// Taught time at which the back-off that starts at progress `from` ends.
  double Target(const RetreatSpec& r, double from) const;
  /// Distance from p to the polyline.
  double Distance(const Eigen::VectorXd& p) const;
};

struct MujocoRecoveryOptions {
  int z_dof = 2;
  double rate = 125.0;           // control rate [Hz]
  double filter_hz = 30.0;       // F/T low-pass cut-off [Hz]
  ImpedanceGains gains;
  double hole_offset = 4e-3;     // [m]
  double hole_tilt = 2.0;        // [deg]
  double threshold = 10.0;       // [N]
  double max_force = 40.0;       // [N]
  double spiral_step = 8e-4;     // [m]
  double ramp = 0.3;             // [s]
  int max_attempts = 8;
  double time_limit = 80.0;      // [s]
  bool coupled = false;
  std::uint64_t seed = 1;
  /// Checks the values and that 1 / rate is a whole number of timesteps.
  bool IsValid(double timestep, std::string* error) const;
};

struct MujocoTrialResult {
  bool success = false;
  double time = NAN;              // time of success, or of the end [s]
  int attempts = 0;               // insertion attempts (the successful one included)
  double peak_force = 0.0;        // largest filtered |F| [N]
  bool damage = false;            // peak_force > max_force
  double retreat_deviation = 0.0; // largest distance of the reference from the taught path while backing off [m]
  double final_error = NAN;       // tip to the hole's goal point (1 mm above its bottom) at the end [m]
  std::string reason;             // "ok" or why it failed
};

/// Trial `trial`'s hole pose for the demonstration's goal (see above).
HolePose TrialHolePose(const PegScene& scene, const Demonstration& demo, const MujocoRecoveryOptions& o, int trial);

/// One trial. `path` (if not null) receives, every 4th control step, rows
/// t, F_x, F_y, F_z, |F|, direction (+1 forward, -1 back), attempt, reference (3), tip (3).
MujocoTrialResult RunMujocoTrial(const PegScene& scene, const ModelSet& set, ModelId m, const Demonstration& demo,
                                 const TaughtPath& taught, const MujocoRecoveryOptions& o, const RetreatSpec& retreat,
                                 int trial, std::vector<std::vector<double>>* path = nullptr);

/// The loaded MuJoCo library's version, mj_versionString(): "2.2.2".
std::string MujocoVersion();

/// The driver. Scene path: mujoco.scene, relative paths against config_dir.
ExperimentOutput RunMujocoRecovery(const ParamSet& p, const std::vector<DemoItem>& data, int jobs,
                                   const std::string& config_dir = "");

}  // namespace revdmp
