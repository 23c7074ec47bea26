// Gain tuning of the reversible DMP under velocity (and acceleration) limits,
// as a nonlinear program shared by the Ipopt and NLopt adapters.
//
// Problem (FORMULATION option E). Given one demonstration (t_k, y_k), k = 0..K-1,
// T = t_{K-1} - t_0, and limits v_max,j (a_max,j) per DOF:
//
//   decision variables  u_i = ln(g_i / g_i,ref) for each free gain g_i in
//                       {alpha_z, m, alpha_y, epsilon, time scale lambda}
//                       (g_ref = the base options' resolved value; lambda_ref = 1),
//                       bounds lo_i <= g_i <= hi_i (so ln(lo/ref) <= u_i <= ln(hi/ref))
//   weights             refitted for every candidate by the project's
//                       regularised least squares (learning.hpp, targets (22)):
//                       w(u) = (A'A + rho I)^-1 A'b with A = diag(M) Phi,
//                       b = lambda_d ydot_demo - F(y_demo), M the forcing's
//                       multiplier, for lambda_d = +1 (w_fwd) and -1 (w_rev).
//   objective           J(u) = E_fwd + w_rev E_rev + w_s E_smooth + w_d (100 (1/lambda - 1))^2
//                       E_fwd = (1/(K D)) sum_kj (100 (y_kj(u) - y_demo,kj) / r_j)^2,
//                       the mean squared reproduction error in % of each DOF's
//                       range r_j (rollout at the demonstrated times, re-timed by
//                       1/lambda), E_rev the same for the reversal against the
//                       time-inverted demonstration, E_smooth the mean squared
//                       acceleration (T^2/r_j)^2 |yddot|^2 along the forward run.
//   constraints         -b <= lambda ydot_j(t_i; u) / v_max,j <= b,   b = 1 - margin
//                       (-b <= lambda^2 yddot_j / a_max,j <= b with a_max)
//                       at every sample point t_i of every run:
//                         forward  lambda_d = +1 from the demonstrated start,
//                                  the demonstrated times plus a tail to T (1 + tail);
//                         reverse  lambda_d = -1 from the forward state at T (the
//                                  project's reversal: forward for T, then back),
//                                  over [0, T (1 + tail)];
//                         and both for every user goal (start: the demonstrated one).
//
// Why the weights are refitted rather than optimised jointly. Jointly, the
// program would have 2 D N (60 - 600) variables, derivative-free NLopt
// algorithms (COBYLA) would be hopeless, and every candidate would be a new
// model rather than the model `revdmp learn` produces for those gains. With the
// LS refit the program has at most 5 variables; the gradient of the refit
// weights is the implicit derivative of the normal equations,
//   H dw = dA'(b - A w) + A'(db - dA w) - drho w,   H = A'A + rho I,
// computed exactly from the forward-mode derivatives of A and b (one
// back-substitution with H's Cholesky factor per variable).
//
// Why sample points rather than an aggregate. The velocity is evaluated
// exactly (the RDMP right-hand side at the integrated state) at every output
// point of the RK4 rollout, which resolves each velocity peak to within
// (h / tau)^2 / 8 of its maximum (h the sample spacing, tau the peak's time
// scale; ~ 1e-5 relative on the data here): the limit is tightened by `margin`
// (default 1e-4) to cover it. A smooth aggregate (Kreisselmeier-Steinhauser)
// bounds the maximum provably but by ln(M)/rho too conservatively for a
// relative 1e-6 target. The tuning driver then checks the limit on a dense
// CVODE rollout of the stored model, and if it is exceeded there, tightens the
// margin by the excess and solves again.
//
// Time scale. With option B (p = lambda f(z)) running at speed lambda is an
// exact time scaling, y_lambda(t) = y_1(lambda t): the program therefore rolls
// out at nominal timing and scales the velocities by lambda (accelerations by
// lambda^2); the reproduction error does not depend on lambda. The tuned
// model stores lambda by rescaling: duration T/lambda, alpha_z lambda,
// alpha_y lambda, weights lambda (the forcing is a velocity), epsilon, m and
// the basis unchanged; with speed 1 it then executes the slowed motion
// (BuildModel). Without option B (--no-speed-scaling) the time scale is refused.
//
// Gradients. The objective and constraints are computed by one function
// templated on the scalar, evaluated with ceres::Jet<double, S> (forward-mode
// automatic differentiation; S = the free gains other than lambda, 1..4)
// through the project's RDMP right-hand side (rdmp_kernel::Derivatives) and
// RK4 rollout (rdmp_kernel::RolloutRk4): the exact derivative of the
// discretised program, the phase end s_end of the phase-end gating included
// (rdmp_kernel::Params::phase_end). The time scale only scales the
// constraints and enters the lengthening term: its derivatives are in closed
// form. The refit's derivative is summed over each sample's kernel window.
//
// Evaluations are cached keyed on u (Ipopt asks for f, grad f, g and its
// Jacobian separately at the same point). One GainProblem per thread.
#pragma once

#include <Eigen/Core>
#include <array>
#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include "revdmp/demonstration.hpp"
#include "revdmp/rdmp.hpp"

namespace revdmp::tuning {

enum class Gain { kAlphaZ = 0, kGatingM = 1, kAlphaY = 2, kEpsilon = 3, kTimeScale = 4 };
constexpr int kNumGains = 5;
/// "alpha_z", "m", "alpha_y", "epsilon", "lambda".
std::string ToString(Gain g);
/// Also accepts "gating_m", "eps", "time_scale".
bool FromString(const std::string& s, Gain* g);
/// Parses a comma-separated list ("alpha_z,m,alpha_y"). Throws InputError
/// naming an unknown or repeated entry and the valid names.
std::vector<Gain> ParseGainList(const std::string& text);

/// Values of all five gains (alpha_z [1/s], m, alpha_y [1/s], epsilon, lambda).
struct GainValues {
  std::array<double, kNumGains> v{};
  double& operator[](Gain g) { return v[static_cast<size_t>(g)]; }
  double operator[](Gain g) const { return v[static_cast<size_t>(g)]; }
  std::string ToString() const;
};

struct GainBound {
  double lower = 0.0, upper = 0.0;
};

struct GainProblemOptions {
  /// The free gains (each at most once). The others keep the base model's
  /// values; alpha_z follows epsilon (alpha_z = 2 atanh(1 - epsilon) / T,
  /// option D) if epsilon is free, alpha_z is not and the base options left
  /// alpha_z at 0 (its default).
  std::vector<Gain> free = {Gain::kAlphaZ, Gain::kGatingM, Gain::kAlphaY};
  /// Bounds in the gains' own units. A gain whose bound is left {0, 0} gets
  /// the default relative to its base value g0: alpha_z [0.5, 2] g0,
  /// m [0.5, 12], alpha_y [0.1, 10] g0, epsilon [1e-4, 0.1], lambda [0.05, 1].
  std::array<GainBound, kNumGains> bounds{};
  /// Velocity limit per DOF [units/s], > 0. Required.
  Eigen::VectorXd v_max;
  /// Acceleration limit per DOF [units/s^2], > 0, or empty (none).
  Eigen::VectorXd a_max;
  /// New goals (one value per DOF each) whose runs must respect the limits too.
  std::vector<Eigen::VectorXd> goals;
  /// Constrain the reversals (lambda = -1 after the forward run).
  bool reverse = true;
  /// The runs continue for tail * T beyond T (the model is still moving or
  /// settling there). >= 0.
  double tail = 0.25;
  /// RK4 step [s] of the optimiser's rollouts; 0 = the demonstration's mean
  /// sample spacing. Output (constraint) points: the demonstrated times and
  /// the tail at that spacing.
  double max_step = 0.0;
  /// Relative tightening of the limits in the program: |v| <= (1 - margin) v_max.
  /// Covers peaks between sample points. 0 <= margin < 0.5.
  double margin = 1e-4;
  /// Objective weights (see the header comment). >= 0.
  double reverse_weight = 0.0;
  double smoothness_weight = 0.0;
  double duration_weight = 1.0;

  /// Checks everything that does not need the demonstration (sizes are
  /// checked by GainProblem). Names the violated constraint and the value.
  bool IsValid(std::string* error) const;
};

/// Objective, constraints and (optionally) derivatives at one point u.
struct Evaluation {
  Eigen::VectorXd u;
  bool has_derivatives = false;
  double objective = 0.0;
  Eigen::VectorXd gradient;     // n
  Eigen::VectorXd constraints;  // all sample points: normalised velocities (then accelerations) per run
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> jacobian;  // (all) x n
  double reproduction_rmse_pct = 0.0;  // sqrt(E_fwd)
  double max_ratio = 0.0;              // max_i |constraint_i| over all sample points (1 = at the limit)
};

/// One run of the program (for messages and the dense check).
struct RunInfo {
  std::string name;    // "forward", "reverse", "forward goal 1", ...
  int goal = -1;       // -1: the demonstrated goal, else the index into options.goals
  bool reverse = false;
  int first_constraint = 0;  // index of its first velocity constraint
  int samples = 0;           // output points (constraints per DOF)
};

/// Counters of a GainProblem.
struct EvaluationStats {
  long value_evaluations = 0;       // double-only evaluations (cache misses)
  long derivative_evaluations = 0;  // evaluations with derivatives (cache misses)
  long cache_hits = 0;
  double seconds = 0.0;             // time spent evaluating
};

class GainProblem {
 public:
  /// Learns the base model (LearnRdmp(demo, base)) for the structure
  /// (amplitudes, basis count, options) and the reference gains. Throws
  /// InputError for invalid options, a limit with the wrong number of DOFs
  /// ("--vmax has 2 values; the demonstration has 3 DOFs (x, y, z)"), a goal of
  /// the wrong size, a time scale without option B, or LWR regression.
  GainProblem(const Demonstration& demo, const RdmpOptions& base, const GainProblemOptions& options);

  int num_variables() const { return static_cast<int>(options_.free.size()); }
  /// The constraints the optimisers see: the selected sample points (all of
  /// them unless SelectConstraints chose a subset).
  int num_constraints() const { return static_cast<int>(selection_.size()); }
  /// Index into Evaluation::constraints of selected constraint i.
  const std::vector<int>& selection() const { return selection_; }
  /// All sample-point constraints (the size of Evaluation::constraints).
  int num_all_constraints() const { return num_constraints_; }
  /// Restricts the optimisers to these constraints (indices into
  /// Evaluation::constraints; sorted and made unique). Evaluation is
  /// unaffected: it always computes every sample point.
  void SelectConstraints(std::vector<int> indices);
  void SelectAllConstraints();
  int dofs() const { return D_; }
  const std::vector<Gain>& free() const { return options_.free; }
  const GainProblemOptions& options() const { return options_; }
  const RdmpModel& base_model() const { return model_; }
  const std::vector<RunInfo>& runs() const { return runs_; }
  const Demonstration& demonstration() const { return demo_; }

  /// Bounds of u and the starting point (the base gains, clamped to bounds).
  const Eigen::VectorXd& lower() const { return lower_; }
  const Eigen::VectorXd& upper() const { return upper_; }
  Eigen::VectorXd InitialPoint() const;
  /// Bound of the normalised constraints: 1 - margin.
  double limit() const { return 1.0 - margin_; }
  double margin() const { return margin_; }
  /// Changes the margin (the driver tightens it after a dense check).
  void SetMargin(double margin);

  /// Gains at u (u of size num_variables()).
  GainValues Gains(const Eigen::VectorXd& u) const;
  GainValues ReferenceGains() const { return reference_; }
  /// u for given gains (free ones only; not clamped).
  Eigen::VectorXd ToU(const GainValues& g) const;

  /// Evaluates (cached on u: the same u returns the stored evaluation; one
  /// with derivatives also serves value requests). Throws NumericalError if the
  /// refit or the rollout fails (e.g. a singular regression, a non-finite
  /// state) and InputError for u of the wrong size.
  const Evaluation& Evaluate(const Eigen::VectorXd& u, bool with_derivatives);

  /// The tuned model: LearnRdmp's model for the gains at u, with the weights
  /// refitted as in the program, then rescaled for the time scale (see the
  /// header comment). Its options hold the tuned alpha_z, alpha_y, gating_m and
  /// epsilon, so a plain `revdmp rollout` executes it.
  RdmpModel BuildModel(const Eigen::VectorXd& u) const;

  /// The program's least-squares weights at u (D x N each; before any time
  /// rescaling). The constructor checks that at the reference gains they equal
  /// LearnRdmp's (a std::logic_error otherwise: the program is out of step with
  /// the library's learning).
  void RefitWeights(const Eigen::VectorXd& u, Eigen::MatrixXd* w_fwd, Eigen::MatrixXd* w_rev) const;

  const EvaluationStats& stats() const { return stats_; }
  void ResetStats() { stats_ = EvaluationStats(); }

 private:
  template <typename T>
  void EvaluateT(const std::array<T, kNumGains>& gains, T* objective, T* constraints,
                 T* rmse2, std::vector<T>* weights_out) const;
  void ComputeDouble(const Eigen::VectorXd& u, Evaluation* e) const;
  void ComputeWithDerivatives(const Eigen::VectorXd& u, Evaluation* e) const;
  template <int S>
  void ComputeWithJets(const Eigen::VectorXd& u, Evaluation* e) const;

  Demonstration demo_;
  RdmpOptions base_;
  GainProblemOptions options_;
  RdmpModel model_;  // base model (structure, reference gains)
  int D_ = 0, N_ = 0, K_ = 0;
  double T_ = 0.0, spacing_ = 0.0, max_step_ = 0.0;
  bool alpha_z_follows_epsilon_ = false;  // alpha_z = 2 atanh(1 - epsilon) / T
  bool epsilon_follows_alpha_z_ = false;  // epsilon = 1 - tanh(alpha_z T / 2)
  Eigen::MatrixXd yd_;           // K x D learning velocities
  Eigen::VectorXd ranges_;       // D
  std::vector<double> fwd_times_, rev_times_;  // output points of the runs
  std::vector<int> rev_index_;   // demo sample compared at rev_times_[i] (i < K)
  std::vector<RunInfo> runs_;
  int num_constraints_ = 0;
  std::vector<int> selection_;
  double margin_ = 1e-4;
  GainValues reference_;
  Eigen::VectorXd lower_, upper_;
  Evaluation value_cache_, deriv_cache_;
  bool value_valid_ = false, deriv_valid_ = false;
  EvaluationStats stats_;
};

/// Status of one optimiser run on a GainProblem (common to all adapters).
enum class SolverStatus {
  kConverged,        // the optimiser's own convergence test passed
  kAcceptable,       // stopped at an acceptable point (tolerance / step limits)
  kInfeasible,       // the optimiser reports the constraints infeasible
  kIterationLimit,   // iteration or evaluation limit reached
  kTimeLimit,
  kFailure,          // the optimiser failed (message says why)
};
std::string ToString(SolverStatus s);

struct SolverRunSummary {
  SolverStatus status = SolverStatus::kFailure;
  std::string message = "Solve was not called.";
  std::string solver;
  Eigen::VectorXd u;              // final point (within the bounds)
  double objective = 0.0;         // at u
  double max_violation = 0.0;     // max(0, max_i |c_i| / limit - 1) at u on the optimiser's points
  int iterations = 0;
  long function_evaluations = 0;  // distinct points evaluated (values)
  long gradient_evaluations = 0;  // distinct points evaluated with derivatives
  double wall_seconds = 0.0;
  /// Ipopt derivative test: errors found (-1: not run) and its report.
  int derivative_test_errors = -1;
  std::string derivative_test_report;
};

/// Wall clock for the adapters.
class Stopwatch {
 public:
  Stopwatch() : start_(std::chrono::steady_clock::now()) {}
  double seconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }

 private:
  std::chrono::steady_clock::time_point start_;
};

}  // namespace revdmp::tuning
