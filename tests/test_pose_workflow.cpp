// Pose models in the workflow: the orientation error in degrees
// (metrics, `revdmp evaluate`), rollout outputs kept continuous, the
// synthetic pose files of `revdmp synth`, and the experiments' data selection
// and orientation kind.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "revdmp/error.hpp"
#include "revdmp/experiments/experiment.hpp"
#include "revdmp/io/demo_io.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/models/registry.hpp"
#include "revdmp/orientation.hpp"
#include "revdmp/pose.hpp"
#include "revdmp/quaternion.hpp"
#include "revdmp/workflow/metrics.hpp"
#include "revdmp/workflow/prepare.hpp"
#include "revdmp/workflow/rollout.hpp"
#include "revdmp/workflow/synth.hpp"
#include "test_util.hpp"

namespace revdmp {
namespace {

constexpr double kDeg = M_PI / 180.0;
// The bounds on the real data (as tests/test_orientation.cpp).
constexpr double kOrientRmseDeg = 0.5;
constexpr double kOrientMaxDeg = 2.0;
constexpr double kRetraceDeg = 0.5;

std::string ReadFile(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

// Every sample of the rollout turned by a known angle about a varying axis:
// the reported error is that angle, whichever representation and whichever
// representative (flipped rotation vector, negated quaternion) is written.
TEST(PoseWorkflow, OrientationErrorIsTheAngleOfQdemoInverseQ) {
  for (bool quaternion : {false, true}) {
    std::vector<std::string> notes;
    const Demonstration demo = WithContinuousOrientation(quaternion ? SynthPoseReturn(1) : SynthPoseCrossingPi(1), &notes);
    const OrientationOutput o{3, quaternion ? 4 : 3};
    const auto rep = quaternion ? OrientationRepresentation::kQuaternion : OrientationRepresentation::kRotationVector;
    const double theta = 10.0 * kDeg;
    Eigen::MatrixXd y = demo.y;
    for (int k = 0; k < demo.samples(); ++k) {
      const Quat qd = OutputOrientation(demo.y, k, o, "demo");
      const Eigen::Vector3d axis = Eigen::Vector3d(std::cos(0.01 * k), std::sin(0.01 * k), 0.5).normalized();
      const Quat q = QuatMultiply(qd, QuatExp(theta * axis));
      // Odd samples written as the other representative (far from the demo's numbers).
      const Quat ref = k % 2 ? Quat(-qd) : qd;
      const Eigen::Vector3d r_ref = k % 2 ? Eigen::Vector3d(-demo.y.row(k).segment<3>(3).transpose()) :
                                            Eigen::Vector3d(demo.y.row(k).segment<3>(3).transpose());
      Eigen::VectorXd row = y.row(k).transpose();
      EncodeOrientation(rep, q, ref, r_ref, row.data() + 3);
      y.row(k) = row.transpose();
    }
    const OrientationErrors e = CompareOrientation(demo, y, o);
    // QuatAngle is accurate to ~1e-15 rad: 1e-9 deg leaves room for the
    // round-off of the products above.
    EXPECT_NEAR(e.rmse_deg, 10.0, 1e-9) << quaternion;
    EXPECT_NEAR(e.max_deg, 10.0, 1e-9) << quaternion;
    EXPECT_NEAR(e.end_deg, 10.0, 1e-9) << quaternion;
    EXPECT_EQ(e.name, quaternion ? "qw..qz" : "rx..rz");
    // The same rotations as other representatives: no error.
    Eigen::MatrixXd same = demo.y;
    if (quaternion) same.rightCols(4) *= -1.0;
    else
      for (int k = 0; k < demo.samples(); ++k) {
        const Eigen::Vector3d r = same.row(k).tail<3>().transpose();
        same.row(k).tail<3>() = (r - 2.0 * M_PI * r.normalized()).transpose();
      }
    EXPECT_LE(CompareOrientation(demo, same, o).max_deg, 1e-9);
  }
  // A quaternion far off unit norm is refused, naming the sample.
  const Demonstration q = SynthPoseReturn(1);
  Eigen::MatrixXd bad = q.y;
  bad(7, 3) *= 1.5;
  try {
    CompareOrientation(q, bad, {3, 4});
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("rollout sample 8"), std::string::npos) << e.what();
  }
}

// Reproduce() reports the orientation for a pose model (within the issue's
// bounds) and none for a position model.
TEST(PoseWorkflow, ReproduceReportsOrientationOnlyForPoseModels) {
  std::vector<std::string> notes;
  const Demonstration demo = WithContinuousOrientation(SynthPoseCrossingPi(1), &notes);
  for (const char* kind : {"pose", "quaternion-dmp"}) {
    const Primitive p = Learn(kind, {demo});
    auto sys = p.MakeSystem();
    ASSERT_TRUE(sys->orientation_output().any()) << kind;
    EXPECT_EQ(sys->orientation_output().first, 3);
    const Reproduction r = Reproduce(*sys, demo, RolloutOptions{});
    ASSERT_TRUE(r.orientation.has_value()) << kind;
    EXPECT_LE(r.orientation->rmse_deg, kOrientRmseDeg) << kind;
    EXPECT_LE(r.orientation->max_deg, kOrientMaxDeg) << kind;
    EXPECT_EQ(r.dofs.size(), 6u);
  }
  const Demonstration pos = LoadCsv(testing::SourcePath("data/pick_place.csv"));
  const Primitive p = Learn("rdmp", {pos});
  auto sys = p.MakeSystem();
  EXPECT_FALSE(sys->orientation_output().any());
  EXPECT_FALSE(Reproduce(*sys, pos, RolloutOptions{}).orientation.has_value());
}

// `revdmp evaluate` on a ur_pose file prints the orientation error in
// degrees, the numbers Reproduce() gives; a position model's output has no
// orientation line.
TEST(PoseWorkflowRealData, EvaluatePrintsOrientationDegreesOnUrPose) {
  REVDMP_REQUIRE_DATA();
  const std::string csv = testing::DataDir() + "/ur_pose/task_up_3.csv";
  const testing::ScratchDir scratch("revdmp_pose_workflow_evaluate");
  const std::string dir = scratch.path();
  for (const char* kind : {"pose", "quaternion-dmp"}) {
    const std::string model = dir + "/" + kind + ".json";
    testing::CliResult r = testing::RunCli("learn " + csv + " --model " + kind + " -o " + model);
    ASSERT_EQ(r.code, 0) << r.out;
    r = testing::RunCli("evaluate " + model + " " + csv);
    ASSERT_EQ(r.code, 0) << r.out;
    const auto at = r.out.find("orientation rx..rz (angle of q_demo^-1 q): RMSE ");
    ASSERT_NE(at, std::string::npos) << r.out;
    double rmse = NAN, max = NAN, end = NAN;
    ASSERT_EQ(std::sscanf(r.out.c_str() + at, "orientation rx..rz (angle of q_demo^-1 q): RMSE %lf deg, max %lf deg, end %lf deg",
                          &rmse, &max, &end), 3) << r.out;
    EXPECT_LE(rmse, kOrientRmseDeg) << kind;
    EXPECT_LE(max, kOrientMaxDeg) << kind;
    EXPECT_LE(rmse, max);
    // The same numbers in process (printed with 4 decimals).
    std::vector<std::string> notes;
    const Demonstration demo = PrepareDemonstration(csv, {}, &notes);
    auto sys = LoadModel(model).MakeSystem();
    const Reproduction rep = Reproduce(*sys, demo, RolloutOptions{});
    EXPECT_NEAR(rmse, rep.orientation->rmse_deg, 6e-5) << kind;
    EXPECT_NEAR(max, rep.orientation->max_deg, 6e-5) << kind;
    EXPECT_NEAR(end, rep.orientation->end_deg, 6e-5) << kind;
    std::printf("evaluate %s on task_up_3: orientation RMSE %.4f deg, max %.4f deg, end %.4f deg\n", kind, rmse, max, end);
  }
  const std::string model = dir + "/rdmp.json";
  ASSERT_EQ(testing::RunCli("learn " + testing::SourcePath("data/pick_place.csv") + " -o " + model).code, 0);
  const testing::CliResult r = testing::RunCli("evaluate " + model + " " + testing::SourcePath("data/pick_place.csv"));
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_EQ(r.out.find("orientation"), std::string::npos) << r.out;
}

// A rollout sent to a goal orientation about pi away from the start: each
// sample encoded on its own (the rotation vector nearest the start's, as
// PositionsOf writes it) jumps by about 2 pi where the path passes the far
// side of the ball; the rollout driver's output stays continuous and is the
// same rotation at every sample.
TEST(PoseWorkflow, RolloutKeepsRotationVectorContinuousFarFromStart) {
  std::vector<std::string> notes;
  const Demonstration demo = WithContinuousOrientation(SynthPoseCrossingPi(1), &notes);
  const Primitive p = Learn("pose", {demo});
  const PoseModel& m = *p.As<PoseModel>();
  int flipping = 0;
  for (int axis = 0; axis < 3; ++axis) {
    auto sys = p.MakeSystem();
    const OrientationOutput o = sys->orientation_output();
    // Goal: the start turned by 179 deg, so that the path travels about pi.
    const Quat goal_q = QuatMultiply(m.q0, QuatExp(179.0 * kDeg * Eigen::Vector3d::Unit(axis)));
    Eigen::VectorXd goal = demo.y.row(demo.samples() - 1).transpose();
    EncodeOrientation(OrientationRepresentation::kRotationVector, goal_q, m.q0, m.r0, goal.data() + 3);
    RolloutOptions ro;
    ro.dt = 0.004;
    ro.goal = goal;
    const Trajectory tr = Rollout(*sys, ro);
    Eigen::VectorXd y(sys->dofs());
    double raw_step = 0.0, step = 0.0, same = 0.0;
    Eigen::Vector3d prev_raw;
    for (Eigen::Index k = 0; k < tr.t.size(); ++k) {
      sys->PositionsOf(tr.state.row(k).transpose(), y);
      const Eigen::Vector3d raw = y.segment<3>(3);
      const Eigen::Vector3d out = tr.y.row(k).segment<3>(3).transpose();
      if (k > 0) {
        raw_step = std::max(raw_step, (raw - prev_raw).norm());
        step = std::max(step, (out - tr.y.row(k - 1).segment<3>(3).transpose()).norm());
      }
      prev_raw = raw;
      same = std::max(same, QuatAngle(QuatExp(raw), OutputOrientation(tr.y, k, o, "rollout")));
    }
    EXPECT_LE(QuatAngle(OutputOrientation(tr.y, tr.t.size() - 1, o, "end"), goal_q) / kDeg, 0.1) << axis;
    // Angular speed below 3 rad/s here: 4 ms steps move the vector by well
    // under 0.1 (its Jacobian near pi stays below ~2); a flip moves it by > pi.
    EXPECT_LT(step, 0.1) << "axis " << axis;
    EXPECT_LE(same, 1e-9) << "axis " << axis;
    flipping += raw_step > M_PI;
    std::printf("axis %d: largest output step %.4f, per-sample encoding %.4f\n", axis, step, raw_step);
  }
  EXPECT_GE(flipping, 1) << "no goal made the per-sample encoding flip: the scenario does not test continuity";
}

// `revdmp synth` writes the two pose demonstrations beside the position
// ones, labelled synthetic; they load and split as generated (the flip at pi,
// the quaternion's sign changes), and the committed data/ is what the
// generator writes with seed 1.
TEST(PoseWorkflow, SynthWritesPoseDemonstrations) {
  const testing::ScratchDir scratch("revdmp_pose_workflow_synth");
  const std::string dir = scratch.path();
  const testing::CliResult r = testing::RunCli("synth " + dir);
  ASSERT_EQ(r.code, 0) << r.out;
  for (const char* f : {"insertion_125hz.csv", "pick_place.csv", "pose_crossing_pi.csv", "pose_return.csv"}) {
    const std::string text = ReadFile(dir + "/" + f);
    EXPECT_EQ(text.rfind("# SYNTHETIC data made by `revdmp synth` (seed 1)", 0), 0u) << f;
    EXPECT_EQ(text, ReadFile(testing::SourcePath(std::string("data/") + f))) << f << ": data/ is not the generator's output";
  }
  std::vector<std::string> notes;
  const Demonstration cross = LoadCsv(dir + "/pose_crossing_pi.csv");
  EXPECT_EQ(cross.dof_names, (std::vector<std::string>{"x", "y", "z", "rx", "ry", "rz"}));
  const PoseDemonstration a = SplitPose(cross, {}, &notes);
  EXPECT_EQ(a.flips, 1);
  const Demonstration ret = LoadCsv(dir + "/pose_return.csv");
  EXPECT_EQ(ret.dof_names, (std::vector<std::string>{"x", "y", "z", "qw", "qx", "qy", "qz"}));
  const PoseDemonstration b = SplitPose(ret, {}, &notes);
  // Every 10th sample (k = 5, 15, ...) negated: two sign changes each.
  int negated = 0;
  for (int k = 5; k < ret.samples(); k += 10) negated += k + 1 < ret.samples() ? 2 : 1;
  EXPECT_EQ(b.flips, negated);
  // The files hold the generator's samples to their 6 decimals.
  const Demonstration gen = SynthPoseCrossingPi(1);
  EXPECT_LE((cross.y - gen.y).cwiseAbs().maxCoeff(), 5e-7 + 1e-15);
  EXPECT_LE((cross.t - gen.t).cwiseAbs().maxCoeff(), 5e-7 + 1e-15);
}

std::vector<std::vector<std::string>> ReadCsvRows(const std::string& path) {
  std::vector<std::vector<std::string>> rows;
  std::istringstream in(ReadFile(path));
  std::string line;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::string cell;
    std::istringstream ls(line);
    while (std::getline(ls, cell, ',')) cells.push_back(cell);
    rows.push_back(cells);
  }
  return rows;
}

std::string WriteConfig(const std::string& dir, const std::string& kind, const std::string& extra) {
  const std::string path = dir + "/" + kind + ".toml";
  std::ofstream(path) << "[experiment]\nkind = \"" << kind << "\"\n" << extra << "[data]\npaths = [\""
                      << testing::SourcePath("data") << "\"]\n[rollout]\nsamples = 200\n";
  return path;
}

// Position experiments skip the pose files of data/ with a note; the
// orientation kind takes only them and measures the reversible pose model
// against the quaternion DMP's naive reversal.
TEST(PoseWorkflow, ExperimentsSelectPoseOrPositionData) {
  const testing::ScratchDir scratch("revdmp_pose_workflow_experiments");
  const std::string dir = scratch.path();
  ::testing::internal::CaptureStdout();
  RunExperimentCommand(WriteConfig(dir, "accuracy", "models = [\"rdmp_two\"]\n"), dir + "/acc", 2, {}, "test");
  RunExperimentCommand(WriteConfig(dir, "orientation", "models = [\"pose\", \"quaternion-dmp\"]\n"), dir + "/ori", 2, {},
                       "test");
  ::testing::internal::GetCapturedStdout();
  const std::string acc_notes = ReadFile(dir + "/acc/notes.txt");
  EXPECT_NE(acc_notes.find("data/pose_crossing_pi.csv#0 skipped: orientation columns"), std::string::npos) << acc_notes;
  EXPECT_NE(acc_notes.find("data/pose_return.csv#0 skipped: orientation columns"), std::string::npos) << acc_notes;
  EXPECT_NE(acc_notes.find("demonstrations: 2"), std::string::npos) << acc_notes;
  // `revdmp demo` (the main job's per-file table) lists the poses as skipped, not failed.
  const testing::CliResult demo = testing::RunCli("demo " + testing::SourcePath("data"));
  EXPECT_EQ(demo.code, 0) << demo.out;
  EXPECT_NE(demo.out.find("pose_return.csv: skipped: orientation columns"), std::string::npos) << demo.out;
  EXPECT_NE(demo.out.find("pick_place.csv                     rdmp"), std::string::npos) << demo.out;
  const std::string ori_notes = ReadFile(dir + "/ori/notes.txt");
  EXPECT_NE(ori_notes.find("data/pick_place.csv#0 skipped: no orientation columns"), std::string::npos) << ori_notes;
  EXPECT_NE(ori_notes.find("demonstrations: 2"), std::string::npos) << ori_notes;
  EXPECT_TRUE(testing::Exists(dir + "/ori/config.toml"));
  EXPECT_TRUE(testing::Exists(dir + "/ori/provenance.json"));

  const auto rows = ReadCsvRows(dir + "/ori/metrics/orientation.csv");
  ASSERT_EQ(rows.size(), 5u);  // header + 2 demos x 2 models
  EXPECT_EQ(rows[0], (std::vector<std::string>{"demo", "model", "pos_rmse_pct", "pos_max_pct", "orient_rmse_deg",
                                               "orient_max_deg", "retrace_deg", "back_at_start_deg",
                                               "backward_rmse_deg", "backward_max_deg", "status"}));
  for (size_t i = 1; i < rows.size(); ++i) {
    const auto& r = rows[i];
    if (r[1] == "pose") {
      EXPECT_EQ(r[10], "ok") << r[0];
      EXPECT_LE(std::stod(r[4]), kOrientRmseDeg) << r[0];
      EXPECT_LE(std::stod(r[5]), kOrientMaxDeg) << r[0];
      EXPECT_LE(std::stod(r[6]), kRetraceDeg) << r[0];
      EXPECT_LE(std::stod(r[7]), kRetraceDeg) << r[0];
      EXPECT_LE(std::stod(r[8]), kOrientRmseDeg) << r[0];
      EXPECT_LE(std::stod(r[9]), kOrientMaxDeg) << r[0];
    } else {
      // The naive reversal (tau negated: negative damping) from rest at the
      // goal does not follow the reversed demonstration, or its state stops
      // being finite (a row with the failure, the errors inf).
      EXPECT_TRUE(r[10] == "ok" || r[10].find("backward from the goal failed: ") != std::string::npos) << r[10];
      EXPECT_GT(std::stod(r[9]), 10.0 * kOrientMaxDeg) << r[0];
    }
  }
  const auto goals = ReadCsvRows(dir + "/ori/metrics/orientation_goals.csv");
  ASSERT_EQ(goals.size(), 1u + 2 * 2 * 3 * 3);  // demos x models x angles x axes
  for (size_t i = 1; i < goals.size(); ++i)
    if (goals[i][1] == "pose") {
      EXPECT_LE(std::stod(goals[i][4]), kOrientMaxDeg) << goals[i][0] << " " << goals[i][2];
    }
}

}  // namespace
}  // namespace revdmp
