// The pose models (docs/orientation.md): "pose", the reversible pose model
// (position DOFs and one orientation on the reversible DMP's phase), and
// "quaternion-dmp", the classic quaternion DMP baseline (Ude et al. 2014)
// with the classic DMP for the positions. Their options are the inner
// model's (rdmp / dmp) plus the orientation's own.
#include "revdmp/models/builtin.hpp"

#include "revdmp/models/common_options.hpp"
#include "revdmp/orientation_dmp.hpp"
#include "revdmp/pose.hpp"

namespace revdmp {

using nlohmann::json;

namespace {

/// The orientation's own options (the inner model's come from its table).
struct OrientationOptions {
  OrientationForm form = OrientationForm::kLogComponents;
  OrientationGoalMap goal_map = OrientationGoalMap::kRotateTranslate;
  double norm_tolerance = OrientationColumns{}.norm_tolerance;
};

const OptionTable<OrientationOptions>& PoseOwnTable() {
  static const OptionTable<OrientationOptions> t = [] {
    using O = OrientationOptions;
    OptionTable<O> t;
    t.AddChoice("orientation_form", [](O& o) -> OrientationForm& { return o.form; },
                std::vector<OrientationForm>{OrientationForm::kLogComponents, OrientationForm::kAngularVelocity},
                "log-components (the RDMP on log(q_s^-1 q), default) or angular-velocity (a quaternion DMP with "
                "the logistic structure)");
    t.AddChoice("orientation_goal_map", [](O& o) -> OrientationGoalMap& { return o.goal_map; },
                std::vector<OrientationGoalMap>{OrientationGoalMap::kRotateTranslate, OrientationGoalMap::kScaleRotate},
                "log-components: a new goal rotates the demonstration and carries the rest along the phase "
                "(rotate-translate) or rotates and scales it (scale-rotate)");
    t.Add<double>("norm_tolerance", [](O& o) -> double& { return o.norm_tolerance; },
                  "Quaternion input: | |q| - 1 | above this refuses the sample, below it normalises", 0.0, 0.5,
                  true, false);
    return t;
  }();
  return t;
}

const OptionTable<OrientationOptions>& QdmpOwnTable() {
  static const OptionTable<OrientationOptions> t = [] {
    using O = OrientationOptions;
    OptionTable<O> t;
    t.Add<double>("norm_tolerance", [](O& o) -> double& { return o.norm_tolerance; },
                  "Quaternion input: | |q| - 1 | above this refuses the sample, below it normalises", 0.0, 0.5,
                  true, false);
    return t;
  }();
  return t;
}

/// Splits `values` between the inner model's table and the orientation's.
template <typename Inner>
void Split(const OptionValues& values, const OptionTable<Inner>& inner, const OptionTable<OrientationOptions>& own,
           OptionValues* a, OptionValues* b) {
  for (const auto& [name, v] : values.values()) (own.Find(name) && !inner.Find(name) ? b : a)->Set(name, v);
}

OptionValues Merge(OptionValues a, const OptionValues& b) {
  for (const auto& [name, v] : b.values()) a.Set(name, v);
  return a;
}

json QuatToJson(const Quat& q) { return VecToJson(q); }
json Vec3ToJson(const Eigen::Vector3d& v) { return VecToJson(v); }
Quat ReadUnit(const JsonReader& r) {
  const Eigen::VectorXd v = r.Vector(4);
  if (std::abs(v.norm() - 1.0) > 1e-9) r.Fail("must be a unit quaternion");
  return v;
}

json CommonToJson(OrientationRepresentation rep, const std::vector<std::string>& pos,
                  const std::vector<std::string>& orient, const Quat& q0, const Quat& qg, const Eigen::Vector3d& r0,
                  int flips, double norm_tolerance, const LearnInfo& info) {
  json j;
  j["representation"] = ToString(rep);
  j["position_names"] = pos;
  j["orientation_names"] = orient;
  j["q0"] = QuatToJson(q0);
  j["qg"] = QuatToJson(qg);
  j["r0"] = Vec3ToJson(r0);
  j["flips"] = flips;
  j["norm_tolerance"] = norm_tolerance;
  j["learn_info"] = InfoToJson(info);
  return j;
}

template <typename M>
void ReadCommon(const JsonReader& root, M* m, double* norm_tolerance) {
  m->representation = root.At("representation").Enum<OrientationRepresentation>();
  m->position_names = root.At("position_names").Strings();
  m->orientation_names = root.At("orientation_names").Strings();
  if (static_cast<int>(m->orientation_names.size()) != OrientationSize(m->representation))
    root.At("orientation_names").Fail("must name " + std::to_string(OrientationSize(m->representation)) +
                                      " columns for a " + ToString(m->representation));
  m->dof_names = m->position_names;
  m->dof_names.insert(m->dof_names.end(), m->orientation_names.begin(), m->orientation_names.end());
  m->q0 = ReadUnit(root.At("q0"));
  m->qg = ReadUnit(root.At("qg"));
  m->r0 = root.At("r0").Vector(3);
  m->flips = root.At("flips").Int();
  *norm_tolerance = root.At("norm_tolerance").Number();
  if (!(*norm_tolerance > 0.0 && *norm_tolerance <= 0.5)) root.At("norm_tolerance").Fail("must be in (0, 0.5]");
  m->info = ReadInfo(root.At("learn_info"));
}

}  // namespace

Primitive MakePrimitive(PoseModel m) { return Primitive::Make<PoseSystem>("pose", std::move(m)); }
Primitive MakePrimitive(QuaternionDmpModel m) {
  return Primitive::Make<QuaternionDmpSystem>("quaternion-dmp", std::move(m));
}

ModelDescriptor PoseDescriptor() {
  ModelDescriptor d;
  d.name = "pose";
  d.label = "reversible pose";
  d.description =
      "Reversible pose: position DOFs (reversible DMP) and one orientation (columns qw,qx,qy,qz or rx,ry,rz) on one "
      "phase; --goal takes the positions, then the orientation";
  d.reversible = true;
  d.options = RdmpOptionTable().Specs();
  for (const OptionSpec& s : PoseOwnTable().Specs()) d.options.push_back(s);
  d.fit_methods = {FitMethod::kLwr, FitMethod::kLeastSquares};
  d.learn = [](const LearnRequest& r, CeresFitSummary*) {
    OptionValues inner, own;
    Split(r.options, RdmpOptionTable(), PoseOwnTable(), &inner, &own);
    PoseOptions o;
    o.rdmp = RdmpOptionTable().Make(inner, "model 'pose'");
    o.rdmp.regression.method = r.fit.Regression();
    const OrientationOptions oo = PoseOwnTable().Make(own, "model 'pose'");
    o.form = oo.form;
    o.goal_map = oo.goal_map;
    o.columns.norm_tolerance = oo.norm_tolerance;
    PoseModel m = LearnPose(r.demos.front(), o);
    m.info.notes.insert(m.info.notes.begin(), r.notes.begin(), r.notes.end());
    return MakePrimitive(std::move(m));
  };
  d.to_json = [](const Primitive& p) {
    const PoseModel& m = *p.As<PoseModel>();
    json j = CommonToJson(m.representation, m.position_names, m.orientation_names, m.q0, m.qg, m.r0, m.flips,
                          m.options.columns.norm_tolerance, m.info);
    j["orientation_form"] = ToString(m.options.form);
    j["orientation_goal_map"] = ToString(m.options.goal_map);
    j["rdmp"] = FindModel("rdmp").to_json(MakePrimitive(m.rdmp));
    j["log_goal"] = Vec3ToJson(m.log_goal);
    j["log_range"] = m.log_range;
    if (m.options.form == OrientationForm::kAngularVelocity) {
      j["weights_fwd"] = MatToJson(m.w_fwd);
      j["weights_rev"] = MatToJson(m.w_rev);
      j["angle"] = m.angle;
      j["angle_range"] = m.angle_range;
      j["angle_amplitude"] = m.angle_amplitude;
      j["start_axis"] = Vec3ToJson(m.start_axis);
    }
    return j;
  };
  d.from_json = [](const JsonReader& root) {
    PoseModel m;
    ReadCommon(root, &m, &m.options.columns.norm_tolerance);
    m.options.form = root.At("orientation_form").Enum<OrientationForm>();
    m.options.goal_map = root.At("orientation_goal_map").Enum<OrientationGoalMap>();
    const Primitive inner = FindModel("rdmp").from_json(root.At("rdmp"));
    m.rdmp = *inner.As<RdmpModel>();
    m.options.rdmp = m.rdmp.options;
    m.duration = m.rdmp.duration;
    m.log_goal = root.At("log_goal").Vector(3);
    m.log_range = root.At("log_range").Number();
    if (!(m.log_range > 0.0)) root.At("log_range").Fail("must be > 0");
    if (m.options.form == OrientationForm::kAngularVelocity) {
      const long N = m.rdmp.basis.size();
      m.w_fwd = root.At("weights_fwd").Matrix(3, N);
      m.w_rev = root.At("weights_rev").Matrix(3, N);
      m.angle = root.At("angle").Number();
      m.angle_range = root.At("angle_range").Number();
      m.angle_amplitude = root.At("angle_amplitude").Number();
      m.start_axis = root.At("start_axis").Vector(3);
    }
    m.Validate();
    return MakePrimitive(std::move(m));
  };
  d.options_of = [](const Primitive& p) {
    const PoseModel& m = *p.As<PoseModel>();
    OrientationOptions oo;
    oo.form = m.options.form;
    oo.goal_map = m.options.goal_map;
    oo.norm_tolerance = m.options.columns.norm_tolerance;
    return Merge(RdmpOptionTable().Read(m.rdmp.options), PoseOwnTable().Read(oo));
  };
  return d;
}

ModelDescriptor QuaternionDmpDescriptor() {
  ModelDescriptor d;
  d.name = "quaternion-dmp";
  d.label = "quaternion DMP";
  d.description =
      "Classic quaternion DMP (Ude et al. 2014) with the classic DMP for the positions, one phase: the orientation "
      "baseline; lambda < 0 is its naive reversal";
  d.reversible = false;
  d.options = DmpOptionTable().Specs();
  for (const OptionSpec& s : QdmpOwnTable().Specs()) d.options.push_back(s);
  d.fit_methods = {FitMethod::kLwr, FitMethod::kLeastSquares};
  d.learn = [](const LearnRequest& r, CeresFitSummary*) {
    OptionValues inner, own;
    Split(r.options, DmpOptionTable(), QdmpOwnTable(), &inner, &own);
    QuaternionDmpOptions o;
    o.dmp = DmpOptionTable().Make(inner, "model 'quaternion-dmp'");
    o.dmp.regression.method = r.fit.Regression();
    o.columns.norm_tolerance = QdmpOwnTable().Make(own, "model 'quaternion-dmp'").norm_tolerance;
    QuaternionDmpModel m = LearnQuaternionDmp(r.demos.front(), o);
    m.info.notes.insert(m.info.notes.begin(), r.notes.begin(), r.notes.end());
    return MakePrimitive(std::move(m));
  };
  d.to_json = [](const Primitive& p) {
    const QuaternionDmpModel& m = *p.As<QuaternionDmpModel>();
    json j = CommonToJson(m.representation, m.position_names, m.orientation_names, m.q0, m.qg, m.r0, m.flips,
                          m.options.columns.norm_tolerance, m.info);
    j["dmp"] = FindModel("dmp").to_json(MakePrimitive(m.dmp));
    j["weights"] = MatToJson(m.w);
    j["eta0"] = Vec3ToJson(m.eta0);
    return j;
  };
  d.from_json = [](const JsonReader& root) {
    QuaternionDmpModel m;
    ReadCommon(root, &m, &m.options.columns.norm_tolerance);
    const Primitive inner = FindModel("dmp").from_json(root.At("dmp"));
    m.dmp = *inner.As<DmpModel>();
    m.options.dmp = m.dmp.options;
    m.duration = m.dmp.duration;
    m.w = root.At("weights").Matrix(3, m.dmp.basis.size());
    m.eta0 = root.At("eta0").Vector(3);
    m.Validate();
    return MakePrimitive(std::move(m));
  };
  d.options_of = [](const Primitive& p) {
    const QuaternionDmpModel& m = *p.As<QuaternionDmpModel>();
    OrientationOptions oo;
    oo.norm_tolerance = m.options.columns.norm_tolerance;
    return Merge(DmpOptionTable().Read(m.dmp.options), QdmpOwnTable().Read(oo));
  };
  return d;
}

}  // namespace revdmp
