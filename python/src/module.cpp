// revdmp._revdmp: the compiled part of the Python package (docs/python.md).
// It binds the library; the pure-Python layer (python/revdmp/) adds plotting
// and results loading. Errors of the library become the revdmp.Error
// hierarchy with the message the CLI prints after "revdmp: error: ".
#include <cmath>
#include <sstream>

#include "bindings.hpp"
#include "revdmp/error.hpp"
#include "revdmp/io/demo_io.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/solvers/cvode_integrator.hpp"
#include "revdmp/orientation.hpp"
#include "revdmp/workflow/memory_policy.hpp"
#include "revdmp/workflow/metrics.hpp"
#include "revdmp/workflow/prepare.hpp"
#include "revdmp/workflow/rollout.hpp"

namespace revdmp::python {

namespace {

// ---- errors ----

py::object g_error, g_input_error, g_numerical_error;

void RegisterErrors(py::module_& m) {
  auto make = [&](const char* name, py::tuple bases, const char* doc) {
    PyObject* t = PyErr_NewExceptionWithDoc((std::string("revdmp.") + name).c_str(), doc, bases.ptr(), nullptr);
    if (!t) throw py::error_already_set();
    py::object o = py::reinterpret_steal<py::object>(t);
    m.attr(name) = o;
    return o;
  };
  g_error = make("Error", py::make_tuple(py::handle(PyExc_RuntimeError)),
                 "Base class of every error revdmp raises; the message is the one the CLI prints.");
  g_input_error = make("InputError", py::make_tuple(g_error, py::handle(PyExc_ValueError)),
                       "Bad input: a file, an array, a value or an option (revdmp::InputError; the CLI exits with 2).");
  g_numerical_error = make("NumericalError", py::make_tuple(g_error, py::handle(PyExc_ArithmeticError)),
                           "A numerical failure: integrator failure, finite escape, singular regression "
                           "(revdmp::NumericalError; the CLI exits with 3).");
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const InputError& e) {
      PyErr_SetString(g_input_error.ptr(), e.what());
    } catch (const NumericalError& e) {
      PyErr_SetString(g_numerical_error.ptr(), e.what());
    } catch (const std::invalid_argument& e) {
      PyErr_SetString(g_input_error.ptr(), e.what());
    } catch (const std::bad_alloc&) {
      throw;  // pybind11 turns it into MemoryError
    } catch (const py::builtin_exception&) {
      throw;
    } catch (const py::error_already_set&) {
      throw;
    } catch (const std::exception& e) {
      PyErr_SetString(g_error.ptr(), e.what());
    }
  });
}

// ---- demonstrations ----

Demonstration MakeDemonstration(py::handle t_in, py::handle y_in, py::object names, py::object yd_in, std::string source) {
  auto t = AsFloatArray(t_in, "t");
  auto y = AsFloatArray(y_in, "Y");
  if (t.ndim() != 1) throw InputError("t: expected shape (K,), got " + std::to_string(t.ndim()) + " dimensions");
  if (y.ndim() != 2) throw InputError("Y: expected shape (K, D), got " + std::to_string(y.ndim()) + " dimensions");
  const long K = static_cast<long>(t.shape(0)), rows = static_cast<long>(y.shape(0)), D = static_cast<long>(y.shape(1));
  if (rows != K) throw InputError("Y has " + std::to_string(rows) + " rows; t has " + std::to_string(K) + " samples");
  Demonstration d;
  d.t = Eigen::Map<const Eigen::VectorXd>(t.data(), K);
  using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  d.y = Eigen::Map<const RowMajor>(y.data(), K, D);
  if (!yd_in.is_none()) {
    auto yd = AsFloatArray(yd_in, "Yd");
    if (yd.ndim() != 2 || yd.shape(0) != K || yd.shape(1) != D)
      throw InputError("Yd: expected shape (" + std::to_string(K) + ", " + std::to_string(D) + ") like Y");
    d.yd = Eigen::Map<const RowMajor>(yd.data(), K, D);
  }
  if (names.is_none()) {
    static const char* xyz[] = {"x", "y", "z"};
    for (long j = 0; j < D; ++j) d.dof_names.push_back(D <= 3 ? xyz[j] : "q" + std::to_string(j));
  } else {
    if (py::isinstance<py::str>(names)) throw InputError("names: a sequence of D strings, not one string");
    for (py::handle n : names) {
      if (!py::isinstance<py::str>(n)) throw InputError("names: every name must be a str");
      d.dof_names.push_back(n.cast<std::string>());
    }
    if (static_cast<long>(d.dof_names.size()) != D)
      throw InputError("names has " + std::to_string(d.dof_names.size()) + " entries; Y has " + std::to_string(D) + " columns");
  }
  d.source = std::move(source);
  ValidateDemonstration(d);
  return d;
}

GlitchPolicy ParseGlitches(const std::string& s) {
  GlitchPolicy g;
  if (!FromString(s, &g)) throw InputError("glitches: unknown value '" + s + "' (valid: error, repair, exclude, ignore)");
  return g;
}

PyDemonstration LoadDemo(const std::string& path, py::object index, py::object rate, const std::string& glitches,
                         double glitch_ratio) {
  PrepareOptions o;
  if (!index.is_none()) {
    const long long i = index.cast<long long>();
    if (i < 0) throw InputError("index = " + std::to_string(i) + " must be >= 0");
    o.load.index = static_cast<int>(i);
  }
  if (!rate.is_none()) {
    o.load.rate_hz = rate.cast<double>();
    if (!(o.load.rate_hz > 0.0) || !std::isfinite(o.load.rate_hz))
      throw InputError("rate = " + std::to_string(o.load.rate_hz) + " must be a finite number > 0 [Hz]");
  }
  o.glitches = ParseGlitches(glitches);
  if (!(glitch_ratio > 0.0)) throw InputError("glitch_ratio must be > 0");
  o.glitch_detection.ratio_threshold = glitch_ratio;
  PyDemonstration d;
  py::gil_scoped_release release;
  d.demo = PrepareDemonstration(path, o, &d.notes);
  return d;
}

py::array_t<double> ColumnsToNumpy(const Eigen::MatrixXd& m) {
  Eigen::MatrixXd copy = m;
  return ToNumpy(std::move(copy));
}

// ---- rollouts ----

SpeedSchedule ToSchedule(py::handle speed, const std::string& interpolation) {
  SpeedSchedule::Interpolation interp;
  if (interpolation == "step") interp = SpeedSchedule::Interpolation::kStep;
  else if (interpolation == "linear") interp = SpeedSchedule::Interpolation::kLinear;
  else throw InputError("speed_interpolation: unknown value '" + interpolation + "' (valid: step, linear)");
  if (py::isinstance<py::str>(speed)) {
    if (interpolation != "step") throw InputError("speed_interpolation applies to a list of knots; a schedule string says 'linear:' itself");
    return SpeedSchedule::Parse(speed.cast<std::string>());
  }
  if (PyFloat_Check(speed.ptr()) || PyLong_Check(speed.ptr()) ||
      (py::hasattr(speed, "dtype") && py::len(speed.attr("shape")) == 0)) {
    if (PyBool_Check(speed.ptr())) throw InputError("speed: a bool is not a speed");
    const double v = speed.cast<double>();
    if (!std::isfinite(v)) throw InputError("speed = " + std::to_string(v) + " is not finite");
    return SpeedSchedule({{0.0, v}}, interp);
  }
  auto a = AsFloatArray(speed, "speed");
  if (a.ndim() != 2 || a.shape(1) != 2)
    throw InputError("speed: a number, a schedule string ('0:1,3:-1') or a sequence of (time, lambda) pairs");
  std::vector<std::pair<double, double>> pieces;
  for (py::ssize_t i = 0; i < a.shape(0); ++i) pieces.emplace_back(a.at(i, 0), a.at(i, 1));
  return SpeedSchedule(std::move(pieces), interp);
}

void ApplyIntegratorOptions(const std::string& integrator, const OptionMap& opts, RolloutOptions* o) {
  if (!FromString(integrator, &o->integrator))
    throw InputError("integrator: unknown value '" + integrator + "' (valid: cvode, rk4, euler)");
  for (const auto& [name, v] : opts) {
    const bool cvode_only = name != "step";
    if (cvode_only && o->integrator != IntegratorKind::kCvode)
      throw InputError("integrator option '" + name + "' applies to cvode only, not to " + integrator);
    if (name == "step" && o->integrator == IntegratorKind::kCvode)
      throw InputError("integrator option 'step' applies to rk4 and euler only (cvode chooses its steps)");
    if (name == "method") {
      CvodeOptions::Method m;
      const std::string s = AsString(name, v);
      if (!CvodeOptions::FromString(s, &m)) throw InputError("method: unknown value '" + s + "' (valid: bdf, adams)");
      o->cvode.method = m;
    } else if (name == "rtol") {
      o->cvode.rtol = AsDouble(name, v);
    } else if (name == "atol") {
      o->cvode.atol = AsDouble(name, v);
    } else if (name == "max_step") {
      o->cvode.max_step = AsDouble(name, v);
    } else if (name == "max_steps") {
      o->cvode.max_num_steps = AsInt(name, v);
    } else if (name == "step") {
      o->step = AsDouble(name, v);
      if (!(o->step > 0.0) || !std::isfinite(o->step)) throw InputError("step must be > 0 [s]");
    } else {
      throw InputError("unknown integrator option '" + name + "' (valid: method, rtol, atol, max_step, max_steps for cvode; step for rk4/euler)");
    }
  }
  std::string err;
  if (!o->cvode.IsValid(&err)) throw InputError("integrator options: " + err);
}

Trajectory RunRollout(const ModelPtr& model, double dt, py::object duration, py::object goal, py::object start,
                      py::object speed, const std::string& speed_interpolation, py::object output_times,
                      const std::string& integrator, py::kwargs kwargs) {
  if (!model) throw InputError("model is None");
  RolloutOptions o;
  if (!(dt > 0.0) || !std::isfinite(dt)) throw InputError("dt = " + std::to_string(dt) + " must be > 0 [s]");
  o.dt = dt;
  if (!duration.is_none()) {
    o.duration = duration.cast<double>();
    if (!(o.duration > 0.0) || !std::isfinite(o.duration))
      throw InputError("duration = " + std::to_string(o.duration) + " must be > 0 [s] (or None for the default)");
  }
  const long D = static_cast<long>(model->dof_names().size());
  if (!goal.is_none()) o.goal = ToVector(goal, "goal", D);
  if (!start.is_none()) o.start = ToVector(start, "start", D);
  if (!output_times.is_none()) {
    auto a = AsFloatArray(output_times, "output_times");
    if (a.ndim() != 1 || a.shape(0) == 0) throw InputError("output_times: expected a non-empty 1-D array [s]");
    o.output_times = Eigen::Map<const Eigen::VectorXd>(a.data(), a.shape(0));
  }
  o.schedule = ToSchedule(speed, speed_interpolation);
  ApplyIntegratorOptions(integrator, ToOptions(kwargs), &o);
  py::gil_scoped_release release;
  auto sys = model->MakeSystem();
  return Rollout(*sys, o);
}

// ---- the stepping system ----

/// A MovementSystem with its integrator, for control loops: inputs are set
/// between steps. Buffers are allocated once; step() allocates nothing.
class SteppingSystem {
 public:
  SteppingSystem(ModelPtr model, py::object goal, py::object start, const std::string& integrator, double t0,
                 py::kwargs kwargs)
      : model_(std::move(model)), sys_(model_->MakeSystem()) {
    const long D = sys_->dofs();
    if (!FromString(integrator, &kind_))
      throw InputError("integrator: unknown value '" + integrator + "' (valid: rk4, euler, cvode)");
    RolloutOptions o;
    ApplyIntegratorOptions(integrator, ToOptions(kwargs), &o);
    if (kind_ == IntegratorKind::kCvode) {
      cvode_ = std::make_unique<CvodeIntegrator>(o.cvode);
    } else {
      // max_step only matters for IntegrateTo, which step() does not use.
      fixed_ = std::make_unique<FixedStepIntegrator>(kind_ == IntegratorKind::kRk4 ? FixedStepMethod::kRk4 : FixedStepMethod::kEuler,
                                                     o.step > 0.0 ? o.step : 1e-3);
    }
    if (!start.is_none()) sys_->SetStart(ToVector(start, "start", D));
    if (!goal.is_none()) sys_->SetGoal(ToVector(goal, "goal", D));
    if (!std::isfinite(t0)) throw InputError("t0 must be finite");
    x_.resize(sys_->state_size());
    xdot_.resize(sys_->state_size());
    position_ = py::array_t<double>(D);
    velocity_ = py::array_t<double>(D);
    pos_data_ = position_.mutable_data();
    vel_data_ = velocity_.mutable_data();
    position_.attr("setflags")(py::arg("write") = false);
    velocity_.attr("setflags")(py::arg("write") = false);
    sys_->InitialState(x_);
    Reset(t0);
  }

  void Reset(double t0) {
    t_ = t0;
    if (cvode_) cvode_->Reset(*sys_, t0, x_);
    else fixed_->Reset(*sys_, t0, x_);
  }

  void ResetTo(py::object state, double t0, bool at_goal) {
    if (!state.is_none()) x_ = ToVector(state, "state", sys_->state_size());
    else if (at_goal) sys_->FinalState(x_);
    else sys_->InitialState(x_);
    if (!std::isfinite(t0)) throw InputError("t must be finite");
    Reset(t0);
  }

  void Step(double dt) {
    if (!(dt > 0.0) || !std::isfinite(dt)) throw InputError("dt = " + std::to_string(dt) + " must be > 0 [s]");
    if (fixed_) {
      if (!fixed_->Step(dt))
        throw NumericalError("the state became non-finite in the step from t = " + std::to_string(t_) + " s (dt = " +
                             std::to_string(dt) + " s); the state is left as it was");
      t_ = fixed_->time();
      return;
    }
    if (inputs_changed_) {
      cvode_->NotifyDiscontinuity();
      inputs_changed_ = false;
    }
    const IntegratorStatus st = cvode_->IntegrateTo(t_ + dt, x_);
    if (!st.ok) throw NumericalError(st.message);
    t_ = cvode_->time();
  }

  /// Steps n times by dt (one call: no per-step Python overhead); returns the
  /// positions after each step, (n, D).
  py::array_t<double> Run(long n, double dt) {
    if (n < 0) throw InputError("n must be >= 0");
    const long D = sys_->dofs();
    Eigen::MatrixXd out(D, n);  // column k: positions after step k; transposed view below
    {
      py::gil_scoped_release release;
      Eigen::VectorXd y(D);
      for (long k = 0; k < n; ++k) {
        Step(dt);
        sys_->PositionsOf(State(), y);
        out.col(k) = y;
      }
    }
    auto* heap = new Eigen::MatrixXd(std::move(out));
    py::capsule owner(heap, [](void* p) { delete static_cast<Eigen::MatrixXd*>(p); });
    const py::ssize_t s = sizeof(double);
    return py::array_t<double>({static_cast<py::ssize_t>(n), static_cast<py::ssize_t>(D)}, {s * D, s}, heap->data(), owner);
  }

  const Eigen::VectorXd& State() const { return fixed_ ? fixed_->state() : x_; }

  py::array_t<double> Position() {
    Eigen::Map<Eigen::VectorXd> y(pos_data_, sys_->dofs());
    sys_->PositionsOf(State(), y);
    return position_;
  }

  py::array_t<double> Velocity() {
    // The positions' part of the state derivative (PositionsOf is a selection).
    sys_->Derivatives(t_, State(), xdot_);
    Eigen::Map<Eigen::VectorXd> v(vel_data_, sys_->dofs());
    sys_->PositionsOf(xdot_, v);
    return velocity_;
  }

  double Phase() const { return sys_->PhaseOf(State()); }
  double time() const { return t_; }
  double speed() const { return sys_->speed(); }
  void SetSpeed(double lambda) {
    if (!std::isfinite(lambda)) throw InputError("speed must be finite");
    if (lambda != sys_->speed()) inputs_changed_ = true;
    sys_->SetSpeed(lambda);
  }
  py::array_t<double> Goal() const { Eigen::VectorXd g = sys_->goal(); return ToNumpy(std::move(g)); }
  void SetGoal(py::handle g) {
    sys_->SetGoal(ToVector(g, "goal", sys_->dofs()));
    inputs_changed_ = true;
  }
  py::array_t<double> Start() const { Eigen::VectorXd s = sys_->start(); return ToNumpy(std::move(s)); }
  py::array_t<double> StateCopy() const { Eigen::VectorXd x = State(); return ToNumpy(std::move(x)); }
  const ModelPtr& model() const { return model_; }
  int dofs() const { return sys_->dofs(); }
  std::string integrator() const { return ToString(kind_); }

 private:
  ModelPtr model_;
  std::unique_ptr<MovementSystem> sys_;
  IntegratorKind kind_ = IntegratorKind::kRk4;
  std::unique_ptr<FixedStepIntegrator> fixed_;
  std::unique_ptr<CvodeIntegrator> cvode_;
  double t_ = 0.0;
  bool inputs_changed_ = false;
  Eigen::VectorXd x_, xdot_;
  // Owned by Python (they outlive the system if kept); written through the
  // raw pointers, read-only for Python.
  py::array_t<double> position_, velocity_;
  double* pos_data_ = nullptr;
  double* vel_data_ = nullptr;
};

}  // namespace

}  // namespace revdmp::python

using namespace revdmp;
using namespace revdmp::python;

PYBIND11_MODULE(_revdmp, m) {
  m.doc() = "revdmp's compiled core (pybind11). Use the package revdmp, which re-exports it.";
  RegisterErrors(m);

  py::class_<PyDemonstration>(m, "Demonstration", R"doc(
A demonstration: positions of D degrees of freedom at K time stamps.

Demonstration(t, Y, names=None, Yd=None)

t      (K,) time stamps [s], strictly increasing, finite
Y      (K, D) positions (any real dtype, any layout: converted to float64)
names  D DOF names (default "x", "y", "z" for D <= 3, else "q0", "q1", ...)
Yd     optional (K, D) velocities [units/s]

Raises revdmp.InputError naming the problem (NaN, shapes, non-increasing time,
fewer than 3 samples) exactly as the CLI does for a file.)doc")
      .def(py::init([](py::handle t, py::handle y, py::object names, py::object yd, std::string source) {
             return PyDemonstration{MakeDemonstration(t, y, names, yd, source), {}};
           }),
           py::arg("t"), py::arg("Y"), py::arg("names") = py::none(), py::arg("Yd") = py::none(),
           py::arg("source") = "<array>")
      .def_property_readonly("t", [](const PyDemonstration& d) { Eigen::VectorXd t = d.demo.t; return ToNumpy(std::move(t)); },
                             "(K,) time stamps [s] (a copy)")
      .def_property_readonly("Y", [](const PyDemonstration& d) { return ColumnsToNumpy(d.demo.y); }, "(K, D) positions (a copy)")
      .def_property_readonly("Yd", [](const PyDemonstration& d) -> py::object {
             if (d.demo.yd.size() == 0) return py::none();
             return ColumnsToNumpy(d.demo.yd);
           }, "(K, D) supplied velocities [units/s], or None")
      .def_property_readonly("dof_names", [](const PyDemonstration& d) { return d.demo.dof_names; }, "D DOF names")
      .def_property_readonly("source", [](const PyDemonstration& d) { return d.demo.source; },
                             "where it came from (\"file.mat#0\", or \"<array>\")")
      .def_property_readonly("notes", [](const PyDemonstration& d) { return d.notes; },
                             "notes of its preparation (glitches repaired or excluded)")
      .def_property_readonly("samples", [](const PyDemonstration& d) { return d.demo.samples(); }, "K")
      .def_property_readonly("dofs", [](const PyDemonstration& d) { return d.demo.dofs(); }, "D")
      .def_property_readonly("duration", [](const PyDemonstration& d) { return d.demo.duration(); }, "t[-1] - t[0] [s]")
      .def("time_reversed", [](const PyDemonstration& d) { return PyDemonstration{TimeReversed(d.demo), d.notes}; },
           "The demonstration run backwards: Y_rev(t) = Y(T - t).")
      .def("__repr__", [](const PyDemonstration& d) {
        std::ostringstream s;
        s << "Demonstration(" << d.demo.source << ": " << d.demo.samples() << " samples, " << d.demo.dofs()
          << " DOFs, " << d.demo.duration() << " s)";
        return s.str();
      });

  m.def("load_demonstration", &LoadDemo, py::arg("path"), py::arg("index") = py::none(), py::arg("rate") = py::none(),
        py::arg("glitches") = "error", py::arg("glitch_ratio") = 20.0, R"doc(
Loads a demonstration from a CSV or MAT-file as `revdmp learn` does.

index         0-based demonstration inside a MAT-file (default 0)
rate          sampling rate [Hz] for files without time stamps
glitches      "error" (refuse, listing them), "repair", "exclude" or "ignore"
glitch_ratio  a glitch departs from its neighbours by more than this many
              typical steps
Returns a Demonstration (its .notes list the glitches handled).)doc");
  m.def("count_demonstrations", &CountDemonstrations, py::arg("path"),
        "Number of demonstrations in a MAT-file (1 for a CSV).");

  py::class_<Primitive, std::shared_ptr<Primitive>>(m, "Model", R"doc(
A learned movement primitive (reversible DMP "rdmp" or classic DMP "dmp"),
immutable; the model files of `revdmp learn` (load_model / save).)doc")
      .def_property_readonly("kind", [](const Primitive& p) { return p.kind(); }, "the model's kind: \"rdmp\", \"dmp\", \"sd\", ... (models())")
      .def_property_readonly("dof_names", &Primitive::dof_names, "D DOF names")
      .def_property_readonly("dofs", [](const Primitive& p) { return p.dof_names().size(); }, "D, the number of DOFs")
      .def_property_readonly("duration", &Primitive::duration, "demonstrated duration T [s] (phase end at speed 1)")
      .def_property_readonly("options", &OptionsToPython,
                             "the options it was learned with, every option of its model's descriptor (dict)")
      .def_property_readonly("info", [](const Primitive& p) {
             const py::object j = JsonToPython(ModelToJson(p));
             py::dict info = j["learn_info"];
             if (j.contains("fit")) info["fit"] = j["fit"];
             return info;
           }, "how it was learned: source, samples, regression, residuals, notes, fit (dict)")
      .def("to_json", [](const Primitive& p) { return ModelToJson(p); }, "The model file's text.")
      .def("save", [](const Primitive& p, const std::string& path) { SaveModel(path, p); }, py::arg("path"),
           "Writes the model file (JSON, atomically), as `revdmp learn -o`.")
      .def("__repr__", [](const Primitive& p) {
        std::ostringstream s;
        s << "Model(" << p.kind() << ", " << p.dof_names().size() << " DOFs, T = " << p.duration() << " s, from "
          << p.info().source << ")";
        return s.str();
      });

  m.def("load_model", [](const std::string& path) { return std::make_shared<Primitive>(LoadModel(path)); },
        py::arg("path"), "Loads a model file (as written by `revdmp learn` or Model.save).");
  m.def("model_from_json", [](const std::string& text, const std::string& origin) {
          return std::make_shared<Primitive>(ModelFromJson(text, origin));
        }, py::arg("text"), py::arg("origin") = "<string>", "A model from a model file's text.");

  py::class_<Trajectory>(m, "Trajectory", "A rollout: outputs at K times (see rollout_trajectory).")
      .def_property_readonly("t", [](const Trajectory& tr) { Eigen::VectorXd t = tr.t; return ToNumpy(std::move(t)); }, "(K,) [s]")
      .def_property_readonly("Y", [](const Trajectory& tr) { return ColumnsToNumpy(tr.y); }, "(K, D) positions")
      .def_property_readonly("phase", [](const Trajectory& tr) { Eigen::VectorXd v = tr.phase; return ToNumpy(std::move(v)); },
                             "(K,) phase (z in (-1, 1) for rdmp, x in (0, 1] for dmp)")
      .def_property_readonly("speed", [](const Trajectory& tr) { Eigen::VectorXd v = tr.lambda; return ToNumpy(std::move(v)); },
                             "(K,) speed lambda in force at each output")
      .def_property_readonly("state", [](const Trajectory& tr) { return ColumnsToNumpy(tr.state); }, "(K, state size) full states")
      .def_property_readonly("dof_names", [](const Trajectory& tr) { return tr.dof_names; }, "D DOF names")
      .def_property_readonly("integrator", [](const Trajectory& tr) { return tr.integrator; }, "the integrator used (\"cvode-bdf\", \"rk4\", ...)")
      .def_property_readonly("steps", [](const Trajectory& tr) { return tr.stats.steps; }, "integrator steps taken")
      .def_property_readonly("rhs_evaluations", [](const Trajectory& tr) { return tr.stats.rhs_evaluations; }, "right-hand side evaluations");

  m.def("_rollout", [](const ModelPtr& model, double dt, py::object duration, py::object goal, py::object start,
                       py::object speed, const std::string& speed_interpolation, py::object output_times,
                       const std::string& integrator, py::kwargs kwargs) {
          Trajectory tr = RunRollout(model, dt, duration, goal, start, speed, speed_interpolation, output_times, integrator, kwargs);
          return py::make_tuple(ToNumpy(std::move(tr.t)), ToNumpy(std::move(tr.y)));
        },
        py::arg("model"), py::arg("dt"), py::arg("duration") = py::none(), py::arg("goal") = py::none(),
        py::arg("start") = py::none(), py::arg("speed") = 1.0, py::arg("speed_interpolation") = "step",
        py::arg("output_times") = py::none(), py::arg("integrator") = "cvode");
  m.def("_rollout_trajectory", &RunRollout, py::arg("model"), py::arg("dt"), py::arg("duration") = py::none(),
        py::arg("goal") = py::none(), py::arg("start") = py::none(), py::arg("speed") = 1.0,
        py::arg("speed_interpolation") = "step", py::arg("output_times") = py::none(), py::arg("integrator") = "cvode");

  m.def("_evaluate", [](const ModelPtr& model, py::handle demo_in, double speed, const std::string& integrator,
                        py::kwargs kwargs) {
          if (!model) throw InputError("model is None");
          // As `revdmp evaluate` after loading: orientation columns made continuous.
          std::vector<Demonstration> demos = DemosOf(demo_in);
          if (demos.size() != 1) throw InputError("demo: evaluate takes one demonstration, got " + std::to_string(demos.size()));
          Demonstration demo = WithContinuousOrientation(std::move(demos.front()), nullptr);
          if (demo.dofs() != static_cast<int>(model->dof_names().size()))
            throw InputError("the demonstration has " + std::to_string(demo.dofs()) + " DOFs; the model has " +
                             std::to_string(model->dof_names().size()));
          RolloutOptions o;
          ApplyIntegratorOptions(integrator, ToOptions(kwargs), &o);
          Reproduction r;
          {
            py::gil_scoped_release release;
            auto sys = model->MakeSystem();
            r = Reproduce(*sys, demo, o, speed);
          }
          py::list dofs;
          for (const DofErrors& e : r.dofs) {
            py::dict d;
            d["name"] = e.name;
            d["range"] = e.range;
            d["rmse"] = e.rmse;
            d["max"] = e.max_abs;
            d["end"] = e.end_abs;
            d["rmse_pct"] = e.rmse_pct();
            d["max_pct"] = e.max_pct();
            d["end_pct"] = e.end_pct();
            dofs.append(d);
          }
          py::dict out;
          out["dofs"] = dofs;
          if (r.orientation) {
            py::dict d;
            d["name"] = r.orientation->name;
            d["rmse_deg"] = r.orientation->rmse_deg;
            d["max_deg"] = r.orientation->max_deg;
            d["end_deg"] = r.orientation->end_deg;
            out["orientation"] = d;
          } else {
            out["orientation"] = py::none();
          }
          return out;
        },
        py::arg("model"), py::arg("demo"), py::arg("speed") = 1.0, py::arg("integrator") = "cvode");

  py::class_<SteppingSystem>(m, "System", R"doc(
A model's execution system with its integrator, for control loops: set
speed and goal between steps, call step(dt), read position / velocity.
Not thread-safe (one per thread); the model is shared safely.

position and velocity return the same read-only numpy array on every access,
refreshed in place: copy it (np.array(sys.position)) to keep a value.)doc")
      .def(py::init([](const ModelPtr& model, py::object goal, py::object start, const std::string& integrator, double t0,
                       py::kwargs kwargs) {
             if (!model) throw InputError("model is None");
             return new SteppingSystem(model, goal, start, integrator, t0, kwargs);
           }),
           py::arg("model"), py::arg("goal") = py::none(), py::arg("start") = py::none(), py::arg("integrator") = "rk4",
           py::arg("t0") = 0.0)
      .def("step", &SteppingSystem::Step, py::arg("dt"),
           "Advances by dt [s] (> 0) with the current speed and goal. Raises NumericalError if the state would become "
           "non-finite (it is then left as it was).")
      .def("run", &SteppingSystem::Run, py::arg("n"), py::arg("dt"),
           "n steps of dt [s] in one call (GIL released); returns the (n, D) positions after each step.")
      .def("reset", &SteppingSystem::ResetTo, py::arg("state") = py::none(), py::arg("t") = 0.0, py::arg("at_goal") = false,
           "Back to the initial state (at rest at start, phase at its start), or the final state (at rest at the goal) "
           "with at_goal=True, or a full `state`; time t [s].")
      .def_property_readonly("position", &SteppingSystem::Position, "(D,) positions now (shared read-only array, see class doc)")
      .def_property_readonly("velocity", &SteppingSystem::Velocity,
                             "(D,) velocities now [units/s] at the current speed and goal (shared read-only array)")
      .def_property_readonly("phase", &SteppingSystem::Phase, "phase now (z for rdmp, x for dmp)")
      .def_property_readonly("time", &SteppingSystem::time, "integration time [s]")
      .def_property("speed", &SteppingSystem::speed, &SteppingSystem::SetSpeed,
                    "signed speed lambda: > 0 forward, < 0 backward, 0 halted")
      .def_property("goal", &SteppingSystem::Goal, &SteppingSystem::SetGoal, "(D,) goal; settable between steps")
      .def_property_readonly("start", &SteppingSystem::Start, "(D,) start of the movement")
      .def_property_readonly("state", &SteppingSystem::StateCopy, "full state (model-specific layout; a copy)")
      .def_property_readonly("model", &SteppingSystem::model, "the Model executed (kept alive by the system)")
      .def_property_readonly("dofs", &SteppingSystem::dofs, "D, the number of DOFs")
      .def_property_readonly("integrator", &SteppingSystem::integrator, "\"rk4\", \"euler\" or \"cvode\"");

  m.def("write_trajectory_csv", [](const std::string& path, const std::vector<std::string>& names, py::handle t_in,
                                   py::handle y_in) {
          auto t = AsFloatArray(t_in, "t");
          auto y = AsFloatArray(y_in, "Y");
          if (t.ndim() != 1 || y.ndim() != 2 || y.shape(0) != t.shape(0) || y.shape(1) != static_cast<py::ssize_t>(names.size()))
            throw InputError("write_trajectory_csv: expected t (K,), Y (K, D) and D names");
          using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
          const Eigen::VectorXd tv = Eigen::Map<const Eigen::VectorXd>(t.data(), t.shape(0));
          const Eigen::MatrixXd ym = Eigen::Map<const RowMajor>(y.data(), y.shape(0), y.shape(1));
          WriteTrajectoryCsv(path, names, tv, ym);
        }, py::arg("path"), py::arg("names"), py::arg("t"), py::arg("Y"),
        "Writes a trajectory CSV as `revdmp rollout -o` does (header t,<names>; each number in its shortest form that "
        "reads back as the same double; atomically).");

  m.def("retain_freed_memory", &RetainFreedMemory,
        "Sets the allocator policy of revdmp's programs (glibc keeps freed memory; workflow/memory_policy.hpp) for "
        "this process. Off by default: it is the program's choice. Returns whether it was applied.");

  BindLearn(m);
  BindTune(m);
  BindExperiments(m);
}

