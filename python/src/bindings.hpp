// Shared helpers of the revdmp._revdmp extension module: conversions between
// numpy arrays / Python values and the library's types, with the checks that
// turn bad input into revdmp.InputError instead of a crash.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <Eigen/Core>
#include <map>
#include <memory>
#include <string>
#include <variant>

#include "revdmp/demonstration.hpp"
#include "revdmp/options.hpp"
#include "revdmp/primitive.hpp"

namespace revdmp::python {

namespace py = pybind11;

/// The model as Python holds it: shared, immutable, so that stepping systems
/// and rollouts on other threads keep it alive.
using ModelPtr = std::shared_ptr<const Primitive>;

/// Option values as Python passes them (bool, int, float or str).
using OptionMap = std::map<std::string, OptionValue>;

/// Keyword arguments to OptionMap. A value of another type is an InputError
/// naming the option.
OptionMap ToOptions(const py::dict& kwargs);

/// "bool", "int", "float" or "str".
std::string TypeName(const OptionValue& v);
/// The value as a double (an int is accepted); otherwise an InputError naming `name`.
double AsDouble(const std::string& name, const OptionValue& v);
long long AsInt(const std::string& name, const OptionValue& v);
bool AsBool(const std::string& name, const OptionValue& v);
std::string AsString(const std::string& name, const OptionValue& v);

/// A real-valued array as float64, C-contiguous (converted when the dtype is
/// an integer or another float type or the layout is not contiguous);
/// complex, boolean, object and string arrays are refused with an InputError
/// naming `what`.
py::array_t<double, py::array::c_style> AsFloatArray(py::handle h, const std::string& what);

/// A 1-D vector of `size` finite values (size < 0: any size >= 1).
Eigen::VectorXd ToVector(py::handle h, const std::string& what, long size = -1);

/// Zero-copy numpy views of Eigen results: the data move into a heap object
/// owned by the array (through a capsule).
py::array_t<double> ToNumpy(Eigen::VectorXd&& v);
py::array_t<double> ToNumpy(Eigen::MatrixXd&& m);  // (rows, cols), Fortran order

/// A demonstration as Python holds it, with the notes of its preparation.
struct PyDemonstration {
  Demonstration demo;
  std::vector<std::string> notes;
};

/// One Demonstration or a sequence of them; `notes` (if given) receives
/// their preparation notes.
std::vector<Demonstration> DemosOf(py::handle h, std::vector<std::string>* notes = nullptr);

/// A JSON text as the Python object json.loads gives.
py::object JsonToPython(const std::string& text);

/// The options a model was learned with (the descriptor's names), as a dict.
py::dict OptionsToPython(const Primitive& p);

void BindLearn(py::module_& m);
void BindTune(py::module_& m);
void BindExperiments(py::module_& m);

}  // namespace revdmp::python
