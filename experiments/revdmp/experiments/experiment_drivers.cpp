// The experiment drivers: accuracy, generalisation, reversibility,
// perturbation, speed and the paper's Fig. 1-2. Definitions of every metric
// in experiment.hpp; the recovery driver is in contact_sim.cpp.
#include <algorithm>
#include <cmath>
#include <numeric>

#include "revdmp/experiments/experiment_internal.hpp"
#include "revdmp/workflow/metrics.hpp"
#include "revdmp/error.hpp"

namespace revdmp {

namespace {

bool Has(const std::vector<ModelId>& v, ModelId m) { return std::find(v.begin(), v.end(), m) != v.end(); }

bool RunsForward(ModelId m) { return m->forward; }
bool RunsBackward(ModelId m) { return m->reversal != Reversal::kNone; }

int Samples(const ParamSet& p) { return static_cast<int>(p.Int("rollout.samples")); }

double Fraction(const ParamSet& p, const std::string& key, double lo, double hi, bool lo_open = true) {
  const double v = p.Float(key);
  const bool ok = (lo_open ? v > lo : v >= lo) && v <= hi && std::isfinite(v);
  if (!ok)
    throw InputError("config: " + key + " = " + Num(v) + ". Violated constraint: " + Num(lo) + (lo_open ? " < " : " <= ") + key +
                     " <= " + Num(hi));
  return v;
}

std::vector<double> Fractions(const ParamSet& p, const std::string& key, double lo, double hi) {
  const std::vector<double>& v = p.FloatList(key);
  if (v.empty()) throw InputError("config: " + key + " is empty");
  for (double x : v)
    if (!(x > lo && x <= hi)) throw InputError("config: " + key + " has " + Num(x) + ". Violated constraint: " + Num(lo) + " < value <= " + Num(hi));
  return v;
}

// Worst DOF of |a - b| / range, as a fraction.
double WorstRel(const Eigen::RowVectorXd& a, const Eigen::RowVectorXd& b, const Eigen::VectorXd& r) {
  double w = 0.0;
  for (Eigen::Index j = 0; j < r.size(); ++j) {
    const double d = std::abs(a(j) - b(j)) / r(j);
    if (std::isnan(d)) return INFINITY;
    w = std::max(w, d);
  }
  return w;
}

// Largest distance (per DOF, in ranges) outside the box [lo, hi].
double OutsideBox(const Eigen::MatrixXd& y, Eigen::Index rows, const Eigen::VectorXd& lo, const Eigen::VectorXd& hi,
                  const Eigen::VectorXd& r) {
  double w = 0.0;
  for (Eigen::Index k = 0; k < rows; ++k)
    for (Eigen::Index j = 0; j < y.cols(); ++j) {
      const double v = y(k, j);
      if (std::isnan(v)) return INFINITY;
      w = std::max(w, std::max(lo(j) - v, v - hi(j)) / r(j));
    }
  return w;
}

// Subsampled rows (at most `max_rows`, always the last) for trajectory files.
std::vector<Eigen::Index> RowsToSave(Eigen::Index n, Eigen::Index max_rows = 500) {
  std::vector<Eigen::Index> rows;
  const Eigen::Index stride = std::max<Eigen::Index>(1, (n + max_rows - 1) / max_rows);
  for (Eigen::Index k = 0; k < n; k += stride) rows.push_back(k);
  if (!rows.empty() && rows.back() != n - 1 && n > 0) rows.push_back(n - 1);
  return rows;
}

void AddPath(Table* t, const std::vector<std::string>& lead, const Eigen::VectorXd& time, const Eigen::MatrixXd& y,
             Eigen::Index rows) {
  for (Eigen::Index k : RowsToSave(rows)) {
    std::vector<std::string> r = lead;
    r.push_back(Num(time(k)));
    for (Eigen::Index j = 0; j < y.cols(); ++j) r.push_back(Num(y(k, j)));
    t->Add(std::move(r));
  }
}

Table PathTable(const std::string& name, const std::vector<std::string>& lead, const Demonstration& demo) {
  Table t;
  t.name = name;
  t.header = lead;
  t.header.push_back("t");
  for (const auto& n : demo.dof_names) t.header.push_back(n);
  return t;
}

Eigen::VectorXd Grid(int n, double dt) {
  Eigen::VectorXd t(n + 1);
  for (int k = 0; k <= n; ++k) t(k) = dt * k;
  return t;
}

// Short model status: "ok" or the failure.
std::string Status(const std::string& failure) { return failure.empty() ? "ok" : failure; }

int SavedTrajectories(const ParamSet& p) { return static_cast<int>(std::min<long long>(p.Int("experiment.trajectories"), 1000)); }

}  // namespace

// ---------------------------------------------------------------------------
// Accuracy

ExperimentOutput RunAccuracy(const ParamSet& p, const std::vector<DemoItem>& data, int jobs) {
  const std::vector<ModelId> models = SelectedModels(p);
  const RolloutOptions integ = RolloutOptionsFrom(p);
  const int n_traj = SavedTrajectories(p);
  const int N = static_cast<int>(data.size());
  std::vector<std::vector<std::vector<std::string>>> rows(static_cast<size_t>(N));
  // per (model, direction) per demo: worst-DOF rmse, max, end (nan if not run)
  struct Worst { double rmse = NAN, max = NAN, end = NAN; bool failed = false; bool run = false; };
  std::vector<std::vector<Worst>> worst(static_cast<size_t>(N), std::vector<Worst>(models.size() * 2));
  std::vector<Table> traj(static_cast<size_t>(std::min(N, n_traj)));

  ParallelFor(N, jobs, [&](int i) {
    const DemoItem& item = data[static_cast<size_t>(i)];
    const Demonstration& demo = item.demo;
    const ModelSet set = ModelSet::Learn(demo, p, models);
    const Demonstration rev = TimeReversed(demo);
    const bool save = i < n_traj;
    if (save) {
      traj[static_cast<size_t>(i)] = PathTable("accuracy_" + std::to_string(i), {"demo", "model", "direction"}, demo);
      AddPath(&traj[static_cast<size_t>(i)], {item.name, "demonstration", "forward"}, demo.t.array() - demo.t(0), demo.y,
              demo.samples());
    }
    for (size_t mi = 0; mi < models.size(); ++mi) {
      const ModelId m = models[mi];
      for (int dir = 0; dir < 2; ++dir) {
        const bool forward = dir == 0;
        if (forward ? !RunsForward(m) : !RunsBackward(m)) continue;
        const Demonstration& ref = forward ? demo : rev;
        std::string failure;
        std::vector<DofErrors> errs;
        PlanResult r;
        try {
          std::unique_ptr<MovementSystem> sys = (!forward && m->reversal == Reversal::kPair) ? set.BackwardPrimitive(m) : set.Forward(m);
          Eigen::VectorXd x0(sys->state_size());
          double lambda = 1.0;
          if (forward || m->reversal == Reversal::kPair) {
            sys->InitialState(x0);
          } else {
            sys->FinalState(x0);  // at rest at the goal, then lambda = -1
            lambda = -1.0;
          }
          r = RunPlan(*sys, x0, lambda, {}, ref.t.array() - ref.t(0), integ);
          failure = r.failure;
          if (r.ok()) errs = CompareToDemonstration(ref, r.y);
        } catch (const NumericalError& e) {
          failure = e.what();
        }
        const Eigen::VectorXd range = Ranges(demo);
        Worst& w = worst[static_cast<size_t>(i)][mi * 2 + static_cast<size_t>(dir)];
        w.run = true;
        w.failed = !failure.empty();
        w.rmse = w.max = w.end = failure.empty() ? 0.0 : INFINITY;
        for (int j = 0; j < demo.dofs(); ++j) {
          std::vector<std::string> row = {item.name, ToString(m), forward ? "forward" : "backward",
                                          demo.dof_names[static_cast<size_t>(j)], Num(range(j))};
          if (failure.empty()) {
            const DofErrors& e = errs[static_cast<size_t>(j)];
            row.insert(row.end(), {Num(e.rmse_pct()), Num(e.max_pct()), Num(e.end_pct())});
            w.rmse = std::max(w.rmse, e.rmse_pct());
            w.max = std::max(w.max, e.max_pct());
            w.end = std::max(w.end, e.end_pct());
          } else {
            row.insert(row.end(), {"inf", "inf", "inf"});
          }
          row.push_back(Status(failure));
          rows[static_cast<size_t>(i)].push_back(std::move(row));
        }
        if (save && r.valid > 0)
          AddPath(&traj[static_cast<size_t>(i)], {item.name, ToString(m), forward ? "forward" : "backward"}, r.t, r.y, r.valid);
      }
    }
  });

  ExperimentOutput out;
  Table t;
  t.name = "accuracy";
  t.header = {"demo", "model", "direction", "dof", "range", "rmse_pct", "max_pct", "end_pct", "status"};
  for (auto& per : rows)
    for (auto& r : per) t.Add(std::move(r));
  out.metrics.push_back(std::move(t));
  out.summary.name = "summary";
  out.summary.header = {"model", "direction", "demos", "failed"};
  AddStatsHeader(&out.summary.header, "rmse_pct");
  AddStatsHeader(&out.summary.header, "max_pct");
  AddStatsHeader(&out.summary.header, "end_pct");
  for (size_t mi = 0; mi < models.size(); ++mi) {
    for (int dir = 0; dir < 2; ++dir) {
      std::vector<double> a, b, c;
      int failed = 0;
      for (int i = 0; i < N; ++i) {
        const Worst& w = worst[static_cast<size_t>(i)][mi * 2 + static_cast<size_t>(dir)];
        if (!w.run) continue;
        a.push_back(w.rmse);
        b.push_back(w.max);
        c.push_back(w.end);
        failed += w.failed;
      }
      if (a.empty()) continue;
      std::vector<std::string> row = {ToString(models[mi]), dir == 0 ? "forward" : "backward", std::to_string(a.size()),
                                      std::to_string(failed)};
      AddStatsCells(&row, Summarise(a));
      AddStatsCells(&row, Summarise(b));
      AddStatsCells(&row, Summarise(c));
      out.summary.Add(std::move(row));
    }
  }
  for (auto& tt : traj) out.trajectories.push_back(std::move(tt));
  return out;
}

// ---------------------------------------------------------------------------
// Goal generalisation

namespace {

struct GoalSpec {
  std::string kind;  // ring / scale
  double size = 0.0;
  int index = 0;
  Eigen::VectorXd goal;
};

std::vector<Eigen::VectorXd> RingDirections(int D, int ring_points) {
  std::vector<Eigen::VectorXd> dirs;
  if (D == 1) {
    dirs.push_back(Eigen::VectorXd::Constant(1, 1.0));
    dirs.push_back(Eigen::VectorXd::Constant(1, -1.0));
  } else if (D == 2) {
    for (int k = 0; k < ring_points; ++k) {
      const double a = 2.0 * M_PI * k / ring_points;
      Eigen::VectorXd u(2);
      u << std::cos(a), std::sin(a);
      dirs.push_back(u);
    }
  } else {
    for (int j = 0; j < D; ++j)
      for (double s : {1.0, -1.0}) {
        Eigen::VectorXd u = Eigen::VectorXd::Zero(D);
        u(j) = s;
        dirs.push_back(u);
      }
    for (int c = 0; c < 8; ++c) {
      Eigen::VectorXd u = Eigen::VectorXd::Zero(D);
      for (int j = 0; j < 3; ++j) u(j) = ((c >> j) & 1 ? -1.0 : 1.0) / std::sqrt(3.0);
      dirs.push_back(u);
    }
  }
  return dirs;
}

std::vector<GoalSpec> Goals(const ParamSet& p, const Demonstration& demo) {
  const Eigen::VectorXd r = Ranges(demo);
  const Eigen::VectorXd y0 = demo.y.row(0).transpose(), g = demo.y.row(demo.samples() - 1).transpose();
  const long long rp = p.Int("generalisation.ring_points");
  if (rp < 1 || rp > 1000) throw InputError("config: generalisation.ring_points = " + std::to_string(rp) + ". Violated constraint: 1 <= ring_points <= 1000");
  std::vector<GoalSpec> goals;
  for (double radius : p.FloatList("generalisation.ring_radii")) {
    if (!(radius > 0.0) || !std::isfinite(radius)) throw InputError("config: generalisation.ring_radii must be > 0");
    int k = 0;
    for (const auto& u : RingDirections(demo.dofs(), static_cast<int>(rp)))
      goals.push_back({"ring", radius, k++, g + radius * r.cwiseProduct(u)});
  }
  int k = 0;
  for (double s : p.FloatList("generalisation.amplitude_scales")) {
    if (!std::isfinite(s)) throw InputError("config: generalisation.amplitude_scales must be finite");
    goals.push_back({"scale", s, k++, y0 + s * (g - y0)});
  }
  if (goals.empty()) throw InputError("config: generalisation.ring_radii and amplitude_scales are both empty");
  return goals;
}

double MinJerk(double u) {
  u = std::min(1.0, std::max(0.0, u));
  return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
}

// The affinely transformed demonstration for goal g': y0 + S (y - y0) for
// spatially scaled DOFs; degenerate DOFs (amplitude.hpp) translated and
// carried to the new goal along a minimum-jerk transition in t / T.
Eigen::MatrixXd Reference(const Demonstration& demo, const Eigen::VectorXd& goal) {
  const int K = demo.samples(), D = demo.dofs();
  const double T = demo.duration();
  const Eigen::VectorXd r = Ranges(demo);
  Eigen::MatrixXd ref(K, D);
  const AmplitudeOptions ao;
  for (int j = 0; j < D; ++j) {
    const double y0 = demo.y(0, j), g = demo.y(K - 1, j);
    const DofAmplitude a = MakeDofAmplitude(y0, g, r(j), ao, demo.dof_names[static_cast<size_t>(j)]);
    const DofMap m = MakeDofMap(a, y0, goal(j), ao.min_scale);
    for (int k = 0; k < K; ++k)
      ref(k, j) = y0 + m.S * (demo.y(k, j) - y0) + m.delta * MinJerk((demo.t(k) - demo.t(0)) / T);
  }
  return ref;
}

double PeakSpeed(const Eigen::VectorXd& t, const Eigen::MatrixXd& y) {
  const Eigen::MatrixXd v = FiniteDifferenceVelocities(t, y);
  return v.rowwise().norm().maxCoeff();
}

}  // namespace

ExperimentOutput RunGeneralisation(const ParamSet& p, const std::vector<DemoItem>& data, int jobs) {
  std::vector<ModelId> models;
  for (ModelId m : SelectedModels(p))
    if (RunsForward(m)) models.push_back(m);
  ExperimentOutput out;
  if (models.empty()) throw InputError("config: generalisation needs one of dmp, rdmp_single, rdmp_two, sd in experiment.models");
  const RolloutOptions integ = RolloutOptionsFrom(p);
  const double settle = p.Float("generalisation.settle");
  if (!(settle >= 0.0) || !std::isfinite(settle)) throw InputError("config: generalisation.settle must be >= 0");
  const int n_traj = SavedTrajectories(p);
  const int N = static_cast<int>(data.size());
  struct Res { std::string kind; double size; double end, end_T, dev, over, speed; bool failed; };
  std::vector<std::vector<std::vector<std::string>>> rows(static_cast<size_t>(N));
  std::vector<std::vector<std::vector<Res>>> res(static_cast<size_t>(N), std::vector<std::vector<Res>>(models.size()));
  std::vector<Table> traj(static_cast<size_t>(std::min(N, n_traj)));
  ParallelFor(N, jobs, [&](int i) {
    const DemoItem& item = data[static_cast<size_t>(i)];
    const Demonstration& demo = item.demo;
    const ModelSet set = ModelSet::Learn(demo, p, models);
    const std::vector<GoalSpec> goals = Goals(p, demo);
    const Eigen::VectorXd r = Ranges(demo);
    const int K = demo.samples();
    const double T = demo.duration();
    const int n_settle = settle > 0.0 ? 50 : 0;
    Eigen::VectorXd times(K + n_settle);
    times.head(K) = demo.t.array() - demo.t(0);
    for (int s = 1; s <= n_settle; ++s) times(K - 1 + s) = T + settle * T * s / n_settle;
    const bool save = i < n_traj;
    if (save) traj[static_cast<size_t>(i)] = PathTable("generalisation_" + std::to_string(i), {"demo", "model", "goal"}, demo);
    // Goals saved for plots: the outer ring's first quarter points and the scales.
    auto saved_goal = [&](const GoalSpec& g) {
      return g.kind == "scale" || (g.kind == "ring" && g.size == p.FloatList("generalisation.ring_radii").back() && g.index % 2 == 0);
    };
    for (const GoalSpec& g : goals) {
      const Eigen::MatrixXd ref = Reference(demo, g.goal);
      const std::string label = g.kind + Num(g.size) + "#" + std::to_string(g.index);
      if (save && saved_goal(g)) AddPath(&traj[static_cast<size_t>(i)], {item.name, "reference", label}, times.head(K), ref, K);
      Eigen::VectorXd lo = ref.colwise().minCoeff().transpose(), hi = ref.colwise().maxCoeff().transpose();
      const double ref_speed = PeakSpeed(times.head(K), ref);
      for (size_t mi = 0; mi < models.size(); ++mi) {
        const ModelId m = models[mi];
        std::string failure;
        PlanResult pr;
        try {
          auto sys = set.Forward(m);
          sys->SetStart(demo.y.row(0).transpose());
          sys->SetGoal(g.goal);
          Eigen::VectorXd x0(sys->state_size());
          sys->InitialState(x0);
          pr = RunPlan(*sys, x0, 1.0, {}, times, integ);
          failure = pr.failure;
        } catch (const NumericalError& e) {
          failure = e.what();
        }
        Res rr{g.kind, g.size, INFINITY, INFINITY, INFINITY, INFINITY, INFINITY, !failure.empty()};
        if (failure.empty()) {
          const Eigen::Index last = times.size() - 1;
          rr.end = 100.0 * WorstRel(pr.y.row(last), g.goal.transpose(), r);
          rr.end_T = 100.0 * WorstRel(pr.y.row(K - 1), g.goal.transpose(), r);
          double dev = 0.0;
          for (int k = 0; k < K; ++k) dev = std::max(dev, WorstRel(pr.y.row(k), ref.row(k), r));
          rr.dev = 100.0 * dev;
          rr.over = 100.0 * OutsideBox(pr.y, pr.y.rows(), lo, hi, r);
          rr.speed = ref_speed > 0.0 ? PeakSpeed(times.head(K), pr.y.topRows(K)) / ref_speed : NAN;
        }
        res[static_cast<size_t>(i)][mi].push_back(rr);
        rows[static_cast<size_t>(i)].push_back({item.name, ToString(m), g.kind, Num(g.size), std::to_string(g.index),
                                                Num(rr.end), Num(rr.end_T), Num(rr.dev), Num(rr.over), Num(rr.speed),
                                                Status(failure)});
        if (save && saved_goal(g) && pr.valid > 0)
          AddPath(&traj[static_cast<size_t>(i)], {item.name, ToString(m), label}, pr.t, pr.y, pr.valid);
      }
    }
  });
  Table t;
  t.name = "generalisation";
  t.header = {"demo", "model", "goal_kind", "goal_size", "goal_index", "end_pct", "end_at_T_pct", "deviation_pct",
              "overshoot_pct", "peak_speed_ratio", "status"};
  for (auto& per : rows)
    for (auto& r : per) t.Add(std::move(r));
  out.metrics.push_back(std::move(t));
  out.summary.name = "summary";
  out.summary.header = {"model", "goal_kind", "goal_size", "runs", "failed"};
  for (const char* s : {"end_pct", "deviation_pct", "overshoot_pct", "peak_speed_ratio"}) AddStatsHeader(&out.summary.header, s);
  const std::vector<GoalSpec> kinds = data.empty() ? std::vector<GoalSpec>{} : Goals(p, data[0].demo);
  for (size_t mi = 0; mi < models.size(); ++mi) {
    std::vector<std::pair<std::string, double>> groups;
    for (const auto& g : kinds)
      if (std::find(groups.begin(), groups.end(), std::make_pair(g.kind, g.size)) == groups.end()) groups.emplace_back(g.kind, g.size);
    for (const auto& [kind, size] : groups) {
      std::vector<double> e, d, o, s;
      int failed = 0;
      for (int i = 0; i < N; ++i)
        for (const Res& rr : res[static_cast<size_t>(i)][mi]) {
          if (rr.kind != kind || rr.size != size) continue;
          e.push_back(rr.end);
          d.push_back(rr.dev);
          o.push_back(rr.over);
          s.push_back(rr.speed);
          failed += rr.failed;
        }
      std::vector<std::string> row = {ToString(models[mi]), kind, Num(size), std::to_string(e.size()), std::to_string(failed)};
      AddStatsCells(&row, Summarise(e));
      AddStatsCells(&row, Summarise(d));
      AddStatsCells(&row, Summarise(o));
      AddStatsCells(&row, Summarise(s));
      out.summary.Add(std::move(row));
    }
  }
  for (auto& tt : traj) out.trajectories.push_back(std::move(tt));
  return out;
}

// ---------------------------------------------------------------------------
// Reversibility

ExperimentOutput RunReversibility(const ParamSet& p, const std::vector<DemoItem>& data, int jobs) {
  std::vector<ModelId> models;
  for (ModelId m : SelectedModels(p))
    if (RunsBackward(m)) models.push_back(m);
  if (models.empty()) throw InputError("config: reversibility needs one of dmp_naive, dmp_pair, rdmp_single, rdmp_two, sd");
  const RolloutOptions integ = RolloutOptionsFrom(p);
  const std::vector<double> fractions = Fractions(p, "reversibility.fractions", 0.0, 1.0);
  const int n = Samples(p);
  const int n_traj = SavedTrajectories(p);
  const int N = static_cast<int>(data.size());
  struct Res { double retrace, timed, back, excursion; bool failed; };
  std::vector<std::vector<std::vector<std::string>>> rows(static_cast<size_t>(N));
  std::vector<std::vector<std::vector<Res>>> res(static_cast<size_t>(N),
                                                 std::vector<std::vector<Res>>(models.size(), std::vector<Res>(fractions.size())));
  std::vector<Table> traj(static_cast<size_t>(std::min(N, n_traj)));
  ParallelFor(N, jobs, [&](int i) {
    const DemoItem& item = data[static_cast<size_t>(i)];
    const Demonstration& demo = item.demo;
    const ModelSet set = ModelSet::Learn(demo, p, models);
    const Eigen::VectorXd r = Ranges(demo);
    const Eigen::VectorXd lo = demo.y.colwise().minCoeff().transpose(), hi = demo.y.colwise().maxCoeff().transpose();
    const double T = demo.duration(), dt = T / n;
    const bool save = i < n_traj;
    if (save) traj[static_cast<size_t>(i)] = PathTable("reversibility_" + std::to_string(i), {"demo", "model", "fraction"}, demo);
    if (save)
      AddPath(&traj[static_cast<size_t>(i)], {item.name, "demonstration", "1"}, demo.t.array() - demo.t(0), demo.y, demo.samples());
    for (size_t mi = 0; mi < models.size(); ++mi) {
      const ModelId m = models[mi];
      for (size_t fi = 0; fi < fractions.size(); ++fi) {
        const int n_fwd = std::max(1, static_cast<int>(std::lround(fractions[fi] * n)));
        const int n_back = m->reversal == Reversal::kPair ? n : n_fwd;  // the second primitive always plays the whole way back
        const PlanResult pr = RunForwardThenBack(set, m, demo, n_fwd, n_back, dt, integ);
        const Eigen::Index valid = pr.valid;
        // Geometric retrace: each backward sample's distance (in ranges) to the nearest forward sample.
        double geo = 0.0, timed = 0.0;
        const Eigen::Index last_back = std::min<Eigen::Index>(valid, n_fwd + n_back + 1);
        for (Eigen::Index b = n_fwd; b < last_back; ++b) {
          double best = INFINITY;
          for (Eigen::Index k = 0; k <= n_fwd; ++k) {
            double d2 = 0.0;
            for (Eigen::Index j = 0; j < r.size(); ++j) {
              const double d = (pr.y(b, j) - pr.y(k, j)) / r(j);
              d2 += d * d;
            }
            best = std::min(best, d2);
          }
          geo = std::max(geo, std::sqrt(best));
          if (std::isnan(best)) geo = INFINITY;
        }
        for (Eigen::Index s = 0; s <= std::min(n_fwd, n_back) && n_fwd + s < valid; ++s)
          timed = std::max(timed, WorstRel(pr.y.row(n_fwd + s), pr.y.row(n_fwd - s), r));
        Res rr{100.0 * geo, 100.0 * timed, INFINITY, 100.0 * OutsideBox(pr.y, valid, lo, hi, r), !pr.ok()};
        double t_fail = NAN;
        if (pr.ok()) {
          rr.back = 100.0 * WorstRel(pr.y.row(n_fwd + n_back), demo.y.row(0), r);
        } else {
          rr.retrace = rr.timed = INFINITY;  // it never came back
          t_fail = valid > 0 ? pr.t(valid - 1) / T : 0.0;
        }
        res[static_cast<size_t>(i)][mi][fi] = rr;
        rows[static_cast<size_t>(i)].push_back({item.name, ToString(m), Num(fractions[fi]), Num(rr.retrace), Num(rr.timed),
                                                Num(rr.back), Num(rr.excursion), Num(t_fail), Status(pr.failure)});
        if (save && valid > 0 && (fractions[fi] == 0.5 || fractions[fi] == 1.0))
          AddPath(&traj[static_cast<size_t>(i)], {item.name, ToString(m), Num(fractions[fi])}, pr.t, pr.y, valid);
      }
    }
  });
  ExperimentOutput out;
  Table t;
  t.name = "reversibility";
  t.header = {"demo", "model", "fraction", "retrace_pct", "retrace_timed_pct", "back_to_start_pct", "excursion_pct",
              "failed_at_T", "status"};
  for (auto& per : rows)
    for (auto& rr : per) t.Add(std::move(rr));
  out.metrics.push_back(std::move(t));
  out.summary.name = "summary";
  out.summary.header = {"model", "fraction", "runs", "failed"};
  for (const char* s : {"retrace_pct", "retrace_timed_pct", "back_to_start_pct"}) AddStatsHeader(&out.summary.header, s);
  for (size_t mi = 0; mi < models.size(); ++mi)
    for (size_t fi = 0; fi < fractions.size(); ++fi) {
      std::vector<double> a, b, c;
      int failed = 0;
      for (int i = 0; i < N; ++i) {
        const Res& rr = res[static_cast<size_t>(i)][mi][fi];
        a.push_back(rr.retrace);
        b.push_back(rr.timed);
        c.push_back(rr.back);
        failed += rr.failed;
      }
      std::vector<std::string> row = {ToString(models[mi]), Num(fractions[fi]), std::to_string(N), std::to_string(failed)};
      AddStatsCells(&row, Summarise(a));
      AddStatsCells(&row, Summarise(b));
      AddStatsCells(&row, Summarise(c));
      out.summary.Add(std::move(row));
    }
  for (auto& tt : traj) out.trajectories.push_back(std::move(tt));
  return out;
}

// ---------------------------------------------------------------------------
// Perturbation

ExperimentOutput RunPerturbation(const ParamSet& p, const std::vector<DemoItem>& data, int jobs) {
  const std::vector<ModelId> models = SelectedModels(p);
  const RolloutOptions integ = RolloutOptionsFrom(p);
  const double push = Fraction(p, "perturbation.push", 0.0, 10.0);
  const double at = Fraction(p, "perturbation.at", 0.0, 1.0, false);
  const double thr = Fraction(p, "perturbation.threshold", 0.0, 1.0);
  const double window = Fraction(p, "perturbation.window", at, 100.0);
  const int n = Samples(p);
  const int n_traj = SavedTrajectories(p);
  const int N = static_cast<int>(data.size());
  struct Res { ModelId m; bool forward; double recovery, peak, rms, end; bool failed; };
  std::vector<std::vector<std::vector<std::string>>> rows(static_cast<size_t>(N));
  std::vector<std::vector<Res>> res(static_cast<size_t>(N));
  std::vector<Table> traj(static_cast<size_t>(std::min(N, n_traj)));
  ParallelFor(N, jobs, [&](int i) {
    const DemoItem& item = data[static_cast<size_t>(i)];
    const Demonstration& demo = item.demo;
    const ModelSet set = ModelSet::Learn(demo, p, models);
    const Eigen::VectorXd r = Ranges(demo);
    const double T = demo.duration(), dt = T / n;
    const int n_win = static_cast<int>(std::lround(window * n));
    const int k_push = static_cast<int>(std::lround(at * n));
    PlanEvent kick;
    kick.t = dt * k_push;
    kick.push = push * r;
    const bool save = i < n_traj;
    if (save) traj[static_cast<size_t>(i)] = PathTable("perturbation_" + std::to_string(i), {"demo", "model", "phase", "run"}, demo);
    for (const ModelId& m : models) {
      for (int phase = 0; phase < 2; ++phase) {
        const bool forward = phase == 0;
        if (forward ? !RunsForward(m) : !RunsBackward(m)) continue;
        PlanResult ref, pushed;
        int offset = 0;  // row of the start of the pushed part
        if (forward) {
          try {
            auto sys = set.Forward(m);
            Eigen::VectorXd x0(sys->state_size());
            sys->InitialState(x0);
            ref = RunPlan(*sys, x0, 1.0, {}, Grid(n_win, dt), integ);
            pushed = RunPlan(*sys, x0, 1.0, {kick}, Grid(n_win, dt), integ);
          } catch (const NumericalError& e) {
            ref.failure = pushed.failure = e.what();
          }
        } else {
          ref = RunForwardThenBack(set, m, demo, n, n_win, dt, integ);
          pushed = RunForwardThenBack(set, m, demo, n, n_win, dt, integ, {}, kick);
          offset = n;
        }
        Res rr{m, forward, INFINITY, INFINITY, INFINITY, INFINITY, !(ref.ok() && pushed.ok())};
        std::string status = ref.ok() ? (pushed.ok() ? "ok" : "pushed run failed: " + pushed.failure)
                                      : "unpushed run failed: " + ref.failure;
        if (!rr.failed) {
          const int k0 = offset + k_push, k1 = offset + n_win;
          std::vector<double> d;
          for (int k = k0; k <= k1; ++k) d.push_back(WorstRel(pushed.y.row(k), ref.y.row(k), r));
          rr.peak = 100.0 * *std::max_element(d.begin(), d.end());
          double s2 = 0.0;
          for (double v : d) s2 += v * v;
          rr.rms = 100.0 * std::sqrt(s2 / static_cast<double>(d.size()));
          rr.end = 100.0 * d.back();
          if (d.back() < thr) {
            int k = static_cast<int>(d.size()) - 1;
            while (k > 0 && d[static_cast<size_t>(k - 1)] < thr) --k;
            rr.recovery = dt * k / T;
          }
        }
        res[static_cast<size_t>(i)].push_back(rr);
        rows[static_cast<size_t>(i)].push_back({item.name, ToString(m), forward ? "forward" : "backward", Num(rr.recovery),
                                                Num(rr.peak), Num(rr.rms), Num(rr.end), status});
        if (save) {
          const std::string ph = forward ? "forward" : "backward";
          if (ref.valid > 0) AddPath(&traj[static_cast<size_t>(i)], {item.name, ToString(m), ph, "unpushed"}, ref.t, ref.y, ref.valid);
          if (pushed.valid > 0) AddPath(&traj[static_cast<size_t>(i)], {item.name, ToString(m), ph, "pushed"}, pushed.t, pushed.y, pushed.valid);
        }
      }
    }
  });
  ExperimentOutput out;
  Table t;
  t.name = "perturbation";
  t.header = {"demo", "model", "phase", "recovery_T", "peak_deviation_pct", "rms_deviation_pct", "end_deviation_pct", "status"};
  for (auto& per : rows)
    for (auto& rr : per) t.Add(std::move(rr));
  out.metrics.push_back(std::move(t));
  out.summary.name = "summary";
  out.summary.header = {"model", "phase", "runs", "failed", "not_recovered"};
  for (const char* s : {"recovery_T", "peak_deviation_pct", "rms_deviation_pct", "end_deviation_pct"}) AddStatsHeader(&out.summary.header, s);
  for (const ModelId& m : models)
    for (int phase = 0; phase < 2; ++phase) {
      std::vector<double> a, b, c, d;
      int failed = 0, not_rec = 0;
      for (int i = 0; i < N; ++i)
        for (const Res& rr : res[static_cast<size_t>(i)]) {
          if (rr.m != m || rr.forward != (phase == 0)) continue;
          a.push_back(rr.recovery);
          b.push_back(rr.peak);
          c.push_back(rr.rms);
          d.push_back(rr.end);
          failed += rr.failed;
          not_rec += !rr.failed && std::isinf(rr.recovery);
        }
      if (a.empty()) continue;
      std::vector<std::string> row = {ToString(m), phase == 0 ? "forward" : "backward", std::to_string(a.size()),
                                      std::to_string(failed), std::to_string(not_rec)};
      AddStatsCells(&row, Summarise(a));
      AddStatsCells(&row, Summarise(b));
      AddStatsCells(&row, Summarise(c));
      AddStatsCells(&row, Summarise(d));
      out.summary.Add(std::move(row));
    }
  for (auto& tt : traj) out.trajectories.push_back(std::move(tt));
  return out;
}

// ---------------------------------------------------------------------------
// Speed profile

namespace {

// lambda(t): 1, a smooth ramp to 0, halt, ramp to -1, backwards, ramp
// through 0 to +1, then 1 until the end. Times in seconds.
struct SpeedProfile {
  double t0, ramp, halt, reverse;
  double t_halt0() const { return t0 + ramp; }
  double t_halt1() const { return t0 + ramp + halt; }
  double t_rev1() const { return t_halt1() + ramp + reverse; }
  double t_resume() const { return t_rev1() + 2.0 * ramp; }
  // Phase time accumulated by t_resume: t0 + ramp/2 - ramp/2 - reverse + 0.
  double tau_resume() const { return t0 - reverse; }
  static double Blend(double a, double b, double s) { return a + (b - a) * 0.5 * (1.0 - std::cos(M_PI * s)); }
  double At(double t) const {
    if (t < t0) return 1.0;
    if (t < t_halt0()) return Blend(1.0, 0.0, (t - t0) / ramp);
    if (t < t_halt1()) return 0.0;
    if (t < t_halt1() + ramp) return Blend(0.0, -1.0, (t - t_halt1()) / ramp);
    if (t < t_rev1()) return -1.0;
    if (t < t_resume()) return Blend(-1.0, 1.0, (t - t_rev1()) / (2.0 * ramp));
    return 1.0;
  }
};

}  // namespace

ExperimentOutput RunSpeed(const ParamSet& p, const std::vector<DemoItem>& data, int jobs) {
  std::vector<ModelId> models;
  ExperimentOutput out;
  for (ModelId m : SelectedModels(p)) {
    if (m->reversal == Reversal::kPair) {
      out.notes.push_back("speed: " + m->name + " skipped (a pair of primitives has no continuous speed through zero)");
      continue;
    }
    ModelId mm = m;  // a forward-only strategy under lambda(t) < 0 is its model's naive reversal
    if (m->reversal == Reversal::kNone) {
      for (const Strategy& st : Strategies())
        if (st.model == m->model && st.reversal == Reversal::kSpeed && st.overrides.values() == m->overrides.values())
          mm = ModelId(st);
      if (mm->reversal == Reversal::kNone) {
        out.notes.push_back("speed: " + m->name + " skipped (no strategy runs its model backwards)");
        continue;
      }
    }
    if (!Has(models, mm)) models.push_back(mm);
  }
  if (models.empty()) throw InputError("config: speed needs one of dmp, dmp_naive, rdmp_single, rdmp_two, sd");
  const double start = Fraction(p, "speed.start", 0.0, 1.0);
  const double ramp = Fraction(p, "speed.ramp", 0.0, 10.0);
  const double halt = Fraction(p, "speed.halt", 0.0, 10.0, false);
  const double reverse = Fraction(p, "speed.reverse", 0.0, 10.0, false);
  const double h = p.Float("speed.step");
  if (!(h > 0.0) || !std::isfinite(h)) throw InputError("config: speed.step must be > 0");
  // The phase time reaches its minimum start - reverse - ramp / 2 (in T) during the backward part.
  if (reverse + 0.5 * ramp > start)
    throw InputError("config: speed.reverse + speed.ramp / 2 must not exceed speed.start (the run would go back past its start)");
  const int n_traj = SavedTrajectories(p);
  const int N = static_cast<int>(data.size());
  struct Res { double inv_max, inv_rms, drift, end; bool failed; };
  std::vector<std::vector<std::vector<std::string>>> rows(static_cast<size_t>(N));
  std::vector<std::vector<Res>> res(static_cast<size_t>(N), std::vector<Res>(models.size()));
  std::vector<Table> traj(static_cast<size_t>(std::min(N, n_traj)));
  ParallelFor(N, jobs, [&](int i) {
    const DemoItem& item = data[static_cast<size_t>(i)];
    const Demonstration& demo = item.demo;
    const ModelSet set = ModelSet::Learn(demo, p, models);
    const Eigen::VectorXd r = Ranges(demo);
    const double T = demo.duration();
    const SpeedProfile prof{start * T, ramp * T, halt * T, reverse * T};
    const double tau_end = 1.25 * T;
    const double t_end = prof.t_resume() + (tau_end - prof.tau_resume());
    const long steps = static_cast<long>(std::ceil(t_end / h));
    const long every = std::max(1L, steps / 2000);
    const bool save = i < n_traj;
    if (save) {
      traj[static_cast<size_t>(i)] = PathTable("speed_" + std::to_string(i), {"demo", "model", "run", "lambda", "tau"}, demo);
    }
    for (size_t mi = 0; mi < models.size(); ++mi) {
      const ModelId m = models[mi];
      Res rr{INFINITY, INFINITY, INFINITY, INFINITY, true};
      std::string failure;
      try {
        auto sys = set.Forward(m);
        const int D = sys->dofs();
        Eigen::VectorXd x0(sys->state_size()), y(D);
        sys->InitialState(x0);
        // Nominal run at lambda = 1, every step kept, for y_nom(tau).
        const long nom_steps = static_cast<long>(std::ceil(tau_end / h)) + 2;
        Eigen::MatrixXd nom(nom_steps + 1, D);
        FixedStepIntegrator rk(FixedStepMethod::kRk4, h);
        sys->SetSpeed(1.0);
        rk.Reset(*sys, 0.0, x0);
        sys->PositionsOf(rk.state(), y);
        nom.row(0) = y.transpose();
        for (long k = 1; k <= nom_steps; ++k) {
          if (!rk.Step(h)) throw NumericalError("nominal run: state not finite at t = " + Num(k * h));
          sys->PositionsOf(rk.state(), y);
          nom.row(k) = y.transpose();
        }
        auto nominal_at = [&](double tau, Eigen::VectorXd* out_y) {
          const double u = std::min(std::max(tau / h, 0.0), static_cast<double>(nom_steps));
          const long k = std::min(static_cast<long>(std::floor(u)), nom_steps - 1);
          const double a = u - k;
          *out_y = ((1.0 - a) * nom.row(k) + a * nom.row(k + 1)).transpose();
        };
        // The profiled run: lambda updated before every step (midpoint value).
        rk.Reset(*sys, 0.0, x0);
        double tau = 0.0, inv_max = 0.0, inv_sum = 0.0, drift = 0.0;
        long inv_n = 0;
        Eigen::VectorXd yn(D), y_halt(D);
        bool have_halt = false;
        std::vector<std::vector<std::string>> path_rows;
        for (long k = 0; k <= steps; ++k) {
          const double t = k * h;
          sys->PositionsOf(rk.state(), y);
          nominal_at(tau, &yn);
          const double e = WorstRel(y.transpose(), yn.transpose(), r);
          inv_max = std::max(inv_max, e);
          inv_sum += e * e;
          ++inv_n;
          if (t >= prof.t_halt0() && t <= prof.t_halt1()) {
            if (!have_halt) { y_halt = y; have_halt = true; }
            drift = std::max(drift, WorstRel(y.transpose(), y_halt.transpose(), r));
          }
          if (save && k % every == 0) {
            std::vector<std::string> row = {item.name, ToString(m), "profiled", Num(prof.At(t)), Num(tau), Num(t)};
            for (int j = 0; j < D; ++j) row.push_back(Num(y(j)));
            path_rows.push_back(std::move(row));
            std::vector<std::string> nrow = {item.name, ToString(m), "nominal_at_tau", Num(prof.At(t)), Num(tau), Num(t)};
            for (int j = 0; j < D; ++j) nrow.push_back(Num(yn(j)));
            path_rows.push_back(std::move(nrow));
          }
          if (k == steps) break;
          const double lambda = prof.At(t + 0.5 * h);
          sys->SetSpeed(lambda);
          if (!rk.Step(h)) {
            failure = "rk4: state not finite after a step at t = " + Num(t);
            break;
          }
          tau += lambda * h;
        }
        if (failure.empty()) {
          sys->PositionsOf(rk.state(), y);
          rr = {100.0 * inv_max, 100.0 * std::sqrt(inv_sum / inv_n), 100.0 * drift,
                100.0 * WorstRel(y.transpose(), demo.y.row(demo.samples() - 1), r), false};
        }
        if (save)
          for (auto& row : path_rows) traj[static_cast<size_t>(i)].Add(std::move(row));
      } catch (const NumericalError& e) {
        failure = e.what();
      }
      res[static_cast<size_t>(i)][mi] = rr;
      rows[static_cast<size_t>(i)].push_back({item.name, ToString(m), Num(rr.inv_max), Num(rr.inv_rms), Num(rr.drift),
                                              Num(rr.end), Status(failure)});
    }
  });
  Table t;
  t.name = "speed";
  t.header = {"demo", "model", "invariance_max_pct", "invariance_rms_pct", "halt_drift_pct", "end_pct", "status"};
  for (auto& per : rows)
    for (auto& rr : per) t.Add(std::move(rr));
  out.metrics.push_back(std::move(t));
  out.summary.name = "summary";
  out.summary.header = {"model", "runs", "failed"};
  for (const char* s : {"invariance_max_pct", "invariance_rms_pct", "halt_drift_pct", "end_pct"}) AddStatsHeader(&out.summary.header, s);
  for (size_t mi = 0; mi < models.size(); ++mi) {
    std::vector<double> a, b, c, d;
    int failed = 0;
    for (int i = 0; i < N; ++i) {
      const Res& rr = res[static_cast<size_t>(i)][mi];
      a.push_back(rr.inv_max);
      b.push_back(rr.inv_rms);
      c.push_back(rr.drift);
      d.push_back(rr.end);
      failed += rr.failed;
    }
    std::vector<std::string> row = {ToString(models[mi]), std::to_string(N), std::to_string(failed)};
    AddStatsCells(&row, Summarise(a));
    AddStatsCells(&row, Summarise(b));
    AddStatsCells(&row, Summarise(c));
    AddStatsCells(&row, Summarise(d));
    out.summary.Add(std::move(row));
  }
  for (auto& tt : traj) out.trajectories.push_back(std::move(tt));
  return out;
}

// ---------------------------------------------------------------------------
// Fig. 1 and 2: the LDE and the stabilised LDE

ExperimentOutput RunFigures(const ParamSet& p) {
  const double y0 = p.Float("figures.y0"), g = p.Float("figures.g"), t_end = p.Float("figures.t_end");
  if (!(std::abs(g - y0) > 0.0) || !std::isfinite(g) || !std::isfinite(y0))
    throw InputError("config: figures.g must differ from figures.y0");
  if (!(t_end > 0.0)) throw InputError("config: figures.t_end must be > 0");
  // A zero-weight RDMP from any demonstration from y0 to g: with the printed
  // LDE form kappa = S/|g - y0| = 1/|g - y0|; alpha_y = |g - y0| gives exactly
  // ydot = lambda (g - y)(y - y0), eq. (10), and its stabilised form (13)-(15).
  Demonstration demo;
  demo.dof_names = {"y"};
  demo.source = "figures";
  const int K = 201;
  demo.t.resize(K);
  demo.y.resize(K, 1);
  for (int k = 0; k < K; ++k) {
    demo.t(k) = static_cast<double>(k) / (K - 1);
    demo.y(k, 0) = y0 + (g - y0) * MinJerk(demo.t(k));
  }
  ExperimentOutput out;
  Table field;
  field.name = "lde_field";
  field.header = {"y", "lde_forward", "lde_backward", "slde_forward", "slde_backward"};
  Table tr = {"lde_trajectories", {"variant", "direction", "y_start", "t", "y"}, {}};
  Table esc = {"escape", {"variant", "direction", "y_start", "status", "t_end_or_failure", "t_escape_closed_form"}, {}};
  std::vector<RdmpModel> models;
  for (Stabilisation st : {Stabilisation::kRaw, Stabilisation::kStabilised}) {
    RdmpOptions o;
    o.lde_form = LdeForm::kPrinted;
    o.alpha_y = std::abs(g - y0);
    o.stabilisation = st;
    o.escape_bound = 10.0;
    RdmpModel m = LearnRdmp(demo, o);
    m.w_fwd.setZero();
    m.w_rev.setZero();
    models.push_back(std::move(m));
  }
  RdmpSystem raw(models[0]), slde(models[1]);
  Eigen::VectorXd x(2), xd(2);
  const double lo = std::min(y0, g) - 0.5 * std::abs(g - y0), hi = std::max(y0, g) + 0.5 * std::abs(g - y0);
  for (int k = 0; k <= 400; ++k) {
    const double y = lo + (hi - lo) * k / 400.0;
    x << 0.0, y;
    std::vector<std::string> row = {Num(y)};
    for (RdmpSystem* s : {&raw, &slde})
      for (double lambda : {1.0, -1.0}) {
        s->SetSpeed(lambda);
        s->Derivatives(0.0, x, xd);
        row.push_back(Num(xd(1)));
      }
    // order: lde fwd, lde bwd, slde fwd, slde bwd
    field.Add(std::move(row));
  }
  RolloutOptions integ;
  integ.cvode.rtol = 1e-10;
  integ.cvode.atol = 1e-12;
  integ.cvode.max_num_steps = 1000000;
  const int n_out = 1000;
  const Eigen::VectorXd times = Grid(n_out, t_end / n_out);
  const std::vector<double>& starts = p.FloatList("figures.starts");
  if (starts.empty()) throw InputError("config: figures.starts is empty");
  for (int v = 0; v < 2; ++v) {
    RdmpSystem& s = v == 0 ? raw : slde;
    const std::string variant = v == 0 ? "lde" : "slde";
    for (double lambda : {1.0, -1.0}) {
      for (double ys : starts) {
        Eigen::VectorXd x0(2);
        x0 << 0.0, ys;
        const PlanResult r = RunPlan(s, x0, lambda, {}, times, integ);
        for (Eigen::Index k = 0; k < r.valid; ++k)
          tr.Add({variant, lambda > 0 ? "forward" : "backward", Num(ys), Num(r.t(k)), Num(r.y(k, 0))});
        // Closed form of the raw LDE: u = (y - y0)/(g - y0) blows up at
        // t* = -ln(u0/(u0 - 1)) / (lambda (g - y0)) if that is > 0.
        const double u0 = (ys - y0) / (g - y0);
        double t_star = NAN;
        if (u0 != 0.0 && u0 != 1.0 && u0 / (u0 - 1.0) > 0.0) {
          const double ts = -std::log(u0 / (u0 - 1.0)) / (lambda * (g - y0));
          if (ts > 0.0) t_star = ts;
        }
        esc.Add({variant, lambda > 0 ? "forward" : "backward", Num(ys), r.ok() ? "ok" : "escape detected",
                 Num(r.ok() ? t_end : r.t(std::max<Eigen::Index>(r.valid - 1, 0))), v == 0 ? Num(t_star) : "nan"});
      }
    }
  }
  out.metrics.push_back(std::move(field));
  out.metrics.push_back(std::move(esc));
  out.trajectories.push_back(std::move(tr));
  out.summary = out.metrics.back();
  out.summary.name = "summary";
  return out;
}

}  // namespace revdmp
