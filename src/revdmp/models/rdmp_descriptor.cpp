// The reversible DMP (Iturrate et al., IROS 2019; docs/formulation.md §2):
// its options, learning, and model file.
#include "revdmp/models/builtin.hpp"

#include "revdmp/models/common_options.hpp"
#include "revdmp/rdmp.hpp"

namespace revdmp {

using nlohmann::json;

const OptionTable<RdmpOptions>& RdmpOptionTable() {
  static const OptionTable<RdmpOptions> t = [] {
    using O = RdmpOptions;
    OptionTable<O> t;
    model_options::AddBasisCount(t);
    t.Add<double>("epsilon", [](O& o) -> double& { return o.epsilon; },
                  "Phase start offset, z(0) = -1 + epsilon (option D)", 0.0, 1.0, true, true);
    t.Add<double>("alpha_z", [](O& o) -> double& { return o.alpha_z; },
                  "Phase rate [1/s] (0 = 2 atanh(1 - epsilon) / T)", 0.0);
    t.Add<double>("alpha_y", [](O& o) -> double& { return o.alpha_y; },
                  "LDE gain [1/s] (0 = alpha_y_times_duration / T)", 0.0);
    t.Add<double>("alpha_y_times_duration", [](O& o) -> double& { return o.alpha_y_times_duration; },
                  "alpha_y * T when alpha_y = 0 (option E)", 0.0, OptionTable<O>::kInf, true)
        .Alias("--alpha-y-T");
    t.Add<double>("gating_m", [](O& o) -> double& { return o.gating_m; }, "Gating exponent m of (20) (option E)",
                  0.0, OptionTable<O>::kInf, true);
    t.AddChoice("gating_support", [](O& o) -> GatingSupport& { return o.gating_support; },
                std::vector<GatingSupport>{GatingSupport::kPhaseEnd, GatingSupport::kAsymptotic},
                "phase-end (gating 0 at t = 0 and T) or asymptotic (0 at z = +-1, as printed)");
    t.Add<bool>("speed_scales_forcing", [](O& o) -> bool& { return o.speed_scales_forcing; },
                "Option B: p = lambda f(z) (false: p = f(z))")
        .Switch("--no-speed-scaling", false);
    t.AddChoice("stabilisation", [](O& o) -> Stabilisation& { return o.stabilisation; },
                std::vector<Stabilisation>{Stabilisation::kStabilised, Stabilisation::kRaw},
                "stabilised (SLDE 13-15) or raw (LDE 10)");
    t.AddChoice("lde_form", [](O& o) -> LdeForm& { return o.lde_form; },
                std::vector<LdeForm>{LdeForm::kNormalised, LdeForm::kPrinted}, "normalised (option A) or printed");
    t.AddChoice("forcing_terms", [](O& o) -> ForcingTerms& { return o.forcing_terms; },
                std::vector<ForcingTerms>{ForcingTerms::kTwo, ForcingTerms::kSingle}, "two (eq. 21) or single (option F)");
    model_options::AddRidge(t);
    model_options::AddVelocities(t);
    model_options::AddAmplitude(t);
    t.Add<double>("escape_bound", [](O& o) -> double& { return o.escape_bound; },
                  "Raw LDE: |ybar - (y0 + g)/2| beyond this many ranges is a finite escape", 1.0,
                  OptionTable<O>::kInf, true);
    return t;
  }();
  return t;
}

Primitive MakePrimitive(RdmpModel m) { return Primitive::Make<RdmpSystem>("rdmp", std::move(m)); }

namespace {

// Options the model file stores in fields of its own (format version 1).
const std::set<std::string> kStored = {"basis_count", "epsilon", "alpha_z", "alpha_y", "alpha_y_times_duration",
                                       "gating_m", "gating_support", "speed_scales_forcing", "stabilisation",
                                       "lde_form", "forcing_terms", "ridge", "velocities", "smoothing",
                                       "amplitude", "degenerate_threshold", "min_scale", "escape_bound"};

json ToJson(const Primitive& p) {
  const RdmpModel& m = *p.As<RdmpModel>();
  const RdmpOptions& o = m.options;
  json j;
  j["dof_names"] = m.dof_names;
  j["duration"] = m.duration;
  j["phase_start"] = m.s_start;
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
  model_options::WriteOtherOptions(RdmpOptionTable(), o, kStored, &j);
  j["basis"] = BasisToJson(m.basis);
  j["dofs"] = DofsToJson(m.amplitude);
  j["weights_fwd"] = MatToJson(m.w_fwd);
  j["weights_rev"] = MatToJson(m.w_rev);
  j["learn_info"] = InfoToJson(m.info);
  if (!m.info.fit.method.empty()) j["fit"] = FitToJson(m.info.fit);
  return j;
}

Primitive FromJson(const JsonReader& root) {
  RdmpModel m;
  m.dof_names = ReadDofNames(root);
  const long D = static_cast<long>(m.dof_names.size());
  const JsonReader opt = root.At("options");
  const int N = ReadBasisCount(opt);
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
  model_options::ReadOtherOptions(RdmpOptionTable(), opt, kStored, "rdmp", &o);
  m.basis = ReadBasis(root.At("basis"), N);
  m.amplitude = ReadDofs(root.At("dofs"), static_cast<size_t>(D));
  m.w_fwd = root.At("weights_fwd").Matrix(D, N);
  m.w_rev = root.At("weights_rev").Matrix(D, N);
  m.info = ReadInfo(root.At("learn_info"));
  if (root.Has("fit")) m.info.fit = ReadFit(root.At("fit"));
  m.Validate();
  return MakePrimitive(std::move(m));
}

}  // namespace

ModelDescriptor RdmpDescriptor() {
  ModelDescriptor d;
  d.name = "rdmp";
  d.label = "reversible DMP";
  d.description = "Reversible DMP (Iturrate et al., IROS 2019): signed speed lambda, two forcing terms, stabilised LDE";
  d.reversible = true;
  d.multi_demo = true;
  d.options = RdmpOptionTable().Specs();
  d.fit_methods = {FitMethod::kLwr, FitMethod::kLeastSquares, FitMethod::kCeresTarget, FitMethod::kCeresTrajectory};
  d.learn = [](const LearnRequest& r, CeresFitSummary* summary) {
    RdmpOptions o = RdmpOptionTable().Make(r.options, "model 'rdmp'");
    o.regression.method = r.fit.Regression();
    RdmpModel m = r.demos.size() > 1 ? FitRdmpToDemonstrations(r.demos, o, r.fit.method, r.fit.ceres, summary)
                                     : FitRdmp(r.demos.front(), o, r.fit.method, r.fit.ceres, summary);
    m.info.notes.insert(m.info.notes.begin(), r.notes.begin(), r.notes.end());
    return MakePrimitive(std::move(m));
  };
  d.to_json = ToJson;
  d.from_json = FromJson;
  d.options_of = [](const Primitive& p) { return RdmpOptionTable().Read(p.As<RdmpModel>()->options); };
  return d;
}

}  // namespace revdmp
