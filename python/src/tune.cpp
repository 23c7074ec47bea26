// revdmp.tune: the gains of the reversible DMP tuned under velocity (and
// acceleration) limits, as `revdmp tune` (workflow/tuning.hpp's TuneGains; the
// options named as its flags without the dashes).
#include <cmath>

#include "bindings.hpp"
#include "revdmp/error.hpp"
#include "revdmp/models/builtin.hpp"
#include "revdmp/workflow/tuning.hpp"

namespace revdmp::python {

namespace {

template <typename E>
E Choice(const std::string& name, const std::string& s, std::initializer_list<E> all) {
  E e{};
  if (FromString(s, &e)) return e;
  std::string valid;
  for (E x : all) valid += (valid.empty() ? "" : ", ") + ToString(x);
  throw InputError(name + ": unknown value '" + s + "' (valid: " + valid + ")");
}

py::dict Tune(py::handle demo_in, py::handle vmax, py::object amax, const std::string& solver, py::object free,
              py::object goals, py::object bounds, bool reverse, bool allow_slowdown, py::object ipopt_options,
              py::kwargs kwargs) {
  std::vector<std::string> notes;
  const std::vector<Demonstration> demos = DemosOf(demo_in, &notes);
  if (demos.size() != 1) throw InputError("tune: one demonstration");
  const Demonstration& demo = demos.front();
  const long D = demo.dofs();
  TuneOptions o;
  o.solver = Choice("solver", solver, {TuneSolver::kIpopt, TuneSolver::kNloptSlsqp, TuneSolver::kNloptMma, TuneSolver::kNloptCobyla});
  if (py::isinstance<py::str>(free)) {
    o.problem.free = tuning::ParseGainList(free.cast<std::string>());
  } else {
    std::string list;
    for (py::handle g : free) list += (list.empty() ? "" : ",") + py::cast<std::string>(py::str(g));
    o.problem.free = tuning::ParseGainList(list);
  }
  o.problem.v_max = ToVector(vmax, "vmax", D);
  if (!amax.is_none()) o.problem.a_max = ToVector(amax, "amax", D);
  if (!goals.is_none()) {
    auto a = AsFloatArray(goals, "goals");
    if (a.ndim() == 1) a = AsFloatArray(goals.attr("reshape")(1, -1), "goals");
    if (a.ndim() != 2) throw InputError("goals: expected shape (G, D)");
    for (py::ssize_t i = 0; i < a.shape(0); ++i) {
      py::array_t<double> row = py::array_t<double>(a.shape(1), a.data(i, 0));
      o.problem.goals.push_back(ToVector(row, "goal " + std::to_string(i), D));
    }
  }
  if (!bounds.is_none()) {
    for (const auto& [k, v] : bounds.cast<py::dict>()) {
      tuning::Gain g;
      const std::string name = py::cast<std::string>(py::str(k));
      if (!tuning::FromString(name, &g)) throw InputError("bounds: unknown gain '" + name + "' (valid: alpha_z, m, alpha_y, epsilon, lambda)");
      const Eigen::VectorXd b = ToVector(v, "bounds['" + name + "']", 2);
      if (!(b(0) > 0.0 && b(0) < b(1))) throw InputError("bounds['" + name + "']: expected 0 < lower < upper");
      o.problem.bounds[static_cast<size_t>(g)] = {b(0), b(1)};
    }
  }
  o.problem.reverse = reverse;
  o.allow_slowdown = allow_slowdown;
  if (!ipopt_options.is_none())
    for (const auto& [k, v] : ipopt_options.cast<py::dict>())
      o.ipopt.extra_options.emplace_back(py::cast<std::string>(py::str(k)), py::cast<std::string>(py::str(v)));

  RdmpOptions base;
  for (const auto& [name, v] : ToOptions(kwargs)) {
    if (name == "tail") o.problem.tail = AsDouble(name, v);
    else if (name == "margin") o.problem.margin = AsDouble(name, v);
    else if (name == "max_step") o.problem.max_step = AsDouble(name, v);
    else if (name == "reverse_weight") o.problem.reverse_weight = AsDouble(name, v);
    else if (name == "smoothness_weight") o.problem.smoothness_weight = AsDouble(name, v);
    else if (name == "duration_weight") o.problem.duration_weight = AsDouble(name, v);
    else if (name == "screen") o.screen = AsDouble(name, v);
    else if (name == "peak_window") o.peak_window = static_cast<int>(AsInt(name, v));
    else if (name == "verify_dt") o.verify_dt = AsDouble(name, v);
    else if (name == "max_refinements") o.max_refinements = static_cast<int>(AsInt(name, v));
    else if (name == "max_iter") o.ipopt.max_iterations = static_cast<int>(AsInt(name, v));
    else if (name == "print_level") o.ipopt.print_level = static_cast<int>(AsInt(name, v));
    else if (name == "derivative_test") o.ipopt.derivative_test = AsBool(name, v);
    else if (name == "max_evals") o.nlopt.max_evaluations = static_cast<int>(AsInt(name, v));
    else if (name == "basis") base.basis_count = static_cast<int>(AsInt(name, v));
    else if (name == "ridge") base.regression.ridge = AsDouble(name, v);
    else if (name == "alpha_z") base.alpha_z = AsDouble(name, v);
    else if (name == "alpha_y") base.alpha_y = AsDouble(name, v);
    else if (name == "epsilon") base.epsilon = AsDouble(name, v);
    else if (name == "gating_m") base.gating_m = AsDouble(name, v);
    else if (name == "gating_support")
      base.gating_support = Choice(name, AsString(name, v), {GatingSupport::kPhaseEnd, GatingSupport::kAsymptotic});
    else if (name == "forcing_terms")
      base.forcing_terms = Choice(name, AsString(name, v), {ForcingTerms::kSingle, ForcingTerms::kTwo});
    else
      throw InputError("tune: unknown option '" + name +
                       "' (valid: tail, margin, max_step, reverse_weight, smoothness_weight, duration_weight, screen, "
                       "peak_window, verify_dt, max_refinements, max_iter, print_level, derivative_test, max_evals, basis, ridge, "
                       "alpha_z, alpha_y, epsilon, gating_m, gating_support, forcing_terms)");
  }
  if (base.basis_count < 0) throw InputError("basis must be >= 0");

  RdmpModel model;
  TuneSummary s;
  {
    py::gil_scoped_release release;
    s = TuneGains(demo, base, o, &model);
  }
  py::dict out;
  out["status"] = ToString(s.status);
  out["message"] = s.message;
  out["summary"] = JsonToPython(s.ToJson());
  out["report"] = s.FullReport();
  out["suggested_time_scale"] = s.suggested_time_scale;
  Eigen::VectorXd smallest = s.smallest_feasible_vmax;
  out["smallest_feasible_vmax"] = ToNumpy(std::move(smallest));
  if (s.status == TuneStatus::kFeasible || s.status == TuneStatus::kFeasibleSlowed) {
    model.info.notes.insert(model.info.notes.begin(), notes.begin(), notes.end());  // as the CLI
    out["model"] = std::make_shared<Primitive>(MakePrimitive(model));
  } else {
    out["model"] = py::none();
  }
  return out;
}

}  // namespace

void BindTune(py::module_& m) {
  m.def("_tune", &Tune, py::arg("demo"), py::arg("vmax"), py::arg("amax") = py::none(), py::arg("solver") = "ipopt",
        py::arg("free") = "alpha_z,m,alpha_y", py::arg("goals") = py::none(), py::arg("bounds") = py::none(),
        py::arg("reverse") = true, py::arg("allow_slowdown") = false, py::arg("ipopt_options") = py::none());
}

}  // namespace revdmp::python
