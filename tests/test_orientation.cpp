// Orientation: quaternion maps, orientation columns, the reversible pose
// model (both orientation forms) and the classic quaternion DMP baseline, on
// synthetic poses and on every ur_pose demonstration ($REVDMP_DATA_DIR).
#include <gtest/gtest.h>

#include <cmath>
#include <algorithm>
#include <cstdio>
#include <random>

#include "model_fixtures.hpp"
#include "revdmp/error.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/models/registry.hpp"
#include "revdmp/fixed_step.hpp"
#include "revdmp/io/demo_io.hpp"
#include "revdmp/orientation.hpp"
#include "revdmp/orientation_dmp.hpp"
#include "revdmp/pose.hpp"
#include "revdmp/quaternion.hpp"
#include "revdmp/rdmp.hpp"
#include "revdmp/workflow/metrics.hpp"
#include "revdmp/workflow/rollout.hpp"
#include "revdmp/workflow/synth.hpp"
#include "test_util.hpp"

namespace revdmp {
namespace {

constexpr double kDeg = M_PI / 180.0;
// Unit norm along a rollout: q = q_s exp(xi) is a product of two unit
// quaternions computed in double, so its norm is 1 to a few ulps (~1e-16);
// 1e-12 leaves four orders of magnitude and fails at once for a quaternion
// integrated in R^4 by RK4 (drift O(h^4) per unit time).
constexpr double kUnitNorm = 1e-12;
// Issue bounds on the real data.
constexpr double kRobotRmsePct = 2.0;     // positions, as tests/test_real_data.cpp
constexpr double kOrientRmseDeg = 0.5;
constexpr double kOrientMaxDeg = 2.0;
constexpr double kRetraceDeg = 0.5;

const char* kUrFiles[] = {"task_down_2", "task_down_3", "task_down_4", "task_down_5", "task_down_6",
                          "task_down_with_force_0", "task_down_with_force_2", "task_down_with_force_3",
                          "task_down_with_force_4", "task_down_with_force_5", "task_up_3", "task_up_4",
                          "task_up_5", "task_up_18", "task_up_19"};

Quat RandomUnit(std::mt19937& rng) {
  std::normal_distribution<double> n;
  Quat q(n(rng), n(rng), n(rng), n(rng));
  return q / q.norm();
}

TEST(Orientation, ExpLogRoundTripNearZeroAndPi) {
  const Eigen::Vector3d u = Eigen::Vector3d(1.0, -2.0, 0.5).normalized();
  for (double theta : {0.0, 1e-12, 1e-8, 1e-5, 1e-4, 0.3, 2.0, M_PI - 1e-4, M_PI - 1e-9, M_PI - 1e-13}) {
    const Eigen::Vector3d r = theta * u;
    const Quat q = QuatExp(r);
    EXPECT_NEAR(q.norm(), 1.0, 1e-15) << theta;
    const Eigen::Vector3d back = QuatLog(q);
    // Relative accuracy near 0; absolute 1e-15 rad (a few ulps of pi) near pi.
    EXPECT_LE((back - r).norm(), 4e-16 * std::max(1.0, theta)) << theta;
    EXPECT_NEAR(QuatLog(-q).norm(), theta, 4e-16 * std::max(1.0, theta)) << "sign-invariant " << theta;
  }
  // Beyond pi the log returns the shorter vector the other way.
  const Eigen::Vector3d r = (M_PI + 0.1) * u;
  EXPECT_NEAR((QuatLog(QuatExp(r)) - (-(M_PI - 0.1) * u)).norm(), 0.0, 1e-14);
  std::mt19937 rng(3);
  for (int i = 0; i < 1000; ++i) {
    const Quat q = RandomUnit(rng);
    const Quat back = QuatExp(QuatLog(q));
    EXPECT_LE(QuatAngle(q, back), 1e-14);
  }
}

TEST(Orientation, AngleAccurateAtZeroAndPi) {
  const Eigen::Vector3d u = Eigen::Vector3d(0.3, 0.4, -0.2).normalized();
  const Quat a = QuatExp(Eigen::Vector3d(0.1, 0.2, 0.3));
  for (double theta : {1e-10, 1e-6, 1.0, M_PI - 1e-6, M_PI - 1e-10}) {
    const Quat b = QuatMultiply(a, QuatExp(theta * u));
    EXPECT_NEAR(QuatAngle(a, b), theta, 1e-15 + 1e-12 * theta) << theta;
    EXPECT_NEAR(QuatAngle(a, -b), theta, 1e-15 + 1e-12 * theta) << "sign-invariant";
  }
}

TEST(Orientation, JacobiansInverseAndDerivative) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  for (int i = 0; i < 50; ++i) {
    Eigen::Vector3d r(U(rng), U(rng), U(rng));
    r *= (i % 5 == 0 ? 1e-6 : 3.0) / r.norm() * std::abs(U(rng));
    EXPECT_LE((RightJacobian(r) * RightJacobianInverse(r) - Eigen::Matrix3d::Identity()).norm(), 1e-12);
    EXPECT_LE((LeftJacobian(r) * LeftJacobianInverse(r) - Eigen::Matrix3d::Identity()).norm(), 1e-12);
    // omega_body = J_r(r) dr/dt: compare with 2 log(q(t)^-1 q(t + h)) / h.
    const Eigen::Vector3d rd(U(rng), U(rng), U(rng));
    const double h = 1e-6;
    const Quat q1 = QuatExp(r - 0.5 * h * rd), q2 = QuatExp(r + 0.5 * h * rd);
    const Eigen::Vector3d wb = QuatLog(QuatMultiply(QuatConjugate(q1), q2)) / h;
    const Eigen::Vector3d ww = QuatLog(QuatMultiply(q2, QuatConjugate(q1))) / h;
    EXPECT_LE((wb - RightJacobian(r) * rd).norm(), 1e-8 * (1.0 + rd.norm())) << r.transpose();
    EXPECT_LE((ww - LeftJacobian(r) * rd).norm(), 1e-8 * (1.0 + rd.norm())) << r.transpose();
  }
}

// A rotation about a fixed axis from 2.9 to 3.4 rad: its shortest rotation
// vectors flip once, at pi, to the other side of the ball.
Eigen::MatrixXd CrossingPi(int K, Eigen::MatrixXd* shortest) {
  const Eigen::Vector3d u = Eigen::Vector3d(0.6, 0.8, 0.0);
  Eigen::MatrixXd q(K, 4);
  shortest->resize(K, 3);
  for (int k = 0; k < K; ++k) {
    const double theta = 2.9 + 0.5 * k / (K - 1);
    q.row(k) = QuatExp(theta * u).transpose();
    shortest->row(k) = QuatLog(q.row(k).transpose()).transpose();
  }
  return q;
}

TEST(Orientation, RotationVectorFlipsAndQuaternionSignsMadeContinuous) {
  Eigen::MatrixXd r;
  Eigen::MatrixXd q = CrossingPi(101, &r);
  double raw_jump = 0.0;
  for (int k = 1; k < r.rows(); ++k) raw_jump = std::max(raw_jump, (r.row(k) - r.row(k - 1)).norm());
  ASSERT_GT(raw_jump, 5.0) << "the fixture must flip";
  Eigen::MatrixXd rc = r;
  EXPECT_EQ(MakeRotationVectorsContinuous(rc), 1);
  for (int k = 1; k < rc.rows(); ++k) {
    EXPECT_LE((rc.row(k) - rc.row(k - 1)).norm(), 0.5 / 100 + 1e-12);
    EXPECT_LE(QuatAngle(QuatExp(rc.row(k).transpose()), q.row(k).transpose()), 1e-14) << "same rotation";
  }
  // Signs: negate every third quaternion.
  Eigen::MatrixXd qs = q;
  int negated = 0;
  for (int k = 0; k < qs.rows(); ++k)
    if (k % 3 == 1) { qs.row(k) *= -1.0; ++negated; }
  const int changes = MakeQuaternionSignsContinuous(qs);
  EXPECT_GT(changes, 0);
  for (int k = 1; k < qs.rows(); ++k) EXPECT_GT(qs.row(k).dot(qs.row(k - 1)), 0.99);
}

// A synthetic pose: positions of the insertion fixture and an orientation
// whose angle crosses pi (rotation-vector columns as a UR logs them), or
// given as quaternions.
Demonstration PoseDemo(bool quaternion, double T = 3.0, int K = 601) {
  Demonstration d = testing::InsertionDemo(T, K);
  const Eigen::Vector3d u = Eigen::Vector3d(0.2, 0.9, 0.3).normalized();
  const Eigen::Vector3d v = Eigen::Vector3d(1.0, 0.0, -0.3).normalized();
  const int P = d.dofs();
  d.y.conservativeResize(K, P + (quaternion ? 4 : 3));
  for (int k = 0; k < K; ++k) {
    const double s = testing::MinJerk(d.t(k) / T);
    const Quat q = QuatMultiply(QuatExp((2.95 + 0.4 * s) * u), QuatExp(0.3 * std::sin(M_PI * s) * v));
    if (quaternion) {
      d.y.row(k).tail<4>() = (k % 2 ? -q : q).transpose();  // both signs on purpose
    } else {
      d.y.row(k).tail<3>() = QuatLog(q).transpose();  // shortest: flips at pi
    }
  }
  for (const char* n : quaternion ? std::vector<const char*>{"qw", "qx", "qy", "qz"}
                                  : std::vector<const char*>{"rx", "ry", "rz"})
    d.dof_names.push_back(n);
  d.source = quaternion ? "synthetic quaternion pose" : "synthetic rotation-vector pose";
  return d;
}

TEST(Orientation, SplitRecognisesColumnsCountsFlipsAndChecksNorms) {
  std::vector<std::string> notes;
  const PoseDemonstration r = SplitPose(PoseDemo(false), {}, &notes);
  EXPECT_EQ(r.representation, OrientationRepresentation::kRotationVector);
  EXPECT_EQ(r.positions.dof_names, (std::vector<std::string>{"x", "y", "z"}));
  EXPECT_EQ(r.flips, 1);
  ASSERT_EQ(notes.size(), 1u);
  EXPECT_NE(notes[0].find("1 rotation-vector flip(s)"), std::string::npos) << notes[0];
  const PoseDemonstration q = SplitPose(PoseDemo(true), {}, &notes);
  EXPECT_EQ(q.representation, OrientationRepresentation::kQuaternion);
  EXPECT_EQ(q.flips, 600);  // every other sample was negated
  for (int k = 0; k < q.q.rows(); ++k) {
    EXPECT_LE(QuatAngle(q.q.row(k).transpose(), r.q.row(k).transpose()), 1e-12);
    if (k) {
      EXPECT_GT(q.q.row(k).dot(q.q.row(k - 1)), 0.0);
    }
  }
  // Norms: within the tolerance normalised (and counted), beyond it refused with the sample.
  Demonstration d = PoseDemo(true);
  d.y.row(10).tail<4>() *= 1.0 + 5e-4;
  const PoseDemonstration n = SplitPose(d, {}, &notes);
  EXPECT_GE(n.normalised, 1);
  EXPECT_NEAR(n.q.row(10).norm(), 1.0, 1e-15);
  d.y.row(10).tail<4>() *= 1.01;
  try {
    SplitPose(d, {}, &notes);
    ADD_FAILURE() << "a quaternion 1 % off unit norm was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("sample 11"), std::string::npos) << e.what();
  }
  // Named columns; missing ones named in the error.
  Demonstration other = PoseDemo(false);
  other.dof_names = {"x", "y", "z", "a", "b", "c"};
  EXPECT_THROW(SplitPose(other, {}, &notes), InputError);
  OrientationColumns cols;
  cols.names = {"a", "b", "c"};
  EXPECT_EQ(SplitPose(other, cols, &notes).flips, 1);
  cols.names = {"a", "b", "w"};
  EXPECT_THROW(SplitPose(other, cols, &notes), InputError);
}

PoseOptions Form(OrientationForm f) {
  PoseOptions o;
  o.form = f;
  return o;
}

// Forward rollout at the demonstration's own time stamps, RK4 at <= 1 ms.
struct PoseRun {
  Eigen::VectorXd t;
  Eigen::MatrixXd y, state;
  std::vector<Quat> q;
};

template <typename System>
PoseRun Integrate(System& sys, const Eigen::VectorXd& x0, const Eigen::VectorXd& times, double lambda) {
  sys.SetSpeed(lambda);
  // Steps of 1 ms of phase time: 1 ms / |lambda| (so that runs at different
  // speeds take the same steps in phase time).
  FixedStepIntegrator rk4(FixedStepMethod::kRk4, lambda == 0.0 ? 0.001 : 0.001 / std::abs(lambda));
  PoseRun r;
  r.t = times;
  r.y.resize(times.size(), sys.dofs());
  r.state.resize(times.size(), sys.state_size());
  rk4.Reset(sys, times(0), x0);
  Eigen::VectorXd x = x0, y(sys.dofs());
  for (Eigen::Index k = 0; k < times.size(); ++k) {
    if (k > 0) {
      const IntegratorStatus st = rk4.IntegrateTo(times(k), x);
      EXPECT_TRUE(st.ok) << st.message;
    }
    sys.PositionsOf(x, y);
    r.y.row(k) = y.transpose();
    r.state.row(k) = x.transpose();
    r.q.push_back(sys.OrientationOf(x));
  }
  return r;
}

double MaxNormError(const PoseRun& r) {
  double e = 0.0;
  for (const Quat& q : r.q) e = std::max(e, std::abs(q.norm() - 1.0));
  return e;
}

struct Accuracy {
  double pos_rmse_pct = 0.0, rmse_deg = 0.0, max_deg = 0.0, retrace_deg = 0.0, norm = 0.0;
};

// Reproduction and retrace of one demonstration by the pose model `form`.
Accuracy Measure(const Demonstration& demo, OrientationForm form) {
  const PoseModel m = LearnPose(demo, Form(form));
  PoseSystem sys(m);
  const PoseDemonstration pd = SplitPose(demo, {}, nullptr);
  Eigen::VectorXd x0(sys.state_size());
  sys.InitialState(x0);
  const Eigen::VectorXd times = demo.t.array() - demo.t(0);
  const PoseRun fwd = Integrate(sys, x0, times, 1.0);
  Accuracy a;
  const std::vector<DofErrors> pe =
      CompareToDemonstration(pd.positions, fwd.y.leftCols(pd.positions.dofs()));
  for (const auto& e : pe) a.pos_rmse_pct = std::max(a.pos_rmse_pct, e.rmse_pct());
  double sq = 0.0;
  for (int k = 0; k < demo.samples(); ++k) {
    const double e = QuatAngle(pd.q.row(k).transpose(), fwd.q[static_cast<size_t>(k)]) / kDeg;
    sq += e * e;
    a.max_deg = std::max(a.max_deg, e);
  }
  a.rmse_deg = std::sqrt(sq / demo.samples());
  // Reverse from where the forward run ended: lambda = -1 for T retraces it.
  Eigen::VectorXd times_back = times;
  const Eigen::VectorXd xT = fwd.state.row(fwd.state.rows() - 1).transpose();
  const PoseRun back = Integrate(sys, xT, times_back, -1.0);
  const Eigen::Index K = times.size();
  for (Eigen::Index k = 0; k < K; ++k) {
    // back at time T - t_j is compared with fwd at t_j: back's samples are at t_k, so
    // fwd at T - t_k is interpolated between neighbours (stamps jitter).
    const double target = times(K - 1) - times(k);
    Eigen::Index j = 0;
    while (j + 1 < K && times(j + 1) < target) ++j;
    const Eigen::Index j2 = std::min<Eigen::Index>(j + 1, K - 1);
    const double u = j2 == j ? 0.0 : std::clamp((target - times(j)) / (times(j2) - times(j)), 0.0, 1.0);
    const Quat qa = fwd.q[static_cast<size_t>(j)], qb = fwd.q[static_cast<size_t>(j2)];
    const Quat qi = QuatMultiply(qa, QuatExp(u * QuatLog(QuatMultiply(QuatConjugate(qa), qb))));
    a.retrace_deg = std::max(a.retrace_deg, QuatAngle(qi, back.q[static_cast<size_t>(k)]) / kDeg);
  }
  a.norm = std::max(MaxNormError(fwd), MaxNormError(back));
  return a;
}

TEST(Orientation, SyntheticPoseCrossingPiBothForms) {
  for (bool quaternion : {false, true}) {
    for (OrientationForm f : {OrientationForm::kLogComponents, OrientationForm::kAngularVelocity}) {
      const Accuracy a = Measure(PoseDemo(quaternion), f);
      EXPECT_LE(a.pos_rmse_pct, kRobotRmsePct) << ToString(f);
      EXPECT_LE(a.rmse_deg, kOrientRmseDeg) << ToString(f);
      EXPECT_LE(a.max_deg, kOrientMaxDeg) << ToString(f);
      EXPECT_LE(a.retrace_deg, kRetraceDeg) << ToString(f);
      EXPECT_LE(a.norm, kUnitNorm) << ToString(f);
    }
  }
}

TEST(Orientation, RolloutOutputKeepsInputRepresentationContinuous) {
  const Demonstration demo = PoseDemo(false);
  const PoseModel m = LearnPose(demo, {});
  EXPECT_EQ(m.dof_names, (std::vector<std::string>{"x", "y", "z", "rx", "ry", "rz"}));
  EXPECT_EQ(m.flips, 1);
  PoseSystem sys(m);
  Eigen::VectorXd x0(sys.state_size());
  sys.InitialState(x0);
  const PoseRun r = Integrate(sys, x0, demo.t, 1.0);
  const PoseDemonstration pd = SplitPose(demo, {}, nullptr);
  // The output rotation vector follows the continuous (unflipped) input,
  // crossing pi without a jump: compare with the continuous sequence, not the raw one.
  double worst_step = 0.0, worst_dev = 0.0;
  for (Eigen::Index k = 0; k < r.y.rows(); ++k) {
    if (k) worst_step = std::max(worst_step, (r.y.row(k).tail<3>() - r.y.row(k - 1).tail<3>()).norm());
    worst_dev = std::max(worst_dev, (r.y.row(k).tail<3>() - pd.r.row(k)).norm());
  }
  EXPECT_LT(worst_step, 0.05);
  EXPECT_LT(worst_dev, 0.02);
  EXPECT_GT((r.y.bottomRows(1).rightCols(3) - demo.y.bottomRows(1).rightCols(3)).norm(), 5.0)
      << "the raw input's last rotation vector is on the other side of the ball";
}

// A ur_pose file, or the synthetic pose without data.
Demonstration UrOrSynthetic(const char* file) {
  if (testing::DataDir().empty()) return PoseDemo(false);
  return LoadCsv(testing::DataDir() + "/ur_pose/" + file + ".csv");
}

// The generic rollout driver with its default integrator (CVODE BDF, rtol
// 1e-8, the pose systems' roots at the kinks) agrees with RK4 at 1 ms: both
// approximate the same solution, RK4's error at 1 ms being O(1e-10) rad here.
TEST(Orientation, CvodeRolloutAgreesWithRk4) {
  const Demonstration demo = UrOrSynthetic("task_up_18");
  for (OrientationForm f : {OrientationForm::kLogComponents, OrientationForm::kAngularVelocity}) {
    const PoseModel m = LearnPose(demo, Form(f));
    PoseSystem sys(m);
    RolloutOptions ro;
    ro.output_times = demo.t.array() - demo.t(0);
    for (const double lambda : {1.0, -1.0}) {
      ro.schedule = SpeedSchedule({{0.0, lambda}});
      Eigen::VectorXd x0(sys.state_size());
      if (lambda > 0) sys.InitialState(x0); else sys.FinalState(x0);
      ro.initial_state = x0;
      const Trajectory tr = Rollout(sys, ro);
      const PoseRun rk = Integrate(sys, x0, ro.output_times, lambda);
      double worst = 0.0;
      for (Eigen::Index k = 0; k < tr.t.size(); ++k)
        worst = std::max(worst, QuatAngle(sys.OrientationOf(tr.state.row(k).transpose()), rk.q[static_cast<size_t>(k)]));
      // rtol 1e-8 on states of size ~1 rad over a few seconds: 1e-5 rad leaves margin for accumulation.
      EXPECT_LE(worst, 1e-5) << ToString(f) << " lambda " << lambda;
    }
  }
}

// On every ur_pose demonstration, both orientation forms: positions within
// the robot bound of the position tests, orientation RMSE <= 0.5 deg, max <=
// 2 deg, retrace <= 0.5 deg, unit norm.
TEST(OrientationRealData, UrPoseEveryFileBothForms) {
  REVDMP_REQUIRE_DATA();
  for (OrientationForm f : {OrientationForm::kLogComponents, OrientationForm::kAngularVelocity}) {
    Accuracy worst;
    for (const char* file : kUrFiles) {
      const Demonstration demo = LoadCsv(testing::DataDir() + "/ur_pose/" + file + ".csv");
      const Accuracy a = Measure(demo, f);
      EXPECT_LE(a.pos_rmse_pct, kRobotRmsePct) << file << " " << ToString(f);
      EXPECT_LE(a.rmse_deg, kOrientRmseDeg) << file << " " << ToString(f);
      EXPECT_LE(a.max_deg, kOrientMaxDeg) << file << " " << ToString(f);
      EXPECT_LE(a.retrace_deg, kRetraceDeg) << file << " " << ToString(f);
      EXPECT_LE(a.norm, kUnitNorm) << file << " " << ToString(f);
      worst.pos_rmse_pct = std::max(worst.pos_rmse_pct, a.pos_rmse_pct);
      worst.rmse_deg = std::max(worst.rmse_deg, a.rmse_deg);
      worst.max_deg = std::max(worst.max_deg, a.max_deg);
      worst.retrace_deg = std::max(worst.retrace_deg, a.retrace_deg);
      worst.norm = std::max(worst.norm, a.norm);
      std::printf("%-24s %-16s pos RMSE %.3f%%  orient RMSE %.4f deg  max %.4f deg  retrace %.4f deg\n", file,
                  ToString(f).c_str(), a.pos_rmse_pct, a.rmse_deg, a.max_deg, a.retrace_deg);
    }
    std::printf("ur_pose worst (%s): pos RMSE %.3f%%, orient RMSE %.4f deg, max %.4f deg, retrace %.4f deg, "
                "| |q| - 1 | %.2g\n", ToString(f).c_str(), worst.pos_rmse_pct, worst.rmse_deg, worst.max_deg,
                worst.retrace_deg, worst.norm);
  }
}

// The task_up files flip at pi during the motion. If the loader passed the
// flips through (learning the raw rotation-vector numbers), the orientation
// would jump by ~2 pi in the numbers: the continuous sequence must have small
// steps while the raw one does not, and the model must reproduce the rotation.
TEST(OrientationRealData, TaskUpFlipsAreHandled) {
  REVDMP_REQUIRE_DATA();
  int total = 0;
  for (const char* file : {"task_up_3", "task_up_4", "task_up_5", "task_up_18", "task_up_19"}) {
    const Demonstration demo = LoadCsv(testing::DataDir() + "/ur_pose/" + file + ".csv");
    std::vector<std::string> notes;
    const PoseDemonstration pd = SplitPose(demo, {}, &notes);
    EXPECT_GE(pd.flips, 1) << file;
    total += pd.flips;
    double raw = 0.0, cont = 0.0;
    int jumps = 0;  // steps of the raw numbers beyond pi: each is a flip (README: 1-2 per file)
    for (int k = 1; k < demo.samples(); ++k) {
      const double step = (demo.y.row(k).tail<3>() - demo.y.row(k - 1).tail<3>()).norm();
      raw = std::max(raw, step);
      jumps += step > M_PI;
      cont = std::max(cont, (pd.r.row(k) - pd.r.row(k - 1)).norm());
    }
    EXPECT_EQ(pd.flips, jumps) << file;
    EXPECT_NE(notes.at(0).find(std::to_string(jumps) + " rotation-vector flip(s)"), std::string::npos) << notes[0];
    EXPECT_GT(raw, 5.0) << file << ": the raw file should flip";
    EXPECT_LT(cont, 0.1) << file << ": flip left in the learned sequence";
    // Learning the raw numbers as independent DOFs would not reproduce the
    // rotation: the flip is a 2 pi step no smooth primitive follows.
    const RdmpModel raw_model = LearnRdmp(demo, {});
    RdmpSystem rs(raw_model);
    RolloutOptions ro;
    ro.integrator = IntegratorKind::kRk4;
    ro.step = 0.001;
    ro.output_times = demo.t.array() - demo.t(0);
    const Trajectory tr = Rollout(rs, ro);
    double raw_max = 0.0;
    for (int k = 0; k < demo.samples(); ++k)
      raw_max = std::max(raw_max, QuatAngle(pd.q.row(k).transpose(), QuatExp(tr.y.row(k).tail<3>().transpose())));
    EXPECT_GT(raw_max / kDeg, 10.0 * kOrientMaxDeg) << file << ": raw rotation vectors reproduced the rotation?";
    std::printf("%s: %d flip(s); raw per-component RDMP max error %.1f deg\n", file, pd.flips, raw_max / kDeg);
  }
  EXPECT_EQ(total, 9);  // 2 + 1 + 2 + 2 + 2 in the five files
}

// Time scaling: lambda = 2 at t/2 equals lambda = 1 at t (option B makes the
// whole right-hand side proportional to lambda; RK4 with step h/2 on 2F is RK4
// with step h on F up to rounding). Halting: lambda = 0 keeps the state bit
// for bit. Unit norm when halted.
TEST(Orientation, TimeScalingAndHaltingExact) {
  const Demonstration demo = UrOrSynthetic("task_up_3");
  for (OrientationForm f : {OrientationForm::kLogComponents, OrientationForm::kAngularVelocity}) {
    const PoseModel m = LearnPose(demo, Form(f));
    PoseSystem sys(m);
    Eigen::VectorXd x0(sys.state_size());
    sys.InitialState(x0);
    const double T = m.rdmp.duration;
    Eigen::VectorXd t1 = Eigen::VectorXd::LinSpaced(101, 0.0, T), t2 = t1 / 2.0;
    const PoseRun a = Integrate(sys, x0, t1, 1.0), b = Integrate(sys, x0, t2, 2.0);
    double worst = 0.0;
    for (int k = 0; k < 101; ++k) worst = std::max(worst, QuatAngle(a.q[static_cast<size_t>(k)], b.q[static_cast<size_t>(k)]));
    EXPECT_LE(worst, 1e-10) << ToString(f);  // rounding of 10^4 steps, not method error
    // Halt in the middle.
    const Eigen::VectorXd xm = a.state.row(50).transpose();
    const PoseRun h = Integrate(sys, xm, Eigen::VectorXd::LinSpaced(11, 0.0, 1.0), 0.0);
    for (int k = 0; k < 11; ++k) EXPECT_TRUE((h.state.row(k).transpose() - xm).isZero(0.0)) << ToString(f);
    EXPECT_LE(MaxNormError(h), kUnitNorm);
    EXPECT_LE(MaxNormError(a), kUnitNorm);
    EXPECT_LE(MaxNormError(b), kUnitNorm);
    std::printf("%s: time scaling lambda = 2 vs 1: %.2g rad\n", ToString(f).c_str(), worst);
  }
}

// Speed through zero: forward, slowing through 0 to backward and back again;
// the norm stays unit and the run returns towards the start.
TEST(Orientation, SpeedThroughZeroKeepsUnitNorm) {
  const Demonstration demo = UrOrSynthetic("task_up_3");
  for (OrientationForm f : {OrientationForm::kLogComponents, OrientationForm::kAngularVelocity}) {
    const PoseModel m = LearnPose(demo, Form(f));
    PoseSystem sys(m);
    Eigen::VectorXd x(sys.state_size());
    sys.InitialState(x);
    FixedStepIntegrator rk4(FixedStepMethod::kRk4, 0.002);
    rk4.Reset(sys, 0.0, x);
    const int n = static_cast<int>(m.rdmp.duration / 0.002);
    double worst = 0.0;
    for (int k = 0; k < 2 * n; ++k) {
      sys.SetSpeed(std::cos(M_PI * k / n));  // 1 -> 0 -> -1 -> 0 -> 1 over 2 T
      ASSERT_TRUE(rk4.Step(0.002));
      worst = std::max(worst, std::abs(sys.OrientationOf(rk4.state()).norm() - 1.0));
    }
    EXPECT_LE(worst, kUnitNorm) << ToString(f);
  }
}

// New goal orientations rotated by 10, 90 and 179 deg from the demonstrated
// one, about three axes, on every ur_pose demonstration (the synthetic pose
// without data), with unit norm throughout.
// - log-components (the default) carries the new displacement along the
//   phase, xi = R xibar + Delta sigma(s), sigma exactly 0 at t = 0 and 1 at T:
//   at T the goal is missed only by the RDMP's endpoint error in the
//   demonstration frame, rotated, not magnified (measured 0.011 deg worst);
//   required within kGoalDeg at T and 2 T, and backward from the new goal at
//   rest back to the start within kGoalDeg (measured 0.030 deg).
// - angular-velocity: for 10 deg within kSettledDeg by 4 T; its far goals
//   are measured (docs/formulation.md §11.5), not required: the demonstrated
//   angular velocity scaled by D / D_d magnifies the off-geodesic parts, and
//   the goal-relative log switches side near pi.
TEST(Orientation, NewGoalsNinetyAndOneSeventyNineDegrees) {
  constexpr double kGoalDeg = 0.1, kSettledDeg = 0.2;
  std::vector<Demonstration> demos;
  if (testing::DataDir().empty()) {
    demos.push_back(PoseDemo(false));
  } else {
    for (const char* file : kUrFiles) demos.push_back(LoadCsv(testing::DataDir() + "/ur_pose/" + file + ".csv"));
  }
  for (OrientationForm f : {OrientationForm::kLogComponents, OrientationForm::kAngularVelocity}) {
    const bool log = f == OrientationForm::kLogComponents;
    double worst[3][4] = {};  // per goal angle: at T, 2 T, 4 T, backward
    for (const Demonstration& demo : demos) {
      const PoseModel m = LearnPose(demo, Form(f));
      for (int gi = 0; gi < 3; ++gi) {
        const double deg = gi == 0 ? 10.0 : gi == 1 ? 90.0 : 179.0;
        for (const Eigen::Vector3d& axis : {Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0, 1, 0),
                                            Eigen::Vector3d(0.5, -0.5, 0.7).normalized()}) {
          PoseSystem sys(m);
          Eigen::VectorXd g = sys.goal();
          const Quat qg = QuatMultiply(m.qg, QuatExp(deg * kDeg * axis));
          double enc[4];
          EncodeOrientation(m.representation, qg, m.qg, m.r0, enc);
          for (int c = 0; c < OrientationSize(m.representation); ++c) g(m.positions() + c) = enc[c];
          sys.SetGoal(g);
          ASSERT_NEAR(QuatAngle(sys.goal_orientation(), m.qg) / kDeg, deg, 1e-9);
          Eigen::VectorXd x0(sys.state_size());
          sys.InitialState(x0);
          const double T = m.rdmp.duration;
          const PoseRun r = Integrate(sys, x0, Eigen::VectorXd::LinSpaced(5, 0.0, 4.0 * T), 1.0);
          const double e[3] = {QuatAngle(r.q[1], qg) / kDeg, QuatAngle(r.q[2], qg) / kDeg, QuatAngle(r.q[4], qg) / kDeg};
          const std::string what = demo.source + " " + ToString(f) + " " + std::to_string(deg) + " deg";
          if (log) {
            EXPECT_LE(e[0], kGoalDeg) << what;
            EXPECT_LE(e[1], kGoalDeg) << what;
          } else if (gi == 0) {
            EXPECT_LE(e[2], kSettledDeg) << what;
          }
          EXPECT_LE(MaxNormError(r), kUnitNorm) << what;
          // Backward from the new goal at rest.
          Eigen::VectorXd xg(sys.state_size());
          sys.FinalState(xg);
          const PoseRun b = Integrate(sys, xg, Eigen::VectorXd::LinSpaced(2, 0.0, T), -1.0);
          const double eb = QuatAngle(b.q.back(), m.q0) / kDeg;
          if (log) {
            EXPECT_LE(eb, kGoalDeg) << what << " backward";
          }
          EXPECT_LE(MaxNormError(b), kUnitNorm) << what;
          for (int i = 0; i < 3; ++i) worst[gi][i] = std::max(worst[gi][i], e[i]);
          worst[gi][3] = std::max(worst[gi][3], eb);
        }
      }
    }
    for (int gi = 0; gi < 3; ++gi)
      std::printf("%s new goal %s deg: worst at T %.3g deg, 2T %.3g deg, 4T %.3g deg; backward to the start %.3g deg\n",
                  ToString(f).c_str(), gi == 0 ? "10" : gi == 1 ? "90" : "179", worst[gi][0], worst[gi][1],
                  worst[gi][2], worst[gi][3]);
  }
}

// An orientation that turns by 40 deg and comes back to where it started
// (xi_gd = 0: the goal map translates, R = I): reproduced, retraced, and a
// new goal rotated by 90 deg reached (the displacement carried along the
// phase), for the default form.
TEST(Orientation, RotationEndingWhereItStarted) {
  Demonstration d = testing::InsertionDemo(3.0, 601);
  const int K = d.samples();
  d.y.conservativeResize(K, 7);
  const Quat q0 = QuatExp(Eigen::Vector3d(0.3, -1.2, 2.6));
  for (int k = 0; k < K; ++k) {
    const double u = d.t(k) / 3.0;
    const Quat q = QuatMultiply(q0, QuatExp(40.0 * kDeg * std::pow(std::sin(M_PI * u), 2) * Eigen::Vector3d(0, 0.6, 0.8)));
    d.y.row(k).tail<4>() = q.transpose();
  }
  for (const char* n : {"qw", "qx", "qy", "qz"}) d.dof_names.push_back(n);
  d.source = "synthetic return";
  const Accuracy a = Measure(d, OrientationForm::kLogComponents);
  EXPECT_LE(a.rmse_deg, kOrientRmseDeg);
  EXPECT_LE(a.max_deg, kOrientMaxDeg);
  EXPECT_LE(a.retrace_deg, kRetraceDeg);
  EXPECT_LE(a.norm, kUnitNorm);
  const PoseModel m = LearnPose(d, {});
  EXPECT_LT(m.log_goal.norm(), 1e-12);
  PoseSystem sys(m);
  Eigen::VectorXd g = sys.goal();
  const Quat qg = QuatMultiply(m.qg, QuatExp(90.0 * kDeg * Eigen::Vector3d(1, 0, 0)));
  g.tail<4>() = qg;
  sys.SetGoal(g);
  Eigen::VectorXd x0(sys.state_size());
  sys.InitialState(x0);
  const PoseRun r = Integrate(sys, x0, Eigen::VectorXd::LinSpaced(3, 0.0, 2.0 * m.rdmp.duration), 1.0);
  // At T and after it the goal is missed by the reproduction's endpoint
  // error only (with g = y0 in the demonstration frame the LDE is quadratic
  // at the goal, -alpha kappa (ybar - y0)^2, and does not pull it out): the
  // reproduction bound.
  EXPECT_LE(QuatAngle(r.q[1], qg) / kDeg, kOrientMaxDeg);
  EXPECT_LE(QuatAngle(r.q[2], qg) / kDeg, kOrientMaxDeg);
  EXPECT_LE(MaxNormError(r), kUnitNorm);
  // The output is a quaternion on the input's side (w of the input's sign).
  EXPECT_GT(r.y.row(0).tail<4>().dot(d.y.row(0).tail<4>()), 0.999);
}

// The project's synthetic pose demonstrations (workflow/synth.hpp): a UR-style
// log whose rotation crosses pi (with noise, so the logged vector may flip
// more than once), and a quaternion log that ends where it started with
// every 10th sample's sign inverted. Flips and sign changes are counted as
// the raw data has them, and both are reproduced and retraced within the
// real-data bounds by both forms.
TEST(Orientation, SyntheticGeneratorPoses) {
  const Demonstration flip = SynthPoseCrossingPi(1), ret = SynthPoseReturn(1);
  int jumps = 0, signs = 0;
  for (int k = 1; k < flip.samples(); ++k)
    jumps += (flip.y.row(k).tail<3>() - flip.y.row(k - 1).tail<3>()).norm() > M_PI;
  for (int k = 1; k < ret.samples(); ++k) signs += ret.y.row(k).tail<4>().dot(ret.y.row(k - 1).tail<4>()) < 0.0;
  ASSERT_GE(jumps, 1) << "the generator's rotation must cross pi";
  EXPECT_EQ(signs, 60);  // samples 5, 15, ..., 295 negated: two changes each
  EXPECT_EQ(SplitPose(flip, {}, nullptr).flips, jumps);
  EXPECT_EQ(SplitPose(ret, {}, nullptr).flips, signs);
  for (const Demonstration* d : {&flip, &ret}) {
    for (OrientationForm f : {OrientationForm::kLogComponents, OrientationForm::kAngularVelocity}) {
      const Accuracy a = Measure(*d, f);
      EXPECT_LE(a.pos_rmse_pct, kRobotRmsePct) << d->source << " " << ToString(f);
      EXPECT_LE(a.rmse_deg, kOrientRmseDeg) << d->source << " " << ToString(f);
      EXPECT_LE(a.max_deg, kOrientMaxDeg) << d->source << " " << ToString(f);
      EXPECT_LE(a.retrace_deg, kRetraceDeg) << d->source << " " << ToString(f);
      EXPECT_LE(a.norm, kUnitNorm) << d->source << " " << ToString(f);
      std::printf("%s %s: pos RMSE %.3f%%, orient RMSE %.4f deg, max %.4f deg, retrace %.4f deg\n",
                  d->source.c_str(), ToString(f).c_str(), a.pos_rmse_pct, a.rmse_deg, a.max_deg, a.retrace_deg);
    }
  }
}

// An orientation that never turns: no division by zero, no NaN, the
// orientation held during the reproduction, and a new goal 30 deg away still
// reached (carried along the phase); bad inputs refused with clear errors.
TEST(Orientation, ConstantOrientationAndBadInputs) {
  Demonstration d = testing::InsertionDemo(3.0, 301);
  const int K = d.samples();
  d.y.conservativeResize(K, 7);
  const Quat q0 = QuatExp(Eigen::Vector3d(0.1, 2.0, -0.5));
  for (int k = 0; k < K; ++k) d.y.row(k).tail<4>() = q0.transpose();
  for (const char* n : {"qw", "qx", "qy", "qz"}) d.dof_names.push_back(n);
  d.source = "constant orientation";
  for (OrientationForm f : {OrientationForm::kLogComponents, OrientationForm::kAngularVelocity}) {
    const PoseModel m = LearnPose(d, Form(f));
    const Accuracy a = Measure(d, f);
    EXPECT_LE(a.max_deg, 1e-9) << ToString(f);
    EXPECT_LE(a.retrace_deg, 1e-9) << ToString(f);
    if (f != OrientationForm::kLogComponents) continue;
    PoseSystem sys(m);
    Eigen::VectorXd g = sys.goal();
    const Quat qg = QuatMultiply(q0, QuatExp(30.0 * kDeg * Eigen::Vector3d(0, 0, 1)));
    g.tail<4>() = qg;
    sys.SetGoal(g);
    Eigen::VectorXd x0(sys.state_size());
    sys.InitialState(x0);
    const PoseRun r = Integrate(sys, x0, Eigen::VectorXd::LinSpaced(3, 0.0, 2.0 * m.rdmp.duration), 1.0);
    EXPECT_LE(QuatAngle(r.q[2], qg) / kDeg, 1e-6);
    EXPECT_TRUE(r.state.allFinite());
    // Bad inputs: a goal of the wrong size, a non-unit goal quaternion, a non-finite value.
    EXPECT_THROW(sys.SetGoal(g.head(6)), InputError);
    Eigen::VectorXd bad = g;
    bad.tail<4>() *= 1.1;
    try {
      sys.SetGoal(bad);
      ADD_FAILURE() << "a goal quaternion of norm 1.1 was accepted";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("goal orientation: quaternion norm"), std::string::npos) << e.what();
    }
    bad = g;
    bad(0) = std::nan("");
    EXPECT_THROW(sys.SetStart(bad), InputError);
    EXPECT_LE(QuatAngle(sys.goal_orientation(), qg), 1e-15) << "a refused goal must leave the goal unchanged";
  }
}

// Model files: every pose model kind written and read back executes
// identically (bit for bit: the same numbers in the same order), through the
// registry; and the command line learns, rolls out with a pose --goal and
// evaluates a UR log whose rotation vector flips (the flips no glitch).
TEST(Orientation, ModelFileRoundTripAndCli) {
  const Demonstration demo = PoseDemo(false);
  const std::string dir = ::testing::TempDir();
  for (const char* kind : {"pose", "quaternion-dmp"}) {
    for (const char* form : {"log-components", "angular-velocity"}) {
      if (std::string(kind) == "quaternion-dmp" && std::string(form) != "log-components") continue;
      OptionValues opts;
      if (std::string(kind) == "pose") opts.Set("orientation_form", std::string(form));
      const Primitive p = Learn(kind, {demo}, opts);
      const std::string path = dir + "/pose_model_" + kind + "_" + form + ".json";
      SaveModel(path, p);
      const Primitive q = LoadModel(path);
      EXPECT_EQ(q.kind(), kind);
      EXPECT_EQ(q.dof_names(), p.dof_names());
      auto a = p.MakeSystem(), b = q.MakeSystem();
      Eigen::VectorXd xa(a->state_size()), xb(b->state_size());
      a->InitialState(xa);
      b->InitialState(xb);
      FixedStepIntegrator ia(FixedStepMethod::kRk4, 0.01), ib(FixedStepMethod::kRk4, 0.01);
      ia.Reset(*a, 0.0, xa);
      ib.Reset(*b, 0.0, xb);
      for (int k = 0; k < 300; ++k) {
        ASSERT_TRUE(ia.Step(0.01));
        ASSERT_TRUE(ib.Step(0.01));
      }
      EXPECT_TRUE((ia.state() - ib.state()).isZero(0.0)) << kind << " " << form;
      std::remove(path.c_str());
    }
  }
  if (testing::DataDir().empty()) return;
  const std::string csv = testing::DataDir() + "/ur_pose/task_up_3.csv";
  const std::string model = dir + "/pose_cli_model.json", out = dir + "/pose_cli_out.csv";
  testing::CliResult r = testing::RunCli("learn " + csv + " --model pose -o " + model);
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("2 rotation-vector flip(s) at pi removed"), std::string::npos) << r.out;
  r = testing::RunCli("rollout " + model + " -o " + out + " --goal -0.2,-0.18,0.40,1.9,2.3,0.1");
  ASSERT_EQ(r.code, 0) << r.out;
  const Demonstration tr = LoadCsv(out);
  EXPECT_EQ(tr.dof_names, (std::vector<std::string>{"x", "y", "z", "rx", "ry", "rz"}));
  const Eigen::Index last = tr.samples() - 1;
  EXPECT_LE(QuatAngle(QuatExp(tr.y.row(last).tail<3>().transpose()), QuatExp(Eigen::Vector3d(1.9, 2.3, 0.1))) / kDeg, 0.1);
  r = testing::RunCli("rollout " + model + " -o " + out + " --goal 1,2,3");
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.out.find("--goal has 3 values; the model has 6 DOFs"), std::string::npos) << r.out;
  r = testing::RunCli("evaluate " + model + " " + csv);
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("rz"), std::string::npos) << r.out;
  std::remove(model.c_str());
  std::remove(out.c_str());
}

// The classic quaternion DMP baseline reproduces forward; its naive reversal
// (tau negated) does not retrace: measured against the reversible model.
TEST(OrientationRealData, QuaternionDmpBaselineAndNaiveReversal) {
  REVDMP_REQUIRE_DATA();
  double worst_fwd = 0.0, best_naive = 1e9;
  for (const char* file : kUrFiles) {
    const Demonstration demo = LoadCsv(testing::DataDir() + "/ur_pose/" + file + ".csv");
    const QuaternionDmpModel m = LearnQuaternionDmp(demo, {});
    QuaternionDmpSystem sys(m);
    const PoseDemonstration pd = SplitPose(demo, {}, nullptr);
    Eigen::VectorXd x0(sys.state_size());
    sys.InitialState(x0);
    const Eigen::VectorXd times = demo.t.array() - demo.t(0);
    const PoseRun fwd = Integrate(sys, x0, times, 1.0);
    double max_deg = 0.0;
    for (int k = 0; k < demo.samples(); ++k)
      max_deg = std::max(max_deg, QuatAngle(pd.q.row(k).transpose(), fwd.q[static_cast<size_t>(k)]) / kDeg);
    EXPECT_LE(MaxNormError(fwd), kUnitNorm);
    worst_fwd = std::max(worst_fwd, max_deg);
    // Naive reversal from the state reached at T: the angle to the demonstrated start after T.
    const Eigen::VectorXd xT = fwd.state.row(fwd.state.rows() - 1).transpose();
    sys.SetSpeed(-1.0);
    FixedStepIntegrator rk4(FixedStepMethod::kRk4, 0.001);
    rk4.Reset(sys, 0.0, xT);
    Eigen::VectorXd x = xT;
    const IntegratorStatus st = rk4.IntegrateTo(times(times.size() - 1), x);
    const double naive = st.ok && x.allFinite() ? QuatAngle(sys.OrientationOf(x), m.q0) / kDeg : 180.0;
    best_naive = std::min(best_naive, naive);
    std::printf("%-24s quaternion DMP forward max %.3f deg, naive reversal ends %.1f deg from the start\n", file,
                max_deg, naive);
  }
  std::printf("quaternion DMP: worst forward max %.3f deg; naive reversal at least %.1f deg from the start\n",
              worst_fwd, best_naive);
  EXPECT_LE(worst_fwd, kOrientMaxDeg);
  EXPECT_GT(best_naive, 10.0 * kRetraceDeg) << "the naive reversal retraced: revisit the baseline";
}

}  // namespace
}  // namespace revdmp
