// revdmp.learn through the model registry (src/revdmp/models/registry.hpp):
// every registered model, its options by the descriptor's names (checked
// there: names, types, bounds), every fit method; the Ceres options of
// `revdmp learn` (fit_flags.hpp) under their flag names without the dashes.
#include <algorithm>
#include <cmath>

#include "bindings.hpp"
#include "revdmp/error.hpp"
#include "revdmp/models/registry.hpp"
#include "revdmp/solvers/ceres_fit.hpp"

namespace revdmp::python {

namespace {

const std::vector<std::string>& CeresOnly() {
  static const std::vector<std::string> v = {"fit_start", "fit_free", "fit_iterations", "fit_time_limit",
                                             "fit_function_tolerance", "fit_gradient_tolerance", "fit_parameter_tolerance",
                                             "fit_stall_tolerance", "fit_stall_window", "fit_regularisation",
                                             "fit_width_regularisation", "fit_max_step", "fit_backward",
                                             "fit_linear_solver", "threads"};
  return v;
}

bool IsFitOption(const std::string& name) {
  return std::find(CeresOnly().begin(), CeresOnly().end(), name) != CeresOnly().end();
}

/// The fit settings from the method and the Ceres options (as FitFlags).
FitSettings Fit(const std::string& fit, const OptionMap& opts) {
  FitSettings f;
  if (!FromString(fit, &f.method)) throw InputError("fit: unknown value '" + fit + "' (valid: " + ValidFitMethods() + ")");
  CeresFitOptions& r = f.ceres;
  for (const auto& [name, v] : opts) {
    if (!IsFitOption(name)) continue;
    if (!IsCeresMethod(f.method))
      throw InputError(name + " applies to the Ceres methods only (fit=\"ceres-target\" or \"ceres-trajectory\"), not to fit=\"" +
                       fit + "\"");
    if (name == "fit_start") {
      const std::string s = AsString(name, v);
      if (!FromString(s, &f.start)) throw InputError("fit_start: unknown value '" + s + "' (valid: ls, lwr)");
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
  if (IsCeresMethod(f.method) && !r.IsValid(&err)) throw InputError("fit options: " + err);
  return f;
}

py::object ToPython(const OptionValue& v) {
  return std::visit([](const auto& x) -> py::object { return py::cast(x); }, v);
}

py::dict Describe(const ModelDescriptor& d) {
  py::dict out;
  out["name"] = d.name;
  out["label"] = d.label;
  out["description"] = d.description;
  out["reversible"] = d.reversible;
  out["multi_demo"] = d.multi_demo;
  py::list fits;
  for (FitMethod m : d.fit_methods) fits.append(ToString(m));
  out["fit_methods"] = fits;
  py::list opts;
  for (const OptionSpec& o : d.options) {
    py::dict s;
    s["name"] = o.name;
    s["type"] = ToString(o.type);
    s["default"] = ToPython(o.default_value);
    s["bounds"] = o.BoundsText();
    s["choices"] = o.choices;
    s["help"] = o.help;
    opts.append(s);
  }
  out["options"] = opts;
  return out;
}

}  // namespace

py::dict OptionsToPython(const Primitive& p) {
  py::dict d;
  const OptionValues values = OptionsOf(p);  // kept: values() refers into it
  for (const auto& [name, v] : values.values()) d[py::str(name)] = ToPython(v);
  return d;
}

void BindLearn(py::module_& m) {
  m.def("_learn", [](py::handle demos_in, const std::string& model, py::object basis, const std::string& fit, py::kwargs kwargs) {
          LearnRequest request;
          request.demos = DemosOf(demos_in, &request.notes);
          const OptionMap opts = ToOptions(kwargs);
          for (const auto& [name, v] : opts)
            if (!IsFitOption(name)) request.options.Set(name, v);
          if (!basis.is_none()) {
            // any integer (Python's or numpy's, via operator.index), not a bool or a float
            if (PyBool_Check(basis.ptr()) || !PyIndex_Check(basis.ptr()))
              throw InputError("basis: an int (number of basis functions)");
            if (request.options.Find("basis_count")) throw InputError("basis and basis_count exclude each other");
            const long long b = py::reinterpret_steal<py::int_>(PyNumber_Index(basis.ptr())).cast<long long>();
            if (b < 1) throw InputError("basis = " + std::to_string(b) + " must be >= 1 (None = default)");
            request.options.Set("basis_count", b);
          }
          const ModelDescriptor& d = FindModel(model);
          if (request.demos.size() > 1 && !d.multi_demo)
            throw InputError("model '" + d.name + "' learns from one demonstration (several: model=\"rdmp\")");
          request.fit = Fit(fit, opts);
          auto p = std::make_shared<Primitive>();
          CeresFitSummary summary;
          {
            py::gil_scoped_release release;
            *p = Learn(d.name, request, &summary);
          }
          return p;
        },
        py::arg("demo"), py::arg("model") = "rdmp", py::arg("basis") = py::none(), py::arg("fit") = "ls");
  m.def("_models", [] {
          py::list out;
          for (const ModelDescriptor* d : RegisteredModels()) out.append(Describe(*d));
          return out;
        }, "The registered models' descriptors.");
  m.def("_fit_options", [] { return CeresOnly(); }, "The Ceres fit options learn() accepts.");
}

}  // namespace revdmp::python
