// Time-optimal speed profiles by reachability analysis. See speed_profile.hpp
// and docs/formulation.md §12 (derivation of the constraints).
#include "revdmp/speed_profile.hpp"

#include <Eigen/LU>

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <limits>

#include "revdmp/error.hpp"
#include "revdmp/rdmp_kernel.hpp"

namespace revdmp {

namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();
// u = lambda^2 above this counts as unbounded (a point where no limit
// constrains the speed, e.g. the phase's start, where the path is at rest):
// keeps the passes free of inf - inf.
constexpr double kUnbounded = 1e200;
// CheckGeometry::kInterpolated: intervals at each end of the path that are
// always integrated in sub-steps and whose check geometry is rolled out:
// ybar's derivatives are singular at the gating's onset, where no
// interpolant from grid data is accurate (measured on Angle, n = 1000: the
// quintic's error decays as (distance / h)^-6, 8e-8 of a limit 6 intervals in).
constexpr int kOnsetIntervals = 6;
// EndStep's local tolerance, relative to each state's scale: far below the
// 1e-6 of the limits after the amplification of a start offset along the
// path (formulation §12.6).
constexpr double kEndStepTolerance = 1e-11;
// The path's two end intervals are checked on kEndCheckDensity times the
// check points where a ratio comes within kEndCheckBand of its limit: the
// singular onset changes ybar'' too fast for the parabola through the
// ordinary check points (measured: 2e-5 missed on 3D_viapoint_1 #1).
constexpr int kEndCheckDensity = 8;
constexpr int kEndCheckIntervals = 1;  // at each end (measured: 6 removed 2 more of 9 misses, at +0.8 ms a cold plan)
constexpr double kEndCheckBand = 1e-3;
constexpr double kMissLimit = 10.0;
// The path evaluator's memo (rdmp_path.hpp): room for twice the grid's phase
// states (three or four per step) and the check's midpoints, and 16384 for
// the rest of a plan (the sub-stepped onset, kink and end intervals, EndStep,
// the rolled-out intervals; measured: a plan from a new phase computes 1700 -
// 10300 phase states in all at n = 300 on the insertion test model, the Angle
// benchmark's nominal and cold plans 4500 - 7100 together at n = 1000), at
// most 2^17 entries and about 2^22 values (an entry: 9 + 2 D).
int PathMemoCapacity(const SpeedProfileOptions& o, int dofs) {
  const int stride = o.check_geometry == CheckGeometry::kRollout ? o.check_subdivisions : 1;
  const double need = 2.0 * (3.0 * o.intervals * stride + 2.0 * o.intervals) + 16384.0;
  const double cap = std::min({need, 131072.0, 4194304.0 / (9.0 + 2.0 * dofs)});
  return std::max(16, static_cast<int>(cap));
}
// reuse_geometry: two paths share the reference's demonstration-frame path
// if their offsets Delta / S and demonstration-frame starts differ by at
// most this many units of rounding of the DOF's demonstrated positions
// (|y0_d| + range): a spatially scaled DOF's Delta = (g - y0) - S D is the
// rounding residue of its map (|Delta / S| <= eps |D|), not 0, so exact
// equality would almost never hold.
constexpr double kKeyRounding = 4.0;
}  // namespace

std::string ToString(ProfileDirection d) { return d == ProfileDirection::kForward ? "forward" : "backward"; }
bool FromString(const std::string& s, ProfileDirection* d) {
  if (s == "forward") { *d = ProfileDirection::kForward; return true; }
  if (s == "backward") { *d = ProfileDirection::kBackward; return true; }
  return false;
}

std::string ToString(CheckGeometry g) { return g == CheckGeometry::kRollout ? "rollout" : "interpolated"; }
bool FromString(const std::string& s, CheckGeometry* g) {
  if (s == "rollout") { *g = CheckGeometry::kRollout; return true; }
  if (s == "interpolated") { *g = CheckGeometry::kInterpolated; return true; }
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

double CubicHermiteSpeed(double dt, double l0, double l1, double r0, double r1, double tau, double* rate,
                         double* accel) {
  // l(tau) = l0 + r0 tau + c2 tau^2 + c3 tau^3.
  const double d = (l1 - l0) / dt;
  const double c2 = (3.0 * d - 2.0 * r0 - r1) / dt, c3 = (r0 + r1 - 2.0 * d) / (dt * dt);
  if (rate) *rate = r0 + tau * (2.0 * c2 + 3.0 * c3 * tau);
  if (accel) *accel = 2.0 * c2 + 6.0 * c3 * tau;
  return l0 + tau * (r0 + tau * (c2 + c3 * tau));
}

double CubicHermiteIntegral(double dt, double l0, double l1, double r0, double r1, double tau) {
  const double d = (l1 - l0) / dt;
  const double c2 = (3.0 * d - 2.0 * r0 - r1) / dt, c3 = (r0 + r1 - 2.0 * d) / (dt * dt);
  return tau * (l0 + tau * (0.5 * r0 + tau * (c2 / 3.0 + 0.25 * c3 * tau)));
}

double CubicHermiteTimeAt(double dt, double l0, double l1, double r0, double r1, double ds) {
  // The integral is nondecreasing in tau (speed >= 0): Newton inside a
  // bisection bracket.
  double lo = 0.0, hi = dt;
  if (!(ds > 0.0)) return 0.0;
  const double total = CubicHermiteIntegral(dt, l0, l1, r0, r1, dt);
  if (ds >= total) return dt;
  double tau = dt * ds / total;
  for (int it = 0; it < 100; ++it) {
    const double f = CubicHermiteIntegral(dt, l0, l1, r0, r1, tau) - ds;
    if (f > 0.0) hi = tau; else lo = tau;
    const double v = CubicHermiteSpeed(dt, l0, l1, r0, r1, tau);
    double next = v > 0.0 ? tau - f / v : 0.5 * (lo + hi);
    if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
    if (std::abs(next - tau) <= 1e-15 * dt || hi - lo <= 1e-15 * dt) return next;
    tau = next;
  }
  return tau;
}

namespace {
// The interval [sigma(i), sigma(i + 1)) holding sg (0 <= i < size - 1).
int KnotBefore(const Eigen::VectorXd& sigma, double sg) {
  const double* b = sigma.data();
  const int n = static_cast<int>(sigma.size()) - 1;
  return std::max(0, std::min(n - 1, static_cast<int>(std::upper_bound(b, b + n + 1, sg) - b) - 1));
}
}  // namespace

double SpeedProfile::SpeedAtTime(double t) const {
  const int n = points() - 1;
  if (n < 1 || !(t > 0.0)) return lambda.size() ? lambda(0) : 0.0;
  if (t >= time(n)) return lambda(n);
  const double* b = time.data();
  const int i = std::max(0, static_cast<int>(std::upper_bound(b, b + n + 1, t) - b) - 1);
  if (cubic())
    return CubicHermiteSpeed(time(i + 1) - time(i), lambda(i), lambda(i + 1), rate(i), rate(i + 1), t - time(i));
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
  if (cubic()) {  // the knots need not be uniform (a jerk profile's kink crossings, §12.8)
    const double sg = q * h;
    const int i = KnotBefore(sigma, sg);
    const double dt = time(i + 1) - time(i);
    const double tau =
        CubicHermiteTimeAt(dt, dir * lambda(i), dir * lambda(i + 1), dir * rate(i), dir * rate(i + 1), sg - sigma(i));
    return CubicHermiteSpeed(dt, lambda(i), lambda(i + 1), rate(i), rate(i + 1), tau);
  }
  const int i = std::min(n - 1, static_cast<int>(q));
  const double th = q - i;
  const double u = (1.0 - th) * lambda(i) * lambda(i) + th * lambda(i + 1) * lambda(i + 1);
  return dir * std::sqrt(std::max(0.0, u));
}

SpeedProfilePlanner::SpeedProfilePlanner(const RdmpModel& model, const SpeedProfileOptions& options)
    : model_(model),
      options_(options),
      system_(model),
      path_(system_, PathMemoCapacity(options, model.dofs())),
      rk4_(FixedStepMethod::kRk4, 1.0),
      D_(model.dofs()) {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("speed profile options: " + err);
  if (!model.options.speed_scales_forcing)
    throw InputError("speed profiles need option B (p = lambda f(z)): with p = f(z) lambda is no time scale and the "
                     "path depends on the speed");
  if (D_ > 64) throw InputError("speed profiles: at most 64 DOFs, the model has " + std::to_string(D_));
  n_ = options.intervals;
  m_ = options.check_subdivisions;
  stride_ = options.check_geometry == CheckGeometry::kRollout ? m_ : 1;
  const int M = n_ * stride_ + 1;
  const int ns = 1 + D_;
  vmax_ = Eigen::VectorXd::Constant(D_, kInf);
  amax_ = Eigen::VectorXd::Constant(D_, kInf);
  geometry_.state.resize(M, ns);
  geometry_.dy.resize(M, D_);
  geometry_.ddy.resize(M, D_);
  for (Eigen::VectorXd* v : {&end_x0_, &end_a_, &end_scale_}) v->resize(ns);
  if (options.check_geometry == CheckGeometry::kInterpolated && m_ > 1) {
    fdy_.resize(n_ * m_ + 1, D_);
    fddy_.resize(n_ * m_ + 1, D_);
    fine_state_.resize(n_);
    kink_.resize(n_);
    roots_.resize(system_.num_roots());
    roots_next_.resize(system_.num_roots());
    xprev_.resize(ns);
    for (Eigen::VectorXd* v : {&tmp_, &k2_, &k3_, &k4_}) v->resize(ns);
    // The quintic through (ybar', d ybar'/d theta) at theta = 0, 1/2, 1:
    // cardinal weights of the six data at the check points, and of its
    // derivative.
    Eigen::MatrixXd A(6, 6);
    const double nodes[3] = {0.0, 0.5, 1.0};
    for (int c = 0; c < 3; ++c)
      for (int q = 0; q < 6; ++q) {
        A(c, q) = std::pow(nodes[c], q);
        A(3 + c, q) = q == 0 ? 0.0 : q * std::pow(nodes[c], q - 1);
      }
    const Eigen::MatrixXd Ainv = A.inverse();
    for (int a = 0; a < 3; ++a) {  // the cubic through grid points a'..a'+3 at t = a + k/m
      lagrange_[a].resize(m_ + 1, 4);
      for (int k = 0; k <= m_; ++k) {
        const double t = a + static_cast<double>(k) / m_;
        lagrange_[a].row(k) << -(t - 1) * (t - 2) * (t - 3) / 6, t * (t - 2) * (t - 3) / 2, -t * (t - 1) * (t - 3) / 2,
            t * (t - 1) * (t - 2) / 6;
      }
    }
    hermite_.resize(m_ + 1, 4);  // cubic Hermite: h00, h10, h01, h11
    for (int k = 0; k <= m_; ++k) {
      const double t = static_cast<double>(k) / m_, t2 = t * t, t3 = t2 * t;
      hermite_.row(k) << 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2;
    }
    {
      // The quartic through the same data without the midpoint's derivative:
      // the weights of its derivative at the midpoint (the error indicator).
      Eigen::Matrix<double, 5, 5> B;
      for (int q = 0; q < 5; ++q) {
        for (int c = 0; c < 3; ++c) B(c, q) = std::pow(nodes[c], q);
        B(3, q) = q == 1 ? 1.0 : 0.0;
        B(4, q) = q;
      }
      Eigen::Matrix<double, 1, 5> dv;
      for (int q = 0; q < 5; ++q) dv(q) = q == 0 ? 0.0 : q * std::pow(0.5, q - 1);
      quartic_mid_ = (dv * B.inverse()).transpose();
    }
    quintic_.resize(m_ + 1, 6);
    dquintic_.resize(m_ + 1, 6);
    for (int k = 0; k <= m_; ++k) {
      const double t = static_cast<double>(k) / m_;
      Eigen::Matrix<double, 1, 6> v, dv;
      for (int q = 0; q < 6; ++q) {
        v(q) = std::pow(t, q);
        dv(q) = q == 0 ? 0.0 : q * std::pow(t, q - 1);
      }
      quintic_.row(k) = v * Ainv;
      dquintic_.row(k) = dv * Ainv;
    }
  }
  const int onset = 2 * std::min(kEndCheckIntervals, n_);
  if (options.reuse_geometry) {
    for (Reference& r : ref_) {
      r.edy.assign(static_cast<size_t>(onset), Eigen::MatrixXd(m_ * kEndCheckDensity + 1, D_));
      r.eddy.assign(static_cast<size_t>(onset), Eigen::MatrixXd(m_ * kEndCheckDensity + 1, D_));
      r.eready.assign(static_cast<size_t>(onset), 0);
      r.geometry.state.resize(M, ns);
      r.geometry.dy.resize(M, D_);
      r.geometry.ddy.resize(M, D_);
      r.kink.resize(kink_.size());
      if (fdy_.size()) {
        r.fine.resize(n_);
        for (Eigen::MatrixXd* a : {&r.qdy, &r.qddy, &r.rdy, &r.rddy}) a->resize(n_ * (m_ + 1), D_);
        r.miss.resize(n_, D_);
      }
      for (Eigen::VectorXd* v : {&r.S, &r.q, &r.ybar0, &r.kappa, &r.yfrom}) v->resize(D_);
    }
    for (Eigen::VectorXd* v : {&key_S_, &key_q_, &key_ybar0_, &key_kappa_, &scale_}) v->resize(D_);
    scale_.setOnes();
  }
  for (Eigen::VectorXd* v : {&ubar_, &kmin_, &kmax_, &u_, &cv_, &ca_}) v->resize(n_ + 1);
  x_.resize(n_);
  xdot_.resize(ns);
  xs_.resize(ns);
  rv_.resize(m_ + 1);
  ra_.resize(m_ + 1);
  theta_.resize(m_ + 1);
  for (int k = 0; k <= m_; ++k) theta_(k) = static_cast<double>(k) / std::max(m_, 1);
  uk_.resize(m_ + 1);
  sqrt_uk_.resize(m_ + 1);
  end_dy_.assign(static_cast<size_t>(onset), Eigen::MatrixXd(m_ * kEndCheckDensity + 1, D_));
  end_ddy_.assign(static_cast<size_t>(onset), Eigen::MatrixXd(m_ * kEndCheckDensity + 1, D_));
  end_ready_.assign(static_cast<size_t>(onset), 0);
  end_w_.resize(m_ * kEndCheckDensity + 1);
  ddy_.resize(D_);
  SpeedProfile& p = profile_;
  p.alpha_z = model.options.alpha_z;
  p.start_state.resize(ns);
  p.end_state.resize(ns);
  p.sigma.resize(n_ + 1);
  p.lambda.resize(n_ + 1);
  p.lambda_dot.resize(n_);
  p.time.resize(n_ + 1);
  p.velocity_ratio.resize(n_ + 1, D_);
  p.acceleration_ratio.resize(n_ + 1, D_);
  p.message.reserve(512);
  Eigen::VectorXd x0(ns);
  system_.InitialState(x0);
  rk4_.Reset(path_, 0.0, x0);  // sizes the stepper's buffers once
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
  for (Eigen::Index j = 0; j < limits.jmax.size(); ++j)
    if (limits.jmax(j) < kInf)
      throw InputError("jerk limits need the jerk-limited planner (jerk_profile.hpp): reachability profiles have an "
                       "impulsive jerk");
  vmax_ = limits.vmax;
  if (limits.amax.size() == 0) amax_.setConstant(kInf); else amax_ = limits.amax;
  have_factors_ = false;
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
  const int M = n_ * stride_ + 1;
  const double hf = length / (n_ * stride_);
  if (kink_.size()) kink_.setZero();
  std::fill(end_ready_.begin(), end_ready_.end(), 0);
  geometry_.step = hf;
  h_ = length / n_;
  path_.SetSpeed(dir);
  if (options_.reuse_geometry) {
    PathKey(x_from);
    if (MapReference(direction, x_from)) return true;
  }
  rk4_.Reset(path_, 0.0, x_from);  // no allocation: same size as at construction
  roots_ready_ = false;
  for (int k = 0; k < M; ++k) {
    // The last point is put exactly on the phase's end (the RK4 phase is
    // exact up to rounding: ds/dsigma is constant).
    xs_ = rk4_.state();
    if (k == M - 1) xs_(0) = s_end;
    geometry_.state.row(k) = xs_.transpose();
    const Eigen::VectorXd& xk = xs_;
    path_.PathDerivatives(xk, xdot_, ddy_.data());
    for (int j = 0; j < D_; ++j) {
      geometry_.dy(k, j) = xdot_(1 + j);
      geometry_.ddy(k, j) = ddy_(j);
    }
    if (!geometry_.dy.row(k).allFinite() || !geometry_.ddy.row(k).allFinite()) {
      Fail(k * hf, "the model's path is not finite at phase z = %.9g", std::tanh(xk(0)));
      return false;
    }
    const bool first_interval = k < stride_;
    if (k + 1 < M &&
        !(kink_.size() ? StepResolvingKinks(k, hf) : (first_interval ? EndStep(hf) : rk4_.Step(hf)))) {
      Fail(k * hf, "the model's path leaves the finite range after phase z = %.9g", std::tanh(xk(0)));
      return false;
    }
  }
  if (options_.reuse_geometry) StoreReference(direction, x_from);
  return true;
}

// reuse_geometry (docs/formulation.md §12.6). Per DOF the executed position
// is y = y0 + S (ybar - y0_d) + Delta sigma(z), and d ybar / dt = lambda
// phi(ybar) L(ybar) + p(z) involves neither S nor Delta (with kappa fixed:
// the normalised LDE form's 1 / A_d; the printed form's S / |A_d| is part of
// the key). The RK4 rollout in the executed frame, mapped to ybar, depends
// on S and Delta only through Delta / S (every stage's ybar is ybar_k plus
// stage terms in G and Delta / S times differences of sigma), and so do the
// kink tests (the roots are demonstration-frame). For equal keys the
// executed geometry is therefore the reference's scaled by r = S / S_ref:
// y - y_from, ybar' and ybar'' (including the Jacobian's d/ds terms, each
// S times a function of ybar, s and Delta / S) - exactly in exact
// arithmetic; a few roundings apart in floating point.
void SpeedProfilePlanner::PathKey(const ConstVecRef& x_from) {
  const RdmpOptions& o = model_.options;
  for (int j = 0; j < D_; ++j) {
    const DofMap& m = system_.map(j);
    key_S_(j) = m.S;
    key_q_(j) = m.delta / m.S;
    key_ybar0_(j) = system_.DemoFrame(j, x_from);
    key_kappa_(j) = o.alpha_y * rdmp_kernel::Kappa(o.lde_form, model_.amplitude[static_cast<size_t>(j)].amplitude, m.S);
  }
}

bool SpeedProfilePlanner::MapReference(ProfileDirection direction, const ConstVecRef& x_from) {
  Reference& ref = ref_[direction == ProfileDirection::kForward ? 0 : 1];
  if (!ref.valid || !(x_from(0) == ref.s0)) return false;
  constexpr double eps = std::numeric_limits<double>::epsilon();
  for (int j = 0; j < D_; ++j) {
    const DofAmplitude& a = model_.amplitude[static_cast<size_t>(j)];
    const double tol = kKeyRounding * eps * (std::abs(a.y0) + a.range);
    if (!(key_kappa_(j) == ref.kappa(j)) || !(std::abs(key_q_(j) - ref.q(j)) <= tol) ||
        !(std::abs(key_ybar0_(j) - ref.ybar0(j)) <= tol))
      return false;
    scale_(j) = key_S_(j) / ref.S(j);
    if (!std::isfinite(scale_(j)) || scale_(j) == 0.0) return false;
  }
  const PathGeometry& r = ref.geometry;
  PathGeometry& g = geometry_;
  const Eigen::Index M = g.state.rows();
  g.state.col(0) = r.state.col(0);  // the phase: the same RK4 arithmetic from the same s0
  for (int j = 0; j < D_; ++j) {
    const double c = scale_(j), y0 = x_from(1 + j), y0r = ref.yfrom(j);
    for (Eigen::Index k = 0; k < M; ++k) {
      g.state(k, 1 + j) = y0 + c * (r.state(k, 1 + j) - y0r);
      g.dy(k, j) = c * r.dy(k, j);
      g.ddy(k, j) = c * r.ddy(k, j);
    }
  }
  if (kink_.size()) kink_ = ref.kink;
  plan_ref_ = &ref;
  profile_.geometry_reused = true;
  return true;
}

void SpeedProfilePlanner::StoreReference(ProfileDirection direction, const ConstVecRef& x_from) {
  const bool fwd = direction == ProfileDirection::kForward;
  Reference& ref = ref_[fwd ? 0 : 1];
  // A path from the phase's end (a plan from rest at the start or the goal,
  // the re-plans after a new goal or start) is kept against a mid-run
  // plan's (a stop, a swap from the current state), whose start phase
  // hardly recurs.
  const bool from_end = x_from(0) == (fwd ? model_.s_start : -model_.s_start);
  if (ref.valid && ref.from_end && !from_end) return;
  // Same sizes as at construction: the assignments do not allocate.
  ref.geometry.state = geometry_.state;
  ref.geometry.dy = geometry_.dy;
  ref.geometry.ddy = geometry_.ddy;
  if (kink_.size()) ref.kink = kink_;
  if (ref.fine.size()) ref.fine.setZero();
  std::fill(ref.eready.begin(), ref.eready.end(), 0);
  ref.S = key_S_;
  ref.q = key_q_;
  ref.ybar0 = key_ybar0_;
  ref.kappa = key_kappa_;
  ref.yfrom = x_from.tail(D_);
  ref.s0 = x_from(0);
  ref.valid = true;
  ref.from_end = from_end;
  scale_.setOnes();
  plan_ref_ = &ref;
}

void PathPeaks(const PathGeometry& g, Eigen::VectorXd* vpeak, Eigen::VectorXd* apeak) {
  const Eigen::Index M = g.dy.rows();
  *vpeak = g.dy.cwiseAbs().colwise().maxCoeff().transpose();
  *apeak = g.ddy.middleRows(M / 20, M - M / 10).cwiseAbs().colwise().maxCoeff().transpose();
}

bool SpeedProfilePlanner::EndStep(double dt) {
  // At a phase end the gating's onset makes the path singular (v ~ d^(1/2m)
  // at a distance d from the end): uniform RK4 steps lose their order there
  // (error ~ h^(1 + 1/2m)), and an error made in the path's first interval
  // is carried along the whole path (in the last one it stays local, where
  // the motion comes to rest). Step doubling: one step of d against two of d / 2,
  // accepted when they agree to kEndStepTolerance of the state scale,
  // otherwise halved; the accepted steps form a graded mesh towards the end.
  end_x0_ = rk4_.state();
  path_.StateScale(end_scale_);
  double remaining = dt, d = dt;
  const double dmin = dt * 1e-14;
  while (remaining > 0.0) {
    d = std::min(d, remaining);
    rk4_.Reset(path_, 0.0, end_x0_);
    if (!rk4_.Step(d)) return false;
    end_a_ = rk4_.state();
    rk4_.Reset(path_, 0.0, end_x0_);
    if (!rk4_.Step(0.5 * d) || !rk4_.Step(0.5 * d)) return false;
    double err = 0.0;
    for (Eigen::Index q = 0; q < end_a_.size(); ++q)
      err = std::max(err, std::abs(rk4_.state()(q) - end_a_(q)) / std::max(end_scale_(q), 1e-300));
    if (!std::isfinite(err)) return false;
    if (err <= kEndStepTolerance || d <= dmin) {
      end_x0_ = rk4_.state();
      remaining = d >= remaining ? 0.0 : remaining - d;
      if (err < kEndStepTolerance / 1024.0) d *= 4.0;
      else if (err < kEndStepTolerance / 32.0) d *= 2.0;
    } else {
      d *= 0.5;
    }
  }
  rk4_.Reset(path_, 0.0, end_x0_);
  return true;
}

bool SpeedProfilePlanner::StepResolvingKinks(int k, double dt) {
  // RK4 across a kink of the right-hand side (the stabilised LDE's, where
  // a root of the system changes sign) is only O(dt^2) accurate: such a
  // step is redone in m sub-steps, and the sub-step with the kink in m more
  // (error O((dt / m^2)^2) of the jump in the derivative).
  const int nk = 2 * D_;  // the LDE's kinks (the phase ends are the path's ends)
  auto crossed = [&] {
    for (int r = 0; r < nk; ++r)
      if (roots_(r) * roots_next_(r) < 0.0) return true;
    return false;
  };
  // The plain step is RK4 written out with k1 = the derivative at the grid
  // point (xdot_, evaluated for ybar' already): the same arithmetic as
  // FixedStepIntegrator::Step, one evaluation fewer.
  if (k == 0) {
    // The path's first interval, from a phase end: singular (EndStep); no
    // kink of the LDE that close to the end is resolved separately.
    kink_(k) = 1;
    roots_ready_ = false;
    return EndStep(dt);
  }
  xprev_ = rk4_.state();
  // The roots at the grid point: those of the previous plain step's end
  // state (the same state), or evaluated.
  if (roots_ready_) roots_.swap(roots_next_); else path_.Roots(0.0, xprev_, roots_);
  roots_ready_ = false;
  // The roots are also evaluated at the stages' states: a path that crosses
  // a kink and comes back within one step (grazing y0 or g) is caught there.
  // At the path's ends the gating's onset makes ybar's derivatives singular:
  // there the step is always taken in sub-steps.
  bool kink = k < kOnsetIntervals || k >= n_ - kOnsetIntervals;
  if (!kink) {
    const Eigen::Index ns = xprev_.size();
    const double hh = 0.5 * dt, h6 = dt / 6.0;
    for (Eigen::Index q = 0; q < ns; ++q) tmp_(q) = xprev_(q) + hh * xdot_(q);
    path_.Roots(0.0, tmp_, roots_next_);
    kink = kink || crossed();
    path_.Derivatives(0.0, tmp_, k2_);
    for (Eigen::Index q = 0; q < ns; ++q) tmp_(q) = xprev_(q) + hh * k2_(q);
    path_.Roots(0.0, tmp_, roots_next_);
    kink = kink || crossed();
    path_.Derivatives(0.0, tmp_, k3_);
    for (Eigen::Index q = 0; q < ns; ++q) tmp_(q) = xprev_(q) + dt * k3_(q);
    path_.Derivatives(0.0, tmp_, k4_);
    for (Eigen::Index q = 0; q < ns; ++q) tmp_(q) = xprev_(q) + h6 * (xdot_(q) + 2.0 * k2_(q) + 2.0 * k3_(q) + k4_(q));
    if (!tmp_.allFinite()) return false;
  }
  if (!kink) {
    path_.Roots(0.0, tmp_, roots_next_);
    if (!crossed()) {
      rk4_.Reset(path_, 0.0, tmp_);
      roots_ready_ = true;
      return true;
    }
  }
  kink_(k) = 1;
  rk4_.Reset(path_, 0.0, xprev_);
  const double ds = dt / m_;
  for (int q = 0; q < m_; ++q) {
    xprev_ = rk4_.state();
    path_.Roots(0.0, xprev_, roots_);
    if (!rk4_.Step(ds)) return false;
    path_.Roots(0.0, rk4_.state(), roots_next_);
    if (!crossed()) continue;
    rk4_.Reset(path_, 0.0, xprev_);
    for (int r = 0; r < m_; ++r)
      if (!rk4_.Step(ds / m_)) return false;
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

bool SpeedProfilePlanner::Reachability(double u0, bool stop) {
  const PathGeometry& g = geometry_;
  const double h = h_;
  const double ms2 = options_.max_speed < kInf ? options_.max_speed * options_.max_speed : kUnbounded;
  for (int i = 0; i <= n_; ++i) {
    double ub = ms2;
    for (int j = 0; j < D_; ++j) {
      const double v = std::abs(g.dy(i * stride_, j));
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
    const int f0 = i * stride_, f1 = (i + 1) * stride_;
    for (int j = 0; j < D_; ++j) {
      if (!(amax_(j) < kInf)) continue;
      st.Add(g.dy(f0, j), g.ddy(f0, j), amax_(j) * ca_(i));
      st.Add(g.dy(f1, j) + 2.0 * h * g.ddy(f1, j), g.ddy(f1, j), amax_(j) * ca_(i + 1));
    }
    // u_i + 2 h x_i in K_{i+1}.
    st.al[st.nl] = -0.5 / h; st.bl[st.nl++] = 0.5 * kmin_(i + 1) / h;
    st.ah[st.nh] = -0.5 / h; st.bh[st.nh++] = 0.5 * kmax_(i + 1) / h;
  };
  const double end_cap = options_.end_at_rest || stop ? 0.0 : ubar_(n_);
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
  // A braking profile starts at the speed the motion has (a state between
  // another profile's grid points, where that profile's check holds): the
  // new grid's discrete constraints and tightening may cap K_0 below it
  // (measured: 4e-5 to 1e-3 relative); it brakes from there.
  if ((!stop && u0 > kmax_(0) * (1.0 + 1e-12)) || u0 < kmin_(0) * (1.0 - 1e-12)) {
    Fail(0.0, "the initial speed |lambda| = %.9g is outside the speeds from which the limits can be met "
         "(|lambda| in [%.9g, %.9g])", std::sqrt(u0), std::sqrt(kmin_(0)), std::sqrt(kmax_(0)));
    return false;
  }
  u_(0) = stop ? u0 : std::min(std::max(u0, kmin_(0)), kmax_(0));
  profile_.end_point = n_;
  for (int i = 0; i < n_; ++i) {
    if (stop && !(u_(i) > 0.0)) {
      // At rest: the braking profile ends here.
      profile_.end_point = i;
      for (int k = i; k < n_; ++k) {
        x_(k) = 0.0;
        u_(k + 1) = 0.0;
      }
      return true;
    }
    build(i);
    double x;
    if (stop) {
      // The hardest admissible deceleration, but not past rest.
      x = std::max(st.MinX(u_(i)), -0.5 * u_(i) / h);
      x = std::min(x, st.MaxX(u_(i)));
    } else {
      x = st.MaxX(u_(i));
      x = std::max(x, st.MinX(u_(i)));  // only rounding can make them cross: u_i is in K_i
    }
    double un = std::min(std::max(u_(i) + 2.0 * h * x, kmin_(i + 1)), kmax_(i + 1));
    un = std::max(0.0, un);
    x_(i) = (un - u_(i)) / (2.0 * h);
    u_(i + 1) = un;
    if (stop) continue;
    if (!(u_(i) > 0.0) && !(un > 0.0)) {
      // lambda = 0 on a whole interval: the motion would never get through.
      int worst = -1;
      for (int j = 0; j < D_; ++j)
        if (vmax_(j) == 0.0 && (g.dy(i * stride_, j) != 0.0 || g.dy((i + 1) * stride_, j) != 0.0)) worst = j;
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
      p.time(i + 1) = i < p.end_point ? p.time(i) + 2.0 * h / (a + b) : p.time(i);
    }
    const int f = i * stride_;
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
  p.end_state = geometry_.state.row(p.end_point * stride_).transpose();
}

// The largest value of a smooth function sampled at m + 1 equally spaced
// points r[0..m]: the samples' maximum, and at every interior local maximum
// the vertex of the parabola through it and its two neighbours (the
// function exceeds its samples by O(spacing^2) there; the vertex is exact to
// O(spacing^3)). A maximum in the first or last sub-interval has its
// largest sample at the interval's end, where the limit binds (measured: 4e-5
// above the samples on 3D_sink #2): there the parabola through the end and
// its two inner neighbours, if its vertex lies in that sub-interval.
double SampledMax(const double* r, int m, bool end_vertices) {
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
  if (end_vertices && m >= 2) {
    for (int e = 0; e < 2; ++e) {
      const int k = e == 0 ? 1 : m - 1;  // centre of the end triple
      const double c = 2.0 * r[k] - r[k - 1] - r[k + 1];
      const double d = r[k + 1] - r[k - 1];  // vertex at s = d / 2c from r[k]
      const bool toward_end = e == 0 ? (d < 0.0 && r[0] >= r[1]) : (d > 0.0 && r[m] >= r[m - 1]);
      if (c > 0.0 && toward_end && std::abs(d) > c && std::abs(d) <= 2.0 * c)
        best = std::max(best, r[k] + d * d / (8.0 * c));
    }
  }
  return best;
}

namespace {
// The interpolation error estimates of kInterpolated are leading terms
// (differences for derivatives); this factor covers the terms neglected.
constexpr double kErrorSafety = 10.0;
// Largest |cubic through 4 equispaced values| over [0, 1] relative to the
// largest value (the Lebesgue constant of the nodes -1, 0, 1, 2 on [0, 1] is
// 1.25; of 0..3 on [0, 1] 1.63), and the largest |Hermite basis h10, h11| (4/27).
constexpr double kLebesgue = 1.64;
constexpr double kHermiteSlope = 4.0 / 27.0;
// The margin on the cheap interpolants' error estimates (each already
// kErrorSafety times its leading term) when they decide that an interval
// needs no exact geometry: their actual error was up to 10 times the
// leading term away from the path's ends (Angle, n = 1000).
constexpr double kSkipSafety = 10.0;

}  // namespace

void SpeedProfilePlanner::InterpolationError(int i, int j, double* e1, double* e2) const {
  // Cubic Hermite of ybar' from (ybar', ybar''): error <= h^4 / 384 |ybar^(5)|,
  // with h^3 ybar^(5) ~ the third difference of ybar''. The cubic through
  // four grid values of ybar'': error <= h^4 / 24 |ybar^(6)| (node product
  // <= 1 on the interval), h^4 ybar^(6) ~ the fourth difference.
  const double* d = geometry_.ddy.col(j).data();
  const int a = std::min(std::max(i - 1, 0), n_ - 3);
  const int b = std::min(std::max(i - 2, 0), n_ - 4);
  const double d3 = std::abs(d[a + 3] - 3.0 * d[a + 2] + 3.0 * d[a + 1] - d[a]);
  const double d4 = std::abs(d[b + 4] - 4.0 * d[b + 3] + 6.0 * d[b + 2] - 4.0 * d[b + 1] + d[b]);
  *e1 = kErrorSafety * h_ * d3 / 384.0;
  *e2 = kErrorSafety * d4 / 24.0;
}

bool SpeedProfilePlanner::FineFromReference(int i, int kind) {
  if (!plan_ref_ || !(plan_ref_->fine(i) & kind)) return false;
  const Eigen::MatrixXd& rdy = kind == 1 ? plan_ref_->qdy : plan_ref_->rdy;
  const Eigen::MatrixXd& rddy = kind == 1 ? plan_ref_->qddy : plan_ref_->rddy;
  for (int j = 0; j < D_; ++j) {
    const double c = scale_(j);
    for (int k = 0; k <= m_; ++k) {
      fdy_(i * m_ + k, j) = c * rdy(i * (m_ + 1) + k, j);
      fddy_(i * m_ + k, j) = c * rddy(i * (m_ + 1) + k, j);
    }
  }
  fine_state_(i) = kind;
  ++profile_.reused_intervals;
  return true;
}

void SpeedProfilePlanner::FineToReference(int i, int kind) {
  if (!plan_ref_) return;
  Eigen::MatrixXd& rdy = kind == 1 ? plan_ref_->qdy : plan_ref_->rdy;
  Eigen::MatrixXd& rddy = kind == 1 ? plan_ref_->qddy : plan_ref_->rddy;
  for (int j = 0; j < D_; ++j) {
    const double c = 1.0 / scale_(j);
    for (int k = 0; k <= m_; ++k) {
      rdy(i * (m_ + 1) + k, j) = c * fdy_(i * m_ + k, j);
      rddy(i * (m_ + 1) + k, j) = c * fddy_(i * m_ + k, j);
    }
  }
  plan_ref_->fine(i) |= kind;
}

double SpeedProfilePlanner::InterpolateInterval(int i) {
  double midpoint_error = 0.0;
  if (FineFromReference(i, 1)) {
    for (int j = 0; j < D_; ++j)
      if (amax_(j) < kInf) midpoint_error = std::max(midpoint_error, std::abs(scale_(j)) * plan_ref_->miss(i, j) / amax_(j));
    ++profile_.midpoint_intervals;
    return midpoint_error;
  }
  // ybar' and ybar'' at the interval's midpoint from the right-hand side and
  // Jacobian.
  const PathGeometry& g = geometry_;
  // The state at the midpoint: the cubic Hermite interpolant of the path
  // through the grid states and their derivatives (ybar'; the phase is
  // linear in sigma), error h^4 / 384 |y''''|: far below the tolerance.
  // The phase with the grid step's arithmetic for its RK4 midpoint stage
  // (StepResolvingKinks), so that the path evaluator's memo holds it.
  const double hh = 0.5 * h_;
  xs_(0) = g.state(i, 0) + hh * (path_.speed() * model_.options.alpha_z);
  for (int j = 0; j < D_; ++j)
    xs_(1 + j) = 0.5 * (g.state(i, 1 + j) + g.state(i + 1, 1 + j)) + 0.125 * h_ * (g.dy(i, j) - g.dy(i + 1, j));
  path_.PathDerivatives(xs_, xdot_, ddy_.data());
  Eigen::Matrix<double, 6, 1> data;
  for (int j = 0; j < D_; ++j) {
    data << g.dy(i, j), xdot_(1 + j), g.dy(i + 1, j), h_ * g.ddy(i, j), h_ * ddy_(j),
        h_ * g.ddy(i + 1, j);
    for (int k = 0; k <= m_; ++k) {
      fdy_(i * m_ + k, j) = quintic_.row(k).dot(data);
      fddy_(i * m_ + k, j) = dquintic_.row(k).dot(data) / h_;
    }
    // The quartic without the midpoint's ybar'' misses it by about its own
    // error, an upper estimate of the quintic's.
    const double miss = std::abs(quartic_mid_(0) * data(0) + quartic_mid_(1) * data(1) + quartic_mid_(2) * data(2) +
                                 quartic_mid_(3) * data(3) + quartic_mid_(4) * data(5) - data(4)) / h_;
    midpoint_error = std::max(midpoint_error, amax_(j) < kInf ? miss / amax_(j) : 0.0);
    if (plan_ref_) plan_ref_->miss(i, j) = miss / std::abs(scale_(j));
  }
  fine_state_(i) = 1;
  ++profile_.midpoint_intervals;
  FineToReference(i, 1);
  return midpoint_error;
}

void SpeedProfilePlanner::RollOutInterval(int i) {
  ++profile_.rolled_out_intervals;
  if (FineFromReference(i, 2)) return;
  const double hf = h_ / m_;
  xs_ = geometry_.state.row(i).transpose();
  rk4_.Reset(path_, 0.0, xs_);  // same size as at construction: no allocation
  for (int k = 0; k <= m_; ++k) {
    xs_ = rk4_.state();
    path_.PathDerivatives(xs_, xdot_, ddy_.data());
    for (int j = 0; j < D_; ++j) {
      fdy_(i * m_ + k, j) = xdot_(1 + j);
      fddy_(i * m_ + k, j) = ddy_(j);
    }
    if (k < m_) {
      if (i == 0) EndStep(hf);
      else rk4_.Step(hf);
    }
  }
  // The grid points themselves keep the grid's values (the ratios there are
  // those the passes constrained).
  fdy_.row(i * m_) = geometry_.dy.row(i);
  fddy_.row(i * m_) = geometry_.ddy.row(i);
  fdy_.row((i + 1) * m_) = geometry_.dy.row(i + 1);
  fddy_.row((i + 1) * m_) = geometry_.ddy.row(i + 1);
  fine_state_(i) = 2;
  FineToReference(i, 2);
}

void SpeedProfilePlanner::EndIntervalRatios(int i, double* rv, double* ra) {
  const int half = static_cast<int>(end_ready_.size()) / 2;
  const size_t e = static_cast<size_t>(i < half ? i : half + i - (n_ - half));
  const int K = m_ * kEndCheckDensity;
  const PathGeometry& g = geometry_;
  Eigen::MatrixXd& dy = end_dy_[e];
  Eigen::MatrixXd& ddy = end_ddy_[e];
  if (!end_ready_[e] && plan_ref_ && plan_ref_->eready[e]) {
    for (int j = 0; j < D_; ++j) {  // mapped: the reference's, scaled (as the grid geometry)
      dy.col(j) = scale_(j) * plan_ref_->edy[e].col(j);
      ddy.col(j) = scale_(j) * plan_ref_->eddy[e].col(j);
    }
    end_ready_[e] = 1;
  }
  if (!end_ready_[e]) {
    // Rolled out from the grid point (EndStep next to the singular end),
    // the interval's own grid points keep the grid's values.
    xs_ = g.state.row(i * stride_).transpose();
    rk4_.Reset(path_, 0.0, xs_);  // same size as at construction: no allocation
    const double hs = h_ / K;
    for (int k = 0; k <= K; ++k) {
      if (k > 0 && k < K) {
        xs_ = rk4_.state();
        path_.PathDerivatives(xs_, xdot_, ddy_.data());
        for (int j = 0; j < D_; ++j) {
          dy(k, j) = xdot_(1 + j);
          ddy(k, j) = ddy_(j);
        }
      }
      const bool singular_step = (i == 0 && k == 0) || (i == n_ - 1 && k == K - 1);
      if (k < K && !(singular_step ? EndStep(hs) : rk4_.Step(hs))) return;  // the path's check reports it
    }
    dy.row(0) = g.dy.row(i * stride_);
    ddy.row(0) = g.ddy.row(i * stride_);
    dy.row(K) = g.dy.row((i + 1) * stride_);
    ddy.row(K) = g.ddy.row((i + 1) * stride_);
    if (!dy.allFinite() || !ddy.allFinite()) return;
    end_ready_[e] = 1;
    if (plan_ref_) {
      for (int j = 0; j < D_; ++j) {
        plan_ref_->edy[e].col(j) = dy.col(j) / scale_(j);
        plan_ref_->eddy[e].col(j) = ddy.col(j) / scale_(j);
      }
      plan_ref_->eready[e] = 1;
    }
  }
  double* w = end_w_.data();
  for (int j = 0; j < D_; ++j) {
    const bool hv = vmax_(j) < kInf, ha = amax_(j) < kInf;
    for (int pass = 0; pass < 2; ++pass) {
      if (pass == 0 ? !hv : !ha) continue;
      for (int k = 0; k <= K; ++k) {
        const double th = static_cast<double>(k) / K;
        const double u = std::max(0.0, (1.0 - th) * u_(i) + th * u_(i + 1));
        w[k] = pass == 0 ? std::sqrt(u) * std::abs(dy(k, j)) / vmax_(j) : std::abs(x_(i) * dy(k, j) + u * ddy(k, j)) / amax_(j);
      }
      double& r = pass == 0 ? *rv : *ra;
      r = std::max(r, SampledMax(w, K));
    }
  }
}

double SpeedProfilePlanner::DenseCheck(bool tighten) {
  const bool interp = options_.check_geometry == CheckGeometry::kInterpolated;
  const Eigen::MatrixXd& fdy = interp ? fdy_ : geometry_.dy;
  const Eigen::MatrixXd& fddy = interp ? fddy_ : geometry_.ddy;
  const PathGeometry& g = geometry_;
  double worst = std::max(profile_.velocity_ratio.maxCoeff(), profile_.acceleration_ratio.maxCoeff());
  const double trigger = 1.0 + 0.1 * options_.tolerance;
  if (m_ < 2) return worst;
  double* wv = rv_.data();
  double* wa = ra_.data();
  for (int i = 0; i < n_; ++i) {
    double rv = 0.0, ra = 0.0;
    // u at the interval's check points (linear in sigma), and its root:
    // computed once per interval, when first needed.
    bool have_u = false, have_sqrt_u = false;
    const auto u_at = [&]() -> const double* {
      if (!have_u) {
        for (int k = 0; k <= m_; ++k) uk_(k) = std::max(0.0, (1.0 - theta_(k)) * u_(i) + theta_(k) * u_(i + 1));
        have_u = true;
      }
      return uk_.data();
    };
    const auto sqrt_u_at = [&]() -> const double* {
      if (!have_sqrt_u) {
        const double* u = u_at();
        for (int k = 0; k <= m_; ++k) sqrt_uk_(k) = std::sqrt(u[k]);
        have_sqrt_u = true;
      }
      return sqrt_uk_.data();
    };
    bool fine = !interp;  // sample the fine geometry (fdy, fddy)
    if (interp) {
      // Bounds of each ratio over the interval from the grid values, the
      // interpolants' largest overshoot and the error estimates. Bounded below
      // the limits: not sampled. Only a velocity ratio can exceed: sampled
      // on the cubic Hermite interpolant of ybar' (grid data suffice). An
      // acceleration ratio can: the midpoint's exact geometry and the
      // quintic, or the rollout at the path's ends and at kinks.
      const double umax = std::max(u_(i), u_(i + 1)), ua = std::sqrt(umax), xa = std::abs(x_(i));
      const int a = std::min(std::max(i - 1, 0), n_ - 3);
      const bool edge = kink_(i) || i < kOnsetIntervals || i >= n_ - kOnsetIntervals || n_ < 4;
      bool exact = false, vsample = false;
      for (int j = 0; j < D_; ++j) {
        const bool hv = vmax_(j) < kInf, ha = amax_(j) < kInf;
        if (!hv && !ha) continue;
        double e1 = kInf, e2 = kInf;
        if (n_ >= 4) InterpolationError(i, j, &e1, &e2);
        const double vb = std::max(std::abs(g.dy(i, j)), std::abs(g.dy(i + 1, j))) +
                          kHermiteSlope * h_ * (std::abs(g.ddy(i, j)) + std::abs(g.ddy(i + 1, j))) + e1;
        if (hv && ua * vb / vmax_(j) > trigger) {
          // The sampled ratio may be off by its error: with the tightening's
          // trigger at tolerance / 10 the error may use 0.3 of the tolerance
          // (the estimate's actual/estimated ratio was <= 2.1 away from the
          // path's ends: the result stays within 0.73 tolerance).
          if (edge || ua * e1 / vmax_(j) > 0.3 * options_.tolerance) exact = true; else vsample = true;
        }
        if (ha && !exact) {
          double db = 0.0;
          for (int q = 0; q < 4 && n_ >= 3; ++q) db = std::max(db, std::abs(g.ddy(a + q, j)));
          db = db * kLebesgue + e2;
          if ((xa * vb + umax * db) / amax_(j) > trigger) {
            // The loose bound does not decide: sample the cheap interpolants
            // (cubic Hermite ybar', the cubic through four grid values of
            // ybar'') with a margin of kSkipSafety times their error estimate.
            if (edge) {
              exact = true;
            } else {
              const Eigen::MatrixXd& L = lagrange_[i - a];
              const double p0 = g.dy(i, j), p1 = g.dy(i + 1, j), m0 = h_ * g.ddy(i, j), m1 = h_ * g.ddy(i + 1, j);
              const double* d = g.ddy.col(j).data() + a;
              const double* uk = u_at();
              for (int k = 0; k <= m_; ++k) {
                const double u = uk[k];
                const double v = hermite_(k, 0) * p0 + hermite_(k, 1) * m0 + hermite_(k, 2) * p1 + hermite_(k, 3) * m1;
                const double dd = L(k, 0) * d[0] + L(k, 1) * d[1] + L(k, 2) * d[2] + L(k, 3) * d[3];
                wa[k] = std::abs(x_(i) * v + u * dd);
              }
              const double est = SampledMax(wa, m_) + kSkipSafety * (xa * e1 + umax * e2);
              if (est / amax_(j) > trigger) exact = true;
            }
          }
        }
      }
      if (!exact && !vsample) continue;
      fine = exact;
      if (exact) {
        if (edge) {
          if (fine_state_(i) != 2) RollOutInterval(i);
        } else if (fine_state_(i) == 0) {
          // The indicator in ratio units (times u at most umax); too large:
          // the rollout.
          if (umax * InterpolateInterval(i) > kMissLimit * options_.tolerance) RollOutInterval(i);
        }
      } else {
        for (int j = 0; j < D_; ++j) {
          if (!(vmax_(j) < kInf)) continue;
          const double p0 = g.dy(i, j), p1 = g.dy(i + 1, j), m0 = h_ * g.ddy(i, j), m1 = h_ * g.ddy(i + 1, j);
          const double s2 = 1.0 / (vmax_(j) * vmax_(j));
          const double* uk = u_at();
          for (int k = 0; k <= m_; ++k) {
            const double u = uk[k];
            const double v = hermite_(k, 0) * p0 + hermite_(k, 1) * m0 + hermite_(k, 2) * p1 + hermite_(k, 3) * m1;
            wv[k] = u * v * v * s2;  // the squared ratio (its maximum is the ratio's, squared)
          }
          rv = std::max(rv, std::sqrt(SampledMax(wv, m_)));
        }
      }
    }
    for (int j = 0; j < D_ && fine; ++j) {
      const bool hv = vmax_(j) < kInf, ha = amax_(j) < kInf;
      if (!hv && !ha) continue;
      const double* dy = fdy.col(j).data() + i * m_;
      const double* ddy = fddy.col(j).data() + i * m_;
      if (hv) {
        const double* su = sqrt_u_at();
        const double vm = vmax_(j);
        for (int k = 0; k <= m_; ++k) wv[k] = su[k] * std::abs(dy[k]) / vm;
        rv = std::max(rv, SampledMax(wv, m_));
      }
      if (ha) {
        const double* uk = u_at();
        const double am = amax_(j), xi = x_(i);
        for (int k = 0; k <= m_; ++k) wa[k] = std::abs(xi * dy[k] + uk[k] * ddy[k]) / am;
        ra = std::max(ra, SampledMax(wa, m_));
      }
    }
    if ((i < kEndCheckIntervals || i >= n_ - kEndCheckIntervals) && m_ > 1 && std::max(rv, ra) > 1.0 - kEndCheckBand)
      EndIntervalRatios(i, &rv, &ra);
    worst = std::max(worst, std::max(rv, ra));
    if (tighten) {
      // Tightened limits scale u at the interval's ends by 1/r^2 (velocity)
      // or (u, x) by 1/r (acceleration): the interior follows to first order.
      if (rv > trigger && rv > start_ratio_ * trigger) {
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
  return Run(direction, x_from, initial_speed, false);
}

const SpeedProfile& SpeedProfilePlanner::PlanStop(ProfileDirection direction, const ConstVecRef& x_from, double speed) {
  return Run(direction, x_from, speed, true);
}

const SpeedProfile& SpeedProfilePlanner::Run(ProfileDirection direction, const ConstVecRef& x_from, double initial_speed,
                                             bool stop) {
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
  p.rolled_out_intervals = 0;
  p.midpoint_intervals = 0;
  p.geometry_reused = false;
  p.reused_intervals = 0;
  plan_ref_ = nullptr;
  p.max_violation = 0.0;
  p.traversal_time = 0.0;
  if (fine_state_.size()) fine_state_.setZero();
  if (!ComputeGeometry(direction, x_from)) return p;
  if (!options_.reuse_tightening || !have_factors_ || factor_direction_ != direction) {
    cv_.setOnes();
    ca_.setOnes();
  }
  have_factors_ = true;
  factor_direction_ = direction;
  const double u0 = initial_speed * initial_speed;
  const double trigger = 1.0 + 0.1 * options_.tolerance;
  // A braking profile starts at the motion's own speed, which no tightening
  // can change: the check measures the limits against the larger of 1 and
  // the velocity ratio there (the motion's, not the plan's; e.g. a
  // follower's fixed-step execution of its previous profile).
  start_ratio_ = 0.0;
  if (stop)
    for (int j = 0; j < D_; ++j)
      if (vmax_(j) < kInf) start_ratio_ = std::max(start_ratio_, initial_speed * std::abs(geometry_.dy(0, j)) / vmax_(j));
  const double accept = std::max(trigger, start_ratio_ * trigger);
  for (;;) {
    if (!Reachability(u0, stop)) return p;
    Finish(direction);
    const bool more = p.tightenings < options_.max_tightenings;
    p.max_violation = DenseCheck(more);
    if (p.max_violation <= accept) {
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
  for (Slot* s : {&current_, &next_}) {
    s->time.resize(capacity);
    s->lambda.resize(capacity);
    s->lambda_dot.resize(capacity);
    s->rate.resize(capacity);
  }
}

void ProfileFollower::Slot::Copy(const SpeedProfile& p) {
  n = p.end_point + 1;
  time.head(n) = p.time.head(n);
  lambda.head(n) = p.lambda.head(n);
  lambda_dot.head(n - 1) = p.lambda_dot.head(n - 1);
  cubic = p.cubic();
  if (cubic) rate.head(n) = p.rate.head(n);
  end_phase = p.PhaseStateAt(p.end_point);
}

double ProfileFollower::Slot::SpeedAt(double tp) const {
  const int last = n - 1;
  if (!(tp > 0.0) || last < 1) return lambda(0);
  if (tp >= time(last)) return lambda(last);
  const double* b = time.data();
  const int i = std::max(0, static_cast<int>(std::upper_bound(b, b + last + 1, tp) - b) - 1);
  if (cubic)
    return CubicHermiteSpeed(time(i + 1) - time(i), lambda(i), lambda(i + 1), rate(i), rate(i + 1), tp - time(i));
  return lambda(i) + lambda_dot(i) * (tp - time(i));
}

void ProfileFollower::Swap(const SpeedProfile& p, double t_now, double s_now) {
  if (!p.ok()) throw InputError("profile follower: the profile is " + ToString(p.status) + ": " + p.message);
  const int n = p.points();
  if (n > capacity_)
    throw InputError("profile follower: the profile has " + std::to_string(n) + " points; capacity " + std::to_string(capacity_));
  current_.Copy(p);
  chained_ = false;
  // The profile time at which the path reaches phase s_now: on interval i,
  // sigma - sigma_i = |l_i| tau + |x_i| tau^2 / 2 (the stable root).
  const double dir = p.direction == ProfileDirection::kForward ? 1.0 : -1.0;
  const double h = p.length / (n - 1);
  const double sg = std::min(std::max(dir * (s_now - p.start_state(0)) / p.alpha_z, 0.0), p.end_point * h);
  const int i = p.cubic() ? std::min(p.end_point - 1, KnotBefore(p.sigma, sg))
                          : std::max(0, std::min(p.end_point - 1, static_cast<int>(sg / h)));
  const double ds = std::max(0.0, sg - (p.cubic() ? p.sigma(i) : i * h));
  const double l = dir * p.lambda(i), x = dir * p.lambda_dot(i);  // |lambda| and its rate
  const double den = l + std::sqrt(std::max(0.0, l * l + 2.0 * x * ds));
  const double tau = p.cubic() ? CubicHermiteTimeAt(p.time(i + 1) - p.time(i), dir * p.lambda(i), dir * p.lambda(i + 1),
                                                    dir * p.rate(i), dir * p.rate(i + 1), ds)
                               : den > 0.0 ? 2.0 * ds / den : 0.0;
  t_offset_ = t_now - (p.time(i) + tau);
  active_ = true;
}

void ProfileFollower::Chain(const SpeedProfile& p) {
  if (!active_) throw InputError("profile follower: Chain() needs a current profile (Swap() first)");
  if (!p.ok()) throw InputError("profile follower: the chained profile is " + ToString(p.status) + ": " + p.message);
  if (p.points() > capacity_)
    throw InputError("profile follower: the profile has " + std::to_string(p.points()) + " points; capacity " +
                     std::to_string(capacity_));
  const double l_end = current_.lambda(current_.n - 1), s0 = p.start_state(0);
  if (std::abs(p.lambda(0) - l_end) > 1e-12 * std::max(1.0, std::abs(l_end)) ||
      std::abs(s0 - current_.end_phase) > 1e-9 * std::max(1.0, std::abs(s0)))
    throw InputError("profile follower: the chained profile starts at phase state " + std::to_string(s0) +
                     " and speed " + std::to_string(p.lambda(0)) + "; the current one ends at " +
                     std::to_string(current_.end_phase) + " and " + std::to_string(l_end));
  next_.Copy(p);
  chained_ = true;
}

double ProfileFollower::SpeedAt(double t) const {
  if (!active_) return system_.speed();
  const double tp = t - t_offset_;
  const double t_end = current_.time(current_.n - 1);
  if (chained_ && tp >= t_end) return next_.SpeedAt(tp - t_end);
  return current_.SpeedAt(tp);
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
