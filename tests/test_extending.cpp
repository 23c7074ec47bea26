// docs/extending.md, followed literally: a model and an experiment kind
// defined in this file only (no library file touched), registered, and run
// through learn -> save -> load -> rollout -> an accuracy experiment, and a
// config of the new kind with a --set override.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <fstream>
#include <sstream>

#include "model_fixtures.hpp"
#include "revdmp/error.hpp"
#include "revdmp/experiments/experiment.hpp"
#include "revdmp/experiments/experiment_internal.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/models/registry.hpp"
#include "revdmp/workflow/rollout.hpp"
#include "test_util.hpp"

namespace revdmp {
namespace {

// ---- Step 1 of "Add a model": the model, its options and its system ----

/// A straight line from y0 to g along a smoothstep of the phase s in [0, 1]:
/// y = y0 + (g - y0) h(s), h(s) = 3 s^2 - 2 s^3, ds/dt = lambda / T. Reversible
/// (lambda < 0 runs the same line back) and exactly time-scaled.
struct LineOptions {
  double duration_scale = 1.0;  // T = duration_scale * demonstrated duration
};
struct LineModel {
  LineOptions options;
  std::vector<std::string> dof_names;
  double duration = 0.0;
  Eigen::VectorXd y0, g;
  LearnInfo info;
};

class LineSystem : public MovementSystem {
 public:
  explicit LineSystem(const LineModel& m) : m_(m), start_(m.y0), goal_(m.g) {}
  explicit LineSystem(const LineModel&&) = delete;
  int state_size() const override { return 1 + dofs(); }
  void Derivatives(double, const ConstVecRef& x, VecRef xdot) override {
    const double s = x(0);
    const bool moving = (lambda_ > 0.0 && s < 1.0) || (lambda_ < 0.0 && s > 0.0);
    const double sdot = moving ? lambda_ / m_.duration : 0.0;
    const double sc = std::clamp(s, 0.0, 1.0);
    xdot(0) = sdot;
    xdot.tail(dofs()) = (goal_ - start_) * (6.0 * sc * (1.0 - sc) * sdot);
  }
  int dofs() const override { return static_cast<int>(m_.dof_names.size()); }
  const std::vector<std::string>& dof_names() const override { return m_.dof_names; }
  double nominal_duration() const override { return m_.duration; }
  void SetSpeed(double lambda) override { lambda_ = lambda; }
  double speed() const override { return lambda_; }
  void SetStart(const ConstVecRef& y0) override { start_ = y0; }
  void SetGoal(const ConstVecRef& g) override { goal_ = g; }
  const VectorXd& start() const override { return start_; }
  const VectorXd& goal() const override { return goal_; }
  void InitialState(VecRef x) const override {
    x(0) = 0.0;
    x.tail(dofs()) = start_;
  }
  void FinalState(VecRef x) const override {
    x(0) = 1.0;
    x.tail(dofs()) = goal_;
  }
  void PositionsOf(const ConstVecRef& x, VecRef y) const override { y = x.tail(dofs()); }
  double PhaseOf(const ConstVecRef& x) const override { return x(0); }
  int num_roots() const override { return 2; }  // the phase ends, where the right-hand side has a kink
  void Roots(double, const ConstVecRef& x, VecRef r) override {
    r(0) = x(0);
    r(1) = x(0) - 1.0;
  }

 private:
  const LineModel& m_;
  double lambda_ = 1.0;
  VectorXd start_, goal_;
};

// ---- Step 2: the descriptor (options as data, learn, model file) ----

const OptionTable<LineOptions>& LineOptionTable() {
  static const OptionTable<LineOptions> t = [] {
    OptionTable<LineOptions> t;
    t.Add<double>("duration_scale", [](LineOptions& o) -> double& { return o.duration_scale; },
                  "Duration of the line relative to the demonstration's", 0.0, 100.0, true, false);
    return t;
  }();
  return t;
}

ModelDescriptor LineDescriptor() {
  ModelDescriptor d;
  d.name = "line";
  d.label = "straight line";
  d.description = "Test model: a smoothstep line from the start to the goal";
  d.reversible = true;
  d.options = LineOptionTable().Specs();
  d.learn = [](const LearnRequest& r, CeresFitSummary*) {
    const Demonstration& demo = r.demos.front();
    LineModel m;
    m.options = LineOptionTable().Make(r.options, "model 'line'");
    m.dof_names = demo.dof_names;
    m.duration = m.options.duration_scale * demo.duration();
    m.y0 = demo.y.row(0).transpose();
    m.g = demo.y.row(demo.samples() - 1).transpose();
    m.info.source = demo.source;
    m.info.samples = demo.samples();
    m.info.notes = r.notes;
    return Primitive::Make<LineSystem>("line", std::move(m));
  };
  d.to_json = [](const Primitive& p) {
    const LineModel& m = *p.As<LineModel>();
    nlohmann::json j;
    j["dof_names"] = m.dof_names;
    j["duration"] = m.duration;
    j["y0"] = VecToJson(m.y0);
    j["g"] = VecToJson(m.g);
    j["options"] = {{"duration_scale", m.options.duration_scale}};
    j["learn_info"] = InfoToJson(m.info);
    return j;
  };
  d.from_json = [](const JsonReader& r) {
    LineModel m;
    m.dof_names = r.At("dof_names").Strings();
    const long D = static_cast<long>(m.dof_names.size());
    m.duration = r.At("duration").Number();
    m.y0 = r.At("y0").Vector(D);
    m.g = r.At("g").Vector(D);
    m.options.duration_scale = r.At("options").At("duration_scale").Number();
    m.info = ReadInfo(r.At("learn_info"));
    return Primitive::Make<LineSystem>("line", std::move(m));
  };
  d.options_of = [](const Primitive& p) { return LineOptionTable().Read(p.As<LineModel>()->options); };
  return d;
}

// ---- "Add an experiment kind": one function and its descriptor ----

/// End-point error of every selected model, and whether it is within
/// endpoint.tolerance (a fraction of each DOF's range).
ExperimentOutput RunEndpoint(const ParamSet& p, const std::vector<DemoItem>& data, const ExperimentContext&) {
  const double tol = p.Float("endpoint.tolerance");
  if (!(tol > 0.0)) throw InputError("config: endpoint.tolerance must be > 0");
  ExperimentOutput out;
  Table rows;
  rows.name = "endpoint";
  rows.header = {"demo", "model", "end_error_pct", "within"};
  const RolloutOptions integ = RolloutOptionsFrom(p);
  for (const DemoItem& item : data) {
    const std::vector<ModelId> models = SelectedModels(p);
    const ModelSet set = ModelSet::Learn(item.demo, p, models);
    for (const ModelId& m : models) {
      RolloutOptions o = integ;
      o.dt = item.demo.duration() / 100.0;
      auto sys = set.Forward(m);
      const Trajectory tr = Rollout(*sys, o);
      const Eigen::VectorXd range = Ranges(item.demo);
      const Eigen::VectorXd end = tr.y.row(tr.y.rows() - 1).transpose();
      const Eigen::VectorXd g = item.demo.y.row(item.demo.samples() - 1).transpose();
      const double err = ((end - g).array().abs() / range.array()).maxCoeff();
      rows.Add({item.name, m->name, Num(100.0 * err), err <= tol ? "yes" : "no"});
    }
  }
  out.summary = rows;
  out.summary.name = "summary";
  out.metrics.push_back(std::move(rows));
  return out;
}

ExperimentKind EndpointKind() {
  ExperimentKind k;
  k.name = "endpoint";
  k.description = "Test kind: end-point error of each model";
  k.params = {{"tolerance", ParamType::kFloat, 1e-3, {}, "Largest end-point error (fraction of the range)"}};
  k.run = RunEndpoint;
  return k;
}

// Registered once for the whole test binary, as a plugin would be at start-up.
const bool kRegistered = [] {
  RegisterModel(LineDescriptor());
  RegisterExperimentKind(EndpointKind());
  return true;
}();

std::string ReadAll(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Tolerance of the end point: CVODE (rtol 1e-8 per step) on a polynomial
// path of one unit of range; 1e-6 leaves two orders of margin.
constexpr double kEndTolerance = 1e-6;

TEST(Extending, AToyModelRunsThroughLearnSaveLoadRolloutAndAnExperiment) {
  ASSERT_TRUE(kRegistered);
  const Demonstration demo = testing::MonotoneDemo();
  const testing::ScratchDir scratch("revdmp_extending");
  const std::string dir = scratch.path();
  // learn -> save -> load
  const Primitive p = Learn("line", {demo}, {{"duration_scale", 2.0}});
  EXPECT_EQ(p.kind(), "line");
  EXPECT_DOUBLE_EQ(p.duration(), 2.0 * demo.duration());
  SaveModel(dir + "/line.json", p);
  const Primitive q = LoadModel(dir + "/line.json");
  EXPECT_EQ(ModelToJson(q), ModelToJson(p));
  EXPECT_EQ(std::get<double>(*OptionsOf(q).Find("duration_scale")), 2.0);
  // rollout: forward to the goal, then back to the start (it is reversible)
  RolloutOptions o;
  o.dt = 0.01;
  o.schedule = SpeedSchedule::Parse("0:1," + std::to_string(q.duration() + 0.5) + ":-1");
  o.duration = 2.0 * q.duration() + 1.0;
  auto sys = q.MakeSystem();
  const Trajectory tr = Rollout(*sys, o);
  const double range = demo.y(demo.samples() - 1, 0) - demo.y(0, 0);
  const Eigen::Index mid = static_cast<Eigen::Index>(std::lround((q.duration() + 0.5) / o.dt));
  EXPECT_NEAR(tr.y(mid, 0), demo.y(demo.samples() - 1, 0), kEndTolerance * range);
  EXPECT_NEAR(tr.y(tr.y.rows() - 1, 0), demo.y(0, 0), kEndTolerance * range);
  // a bad option value names the option and its bounds
  try {
    Learn("line", {demo}, {{"duration_scale", -1.0}});
    ADD_FAILURE() << "accepted duration_scale = -1";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("duration_scale = -1: must be in (0, 100]"), std::string::npos) << e.what();
  }
  // an accuracy experiment with the new model next to a built-in one
  const std::string cfg = dir + "/accuracy.toml";
  std::ofstream(cfg) << "[experiment]\nkind = \"accuracy\"\nmodels = [\"line\", \"rdmp_two\"]\ntrajectories = 0\n"
                        "[data]\npaths = [\"" + testing::SourcePath("data/pick_place.csv") + "\"]\n"
                        "[line]\nduration_scale = 1.0\n";
  ::testing::internal::CaptureStdout();
  RunExperimentCommand(cfg, dir + "/acc", 1, {}, "test");
  ::testing::internal::GetCapturedStdout();
  const std::string summary = ReadAll(dir + "/acc/metrics/summary.csv");
  EXPECT_NE(summary.find("line,"), std::string::npos) << summary;
  EXPECT_NE(summary.find("rdmp_two,"), std::string::npos) << summary;
  EXPECT_NE(ReadAll(dir + "/acc/config.toml").find("[line]\nduration_scale = 1.0\n"), std::string::npos);
}

TEST(Extending, AToyExperimentKindRunsFromAConfigWithAnOverride) {
  ASSERT_TRUE(kRegistered);
  const testing::ScratchDir scratch("revdmp_extending");
  const std::string dir = scratch.path();
  const std::string cfg = dir + "/endpoint.toml";
  std::ofstream(cfg) << "[experiment]\nkind = \"endpoint\"\nmodels = [\"rdmp_two\", \"line\"]\n"
                        "[data]\npaths = [\"" + testing::SourcePath("data/pick_place.csv") + "\"]\n"
                        "[endpoint]\ntolerance = 0.5\n";
  ::testing::internal::CaptureStdout();
  RunExperimentCommand(cfg, dir + "/out", 1, {}, "test", {"endpoint.tolerance=0.002"});
  ::testing::internal::GetCapturedStdout();
  const std::string rows = ReadAll(dir + "/out/metrics/endpoint.csv");
  EXPECT_NE(rows.find("pick_place.csv#0,rdmp_two,"), std::string::npos) << rows;
  EXPECT_NE(rows.find("pick_place.csv#0,line,"), std::string::npos) << rows;
  const std::string resolved = ReadAll(dir + "/out/config.toml");
  EXPECT_NE(resolved.find("# --set endpoint.tolerance=0.002"), std::string::npos) << resolved;
  EXPECT_NE(resolved.find("[endpoint]\ntolerance = 0.002\n"), std::string::npos) << resolved;
  // The kind's own keys are checked like every other key.
  std::ofstream(cfg) << "[experiment]\nkind = \"endpoint\"\n[endpoint]\ntolerence = 0.5\n";
  EXPECT_THROW(RunExperimentCommand(cfg, dir + "/bad", 1, {}, "test"), InputError);
  EXPECT_THROW(RunExperimentCommand(cfg, dir + "/bad", 1, {}, "test", {"endpoint.nope=1"}), InputError);
  EXPECT_FALSE(testing::Exists(dir + "/bad"));
}

}  // namespace
}  // namespace revdmp
