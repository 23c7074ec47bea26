// Model files: versioned JSON. See model_json.hpp.
#include "revdmp/io/model_json.hpp"

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "revdmp/io/demo_io.hpp"
#include "revdmp/error.hpp"

namespace revdmp {

using nlohmann::json;

namespace {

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

// The optional "fit" object: how the parameters were fitted (FitInfo).
json Finite(double v) { return std::isfinite(v) ? json(v) : json(-1.0); }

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

// ---- checked reading ----
class Reader {
 public:
  Reader(const json& j, std::string origin, std::string path) : j_(j), origin_(std::move(origin)), path_(std::move(path)) {}
  [[noreturn]] void Fail(const std::string& what) const {
    throw InputError(origin_ + ": field '" + path_ + "' " + what);
  }
  Reader At(const std::string& key) const {
    if (!j_.is_object()) Fail("must be an object");
    auto it = j_.find(key);
    if (it == j_.end()) throw InputError(origin_ + ": missing field '" + Join(key) + "'");
    return Reader(*it, origin_, Join(key));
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
  Reader Index(size_t i) const { return Reader(j_[i], origin_, path_ + "[" + std::to_string(i) + "]"); }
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
  const json& j_;
  std::string origin_, path_;
};

AmplitudeOptions ReadAmplitude(const Reader& r) {
  AmplitudeOptions a;
  a.mode = r.At("mode").Enum<AmplitudeMode>();
  a.degenerate_threshold = r.At("degenerate_threshold").Number();
  a.min_scale = r.At("min_scale").Number();
  return a;
}

RegressionOptions ReadRegression(const Reader& r, VelocitySource* v, int* smoothing) {
  RegressionOptions o;
  o.method = r.At("method").Enum<RegressionMethod>();
  o.ridge = r.At("ridge").Number();
  *v = r.At("velocities").Enum<VelocitySource>();
  *smoothing = r.At("smoothing").Int();
  return o;
}

LearnInfo ReadInfo(const Reader& r) {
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
FitInfo ReadFit(const Reader& r) {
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
    const Reader st = r.At("stages");
    for (size_t i = 0; i < st.Size(); ++i) {
      const Reader e = st.Index(i);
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

std::vector<DofAmplitude> ReadDofs(const Reader& r, size_t expected) {
  if (r.Size() != expected) r.Fail("has " + std::to_string(r.Size()) + " entries; expected " + std::to_string(expected));
  std::vector<DofAmplitude> out;
  for (size_t i = 0; i < expected; ++i) {
    Reader d = r.Index(i);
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

GaussianBasis ReadBasis(const Reader& r, int n) {
  Eigen::VectorXd c = r.At("centres").Vector(n);
  Eigen::VectorXd w = r.At("widths").Vector(n);
  for (int i = 0; i < n; ++i)
    if (!(w(i) > 0.0)) r.At("widths").Fail("must hold positive values (value " + std::to_string(i) + " is not)");
  return GaussianBasis(c, w);
}

}  // namespace

std::string ModelToJson(const Primitive& p) {
  json j;
  j["format"] = "revdmp-model";
  j["version"] = kModelFormatVersion;
  j["kind"] = ToString(p.kind());
  if (const auto* m = std::get_if<RdmpModel>(&p.model)) {
    const RdmpOptions& o = m->options;
    j["dof_names"] = m->dof_names;
    j["duration"] = m->duration;
    j["phase_start"] = m->s_start;
    j["options"] = {{"basis_count", o.basis_count},
                    {"epsilon", o.epsilon},
                    {"alpha_z", o.alpha_z},
                    {"alpha_y", o.alpha_y},
                    {"alpha_y_times_duration", o.alpha_y_times_duration},
                    {"gating_m", o.gating_m},
                    {"gating_support", ToString(o.gating_support)},
                    {"speed_scales_forcing", o.speed_scales_forcing},
                    {"stabilisation", ToString(o.stabilisation)},
                    {"lde_form", ToString(o.lde_form)},
                    {"forcing_terms", ToString(o.forcing_terms)},
                    {"amplitude", AmplitudeToJson(o.amplitude)},
                    {"regression", RegressionToJson(o.regression, o.velocities, o.smoothing)},
                    {"escape_bound", o.escape_bound}};
    j["basis"] = {{"centres", VecToJson(m->basis.centres())}, {"widths", VecToJson(m->basis.widths())}};
    j["dofs"] = DofsToJson(m->amplitude);
    j["weights_fwd"] = MatToJson(m->w_fwd);
    j["weights_rev"] = MatToJson(m->w_rev);
    j["learn_info"] = InfoToJson(m->info);
    if (!m->info.fit.method.empty()) j["fit"] = FitToJson(m->info.fit);
  } else {
    const DmpModel& d = std::get<DmpModel>(p.model);
    const DmpOptions& o = d.options;
    j["dof_names"] = d.dof_names;
    j["duration"] = d.duration;
    j["alpha_x"] = d.alpha_x;
    j["options"] = {{"basis_count", o.basis_count}, {"alpha_y", o.alpha_y},
                    {"beta_y", o.beta_y},           {"x_end", o.x_end},
                    {"amplitude", AmplitudeToJson(o.amplitude)}, {"regression", RegressionToJson(o.regression, o.velocities, o.smoothing)}};
    // Written only when true: a file without it (written before the option
    // existed) means false, so every file reads back exactly as written.
    if (o.forcing_ends_at_T) j["options"]["forcing_ends_at_T"] = true;
    j["basis"] = {{"centres", VecToJson(d.basis.centres())}, {"widths", VecToJson(d.basis.widths())}};
    j["dofs"] = DofsToJson(d.amplitude);
    j["weights"] = MatToJson(d.w);
    j["initial_velocity"] = VecToJson(d.initial_velocity);
    j["learn_info"] = InfoToJson(d.info);
    if (!d.info.fit.method.empty()) j["fit"] = FitToJson(d.info.fit);
  }
  return j.dump(1) + "\n";
}

Primitive ModelFromJson(const std::string& text, const std::string& origin) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for "1e999"
    throw InputError(origin + ": not valid JSON (" + std::string(e.what()) + ")");
  }
  Reader root(j, origin, "");
  if (!j.is_object()) throw InputError(origin + ": a model file must hold a JSON object");
  if (root.At("format").String() != "revdmp-model") root.At("format").Fail("must be \"revdmp-model\"");
  const int version = root.At("version").Int();
  if (version != kModelFormatVersion) {
    throw InputError(origin + ": model format version " + std::to_string(version) +
                     " is not supported (this build reads version " + std::to_string(kModelFormatVersion) + ")");
  }
  const ModelKind kind = root.At("kind").Enum<ModelKind>();
  std::vector<std::string> names = root.At("dof_names").Strings();
  if (names.empty()) root.At("dof_names").Fail("must name at least one DOF");
  const long D = static_cast<long>(names.size());
  Reader opt = root.At("options");
  const int N = opt.At("basis_count").Int();
  if (N < 1 || N > 100000) opt.At("basis_count").Fail("must be between 1 and 100000");
  Primitive p;
  if (kind == ModelKind::kRdmp) {
    RdmpModel m;
    m.dof_names = names;
    m.duration = root.At("duration").Number();
    m.s_start = root.At("phase_start").Number();
    RdmpOptions& o = m.options;
    o.basis_count = N;
    o.epsilon = opt.At("epsilon").Number();
    o.alpha_z = opt.At("alpha_z").Number();
    o.alpha_y = opt.At("alpha_y").Number();
    o.alpha_y_times_duration = opt.At("alpha_y_times_duration").Number();
    o.gating_m = opt.At("gating_m").Number();
    o.gating_support = opt.At("gating_support").Enum<GatingSupport>();
    o.speed_scales_forcing = opt.At("speed_scales_forcing").Bool();
    o.stabilisation = opt.At("stabilisation").Enum<Stabilisation>();
    o.lde_form = opt.At("lde_form").Enum<LdeForm>();
    o.forcing_terms = opt.At("forcing_terms").Enum<ForcingTerms>();
    o.amplitude = ReadAmplitude(opt.At("amplitude"));
    o.regression = ReadRegression(opt.At("regression"), &o.velocities, &o.smoothing);
    o.escape_bound = opt.At("escape_bound").Number();
    m.basis = ReadBasis(root.At("basis"), N);
    m.amplitude = ReadDofs(root.At("dofs"), static_cast<size_t>(D));
    m.w_fwd = root.At("weights_fwd").Matrix(D, N);
    m.w_rev = root.At("weights_rev").Matrix(D, N);
    m.info = ReadInfo(root.At("learn_info"));
    if (root.Has("fit")) m.info.fit = ReadFit(root.At("fit"));
    try {
      m.Validate();
    } catch (const InputError& e) {
      throw InputError(origin + ": " + e.what());
    }
    p.model = std::move(m);
  } else {
    DmpModel m;
    m.dof_names = names;
    m.duration = root.At("duration").Number();
    m.alpha_x = root.At("alpha_x").Number();
    DmpOptions& o = m.options;
    o.basis_count = N;
    o.alpha_y = opt.At("alpha_y").Number();
    o.beta_y = opt.At("beta_y").Number();
    o.x_end = opt.At("x_end").Number();
    // Absent in files written before the option existed: they were executed
    // with the forcing active after T.
    o.forcing_ends_at_T = opt.Has("forcing_ends_at_T") ? opt.At("forcing_ends_at_T").Bool() : false;
    o.amplitude = ReadAmplitude(opt.At("amplitude"));
    o.regression = ReadRegression(opt.At("regression"), &o.velocities, &o.smoothing);
    m.basis = ReadBasis(root.At("basis"), N);
    m.amplitude = ReadDofs(root.At("dofs"), static_cast<size_t>(D));
    m.w = root.At("weights").Matrix(D, N);
    m.initial_velocity = root.At("initial_velocity").Vector(D);
    m.info = ReadInfo(root.At("learn_info"));
    if (root.Has("fit")) m.info.fit = ReadFit(root.At("fit"));
    try {
      m.Validate();
    } catch (const InputError& e) {
      throw InputError(origin + ": " + e.what());
    }
    p.model = std::move(m);
  }
  return p;
}

void SaveModel(const std::string& path, const Primitive& p) { WriteFileAtomically(path, ModelToJson(p)); }

Primitive LoadModel(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError("cannot open model file '" + path + "'");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw InputError("cannot read model file '" + path + "'");
  const std::string text = ss.str();
  if (text.size() > (size_t{256} << 20)) throw InputError("model file '" + path + "' is larger than 256 MiB");
  return ModelFromJson(text, path);
}

}  // namespace revdmp
