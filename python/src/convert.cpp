// Conversions between Python values / numpy arrays and the library's types.
#include <cmath>

#include "bindings.hpp"
#include "revdmp/error.hpp"

namespace revdmp::python {

OptionMap ToOptions(const py::dict& kwargs) {
  OptionMap out;
  for (const auto& [key, value] : kwargs) {
    const std::string name = py::cast<std::string>(key);
    // bool before int: Python's bool is an int.
    if (py::isinstance<py::bool_>(value)) {
      out[name] = value.cast<bool>();
    } else if (py::isinstance<py::int_>(value)) {
      out[name] = value.cast<long long>();
    } else if (py::isinstance<py::float_>(value)) {
      out[name] = value.cast<double>();
    } else if (py::isinstance<py::str>(value)) {
      out[name] = value.cast<std::string>();
    } else if (py::hasattr(value, "dtype") && py::hasattr(value, "item") && py::len(value.attr("shape")) == 0) {
      // numpy scalars (np.float64(3.0), np.int64(50), np.bool_(True))
      py::object item = value.attr("item")();
      py::dict one;
      one[key] = item;
      out[name] = ToOptions(one).at(name);
    } else {
      throw InputError("option '" + name + "': a " + py::cast<std::string>(py::str(value.get_type().attr("__name__"))) +
                       " is not a bool, int, float or str");
    }
  }
  return out;
}

std::string TypeName(const OptionValue& v) {
  static const char* names[] = {"bool", "int", "float", "str"};
  return names[v.index()];
}

double AsDouble(const std::string& name, const OptionValue& v) {
  if (const auto* d = std::get_if<double>(&v)) return *d;
  if (const auto* i = std::get_if<long long>(&v)) return static_cast<double>(*i);
  throw InputError("option '" + name + "' takes a number, not a " + TypeName(v));
}

long long AsInt(const std::string& name, const OptionValue& v) {
  if (const auto* i = std::get_if<long long>(&v)) return *i;
  if (const auto* d = std::get_if<double>(&v)) {
    if (std::isfinite(*d) && std::floor(*d) == *d) return static_cast<long long>(*d);
  }
  throw InputError("option '" + name + "' takes an integer, not " +
                   (std::holds_alternative<double>(v) ? std::to_string(std::get<double>(v)) : "a " + TypeName(v)));
}

bool AsBool(const std::string& name, const OptionValue& v) {
  if (const auto* b = std::get_if<bool>(&v)) return *b;
  throw InputError("option '" + name + "' takes True or False, not a " + TypeName(v));
}

std::string AsString(const std::string& name, const OptionValue& v) {
  if (const auto* s = std::get_if<std::string>(&v)) return *s;
  throw InputError("option '" + name + "' takes a string, not a " + TypeName(v));
}

py::array_t<double, py::array::c_style> AsFloatArray(py::handle h, const std::string& what) {
  if (h.is_none()) throw InputError(what + ": None is not an array");
  py::array a = py::array::ensure(h);
  if (!a) {
    PyErr_Clear();
    throw InputError(what + ": not convertible to an array of numbers");
  }
  const char kind = a.dtype().kind();
  if (kind != 'f' && kind != 'i' && kind != 'u')
    throw InputError(what + ": array of dtype " + py::cast<std::string>(py::str(a.dtype())) +
                     "; expected real numbers (float or int)");
  auto r = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(a);
  if (!r) {
    PyErr_Clear();
    throw InputError(what + ": could not convert to float64");
  }
  return r;
}

Eigen::VectorXd ToVector(py::handle h, const std::string& what, long size) {
  py::array_t<double, py::array::c_style> a;
  if (PyFloat_Check(h.ptr()) || PyLong_Check(h.ptr())) {
    a = AsFloatArray(py::make_tuple(h), what);
  } else {
    a = AsFloatArray(h, what);
  }
  if (a.ndim() != 1) throw InputError(what + ": expected a 1-D array, got " + std::to_string(a.ndim()) + " dimensions");
  const long n = static_cast<long>(a.shape(0));
  if (size >= 0 && n != size)
    throw InputError(what + " has " + std::to_string(n) + " values; the model has " + std::to_string(size) + " DOFs");
  if (n == 0) throw InputError(what + ": no values given");
  Eigen::VectorXd v = Eigen::Map<const Eigen::VectorXd>(a.data(), n);
  for (long i = 0; i < n; ++i)
    if (!std::isfinite(v(i))) throw InputError(what + ": value " + std::to_string(i) + " is not finite");
  return v;
}

py::array_t<double> ToNumpy(Eigen::VectorXd&& v) {
  auto* heap = new Eigen::VectorXd(std::move(v));
  py::capsule owner(heap, [](void* p) { delete static_cast<Eigen::VectorXd*>(p); });
  return py::array_t<double>({heap->size()}, {static_cast<py::ssize_t>(sizeof(double))}, heap->data(), owner);
}

py::array_t<double> ToNumpy(Eigen::MatrixXd&& m) {
  auto* heap = new Eigen::MatrixXd(std::move(m));
  py::capsule owner(heap, [](void* p) { delete static_cast<Eigen::MatrixXd*>(p); });
  const py::ssize_t s = sizeof(double);
  return py::array_t<double>({heap->rows(), heap->cols()}, {s, s * heap->rows()}, heap->data(), owner);
}

std::vector<Demonstration> DemosOf(py::handle h, std::vector<std::string>* notes) {
  std::vector<Demonstration> out;
  auto add = [&](py::handle d) {
    if (!py::isinstance<PyDemonstration>(d))
      throw InputError("demo: expected a revdmp.Demonstration (or a list of them), got a " +
                       py::cast<std::string>(py::str(d.get_type().attr("__name__"))));
    const auto& pd = d.cast<const PyDemonstration&>();
    out.push_back(pd.demo);
    if (notes) notes->insert(notes->end(), pd.notes.begin(), pd.notes.end());
  };
  if (py::isinstance<py::list>(h) || py::isinstance<py::tuple>(h)) {
    for (py::handle d : h) add(d);
    if (out.empty()) throw InputError("demo: an empty list of demonstrations");
  } else {
    add(h);
  }
  return out;
}

py::object JsonToPython(const std::string& text) {
  return py::module_::import("json").attr("loads")(text);
}

}  // namespace revdmp::python
