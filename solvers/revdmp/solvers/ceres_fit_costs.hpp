// The residuals of the Ceres fits (ceres_fit.hpp), as functors templated on
// the scalar for ceres::DynamicAutoDiffCostFunction. Exposed for the tests
// (gradient checks); users call the functions of ceres_fit.hpp.
//
// Every residual block covers ONE DOF of one or several demonstrations and is
// evaluated with a one-DOF sub-model of the RdmpModel: the DOFs of a
// reversible DMP are independent given the shared phase, so the sub-model's
// right-hand side is exactly that DOF's row of the full model's (the same
// rdmp_kernel::Derivatives, nothing re-derived). Its parameter blocks:
//
//   w_fwd (N)   forcing weights of the DOF, forward term
//   w_rev (N)   reverse term (only when the block uses it, see below)
//   u     (N)   centre increments (BasisParametrisation)
//   ell   (N)   log widths (BasisParametrisation)
//
// Target residual (22), per demonstration i and sample k (lambda_i = T/T_i,
// the demonstration's own start and goal through its DofMap):
//   r_fwd = (yd_ik - F(x_ik; lambda_i)) / (range_i/T sqrt(n D))
//   r_rev = (-yd_ik - F(x_ik; -lambda_i)) / (...)        (two forcing terms)
// with x_ik = [s_start + lambda_i alpha_z t_ik, y_ik] and F the kernel's
// position row: r_fwd is the paper's p_target - p, r_rev the reverse one.
//
// Trajectory residual, per demonstration i and sample k:
//   r = (y_i(t_ik) - y_ik) / (range_i sqrt(n D))
// with y_i(t) the rollout from the demonstration's start at lambda_i by
// classic RK4 (the arithmetic of FixedStepIntegrator, so that at T = double
// it is bit-identical to Rollout with integrator rk4), every sample interval
// divided into the fewest equal steps no longer than max_step (one step per
// interval if max_step = 0): it lands exactly on the time stamps. With
// `backward`, the rollout then reverses (lambda = -lambda_i) from where the
// forward run ended, as a rollout with schedule "0:1,T:-1" does, and is
// compared with the demonstration in reverse order.
//
// n: the number of residuals of the kind for that DOF; D the DOF count, so the
// cost 1/2 sum r^2 is half the mean squared error in units of the range.
#pragma once

#include <ceres/cost_function.h>
#include <ceres/iteration_callback.h>
#include <ceres/jet.h>

#include <Eigen/Core>

#include <atomic>
#include <cmath>
#include <memory>
#include <mutex>
#include <string>
#include <type_traits>
#include <vector>

#include "revdmp/amplitude.hpp"
#include "revdmp/dmp.hpp"
#include "revdmp/rdmp.hpp"
#include "revdmp/rdmp_kernel.hpp"

namespace revdmp::ceres_fit {

// ---------------------------------------------------------------------------
// Basis parametrisation
// ---------------------------------------------------------------------------

/// softplus(u) = log(1 + e^u), computed without overflow.
template <typename T>
T Softplus(const T& u) {
  using std::exp;
  using std::log1p;
  if (u > T(0.0)) return u + log1p(exp(-u));
  return log1p(exp(u));
}
/// The inverse, for v > 0: log(e^v - 1).
double InverseSoftplus(double v);

/// Centres and widths of N basis functions from unconstrained parameters.
///
///   time fraction  theta_i = -m + (1 + 2m) (d_0 + ... + d_i) / (d_0 + ... + d_N),
///                  d_0 = softplus(u0) (a constant: it fixes the otherwise free
///                  common scale of the increments), d_k = softplus(u_k), k = 1..N
///   centre         c_i = P(theta_i): rdmp P(theta) = tanh(s_start + theta (s_end - s_start)),
///                                     dmp  P(theta) = exp(-alpha_x theta)
///   width          h_i = exp(ell_i) / P'(theta_i)^2
///
/// so the centres are strictly ordered and inside theta in (-m, 1 + m) (the
/// demonstrated interval, theta in [0, 1], and half a spacing beyond: m =
/// 0.5/(N-1)), which P maps into the phase interval (-1, 1) (rdmp) or (0, 1]
/// beyond x(T) (dmp); widths are positive, and exp(ell) is the width in the
/// time-fraction domain (equal for evenly spaced centres).
struct BasisParametrisation {
  enum class Phase { kRdmp, kDmp };
  Phase phase = Phase::kRdmp;
  int N = 0;
  double s_start = 0.0, s_end = 0.0;  // rdmp: atanh(z) at t = 0 and t = T
  double alpha_x = 0.0;               // dmp
  double margin = 0.5;                // m
  double u0 = 0.0;                    // the pinned first increment

  template <typename T>
  T Map(const T& theta) const {
    using std::exp;
    using std::tanh;
    if (phase == Phase::kRdmp) return tanh(T(s_start) + theta * (s_end - s_start));
    return exp(-alpha_x * theta);
  }
  template <typename T>
  T MapDerivative(const T& theta) const {
    using std::cosh;
    using std::exp;
    if (phase == Phase::kRdmp) {
      const T c = cosh(T(s_start) + theta * (s_end - s_start));
      return T(s_end - s_start) / (c * c);
    }
    return -alpha_x * exp(-alpha_x * theta);
  }
  /// theta, centres and widths (each size N) from u and ell (size N).
  template <typename T>
  void Evaluate(const T* u, const T* ell, T* theta, T* centres, T* widths) const {
    using std::exp;
    T total = T(Softplus(u0));
    for (int k = 0; k < N; ++k) total += Softplus(u[k]);
    T cum = T(Softplus(u0));
    for (int i = 0; i < N; ++i) {
      if (i > 0) cum += Softplus(u[i - 1]);
      theta[i] = T(-margin) + T(1.0 + 2.0 * margin) * cum / total;
      centres[i] = Map(theta[i]);
      const T d = MapDerivative(theta[i]);
      widths[i] = exp(ell[i]) / (d * d);
    }
  }
  /// Parameters reproducing `basis` exactly (to rounding). Throws InputError if
  /// its centres are not ordered in time inside (-m, 1 + m).
  void FromBasis(const GaussianBasis& basis, std::vector<double>* u, std::vector<double>* ell);
  /// The basis of parameters u, ell.
  GaussianBasis ToBasis(const double* u, const double* ell) const;
};

/// Parametrisation for a model's phase (margin and u0 set; call FromBasis next).
BasisParametrisation RdmpBasisParametrisation(const RdmpModel& model);
BasisParametrisation DmpBasisParametrisation(const DmpModel& model);

// ---------------------------------------------------------------------------
// Non-finite values: the first one is recorded with its DOF and sample
// ---------------------------------------------------------------------------

class NonFiniteLog {
 public:
  bool IsSet() const { return set_.load(std::memory_order_acquire); }
  /// Records the first report only.
  void Record(const std::string& message);
  std::string message() const;

 private:
  std::atomic<bool> set_{false};
  mutable std::mutex mutex_;
  std::string message_;
};

/// Value finite; for a Jet also every derivative. (ceres::isfinite of a Jet
/// looks at the value only: Ceres 2.1, jet.h, "Classification ... referencing
/// only the scalar part".)
template <typename T>
bool IsFiniteScalar(const T& v) {
  return std::isfinite(v);
}
template <int M>
bool IsFiniteScalar(const ceres::Jet<double, M>& v) {
  return std::isfinite(v.a) && v.v.allFinite();
}

/// Stops Ceres once a residual reported a non-finite value (abort), or when
/// the objective stalled: it decreased by less than `tolerance` of itself
/// over the last `window` iterations (success). (Used by ceres_fit.cpp;
/// here for the tests.)
class FitCallback final : public ceres::IterationCallback {
 public:
  FitCallback(const NonFiniteLog* log, double tolerance, int window) : log_(log), tolerance_(tolerance), window_(window) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& it) override {
    if (log_->IsSet()) return ceres::SOLVER_ABORT;
    // The objective at the current point: Ceres reports the rejected
    // candidate's cost for an unsuccessful step, the point stays where it was.
    costs_.push_back(it.step_is_successful || costs_.empty() ? it.cost : costs_.back());
    const size_t n = costs_.size();
    if (tolerance_ > 0.0 && window_ > 0 && n > static_cast<size_t>(window_)) {
      const double before = costs_[n - 1 - static_cast<size_t>(window_)];
      if (before - costs_.back() < tolerance_ * before) {
        stalled_ = true;
        return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
      }
    }
    return ceres::SOLVER_CONTINUE;
  }
  bool stalled() const { return stalled_; }

 private:
  const NonFiniteLog* log_;
  double tolerance_;
  int window_;
  std::vector<double> costs_;
  bool stalled_ = false;
};

// ---------------------------------------------------------------------------
// One DOF of one demonstration, as the residuals need it
// ---------------------------------------------------------------------------

struct DofSeries {
  std::string source;     // the demonstration, for messages
  std::vector<double> t;  // K time stamps relative to the first
  std::vector<double> y;  // K positions of the DOF
  std::vector<double> yd; // K learning velocities (target residuals only)
  DofMap map;             // execution start and goal of the demonstration
  double lambda = 1.0;    // speed reproducing its duration: T / T_i
  double range = 1.0;     // the DOF's range in this demonstration (> 0)
};

// ---------------------------------------------------------------------------
// The kernel, with a guard for the phase centre
// ---------------------------------------------------------------------------

template <typename T>
struct IsJet : std::false_type {};
template <int M>
struct IsJet<ceres::Jet<double, M>> : std::true_type {};

/// Below this |s|, GatingValue<Jet> evaluates log1p(-1) (1 - z^2 rounds to
/// 1), whose derivative part is 0 * inf = NaN although every derivative of
/// the phase is 0. The guard re-evaluates the derivative parts at s = +-kPhaseGuard
/// (where 1 - z^2 = 1e-14 is representable) and keeps the exact values.
constexpr double kPhaseGuard = 1e-7;

/// xdot = F(x) of the model (rdmp_kernel::Derivatives) for a scalar T; for a
/// Jet, with the phase-centre guard. `phi`: scratch of size N.
template <typename T>
void KernelDerivatives(const RdmpModel& model, const DofMap* maps, double lambda,
                       const rdmp_kernel::Params<T>& p, const T* x, T* xdot, T* phi) {
  rdmp_kernel::Derivatives(model, maps, lambda, p, x, xdot, phi);
  if constexpr (IsJet<T>::value) {
    const int n = 1 + model.dofs();
    using std::abs;
    if (!(abs(x[0].a) < kPhaseGuard)) return;
    bool finite = true;
    for (int i = 0; i < n; ++i) finite = finite && IsFiniteScalar(xdot[i]);
    if (finite) return;
    std::vector<T> xs(x, x + n), xd(static_cast<size_t>(n));
    xs[0].a = x[0].a < 0.0 ? -kPhaseGuard : kPhaseGuard;
    rdmp_kernel::Derivatives(model, maps, lambda, p, xs.data(), xd.data(), phi);
    // Values: the kernel in double at the exact state.
    const int N = model.basis.size(), D = model.dofs();
    std::vector<double> c(static_cast<size_t>(N)), h(c.size()), wf(static_cast<size_t>(N * D)), wr(wf.size()),
        xv(static_cast<size_t>(n)), xdv(xv.size()), ph(c.size());
    for (int i = 0; i < N; ++i) { c[i] = p.centres[i].a; h[i] = p.widths[i].a; }
    for (int i = 0; i < N * D; ++i) { wf[i] = p.weights_fwd[i].a; wr[i] = p.weights_rev[i].a; }
    for (int i = 0; i < n; ++i) xv[i] = x[i].a;
    rdmp_kernel::Params<double> pv;
    pv.centres = c.data();
    pv.widths = h.data();
    pv.weights_fwd = wf.data();
    pv.weights_rev = wr.data();
    pv.alpha_y = p.alpha_y.a;
    pv.alpha_z = p.alpha_z.a;
    pv.gating_m = p.gating_m.a;
    rdmp_kernel::Derivatives(model, maps, lambda, pv, xv.data(), xdv.data(), ph.data());
    for (int i = 0; i < n; ++i) {
      xdot[i] = xd[i];
      xdot[i].a = xdv[i];
    }
  }
}

/// One RK4 step of size h from x (size n), with FixedStepIntegrator's
/// arithmetic. Scratch k1..k4, tmp of size n.
template <typename T>
void Rk4Step(const RdmpModel& model, const DofMap* maps, double lambda, const rdmp_kernel::Params<T>& p, double h,
             T* x, T* k1, T* k2, T* k3, T* k4, T* tmp, T* phi) {
  const int n = 1 + model.dofs();
  KernelDerivatives(model, maps, lambda, p, x, k1, phi);
  for (int i = 0; i < n; ++i) tmp[i] = x[i] + (0.5 * h) * k1[i];
  KernelDerivatives(model, maps, lambda, p, tmp, k2, phi);
  for (int i = 0; i < n; ++i) tmp[i] = x[i] + (0.5 * h) * k2[i];
  KernelDerivatives(model, maps, lambda, p, tmp, k3, phi);
  for (int i = 0; i < n; ++i) tmp[i] = x[i] + h * k3[i];
  KernelDerivatives(model, maps, lambda, p, tmp, k4, phi);
  for (int i = 0; i < n; ++i) x[i] = x[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

/// Number of equal RK4 steps for an interval `span` with steps <= max_step
/// (0: one step), as FixedStepIntegrator::IntegrateTo divides it.
long StepsFor(double span, double max_step);

// ---------------------------------------------------------------------------
// Functors
// ---------------------------------------------------------------------------

/// What the blocks of a functor are: pointers into its parameter list.
struct BlockLayout {
  bool has_rev = false;  // a separate w_rev block follows w_fwd
  int num_blocks() const { return has_rev ? 4 : 3; }
  int u_index() const { return has_rev ? 2 : 1; }
  int ell_index() const { return has_rev ? 3 : 2; }
};

/// Shared by the reversible-DMP functors: the one-DOF sub-model and its series.
struct RdmpDofProblem {
  std::shared_ptr<const RdmpModel> sub;  // one DOF
  BasisParametrisation basis;
  std::vector<DofSeries> series;
  std::string dof_name;
  int total_dofs = 1;  // D of the full model (residual normalisation)
  std::shared_ptr<NonFiniteLog> log;
};

/// Target residuals (22) of one part: forward (lambda_i, w_fwd) or reverse
/// (-lambda_i, w_rev; two forcing terms). Blocks: w (of that part), u, ell.
/// Both parts share the normalisation n = all target residuals of the DOF.
class RdmpTargetFunctor {
 public:
  RdmpTargetFunctor(RdmpDofProblem problem, bool reverse);
  BlockLayout layout() const { return BlockLayout{}; }
  int num_residuals() const { return num_residuals_; }
  template <typename T>
  bool operator()(T const* const* p, T* r) const;

 private:
  RdmpDofProblem pb_;
  bool reverse_;
  int num_residuals_ = 0;
  double weight_scale_ = 1.0;  // T / sqrt(n D)
};

/// Trajectory residuals: the RK4 rollout (and with `backward` its reversal).
class RdmpTrajectoryFunctor {
 public:
  RdmpTrajectoryFunctor(RdmpDofProblem problem, bool backward, double max_step);
  BlockLayout layout() const { return layout_; }
  int num_residuals() const { return num_residuals_; }
  template <typename T>
  bool operator()(T const* const* p, T* r) const;

 private:
  RdmpDofProblem pb_;
  BlockLayout layout_;
  bool backward_;
  double max_step_;
  int num_residuals_ = 0;
  double weight_scale_ = 1.0;  // 1 / sqrt(n D)
};

/// Classic DMP target residual (5), one DOF of one demonstration:
///   r_k = (f_target_k - Phi(x_k).w x_k A) / (range sqrt(K D))
/// f_target from DmpSystem (zero weights) so that the target is the model's;
/// the forcing (3) with the shared templated basis. Blocks: w, u, ell.
class DmpTargetFunctor {
 public:
  DmpTargetFunctor(BasisParametrisation basis, std::vector<double> phase, std::vector<double> target, double amplitude,
                   double range, int total_dofs, std::string dof_name, std::string source,
                   std::shared_ptr<NonFiniteLog> log);
  int num_residuals() const { return static_cast<int>(target_.size()); }
  template <typename T>
  bool operator()(T const* const* p, T* r) const;

 private:
  BasisParametrisation basis_;
  std::vector<double> phase_, target_;
  double amplitude_, weight_;
  std::string dof_name_, source_;
  std::shared_ptr<NonFiniteLog> log_;
};

/// Production cost of one DOF (target or trajectory residuals): the same
/// residuals as RdmpTargetFunctor / RdmpTrajectoryFunctor, with the exact
/// Jacobian organised for speed:
///
///  - Values: the target in double with the full sub-model; the rollout in
///    double with the kernel's phase part (phase, gating: parameter-free)
///    tabulated once per series (StagePhase). Both bit-identical to the
///    reference functors at T = double.
///  - Chain rule over steps (trajectory): the DOF's sensitivity s_n =
///    dy_n/dtheta obeys s_{n+1} = A_n s_n + B_n, A_n = dy_{n+1}/dy_n, B_n =
///    dy_{n+1}/dtheta at fixed y_n, accumulated in double. A_n and B_n come
///    from forward sensitivities of the RK4 stages (Step; the
///    equations in docs/formulation.md §8.6): the DOF rate's dF/dy and dF/df
///    in Jets of size 2 (StageRate), df/dtheta of the normalised Gaussians
///    analytic. With
///    UseJetSensitivities, from one Jet evaluation of the whole RK4 step
///    seeded with y_n and the parameters acting in that step (the earlier path).
///  - Target: F's derivative by Jets of the kernel over the window's parameters.
///  - Active window: at phase z, basis function i contributes psi_i / max psi
///    = exp(emin - e_i), e_i = h_i (z - c_i)^2; those with e_i - emin >
///    kWindowExponent (40: < 5e-18 relative) are left out of the derivatives,
///    which then cover the contiguous window [lo, hi] of the others (a few
///    functions on each side of z, whatever N; last_stats()). The tests
///    compare with the plain autodiff Jacobian to 1e-10 of its largest entry
///    and with GradientChecker's finite differences.
///  - Directions: the weights, centres and widths of the window (each only if
///    its block is not constant); derivatives with respect to u and ell follow
///    from the parametrisation's structure (ChainToIncrements).
class RdmpDofCost final : public ceres::CostFunction {
 public:
  enum class Kind { kTarget, kTrajectory };
  /// kTarget: `reverse` selects the part (see RdmpTargetFunctor), blocks w,
  /// u, ell. kTrajectory: `backward` adds the backward rollout (layout()).
  RdmpDofCost(Kind kind, RdmpDofProblem problem, bool backward, double max_step, bool reverse = false);
  BlockLayout layout() const { return layout_; }
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override;

  /// Trajectory derivatives by the windowed Jets of the RK4 step over every
  /// seed (the earlier path, kept for comparison) instead of the forward
  /// sensitivities of Step. Same values and derivatives to round-off.
  void UseJetSensitivities(bool on);

  /// Statistics of the last Jacobian evaluation (for tests and tuning).
  struct Stats {
    int max_window = 0;
    long jet_steps = 0;
  };
  Stats last_stats() const;

 private:
  struct Seed {
    int kind;   // 0 weight (of the set in use), 1 centre, 2 width
    int index;  // basis function
    int dir;    // global direction: [w_fwd | w_rev | c | h], N each
  };
  bool WithJacobian(const double* c, const double* h, const double* wf, const double* wr, double* r,
                    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>* J, bool seed_w_fwd,
                    bool seed_w_rev, bool seed_c, bool seed_h) const;
  /// The basis functions [lo, hi] not negligible at any of the phases z.
  void Window(const double* c, const double* h, const double* z, int nz, int* lo, int* hi) const;
  /// The phase part of the kernel at one RK4 stage (PhaseOfState's z and
  /// w = 1 - z^2, the gating v): parameter-free, so tabulated once per series
  /// (stages_), with Rk4Step's phase arithmetic.
  struct StagePhase {
    double z, w, v;
  };
  /// A DOF's rate at a stage for position y and forcing value f, as
  /// rdmp_kernel::Derivatives computes it; with a, b also dF/dy and dF/df.
  double StageRate(const StagePhase& ph, double lambda, const DofMap& map, double y, double f, double* a,
                   double* b) const;
  /// The trajectory residuals (values only) on the phase table.
  bool Rollout(const double* c, const double* h, const double* wf, const double* wr, double* r) const;
  /// A (state derivative, trajectory only) and B (one per seed) of one step
  /// (trajectory) or of F (target) at x.
  void Derivs(bool step, double lambda, const DofMap& map, const double* c, const double* h, const double* w, int lo,
              int hi, const std::vector<Seed>& seeds, double dt, const double x[2], double* A, double* B) const;
  /// One RK4 step of the trajectory from y (advanced in place; `ph`: the
  /// step's three stage phases), the arithmetic of Rk4Step. With A (and
  /// `seeds`, B: one per seed) also A = dy_{n+1}/dy_n and B = dy_{n+1}/dtheta
  /// at fixed y_n, by forward sensitivities: dF/dy and dF/df from StageRate,
  /// df/dtheta of f = sum_i w_i Phi_i(z) analytic. The rollout (A = null)
  /// and the Jacobian pass share it, so their values are the same to the bit.
  void Step(double lambda, const DofMap& map, const double* c, const double* h, const double* w,
            const std::vector<Seed>* seeds, double dt, const StagePhase* ph, double* y, double* A, double* B) const;
  /// The sub-models of 1..N basis functions the Jet paths evaluate
  /// (DerivsChunk): the target kind and UseJetSensitivities only.
  void BuildShells();
  template <int S>
  void DerivsChunk(bool step, double lambda, const DofMap& map, const double* c, const double* h, const double* w,
                   int lo, int hi, const Seed* seeds, int n, double dt, const double x[2], double* A, double* B) const;

  Kind kind_;
  RdmpDofProblem pb_;
  bool backward_;
  bool reverse_;
  double max_step_;
  bool two_terms_;
  bool jets_ = false;
  BlockLayout layout_;
  int num_res_ = 0;
  double weight_scale_ = 1.0;
  std::vector<std::shared_ptr<RdmpModel>> shells_;  // shells_[W - 1]: the sub-model with W basis functions
  std::unique_ptr<RdmpTargetFunctor> target_values_;      // the residual values (kTarget)
  std::unique_ptr<RdmpTrajectoryFunctor> trajectory_values_;  // (kTrajectory; the reference the tests compare with)
  std::vector<std::vector<StagePhase>> stages_;  // per series: 3 per RK4 step (stages 2 and 3 share), forward then backward
  mutable std::mutex stats_mutex_;
  mutable Stats stats_;
};

constexpr double kWindowExponent = 40.0;

/// Row compression of a residual block (docs/formulation.md §8.7): wraps a
/// cost with K residuals and P = sum of its parameter block sizes, K > P + 1,
/// and presents P + 1 residuals instead. With the Jacobian J (K x P', the
/// columns Ceres asks for), a P' x P' matrix R with R^T R = J^T J and r1 with
/// R^T r1 = J^T r:
///   residuals  [r1; 0; sqrt(|r|^2 - |r1|^2)]   (P' + (P - P') + 1 entries)
///   Jacobian   [R; 0]                            (the last rows zero)
/// Then J~^T J~ = J^T J, J~^T r~ = J^T r and 1/2 |r~|^2 = 1/2 |r|^2, so every
/// quantity Levenberg-Marquardt uses (cost, gradient, Gauss-Newton matrix,
/// predicted and actual decrease, column scaling) is unchanged to round-off,
/// while Ceres' normal-equation product J^T J (cost K P^2) runs on P + 1
/// rows. R and r1 come from the normal equations (J^T J by a symmetric
/// rank-K update and its pivoted LDL^T, half the flops of a QR at matrix-
/// product speed), or from the thin QR J = Q R (r1 = Q^T r) where J^T J is
/// singular to round-off (qr_fallbacks()). Without Jacobians (candidate
/// points) the residuals are [0, ..., 0, |r|]: only their norm, the cost, is
/// meaningful there.
class CompressedCost final : public ceres::CostFunction {
 public:
  /// Takes ownership of `inner`.
  explicit CompressedCost(ceres::CostFunction* inner);
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override;
  const ceres::CostFunction& inner() const { return *inner_; }
  /// Whether compressing a block of K residuals and these parameter block
  /// sizes reduces the rows (K > P + 1).
  static bool Worthwhile(int num_residuals, const std::vector<int32_t>& block_sizes);
  /// Jacobian evaluations that fell back from the normal equations to the QR.
  long qr_fallbacks() const { return fallbacks_.load(std::memory_order_relaxed); }

 private:
  std::unique_ptr<ceres::CostFunction> inner_;
  int total_ = 0;  // P
  mutable std::atomic<long> fallbacks_{0};
};

// ---- template definitions ----

namespace detail {
template <typename T>
rdmp_kernel::Params<T> MakeParams(const RdmpModel& m, const T* c, const T* h, const T* wf, const T* wr) {
  rdmp_kernel::Params<T> p;
  p.centres = c;
  p.widths = h;
  p.weights_fwd = wf;
  p.weights_rev = wr;
  p.alpha_y = T(m.options.alpha_y);
  p.alpha_z = T(m.options.alpha_z);
  p.gating_m = T(m.options.gating_m);
  return p;
}
std::string SampleMessage(const char* what, const std::string& dof, const std::string& source, int sample, double t);
}  // namespace detail

template <typename T>
bool RdmpTargetFunctor::operator()(T const* const* p, T* r) const {
  const RdmpModel& m = *pb_.sub;
  const int N = pb_.basis.N;
  std::vector<T> theta(static_cast<size_t>(N)), c(theta.size()), h(theta.size()), phi(theta.size());
  pb_.basis.Evaluate(p[1], p[2], theta.data(), c.data(), h.data());
  // The kernel takes w_fwd for lambda >= 0 and w_rev otherwise: both are the part's.
  const rdmp_kernel::Params<T> P = detail::MakeParams(m, c.data(), h.data(), p[0], p[0]);
  const double sign = reverse_ ? -1.0 : 1.0;
  T x[2], xd[2];
  int ri = 0;
  for (const DofSeries& d : pb_.series) {
    const double wt = weight_scale_ / d.range;
    for (size_t k = 0; k < d.t.size(); ++k) {
      x[0] = T(m.s_start + d.lambda * m.options.alpha_z * d.t[k]);
      x[1] = T(d.y[k]);
      KernelDerivatives(m, &d.map, sign * d.lambda, P, x, xd, phi.data());
      r[ri] = (sign * d.yd[k] - xd[1]) * wt;
      if (!IsFiniteScalar(r[ri])) {
        pb_.log->Record(detail::SampleMessage(reverse_ ? "reverse target residual (22)" : "forward target residual (22)",
                                              pb_.dof_name, d.source, static_cast<int>(k), d.t[k]));
        return false;
      }
      ++ri;
    }
  }
  return true;
}

template <typename T>
bool RdmpTrajectoryFunctor::operator()(T const* const* p, T* r) const {
  const RdmpModel& m = *pb_.sub;
  const int N = pb_.basis.N;
  const T* wf = p[0];
  const T* wr = layout_.has_rev ? p[1] : p[0];
  std::vector<T> theta(static_cast<size_t>(N)), c(theta.size()), h(theta.size()), phi(theta.size());
  pb_.basis.Evaluate(p[layout_.u_index()], p[layout_.ell_index()], theta.data(), c.data(), h.data());
  const rdmp_kernel::Params<T> P = detail::MakeParams(m, c.data(), h.data(), wf, wr);
  T x[2], k1[2], k2[2], k3[2], k4[2], tmp[2];
  int ri = 0;
  auto check = [&](const DofSeries& d, int k, const char* what) {
    if (IsFiniteScalar(r[ri])) return true;
    pb_.log->Record(detail::SampleMessage(what, pb_.dof_name, d.source, k, d.t[static_cast<size_t>(k)]));
    return false;
  };
  for (const DofSeries& d : pb_.series) {
    const double wt = weight_scale_ / d.range;
    const int K = static_cast<int>(d.t.size());
    x[0] = T(m.s_start);
    x[1] = T(d.map.y0);
    r[ri] = (x[1] - d.y[0]) * wt;
    if (!check(d, 0, "forward rollout")) return false;
    ++ri;
    for (int k = 1; k < K; ++k) {
      const double span = d.t[static_cast<size_t>(k)] - d.t[static_cast<size_t>(k - 1)];
      const long n = StepsFor(span, max_step_);
      const double hs = span / static_cast<double>(n);
      for (long s = 0; s < n; ++s) Rk4Step(m, &d.map, d.lambda, P, hs, x, k1, k2, k3, k4, tmp, phi.data());
      r[ri] = (x[1] - d.y[static_cast<size_t>(k)]) * wt;
      if (!check(d, k, "forward rollout")) return false;
      ++ri;
    }
    if (backward_) {
      for (int k = K - 2; k >= 0; --k) {
        const double span = d.t[static_cast<size_t>(k + 1)] - d.t[static_cast<size_t>(k)];
        const long n = StepsFor(span, max_step_);
        const double hs = span / static_cast<double>(n);
        for (long s = 0; s < n; ++s) Rk4Step(m, &d.map, -d.lambda, P, hs, x, k1, k2, k3, k4, tmp, phi.data());
        r[ri] = (x[1] - d.y[static_cast<size_t>(k)]) * wt;
        if (!check(d, k, "backward rollout")) return false;
        ++ri;
      }
    }
  }
  return true;
}

template <typename T>
bool DmpTargetFunctor::operator()(T const* const* p, T* r) const {
  const int N = basis_.N;
  std::vector<T> theta(static_cast<size_t>(N)), c(theta.size()), h(theta.size()), phi(theta.size());
  basis_.Evaluate(p[1], p[2], theta.data(), c.data(), h.data());
  for (size_t k = 0; k < target_.size(); ++k) {
    const T q(phase_[k]);
    NormalisedGaussianWeights(c.data(), h.data(), N, q, phi.data());
    T f(0.0);
    for (int i = 0; i < N; ++i) f += p[0][i] * phi[static_cast<size_t>(i)];
    r[k] = (target_[k] - f * (phase_[k] * amplitude_)) * weight_;
    if (!IsFiniteScalar(r[k])) {
      log_->Record(detail::SampleMessage("target residual (5)", dof_name_, source_, static_cast<int>(k), -1.0));
      return false;
    }
  }
  return true;
}

}  // namespace revdmp::ceres_fit
