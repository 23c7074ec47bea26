// revdmp.learn: every model and fit method of `revdmp learn`, the options
// named as the CLI's flags without the dashes (--alpha-y-T -> alpha_y_T).
// The mapping mirrors cli/cli.cpp's ModelFlags::Learn and fit_flags.cpp.
#include <cmath>
#include <set>

#include "bindings.hpp"
#include "revdmp/error.hpp"
#include "revdmp/solvers/ceres_fit.hpp"

namespace revdmp::python {

namespace {

template <typename E>
E ParseChoice(const std::string& name, const OptionValue& v, std::initializer_list<E> all) {
  const std::string s = AsString(name, v);
  E e{};
  if (FromString(s, &e)) return e;
  std::string valid;
  for (E x : all) valid += (valid.empty() ? "" : ", ") + ToString(x);
  throw InputError(name + ": unknown value '" + s + "' (valid: " + valid + ")");
}

const std::vector<std::string>& CommonOptions() {
  static const std::vector<std::string> v = {"ridge", "amplitude", "degenerate_threshold", "min_scale", "velocities", "smooth"};
  return v;
}
const std::vector<std::string>& RdmpOnly() {
  static const std::vector<std::string> v = {"alpha_y", "alpha_y_T", "alpha_z", "epsilon", "gating_m", "gating_support",
                                             "forcing_terms", "stabilisation", "lde_form", "speed_scaling"};
  return v;
}
const std::vector<std::string>& DmpOnly() {
  static const std::vector<std::string> v = {"alpha_y", "beta_y", "x_end", "forcing_after_T"};
  return v;
}
const std::vector<std::string>& CeresOnly() {
  static const std::vector<std::string> v = {"fit_start", "fit_free", "fit_iterations", "fit_time_limit",
                                             "fit_function_tolerance", "fit_gradient_tolerance", "fit_parameter_tolerance",
                                             "fit_stall_tolerance", "fit_stall_window", "fit_regularisation",
                                             "fit_width_regularisation", "fit_max_step", "fit_backward",
                                             "fit_linear_solver", "threads"};
  return v;
}

std::string Join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ", ") + x;
  return s;
}

CeresFitOptions CeresOptions(const OptionMap& opts, FitMethod method, RegressionMethod* start) {
  CeresFitOptions r;
  *start = method == FitMethod::kLwr ? RegressionMethod::kLwr : RegressionMethod::kLeastSquares;
  for (const auto& [name, v] : opts) {
    if (std::find(CeresOnly().begin(), CeresOnly().end(), name) == CeresOnly().end()) continue;
    if (!IsCeresMethod(method))
      throw InputError(name + " applies to the Ceres methods only (fit=\"ceres-target\" or \"ceres-trajectory\"), not to fit=\"" +
                       ToString(method) + "\"");
    if (name == "fit_start") {
      const std::string s = AsString(name, v);
      if (!FromString(s, start)) throw InputError("fit_start: unknown value '" + s + "' (valid: ls, lwr)");
    } else if (name == "fit_free") {
      const std::string s = AsString(name, v);
      if (!FromString(s, &r.free)) throw InputError("fit_free: '" + s + "' is not a comma-separated subset of weights,centres,widths");
    } else if (name == "fit_iterations") {
      r.max_num_iterations = static_cast<int>(AsInt(name, v));
    } else if (name == "fit_time_limit") {
      r.max_solver_time_in_seconds = AsDouble(name, v);
    } else if (name == "fit_function_tolerance") {
      r.function_tolerance = AsDouble(name, v);
    } else if (name == "fit_gradient_tolerance") {
      r.gradient_tolerance = AsDouble(name, v);
    } else if (name == "fit_parameter_tolerance") {
      r.parameter_tolerance = AsDouble(name, v);
    } else if (name == "fit_stall_tolerance") {
      r.stall_tolerance = AsDouble(name, v);
    } else if (name == "fit_stall_window") {
      r.stall_window = static_cast<int>(AsInt(name, v));
    } else if (name == "fit_regularisation") {
      r.regularisation = AsDouble(name, v);
    } else if (name == "fit_width_regularisation") {
      r.width_regularisation = AsDouble(name, v);
    } else if (name == "fit_max_step") {
      r.max_step = AsDouble(name, v);
    } else if (name == "fit_backward") {
      r.fit_backward = AsBool(name, v);
    } else if (name == "fit_linear_solver") {
      const std::string s = AsString(name, v);
      if (!ceres::StringToLinearSolverType(s, &r.linear_solver_type) ||
          (r.linear_solver_type != ceres::DENSE_QR && r.linear_solver_type != ceres::DENSE_NORMAL_CHOLESKY &&
           r.linear_solver_type != ceres::SPARSE_NORMAL_CHOLESKY && r.linear_solver_type != ceres::CGNR))
        throw InputError("fit_linear_solver: unknown value '" + s +
                         "' (valid: DENSE_QR, DENSE_NORMAL_CHOLESKY, SPARSE_NORMAL_CHOLESKY, CGNR)");
    } else if (name == "threads") {
      r.num_threads = static_cast<int>(AsInt(name, v));
    }
  }
  std::string err;
  if (IsCeresMethod(method) && !r.IsValid(&err)) throw InputError("fit options: " + err);
  return r;
}

}  // namespace

/// Learns like `revdmp learn` (ModelFlags::Learn). Throws InputError naming
/// an unknown option and the valid ones.
Primitive LearnPrimitive(const std::vector<Demonstration>& demos, const std::string& model, int basis,
                         const std::string& fit, const OptionMap& opts, CeresFitSummary* summary) {
  ModelKind kind;
  if (!FromString(model, &kind)) throw InputError("model: unknown value '" + model + "' (valid: rdmp, dmp)");
  FitMethod method;
  if (!FromString(fit, &method)) throw InputError("fit: unknown value '" + fit + "' (valid: " + ValidFitMethods() + ")");
  const auto& own = kind == ModelKind::kRdmp ? RdmpOnly() : DmpOnly();
  for (const auto& [name, v] : opts) {
    const auto in = [&](const std::vector<std::string>& l) { return std::find(l.begin(), l.end(), name) != l.end(); };
    if (in(CommonOptions()) || in(own) || in(CeresOnly())) continue;
    if (in(kind == ModelKind::kRdmp ? DmpOnly() : RdmpOnly()))
      throw InputError("option '" + name + "' applies to model=\"" + std::string(kind == ModelKind::kRdmp ? "dmp" : "rdmp") +
                       "\", not to model=\"" + model + "\"");
    throw InputError("unknown option '" + name + "' for model=\"" + model + "\" (valid: " + Join(CommonOptions()) + ", " +
                     Join(own) + "; with a Ceres fit: " + Join(CeresOnly()) + ")");
  }
  if (basis < 0) throw InputError("basis = " + std::to_string(basis) + " must be >= 0 (0 = default)");
  RegressionMethod start;
  const CeresFitOptions fit_options = CeresOptions(opts, method, &start);
  const auto get = [&](const char* name) -> const OptionValue* {
    auto it = opts.find(name);
    return it == opts.end() ? nullptr : &it->second;
  };
  AmplitudeOptions amp;
  if (auto* v = get("amplitude")) amp.mode = ParseChoice("amplitude", *v, {AmplitudeMode::kRange, AmplitudeMode::kDisplacement});
  if (auto* v = get("degenerate_threshold")) amp.degenerate_threshold = AsDouble("degenerate_threshold", *v);
  if (auto* v = get("min_scale")) amp.min_scale = AsDouble("min_scale", *v);
  RegressionOptions reg;
  reg.method = start;
  if (auto* v = get("ridge")) reg.ridge = AsDouble("ridge", *v);
  VelocitySource vel = VelocitySource::kAuto;
  if (auto* v = get("velocities"))
    vel = ParseChoice("velocities", *v, {VelocitySource::kAuto, VelocitySource::kSupplied, VelocitySource::kFiniteDifference});
  int smoothing = 0;
  if (auto* v = get("smooth")) {
    const long long s = AsInt("smooth", *v);
    if (s < 0 || s > 1000) throw InputError("smooth = " + std::to_string(s) + " must be in [0, 1000]");
    smoothing = static_cast<int>(s);
  }
  if (demos.empty()) throw InputError("no demonstration given");
  Primitive p;
  if (kind == ModelKind::kRdmp) {
    RdmpOptions o;
    o.velocities = vel;
    o.smoothing = smoothing;
    o.basis_count = basis;
    if (auto* v = get("alpha_y")) o.alpha_y = AsDouble("alpha_y", *v);
    if (auto* v = get("alpha_y_T")) o.alpha_y_times_duration = AsDouble("alpha_y_T", *v);
    if (auto* v = get("alpha_z")) o.alpha_z = AsDouble("alpha_z", *v);
    if (auto* v = get("epsilon")) o.epsilon = AsDouble("epsilon", *v);
    if (auto* v = get("gating_m")) o.gating_m = AsDouble("gating_m", *v);
    if (auto* v = get("speed_scaling")) o.speed_scales_forcing = AsBool("speed_scaling", *v);
    if (auto* v = get("gating_support"))
      o.gating_support = ParseChoice("gating_support", *v, {GatingSupport::kPhaseEnd, GatingSupport::kAsymptotic});
    if (auto* v = get("forcing_terms")) o.forcing_terms = ParseChoice("forcing_terms", *v, {ForcingTerms::kSingle, ForcingTerms::kTwo});
    if (auto* v = get("stabilisation"))
      o.stabilisation = ParseChoice("stabilisation", *v, {Stabilisation::kStabilised, Stabilisation::kRaw});
    if (auto* v = get("lde_form")) o.lde_form = ParseChoice("lde_form", *v, {LdeForm::kNormalised, LdeForm::kPrinted});
    o.amplitude = amp;
    o.regression = reg;
    if (demos.size() > 1) p.model = FitRdmpToDemonstrations(demos, o, method, fit_options, summary);
    else p.model = FitRdmp(demos.front(), o, method, fit_options, summary);
  } else {
    DmpOptions o;
    o.velocities = vel;
    o.smoothing = smoothing;
    o.basis_count = basis;
    if (auto* v = get("alpha_y")) {
      const double a = AsDouble("alpha_y", *v);
      if (a > 0.0) o.alpha_y = a;
    }
    if (auto* v = get("beta_y")) o.beta_y = AsDouble("beta_y", *v);
    if (auto* v = get("x_end")) o.x_end = AsDouble("x_end", *v);
    if (auto* v = get("forcing_after_T")) o.forcing_ends_at_T = !AsBool("forcing_after_T", *v);
    o.amplitude = amp;
    o.regression = reg;
    if (demos.size() > 1) throw InputError("several demonstrations are fitted by the reversible DMP only (model=\"rdmp\")");
    p.model = FitDmp(demos.front(), o, method, fit_options, summary);
  }
  return p;
}

void BindLearn(py::module_& m) {
  m.def("_learn", [](py::handle demos_in, const std::string& model, py::object basis, const std::string& fit, py::kwargs kwargs) {
          std::vector<std::string> notes;
          const std::vector<Demonstration> demos = DemosOf(demos_in, &notes);
          const OptionMap opts = ToOptions(kwargs);
          int n = 0;
          if (!basis.is_none()) {
            // any integer (Python's or numpy's, via operator.index), not a bool or a float
            if (PyBool_Check(basis.ptr()) || !PyIndex_Check(basis.ptr())) throw InputError("basis: an int (number of basis functions)");
            const long long b = py::reinterpret_steal<py::int_>(PyNumber_Index(basis.ptr())).cast<long long>();
            if (b < 1 || b > 100000) throw InputError("basis = " + std::to_string(b) + " must be >= 1 (None = default)");
            n = static_cast<int>(b);
          }
          auto p = std::make_shared<Primitive>();
          CeresFitSummary summary;
          {
            py::gil_scoped_release release;
            *p = LearnPrimitive(demos, model, n, fit, opts, &summary);
          }
          std::visit([&](auto& mm) { mm.info.notes.insert(mm.info.notes.begin(), notes.begin(), notes.end()); }, p->model);
          return p;
        },
        py::arg("demo"), py::arg("model") = "rdmp", py::arg("basis") = py::none(), py::arg("fit") = "ls");
  m.def("_learn_options", [] {
          py::dict d;
          d["common"] = CommonOptions();
          d["rdmp"] = RdmpOnly();
          d["dmp"] = DmpOnly();
          d["ceres"] = CeresOnly();
          return d;
        }, "The option names learn() accepts, per model.");
}

}  // namespace revdmp::python
