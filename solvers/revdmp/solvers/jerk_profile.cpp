// Jerk-limited speed profiles by Ipopt. See jerk_profile.hpp.
#include "revdmp/solvers/jerk_profile.hpp"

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
#include "revdmp/path_derivatives.hpp"

namespace revdmp {
namespace {

using Ipopt::Index;
using Ipopt::Number;
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kIpoptInf = 1e19;

// A function of one piece's five variables (mu_i, mu_{i+1}, a_i, a_{i+1},
// dt_i) with its gradient and Hessian, for the exact derivatives of the
// constraints (each is a rational function of these five).
struct H5 {
  double v = 0.0, g[5] = {0, 0, 0, 0, 0}, H[5][5] = {};
  H5() = default;
  H5(double c) : v(c) {}  // NOLINT: a constant
  static H5 Var(double value, int k) {
    H5 r(value);
    r.g[k] = 1.0;
    return r;
  }
};
H5 operator+(const H5& a, const H5& b) {
  H5 r(a.v + b.v);
  for (int p = 0; p < 5; ++p) {
    r.g[p] = a.g[p] + b.g[p];
    for (int q = 0; q < 5; ++q) r.H[p][q] = a.H[p][q] + b.H[p][q];
  }
  return r;
}
H5 operator*(double c, const H5& a) {
  H5 r(c * a.v);
  for (int p = 0; p < 5; ++p) {
    r.g[p] = c * a.g[p];
    for (int q = 0; q < 5; ++q) r.H[p][q] = c * a.H[p][q];
  }
  return r;
}
H5 operator-(const H5& a, const H5& b) { return a + (-1.0) * b; }
H5 operator*(const H5& a, const H5& b) {
  H5 r(a.v * b.v);
  for (int p = 0; p < 5; ++p) {
    r.g[p] = a.g[p] * b.v + a.v * b.g[p];
    for (int q = 0; q < 5; ++q) r.H[p][q] = a.H[p][q] * b.v + a.v * b.H[p][q] + a.g[p] * b.g[q] + b.g[p] * a.g[q];
  }
  return r;
}
H5 Reciprocal(const H5& a) {
  const double f = 1.0 / a.v, f1 = -f * f, f2 = 2.0 * f * f * f;
  H5 r(f);
  for (int p = 0; p < 5; ++p) {
    r.g[p] = f1 * a.g[p];
    for (int q = 0; q < 5; ++q) r.H[p][q] = f1 * a.H[p][q] + f2 * a.g[p] * a.g[q];
  }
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
};

// The second time derivative of mu at a piece's start or end.
template <typename S>
S SecondDerivative(const S& m0, const S& m1, const S& a0, const S& a1, const S& dt, int side) {
  const S inv = Reciprocal(dt);
  const S d = (m1 - m0) * inv;
  return side == 0 ? (6.0 * d - 4.0 * a0 - 2.0 * a1) * inv : (-6.0 * d + 2.0 * a0 + 4.0 * a1) * inv;
}

// At the piece's midpoint in time: the speed's derivatives there, the
// phase time travelled, the geometry interpolated to it (cubic Hermite of
// ybar' and of ybar'' from the knots' derivatives, linear ybar'''), and the
// row's quantity.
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
  const S t2 = th * th, t3 = t2 * th;
  const S h00 = 2.0 * t3 - 3.0 * t2 + 1.0, h10 = t3 - 2.0 * t2 + th, h01 = -2.0 * t3 + 3.0 * t2, h11 = t3 - t2;
  const S dy = row.p * h00 + (row.h * row.q) * h10 + row.p1 * h01 + (row.h * row.q1) * h11;
  switch (row.kind) {
    case RowKind::kMidVelocity: return mu * dy;
    case RowKind::kMidAcceleration: {
      const S ddy = row.q * h00 + (row.h * row.r) * h10 + row.q1 * h01 + (row.h * row.r1) * h11;
      return md * dy + (mu * mu) * ddy;
    }
    default: {
      const S ddy = row.q * h00 + (row.h * row.r) * h10 + row.q1 * h01 + (row.h * row.r1) * h11;
      const S dddy = row.r + (row.r1 - row.r) * th;
      return mdd * dy + 3.0 * (mu * md) * ddy + (mu * mu * mu) * dddy;
    }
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

class JerkNlp final : public Ipopt::TNLP {
 public:
  JerkNlp(int n, double h, const std::vector<Row>& rows, const Eigen::VectorXd& ub, const Eigen::VectorXd& factors_v,
          const std::vector<double>& row_factor, const Eigen::VectorXd& start)
      : n_(n), h_(h), rows_(rows), ub_(ub), fv_(factors_v), rf_(row_factor), start_(start) {}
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
      xu[Mu(i)] = std::min(kIpoptInf, ub_(i) * fv_(i));
      xl[A(i)] = -kIpoptInf;
      xu[A(i)] = kIpoptInf;
    }
    // From rest to rest: speed and acceleration 0 at both ends.
    for (int i : {0, n_}) xl[Mu(i)] = xu[Mu(i)] = xl[A(i)] = xu[A(i)] = 0.0;
    for (int i = 0; i < n_; ++i) {
      xl[Dt(i)] = 1e-9 * h_;
      xu[Dt(i)] = kIpoptInf;
    }
    (void)nv;
    for (Index r = 0; r < m; ++r) {
      const Row& row = rows_[static_cast<size_t>(r)];
      switch (row.kind) {
        case RowKind::kPath: gl[r] = gu[r] = h_; break;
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
    H5 v[5];
    for (Index r = 0; r < m; ++r) {
      PieceVars(rows_[static_cast<size_t>(r)].piece, idx);
      if (!val) {
        for (int k = 0; k < 5; ++k) {
          ir[5 * r + k] = r;
          jc[5 * r + k] = idx[k];
        }
        continue;
      }
      for (int k = 0; k < 5; ++k) v[k] = H5::Var(x[idx[k]], k);
      const H5 f = RowValue(rows_[static_cast<size_t>(r)], v);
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
  double h_;
  const std::vector<Row>& rows_;
  const Eigen::VectorXd& ub_;
  const Eigen::VectorXd& fv_;
  const std::vector<double>& rf_;
  const Eigen::VectorXd& start_;
};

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
  JerkProfileResult res;
  ProfileLimits va = limits;
  va.jmax.resize(0);
  planner.SetLimits(va);
  const SpeedProfile& rp = planner.Plan(direction, x_from, 0.0);
  res.profile = rp;
  res.reachability_time = rp.traversal_time;
  if (!rp.ok()) {
    res.profile.status = ProfileStatus::kInfeasible;
    res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return res;
  }
  SpeedProfile& out = res.profile;
  const PathGeometry& g = planner.geometry();
  const int n = so.intervals, c = so.check_subdivisions;
  const double h = rp.length / n, hf = g.step;
  const double sgn = direction == ProfileDirection::kForward ? 1.0 : -1.0;
  const Eigen::Index M = g.state.rows();
  // ybar''' on the fine grid, exact (the model's equations in Taylor2).
  Eigen::MatrixXd dddy(M, D);
  {
    PathDerivatives pd(sys);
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
  const Eigen::VectorXd amax = limits.amax.size() ? limits.amax : Eigen::VectorXd::Constant(D, kInf);
  // A crossing of the stabilised LDE's kink (ybar = y0_d forwards, g_d
  // backwards: the flip of (13), (14)) makes J, hence ybar'' = (J F)_y, jump
  // by Delta: the acceleration steps by mu^2 Delta there, an impulse of
  // jerk at any nonzero speed. The speed at the crossing's knots is capped
  // so that the step stays below tolerance / 2 of the acceleration limit
  // (the jerk limit holds everywhere else); without an acceleration limit
  // on that DOF no bound applies: infeasible. The path starts on the kink:
  // only a sign change between values beyond rounding (|root| > 1e-9 of the
  // range) is a crossing.
  Eigen::VectorXd kink_cap = Eigen::VectorXd::Constant(n + 1, kInf);
  struct Crossing {
    double sigma, jump;
    int dof;
  };
  std::vector<Crossing> crossings;
  if (sys.model().options.stabilisation == Stabilisation::kStabilised) {
    RdmpSystem& rs = planner.system();
    Eigen::VectorXd r1(rs.num_roots()), r0 = Eigen::VectorXd::Zero(rs.num_roots()), xa(1 + D);
    Eigen::VectorXi last = Eigen::VectorXi::Zero(D), last_row = Eigen::VectorXi::Zero(D);
    const int side = direction == ProfileDirection::kForward ? 0 : 1;
    for (Eigen::Index k = 0; k < M; ++k) {
      xa = g.state.row(k).transpose();
      rs.Roots(0.0, xa, r1);
      for (int j = 0; j < D; ++j) {
        const double r = r1(2 * j + side);
        if (!(std::abs(r) > 1e-9)) continue;
        const int sg = r > 0.0 ? 1 : -1;
        if (last(j) != 0 && sg != last(j)) {
          if (!(amax(j) < kInf) && options.bound_kink_steps) {
            Infeasible(&res, k * hf,
                       "the path crosses the stabilised LDE's kink of DOF '" + sys.dof_names()[static_cast<size_t>(j)] +
                           "' (its " + (side == 0 ? "start" : "goal") +
                           "), where its acceleration steps at any nonzero speed: a jerk limit needs an acceleration "
                           "limit on that DOF to bound the step");
            return res;
          }
          // The jump of ybar''_j across the kink: J F on either side of the
          // crossing's state (interpolated between the rows), 1e-9 of the
          // DOF's range away from it along y_j (the smooth change is
          // negligible there, the flip's is not).
          const double ra = r0(2 * j + side), th = ra / (ra - r);
          const Eigen::VectorXd xc = (1.0 - th) * g.state.row(last_row(j)).transpose() + th * xa;
          const double range = std::abs(sys.model().amplitude[static_cast<size_t>(j)].range) *
                               std::abs(sys.map(j).S);
          double jump = 0.0;
          {
            Eigen::VectorXd xs = xc, f(1 + D);
            Eigen::MatrixXd J(1 + D, 1 + D);
            double dd[2];
            rs.SetSpeed(sgn);
            for (int q = 0; q < 2; ++q) {
              xs(1 + j) = xc(1 + j) + (q == 0 ? -1.0 : 1.0) * 1e-9 * std::max(range, 1e-300);
              rs.Derivatives(0.0, xs, f);
              rs.Jacobian(0.0, xs, J);
              dd[q] = J.row(1 + j).dot(f);
            }
            jump = std::abs(dd[1] - dd[0]);
          }
          const double cap = jump > 0.0 ? std::sqrt(0.5 * options.tolerance * amax(j) / jump) : kInf;
          const int i0 = static_cast<int>(last_row(j) / c), i1 = static_cast<int>((k + c - 1) / c);
          if (options.bound_kink_steps)
            for (int i = i0; i <= std::min(i1, n); ++i) kink_cap(i) = std::min(kink_cap(i), cap);
          crossings.push_back({last_row(j) * hf + th * (k - last_row(j)) * hf, jump, j});
          ++res.kink_crossings;
        }
        last(j) = sg;
        last_row(j) = static_cast<int>(k);
        r0(2 * j + side) = r;
      }
    }
  }
  const Eigen::VectorXd& vmax = limits.vmax;
  const Eigen::VectorXd& jmax = limits.jmax;
  // A zero jerk limit on a DOF the path moves: from rest its speed could
  // never change.
  for (int j = 0; j < D; ++j) {
    if (jmax(j) != 0.0) continue;
    for (Eigen::Index k = 0; k < M; ++k)
      if (g.dy(k, j) != 0.0) {
        Infeasible(&res, k * hf,
                   "the jerk limit of DOF '" + sys.dof_names()[static_cast<size_t>(j)] +
                       "' is 0 where the path moves it: from rest the speed cannot change");
        return res;
      }
  }
  // Velocity bounds on mu at the knots.
  Eigen::VectorXd ub(n + 1);
  for (int i = 0; i <= n; ++i) {
    double u = std::min(std::min(so.max_speed, kink_cap(i)), kIpoptInf);
    for (int j = 0; j < D; ++j) {
      const double v = std::abs(g.dy(i * c, j));
      if (v > 0.0 && vmax(j) < kInf) u = std::min(u, vmax(j) / v);
    }
    ub(i) = u;
  }
  // The rows.
  std::vector<Row> rows;
  for (int i = 0; i < n; ++i) {
    rows.push_back({RowKind::kPath, i, 0, -1, 0, 0, 0, 0});
    for (int side = 0; side < 2; ++side) {
      const int k = (i + side) * c;
      if (side == 1 && i + 1 < n)
        for (int j = 0; j < D; ++j)
          if (amax(j) < kInf) rows.push_back({RowKind::kAcceleration, i, 1, j, g.dy(k, j), g.ddy(k, j), 0, amax(j)});
      for (int j = 0; j < D; ++j)
        if (jmax(j) < kInf) rows.push_back({RowKind::kJerk, i, side, j, g.dy(k, j), g.ddy(k, j), dddy(k, j), jmax(j)});
    }
    // At the piece's midpoint in time: the cubic's interior (without these
    // a weak jerk limit lets the rates zigzag between knots).
    const int k0 = i * c, k1 = (i + 1) * c;
    for (int j = 0; j < D; ++j) {
      const Row base{RowKind::kMidVelocity, i, 0, j, g.dy(k0, j), g.ddy(k0, j), dddy(k0, j), 0.0,
                     g.dy(k1, j), g.ddy(k1, j), dddy(k1, j), h};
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
  // The capped speed at a kink crossing holds inside the piece too (at its
  // midpoint; the crossing itself is checked below).
  for (int i = 0; i < n; ++i)
    if (kink_cap(i) < kInf && kink_cap(i + 1) < kInf) {
      Row r{RowKind::kMidVelocity, i, 0, -1, 1.0, 0.0, 0.0, std::min(kink_cap(i), kink_cap(i + 1)), 1.0, 0.0, 0.0, h};
      rows.push_back(r);
    }
  // The speed leaves and approaches rest from above.
  rows.push_back({RowKind::kSpeedNonnegative, 0, 0, -1, 0, 0, 0, 0});
  rows.push_back({RowKind::kSpeedNonnegative, n - 1, 1, -1, 0, 0, 0, 0});
  // Tightening factors per knot: velocity, acceleration, jerk.
  Eigen::VectorXd fv = Eigen::VectorXd::Ones(n + 1), fa = fv, fj = fv;
  std::vector<double> rf(rows.size(), 1.0);
  auto knot_of = [&](const Row& r) { return r.piece + r.side; };

  // The start: the reachability profile's speeds and mean rates, the
  // durations from the path constraint, scaled until every limit holds at
  // the knots.
  Eigen::VectorXd x0(3 * n + 2);
  {
    Eigen::VectorXd mu = rp.lambda.cwiseAbs(), a(n + 1);
    a(0) = a(n) = 0.0;
    for (int i = 1; i < n; ++i) a(i) = 0.5 * sgn * (rp.lambda_dot(i - 1) + rp.lambda_dot(i));
    for (int i = 0; i <= n; ++i) {
      x0(i) = mu(i);
      x0(n + 1 + i) = a(i);
    }
    for (int i = 0; i < n; ++i) {
      const double A = (a(i) - a(i + 1)) / 12.0, B = 0.5 * (mu(i) + mu(i + 1));
      const double disc = B * B + 4.0 * A * h;
      x0(2 * n + 2 + i) = disc > 0.0 && B + std::sqrt(disc) > 0.0 ? 2.0 * h / (B + std::sqrt(disc)) : h / std::max(B, 1e-300);
    }
    double worst_v = 0.0, worst_a = 0.0, worst_j = 0.0;
    double v[5];
    for (const Row& r : rows) {
      if (r.kind == RowKind::kPath || r.kind == RowKind::kSpeedNonnegative || r.dof < 0) continue;
      v[0] = x0(r.piece); v[1] = x0(r.piece + 1); v[2] = x0(n + 1 + r.piece); v[3] = x0(n + 2 + r.piece);
      v[4] = x0(2 * n + 2 + r.piece);
      const double ratio = std::abs(RowValue(r, v)) / r.limit;
      if (r.kind == RowKind::kAcceleration || r.kind == RowKind::kMidAcceleration) worst_a = std::max(worst_a, ratio);
      else if (r.kind == RowKind::kMidVelocity) worst_v = std::max(worst_v, ratio);
      else worst_j = std::max(worst_j, ratio);
    }
    // (A kink crossing's speed cap is not scaled for: the start is clipped
    // there, so that the rest of the profile keeps its speed.)
    for (int i = 0; i <= n; ++i)
      if (!(kink_cap(i) < kInf)) worst_v = std::max(worst_v, x0(i) / ub(i));
    double s = 1.0;
    if (worst_v > 0.0) s = std::min(s, 1.0 / worst_v);
    if (worst_a > 0.0) s = std::min(s, 1.0 / std::sqrt(worst_a));
    if (worst_j > 0.0) s = std::min(s, 1.0 / std::cbrt(worst_j));
    s *= 0.95;
    x0.head(n + 1) *= s;
    x0.segment(n + 1, n + 1) *= s * s;
    x0.tail(n) /= s;
    for (int i = 0; i <= n; ++i) x0(i) = std::min(x0(i), ub(i));
  }

  Ipopt::SmartPtr<Ipopt::IpoptApplication> app = IpoptApplicationFactory();
  app->Options()->SetIntegerValue("print_level", options.print_level);
  app->Options()->SetStringValue("sb", "yes");
  app->Options()->SetNumericValue("tol", options.ipopt_tolerance);
  app->Options()->SetIntegerValue("max_iter", options.max_iterations);
  app->Options()->SetStringValue("mu_strategy", "adaptive");
  if (app->Initialize() != Ipopt::Solve_Succeeded) {
    Infeasible(&res, 0.0, "Ipopt failed to initialise");
    return res;
  }
  const double trigger = 1.0 + 0.1 * options.tolerance;
  Eigen::VectorXd sol, warm_zl, warm_zu, warm_lambda;
  std::vector<double> wv(static_cast<size_t>(c + 1)), wa(wv.size()), wj(wv.size()), smu(wv.size()), smd(wv.size()),
      smdd(wv.size());
  double worst = 0.0;
  int tightenings = 0;
  bool negative_speed = false, retried = false;
  for (;;) {
    for (size_t r = 0; r < rows.size(); ++r) {
      const Row& row = rows[r];
      const int k = knot_of(row), i = row.piece;
      switch (row.kind) {
        case RowKind::kAcceleration: rf[r] = fa(k); break;
        case RowKind::kJerk: rf[r] = fj(k); break;
        case RowKind::kMidVelocity: rf[r] = std::min(fv(i), fv(i + 1)); break;
        case RowKind::kMidAcceleration: rf[r] = std::min(fa(i), fa(i + 1)); break;
        case RowKind::kMidJerk: rf[r] = std::min(fj(i), fj(i + 1)); break;
        default: rf[r] = 1.0;
      }
    }
    Ipopt::SmartPtr<JerkNlp> nlp = new JerkNlp(n, h, rows, ub, fv, rf, x0);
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
      // The first solve from the scaled reachability profile can stall
      // (measured: Monotone backward at 80 / 60 / 50 % of the peaks, 3000
      // iterations): once more from half the speed, with the monotone
      // barrier strategy.
      retried = true;
      res.solves = 0;
      x0.head(n + 1) *= 0.5;
      x0.segment(n + 1, n + 1) *= 0.25;
      x0.tail(n) *= 2.0;
      app->Options()->SetStringValue("mu_strategy", "monotone");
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
          double v[5] = {xs(r.piece), xs(r.piece + 1), xs(n + 1 + r.piece), xs(n + 2 + r.piece), xs(2 * n + 2 + r.piece)};
          const double e = std::abs(RowValue(r, v)) / r.limit;
          if (e > far) { far = e; at = knot_of(r); }
        }
      Infeasible(&res, at * h,
                 "no profile found under the jerk limits (Ipopt: " + nlp->status +
                     "); largest limit ratio of its last point " + std::to_string(far) + " at this phase");
      res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      return res;
    }
    sol = nlp->solution;
    warm_zl = nlp->z_lower;
    warm_zu = nlp->z_upper;
    warm_lambda = nlp->multipliers;
    // The dense check on the fine grid: at each fine phase the time the
    // cubic reaches it, and the speed's derivatives there.
    worst = 0.0;
    res.velocity_ratio = res.acceleration_ratio = res.jerk_ratio_max = 0.0;
    negative_speed = false;
    const bool more = tightenings < options.max_tightenings;
    bool tightened = false;
    for (int i = 0; i < n; ++i) {
      const double m0 = sol(i), m1 = sol(i + 1), a0 = sol(n + 1 + i), a1 = sol(n + 2 + i), dt = sol(2 * n + 2 + i);
      double rv = 0.0, ra = 0.0, rj = 0.0;
      for (int k = 0; k <= c; ++k) {
        const double tau = k == 0 ? 0.0 : k == c ? dt : CubicHermiteTimeAt(dt, m0, m1, a0, a1, k * hf);
        const size_t q = static_cast<size_t>(k);
        smu[q] = CubicHermiteSpeed(dt, m0, m1, a0, a1, tau, &smd[q], &smdd[q]);
        if (smu[q] < -1e-12 * std::max(1.0, std::max(m0, m1))) negative_speed = true;
      }
      for (int j = 0; j < D; ++j) {
        for (int k = 0; k <= c; ++k) {
          const size_t q = static_cast<size_t>(k);
          const double mu = smu[q], md = smd[q], mdd = smdd[q];
          const int f = i * c + k;
          wv[static_cast<size_t>(k)] = vmax(j) < kInf ? mu * std::abs(g.dy(f, j)) / vmax(j) : 0.0;
          wa[static_cast<size_t>(k)] = amax(j) < kInf ? std::abs(md * g.dy(f, j) + mu * mu * g.ddy(f, j)) / amax(j) : 0.0;
          wj[static_cast<size_t>(k)] =
              jmax(j) < kInf
                  ? std::abs(mdd * g.dy(f, j) + 3.0 * mu * md * g.ddy(f, j) + mu * mu * mu * dddy(f, j)) / jmax(j)
                  : 0.0;
        }
        // Interior maxima only: with the end vertices the tightening of the
        // jerk transcription cascades (Ipopt then fails on Monotone and
        // LeavingDemo); its CVODE test holds every limit within 1e-6.
        rv = std::max(rv, SampledMax(wv.data(), c, false));
        ra = std::max(ra, SampledMax(wa.data(), c, false));
        rj = std::max(rj, SampledMax(wj.data(), c, false));
      }
      res.velocity_ratio = std::max(res.velocity_ratio, rv);
      res.acceleration_ratio = std::max(res.acceleration_ratio, ra);
      res.jerk_ratio_max = std::max(res.jerk_ratio_max, rj);
      worst = std::max(worst, std::max(rv, std::max(ra, rj)));
      // The speed at the kink crossings in this piece against their caps.
      for (const Crossing& x : crossings) {
        if (std::min(n - 1, static_cast<int>(x.sigma / h)) != i || !(kink_cap(i) < kInf)) continue;
        const double tau = CubicHermiteTimeAt(dt, m0, m1, a0, a1, x.sigma - i * h);
        const double cap = std::min(kink_cap(i), kink_cap(i + 1));
        rv = std::max(rv, CubicHermiteSpeed(dt, m0, m1, a0, a1, tau) / cap);
      }
      res.velocity_ratio = std::max(res.velocity_ratio, rv);
      worst = std::max(worst, rv);
      if (!more) continue;
      // As the reachability planner (§12.5), the limits at the piece's two
      // knots scaled down by 1 / the excess, and by 1 / (1 + 3 excess) once
      // it is below 1 %: scaled by the excess alone, the small excesses only
      // halved per re-solve (Monotone, n = 150: 21 re-solves to 1e-7), the
      // optimum moving the overshoot to the next piece.
      auto factor = [](double r) { return r > 1.01 ? 1.0 / r : 1.0 / (1.0 + 3.0 * (r - 1.0)); };
      if (rv > trigger) { fv(i) *= factor(rv); fv(i + 1) *= factor(rv); tightened = true; }
      if (ra > trigger) { fa(i) *= factor(ra); fa(i + 1) *= factor(ra); tightened = true; }
      if (rj > trigger) { fj(i) *= factor(rj); fj(i + 1) *= factor(rj); tightened = true; }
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
  out.rate.resize(n + 1);
  out.time(0) = 0.0;
  for (int i = 0; i <= n; ++i) {
    out.sigma(i) = i * h;
    out.lambda(i) = sgn * sol(i);
    out.rate(i) = sgn * sol(n + 1 + i);
    if (i < n) {
      const double dt = sol(2 * n + 2 + i);
      out.time(i + 1) = out.time(i) + dt;
      out.lambda_dot(i) = sgn * (sol(i + 1) - sol(i)) / dt;
    }
  }
  out.lambda(0) = out.lambda(n) = out.rate(0) = out.rate(n) = 0.0;
  out.traversal_time = out.time(n);
  out.end_point = n;
  res.jerk_ratio = Eigen::MatrixXd::Zero(n + 1, D);
  for (int i = 0; i <= n; ++i) {
    const int f = i * c;
    const double mu = sol(i), a = sol(n + 1 + i);
    for (int j = 0; j < D; ++j) {
      out.velocity_ratio(i, j) = vmax(j) < kInf ? mu * std::abs(g.dy(f, j)) / vmax(j) : 0.0;
      out.acceleration_ratio(i, j) = amax(j) < kInf ? std::abs(a * g.dy(f, j) + mu * mu * g.ddy(f, j)) / amax(j) : 0.0;
      if (!(jmax(j) < kInf)) continue;
      for (int side = 0; side < 2; ++side) {
        const int piece = i - 1 + side;  // side 0: the piece ending here; 1: the one starting here
        if (piece < 0 || piece >= n) continue;
        double v[5] = {sol(piece), sol(piece + 1), sol(n + 1 + piece), sol(n + 2 + piece), sol(2 * n + 2 + piece)};
        const Row r{RowKind::kJerk, piece, side == 0 ? 1 : 0, j, g.dy(f, j), g.ddy(f, j), dddy(f, j), jmax(j)};
        res.jerk_ratio(i, j) = std::max(res.jerk_ratio(i, j), std::abs(RowValue(r, v)) / jmax(j));
      }
    }
  }
  // The acceleration's step at each kink crossing: mu^2 |jump| there.
  for (const Crossing& x : crossings) {
    const int i = std::min(n - 1, static_cast<int>(x.sigma / h));
    const double dt = sol(2 * n + 2 + i);
    const double tau = CubicHermiteTimeAt(dt, sol(i), sol(i + 1), sol(n + 1 + i), sol(n + 2 + i), x.sigma - i * h);
    const double mu = CubicHermiteSpeed(dt, sol(i), sol(i + 1), sol(n + 1 + i), sol(n + 2 + i), tau);
    res.kink_step = std::max(res.kink_step, mu * mu * x.jump / amax(x.dof));
    if (options.print_level > 0)
      std::printf("kink crossing: DOF %d at sigma %.6g (piece %d), jump %.4g, mu %.4g, cap at knots %.4g %.4g\n", x.dof,
                  x.sigma, i, x.jump, mu, kink_cap(i), kink_cap(i + 1));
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
