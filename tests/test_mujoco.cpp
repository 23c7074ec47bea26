// MuJoCo peg-in-hole (experiments/revdmp/experiments/mujoco_sim.hpp,
// docs/mujoco.md): the simulation's validation and the driver's contracts.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <mujoco/mujoco.h>
#include <nlohmann/json.hpp>
#include <cstdlib>

#include "revdmp/error.hpp"
#include "revdmp/experiments/experiment.hpp"
#include "revdmp/experiments/mujoco_sim.hpp"
#include "revdmp/io/demo_io.hpp"
#include "test_util.hpp"

namespace revdmp {
namespace {

using testing::SourcePath;

std::string ScenePath() { return SourcePath("experiments/scenes/peg_in_hole.xml"); }

Demonstration InsertionDemo() {
  DemoLoadOptions lo;
  lo.rate_hz = 125.0;
  return LoadDemonstration(SourcePath("data/insertion_125hz.csv"), lo);
}

std::string ReadText(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::string WriteTemp(const std::string& name, const std::string& text) {
  const std::string path = ::testing::TempDir() + "/" + name;
  std::ofstream(path) << text;
  return path;
}

std::string Replace(std::string s, const std::string& from, const std::string& to) {
  const size_t at = s.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  if (at != std::string::npos) s.replace(at, from.size(), to);
  return s;
}

// The scene as documented in its comments.
TEST(MujocoScene, LoadsTheDocumentedGeometry) {
  const PegScene scene = PegScene::Load(ScenePath());
  EXPECT_NEAR(scene.clearance(), 5e-4, 1e-12);
  EXPECT_NEAR(scene.hole_half_width(), 5.5e-3, 1e-12);
  EXPECT_NEAR(scene.depth(), 0.01, 1e-12);
  EXPECT_DOUBLE_EQ(scene.peg_mass(), 0.5);
  EXPECT_DOUBLE_EQ(scene.timestep(), 5e-4);
  SceneOptions o;
  o.clearance = 2e-4;
  o.timestep = 2.5e-4;
  const PegScene tight = PegScene::Load(ScenePath(), o);
  EXPECT_NEAR(tight.clearance(), 2e-4, 1e-12);
  EXPECT_DOUBLE_EQ(tight.timestep(), 2.5e-4);
}

// A peg resting on the hole's bottom, no controller: the summed contact
// force balances its weight. MuJoCo's soft contacts settle to a static
// equilibrium in which the constraint force equals m g exactly; 2 % allows
// for the residual motion left after 1 s. Penetration: the contact's
// reference-acceleration model gives r ~ g (dmax timeconst)^2 ~ 4e-5 m with
// the scene's solref 0.002 s; stated tolerance 0.1 mm (a fifth of the clearance).
TEST(MujocoPhysics, RestingPegWeighsItsWeight) {
  const PegScene scene = PegScene::Load(ScenePath());
  HolePose hole;  // at the origin, upright
  ImpedanceGains g;
  PegSim sim(scene, hole, g, 30.0, Eigen::Vector3d(0.0, 0.0, -scene.depth() + 1e-3));
  const Eigen::Vector3d none = Eigen::Vector3d::Zero();
  ASSERT_TRUE(sim.Advance(2000, none, none, /*impedance=*/false));  // 1 s: falls 1 mm and settles
  const double weight = scene.peg_mass() * 9.81;
  const Eigen::Vector3d f = sim.raw_force();
  EXPECT_NEAR(f.z(), weight, 0.02 * weight);
  EXPECT_LT(std::hypot(f.x(), f.y()), 0.02 * weight);
  EXPECT_NEAR(sim.force().z(), weight, 0.02 * weight);  // the filter has settled too
  EXPECT_LT(sim.MaxPenetration(), 1e-4);
  EXPECT_GT(sim.MaxPenetration(), 0.0);  // resting on the bottom: in contact
  EXPECT_NEAR(sim.TipInHole().z(), -scene.depth(), 1e-4);
  std::printf("resting peg: F_z = %.5f N (m g = %.5f N), penetration %.3g m\n", f.z(), weight, sim.MaxPenetration());
}

// Free space (the hole 1 m away): the impedance with velocity feedforward
// tracks a minimum-jerk reference of 0.1 m in 1 s. The error obeys
// e'' + 2 w e' + w^2 e = -a_r (w^2 = K/m, critically damped), whose impulse
// response t exp(-w t) is positive with integral 1/w^2: |e| <= max|a_r| m / K
// = 5.77 * 0.1 * 0.5 / 2000 = 0.144 mm. Stated bound: that + 10 % + 10 um (the
// reference is linear between 125 Hz samples; MuJoCo's Euler steps).
TEST(MujocoPhysics, ImpedanceTracksAFreeSpaceReference) {
  const PegScene scene = PegScene::Load(ScenePath());
  HolePose hole;
  hole.top = Eigen::Vector3d(0.0, 0.0, -1.0);
  ImpedanceGains g;
  const Eigen::Vector3d a(0.4, 0.1, 0.3), b(0.45, 0.14, 0.23);  // |b - a| = 0.0949 m
  PegSim sim(scene, hole, g, 30.0, a);
  const double dt = 1.0 / 125.0, T = 1.0;
  auto ref = [&](double t) {
    const double u = std::clamp(t / T, 0.0, 1.0);
    return Eigen::Vector3d(a + (b - a) * (u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)));
  };
  double worst = 0.0, worst_tilt = 0.0;
  for (int k = 0; k < 200; ++k) {  // 1.6 s
    ASSERT_TRUE(sim.Advance(16, ref(k * dt), ref((k + 1) * dt)));
    worst = std::max(worst, (sim.tip() - ref((k + 1) * dt)).norm());
    mjtNum theta[3];
    mju_quat2Vel(theta, sim.data()->xquat + 4 * scene.peg_body(), 1.0);
    worst_tilt = std::max(worst_tilt, std::sqrt(theta[0] * theta[0] + theta[1] * theta[1] + theta[2] * theta[2]));
  }
  const double bound = 1.1 * 5.7735 * (b - a).norm() / (T * T) * scene.peg_mass() / g.stiffness + 1e-5;
  EXPECT_LT(worst, bound);
  EXPECT_LT((sim.tip() - b).norm(), 1e-5);  // at rest at the end
  // The force acts at the tip, l = 0.02 m below the centre of mass: accelerating
  // the peg tilts it against K_r by at most l m max|a_r| / K_r (quasi-static,
  // critically damped: no overshoot), +10 %.
  const double tilt_bound = 1.1 * 0.02 * scene.peg_mass() * 5.7735 * (b - a).norm() / (T * T) / g.rot_stiffness;
  EXPECT_LT(worst_tilt, tilt_bound);
  EXPECT_LT(sim.force().norm(), 1e-12);      // no contact
  std::printf("free-space tracking: max error %.4g m (bound %.4g m), tilt %.3g rad (bound %.3g rad)\n", worst, bound,
              worst_tilt, tilt_bound);
}

TEST(MujocoRetreat, TargetsOnTheTaughtPath) {
  const Demonstration demo = InsertionDemo();
  const TaughtPath taught(demo);
  const double L = taught.s(taught.s.size() - 1);
  const double from = 3.4;
  auto s_at = [&](double t) {  // the path's arc length at a sample time
    const Eigen::Index i = static_cast<Eigen::Index>(std::lround(t * 125.0));
    return taught.s(i);
  };
  EXPECT_EQ(taught.Target(RetreatSpec::Parse("start"), from), 0.0);
  const double t3 = taught.Target(RetreatSpec::Parse("3mm"), from);
  EXPECT_LT(t3, from);
  EXPECT_NEAR(s_at(from) - s_at(t3), 3e-3, 5e-4);  // within one sample's arc length
  const double th = taught.Target(RetreatSpec::Parse("50%"), from);
  EXPECT_NEAR(s_at(th), 0.5 * L, 1e-3);
  // The via point is the detour's apex (y = 0.14 m at about 2 s, data/README.md).
  EXPECT_NEAR(taught.via_time, 2.0, 0.2);
  EXPECT_EQ(taught.Target(RetreatSpec::Parse("via"), from), taught.via_time);
  EXPECT_EQ(taught.Target(RetreatSpec::Parse("via"), 1.0), 1.0);  // never forward
  for (const char* bad : {"5cm", "mm", "-3mm", "0mm", "100%", "x%", "begin", ""})
    EXPECT_THROW(RetreatSpec::Parse(bad), InputError) << bad;
}

TEST(MujocoScene, BadScenesAreRefusedWithTheirCause) {
  auto message = [](const std::string& path, const SceneOptions& o = {}) {
    try {
      PegScene::Load(path, o);
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_NE(message("/nonexistent/peg.xml").find("cannot open"), std::string::npos);
  const std::string xml = ReadText(ScenePath());
  // Malformed XML: MuJoCo's parser message is passed on.
  const std::string broken = WriteTemp("broken.xml", Replace(xml, "</worldbody>", ""));
  const std::string m1 = message(broken);
  EXPECT_NE(m1.find("MuJoCo: "), std::string::npos) << m1;
  EXPECT_NE(m1.find("XML"), std::string::npos) << m1;
  // MJCF that parses but does not compile (unknown attribute value).
  const std::string badattr = WriteTemp("badattr.xml", Replace(xml, "integrator=\"Euler\"", "integrator=\"Verlet\""));
  EXPECT_NE(message(badattr).find("MuJoCo: "), std::string::npos);
  SceneOptions nobody;
  nobody.peg_body = "gripper";
  EXPECT_NE(message(ScenePath(), nobody).find("no body named 'gripper'"), std::string::npos);
  nobody = {};
  nobody.hole_body = "socket";
  EXPECT_NE(message(ScenePath(), nobody).find("no body named 'socket'"), std::string::npos);
  // Clearance <= 0: the +x wall moved 0.5 mm inwards touches the peg.
  const std::string zero = WriteTemp("zero_clearance.xml", Replace(xml, "name=\"px_wall\" size=\"0.005 0.0155 0.00425\" pos=\"0.0105",
                                                                   "name=\"px_wall\" size=\"0.005 0.0155 0.00425\" pos=\"0.0100"));
  EXPECT_NE(message(zero).find("Violated constraint: clearance > 0"), std::string::npos) << message(zero);
  SceneOptions wide;
  wide.clearance = 5e-3;
  EXPECT_NE(message(ScenePath(), wide).find("clearance <= 0.002"), std::string::npos);
  const std::string nowall = WriteTemp("nowall.xml", Replace(xml, "name=\"ny_wall\"", "name=\"ny_side\""));
  EXPECT_NE(message(nowall).find("ny_wall"), std::string::npos);
}

// The driver's inputs, checked before any trial: a ParamSet for the shipped
// insertion demonstration and scene.
struct DriverInput {
  ParamSet p;
  std::vector<DemoItem> data;
  DriverInput() {
    p.Set("experiment.kind", std::string("recovery_mujoco"));
    p.Set("recovery_mujoco.scene", ScenePath());
    p.Set("recovery_mujoco.trials", 3LL);
    p.Set("recovery_mujoco.retreats", std::vector<std::string>{"10mm"});
    p.Set("recovery_mujoco.variants", std::vector<std::string>{"coupled"});
    p.Set("experiment.models", std::vector<std::string>{"dmp_naive", "rdmp_two"});
    p.Set("experiment.trajectories", 1LL);
    data.push_back({"insertion_125hz.csv", InsertionDemo(), {}});
  }
};

std::string Refusal(const DriverInput& in) {
  try {
    RunMujocoRecovery(in.p, in.data, 1);
  } catch (const InputError& e) {
    return e.what();
  }
  return "(accepted)";
}

TEST(MujocoDriver, BadConfigsAreRefusedBeforeAnyTrial) {
  {
    DriverInput in;
    in.p.Set("recovery_mujoco.scene", std::string("/nonexistent/scene.xml"));
    EXPECT_NE(Refusal(in).find("cannot open"), std::string::npos);
  }
  {
    DriverInput in;
    in.p.Set("recovery_mujoco.retreats", std::vector<std::string>{"10mm", "half"});
    EXPECT_NE(Refusal(in).find("retreat 'half'"), std::string::npos);
  }
  {
    DriverInput in;
    in.p.Set("recovery_mujoco.rate", 300.0);  // 1/300 s is not a whole number of 0.5 ms steps
    EXPECT_NE(Refusal(in).find("whole number of MuJoCo timesteps"), std::string::npos);
  }
  {
    DriverInput in;
    in.p.Set("recovery_mujoco.peg_body", std::string("tool"));
    EXPECT_NE(Refusal(in).find("no body named 'tool'"), std::string::npos);
  }
  {
    DriverInput in;
    in.p.Set("recovery_mujoco.threshold", 50.0);
    EXPECT_NE(Refusal(in).find("threshold"), std::string::npos);
  }
  {
    DriverInput in;
    in.p.Set("recovery_mujoco.z_dof", std::string("height"));
    EXPECT_NE(Refusal(in).find("recovery_mujoco.z_dof"), std::string::npos);
  }
}

// Same config and seed: identical metrics and trajectories, on 1 and on 2 threads.
TEST(MujocoDriver, SameConfigAndSeedGiveIdenticalMetrics) {
  DriverInput in;
  const ExperimentOutput a = RunMujocoRecovery(in.p, in.data, 1);
  const ExperimentOutput b = RunMujocoRecovery(in.p, in.data, 2);
  ASSERT_EQ(a.metrics.size(), 1u);
  EXPECT_EQ(a.metrics[0].ToCsv(), b.metrics[0].ToCsv());
  EXPECT_EQ(a.summary.ToCsv(), b.summary.ToCsv());
  ASSERT_EQ(a.trajectories.size(), b.trajectories.size());
  for (size_t i = 0; i < a.trajectories.size(); ++i) EXPECT_EQ(a.trajectories[i].ToCsv(), b.trajectories[i].ToCsv());
  EXPECT_EQ(a.metrics[0].rows.size(), 6u);  // 2 models x 3 trials
  in.p.Set("experiment.seed", 2LL);  // another seed: other holes
  EXPECT_NE(RunMujocoRecovery(in.p, in.data, 2).metrics[0].ToCsv(), a.metrics[0].ToCsv());
}

// provenance.json of a recovery_mujoco run names the loaded MuJoCo library;
// another kind's does not (the entry comes from the kind, not the build).
TEST(MujocoDriver, ProvenanceNamesTheMujocoVersion) {
  const testing::ScratchDir scratch("revdmp_mujoco");
  const std::string dir = scratch.path();
  const std::string config = dir + "/insertion.toml";
  std::ofstream(config) << "[experiment]\nkind = \"recovery_mujoco\"\nmodels = [\"rdmp_two\"]\ntrajectories = 0\n"
                        << "[data]\npaths = [\"" << SourcePath("data/insertion_125hz.csv") << "\"]\ncsv_rate = 125.0\n"
                        << "[recovery_mujoco]\nscene = \"" << ScenePath() << "\"\ntrials = 1\n"
                        << "retreats = [\"via\"]\nvariants = [\"open_loop\"]\n";
  ::testing::internal::CaptureStdout();
  RunExperimentCommand(config, dir + "/out", 1, {}, "test");
  ::testing::internal::GetCapturedStdout();
  const nlohmann::json prov = nlohmann::json::parse(ReadText(dir + "/out/provenance.json"));
  ASSERT_TRUE(prov["libraries"].contains("mujoco")) << prov.dump(2);
  EXPECT_EQ(prov["libraries"]["mujoco"], std::string(mj_versionString()));
  EXPECT_EQ(prov["libraries"]["mujoco"], MujocoVersion());
  EXPECT_TRUE(prov["libraries"].contains("eigen"));  // the framework's libraries stay

  ParamSet accuracy;
  accuracy.Set("experiment.kind", std::string("accuracy"));
  const nlohmann::json other = nlohmann::json::parse(ProvenanceJson(accuracy, "accuracy.toml", 1, 0.0, "test"));
  EXPECT_FALSE(other["libraries"].contains("mujoco"));
}

// Halving MuJoCo's timestep (0.5 -> 0.25 ms, control 125 Hz: 16 -> 32
// substeps) on fixed seeds: each strategy's success rate changes by at most
// kTolerance. The trials are chaotic near a jam (a hole edge, friction), so
// individual outcomes may flip; the rate must not move systematically.
TEST(MujocoPhysics, HalvingTheTimestepKeepsSuccessRates) {
  const Demonstration demo = InsertionDemo();
  ParamSet p;
  std::vector<ModelId> models;
  for (const char* name : {"dmp_naive", "dmp_pair", "rdmp_single", "rdmp_two", "sd"}) models.emplace_back(FindStrategy(name));
  const ModelSet set = ModelSet::Learn(demo, p, models);
  const TaughtPath taught(demo);
  MujocoRecoveryOptions o;
  o.time_limit = 30.0;
  const RetreatSpec retreat = RetreatSpec::Parse("via");
  const int n = 8;
  constexpr double kTolerance = 0.25;  // 2 of 8 trials
  SceneOptions fine;
  fine.timestep = 2.5e-4;
  const PegScene coarse_scene = PegScene::Load(ScenePath()), fine_scene = PegScene::Load(ScenePath(), fine);
  for (ModelId m : models) {
    int ok_coarse = 0, ok_fine = 0;
    for (int trial = 0; trial < n; ++trial) {
      ok_coarse += RunMujocoTrial(coarse_scene, set, m, demo, taught, o, retreat, trial).success;
      ok_fine += RunMujocoTrial(fine_scene, set, m, demo, taught, o, retreat, trial).success;
    }
    std::printf("%-12s success %d/%d at 0.5 ms, %d/%d at 0.25 ms\n", ToString(m).c_str(), ok_coarse, n, ok_fine, n);
    EXPECT_LE(std::abs(ok_coarse - ok_fine), kTolerance * n) << ToString(m);
  }
}

}  // namespace
}  // namespace revdmp
