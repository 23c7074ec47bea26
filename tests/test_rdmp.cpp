// Properties of the reversible DMP: the LDE's involution and closed form,
// the phase's closed form, exact time scaling, halting, retracing,
// stabilisation, finite escape of the raw LDE, goal generalisation, and the
// analytic Jacobian.
#include <ceres/jet.h>
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "revdmp/workflow/rollout.hpp"
#include "jacobian_check.hpp"
#include "model_fixtures.hpp"
#include "revdmp/error.hpp"
#include "revdmp/rdmp.hpp"
#include "revdmp/rdmp_kernel.hpp"
#include "revdmp/rdmp_path.hpp"

namespace revdmp {
namespace {

using testing::InsertionDemo;
using testing::LeavingDemo;
using testing::MonotoneDemo;
using testing::Rk4;
using testing::TightCvode;

// A learned model with its forcing switched off: the pure (S)LDE.
RdmpModel PureLde(double y0, double g, RdmpOptions o = {}) {
  RdmpModel m = LearnRdmp(MonotoneDemo(y0, g), o);
  m.w_fwd.setZero();
  m.w_rev.setZero();
  return m;
}

double PositionAt(RdmpSystem& sys, const RolloutOptions& base, double y_start, double t_end) {
  RolloutOptions o = base;
  Eigen::VectorXd x0(2);
  sys.InitialState(x0);
  x0(1) = y_start;
  o.initial_state = x0;
  o.output_times = Eigen::VectorXd::LinSpaced(2, 0.0, t_end);
  return Rollout(sys, o).y(1, 0);
}

// Logistic closed form of dy/dt = alpha (g - y)(y - y0)/(g - y0).
double Logistic(double y0, double g, double alpha, double ystart, double t) {
  const double u0 = (ystart - y0) / (g - y0);
  return y0 + (g - y0) / (1.0 + (1.0 / u0 - 1.0) * std::exp(-alpha * t));
}

TEST(RdmpLde, MatchesLogisticClosedFormAndRk4IsFourthOrder) {
  const RdmpModel m = PureLde(1.0, 5.0);
  RdmpSystem sys(m);
  const double a = m.options.alpha_y, t1 = 1.5;
  const double exact = Logistic(1.0, 5.0, a, 1.5, t1);
  // CVODE at rtol 1e-11: global error a few hundred times rtol at most
  // (error growth along the repelling half of the logistic is bounded by
  // exp(alpha t1) ~ 20).
  EXPECT_NEAR(PositionAt(sys, TightCvode(1e-11), 1.5, t1), exact, 1e-8);
  // RK4: halving h divides the global error by 2^4 (ratio 16 +- 25 %).
  const double e1 = std::abs(PositionAt(sys, Rk4(0.05), 1.5, t1) - exact);
  const double e2 = std::abs(PositionAt(sys, Rk4(0.025), 1.5, t1) - exact);
  EXPECT_GT(e1 / e2, 12.0);
  EXPECT_LT(e1 / e2, 20.0);
}

TEST(RdmpLde, InvolutionReversesTime) {
  // If y(t) solves the LDE, G(y(-t)) with G(y) = y0 + g - y does too: from
  // G(y(t1)) the forward flow reaches G(y(0)) after t1.
  const RdmpModel m = PureLde(1.0, 5.0);
  RdmpSystem sys(m);
  const double t1 = 0.8, ya = 1.7;
  const double yb = PositionAt(sys, TightCvode(1e-11), ya, t1);
  const double back = PositionAt(sys, TightCvode(1e-11), 1.0 + 5.0 - yb, t1);
  EXPECT_NEAR(back, 1.0 + 5.0 - ya, 1e-8);
}

TEST(RdmpPhase, MatchesClosedFormForAnySpeed) {
  const RdmpModel m = LearnRdmp(MonotoneDemo(), {});
  RdmpSystem sys(m);
  const double z0 = std::tanh(m.s_start);
  for (double lambda : {1.0, 2.0, 0.5, -1.0, 0.0}) {
    for (auto base : {TightCvode(1e-9), Rk4(0.01)}) {
      RolloutOptions o = base;
      o.schedule = SpeedSchedule({{0.0, lambda}});
      o.dt = 0.05;
      o.duration = 1.5;
      const Trajectory tr = Rollout(sys, o);
      for (Eigen::Index k = 0; k < tr.t.size(); ++k) {
        const double expect = std::tanh(lambda * m.options.alpha_z * tr.t(k) + std::atanh(z0));
        // atanh z is integrated exactly (a constant derivative): only round-off.
        ASSERT_NEAR(tr.phase(k), expect, 1e-12) << "lambda " << lambda << " t " << tr.t(k);
      }
    }
  }
}

TEST(RdmpSpeed, ZeroHaltsExactly) {
  const RdmpModel m = LearnRdmp(LeavingDemo(), {});
  RdmpSystem sys(m);
  for (auto base : {TightCvode(1e-9), Rk4(0.01)}) {
    // Run forward for 0.7 s, then halt for 1 s: the state must not change.
    RolloutOptions o = base;
    o.schedule = SpeedSchedule({{0.0, 1.0}, {0.7, 0.0}});
    o.dt = 0.1;
    o.duration = 1.7;
    const Trajectory tr = Rollout(sys, o);
    for (Eigen::Index k = 8; k < tr.t.size(); ++k) {
      EXPECT_EQ(tr.state.row(k), tr.state.row(7)) << "t = " << tr.t(k);
    }
  }
}

TEST(RdmpSpeed, LambdaTwoReproducesTwiceAsFast) {
  const RdmpModel m = LearnRdmp(LeavingDemo(), {});
  RdmpSystem sys(m);
  RolloutOptions slow = TightCvode(1e-11), fast = TightCvode(1e-11);
  slow.output_times = Eigen::VectorXd::LinSpaced(41, 0.0, 2.0);
  fast.output_times = slow.output_times / 2.0;
  fast.schedule = SpeedSchedule({{0.0, 2.0}});
  const Trajectory a = Rollout(sys, slow), b = Rollout(sys, fast);
  // Exact time scaling (option B): the difference is integration error only.
  EXPECT_LT((a.y - b.y).cwiseAbs().maxCoeff(), 1e-7);
}

// Max distance between the backward path and the forward path, for a
// forward run of length T followed by lambda = -1 for T, in % of range.
double RetraceError(RdmpSystem& sys, const RolloutOptions& base, double T, int n = 400) {
  RolloutOptions o = base;
  o.schedule = SpeedSchedule({{0.0, 1.0}, {T, -1.0}});
  o.output_times = Eigen::VectorXd::LinSpaced(2 * n + 1, 0.0, 2.0 * T);
  const Trajectory tr = Rollout(sys, o);
  double e = 0.0;
  for (int j = 0; j < sys.dofs(); ++j) {
    const double r = sys.model().amplitude[static_cast<size_t>(j)].range;
    for (int k = 0; k <= n; ++k) e = std::max(e, std::abs(tr.y(2 * n - k, j) - tr.y(k, j)) / r);
  }
  return 100.0 * e;
}

TEST(RdmpReversal, SingleTermRetracesInsideExactly) {
  RdmpOptions opt;
  opt.forcing_terms = ForcingTerms::kSingle;
  const RdmpModel m = LearnRdmp(MonotoneDemo(), opt);
  RdmpSystem sys(m);
  const double T = m.duration;
  // Start from the forward run's state at T/4 so that the whole segment lies
  // strictly inside [y0, g] (the fitted path leaves it by ~1e-4 of the range
  // at the very start and end, where the two stabilised systems differ).
  RolloutOptions fwd = TightCvode(1e-11);
  fwd.output_times = Eigen::VectorXd::LinSpaced(2, 0.0, 0.25 * T);
  const Eigen::VectorXd xa = Rollout(sys, fwd).state.row(1).transpose();
  for (auto base : {TightCvode(1e-11), Rk4(0.001)}) {
    RolloutOptions o = base;
    o.initial_state = xa;
    o.schedule = SpeedSchedule({{0.0, 1.0}, {0.5 * T, -1.0}});
    const int n = 200;
    o.output_times = Eigen::VectorXd::LinSpaced(2 * n + 1, 0.0, T);
    const Trajectory tr = Rollout(sys, o);
    ASSERT_GT(tr.y.minCoeff(), 1.0);
    ASSERT_LT(tr.y.maxCoeff(), 5.0);
    double e = 0.0;
    for (int k = 0; k <= n; ++k) e = std::max(e, std::abs(tr.y(2 * n - k, 0) - tr.y(k, 0)));
    // Inside [y0, g] the backward system is the exact time reversal of the
    // forward one: the retrace error is integration error only, amplified at
    // most by the forward contraction exp(alpha_y T) = e^4 ~ 55 (CVODE at
    // rtol 1e-11; RK4 at 1 ms has local error ~ (L h)^5 with L ~ 10/s).
    EXPECT_LT(e / 4.0, 1e-7) << tr.integrator;
  }
  // Over the whole run the path leaves [y0, g] by the fitting error only;
  // the retrace error stays of that order (< 1e-4 of the range).
  EXPECT_LT(RetraceError(sys, TightCvode(1e-11), T), 1e-2);
}

TEST(RdmpReversal, TwoTermsRetraceADemonstrationThatLeavesTheInterval) {
  const RdmpModel two = LearnRdmp(LeavingDemo(), {});
  RdmpOptions o1;
  o1.forcing_terms = ForcingTerms::kSingle;
  const RdmpModel one = LearnRdmp(LeavingDemo(), o1);
  RdmpSystem s2(two), s1(one);
  const double e2 = RetraceError(s2, TightCvode(1e-10), two.duration);
  const double e1 = RetraceError(s1, TightCvode(1e-10), one.duration);
  // Outside [y0, g] only f_rev compensates the sign flip of (14); the
  // retrace error is then the fitting error of the two terms (< 0.5 %),
  // while a single term leaves the flip uncompensated.
  EXPECT_LT(e2, 0.5) << "single term: " << e1;
  EXPECT_GT(e1, 2.0 * e2);
}

TEST(RdmpStabilisation, ConvergesFromStatesOutsideTheStableRegion) {
  const RdmpModel m = PureLde(1.0, 5.0);
  RdmpSystem sys(m);
  const double T = 20.0;  // many time constants 1/alpha_y
  RolloutOptions o = TightCvode(1e-10);
  // Forward from beyond g: back to g.
  EXPECT_NEAR(PositionAt(sys, o, 7.0, T), 5.0, 1e-6);
  // Backward from below y0 (outside R_fwd, inside R_rev): to y0.
  o.schedule = SpeedSchedule({{0.0, -1.0}});
  EXPECT_NEAR(PositionAt(sys, o, -2.0, T), 1.0, 1e-6);
  // Backward from beyond g (outside R_rev): the flip (14) bounds it at g.
  EXPECT_NEAR(PositionAt(sys, o, 7.0, T), 5.0, 1e-6);
  // Forward from below y0 (outside R_fwd): the flip (13) holds it at the
  // saddle y0 instead of escaping (the paper's SLDE: y0 is semi-stable).
  o.schedule = SpeedSchedule({{0.0, 1.0}});
  const double held = PositionAt(sys, o, -2.0, T);
  EXPECT_LE(held, 1.0 + 1e-9);
  EXPECT_GT(held, 1.0 - 1e-3);
}

TEST(RdmpStabilisation, FullModelPushedBeyondGoalConverges) {
  const RdmpModel m = LearnRdmp(LeavingDemo(), {});
  RdmpSystem sys(m);
  // Push both DOFs 20 % of their range past the goal, mid-run; the forward run converges to g.
  RolloutOptions o = TightCvode(1e-9);
  o.dt = 0.01;
  o.duration = 1.0;
  Trajectory a = Rollout(sys, o);
  Eigen::VectorXd x = a.state.row(a.state.rows() - 1).transpose();
  for (int j = 0; j < 2; ++j) {
    const auto& amp = m.amplitude[static_cast<size_t>(j)];
    x(1 + j) = amp.g + 0.2 * amp.range * (amp.g >= amp.y0 ? 1.0 : -1.0);
  }
  o.initial_state = x;
  o.duration = 10.0 * m.duration;
  const Trajectory b = Rollout(sys, o);
  for (int j = 0; j < 2; ++j) {
    const auto& amp = m.amplitude[static_cast<size_t>(j)];
    EXPECT_NEAR(b.y(b.y.rows() - 1, j), amp.g, 1e-3 * amp.range) << "DOF " << j;
  }
}

TEST(RdmpRawLde, ReportsFiniteEscape) {
  // The printed LDE dy/dt = (5 - y)(y - 1) (y0 = 1, g = 5) from y = 0.5
  // blows up at t = ln(9)/4 = 0.549 s (docs/formulation.md §3.1).
  RdmpOptions o;
  o.stabilisation = Stabilisation::kRaw;
  o.lde_form = LdeForm::kPrinted;
  o.alpha_y = 4.0;  // kappa = 1/|A| = 1/4: alpha_y kappa = 1 as printed
  const RdmpModel m = PureLde(1.0, 5.0, o);
  RdmpSystem sys(m);
  RolloutOptions ro = TightCvode(1e-10);
  Eigen::VectorXd x0(2);
  sys.InitialState(x0);
  x0(1) = 0.5;
  ro.initial_state = x0;
  ro.output_times = Eigen::VectorXd::LinSpaced(2, 0.0, 1.0);
  try {
    Rollout(sys, ro);
    FAIL() << "the raw LDE's escape was not reported";
  } catch (const NumericalError& e) {
    EXPECT_NE(std::string(e.what()).find("finite escape"), std::string::npos) << e.what();
  }
  // The escape bound (100 ranges) is crossed just before the blow-up time.
  Eigen::VectorXd t(2);
  t << 0.0, 0.54;
  ro.output_times = t;
  EXPECT_NO_THROW(Rollout(sys, ro));
  // The stabilised variant from the same state stays bounded and reaches y0.
  o.stabilisation = Stabilisation::kStabilised;
  const RdmpModel ms = PureLde(1.0, 5.0, o);
  RdmpSystem ss(ms);
  EXPECT_NEAR(PositionAt(ss, TightCvode(1e-10), 0.5, 30.0), 1.0, 1e-6);
}

TEST(RdmpGoal, NewGoalsOfEitherSignAreReachedIncludingDegenerateDof) {
  const Demonstration demo = InsertionDemo();
  const RdmpModel m = LearnRdmp(demo, {});
  ASSERT_TRUE(m.amplitude[0].scaled);
  ASSERT_FALSE(m.amplitude[1].scaled) << "y ends where it started: must be treated as degenerate";
  RdmpSystem sys(m);
  for (double shift : {0.1, -0.1, 0.25, -0.25, 1.0}) {
    Eigen::VectorXd g(3);
    for (int j = 0; j < 3; ++j) g(j) = m.amplitude[static_cast<size_t>(j)].g + shift * m.amplitude[static_cast<size_t>(j)].range;
    RolloutOptions o = TightCvode(1e-9);
    o.goal = g;
    o.dt = 0.01;
    o.duration = 3.0 * m.duration;
    const Trajectory tr = Rollout(sys, o);
    ASSERT_TRUE(tr.y.allFinite());
    for (int j = 0; j < 3; ++j) {
      const double r = m.amplitude[static_cast<size_t>(j)].range;
      EXPECT_NEAR(tr.y(tr.y.rows() - 1, j), g(j), 2e-3 * r) << "DOF " << j << " shift " << shift;
      // The degenerate DOF still moves (does not freeze).
      if (j == 1) {
        EXPECT_GT(tr.y.col(1).maxCoeff() - tr.y.col(1).minCoeff(), 0.5 * r);
      }
    }
  }
  // A goal exactly at the start of a scaled DOF: no NaN, goal reached.
  Eigen::VectorXd g = demo.y.row(demo.samples() - 1).transpose();
  g(0) = demo.y(0, 0);
  RolloutOptions o = TightCvode(1e-9);
  o.goal = g;
  o.dt = 0.01;
  o.duration = 3.0 * m.duration;
  const Trajectory tr = Rollout(sys, o);
  ASSERT_TRUE(tr.y.allFinite());
  EXPECT_NEAR(tr.y(tr.y.rows() - 1, 0), g(0), 2e-3 * m.amplitude[0].range);
}

TEST(RdmpGoal, SpatialScalingIsExact) {
  // Option A: for a spatially scaled DOF, a goal that scales the displacement
  // by S scales the whole trajectory about y0 by S.
  const RdmpModel m = LearnRdmp(MonotoneDemo(1.0, 5.0), {});
  RdmpSystem sys(m);
  RolloutOptions o = TightCvode(1e-11);
  o.output_times = Eigen::VectorXd::LinSpaced(21, 0.0, 2.0);
  const Trajectory a = Rollout(sys, o);
  Eigen::VectorXd g(1);
  g << 1.0 + 2.5 * 4.0;
  o.goal = g;
  const Trajectory b = Rollout(sys, o);
  EXPECT_LT(((b.y.array() - 1.0) - 2.5 * (a.y.array() - 1.0)).abs().maxCoeff(), 1e-7);
}

TEST(RdmpSystem, AnalyticJacobianMatchesFiniteDifferences) {
  // Both gating supports, an integer m (the base's finite sum) and a
  // non-integer one (expm1/log1p), m = 1 (zeta^(2m-2) = 1).
  int checked = 0;
  for (const GatingSupport support : {GatingSupport::kPhaseEnd, GatingSupport::kAsymptotic})
    for (const double gm : {3.0, 2.5, 1.0}) {
      RdmpOptions opt;
      opt.gating_support = support;
      opt.gating_m = gm;
      const RdmpModel m = LearnRdmp(LeavingDemo(), opt);
      RdmpSystem sys(m);
      Eigen::VectorXd g(2);
      g << m.amplitude[0].g + 0.3, m.amplitude[1].g - 0.2;  // exercise the goal map
      sys.SetGoal(g);
      const int n = sys.state_size();
      Eigen::MatrixXd J(n, n);
      for (double lambda : {1.0, -1.0, 0.4}) {
        sys.SetSpeed(lambda);
        for (double s : {-2.0, -0.3, 0.0, 0.9, 2.2}) {
          Eigen::VectorXd x(n);
          x << s, 0.35, 1.2;
          sys.Jacobian(0.0, x, J);
          const Eigen::MatrixXd Jfd = testing::CentralDifferenceJacobian(sys, x, 1e-6);
          // Central differences: error O(h^2 f''') ~ 1e-9 relative; 1e-5 absolute
          // leaves room for the larger second derivatives near the phase ends.
          EXPECT_LT((J - Jfd).cwiseAbs().maxCoeff(), 1e-5 * (1.0 + J.cwiseAbs().maxCoeff()))
              << ToString(support) << " m " << gm << " lambda " << lambda << " s " << s << "\nJ\n" << J
              << "\nJfd\n" << Jfd;
          ++checked;
        }
      }
    }
  EXPECT_EQ(checked, 2 * 3 * 3 * 5);
}

TEST(RdmpSystem, AnalyticJacobianEqualsAutomaticDifferentiationToRoundOff) {
  // The Jacobian's phase column sums the forcing derivative over the basis
  // window only (rdmp_eval::ForcingPhaseDerivative); the reference is
  // rdmp_kernel::Derivatives over all N kernels in Jets: exact derivatives
  // of the same function, so they agree to round-off. The neglected
  // kernels are < e^-40 of the largest (basis.cpp), far below it.
  using J4 = ceres::Jet<double, 3>;
  constexpr double kRoundOff = 1e-12;  // round-off of sums of N terms (observed <= 1e-14); 100x margin
  int checked = 0;
  for (const GatingSupport support : {GatingSupport::kPhaseEnd, GatingSupport::kAsymptotic})
    for (const double gm : {3.0, 2.5}) {
      RdmpOptions opt;
      opt.gating_support = support;
      opt.gating_m = gm;
      const RdmpModel m = LearnRdmp(LeavingDemo(), opt);
      RdmpSystem sys(m);
      const int N = m.basis.size(), D = m.dofs();
      std::vector<J4> c(N), h(N), wf(D * N), wr(D * N), phi(N);
      for (int i = 0; i < N; ++i) {
        c[i] = J4(m.basis.centres()(i));
        h[i] = J4(m.basis.widths()(i));
      }
      for (int i = 0; i < D * N; ++i) {
        wf[i] = J4(m.w_fwd.data()[i]);
        wr[i] = J4(m.w_rev.data()[i]);
      }
      rdmp_kernel::Params<J4> p;
      p.centres = c.data();
      p.widths = h.data();
      p.weights_fwd = wf.data();
      p.weights_rev = wr.data();
      p.alpha_y = J4(m.options.alpha_y);
      p.alpha_z = J4(m.options.alpha_z);
      p.gating_m = J4(gm);
      Eigen::MatrixXd J(1 + D, 1 + D);
      for (const double lambda : {1.0, -1.0, 0.4}) {
        sys.SetSpeed(lambda);
        for (int k = 0; k <= 20; ++k) {
          const double s = m.s_start * (0.98 - 1.96 * k / 20.0);  // inside both ends
          Eigen::VectorXd x(1 + D);
          x << s, 0.35 - 0.02 * k, 1.2 + 0.01 * k;
          sys.Jacobian(0.0, x, J);
          std::vector<J4> xj(1 + D), fj(1 + D);
          for (int q = 0; q <= D; ++q) xj[q] = J4(x(q), q);
          rdmp_kernel::Derivatives(m, &sys.map(0), lambda, p, xj.data(), fj.data(), phi.data());
          Eigen::MatrixXd Jad(1 + D, 1 + D);
          for (int r = 0; r <= D; ++r)
            for (int q = 0; q <= D; ++q) Jad(r, q) = fj[r].v(q);
          EXPECT_LE((J - Jad).cwiseAbs().maxCoeff(), kRoundOff * (1.0 + Jad.cwiseAbs().maxCoeff()))
              << ToString(support) << " m " << gm << " lambda " << lambda << " s " << s << "\nJ\n" << J << "\nJad\n" << Jad;
          ++checked;
        }
      }
    }
  EXPECT_EQ(checked, 2 * 2 * 3 * 21);
}

TEST(RdmpOptions, InvalidOptionsAreNamed) {
  RdmpOptions o;
  o.gating_m = -1.0;
  std::string err;
  EXPECT_FALSE(o.IsValid(&err));
  EXPECT_NE(err.find("gating_m"), std::string::npos);
  EXPECT_THROW(LearnRdmp(MonotoneDemo(), o), InputError);
}

TEST(RdmpLearning, DisplacementAmplitudeRefusesDegenerateDof) {
  RdmpOptions o;
  o.amplitude.mode = AmplitudeMode::kDisplacement;
  Demonstration d = InsertionDemo();
  d.y.col(1).array() += 0.0;
  d.y(d.samples() - 1, 1) = d.y(0, 1);  // exactly g = y0
  try {
    LearnRdmp(d, o);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("'y'"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace revdmp

#include "revdmp/rdmp_trajectory.hpp"

namespace revdmp {
namespace {

TEST(RdmpKernel, FastDerivativesEqualTheTemplatedKernel) {
  // RdmpSystem::Derivatives is a double fast path of rdmp_kernel::Derivatives
  // (the reference, used for automatic differentiation): the same equations
  // with the phase from one expm1, the gating's (1 - w)^m expanded and the
  // weights applied before normalising. They agree to round-off: relative to
  // the largest term of the sum, a few ulps amplified by the gating's
  // exponent 1 / (2m) near the phase ends (|dv/dw| w / v = 1/(2m) / (1 - (1-w)^m)
  // stays O(1) inside; at w_z ~ 1e-8 the formulas' absolute w_z errors of
  // ~1e-16 become relative 1e-8 in v): kTolerance applies inside |s| < s_end - 1e-6.
  constexpr double kTolerance = 1e-11;
  const Demonstration demo = testing::InsertionDemo();
  Eigen::VectorXd goal_shift(3);
  goal_shift << 0.1, -0.2, 0.05;
  int checked = 0;
  for (const GatingSupport support : {GatingSupport::kPhaseEnd, GatingSupport::kAsymptotic})
    for (const double gm : {3.0, 1.0, 2.5})
      for (const ForcingTerms terms : {ForcingTerms::kTwo, ForcingTerms::kSingle})
        for (const Stabilisation st : {Stabilisation::kStabilised, Stabilisation::kRaw}) {
          RdmpOptions o;
          o.gating_support = support;
          o.gating_m = gm;
          o.forcing_terms = terms;
          o.stabilisation = st;
          const RdmpModel m = LearnRdmp(demo, o);
          RdmpSystem sys(m);
          Eigen::VectorXd g(3);
          for (int j = 0; j < 3; ++j) g(j) = m.amplitude[static_cast<size_t>(j)].g + goal_shift(j) * m.amplitude[static_cast<size_t>(j)].range;
          sys.SetGoal(g);
          const double s_end = -m.s_start;
          std::vector<double> phi(static_cast<size_t>(m.basis.size()));
          for (const double lambda : {1.0, -1.0, 0.5, 0.0}) {
            sys.SetSpeed(lambda);
            for (int k = 0; k <= 40; ++k) {
              Eigen::VectorXd x(4), fast(4), ref(4);
              x(0) = -1.2 * s_end + 2.4 * s_end * k / 40.0;  // beyond both ends too
              if (std::abs(std::abs(x(0)) - s_end) < 1e-6) continue;
              for (int j = 0; j < 3; ++j)
                x(1 + j) = m.amplitude[static_cast<size_t>(j)].y0 + (0.3 * j - 0.2 + 0.03 * k) * m.amplitude[static_cast<size_t>(j)].range;
              sys.Derivatives(0.0, x, fast);
              rdmp_kernel::Derivatives(m, &sys.map(0), lambda, rdmp_kernel::ModelParams(m), x.data(), ref.data(), phi.data());
              for (int i = 0; i < 4; ++i) {
                const double scale = std::max(1.0, std::abs(ref(i))) * (i == 0 ? 1.0 : m.amplitude[static_cast<size_t>(i - 1)].range / m.duration);
                ASSERT_NEAR(fast(i), ref(i), kTolerance * scale)
                    << "component " << i << " s = " << x(0) << " lambda = " << lambda << " m = " << gm;
              }
              ++checked;
            }
          }
        }
  EXPECT_GT(checked, 2000);
  {
    // At the phase ends up to rounding (inside by less than kPhaseEndTolerance)
    // both give the forcing 0: the right-hand sides agree exactly there too.
    const RdmpModel m = LearnRdmp(demo, {});
    RdmpSystem sys(m);
    std::vector<double> phi(static_cast<size_t>(m.basis.size()));
    for (const double s : {m.s_start * (1.0 - 0.5 * kPhaseEndTolerance), -m.s_start * (1.0 - 0.5 * kPhaseEndTolerance)}) {
      Eigen::VectorXd x(4), fast(4), ref(4);
      x << s, m.amplitude[0].g, m.amplitude[1].g, m.amplitude[2].g;
      sys.Derivatives(0.0, x, fast);
      rdmp_kernel::Derivatives(m, &sys.map(0), 1.0, rdmp_kernel::ModelParams(m), x.data(), ref.data(), phi.data());
      EXPECT_EQ(rdmp_kernel::PhaseGatingValue(m.options.gating_support, s, -m.s_start, m.options.gating_m), 0.0);
      for (int i = 1; i < 4; ++i) EXPECT_NEAR(fast(i), ref(i), 1e-14 * m.amplitude[static_cast<size_t>(i - 1)].range) << s;
    }
  }
  // A non-finite phase gives a non-finite right-hand side (the integrators' signal).
  const RdmpModel m = LearnRdmp(demo, {});
  RdmpSystem sys(m);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(4), xdot(4);
  x(0) = std::nan("");
  sys.Derivatives(0.0, x, xdot);
  EXPECT_FALSE(xdot.tail(3).allFinite());
}

TEST(RdmpKernel, PhaseCacheGivesTheUncachedResult) {
  // Derivatives() keeps the phase part (phase, gating, kernels) of the last
  // phase state s. A second system that never hits the cache (its phase is
  // changed by a call at another s in between) must give bit-identical
  // right-hand sides for every sequence of calls: same s with other
  // positions, speeds of both signs (the other forcing term), goals changed
  // in between, Jacobians (which use their own scratch) in between, and a
  // NaN phase followed by the same finite phase again.
  const Demonstration demo = testing::InsertionDemo();
  const RdmpModel m = LearnRdmp(demo, {});
  RdmpSystem cached(m), fresh(m);
  const double s_end = -m.s_start;
  Eigen::VectorXd x(4), a(4), b(4), junk(4);
  Eigen::MatrixXd J(4, 4);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int compared = 0;
  for (int k = 0; k < 400; ++k) {
    const double s = (k % 50 == 7) ? std::nan("") : 1.3 * s_end * u(rng);
    for (int rep = 0; rep < 3; ++rep) {  // the same s three times: cache hits
      for (int j = 0; j < 3; ++j)
        x(1 + j) = m.amplitude[static_cast<size_t>(j)].y0 + u(rng) * m.amplitude[static_cast<size_t>(j)].range;
      x(0) = s;
      const double lambda = rep == 1 ? -0.7 : 1.0;
      cached.SetSpeed(lambda);
      fresh.SetSpeed(lambda);
      if (rep == 2) {
        Eigen::VectorXd g = cached.goal();
        g(1) += 0.01;
        cached.SetGoal(g);
        fresh.SetGoal(g);
        cached.Jacobian(0.0, x, J);
      }
      cached.Derivatives(0.0, x, a);
      Eigen::VectorXd other = x;
      other(0) = s + 0.25;  // moves fresh's cache away from s
      fresh.Derivatives(0.0, other, junk);
      fresh.Derivatives(0.0, x, b);
      for (int i = 0; i < 4; ++i) {
        if (std::isnan(b(i))) {
          ASSERT_TRUE(std::isnan(a(i))) << "k = " << k << " rep " << rep;
        } else {
          ASSERT_EQ(a(i), b(i)) << "k = " << k << " rep " << rep << " component " << i;
        }
      }
      ++compared;
    }
  }
  EXPECT_EQ(compared, 1200);
}

TEST(RdmpPathEvaluator, EqualsTheSystemBitForBit) {
  // The path planners' evaluator (rdmp_path.hpp) memoises the phase part of
  // the right-hand side per phase state and evaluates the DOFs with
  // RdmpSystem's own expressions: Derivatives, Roots and the path's second
  // derivative (dF/dx F)_y must be the system's bits, for every option that
  // enters those expressions, both speed signs and a speed that is not +-1,
  // start and goal changed between calls (the memo holds no DOF map), states
  // revisited (memo hits) and a memo small enough to be emptied many times.
  const Demonstration demo = testing::InsertionDemo();
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int compared = 0;
  for (const GatingSupport support : {GatingSupport::kPhaseEnd, GatingSupport::kAsymptotic})
    for (const ForcingTerms terms : {ForcingTerms::kTwo, ForcingTerms::kSingle})
      for (const Stabilisation st : {Stabilisation::kStabilised, Stabilisation::kRaw})
        for (const LdeForm form : {LdeForm::kNormalised, LdeForm::kPrinted}) {
          RdmpOptions o;
          o.gating_support = support;
          o.gating_m = support == GatingSupport::kPhaseEnd ? 3.0 : 2.5;
          o.forcing_terms = terms;
          o.stabilisation = st;
          o.lde_form = form;
          const RdmpModel m = LearnRdmp(demo, o);
          RdmpSystem sys(m), ref(m);
          RdmpPathEvaluator path(sys, 16);
          const double s_end = -m.s_start;
          std::vector<double> phases;
          for (int k = 0; k <= 60; ++k) phases.push_back(-s_end + 2.0 * s_end * k / 60.0);  // both ends exactly
          for (int k = 0; k < 40; ++k) phases.push_back(1.1 * s_end * u(rng));
          Eigen::VectorXd x(4), a(4), b(4), ga(8), gb(8);
          Eigen::MatrixXd J(4, 4);
          double ddy[3];
          for (int round = 0; round < 3; ++round)
            for (const double lambda : {1.0, -1.0, 0.6}) {
              path.SetSpeed(lambda);
              ref.SetSpeed(lambda);
              Eigen::VectorXd g = sys.goal(), y0 = sys.start();
              g(round % 3) += 0.05 * m.amplitude[static_cast<size_t>(round % 3)].range;
              y0((round + 1) % 3) -= 0.02 * m.amplitude[static_cast<size_t>((round + 1) % 3)].range;
              for (RdmpSystem* s : {&sys, &ref}) {
                s->SetGoal(g);
                s->SetStart(y0);
              }
              for (const double s : phases) {
                x(0) = s;
                for (int j = 0; j < 3; ++j)
                  x(1 + j) = m.amplitude[static_cast<size_t>(j)].y0 + 1.2 * u(rng) * m.amplitude[static_cast<size_t>(j)].range;
                ref.Derivatives(0.0, x, b);
                ref.Jacobian(0.0, x, J);
                ref.Roots(0.0, x, gb);
                path.Derivatives(0.0, x, a);
                for (int i = 0; i < 4; ++i) ASSERT_EQ(a(i), b(i)) << "s = " << s << " lambda " << lambda << " component " << i;
                a.setConstant(std::nan(""));
                path.PathDerivatives(x, a, ddy);
                for (int i = 0; i < 4; ++i) ASSERT_EQ(a(i), b(i)) << "s = " << s << " component " << i;
                for (int j = 0; j < 3; ++j) ASSERT_EQ(ddy[j], J.row(1 + j).dot(b)) << "s = " << s << " DOF " << j;
                path.Roots(0.0, x, ga);
                for (int i = 0; i < 8; ++i) ASSERT_EQ(ga(i), gb(i)) << "s = " << s << " root " << i;
                ++compared;
              }
            }
          EXPECT_GT(path.hits(), 0);
        }
  EXPECT_EQ(compared, 16 * 3 * 3 * 101);
  // A non-finite phase: the system's own non-finite values.
  const RdmpModel m = LearnRdmp(demo, {});
  RdmpSystem sys(m);
  RdmpPathEvaluator path(sys, 64);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(4), xdot(4);
  x(0) = std::nan("");
  double ddy[3];
  path.PathDerivatives(x, xdot, ddy);
  EXPECT_FALSE(xdot.tail(3).allFinite());
  EXPECT_THROW(RdmpPathEvaluator(sys, 8), InputError);
}

TEST(RdmpKernel, TemplatedRk4RolloutEqualsTheFixedStepIntegrator) {
  // The templated rollout (used for automatic differentiation) and the
  // FixedStepIntegrator over RdmpSystem run the same kernel with the same
  // steps: identical to round-off.
  const RdmpModel m = LearnRdmp(testing::LeavingDemo(), {});
  RdmpSystem sys(m);
  RolloutOptions o = testing::Rk4(0.004);
  o.output_times = Eigen::VectorXd::LinSpaced(51, 0.0, 2.0);
  const Trajectory a = Rollout(sys, o);
  std::vector<double> times(o.output_times.data(), o.output_times.data() + o.output_times.size());
  Eigen::VectorXd x0(3);
  sys.InitialState(x0);
  std::vector<double> y(times.size() * 2);
  rdmp_kernel::Rk4Scratch<double> scratch;
  rdmp_kernel::RolloutRk4(m, &sys.map(0), 1.0, rdmp_kernel::ModelParams(m), x0.data(), times, 0.004, y.data(), &scratch);
  for (size_t k = 0; k < times.size(); ++k)
    for (int j = 0; j < 2; ++j) EXPECT_NEAR(y[k * 2 + j], a.y(static_cast<Eigen::Index>(k), j), 1e-12);
}

}  // namespace
}  // namespace revdmp

namespace revdmp {
namespace {

TEST(RdmpSpeed, SmoothProfileIsAnExactTimeReparametrisation) {
  // With p = lambda f(z) (option B) the system is dx/dt = lambda(t) G(x):
  // the path under any speed profile is the lambda = 1 path at the
  // reparametrised time tau(t) = integral of lambda. Profile: full speed,
  // slow down to a halt, hold, resume (piecewise linear).
  RdmpOptions opt;
  opt.forcing_terms = ForcingTerms::kSingle;
  const RdmpModel m = LearnRdmp(testing::LeavingDemo(), opt);
  RdmpSystem sys(m);
  const SpeedSchedule profile = SpeedSchedule::Parse("linear:0:1,0.6:1,1.0:0,1.4:0,1.8:1");
  auto tau = [](double t) {  // integral of the profile
    if (t <= 0.6) return t;
    if (t <= 1.0) return 0.6 + (t - 0.6) - 0.5 * (t - 0.6) * (t - 0.6) / 0.4;
    if (t <= 1.4) return 0.8;
    if (t <= 1.8) return 0.8 + 0.5 * (t - 1.4) * (t - 1.4) / 0.4;
    return 1.0 + (t - 1.8);
  };
  RolloutOptions o = testing::TightCvode(1e-11);
  o.schedule = profile;
  o.output_times = Eigen::VectorXd::LinSpaced(49, 0.0, 2.4);
  const Trajectory a = Rollout(sys, o);
  RolloutOptions ref = testing::TightCvode(1e-11);
  ref.output_times.resize(a.t.size());
  for (Eigen::Index k = 0; k < a.t.size(); ++k) ref.output_times(k) = tau(a.t(k));
  // tau is not strictly increasing during the halt: sample the reference one by one.
  for (Eigen::Index k = 0; k < a.t.size(); ++k) {
    RolloutOptions r = testing::TightCvode(1e-11);
    r.output_times = Eigen::VectorXd::LinSpaced(2, 0.0, std::max(ref.output_times(k), 1e-9));
    const Trajectory b = Rollout(sys, r);
    for (int j = 0; j < 2; ++j) {
      EXPECT_NEAR(a.y(k, j), b.y(1, j), 1e-7) << "t = " << a.t(k) << " DOF " << j;
    }
    EXPECT_NEAR(a.lambda(k), profile.At(a.t(k)), 0.0);
  }
  // The halted part does not move.
  EXPECT_EQ(a.y.row(21), a.y.row(27));  // t = 1.05 and 1.35
}

TEST(RdmpSpeed, ReversingThroughZeroIsContinuous) {
  // Two forcing terms switch at lambda = 0, where both are multiplied by
  // lambda = 0: the velocity is continuous through the reversal.
  const RdmpModel m = LearnRdmp(testing::LeavingDemo(), {});
  RdmpSystem sys(m);
  RolloutOptions o = testing::Rk4(0.001);
  o.schedule = SpeedSchedule::Parse("linear:0:1,0.8:1,1.2:-1");
  o.output_times = Eigen::VectorXd::LinSpaced(2001, 0.0, 2.0);
  const Trajectory a = Rollout(sys, o);
  double worst = 0.0;
  for (Eigen::Index k = 2; k < a.t.size(); ++k) {
    // Second difference ~ acceleration * dt^2: bounded, no jump in velocity.
    worst = std::max(worst, (a.y.row(k) - 2.0 * a.y.row(k - 1) + a.y.row(k - 2)).cwiseAbs().maxCoeff());
  }
  EXPECT_LT(worst, 1e-4);  // |yddot| < 100 /s^2 * (1 ms)^2 for ranges ~1
}

}  // namespace
}  // namespace revdmp

namespace revdmp {
namespace {

TEST(RdmpKernel, GatingArgumentKeepsItsRelativeAccuracyAtThePhaseEnd) {
  // w_z = 1 - tanh^2 s / tanh^2 s_end, against long double, from the middle
  // to 1e-9 (relative) before the end. (z_end - |z|) has an absolute error of
  // ~2e-16, relative 2e-16 / w_z: 2e-12 at the switch to the sinh form
  // (kGatingArgumentSinhBelow = 1e-4), below which the sinh form keeps a few
  // ulps. Without it the error would reach 1e-5 at s_end (1 - 1e-9).
  constexpr double kRelative = 2e-16 / rdmp_kernel::kGatingArgumentSinhBelow;
  const double s_end = std::atanh(1.0 - 0.01);
  const GatingEnd e = MakeGatingEnd(GatingSupport::kPhaseEnd, s_end);
  for (double sign : {1.0, -1.0})
    for (int k = 0; k <= 90; ++k) {
      const double s = sign * s_end * (1.0 - std::pow(10.0, -k / 10.0));
      double z, w, wz;
      PhaseOfState(s, &z, &w);
      ASSERT_TRUE(rdmp_kernel::GatingArgument(e, s, z, w, &wz)) << s;
      // 1 - tanh^2 s / tanh^2 se = sinh(se - s) sinh(se + s) / (sinh^2 se cosh^2 s), in long double
      const long double ref = std::sinh(static_cast<long double>(s_end) - std::fabs(static_cast<long double>(s))) *
                              std::sinh(static_cast<long double>(s_end) + std::fabs(static_cast<long double>(s))) /
                              (std::sinh(static_cast<long double>(s_end)) * std::sinh(static_cast<long double>(s_end)) *
                               std::cosh(static_cast<long double>(s)) * std::cosh(static_cast<long double>(s)));
      EXPECT_LT(std::abs(static_cast<double>((wz - ref) / ref)), kRelative) << "s = " << s << " w_z = " << wz;
    }
}

}  // namespace
}  // namespace revdmp
