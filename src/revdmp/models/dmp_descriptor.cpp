// The classic discrete DMP (Ijspeert et al. 2013; docs/formulation.md §1):
// its options, learning, and model file.
#include "revdmp/models/builtin.hpp"

#include "revdmp/dmp.hpp"
#include "revdmp/models/common_options.hpp"

namespace revdmp {

using nlohmann::json;

const OptionTable<DmpOptions>& DmpOptionTable() {
  static const OptionTable<DmpOptions> t = [] {
    using O = DmpOptions;
    OptionTable<O> t;
    model_options::AddBasisCount(t);
    t.Add<double>("alpha_y", [](O& o) -> double& { return o.alpha_y; }, "Spring gain alpha_y [1/s]", 0.0,
                  OptionTable<O>::kInf, true);
    t.Add<double>("beta_y", [](O& o) -> double& { return o.beta_y; }, "Damping gain (0 = alpha_y / 4)", 0.0);
    t.Add<double>("x_end", [](O& o) -> double& { return o.x_end; }, "Phase value at t = T", 0.0, 1.0, true, true);
    t.Add<bool>("forcing_ends_at_T", [](O& o) -> bool& { return o.forcing_ends_at_T; },
                "Forcing off once the phase passes x_end (false: eq. (3) after T)")
        .Switch("--forcing-after-T", false);
    model_options::AddRidge(t);
    model_options::AddVelocities(t);
    model_options::AddAmplitude(t);
    return t;
  }();
  return t;
}

Primitive MakePrimitive(DmpModel m) { return Primitive::Make<DmpSystem>("dmp", std::move(m)); }

namespace {

const std::set<std::string> kStored = {"basis_count", "alpha_y",  "beta_y",    "x_end",     "forcing_ends_at_T",
                                       "ridge",       "velocities", "smoothing", "amplitude", "degenerate_threshold",
                                       "min_scale"};

json ToJson(const Primitive& p) {
  const DmpModel& d = *p.As<DmpModel>();
  const DmpOptions& o = d.options;
  json j;
  j["dof_names"] = d.dof_names;
  j["duration"] = d.duration;
  j["alpha_x"] = d.alpha_x;
  j["options"] = {{"basis_count", o.basis_count}, {"alpha_y", o.alpha_y},
                  {"beta_y", o.beta_y},           {"x_end", o.x_end},
                  {"amplitude", AmplitudeToJson(o.amplitude)},
                  {"regression", RegressionToJson(o.regression, o.velocities, o.smoothing)}};
  // Written only when true: a file without it (written before the option
  // existed) means false, so every file reads back exactly as written.
  if (o.forcing_ends_at_T) j["options"]["forcing_ends_at_T"] = true;
  model_options::WriteOtherOptions(DmpOptionTable(), o, kStored, &j);
  j["basis"] = BasisToJson(d.basis);
  j["dofs"] = DofsToJson(d.amplitude);
  j["weights"] = MatToJson(d.w);
  j["initial_velocity"] = VecToJson(d.initial_velocity);
  j["learn_info"] = InfoToJson(d.info);
  if (!d.info.fit.method.empty()) j["fit"] = FitToJson(d.info.fit);
  return j;
}

Primitive FromJson(const JsonReader& root) {
  DmpModel m;
  m.dof_names = ReadDofNames(root);
  const long D = static_cast<long>(m.dof_names.size());
  const JsonReader opt = root.At("options");
  const int N = ReadBasisCount(opt);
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
  model_options::ReadOtherOptions(DmpOptionTable(), opt, kStored, "dmp", &o);
  m.basis = ReadBasis(root.At("basis"), N);
  m.amplitude = ReadDofs(root.At("dofs"), static_cast<size_t>(D));
  m.w = root.At("weights").Matrix(D, N);
  m.initial_velocity = root.At("initial_velocity").Vector(D);
  m.info = ReadInfo(root.At("learn_info"));
  if (root.Has("fit")) m.info.fit = ReadFit(root.At("fit"));
  m.Validate();
  return MakePrimitive(std::move(m));
}

}  // namespace

ModelDescriptor DmpDescriptor() {
  ModelDescriptor d;
  d.name = "dmp";
  d.label = "classic DMP";
  d.description = "Classic discrete DMP (Ijspeert et al. 2013): spring-damper with a phase-driven forcing term";
  d.reversible = false;
  d.options = DmpOptionTable().Specs();
  // No ceres-trajectory: the classic DMP has no scalar-templated right-hand side (ceres_fit.cpp).
  d.fit_methods = {FitMethod::kLwr, FitMethod::kLeastSquares, FitMethod::kCeresTarget};
  d.learn = [](const LearnRequest& r, CeresFitSummary* summary) {
    DmpOptions o = DmpOptionTable().Make(r.options, "model 'dmp'");
    o.regression.method = r.fit.Regression();
    DmpModel m = FitDmp(r.demos.front(), o, r.fit.method, r.fit.ceres, summary);
    m.info.notes.insert(m.info.notes.begin(), r.notes.begin(), r.notes.end());
    return MakePrimitive(std::move(m));
  };
  d.to_json = ToJson;
  d.from_json = FromJson;
  d.options_of = [](const Primitive& p) { return DmpOptionTable().Read(p.As<DmpModel>()->options); };
  return d;
}

}  // namespace revdmp
