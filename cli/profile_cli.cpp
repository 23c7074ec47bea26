// `revdmp profile`. See profile_cli.hpp.
#include "profile_cli.hpp"
#include "parse.hpp"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <sstream>
#include <variant>

#include "revdmp/error.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/path_derivatives.hpp"
#include "revdmp/solvers/jerk_profile.hpp"
#include "revdmp/speed_profile.hpp"
#include "revdmp/workflow/profile_verify.hpp"
#include "revdmp/workflow/rollout.hpp"

namespace revdmp {
namespace {

struct ProfileArgs {
  std::string model, output, vmax, amax, jmax, direction = "forward", goal, start, check_geometry = "rollout";
  double from_phase = std::numeric_limits<double>::quiet_NaN();
  double max_speed = std::numeric_limits<double>::infinity();
  double initial_speed = 0.0, initial_rate = 0.0;
  int intervals = 1000, check = 16;
  std::string verify = "cvode";
  int max_refinements = 3;
  double verify_tolerance = 1e-6;
};

// One value for every DOF, or one per DOF; "inf" = no limit; "P%" = P % of
// that DOF's `peak` (the nominal path's, at lambda = 1).
Eigen::VectorXd PerDof(const std::string& flag, const std::string& text, int D, const Eigen::VectorXd* peak = nullptr) {
  std::vector<double> v;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    const bool pct = !item.empty() && item.back() == '%';
    const std::string num = pct ? item.substr(0, item.size() - 1) : item;
    char* end = nullptr;
    const double d = std::strtod(num.c_str(), &end);
    if (num.empty() || end != num.c_str() + num.size() || std::isnan(d))
      throw InputError(flag + ": '" + item + "' is not a number (or a percentage P%)");
    if (d < 0.0) throw InputError(flag + ": " + item + " is negative");
    if (pct && !peak) throw InputError(flag + ": a percentage is not allowed here");
    v.push_back(pct ? -1.0 - d : d);  // resolved below, per DOF
  }
  auto resolve = [&](double x, int j) { return x < 0.0 ? (-1.0 - x) / 100.0 * (*peak)(j) : x; };
  if (v.size() == 1) {
    Eigen::VectorXd r(D);
    for (int j = 0; j < D; ++j) r(j) = resolve(v[0], j);
    return r;
  }
  for (size_t j = 0; j < v.size() && static_cast<int>(j) < D; ++j) v[j] = resolve(v[j], static_cast<int>(j));
  if (v.size() == 1) return Eigen::VectorXd::Constant(D, v[0]);
  if (static_cast<int>(v.size()) != D)
    throw InputError(flag + " has " + std::to_string(v.size()) + " values; the model has " + std::to_string(D) +
                     " DOFs (give one value for all, or one per DOF)");
  return Eigen::Map<Eigen::VectorXd>(v.data(), static_cast<Eigen::Index>(v.size()));
}

Eigen::VectorXd Positions(const std::string& flag, const std::string& text, int D) {
  const Eigen::VectorXd v = ParseVector(flag, text);
  if (v.size() != D)
    throw InputError(flag + " has " + std::to_string(v.size()) + " values; the model has " + std::to_string(D) + " DOFs");
  return v;
}

// Phase intervals (z) where ratio(i, j) >= 1 - tol, as "[z0, z1]" items.
std::string BindingRanges(const SpeedProfile& p, const Eigen::MatrixXd& ratio, int j, int* count) {
  std::string out;
  int runs = 0;
  *count = 0;
  const int n = p.points();
  for (int i = 0; i < n;) {
    if (!(ratio(i, j) >= 1.0 - 1e-6)) {
      ++i;
      continue;
    }
    int k = i;
    while (k + 1 < n && ratio(k + 1, j) >= 1.0 - 1e-6) ++k;
    *count += k - i + 1;
    if (runs < 6) {
      char buf[64];
      std::snprintf(buf, sizeof buf, "%s[%.4f, %.4f]", runs ? " " : "", std::tanh(p.PhaseStateAt(i)),
                    std::tanh(p.PhaseStateAt(k)));
      out += buf;
    }
    ++runs;
    i = k + 1;
  }
  if (runs > 6) out += " ... (" + std::to_string(runs) + " ranges)";
  return out.empty() ? "never" : out;
}

int RunProfile(const ProfileArgs& a) {
  {  // The output's directory must be writable before any work.
    const auto slash = a.output.find_last_of('/');
    const std::string dir = slash == std::string::npos ? "." : (slash == 0 ? "/" : a.output.substr(0, slash));
    if (access(dir.c_str(), W_OK) != 0) throw InputError("output directory '" + dir + "' does not exist or is not writable");
  }
  const Primitive prim = LoadModel(a.model);
  const RdmpModel* rdmp = prim.As<RdmpModel>();
  if (!rdmp) throw InputError(a.model + " is a " + prim.kind() + " model; speed profiles need a reversible DMP (rdmp)");
  const RdmpModel& model = *rdmp;
  const int D = model.dofs();
  ProfileDirection dir;
  if (!FromString(a.direction, &dir)) throw InputError("--direction: '" + a.direction + "' (valid: forward, backward)");
  const bool jerk = !a.jmax.empty();
  if (!jerk && a.initial_rate != 0.0)
    throw InputError("--initial-rate needs --jmax (a reachability profile's acceleration is free at its start)");
  if (jerk && a.check_geometry != "rollout")
    throw InputError("--jmax checks on the path rolled out on the fine grid: --check-geometry must be rollout");
  if (jerk && a.check < 2) throw InputError("--jmax needs --check >= 2 (the dense check between knots)");
  SpeedProfileOptions so;
  so.intervals = a.intervals;
  so.check_subdivisions = a.check;
  if (!FromString(a.check_geometry, &so.check_geometry))
    throw InputError("--check-geometry: '" + a.check_geometry + "' (valid: rollout, interpolated)");
  so.max_speed = a.max_speed;
  SpeedProfilePlanner planner(model, so);
  RdmpSystem& sys = planner.system();
  if (!a.start.empty()) sys.SetStart(Positions("--start", a.start, D));
  if (!a.goal.empty()) sys.SetGoal(Positions("--goal", a.goal, D));
  ProfileLimits lim;
  // The nominal path's peaks (for limits given in %).
  Eigen::VectorXd vpeak(D), apeak(D);
  {
    lim.vmax = Eigen::VectorXd::Constant(D, std::numeric_limits<double>::infinity());
    planner.SetLimits(lim);
    Eigen::VectorXd xs(1 + D);
    sys.InitialState(xs);
    planner.Plan(ProfileDirection::kForward, xs, 0.0);
    PathPeaks(planner.geometry(), &vpeak, &apeak);
  }
  lim.vmax = PerDof("--vmax", a.vmax, D, &vpeak);
  if (!a.amax.empty()) lim.amax = PerDof("--amax", a.amax, D, &apeak);
  planner.SetLimits(lim);
  if (jerk) {
    const Eigen::VectorXd jpeak = PathJerkPeak(sys, planner.geometry().state, 1.0);
    lim.jmax = PerDof("--jmax", a.jmax, D, &jpeak);
  }

  // The state the path starts from: the phase's start (forward) or end
  // (backward, at the goal), or the nominal forward run's state at --from-phase.
  Eigen::VectorXd x0(1 + D);
  if (dir == ProfileDirection::kForward) sys.InitialState(x0); else sys.FinalState(x0);
  if (!std::isnan(a.from_phase)) {
    const double s_end = -model.s_start;
    if (!(std::abs(a.from_phase) < 1.0) || !(std::atanh(a.from_phase) >= model.s_start) ||
        !(std::atanh(a.from_phase) <= s_end))
      throw InputError("--from-phase = " + std::to_string(a.from_phase) + ". Violated constraint: " +
                       std::to_string(std::tanh(model.s_start)) + " <= z <= " + std::to_string(std::tanh(s_end)));
    const double t_z = (std::atanh(a.from_phase) - model.s_start) / model.options.alpha_z;
    sys.InitialState(x0);
    if (t_z > 0.0) {
      RolloutOptions ro;
      ro.output_times = Eigen::Vector2d(0.0, t_z);
      RdmpSystem nominal(model);
      nominal.SetStart(sys.start());
      nominal.SetGoal(sys.goal());
      const Trajectory tr = Rollout(nominal, ro);
      x0 = tr.state.bottomRows(1).transpose();
    }
  }
  const bool cvode = a.verify == "cvode";
  if (!cvode && a.verify != "none") throw InputError("--verify: '" + a.verify + "' (valid: cvode, none)");
  ProfileVerifyOptions vo;
  vo.max_refinements = a.max_refinements;
  vo.tolerance = a.verify_tolerance;
  const auto t_plan = std::chrono::steady_clock::now();
  JerkProfileResult jr;
  VerifiedProfile vp;
  const bool verify = cvode && !jerk;  // a jerk-limited profile has its own dense check (PlanJerkProfile)
  if (jerk) jr = PlanJerkProfile(planner, lim, dir, x0, a.initial_speed, a.initial_rate);
  else if (verify) vp = PlanVerified(planner, lim, dir, x0, a.initial_speed, vo);
  const SpeedProfile& p = jerk ? jr.profile : verify ? vp.profile : planner.Plan(dir, x0, a.initial_speed);
  const double plan_ms = verify ? vp.plan_ms
                                : 1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - t_plan).count();
  if (p.status == ProfileStatus::kInfeasible) {
    std::fprintf(stderr, "revdmp: infeasible at phase z = %.6f: %s; no profile written\n", p.failed_phase, p.message.c_str());
    return 5;
  }
  if (verify && !vp.verified)
    throw NumericalError("profile verification: the dense CVODE execution " + vp.message + " (largest ratio at phase z = " +
                         std::to_string(vp.execution.worst_phase) + "); no profile written (--max-refinements, --verify "
                         "none to write the unverified profile)");
  // The constant lambda `tune` ends at: the velocity limits' slow-down on
  // the same path (never faster than demonstrated).
  const PathGeometry& g = planner.geometry();
  double lc = 1.0;
  for (int j = 0; j < D; ++j) {
    const double peak = g.dy.col(j).cwiseAbs().maxCoeff();
    if (peak > 0.0 && std::isfinite(lim.vmax(j))) lc = std::min(lc, lim.vmax(j) / peak);
  }
  SpeedProfileFile f;
  f.dof_names = model.dof_names;
  f.start = sys.start();
  f.goal = sys.goal();
  f.limits = lim;
  f.profile = p;
  SaveSpeedProfile(a.output, f);

  std::printf("%s profile of %s from phase z = %.6f: %d grid points, %s\n", ToString(dir).c_str(), a.model.c_str(),
              std::tanh(x0(0)), p.points(), ToString(p.status).c_str());
  if (a.initial_speed != 0.0 || a.initial_rate != 0.0)
    std::printf("  from a motion at |lambda| = %.6g, d|lambda|/dt = %.6g (the profile starts there)\n", a.initial_speed,
                a.initial_rate);
  if (p.status == ProfileStatus::kInexact) std::printf("  warning: %s\n", p.message.c_str());
  std::printf("  traversal time %.6g s (demonstrated timing lambda = 1: %.6g s)\n", p.traversal_time, p.length);
  if (lc > 0.0) {
    std::printf("  constant lambda = %.6g (the velocity limits' slow-down, as tune): %.6g s; time saved %.2f %%%s\n", lc,
                p.length / lc, 100.0 * (1.0 - p.traversal_time * lc / p.length),
                lim.amax.size() ? " (the constant lambda ignores the acceleration limits)" : "");
  }
  if (jerk) {
    std::printf("  without the jerk limit (reachability, same grid): %.6g s; the jerk limit costs %.2f %%\n",
                jr.reachability_time, 100.0 * (p.traversal_time / jr.reachability_time - 1.0));
    std::printf("  Ipopt: %d solves, %d iterations; largest |v|/vmax %.9g, |a|/amax %.9g, |j|/jmax %.9g at the dense "
                "check\n", jr.solves, jr.iterations, jr.velocity_ratio, jr.acceleration_ratio, jr.jerk_ratio_max);
    if (jr.kink_crossings) {
      // ybar'' jumps at the kink: the profile comes to rest there so that
      // the acceleration stays continuous (formulation §12.8).
      std::string zs;
      for (double z : jr.kink_phases) zs += (zs.empty() ? "" : ", ") + std::to_string(z);
      std::printf("  the path crosses the stabilised LDE's kink %d times (z = %s): the path's acceleration jumps there "
                  "(at speed an impulse of jerk); the profile comes to rest at %d of them (at the others the step "
                  "stays below tolerance / 2 of amax)\n", jr.kink_crossings, zs.c_str(), jr.kink_rests);
    }
  }
  std::printf("  planned in %.3f ms (one run, wall clock%s)\n", plan_ms,
              jerk ? "" : "; bench/bench_profile.cpp measures it");
  std::printf("  largest |v|/vmax, |a|/amax at the dense check: %.9g (%d tightenings)\n", p.max_violation, p.tightenings);
  if (verify) {
    std::printf("  verified: CVODE (rtol %.0e) executes the profile, %d samples, largest |v|/vmax %.10g, |a|/amax %.10g "
                "(tolerance %.3g)\n", vo.execution.rtol, vp.execution.samples, vp.execution.velocity_ratio,
                vp.execution.acceleration_ratio, vo.tolerance);
    if (vp.refinements)
      std::printf("  the grid was refined %d times to n = %d: the first grid's largest ratio was %.10g\n", vp.refinements,
                  vp.intervals, vp.first_worst);
    std::printf("  verification: %.3f ms refining, %.3f ms executing (wall clock)\n", vp.refine_ms, vp.execute_ms);
  } else if (jerk) {
    std::printf("  verification: the jerk planner's own dense check above (--verify cvode refines reachability "
                "profiles only)\n");
  } else {
    std::printf("  not verified by execution (--verify none): the planner's check only\n");
  }
  for (int j = 0; j < D; ++j) {
    int nv = 0, na = 0;
    const std::string rv = BindingRanges(p, p.velocity_ratio, j, &nv);
    std::printf("  %s: velocity limit binds at %d points, z in %s\n", model.dof_names[static_cast<size_t>(j)].c_str(), nv,
                rv.c_str());
    if (lim.amax.size()) {
      const std::string ra = BindingRanges(p, p.acceleration_ratio, j, &na);
      std::printf("  %s: acceleration limit binds at %d points, z in %s\n", model.dof_names[static_cast<size_t>(j)].c_str(),
                  na, ra.c_str());
    }
    if (jerk) {
      int nj = 0;
      const std::string rj = BindingRanges(p, jr.jerk_ratio, j, &nj);
      std::printf("  %s: jerk limit binds at %d points, z in %s\n", model.dof_names[static_cast<size_t>(j)].c_str(), nj,
                  rj.c_str());
    }
  }
  std::printf("  -> %s\n", a.output.c_str());
  return 0;
}

}  // namespace

void AddProfileCommand(CLI::App& app, SubcommandHooks* hooks) {
  auto args = std::make_shared<ProfileArgs>();
  CLI::App* c = app.add_subcommand("profile", "The fastest speed profile lambda(t) under per-DOF velocity, acceleration and jerk limits");
  c->add_option("model", args->model, "Model file (JSON, rdmp)")->required();
  c->add_option("-o,--output", args->output, "Profile file to write (JSON; revdmp rollout --speed-profile executes it)")->required();
  c->add_option("--vmax", args->vmax, "Velocity limit: one value for all DOFs or v1,v2,...; inf = none; P% = P % of the DOF's peak speed on the nominal path")->required();
  c->add_option("--amax", args->amax, "Acceleration limit: one value or a1,a2,...; P% = of the nominal path's peak over its middle 90 % (default: none)");
  c->add_option("--jmax", args->jmax,
                "Jerk limit: one value or j1,j2,...; P% = of the nominal path's peak |d^3y/dsigma^3| over its middle "
                "90 %. Plans to rest with continuous acceleration, from rest or from --initial-speed / --initial-rate (Ipopt; "
                "default: none)");
  c->add_option("--direction", args->direction, "forward (lambda >= 0, to the phase's end) or backward (lambda <= 0, to the start)")
      ->capture_default_str();
  c->add_option("--from-phase", args->from_phase,
                "Start at this phase z (the state the nominal forward run reaches there; default: the start forward, "
                "the goal backward)");
  c->add_option("--initial-speed", args->initial_speed, "|lambda| at the path's start (default 0: from rest)")->capture_default_str();
  c->add_option("--initial-rate", args->initial_rate,
                "With --jmax: d|lambda|/dt at the path's start (default 0: a motion at constant speed; the start's "
                "acceleration is then initial-speed^2 d2y/dsigma2)")
      ->capture_default_str();
  c->add_option("--goal", args->goal, "New goal, one value per DOF: v1,v2,...");
  c->add_option("--start", args->start, "New start, one value per DOF: v1,v2,...");
  c->add_option("--max-speed", args->max_speed, "Largest |lambda| (1 = never faster than demonstrated; default: none)");
  c->add_option("--intervals", args->intervals, "Grid intervals along the phase")->capture_default_str();
  c->add_option("--check", args->check, "Check points per interval of the dense limit check (1 = grid only)")->capture_default_str();
  c->add_option("--check-geometry", args->check_geometry,
                "Geometry between grid points for the check: rollout (on the fine grid) or interpolated (the online "
                "setting; rolled out only where the interpolation error estimate is too large)")
      ->capture_default_str();
  c->add_option("--verify", args->verify,
                "cvode: execute the profile densely (CVODE, rtol 1e-12) and refine the grid until every output sample "
                "is within --verify-tolerance of every limit (reachability profiles); none: the planner's check only")
      ->capture_default_str();
  c->add_option("--max-refinements", args->max_refinements, "Grid doublings the verification may make (exit 3 if not enough)")
      ->capture_default_str()
      ->check(CLI::Range(0, 20));
  c->add_option("--verify-tolerance", args->verify_tolerance, "Relative excess of a limit the verification admits")
      ->capture_default_str();
  hooks->commands.emplace_back(c, [args] { return RunProfile(*args); });
}

}  // namespace revdmp
