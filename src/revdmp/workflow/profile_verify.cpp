// Off-line verification of speed profiles: see profile_verify.hpp and
// docs/profile.md ("Verified plans").
#include "revdmp/workflow/profile_verify.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <vector>

#include "revdmp/error.hpp"
#include "revdmp/workflow/rollout.hpp"

namespace revdmp {

namespace {
double MsSince(std::chrono::steady_clock::time_point t0) {
  return 1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}
}  // namespace

ProfileExecution ExecuteProfile(const RdmpModel& model, const Eigen::VectorXd& start, const Eigen::VectorXd& goal,
                                const SpeedProfile& p, const ProfileLimits& lim, const ProfileExecutionOptions& o,
                                Eigen::MatrixXd* trace) {
  if (!p.ok()) throw InputError("profile execution: the profile is " + ToString(p.status) + ": " + p.message);
  if (o.samples_per_interval < 1)
    throw InputError("profile execution: samples_per_interval = " + std::to_string(o.samples_per_interval) +
                     ". Violated constraint: >= 1");
  if (!(o.rtol > 0.0) || !(o.atol > 0.0)) throw InputError("profile execution: rtol and atol must be > 0");
  const int D = model.dofs();
  if (lim.vmax.size() != D || (lim.amax.size() && lim.amax.size() != D))
    throw InputError("profile execution: the limits have " + std::to_string(lim.vmax.size()) + " values; the model " +
                     std::to_string(D) + " DOFs");
  std::vector<std::pair<double, double>> knots;
  for (int i = 0; i <= p.end_point; ++i) knots.emplace_back(p.time(i), p.lambda(i));
  RolloutOptions ro;
  ro.integrator = IntegratorKind::kCvode;
  ro.cvode.rtol = o.rtol;
  ro.cvode.atol = o.atol;
  ro.cvode.max_num_steps = 10000000;
  if (p.cubic())
    ro.schedule = SpeedSchedule(knots, std::vector<double>(p.rate.data(), p.rate.data() + p.end_point + 1));
  else
    ro.schedule = SpeedSchedule(knots, SpeedSchedule::Interpolation::kLinear);
  ro.initial_state = p.start_state;
  ro.start = start;
  ro.goal = goal;
  const int samples = o.samples_per_interval * (p.points() - 1) + 1;
  ro.output_times = Eigen::VectorXd::LinSpaced(samples, 0.0, p.traversal_time);
  RdmpSystem sys(model);
  const Trajectory tr = Rollout(sys, ro);
  RdmpSystem unit(model);
  unit.SetStart(start);
  unit.SetGoal(goal);
  unit.SetSpeed(p.direction == ProfileDirection::kForward ? 1.0 : -1.0);
  Eigen::VectorXd x(1 + D), f(1 + D), dd(1 + D);
  Eigen::MatrixXd J(1 + D, 1 + D);
  const bool acc = lim.amax.size() > 0;
  if (trace) trace->setZero(tr.t.size(), 2 + 2 * D);
  ProfileExecution r;
  r.samples = static_cast<int>(tr.t.size());
  double worst = -1.0;
  // lambda_dot on each side of a sample from the profile's own lambda(t)
  // (both differ at a knot): differences over eps, exact for a linear piece.
  const double eps = 1e-9 * std::max(1.0, p.traversal_time);
  for (Eigen::Index k = 0; k < tr.t.size(); ++k) {
    x = tr.state.row(k).transpose();
    unit.Derivatives(0.0, x, f);
    unit.Jacobian(0.0, x, J);
    dd.noalias() = J * f;
    const double t = tr.t(k), mu = std::abs(p.SpeedAtTime(t));
    const double slope[2] = {(mu - std::abs(p.SpeedAtTime(t - eps))) / eps, (std::abs(p.SpeedAtTime(t + eps)) - mu) / eps};
    if (trace) {
      (*trace)(k, 0) = t;
      (*trace)(k, 1) = p.SpeedAtTime(t);
    }
    for (int j = 0; j < D; ++j) {
      const double v = std::isfinite(lim.vmax(j)) ? mu * std::abs(f(1 + j)) / lim.vmax(j) : 0.0;
      double a = 0.0;
      if (acc && std::isfinite(lim.amax(j)))
        for (int side = 0; side < 2; ++side) {
          if ((side == 0 && k == 0) || (side == 1 && k + 1 == tr.t.size())) continue;
          a = std::max(a, std::abs(slope[side] * f(1 + j) + mu * mu * dd(1 + j)) / lim.amax(j));
        }
      r.velocity_ratio = std::max(r.velocity_ratio, v);
      r.acceleration_ratio = std::max(r.acceleration_ratio, a);
      if (std::max(v, a) > worst) {
        worst = std::max(v, a);
        r.worst_phase = std::tanh(x(0));
      }
      if (trace) {
        (*trace)(k, 2 + j) = v;
        (*trace)(k, 2 + D + j) = a;
      }
    }
  }
  return r;
}

VerifiedProfile PlanVerified(SpeedProfilePlanner& planner, const ProfileLimits& lim, ProfileDirection direction,
                             const Eigen::VectorXd& x_from, double initial_speed, const ProfileVerifyOptions& o) {
  if (!(o.tolerance > 0.0) || !std::isfinite(o.tolerance))
    throw InputError("profile verification: tolerance = " + std::to_string(o.tolerance) + ". Violated constraint: > 0");
  if (o.max_refinements < 0 || o.max_refinements > 20)
    throw InputError("profile verification: max_refinements = " + std::to_string(o.max_refinements) +
                     ". Violated constraint: 0 <= max_refinements <= 20");
  const RdmpSystem& sys = planner.system();
  const RdmpModel& model = sys.model();
  const Eigen::VectorXd start = sys.start(), goal = sys.goal();
  VerifiedProfile v;
  std::unique_ptr<SpeedProfilePlanner> refined;
  SpeedProfileOptions so = planner.options();
  for (int r = 0;; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    SpeedProfilePlanner* pl = &planner;
    if (r > 0) {
      so.intervals *= 2;
      std::string err;
      if (!so.IsValid(&err)) {  // e.g. more fine points than the planner allows
        v.message = "the grid cannot be refined further (" + err + ")";
        break;
      }
      refined = std::make_unique<SpeedProfilePlanner>(model, so);
      refined->system().SetStart(start);
      refined->system().SetGoal(goal);
      pl = refined.get();
    }
    pl->SetLimits(lim);
    const SpeedProfile& p = pl->Plan(direction, x_from, initial_speed);
    (r == 0 ? v.plan_ms : v.refine_ms) += MsSince(t0);
    v.profile = p;
    v.refinements = r;
    v.intervals = so.intervals;
    if (p.status == ProfileStatus::kInfeasible) {
      v.message = p.message;
      return v;
    }
    // The planner's own check first (an inexact plan is refined without
    // executing it), then the execution's.
    bool pass = p.status == ProfileStatus::kOptimal;
    double worst = p.max_violation;
    if (pass && o.execute) {
      const auto t1 = std::chrono::steady_clock::now();
      v.execution = ExecuteProfile(model, start, goal, p, lim, o.execution);
      v.execute_ms += MsSince(t1);
      worst = v.execution.worst();
      pass = worst <= 1.0 + o.tolerance;
    }
    if (!pass && std::isnan(v.first_worst)) v.first_worst = worst;
    if (pass) {
      v.verified = true;
      v.message = o.execute ? "verified" : "verified by the planner's check";
      return v;
    }
    if (r == o.max_refinements) {
      char buf[200];
      std::snprintf(buf, sizeof buf, "after %d grid refinements (n = %d) a limit is exceeded by %.3g (relative; "
                    "tolerance %.3g)", r, so.intervals,
                    worst - 1.0, o.tolerance);
      v.message = buf;
      break;
    }
  }
  v.profile.status = ProfileStatus::kInexact;
  v.profile.message = v.message;
  return v;
}

}  // namespace revdmp
