// Time-optimal speed profiles by reachability analysis. See speed_profile.hpp
// and docs/formulation.md §12 (derivation of the constraints).
#include "revdmp/speed_profile.hpp"

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <limits>

#include "revdmp/error.hpp"

namespace revdmp {

namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();
// u = lambda^2 above this counts as unbounded (a point where no limit
// constrains the speed, e.g. the phase's start, where the path is at rest):
// keeps the passes free of inf - inf.
constexpr double kUnbounded = 1e200;
}  // namespace

std::string ToString(ProfileDirection d) { return d == ProfileDirection::kForward ? "forward" : "backward"; }
bool FromString(const std::string& s, ProfileDirection* d) {
  if (s == "forward") { *d = ProfileDirection::kForward; return true; }
  if (s == "backward") { *d = ProfileDirection::kBackward; return true; }
  return false;
}

std::string ToString(ProfileStatus s) {
  switch (s) {
    case ProfileStatus::kOptimal: return "optimal";
    case ProfileStatus::kInexact: return "inexact";
    case ProfileStatus::kInfeasible: return "infeasible";
    case ProfileStatus::kNotPlanned: return "not-planned";
  }
  return "unknown";
}

bool SpeedProfileOptions::IsValid(std::string* error) const {
  auto fail = [&](const std::string& m) {
    if (error) *error = m;
    return false;
  };
  if (intervals < 2) return fail("intervals = " + std::to_string(intervals) + ". Violated constraint: intervals >= 2");
  if (check_subdivisions < 1)
    return fail("check_subdivisions = " + std::to_string(check_subdivisions) + ". Violated constraint: check_subdivisions >= 1");
  if (!(tolerance > 0.0) || !std::isfinite(tolerance))
    return fail("tolerance = " + std::to_string(tolerance) + ". Violated constraint: tolerance > 0");
  if (max_tightenings < 0)
    return fail("max_tightenings = " + std::to_string(max_tightenings) + ". Violated constraint: max_tightenings >= 0");
  if (!(max_speed > 0.0)) return fail("max_speed = " + std::to_string(max_speed) + ". Violated constraint: max_speed > 0");
  if (static_cast<double>(intervals) * check_subdivisions > 1e8)
    return fail("intervals * check_subdivisions exceeds 10^8 points");
  return true;
}

double SpeedProfile::PhaseStateAt(int i) const {
  const double dir = direction == ProfileDirection::kForward ? 1.0 : -1.0;
  return start_state(0) + dir * alpha_z * sigma(i);
}

double SpeedProfile::SpeedAtTime(double t) const {
  const int n = points() - 1;
  if (n < 1 || !(t > 0.0)) return lambda.size() ? lambda(0) : 0.0;
  if (t >= time(n)) return lambda(n);
  const double* b = time.data();
  const int i = std::max(0, static_cast<int>(std::upper_bound(b, b + n + 1, t) - b) - 1);
  return lambda(i) + lambda_dot(i) * (t - time(i));
}

double SpeedProfile::SpeedAtPhase(double s) const {
  const int n = points() - 1;
  if (n < 1) return 0.0;
  const double dir = direction == ProfileDirection::kForward ? 1.0 : -1.0;
  const double h = length / n;
  const double q = dir * (s - start_state(0)) / alpha_z / h;
  if (!(q > 0.0)) return lambda(0);
  if (q >= n) return lambda(n);
  const int i = std::min(n - 1, static_cast<int>(q));
  const double th = q - i;
  const double u = (1.0 - th) * lambda(i) * lambda(i) + th * lambda(i + 1) * lambda(i + 1);
  return dir * std::sqrt(std::max(0.0, u));
}

SpeedProfilePlanner::SpeedProfilePlanner(const RdmpModel& model, const SpeedProfileOptions& options)
    : model_(model), options_(options), system_(model), rk4_(FixedStepMethod::kRk4, 1.0), D_(model.dofs()) {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("speed profile options: " + err);
  if (!model.options.speed_scales_forcing)
    throw InputError("speed profiles need option B (p = lambda f(z)): with p = f(z) lambda is no time scale and the "
                     "path depends on the speed");
  if (D_ > 64) throw InputError("speed profiles: at most 64 DOFs, the model has " + std::to_string(D_));
  n_ = options.intervals;
  m_ = options.check_subdivisions;
  const int M = n_ * m_ + 1;
  const int ns = 1 + D_;
  vmax_ = Eigen::VectorXd::Constant(D_, kInf);
  amax_ = Eigen::VectorXd::Constant(D_, kInf);
  geometry_.state.resize(M, ns);
  geometry_.dy.resize(M, D_);
  geometry_.ddy.resize(M, D_);
  for (Eigen::VectorXd* v : {&ubar_, &kmin_, &kmax_, &u_, &cv_, &ca_}) v->resize(n_ + 1);
  x_.resize(n_);
  xdot_.resize(ns);
  xs_.resize(ns);
  rv_.resize(m_ + 1);
  ra_.resize(m_ + 1);
  jac_.resize(ns, ns);
  SpeedProfile& p = profile_;
  p.alpha_z = model.options.alpha_z;
  p.start_state.resize(ns);
  p.sigma.resize(n_ + 1);
  p.lambda.resize(n_ + 1);
  p.lambda_dot.resize(n_);
  p.time.resize(n_ + 1);
  p.velocity_ratio.resize(n_ + 1, D_);
  p.acceleration_ratio.resize(n_ + 1, D_);
  p.message.reserve(512);
  Eigen::VectorXd x0(ns);
  system_.InitialState(x0);
  rk4_.Reset(system_, 0.0, x0);  // sizes the stepper's buffers once
}

void SpeedProfilePlanner::SetLimits(const ProfileLimits& limits) {
  auto check = [&](const Eigen::VectorXd& v, const char* name, bool optional) {
    if (optional && v.size() == 0) return;
    if (v.size() != D_)
      throw InputError(std::string(name) + ": expected " + std::to_string(D_) + " values (one per DOF), got " +
                       std::to_string(v.size()));
    for (int j = 0; j < D_; ++j)
      if (!(v(j) >= 0.0))
        throw InputError(std::string(name) + " of DOF '" + model_.dof_names[static_cast<size_t>(j)] + "' = " +
                         std::to_string(v(j)) + ". Violated constraint: >= 0");
  };
  check(limits.vmax, "vmax", false);
  check(limits.amax, "amax", true);
  vmax_ = limits.vmax;
  if (limits.amax.size() == 0) amax_.setConstant(kInf); else amax_ = limits.amax;
}

void SpeedProfilePlanner::Fail(double sigma, const char* fmt, ...) {
  char buf[480];
  va_list ap;
  va_start(ap, fmt);
  std::vsnprintf(buf, sizeof buf, fmt, ap);
  va_end(ap);
  profile_.status = ProfileStatus::kInfeasible;
  profile_.message.assign(buf);  // within the reserved capacity: no allocation
  const double dir = profile_.direction == ProfileDirection::kForward ? 1.0 : -1.0;
  profile_.failed_phase = std::tanh(profile_.start_state(0) + dir * profile_.alpha_z * sigma);
}

bool SpeedProfilePlanner::ComputeGeometry(ProfileDirection direction, const ConstVecRef& x_from) {
  const double dir = direction == ProfileDirection::kForward ? 1.0 : -1.0;
  const double az = model_.options.alpha_z;
  const double s_end = dir > 0.0 ? -model_.s_start : model_.s_start;
  const double length = dir * (s_end - x_from(0)) / az;
  profile_.length = length;
  if (!(length > 0.0)) {
    Fail(0.0, "the path from phase z = %.9g to the phase's %s is empty", std::tanh(x_from(0)),
         dir > 0.0 ? "end" : "start");
    return false;
  }
  const int M = n_ * m_ + 1;
  const double hf = length / (n_ * m_);
  geometry_.step = hf;
  h_ = length / n_;
  system_.SetSpeed(dir);
  rk4_.Reset(system_, 0.0, x_from);  // no allocation: same size as at construction
  for (int k = 0; k < M; ++k) {
    // The last point is put exactly on the phase's end (the RK4 phase is
    // exact up to rounding: ds/dsigma is constant).
    xs_ = rk4_.state();
    if (k == M - 1) xs_(0) = s_end;
    geometry_.state.row(k) = xs_.transpose();
    const Eigen::VectorXd& xk = xs_;
    system_.Derivatives(0.0, xk, xdot_);
    system_.Jacobian(0.0, xk, jac_);
    for (int j = 0; j < D_; ++j) {
      geometry_.dy(k, j) = xdot_(1 + j);
      geometry_.ddy(k, j) = jac_.row(1 + j).dot(xdot_);
    }
    if (!geometry_.dy.row(k).allFinite() || !geometry_.ddy.row(k).allFinite()) {
      Fail(k * hf, "the model's path is not finite at phase z = %.9g", std::tanh(xk(0)));
      return false;
    }
    if (k + 1 < M && !rk4_.Step(hf)) {
      Fail(k * hf, "the model's path leaves the finite range after phase z = %.9g", std::tanh(xk(0)));
      return false;
    }
  }
  return true;
}

namespace {

// The admissible set of one reachability stage in (u, x): lower bounds
// x >= alpha u + beta and upper bounds x <= alpha u + beta, plus u <= u_cap.
struct Stage {
  static constexpr int kMax = 2 * 64 + 1;
  double al[kMax], bl[kMax], ah[kMax], bh[kMax];
  int nl = 0, nh = 0;
  double u_cap = kUnbounded;
  // |p x + q u| <= A.
  void Add(double p, double q, double A) {
    if (!(A < kInf)) return;
    const double ap = std::abs(p);
    const double alpha = -q / p, off = A / ap;
    if (p != 0.0 && std::isfinite(alpha) && std::isfinite(off)) {
      al[nl] = alpha; bl[nl++] = -off;
      ah[nh] = alpha; bh[nh++] = off;
    } else if (q != 0.0) {
      u_cap = std::min(u_cap, A / std::abs(q));
    } else if (A < 0.0) {
      u_cap = -1.0;
    }
  }
  // The interval of u for which some x satisfies every bound.
  void Interval(double* lo, double* hi) const {
    double l = 0.0, h = u_cap;
    for (int k = 0; k < nl; ++k) {
      for (int m = 0; m < nh; ++m) {
        const double c = al[k] - ah[m], d = bh[m] - bl[k];
        if (c > 0.0) h = std::min(h, d / c);
        else if (c < 0.0) l = std::max(l, d / c);
        else if (d < 0.0) h = -1.0;
      }
    }
    *lo = l;
    *hi = h;
  }
  double MaxX(double u) const {
    double x = kInf;
    for (int m = 0; m < nh; ++m) x = std::min(x, ah[m] * u + bh[m]);
    return x;
  }
  double MinX(double u) const {
    double x = -kInf;
    for (int k = 0; k < nl; ++k) x = std::max(x, al[k] * u + bl[k]);
    return x;
  }
};

}  // namespace

bool SpeedProfilePlanner::Reachability(double u0) {
  const PathGeometry& g = geometry_;
  const double h = h_;
  const double ms2 = options_.max_speed < kInf ? options_.max_speed * options_.max_speed : kUnbounded;
  for (int i = 0; i <= n_; ++i) {
    double ub = ms2;
    for (int j = 0; j < D_; ++j) {
      const double v = std::abs(g.dy(i * m_, j));
      const double vm = vmax_(j) * cv_(i);
      if (v > 0.0 && vm < kInf) ub = std::min(ub, (vm / v) * (vm / v));
    }
    ubar_(i) = std::min(ub, kUnbounded);
  }
  // Fills `st` with the constraints of the stage on interval i: those at
  // grid point i on (u_i, x_i) and those at i + 1 on (u_i + 2 h x_i, x_i).
  Stage st;
  auto build = [&](int i) {
    st.nl = st.nh = 0;
    st.u_cap = ubar_(i);
    const int f0 = i * m_, f1 = (i + 1) * m_;
    for (int j = 0; j < D_; ++j) {
      if (!(amax_(j) < kInf)) continue;
      st.Add(g.dy(f0, j), g.ddy(f0, j), amax_(j) * ca_(i));
      st.Add(g.dy(f1, j) + 2.0 * h * g.ddy(f1, j), g.ddy(f1, j), amax_(j) * ca_(i + 1));
    }
    // u_i + 2 h x_i in K_{i+1}.
    st.al[st.nl] = -0.5 / h; st.bl[st.nl++] = 0.5 * kmin_(i + 1) / h;
    st.ah[st.nh] = -0.5 / h; st.bh[st.nh++] = 0.5 * kmax_(i + 1) / h;
  };
  const double end_cap = options_.end_at_rest ? 0.0 : ubar_(n_);
  kmin_(n_) = 0.0;
  kmax_(n_) = end_cap;
  for (int i = n_ - 1; i >= 0; --i) {
    build(i);
    double lo, hi;
    st.Interval(&lo, &hi);
    if (lo > hi) {
      if (lo - hi <= 1e-12 * std::max(1.0, std::abs(hi))) {
        lo = hi = std::max(0.0, hi);
      } else {
        Fail(i * h, "no speed satisfies the limits at phase z = %.9g (the controllable set is empty: an acceleration "
             "limit cannot be met there even at rest)", std::tanh(profile_.start_state(0) +
             (profile_.direction == ProfileDirection::kForward ? 1.0 : -1.0) * model_.options.alpha_z * i * h));
        return false;
      }
    }
    kmin_(i) = lo;
    kmax_(i) = hi;
  }
  if (u0 > kmax_(0) * (1.0 + 1e-12) || u0 < kmin_(0) * (1.0 - 1e-12)) {
    Fail(0.0, "the initial speed |lambda| = %.9g is outside the speeds from which the limits can be met "
         "(|lambda| in [%.9g, %.9g])", std::sqrt(u0), std::sqrt(kmin_(0)), std::sqrt(kmax_(0)));
    return false;
  }
  u_(0) = std::min(std::max(u0, kmin_(0)), kmax_(0));
  for (int i = 0; i < n_; ++i) {
    build(i);
    double x = st.MaxX(u_(i));
    x = std::max(x, st.MinX(u_(i)));  // only rounding can make them cross: u_i is in K_i
    double un = std::min(std::max(u_(i) + 2.0 * h * x, kmin_(i + 1)), kmax_(i + 1));
    un = std::max(0.0, un);
    x_(i) = (un - u_(i)) / (2.0 * h);
    u_(i + 1) = un;
    if (!(u_(i) > 0.0) && !(un > 0.0)) {
      // lambda = 0 on a whole interval: the motion would never get through.
      int worst = -1;
      for (int j = 0; j < D_; ++j)
        if (vmax_(j) == 0.0 && (g.dy(i * m_, j) != 0.0 || g.dy((i + 1) * m_, j) != 0.0)) worst = j;
      if (worst >= 0)
        Fail(i * h, "the velocity limit of DOF '%s' is 0 where the path moves it (phase z = %.9g)",
             model_.dof_names[static_cast<size_t>(worst)].c_str(),
             std::tanh(profile_.start_state(0) + (profile_.direction == ProfileDirection::kForward ? 1.0 : -1.0) *
                                                     model_.options.alpha_z * i * h));
      else
        Fail(i * h, "the limits admit no motion at phase z = %.9g (the speed must stay 0 there)",
             std::tanh(profile_.start_state(0) + (profile_.direction == ProfileDirection::kForward ? 1.0 : -1.0) *
                                                     model_.options.alpha_z * i * h));
      return false;
    }
  }
  return true;
}

void SpeedProfilePlanner::Finish(ProfileDirection direction) {
  SpeedProfile& p = profile_;
  const double sgn = direction == ProfileDirection::kForward ? 1.0 : -1.0;
  const double h = h_;
  const PathGeometry& g = geometry_;
  p.time(0) = 0.0;
  for (int i = 0; i <= n_; ++i) {
    p.sigma(i) = i * h;
    p.lambda(i) = sgn * std::sqrt(u_(i));
    if (i < n_) {
      p.lambda_dot(i) = sgn * x_(i);
      const double a = std::sqrt(u_(i)), b = std::sqrt(u_(i + 1));
      p.time(i + 1) = p.time(i) + 2.0 * h / (a + b);
    }
    const int f = i * m_;
    for (int j = 0; j < D_; ++j) {
      p.velocity_ratio(i, j) = vmax_(j) < kInf ? std::sqrt(u_(i)) * std::abs(g.dy(f, j)) / vmax_(j) : 0.0;
      double ar = 0.0;
      if (amax_(j) < kInf) {
        if (i > 0) ar = std::abs(x_(i - 1) * g.dy(f, j) + u_(i) * g.ddy(f, j));
        if (i < n_) ar = std::max(ar, std::abs(x_(i) * g.dy(f, j) + u_(i) * g.ddy(f, j)));
        ar /= amax_(j);
      }
      p.acceleration_ratio(i, j) = ar;
    }
  }
  p.traversal_time = p.time(n_);
}

namespace {
// The largest value of a smooth function sampled at m + 1 equally spaced
// points r[0..m]: the samples' maximum, and at every interior local maximum
// the vertex of the parabola through it and its two neighbours (the
// function exceeds its samples by O(spacing^2) there; the vertex is exact to
// O(spacing^3)).
double SampledMax(const double* r, int m) {
  double best = r[0];
  for (int k = 1; k <= m; ++k) best = std::max(best, r[k]);
  for (int k = 1; k < m; ++k) {
    const double c = 2.0 * r[k] - r[k - 1] - r[k + 1];  // -(second difference)
    if (r[k] >= r[k - 1] && r[k] >= r[k + 1] && c > 0.0) {
      const double d = r[k + 1] - r[k - 1];
      const double off = std::min(1.0, std::abs(d) / (2.0 * c));  // vertex within the triple
      best = std::max(best, r[k] + 0.5 * d * (d > 0.0 ? off : -off) - 0.5 * c * off * off);
    }
  }
  return best;
}
}  // namespace

double SpeedProfilePlanner::DenseCheck(bool tighten) {
  const PathGeometry& g = geometry_;
  double worst = std::max(profile_.velocity_ratio.maxCoeff(), profile_.acceleration_ratio.maxCoeff());
  const double trigger = 1.0 + 0.1 * options_.tolerance;
  if (m_ < 2) return worst;
  double* wv = rv_.data();
  double* wa = ra_.data();
  for (int i = 0; i < n_; ++i) {
    double rv = 0.0, ra = 0.0;
    for (int j = 0; j < D_; ++j) {
      const bool hv = vmax_(j) < kInf, ha = amax_(j) < kInf;
      if (!hv && !ha) continue;
      for (int k = 0; k <= m_; ++k) {
        const int f = i * m_ + k;
        const double th = static_cast<double>(k) / m_;
        const double u = std::max(0.0, (1.0 - th) * u_(i) + th * u_(i + 1));
        wv[k] = hv ? std::sqrt(u) * std::abs(g.dy(f, j)) / vmax_(j) : 0.0;
        wa[k] = ha ? std::abs(x_(i) * g.dy(f, j) + u * g.ddy(f, j)) / amax_(j) : 0.0;
      }
      if (hv) rv = std::max(rv, SampledMax(wv, m_));
      if (ha) ra = std::max(ra, SampledMax(wa, m_));
    }
    worst = std::max(worst, std::max(rv, ra));
    if (tighten) {
      // Tightened limits scale u at the interval's ends by 1/r^2 (velocity)
      // or (u, x) by 1/r (acceleration): the interior follows to first order.
      if (rv > trigger) {
        const double c = 1.0 / rv;
        cv_(i) *= c;
        cv_(i + 1) *= c;
      }
      if (ra > trigger) {
        const double c = 1.0 / ra;
        ca_(i) *= c;
        ca_(i + 1) *= c;
      }
    }
  }
  return worst;
}

const SpeedProfile& SpeedProfilePlanner::Plan(ProfileDirection direction) {
  Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 65, 1> x(1 + D_);
  if (direction == ProfileDirection::kForward) system_.InitialState(x); else system_.FinalState(x);
  return Plan(direction, x, 0.0);
}

const SpeedProfile& SpeedProfilePlanner::Plan(ProfileDirection direction, const ConstVecRef& x_from, double initial_speed) {
  if (x_from.size() != 1 + D_)
    throw InputError("speed profile: start state expected " + std::to_string(1 + D_) + " values, got " +
                     std::to_string(x_from.size()));
  if (!x_from.allFinite()) throw InputError("speed profile: start state is not finite");
  if (!(initial_speed >= 0.0) || !std::isfinite(initial_speed))
    throw InputError("speed profile: initial speed = " + std::to_string(initial_speed) + ". Violated constraint: >= 0");
  SpeedProfile& p = profile_;
  p.direction = direction;
  p.start_state = x_from;
  p.failed_phase = std::numeric_limits<double>::quiet_NaN();
  p.tightenings = 0;
  p.max_violation = 0.0;
  p.traversal_time = 0.0;
  if (!ComputeGeometry(direction, x_from)) return p;
  cv_.setOnes();
  ca_.setOnes();
  const double u0 = initial_speed * initial_speed;
  const double trigger = 1.0 + 0.1 * options_.tolerance;
  for (;;) {
    if (!Reachability(u0)) return p;
    Finish(direction);
    const bool more = p.tightenings < options_.max_tightenings;
    p.max_violation = DenseCheck(more);
    if (p.max_violation <= trigger) {
      p.status = ProfileStatus::kOptimal;
      p.message.assign("optimal");
      return p;
    }
    if (!more) break;
    ++p.tightenings;
  }
  p.status = ProfileStatus::kInexact;
  char buf[160];
  std::snprintf(buf, sizeof buf, "the dense check exceeds a limit by %.3g (relative) after %d tightenings",
                p.max_violation - 1.0, p.tightenings);
  p.message.assign(buf);
  return p;
}

// ---------------------------------------------------------------------------

ProfileFollower::ProfileFollower(RdmpSystem& system, int capacity) : system_(system), capacity_(capacity) {
  if (capacity < 2) throw InputError("profile follower: capacity = " + std::to_string(capacity) + ". Violated constraint: >= 2");
  time_.resize(capacity);
  lambda_.resize(capacity);
  lambda_dot_.resize(capacity);
}

void ProfileFollower::Swap(const SpeedProfile& p, double t_now, double s_now) {
  if (!p.ok()) throw InputError("profile follower: the profile is " + ToString(p.status) + ": " + p.message);
  const int n = p.points();
  if (n > capacity_)
    throw InputError("profile follower: the profile has " + std::to_string(n) + " points; capacity " + std::to_string(capacity_));
  time_.head(n) = p.time;
  lambda_.head(n) = p.lambda;
  lambda_dot_.head(n - 1) = p.lambda_dot;
  n_ = n;
  // The profile time at which the path reaches phase s_now: on interval i,
  // sigma - sigma_i = |l_i| tau + |x_i| tau^2 / 2 (the stable root).
  const double dir = p.direction == ProfileDirection::kForward ? 1.0 : -1.0;
  const double h = p.length / (n - 1);
  const double sg = std::min(std::max(dir * (s_now - p.start_state(0)) / p.alpha_z, 0.0), p.length);
  const int i = std::min(n - 2, static_cast<int>(sg / h));
  const double ds = std::max(0.0, sg - i * h);
  const double l = dir * p.lambda(i), x = dir * p.lambda_dot(i);  // |lambda| and its rate
  const double den = l + std::sqrt(std::max(0.0, l * l + 2.0 * x * ds));
  const double tau = den > 0.0 ? 2.0 * ds / den : 0.0;
  t_offset_ = t_now - (p.time(i) + tau);
  active_ = true;
}

double ProfileFollower::SpeedAt(double t) const {
  if (!active_) return system_.speed();
  const double tp = t - t_offset_;
  const int n = n_ - 1;
  if (!(tp > 0.0)) return lambda_(0);
  if (tp >= time_(n)) return lambda_(n);
  const double* b = time_.data();
  const int i = std::max(0, static_cast<int>(std::upper_bound(b, b + n + 1, tp) - b) - 1);
  return lambda_(i) + lambda_dot_(i) * (tp - time_(i));
}

void ProfileFollower::Derivatives(double t, const ConstVecRef& x, VecRef xdot) {
  system_.SetSpeed(SpeedAt(t));
  system_.Derivatives(t, x, xdot);
}
void ProfileFollower::Jacobian(double t, const ConstVecRef& x, MatRef J) {
  system_.SetSpeed(SpeedAt(t));
  system_.Jacobian(t, x, J);
}
void ProfileFollower::Roots(double t, const ConstVecRef& x, VecRef g) {
  system_.SetSpeed(SpeedAt(t));
  system_.Roots(t, x, g);
}

}  // namespace revdmp
