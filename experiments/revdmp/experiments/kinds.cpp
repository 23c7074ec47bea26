// The experiment kinds: the registry and the built-in kinds with their
// parameters (each driver is in experiment_drivers.cpp or contact_sim.cpp).
#include <memory>
#include <mutex>
#include <stdexcept>

#include "revdmp/error.hpp"
#include "revdmp/experiments/experiment_internal.hpp"
#include "revdmp/experiments/mujoco_sim.hpp"

namespace revdmp {

namespace {

std::vector<ExperimentKind> BuiltinKinds() {
  std::vector<ExperimentKind> kinds;
  {
    ExperimentKind k;
    k.name = "accuracy";
    k.description = "Reproduction of every demonstration forward and of the time-reversed demonstration backward: RMSE, max and end-point error per DOF";
    k.run = [](const ParamSet& p, const std::vector<DemoItem>& d, const ExperimentContext& c) { return RunAccuracy(p, d, c.jobs); };
    kinds.push_back(std::move(k));
  }
  {
    ExperimentKind k;
    k.name = "generalisation";
    k.description = "New goals: rings around the demonstrated goal and scaled amplitudes; end-point error, deviation from the transformed demonstration, overshoot, peak speed";
    k.params = {
    {"ring_radii", ParamType::kFloatList, std::vector<double>{0.1, 0.25}, {}, "Goal ring radii (fraction of each DOF's range)"},
    {"ring_points", ParamType::kInt, 8LL, {}, "Goals per ring for 2-DOF data (1 DOF: 2; 3+ DOFs: 6 axes + 8 diagonals)"},
    {"amplitude_scales", ParamType::kFloatList, std::vector<double>{0.5, 2.0}, {}, "Goals g' = y0 + s (g - y0)"},
    {"settle", ParamType::kFloat, 0.5, {}, "Run on for this many T after T before the end point is taken"},
    };
    k.run = [](const ParamSet& p, const std::vector<DemoItem>& d, const ExperimentContext& c) { return RunGeneralisation(p, d, c.jobs); };
    kinds.push_back(std::move(k));
  }
  {
    ExperimentKind k;
    k.name = "reversibility";
    k.description = "Reverse at fractions of the forward run: retrace error, final distance to the start, excursion beyond the demonstration";
    k.params = {
    {"fractions", ParamType::kFloatList, std::vector<double>{0.25, 0.5, 0.75, 1.0}, {}, "Reverse at these fractions of the forward run"},
    };
    k.run = [](const ParamSet& p, const std::vector<DemoItem>& d, const ExperimentContext& c) { return RunReversibility(p, d, c.jobs); };
    kinds.push_back(std::move(k));
  }
  {
    ExperimentKind k;
    k.name = "perturbation";
    k.description = "A push during the forward and during the backward run: recovery time, peak, RMS and end deviation";
    k.params = {
    {"push", ParamType::kFloat, 0.1, {}, "Push size (fraction of each DOF's range, every DOF)"},
    {"at", ParamType::kFloat, 0.4, {}, "Push time (fraction of T into the forward or backward run)"},
    {"threshold", ParamType::kFloat, 0.01, {}, "Recovered once the deviation stays under this fraction of the range"},
    {"window", ParamType::kFloat, 1.5, {}, "Length of each run after its start (T)"},
    };
    k.run = [](const ParamSet& p, const std::vector<DemoItem>& d, const ExperimentContext& c) { return RunPerturbation(p, d, c.jobs); };
    kinds.push_back(std::move(k));
  }
  {
    ExperimentKind k;
    k.name = "speed";
    k.description = "A smooth lambda(t) that slows, halts, reverses and resumes: time-scaling invariance error, drift while halted";
    k.params = {
    {"start", ParamType::kFloat, 0.3, {}, "lambda starts to slow down at this fraction of T"},
    {"ramp", ParamType::kFloat, 0.1, {}, "Each smooth transition of lambda lasts this many T"},
    {"halt", ParamType::kFloat, 0.2, {}, "Halt (lambda = 0) for this many T"},
    {"reverse", ParamType::kFloat, 0.15, {}, "Run backwards (lambda = -1) for this many T"},
    {"step", ParamType::kFloat, 0.001, {}, "RK4 step [s]; lambda is updated before every step"},
    };
    k.run = [](const ParamSet& p, const std::vector<DemoItem>& d, const ExperimentContext& c) { return RunSpeed(p, d, c.jobs); };
    kinds.push_back(std::move(k));
  }
  {
    ExperimentKind k;
    k.name = "profile";
    k.description = "The fastest speed profile under velocity (and acceleration) limits at fractions of each DOF's peak, "
                    "forwards and backwards, against the constant lambda of tune: time saved, plan time, dense check";
    k.params = {
    {"levels", ParamType::kFloatList, std::vector<double>{0.9, 0.7, 0.5}, {}, "Limits at these fractions (0, 1] of each DOF's peak speed (and peak acceleration, middle 90 % of the path) on the nominal path"},
    {"intervals", ParamType::kInt, 1000LL, {}, "Grid intervals along the phase"},
    {"check_subdivisions", ParamType::kInt, 16LL, {}, "Check points per interval of the dense limit check (1 = grid only)"},
    {"check_geometry", ParamType::kString, std::string("interpolated"), {"rollout", "interpolated"}, "Geometry of the dense check between grid points: rollout (off-line) or interpolated (online, docs/formulation.md 12.6)"},
    {"cvode_check", ParamType::kBool, true, {}, "Verify the profiles at figure_level (both limits, lambda free) by CVODE's execution, refining the grid until every sample is within 1e-6 (docs/profile.md, Verified plans), and record the largest ratios"},
    {"check_samples_per_interval", ParamType::kInt, 16LL, {}, "CVODE output samples per grid interval of the verification"},
    {"max_refinements", ParamType::kInt, 3LL, {}, "Grid doublings the verification may make (a plan still outside is inexact)"},
    {"figure_demo", ParamType::kString, std::string("lasa/Angle.mat#0"), {}, "The figure's demonstration: the first whose name contains this (else the first)"},
    {"figure_level", ParamType::kFloat, 0.7, {}, "The figure's and the CVODE check's level (one of levels)"},
    {"jerk_demos", ParamType::kStringList, std::vector<std::string>{}, {}, "Demonstrations (name substrings) also planned with a jerk limit (metrics/profile_jerk.csv): velocity and acceleration limits at figure_level, forwards and backwards"},
    {"jerk_fraction", ParamType::kFloat, 0.3, {}, "The jerk limit: this fraction of the nominal path's peak jerk (revdmp profile --jmax P%)"},
    {"jerk_intervals", ParamType::kInt, 200LL, {}, "Grid intervals of the jerk-limited plans"},
    };
    k.run = [](const ParamSet& p, const std::vector<DemoItem>& d, const ExperimentContext& c) { return RunProfiles(p, d, c.jobs); };
    kinds.push_back(std::move(k));
  }
  {
    ExperimentKind k;
    k.name = "recovery";
    k.description = "The simulated insertion with jams (contact_sim.hpp): back off along the taught path and retry";
    k.params = {
    {"trials", ParamType::kInt, 100LL, {}, "Seeded trials per strategy"},
    {"rate", ParamType::kFloat, 125.0, {}, "Control rate [Hz] (FixedStepIntegrator::Step, RK4)"},
    {"z_dof", ParamType::kString, std::string("z"), {}, "Name of the vertical DOF"},
    {"depth", ParamType::kFloat, 0.02, {}, "Hole depth [m] above the demonstrated goal"},
    {"clearance", ParamType::kFloat, 1e-3, {}, "Radial clearance of the peg in the hole [m]"},
    {"hole_offset", ParamType::kFloat, 1.5e-3, {}, "Hole offset from the taught position: uniform in a disc of this radius [m]"},
    {"jam_probability", ParamType::kFloat, 0.3, {}, "Probability that an attempt jams inside the hole"},
    {"stiffness", ParamType::kFloat, 5000.0, {}, "Contact stiffness [N/m]"},
    {"threshold", ParamType::kFloat, 5.0, {}, "Contact force [N] that triggers a back-off"},
    {"max_force", ParamType::kFloat, 30.0, {}, "Contact force [N] that damages the part (trial failed)"},
    {"retreat", ParamType::kFloat, 0.005, {}, "Back off until this far [m] above the hole's surface"},
    {"spiral_step", ParamType::kFloat, 6e-4, {}, "Retry offsets: Vogel spiral r_k = step sqrt(k) [m]"},
    {"ramp", ParamType::kFloat, 0.3, {}, "The retry offset is blended in over this time [s]"},
    {"max_attempts", ParamType::kInt, 10LL, {}, "Attempts per trial"},
    {"time_limit", ParamType::kFloat, 60.0, {}, "Time limit per trial [s]"},
    };
    k.run = [](const ParamSet& p, const std::vector<DemoItem>& d, const ExperimentContext& c) { return RunRecovery(p, d, c.jobs); };
    kinds.push_back(std::move(k));
  }
  {
    ExperimentKind k;
    k.name = "recovery_mujoco";
    k.description = "Error recovery in a MuJoCo peg-in-hole (mujoco_sim.hpp, docs/mujoco.md): back off along the taught path by a swept retreat, then retry with a spiral search";
    k.params = {
        {"scene", ParamType::kString, std::string("../scenes/peg_in_hole.xml"), {}, "MJCF scene (relative paths against the config file)"},
        {"peg_body", ParamType::kString, std::string("peg"), {}, "The peg's body (one free joint, one box geom, frame at the tip)"},
        {"hole_body", ParamType::kString, std::string("hole"), {}, "The hole's body (static; geoms bottom, px_wall, nx_wall, py_wall, ny_wall)"},
        {"trials", ParamType::kInt, 200LL, {}, "Seeded trials per strategy, variant and retreat"},
        {"rate", ParamType::kFloat, 125.0, {}, "Control rate [Hz]: one RK4 step of the primitive per period"},
        {"timestep", ParamType::kFloat, 0.0, {}, "MuJoCo timestep [s] (0: the scene's); 1/rate must be a whole number of them"},
        {"clearance", ParamType::kFloat, 0.0, {}, "Radial clearance [m] (0: the scene's), set by moving the hole's side geoms"},
        {"z_dof", ParamType::kString, std::string("z"), {}, "Name of the vertical DOF"},
        {"hole_offset", ParamType::kFloat, 4e-3, {}, "Hole offset from the taught goal: uniform in a disc of this radius [m]"},
        {"hole_tilt", ParamType::kFloat, 2.0, {}, "Hole tilt: uniform in [0, this] degrees about a random horizontal axis"},
        {"stiffness", ParamType::kFloat, 2000.0, {}, "Cartesian impedance stiffness [N/m]"},
        {"rot_stiffness", ParamType::kFloat, 2.0, {}, "Rotational impedance stiffness [N m/rad]"},
        {"damping_ratio", ParamType::kFloat, 1.0, {}, "Impedance damping ratio (D = 2 zeta sqrt(K m))"},
        {"filter_hz", ParamType::kFloat, 30.0, {}, "F/T sensor low-pass cut-off [Hz] (first order)"},
        {"threshold", ParamType::kFloat, 10.0, {}, "Filtered contact force [N] that triggers a back-off"},
        {"max_force", ParamType::kFloat, 40.0, {}, "Filtered contact force [N] that damages the part (trial stopped)"},
        {"retreats", ParamType::kStringList, std::vector<std::string>{"3mm", "10mm", "via", "50%", "start"}, {}, "Retreat targets: <x>mm of taught path, via (the via point), <p>% of the path, start"},
        {"variants", ParamType::kStringList, std::vector<std::string>{"open_loop", "coupled"}, {"open_loop", "coupled"}, "open_loop: the primitive never sees the peg; coupled: its positions set to the measured tip at each switch"},
        {"spiral_step", ParamType::kFloat, 8e-4, {}, "Retry offsets: Vogel spiral r_k = step sqrt(k) [m]"},
        {"ramp", ParamType::kFloat, 0.3, {}, "The retry offset is blended in over this time [s]"},
        {"max_attempts", ParamType::kInt, 8LL, {}, "Attempts per trial"},
        {"time_limit", ParamType::kFloat, 80.0, {}, "Time limit per trial [s]"},
    };
    k.run = [](const ParamSet& p, const std::vector<DemoItem>& d, const ExperimentContext& c) {
      return RunMujocoRecovery(p, d, c.jobs, c.config_dir);
    };
    k.libraries = [] { return std::vector<std::pair<std::string, std::string>>{{"mujoco", MujocoVersion()}}; };
    kinds.push_back(std::move(k));
  }
  {
    ExperimentKind k;
    k.name = "orientation";
    k.description = "Poses (positions and one orientation; models pose, quaternion-dmp): orientation RMSE/max "
                    "[deg], retrace after lambda = -1 [deg], angle to new goal orientations at T, position errors";
    k.params = {
    {"goal_angles", ParamType::kFloatList, std::vector<double>{10.0, 90.0, 179.0}, {}, "New goal orientations: the demonstrated goal turned by these angles [deg, in (0, 180)] about each axis of its frame"},
    };
    k.poses = true;
    k.run = [](const ParamSet& p, const std::vector<DemoItem>& d, const ExperimentContext& c) { return RunOrientation(p, d, c.jobs); };
    kinds.push_back(std::move(k));
  }
  {
    ExperimentKind k;
    k.name = "figures";
    k.description = "The paper's Fig. 1 and 2: the LDE and the stabilised LDE from a zero-weight RDMP";
    k.params = {
    {"y0", ParamType::kFloat, 1.0, {}, "Fig. 1-2: start y0"},
    {"g", ParamType::kFloat, 5.0, {}, "Fig. 1-2: goal g"},
    {"t_end", ParamType::kFloat, 2.0, {}, "Fig. 1-2: trajectory length [s]"},
    {"starts", ParamType::kFloatList, std::vector<double>{0.5, 1.05, 2.0, 3.0, 4.0, 4.95, 5.5}, {}, "Fig. 1-2: initial values"},
    };
    k.needs_data = false;
    k.run = [](const ParamSet& p, const std::vector<DemoItem>&, const ExperimentContext&) { return RunFigures(p); };
    kinds.push_back(std::move(k));
  }
  return kinds;
}

struct KindRegistry {
  std::mutex mutex;
  std::vector<std::unique_ptr<const ExperimentKind>> kinds;  // stable addresses
};

KindRegistry& Kinds() {
  static KindRegistry* r = [] {
    auto* reg = new KindRegistry;  // never destroyed
    for (ExperimentKind& k : BuiltinKinds()) reg->kinds.push_back(std::make_unique<const ExperimentKind>(std::move(k)));
    return reg;
  }();
  return *r;
}

}  // namespace

void RegisterExperimentKind(ExperimentKind kind) {
  if (kind.name.empty() || kind.name.find_first_of(". ") != std::string::npos)
    throw std::invalid_argument("RegisterExperimentKind: bad name '" + kind.name + "'");
  if (!kind.run) throw std::invalid_argument("RegisterExperimentKind: kind '" + kind.name + "' has no run function");
  for (const ParamSpec& p : kind.params)
    if (p.key.empty() || p.key.find('.') != std::string::npos)
      throw std::invalid_argument("RegisterExperimentKind: kind '" + kind.name + "': key '" + p.key +
                                  "' must be a plain name (its section is the kind's name)");
  for (const char* reserved : {"experiment", "data", "rollout", "sweep"})
    if (kind.name == reserved) throw std::invalid_argument("RegisterExperimentKind: '" + kind.name + "' is a reserved section");
  KindRegistry& r = Kinds();
  std::lock_guard<std::mutex> lock(r.mutex);
  for (const auto& k : r.kinds)
    if (k->name == kind.name) throw std::invalid_argument("RegisterExperimentKind: '" + kind.name + "' is already registered");
  r.kinds.push_back(std::make_unique<const ExperimentKind>(std::move(kind)));
}

std::vector<const ExperimentKind*> RegisteredExperimentKinds() {
  KindRegistry& r = Kinds();
  std::lock_guard<std::mutex> lock(r.mutex);
  std::vector<const ExperimentKind*> out;
  for (const auto& k : r.kinds) out.push_back(k.get());
  return out;
}

const ExperimentKind& FindExperimentKind(const std::string& name) {
  std::string valid;
  for (const ExperimentKind* k : RegisteredExperimentKinds()) {
    if (k->name == name) return *k;
    valid += (valid.empty() ? "" : ", ") + k->name;
  }
  throw InputError("unknown experiment kind '" + name + "' (registered: " + valid + ")");
}

}  // namespace revdmp
