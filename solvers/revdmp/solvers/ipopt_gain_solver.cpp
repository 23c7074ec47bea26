// Ipopt adapter. See ipopt_gain_solver.hpp.
#include "revdmp/solvers/ipopt_gain_solver.hpp"
#include "revdmp/solvers/ipopt_lock.hpp"

#include <IpIpoptApplication.hpp>
#include <IpJournalist.hpp>
#include <IpTNLP.hpp>

#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <sstream>

#include "revdmp/error.hpp"

namespace revdmp::tuning {

bool IpoptGainOptions::IsValid(std::string* error) const {
  auto bad = [&](const char* name, double v, const char* c) {
    if (error) {
      std::ostringstream os;
      os << name << " = " << v << ". Violated constraint: " << c;
      *error = os.str();
    }
    return false;
  };
  if (!(max_iterations > 0)) return bad("max_iterations", max_iterations, "max_iterations > 0");
  if (!(tolerance > 0.0)) return bad("tolerance", tolerance, "tolerance > 0");
  if (!(constraint_tolerance > 0.0)) return bad("constraint_tolerance", constraint_tolerance, "constraint_tolerance > 0");
  if (!(acceptable_tolerance > 0.0)) return bad("acceptable_tolerance", acceptable_tolerance, "acceptable_tolerance > 0");
  if (!(max_seconds > 0.0)) return bad("max_seconds", max_seconds, "max_seconds > 0");
  if (!(print_level >= 0 && print_level <= 12)) return bad("print_level", print_level, "0 <= print_level <= 12");
  if (!(lbfgs_history > 0)) return bad("lbfgs_history", lbfgs_history, "lbfgs_history > 0");
  if (!(derivative_test_tolerance > 0.0))
    return bad("derivative_test_tolerance", derivative_test_tolerance, "derivative_test_tolerance > 0");
  if (!(derivative_test_perturbation > 0.0))
    return bad("derivative_test_perturbation", derivative_test_perturbation, "derivative_test_perturbation > 0");
  return true;
}

namespace {

using Ipopt::Index;
using Ipopt::Number;

// Collects Ipopt's journal output (the derivative checker's report).
class CaptureJournal : public Ipopt::Journal {
 public:
  explicit CaptureJournal(std::string* out) : Ipopt::Journal("revdmp-capture", Ipopt::J_NONE), out_(out) {}

 protected:
  void PrintImpl(Ipopt::EJournalCategory, Ipopt::EJournalLevel, const char* str) override { *out_ += str; }
  void PrintfImpl(Ipopt::EJournalCategory, Ipopt::EJournalLevel, const char* fmt, va_list ap) override {
    char buf[4096];
    std::vsnprintf(buf, sizeof buf, fmt, ap);
    *out_ += buf;
  }
  void FlushBufferImpl() override {}

 private:
  std::string* out_;
};

// The TNLP: states the gain program for Ipopt.
class GainTnlp : public Ipopt::TNLP {
 public:
  GainTnlp(GainProblem& problem, const Eigen::VectorXd& u0) : p_(problem), u0_(u0), x_(problem.num_variables()) {}

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag, IndexStyleEnum& style) override {
    n = p_.num_variables();
    m = p_.num_constraints();
    nnz_jac_g = n * m;  // dense: every constraint depends on every gain
    nnz_h_lag = 0;      // limited-memory Hessian
    style = C_STYLE;
    return true;
  }

  bool get_bounds_info(Index n, Number* x_l, Number* x_u, Index m, Number* g_l, Number* g_u) override {
    for (Index i = 0; i < n; ++i) {
      x_l[i] = p_.lower()(i);
      x_u[i] = p_.upper()(i);
    }
    const double b = p_.limit();
    for (Index i = 0; i < m; ++i) {
      g_l[i] = -b;
      g_u[i] = b;
    }
    return true;
  }

  bool get_starting_point(Index n, bool init_x, Number* x, bool init_z, Number*, Number*, Index, bool init_lambda,
                          Number*) override {
    if (!init_x || init_z || init_lambda) return false;
    for (Index i = 0; i < n; ++i) x[i] = u0_(i);
    return true;
  }

  bool eval_f(Index n, const Number* x, bool, Number& f) override {
    return Guard([&] { f = p_.Evaluate(Point(n, x), false).objective; });
  }
  bool eval_grad_f(Index n, const Number* x, bool, Number* g) override {
    return Guard([&] {
      const Evaluation& e = p_.Evaluate(Point(n, x), true);
      for (Index i = 0; i < n; ++i) g[i] = e.gradient(i);
    });
  }
  bool eval_g(Index n, const Number* x, bool, Index m, Number* g) override {
    return Guard([&] {
      const Evaluation& e = p_.Evaluate(Point(n, x), false);
      const std::vector<int>& sel = p_.selection();
      for (Index i = 0; i < m; ++i) g[i] = e.constraints(sel[static_cast<size_t>(i)]);
    });
  }
  bool eval_jac_g(Index n, const Number* x, bool, Index m, Index, Index* iRow, Index* jCol, Number* values) override {
    if (values == nullptr) {
      Index k = 0;
      for (Index i = 0; i < m; ++i)
        for (Index j = 0; j < n; ++j, ++k) {
          iRow[k] = i;
          jCol[k] = j;
        }
      return true;
    }
    return Guard([&] {
      const Evaluation& e = p_.Evaluate(Point(n, x), true);
      // Row-major m x n, the same order as the structure above.
      const std::vector<int>& sel = p_.selection();
      for (Index i = 0; i < m; ++i) {
        const double* row = e.jacobian.data() + static_cast<size_t>(sel[static_cast<size_t>(i)]) * n;
        std::copy(row, row + n, values + static_cast<size_t>(i) * n);
      }
    });
  }

  bool intermediate_callback(Ipopt::AlgorithmMode, Index iter, Number, Number, Number, Number, Number, Number, Number,
                             Number, Index, const Ipopt::IpoptData*, Ipopt::IpoptCalculatedQuantities*) override {
    iterations_ = iter;
    return !stop_;
  }

  void finalize_solution(Ipopt::SolverReturn status, Index n, const Number* x, const Number*, const Number*, Index,
                         const Number*, const Number*, Number obj, const Ipopt::IpoptData*,
                         Ipopt::IpoptCalculatedQuantities*) override {
    status_ = status;
    final_u_ = Eigen::Map<const Eigen::VectorXd>(x, n);
    final_objective_ = obj;
    finalized_ = true;
  }

  std::exception_ptr error() const { return error_; }
  const std::string& last_numerical_error() const { return numerical_error_; }
  bool finalized() const { return finalized_; }
  Ipopt::SolverReturn status() const { return status_; }
  const Eigen::VectorXd& final_u() const { return final_u_; }
  int iterations() const { return iterations_; }

 private:
  const Eigen::VectorXd& Point(Index n, const Number* x) {
    for (Index i = 0; i < n; ++i) x_(i) = x[i];
    return x_;
  }
  // Runs an evaluation; nothing escapes into Ipopt.
  template <typename F>
  bool Guard(F&& f) {
    if (stop_) return false;
    try {
      f();
      return true;
    } catch (const NumericalError& e) {
      numerical_error_ = e.what();  // Ipopt backtracks from a failed evaluation
      return false;
    } catch (...) {
      error_ = std::current_exception();
      stop_ = true;
      return false;
    }
  }

  GainProblem& p_;
  Eigen::VectorXd u0_, x_;
  bool stop_ = false;
  std::exception_ptr error_;
  std::string numerical_error_;
  bool finalized_ = false;
  Ipopt::SolverReturn status_ = Ipopt::UNASSIGNED;
  Eigen::VectorXd final_u_;
  double final_objective_ = 0.0;
  int iterations_ = 0;
};

SolverStatus MapStatus(Ipopt::ApplicationReturnStatus s) {
  switch (s) {
    case Ipopt::Solve_Succeeded: return SolverStatus::kConverged;
    case Ipopt::Solved_To_Acceptable_Level:
    case Ipopt::Search_Direction_Becomes_Too_Small:
    case Ipopt::Feasible_Point_Found: return SolverStatus::kAcceptable;
    case Ipopt::Infeasible_Problem_Detected: return SolverStatus::kInfeasible;
    case Ipopt::Maximum_Iterations_Exceeded: return SolverStatus::kIterationLimit;
    case Ipopt::Maximum_CpuTime_Exceeded: return SolverStatus::kTimeLimit;
    default: return SolverStatus::kFailure;
  }
}

std::string StatusText(Ipopt::ApplicationReturnStatus s) {
  switch (s) {
    case Ipopt::Solve_Succeeded: return "Solve_Succeeded";
    case Ipopt::Solved_To_Acceptable_Level: return "Solved_To_Acceptable_Level";
    case Ipopt::Infeasible_Problem_Detected: return "Infeasible_Problem_Detected";
    case Ipopt::Search_Direction_Becomes_Too_Small: return "Search_Direction_Becomes_Too_Small";
    case Ipopt::Diverging_Iterates: return "Diverging_Iterates";
    case Ipopt::User_Requested_Stop: return "User_Requested_Stop";
    case Ipopt::Feasible_Point_Found: return "Feasible_Point_Found";
    case Ipopt::Maximum_Iterations_Exceeded: return "Maximum_Iterations_Exceeded";
    case Ipopt::Restoration_Failed: return "Restoration_Failed";
    case Ipopt::Error_In_Step_Computation: return "Error_In_Step_Computation";
    case Ipopt::Maximum_CpuTime_Exceeded: return "Maximum_CpuTime_Exceeded";
    case Ipopt::Not_Enough_Degrees_Of_Freedom: return "Not_Enough_Degrees_Of_Freedom";
    case Ipopt::Invalid_Problem_Definition: return "Invalid_Problem_Definition";
    case Ipopt::Invalid_Option: return "Invalid_Option";
    case Ipopt::Invalid_Number_Detected: return "Invalid_Number_Detected";
    case Ipopt::Unrecoverable_Exception: return "Unrecoverable_Exception";
    case Ipopt::NonIpopt_Exception_Thrown: return "NonIpopt_Exception_Thrown";
    case Ipopt::Insufficient_Memory: return "Insufficient_Memory";
    case Ipopt::Internal_Error: return "Internal_Error";
  }
  return "unknown status " + std::to_string(static_cast<int>(s));
}

// Number of errors in Ipopt's derivative-checker output (-1 if not found).
int DerivativeTestErrors(const std::string& out) {
  if (out.find("No errors detected by derivative checker") != std::string::npos) return 0;
  const std::string key = "Derivative checker detected ";
  const auto pos = out.find(key);
  if (pos == std::string::npos) return -1;
  return std::atoi(out.c_str() + pos + key.size());
}

}  // namespace

SolverRunSummary SolveWithIpopt(GainProblem& problem, const IpoptGainOptions& options, const Eigen::VectorXd& u0) {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("Ipopt options: " + err);
  if (u0.size() != problem.num_variables())
    throw InputError("starting point has " + std::to_string(u0.size()) + " values; expected " +
                     std::to_string(problem.num_variables()));
  SolverRunSummary s;
  s.solver = "ipopt";
  const Stopwatch clock;
  const EvaluationStats before = problem.stats();
  const Eigen::VectorXd start = u0.cwiseMax(problem.lower()).cwiseMin(problem.upper());

  Ipopt::SmartPtr<GainTnlp> nlp = new GainTnlp(problem, start);
  const auto ipopt_lock = LockIpopt();  // released after the application (ipopt_lock.hpp)
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app = new Ipopt::IpoptApplication(options.print_level > 0);
  app->Options()->SetIntegerValue("print_level", options.print_level);
  app->Options()->SetStringValue("sb", "yes");
  app->Options()->SetIntegerValue("max_iter", options.max_iterations);
  app->Options()->SetNumericValue("tol", options.tolerance);
  app->Options()->SetNumericValue("constr_viol_tol", options.constraint_tolerance);
  app->Options()->SetNumericValue("acceptable_tol", options.acceptable_tolerance);
  app->Options()->SetNumericValue("acceptable_constr_viol_tol", options.constraint_tolerance);
  app->Options()->SetNumericValue("max_cpu_time", options.max_seconds);
  app->Options()->SetStringValue("hessian_approximation", "limited-memory");
  app->Options()->SetIntegerValue("limited_memory_max_history", options.lbfgs_history);
  app->Options()->SetStringValue("mu_strategy", "adaptive");
  // Report the solution within the user's bounds (Ipopt relaxes them slightly).
  app->Options()->SetStringValue("honor_original_bounds", "yes");
  app->Options()->SetNumericValue("bound_relax_factor", 1e-10);
  std::string journal_text;
  if (options.derivative_test) {
    app->Options()->SetStringValue("derivative_test", "first-order");
    app->Options()->SetNumericValue("derivative_test_tol", options.derivative_test_tolerance);
    app->Options()->SetNumericValue("derivative_test_perturbation", options.derivative_test_perturbation);
    app->Options()->SetStringValue("derivative_test_print_all", "yes");
  }
  for (const auto& [name, value] : options.extra_options) {
    char* end = nullptr;
    const long iv = std::strtol(value.c_str(), &end, 10);
    bool ok;
    if (!value.empty() && *end == '\0') {
      ok = app->Options()->SetIntegerValue(name, static_cast<Index>(iv)) || app->Options()->SetNumericValue(name, iv);
    } else {
      const double dv = std::strtod(value.c_str(), &end);
      ok = !value.empty() && *end == '\0' ? app->Options()->SetNumericValue(name, dv)
                                          : app->Options()->SetStringValue(name, value);
    }
    if (!ok) {
      s.status = SolverStatus::kFailure;
      s.message = "Ipopt rejected the option " + name + " = " + value;
      return s;
    }
  }
  Ipopt::ApplicationReturnStatus st = app->Initialize();
  if (st != Ipopt::Solve_Succeeded) {
    s.status = SolverStatus::kFailure;
    s.message = "Ipopt initialisation failed: " + StatusText(st);
    return s;
  }
  if (options.derivative_test) {
    Ipopt::SmartPtr<Ipopt::Journal> j = new CaptureJournal(&journal_text);
    j->SetAllPrintLevels(Ipopt::J_WARNING);
    app->Jnlst()->AddJournal(j);
  }
  st = app->OptimizeTNLP(nlp);
  s.wall_seconds = clock.seconds();
  if (nlp->error()) std::rethrow_exception(nlp->error());
  s.status = MapStatus(st);
  s.message = "Ipopt: " + StatusText(st);
  if (!nlp->last_numerical_error().empty() && s.status != SolverStatus::kConverged)
    s.message += " (last failed evaluation: " + nlp->last_numerical_error() + ")";
  s.iterations = nlp->iterations();
  if (options.derivative_test) {
    s.derivative_test_report = journal_text;
    s.derivative_test_errors = DerivativeTestErrors(journal_text);
  }
  s.u = nlp->finalized() && nlp->final_u().size() == start.size() ? nlp->final_u() : start;
  s.u = s.u.cwiseMax(problem.lower()).cwiseMin(problem.upper());
  try {
    const Evaluation& e = problem.Evaluate(s.u, false);
    s.objective = e.objective;
    s.max_violation = std::max(0.0, e.max_ratio / problem.limit() - 1.0);
  } catch (const NumericalError& e) {
    s.status = SolverStatus::kFailure;
    s.message += std::string("; the final point cannot be evaluated: ") + e.what();
  }
  const EvaluationStats& after = problem.stats();
  s.function_evaluations = after.value_evaluations + after.derivative_evaluations - before.value_evaluations -
                           before.derivative_evaluations;
  s.gradient_evaluations = after.derivative_evaluations - before.derivative_evaluations;
  return s;
}

}  // namespace revdmp::tuning
