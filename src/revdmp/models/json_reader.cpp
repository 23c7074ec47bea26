// Shared parts of model files. See json_reader.hpp.
#include "revdmp/models/json_reader.hpp"

#include <cmath>

namespace revdmp {

using nlohmann::json;

namespace {
json Finite(double v) { return std::isfinite(v) ? json(v) : json(-1.0); }
}  // namespace

json VecToJson(const Eigen::VectorXd& v) {
  json a = json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(v(i));
  return a;
}

json MatToJson(const Eigen::MatrixXd& m) {
  json a = json::array();
  for (Eigen::Index r = 0; r < m.rows(); ++r) a.push_back(VecToJson(m.row(r).transpose()));
  return a;
}

json AmplitudeToJson(const AmplitudeOptions& a) {
  return {{"mode", ToString(a.mode)}, {"degenerate_threshold", a.degenerate_threshold}, {"min_scale", a.min_scale}};
}

json RegressionToJson(const RegressionOptions& r, VelocitySource v, int smoothing) {
  return {{"method", ToString(r.method)}, {"ridge", r.ridge}, {"velocities", ToString(v)}, {"smoothing", smoothing}};
}

json InfoToJson(const LearnInfo& i) {
  return {{"source", i.source},         {"samples", i.samples},           {"regression", i.regression},
          {"target_rms", i.target_rms}, {"residual_rms", i.residual_rms}, {"notes", i.notes}};
}


json FitToJson(const FitInfo& f) {
  json stages = json::array();
  for (const auto& s : f.stages)
    stages.push_back({{"name", s.name},
                      {"termination", s.termination},
                      {"iterations", s.iterations},
                      {"initial_cost", Finite(s.initial_cost)},
                      {"final_cost", Finite(s.final_cost)},
                      {"time_seconds", Finite(s.time_seconds)}});
  return {{"method", f.method},
          {"start", f.start},
          {"objective", f.objective},
          {"free_parameters", f.free_parameters},
          {"demonstrations", f.demonstrations},
          {"converged", f.converged},
          {"termination", f.termination},
          {"message", f.message},
          {"iterations", f.iterations},
          {"initial_cost", Finite(f.initial_cost)},
          {"final_cost", Finite(f.final_cost)},
          {"initial_error_pct", Finite(f.initial_error_pct)},
          {"final_error_pct", Finite(f.final_error_pct)},
          {"time_seconds", Finite(f.time_seconds)},
          {"stages", stages}};
}

json DofsToJson(const std::vector<DofAmplitude>& dofs) {
  json a = json::array();
  for (const auto& d : dofs)
    a.push_back({{"y0", d.y0}, {"g", d.g}, {"range", d.range}, {"amplitude", d.amplitude}, {"scaled", d.scaled}});
  return a;
}

AmplitudeOptions ReadAmplitude(const JsonReader& r) {
  AmplitudeOptions a;
  a.mode = r.At("mode").Enum<AmplitudeMode>();
  a.degenerate_threshold = r.At("degenerate_threshold").Number();
  a.min_scale = r.At("min_scale").Number();
  return a;
}

RegressionOptions ReadRegression(const JsonReader& r, VelocitySource* v, int* smoothing) {
  RegressionOptions o;
  o.method = r.At("method").Enum<RegressionMethod>();
  o.ridge = r.At("ridge").Number();
  *v = r.At("velocities").Enum<VelocitySource>();
  *smoothing = r.At("smoothing").Int();
  return o;
}

LearnInfo ReadInfo(const JsonReader& r) {
  LearnInfo i;
  i.source = r.At("source").String();
  i.samples = r.At("samples").Int();
  i.regression = r.At("regression").String();
  i.target_rms = r.At("target_rms").Doubles();
  i.residual_rms = r.At("residual_rms").Doubles();
  i.notes = r.At("notes").Strings();
  return i;
}

// "fit" is optional (files written before it existed) and so is every field
// but "method" (an ls / lwr fit records only that).
FitInfo ReadFit(const JsonReader& r) {
  FitInfo f;
  f.method = r.At("method").String();
  auto str = [&](const char* k, std::string* v) { if (r.Has(k)) *v = r.At(k).String(); };
  auto num = [&](const char* k, double* v) { if (r.Has(k)) *v = r.At(k).Number(); };
  auto integer = [&](const char* k, int* v) { if (r.Has(k)) *v = r.At(k).Int(); };
  str("start", &f.start);
  str("objective", &f.objective);
  if (r.Has("free_parameters")) f.free_parameters = r.At("free_parameters").Strings();
  integer("demonstrations", &f.demonstrations);
  if (r.Has("converged")) f.converged = r.At("converged").Bool();
  str("termination", &f.termination);
  str("message", &f.message);
  integer("iterations", &f.iterations);
  num("initial_cost", &f.initial_cost);
  num("final_cost", &f.final_cost);
  num("initial_error_pct", &f.initial_error_pct);
  num("final_error_pct", &f.final_error_pct);
  num("time_seconds", &f.time_seconds);
  if (r.Has("stages")) {
    const JsonReader st = r.At("stages");
    for (size_t i = 0; i < st.Size(); ++i) {
      const JsonReader e = st.Index(i);
      FitStageInfo s;
      s.name = e.At("name").String();
      s.termination = e.At("termination").String();
      s.iterations = e.At("iterations").Int();
      s.initial_cost = e.At("initial_cost").Number();
      s.final_cost = e.At("final_cost").Number();
      s.time_seconds = e.At("time_seconds").Number();
      f.stages.push_back(s);
    }
  }
  return f;
}

std::vector<DofAmplitude> ReadDofs(const JsonReader& r, size_t expected) {
  if (r.Size() != expected) r.Fail("has " + std::to_string(r.Size()) + " entries; expected " + std::to_string(expected));
  std::vector<DofAmplitude> out;
  for (size_t i = 0; i < expected; ++i) {
    JsonReader d = r.Index(i);
    DofAmplitude a;
    a.y0 = d.At("y0").Number();
    a.g = d.At("g").Number();
    a.range = d.At("range").Number();
    a.amplitude = d.At("amplitude").Number();
    a.scaled = d.At("scaled").Bool();
    out.push_back(a);
  }
  return out;
}

GaussianBasis ReadBasis(const JsonReader& r, int n) {
  Eigen::VectorXd c = r.At("centres").Vector(n);
  Eigen::VectorXd w = r.At("widths").Vector(n);
  for (int i = 0; i < n; ++i)
    if (!(w(i) > 0.0)) r.At("widths").Fail("must hold positive values (value " + std::to_string(i) + " is not)");
  return GaussianBasis(c, w);
}

nlohmann::json BasisToJson(const GaussianBasis& b) {
  return {{"centres", VecToJson(b.centres())}, {"widths", VecToJson(b.widths())}};
}

std::vector<std::string> ReadDofNames(const JsonReader& root) {
  std::vector<std::string> names = root.At("dof_names").Strings();
  if (names.empty()) root.At("dof_names").Fail("must name at least one DOF");
  return names;
}

int ReadBasisCount(const JsonReader& options) {
  const int n = options.At("basis_count").Int();
  if (n < 1 || n > 100000) options.At("basis_count").Fail("must be between 1 and 100000");
  return n;
}

}  // namespace revdmp
