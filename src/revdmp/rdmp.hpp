// Reversible DMP (Iturrate et al., IROS 2019), eqs. (8)-(22), with the open
// choices A-F as options (docs/formulation.md §3 and §6).
//
// Per DOF, in the demonstration's frame (ybar; see amplitude.hpp for the map
// to the executed position y):
//
//   LDE term     L(ybar)  = alpha_y * kappa * (g_d - ybar)(ybar - y0_d)    (10)
//                kappa    = 1/A_d (option A, "normalised": attractor at g for
//                           either sign of g - y0, exact spatial scaling) or
//                           S/|A_d| ("printed": the paper's form as printed,
//                           gain normalised for units)
//   stabilised   F(ybar)  = lambda * phi(ybar) * L(ybar),  phi = +-1        (13)-(15)
//                phi = -1 outside R_fwd = {(ybar - y0_d)/A_d > 0} when lambda >= 0,
//                outside R_rev = {(ybar - g_d)/A_d < 0} when lambda < 0;
//                phi = +1 always for the raw LDE (10), whose finite escape is
//                detected and reported.
//   forcing      p = c(lambda) * f_dir(z),  c = lambda (option B, default:
//                lambda is an exact time scale) or 1                       (17),(21)
//                f_dir(z) = Phi(z) . w_dir * v(z) * A_d                     (19)
//                dir = fwd if lambda >= 0 else rev (two terms, option F), or
//                always fwd (single term)
//   gating       v(z) = (1 - |z|^(2m))^(1/(2m))                             (20)
//   phase        z = tanh(s),  ds/dt = lambda * alpha_z                     (18)
//                (s = atanh z is integrated: linear in time, no loss of
//                precision near z = +-1; z(t) = tanh(lambda alpha_z t + atanh z0))
//   executed     dy/dt = S * (F + p) + Delta * lambda * alpha_z * (1 - z^2) / 2
//                (the last term is d/dt [Delta * (1 + z)/2], the goal offset
//                of degenerate DOFs carried along the phase; 0 otherwise)
//
// State x = [s, y_1, ..., y_D]. Learning targets (22): f_fwd from the
// demonstration with lambda = 1, f_rev from the time-inverted demonstration
// with lambda = -1.
#pragma once

#include <limits>
#include <string>
#include <vector>

#include "revdmp/amplitude.hpp"
#include "revdmp/basis.hpp"
#include "revdmp/demonstration.hpp"
#include "revdmp/learning.hpp"
#include "revdmp/movement_system.hpp"
#include "revdmp/rdmp_params.hpp"

namespace revdmp {

enum class Stabilisation { kStabilised, kRaw };
enum class LdeForm { kNormalised, kPrinted };
enum class ForcingTerms { kSingle, kTwo };
/// Where the gating (20) vanishes: kAsymptotic, at z = +-1 as printed (the
/// forcing decays only like exp(-alpha_z t / m) after the phase reaches
/// z(T) = 1 - epsilon); kPhaseEnd, at z = +-(1 - epsilon), i.e. exactly at
/// t = 0 and t = T: v(z) = V(z / (1 - epsilon)), zero beyond (the forcing is
/// off outside the demonstrated interval, so nothing lingers after T).
enum class GatingSupport { kAsymptotic, kPhaseEnd };
std::string ToString(GatingSupport v);
bool FromString(const std::string& s, GatingSupport* v);
std::string ToString(Stabilisation v);
std::string ToString(LdeForm v);
std::string ToString(ForcingTerms v);
bool FromString(const std::string& s, Stabilisation* v);
bool FromString(const std::string& s, LdeForm* v);
bool FromString(const std::string& s, ForcingTerms* v);

struct RdmpOptions {
  /// Number of basis functions; 0 = DefaultBasisCount(duration, samples).
  int basis_count = 0;
  /// Phase start offset (option D): z(0) = -1 + epsilon, z(T) = 1 - epsilon.
  double epsilon = 1e-2;
  /// Phase rate [1/s]; 0 = 2 atanh(1 - epsilon) / T (option D).
  double alpha_z = 0.0;
  /// LDE gain [1/s]; 0 = alpha_y_times_duration / T.
  double alpha_y = 0.0;
  double alpha_y_times_duration = 4.0;
  /// Gating exponent m (option E), > 0.
  double gating_m = 3.0;
  GatingSupport gating_support = GatingSupport::kPhaseEnd;
  /// Option B: p = lambda f(z) (true) or p = f(z).
  bool speed_scales_forcing = true;
  Stabilisation stabilisation = Stabilisation::kStabilised;
  LdeForm lde_form = LdeForm::kNormalised;
  ForcingTerms forcing_terms = ForcingTerms::kTwo;
  AmplitudeOptions amplitude;
  RegressionOptions regression;
  VelocitySource velocities = VelocitySource::kAuto;
  /// Half-window (samples) of the local quadratic fits that differentiate
  /// noisy recordings; 0 = three-point finite differences.
  int smoothing = 0;
  /// Raw LDE only: |ybar - (y0_d + g_d)/2| > escape_bound * range is an escape.
  double escape_bound = 100.0;

  bool IsValid(std::string* error) const;
};

/// One stage of a Ceres fit (see FitInfo).
struct FitStageInfo {
  std::string name;
  std::string termination;  // Ceres' termination type, e.g. "CONVERGENCE"
  int iterations = 0;
  double initial_cost = 0.0, final_cost = 0.0, time_seconds = 0.0;
};

/// How the parameters were fitted (the model file's optional "fit" object,
/// written by solvers/revdmp/solvers/ceres_fit.hpp). An empty `method` means not
/// recorded (a file written before the object existed, or LearnRdmp/LearnDmp
/// called directly: then the method is LearnInfo::regression).
struct FitInfo {
  std::string method;     // "lwr", "ls", "ceres-target", "ceres-trajectory"
  std::string start;      // the regression a Ceres fit started from
  std::string objective;  // "target" or "trajectory" (Ceres fits)
  std::vector<std::string> free_parameters;  // "weights", "centres", "widths"
  int demonstrations = 1;
  bool converged = true;     // false: the best model so far at a limit
  std::string termination;   // Ceres' termination type
  std::string message;       // Ceres' message
  int iterations = 0;
  double initial_cost = 0.0, final_cost = 0.0;            // the objective
  double initial_error_pct = 0.0, final_error_pct = 0.0;  // RMS residual, % of range
  double time_seconds = 0.0;
  std::vector<FitStageInfo> stages;
};

/// How a model was learned (stored in the model file).
struct LearnInfo {
  std::string source;
  int samples = 0;
  std::string regression;
  std::vector<double> target_rms;    // per DOF: RMS of the fwd learning target
  std::vector<double> residual_rms;  // per DOF: RMS residual of the fwd target fit
  std::vector<std::string> notes;    // e.g. glitches repaired
  FitInfo fit;                       // how the parameters were fitted
};

struct RdmpModel {
  RdmpOptions options;  // resolved: basis_count, alpha_z, alpha_y filled in
  std::vector<std::string> dof_names;
  double duration = 0.0;  // T [s]
  double s_start = 0.0;   // atanh(-1 + epsilon)
  GaussianBasis basis;    // on z
  std::vector<DofAmplitude> amplitude;
  Eigen::MatrixXd w_fwd;  // D x N
  Eigen::MatrixXd w_rev;  // D x N (equal to w_fwd for a single forcing term)
  LearnInfo info;

  int dofs() const { return static_cast<int>(dof_names.size()); }
  /// Throws InputError naming the first inconsistency (sizes, non-finite
  /// values, invalid options).
  void Validate() const;
};

/// Learns from one demonstration (velocities by finite differences unless
/// supplied). Throws InputError / NumericalError with a clear message.
RdmpModel LearnRdmp(const Demonstration& demo, const RdmpOptions& options);

/// The phase (18) of state s: z = tanh s and w = 1 - z^2 = 1 / cosh^2 s, from
/// em = e - 1 = expm1(-2|s|): z = (1 - e) / (1 + e), w = 4 e / (1 + e)^2, no
/// cancellation anywhere. The one definition of the phase: execution,
/// learning (em from a batched expm1) and, templated, the AD kernel
/// (rdmp_kernel.hpp) use it. |s| is taken by branch so that a Jet's derivative
/// is right at s = -0 as well.
template <typename T>
void PhaseFromExpm1(const T& s, const T& em, T* z, T* w) {
  const T den = T(2.0) + em;  // 1 + e
  *z = s < T(0.0) ? em / den : -em / den;
  *w = T(4.0) * (T(1.0) + em) / (den * den);
}
template <typename T>
void PhaseOfState(const T& s, T* z, T* w) {
  using std::expm1;
  PhaseFromExpm1(s, expm1(T(-2.0) * (s < T(0.0) ? -s : s)), z, w);
}

/// The gating's support: where it ends (z_end = 1 for the asymptotic
/// support). S: double, or a solver's scalar where it varies the phase end.
template <typename S>
struct BasicGatingEnd {
  bool asymptotic = true;
  S s_end{1.0}, z_end{1.0}, inv_z_end_sq{1.0}, inv_sinh_end_sq{1.0};
};
using GatingEnd = BasicGatingEnd<double>;
template <typename S>
BasicGatingEnd<S> MakeGatingEnd(GatingSupport support, const S& s_end) {
  using std::sinh;
  using std::tanh;
  BasicGatingEnd<S> e;
  e.asymptotic = support == GatingSupport::kAsymptotic;
  e.s_end = s_end;
  e.z_end = e.asymptotic ? S(1.0) : tanh(s_end);
  e.inv_z_end_sq = S(1.0) / (e.z_end * e.z_end);
  const S sh = sinh(s_end);
  e.inv_sinh_end_sq = S(1.0) / (sh * sh);
  return e;
}

/// The gating (20) of a model for double: its constants (support, phase end,
/// m) and the evaluation through rdmp_kernel's one definition of the gating
/// (GatingArgument, GatingBase; rdmp.cpp).
class FastGating {
 public:
  FastGating() = default;
  /// s_end: the phase state at T (= -RdmpModel::s_start).
  FastGating(const RdmpOptions& o, double s_end);
  /// v at phase state s, with z and w from PhaseOfState(s).
  double Value(double s, double z, double w) const;
  /// dv/ds at phase state s (z, w as for Value), given v = Value(s, z, w).
  double Derivative(double s, double z, double w, double v) const;
  /// z = tanh s and v at n phase states at once (learning): the same
  /// formulas with the exponential and the power 4 at a time
  /// (simd::Expm1NonPositive, simd::PowPositive), so within a few ulps of
  /// PhaseOfState and Value (bounds in simd.hpp; tested), not bit for bit.
  void Values(const double* s, int n, double* z, double* v) const;

 private:
  double Base(double s, double z, double w) const;

  GatingEnd end_;
  double m_ = 1.0, inv_2m_ = 0.5;
  int integer_m_ = 0;  // m if it is an integer in [1, 16] (the base is a finite sum), else 0
};

/// Executes an RdmpModel. Holds the execution inputs and all scratch; one per
/// thread. Derivatives(), Jacobian(), Roots() and the setters never allocate.
class RdmpSystem : public MovementSystem {
 public:
  explicit RdmpSystem(const RdmpModel& model);
  explicit RdmpSystem(const RdmpModel&&) = delete;  // it refers to the model: no temporaries

  int state_size() const override { return 1 + dofs_; }
  void Derivatives(double t, const ConstVecRef& x, VecRef xdot) override;
  bool HasJacobian() const override { return true; }
  void Jacobian(double t, const ConstVecRef& x, MatRef J) override;
  int num_roots() const override { return 2 * dofs_ + 2; }
  void Roots(double t, const ConstVecRef& x, VecRef g) override;
  void StateScale(VecRef scale) const override;
  std::string CheckState(double t, const ConstVecRef& x) const override;

  int dofs() const override { return dofs_; }
  const std::vector<std::string>& dof_names() const override { return model_.dof_names; }
  double nominal_duration() const override { return model_.duration; }
  void SetSpeed(double lambda) override { lambda_ = lambda; }
  double speed() const override { return lambda_; }
  void SetStart(const ConstVecRef& y0) override;
  void SetGoal(const ConstVecRef& g) override;
  const VectorXd& start() const override { return start_; }
  const VectorXd& goal() const override { return goal_; }
  void InitialState(VecRef x) const override;
  void FinalState(VecRef x) const override;
  void PositionsOf(const ConstVecRef& x, VecRef y) const override { y = x.tail(dofs_); }
  double PhaseOf(const ConstVecRef& x) const override;

  const RdmpModel& model() const { return model_; }
  const DofMap& map(int j) const { return maps_[static_cast<size_t>(j)]; }
  /// Demonstration-frame position of DOF j at state x.
  double DemoFrame(int j, const ConstVecRef& x) const;

 private:
  void UpdateMaps();
  const RdmpModel& model_;
  int dofs_;
  double lambda_ = 1.0;
  VectorXd start_, goal_;
  std::vector<DofMap> maps_;
  VectorXd scratch_, df_;  // scratch
  rdmp_kernel::Params<double> params_;  // views of the model's own values
  // Constants of the double fast path of Derivatives() (rdmp.cpp), from the
  // model (phase, gating) and from the maps (per DOF; UpdateMaps()).
  struct FastDof {
    double inv_S = 1.0, kappa_alpha = 0.0, amplitude = 1.0;
  };
  std::vector<FastDof> fast_;
  FastGating gating_;
  // Derivatives(): the phase part at the last phase state s (see rdmp.cpp).
  // Valid because the model does not change while a system executes it
  // (its gating constants are taken at construction as well).
  struct PhaseCache {
    double s = std::numeric_limits<double>::quiet_NaN();
    double z = 0.0, w = 0.0, v = 0.0, sum = 1.0;
    int lo = 1, hi = 0;
    int forcing = 0;  // bit 1: forward sums in forcing_ valid; bit 2: reverse
    GaussianBasis::WindowHint hint;  // the basis' search hint (any value is correct)
  };
  PhaseCache phase_cache_;
  // phase_cache_ for phase state s (computed unless it holds s).
  PhaseCache& CachedPhase(double s);
  VectorXd psi_;      // the kernels of the cached window
  VectorXd forcing_;  // forcing sums at the cached s: forward (D), reverse (D)
};

/// The phase-end support ends at |s| = s_end (1 - kPhaseEndTolerance), not at
/// s_end itself: near the end v ~ (s_end - |s|)^(1/(2m)), so a phase that is
/// s_end in exact arithmetic but an ulp inside after rounding (the last
/// demonstrated sample; an RK4 stage at t = T) would get a gating of
/// 0.003-0.2 instead of 0 (docs/formulation.md §3.4).
constexpr double kPhaseEndTolerance = 1e-10;

}  // namespace revdmp
