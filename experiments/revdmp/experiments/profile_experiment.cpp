// The speed-profile experiment (kind "profile"): on every demonstration the
// fastest profile lambda(t) (speed_profile.hpp) under velocity limits, and
// under velocity and acceleration limits, at profile.levels of each DOF's
// peak on the nominal path, forwards and backwards, free and capped at the
// demonstrated speed, against the constant lambda that meets the same limits
// (tune's slow-down, ConstantSpeedUnder). docs/experiments.md, docs/profile.md.
#include "revdmp/experiments/profile_experiment.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>

#include "revdmp/error.hpp"
#include "revdmp/experiments/experiment_internal.hpp"
#include "revdmp/path_derivatives.hpp"
#include "revdmp/solvers/jerk_profile.hpp"
#include "revdmp/workflow/profile_verify.hpp"

namespace revdmp {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
// A limit binds at a grid point where its ratio is within this of 1 (the
// CLI's summary uses the same).
constexpr double kBinds = 1e-6;

// Limit ratios with ten digits: Num's six would print 1 + 4e-6 as "1" and
// hide an excess of the 1e-6 tolerance.
std::string RatioNum(double v) {
  if (!std::isfinite(v)) return Num(v);
  char b[32];
  std::snprintf(b, sizeof b, "%.10g", v);
  return b;
}

const char* const kSets[2] = {"velocity", "velocity+acceleration"};
const ProfileDirection kDirections[2] = {ProfileDirection::kForward, ProfileDirection::kBackward};

// One planned case.
struct Case {
  int set = 0, level = 0, dir = 0, capped = 0;
  double nominal = NAN, lambda_c = NAN, lambda_all = NAN, ratio_all = NAN, t_const = NAN, t_profile = NAN,
         saved = NAN, saved_all = NAN, max_violation = NAN, v_bind = NAN, a_bind = NAN, a_bind_ends = NAN,
         peak_lambda = NAN, plan_ms = NAN, refine_ms = NAN, execute_ms = NAN;
  int tightenings = 0, refinements = 0, intervals = 0;
  std::string status;
};

struct Check {
  int dir = 0, samples = 0, refinements = 0, intervals = 0;
  double v = NAN, a = NAN, first_worst = NAN;
  std::string status;
};

// A jerk-limited plan (profile.jerk_demos) against the acceleration-only
// plan of the same grid.
struct JerkCase {
  int dir = 0, solves = 0, iterations = 0, kink_rests = 0;
  double t_accel = NAN, t_jerk = NAN, added = NAN, v = NAN, a = NAN, j = NAN, seconds = NAN;
  std::string status;
};

// The jerk cases' settings: velocity and acceleration limits at `level`,
// the jerk limit at `fraction` of the nominal path's peak |d3 ybar / dsigma3| (as
// `revdmp profile --jmax P%`), on a grid of `intervals`.
struct JerkSettings {
  double level = 0.7, fraction = 0.3;
  int intervals = 200;
};

struct DemoResult {
  std::vector<Case> cases;
  std::vector<Check> checks;
  std::vector<JerkCase> jerk;
  Eigen::MatrixXd trace;  // the figure's demonstration only
  std::string failure;    // learning
};

// Share of grid points [%] where some DOF's ratio binds; `ends`: only the
// first and last 5 % of the grid.
double BindingShare(const Eigen::MatrixXd& ratio, bool ends) {
  const Eigen::Index n = ratio.rows(), e = n / 20;
  int binds = 0, points = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    if (ends && i >= e && i < n - e) continue;
    ++points;
    binds += ratio.row(i).maxCoeff() >= 1.0 - kBinds;
  }
  return points ? 100.0 * binds / points : 0.0;
}

ProfileLimits LimitsAt(int set, double level, const Eigen::VectorXd& vpeak, const Eigen::VectorXd& apeak) {
  ProfileLimits lim;
  lim.vmax = level * vpeak;
  if (set == 1) lim.amax = level * apeak;
  return lim;
}

DemoResult RunDemo(const DemoItem& item, const ParamSet& p, ModelId id, const std::vector<double>& levels,
                   const SpeedProfileOptions& so, const ProfileVerifyOptions& verify, double figure_level, bool figure,
                   bool check, const JerkSettings* jerk) {
  DemoResult r;
  const ModelSet set = ModelSet::Learn(item.demo, p, {id});
  const Primitive* prim = set.Model(id);
  if (!prim) {
    r.failure = set.Error(id);
    return r;
  }
  const RdmpModel* model = prim->As<RdmpModel>();
  if (!model)
    throw InputError("experiment.models: '" + id->name + "' is a " + prim->kind() +
                     " model; the profile kind plans for reversible DMPs (rdmp_single, rdmp_two)");
  // The reference geometry on the fine grid (the off-line check's): the
  // peaks the limits are fractions of (the forward path's, as the CLI's P%)
  // and the constant lambda of each direction.
  SpeedProfileOptions ro = so;
  ro.check_geometry = CheckGeometry::kRollout;
  ro.max_speed = kInf;
  SpeedProfilePlanner ref(*model, ro);
  const int D = model->dofs();
  ProfileLimits none;
  none.vmax = Eigen::VectorXd::Constant(D, kInf);
  ref.SetLimits(none);
  Eigen::VectorXd vpeak, apeak;
  std::vector<PathGeometry> geometry;
  for (ProfileDirection dir : kDirections) {
    const SpeedProfile& free_run = ref.Plan(dir);
    if (!free_run.ok()) {
      r.failure = "the path's geometry (" + ToString(dir) + "): " + free_run.message;
      return r;
    }
    geometry.push_back(ref.geometry());
    if (dir == ProfileDirection::kForward) PathPeaks(ref.geometry(), &vpeak, &apeak);
  }
  SpeedProfileOptions capped = so;
  capped.max_speed = 1.0;
  SpeedProfilePlanner planners[2] = {SpeedProfilePlanner(*model, so), SpeedProfilePlanner(*model, capped)};
  for (int s = 0; s < 2; ++s)
    for (size_t l = 0; l < levels.size(); ++l) {
      const ProfileLimits lim = LimitsAt(s, levels[l], vpeak, apeak);
      for (int d = 0; d < 2; ++d) {
        const ConstantSpeed cs = ConstantSpeedUnder(geometry[static_cast<size_t>(d)], lim);
        for (int c = 0; c < 2; ++c) {
          SpeedProfilePlanner& planner = planners[c];
          planner.SetLimits(lim);
          Case k;
          k.set = s;
          k.level = static_cast<int>(l);
          k.dir = d;
          k.capped = c;
          k.lambda_c = cs.lambda;
          k.lambda_all = cs.lambda_everywhere;
          k.ratio_all = cs.ratio_everywhere;
          // Every plan is verified (profile_verify.hpp): the executed ones
          // (both limits, at figure_level, free, each direction) by CVODE at
          // every output sample, the others by the planner's own check; a
          // plan that fails is re-planned on a refined grid.
          const bool execute = check && s == 1 && c == 0 && levels[l] == figure_level;
          ProfileVerifyOptions vo = verify;
          vo.execute = execute;
          Eigen::VectorXd x0(1 + D);
          if (kDirections[d] == ProfileDirection::kForward) planner.system().InitialState(x0);
          else planner.system().FinalState(x0);
          Check ch;
          ch.dir = d;
          VerifiedProfile vp;
          try {
            vp = PlanVerified(planner, lim, kDirections[d], x0, 0.0, vo);
          } catch (const NumericalError& e) {
            ch.status = std::string("execution failed: ") + e.what();
            vp.profile = planner.profile();
          }
          const SpeedProfile& pr = vp.profile;
          k.plan_ms = vp.plan_ms;
          k.refine_ms = vp.refine_ms;
          k.execute_ms = vp.execute_ms;
          k.refinements = vp.refinements;
          k.intervals = vp.intervals;
          k.nominal = pr.length;
          k.t_const = pr.length / cs.lambda;
          k.status = ToString(pr.status);
          if (pr.ok()) {
            k.t_profile = pr.traversal_time;
            k.saved = 100.0 * (1.0 - pr.traversal_time / k.t_const);
            k.saved_all = 100.0 * (1.0 - pr.traversal_time * cs.lambda_everywhere / pr.length);
            k.max_violation = pr.max_violation;
            k.tightenings = pr.tightenings;
            k.v_bind = BindingShare(pr.velocity_ratio, false);
            if (s == 1) {
              k.a_bind = BindingShare(pr.acceleration_ratio, false);
              k.a_bind_ends = BindingShare(pr.acceleration_ratio, true);
            }
            k.peak_lambda = pr.lambda.cwiseAbs().maxCoeff();
            if (execute && ch.status.empty()) {
              ch.v = vp.execution.velocity_ratio;
              ch.a = vp.execution.acceleration_ratio;
              ch.samples = vp.execution.samples;
              ch.first_worst = vp.first_worst;
              ch.refinements = vp.refinements;
              ch.intervals = vp.intervals;
              ch.status = vp.verified ? "ok" : "exceeds: " + vp.message;
            }
            if (execute) r.checks.push_back(ch);
            // The figure: the final profile's execution, traced at 2 samples
            // per interval (2001 at n = 1000: enough for a plot).
            if (figure && s == 1 && c == 0 && levels[l] == figure_level && d == 0) {
              ProfileExecutionOptions fo = verify.execution;
              fo.samples_per_interval = 2;
              try {
                ExecuteProfile(*model, planner.system().start(), planner.system().goal(), pr, lim, fo, &r.trace);
              } catch (const NumericalError&) {
                r.trace.resize(0, 0);
              }
            }
          } else {
            k.status += ": " + pr.message;
          }
          r.cases.push_back(std::move(k));
        }
      }
    }
  if (jerk) {
    // PlanJerkProfile checks on the rolled-out fine grid (jerk_profile.hpp).
    SpeedProfileOptions jo = so;
    jo.intervals = jerk->intervals;
    jo.check_geometry = CheckGeometry::kRollout;
    jo.max_speed = kInf;
    SpeedProfilePlanner jp(*model, jo);
    ProfileLimits lim = LimitsAt(1, jerk->level, vpeak, apeak);
    lim.jmax = jerk->fraction * PathJerkPeak(jp.system(), geometry[0].state, 1.0);
    for (int d = 0; d < 2; ++d) {
      Eigen::VectorXd x0(1 + D);
      if (kDirections[d] == ProfileDirection::kForward) jp.system().InitialState(x0);
      else jp.system().FinalState(x0);
      JerkCase jc;
      jc.dir = d;
      const JerkProfileResult res = PlanJerkProfile(jp, lim, kDirections[d], x0);
      jc.status = ToString(res.profile.status);
      jc.t_accel = res.reachability_time;
      jc.seconds = res.seconds;
      jc.solves = res.solves;
      jc.iterations = res.iterations;
      jc.kink_rests = res.kink_rests;
      if (res.profile.ok()) {
        jc.t_jerk = res.profile.traversal_time;
        jc.added = 100.0 * (res.profile.traversal_time / res.reachability_time - 1.0);
        jc.v = res.velocity_ratio;
        jc.a = res.acceleration_ratio;
        jc.j = res.jerk_ratio_max;
      } else {
        jc.status += ": " + res.profile.message;
      }
      r.jerk.push_back(std::move(jc));
    }
  }
  return r;
}

}  // namespace

ConstantSpeed ConstantSpeedUnder(const PathGeometry& g, const ProfileLimits& lim) {
  const Eigen::Index M = g.dy.rows();
  const Eigen::VectorXd v = g.dy.cwiseAbs().colwise().maxCoeff().transpose();
  const Eigen::VectorXd a_all = g.ddy.cwiseAbs().colwise().maxCoeff().transpose();
  const Eigen::VectorXd a_mid = g.ddy.middleRows(M / 20, M - M / 10).cwiseAbs().colwise().maxCoeff().transpose();
  ConstantSpeed c;
  for (Eigen::Index j = 0; j < g.dy.cols(); ++j) {
    if (std::isfinite(lim.vmax(j)) && v(j) > 0.0) {
      c.lambda = std::min(c.lambda, lim.vmax(j) / v(j));
      c.lambda_everywhere = std::min(c.lambda_everywhere, lim.vmax(j) / v(j));
    }
    if (lim.amax.size() && std::isfinite(lim.amax(j))) {
      if (a_mid(j) > 0.0) c.lambda = std::min(c.lambda, std::sqrt(lim.amax(j) / a_mid(j)));
      if (a_all(j) > 0.0) c.lambda_everywhere = std::min(c.lambda_everywhere, std::sqrt(lim.amax(j) / a_all(j)));
    }
  }
  for (Eigen::Index j = 0; j < g.dy.cols(); ++j) {
    if (std::isfinite(lim.vmax(j))) c.ratio_everywhere = std::max(c.ratio_everywhere, c.lambda * v(j) / lim.vmax(j));
    if (lim.amax.size() && std::isfinite(lim.amax(j)))
      c.ratio_everywhere = std::max(c.ratio_everywhere, c.lambda * c.lambda * a_all(j) / lim.amax(j));
  }
  return c;
}

ExperimentOutput RunProfiles(const ParamSet& p, const std::vector<DemoItem>& data, int jobs) {
  const std::vector<double>& levels = p.FloatList("profile.levels");
  if (levels.empty()) throw InputError("config: profile.levels is empty (give fractions of the peak, e.g. [0.9, 0.7, 0.5])");
  for (const double l : levels)
    if (!(l > 0.0 && l <= 1.0))
      throw InputError("config: profile.levels: " + Num(l) + " is not in (0, 1] (a fraction of each DOF's peak)");
  SpeedProfileOptions so;
  const long long n = p.Int("profile.intervals"), c = p.Int("profile.check_subdivisions");
  if (n < 2 || n > 1000000) throw InputError("config: profile.intervals = " + std::to_string(n) + " is not in [2, 1e6]");
  if (c < 1 || c > 1000) throw InputError("config: profile.check_subdivisions = " + std::to_string(c) + " is not in [1, 1000]");
  so.intervals = static_cast<int>(n);
  so.check_subdivisions = static_cast<int>(c);
  if (!FromString(p.Str("profile.check_geometry"), &so.check_geometry))
    throw InputError("config: profile.check_geometry: '" + p.Str("profile.check_geometry") + "' (valid: rollout, interpolated)");
  const double figure_level = p.Float("profile.figure_level");
  if (std::find(levels.begin(), levels.end(), figure_level) == levels.end())
    throw InputError("config: profile.figure_level = " + Num(figure_level) + " is not one of profile.levels");
  const bool check = p.Bool("profile.cvode_check");
  ProfileVerifyOptions verify;  // CVODE rtol 1e-12, tolerance 1e-6 (profile_verify.hpp)
  const long long spi = p.Int("profile.check_samples_per_interval"), cap = p.Int("profile.max_refinements");
  if (spi < 1 || spi > 1000)
    throw InputError("config: profile.check_samples_per_interval = " + std::to_string(spi) + " is not in [1, 1000]");
  if (cap < 0 || cap > 10) throw InputError("config: profile.max_refinements = " + std::to_string(cap) + " is not in [0, 10]");
  verify.execution.samples_per_interval = static_cast<int>(spi);
  verify.max_refinements = static_cast<int>(cap);
  const std::vector<ModelId> models = SelectedModels(p);
  if (models.size() != 1)
    throw InputError("config: experiment.models: the profile kind plans for one model (e.g. [\"rdmp_two\"]), got " +
                     std::to_string(models.size()));
  const ModelId id = models[0];
  ExperimentOutput out;
  // The figure's demonstration: the first whose name contains profile.figure_demo.
  const std::string& want = p.Str("profile.figure_demo");
  int figure = 0;
  for (size_t i = 0; i < data.size(); ++i)
    if (data[i].name.find(want) != std::string::npos) {
      figure = static_cast<int>(i);
      break;
    } else if (i + 1 == data.size()) {
      out.notes.push_back("profile: no demonstration matches profile.figure_demo = '" + want + "'; the figure shows " +
                          data[0].name);
    }

  // The jerk cases: the demonstrations whose names contain one of
  // profile.jerk_demos.
  JerkSettings js;
  js.level = figure_level;
  js.fraction = p.Float("profile.jerk_fraction");
  const long long jn = p.Int("profile.jerk_intervals");
  if (!(js.fraction > 0.0 && std::isfinite(js.fraction)))
    throw InputError("config: profile.jerk_fraction = " + Num(js.fraction) + ". Violated constraint: > 0 (a fraction of the peak jerk)");
  if (jn < 2 || jn > 100000) throw InputError("config: profile.jerk_intervals = " + std::to_string(jn) + " is not in [2, 1e5]");
  js.intervals = static_cast<int>(jn);
  const std::vector<std::string>& jerk_demos = p.StrList("profile.jerk_demos");
  std::vector<unsigned char> is_jerk(data.size(), 0);
  for (const std::string& want_j : jerk_demos) {
    bool found = false;
    for (size_t i = 0; i < data.size() && !found; ++i)
      if (data[i].name.find(want_j) != std::string::npos) {
        is_jerk[i] = 1;
        found = true;
      }
    if (!found) out.notes.push_back("profile: no demonstration matches profile.jerk_demos entry '" + want_j + "'");
  }

  const int N = static_cast<int>(data.size());
  std::vector<DemoResult> res(static_cast<size_t>(N));
  ParallelFor(N, jobs, [&](int i) {
    res[static_cast<size_t>(i)] = RunDemo(data[static_cast<size_t>(i)], p, id, levels, so, verify, figure_level, i == figure,
                                          check, is_jerk[static_cast<size_t>(i)] ? &js : nullptr);
  });

  Table cases, timing, checks, jerk_cases;
  cases.name = "profile";
  cases.header = {"demo", "model", "limits", "level", "direction", "max_speed", "nominal_s", "lambda_const",
                  "t_const_s", "t_profile_s", "saved_pct", "lambda_const_everywhere", "saved_everywhere_pct",
                  "const_ratio_everywhere", "peak_lambda", "velocity_binds_pct", "acceleration_binds_pct",
                  "acceleration_binds_ends_pct", "max_violation", "tightenings", "intervals", "refinements", "status"};
  // Wall-clock times: the one file of this kind whose bytes differ between runs.
  timing.name = "profile_timing";
  // plan_ms: the first plan (the grid of profile.intervals); refine_ms: the
  // plans on refined grids; execute_ms: the CVODE executions of the check.
  timing.header = {"demo", "limits", "level", "direction", "max_speed", "plan_ms", "refine_ms", "execute_ms"};
  checks.name = "profile_check";
  // first_worst: the largest ratio of the first grid's execution if it was
  // refined (nan otherwise).
  checks.header = {"demo",          "limits",     "level",       "direction",   "samples", "velocity_ratio",
                   "acceleration_ratio", "intervals", "refinements", "first_worst", "status"};
  jerk_cases.name = "profile_jerk";
  // t_accel_s: the acceleration-only plan of the same grid (PlanJerkProfile's
  // start); added_pct: the jerk limit's cost in traversal time; the ratios:
  // the largest at the planner's dense check; seconds: wall clock.
  jerk_cases.header = {"demo", "level", "jerk_fraction", "direction", "intervals", "t_accel_s", "t_jerk_s", "added_pct",
                       "velocity_ratio", "acceleration_ratio", "jerk_ratio", "kink_rests", "solves", "iterations",
                       "seconds", "status"};
  for (int i = 0; i < N; ++i) {
    const DemoResult& r = res[static_cast<size_t>(i)];
    const std::string& name = data[static_cast<size_t>(i)].name;
    for (const JerkCase& jc : r.jerk)
      jerk_cases.Add({name, Num(js.level), Num(js.fraction), ToString(kDirections[jc.dir]), std::to_string(js.intervals),
                      Num(jc.t_accel), Num(jc.t_jerk), Num(jc.added), RatioNum(jc.v), RatioNum(jc.a), RatioNum(jc.j),
                      std::to_string(jc.kink_rests), std::to_string(jc.solves), std::to_string(jc.iterations),
                      Num(jc.seconds), jc.status});
    if (!r.failure.empty()) {
      cases.Add({name, ToString(id), "", "", "", "", "nan", "nan", "nan", "nan", "nan", "nan", "nan", "nan", "nan", "nan",
                 "nan", "nan", "nan", "0", "0", "0", "failed: " + r.failure});
      continue;
    }
    for (const Case& k : r.cases) {
      const std::string level = Num(levels[static_cast<size_t>(k.level)]), dir = ToString(kDirections[k.dir]);
      const std::string cap = k.capped ? "1" : "inf";
      cases.Add({name, ToString(id), kSets[k.set], level, dir, cap, Num(k.nominal), Num(k.lambda_c), Num(k.t_const),
                 Num(k.t_profile), Num(k.saved), Num(k.lambda_all), Num(k.saved_all), Num(k.ratio_all),
                 Num(k.peak_lambda), Num(k.v_bind), Num(k.a_bind), Num(k.a_bind_ends), RatioNum(k.max_violation),
                 std::to_string(k.tightenings), std::to_string(k.intervals), std::to_string(k.refinements), k.status});
      timing.Add({name, kSets[k.set], level, dir, cap, Num(k.plan_ms), Num(k.refine_ms), Num(k.execute_ms)});
    }
    for (const Check& ch : r.checks)
      checks.Add({name, kSets[1], Num(figure_level), ToString(kDirections[ch.dir]), std::to_string(ch.samples),
                  RatioNum(ch.v), RatioNum(ch.a), std::to_string(ch.intervals), std::to_string(ch.refinements),
                  RatioNum(ch.first_worst), ch.status});
  }
  {
    const DemoResult& r = res[static_cast<size_t>(figure)];
    const Demonstration& demo = data[static_cast<size_t>(figure)].demo;
    Table tr;
    tr.name = "profile_0";
    tr.header = {"t", "lambda"};
    for (const char* kind : {"v_ratio_", "a_ratio_"})
      for (const std::string& dof : demo.dof_names) tr.header.push_back(kind + dof);
    for (Eigen::Index k = 0; k < r.trace.rows(); ++k) {
      std::vector<std::string> row;
      for (Eigen::Index q = 0; q < r.trace.cols(); ++q) row.push_back(Num(r.trace(k, q)));
      tr.Add(std::move(row));
    }
    out.notes.push_back("profile: the figure (trajectories/profile_0.csv) shows " + data[static_cast<size_t>(figure)].name +
                        ", velocity and acceleration limits at " + Num(figure_level) + ", forward, lambda free");
    out.trajectories.push_back(std::move(tr));
  }

  // Summary: per limit set, level, direction and cap, over the
  // demonstrations whose profile was planned.
  out.summary.name = "summary";
  out.summary.header = {"limits", "level", "direction", "max_speed", "demos", "not_optimal"};
  for (const char* h : {"saved_pct", "saved_everywhere_pct", "lambda_const", "acceleration_binds_pct"})
    AddStatsHeader(&out.summary.header, h);
  for (int s = 0; s < 2; ++s)
    for (size_t l = 0; l < levels.size(); ++l)
      for (int d = 0; d < 2; ++d)
        for (int c = 0; c < 2; ++c) {
          std::vector<double> saved, saved_all, lc, ab;
          int demos = 0, bad = 0;
          for (const DemoResult& r : res)
            for (const Case& k : r.cases) {
              if (k.set != s || k.level != static_cast<int>(l) || k.dir != d || k.capped != c) continue;
              ++demos;
              bad += k.status != "optimal";
              saved.push_back(k.saved);
              saved_all.push_back(k.saved_all);
              lc.push_back(k.lambda_c);
              ab.push_back(k.a_bind);
            }
          std::vector<std::string> row = {kSets[s], Num(levels[l]), ToString(kDirections[d]), c ? "1" : "inf",
                                          std::to_string(demos), std::to_string(bad)};
          for (auto* v : {&saved, &saved_all, &lc, &ab}) AddStatsCells(&row, Summarise(std::move(*v)));
          out.summary.Add(std::move(row));
        }
  out.metrics.push_back(std::move(cases));
  out.metrics.push_back(std::move(checks));
  out.metrics.push_back(std::move(timing));
  if (!jerk_demos.empty()) out.metrics.push_back(std::move(jerk_cases));
  return out;
}

}  // namespace revdmp
