// Fitting flags. See fit_flags.hpp.
#include "fit_flags.hpp"

#include "revdmp/error.hpp"

namespace revdmp {

void FitFlags::Add(CLI::App* app, bool with_method) {
  linear_solver = ceres::LinearSolverTypeToString(o.linear_solver_type);
  free = ToString(o.free);
  if (with_method) {
    app->add_option("--fit", fit,
                    "Fitting method: ls (regularised least squares on the velocity target), lwr (locally weighted "
                    "regression), ceres-target (Ceres on the velocity target: weights, centres and widths), "
                    "ceres-trajectory (Ceres on the integrated rollout; rdmp only)")
        ->capture_default_str();
    start_option_ = app->add_option("--fit-start", start, "Ceres methods: the regression they start from (ls or lwr)")
                        ->capture_default_str();
  }
  auto ceres = [&](CLI::Option* opt, const char* field) { ceres_only_.emplace_back(opt, field); };
  ceres(app->add_option("--fit-free", free,
                        "Ceres methods: the free parameters, a comma-separated subset of weights,centres,widths")
            ->capture_default_str(),
        "free");
  ceres(app->add_option("--fit-iterations", o.max_num_iterations,
                        "Ceres methods: Levenberg-Marquardt iteration limit per stage (reaching it: not converged; "
                        "the best model so far is written and marked as such)")
            ->capture_default_str(),
        "max_num_iterations");
  ceres(app->add_option("--fit-time-limit", o.max_solver_time_in_seconds, "Ceres methods: wall-clock limit per stage [s]")
            ->capture_default_str(),
        "max_solver_time_in_seconds");
  ceres(app->add_option("--fit-function-tolerance", o.function_tolerance,
                        "Ceres methods: converged when one iteration decreases the objective by less than this fraction")
            ->capture_default_str(),
        "function_tolerance");
  ceres(app->add_option("--fit-gradient-tolerance", o.gradient_tolerance,
                        "Ceres methods: converged when the largest projected gradient is below this")
            ->capture_default_str(),
        "gradient_tolerance");
  ceres(app->add_option("--fit-parameter-tolerance", o.parameter_tolerance,
                        "Ceres methods: converged when the relative step is below this")
            ->capture_default_str(),
        "parameter_tolerance");
  ceres(app->add_option("--fit-stall-tolerance", o.stall_tolerance,
                        "Ceres methods: converged when the objective decreased by less than this fraction over "
                        "--fit-stall-window iterations (0 = off)")
            ->capture_default_str(),
        "stall_tolerance");
  ceres(app->add_option("--fit-stall-window", o.stall_window, "Ceres methods: iterations of the stall test")
            ->capture_default_str(),
        "stall_window");
  ceres(app->add_option("--fit-regularisation", o.regularisation,
                        "Ceres methods: Tikhonov weight on the (dimensionless) forcing weights, relative to the objective")
            ->capture_default_str(),
        "regularisation");
  ceres(app->add_option("--fit-width-regularisation", o.width_regularisation,
                        "Ceres methods: pull of each log width towards its start")
            ->capture_default_str(),
        "width_regularisation");
  ceres(app->add_option("--fit-max-step", o.max_step,
                        "ceres-trajectory: longest RK4 step of the fit's rollout [s] (0 = one step per sample interval; shorter when the fit notes that it reduced its integrator's error)")
            ->capture_default_str(),
        "max_step");
  ceres(app->add_flag("--fit-backward", o.fit_backward,
                      "ceres-trajectory, rdmp: also fit the backward rollout, so that reversing retraces the path"),
        "fit_backward");
  ceres(app->add_option("--fit-linear-solver", linear_solver,
                        "Ceres methods: DENSE_QR, DENSE_NORMAL_CHOLESKY, SPARSE_NORMAL_CHOLESKY or CGNR")
            ->capture_default_str(),
        "linear_solver_type");
  ceres(app->add_option("--threads", o.num_threads, "Ceres methods: threads of one fit")->capture_default_str(),
        "num_threads");
  ceres(app->add_flag("--fit-progress", o.minimizer_progress_to_stdout, "Ceres methods: print every iteration"),
        "minimizer_progress_to_stdout");
}

FitMethod FitFlags::Method() const {
  FitMethod m;
  if (!FromString(fit, &m)) throw InputError("--fit: unknown value '" + fit + "' (valid: " + ValidFitMethods() + ")");
  return m;
}

RegressionMethod FitFlags::StartRegression() const {
  const FitMethod m = Method();
  if (m == FitMethod::kLwr) return RegressionMethod::kLwr;
  if (m == FitMethod::kLeastSquares) return RegressionMethod::kLeastSquares;
  RegressionMethod r;
  if (!FromString(start, &r)) throw InputError("--fit-start: unknown value '" + start + "' (valid: ls, lwr)");
  return r;
}

CeresFitOptions FitFlags::Options() const {
  if (!IsCeresMethod(Method())) {
    std::vector<const CLI::Option*> given;
    if (start_option_ && start_option_->count() > 0) given.push_back(start_option_);
    for (const auto& [opt, field] : ceres_only_)
      if (opt->count() > 0) given.push_back(opt);
    if (!given.empty())
      throw InputError(given.front()->get_name() + " applies to the Ceres methods only (--fit ceres-target or "
                       "ceres-trajectory), not to --fit " + fit);
    return CeresFitOptions{};
  }
  return CeresOptions();
}

CeresFitOptions FitFlags::CeresOptions() const {
  CeresFitOptions r = o;
  if (!FromString(free, &r.free))
    throw InputError("--fit-free: '" + free + "' is not a comma-separated subset of weights,centres,widths");
  if (!ceres::StringToLinearSolverType(linear_solver, &r.linear_solver_type) ||
      (r.linear_solver_type != ceres::DENSE_QR && r.linear_solver_type != ceres::DENSE_NORMAL_CHOLESKY &&
       r.linear_solver_type != ceres::SPARSE_NORMAL_CHOLESKY && r.linear_solver_type != ceres::CGNR))
    throw InputError("--fit-linear-solver: unknown value '" + linear_solver +
                     "' (valid: DENSE_QR, DENSE_NORMAL_CHOLESKY, SPARSE_NORMAL_CHOLESKY, CGNR)");
  std::string err;
  if (!r.IsValid(&err)) {
    // IsValid names the field ("num_threads = 0. ..."): name the flag too.
    std::string flag = "Ceres fit options";
    for (const auto& [opt, field] : ceres_only_)
      if (err.compare(0, field.size() + 3, field + " = ") == 0) flag = opt->get_name();
    throw InputError(flag + ": " + err);
  }
  return r;
}

}  // namespace revdmp
