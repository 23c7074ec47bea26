// Fitting with Ceres Solver. See ceres_fit.hpp (the problems) and
// ceres_fit_costs.hpp (the residuals).
#include "revdmp/solvers/ceres_fit.hpp"

#include <ceres/ceres.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <functional>
#include <sstream>
#include <thread>

#include "revdmp/solvers/ceres_fit_costs.hpp"
#include "revdmp/error.hpp"
#include "revdmp/learning.hpp"

namespace revdmp {

using ceres_fit::BasisParametrisation;
using ceres_fit::DofSeries;
using ceres_fit::NonFiniteLog;

// ---------------------------------------------------------------------------
// Enums and options
// ---------------------------------------------------------------------------

std::string ToString(FitMethod m) {
  switch (m) {
    case FitMethod::kLwr: return "lwr";
    case FitMethod::kLeastSquares: return "ls";
    case FitMethod::kCeresTarget: return "ceres-target";
    case FitMethod::kCeresTrajectory: return "ceres-trajectory";
  }
  return "unknown";
}

bool FromString(const std::string& s, FitMethod* m) {
  for (FitMethod x : {FitMethod::kLwr, FitMethod::kLeastSquares, FitMethod::kCeresTarget, FitMethod::kCeresTrajectory}) {
    if (s == ToString(x)) {
      *m = x;
      return true;
    }
  }
  return false;
}

std::string ValidFitMethods() { return "lwr, ls, ceres-target, ceres-trajectory"; }

std::string ToString(const FreeParameters& f) {
  std::string s;
  auto add = [&](bool on, const char* name) {
    if (on) s += (s.empty() ? "" : ",") + std::string(name);
  };
  add(f.weights, "weights");
  add(f.centres, "centres");
  add(f.widths, "widths");
  return s.empty() ? "none" : s;
}

bool FromString(const std::string& s, FreeParameters* f) {
  FreeParameters r{false, false, false};
  std::stringstream ss(s);
  std::string item;
  bool any = false;
  while (std::getline(ss, item, ',')) {
    if (item == "weights") r.weights = true;
    else if (item == "centres") r.centres = true;
    else if (item == "widths") r.widths = true;
    else return false;
    any = true;
  }
  if (!any) return false;
  *f = r;
  return true;
}

namespace {

template <typename V>
bool Violated(std::string* error, const char* name, V value, const char* constraint) {
  if (error) {
    std::ostringstream os;
    os << name << " = " << value << ". Violated constraint: " << constraint;
    *error = os.str();
  }
  return false;
}

}  // namespace

bool CeresFitOptions::IsValid(std::string* error) const {
  if (!free.any()) return Violated(error, "free", ToString(free), "at least one of weights, centres, widths is free");
  if (max_num_iterations < 0) return Violated(error, "max_num_iterations", max_num_iterations, "max_num_iterations >= 0");
  if (!(function_tolerance >= 0.0) || !std::isfinite(function_tolerance))
    return Violated(error, "function_tolerance", function_tolerance, "function_tolerance >= 0");
  if (!(gradient_tolerance >= 0.0) || !std::isfinite(gradient_tolerance))
    return Violated(error, "gradient_tolerance", gradient_tolerance, "gradient_tolerance >= 0");
  if (!(parameter_tolerance >= 0.0) || !std::isfinite(parameter_tolerance))
    return Violated(error, "parameter_tolerance", parameter_tolerance, "parameter_tolerance >= 0");
  if (!(max_solver_time_in_seconds > 0.0))
    return Violated(error, "max_solver_time_in_seconds", max_solver_time_in_seconds, "max_solver_time_in_seconds > 0");
  if (num_threads <= 0) return Violated(error, "num_threads", num_threads, "num_threads > 0");
  if (!(stall_tolerance >= 0.0) || !(stall_tolerance < 1.0))
    return Violated(error, "stall_tolerance", stall_tolerance, "0 <= stall_tolerance < 1");
  if (stall_window < 1) return Violated(error, "stall_window", stall_window, "stall_window >= 1");
  if (!(regularisation >= 0.0) || !std::isfinite(regularisation))
    return Violated(error, "regularisation", regularisation, "regularisation >= 0");
  if (!(width_regularisation >= 0.0) || !std::isfinite(width_regularisation))
    return Violated(error, "width_regularisation", width_regularisation, "width_regularisation >= 0");
  if (!(max_step >= 0.0) || !std::isfinite(max_step)) return Violated(error, "max_step", max_step, "max_step >= 0 (0 = the sample spacing)");
  if (!(initial_trust_region_radius > 0.0) || !std::isfinite(initial_trust_region_radius))
    return Violated(error, "initial_trust_region_radius", initial_trust_region_radius, "initial_trust_region_radius > 0");
  if (linear_solver_type != ceres::DENSE_QR && linear_solver_type != ceres::DENSE_NORMAL_CHOLESKY &&
      linear_solver_type != ceres::SPARSE_NORMAL_CHOLESKY && linear_solver_type != ceres::CGNR)
    return Violated(error, "linear_solver_type", ceres::LinearSolverTypeToString(linear_solver_type),
                    "one of DENSE_QR, DENSE_NORMAL_CHOLESKY, SPARSE_NORMAL_CHOLESKY, CGNR");
  return true;
}

// ---------------------------------------------------------------------------
// Summaries
// ---------------------------------------------------------------------------

std::string CeresFitStageSummary::BriefReport() const {
  char buf[512];
  std::snprintf(buf, sizeof buf, "%s: %s, %d iteration(s) in %d problem(s), cost %.6g -> %.6g, %.3g s", name.c_str(),
                ceres::TerminationTypeToString(termination_type), iterations, problems, initial_cost, final_cost,
                time_seconds);
  return buf;
}

std::string CeresFitSummary::BriefReport() const {
  std::ostringstream os;
  os << "Ceres fit " << ToString(method) << " (" << objective << " objective, start " << start << ", free "
     << ToString(free) << ", " << demonstrations << " demonstration(s)): " << ceres::TerminationTypeToString(termination_type)
     << (usable && !converged ? " (best model so far)" : "") << ", " << iterations << " iteration(s), cost "
     << initial_cost << " -> " << final_cost;
  if (initial_error_pct >= 0.0) os << ", RMS error " << initial_error_pct << "% -> " << final_error_pct << "% of range";
  if (step_check_error_pct >= 0.0)
    os << " (" << step_check_error_pct << "% with RK4 steps of at most " << step_check_max_step << " s)";
  os << ", " << time_seconds << " s";
  if (!message.empty()) os << ". " << message;
  return os.str();
}

std::string CeresFitSummary::FullReport() const {
  std::string s = BriefReport() + "\n";
  for (const auto& st : stages) s += "  " + st.BriefReport() + "\n";
  return s;
}

FitInfo CeresFitSummary::ToFitInfo() const {
  FitInfo f;
  f.method = ToString(method);
  f.start = start;
  f.objective = objective;
  if (free.weights) f.free_parameters.push_back("weights");
  if (free.centres) f.free_parameters.push_back("centres");
  if (free.widths) f.free_parameters.push_back("widths");
  f.demonstrations = demonstrations;
  f.converged = converged;
  f.termination = ceres::TerminationTypeToString(termination_type);
  f.message = message;
  f.iterations = iterations;
  f.initial_cost = initial_cost;
  f.final_cost = final_cost;
  f.initial_error_pct = initial_error_pct;
  f.final_error_pct = final_error_pct;
  f.time_seconds = time_seconds;
  for (const auto& st : stages) {
    FitStageInfo i;
    i.name = st.name;
    i.termination = ceres::TerminationTypeToString(st.termination_type);
    i.iterations = st.iterations;
    i.initial_cost = st.initial_cost;
    i.final_cost = st.final_cost;
    i.time_seconds = st.time_seconds;
    f.stages.push_back(i);
  }
  return f;
}

std::string FitInfoBrief(const FitInfo& f) {
  if (f.method.empty()) return "fit: not recorded";
  std::ostringstream os;
  os << "fit: " << f.method;
  if (f.objective.empty()) return os.str();
  os << " (" << f.objective << ", from " << f.start << ", free";
  for (size_t i = 0; i < f.free_parameters.size(); ++i) os << (i ? "," : " ") << f.free_parameters[i];
  os << "): " << f.termination << (f.converged ? "" : " - NOT CONVERGED, best model so far") << ", " << f.iterations
     << " iterations, cost " << f.initial_cost << " -> " << f.final_cost << ", RMS error " << f.initial_error_pct
     << "% -> " << f.final_error_pct << "% of range, " << f.time_seconds << " s";
  return os.str();
}

double DemonstrationSpeed(const RdmpModel& model, const Demonstration& demo) { return model.duration / demo.duration(); }

// ---------------------------------------------------------------------------
// Machinery
// ---------------------------------------------------------------------------

namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::time_point a) { return std::chrono::duration<double>(Clock::now() - a).count(); }

/// r_i = scale (p_i - centre_i): a Tikhonov term with a constant Jacobian.
class PriorCost final : public ceres::CostFunction {
 public:
  PriorCost(double scale, std::vector<double> centre) : scale_(scale), centre_(std::move(centre)) {
    set_num_residuals(static_cast<int>(centre_.size()));
    mutable_parameter_block_sizes()->push_back(static_cast<int>(centre_.size()));
  }
  bool Evaluate(double const* const* p, double* r, double** J) const override {
    const int n = static_cast<int>(centre_.size());
    for (int i = 0; i < n; ++i) r[i] = scale_ * (p[0][i] - centre_[static_cast<size_t>(i)]);
    if (J && J[0]) {
      std::fill(J[0], J[0] + n * n, 0.0);
      for (int i = 0; i < n; ++i) J[0][i * n + i] = scale_;
    }
    return true;
  }

 private:
  double scale_;
  std::vector<double> centre_;
};

/// A DynamicAutoDiffCostFunction whose Jet size suits `active` free parameters.
template <typename F>
ceres::CostFunction* MakeAutoDiffCost(F* functor, const std::vector<int>& block_sizes, int num_residuals, int active) {
  int stride = 4;
  double best = 1e300;
  for (int s : {4, 8, 16, 32}) {
    // Each pass carries s directions and recomputes the values once.
    const double cost = std::ceil(std::max(active, 1) / static_cast<double>(s)) * (s + 2.0);
    if (cost < best) {
      best = cost;
      stride = s;
    }
  }
  auto make = [&](auto tag) -> ceres::CostFunction* {
    constexpr int S = decltype(tag)::value;
    auto* c = new ceres::DynamicAutoDiffCostFunction<F, S>(functor);
    for (int b : block_sizes) c->AddParameterBlock(b);
    c->SetNumResiduals(num_residuals);
    return c;
  };
  switch (stride) {
    case 4: return make(std::integral_constant<int, 4>{});
    case 8: return make(std::integral_constant<int, 8>{});
    case 16: return make(std::integral_constant<int, 16>{});
    default: return make(std::integral_constant<int, 32>{});
  }
}

/// Runs f(0..n-1) on up to `threads` threads; rethrows the first exception.
void ParallelFor(int n, int threads, const std::function<void(int)>& f) {
  threads = std::max(1, std::min(threads, n));
  if (threads == 1) {
    for (int i = 0; i < n; ++i) f(i);
    return;
  }
  std::atomic<int> next{0};
  std::exception_ptr error;
  std::mutex mu;
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) {
    pool.emplace_back([&] {
      for (int i = next++; i < n; i = next++) {
        try {
          f(i);
        } catch (...) {
          std::lock_guard<std::mutex> lock(mu);
          if (!error) error = std::current_exception();
        }
      }
    });
  }
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

/// `cost`, compressed to P + 1 rows when the options ask for it and it pays.
ceres::CostFunction* MaybeCompress(const CeresFitOptions& o, ceres::CostFunction* cost) {
  if (!o.compress_residuals || !ceres_fit::CompressedCost::Worthwhile(cost->num_residuals(), cost->parameter_block_sizes()))
    return cost;
  return new ceres_fit::CompressedCost(cost);
}

/// One Ceres problem of a stage, with the ids of its data (non-prior) blocks.
struct ProblemSlot {
  ceres::Problem problem;
  std::vector<ceres::ResidualBlockId> data_blocks;
  /// A prior (regularisation) block, added after every data block: Ceres'
  /// ParallelFor hands thread i every num_threads-th residual block, so a
  /// prior after each DOF's data block would give all the data blocks (the
  /// whole cost) to one thread.
  void AddPrior(ceres::CostFunction* cost, double* block) { priors.emplace_back(cost, block); }
  std::vector<std::pair<ceres::CostFunction*, double*>> priors;
  std::vector<std::vector<double>> private_blocks;  // copies of shared constant blocks
  std::string label;
  ceres::Solver::Summary summary;
  double initial_data_cost = 0.0, final_data_cost = 0.0;
};

double DataCost(ceres::Problem& p, const std::vector<ceres::ResidualBlockId>& blocks) {
  ceres::Problem::EvaluateOptions eo;
  eo.residual_blocks = blocks;
  double cost = 0.0;
  if (!p.Evaluate(eo, &cost, nullptr, nullptr, nullptr)) return std::nan("");
  return cost;
}

ceres::Solver::Options SolverOptions(const CeresFitOptions& o, int threads) {
  ceres::Solver::Options s;
  s.minimizer_type = ceres::TRUST_REGION;
  s.linear_solver_type = o.linear_solver_type;
  if (s.linear_solver_type == ceres::SPARSE_NORMAL_CHOLESKY &&
      !ceres::IsSparseLinearAlgebraLibraryTypeAvailable(s.sparse_linear_algebra_library_type))
    s.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;  // Ceres built without a sparse library
  s.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  s.max_num_iterations = o.max_num_iterations;
  s.function_tolerance = o.function_tolerance;
  s.gradient_tolerance = o.gradient_tolerance;
  s.parameter_tolerance = o.parameter_tolerance;
  s.max_solver_time_in_seconds = o.max_solver_time_in_seconds;
  s.initial_trust_region_radius = o.initial_trust_region_radius;
  s.num_threads = threads;
  s.minimizer_progress_to_stdout = o.minimizer_progress_to_stdout;
  s.logging_type = o.minimizer_progress_to_stdout ? ceres::PER_MINIMIZER_ITERATION : ceres::SILENT;
  return s;
}

/// The data-cost total of a stage, for the summary's error.
struct StageResult {
  CeresFitStageSummary summary;
  double initial_data_cost = 0.0, final_data_cost = 0.0;
};

/// Solves the problems built by `build(i, slot)` (in parallel when several)
/// and summarises. Throws NumericalError if a non-finite value stopped it.
StageResult RunStage(const std::string& name, int num_problems, const CeresFitOptions& o, NonFiniteLog* log,
                     const std::function<void(int, ProblemSlot*)>& build) {
  const auto t0 = Clock::now();
  std::vector<std::unique_ptr<ProblemSlot>> slots(static_cast<size_t>(num_problems));
  for (int i = 0; i < num_problems; ++i) {
    slots[static_cast<size_t>(i)] = std::make_unique<ProblemSlot>();
    ProblemSlot& s = *slots[static_cast<size_t>(i)];
    build(i, &s);
    for (const auto& [cost, block] : s.priors) s.problem.AddResidualBlock(cost, nullptr, block);
  }
  const int inner_threads = num_problems == 1 ? o.num_threads : 1;
  ParallelFor(num_problems, o.num_threads, [&](int i) {
    ProblemSlot& s = *slots[static_cast<size_t>(i)];
    ceres_fit::FitCallback callback(log, o.stall_tolerance, o.stall_window);
    ceres::Solver::Options so = SolverOptions(o, inner_threads);
    so.callbacks.push_back(&callback);
    s.initial_data_cost = DataCost(s.problem, s.data_blocks);
    if (log->IsSet()) return;
    ceres::Solve(so, &s.problem, &s.summary);
    if (callback.stalled()) {
      // Our convergence test: report it as Ceres' CONVERGENCE.
      s.summary.termination_type = ceres::CONVERGENCE;
      char buf[160];
      std::snprintf(buf, sizeof buf, "Stalled: the objective decreased by less than %g of itself over the last %d iterations.",
                    o.stall_tolerance, o.stall_window);
      s.summary.message = buf;
    }
    s.final_data_cost = DataCost(s.problem, s.data_blocks);
  });
  StageResult r;
  CeresFitStageSummary& st = r.summary;
  st.name = name;
  st.problems = num_problems;
  st.time_seconds = Seconds(t0);
  if (log->IsSet()) {
    st.termination_type = ceres::FAILURE;
    st.message = log->message();
    return r;
  }
  st.termination_type = ceres::CONVERGENCE;
  st.initial_cost = st.final_cost = 0.0;
  std::string first_bad;
  for (const auto& sp : slots) {
    const ceres::Solver::Summary& cs = sp->summary;
    st.iterations += cs.num_successful_steps + cs.num_unsuccessful_steps;
    st.initial_cost += cs.initial_cost;
    st.final_cost += cs.IsSolutionUsable() ? cs.final_cost : cs.initial_cost;
    r.initial_data_cost += sp->initial_data_cost;
    r.final_data_cost += cs.IsSolutionUsable() ? sp->final_data_cost : sp->initial_data_cost;
    const bool bad = cs.termination_type != ceres::CONVERGENCE;
    if (bad && first_bad.empty()) first_bad = (sp->label.empty() ? "" : sp->label + ": ") + cs.message;
    if (!cs.IsSolutionUsable()) st.termination_type = ceres::FAILURE;
    else if (cs.termination_type == ceres::NO_CONVERGENCE && st.termination_type == ceres::CONVERGENCE)
      st.termination_type = ceres::NO_CONVERGENCE;
  }
  if (num_problems == 1) st.message = slots[0]->summary.message;
  else st.message = first_bad.empty() ? "every problem converged" : first_bad;
  return r;
}

int FreeCount(int N, bool w_fwd, bool w_rev, bool centres, bool widths) {
  return N * ((w_fwd ? 1 : 0) + (w_rev ? 1 : 0) + (centres ? 1 : 0) + (widths ? 1 : 0));
}

// ---------------------------------------------------------------------------
// Reversible DMP
// ---------------------------------------------------------------------------

std::shared_ptr<const RdmpModel> SubModel(const RdmpModel& m, int j) {
  auto s = std::make_shared<RdmpModel>();
  s->options = m.options;
  s->dof_names = {m.dof_names[static_cast<size_t>(j)]};
  s->duration = m.duration;
  s->s_start = m.s_start;
  s->basis = m.basis;
  s->amplitude = {m.amplitude[static_cast<size_t>(j)]};
  s->w_fwd = m.w_fwd.row(j);
  s->w_rev = m.w_rev.row(j);
  return s;
}

double DofRange(const Demonstration& d, int j) {
  const double r = d.y.col(j).maxCoeff() - d.y.col(j).minCoeff();
  return r > 0.0 ? r : 1.0;
}

struct Stage {
  enum class Objective { kTarget, kTrajectory } objective;
  bool w_fwd = false, w_rev = false, centres = false, widths = false;
  bool backward = false;
  std::string name;
};

class RdmpFitter {
 public:
  RdmpFitter(const std::vector<Demonstration>& demos, const CeresFitOptions& o, RdmpModel* model)
      : demos_(demos), o_(o), model_(model), log_(std::make_shared<NonFiniteLog>()) {
    D_ = model->dofs();
    N_ = model->basis.size();
    two_terms_ = model->options.forcing_terms == ForcingTerms::kTwo;
    bp_ = ceres_fit::RdmpBasisParametrisation(*model);
    bp_.FromBasis(model->basis, &u_, &ell_);
    ell_start_ = ell_;
    wf_.resize(static_cast<size_t>(D_));
    wr_.resize(static_cast<size_t>(D_));
    for (int j = 0; j < D_; ++j) {
      wf_[static_cast<size_t>(j)].resize(static_cast<size_t>(N_));
      wr_[static_cast<size_t>(j)].resize(static_cast<size_t>(N_));
      for (int i = 0; i < N_; ++i) {
        wf_[static_cast<size_t>(j)][static_cast<size_t>(i)] = model->w_fwd(j, i);
        wr_[static_cast<size_t>(j)][static_cast<size_t>(i)] = model->w_rev(j, i);
      }
      subs_.push_back(SubModel(*model, j));
    }
    // Every demonstration: its DofMap per DOF, speed, velocities.
    series_.resize(static_cast<size_t>(D_));
    for (const Demonstration& d : demos_) {
      const int K = d.samples();
      const double lambda = DemonstrationSpeed(*model, d);
      std::vector<std::string> notes;
      const Eigen::MatrixXd yd = LearningVelocities(d, model->options.velocities, &notes, model->options.smoothing);
      for (int j = 0; j < D_; ++j) {
        DofSeries s;
        s.source = d.source;
        s.t.resize(static_cast<size_t>(K));
        s.y.resize(static_cast<size_t>(K));
        s.yd.resize(static_cast<size_t>(K));
        for (int k = 0; k < K; ++k) {
          s.t[static_cast<size_t>(k)] = d.t(k) - d.t(0);
          s.y[static_cast<size_t>(k)] = d.y(k, j);
          s.yd[static_cast<size_t>(k)] = yd(k, j);
        }
        s.map = MakeDofMap(model->amplitude[static_cast<size_t>(j)], d.y(0, j), d.y(K - 1, j),
                           model->options.amplitude.min_scale);
        s.lambda = lambda;
        s.range = DofRange(d, j);
        series_[static_cast<size_t>(j)].push_back(std::move(s));
      }
    }
  }

  /// Runs one stage; separable (D problems) when the basis is fixed.
  StageResult Run(const Stage& st) {
    const bool joint = st.centres || st.widths;
    const int problems = joint ? 1 : D_;
    std::string name = st.name + " (" + (joint ? "joint problem" : std::to_string(D_) + " separable problems") + ")";
    StageResult r = RunStage(name, problems, o_, log_.get(), [&](int i, ProblemSlot* slot) {
      double* u = u_.data();
      double* ell = ell_.data();
      if (!joint) {
        slot->private_blocks = {u_, ell_};
        u = slot->private_blocks[0].data();
        ell = slot->private_blocks[1].data();
        slot->label = "DOF '" + model_->dof_names[static_cast<size_t>(i)] + "'";
      }
      const int j0 = joint ? 0 : i, j1 = joint ? D_ : i + 1;
      for (int j = j0; j < j1; ++j) AddDofBlocks(st, j, u, ell, slot);
      if (st.widths && o_.width_regularisation > 0.0)
        slot->AddPrior(new PriorCost(std::sqrt(o_.width_regularisation / N_), ell_start_), ell);
      if (!st.centres) slot->problem.SetParameterBlockConstant(u);
      if (!st.widths) slot->problem.SetParameterBlockConstant(ell);
    });
    if (log_->IsSet()) throw NumericalError(log_->message());
    WriteBack(st.centres || st.widths);
    return r;
  }

  void WriteBack(bool basis_changed) {
    for (int j = 0; j < D_; ++j) {
      for (int i = 0; i < N_; ++i) {
        model_->w_fwd(j, i) = wf_[static_cast<size_t>(j)][static_cast<size_t>(i)];
        model_->w_rev(j, i) = two_terms_ ? wr_[static_cast<size_t>(j)][static_cast<size_t>(i)] : model_->w_fwd(j, i);
      }
    }
    if (basis_changed) {
      model_->basis = bp_.ToBasis(u_.data(), ell_.data());
      for (auto& s : subs_) std::const_pointer_cast<RdmpModel>(s)->basis = model_->basis;
    }
  }

  bool two_terms() const { return two_terms_; }
  int dofs() const { return D_; }

  /// The fit's longest RK4 step / kStepCheckRefinement: its max_step, at most
  /// the shortest sample interval (the step with max_step = 0).
  double CheckStep() const {
    double shortest = INFINITY;
    for (const auto& dof : series_)
      for (const DofSeries& d : dof)
        for (size_t k = 1; k < d.t.size(); ++k) shortest = std::min(shortest, d.t[k] - d.t[k - 1]);
    return (o_.max_step > 0.0 ? std::min(o_.max_step, shortest) : shortest) / kStepCheckRefinement;
  }

  /// The trajectory objective's data cost of the current model with RK4
  /// steps no longer than `max_step` (the reference functor, in double; the
  /// DOFs on the fit's threads). NaN if a rollout is not finite.
  double TrajectoryDataCost(bool backward, double max_step) const {
    std::vector<double> costs(static_cast<size_t>(D_));
    ParallelFor(D_, o_.num_threads, [&](int j) {
      // A non-finite rollout here is reported as NaN, not as the fit's failure: its own log.
      const ceres_fit::RdmpTrajectoryFunctor f(DofProblem(j, std::make_shared<NonFiniteLog>()), backward, max_step);
      std::vector<const double*> p = {wf_[static_cast<size_t>(j)].data()};
      if (f.layout().has_rev) p.push_back(wr_[static_cast<size_t>(j)].data());
      p.push_back(u_.data());
      p.push_back(ell_.data());
      Eigen::VectorXd r(f.num_residuals());
      costs[static_cast<size_t>(j)] = f(p.data(), r.data()) && r.allFinite() ? 0.5 * r.squaredNorm() : std::nan("");
    });
    double cost = 0.0;
    for (double c : costs) cost += c;
    return cost;
  }

  /// Per-DOF RMS of the forward target residual (22) over all demonstrations
  /// (LearnInfo::residual_rms), with the kernel in double.
  std::vector<double> ForwardTargetRms() const {
    std::vector<double> out;
    const rdmp_kernel::Params<double> P = rdmp_kernel::ModelParams(*model_);
    Eigen::VectorXd phi(N_);
    for (int j = 0; j < D_; ++j) {
      const RdmpModel& sub = *subs_[static_cast<size_t>(j)];
      rdmp_kernel::Params<double> p = P;
      const Eigen::VectorXd wf = model_->w_fwd.row(j).transpose();
      const Eigen::VectorXd wr = model_->w_rev.row(j).transpose();
      p.weights_fwd = wf.data();
      p.weights_rev = wr.data();
      double ss = 0.0;
      long n = 0;
      for (const DofSeries& d : series_[static_cast<size_t>(j)]) {
        for (size_t k = 0; k < d.t.size(); ++k) {
          double x[2] = {sub.s_start + d.lambda * sub.options.alpha_z * d.t[k], d.y[k]}, xd[2];
          rdmp_kernel::Derivatives(sub, &d.map, d.lambda, p, x, xd, phi.data());
          ss += (d.yd[k] - xd[1]) * (d.yd[k] - xd[1]);
          ++n;
        }
      }
      out.push_back(std::sqrt(ss / std::max(1L, n)));
    }
    return out;
  }

 private:
  ceres_fit::RdmpDofProblem DofProblem(int j, std::shared_ptr<NonFiniteLog> log) const {
    ceres_fit::RdmpDofProblem pb;
    pb.sub = subs_[static_cast<size_t>(j)];
    pb.basis = bp_;
    pb.series = series_[static_cast<size_t>(j)];
    pb.dof_name = model_->dof_names[static_cast<size_t>(j)];
    pb.total_dofs = D_;
    pb.log = std::move(log);
    return pb;
  }

  void AddDofBlocks(const Stage& st, int j, double* u, double* ell, ProblemSlot* slot) {
    ceres_fit::RdmpDofProblem pb = DofProblem(j, log_);
    double* wf = wf_[static_cast<size_t>(j)].data();
    double* wr = wr_[static_cast<size_t>(j)].data();
    const bool basis_free = st.centres || st.widths;
    const double wscale = std::sqrt(o_.regularisation / (static_cast<double>(N_) * D_)) * model_->duration;
    auto prior = [&](double* w) {
      if (o_.regularisation > 0.0)
        slot->AddPrior(new PriorCost(wscale, std::vector<double>(static_cast<size_t>(N_), 0.0)), w);
    };
    if (st.objective == Stage::Objective::kTarget) {
      // One block per part; a part whose parameters are all constant is left out.
      for (int part = 0; part < (two_terms_ ? 2 : 1); ++part) {
        const bool rev = part == 1;
        const bool w_free = rev ? st.w_rev : st.w_fwd;
        if (!w_free && !basis_free) continue;
        double* w = rev ? wr : wf;
        ceres::CostFunction* cost;
        if (!o_.reference_autodiff) {
          cost = new ceres_fit::RdmpDofCost(ceres_fit::RdmpDofCost::Kind::kTarget, pb, false, o_.max_step, rev);
        } else {
          auto* f = new ceres_fit::RdmpTargetFunctor(pb, rev);
          cost = MakeAutoDiffCost(f, {N_, N_, N_}, f->num_residuals(), FreeCount(N_, w_free, false, st.centres, st.widths));
        }
        slot->data_blocks.push_back(slot->problem.AddResidualBlock(MaybeCompress(o_, cost), nullptr, std::vector<double*>{w, u, ell}));
        if (w_free) prior(w);
        else slot->problem.SetParameterBlockConstant(w);
      }
      return;
    }
    ceres::CostFunction* cost;
    ceres_fit::BlockLayout layout;
    if (!o_.reference_autodiff) {
      auto* c = new ceres_fit::RdmpDofCost(ceres_fit::RdmpDofCost::Kind::kTrajectory, std::move(pb), st.backward, o_.max_step);
      c->UseJetSensitivities(o_.jet_sensitivities);
      layout = c->layout();
      cost = c;
    } else {
      auto* f = new ceres_fit::RdmpTrajectoryFunctor(std::move(pb), st.backward, o_.max_step);
      layout = f->layout();
      const int active = FreeCount(N_, st.w_fwd, layout.has_rev && st.w_rev, st.centres, st.widths);
      cost = MakeAutoDiffCost(f, std::vector<int>(static_cast<size_t>(layout.num_blocks()), N_), f->num_residuals(), active);
    }
    std::vector<double*> params = {wf};
    if (layout.has_rev) params.push_back(wr);
    params.push_back(u);
    params.push_back(ell);
    slot->data_blocks.push_back(slot->problem.AddResidualBlock(MaybeCompress(o_, cost), nullptr, params));
    if (st.w_fwd) prior(wf);
    else slot->problem.SetParameterBlockConstant(wf);
    if (layout.has_rev) {
      if (st.w_rev) prior(wr);
      else slot->problem.SetParameterBlockConstant(wr);
    }
  }

  const std::vector<Demonstration>& demos_;
  const CeresFitOptions& o_;
  RdmpModel* model_;
  std::shared_ptr<NonFiniteLog> log_;
  int D_ = 0, N_ = 0;
  bool two_terms_ = false;
  BasisParametrisation bp_;
  std::vector<double> u_, ell_, ell_start_;
  std::vector<std::vector<double>> wf_, wr_;
  std::vector<std::shared_ptr<const RdmpModel>> subs_;
  std::vector<std::vector<DofSeries>> series_;
};

double ErrorPct(double data_cost) { return 100.0 * std::sqrt(std::max(0.0, 2.0 * data_cost)); }

/// Combines the stages into the summary. `headline`: indices of the stages
/// of the method's objective (their first initial and last final cost).
void Summarise(const std::vector<StageResult>& results, const std::vector<int>& headline, CeresFitSummary* s) {
  s->stages.clear();
  s->iterations = 0;
  s->termination_type = ceres::CONVERGENCE;
  std::string msg;
  for (const auto& r : results) {
    s->stages.push_back(r.summary);
    s->iterations += r.summary.iterations;
    if (r.summary.termination_type == ceres::FAILURE || r.summary.termination_type == ceres::USER_FAILURE) {
      s->termination_type = ceres::NO_CONVERGENCE;  // an earlier stage's model is kept
      if (msg.empty()) msg = r.summary.name + " failed: " + r.summary.message + "; the model of the previous stage is kept";
    } else if (r.summary.termination_type == ceres::NO_CONVERGENCE) {
      s->termination_type = ceres::NO_CONVERGENCE;
      if (msg.empty()) msg = r.summary.name + ": " + r.summary.message;
    }
  }
  if (!headline.empty()) {
    const StageResult& a = results[static_cast<size_t>(headline.front())];
    const StageResult& b = results[static_cast<size_t>(headline.back())];
    s->initial_cost = a.summary.initial_cost;
    s->final_cost = b.summary.final_cost;
    s->initial_error_pct = ErrorPct(a.initial_data_cost);
    s->final_error_pct = ErrorPct(b.final_data_cost);
  }
  s->converged = s->termination_type == ceres::CONVERGENCE;
  s->usable = true;
  s->message = msg.empty() ? results.back().summary.message : msg;
}

void CheckDemos(const std::vector<Demonstration>& demos, int dofs) {
  if (demos.empty()) throw InputError("no demonstration to fit");
  for (const Demonstration& d : demos) {
    ValidateDemonstration(d, 5);
    if (d.dofs() != dofs)
      throw InputError(d.source + " has " + std::to_string(d.dofs()) + " DOFs; expected " + std::to_string(dofs));
  }
}

void CheckFitOptions(const CeresFitOptions& o) {
  std::string err;
  if (!o.IsValid(&err)) throw InputError("invalid Ceres fit options: " + err);
}

void MarkResult(const CeresFitSummary& s, LearnInfo* info) {
  info->fit = s.ToFitInfo();
  if (!s.converged)
    info->notes.push_back("the Ceres fit (" + ToString(s.method) + ") did not converge: this is the best model so far (" +
                          s.message + ")");
  if (s.step_check_error_pct >= 0.0 && !(s.step_check_error_pct <= kStepCheckRatio * s.final_error_pct)) {
    char buf[400];
    std::snprintf(buf, sizeof buf,
                  "the fit reduced its integrator's error, not the model's: RMS error %.3g%% with the fit's RK4 steps, "
                  "%.3g%% with steps of at most %.3g s; refit with RK4 steps no longer than that (max_step, "
                  "--fit-max-step) and check again",
                  s.final_error_pct, s.step_check_error_pct, s.step_check_max_step);
    info->notes.push_back(buf);
  }
}

void RefineImpl(const std::vector<Demonstration>& demos, FitMethod method, const CeresFitOptions& o, RdmpModel* model,
                CeresFitSummary* summary, bool stacked_ls) {
  const auto t0 = Clock::now();
  CeresFitSummary local;
  CeresFitSummary& s = summary ? *summary : local;
  s = CeresFitSummary{};
  s.method = stacked_ls ? FitMethod::kLeastSquares : method;
  s.free = o.free;
  s.demonstrations = static_cast<int>(demos.size());
  s.start = stacked_ls ? "zero weights" : (demos.size() > 1 ? "ls (stacked targets)" : ToString(model->options.regression.method));
  s.objective = (method == FitMethod::kCeresTrajectory && !stacked_ls) ? "trajectory" : "target";
  try {
    CheckFitOptions(o);
    if (!stacked_ls && !IsCeresMethod(method))
      throw InputError("RefineRdmp: method '" + ToString(method) + "' is not a Ceres method (ceres-target, ceres-trajectory)");
    model->Validate();
    CheckDemos(demos, model->dofs());
    RdmpFitter fitter(demos, o, model);
    std::vector<StageResult> results;
    std::vector<int> headline;
    const bool two = fitter.two_terms();
    if (stacked_ls) {
      Stage st{Stage::Objective::kTarget, true, two, false, false, false, "target (22): weights (linear least squares)"};
      results.push_back(fitter.Run(st));
      headline.push_back(0);
    } else if (method == FitMethod::kCeresTarget) {
      Stage st{Stage::Objective::kTarget, o.free.weights, two && o.free.weights, o.free.centres, o.free.widths, false,
               "target (22): " + ToString(o.free)};
      results.push_back(fitter.Run(st));
      headline.push_back(0);
    } else {
      const bool back = o.fit_backward;
      if (o.free.weights && (o.separable_warm_start || !o.free.basis())) {
        Stage st{Stage::Objective::kTrajectory, true, back && two, false, false, back,
                 std::string("trajectory") + (back ? " forward and backward" : "") + ": weights"};
        results.push_back(fitter.Run(st));
        headline.push_back(static_cast<int>(results.size()) - 1);
      }
      if (o.free.basis()) {
        Stage st{Stage::Objective::kTrajectory, o.free.weights, back && two && o.free.weights, o.free.centres,
                 o.free.widths, back, std::string("trajectory") + (back ? " forward and backward" : "") + ": " + ToString(o.free)};
        results.push_back(fitter.Run(st));
        headline.push_back(static_cast<int>(results.size()) - 1);
        if (two && !back && o.free.weights) {
          // f_rev on the new basis, to its target (22).
          Stage rev{Stage::Objective::kTarget, false, true, false, false, false, "reverse target (22) on the fitted basis: weights"};
          results.push_back(fitter.Run(rev));
        }
      }
    }
    Summarise(results, headline, &s);
    if (s.objective == "trajectory") {
      s.step_check_max_step = fitter.CheckStep();
      const double c = fitter.TrajectoryDataCost(o.fit_backward, s.step_check_max_step);
      s.step_check_error_pct = std::isfinite(c) ? ErrorPct(c) : INFINITY;  // a finer rollout that diverges is noted
    }
    model->info.residual_rms = fitter.ForwardTargetRms();
  } catch (const NumericalError& e) {
    s.termination_type = ceres::FAILURE;
    s.message = e.what();
    s.usable = false;
    s.converged = false;
    s.time_seconds = Seconds(t0);
    throw;
  }
  s.time_seconds = Seconds(t0);
  MarkResult(s, &model->info);
  model->Validate();
}

}  // namespace

void RefineRdmp(const std::vector<Demonstration>& demos, FitMethod method, const CeresFitOptions& fit_options,
                RdmpModel* model, CeresFitSummary* summary) {
  if (!model) throw std::invalid_argument("RefineRdmp: model is null");
  RefineImpl(demos, method, fit_options, model, summary, false);
}

RdmpModel FitRdmp(const Demonstration& demo, const RdmpOptions& options, FitMethod method,
                  const CeresFitOptions& fit_options, CeresFitSummary* summary) {
  CheckFitOptions(fit_options);
  RdmpOptions o = options;
  if (method == FitMethod::kLwr) o.regression.method = RegressionMethod::kLwr;
  if (method == FitMethod::kLeastSquares) o.regression.method = RegressionMethod::kLeastSquares;
  const auto t0 = Clock::now();
  RdmpModel model = LearnRdmp(demo, o);
  if (!IsCeresMethod(method)) {
    CeresFitSummary local;
    CeresFitSummary& s = summary ? *summary : local;
    s = CeresFitSummary{};
    s.method = method;
    s.start = ToString(method);
    s.objective = "";
    s.demonstrations = 1;
    s.termination_type = ceres::CONVERGENCE;
    s.converged = s.usable = true;
    s.message = "closed-form regression on the velocity target (22); Ceres not used";
    s.time_seconds = Seconds(t0);
    model.info.fit = FitInfo{};
    model.info.fit.method = ToString(method);
    model.info.fit.time_seconds = s.time_seconds;
    return model;
  }
  RefineImpl({demo}, method, fit_options, &model, summary, false);
  if (summary) summary->time_seconds = Seconds(t0);
  model.info.fit.time_seconds = Seconds(t0);
  return model;
}

RdmpModel FitRdmpToDemonstrations(const std::vector<Demonstration>& demos, const RdmpOptions& options,
                                  FitMethod method, const CeresFitOptions& fit_options, CeresFitSummary* summary) {
  CheckFitOptions(fit_options);
  if (demos.empty()) throw InputError("no demonstration to fit");
  if (method == FitMethod::kLwr)
    throw InputError("--fit lwr cannot fit several demonstrations (it is local to one target); use ls, ceres-target or "
                     "ceres-trajectory");
  CheckDemos(demos, demos.front().dofs());
  std::string err;
  if (!options.IsValid(&err)) throw InputError("invalid options: " + err);
  const auto t0 = Clock::now();
  const int D = demos.front().dofs();
  double T = 0.0;
  int min_samples = demos.front().samples();
  for (const auto& d : demos) {
    T += d.duration() / static_cast<double>(demos.size());
    min_samples = std::min(min_samples, d.samples());
  }
  // The model frame: mean start, goal, range and duration. LearnRdmp resolves
  // the options on the first demonstration; the frame replaces its own.
  RdmpOptions o = options;
  if (o.basis_count == 0) o.basis_count = DefaultBasisCount(T, min_samples);
  const double s_end = std::atanh(1.0 - o.epsilon);
  if (o.alpha_z == 0.0) o.alpha_z = 2.0 * s_end / T;
  if (o.alpha_y == 0.0) o.alpha_y = o.alpha_y_times_duration / T;
  o.regression.method = RegressionMethod::kLeastSquares;
  RdmpModel model = LearnRdmp(demos.front(), o);
  model.duration = T;
  const int N = model.options.basis_count;
  Eigen::VectorXd centres(N);
  for (int i = 0; i < N; ++i) {
    const double ti = N > 1 ? T * i / (N - 1) : 0.5 * T;
    centres(i) = std::tanh(model.s_start + model.options.alpha_z * ti);
  }
  model.basis = GaussianBasis::FromCentres(centres);
  for (int j = 0; j < D; ++j) {
    double y0 = 0.0, g = 0.0, range = 0.0;
    for (const auto& d : demos) {
      y0 += d.y(0, j) / static_cast<double>(demos.size());
      g += d.y(d.samples() - 1, j) / static_cast<double>(demos.size());
      range += (d.y.col(j).maxCoeff() - d.y.col(j).minCoeff()) / static_cast<double>(demos.size());
    }
    model.amplitude[static_cast<size_t>(j)] =
        MakeDofAmplitude(y0, g, range, o.amplitude, model.dof_names[static_cast<size_t>(j)]);
  }
  model.w_fwd.setZero();
  model.w_rev.setZero();
  model.info = LearnInfo{};
  model.info.regression = "ls";
  for (const auto& d : demos) {
    model.info.source += (model.info.source.empty() ? "" : "; ") + d.source;
    model.info.samples += d.samples();
  }
  model.info.notes.push_back("one model for " + std::to_string(demos.size()) +
                             " demonstrations: frame = their mean start, goal, range and duration; each is "
                             "reproduced from its own start to its own goal at lambda = T / T_i");
  CeresFitSummary ls_summary;
  CeresFitOptions ls_options = fit_options;
  ls_options.free = FreeParameters{true, false, false};
  RefineImpl(demos, FitMethod::kCeresTarget, ls_options, &model, &ls_summary, true);
  for (const auto& d : demos) {
    std::vector<std::string> notes;
    LearningVelocities(d, o.velocities, &notes, o.smoothing);
    for (const auto& n : notes) model.info.notes.push_back(d.source + ": " + n);
  }
  if (!IsCeresMethod(method)) {
    if (summary) {
      *summary = ls_summary;
      summary->time_seconds = Seconds(t0);
    }
    model.info.fit.time_seconds = Seconds(t0);
    return model;
  }
  RefineImpl(demos, method, fit_options, &model, summary, false);
  if (summary) {
    summary->stages.insert(summary->stages.begin(), ls_summary.stages.begin(), ls_summary.stages.end());
    summary->iterations += ls_summary.iterations;
    summary->time_seconds = Seconds(t0);
    model.info.fit = summary->ToFitInfo();
  }
  model.info.fit.time_seconds = Seconds(t0);
  return model;
}

// ---------------------------------------------------------------------------
// Classic DMP
// ---------------------------------------------------------------------------

DmpModel FitDmp(const Demonstration& demo, const DmpOptions& options, FitMethod method,
                const CeresFitOptions& fit_options, CeresFitSummary* summary) {
  CheckFitOptions(fit_options);
  if (method == FitMethod::kCeresTrajectory)
    throw InputError("--fit ceres-trajectory is implemented for the reversible DMP (--model rdmp) only: the classic DMP "
                     "has no scalar-templated right-hand side to differentiate; use ceres-target");
  DmpOptions o = options;
  if (method == FitMethod::kLwr) o.regression.method = RegressionMethod::kLwr;
  if (method == FitMethod::kLeastSquares) o.regression.method = RegressionMethod::kLeastSquares;
  const auto t0 = Clock::now();
  DmpModel model = LearnDmp(demo, o);
  CeresFitSummary local;
  CeresFitSummary& s = summary ? *summary : local;
  s = CeresFitSummary{};
  s.method = method;
  s.demonstrations = 1;
  if (!IsCeresMethod(method)) {
    s.start = ToString(method);
    s.termination_type = ceres::CONVERGENCE;
    s.converged = s.usable = true;
    s.message = "closed-form regression on the target (5); Ceres not used";
    s.time_seconds = Seconds(t0);
    model.info.fit = FitInfo{};
    model.info.fit.method = ToString(method);
    model.info.fit.time_seconds = s.time_seconds;
    return model;
  }
  s.start = ToString(o.regression.method);
  s.objective = "target";
  s.free = fit_options.free;
  const CeresFitOptions& fo = fit_options;
  const int K = demo.samples(), D = demo.dofs(), N = model.basis.size();
  const double tau = model.duration;
  auto log = std::make_shared<NonFiniteLog>();
  try {
    // The target (5) from the model itself: DmpSystem with zero weights
    // gives the spring-damper part of dv/dt; f_target = tau (tau ydd - that).
    std::vector<std::string> notes;
    const Eigen::MatrixXd yd = LearningVelocities(demo, o.velocities, &notes, o.smoothing);
    const Eigen::MatrixXd ydd = SmoothedDerivative(demo.t, yd, o.smoothing);
    DmpModel zero = model;
    zero.w.setZero();
    DmpSystem sys(zero);
    Eigen::VectorXd x(1 + 2 * D), xdot(1 + 2 * D);
    std::vector<std::vector<double>> target(static_cast<size_t>(D), std::vector<double>(static_cast<size_t>(K)));
    std::vector<double> phase(static_cast<size_t>(K));
    for (int k = 0; k < K; ++k) {
      phase[static_cast<size_t>(k)] = std::exp(-model.alpha_x * (demo.t(k) - demo.t(0)) / tau);
      x(0) = phase[static_cast<size_t>(k)];
      x.segment(1, D) = demo.y.row(k).transpose();
      x.tail(D) = tau * yd.row(k).transpose();
      sys.Derivatives(0.0, x, xdot);
      for (int j = 0; j < D; ++j) target[static_cast<size_t>(j)][static_cast<size_t>(k)] = tau * (tau * ydd(k, j) - xdot(1 + D + j));
    }
    BasisParametrisation bp = ceres_fit::DmpBasisParametrisation(model);
    std::vector<double> u, ell;
    bp.FromBasis(model.basis, &u, &ell);
    const std::vector<double> ell_start = ell;
    std::vector<std::vector<double>> w(static_cast<size_t>(D), std::vector<double>(static_cast<size_t>(N)));
    for (int j = 0; j < D; ++j)
      for (int i = 0; i < N; ++i) w[static_cast<size_t>(j)][static_cast<size_t>(i)] = model.w(j, i);
    const bool joint = fo.free.basis();
    const std::string name = "target (5): " + ToString(fo.free) + " (" + (joint ? "joint problem" : std::to_string(D) + " separable problems") + ")";
    StageResult r = RunStage(name, joint ? 1 : D, fo, log.get(), [&](int i, ProblemSlot* slot) {
      double* up = u.data();
      double* lp = ell.data();
      if (!joint) {
        slot->private_blocks = {u, ell};
        up = slot->private_blocks[0].data();
        lp = slot->private_blocks[1].data();
        slot->label = "DOF '" + model.dof_names[static_cast<size_t>(i)] + "'";
      }
      for (int j = joint ? 0 : i; j < (joint ? D : i + 1); ++j) {
        auto* f = new ceres_fit::DmpTargetFunctor(bp, phase, target[static_cast<size_t>(j)],
                                                  model.amplitude[static_cast<size_t>(j)].amplitude, DofRange(demo, j), D,
                                                  model.dof_names[static_cast<size_t>(j)], demo.source, log);
        const int active = FreeCount(N, fo.free.weights, false, fo.free.centres, fo.free.widths);
        double* wj = w[static_cast<size_t>(j)].data();
        slot->data_blocks.push_back(slot->problem.AddResidualBlock(
            MaybeCompress(fo, MakeAutoDiffCost(f, {N, N, N}, f->num_residuals(), active)), nullptr,
            std::vector<double*>{wj, up, lp}));
        if (fo.free.weights && fo.regularisation > 0.0)
          slot->AddPrior(
              new PriorCost(std::sqrt(fo.regularisation / (static_cast<double>(N) * D)), std::vector<double>(static_cast<size_t>(N), 0.0)),
              wj);
        if (!fo.free.weights) slot->problem.SetParameterBlockConstant(wj);
      }
      if (fo.free.widths && fo.width_regularisation > 0.0)
        slot->AddPrior(new PriorCost(std::sqrt(fo.width_regularisation / N), ell_start), lp);
      if (!fo.free.centres) slot->problem.SetParameterBlockConstant(up);
      if (!fo.free.widths) slot->problem.SetParameterBlockConstant(lp);
    });
    if (log->IsSet()) throw NumericalError(log->message());
    for (int j = 0; j < D; ++j)
      for (int i = 0; i < N; ++i) model.w(j, i) = w[static_cast<size_t>(j)][static_cast<size_t>(i)];
    if (joint) model.basis = bp.ToBasis(u.data(), ell.data());
    Summarise({r}, {0}, &s);
    // LearnInfo::residual_rms in the target's units.
    Eigen::VectorXd phi(N);
    model.info.residual_rms.clear();
    for (int j = 0; j < D; ++j) {
      double ss = 0.0;
      for (int k = 0; k < K; ++k) {
        model.basis.Evaluate(phase[static_cast<size_t>(k)], phi);
        const double f = model.w.row(j).dot(phi) * phase[static_cast<size_t>(k)] * model.amplitude[static_cast<size_t>(j)].amplitude;
        ss += std::pow(target[static_cast<size_t>(j)][static_cast<size_t>(k)] - f, 2);
      }
      model.info.residual_rms.push_back(std::sqrt(ss / K));
    }
  } catch (const NumericalError& e) {
    s.termination_type = ceres::FAILURE;
    s.message = e.what();
    s.usable = s.converged = false;
    s.time_seconds = Seconds(t0);
    throw;
  }
  s.time_seconds = Seconds(t0);
  MarkResult(s, &model.info);
  model.info.fit.time_seconds = s.time_seconds;
  model.Validate();
  return model;
}

}  // namespace revdmp
