// Gain tuning under velocity limits (`revdmp tune`, solvers/revdmp/solvers/gain_problem.hpp):
// the program's derivatives against Ipopt's derivative checker and central
// differences; a feasible case checked on a dense rollout of the stored model
// forwards and backwards; an infeasible case reported with a time scale and no
// model; bounds; a limit for the wrong number of DOFs; NLopt's algorithms on
// the same problem. Real data: the first LASA "Angle" demonstration, every 5th
// sample (200 samples), so that every solve takes about a second.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <nlohmann/json.hpp>

#include "revdmp/workflow/prepare.hpp"
#include "revdmp/workflow/tuning.hpp"
#include "revdmp/models/builtin.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/solvers/gain_problem.hpp"
#include "revdmp/solvers/ipopt_gain_solver.hpp"
#include "revdmp/solvers/nlopt_gain_solver.hpp"
#include "revdmp/error.hpp"
#include "test_util.hpp"

namespace revdmp {
namespace {

using tuning::Gain;

// The requirement: the limit holds to 1e-6 (relative) at every output
// sample of a dense rollout.
constexpr double kLimitTolerance = 1e-6;
// Output spacing of the tests' own dense checks [s]: half the driver's default
// (1 ms), so the samples checked here are not the ones the driver checked.
constexpr double kDenseDt = 5e-4;

// LASA Angle #0, every `stride`-th sample (and the last); the supplied
// velocities are dropped (finite differences of the kept samples are used).
Demonstration Subsampled(const std::string& file, int stride) {
  std::vector<std::string> notes;
  PrepareOptions prep;
  prep.load.rate_hz = 100.0;  // robot3d Cshape files only
  prep.glitches = GlitchPolicy::kRepair;
  const Demonstration full = PrepareDemonstration(testing::DataDir() + "/" + file, prep, &notes);
  std::vector<int> keep;
  for (int k = 0; k < full.samples(); k += stride) keep.push_back(k);
  if (keep.back() != full.samples() - 1) keep.push_back(full.samples() - 1);
  Demonstration d;
  d.dof_names = full.dof_names;
  d.source = full.source + " (every " + std::to_string(stride) + "th sample)";
  d.t.resize(static_cast<Eigen::Index>(keep.size()));
  d.y.resize(static_cast<Eigen::Index>(keep.size()), full.dofs());
  for (size_t i = 0; i < keep.size(); ++i) {
    d.t(static_cast<Eigen::Index>(i)) = full.t(keep[i]);
    d.y.row(static_cast<Eigen::Index>(i)) = full.y.row(keep[i]);
  }
  return d;
}

Demonstration Angle() { return Subsampled("lasa/Angle.mat", 5); }

// Peak speed per DOF of the default-gain model (dense CVODE rollout, forward
// and reverse).
Eigen::VectorXd DefaultPeakSpeed(const Demonstration& demo, const RdmpOptions& base = {}) {
  tuning::GainProblemOptions o;
  o.v_max = Eigen::VectorXd::Ones(demo.dofs());
  return CheckLimits(LearnRdmp(demo, base), o, kDenseDt).peak_speed;
}

TuneOptions Options(const Eigen::VectorXd& v_max, const std::string& free, TuneSolver solver = TuneSolver::kIpopt) {
  TuneOptions o;
  o.problem.v_max = v_max;
  o.problem.free = tuning::ParseGainList(free);
  o.solver = solver;
  return o;
}

// The model as a user gets it: written to a file and read back.
RdmpModel RoundTrip(const RdmpModel& m) {
  const testing::ScratchDir dir("revdmp_tune");
  const std::string path = dir.Path("m.json");
  SaveModel(path, MakePrimitive(m));
  const Primitive back = LoadModel(path);
  return *back.As<RdmpModel>();
}

// ---------------------------------------------------------------------------
// Derivatives

// Ipopt's own first-order derivative checker at the starting point (pushed
// into the interior by Ipopt), on a program whose every component is exact
// forward-mode AD: asymptotic gating support, all five gains free.
TEST(TuneProblem, IpoptDerivativeCheckerFindsNoErrorExactAd) {
  REVDMP_REQUIRE_DATA();
  const Demonstration demo = Angle();
  RdmpOptions base;
  base.gating_support = GatingSupport::kAsymptotic;
  tuning::GainProblemOptions o;
  o.v_max = 0.9 * DefaultPeakSpeed(demo, base);
  o.free = tuning::ParseGainList("alpha_z,m,alpha_y,epsilon,lambda");
  o.reverse_weight = 0.5;
  // No acceleration limit or smoothness term here: the program computes
  // accelerations by a difference along the flow (step 1e-4 of the RK4 step),
  // whose rounding noise (~1e-9) is visible to the checker's 1e-7 perturbation;
  // they are checked with a larger step below.
  tuning::GainProblem p(demo, base, o);
  tuning::IpoptGainOptions io;
  io.derivative_test = true;
  io.max_iterations = 1;
  const tuning::SolverRunSummary s = tuning::SolveWithIpopt(p, io, p.InitialPoint());
  EXPECT_EQ(s.derivative_test_errors, 0) << s.derivative_test_report.substr(0, 4000);
  EXPECT_NE(s.derivative_test_report.find("No errors detected by derivative checker"), std::string::npos);
}

// The default phase-end support (every component exact, see gain_problem.hpp).
// At the checker's own perturbation 1e-7 its forward difference of the
// objective in alpha_y differs by 1.3e-4 (relative) from the exact component
// near the phase end's cusp; on a relative perturbation of 1e-5 it agrees.
TEST(TuneProblem, IpoptDerivativeCheckerFindsNoErrorPhaseEnd) {
  REVDMP_REQUIRE_DATA();
  const Demonstration demo = Angle();
  tuning::GainProblemOptions o;
  o.v_max = 0.9 * DefaultPeakSpeed(demo);
  o.free = tuning::ParseGainList("alpha_z,m,alpha_y,lambda");
  tuning::GainProblem p(demo, {}, o);
  tuning::IpoptGainOptions io;
  io.derivative_test = true;
  io.derivative_test_perturbation = 1e-5;
  io.max_iterations = 1;
  const tuning::SolverRunSummary s = tuning::SolveWithIpopt(p, io, p.InitialPoint());
  EXPECT_EQ(s.derivative_test_errors, 0) << s.derivative_test_report.substr(0, 4000);
}

// Our own check at an interior point away from the base gains: the gradient
// and every Jacobian entry against central differences (step 1e-4 in u; the
// truncation error is O(h^2) ~ 1e-8 times the third derivative).
TEST(TuneProblem, GradientAndJacobianMatchCentralDifferences) {
  REVDMP_REQUIRE_DATA();
  const Demonstration demo = Angle();
  struct Case {
    GatingSupport support;
    bool acceleration;  // acceleration limits and the smoothness term
  };
  for (const Case& cs : {Case{GatingSupport::kAsymptotic, false}, Case{GatingSupport::kPhaseEnd, false},
                         Case{GatingSupport::kPhaseEnd, true}}) {
    const GatingSupport support = cs.support;
    RdmpOptions base;
    base.gating_support = support;
    tuning::GainProblemOptions o;
    o.v_max = 0.8 * DefaultPeakSpeed(demo, base);
    o.free = tuning::ParseGainList("alpha_z,m,alpha_y,lambda");
    o.reverse_weight = 0.3;
    if (cs.acceleration) {
      o.a_max = Eigen::VectorXd::Constant(demo.dofs(), 500.0);
      o.smoothness_weight = 1e-3;
    }
    tuning::GainProblem p(demo, base, o);
    Eigen::VectorXd u(4);
    u << 0.1, -0.2, 0.3, -0.1;
    const tuning::Evaluation e = p.Evaluate(u, true);
    ASSERT_EQ(e.jacobian.rows(), p.num_all_constraints());
    const double h = 1e-4;
    for (int q = 0; q < 4; ++q) {
      Eigen::VectorXd up = u, um = u;
      up(q) += h;
      um(q) -= h;
      const tuning::Evaluation ep = p.Evaluate(up, false);
      const tuning::Evaluation em = p.Evaluate(um, false);
      const double g_fd = (ep.objective - em.objective) / (2 * h);
      // With accelerations the rounding noise of their flow difference (~1e-9)
      // divided by h dominates: 1e-4 instead of 1e-5.
      const double tol = cs.acceleration ? 1e-4 : 1e-5;
      EXPECT_NEAR(e.gradient(q), g_fd, tol * std::abs(g_fd) + 1e-9) << "objective, variable " << q;
      const Eigen::VectorXd j_fd = (ep.constraints - em.constraints) / (2 * h);
      Eigen::Index worst = 0;
      // Relative to max(1, |entry|): velocity constraints are O(1) with O(1)
      // derivatives, acceleration ones reach derivatives of O(100).
      const Eigen::ArrayXd scale = e.jacobian.col(q).cwiseAbs().array().max(1.0);
      const double err = ((j_fd - e.jacobian.col(q)).cwiseAbs().array() / scale).maxCoeff(&worst);
      EXPECT_LT(err, tol) << "constraint " << worst << ", variable " << q << ": AD " << e.jacobian(worst, q)
                           << ", central difference " << j_fd(worst) << " (support " << ToString(support) << ")";
    }
  }
}

// ---------------------------------------------------------------------------
// Issue 20: the exact derivative of the phase-end component (it was a central
// difference of the program) and the peak-window selection of the
// sample-point constraints against the solve on every sample point.

// The same optimum: objective within 1e-6 relative (issue 20).
constexpr double kSameOptimum = 1e-6;
// The old path's central-difference step in u (GainProblem::kPhaseEndStep).
constexpr double kOldStep = 1e-5;
// Relative rounding noise of one evaluation of the program (a rollout of a
// few hundred RK4 steps in double): a bound, 100 x the few ulps measured.
constexpr double kEvaluationNoise = 1e-13;

// Central differences of objective and constraints in variable q at step h.
struct Difference {
  double objective;
  Eigen::VectorXd constraints;
};
Difference Central(tuning::GainProblem& p, const Eigen::VectorXd& u, int q, double h) {
  Eigen::VectorXd up = u, um = u;
  up(q) += h;
  um(q) -= h;
  const tuning::Evaluation ep = p.Evaluate(up, false);
  const tuning::Evaluation em = p.Evaluate(um, false);
  return {(ep.objective - em.objective) / (2 * h), (ep.constraints - em.constraints) / (2 * h)};
}

// Every component of the gradient and the Jacobian, the phase-end one (which
// moves s_end = atanh(1 - epsilon) of the phase-end gating) included, equals
// the central difference at the old path's step h = 1e-5 (the value the old
// code returned for that component) to within that difference's own error:
// its truncation error, estimated by Richardson as (4/3) |D(h) - D(h/2)|
// (doubled for safety), plus its rounding error 2 noise |f| / h. Two
// couplings: epsilon following a free alpha_z (the default), and alpha_z
// following a free epsilon.
TEST(TuneExact, PhaseEndDerivativeMatchesCentralDifferencesAndTheOldPath) {
  REVDMP_REQUIRE_DATA();
  const Demonstration demo = Angle();
  for (const std::string free : {"alpha_z,m,alpha_y,lambda", "epsilon,m,alpha_y,lambda"}) {
    tuning::GainProblemOptions o;
    o.v_max = Eigen::Vector2d(20.0, 20.0);
    o.free = tuning::ParseGainList(free);
    o.reverse_weight = 0.3;
    tuning::GainProblem p(demo, {}, o);
    Eigen::VectorXd u(4);
    u << 0.1, -0.2, 0.3, -0.1;
    const tuning::Evaluation e = p.Evaluate(u, true);
    const double f_scale = std::max(1.0, std::abs(e.objective));
    const double c_scale = std::max(1.0, e.max_ratio);
    for (int q = 0; q < 4; ++q) {
      const Difference d1 = Central(p, u, q, kOldStep), d2 = Central(p, u, q, kOldStep / 2);
      const double tol_f = 2.0 * (4.0 / 3.0) * std::abs(d1.objective - d2.objective) +
                           2.0 * kEvaluationNoise * f_scale / kOldStep;
      EXPECT_NEAR(e.gradient(q), d1.objective, tol_f) << free << ": objective, variable " << q;
      const Eigen::ArrayXd tol_c = 2.0 * (4.0 / 3.0) * (d1.constraints - d2.constraints).array().abs() +
                                   2.0 * kEvaluationNoise * c_scale / kOldStep;
      const Eigen::ArrayXd err = (e.jacobian.col(q) - d1.constraints).array().abs();
      Eigen::Index worst = 0;
      const double excess = (err - tol_c).maxCoeff(&worst);
      EXPECT_LE(excess, 0.0) << free << ": constraint " << worst << ", variable " << q << ": exact "
                             << e.jacobian(worst, q) << ", central difference " << d1.constraints(worst)
                             << ", tolerance " << tol_c(worst);
    }
  }
}

// The derivatives are carried in Jets of as many components as there are free
// gains other than lambda (1..4), and lambda's in closed form (gain_problem.hpp).
// On one point (the same gains in every program: alpha_z given, so it does
// not follow epsilon), with velocity and acceleration limits and the
// reversal's error in the objective: values, each gain's column of gradient
// and Jacobian agree between the Jet sizes to round-off (the same operations
// in exact arithmetic; the compiler fuses multiply-adds differently per Jet
// size, and the refit's normal equations, condition ~1e6, and a thousand RK4
// steps amplify those 1e-16 differences: 6e-11 measured, kJetRoundOff 15x
// that), and lambda's column equals its central difference, whose
// truncation error is known exactly: c = lambda v with u = ln lambda gives
// (c(u + h) - c(u - h)) / 2h = c sinh(h) / h = c (1 + h^2/6 + ...), twice that
// for the accelerations (lambda^2), and the objective's lengthening term is
// a function of lambda alone.
constexpr double kJetRoundOff = 1e-9;
TEST(TuneExact, JetSizesAgreeToRoundOffAndTheTimeScaleIsExact) {
  REVDMP_REQUIRE_DATA();
  const Demonstration demo = Angle();
  // The point: the base gains moved away from their defaults (every program
  // is evaluated at its reference, u = 0, so the gains that are not free are
  // the same in all of them).
  RdmpOptions base;
  base.gating_support = GatingSupport::kAsymptotic;
  const RdmpOptions defaults = LearnRdmp(demo, base).options;
  base.alpha_z = defaults.alpha_z * std::exp(0.1);
  base.gating_m = defaults.gating_m * std::exp(-0.2);
  base.alpha_y = defaults.alpha_y * std::exp(0.3);
  base.epsilon = defaults.epsilon * std::exp(-0.15);
  tuning::GainProblemOptions o;
  o.v_max = 0.8 * DefaultPeakSpeed(demo, base);
  o.a_max = Eigen::VectorXd::Constant(demo.dofs(), 500.0);
  o.reverse_weight = 0.3;
  // Jet sizes 4 (and lambda), 1, 2, 3 (no lambda).
  const std::vector<std::string> sets = {"alpha_z,m,alpha_y,epsilon,lambda", "alpha_z,lambda", "m,epsilon,lambda",
                                         "alpha_z,m,alpha_y"};
  o.free = tuning::ParseGainList(sets[0]);
  tuning::GainProblem ref(demo, base, o);
  const tuning::Evaluation e_ref = ref.Evaluate(Eigen::VectorXd::Zero(5), true);
  for (const std::string& set : sets) {
    o.free = tuning::ParseGainList(set);
    tuning::GainProblem p(demo, base, o);
    const int n = p.num_variables();
    const tuning::Evaluation e = p.Evaluate(Eigen::VectorXd::Zero(n), true);
    EXPECT_NEAR(e.objective, e_ref.objective, kJetRoundOff * std::abs(e_ref.objective)) << set;
    EXPECT_LE((e.constraints - e_ref.constraints).cwiseAbs().maxCoeff(), kJetRoundOff) << set;
    for (int q = 0; q < n; ++q) {
      const Gain g = o.free[static_cast<size_t>(q)];
      const int r = static_cast<int>(std::find(ref.free().begin(), ref.free().end(), g) - ref.free().begin());
      EXPECT_NEAR(e.gradient(q), e_ref.gradient(r), kJetRoundOff * std::max(1.0, std::abs(e_ref.gradient(r))))
          << set << ": objective, " << ToString(g);
      const double scale = std::max(1.0, e_ref.jacobian.col(r).cwiseAbs().maxCoeff());
      EXPECT_LE((e.jacobian.col(q) - e_ref.jacobian.col(r)).cwiseAbs().maxCoeff(), kJetRoundOff * scale)
          << set << ": Jacobian, " << ToString(g);
    }
  }
  // lambda's column against its central difference, corrected by the known
  // factor, at lambda = e^-0.1 (every free gain moved).
  const int l = 4;
  Eigen::VectorXd u_ref(5);
  u_ref << 0.05, -0.1, 0.1, 0.05, -0.1;
  const tuning::Evaluation e_l = ref.Evaluate(u_ref, true);
  const double h = 1e-3;
  Eigen::VectorXd up = u_ref, um = u_ref;
  up(l) += h;
  um(l) -= h;
  const tuning::Evaluation ep = ref.Evaluate(up, false), em = ref.Evaluate(um, false);
  const int D = demo.dofs();
  for (const tuning::RunInfo& run : ref.runs()) {
    for (int i = 0; i < 2 * run.samples * D; ++i) {
      const int k = run.first_constraint + i;
      const double power = i < run.samples * D ? 1.0 : 2.0;  // velocity, acceleration
      const double fd = (ep.constraints(k) - em.constraints(k)) / (2 * h);
      const double exact_fd = e_l.jacobian(k, l) * std::sinh(power * h) / (power * h);
      ASSERT_NEAR(fd, exact_fd, kJetRoundOff / h * std::max(1.0, std::abs(e_l.constraints(k))))
          << run.name << ", constraint " << i;
    }
  }
  // The objective: only the lengthening term depends on lambda, L(u) = 100 (e^-u - 1).
  const auto term = [&](double ul) { const double L = 100.0 * (std::exp(-ul) - 1.0); return o.duration_weight * L * L; };
  const double fd = (ep.objective - em.objective) / (2 * h);
  EXPECT_NEAR(fd, (term(up(l)) - term(um(l))) / (2 * h), kJetRoundOff / h * e_l.objective);
  const double lambda = std::exp(u_ref(l)), L = 100.0 * (1.0 / lambda - 1.0);
  EXPECT_NEAR(e_l.gradient(l), -200.0 * o.duration_weight * L / lambda, kJetRoundOff * std::abs(e_l.gradient(l)));
}

// The case on 200 samples (--vmax 20,20, alpha_z, m, alpha_y and the
// time scale free): Ipopt on every sample point (the old program's
// constraints) is the reference; Ipopt and SLSQP with the default selection
// (the peaks of the screened points, the default peak_window) and with a narrow window
// (1: the peaks move out of it, so the driver must add them and solve again)
// reach the same optimum with fewer constraints (SLSQP: with the default
// window), each written model passing the dense check.
TEST(TuneExact, PeakWindowReachesTheOptimumOfEverySamplePoint) {
  REVDMP_REQUIRE_DATA();
  const Demonstration demo = Angle();
  TuneOptions all;
  all.problem.v_max = Eigen::Vector2d(20.0, 20.0);
  all.problem.free = tuning::ParseGainList("alpha_z,m,alpha_y,lambda");
  all.screen = 0.0;
  all.peak_window = -1;
  const TuneSummary s_all = TuneGains(demo, {}, all, nullptr);
  ASSERT_EQ(s_all.status, TuneStatus::kFeasible) << s_all.FullReport();
  EXPECT_EQ(s_all.constraints, s_all.all_constraints);
  for (const TuneSolver solver : {TuneSolver::kIpopt, TuneSolver::kNloptSlsqp}) {
    for (const int window : {10, 1}) {
      TuneOptions o = all;
      o.solver = solver;
      o.screen = TuneOptions().screen;
      o.peak_window = window;
      RdmpModel m;
      const TuneSummary s = TuneGains(demo, {}, o, &m);
      ASSERT_EQ(s.status, TuneStatus::kFeasible) << s.FullReport();
      EXPECT_LT(s.constraints, s_all.all_constraints) << "window " << window;
      // SLSQP after a re-solve (window 1) can stop at once at its start, a
      // feasible point near the optimum: only the limit is checked there.
      if (solver == TuneSolver::kIpopt || window == TuneOptions().peak_window) {
        EXPECT_NEAR(s.final_objective, s_all.final_objective, kSameOptimum * s_all.final_objective)
            << ToString(solver) << ", window " << window << "\n"
            << s.FullReport() << "\n"
            << s_all.FullReport();
      }
      const LimitCheck c = CheckLimits(m, o.problem, kDenseDt);
      EXPECT_LE(c.velocity_ratio, 1.0 + kLimitTolerance) << ToString(solver) << ", window " << window << ": " << c.where;
    }
  }
}

// ---------------------------------------------------------------------------
// Feasible, infeasible, bounds

// The default gains exceed 90 % of their own peak speed by construction; with
// the time scale free the tuned model satisfies the limit at every output
// sample of a dense rollout of the stored model, forwards and backwards, and
// sits on the limit (were it strictly inside, a larger time scale would lower
// the objective: the optimum is not reached).
TEST(TuneGains, FeasibleLimitHoldsOnDenseRolloutForwardsAndBackwards) {
  REVDMP_REQUIRE_DATA();
  const Demonstration demo = Angle();
  const Eigen::VectorXd peak = DefaultPeakSpeed(demo);
  const TuneOptions o = Options(0.9 * peak, "alpha_z,m,alpha_y,lambda");
  RdmpModel tuned;
  const TuneSummary s = TuneGains(demo, {}, o, &tuned);
  ASSERT_EQ(s.status, TuneStatus::kFeasible) << s.FullReport();
  EXPECT_GT(s.initial_check.velocity_ratio, 1.1) << "the default gains must exceed the limit";

  const RdmpModel m = RoundTrip(tuned);
  tuning::GainProblemOptions check = o.problem;
  check.reverse = true;
  const LimitCheck c = CheckLimits(m, check, kDenseDt);
  EXPECT_LE(c.velocity_ratio, 1.0 + kLimitTolerance) << c.where;
  EXPECT_GT(c.velocity_ratio, 0.99) << "the limit is not active at the optimum: " << c.where;
  // Forward and reverse, each over T (1 + tail) / lambda at 0.5 ms.
  EXPECT_GE(c.samples, static_cast<long>(2 * 1.25 * m.duration / kDenseDt));

  // Reproduction: the time scale is the one the limit forces (the base
  // model's peak over the limit, 0.9, up to what the gains gain), and the
  // re-timed rollout reproduces the demonstration as the default gains do.
  const double lambda = s.final_gains[Gain::kTimeScale];
  EXPECT_GE(lambda, 0.9 * (1 - 1e-3));
  EXPECT_LT(lambda, 1.0);
  EXPECT_NEAR(m.duration, demo.duration() / lambda, 1e-9 * m.duration);
  EXPECT_LT(s.final_cvode_rmse_pct, 0.2);
  EXPECT_LE(s.final_rmse_pct, s.initial_rmse_pct * 1.05);
}

// 50 % of the default peak speed at the demonstrated timing: the weights are
// refitted to the demonstration, so no gain setting slows it by a factor two.
// Reported as infeasible with the time scale that makes it feasible (and the
// slowed model is checked densely); no model is returned.
TEST(TuneGains, InfeasibleReportsTimeScaleAndReturnsNoModel) {
  REVDMP_REQUIRE_DATA();
  const Demonstration demo = Angle();
  const Eigen::VectorXd peak = DefaultPeakSpeed(demo);
  TuneOptions o = Options(0.5 * peak, "alpha_z,m,alpha_y");
  o.ipopt.max_iterations = 60;
  RdmpModel tuned;
  tuned.duration = -1.0;  // a marker: must stay untouched
  const TuneSummary s = TuneGains(demo, {}, o, &tuned);
  EXPECT_EQ(s.status, TuneStatus::kInfeasible) << s.FullReport();
  EXPECT_EQ(tuned.duration, -1.0);
  EXPECT_GT(s.best_ratio_demonstrated_timing, 1.0);
  EXPECT_GT(s.suggested_time_scale, 0.0);
  EXPECT_LT(s.suggested_time_scale, 0.55);
  ASSERT_EQ(s.smallest_feasible_vmax.size(), demo.dofs());
  for (int j = 0; j < demo.dofs(); ++j) EXPECT_GT(s.smallest_feasible_vmax(j), o.problem.v_max(j));
  // The slowed model the suggestion rests on satisfies the limit densely.
  EXPECT_LE(s.final_check.velocity_ratio, 1.0 + kLimitTolerance);
  EXPECT_NE(s.message.find("infeasible at the demonstrated timing"), std::string::npos) << s.message;
}

TEST(TuneGains, BoundsAreRespectedByEverySolver) {
  REVDMP_REQUIRE_DATA();
  const Demonstration demo = Angle();
  const Eigen::VectorXd peak = DefaultPeakSpeed(demo);
  for (TuneSolver solver :
       {TuneSolver::kIpopt, TuneSolver::kNloptSlsqp, TuneSolver::kNloptMma, TuneSolver::kNloptCobyla}) {
    TuneOptions o = Options(0.9 * peak, "alpha_z,m,alpha_y,lambda", solver);
    // Narrow bounds, some of which the unconstrained optimum lies outside.
    auto& b = o.problem.bounds;
    b[static_cast<size_t>(Gain::kAlphaZ)] = {2.0, 2.5};
    b[static_cast<size_t>(Gain::kGatingM)] = {2.5, 3.5};
    b[static_cast<size_t>(Gain::kAlphaY)] = {1.0, 2.0};
    b[static_cast<size_t>(Gain::kTimeScale)] = {0.5, 0.95};
    RdmpModel tuned;
    const TuneSummary s = TuneGains(demo, {}, o, &tuned);
    ASSERT_EQ(s.status, TuneStatus::kFeasible) << ToString(solver) << "\n" << s.FullReport();
    for (Gain g : o.problem.free) {
      const auto& bound = b[static_cast<size_t>(g)];
      const double v = s.final_gains[g];
      EXPECT_GE(v, bound.lower * (1 - 1e-12)) << ToString(solver) << " " << tuning::ToString(g);
      EXPECT_LE(v, bound.upper * (1 + 1e-12)) << ToString(solver) << " " << tuning::ToString(g);
    }
    EXPECT_NEAR(tuned.options.gating_m, s.final_gains[Gain::kGatingM], 1e-12);
  }
}

TEST(TuneGains, LimitForTheWrongNumberOfDofsIsRejected) {
  REVDMP_REQUIRE_DATA();
  const Demonstration demo = Angle();
  TuneOptions o = Options(Eigen::Vector3d(1.0, 1.0, 1.0), "alpha_z,m");
  try {
    TuneGains(demo, {}, o, nullptr);
    FAIL() << "a 3-value limit for a 2-DOF demonstration was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("has 3 values; the demonstration has 2 DOFs (x, y)"), std::string::npos)
        << e.what();
  }
  o.problem.v_max = Eigen::Vector2d(1.0, 1.0);
  o.problem.a_max = Eigen::VectorXd::Ones(1);
  EXPECT_THROW(TuneGains(demo, {}, o, nullptr), InputError);
}

// NLopt's algorithms on the identical problem: each returns a model that
// satisfies the limit densely, and its objective is close to Ipopt's (they
// solve the same program; the derivative-free COBYLA is allowed more).
TEST(TuneGains, NloptAlgorithmsOnTheSameProblem) {
  REVDMP_REQUIRE_DATA();
  const Demonstration demo = Angle();
  const Eigen::VectorXd peak = DefaultPeakSpeed(demo);
  const TuneSummary ipopt = TuneGains(demo, {}, Options(0.9 * peak, "alpha_z,m,alpha_y,lambda"), nullptr);
  ASSERT_EQ(ipopt.status, TuneStatus::kFeasible) << ipopt.FullReport();
  for (TuneSolver solver : {TuneSolver::kNloptSlsqp, TuneSolver::kNloptMma, TuneSolver::kNloptCobyla}) {
    RdmpModel tuned;
    const TuneOptions o = Options(0.9 * peak, "alpha_z,m,alpha_y,lambda", solver);
    const TuneSummary s = TuneGains(demo, {}, o, &tuned);
    ASSERT_EQ(s.status, TuneStatus::kFeasible) << ToString(solver) << "\n" << s.FullReport();
    EXPECT_EQ(s.solver, ToString(solver));
    EXPECT_GT(s.function_evaluations, 0);
    const LimitCheck c = CheckLimits(RoundTrip(tuned), o.problem, kDenseDt);
    EXPECT_LE(c.velocity_ratio, 1.0 + kLimitTolerance) << ToString(solver) << " " << c.where;
    const double slack = solver == TuneSolver::kNloptCobyla ? 0.05 : 0.01;
    EXPECT_LE(s.final_objective, ipopt.final_objective * (1 + slack) + 1e-6)
        << ToString(solver) << " objective " << s.final_objective << " vs Ipopt " << ipopt.final_objective;
  }
}

// ---------------------------------------------------------------------------
// Command line

using testing::CliResult;
using testing::Exists;
using testing::RunCli;

nlohmann::json ReadJson(const std::string& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in.good()) << path << " was not written";
  std::stringstream ss;
  ss << in.rdbuf();
  return nlohmann::json::parse(ss.str());
}

class TuneCli : public ::testing::Test {
 protected:
  void SetUp() override {
    // A minimum-jerk reach in two joints over 1.99 s (peak speeds 0.47 and
    // about 0.5 rad/s), 200 samples.
    std::ofstream f(Path("demo.csv"));
    f << "t,shoulder,elbow\n";
    for (int k = 0; k < 200; ++k) {
      const double t = 0.01 * k, u = t / 1.99;
      const double s = u * u * u * (10 - 15 * u + 6 * u * u);
      f << t << "," << 0.2 + 0.5 * s << "," << -0.3 - 0.4 * s + 0.1 * std::sin(M_PI * s) << "\n";
    }
  }
  std::string Path(const std::string& name) const { return dir_ + "/" + name; }
  testing::ScratchDir scratch_{"revdmp_tunecli"};
  std::string dir_ = scratch_.path();
};

TEST_F(TuneCli, WrongNumberOfLimitsIsRejectedWithoutOutput) {
  const std::string out = Path("m.json");
  // Bad input: exit status 2, a message naming the problem, no model file.
  const std::pair<const char*, const char*> cases[] = {
      {"--vmax 1,1,1", "--vmax has 3 values"},
      {"--vmax 1,1,1", "2 DOFs"},
      {"--vmax 1,1 --amax 3", "--amax: acceleration limit has 1 values"},
      {"--vmax 1,-1", "v_max[1] = -1"},
      {"--vmax 1,1 --free alpha_z,speed", "unknown gain 'speed'"},
  };
  for (const auto& [flags, needle] : cases) {
    const CliResult r = RunCli("tune " + Path("demo.csv") + " -o " + out + " " + flags);
    EXPECT_EQ(r.code, 2) << flags << "\n" << r.out;
    EXPECT_NE(r.out.find(needle), std::string::npos) << flags << ": message lacks '" << needle << "'\n" << r.out;
    EXPECT_FALSE(Exists(out)) << flags;
  }
}

TEST_F(TuneCli, InfeasibleExitsWithStatusFiveAndWritesNoModel) {
  const std::string out = Path("m.json"), summary = Path("s.json");
  const CliResult r = RunCli("tune " + Path("demo.csv") + " -o " + out + " --vmax 0.2,0.2 --max-iter 60 --summary " + summary);
  EXPECT_EQ(r.code, 5) << r.out;
  EXPECT_NE(r.out.find("infeasible at the demonstrated timing"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("time scale"), std::string::npos) << r.out;
  EXPECT_FALSE(Exists(out));
  // The summary (a report, not a model) is written, with the suggestion.
  const nlohmann::json j = ReadJson(summary);
  EXPECT_EQ(j.at("status"), "infeasible");
  EXPECT_GT(j.at("suggested_time_scale").get<double>(), 0.0);
  EXPECT_LT(j.at("suggested_time_scale").get<double>(), 1.0);
  EXPECT_EQ(j.at("smallest_feasible_vmax").size(), 2u);
}

TEST_F(TuneCli, FeasibleWritesModelThatRolloutExecutes) {
  const std::string out = Path("m.json");
  CliResult r = RunCli("tune " + Path("demo.csv") + " -o " + out + " --vmax 0.45,0.45 --free alpha_z,m,alpha_y,lambda");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("status              feasible"), std::string::npos) << r.out;
  ASSERT_TRUE(Exists(out));
  r = RunCli("rollout " + out + " -o " + Path("r.csv") + " --dt 0.01");
  EXPECT_EQ(r.code, 0) << r.out;
}

// The documented workflow (docs/profile.md): gains tuned first (the model
// then respects the velocity limit at the demonstrated timing), the speed
// profile second, on the tuned model, through the command line. Under the
// same limit and lambda <= 1 the profile is the demonstrated timing: lambda
// = 1 at every grid point but the two rest points (whose intervals take 2h
// instead of h); under a tighter limit and an acceleration limit the profile's
// executed trajectory stays within both.
TEST_F(TuneCli, TunedModelThenProfileOnTheTunedPath) {
  const std::string tuned = Path("tuned.json"), p1 = Path("p1.json"), p2 = Path("p2.json"), tr = Path("t.csv");
  CliResult r = RunCli("tune " + Path("demo.csv") + " -o " + tuned + " --vmax 0.45,0.45 --free alpha_z,m,alpha_y,lambda");
  ASSERT_EQ(r.code, 0) << r.out;
  const int n = 400;
  r = RunCli("profile " + tuned + " -o " + p1 + " --vmax 0.45,0.45 --max-speed 1 --intervals " + std::to_string(n));
  ASSERT_EQ(r.code, 0) << r.out;
  const nlohmann::json j1 = ReadJson(p1);
  const double length = j1.at("length").get<double>(), h = length / n;
  const std::vector<double> lambda = j1.at("lambda").get<std::vector<double>>();
  ASSERT_EQ(lambda.size(), static_cast<size_t>(n + 1));
  double lmin = 1.0;
  for (int i = 1; i < n; ++i) lmin = std::min(lmin, lambda[static_cast<size_t>(i)]);
  // tune's limit holds within its own dense check's tolerance (1e-6).
  EXPECT_GT(lmin, 1.0 - 1e-6);
  EXPECT_NEAR(j1.at("traversal_time").get<double>(), length + 2.0 * h, 1e-6 * length);

  r = RunCli("profile " + tuned + " -o " + p2 + " --vmax 0.3,0.3 --amax 60% --intervals " + std::to_string(n));
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("acceleration limit binds at"), std::string::npos) << r.out;
  const std::vector<double> amax = ReadJson(p2).at("limits").at("amax").get<std::vector<double>>();
  ASSERT_EQ(amax.size(), 2u);
  EXPECT_NE(r.out.find("time saved"), std::string::npos) << r.out;
  r = RunCli("rollout " + tuned + " --speed-profile " + p2 + " -o " + tr + " --dt 0.001");
  ASSERT_EQ(r.code, 0) << r.out;
  std::ifstream in(tr);
  std::string line;
  std::getline(in, line);
  std::vector<std::array<double, 3>> rows;
  while (std::getline(in, line)) {
    std::array<double, 3> v{};
    ASSERT_EQ(std::sscanf(line.c_str(), "%lf,%lf,%lf", &v[0], &v[1], &v[2]), 3) << line;
    rows.push_back(v);
  }
  ASSERT_GT(rows.size(), 100u);
  // Central differences of the executed positions: within the limits to
  // their O(dt^2) error (and the CSV's 10 significant digits).
  double vpeak = 0.0, aratio = 0.0;
  for (size_t k = 1; k + 1 < rows.size(); ++k)
    for (int c = 1; c <= 2; ++c) {
      // The last sample is at the traversal time: its spacing is shorter.
      const double d1 = rows[k][0] - rows[k - 1][0], d2 = rows[k + 1][0] - rows[k][0];
      vpeak = std::max(vpeak, std::abs(rows[k + 1][c] - rows[k - 1][c]) / (d1 + d2));
      const double a = 2.0 * ((rows[k + 1][c] - rows[k][c]) / d2 - (rows[k][c] - rows[k - 1][c]) / d1) / (d1 + d2);
      aratio = std::max(aratio, std::abs(a) / amax[static_cast<size_t>(c - 1)]);
    }
  EXPECT_LT(vpeak, 0.3 * (1.0 + 1e-3));
  EXPECT_GT(vpeak, 0.3 * (1.0 - 1e-2)) << "the velocity limit binds";
  EXPECT_LT(aratio, 1.0 + 1e-2);
  EXPECT_GT(aratio, 1.0 - 5e-2) << "the acceleration limit binds";
}

// --dry-run: the default gains against the limits, nothing solved or written
// but the summary; the peak speed it prints is the dense check's.
TEST_F(TuneCli, DryRunReportsTheDefaultPeakSpeedsAndWritesNoModel) {
  const std::string out = Path("m.json"), summary = Path("s.json");
  const CliResult r = RunCli("tune " + Path("demo.csv") + " -o " + out + " --vmax 0.2,0.2 --dry-run --summary " + summary);
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("peak speed per DOF"), std::string::npos) << r.out;
  EXPECT_FALSE(Exists(out));
  const nlohmann::json j = ReadJson(summary);
  EXPECT_EQ(j.at("status"), "dry-run");
  // The demonstration's own peak speed (the elbow's, from the formula of
  // SetUp sampled at 1e-5 of the duration): the model reproduces it, and its
  // reversal, to about 1 %.
  double peak = 0.0;
  for (int i = 0; i <= 100000; ++i) {
    const double u = i / 100000.0, s = u * u * u * (10 - 15 * u + 6 * u * u);
    const double sd = 30 * u * u * (1 - u) * (1 - u) / 1.99;
    peak = std::max({peak, 0.5 * sd, std::abs((-0.4 + 0.1 * M_PI * std::cos(M_PI * s)) * sd)});
  }
  const double ratio = j.at("initial_velocity_ratio").get<double>();
  EXPECT_NEAR(ratio * 0.2, peak, 0.01 * peak);
}

}  // namespace
}  // namespace revdmp
