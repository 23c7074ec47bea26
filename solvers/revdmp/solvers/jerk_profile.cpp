// Jerk-limited speed profiles by Ipopt. See jerk_profile.hpp.
#include "revdmp/solvers/jerk_profile.hpp"
#include "revdmp/solvers/ipopt_lock.hpp"

#include <IpIpoptApplication.hpp>
#include <IpSolveStatistics.hpp>
#include <IpTNLP.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <vector>

#include "revdmp/error.hpp"
#include "revdmp/fixed_step.hpp"
#include "revdmp/path_derivatives.hpp"

namespace revdmp {
namespace {

using Ipopt::Index;
using Ipopt::Number;
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kIpoptInf = 1e19;

// A function of one piece's five variables (mu_i, mu_{i+1}, a_i, a_{i+1},
// dt_i) with its gradient and, for kHessian, its Hessian (the lower
// triangle H[p][q], q <= p: all that eval_h reads), for the exact
// derivatives of the constraints (each is a rational function of these
// five). The Jacobian uses the gradient-only type.
template <bool kHessian>
struct Fwd5 {
  static constexpr int kH = kHessian ? 5 : 0;
  double v = 0.0, g[5] = {0, 0, 0, 0, 0}, H[kHessian ? 5 : 1][5] = {};
  Fwd5() = default;
  Fwd5(double c) : v(c) {}  // NOLINT: a constant
  static Fwd5 Var(double value, int k) {
    Fwd5 r(value);
    r.g[k] = 1.0;
    return r;
  }
};
using H5 = Fwd5<true>;
using G5 = Fwd5<false>;
template <bool K>
Fwd5<K> operator+(const Fwd5<K>& a, const Fwd5<K>& b) {
  Fwd5<K> r(a.v + b.v);
  for (int p = 0; p < 5; ++p) r.g[p] = a.g[p] + b.g[p];
  for (int p = 0; p < Fwd5<K>::kH; ++p)
    for (int q = 0; q <= p; ++q) r.H[p][q] = a.H[p][q] + b.H[p][q];
  return r;
}
template <bool K>
Fwd5<K> operator*(double c, const Fwd5<K>& a) {
  Fwd5<K> r(c * a.v);
  for (int p = 0; p < 5; ++p) r.g[p] = c * a.g[p];
  for (int p = 0; p < Fwd5<K>::kH; ++p)
    for (int q = 0; q <= p; ++q) r.H[p][q] = c * a.H[p][q];
  return r;
}
template <bool K>
Fwd5<K> operator-(const Fwd5<K>& a, const Fwd5<K>& b) {
  return a + (-1.0) * b;
}
template <bool K>
Fwd5<K> operator-(const Fwd5<K>& a, double c) {
  Fwd5<K> r = a;
  r.v -= c;
  return r;
}
template <bool K>
Fwd5<K> operator*(const Fwd5<K>& a, const Fwd5<K>& b) {
  Fwd5<K> r(a.v * b.v);
  for (int p = 0; p < 5; ++p) r.g[p] = a.g[p] * b.v + a.v * b.g[p];
  for (int p = 0; p < Fwd5<K>::kH; ++p)
    for (int q = 0; q <= p; ++q) r.H[p][q] = a.H[p][q] * b.v + a.v * b.H[p][q] + a.g[p] * b.g[q] + b.g[p] * a.g[q];
  return r;
}
template <bool K>
Fwd5<K> Reciprocal(const Fwd5<K>& a) {
  const double f = 1.0 / a.v, f1 = -f * f, f2 = 2.0 * f * f * f;
  Fwd5<K> r(f);
  for (int p = 0; p < 5; ++p) r.g[p] = f1 * a.g[p];
  for (int p = 0; p < Fwd5<K>::kH; ++p)
    for (int q = 0; q <= p; ++q) r.H[p][q] = f1 * a.H[p][q] + f2 * a.g[p] * a.g[q];
  return r;
}
double Reciprocal(double a) { return 1.0 / a; }

enum class RowKind { kPath, kAcceleration, kJerk, kSpeedNonnegative, kMidVelocity, kMidAcceleration, kMidJerk };

// One constraint of piece i at its start (side 0) or end (side 1), with the
// path geometry (ybar', ybar'', ybar''' of one DOF) at that knot and the
// limit (before tightening; factor index = the knot). The kMid rows hold at
// the piece's midpoint in time, with the geometry at the phase reached
// there interpolated from both knots' (p, q, r) and (p1, q1, r1); h: the
// grid spacing.
struct Row {
  RowKind kind;
  int piece, side, dof;
  double p, q, r, limit;
  double p1 = 0.0, q1 = 0.0, r1 = 0.0, h = 0.0;
  // The kMid rows' geometry: ybar', ybar'', ybar''' (gv[0..2]) at nn <= 5
  // of the piece's samples (phase fractions nodes), interpolated by their
  // Lagrange polynomial.
  int nn = 0;
  double nodes[5] = {0, 0, 0, 0, 0}, gv[3][5] = {};
};

// The second time derivative of mu at a piece's start or end.
template <typename S>
S SecondDerivative(const S& m0, const S& m1, const S& a0, const S& a1, const S& dt, int side) {
  const S inv = Reciprocal(dt);
  const S d = (m1 - m0) * inv;
  return side == 0 ? (6.0 * d - 4.0 * a0 - 2.0 * a1) * inv : (-6.0 * d + 2.0 * a0 + 4.0 * a1) * inv;
}

// At the piece's midpoint in time: the speed's derivatives there, the
// phase time travelled, the geometry interpolated to it (the Lagrange
// polynomial through up to five of the piece's samples: the knots' data
// alone, cubic Hermite ybar', ybar'' and linear ybar''', erred by ~1 in
// ratio units on LeavingDemo, so that the rows did not see the interior
// excesses the dense check found), and the row's quantity.
template <typename S>
S MidValue(const Row& row, const S& m0, const S& m1, const S& a0, const S& a1, const S& dt) {
  const S inv = Reciprocal(dt);
  const S d = (m1 - m0) * inv;
  const S c2 = (3.0 * d - 2.0 * a0 - a1) * inv, c3 = (a0 + a1 - 2.0 * d) * (inv * inv);
  const S tau = 0.5 * dt;
  const S mu = m0 + tau * (a0 + tau * (c2 + c3 * tau));
  const S md = a0 + tau * (2.0 * c2 + 3.0 * c3 * tau);
  const S mdd = 2.0 * c2 + 6.0 * c3 * tau;
  const S th = (1.0 / row.h) * (tau * (m0 + tau * (0.5 * a0 + tau * ((1.0 / 3.0) * c2 + 0.25 * c3 * tau))));
  S basis[5];
  for (int k = 0; k < row.nn; ++k) {
    basis[k] = S(1.0);
    for (int m = 0; m < row.nn; ++m)
      if (m != k) basis[k] = basis[k] * ((1.0 / (row.nodes[k] - row.nodes[m])) * (th - row.nodes[m]));
  }
  auto interp = [&](int q) {
    S v(0.0);
    for (int k = 0; k < row.nn; ++k) v = v + row.gv[q][k] * basis[k];
    return v;
  };
  const S dy = interp(0);
  switch (row.kind) {
    case RowKind::kMidVelocity: return mu * dy;
    case RowKind::kMidAcceleration: return md * dy + (mu * mu) * interp(1);
    default: return mdd * dy + 3.0 * (mu * md) * interp(1) + (mu * mu * mu) * interp(2);
  }
}

template <typename S>
S RowValue(const Row& row, const S* v) {
  const S &m0 = v[0], &m1 = v[1], &a0 = v[2], &a1 = v[3], &dt = v[4];
  const S& m = row.side == 0 ? m0 : m1;
  const S& a = row.side == 0 ? a0 : a1;
  switch (row.kind) {
    case RowKind::kPath: return 0.5 * (dt * (m0 + m1)) + (1.0 / 12.0) * (dt * dt * (a0 - a1));
    case RowKind::kAcceleration: return row.p * a + row.q * (m * m);
    case RowKind::kJerk:
      return row.p * SecondDerivative(m0, m1, a0, a1, dt, row.side) + (3.0 * row.q) * (m * a) + row.r * (m * m * m);
    case RowKind::kSpeedNonnegative: return SecondDerivative(m0, m1, a0, a1, dt, row.side);
    case RowKind::kMidVelocity:
    case RowKind::kMidAcceleration:
    case RowKind::kMidJerk: return MidValue(row, m0, m1, a0, a1, dt);
  }
  return S(0.0);
}

// The transcription: pieces i = 0..n-1 between knots i and i + 1 (phase
// lengths h_i; the grid's knots, one of them moved onto each kink crossing),
// variables mu_0..mu_n, a_0..a_n, dt_0..dt_{n-1}. Rest knots (the path's
// ends and the kink crossings) have mu = a = 0; a start in motion has
// mu_0, a_0 fixed at the motion's speed and rate. Scaled for Ipopt (user
// scaling): each limit row by 1 / its limit (ratio units), each path row by
// 1 / h_i, the variables by their start's magnitudes, the objective by
// 1 / the start's time.
class JerkNlp final : public Ipopt::TNLP {
 public:
  // ub: the (tightened) velocity bounds on mu at the knots.
  JerkNlp(int n, const Eigen::VectorXd& h, const std::vector<char>& rest, const std::vector<Row>& rows,
          const Eigen::VectorXd& ub, const std::vector<double>& row_factor, const Eigen::VectorXd& start,
          const Eigen::VectorXd& x_scale, double mu0, double a0)
      : n_(n), h_(h), rest_(rest), rows_(rows), ub_(ub), rf_(row_factor), start_(start), xs_(x_scale), mu0_(mu0),
        a0_(a0) {}
  Eigen::VectorXd solution, z_lower, z_upper, multipliers;
  // A warm start: the previous solve's multipliers (sizes 0: none).
  const Eigen::VectorXd *warm_zl = nullptr, *warm_zu = nullptr, *warm_lambda = nullptr;
  double objective = 0.0;
  bool success = false;
  std::string status;

  int Mu(int i) const { return i; }
  int A(int i) const { return n_ + 1 + i; }
  int Dt(int i) const { return 2 * n_ + 2 + i; }
  void PieceVars(int i, int* idx) const {
    idx[0] = Mu(i); idx[1] = Mu(i + 1); idx[2] = A(i); idx[3] = A(i + 1); idx[4] = Dt(i);
  }

  bool get_nlp_info(Index& nv, Index& m, Index& nnz_jac, Index& nnz_h, IndexStyleEnum& style) override {
    nv = 3 * n_ + 2;
    m = static_cast<Index>(rows_.size());
    nnz_jac = 5 * m;
    nnz_h = 15 * n_;
    style = TNLP::C_STYLE;
    return true;
  }
  bool get_bounds_info(Index nv, Number* xl, Number* xu, Index m, Number* gl, Number* gu) override {
    for (int i = 0; i <= n_; ++i) {
      xl[Mu(i)] = 0.0;
      xu[Mu(i)] = std::min(kIpoptInf, ub_(i));
      xl[A(i)] = -kIpoptInf;
      xu[A(i)] = kIpoptInf;
      // At rest: the path's ends (from rest to rest) and the kink
      // crossings (formulation §12.8: a continuous acceleration there).
      if (rest_[static_cast<size_t>(i)]) xl[Mu(i)] = xu[Mu(i)] = xl[A(i)] = xu[A(i)] = 0.0;
    }
    // A start in motion: the motion's speed and rate (checked against the
    // limits before; no tightening applies to them).
    if (!rest_[0]) {
      xl[Mu(0)] = xu[Mu(0)] = mu0_;
      xl[A(0)] = xu[A(0)] = a0_;
    }
    for (int i = 0; i < n_; ++i) {
      xl[Dt(i)] = 1e-9 * h_(i);
      xu[Dt(i)] = kIpoptInf;
    }
    (void)nv;
    for (Index r = 0; r < m; ++r) {
      const Row& row = rows_[static_cast<size_t>(r)];
      switch (row.kind) {
        case RowKind::kPath: gl[r] = gu[r] = row.h; break;
        case RowKind::kSpeedNonnegative: gl[r] = 0.0; gu[r] = kIpoptInf; break;
        default: {
          const double lim = row.limit * rf_[static_cast<size_t>(r)];
          gl[r] = -lim;
          gu[r] = lim;
        }
      }
    }
    return true;
  }
  bool get_scaling_parameters(Number& obj_scaling, bool& use_x_scaling, Index nv, Number* x_scaling,
                              bool& use_g_scaling, Index m, Number* g_scaling) override {
    double t = 0.0;
    for (int i = 0; i < n_; ++i) t += start_(Dt(i));
    obj_scaling = t > 0.0 ? 1.0 / t : 1.0;
    use_x_scaling = use_g_scaling = true;
    for (Index k = 0; k < nv; ++k) x_scaling[k] = 1.0 / xs_(k);
    for (Index r = 0; r < m; ++r) {
      const Row& row = rows_[static_cast<size_t>(r)];
      g_scaling[r] = row.kind == RowKind::kPath ? 1.0 / row.h : row.kind == RowKind::kSpeedNonnegative ? row.limit
                                                                                                       : 1.0 / row.limit;
    }
    return true;
  }
  bool get_starting_point(Index nv, bool, Number* x, bool init_z, Number* zl, Number* zu, Index m, bool init_lambda,
                          Number* lambda) override {
    for (Index k = 0; k < nv; ++k) x[k] = start_(k);
    if (init_z) {
      if (!warm_zl || warm_zl->size() != nv) return false;
      for (Index k = 0; k < nv; ++k) {
        zl[k] = (*warm_zl)(k);
        zu[k] = (*warm_zu)(k);
      }
    }
    if (init_lambda) {
      if (!warm_lambda || warm_lambda->size() != m) return false;
      for (Index r = 0; r < m; ++r) lambda[r] = (*warm_lambda)(r);
    }
    return true;
  }
  bool eval_f(Index, const Number* x, bool, Number& f) override {
    f = 0.0;
    for (int i = 0; i < n_; ++i) f += x[Dt(i)];
    return true;
  }
  bool eval_grad_f(Index nv, const Number*, bool, Number* g) override {
    std::fill(g, g + nv, 0.0);
    for (int i = 0; i < n_; ++i) g[Dt(i)] = 1.0;
    return true;
  }
  bool eval_g(Index, const Number* x, bool, Index m, Number* g) override {
    int idx[5];
    double v[5];
    for (Index r = 0; r < m; ++r) {
      PieceVars(rows_[static_cast<size_t>(r)].piece, idx);
      for (int k = 0; k < 5; ++k) v[k] = x[idx[k]];
      g[r] = RowValue(rows_[static_cast<size_t>(r)], v);
    }
    return true;
  }
  bool eval_jac_g(Index, const Number* x, bool, Index m, Index, Index* ir, Index* jc, Number* val) override {
    int idx[5];
    G5 v[5];
    for (Index r = 0; r < m; ++r) {
      PieceVars(rows_[static_cast<size_t>(r)].piece, idx);
      if (!val) {
        for (int k = 0; k < 5; ++k) {
          ir[5 * r + k] = r;
          jc[5 * r + k] = idx[k];
        }
        continue;
      }
      for (int k = 0; k < 5; ++k) v[k] = G5::Var(x[idx[k]], k);
      const G5 f = RowValue(rows_[static_cast<size_t>(r)], v);
      for (int k = 0; k < 5; ++k) val[5 * r + k] = f.g[k];
    }
    return true;
  }
  bool eval_h(Index, const Number* x, bool, Number, Index m, const Number* lambda, bool, Index, Index* ir, Index* jc,
              Number* val) override {
    // Per piece the lower triangle of its 5 x 5 block (the local order is
    // the global order); adjacent pieces' shared entries are listed twice
    // (Ipopt adds duplicate entries). The objective is linear.
    int idx[5];
    if (!val) {
      for (int i = 0; i < n_; ++i) {
        PieceVars(i, idx);
        int e = 15 * i;
        for (int p = 0; p < 5; ++p)
          for (int q = 0; q <= p; ++q, ++e) {
            ir[e] = idx[p];
            jc[e] = idx[q];
          }
      }
      return true;
    }
    std::fill(val, val + 15 * n_, 0.0);
    H5 v[5];
    for (Index r = 0; r < m; ++r) {
      const Row& row = rows_[static_cast<size_t>(r)];
      if (lambda[r] == 0.0) continue;
      PieceVars(row.piece, idx);
      for (int k = 0; k < 5; ++k) v[k] = H5::Var(x[idx[k]], k);
      const H5 f = RowValue(row, v);
      int e = 15 * row.piece;
      for (int p = 0; p < 5; ++p)
        for (int q = 0; q <= p; ++q, ++e) val[e] += lambda[r] * f.H[p][q];
    }
    return true;
  }
  void finalize_solution(Ipopt::SolverReturn st, Index nv, const Number* x, const Number* zl, const Number* zu, Index m,
                         const Number*, const Number* lambda, Number obj, const Ipopt::IpoptData*,
                         Ipopt::IpoptCalculatedQuantities*) override {
    solution = Eigen::Map<const Eigen::VectorXd>(x, nv);
    z_lower = Eigen::Map<const Eigen::VectorXd>(zl, nv);
    z_upper = Eigen::Map<const Eigen::VectorXd>(zu, nv);
    multipliers = Eigen::Map<const Eigen::VectorXd>(lambda, m);
    objective = obj;
    success = st == Ipopt::SUCCESS || st == Ipopt::STOP_AT_ACCEPTABLE_POINT;
    status = st == Ipopt::SUCCESS                   ? "success"
             : st == Ipopt::STOP_AT_ACCEPTABLE_POINT ? "acceptable"
             : st == Ipopt::LOCAL_INFEASIBILITY      ? "locally infeasible"
                                                     : "failed (Ipopt status " + std::to_string(static_cast<int>(st)) + ")";
  }

 private:
  int n_;
  const Eigen::VectorXd& h_;
  const std::vector<char>& rest_;
  const std::vector<Row>& rows_;
  const Eigen::VectorXd& ub_;
  const std::vector<double>& rf_;
  const Eigen::VectorXd& start_;
  const Eigen::VectorXd& xs_;
  double mu0_, a0_;
};

// The largest value of a smooth function sampled at increasing phases
// x[0..m] (equally spaced inside a piece, the ends at a kink crossing need
// not be): the samples' maximum, refined at every interior local maximum by
// the vertex of the parabola through it and its neighbours, kept within the
// triple. For equal spacing this is SampledMax(r, m, false).
double SampledMaxAt(const double* x, const double* r, int m) {
  double best = r[0];
  for (int k = 1; k <= m; ++k) best = std::max(best, r[k]);
  for (int k = 1; k < m; ++k) {
    if (!(r[k] >= r[k - 1] && r[k] >= r[k + 1])) continue;
    const double d1 = (r[k] - r[k - 1]) / (x[k] - x[k - 1]), d2 = (r[k + 1] - r[k]) / (x[k + 1] - x[k]);
    const double A = (d2 - d1) / (x[k + 1] - x[k - 1]);  // p(x[k] + e) = r[k] + b e + A e^2
    if (!(A < 0.0)) continue;
    const double b = d1 + A * (x[k] - x[k - 1]);
    const double e = std::min(std::max(-b / (2.0 * A), x[k - 1] - x[k]), x[k + 1] - x[k]);
    best = std::max(best, r[k] + e * (b + A * e));
  }
  return best;
}

double PhaseZ(const SpeedProfile& p, double sigma) {
  const double dir = p.direction == ProfileDirection::kForward ? 1.0 : -1.0;
  return std::tanh(p.start_state(0) + dir * p.alpha_z * sigma);
}

void Infeasible(JerkProfileResult* r, double sigma, const std::string& message) {
  r->profile.status = ProfileStatus::kInfeasible;
  r->profile.message = message;
  r->profile.failed_phase = PhaseZ(r->profile, sigma);
  r->profile.rate.resize(0);
}

}  // namespace

JerkProfileResult PlanJerkProfile(SpeedProfilePlanner& planner, const ProfileLimits& limits, ProfileDirection direction,
                                  const ConstVecRef& x_from, const JerkProfileOptions& options) {
  return PlanJerkProfile(planner, limits, direction, x_from, 0.0, 0.0, options);
}

JerkProfileResult PlanJerkProfile(SpeedProfilePlanner& planner, const ProfileLimits& limits, ProfileDirection direction,
                                  const ConstVecRef& x_from, double initial_speed, double initial_rate,
                                  const JerkProfileOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  const SpeedProfileOptions& so = planner.options();
  if (so.check_geometry != CheckGeometry::kRollout || so.check_subdivisions < 2)
    throw InputError("jerk profile: the planner needs check_geometry = rollout and check_subdivisions >= 2 (the "
                     "check's geometry on the fine grid)");
  const RdmpSystem& sys = planner.system();
  const int D = sys.dofs();
  if (limits.jmax.size() != D)
    throw InputError("jmax: expected " + std::to_string(D) + " values (one per DOF), got " +
                     std::to_string(limits.jmax.size()));
  for (int j = 0; j < D; ++j)
    if (!(limits.jmax(j) >= 0.0))
      throw InputError("jmax of DOF '" + sys.dof_names()[static_cast<size_t>(j)] + "' = " +
                       std::to_string(limits.jmax(j)) + ". Violated constraint: >= 0");
  if (!(options.tolerance > 0.0) || options.max_tightenings < 0)
    throw InputError("jerk profile options: tolerance > 0 and max_tightenings >= 0");
  if (!(initial_speed >= 0.0) || !std::isfinite(initial_speed))
    throw InputError("jerk profile: initial speed = " + std::to_string(initial_speed) + ". Violated constraint: >= 0");
  if (!std::isfinite(initial_rate) || (initial_speed == 0.0 && initial_rate < 0.0))
    throw InputError("jerk profile: initial rate = " + std::to_string(initial_rate) +
                     ". Violated constraint: finite, and >= 0 at initial speed 0 (the speed would turn negative)");
  if (x_from.size() != 1 + D)
    throw InputError("jerk profile: start state expected " + std::to_string(1 + D) + " values, got " +
                     std::to_string(x_from.size()));
  if (!x_from.allFinite()) throw InputError("jerk profile: start state is not finite");
  JerkProfileResult res;
  ProfileLimits va = limits;
  va.jmax.resize(0);
  planner.SetLimits(va);
  const double sgn = direction == ProfileDirection::kForward ? 1.0 : -1.0;
  const bool at_rest = initial_speed == 0.0 && initial_rate == 0.0;
  const Eigen::VectorXd amax = limits.amax.size() ? limits.amax : Eigen::VectorXd::Constant(D, kInf);
  const Eigen::VectorXd& vmax = limits.vmax;
  const Eigen::VectorXd& jmax = limits.jmax;
  RdmpSystem& rs = planner.system();
  PathDerivatives pd(sys);
  if (!at_rest) {
    // A start in motion (formulation §12.8): the state must satisfy the
    // limits (within the tolerance) and, per DOF, a velocity growing outwards
    // must be stoppable under the DOF's own jerk limit: with |da/dt| <= jmax
    // the acceleration needs |a| / jmax to reach 0, and the speed grows by at
    // least a^2 / (2 jmax) meanwhile (exact for that DOF alone; necessary
    // whatever the path).
    double dy[64], ddy[64], dddy0[64];
    pd.At(sgn, x_from, dy, ddy, dddy0);
    auto refuse = [&](const std::string& why) {
      res.profile.status = ProfileStatus::kInfeasible;
      res.profile.message = "the initial state is outside the limits: " + why;
      res.profile.direction = direction;
      res.profile.start_state = x_from;
      res.profile.failed_phase = std::tanh(x_from(0));
      res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      return res;
    };
    const double lim = 1.0 + options.tolerance;
    char buf[320];
    if (initial_speed > so.max_speed * lim) {
      std::snprintf(buf, sizeof buf, "|lambda| = %.9g above max_speed = %.9g", initial_speed, so.max_speed);
      return refuse(buf);
    }
    for (int j = 0; j < D; ++j) {
      const std::string& name = sys.dof_names()[static_cast<size_t>(j)];
      const double v = initial_speed * dy[j], a = initial_rate * dy[j] + initial_speed * initial_speed * ddy[j];
      if (vmax(j) < kInf && !(std::abs(v) <= vmax(j) * lim)) {
        std::snprintf(buf, sizeof buf, "DOF '%s' moves at |v| = %.9g above vmax = %.9g (|lambda| = %.9g; the velocity "
                      "limits allow at most %.9g there)", name.c_str(), std::abs(v), vmax(j), initial_speed,
                      vmax(j) / std::abs(dy[j]));
        return refuse(buf);
      }
      if (amax(j) < kInf && !(std::abs(a) <= amax(j) * lim)) {
        std::snprintf(buf, sizeof buf, "DOF '%s' accelerates at |a| = %.9g above amax = %.9g (a = rate ybar' + "
                      "lambda^2 ybar'' = %.9g x %.9g + %.9g x %.9g)", name.c_str(), std::abs(a), amax(j), initial_rate,
                      dy[j], initial_speed * initial_speed, ddy[j]);
        return refuse(buf);
      }
      if (vmax(j) < kInf && jmax(j) < kInf && v * a > 0.0) {
        const double peak = std::abs(v) + a * a / (2.0 * jmax(j));
        if (!(peak <= vmax(j) * lim)) {
          std::snprintf(buf, sizeof buf, "DOF '%s' at |v| = %.9g accelerates outwards at |a| = %.9g: under jmax = %.9g "
                        "its speed reaches at least |v| + a^2 / (2 jmax) = %.9g above vmax = %.9g", name.c_str(),
                        std::abs(v), std::abs(a), jmax(j), peak, vmax(j));
          return refuse(buf);
        }
      }
    }
    // The jerk just after the start, j_j = mu_ddot ybar'_j + c_j with
    // c_j = 3 lambda_0 rate ybar''_j + lambda_0^3 ybar'''_j fixed by the
    // motion: some mu_ddot(0+) must keep every DOF within jmax (an
    // interval per DOF; a DOF with ybar' = 0 has no say in mu_ddot).
    double lo = -kInf, hi = kInf;
    int jlo = -1, jhi = -1;
    for (int j = 0; j < D; ++j) {
      if (!(jmax(j) < kInf)) continue;
      const std::string& name = sys.dof_names()[static_cast<size_t>(j)];
      const double cj = 3.0 * initial_speed * initial_rate * ddy[j] + initial_speed * initial_speed * initial_speed * dddy0[j];
      const double J = jmax(j) * lim;
      if (dy[j] == 0.0 || !std::isfinite(cj)) {
        if (!(std::abs(cj) <= J)) {
          std::snprintf(buf, sizeof buf, "DOF '%s' has a jerk of |3 lambda rate ybar'' + lambda^3 ybar'''| = %.9g above "
                        "jmax = %.9g at the start, whatever d2|lambda|/dt2 (ybar' = 0 there)", name.c_str(), std::abs(cj),
                        jmax(j));
          return refuse(buf);
        }
        continue;
      }
      const double e0 = (-J - cj) / dy[j], e1 = (J - cj) / dy[j];
      if (std::min(e0, e1) > lo) { lo = std::min(e0, e1); jlo = j; }
      if (std::max(e0, e1) < hi) { hi = std::max(e0, e1); jhi = j; }
    }
    if (lo > hi) {
      std::snprintf(buf, sizeof buf, "no d2|lambda|/dt2 at the start keeps every DOF's jerk (d2|lambda|/dt2 ybar' + 3 "
                    "lambda rate ybar'' + lambda^3 ybar''') within jmax: DOF '%s' needs it >= %.9g, DOF '%s' <= %.9g",
                    sys.dof_names()[static_cast<size_t>(jlo)].c_str(), lo, sys.dof_names()[static_cast<size_t>(jhi)].c_str(),
                    hi);
      return refuse(buf);
    }
  }
  const SpeedProfile& rp = planner.Plan(direction, x_from, initial_speed);
  res.profile = rp;
  res.reachability_time = rp.traversal_time;
  if (!rp.ok()) {
    res.profile.status = ProfileStatus::kInfeasible;
    if (!at_rest) res.profile.message = "without the jerk limit already: " + rp.message;
    res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return res;
  }
  SpeedProfile& out = res.profile;
  const PathGeometry& g = planner.geometry();
  const int ng = so.intervals, c = so.check_subdivisions;
  const double h = rp.length / ng, hf = g.step;
  const Eigen::Index M = g.state.rows();
  // ybar''' on the fine grid, exact (the model's equations in Taylor2).
  Eigen::MatrixXd dddy(M, D);
  {
    Eigen::VectorXd row(D), x(1 + D);
    for (Eigen::Index k = 0; k < M; ++k) {
      x = g.state.row(k).transpose();
      pd.At(sgn, x, nullptr, nullptr, row.data());
      dddy.row(k) = row.transpose();
    }
    if (!dddy.allFinite()) {
      Infeasible(&res, 0.0, "the path's third derivative is not finite");
      return res;
    }
  }

  // Crossings of the stabilised LDE's kink (formulation §12.8): the path
  // reaches ybar_j = y0_d (forwards; g_d backwards), where the flip of (13)
  // makes dF_j/dybar_j, hence ybar''_j = (J F)_j, jump by Delta_j while
  // ybar' and the other DOFs' ybar'' are continuous. The acceleration
  // a = mu_dot ybar' + mu^2 ybar'' is continuous there only if
  // [mu_dot] ybar' + mu^2 Delta_j e_j = 0: with another DOF moving
  // (ybar'_k != 0) that needs [mu_dot] = 0 and mu = 0. So each crossing is
  // a knot at rest. Located exactly: a sign change of the system's root
  // (ybar_j - y0_d) / range between two fine rows beyond 1e-9 (the path
  // starts on the kink), then the root of that function along the path,
  // each value an RK4 step (two halves) from the row before the crossing
  // (the step does not pass the kink, so RK4 keeps its order), by the
  // Illinois method to rounding. Its geometry one-sided: ybar'' and ybar'''
  // at the crossing's state moved 1e-9 of the DOF's range to either side.
  struct Crossing {
    double sigma;
    int dof;
    Eigen::VectorXd x;  // the state there
    double dy[64], ddy[2][64], dddy[2][64];  // [0]: before the crossing, [1]: after
  };
  std::vector<Crossing> crossings;
  if (sys.model().options.stabilisation == Stabilisation::kStabilised) {
    const int side = direction == ProfileDirection::kForward ? 0 : 1;
    Eigen::VectorXd roots(rs.num_roots()), xa(1 + D), xs(1 + D);
    Eigen::VectorXi last = Eigen::VectorXi::Zero(D), last_row = Eigen::VectorXi::Zero(D);
    FixedStepIntegrator rk4(FixedStepMethod::kRk4, hf);
    rs.SetSpeed(sgn);
    auto root_at = [&](Eigen::Index k0, double ds, int j) {
      xa = g.state.row(k0).transpose();
      if (ds > 0.0) {
        rk4.Reset(rs, 0.0, xa);
        rk4.Step(0.5 * ds);
        rk4.Step(0.5 * ds);
        xa = rk4.state();
      }
      rs.Roots(0.0, xa, roots);
      return roots(2 * j + side);
    };
    for (Eigen::Index k = 0; k < M; ++k) {
      xa = g.state.row(k).transpose();
      rs.Roots(0.0, xa, roots);
      for (int j = 0; j < D; ++j) {
        const double r = roots(2 * j + side);
        if (!(std::abs(r) > 1e-9)) continue;
        const int sg = r > 0.0 ? 1 : -1;
        if (last(j) != 0 && sg != last(j)) {
          // The root on [row k0, row k0 + span] (Illinois: regula falsi
          // halving the stale end's value).
          const Eigen::Index k0 = last_row(j);
          double a = 0.0, b = (k - k0) * hf, fa = root_at(k0, 0.0, j), fb = r;
          int kept = 0;
          for (int it = 0; it < 100 && b - a > 1e-15 * hf; ++it) {
            const double m = b - fb * (b - a) / (fb - fa);
            const double fm = root_at(k0, m, j);
            if (fm == 0.0) { a = b = m; break; }
            if ((fm > 0.0) == (fb > 0.0)) {
              b = m; fb = fm;
              if (kept == -1) fa *= 0.5;
              kept = -1;
            } else {
              a = m; fa = fm;
              if (kept == 1) fb *= 0.5;
              kept = 1;
            }
            if (std::abs(fm) < 1e-16) { a = b = m; break; }
          }
          Crossing x;
          x.sigma = k0 * hf + 0.5 * (a + b);
          x.dof = j;
          root_at(k0, 0.5 * (a + b), j);
          x.x = xa;
          pd.At(sgn, x.x, x.dy, nullptr, nullptr);
          const double range =
              std::abs(sys.model().amplitude[static_cast<size_t>(j)].range) * std::abs(sys.map(j).S);
          for (int q = 0; q < 2; ++q) {
            xs = x.x;
            xs(1 + j) += (q == 0 ? -1.0 : 1.0) * 1e-9 * std::max(range, 1e-300);
            rs.Roots(0.0, xs, roots);
            const int before = (roots(2 * j + side) > 0.0 ? 1 : -1) == last(j) ? 0 : 1;
            pd.At(sgn, xs, nullptr, x.ddy[before], x.dddy[before]);
          }
          crossings.push_back(std::move(x));
          rs.Roots(0.0, g.state.row(k).transpose(), roots);  // (root_at overwrote them)
        }
        last(j) = sg;
        last_row(j) = static_cast<int>(k);
      }
    }
    std::sort(crossings.begin(), crossings.end(), [](const Crossing& p, const Crossing& q) { return p.sigma < q.sigma; });
  }
  res.kink_crossings = static_cast<int>(crossings.size());
  // The reachability profile's speed at a phase (u = mu^2 linear in sigma on
  // the grid): the fastest any profile under the same v and a limits can
  // be there (the jerk limit only slows it further).
  auto reach_speed = [&](double sigma) {
    const int i = std::min(ng - 1, std::max(0, static_cast<int>(sigma / h)));
    const double th = std::min(1.0, std::max(0.0, sigma / h - i));
    return std::sqrt(std::max(0.0, (1.0 - th) * rp.lambda(i) * rp.lambda(i) + th * rp.lambda(i + 1) * rp.lambda(i + 1)));
  };
  for (const Crossing& x : crossings) {
    res.kink_phases.push_back(std::tanh(rp.start_state(0) + sgn * rp.alpha_z * x.sigma));
    res.kink_jumps.push_back(x.ddy[1][x.dof] - x.ddy[0][x.dof]);
  }
  // A crossing whose step could not exceed tolerance / 2 of the
  // acceleration limit even at the reachability speed (the path starts on
  // the kink, and a crossing right after the start has ybar'_j ~ 0, so
  // Delta_j = [dF_j/dybar_j] ybar'_j ~ 0) is passed at speed: the
  // acceleration is continuous within the dense check's tolerance there,
  // and a rest would cost time for nothing measurable. All others are
  // knots at rest.
  crossings.erase(std::remove_if(crossings.begin(), crossings.end(),
                                 [&](const Crossing& x) {
                                   const double u = reach_speed(x.sigma);
                                   return amax(x.dof) < kInf &&
                                          u * u * std::abs(x.ddy[1][x.dof] - x.ddy[0][x.dof]) <=
                                              0.5 * options.tolerance * amax(x.dof);
                                 }),
                  crossings.end());
  res.kink_rests = static_cast<int>(crossings.size());

  // A zero jerk limit on a DOF the path moves: its speed could never change
  // (from rest it cannot start, in motion it cannot come to rest).
  for (int j = 0; j < D; ++j) {
    if (jmax(j) != 0.0) continue;
    for (Eigen::Index k = 0; k < M; ++k)
      if (g.dy(k, j) != 0.0) {
        Infeasible(&res, k * hf,
                   "the jerk limit of DOF '" + sys.dof_names()[static_cast<size_t>(j)] +
                       "' is 0 where the path moves it: the speed cannot change (from rest it cannot start, in "
                       "motion it cannot stop)");
        return res;
      }
  }

  // The knots: the grid's, and each crossing on the nearer of its
  // interval's two knots (not an end, not already a crossing; otherwise a
  // knot of its own), so that no piece is shorter than the crossing's
  // distance to a kept knot. The geometry: rows of the fine grid, then two
  // rows per crossing (before, after).
  struct Knot {
    double sigma;
    int before, after;  // geometry rows of the pieces ending / starting here
    bool rest;
  };
  std::vector<Knot> knots(static_cast<size_t>(ng + 1));
  for (int i = 0; i <= ng; ++i) knots[static_cast<size_t>(i)] = {i * h, i * c, i * c, (i == 0 && at_rest) || i == ng};
  const Eigen::Index K = static_cast<Eigen::Index>(crossings.size());
  Eigen::MatrixXd gy(M + 2 * K, D), gyy(M + 2 * K, D), gyyy(M + 2 * K, D);
  gy.topRows(M) = g.dy;
  gyy.topRows(M) = g.ddy;
  gyyy.topRows(M) = dddy;
  Eigen::MatrixXd gstate(M + 2 * K, 1 + D);  // the path's state at each geometry row
  gstate.topRows(M) = g.state;
  for (Eigen::Index q = 0; q < K; ++q)
    gstate.row(M + 2 * q) = gstate.row(M + 2 * q + 1) = crossings[static_cast<size_t>(q)].x.transpose();
  {
    std::vector<char> taken(static_cast<size_t>(ng + 1), 0);
    for (Eigen::Index q = 0; q < K; ++q) {
      const Crossing& x = crossings[static_cast<size_t>(q)];
      for (int side = 0; side < 2; ++side)
        for (int j = 0; j < D; ++j) {
          gy(M + 2 * q + side, j) = x.dy[j];
          gyy(M + 2 * q + side, j) = x.ddy[side][j];
          gyyy(M + 2 * q + side, j) = x.dddy[side][j];
        }
      const Knot kn{x.sigma, static_cast<int>(M + 2 * q), static_cast<int>(M + 2 * q + 1), true};
      const int i = std::min(ng - 1, std::max(0, static_cast<int>(x.sigma / h)));
      const int near = x.sigma - i * h <= (i + 1) * h - x.sigma ? i : i + 1;
      int chosen = -1;
      if (near > 0 && near < ng && !taken[static_cast<size_t>(near)]) chosen = near;
      if (chosen >= 0) {
        knots[static_cast<size_t>(chosen)] = kn;
        taken[static_cast<size_t>(chosen)] = 1;
      } else {
        knots.push_back(kn);
      }
    }
    std::sort(knots.begin(), knots.end(), [](const Knot& p, const Knot& q) { return p.sigma < q.sigma; });
    // A piece between two knots at rest is the zero cubic (it travels no
    // phase): between consecutive rest knots at least two free knots, on
    // fine rows at a third and two thirds of the way if the grid has fewer.
    std::vector<Knot> extra;
    for (size_t k = 0; k + 1 < knots.size();) {
      size_t e = k + 1;
      while (!knots[e].rest) ++e;
      if (e - k - 1 < 2) {
        const double s0 = knots[k].sigma, s1 = knots[e].sigma;
        const size_t added = extra.size();
        for (int q = 1; q <= 2; ++q) {
          const Eigen::Index f = std::llround((s0 + q * (s1 - s0) / 3.0) / hf);
          bool is_knot = false;
          for (size_t m = k; m <= e; ++m) is_knot = is_knot || knots[m].before == f;
          for (const Knot& x : extra) is_knot = is_knot || x.before == f;
          if (!is_knot && f * hf > s0 + 0.5 * hf && f * hf < s1 - 0.5 * hf)
            extra.push_back({f * hf, static_cast<int>(f), static_cast<int>(f), false});
        }
        if (e - k - 1 == 0 && extra.size() == added) {
          // Two crossings within a fine step (both DOFs cross near each
          // other): a knot halfway, its state by an RK4 step from the
          // first crossing's (no kink between), its geometry exact.
          const Eigen::Index r = gy.rows();
          for (Eigen::MatrixXd* mtx : {&gy, &gyy, &gyyy}) mtx->conservativeResize(r + 1, D);
          gstate.conservativeResize(r + 1, 1 + D);
          FixedStepIntegrator rk4(FixedStepMethod::kRk4, hf);
          rs.SetSpeed(sgn);
          rk4.Reset(rs, 0.0, gstate.row(knots[k].after).transpose());
          rk4.Step(0.5 * (s1 - s0));
          gstate.row(r) = rk4.state().transpose();
          double d1[64], d2[64], d3[64];
          pd.At(sgn, rk4.state(), d1, d2, d3);
          for (int j = 0; j < D; ++j) {
            gy(r, j) = d1[j];
            gyy(r, j) = d2[j];
            gyyy(r, j) = d3[j];
          }
          extra.push_back({0.5 * (s0 + s1), static_cast<int>(r), static_cast<int>(r), false});
        }
      }
      k = e;
    }
    knots.insert(knots.end(), extra.begin(), extra.end());
    std::sort(knots.begin(), knots.end(), [](const Knot& p, const Knot& q) { return p.sigma < q.sigma; });
    for (size_t k = 0; k + 1 < knots.size(); ++k)
      if (knots[k].rest && knots[k + 1].rest) {
        Infeasible(&res, knots[k].sigma,
                   "two crossings of the stabilised LDE's kink within one fine step of the path: the profile, at rest "
                   "at each, cannot move between them");
        return res;
      }
  }
  const int n = static_cast<int>(knots.size()) - 1;  // pieces
  Eigen::VectorXd hp(n);
  std::vector<char> rest(static_cast<size_t>(n + 1));
  for (int i = 0; i <= n; ++i) rest[static_cast<size_t>(i)] = knots[static_cast<size_t>(i)].rest;
  for (int i = 0; i < n; ++i) hp(i) = knots[static_cast<size_t>(i) + 1].sigma - knots[static_cast<size_t>(i)].sigma;
  if (!(hp.minCoeff() > 0.0)) {
    Infeasible(&res, knots[0].sigma, "two kink crossings coincide with a knot");
    return res;
  }
  // The dense check's samples of each piece: its two knots and the fine
  // rows strictly inside (offset in phase from the piece's start, row).
  std::vector<int> first(static_cast<size_t>(n + 1)), srow;
  std::vector<double> sds;
  for (int i = 0; i < n; ++i) {
    const Knot &k0 = knots[static_cast<size_t>(i)], &k1 = knots[static_cast<size_t>(i) + 1];
    first[static_cast<size_t>(i)] = static_cast<int>(srow.size());
    srow.push_back(k0.after);
    sds.push_back(0.0);
    for (Eigen::Index f = static_cast<Eigen::Index>(k0.sigma / hf); f <= static_cast<Eigen::Index>(k1.sigma / hf) + 1;
         ++f)
      if (f < M && f * hf > k0.sigma + 1e-6 * hf && f * hf < k1.sigma - 1e-6 * hf) {
        srow.push_back(static_cast<int>(f));
        sds.push_back(f * hf - k0.sigma);
      }
    srow.push_back(k1.before);
    sds.push_back(hp(i));
  }
  first[static_cast<size_t>(n)] = static_cast<int>(srow.size());

  // Velocity bounds on mu at the knots: per DOF (ubj; inf where none) and
  // the smallest with max_speed (ub).
  Eigen::VectorXd ub(n + 1);
  Eigen::MatrixXd ubj = Eigen::MatrixXd::Constant(n + 1, D, kInf);
  const double ums = std::min(so.max_speed, kIpoptInf);
  for (int i = 0; i <= n; ++i) {
    double u = ums;
    for (int j = 0; j < D; ++j) {
      const double v = std::abs(gy(knots[static_cast<size_t>(i)].before, j));
      if (v > 0.0 && vmax(j) < kInf) ubj(i, j) = vmax(j) / v;
      u = std::min(u, ubj(i, j));
    }
    ub(i) = u;
  }
  // The scale of mu_ddot (for the rows mu_ddot >= 0 at rest): the jerk
  // limits over the path's peak speeds.
  double mdd_scale = kInf;
  for (int j = 0; j < D; ++j) {
    const double peak = g.dy.col(j).cwiseAbs().maxCoeff();
    if (jmax(j) < kInf && peak > 0.0) mdd_scale = std::min(mdd_scale, jmax(j) / peak);
  }
  if (!(mdd_scale < kInf && mdd_scale > 0.0)) mdd_scale = 1.0;
  // The rows.
  std::vector<Row> rows;
  for (int i = 0; i < n; ++i) {
    const int gs = knots[static_cast<size_t>(i)].after, ge = knots[static_cast<size_t>(i) + 1].before;
    rows.push_back({RowKind::kPath, i, 0, -1, 0, 0, 0, 0, 0, 0, 0, hp(i)});
    for (int side = 0; side < 2; ++side) {
      const int k = side == 0 ? gs : ge;
      if (side == 1 && !rest[static_cast<size_t>(i) + 1])
        for (int j = 0; j < D; ++j)
          if (amax(j) < kInf) rows.push_back({RowKind::kAcceleration, i, 1, j, gy(k, j), gyy(k, j), 0, amax(j)});
      for (int j = 0; j < D; ++j)
        if (jmax(j) < kInf) rows.push_back({RowKind::kJerk, i, side, j, gy(k, j), gyy(k, j), gyyy(k, j), jmax(j)});
      // The speed leaves and approaches rest from above.
      if (rest[static_cast<size_t>(i + side)])
        rows.push_back({RowKind::kSpeedNonnegative, i, side, -1, 0, 0, 0, 1.0 / mdd_scale});
    }
    // At the piece's midpoint in time: the cubic's interior (without these
    // a weak jerk limit lets the rates zigzag between knots).
    for (int j = 0; j < D; ++j) {
      Row base{RowKind::kMidVelocity, i, 0, j, gy(gs, j), gyy(gs, j), gyyy(gs, j), 0.0,
               gy(ge, j), gyy(ge, j), gyyy(ge, j), hp(i)};
      {  // five samples about equally spaced (all if fewer)
        const int b = first[static_cast<size_t>(i)], ms = first[static_cast<size_t>(i) + 1] - b - 1;
        base.nn = std::min(5, ms + 1);
        for (int k = 0; k < base.nn; ++k) {
          const int sidx = b + (base.nn == ms + 1 ? k : static_cast<int>(std::lround(k * ms / 4.0)));
          const int f = srow[static_cast<size_t>(sidx)];
          base.nodes[k] = sds[static_cast<size_t>(sidx)] / hp(i);
          base.gv[0][k] = gy(f, j);
          base.gv[1][k] = gyy(f, j);
          base.gv[2][k] = gyyy(f, j);
        }
      }
      for (RowKind kind : {RowKind::kMidVelocity, RowKind::kMidAcceleration, RowKind::kMidJerk}) {
        const double lim = kind == RowKind::kMidVelocity ? vmax(j) : kind == RowKind::kMidAcceleration ? amax(j) : jmax(j);
        if (!(lim < kInf)) continue;
        Row r = base;
        r.kind = kind;
        r.limit = lim;
        rows.push_back(r);
      }
    }
  }
  // Tightening factors per knot and DOF: velocity, acceleration, jerk. From
  // rest a knot's factors move together (each DOF by the piece's largest
  // excess); from a start in motion per DOF (formulation §12.8: tightening
  // a DOF that does not exceed can leave no solution near the start).
  const bool per_dof = !at_rest;
  Eigen::MatrixXd fv = Eigen::MatrixXd::Ones(n + 1, D), fa = fv, fj = fv;
  Eigen::VectorXd ubf(n + 1);  // ub tightened
  std::vector<double> rf(rows.size(), 1.0);
  auto knot_of = [&](const Row& r) { return r.piece + r.side; };
  auto piece_values = [&](const Eigen::VectorXd& x, int i, double* v) {
    v[0] = x(i); v[1] = x(i + 1); v[2] = x(n + 1 + i); v[3] = x(n + 2 + i); v[4] = x(2 * n + 2 + i);
  };

  // The start: the reachability profile's speeds (feasible for v and a),
  // brought to rest at each kink crossing along the jerk-limited shape
  // mu ~ sigma^(2/3) (mu_ddot = J from rest: mu = J t^2 / 2,
  // sigma = J t^3 / 6) over twice the phase a jerk J = min_j jmax_j /
  // |ybar'_j| needs to reach the reachability speed there; rates by central
  // differences in time (0 at rest), durations from the path equation; then
  // scaled by s (mu -> s mu, a -> s^2 a, dt -> dt / s: the path equation is
  // invariant; v, a, j scale as s, s^2, s^3) until every limit holds at the
  // knots and midpoints.
  Eigen::VectorXd x0(3 * n + 2);
  {
    Eigen::VectorXd mu(n + 1), a = Eigen::VectorXd::Zero(n + 1), t(n + 1);
    for (int i = 0; i <= n; ++i) mu(i) = rest[static_cast<size_t>(i)] ? 0.0 : reach_speed(knots[static_cast<size_t>(i)].sigma);
    for (const Crossing& x : crossings) {
      double J = kInf;
      for (int j = 0; j < D; ++j)
        if (jmax(j) < kInf && x.dy[j] != 0.0) J = std::min(J, jmax(j) / std::abs(x.dy[j]));
      const double ur = std::max(reach_speed(std::max(0.0, x.sigma - h)), reach_speed(std::min(rp.length, x.sigma + h)));
      const double w = J < kInf ? std::max(2.0 * h, 2.0 * J / 6.0 * std::pow(2.0 * ur / J, 1.5)) : 2.0 * h;
      for (int i = 0; i <= n; ++i)
        mu(i) *= std::min(1.0, std::pow(std::abs(knots[static_cast<size_t>(i)].sigma - x.sigma) / w, 2.0 / 3.0));
    }
    // x0 from the speeds mu: rates by central differences in time (a start
    // in motion: its own rate), durations from the path equation.
    auto fill = [&]() {
      t(0) = 0.0;
      for (int i = 0; i < n; ++i) t(i + 1) = t(i) + 2.0 * hp(i) / std::max(mu(i) + mu(i + 1), 1e-300);
      for (int i = 1; i < n; ++i)
        if (!rest[static_cast<size_t>(i)]) a(i) = (mu(i + 1) - mu(i - 1)) / (t(i + 1) - t(i - 1));
      a(0) = rest[0] ? 0.0 : initial_rate;
      x0.head(n + 1) = mu;
      x0.segment(n + 1, n + 1) = a;
      for (int i = 0; i < n; ++i) {
        const double A = (a(i) - a(i + 1)) / 12.0, B = 0.5 * (mu(i) + mu(i + 1));
        const double disc = B * B + 4.0 * A * hp(i);
        x0(2 * n + 2 + i) =
            disc > 0.0 && B + std::sqrt(disc) > 0.0 ? 2.0 * hp(i) / (B + std::sqrt(disc)) : hp(i) / std::max(B, 1e-300);
      }
    };
    fill();
    double worst_v = 0.0, worst_a = 0.0, worst_j = 0.0;
    double v[5];
    for (const Row& r : rows) {
      if (r.kind == RowKind::kPath || r.kind == RowKind::kSpeedNonnegative || r.dof < 0) continue;
      piece_values(x0, r.piece, v);
      const double ratio = std::abs(RowValue(r, v)) / r.limit;
      if (r.kind == RowKind::kAcceleration || r.kind == RowKind::kMidAcceleration) worst_a = std::max(worst_a, ratio);
      else if (r.kind == RowKind::kMidVelocity) worst_v = std::max(worst_v, ratio);
      else worst_j = std::max(worst_j, ratio);
    }
    for (int i = 0; i <= n; ++i) worst_v = std::max(worst_v, x0(i) / ub(i));
    double s = 1.0;
    if (worst_v > 0.0) s = std::min(s, 1.0 / worst_v);
    if (worst_a > 0.0) s = std::min(s, 1.0 / std::sqrt(worst_a));
    if (worst_j > 0.0) s = std::min(s, 1.0 / std::cbrt(worst_j));
    s *= 0.95;
    x0.head(n + 1) *= s;
    x0.segment(n + 1, n + 1) *= s * s;
    x0.tail(n) /= s;
    for (int i = 0; i <= n; ++i) x0(i) = std::min(x0(i), ub(i));
    if (!at_rest) {
      // A start in motion: mu_0 is the motion's speed, not the scaled one.
      // The offset lambda_0 - s mu_0 fades out as (1 - sigma / W)^2 over
      // twice the phase the jerk needs to take it off at that speed
      // (mu_ddot = +-J: a change dmu in time 2 sqrt(dmu / J), and |a_0| / J
      // to cancel the motion's rate; J = min_j jmax_j / |ybar'_j|), at
      // least two grid intervals, at most half the path.
      mu = x0.head(n + 1);
      const double dmu = std::max(0.0, initial_speed - mu(0));
      double J = kInf;
      for (int j = 0; j < D; ++j)
        if (jmax(j) < kInf && gy(0, j) != 0.0) J = std::min(J, jmax(j) / std::abs(gy(0, j)));
      const double T = J < kInf ? 2.0 * std::sqrt(dmu / J) + std::abs(initial_rate) / J : 0.0;
      const double W = std::min(0.5 * rp.length, std::max(2.0 * h, 2.0 * initial_speed * T));
      for (int i = 0; i <= n; ++i) {
        const double q = std::max(0.0, 1.0 - knots[static_cast<size_t>(i)].sigma / W);
        if (!rest[static_cast<size_t>(i)]) mu(i) = std::min(ub(i), mu(i) + q * q * dmu);
      }
      mu(0) = initial_speed;
      fill();
      if (options.print_level > 0) std::printf("jerk profile: the start's offset %.4g fades over sigma %.4g\n", dmu, W);
    }
    if (options.print_level > 0) std::printf("jerk profile: start scaled by %.4g (v %.3g a %.3g j %.3g)\n", s, worst_v, worst_a, worst_j);
  }
  // The variables' scales (fixed over the re-solves): the start's largest
  // speed and rate, each duration its start value.
  Eigen::VectorXd xscale(3 * n + 2);
  {
    const double ms = std::max(x0.head(n + 1).maxCoeff(), 1e-300);
    const double as = std::max(x0.segment(n + 1, n + 1).cwiseAbs().maxCoeff(), 1e-300);
    xscale.head(n + 1).setConstant(ms);
    xscale.segment(n + 1, n + 1).setConstant(as);
    xscale.tail(n) = x0.tail(n);
  }

  const auto ipopt_lock = LockIpopt();  // released after the application (ipopt_lock.hpp)
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app = IpoptApplicationFactory();
  app->Options()->SetIntegerValue("print_level", options.print_level);
  app->Options()->SetStringValue("sb", "yes");
  app->Options()->SetNumericValue("tol", options.ipopt_tolerance);
  app->Options()->SetIntegerValue("max_iter", options.max_iterations);
  // The barrier strategy: adaptive from rest (tuned on the test cases,
  // formulation §12.8); monotone from a start in motion (measured on the
  // tests' starts in motion: 98-161 Ipopt iterations a plan, against up to
  // 2291 with the adaptive strategy, which left the nearly feasible start
  // and wandered through restoration phases, same optimum).
  const char* strategy = at_rest ? "adaptive" : "monotone";
  app->Options()->SetStringValue("mu_strategy", strategy);
  app->Options()->SetStringValue("nlp_scaling_method", "user-scaling");
  if (app->Initialize() != Ipopt::Solve_Succeeded) {
    Infeasible(&res, 0.0, "Ipopt failed to initialise");
    return res;
  }
  const double trigger = 1.0 + 0.1 * options.tolerance;
  Eigen::VectorXd sol, warm_zl, warm_zu, warm_lambda;
  std::vector<double> wv, wa, wj, smu, smd, smdd;
  // The dense check's refinement (below): kRefine - 1 points inside each
  // sample interval next to a maximum, their exact geometry computed once
  // per piece and solve (sub: per interval and point, ybar', ybar'',
  // ybar''' of every DOF), from the samples' states.
  constexpr int kRefine = 8;
  std::vector<double> sub;
  std::vector<char> sub_done;
  std::vector<double> rdof(static_cast<size_t>(3 * D));  // one piece's ratios per kind and DOF
  FixedStepIntegrator rk_check(FixedStepMethod::kRk4, hf);
  rs.SetSpeed(sgn);
  double worst = 0.0;
  int tightenings = 0;
  bool negative_speed = false, retried = false;
  for (;;) {
    for (size_t r = 0; r < rows.size(); ++r) {
      const Row& row = rows[r];
      const int k = knot_of(row), i = row.piece;
      switch (row.kind) {
        case RowKind::kAcceleration: rf[r] = fa(k, row.dof); break;
        case RowKind::kJerk: rf[r] = fj(k, row.dof); break;
        case RowKind::kMidVelocity: rf[r] = std::min(fv(i, row.dof), fv(i + 1, row.dof)); break;
        case RowKind::kMidAcceleration: rf[r] = std::min(fa(i, row.dof), fa(i + 1, row.dof)); break;
        case RowKind::kMidJerk: rf[r] = std::min(fj(i, row.dof), fj(i + 1, row.dof)); break;
        default: rf[r] = 1.0;
      }
    }
    for (int i = 0; i <= n; ++i) {
      // (From rest all of a knot's factors are equal: ub(i) times it, the
      // max_speed cap included.)
      double u = ums * fv.row(i).minCoeff();
      for (int j = 0; j < D; ++j) u = std::min(u, ubj(i, j) * fv(i, j));
      ubf(i) = u;
    }
    Ipopt::SmartPtr<JerkNlp> nlp = new JerkNlp(n, hp, rest, rows, ubf, rf, x0, xscale, initial_speed, initial_rate);
    if (res.solves > 0) {
      // A re-solve after a tightening: from the last solution and its
      // multipliers, with a small barrier parameter (the active set barely
      // changes).
      nlp->warm_zl = &warm_zl;
      nlp->warm_zu = &warm_zu;
      nlp->warm_lambda = &warm_lambda;
      app->Options()->SetStringValue("warm_start_init_point", "yes");
      app->Options()->SetNumericValue("mu_init", 1e-6);
      app->Options()->SetNumericValue("warm_start_bound_push", 1e-9);
      app->Options()->SetNumericValue("warm_start_bound_frac", 1e-9);
      app->Options()->SetNumericValue("warm_start_slack_bound_push", 1e-9);
      app->Options()->SetNumericValue("warm_start_slack_bound_frac", 1e-9);
      app->Options()->SetNumericValue("warm_start_mult_bound_push", 1e-9);
    }
    const Ipopt::ApplicationReturnStatus st = app->OptimizeTNLP(nlp);
    ++res.solves;
    if (Ipopt::IsValid(app->Statistics())) res.iterations += app->Statistics()->IterationCount();
    const bool solved = nlp->success && (st == Ipopt::Solve_Succeeded || st == Ipopt::Solved_To_Acceptable_Level);
    if (!solved && res.solves == 1 && !retried) {
      // A first solve that stalls: once more with the other barrier
      // strategy, from rest from half the speed; from a start in motion from
      // the same start (halved, its first piece would have to shed half the
      // motion's speed at once).
      retried = true;
      res.solves = 0;
      if (at_rest) {
        x0.head(n + 1) *= 0.5;
        x0.segment(n + 1, n + 1) *= 0.25;
        x0.tail(n) *= 2.0;
      }
      app->Options()->SetStringValue("mu_strategy", at_rest ? "monotone" : "adaptive");
      continue;
    }
    if (!solved) {
      // Where the returned point is farthest outside a limit.
      int at = 0;
      double far = -1.0;
      const Eigen::VectorXd& xs = nlp->solution;
      if (xs.size() == x0.size())
        for (const Row& r : rows) {
          if (r.kind != RowKind::kJerk && r.kind != RowKind::kAcceleration) continue;
          double v[5];
          piece_values(xs, r.piece, v);
          const double e = std::abs(RowValue(r, v)) / r.limit;
          if (e > far) { far = e; at = knot_of(r); }
        }
      std::string hint;
      if (!at_rest && !crossings.empty()) {
        // A start in motion must brake to rest at the first crossing
        // (formulation §12.8): a likely reason when it is near.
        char buf[200];
        std::snprintf(buf, sizeof buf, "; from the start's speed the profile must come to rest at the first kink "
                      "crossing, z = %.6f", PhaseZ(res.profile, crossings.front().sigma));
        hint = buf;
      }
      Infeasible(&res, knots[static_cast<size_t>(at)].sigma,
                 "no profile found under the jerk limits (Ipopt: " + nlp->status +
                     "); largest limit ratio of its last point " + std::to_string(far) + " at this phase" + hint);
      res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      return res;
    }
    sol = nlp->solution;
    warm_zl = nlp->z_lower;
    warm_zu = nlp->z_upper;
    warm_lambda = nlp->multipliers;
    // The dense check at the pieces' samples: at each the time the cubic
    // reaches its phase, and the speed's derivatives there.
    worst = 0.0;
    res.velocity_ratio = res.acceleration_ratio = res.jerk_ratio_max = 0.0;
    negative_speed = false;
    const bool more = tightenings < options.max_tightenings;
    bool tightened = false;
    for (int i = 0; i < n; ++i) {
      const double m0 = sol(i), m1 = sol(i + 1), a0 = sol(n + 1 + i), a1 = sol(n + 2 + i), dt = sol(2 * n + 2 + i);
      const int b = first[static_cast<size_t>(i)], ms = first[static_cast<size_t>(i) + 1] - b - 1;  // samples 0..ms
      for (std::vector<double>* w : {&wv, &wa, &wj, &smu, &smd, &smdd}) w->resize(static_cast<size_t>(ms + 1));
      sub.resize(static_cast<size_t>(ms) * kRefine * 3 * D);
      sub_done.assign(static_cast<size_t>(ms), 0);
      double rv = 0.0, ra = 0.0, rj = 0.0;
      for (int k = 0; k <= ms; ++k) {
        const double tau = k == 0 ? 0.0 : k == ms ? dt : CubicHermiteTimeAt(dt, m0, m1, a0, a1, sds[static_cast<size_t>(b + k)]);
        const size_t q = static_cast<size_t>(k);
        smu[q] = CubicHermiteSpeed(dt, m0, m1, a0, a1, tau, &smd[q], &smdd[q]);
        if (smu[q] < -1e-12 * std::max(1.0, std::max(m0, m1))) negative_speed = true;
      }
      for (int j = 0; j < D; ++j) {
        for (int k = 0; k <= ms; ++k) {
          const size_t q = static_cast<size_t>(k);
          const double mu = smu[q], md = smd[q], mdd = smdd[q];
          const int f = srow[static_cast<size_t>(b + k)];
          wv[q] = vmax(j) < kInf ? mu * std::abs(gy(f, j)) / vmax(j) : 0.0;
          wa[q] = amax(j) < kInf ? std::abs(md * gy(f, j) + mu * mu * gyy(f, j)) / amax(j) : 0.0;
          wj[q] = jmax(j) < kInf ? std::abs(mdd * gy(f, j) + 3.0 * mu * md * gyy(f, j) + mu * mu * mu * gyyy(f, j)) / jmax(j)
                                 : 0.0;
        }
        // Interior maxima only (with the end vertices the tightening
        // cascades; the ends are knots, held by the rows), each estimate
        // the larger of the parabola through the largest interior local
        // maximum and its neighbours (as §12.5) and the same estimate on
        // kRefine times the samples around it, with the exact geometry there
        // (the state by an RK4 step from the sample's, ybar', ybar'', ybar'''
        // by PathDerivatives). Within a piece the ratios are shaped by the
        // cubic mu(t) (mu_ddot linear in time, jumping at the knots) and the
        // jerk's terms cancel to a small part of each: the parabola alone
        // missed the jerk's peak by 1.1e-5 on Angle (with 8 x the samples
        // the vertex's error falls as 8^-4), and geometry interpolated
        // between the samples (linear ybar''') erred by 1e-3.
        const double* ph = &sds[static_cast<size_t>(b)];
        auto refined = [&](int kind, const std::vector<double>& w) {
          const double lim = kind == 0 ? vmax(j) : kind == 1 ? amax(j) : jmax(j);
          double best = SampledMaxAt(ph, w.data(), ms);
          if (!(lim < kInf)) return best;
          int ks = -1;
          for (int k = 1; k < ms; ++k)
            if (w[static_cast<size_t>(k)] >= w[static_cast<size_t>(k) - 1] &&
                w[static_cast<size_t>(k)] >= w[static_cast<size_t>(k) + 1] &&
                (ks < 0 || w[static_cast<size_t>(k)] > w[static_cast<size_t>(ks)]))
              ks = k;
          // The sample intervals to refine: both sides of that maximum, and
          // an end interval whose knot is larger than its neighbour (mu_ddot
          // jumps at the knots: the ratio can rise just inside the piece).
          int todo[4], nt = 0;
          if (ks > 0) { todo[nt++] = ks - 1; todo[nt++] = ks; }
          if (ms >= 1 && w[0] >= w[1] && ks != 1) todo[nt++] = 0;
          if (ms >= 2 && w[static_cast<size_t>(ms)] >= w[static_cast<size_t>(ms) - 1] && ks != ms - 1) todo[nt++] = ms - 1;
          for (int t = 0; t < nt; ++t) {
            const int m = todo[t];
            double* gm = &sub[static_cast<size_t>(m) * kRefine * 3 * D];
            const double del = ph[m + 1] - ph[m];
            if (!sub_done[static_cast<size_t>(m)]) {
              sub_done[static_cast<size_t>(m)] = 1;
              const int f0 = srow[static_cast<size_t>(b + m)];
              for (int q = 1; q < kRefine; ++q) {
                rk_check.Reset(rs, 0.0, gstate.row(f0).transpose());
                rk_check.Step(del * q / kRefine);
                double* e = gm + static_cast<size_t>(q) * 3 * D;
                pd.At(sgn, rk_check.state(), e, e + D, e + 2 * D);
              }
            }
            double px[kRefine + 1], pv[kRefine + 1];
            px[0] = ph[m];
            pv[0] = w[static_cast<size_t>(m)];
            px[kRefine] = ph[m + 1];
            pv[kRefine] = w[static_cast<size_t>(m) + 1];
            for (int q = 1; q < kRefine; ++q) {
              const double* e = gm + static_cast<size_t>(q) * 3 * D;
              const double dy = e[j], ddy = e[D + j], d3y = e[2 * D + j];
              px[q] = ph[m] + del * q / kRefine;
              const double tau = CubicHermiteTimeAt(dt, m0, m1, a0, a1, px[q]);
              double md, mdd;
              const double mu = CubicHermiteSpeed(dt, m0, m1, a0, a1, tau, &md, &mdd);
              const double v = kind == 0   ? mu * dy
                               : kind == 1 ? md * dy + mu * mu * ddy
                                           : mdd * dy + 3.0 * mu * md * ddy + mu * mu * mu * d3y;
              pv[q] = std::abs(v) / lim;
            }
            best = std::max(best, SampledMaxAt(px, pv, kRefine));
          }
          return best;
        };
        rdof[static_cast<size_t>(j)] = refined(0, wv);
        rdof[static_cast<size_t>(D + j)] = refined(1, wa);
        rdof[static_cast<size_t>(2 * D + j)] = refined(2, wj);
        rv = std::max(rv, rdof[static_cast<size_t>(j)]);
        ra = std::max(ra, rdof[static_cast<size_t>(D + j)]);
        rj = std::max(rj, rdof[static_cast<size_t>(2 * D + j)]);
      }
      res.velocity_ratio = std::max(res.velocity_ratio, rv);
      res.acceleration_ratio = std::max(res.acceleration_ratio, ra);
      res.jerk_ratio_max = std::max(res.jerk_ratio_max, rj);
      if (options.print_level > 1 && std::max(rv, std::max(ra, rj)) > 1.0 + 1e-3)
        std::printf("  piece %d [%.6g, %.6g] (rest %d %d, %d samples): v %.3g a %.3g j %.3g\n", i, knots[static_cast<size_t>(i)].sigma,
                    knots[static_cast<size_t>(i) + 1].sigma, rest[static_cast<size_t>(i)], rest[static_cast<size_t>(i) + 1], ms + 1, rv - 1, ra - 1, rj - 1);
      worst = std::max(worst, std::max(rv, std::max(ra, rj)));
      if (!more) continue;
      // As the reachability planner (§12.5), the limits at the piece's two
      // knots scaled down by 1 / the excess, and by 1 / (1 + 3 excess) once
      // it is below 1 %: scaled by the excess alone, the small excesses only
      // halved per re-solve (Monotone, n = 150: 21 re-solves to 1e-7), the
      // optimum moving the overshoot to the next piece.
      // Per DOF from a start in motion, else all of the knot's DOFs by
      // the piece's largest excess of the kind.
      auto factor = [](double r) { return r > 1.01 ? 1.0 / r : 1.0 / (1.0 + 3.0 * (r - 1.0)); };
      const double rmax[3] = {rv, ra, rj};
      Eigen::MatrixXd* f[3] = {&fv, &fa, &fj};
      for (int kind = 0; kind < 3; ++kind) {
        if (!(rmax[kind] > trigger)) continue;
        tightened = true;
        for (int j = 0; j < D; ++j) {
          const double r = per_dof ? rdof[static_cast<size_t>(kind * D + j)] : rmax[kind];
          if (!(r > trigger)) continue;
          (*f[kind])(i, j) *= factor(r);
          (*f[kind])(i + 1, j) *= factor(r);
        }
      }
    }
    if (options.print_level > 0)
      std::printf("jerk profile: solve %d (%d iterations so far): time %.9g, dense check v %.3g a %.3g j %.3g\n",
                  res.solves, res.iterations, nlp->objective, res.velocity_ratio - 1.0, res.acceleration_ratio - 1.0,
                  res.jerk_ratio_max - 1.0);
    if (worst <= trigger || !tightened) break;
    ++tightenings;
    x0 = sol;  // warm start from the last solution
  }

  // The profile: knots, rates, times.
  out.sigma.resize(n + 1);
  out.lambda.resize(n + 1);
  out.rate.resize(n + 1);
  out.time.resize(n + 1);
  out.lambda_dot.resize(n);
  out.velocity_ratio.resize(n + 1, D);
  out.acceleration_ratio.resize(n + 1, D);
  out.time(0) = 0.0;
  for (int i = 0; i <= n; ++i) {
    out.sigma(i) = knots[static_cast<size_t>(i)].sigma;
    out.lambda(i) = rest[static_cast<size_t>(i)] ? 0.0 : sgn * sol(i);
    out.rate(i) = rest[static_cast<size_t>(i)] ? 0.0 : sgn * sol(n + 1 + i);
    if (i < n) {
      const double dt = sol(2 * n + 2 + i);
      out.time(i + 1) = out.time(i) + dt;
      out.lambda_dot(i) = sgn * (sol(i + 1) - sol(i)) / dt;
    }
  }
  out.traversal_time = out.time(n);
  out.end_point = n;
  res.jerk_ratio = Eigen::MatrixXd::Zero(n + 1, D);
  for (int i = 0; i <= n; ++i) {
    const int f = knots[static_cast<size_t>(i)].before;
    const double mu = sol(i), a = sol(n + 1 + i);
    for (int j = 0; j < D; ++j) {
      out.velocity_ratio(i, j) = vmax(j) < kInf ? mu * std::abs(gy(f, j)) / vmax(j) : 0.0;
      out.acceleration_ratio(i, j) = amax(j) < kInf ? std::abs(a * gy(f, j) + mu * mu * gyy(f, j)) / amax(j) : 0.0;
      if (!(jmax(j) < kInf)) continue;
      for (int side = 0; side < 2; ++side) {
        const int piece = i - 1 + side;  // side 0: the piece ending here; 1: the one starting here
        if (piece < 0 || piece >= n) continue;
        const int gr = side == 0 ? knots[static_cast<size_t>(i)].before : knots[static_cast<size_t>(i)].after;
        double v[5];
        piece_values(sol, piece, v);
        const Row r{RowKind::kJerk, piece, side == 0 ? 1 : 0, j, gy(gr, j), gyy(gr, j), gyyy(gr, j), jmax(j)};
        res.jerk_ratio(i, j) = std::max(res.jerk_ratio(i, j), std::abs(RowValue(r, v)) / jmax(j));
      }
    }
  }
  for (const Crossing& x : crossings) {
    if (options.print_level > 0)
      std::printf("kink crossing: DOF %d at sigma %.12g, jump of ybar'' %.6g\n", x.dof, x.sigma,
                  x.ddy[1][x.dof] - x.ddy[0][x.dof]);
  }
  out.max_violation = worst;
  out.tightenings = tightenings;
  out.rolled_out_intervals = out.midpoint_intervals = 0;
  // Tightened while above tolerance / 10 (as the reachability planner);
  // within the tolerance itself after the last tightening: optimal.
  if (worst <= 1.0 + options.tolerance && !negative_speed) {
    out.status = ProfileStatus::kOptimal;
    out.message = "optimal";
  } else {
    out.status = ProfileStatus::kInexact;
    char buf[200];
    std::snprintf(buf, sizeof buf, "the dense check exceeds a limit by %.3g (relative) after %d tightenings%s",
                  worst - 1.0, tightenings, negative_speed ? "; the speed dips below 0 inside a piece" : "");
    out.message = buf;
  }
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace revdmp
