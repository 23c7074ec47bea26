// Reading and writing the parts of model files that several models share:
// a checked JSON reader whose errors name the file and the field
// ("model.json: field 'basis.widths' has 49 values; expected 50"), and the
// common objects (basis, DOF amplitudes, options of the regression, learn
// and fit information).
#pragma once

#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "revdmp/amplitude.hpp"
#include "revdmp/basis.hpp"
#include "revdmp/error.hpp"
#include "revdmp/learning.hpp"
#include "revdmp/rdmp.hpp"

namespace revdmp {

class JsonReader {
 public:
  JsonReader(const nlohmann::json& j, std::string origin, std::string path) : j_(j), origin_(std::move(origin)), path_(std::move(path)) {}
  [[noreturn]] void Fail(const std::string& what) const {
    throw InputError(origin_ + ": field '" + path_ + "' " + what);
  }
  JsonReader At(const std::string& key) const {
    if (!j_.is_object()) Fail("must be an object");
    auto it = j_.find(key);
    if (it == j_.end()) throw InputError(origin_ + ": missing field '" + Join(key) + "'");
    return JsonReader(*it, origin_, Join(key));
  }
  bool Has(const std::string& key) const { return j_.is_object() && j_.contains(key); }
  double Number() const {
    if (!j_.is_number()) Fail("must be a number");
    const double v = j_.get<double>();
    if (!std::isfinite(v)) Fail("is not finite");
    return v;
  }
  int Int() const {
    if (!j_.is_number_integer()) Fail("must be an integer");
    const auto v = j_.get<long long>();
    if (v < -1000000000LL || v > 1000000000LL) Fail("is out of range");
    return static_cast<int>(v);
  }
  bool Bool() const {
    if (!j_.is_boolean()) Fail("must be true or false");
    return j_.get<bool>();
  }
  std::string String() const {
    if (!j_.is_string()) Fail("must be a string");
    return j_.get<std::string>();
  }
  size_t Size() const {
    if (!j_.is_array()) Fail("must be an array");
    return j_.size();
  }
  JsonReader Index(size_t i) const { return JsonReader(j_[i], origin_, path_ + "[" + std::to_string(i) + "]"); }
  Eigen::VectorXd Vector(long expected = -1) const {
    const size_t n = Size();
    if (expected >= 0 && static_cast<long>(n) != expected)
      Fail("has " + std::to_string(n) + " values; expected " + std::to_string(expected));
    Eigen::VectorXd v(static_cast<Eigen::Index>(n));
    for (size_t i = 0; i < n; ++i) v(static_cast<Eigen::Index>(i)) = Index(i).Number();
    return v;
  }
  Eigen::MatrixXd Matrix(long rows, long cols) const {
    const size_t n = Size();
    if (static_cast<long>(n) != rows) Fail("has " + std::to_string(n) + " rows; expected " + std::to_string(rows));
    Eigen::MatrixXd m(rows, cols);
    for (long r = 0; r < rows; ++r) m.row(r) = Index(static_cast<size_t>(r)).Vector(cols).transpose();
    return m;
  }
  std::vector<std::string> Strings() const {
    std::vector<std::string> out;
    for (size_t i = 0; i < Size(); ++i) out.push_back(Index(i).String());
    return out;
  }
  std::vector<double> Doubles() const {
    std::vector<double> out;
    for (size_t i = 0; i < Size(); ++i) out.push_back(Index(i).Number());
    return out;
  }
  template <typename E>
  E Enum() const {
    E e{};
    const std::string s = String();
    if (!FromString(s, &e)) Fail("has unknown value '" + s + "'");
    return e;
  }

 private:
  std::string Join(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }
  const nlohmann::json& j_;
  std::string origin_, path_;
};


nlohmann::json VecToJson(const Eigen::VectorXd& v);
nlohmann::json MatToJson(const Eigen::MatrixXd& m);
nlohmann::json AmplitudeToJson(const AmplitudeOptions& a);
nlohmann::json RegressionToJson(const RegressionOptions& r, VelocitySource v, int smoothing);
nlohmann::json InfoToJson(const LearnInfo& i);
nlohmann::json FitToJson(const FitInfo& f);
nlohmann::json DofsToJson(const std::vector<DofAmplitude>& dofs);
AmplitudeOptions ReadAmplitude(const JsonReader& r);
RegressionOptions ReadRegression(const JsonReader& r, VelocitySource* v, int* smoothing);
LearnInfo ReadInfo(const JsonReader& r);
FitInfo ReadFit(const JsonReader& r);
std::vector<DofAmplitude> ReadDofs(const JsonReader& r, size_t expected);
GaussianBasis ReadBasis(const JsonReader& r, int n);
/// The basis as written by every basis model: {"centres", "widths"}.
nlohmann::json BasisToJson(const GaussianBasis& b);
/// "dof_names" (at least one).
std::vector<std::string> ReadDofNames(const JsonReader& root);
/// "basis_count" of an "options" object (1 .. 100000).
int ReadBasisCount(const JsonReader& options);

}  // namespace revdmp
