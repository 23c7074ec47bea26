// The reversible DMP of Sidiropoulos & Doulgeri (ICRA 2021;
// docs/formulation.md §3): its options, learning, and model file.
#include "revdmp/models/builtin.hpp"

#include "revdmp/models/common_options.hpp"
#include "revdmp/sd_dmp.hpp"

namespace revdmp {

using nlohmann::json;

const OptionTable<SdDmpOptions>& SdOptionTable() {
  static const OptionTable<SdDmpOptions> t = [] {
    using O = SdDmpOptions;
    OptionTable<O> t;
    model_options::AddBasisCount(t);
    t.Add<double>("kernel_overlap", [](O& o) -> double& { return o.kernel_overlap; },
                  "Kernel value half-way to the next centre", 0.0, 1.0, true, true);
    t.Add<double>("stiffness", [](O& o) -> double& { return o.stiffness; }, "Tracking stiffness K [1/s^2]", 0.0,
                  OptionTable<O>::kInf, true);
    t.Add<double>("damping", [](O& o) -> double& { return o.damping; },
                  "Tracking damping D [1/s] (0 = 2 sqrt(K))", 0.0);
    model_options::AddRidge(t);
    model_options::AddAmplitude(t);
    return t;
  }();
  return t;
}

Primitive MakePrimitive(SdDmpModel m) { return Primitive::Make<SdDmpSystem>("sd", std::move(m)); }

namespace {

json ToJson(const Primitive& p) {
  const SdDmpModel& m = *p.As<SdDmpModel>();
  json j;
  j["dof_names"] = m.dof_names;
  j["duration"] = m.duration;
  j["options"] = json::object();
  model_options::WriteOtherOptions(SdOptionTable(), m.options, {}, &j);
  j["options"]["regression"] = ToString(m.options.regression.method);
  j["basis"] = BasisToJson(m.basis);
  j["dofs"] = DofsToJson(m.amplitude);
  j["weights"] = MatToJson(m.w);
  j["learn_info"] = InfoToJson(m.info);
  if (!m.info.fit.method.empty()) j["fit"] = FitToJson(m.info.fit);
  return j;
}

Primitive FromJson(const JsonReader& root) {
  SdDmpModel m;
  m.dof_names = ReadDofNames(root);
  const long D = static_cast<long>(m.dof_names.size());
  const JsonReader opt = root.At("options");
  const int N = ReadBasisCount(opt);
  m.duration = root.At("duration").Number();
  model_options::ReadOtherOptions(SdOptionTable(), opt, {}, "sd", &m.options);
  m.options.regression.method = opt.At("regression").Enum<RegressionMethod>();
  m.basis = ReadBasis(root.At("basis"), N);
  m.amplitude = ReadDofs(root.At("dofs"), static_cast<size_t>(D));
  m.w = root.At("weights").Matrix(D, N);
  m.info = ReadInfo(root.At("learn_info"));
  if (root.Has("fit")) m.info.fit = ReadFit(root.At("fit"));
  m.Validate();
  return MakePrimitive(std::move(m));
}

}  // namespace

ModelDescriptor SdDescriptor() {
  ModelDescriptor d;
  d.name = "sd";
  d.label = "SD-DMP";
  d.description = "Reversible DMP of Sidiropoulos & Doulgeri (ICRA 2021): a learned reference tracked by a "
                  "spring-damper along a phase of signed speed";
  d.reversible = true;
  d.options = SdOptionTable().Specs();
  d.learn = [](const LearnRequest& r, CeresFitSummary*) {
    SdDmpOptions o = SdOptionTable().Make(r.options, "model 'sd'");
    o.regression.method = r.fit.Regression();
    SdDmpModel m = LearnSdDmp(r.demos.front(), o);
    m.info.fit.method = ToString(r.fit.method);
    m.info.notes.insert(m.info.notes.begin(), r.notes.begin(), r.notes.end());
    return MakePrimitive(std::move(m));
  };
  d.to_json = ToJson;
  d.from_json = FromJson;
  d.options_of = [](const Primitive& p) { return SdOptionTable().Read(p.As<SdDmpModel>()->options); };
  return d;
}

}  // namespace revdmp
