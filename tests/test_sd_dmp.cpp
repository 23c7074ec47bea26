// The reversible DMP of Sidiropoulos & Doulgeri (src/revdmp/sd_dmp.hpp):
// basis derivatives and analytic Jacobian against finite differences,
// reproduction, reversal, goal generalisation with a degenerate DOF,
// halting, and option validation.
#include <gtest/gtest.h>

#include <cmath>

#include "revdmp/workflow/metrics.hpp"
#include "revdmp/workflow/rollout.hpp"
#include "jacobian_check.hpp"
#include "model_fixtures.hpp"
#include "revdmp/error.hpp"
#include "revdmp/sd_dmp.hpp"

namespace revdmp {
namespace {

using testing::InsertionDemo;
using testing::LeavingDemo;
using testing::MonotoneDemo;
using testing::Rk4;
using testing::TightCvode;

double WorstPct(const std::vector<DofErrors>& e, double (DofErrors::*f)() const) {
  double w = 0.0;
  for (const auto& d : e) w = std::max(w, (d.*f)());
  return w;
}

TEST(SdDmpBasis, DerivativesMatchFiniteDifferences) {
  const GaussianBasis basis = GaussianBasis::FromCentres(Eigen::VectorXd::LinSpaced(12, 0.0, 1.0));
  Eigen::MatrixXd W(2, 12);
  for (int i = 0; i < 12; ++i) {
    W(0, i) = std::sin(0.7 * i);
    W(1, i) = 0.3 * i - 1.0;
  }
  Eigen::VectorXd psi(12), a(12), b0(2), b1(2), b2(2), b3(2), p0(2), p1(2), p2(2), p3(2), m0(2), m1(2), m2(2),
      m3(2), phi(12);
  // Central differences with h = 1e-5: truncation ~h^2 * b^(k+2) ~ 1e-10 * 1e4
  // for these kernels (h_i ~ 3e2, so each derivative gains a factor ~ 30).
  const double h = 1e-5;
  for (double x : {0.0, 0.13, 0.5, 0.871, 1.0}) {
    NormalisedBasisDerivatives(basis, W, x, psi, a, b0, b1, b2, b3);
    basis.Evaluate(x, phi);
    EXPECT_NEAR(b0(0), W.row(0).dot(phi), 1e-12);
    NormalisedBasisDerivatives(basis, W, x + h, psi, a, p0, p1, p2, p3);
    NormalisedBasisDerivatives(basis, W, x - h, psi, a, m0, m1, m2, m3);
    for (int j = 0; j < 2; ++j) {
      EXPECT_NEAR(b1(j), (p0(j) - m0(j)) / (2 * h), 1e-5 * (1 + std::abs(b1(j)))) << x;
      EXPECT_NEAR(b2(j), (p1(j) - m1(j)) / (2 * h), 1e-5 * (1 + std::abs(b2(j)))) << x;
      EXPECT_NEAR(b3(j), (p2(j) - m2(j)) / (2 * h), 1e-5 * (1 + std::abs(b3(j)))) << x;
    }
  }
}

TEST(SdDmpSystem, AnalyticJacobianMatchesFiniteDifferences) {
  const SdDmpModel m = LearnSdDmp(InsertionDemo(), {});
  SdDmpSystem sys(m);
  Eigen::VectorXd g = sys.goal();
  g(0) += 0.02;
  g(1) += 0.01;  // the degenerate DOF gets a goal offset: Delta != 0
  sys.SetGoal(g);
  const int n = sys.state_size();
  Eigen::VectorXd x(n);
  Eigen::MatrixXd J(n, n);
  for (double lambda : {1.0, -1.0, 0.5}) {
    sys.SetSpeed(lambda);
    for (double phase : {0.2, 0.55, 0.9}) {
      sys.InitialState(x);
      x(0) = phase;
      x.segment(1, 3) += Eigen::Vector3d(0.003, -0.002, 0.001);
      x.tail(3) += Eigen::Vector3d(0.01, 0.02, -0.01);
      sys.Jacobian(0.0, x, J);
      const Eigen::MatrixXd Jfd = testing::CentralDifferenceJacobian(sys, x, 1e-6);
      // Relative to the largest entry: central differences at h = 1e-6.
      EXPECT_LT((J - Jfd).cwiseAbs().maxCoeff(), 1e-6 * (1.0 + Jfd.cwiseAbs().maxCoeff()))
          << "lambda " << lambda << " phase " << phase << "\nJ=\n" << J << "\nJfd=\n" << Jfd;
    }
  }
}

TEST(SdDmpSystem, ReproducesDemonstrationsWithBothIntegrators) {
  for (const Demonstration& demo : {MonotoneDemo(), LeavingDemo(), InsertionDemo()}) {
    const SdDmpModel m = LearnSdDmp(demo, {});
    SdDmpSystem sys(m);
    for (const RolloutOptions& o : {TightCvode(1e-9), Rk4(0.001)}) {
      const auto e = ReproductionErrors(sys, demo, o);
      // The fit of the positions with the default 15 kernels per second and
      // overlap 0.8: measured RMSE <= 0.003 %, max <= 0.011 % of the range
      // (overlap 0.5 left a ripple of 0.2 % RMSE, 0.6 % max).
      EXPECT_LT(WorstPct(e, &DofErrors::rmse_pct), 0.02);
      EXPECT_LT(WorstPct(e, &DofErrors::max_pct), 0.1);
    }
  }
}

TEST(SdDmpSystem, ReversalRetracesAndReturnsToStart) {
  const Demonstration demo = LeavingDemo();
  const SdDmpModel m = LearnSdDmp(demo, {});
  SdDmpSystem sys(m);
  const double T = demo.duration();
  const int n = 1000;
  RolloutOptions o = Rk4(T / n);
  o.dt = T / n;
  o.duration = 2 * T;
  o.schedule = SpeedSchedule({{0.0, 1.0}, {T, -1.0}});
  const Trajectory tr = Rollout(sys, o);
  const Eigen::VectorXd r = DofRanges(demo);
  double retrace = 0.0;
  for (int k = 0; k <= n; ++k)
    for (int j = 0; j < 2; ++j) retrace = std::max(retrace, std::abs(tr.y(2 * n - k, j) - tr.y(k, j)) / r(j));
  // At rest at the reversal (the demonstration ends at rest), so the reversed
  // reference is tracked exactly up to the fit: well under 1 % of the range.
  EXPECT_LT(retrace, 0.01);
  for (int j = 0; j < 2; ++j) EXPECT_NEAR(tr.y(2 * n, j), demo.y(0, j), 0.002 * r(j));
}

TEST(SdDmpSystem, NewGoalIsReachedIncludingDegenerateDof) {
  const Demonstration demo = InsertionDemo();
  const SdDmpModel m = LearnSdDmp(demo, {});
  ASSERT_FALSE(m.amplitude[1].scaled);  // y ends where it started
  SdDmpSystem sys(m);
  const Eigen::VectorXd r = DofRanges(demo);
  for (double shift : {0.1, -0.25}) {
    RolloutOptions o = Rk4(0.002);
    o.dt = 0.01;
    o.duration = 1.5 * demo.duration();
    Eigen::VectorXd g = demo.y.row(demo.samples() - 1).transpose() + shift * r;
    o.goal = g;
    o.start = demo.y.row(0).transpose();
    const Trajectory tr = Rollout(sys, o);
    ASSERT_TRUE(tr.y.allFinite());
    for (int j = 0; j < 3; ++j) EXPECT_NEAR(tr.y(tr.y.rows() - 1, j), g(j), 1e-4 * r(j)) << "DOF " << j;
  }
  // A goal commanded onto the start: no NaN, reached.
  RolloutOptions o = Rk4(0.002);
  o.dt = 0.01;
  o.duration = 1.5 * demo.duration();
  o.start = demo.y.row(0).transpose();
  o.goal = demo.y.row(0).transpose();
  const Trajectory tr = Rollout(sys, o);
  ASSERT_TRUE(tr.y.allFinite());
  for (int j = 0; j < 3; ++j) EXPECT_NEAR(tr.y(tr.y.rows() - 1, j), demo.y(0, j), 1e-4 * r(j));
}

TEST(SdDmpSystem, HaltingHoldsThePhase) {
  const SdDmpModel m = LearnSdDmp(MonotoneDemo(), {});
  SdDmpSystem sys(m);
  RolloutOptions o = Rk4(0.001);
  o.dt = 0.01;
  o.duration = 3.0;
  o.schedule = SpeedSchedule({{0.0, 1.0}, {1.0, 0.0}});
  const Trajectory tr = Rollout(sys, o);
  const Eigen::Index last = tr.t.size() - 1;
  EXPECT_NEAR(tr.phase(last), 0.5, 1e-12);
  // Halted: the reference stops, the tracking loop brings the robot to rest
  // on it (critically damped, time constant 0.1 s): 2 s later it is still.
  EXPECT_NEAR(tr.state(last, 2), 0.0, 1e-6);
  EXPECT_NEAR(tr.y(last, 0), tr.y(last - 10, 0), 1e-6);
}

TEST(SdDmpOptions, InvalidOptionsNameTheConstraint) {
  SdDmpOptions o;
  o.stiffness = -1.0;
  std::string err;
  EXPECT_FALSE(o.IsValid(&err));
  EXPECT_NE(err.find("stiffness"), std::string::npos) << err;
  try {
    LearnSdDmp(MonotoneDemo(), o);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("stiffness > 0"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace revdmp
