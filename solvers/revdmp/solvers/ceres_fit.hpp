// Fitting movement primitives with Ceres Solver: forcing weights, basis
// centres and basis widths, on the velocity target or on the whole rollout.
//
// Methods (FitMethod):
//   lwr, ls            the closed-form regressions of learning.hpp on the
//                      velocity target: (22) for the reversible DMP, (5) for
//                      the classic DMP. The baseline, and the starting point
//                      of the Ceres methods.
//   ceres-target       minimises the same target residual jointly over the
//                      free parameters (weights, centres, widths) with
//                      Levenberg-Marquardt, automatic differentiation through
//                      the basis and the gating. Reversible DMP and classic DMP.
//   ceres-trajectory   minimises the error of the integrated rollout against
//                      the demonstration's positions, all DOFs, at its time
//                      stamps (reversible DMP). Exact derivatives of a
//                      classic RK4 integration of rdmp_kernel::Derivatives
//                      by forward sensitivities (see below).
//
// Both Ceres objectives are the mean squared error in units of each DOF's
// range (ceres_fit_costs.hpp), plus the regularisation
//   (regularisation / (2 N D)) sum_ji (T w_ji)^2                  weights
//   (width_regularisation / (2 N)) sum_i (ell_i - ell_i,start)^2  log widths
// so a badly conditioned DOF (a DOF that barely moves, two centres drawn
// together) cannot buy a negligible decrease of the error with huge weights.
//
// Parametrisation (ceres_fit_costs.hpp, BasisParametrisation): the centres are
// cumulative softplus increments in the time fraction theta = t/T, mapped to
// the phase, so they stay ordered and inside the phase interval; the widths
// are exp(ell) in the same time-fraction domain, so they stay positive.
//
// Why the exact derivative of the RK4 rollout rather than CVODES forward
// sensitivities: the fixed-step rollout at the demonstration's time stamps is
// a smooth function of the parameters whose exact derivative the sensitivities
// of its steps deliver (docs/formulation.md §8.6), so
// Levenberg-Marquardt sees a consistent objective and gradient (an adaptive
// integrator's step selection makes the computed objective a non-smooth
// function of the parameters at the tolerance level, and its sensitivities
// approximate the continuous problem's derivative, not the computed one's).
// It composes the kernel's own functions (rdmp_kernel::DofRate, the phase
// and gating tabulated once: they do not depend on the parameters; dF/dy and
// dF/df by Jets of size 2), so its residuals are the execution formula's to
// the bit, and its cost is predictable: for K samples, one step each, 4K
// stage evaluations per Jacobian plus the basis derivatives of the active
// window.
// The fit's RK4 step is at most the demonstration's sample spacing; with one
// step per sample (the default) the discretisation error is far below the
// fit error (checked: the report evaluates every model with CVODE, rtol 1e-8)
// except for some fits with many basis functions, which learn to reduce it:
// the step check (CeresFitSummary::step_check_error_pct) notes those.
//
// Structure. The DOFs of a reversible DMP are independent given the shared
// phase: every residual block is one DOF, evaluated with a one-DOF sub-model.
// With the centres and widths fixed the problem separates into D independent
// problems, solved in parallel (num_threads); with them free, one problem
// whose blocks Ceres evaluates in parallel. ceres-trajectory first solves the
// separable weights-only problem (from the least-squares start), then the joint
// one if centres or widths are free.
//
// The two forcing terms (21). ceres-target fits f_fwd and f_rev together (they
// share the basis). ceres-trajectory fits the forward rollout; with
// fit_backward also the backward rollout from where the forward one ended
// (reversing retraces the demonstration instead of f_rev being fitted to its
// own half of the problem); without it, f_rev is refitted on the final basis
// to its target (22).
//
// Several demonstrations of one skill: each is reproduced from its own start
// to its own goal (its DofMap) at the speed lambda_i = T / T_i that maps its
// duration onto the model's phase (with option B, p = lambda f, an exact time
// scaling); the residuals of all of them are summed.
//
// Failure. A non-finite residual or derivative stops the fit with a
// NumericalError naming the DOF, the demonstration, the sample and its time
// (the summary holds the same message). No convergence within the limits is
// not an error: the best model so far is returned, marked (summary.converged
// = false, the model's FitInfo and a note).
#pragma once

#include <ceres/types.h>

#include <string>
#include <vector>

#include "revdmp/demonstration.hpp"
#include "revdmp/dmp.hpp"
#include "revdmp/rdmp.hpp"

namespace revdmp {

enum class FitMethod { kLwr, kLeastSquares, kCeresTarget, kCeresTrajectory };
std::string ToString(FitMethod m);  // "lwr", "ls", "ceres-target", "ceres-trajectory"
bool FromString(const std::string& s, FitMethod* m);
/// "lwr, ls, ceres-target, ceres-trajectory" (for help texts and errors).
std::string ValidFitMethods();
inline bool IsCeresMethod(FitMethod m) { return m == FitMethod::kCeresTarget || m == FitMethod::kCeresTrajectory; }

/// Which parameters a Ceres fit varies. Text form: a comma-separated subset of
/// "weights,centres,widths" (e.g. "weights" or "weights,centres").
struct FreeParameters {
  bool weights = true;
  bool centres = true;
  bool widths = true;
  bool any() const { return weights || centres || widths; }
  bool basis() const { return centres || widths; }
};
std::string ToString(const FreeParameters& f);
bool FromString(const std::string& s, FreeParameters* f);

struct CeresFitOptions {
  /// The parameters the fit varies. Default: all of them.
  FreeParameters free;

  /// Levenberg-Marquardt iterations, per problem and stage (Ceres'
  /// max_num_iterations). Reaching it is NO_CONVERGENCE: the best model so
  /// far is returned, marked as not converged. The trajectory fit with a free
  /// basis usually reaches it (its tail keeps gaining ~1 % of the objective
  /// per 10 iterations): 100 iterations of a 3-DOF, 1000-sample fit with
  /// N = 50 take ~1.1 s of CPU time (0.8 s wall on 2 threads); converging
  /// by Ceres' tests takes ~300-600 (bench/bench_fit.cpp, docs/benchmarks.md §8.3).
  int max_num_iterations = 100;

  /// Ceres' own test: convergence when one iteration decreases the
  /// objective by less than this fraction of it. Kept small: the trajectory
  /// fit's Levenberg-Marquardt tail decreases irregularly (single steps of
  /// 1e-4 between steps of 1e-2), so a per-iteration test stops at random
  /// points; the stall test below decides instead.
  double function_tolerance = 1e-6;

  /// Convergence (reported as CONVERGENCE, "stalled") when the objective
  /// decreased by less than stall_tolerance of itself over the last
  /// stall_window iterations: 0.1 % over 10 iterations by default. A looser
  /// test stops on plateaus that the fit later leaves (measured: 1 % over 10
  /// stopped a robot fit at RMS 0.083 % that reaches 0.059 % by iteration
  /// 100). stall_tolerance = 0 disables it.
  double stall_tolerance = 1e-3;
  int stall_window = 10;

  /// Convergence when max |gradient| (projected) < gradient_tolerance (Ceres).
  double gradient_tolerance = 1e-12;

  /// Convergence when |step| < parameter_tolerance (|x| + parameter_tolerance).
  double parameter_tolerance = 1e-10;

  /// Wall-clock limit per problem and stage [s]; reaching it is NO_CONVERGENCE.
  double max_solver_time_in_seconds = 1e6;

  /// Threads: separable problems are solved in parallel, and Ceres evaluates
  /// the residual blocks of a joint problem in parallel. > 0.
  int num_threads = 1;

  /// Tikhonov regularisation of the weights, relative to the objective (see
  /// the header): (regularisation / (2 N D)) sum (T w)^2. T w is
  /// dimensionless, typically O(1-10), so the default 1e-10 costs a well
  /// conditioned DOF under 1e-8 of the objective (an RMS error of 0.01 % is
  /// 5e-9) while weights of 10^4 cost 10^-2. >= 0.
  double regularisation = 1e-10;

  /// Pull of each log width towards its starting value:
  /// (width_regularisation / (2 N)) sum (ell - ell_start)^2. >= 0.
  double width_regularisation = 1e-9;

  /// ceres-trajectory: the longest RK4 step [s] of the fit's rollout; every
  /// sample interval is divided into the fewest equal steps no longer than
  /// it, so the rollout lands on the time stamps. 0 = one step per sample
  /// interval (the sample spacing). >= 0.
  double max_step = 0.0;

  /// ceres-trajectory, reversible DMP: also fit the backward rollout (lambda
  /// = -1 from where the forward run ended) to the demonstration reversed.
  bool fit_backward = false;

  /// ceres-trajectory: solve the separable weights-only problem before the
  /// joint one when the basis is free (much cheaper per iteration; the joint
  /// stage then starts close to its optimum).
  bool separable_warm_start = true;

  /// Ceres' linear solver for the Levenberg-Marquardt steps: DENSE_QR,
  /// DENSE_NORMAL_CHOLESKY, SPARSE_NORMAL_CHOLESKY or CGNR. The default
  /// forms J'J using the per-DOF block structure (each DOF's weights appear
  /// only in its own blocks); without a sparse library in Ceres it falls
  /// back to DENSE_NORMAL_CHOLESKY. Measured on a 3-DOF, 1000-sample
  /// demonstration with N = 50 (CPU time of 30 iterations): DENSE_QR 3.5 s
  /// (earlier build), DENSE_NORMAL_CHOLESKY 3.0 s, SPARSE_NORMAL_CHOLESKY 2.5 s,
  /// with the same iterates (Levenberg-Marquardt's damping and Jacobi scaling
  /// keep the normal equations well posed). DENSE_QR for badly scaled problems.
  ceres::LinearSolverType linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;

  /// Ceres' initial trust region radius.
  double initial_trust_region_radius = 1e4;

  /// Verification: differentiate the reversible DMP's residuals with a plain
  /// ceres::DynamicAutoDiffCostFunction over every parameter (the reference
  /// functors of ceres_fit_costs.hpp; several times slower) instead of the
  /// step-wise, windowed Jets of RdmpDofCost. Same residuals, same
  /// derivatives to ~1e-12.
  bool reference_autodiff = false;

  /// ceres-trajectory: differentiate each RK4 step with windowed Jets over
  /// all of its seeds (the path before the forward sensitivities; kept for
  /// benchmarks and tests) instead of RdmpDofCost's forward sensitivities.
  /// Same derivatives to round-off, several times slower.
  bool jet_sensitivities = false;

  /// Hand Ceres each residual block compressed to P + 1 rows by a
  /// factorisation of its Gauss-Newton matrix (ceres_fit_costs.hpp,
  /// CompressedCost; the normal equations, or a QR where they are singular):
  /// the same cost, gradient and Gauss-Newton matrix, so the same
  /// Levenberg-Marquardt iterates to round-off, with Ceres' J'J product on
  /// P + 1 instead of K rows (K samples, P parameters of the block).
  bool compress_residuals = true;

  /// Print Ceres' per-iteration progress.
  bool minimizer_progress_to_stdout = false;

  /// Names the first violated constraint and its value, e.g.
  /// "num_threads = 0. Violated constraint: num_threads > 0".
  bool IsValid(std::string* error) const;
};

/// One Ceres stage (one or several independent problems).
struct CeresFitStageSummary {
  std::string name;  // e.g. "trajectory: weights (3 separable problems)"
  ceres::TerminationType termination_type = ceres::FAILURE;
  std::string message = "Stage was not run.";
  int problems = 0;
  int iterations = 0;          // summed over the problems
  double initial_cost = -1.0;  // summed over the problems
  double final_cost = -1.0;
  double time_seconds = 0.0;
  std::string BriefReport() const;
};

struct CeresFitSummary {
  FitMethod method = FitMethod::kCeresTrajectory;
  /// The regression the fit started from ("ls").
  std::string start;
  /// "target" or "trajectory".
  std::string objective;
  FreeParameters free;
  int demonstrations = 0;

  /// CONVERGENCE only if every stage converged; NO_CONVERGENCE if a stage
  /// stopped at a limit (the model is the best so far); FAILURE otherwise.
  ceres::TerminationType termination_type = ceres::FAILURE;
  std::string message = "Fit was not called.";
  bool converged = false;
  /// A model was produced (CONVERGENCE or NO_CONVERGENCE).
  bool usable = false;

  int iterations = 0;
  /// The objective at the start and at the end (regularisation included).
  double initial_cost = -1.0;
  double final_cost = -1.0;
  /// RMS of the objective's data residuals, in % of the range (positions for
  /// ceres-trajectory; velocities, in range / T, for ceres-target).
  double initial_error_pct = -1.0;
  double final_error_pct = -1.0;
  /// ceres-trajectory: the fitted model's final_error_pct with a rollout of
  /// RK4 steps no longer than step_check_max_step, the fit's step (max_step,
  /// at most the shortest sample interval) / kStepCheckRefinement. The fit's
  /// residuals are those of its own rollout; above kStepCheckRatio x
  /// final_error_pct the fit has reduced the integrator's error rather than
  /// the model's, and the model notes it (docs/formulation.md §8.9). -1 for
  /// other methods.
  double step_check_error_pct = -1.0;
  double step_check_max_step = -1.0;
  double time_seconds = 0.0;
  std::vector<CeresFitStageSummary> stages;

  /// One line: method, termination, iterations, cost and error, time.
  std::string BriefReport() const;
  /// BriefReport and one line per stage.
  std::string FullReport() const;
  /// What the model file records.
  FitInfo ToFitInfo() const;
};

/// The step check's threshold. |e_fine| <= |e_fit| + |y_h - y_fine|, so a
/// ratio above 2 means the rollouts at the fit's step and at the finer one
/// differ by more than the fit's own error: the integrator's error is not
/// negligible.
constexpr double kStepCheckRatio = 2.0;
/// The step check's rollout: this many times finer than the fit's. Half the
/// step shares every other grid point, and so every stage phase, with the
/// fit's rollout and still underestimated an exact (CVODE) error of 0.50 %
/// as 0.38 %; a quarter gives 0.503 % (docs/formulation.md §8.9).
constexpr int kStepCheckRefinement = 4;

/// Learns a reversible DMP from one demonstration with `method`: lwr / ls are
/// LearnRdmp with that regression; the Ceres methods start from LearnRdmp
/// with options.regression (least squares by default) and refine. Throws
/// InputError for invalid input or options, NumericalError when a non-finite
/// value stops the fit. `summary` may be null.
RdmpModel FitRdmp(const Demonstration& demo, const RdmpOptions& options, FitMethod method,
                  const CeresFitOptions& fit_options, CeresFitSummary* summary);

/// One reversible DMP for several demonstrations of one skill. The model's
/// frame is their mean start, goal, range and duration; each demonstration is
/// reproduced from its own start to its own goal at lambda_i = T / T_i.
/// ls: the stacked targets of all demonstrations by linear least squares
/// (Ceres, weights only); ceres-target and ceres-trajectory start from it.
/// lwr is refused.
RdmpModel FitRdmpToDemonstrations(const std::vector<Demonstration>& demos, const RdmpOptions& options,
                                  FitMethod method, const CeresFitOptions& fit_options, CeresFitSummary* summary);

/// Refines `model` in place with a Ceres method against `demos` (each from its
/// own start to its own goal at lambda_i = T / T_i). The model's basis must be
/// ordered in time. Same errors as FitRdmp.
void RefineRdmp(const std::vector<Demonstration>& demos, FitMethod method, const CeresFitOptions& fit_options,
                RdmpModel* model, CeresFitSummary* summary);

/// Classic DMP: lwr / ls (LearnDmp) or ceres-target (from LearnDmp's least
/// squares). ceres-trajectory is refused: the classic DMP has no
/// scalar-templated right-hand side to differentiate (see the report).
DmpModel FitDmp(const Demonstration& demo, const DmpOptions& options, FitMethod method,
                const CeresFitOptions& fit_options, CeresFitSummary* summary);

/// lambda_i = T_model / T_demo: the speed that reproduces `demo`'s duration.
double DemonstrationSpeed(const RdmpModel& model, const Demonstration& demo);

/// One line describing a model's FitInfo (for the command line).
std::string FitInfoBrief(const FitInfo& info);

}  // namespace revdmp
