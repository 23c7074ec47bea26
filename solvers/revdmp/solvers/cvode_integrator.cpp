// revdmp — CVODE adapter. See cvode_integrator.hpp.
#include "revdmp/solvers/cvode_integrator.hpp"

#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>
#include <sunnonlinsol/sunnonlinsol_fixedpoint.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <type_traits>
#include <utility>

namespace revdmp {

namespace {

// ---------------------------------------------------------------------------
// Formatting helpers.

std::string FormatValue(double v) {
  std::ostringstream os;
  os << v;  // %g-like, 6 significant digits: "-1", "1e-08", "inf", "nan"
  return os.str();
}

std::string FormatTime(double t) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.10g", t);
  return buf;
}

std::string FlagName(int flag) {
  // CVodeGetReturnFlagName returns a malloc'ed string owned by the caller.
  char* name = CVodeGetReturnFlagName(flag);
  if (name == nullptr) return "CVODE flag " + std::to_string(flag);
  std::string result(name);
  std::free(name);
  return result;
}

// Writes "<name> = <value>. Violated constraint: <constraint>" into *error.
bool Violated(std::string* error, const char* name, const std::string& value,
              const std::string& constraint) {
  if (error != nullptr) {
    *error = std::string(name) + " = " + value + ". Violated constraint: " + constraint;
  }
  return false;
}

// ---------------------------------------------------------------------------
// RAII owners of the SUNDIALS objects.

struct ContextDeleter {
  void operator()(std::remove_pointer_t<SUNContext>* ctx) const {
    SUNContext c = ctx;
    SUNContext_Free(&c);
  }
};
struct VectorDeleter {
  void operator()(std::remove_pointer_t<N_Vector>* v) const { N_VDestroy(v); }
};
struct MatrixDeleter {
  void operator()(std::remove_pointer_t<SUNMatrix>* m) const { SUNMatDestroy(m); }
};
struct LinSolDeleter {
  void operator()(std::remove_pointer_t<SUNLinearSolver>* ls) const { SUNLinSolFree(ls); }
};
struct NonlinSolDeleter {
  void operator()(std::remove_pointer_t<SUNNonlinearSolver>* nls) const {
    SUNNonlinSolFree(nls);
  }
};
struct CvodeMemDeleter {
  void operator()(void* mem) const { CVodeFree(&mem); }
};

using ContextPtr = std::unique_ptr<std::remove_pointer_t<SUNContext>, ContextDeleter>;
using VectorPtr = std::unique_ptr<std::remove_pointer_t<N_Vector>, VectorDeleter>;
using MatrixPtr = std::unique_ptr<std::remove_pointer_t<SUNMatrix>, MatrixDeleter>;
using LinSolPtr = std::unique_ptr<std::remove_pointer_t<SUNLinearSolver>, LinSolDeleter>;
using NonlinSolPtr =
    std::unique_ptr<std::remove_pointer_t<SUNNonlinearSolver>, NonlinSolDeleter>;
using CvodeMemPtr = std::unique_ptr<void, CvodeMemDeleter>;

// Throws std::runtime_error for a failed SUNDIALS set-up call (out of memory,
// a bug of this adapter): these are not numerical failures of the problem.
void Check(int flag, const char* call) {
  if (flag < 0) {
    throw std::runtime_error(std::string("CvodeIntegrator: ") + call +
                             " failed: " + FlagName(flag));
  }
}

template <typename T>
T CheckNotNull(T p, const char* call) {
  if (p == nullptr) {
    throw std::runtime_error(std::string("CvodeIntegrator: ") + call + " failed");
  }
  return p;
}

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

}  // namespace

// ---------------------------------------------------------------------------
// Options.

bool CvodeOptions::IsValid(std::string* error) const {
  if (!(rtol > 0)) return Violated(error, "rtol", FormatValue(rtol), "rtol > 0");
  if (!(rtol < 1)) return Violated(error, "rtol", FormatValue(rtol), "rtol < 1");
  if (!(atol >= 0)) return Violated(error, "atol", FormatValue(atol), "atol >= 0");
  if (!std::isfinite(atol)) {
    return Violated(error, "atol", FormatValue(atol), "atol is finite");
  }
  if (!(max_step >= 0)) {
    return Violated(error, "max_step", FormatValue(max_step), "max_step >= 0");
  }
  if (!(initial_step >= 0)) {
    return Violated(error, "initial_step", FormatValue(initial_step), "initial_step >= 0");
  }
  if (!std::isfinite(initial_step)) {
    return Violated(error, "initial_step", FormatValue(initial_step),
                    "initial_step is finite");
  }
  if (max_num_steps <= 0) {
    return Violated(error, "max_num_steps", std::to_string(max_num_steps),
                    "max_num_steps > 0");
  }
  if (max_order < 0) {
    return Violated(error, "max_order", std::to_string(max_order), "max_order >= 0");
  }
  const int method_max_order = method == Method::kBdf ? 5 : 12;
  if (max_order > method_max_order) {
    return Violated(error, "max_order", std::to_string(max_order),
                    "max_order <= " + std::to_string(method_max_order) + " for method " +
                        ToString(method));
  }
  if (max_root_restarts < 0) {
    return Violated(error, "max_root_restarts", std::to_string(max_root_restarts),
                    "max_root_restarts >= 0");
  }
  if (method != Method::kBdf && method != Method::kAdams) {
    return Violated(error, "method", std::to_string(static_cast<int>(method)),
                    "method is kBdf or kAdams");
  }
  return true;
}

std::string CvodeOptions::ToString(Method method) {
  switch (method) {
    case Method::kBdf:
      return "bdf";
    case Method::kAdams:
      return "adams";
  }
  return "unknown";
}

bool CvodeOptions::FromString(const std::string& name, Method* method) {
  std::string lower(name);
  std::transform(lower.begin(), lower.end(), lower.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  Method result;
  if (lower == "bdf") {
    result = Method::kBdf;
  } else if (lower == "adams") {
    result = Method::kAdams;
  } else {
    return false;
  }
  if (method != nullptr) *method = result;
  return true;
}

// ---------------------------------------------------------------------------
// Implementation.

struct CvodeIntegrator::Impl {
  explicit Impl(const CvodeOptions& opts) : options(opts) {
    SUNContext c = nullptr;
    Check(SUNContext_Create(nullptr, &c), "SUNContext_Create");
    ctx.reset(c);
    last_error[0] = '\0';
  }

  const CvodeOptions options;

  // Declaration order = reverse destruction order: the CVODE memory, which
  // references everything else, goes first, the context last.
  ContextPtr ctx;
  VectorPtr y;      // state: initial condition, then CVode's yout
  VectorPtr atol;   // per-component absolute tolerances
  MatrixPtr A;      // BDF: dense Newton matrix
  LinSolPtr ls;     // BDF: dense direct solver
  NonlinSolPtr nls; // Adams: fixed-point iteration
  CvodeMemPtr mem;

  int n = 0;                  // state size the SUNDIALS objects are built for
  OdeSystem* system = nullptr;
  double t = 0.0;             // time of y
  bool ready = false;         // Reset succeeded
  bool failed = false;        // a failure happened; Reset required

  IntegratorStats stats;      // accumulated, kept current after each CVode()
  IntegratorStats base;       // accumulated over finished segments (before ReInit)
  long root_returns = 0;
  long restarts = 0;
  double last_root_time = kNaN;

  // Callback diagnostics (written inside C callbacks: no allocation except
  // for capturing an exception).
  std::exception_ptr pending;
  enum class NonFinite { kNone, kRhs, kJacobian, kRoots };
  NonFinite nonfinite = NonFinite::kNone;
  double nonfinite_t = 0.0;
  long nonfinite_row = 0;
  long nonfinite_col = 0;
  // Once set, every callback returns -1 until the CVode() call returns.
  // Needed because SUNNonlinSol_FixedPoint (Adams) turns an unrecoverable
  // RHS failure into a recoverable convergence failure: CVODE would retry
  // with a smaller step and could succeed. Set on an exception and on a
  // non-finite value CVODE cannot step past.
  bool abort_call = false;
  bool step_underflow = false;   // CVODE warned "t + h = t" in this CVode() call
  bool nonfinite_stuck = false;  // a non-finite value was made unrecoverable
  char last_error[512];

  // --- callbacks -----------------------------------------------------------

  static int Rhs(sunrealtype t, N_Vector y, N_Vector ydot, void* user_data) {
    Impl* self = static_cast<Impl*>(user_data);
    if (self->abort_call) return -1;
    const long n = self->n;
    Eigen::Map<const Eigen::VectorXd> x(N_VGetArrayPointer(y), n);
    Eigen::Map<Eigen::VectorXd> xdot(N_VGetArrayPointer(ydot), n);
    try {
      self->system->Derivatives(t, x, xdot);
    } catch (...) {
      self->pending = std::current_exception();
      self->abort_call = true;
      return -1;  // unrecoverable: CVode() returns CV_RHSFUNC_FAIL
    }
    for (long i = 0; i < n; ++i) {
      if (!std::isfinite(xdot[i])) {
        self->nonfinite = NonFinite::kRhs;
        self->nonfinite_t = t;
        self->nonfinite_row = i;
        return self->RecoverableOrStuck();
      }
    }
    return 0;
  }

  // Return value for a non-finite RHS or Jacobian: recoverable (+1, CVODE
  // retries with a smaller step) unless CVODE has already shrunk the step
  // below round-off of t in this CVode() call ("t + h = t" warning). A value
  // that stays non-finite arbitrarily close to the last accepted time would
  // otherwise make CVODE creep towards that time with no-progress steps
  // until max_num_steps is exhausted.
  int RecoverableOrStuck() {
    if (step_underflow) {
      nonfinite_stuck = true;
      abort_call = true;
      return -1;
    }
    return 1;
  }

  static int Jac(sunrealtype t, N_Vector y, N_Vector /*fy*/, SUNMatrix J, void* user_data,
                 N_Vector, N_Vector, N_Vector) {
    Impl* self = static_cast<Impl*>(user_data);
    if (self->abort_call) return -1;
    const long n = self->n;
    Eigen::Map<const Eigen::VectorXd> x(N_VGetArrayPointer(y), n);
    // SUNDenseMatrix storage is column-major with leading dimension n, like
    // Eigen's default.
    Eigen::Map<Eigen::MatrixXd> jac(SUNDenseMatrix_Data(J), n, n);
    try {
      jac.setZero();
      self->system->Jacobian(t, x, jac);
    } catch (...) {
      self->pending = std::current_exception();
      self->abort_call = true;
      return -1;
    }
    for (long j = 0; j < n; ++j) {
      for (long i = 0; i < n; ++i) {
        if (!std::isfinite(jac(i, j))) {
          self->nonfinite = NonFinite::kJacobian;
          self->nonfinite_t = t;
          self->nonfinite_row = i;
          self->nonfinite_col = j;
          return self->RecoverableOrStuck();
        }
      }
    }
    return 0;
  }

  static int Roots(sunrealtype t, N_Vector y, sunrealtype* gout, void* user_data) {
    Impl* self = static_cast<Impl*>(user_data);
    if (self->abort_call) return -1;
    const long n = self->n;
    const long nr = self->system_num_roots;
    Eigen::Map<const Eigen::VectorXd> x(N_VGetArrayPointer(y), n);
    Eigen::Map<Eigen::VectorXd> g(gout, nr);
    try {
      self->system->Roots(t, x, g);
    } catch (...) {
      self->pending = std::current_exception();
      self->abort_call = true;
      return -1;
    }
    for (long i = 0; i < nr; ++i) {
      if (!std::isfinite(g[i])) {
        self->nonfinite = NonFinite::kRoots;
        self->nonfinite_t = t;
        self->nonfinite_row = i;
        return -1;  // root finding cannot recover: CV_RTFUNC_FAIL
      }
    }
    return 0;
  }

  static void ErrHandler(int error_code, const char* module, const char* function,
                         char* msg, void* user_data) {
    Impl* self = static_cast<Impl*>(user_data);
    if (error_code == CV_WARNING) {  // warnings are not failures
      if (msg != nullptr && std::strstr(msg, "t + h = t") != nullptr) self->step_underflow = true;
      return;
    }
    std::snprintf(self->last_error, sizeof(self->last_error), "%s: %s",
                  function != nullptr ? function : (module != nullptr ? module : "CVODE"),
                  msg != nullptr ? msg : "");
  }

  long system_num_roots = 0;  // root functions registered with CVODE

  // --- helpers -------------------------------------------------------------

  void Release() {
    mem.reset();
    nls.reset();
    ls.reset();
    A.reset();
    atol.reset();
    y.reset();
    n = 0;
    system_num_roots = 0;
  }

  // Builds all SUNDIALS objects for state size n_new with initial (t0, y).
  void Create(int n_new, double t0, const ConstVecRef& x0) {
    Release();
    SUNContext c = ctx.get();
    y.reset(CheckNotNull(N_VNew_Serial(n_new, c), "N_VNew_Serial"));
    atol.reset(CheckNotNull(N_VNew_Serial(n_new, c), "N_VNew_Serial"));
    Eigen::Map<Eigen::VectorXd>(N_VGetArrayPointer(y.get()), n_new) = x0;
    const bool bdf = options.method == CvodeOptions::Method::kBdf;
    mem.reset(CheckNotNull(CVodeCreate(bdf ? CV_BDF : CV_ADAMS, c), "CVodeCreate"));
    void* m = mem.get();
    Check(CVodeSetErrHandlerFn(m, &Impl::ErrHandler, this), "CVodeSetErrHandlerFn");
    Check(CVodeInit(m, &Impl::Rhs, t0, y.get()), "CVodeInit");
    Check(CVodeSetUserData(m, this), "CVodeSetUserData");
    if (bdf) {
      A.reset(CheckNotNull(SUNDenseMatrix(n_new, n_new, c), "SUNDenseMatrix"));
      ls.reset(CheckNotNull(SUNLinSol_Dense(y.get(), A.get(), c), "SUNLinSol_Dense"));
      Check(CVodeSetLinearSolver(m, ls.get(), A.get()), "CVodeSetLinearSolver");
    } else {
      nls.reset(CheckNotNull(SUNNonlinSol_FixedPoint(y.get(), 0, c),
                             "SUNNonlinSol_FixedPoint"));
      Check(CVodeSetNonlinearSolver(m, nls.get()), "CVodeSetNonlinearSolver");
    }
    if (options.max_order > 0) Check(CVodeSetMaxOrd(m, options.max_order), "CVodeSetMaxOrd");
    Check(CVodeSetMaxStep(m, options.max_step), "CVodeSetMaxStep");
    Check(CVodeSetInitStep(m, options.initial_step), "CVodeSetInitStep");
    Check(CVodeSetMaxNumSteps(m, options.max_num_steps), "CVodeSetMaxNumSteps");
    Check(CVodeSetNoInactiveRootWarn(m), "CVodeSetNoInactiveRootWarn");
    n = n_new;
  }

  // Updates `stats` from the accumulated `base` and CVODE's counters of the
  // current segment.
  void RefreshStats() {
    void* m = mem.get();
    long nst = 0, nfe = 0, nfe_ls = 0, nje = 0, netf = 0, nni = 0, nncf = 0;
    sunrealtype hlast = 0.0;
    CVodeGetNumSteps(m, &nst);
    CVodeGetNumRhsEvals(m, &nfe);
    CVodeGetNumErrTestFails(m, &netf);
    CVodeGetNumNonlinSolvIters(m, &nni);
    CVodeGetNumNonlinSolvConvFails(m, &nncf);
    CVodeGetLastStep(m, &hlast);
    if (options.method == CvodeOptions::Method::kBdf) {
      CVodeGetNumJacEvals(m, &nje);
      CVodeGetNumLinRhsEvals(m, &nfe_ls);
    }
    stats = base;
    stats.steps += nst;
    stats.rhs_evaluations += nfe + nfe_ls;
    stats.jacobian_evaluations += nje;
    stats.error_test_failures += netf;
    stats.nonlinear_iterations += nni;
    stats.nonlinear_convergence_failures += nncf;
    stats.root_returns = root_returns;
    stats.restarts = restarts;
    if (nst > 0) stats.last_step = hlast;
  }

  // Restarts the multistep method at (t, y), keeping the statistics.
  void Restart() {
    RefreshStats();
    base = stats;
    Check(CVodeReInit(mem.get(), t, y.get()), "CVodeReInit");
    ++restarts;
    RefreshStats();
  }

  IntegratorStatus Fail(std::string message) {
    failed = true;
    return IntegratorStatus::Failure(std::move(message));
  }

  std::string NonFiniteDescription() const {
    switch (nonfinite) {
      case NonFinite::kNone:
        return {};
      case NonFinite::kRhs:
        return "right-hand side not finite (NaN/inf) at t = " + FormatTime(nonfinite_t) +
               ", component " + std::to_string(nonfinite_row);
      case NonFinite::kJacobian:
        return "Jacobian not finite (NaN/inf) at t = " + FormatTime(nonfinite_t) +
               ", entry (" + std::to_string(nonfinite_row) + ", " +
               std::to_string(nonfinite_col) + ")";
      case NonFinite::kRoots:
        return "root function not finite (NaN/inf) at t = " + FormatTime(nonfinite_t) +
               ", component " + std::to_string(nonfinite_row);
    }
    return {};
  }

  std::string FailureMessage(int flag, double t_reached) const {
    std::string msg = "CVODE failed at t = " + FormatTime(t_reached) + ": " + FlagName(flag);
    const std::string nonfinite_text = NonFiniteDescription();
    if (!nonfinite_text.empty()) {
      msg += ": " + nonfinite_text;
      if (nonfinite_stuck) msg += "; the step size fell below round-off without getting past it";
    }
    if (last_error[0] != '\0') msg += std::string(" (") + last_error + ")";
    switch (flag) {
      case CV_TOO_MUCH_WORK:
        msg += "; max_num_steps = " + std::to_string(options.max_num_steps) +
               " per IntegrateTo call";
        break;
      case CV_TOO_MUCH_ACC:
        msg += "; rtol = " + FormatValue(options.rtol) + ", atol = " +
               FormatValue(options.atol) + " too small for double precision";
        break;
      default:
        break;
    }
    return msg;
  }

  IntegratorStatus IntegrateTo(double t_out, VecRef x) {
    if (!ready) {
      throw std::invalid_argument("CvodeIntegrator::IntegrateTo: call Reset first");
    }
    if (x.size() != n) {
      throw std::invalid_argument("CvodeIntegrator::IntegrateTo: x has the wrong size: expected " +
                                  std::to_string(n) + ", got " + std::to_string(x.size()));
    }
    if (failed) {
      return IntegratorStatus::Failure(
          "CvodeIntegrator: integrator is in a failed state; call Reset");
    }
    if (!std::isfinite(t_out)) {
      throw std::invalid_argument("CvodeIntegrator::IntegrateTo: t_out = " + FormatTime(t_out) +
                                  " is not finite");
    }
    if (t_out < t) {
      throw std::invalid_argument("CvodeIntegrator::IntegrateTo: t_out = " + FormatTime(t_out) +
                                  " is before the current time t = " + FormatTime(t));
    }

    void* m = mem.get();
    const long steps_at_start = stats.steps;
    long root_restarts_this_call = 0;
    while (t < t_out) {
      const long remaining = options.max_num_steps - (stats.steps - steps_at_start);
      if (remaining <= 0) {
        return Fail("CVODE failed at t = " + FormatTime(t) +
                    ": CV_TOO_MUCH_WORK (max_num_steps = " +
                    std::to_string(options.max_num_steps) +
                    " steps per IntegrateTo call taken before reaching t_out = " +
                    FormatTime(t_out) + ")");
      }
      Check(CVodeSetMaxNumSteps(m, remaining), "CVodeSetMaxNumSteps");
      nonfinite = NonFinite::kNone;
      step_underflow = false;
      nonfinite_stuck = false;
      abort_call = false;
      last_error[0] = '\0';
      sunrealtype t_ret = t;
      const int flag = CVode(m, t_out, y.get(), &t_ret, CV_NORMAL);
      RefreshStats();
      if (pending) {
        failed = true;
        std::exception_ptr e = std::move(pending);
        pending = nullptr;
        std::rethrow_exception(e);
      }
      if (flag == CV_ROOT_RETURN) {
        t = t_ret;
        ++root_returns;
        last_root_time = t_ret;
        stats.root_returns = root_returns;
        {
          // A root may mark an inadmissible state (e.g. the raw LDE's escape
          // bound): let the system judge the state at the root itself.
          const Eigen::Map<const Eigen::VectorXd> xr(N_VGetArrayPointer(y.get()), n);
          std::string problem = system->CheckState(t, xr);
          if (!problem.empty()) return Fail(std::move(problem));
        }
        if (++root_restarts_this_call > options.max_root_restarts) {
          return Fail("CVODE stopped at t = " + FormatTime(t) + ": more than max_root_restarts = " +
                      std::to_string(options.max_root_restarts) +
                      " root restarts in one IntegrateTo call (state chattering on a kink?)");
        }
        Restart();
        continue;
      }
      if (flag == CV_TOO_CLOSE) {
        // t_out - t is below CVODE's resolution (~2 ulp of t) at the start of
        // a segment: the state change is below round-off. y is unchanged.
        t = t_out;
        break;
      }
      if (flag < 0) {
        t = t_ret;
        return Fail(FailureMessage(flag, t_ret));
      }
      // CV_SUCCESS: CV_NORMAL returns exactly t_out (interpolated).
      t = t_ret;
    }
    x = Eigen::Map<const Eigen::VectorXd>(N_VGetArrayPointer(y.get()), n);
    std::string problem = system->CheckState(t, x);
    if (!problem.empty()) return Fail(std::move(problem));
    return IntegratorStatus::Ok();
  }

  void Reset(OdeSystem& sys, double t0, const ConstVecRef& x0) {
    ready = false;
    const int n_new = sys.state_size();
    if (n_new <= 0) {
      throw std::invalid_argument("CvodeIntegrator::Reset: state_size() must be positive, got " +
                                  std::to_string(n_new));
    }
    if (x0.size() != n_new) {
      throw std::invalid_argument("CvodeIntegrator::Reset: x0 has the wrong size: expected " +
                                  std::to_string(n_new) + ", got " + std::to_string(x0.size()));
    }
    if (!std::isfinite(t0)) {
      throw std::invalid_argument("CvodeIntegrator::Reset: t0 = " + FormatTime(t0) +
                                  " is not finite");
    }
    for (int i = 0; i < n_new; ++i) {
      if (!std::isfinite(x0[i])) {
        throw std::invalid_argument("CvodeIntegrator::Reset: x0[" + std::to_string(i) +
                                    "] = " + FormatValue(x0[i]) + " is not finite");
      }
    }

    system = &sys;
    pending = nullptr;
    abort_call = false;
    failed = false;
    nonfinite = NonFinite::kNone;
    last_error[0] = '\0';
    base = IntegratorStats{};
    root_returns = 0;
    restarts = 0;
    last_root_time = kNaN;
    t = t0;

    if (!mem || n != n_new) {
      Create(n_new, t0, x0);
    } else {
      Eigen::Map<Eigen::VectorXd>(N_VGetArrayPointer(y.get()), n) = x0;
      Check(CVodeReInit(mem.get(), t0, y.get()), "CVodeReInit");
    }
    void* m = mem.get();

    // Tolerances: atol_i = atol * scale_i.
    Eigen::Map<Eigen::VectorXd> atol_vec(N_VGetArrayPointer(atol.get()), n);
    atol_vec.setOnes();
    sys.StateScale(atol_vec);
    for (int i = 0; i < n; ++i) {
      if (!(std::isfinite(atol_vec[i]) && atol_vec[i] > 0)) {
        throw std::invalid_argument("CvodeIntegrator::Reset: StateScale()[" + std::to_string(i) +
                                    "] = " + FormatValue(atol_vec[i]) +
                                    ". Violated constraint: scale > 0 and finite");
      }
    }
    atol_vec *= options.atol;
    Check(CVodeSVtolerances(m, options.rtol, atol.get()), "CVodeSVtolerances");

    // Root functions (kinks). CVodeRootInit(0) removes a previous system's.
    const int nr = options.stop_at_roots ? std::max(0, sys.num_roots()) : 0;
    if (nr != system_num_roots || nr > 0) {
      Check(CVodeRootInit(m, nr, nr > 0 ? &Impl::Roots : nullptr), "CVodeRootInit");
      system_num_roots = nr;
    }

    if (options.method == CvodeOptions::Method::kBdf) {
      const bool analytic = options.use_analytic_jacobian && sys.HasJacobian();
      Check(CVodeSetJacFn(m, analytic ? &Impl::Jac : nullptr), "CVodeSetJacFn");
    }

    RefreshStats();
    ready = true;
  }
};

// ---------------------------------------------------------------------------
// CvodeIntegrator.

CvodeIntegrator::CvodeIntegrator(CvodeOptions options) {
  std::string error;
  if (!options.IsValid(&error)) {
    throw std::invalid_argument("CvodeOptions: " + error);
  }
  impl_ = std::make_unique<Impl>(options);
}

CvodeIntegrator::~CvodeIntegrator() = default;
CvodeIntegrator::CvodeIntegrator(CvodeIntegrator&&) noexcept = default;
CvodeIntegrator& CvodeIntegrator::operator=(CvodeIntegrator&&) noexcept = default;

CvodeIntegrator::Impl& CvodeIntegrator::impl() {
  if (!impl_) throw std::logic_error("CvodeIntegrator: use of a moved-from integrator");
  return *impl_;
}

const CvodeIntegrator::Impl& CvodeIntegrator::impl() const {
  if (!impl_) throw std::logic_error("CvodeIntegrator: use of a moved-from integrator");
  return *impl_;
}

std::string CvodeIntegrator::name() const {
  return "cvode-" + CvodeOptions::ToString(impl().options.method);
}

void CvodeIntegrator::Reset(OdeSystem& system, double t0, const ConstVecRef& x0) {
  impl().Reset(system, t0, x0);
}

IntegratorStatus CvodeIntegrator::IntegrateTo(double t_out, VecRef x) {
  return impl().IntegrateTo(t_out, x);
}

void CvodeIntegrator::NotifyDiscontinuity() {
  Impl& s = impl();
  if (!s.ready) {
    throw std::invalid_argument("CvodeIntegrator::NotifyDiscontinuity: call Reset first");
  }
  if (s.failed) return;
  s.Restart();
}

double CvodeIntegrator::time() const { return impl().t; }

const IntegratorStats& CvodeIntegrator::stats() const { return impl().stats; }

std::string CvodeIntegrator::StatsReport() const {
  const IntegratorStats& s = impl().stats;
  std::ostringstream os;
  os << name() << ": steps=" << s.steps << " rhs=" << s.rhs_evaluations
     << " jac=" << s.jacobian_evaluations << " err_test_fails=" << s.error_test_failures
     << " nl_iters=" << s.nonlinear_iterations
     << " nl_conv_fails=" << s.nonlinear_convergence_failures
     << " root_returns=" << s.root_returns << " restarts=" << s.restarts
     << " last_step=" << s.last_step;
  return os.str();
}

const CvodeOptions& CvodeIntegrator::options() const { return impl().options; }

double CvodeIntegrator::last_root_time() const { return impl().last_root_time; }

std::string CvodeIntegrator::last_solver_message() const { return impl().last_error; }

// ---------------------------------------------------------------------------

IntegratorStatus IntegrateOutputs(Integrator& integrator, OdeSystem& system, double t0,
                                  const ConstVecRef& x0, const Eigen::VectorXd& t_out,
                                  Eigen::MatrixXd* X) {
  if (X == nullptr) throw std::invalid_argument("IntegrateOutputs: X is null");
  const Eigen::Index num_outputs = t_out.size();
  for (Eigen::Index i = 0; i < num_outputs; ++i) {
    const double previous = i == 0 ? t0 : t_out[i - 1];
    if (!std::isfinite(t_out[i]) || t_out[i] < previous) {
      throw std::invalid_argument(
          "IntegrateOutputs: output times must be finite and non-decreasing from t0 = " +
          FormatTime(t0) + "; t_out[" + std::to_string(i) + "] = " + FormatTime(t_out[i]) +
          (i == 0 ? std::string() : ", t_out[" + std::to_string(i - 1) +
                                        "] = " + FormatTime(previous)));
    }
  }
  integrator.Reset(system, t0, x0);
  const int n = system.state_size();
  X->resize(num_outputs, n);
  Eigen::VectorXd x(n);
  for (Eigen::Index i = 0; i < num_outputs; ++i) {
    IntegratorStatus status = integrator.IntegrateTo(t_out[i], x);
    if (!status.ok) {
      X->bottomRows(num_outputs - i).setConstant(kNaN);
      return IntegratorStatus::Failure("output " + std::to_string(i) + " of " +
                                       std::to_string(num_outputs) + " (t = " +
                                       FormatTime(t_out[i]) + "): " + status.message);
    }
    X->row(i) = x.transpose();
  }
  return IntegratorStatus::Ok();
}

}  // namespace revdmp
