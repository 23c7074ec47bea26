// Simulated insertion with jams and the recovery driver. See contact_sim.hpp.
#include "revdmp/experiments/contact_sim.hpp"

#include <algorithm>
#include <cmath>

#include "revdmp/experiments/experiment_internal.hpp"
#include "revdmp/error.hpp"
#include "revdmp/fixed_step.hpp"

namespace revdmp {

bool ContactOptions::IsValid(std::string* error) const {
  auto bad = [&](const std::string& m) {
    if (error) *error = m;
    return false;
  };
  if (!(depth > 0.0)) return bad("depth = " + Num(depth) + ". Violated constraint: depth > 0");
  if (!(clearance > 0.0)) return bad("clearance = " + Num(clearance) + ". Violated constraint: clearance > 0");
  if (!(stiffness > 0.0)) return bad("stiffness = " + Num(stiffness) + ". Violated constraint: stiffness > 0");
  return true;
}

double CounterUniform(std::uint64_t seed, std::uint64_t trial, std::uint64_t attempt, std::uint64_t stream) {
  auto mix = [](std::uint64_t z) {
    z += 0x9e3779b97f4a7c15ull;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
  };
  const std::uint64_t h = mix(mix(mix(mix(seed) ^ trial) ^ attempt) ^ stream);
  return static_cast<double>(h >> 11) * 0x1.0p-53;
}

InsertionContact::InsertionContact(const Demonstration& demo, const ContactOptions& options, const Eigen::VectorXd& hole_offset)
    : o_(options) {
  std::string err;
  if (!o_.IsValid(&err)) throw InputError("contact model: " + err);
  const int K = demo.samples(), D = demo.dofs(), z = o_.z_dof;
  if (z < 0 || z >= D) throw InputError("contact model: no vertical DOF " + std::to_string(z));
  z_goal_ = demo.y(K - 1, z);
  z_s_ = z_goal_ + o_.depth;
  z_bottom_ = z_goal_ - 1e-3;
  // Smoothed demonstration (centred moving average, 15 samples).
  const int w = 7;
  Eigen::MatrixXd s(K, D);
  for (int k = 0; k < K; ++k) {
    const int a = std::max(0, k - w), b = std::min(K - 1, k + w);
    const int h = std::min(k - a, b - k);  // symmetric window, shrinking at the ends
    s.row(k) = demo.y.middleRows(k - h, 2 * h + 1).colwise().mean();
  }
  int first = -1;
  for (int k = 0; k < K; ++k)
    if (s(k, z) <= z_s_) { first = k; break; }
  if (first < 0) throw InputError(demo.source + ": the demonstration never descends below the hole's surface");
  const int k0 = std::max(0, first - 1);
  line_ = s.middleRows(k0, K - k0);
  for (Eigen::Index r = 0; r < line_.rows(); ++r) line_.row(r) += hole_offset.transpose();
  // Extend the line 5 cm downwards from its end so that depth below the goal has walls.
  Eigen::MatrixXd ext(line_.rows() + 1, D);
  ext.topRows(line_.rows()) = line_;
  ext.row(line_.rows()) = line_.row(line_.rows() - 1);
  ext(line_.rows(), z) -= 0.05;
  line_ = ext;
}

double InsertionContact::DistanceToCentreLine(const Eigen::VectorXd& p) const {
  double best = INFINITY;
  for (Eigen::Index i = 0; i + 1 < line_.rows(); ++i) {
    const Eigen::VectorXd a = line_.row(i).transpose(), b = line_.row(i + 1).transpose();
    const Eigen::VectorXd ab = b - a;
    const double l2 = ab.squaredNorm();
    const double u = l2 > 0.0 ? std::min(1.0, std::max(0.0, (p - a).dot(ab) / l2)) : 0.0;
    best = std::min(best, (p - a - u * ab).norm());
  }
  return best;
}

double InsertionContact::Force(const Eigen::VectorXd& p) {
  const double z = p(o_.z_dof);
  if (z >= z_s_) {
    inside_ = false;
    return 0.0;
  }
  const double d = DistanceToCentreLine(p);
  if (!inside_) {
    // Below the surface and not inside: either it just crossed in the clear,
    // or it sits on the rim.
    if (d <= o_.clearance) {
      inside_ = true;
    } else {
      return o_.stiffness * (z_s_ - z);
    }
  }
  const double wall = o_.stiffness * std::max(0.0, d - o_.clearance);
  double vertical = o_.stiffness * std::max(0.0, z_bottom_ - z);
  if (!std::isnan(jam_z_)) vertical += o_.stiffness * std::max(0.0, jam_z_ - z);
  return std::hypot(wall, vertical);
}

// ---------------------------------------------------------------------------
// The recovery driver

namespace {

struct TrialResult {
  bool success = false;
  double time = NAN;
  int attempts = 0, jams = 0;
  double max_force = 0.0;
  std::string reason;
};

double MinJerkS(double u) {
  u = std::min(1.0, std::max(0.0, u));
  return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
}

struct RecoveryParams {
  ContactOptions contact;
  double rate, hole_offset, jam_probability, threshold, max_force, retreat, spiral_step, ramp, time_limit;
  int max_attempts;
  std::uint64_t seed;
};

// One trial of one strategy. `path` (if not null) receives rows
// t, force, lambda, y... for plotting.
TrialResult RunTrial(const ModelSet& set, ModelId m, const Demonstration& demo, const RecoveryParams& rp, int trial,
                     std::vector<std::vector<double>>* path) {
  TrialResult res;
  const int D = demo.dofs(), z = rp.contact.z_dof;
  std::vector<int> lateral;
  for (int j = 0; j < D; ++j)
    if (j != z) lateral.push_back(j);
  // The trial's hole offset, uniform in a disc (first two lateral DOFs).
  Eigen::VectorXd delta = Eigen::VectorXd::Zero(D);
  {
    const double rr = rp.hole_offset * std::sqrt(CounterUniform(rp.seed, trial, 0, 1));
    const double a = 2.0 * M_PI * CounterUniform(rp.seed, trial, 0, 2);
    if (lateral.size() >= 1) delta(lateral[0]) = rr * std::cos(a);
    if (lateral.size() >= 2) delta(lateral[1]) = rr * std::sin(a);
  }
  InsertionContact hole(demo, rp.contact, delta);
  auto jam_of = [&](int attempt) -> double {
    if (CounterUniform(rp.seed, trial, static_cast<std::uint64_t>(attempt) + 1, 3) >= rp.jam_probability) return NAN;
    const double u = 0.2 + 0.6 * CounterUniform(rp.seed, trial, static_cast<std::uint64_t>(attempt) + 1, 4);
    return hole.surface() - u * rp.contact.depth;
  };
  auto spiral = [&](int k) {
    Eigen::VectorXd o = Eigen::VectorXd::Zero(D);
    if (k == 0) return o;
    const double golden = M_PI * (3.0 - std::sqrt(5.0));
    const double r = rp.spiral_step * std::sqrt(static_cast<double>(k));
    if (lateral.size() >= 1) o(lateral[0]) = r * std::cos(k * golden);
    if (lateral.size() >= 2) o(lateral[1]) = r * std::sin(k * golden);
    return o;
  };

  const double dt = 1.0 / rp.rate;
  const Eigen::VectorXd y0 = demo.y.row(0).transpose();
  std::unique_ptr<MovementSystem> fwd, back;
  try {
    fwd = set.Forward(m);
    if (m->reversal == Reversal::kPair) back = set.BackwardPrimitive(m);
  } catch (const NumericalError& e) {
    res.reason = e.what();
    return res;
  }
  MovementSystem* active = fwd.get();
  FixedStepIntegrator integ(FixedStepMethod::kRk4, dt);
  Eigen::VectorXd x(active->state_size());
  active->InitialState(x);
  active->SetSpeed(1.0);
  integ.Reset(*active, 0.0, x);
  enum class Mode { kForward, kBackOff, kBackPrimitive } mode = Mode::kForward;
  int attempt = 0;
  hole.SetJam(jam_of(0));
  res.jams += !std::isnan(jam_of(0));
  Eigen::VectorXd off_from = Eigen::VectorXd::Zero(D), off_to = Eigen::VectorXd::Zero(D);
  double ramp_start = 0.0, phase_time = 0.0;
  double progress = 0.0;  // phase time of the active primitive: the integral of lambda
  const double T = demo.duration();
  Eigen::VectorXd y(D), cmd(D);
  const long steps = static_cast<long>(std::ceil(rp.time_limit * rp.rate));
  for (long k = 0; k <= steps; ++k) {
    const double t = k * dt;
    active->PositionsOf(integ.state(), y);
    const double a = rp.ramp > 0.0 ? MinJerkS((t - ramp_start) / rp.ramp) : 1.0;
    cmd = y + off_from + a * (off_to - off_from);
    const double F = hole.Force(cmd);
    res.max_force = std::max(res.max_force, F);
    if (path) {
      std::vector<double> row = {t, F, active->speed(), static_cast<double>(attempt)};
      for (int j = 0; j < D; ++j) row.push_back(cmd(j));
      path->push_back(std::move(row));
    }
    if (F > rp.max_force) {
      res.reason = "damage: contact force above max_force";
      res.time = t;
      return res;
    }
    if (mode == Mode::kForward) {
      if (F > rp.threshold) {
        ++attempt;
        res.attempts = attempt;
        if (attempt >= rp.max_attempts) {
          res.reason = "attempts exhausted";
          res.time = t;
          return res;
        }
        if (m->reversal == Reversal::kPair) {
          back->SetStart(y);
          back->SetGoal(y0);
          Eigen::VectorXd xb(back->state_size());
          back->InitialState(xb);
          back->SetSpeed(1.0);
          active = back.get();
          integ.Reset(*active, t, xb);
          phase_time = 0.0;
          progress = 0.0;
          mode = Mode::kBackPrimitive;
        } else {
          active->SetSpeed(-1.0);
          mode = Mode::kBackOff;
        }
      } else if (hole.inside() && cmd(z) <= hole.goal_z() + 5e-4) {
        res.success = true;
        res.attempts = attempt + 1;
        res.time = t;
        return res;
      }
    } else {
      const bool clear = cmd(z) > hole.surface() + rp.retreat && F == 0.0;
      bool retry = false;
      if (mode == Mode::kBackOff) {
        // Back off until clear (or until the whole path has been undone).
        retry = clear || progress <= 0.0;
        if (retry) active->SetSpeed(1.0);
      } else if (phase_time >= T) {  // the second primitive has played to its end
        fwd->SetStart(y);
        Eigen::VectorXd xf(fwd->state_size());
        fwd->InitialState(xf);
        fwd->SetSpeed(1.0);
        active = fwd.get();
        integ.Reset(*active, t, xf);
        progress = 0.0;
        retry = true;
      }
      if (retry) {
        mode = Mode::kForward;
        const double a_now = rp.ramp > 0.0 ? MinJerkS((t - ramp_start) / rp.ramp) : 1.0;
        off_from = off_from + a_now * (off_to - off_from);
        off_to = spiral(attempt);
        ramp_start = t;
        const double jz = jam_of(attempt);
        hole.SetJam(jz);
        res.jams += !std::isnan(jz);
      }
    }
    progress += active->speed() * dt;
    if (!integ.Step(dt)) {
      res.reason = "integrator: state not finite at t = " + Num(t);
      res.time = t;
      return res;
    }
    phase_time += dt;
  }
  res.reason = "time limit";
  res.time = rp.time_limit;
  return res;
}

}  // namespace

ExperimentOutput RunRecovery(const ParamSet& p, const std::vector<DemoItem>& data, int jobs) {
  std::vector<ModelId> models;
  ExperimentOutput out;
  for (ModelId m : SelectedModels(p)) {
    if (m->reversal == Reversal::kNone) {
      out.notes.push_back(m->name == "dmp" ? "recovery: dmp skipped (the classic DMP alone cannot back off: see dmp_naive and dmp_pair)"
                                           : "recovery: " + m->name + " skipped (it cannot run backwards)");
      continue;
    }
    models.push_back(m);
  }
  if (models.empty()) throw InputError("config: recovery needs one of dmp_naive, dmp_pair, rdmp_single, rdmp_two, sd");
  RecoveryParams rp;
  rp.rate = p.Float("recovery.rate");
  rp.contact.depth = p.Float("recovery.depth");
  rp.contact.clearance = p.Float("recovery.clearance");
  rp.contact.stiffness = p.Float("recovery.stiffness");
  rp.hole_offset = p.Float("recovery.hole_offset");
  rp.jam_probability = p.Float("recovery.jam_probability");
  rp.threshold = p.Float("recovery.threshold");
  rp.max_force = p.Float("recovery.max_force");
  rp.retreat = p.Float("recovery.retreat");
  rp.spiral_step = p.Float("recovery.spiral_step");
  rp.ramp = p.Float("recovery.ramp");
  rp.time_limit = p.Float("recovery.time_limit");
  rp.max_attempts = static_cast<int>(p.Int("recovery.max_attempts"));
  rp.seed = static_cast<std::uint64_t>(p.Int("experiment.seed"));
  const long long trials = p.Int("recovery.trials");
  auto check = [&](bool ok, const std::string& what) {
    if (!ok) throw InputError("config: recovery." + what);
  };
  std::string err;
  check(rp.contact.IsValid(&err), err);
  check(rp.rate > 0.0 && std::isfinite(rp.rate), "rate must be > 0");
  check(rp.hole_offset >= 0.0, "hole_offset must be >= 0");
  check(rp.jam_probability >= 0.0 && rp.jam_probability <= 1.0, "jam_probability must be in [0, 1]");
  check(rp.threshold > 0.0 && rp.max_force > rp.threshold, "threshold must be > 0 and below max_force");
  check(rp.retreat >= 0.0 && rp.spiral_step >= 0.0 && rp.ramp >= 0.0, "retreat, spiral_step and ramp must be >= 0");
  check(rp.time_limit > 0.0 && rp.time_limit < 1e5, "time_limit must be in (0, 1e5)");
  check(rp.max_attempts >= 1, "max_attempts must be >= 1");
  check(trials >= 1 && trials <= 1000000, "trials must be in [1, 10^6]");
  const int n_traj = static_cast<int>(std::min<long long>(p.Int("experiment.trajectories"), trials));

  Table t;
  t.name = "recovery";
  t.header = {"demo", "model", "trial", "success", "time_s", "attempts", "jams", "max_force_N", "reason"};
  out.summary.name = "summary";
  out.summary.header = {"demo", "model", "trials", "success_rate", "damage", "attempts_exhausted", "time_limit",
                        "attempts_mean", "max_force_N_max"};
  AddStatsHeader(&out.summary.header, "time_s");
  for (const DemoItem& item : data) {
    const Demonstration& demo = item.demo;
    int z = -1;
    for (int j = 0; j < demo.dofs(); ++j)
      if (demo.dof_names[static_cast<size_t>(j)] == p.Str("recovery.z_dof")) z = j;
    if (z < 0) {
      out.notes.push_back("recovery: " + item.name + " skipped: no DOF named '" + p.Str("recovery.z_dof") + "'");
      continue;
    }
    rp.contact.z_dof = z;
    const ModelSet set = ModelSet::Learn(demo, p, models);
    const int n = static_cast<int>(trials);
    const int M = static_cast<int>(models.size());
    std::vector<TrialResult> results(static_cast<size_t>(n * M));
    ParallelFor(n * M, jobs, [&](int idx) {
      const int mi = idx / n, trial = idx % n;
      results[static_cast<size_t>(idx)] = RunTrial(set, models[static_cast<size_t>(mi)], demo, rp, trial, nullptr);
    });
    // Trials saved for plots: the first ones with a back-off in some strategy
    // (then the first ones), re-run with the path recorded.
    std::vector<int> saved;
    for (int trial = 0; trial < n && static_cast<int>(saved.size()) < n_traj; ++trial) {
      bool backed_off = false;
      for (int mi = 0; mi < M; ++mi) backed_off |= results[static_cast<size_t>(mi * n + trial)].attempts > 1;
      if (backed_off) saved.push_back(trial);
    }
    for (int trial = 0; trial < n && static_cast<int>(saved.size()) < n_traj; ++trial)
      if (std::find(saved.begin(), saved.end(), trial) == saved.end()) saved.push_back(trial);
    std::sort(saved.begin(), saved.end());
    std::vector<std::vector<std::vector<double>>> paths(saved.size() * static_cast<size_t>(M));
    ParallelFor(static_cast<int>(paths.size()), jobs, [&](int idx) {
      const int mi = idx / static_cast<int>(saved.size()), si = idx % static_cast<int>(saved.size());
      RunTrial(set, models[static_cast<size_t>(mi)], demo, rp, saved[static_cast<size_t>(si)], &paths[static_cast<size_t>(idx)]);
    });
    for (int mi = 0; mi < M; ++mi) {
      std::vector<double> times;
      int ok = 0, damage = 0, exhausted = 0, limit = 0;
      double attempts = 0.0, fmax = 0.0;
      for (int trial = 0; trial < n; ++trial) {
        const TrialResult& r = results[static_cast<size_t>(mi * n + trial)];
        t.Add({item.name, ToString(models[static_cast<size_t>(mi)]), std::to_string(trial), r.success ? "1" : "0", Num(r.time),
               std::to_string(r.attempts), std::to_string(r.jams), Num(r.max_force), r.success ? "ok" : r.reason});
        if (r.success) {
          ++ok;
          times.push_back(r.time);
        }
        damage += r.reason.rfind("damage", 0) == 0;
        exhausted += r.reason == "attempts exhausted";
        limit += r.reason == "time limit";
        attempts += r.attempts;
        fmax = std::max(fmax, r.max_force);
      }
      std::vector<std::string> row = {item.name, ToString(models[static_cast<size_t>(mi)]), std::to_string(n),
                                      Num(static_cast<double>(ok) / n), std::to_string(damage), std::to_string(exhausted),
                                      std::to_string(limit), Num(attempts / n), Num(fmax)};
      AddStatsCells(&row, Summarise(times));
      out.summary.Add(std::move(row));
    }
    const size_t di = static_cast<size_t>(&item - &data[0]);
    if (!saved.empty()) {
      Table tr;
      tr.name = "recovery_" + std::to_string(di);
      tr.header = {"demo", "model", "trial", "t", "force_N", "lambda", "attempt"};
      for (const auto& nme : demo.dof_names) tr.header.push_back(nme);
      for (int mi = 0; mi < M; ++mi)
        for (size_t si = 0; si < saved.size(); ++si)
          for (const auto& row : paths[static_cast<size_t>(mi) * saved.size() + si]) {
            std::vector<std::string> cells = {item.name, ToString(models[static_cast<size_t>(mi)]), std::to_string(saved[si])};
            for (double v : row) cells.push_back(Num(v));
            tr.Add(std::move(cells));
          }
      out.trajectories.push_back(std::move(tr));
    }
  }
  out.metrics.push_back(std::move(t));
  return out;
}

}  // namespace revdmp
