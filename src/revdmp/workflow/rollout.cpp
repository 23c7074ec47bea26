// Rollout driver. See rollout.hpp.
#include "revdmp/workflow/rollout.hpp"

#include <cmath>
#include <sstream>

#include "revdmp/error.hpp"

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
  if (interp_ == Interpolation::kLinear) {
    if (t <= pieces_.front().first) return pieces_.front().second;
    for (size_t i = 1; i < pieces_.size(); ++i) {
      if (t < pieces_[i].first) {
        const auto& a = pieces_[i - 1];
        const auto& b = pieces_[i];
        return a.second + (b.second - a.second) * (t - a.first) / (b.first - a.first);
      }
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
  for (size_t i = 0; i < pieces_.size(); ++i) os << (i ? "," : "") << pieces_[i].first << ":" << pieces_[i].second;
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
  const bool linear = options.schedule.interpolation() == SpeedSchedule::Interpolation::kLinear;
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
  tr.stats = integ->stats();
  return tr;
}

}  // namespace revdmp
