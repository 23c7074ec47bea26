// Ipopt transcription of the speed-profile problem. See ipopt_profile.hpp.
#include "revdmp/solvers/ipopt_profile.hpp"
#include "revdmp/solvers/ipopt_lock.hpp"

#include <IpIpoptApplication.hpp>
#include <IpSolveStatistics.hpp>
#include <IpTNLP.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <vector>

#include "revdmp/error.hpp"

namespace revdmp {
namespace {

using Ipopt::Index;
using Ipopt::Number;

// One acceleration constraint: p * x_i + q * lambda_k^2, k = i (at the
// interval's start) or i + 1 (at its end).
struct AccRow {
  int i;
  bool at_end;
  double p, q, A;
};

class ProfileNlp final : public Ipopt::TNLP {
 public:
  ProfileNlp(int n, double h, std::vector<double> ub, std::vector<AccRow> rows, double l0, bool rest)
      : n_(n), h_(h), ub_(std::move(ub)), rows_(std::move(rows)), l0_(l0), rest_(rest) {}
  Eigen::VectorXd solution;
  double objective = 0.0;
  bool success = false;
  std::string status;

  bool get_nlp_info(Index& nv, Index& m, Index& nnz_jac, Index& nnz_h, IndexStyleEnum& style) override {
    nv = n_ + 1;
    m = static_cast<Index>(rows_.size());
    nnz_jac = 2 * m;
    nnz_h = (n_ + 1) + n_;
    style = TNLP::C_STYLE;
    return true;
  }
  bool get_bounds_info(Index nv, Number* xl, Number* xu, Index m, Number* gl, Number* gu) override {
    for (Index i = 0; i < nv; ++i) {
      xl[i] = 0.0;
      xu[i] = ub_[static_cast<size_t>(i)];
    }
    xl[0] = xu[0] = l0_;
    if (rest_) xl[n_] = xu[n_] = 0.0;
    for (Index r = 0; r < m; ++r) {
      gl[r] = -rows_[static_cast<size_t>(r)].A;
      gu[r] = rows_[static_cast<size_t>(r)].A;
    }
    return true;
  }
  bool get_starting_point(Index nv, bool, Number* x, bool, Number*, Number*, Index, bool, Number*) override {
    // A slow constant speed (feasible for the velocity bounds): the start
    // Ipopt's barrier moves inwards from.
    double c = 1e300;
    for (Index i = 1; i < nv - 1; ++i) c = std::min(c, ub_[static_cast<size_t>(i)]);
    for (const AccRow& r : rows_)
      if (r.q != 0.0) c = std::min(c, std::sqrt(r.A / std::abs(r.q)));
    c = std::min(0.5 * c, 1e3);
    for (Index i = 0; i < nv; ++i) x[i] = c;
    x[0] = l0_;
    if (rest_) x[n_] = 0.0;
    return true;
  }
  bool eval_f(Index, const Number* x, bool, Number& f) override {
    f = 0.0;
    for (int i = 0; i < n_; ++i) f += 2.0 * h_ / (x[i] + x[i + 1]);
    return std::isfinite(f);
  }
  bool eval_grad_f(Index nv, const Number* x, bool, Number* g) override {
    std::fill(g, g + nv, 0.0);
    for (int i = 0; i < n_; ++i) {
      const double s = x[i] + x[i + 1];
      const double d = -2.0 * h_ / (s * s);
      g[i] += d;
      g[i + 1] += d;
    }
    return true;
  }
  bool eval_g(Index, const Number* x, bool, Index m, Number* g) override {
    for (Index r = 0; r < m; ++r) {
      const AccRow& a = rows_[static_cast<size_t>(r)];
      const double xi = (x[a.i + 1] * x[a.i + 1] - x[a.i] * x[a.i]) / (2.0 * h_);
      const double l = a.at_end ? x[a.i + 1] : x[a.i];
      g[r] = a.p * xi + a.q * l * l;
    }
    return true;
  }
  bool eval_jac_g(Index, const Number* x, bool, Index m, Index, Index* ir, Index* jc, Number* v) override {
    for (Index r = 0; r < m; ++r) {
      const AccRow& a = rows_[static_cast<size_t>(r)];
      if (!v) {
        ir[2 * r] = ir[2 * r + 1] = r;
        jc[2 * r] = a.i;
        jc[2 * r + 1] = a.i + 1;
        continue;
      }
      const double li = x[a.i], lj = x[a.i + 1];
      v[2 * r] = -a.p * li / h_ + (a.at_end ? 0.0 : 2.0 * a.q * li);
      v[2 * r + 1] = a.p * lj / h_ + (a.at_end ? 2.0 * a.q * lj : 0.0);
    }
    return true;
  }
  bool eval_h(Index nv, const Number* x, bool, Number sf, Index m, const Number* mu, bool, Index, Index* ir, Index* jc,
              Number* v) override {
    // Entries: (i, i) for i = 0..n, then (i + 1, i) for i = 0..n-1.
    if (!v) {
      for (Index i = 0; i < nv; ++i) ir[i] = jc[i] = i;
      for (int i = 0; i < n_; ++i) {
        ir[nv + i] = i + 1;
        jc[nv + i] = i;
      }
      return true;
    }
    std::fill(v, v + nv + n_, 0.0);
    for (int i = 0; i < n_; ++i) {
      const double s = x[i] + x[i + 1];
      const double d = sf * 4.0 * h_ / (s * s * s);
      v[i] += d;
      v[i + 1] += d;
      v[nv + i] += d;
    }
    for (Index r = 0; r < m; ++r) {
      const AccRow& a = rows_[static_cast<size_t>(r)];
      v[a.i] += mu[r] * (-a.p / h_ + (a.at_end ? 0.0 : 2.0 * a.q));
      v[a.i + 1] += mu[r] * (a.p / h_ + (a.at_end ? 2.0 * a.q : 0.0));
    }
    return true;
  }
  void finalize_solution(Ipopt::SolverReturn st, Index nv, const Number* x, const Number*, const Number*, Index,
                         const Number*, const Number*, Number obj, const Ipopt::IpoptData*,
                         Ipopt::IpoptCalculatedQuantities*) override {
    solution = Eigen::Map<const Eigen::VectorXd>(x, nv);
    objective = obj;
    success = st == Ipopt::SUCCESS || st == Ipopt::STOP_AT_ACCEPTABLE_POINT;
    status = st == Ipopt::SUCCESS ? "success" : st == Ipopt::STOP_AT_ACCEPTABLE_POINT ? "acceptable" : "failed (Ipopt status " + std::to_string(static_cast<int>(st)) + ")";
  }

 private:
  int n_;
  double h_;
  std::vector<double> ub_;
  std::vector<AccRow> rows_;
  double l0_;
  bool rest_;
};

}  // namespace

IpoptProfileResult SolveProfileIpopt(const PathGeometry& g, int n, const ProfileLimits& lim, double initial_speed,
                                     bool end_at_rest, const IpoptProfileOptions& options, double max_speed) {
  const auto t0 = std::chrono::steady_clock::now();
  const Eigen::Index M = g.dy.rows();
  const Eigen::Index D = g.dy.cols();
  if (n < 1 || M < 2 || (M - 1) % n != 0)
    throw InputError("ipopt profile: " + std::to_string(M) + " geometry rows do not refine " + std::to_string(n) + " intervals");
  if (lim.vmax.size() != D || (lim.amax.size() != 0 && lim.amax.size() != D))
    throw InputError("ipopt profile: limits expected " + std::to_string(D) + " values per kind");
  const int m = static_cast<int>((M - 1) / n);
  const double h = g.step * m;
  std::vector<double> ub(static_cast<size_t>(n + 1));
  for (int i = 0; i <= n; ++i) {
    double u = std::min(max_speed, 1e100);
    for (Eigen::Index j = 0; j < D; ++j) {
      const double v = std::abs(g.dy(i * m, j));
      if (v > 0.0 && std::isfinite(lim.vmax(j))) u = std::min(u, lim.vmax(j) / v);
    }
    ub[static_cast<size_t>(i)] = u;
  }
  std::vector<AccRow> rows;
  if (lim.amax.size())
    for (int i = 0; i < n; ++i)
      for (Eigen::Index j = 0; j < D; ++j) {
        if (!std::isfinite(lim.amax(j))) continue;
        rows.push_back({i, false, g.dy(i * m, j), g.ddy(i * m, j), lim.amax(j)});
        rows.push_back({i, true, g.dy((i + 1) * m, j), g.ddy((i + 1) * m, j), lim.amax(j)});
      }
  Ipopt::SmartPtr<ProfileNlp> nlp = new ProfileNlp(n, h, ub, rows, initial_speed, end_at_rest);
  const auto ipopt_lock = LockIpopt();  // released after the application (ipopt_lock.hpp)
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app = IpoptApplicationFactory();
  app->Options()->SetIntegerValue("print_level", options.print_level);
  app->Options()->SetStringValue("sb", "yes");
  app->Options()->SetNumericValue("tol", options.tolerance);
  app->Options()->SetIntegerValue("max_iter", options.max_iterations);
  app->Options()->SetStringValue("mu_strategy", "adaptive");
  IpoptProfileResult r;
  if (app->Initialize() != Ipopt::Solve_Succeeded) {
    r.message = "Ipopt failed to initialise";
    return r;
  }
  const Ipopt::ApplicationReturnStatus st = app->OptimizeTNLP(nlp);
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.converged = nlp->success && (st == Ipopt::Solve_Succeeded || st == Ipopt::Solved_To_Acceptable_Level);
  r.message = nlp->status.empty() ? "Ipopt returned " + std::to_string(static_cast<int>(st)) : nlp->status;
  r.traversal_time = nlp->objective;
  r.lambda = nlp->solution;
  if (Ipopt::IsValid(app->Statistics())) r.iterations = app->Statistics()->IterationCount();
  return r;
}

}  // namespace revdmp
