// Properties of the classic DMP baseline: reproduction, convergence to the
// goal, exact time scaling, and the divergence of its naive reversal.
#include <gtest/gtest.h>

#include <cmath>

#include "revdmp/workflow/metrics.hpp"
#include "model_fixtures.hpp"
#include "revdmp/dmp.hpp"
#include "revdmp/error.hpp"

namespace revdmp {
namespace {

using testing::InsertionDemo;
using testing::LeavingDemo;
using testing::TightCvode;

TEST(Dmp, ReproducesAndConverges) {
  const Demonstration demo = LeavingDemo();
  const DmpModel m = LearnDmp(demo, {});
  DmpSystem sys(m);
  for (const auto& e : ReproductionErrors(sys, demo, TightCvode(1e-9))) {
    EXPECT_LT(e.rmse_pct(), 0.5) << e.name;
    EXPECT_LT(e.max_pct(), 2.0) << e.name;
  }
  RolloutOptions o = TightCvode(1e-9);
  o.dt = 0.01;
  o.duration = 5.0 * m.duration;
  const Trajectory tr = Rollout(sys, o);
  for (int j = 0; j < 2; ++j) {
    // Critically damped spring: after 4 T the residual is ~ (1 + w t) e^{-w t}, w = alpha_y/(2 tau).
    EXPECT_NEAR(tr.y(tr.y.rows() - 1, j), m.amplitude[static_cast<size_t>(j)].g, 1e-6 * m.amplitude[static_cast<size_t>(j)].range);
  }
}

TEST(Dmp, ReachesNewGoalsIncludingDegenerateDof) {
  const DmpModel m = LearnDmp(InsertionDemo(), {});
  DmpSystem sys(m);
  Eigen::VectorXd g(3);
  for (int j = 0; j < 3; ++j) g(j) = m.amplitude[static_cast<size_t>(j)].g - 0.2 * m.amplitude[static_cast<size_t>(j)].range;
  RolloutOptions o = TightCvode(1e-9);
  o.goal = g;
  o.dt = 0.01;
  o.duration = 4.0 * m.duration;
  const Trajectory tr = Rollout(sys, o);
  for (int j = 0; j < 3; ++j) EXPECT_NEAR(tr.y(tr.y.rows() - 1, j), g(j), 1e-4 * m.amplitude[static_cast<size_t>(j)].range);
}

TEST(Dmp, SpeedTwoIsExactTimeScaling) {
  const DmpModel m = LearnDmp(LeavingDemo(), {});
  DmpSystem sys(m);
  RolloutOptions slow = TightCvode(1e-11), fast = TightCvode(1e-11);
  slow.output_times = Eigen::VectorXd::LinSpaced(41, 0.0, 2.0);
  fast.output_times = slow.output_times / 2.0;
  fast.schedule = SpeedSchedule({{0.0, 2.0}});
  EXPECT_LT((Rollout(sys, slow).y - Rollout(sys, fast).y).cwiseAbs().maxCoeff(), 1e-7);
}

TEST(Dmp, NaiveReversalDiverges) {
  // tau negated from the end state of a forward run: the damping becomes
  // negative, errors grow like exp(alpha_y t / (2 tau)) = exp(12.5 t / T).
  const DmpModel m = LearnDmp(LeavingDemo(), {});
  DmpSystem sys(m);
  const double T = m.duration;
  RolloutOptions o = TightCvode(1e-9);
  o.schedule = SpeedSchedule({{0.0, 1.0}, {T, -1.0}});
  o.dt = 0.01;
  o.duration = 3.0 * T;
  double worst = 0.0;
  bool failed = false;
  try {
    const Trajectory tr = Rollout(sys, o);
    for (int j = 0; j < 2; ++j) {
      const double r = m.amplitude[static_cast<size_t>(j)].range;
      worst = std::max(worst, (tr.y.col(j).array() - m.amplitude[static_cast<size_t>(j)].y0).abs().maxCoeff() / r);
    }
  } catch (const NumericalError&) {
    failed = true;  // diverged so far that the integrator gave up: also divergence
  }
  EXPECT_TRUE(failed || worst > 10.0) << "naive reversal stayed within " << worst << " ranges";
}

TEST(Dmp, AnalyticJacobianMatchesFiniteDifferences) {
  const DmpModel m = LearnDmp(LeavingDemo(), {});
  DmpSystem sys(m);
  const int n = sys.state_size();
  Eigen::VectorXd x(n);
  x << 0.4, 0.3, 1.1, 0.2, -0.5;
  Eigen::MatrixXd J(n, n), Jfd(n, n);
  Eigen::VectorXd f1(n), f2(n);
  sys.SetSpeed(-0.7);
  sys.Jacobian(0.0, x, J);
  for (int c = 0; c < n; ++c) {
    Eigen::VectorXd xp = x, xm = x;
    xp(c) += 1e-6;
    xm(c) -= 1e-6;
    sys.Derivatives(0.0, xp, f1);
    sys.Derivatives(0.0, xm, f2);
    Jfd.col(c) = (f1 - f2) / 2e-6;
  }
  EXPECT_LT((J - Jfd).cwiseAbs().maxCoeff(), 1e-5 * (1.0 + J.cwiseAbs().maxCoeff()));
}

}  // namespace
}  // namespace revdmp

#include "revdmp/basis.hpp"
#include "revdmp/learning.hpp"

namespace revdmp {
namespace {

TEST(Regression, RecoversWeightsAndSharesTheFactorisationAcrossDofs) {
  const int K = 400, N = 20;
  Eigen::VectorXd c = Eigen::VectorXd::LinSpaced(N, -0.9, 0.9);
  const GaussianBasis basis = GaussianBasis::FromCentres(c);
  Eigen::MatrixXd phi(K, N);
  Eigen::VectorXd gate(K), row(N);
  for (int k = 0; k < K; ++k) {
    const double z = -0.95 + 1.9 * k / (K - 1);
    basis.Evaluate(z, row);
    phi.row(k) = row.transpose();
    gate(k) = std::sqrt(1.0 - z * z);
  }
  Eigen::VectorXd w_true(N);
  for (int i = 0; i < N; ++i) w_true(i) = std::sin(0.7 * i) + 0.1 * i;
  RegressionOptions ls;
  ls.ridge = 0.0;
  for (double amplitude : {1.0, -3.5, 1e-3}) {
    const Eigen::VectorXd target = (phi * w_true).cwiseProduct(gate) * amplitude;
    const SharedPhaseRegression reg(phi, gate, ls, "test");
    // Exactly representable target: recovered to the conditioning of the
    // normal equations (cond ~ 1e4 here) times round-off.
    EXPECT_LT((reg.Fit(amplitude, target, "test") - w_true).cwiseAbs().maxCoeff(), 1e-8) << amplitude;
    EXPECT_LT((FitWeights(phi, gate * amplitude, target, ls, "test") - w_true).cwiseAbs().maxCoeff(), 1e-8);
  }
  Eigen::VectorXd bad = Eigen::VectorXd::Zero(K);
  bad(17) = NAN;
  try {
    SharedPhaseRegression(phi, gate, ls, "demo").Fit(1.0, bad, "demo DOF 'q'");
    FAIL();
  } catch (const NumericalError& e) {
    EXPECT_NE(std::string(e.what()).find("sample 18"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace revdmp
