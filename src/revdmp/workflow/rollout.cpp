// Rollout driver. See rollout.hpp.
#include "revdmp/workflow/rollout.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>

#include "revdmp/error.hpp"
#include "revdmp/io/demo_io.hpp"
#include "revdmp/orientation.hpp"
#include "revdmp/speed_profile.hpp"

namespace revdmp {

SpeedSchedule::SpeedSchedule(std::vector<std::pair<double, double>> pieces, Interpolation interp)
    : pieces_(std::move(pieces)), interp_(interp) {
  if (pieces_.empty()) throw InputError("speed schedule is empty");
  if (pieces_.front().first != 0.0) throw InputError("speed schedule must start at t = 0");
  for (size_t i = 0; i < pieces_.size(); ++i) {
    if (!std::isfinite(pieces_[i].first) || !std::isfinite(pieces_[i].second))
      throw InputError("speed schedule entry " + std::to_string(i + 1) + " is not finite");
    if (i > 0 && !(pieces_[i].first > pieces_[i - 1].first))
      throw InputError("speed schedule times must increase (entry " + std::to_string(i + 1) + ")");
  }
}

SpeedSchedule::SpeedSchedule(std::vector<std::pair<double, double>> pieces, std::vector<double> rates)
    : SpeedSchedule(std::move(pieces), Interpolation::kLinear) {
  if (rates.size() != pieces_.size())
    throw InputError("speed schedule: " + std::to_string(rates.size()) + " rates for " + std::to_string(pieces_.size()) +
                     " knots");
  for (size_t i = 0; i < rates.size(); ++i)
    if (!std::isfinite(rates[i])) throw InputError("speed schedule rate " + std::to_string(i + 1) + " is not finite");
  rates_ = std::move(rates);
  interp_ = Interpolation::kCubic;
}

SpeedSchedule SpeedSchedule::Parse(const std::string& spec) {
  std::vector<std::pair<double, double>> pieces;
  Interpolation interp = Interpolation::kStep;
  std::string text = spec;
  if (text.rfind("linear:", 0) == 0) {
    interp = Interpolation::kLinear;
    text = text.substr(7);
  }
  std::stringstream ss(text);
  std::string item;
  int n = 0;
  while (std::getline(ss, item, ',')) {
    ++n;
    const auto colon = item.find(':');
    if (colon == std::string::npos)
      throw InputError("speed schedule entry " + std::to_string(n) + " '" + item + "' is not of the form time:lambda");
    auto num = [&](const std::string& s, const char* what) {
      char* end = nullptr;
      const double v = std::strtod(s.c_str(), &end);
      if (s.empty() || end != s.c_str() + s.size() || !std::isfinite(v))
        throw InputError("speed schedule entry " + std::to_string(n) + ": " + what + " '" + s + "' is not a finite number");
      return v;
    };
    pieces.emplace_back(num(item.substr(0, colon), "time"), num(item.substr(colon + 1), "lambda"));
  }
  if (pieces.empty()) throw InputError("speed schedule '" + spec + "' has no entry");
  return SpeedSchedule(std::move(pieces), interp);
}

double SpeedSchedule::At(double t) const {
  if (interp_ != Interpolation::kStep) {
    if (t <= pieces_.front().first) return pieces_.front().second;
    // The piece containing t (binary search: profiles have 10^3 knots).
    const auto it = std::upper_bound(pieces_.begin(), pieces_.end(), t,
                                     [](double v, const std::pair<double, double>& p) { return v < p.first; });
    if (it != pieces_.end()) {
      const size_t i = static_cast<size_t>(it - pieces_.begin());
      const auto& a = pieces_[i - 1];
      const auto& b = pieces_[i];
      if (interp_ == Interpolation::kCubic)
        return CubicHermiteSpeed(b.first - a.first, a.second, b.second, rates_[i - 1], rates_[i], t - a.first);
      return a.second + (b.second - a.second) * (t - a.first) / (b.first - a.first);
    }
    return pieces_.back().second;
  }
  double l = pieces_.front().second;
  for (const auto& p : pieces_) {
    if (t >= p.first) l = p.second;
  }
  return l;
}

std::string SpeedSchedule::ToString() const {
  std::ostringstream os;
  os.precision(17);
  if (interp_ == Interpolation::kLinear) os << "linear:";
  if (interp_ == Interpolation::kCubic) os << "cubic:";  // time:lambda:rate (no parser: profiles are files)
  for (size_t i = 0; i < pieces_.size(); ++i) {
    os << (i ? "," : "") << pieces_[i].first << ":" << pieces_[i].second;
    if (interp_ == Interpolation::kCubic) os << ":" << rates_[i];
  }
  return os.str();
}

std::string ToString(IntegratorKind k) {
  switch (k) {
    case IntegratorKind::kCvode: return "cvode";
    case IntegratorKind::kRk4: return "rk4";
    case IntegratorKind::kEuler: return "euler";
  }
  return "unknown";
}
bool FromString(const std::string& s, IntegratorKind* k) {
  if (s == "cvode") { *k = IntegratorKind::kCvode; return true; }
  if (s == "rk4") { *k = IntegratorKind::kRk4; return true; }
  if (s == "euler") { *k = IntegratorKind::kEuler; return true; }
  return false;
}

Eigen::VectorXd OutputTimes(const RolloutOptions& o, double T) {
  if (o.output_times.size() > 0) {
    for (Eigen::Index i = 0; i < o.output_times.size(); ++i) {
      if (!std::isfinite(o.output_times(i)) || o.output_times(i) < 0.0 || (i > 0 && !(o.output_times(i) > o.output_times(i - 1))))
        throw InputError("output times must be finite, >= 0 and increasing (entry " + std::to_string(i + 1) + ")");
    }
    return o.output_times;
  }
  if (!(o.dt > 0.0) || !std::isfinite(o.dt)) throw InputError("dt = " + std::to_string(o.dt) + " must be > 0");
  double duration = o.duration;
  if (duration == 0.0) {
    const auto& last = o.schedule.pieces().back();
    duration = last.first + (last.second != 0.0 ? T / std::abs(last.second) : T);
  }
  if (!(duration > 0.0) || !std::isfinite(duration)) throw InputError("duration = " + std::to_string(duration) + " must be > 0");
  const double n_steps = std::floor(duration / o.dt * (1.0 + 1e-12));
  if (n_steps > 1e8) throw InputError("duration / dt gives more than 10^8 output samples");
  const long n = static_cast<long>(n_steps);
  const bool exact = std::abs(n * o.dt - duration) <= 1e-9 * duration;
  Eigen::VectorXd t(n + 1 + (exact ? 0 : 1));
  for (long k = 0; k <= n; ++k) t(k) = o.dt * static_cast<double>(k);
  if (!exact) t(n + 1) = duration;
  return t;
}

std::unique_ptr<Integrator> MakeIntegrator(const RolloutOptions& o) {
  switch (o.integrator) {
    case IntegratorKind::kCvode: return std::make_unique<CvodeIntegrator>(o.cvode);
    case IntegratorKind::kRk4: return std::make_unique<FixedStepIntegrator>(FixedStepMethod::kRk4, o.step > 0.0 ? o.step : o.dt);
    case IntegratorKind::kEuler: return std::make_unique<FixedStepIntegrator>(FixedStepMethod::kEuler, o.step > 0.0 ? o.step : o.dt);
  }
  throw InputError("unknown integrator");
}

namespace {

// Sets the movement's speed from a piecewise-linear schedule at every
// evaluation: lambda(t) varies continuously inside an integration step.
class ScheduledSystem final : public OdeSystem {
 public:
  ScheduledSystem(MovementSystem& inner, const SpeedSchedule& schedule) : inner_(inner), schedule_(schedule) {}
  int state_size() const override { return inner_.state_size(); }
  void Derivatives(double t, const ConstVecRef& x, VecRef xdot) override {
    inner_.SetSpeed(schedule_.At(t));
    inner_.Derivatives(t, x, xdot);
  }
  bool HasJacobian() const override { return inner_.HasJacobian(); }
  void Jacobian(double t, const ConstVecRef& x, MatRef J) override {
    inner_.SetSpeed(schedule_.At(t));
    inner_.Jacobian(t, x, J);
  }
  int num_roots() const override { return inner_.num_roots(); }
  void Roots(double t, const ConstVecRef& x, VecRef g) override {
    inner_.SetSpeed(schedule_.At(t));
    inner_.Roots(t, x, g);
  }
  void StateScale(VecRef scale) const override { inner_.StateScale(scale); }
  std::string CheckState(double t, const ConstVecRef& x) const override { return inner_.CheckState(t, x); }

 private:
  MovementSystem& inner_;
  const SpeedSchedule& schedule_;
};

}  // namespace

namespace {
nlohmann::json ToJson(const Eigen::VectorXd& v) {
  nlohmann::json a = nlohmann::json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) {
    if (std::isfinite(v(i))) a.push_back(v(i)); else a.push_back(nullptr);  // null: no limit
  }
  return a;
}
Eigen::VectorXd VectorFrom(const nlohmann::json& j, const std::string& where, bool null_is_inf) {
  if (!j.is_array()) throw InputError(where + " is not an array");
  Eigen::VectorXd v(static_cast<Eigen::Index>(j.size()));
  for (size_t i = 0; i < j.size(); ++i) {
    if (j[i].is_null() && null_is_inf) v(static_cast<Eigen::Index>(i)) = std::numeric_limits<double>::infinity();
    else if (j[i].is_number()) v(static_cast<Eigen::Index>(i)) = j[i].get<double>();
    else throw InputError(where + "[" + std::to_string(i) + "] is not a number");
  }
  return v;
}
}  // namespace

void SaveSpeedProfile(const std::string& path, const SpeedProfileFile& f) {
  const SpeedProfile& p = f.profile;
  if (!p.ok()) throw InputError("speed profile is " + ToString(p.status) + ": " + p.message);
  nlohmann::json j;
  j["format"] = "revdmp-speed-profile";
  j["version"] = 1;
  j["dof_names"] = f.dof_names;
  j["start"] = ToJson(f.start);
  j["goal"] = ToJson(f.goal);
  j["limits"] = {{"vmax", ToJson(f.limits.vmax)}, {"amax", ToJson(f.limits.amax)}};
  if (f.limits.jmax.size()) j["limits"]["jmax"] = ToJson(f.limits.jmax);
  j["direction"] = ToString(p.direction);
  j["status"] = ToString(p.status);
  j["message"] = p.message;
  j["alpha_z"] = p.alpha_z;
  j["start_state"] = ToJson(p.start_state);
  j["length"] = p.length;
  j["traversal_time"] = p.traversal_time;
  j["max_violation"] = p.max_violation;
  j["tightenings"] = p.tightenings;
  j["time"] = ToJson(p.time);
  j["lambda"] = ToJson(p.lambda);
  j["sigma"] = ToJson(p.sigma);
  if (p.cubic()) {
    // Version 2: a jerk-limited profile, lambda(t) the cubic Hermite through
    // (time, lambda, lambda_rate).
    j["version"] = 2;
    j["interpolation"] = "cubic-hermite";
    j["lambda_rate"] = ToJson(p.rate);
  }
  WriteFileAtomically(path, j.dump(1) + "\n");
}

SpeedProfileFile LoadSpeedProfile(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError("cannot open speed profile '" + path + "'");
  nlohmann::json j;
  try {
    in >> j;
  } catch (const std::exception& e) {
    throw InputError(path + ": not JSON: " + e.what());
  }
  auto need = [&](const char* key) -> const nlohmann::json& {
    if (!j.contains(key)) throw InputError(path + ": missing field '" + key + "'");
    return j[key];
  };
  if (need("format") != "revdmp-speed-profile") throw InputError(path + ": not a revdmp speed profile (format)");
  SpeedProfileFile f;
  try {
    f.dof_names = need("dof_names").get<std::vector<std::string>>();
  } catch (const std::exception&) {
    throw InputError(path + ": dof_names is not a list of names");
  }
  f.start = VectorFrom(need("start"), path + ": start", false);
  f.goal = VectorFrom(need("goal"), path + ": goal", false);
  f.limits.vmax = VectorFrom(need("limits").at("vmax"), path + ": limits.vmax", true);
  f.limits.amax = VectorFrom(need("limits").at("amax"), path + ": limits.amax", true);
  if (j["limits"].contains("jmax")) f.limits.jmax = VectorFrom(j["limits"]["jmax"], path + ": limits.jmax", true);
  SpeedProfile& p = f.profile;
  if (!need("direction").is_string() || !FromString(j["direction"].get<std::string>(), &p.direction))
    throw InputError(path + ": direction must be forward or backward");
  p.status = ProfileStatus::kOptimal;
  if (j.value("status", std::string()) == "inexact") p.status = ProfileStatus::kInexact;
  p.message = j.value("message", std::string());
  p.alpha_z = need("alpha_z").get<double>();
  p.start_state = VectorFrom(need("start_state"), path + ": start_state", false);
  p.length = need("length").get<double>();
  p.traversal_time = need("traversal_time").get<double>();
  p.time = VectorFrom(need("time"), path + ": time", false);
  p.lambda = VectorFrom(need("lambda"), path + ": lambda", false);
  p.sigma = VectorFrom(need("sigma"), path + ": sigma", false);
  const Eigen::Index n = p.time.size();
  const size_t D = f.dof_names.size();
  if (n < 2 || p.lambda.size() != n || p.sigma.size() != n)
    throw InputError(path + ": time, lambda and sigma must have the same length >= 2");
  if (f.start.size() != static_cast<Eigen::Index>(D) || f.goal.size() != static_cast<Eigen::Index>(D) ||
      p.start_state.size() != static_cast<Eigen::Index>(D) + 1)
    throw InputError(path + ": start, goal and start_state must match the " + std::to_string(D) + " DOFs");
  if (!(p.alpha_z > 0.0) || !std::isfinite(p.traversal_time) || !p.lambda.allFinite() || !p.start_state.allFinite())
    throw InputError(path + ": alpha_z, traversal_time, lambda and start_state must be finite (alpha_z > 0)");
  if (j.contains("lambda_rate")) {  // version 2: cubic Hermite in time
    p.rate = VectorFrom(j["lambda_rate"], path + ": lambda_rate", false);
    if (p.rate.size() != n || !p.rate.allFinite())
      throw InputError(path + ": lambda_rate must have as many finite values as time");
  }
  p.lambda_dot.resize(n - 1);
  for (Eigen::Index i = 0; i + 1 < n; ++i) {
    const double dt = p.time(i + 1) - p.time(i);
    if (!(dt > 0.0)) throw InputError(path + ": time must increase (entry " + std::to_string(i + 2) + ")");
    p.lambda_dot(i) = (p.lambda(i + 1) - p.lambda(i)) / dt;
  }
  p.end_point = static_cast<int>(n - 1);  // a file holds a whole traversal
  return f;
}

void UseSpeedProfile(const SpeedProfileFile& f, RolloutOptions* o) {
  const SpeedProfile& p = f.profile;
  std::vector<std::pair<double, double>> knots;
  knots.reserve(static_cast<size_t>(p.points()));
  for (int i = 0; i < p.points(); ++i) knots.emplace_back(p.time(i), p.lambda(i));
  if (p.cubic())
    o->schedule = SpeedSchedule(std::move(knots), std::vector<double>(p.rate.data(), p.rate.data() + p.rate.size()));
  else
    o->schedule = SpeedSchedule(std::move(knots), SpeedSchedule::Interpolation::kLinear);
  o->initial_state = p.start_state;
  o->start = f.start;
  o->goal = f.goal;
  if (o->duration == 0.0 && o->output_times.size() == 0) o->duration = p.traversal_time;
}

Trajectory Rollout(MovementSystem& system, const RolloutOptions& options) {
  if (options.start) system.SetStart(*options.start);
  if (options.goal) system.SetGoal(*options.goal);
  const Eigen::VectorXd times = OutputTimes(options, system.nominal_duration());
  const int n = system.state_size();
  const int D = system.dofs();
  Eigen::VectorXd x(n);
  if (options.initial_state) {
    if (options.initial_state->size() != n)
      throw InputError("initial state has " + std::to_string(options.initial_state->size()) + " values; expected " + std::to_string(n));
    x = *options.initial_state;
  } else {
    system.InitialState(x);
  }
  std::unique_ptr<Integrator> integ = MakeIntegrator(options);
  const auto& pieces = options.schedule.pieces();
  // Linear and cubic schedules vary lambda inside a step.
  const bool linear = options.schedule.interpolation() != SpeedSchedule::Interpolation::kStep;
  ScheduledSystem scheduled(system, options.schedule);
  OdeSystem& integrated = linear ? static_cast<OdeSystem&>(scheduled) : static_cast<OdeSystem&>(system);
  system.SetSpeed(pieces.front().second);
  integ->Reset(integrated, 0.0, x);

  Trajectory tr;
  tr.dof_names = system.dof_names();
  tr.integrator = integ->name();
  const Eigen::Index K = times.size();
  tr.t = times;
  tr.y.resize(K, D);
  tr.phase.resize(K);
  tr.lambda.resize(K);
  tr.state.resize(K, n);
  Eigen::VectorXd y(D);
  size_t next_switch = 1;
  double t_now = 0.0;
  for (Eigen::Index k = 0; k < K; ++k) {
    const double t_out = times(k);
    // Integrate across every switch before t_out, restarting at each.
    while (next_switch < pieces.size() && pieces[next_switch].first <= t_out) {
      const double ts = pieces[next_switch].first;
      if (ts > t_now) {
        IntegratorStatus st = integ->IntegrateTo(ts, x);
        if (!st.ok) throw NumericalError(integ->name() + ": " + st.message);
        t_now = ts;
      }
      // A step schedule jumps here; a linear one has a kink in lambda(t):
      // either way the multistep method restarts.
      system.SetSpeed(options.schedule.At(ts));
      integ->NotifyDiscontinuity();
      ++next_switch;
    }
    if (t_out > t_now || k == 0) {
      IntegratorStatus st = integ->IntegrateTo(t_out, x);
      if (!st.ok) throw NumericalError(integ->name() + ": " + st.message);
      t_now = t_out;
    }
    system.PositionsOf(x, y);
    tr.y.row(k) = y.transpose();
    tr.phase(k) = system.PhaseOf(x);
    tr.lambda(k) = options.schedule.At(t_out);
    tr.state.row(k) = x.transpose();
  }
  // PositionsOf encodes each sample on its own (the rotation vector nearest
  // the start's): a rollout travelling about pi from the start would flip.
  // Each output is made the representative nearest the one before.
  if (const OrientationOutput o = system.orientation_output(); o.any())
    MakeOrientationContinuous(o.size == 4 ? OrientationRepresentation::kQuaternion : OrientationRepresentation::kRotationVector,
                              tr.y, o.first);
  tr.stats = integ->stats();
  return tr;
}

}  // namespace revdmp
