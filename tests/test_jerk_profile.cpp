// Jerk-limited speed profiles (solvers/revdmp/solvers/jerk_profile.hpp,
// docs/formulation.md §12.8) and the path's third derivative
// (revdmp/path_derivatives.hpp).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <stdlib.h>

#include "model_fixtures.hpp"
#include "test_util.hpp"
#include "revdmp/io/demo_io.hpp"
#include "revdmp/models/builtin.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/path_derivatives.hpp"
#include "revdmp/primitive.hpp"
#include "revdmp/rdmp.hpp"
#include "revdmp/solvers/jerk_profile.hpp"
#include "revdmp/speed_profile.hpp"
#include "revdmp/workflow/rollout.hpp"

namespace revdmp {
namespace {


// The relative tolerance of every limit at the dense check.
constexpr double kLimitTolerance = 1e-6;

// Monotone in both DOFs, nearly inside [y0, g]: the path starts on the
// stabilised LDE's kink and crosses it once just after the start
// (z = -0.9889), where the profile comes to rest (formulation §12.8).
RdmpModel Monotone() {
  RdmpOptions o;
  o.forcing_terms = ForcingTerms::kSingle;
  return LearnRdmp(testing::MonotoneTwoDofDemo(), o);
}

// Limits at fractions of the nominal path's peaks in `direction`: |ybar'|
// over the path, |ybar''| and |ybar'''| over its middle 90 % (the gating's
// onset makes them unbounded at the ends).
ProfileLimits PeakLimits(SpeedProfilePlanner& planner, ProfileDirection direction, double vf, double af, double jf) {
  const int D = planner.system().dofs();
  ProfileLimits lim;
  lim.vmax = Eigen::VectorXd::Constant(D, 1e9);
  planner.SetLimits(lim);
  planner.Plan(direction);
  Eigen::VectorXd vpeak, apeak;
  PathPeaks(planner.geometry(), &vpeak, &apeak);
  lim.vmax = vf * vpeak;
  lim.amax = af * apeak;
  lim.jmax = jf * PathJerkPeak(planner.system(), planner.geometry().state,
                               direction == ProfileDirection::kForward ? 1.0 : -1.0);
  return lim;
}

SpeedProfileOptions Grid(int n) {
  SpeedProfileOptions so;
  so.intervals = n;
  so.check_subdivisions = 16;
  return so;
}

TEST(PathDerivatives, MatchTheSystemAndFiniteDifferencesAlongThePath) {
  // ybar' and ybar'' against the system's own right-hand side and Jacobian
  // (the same equations, double fast path: round-off), ybar''' against the
  // central difference of ybar'' along the RK4 path (step k: error
  // k^2 / 6 |ybar^(5)| plus RK4's; halving k must shrink it about 4 times).
  const RdmpModel model = Monotone();
  for (ProfileDirection dir : {ProfileDirection::kForward, ProfileDirection::kBackward}) {
    SpeedProfileOptions so = Grid(100);
    SpeedProfilePlanner planner(model, so);
    ProfileLimits lim;
    lim.vmax = Eigen::VectorXd::Constant(2, 1e9);
    planner.SetLimits(lim);
    ASSERT_TRUE(planner.Plan(dir).ok());
    const PathGeometry& g = planner.geometry();
    PathDerivatives pd(planner.system());
    const double d = dir == ProfileDirection::kForward ? 1.0 : -1.0;
    const Eigen::Index M = g.state.rows();
    Eigen::MatrixXd d3(M, 2);
    double e1 = 0.0, e2 = 0.0, s1 = 0.0, s2 = 0.0;
    for (Eigen::Index k = 0; k < M; ++k) {
      double dy[2], ddy[2], dddy[2];
      const Eigen::VectorXd x = g.state.row(k).transpose();
      pd.At(d, x, dy, ddy, dddy);
      for (int j = 0; j < 2; ++j) {
        e1 = std::max(e1, std::abs(dy[j] - g.dy(k, j)));
        e2 = std::max(e2, std::abs(ddy[j] - g.ddy(k, j)));
        s1 = std::max(s1, std::abs(g.dy(k, j)));
        s2 = std::max(s2, std::abs(g.ddy(k, j)));
        d3(k, j) = dddy[j];
      }
    }
    EXPECT_LT(e1, 1e-12 * s1);
    EXPECT_LT(e2, 1e-9 * s2);
    double err[2] = {0.0, 0.0}, scale = 0.0;
    for (int q = 0; q < 2; ++q) {
      const Eigen::Index st = q == 0 ? 2 : 1;  // spacing in fine steps
      for (Eigen::Index k = M / 10; k < M - M / 10; ++k)
        for (int j = 0; j < 2; ++j) {
          const double fd = (g.ddy(k + st, j) - g.ddy(k - st, j)) / (2.0 * st * g.step);
          err[q] = std::max(err[q], std::abs(fd - d3(k, j)));
          scale = std::max(scale, std::abs(d3(k, j)));
        }
    }
    if (getenv("REVDMP_PROFILE_VERBOSE"))
      std::printf("%s: dy %.3g ddy %.3g dddy fd error %.3g (2k) %.3g (k) of %.3g\n", ToString(dir).c_str(), e1 / s1,
                  e2 / s2, err[0], err[1], scale);
    // Measured: 1.4 of a peak 280 at k = 1.25e-3 (the largest near the
    // gating's onset, |ybar^(5)| ~ 5e6), 5.6 at 2k: the ratio 3.9 of a
    // second-order difference converging to the exact value.
    EXPECT_LT(err[1], 1e-2 * scale);
    EXPECT_LT(err[1], 0.3 * err[0]) << "second-order convergence of the difference to the exact value";
    EXPECT_GT(err[1], 0.2 * err[0]);
  }
}

struct Dense {
  double rv = 0.0, ra = 0.0, rj = 0.0;  // largest ratios at the samples (formula, ybar''' exact)
  double rj_fd = 0.0;  // largest |central difference of a| / jmax (a mean of the jerk: <= its sup)
  Trajectory tr;
  Eigen::MatrixXd acc;  // samples x DOFs: the executed acceleration
};

// Executes the profile with CVODE (the cubic schedule rollout --speed-profile
// uses) and evaluates at each output sample's state: v = lambda ybar',
// a = lambda_dot ybar' + lambda^2 ybar'', j = lambda_ddot ybar' +
// 3 lambda lambda_dot ybar'' + lambda^3 ybar''' (ybar''' from
// PathDerivatives), lambda's derivatives from the profile's cubic at the
// sample's time (both sides at a knot). Independently of ybar''', the
// central difference of the sampled acceleration is the mean of the jerk
// over two samples, so it is bounded by the jerk's supremum.
Dense DenseRatios(const RdmpModel& model, const SpeedProfileFile& f, int samples) {
  const SpeedProfile& p = f.profile;
  RolloutOptions o = testing::TightCvode(1e-11);
  UseSpeedProfile(f, &o);
  o.dt = p.traversal_time / samples;
  RdmpSystem sys(model);
  Dense r;
  r.tr = Rollout(sys, o);
  const ProfileLimits& lim = f.limits;
  RdmpSystem unit(model);
  PathDerivatives pd(unit);
  const double dir = p.direction == ProfileDirection::kForward ? 1.0 : -1.0;
  const int D = model.dofs();
  const Eigen::Index K = r.tr.t.size();
  Eigen::MatrixXd acc(K, D);
  for (Eigen::Index k = 0; k < K; ++k) {
    const Eigen::VectorXd x = r.tr.state.row(k).transpose();
    double dy[8], ddy[8], dddy[8];
    pd.At(dir, x, dy, ddy, dddy);
    const double t = r.tr.t(k);
    const int n = p.points() - 1;
    int i = 0;
    while (i + 1 < n && p.time(i + 1) <= t) ++i;
    for (int side = 0; side < 2; ++side) {
      int piece = i;
      if (side == 1) {  // at a knot: the piece ending there too
        if (!(i > 0 && std::abs(t - p.time(i)) < 1e-12 * p.traversal_time)) continue;
        piece = i - 1;
      }
      const double dt = p.time(piece + 1) - p.time(piece);
      const double tau = std::min(std::max(t - p.time(piece), 0.0), dt);
      double md, mdd;
      const double mu = dir * CubicHermiteSpeed(dt, p.lambda(piece), p.lambda(piece + 1), p.rate(piece),
                                                p.rate(piece + 1), tau, &md, &mdd);
      md *= dir;
      mdd *= dir;
      for (int j = 0; j < D; ++j) {
        r.rv = std::max(r.rv, mu * std::abs(dy[j]) / lim.vmax(j));
        const double a = md * dy[j] + mu * mu * ddy[j];
        if (side == 0) acc(k, j) = a;
        r.ra = std::max(r.ra, std::abs(a) / lim.amax(j));
        const double rj = std::abs(mdd * dy[j] + 3.0 * mu * md * ddy[j] + mu * mu * mu * dddy[j]) / lim.jmax(j);
        if (rj > 1.0 + 1e-6 && getenv("REVDMP_PROFILE_VERBOSE"))
          std::printf("  jerk excess %.3g at t = %.6f of %.6f (piece %d of %d, tau/dt %.4f), DOF %d, side %d; terms %.6g "
                      "%.6g %.6g of jmax %.6g\n", rj - 1.0, t, p.traversal_time, piece, n, tau / dt, j, side, mdd * dy[j],
                      3.0 * mu * md * ddy[j], mu * mu * mu * dddy[j], lim.jmax(j));
        r.rj = std::max(r.rj, rj);
      }
    }
  }
  r.acc = acc;
  for (Eigen::Index k = 1; k + 1 < K; ++k)
    for (int j = 0; j < D; ++j)
      r.rj_fd = std::max(r.rj_fd, std::abs(acc(k + 1, j) - acc(k - 1, j)) / (r.tr.t(k + 1) - r.tr.t(k - 1)) / lim.jmax(j));
  return r;
}

SpeedProfileFile FileOf(const SpeedProfilePlanner& planner, const ProfileLimits& lim, const SpeedProfile& p) {
  SpeedProfileFile f;
  f.dof_names = planner.options().intervals ? std::vector<std::string>{"a", "b"} : std::vector<std::string>{};
  f.start = const_cast<SpeedProfilePlanner&>(planner).system().start();
  f.goal = const_cast<SpeedProfilePlanner&>(planner).system().goal();
  f.limits = lim;
  f.profile = p;
  return f;
}

TEST(JerkProfile, DenseCvodeRolloutRespectsEveryLimitBothWays) {
  const RdmpModel model = Monotone();
  for (ProfileDirection dir : {ProfileDirection::kForward, ProfileDirection::kBackward}) {
    SpeedProfilePlanner planner(model, Grid(150));
    const ProfileLimits lim = PeakLimits(planner, dir, 0.7, 0.5, 0.3);
    Eigen::VectorXd x0(3);
    if (dir == ProfileDirection::kForward) planner.system().InitialState(x0); else planner.system().FinalState(x0);
    JerkProfileOptions jo;
    if (getenv("REVDMP_PROFILE_VERBOSE")) jo.print_level = 1;
    const JerkProfileResult r = PlanJerkProfile(planner, lim, dir, x0, jo);
    ASSERT_EQ(r.profile.status, ProfileStatus::kOptimal) << r.profile.message;
    ASSERT_TRUE(r.profile.cubic());
    const Dense d = DenseRatios(model, FileOf(planner, lim, r.profile), 3000);
    if (getenv("REVDMP_PROFILE_VERBOSE"))
      std::printf("%s: T %.6f (reachability %.6f), %d solves %d iterations %.2f s, tightenings %d; dense v-1 %.3g a-1 "
                  "%.3g j-1 %.3g (fd %.3g)\n",
                  ToString(dir).c_str(), r.profile.traversal_time, r.reachability_time, r.solves, r.iterations,
                  r.seconds, r.profile.tightenings, d.rv - 1, d.ra - 1, d.rj - 1, d.rj_fd - 1);
    EXPECT_LE(d.rv, 1.0 + kLimitTolerance) << ToString(dir);
    EXPECT_LE(d.ra, 1.0 + kLimitTolerance) << ToString(dir);
    EXPECT_LE(d.rj, 1.0 + kLimitTolerance) << ToString(dir);
    // The difference quotient's own error: CVODE's (rtol 1e-11) over 2 dt.
    EXPECT_LE(d.rj_fd, 1.0 + 1e-4) << ToString(dir);
    EXPECT_GT(d.rj, 0.999) << "the jerk limit binds";
    // Slower than without the jerk limit, and the rollout ends at the path's end.
    EXPECT_GT(r.profile.traversal_time, r.reachability_time);
    const Eigen::VectorXd end = planner.geometry().state.bottomRows(1).transpose();
    EXPECT_LT((d.tr.state.bottomRows(1).transpose() - end).norm(), 1e-5) << ToString(dir);
  }
}

// As jmax grows (0.1 to 3 times the path's peak |d3y/dsigma3| at
// lambda = 1) the profile's time falls, towards the time without a jerk
// limit: the reachability profile's, which converges with its grid
// (formulation §12.4, conservative) to the continuous optimum. Measured
// (n = 150): 2.7701, 2.4534, 2.3748, 2.3573 s; reachability 2.3719
// (n = 150), 2.3183 (600), 2.3082 (2400): at 3 x the peak the jerk-limited
// profile is within 2.2 % of the finest reachability time, and faster than
// reachability on its own coarse grid (the cubic class is not the
// piecewise linear one). (Before the exact interior checks of
// formulation §12.8: 2.8312, 2.4153, 2.3559, 2.3388 s, 1.4 %.) Beyond
// (10 x, 100 x) the transcription is not reliable (formulation §12.8).
TEST(JerkProfile, TimeFallsTowardsTheReachabilityTimeAsTheJerkLimitGrows) {
  const RdmpModel model = Monotone();
  SpeedProfilePlanner planner(model, Grid(150));
  ProfileLimits lim = PeakLimits(planner, ProfileDirection::kForward, 0.7, 0.5, 1.0);
  const Eigen::VectorXd j1 = lim.jmax;
  Eigen::VectorXd x0(3);
  planner.system().InitialState(x0);
  double last = 1e300;
  for (double f : {0.1, 0.3, 1.0, 3.0}) {
    lim.jmax = f * j1;
    JerkProfileOptions jo;
    if (getenv("REVDMP_JERK_IPOPT")) jo.print_level = atoi(getenv("REVDMP_JERK_IPOPT"));
    const JerkProfileResult r = PlanJerkProfile(planner, lim, ProfileDirection::kForward, x0, jo);
    ASSERT_EQ(r.profile.status, ProfileStatus::kOptimal) << f << ": " << r.profile.message;
    if (getenv("REVDMP_PROFILE_VERBOSE"))
      std::printf("jmax x %g: T %.6f reachability %.6f (%d solves, %.2f s)\n", f, r.profile.traversal_time,
                  r.reachability_time, r.solves, r.seconds);
    EXPECT_LT(r.profile.traversal_time, last) << f;
    last = r.profile.traversal_time;
  }
  ProfileLimits va = lim;
  va.jmax.resize(0);
  SpeedProfilePlanner fine(model, Grid(2400));
  fine.SetLimits(va);
  const double t_fine = fine.Plan(ProfileDirection::kForward).traversal_time;
  if (getenv("REVDMP_PROFILE_VERBOSE")) std::printf("reachability n = 2400: %.6f\n", t_fine);
  EXPECT_GT(last, t_fine) << "no faster than the (nearly continuous) optimum without a jerk limit";
  EXPECT_LT(last, 1.03 * t_fine);
}

TEST(JerkProfile, BackwardProfileRetracesTheForwardPath) {
  const RdmpModel model = Monotone();
  SpeedProfilePlanner fwd(model, Grid(150)), bwd(model, Grid(150));
  const ProfileLimits lim = PeakLimits(fwd, ProfileDirection::kForward, 0.8, 0.6, 0.5);
  Eigen::VectorXd x0(3);
  fwd.system().InitialState(x0);
  const JerkProfileResult rf = PlanJerkProfile(fwd, lim, ProfileDirection::kForward, x0);
  ASSERT_EQ(rf.profile.status, ProfileStatus::kOptimal) << rf.profile.message;
  const Eigen::VectorXd end = fwd.geometry().state.bottomRows(1).transpose();
  JerkProfileOptions jo;
  if (getenv("REVDMP_PROFILE_VERBOSE")) jo.print_level = 1;
  const JerkProfileResult rb = PlanJerkProfile(bwd, lim, ProfileDirection::kBackward, end, jo);
  ASSERT_EQ(rb.profile.status, ProfileStatus::kOptimal) << rb.profile.message;
  EXPECT_LE(rb.profile.lambda.maxCoeff(), 0.0);
  // Executed backwards by CVODE, the motion passes the forward path's
  // positions at the same phase (within the model's reversibility, 2.8e-5
  // measured for the reachability profiles) and ends at its start.
  const Dense d = DenseRatios(model, FileOf(bwd, lim, rb.profile), 2000);
  const Eigen::MatrixXd& P = fwd.geometry().state;
  const Eigen::Index M = P.rows();
  const double s0 = P(0, 0), ds = (P(M - 1, 0) - s0) / (M - 1);
  double worst = 0.0;
  for (Eigen::Index k = 0; k < d.tr.t.size(); ++k) {
    const double q = std::min(std::max((d.tr.state(k, 0) - s0) / ds, 0.0), M - 1.0);
    const Eigen::Index i = std::min<Eigen::Index>(M - 2, static_cast<Eigen::Index>(q));
    const double th = q - i;
    const Eigen::Vector2d y = (1 - th) * P.row(i).tail(2) + th * P.row(i + 1).tail(2);
    worst = std::max(worst, (d.tr.state.row(k).tail(2).transpose() - y).norm());
  }
  if (getenv("REVDMP_PROFILE_VERBOSE"))
    std::printf("forward %.6f backward %.6f retrace %.3g\n", rf.profile.traversal_time, rb.profile.traversal_time, worst);
  EXPECT_LT(worst, 1e-4);
  EXPECT_LT((d.tr.state.bottomRows(1).rightCols(2) - P.topRows(1).rightCols(2)).norm(), 1e-4);
  // The mirrored problem: the same time within the paths' difference and
  // the two solves' local optima (measured: 1.5e-2 relative, 2.1732 and
  // 2.2053 s; the tightenings differ).
  EXPECT_NEAR(rb.profile.traversal_time, rf.profile.traversal_time, 2.5e-2 * rf.profile.traversal_time);
}

TEST(JerkProfile, FollowerExecutesTheCubicAndSwapsContinuously) {
  const RdmpModel model = Monotone();
  SpeedProfilePlanner planner(model, Grid(100));
  const ProfileLimits lim = PeakLimits(planner, ProfileDirection::kForward, 0.8, 0.6, 0.5);
  Eigen::VectorXd x(3);
  planner.system().InitialState(x);
  const JerkProfileResult r = PlanJerkProfile(planner, lim, ProfileDirection::kForward, x);
  ASSERT_TRUE(r.profile.ok()) << r.profile.message;
  const SpeedProfile& p = r.profile;
  RdmpSystem sys(model);
  ProfileFollower follower(sys, p.points());
  follower.Swap(p, 0.0, x(0));
  for (double t : {0.1, 0.37, 0.5 * p.traversal_time, p.traversal_time - 0.01})
    EXPECT_DOUBLE_EQ(follower.SpeedAt(t), p.SpeedAtTime(t)) << t;
  // Swapped in again at the phase reached at time t: the speed continues
  // (the time at a phase inverts the cubic's integral).
  const double t = 0.4 * p.traversal_time;
  FixedStepIntegrator rk4(FixedStepMethod::kRk4, 1e-4);
  rk4.Reset(follower, 0.0, x);
  double tt = 0.0;
  while (tt + 1e-4 <= t) {
    ASSERT_TRUE(rk4.Step(1e-4));
    tt += 1e-4;
  }
  const double before = follower.SpeedAt(tt);
  follower.Swap(p, tt, rk4.state()(0));
  EXPECT_NEAR(follower.SpeedAt(tt), before, 1e-6 * before);
  EXPECT_NEAR(p.SpeedAtPhase(rk4.state()(0)), before, 1e-6 * before);
}

// A path that crosses the stabilised LDE's kink (ybar_j = y0_d forwards,
// g_d backwards) has a jump Delta of ybar''_j there: the acceleration
// a = mu_dot ybar' + mu^2 ybar'' is continuous only if [mu_dot] ybar' +
// mu^2 Delta e_j = 0, which with the other DOF moving forces mu = 0
// (formulation §12.8). The planner puts a knot at rest on each crossing.
// Executed by CVODE, densely: across every crossing of the executed motion
// (a sign change of the system's root between two output samples) the
// acceleration changes by no more than jmax times the samples' spacing
// (the mean of a finite jerk within its limit; kStepTolerance: CVODE's
// error over one spacing, as the central difference's in
// DenseCvodeRolloutRespectsEveryLimitBothWays), every limit holds within
// 1e-6, and at the knots' times the executed state is on the kink (the
// crossing found exactly: |root| within CVODE's tolerance). Without the
// knot (the planner before this test) the acceleration stepped by 0.6 %
// (LeavingDemo) and 0.96 % (Angle) of amax at the crossing.
void ExpectContinuousAccelerationAcrossKinks(const RdmpModel& model, int n, const char* name) {
  constexpr double kStepTolerance = 1e-4;
  constexpr double kOnKinkTolerance = 1e-8;
  for (ProfileDirection dir : {ProfileDirection::kForward, ProfileDirection::kBackward}) {
    SpeedProfilePlanner planner(model, Grid(n));
    const ProfileLimits lim = PeakLimits(planner, dir, 0.7, 0.5, 0.3);
    Eigen::VectorXd x0(3);
    if (dir == ProfileDirection::kForward) planner.system().InitialState(x0); else planner.system().FinalState(x0);
    JerkProfileOptions jo;
    if (getenv("REVDMP_PROFILE_VERBOSE")) jo.print_level = 1;
    if (getenv("REVDMP_JERK_IPOPT")) jo.print_level = atoi(getenv("REVDMP_JERK_IPOPT"));
    const JerkProfileResult r = PlanJerkProfile(planner, lim, dir, x0, jo);
    ASSERT_EQ(r.profile.status, ProfileStatus::kOptimal) << name << " " << ToString(dir) << ": " << r.profile.message;
    const SpeedProfileFile f = FileOf(planner, lim, r.profile);
    const Dense d = DenseRatios(model, f, 20000);
    // The executed motion's crossings and the acceleration's change across each.
    RdmpSystem sys(model);
    const int side = dir == ProfileDirection::kForward ? 0 : 1;
    Eigen::VectorXd r0(sys.num_roots()), r1(sys.num_roots());
    // (A sign change between samples beyond 1e-9 of the range, as the
    // planner's: the motion starts on the kink; near a crossing it is at
    // rest, so the samples in between are checked too.)
    int crossings = 0;
    double step = 0.0;
    int last[2] = {0, 0};
    Eigen::Index last_k[2] = {0, 0};
    for (Eigen::Index k = 0; k < d.tr.t.size(); ++k) {
      sys.Roots(0.0, d.tr.state.row(k).transpose(), r1);
      for (int j = 0; j < 2; ++j) {
        const double b = r1(2 * j + side);
        if (!(std::abs(b) > 1e-9)) continue;
        const int sg = b > 0.0 ? 1 : -1;
        if (last[j] != 0 && sg != last[j]) {
          ++crossings;
          for (Eigen::Index m = last_k[j]; m < k; ++m)
            for (int q = 0; q < 2; ++q)
              step = std::max(step, std::abs(d.acc(m + 1, q) - d.acc(m, q)) / (lim.jmax(q) * (d.tr.t(m + 1) - d.tr.t(m))));
        }
        last[j] = sg;
        last_k[j] = k;
      }
    }
    // At the crossing knots (lambda = 0) the executed state is on the kink.
    RolloutOptions o = testing::TightCvode(1e-11);
    UseSpeedProfile(f, &o);
    std::vector<double> at;
    for (int i = 1; i + 1 < r.profile.points(); ++i)
      if (r.profile.lambda(i) == 0.0) at.push_back(r.profile.time(i));
    double off_kink = 0.0;
    if (!at.empty()) {
      std::vector<double> times{0.0};
      times.insert(times.end(), at.begin(), at.end());
      o.output_times = Eigen::Map<const Eigen::VectorXd>(times.data(), static_cast<Eigen::Index>(times.size()));
      RdmpSystem s2(model);
      const Trajectory tk = Rollout(s2, o);
      for (Eigen::Index k = 1; k < tk.t.size(); ++k) {
        sys.Roots(0.0, tk.state.row(k).transpose(), r0);
        double nearest = 1e300;
        for (int j = 0; j < 2; ++j) nearest = std::min(nearest, std::abs(r0(2 * j + side)));
        off_kink = std::max(off_kink, nearest);
      }
    }
    if (getenv("REVDMP_PROFILE_VERBOSE"))
      std::printf("%s %s: %d planned crossings (%d rests, z %s), %d executed; acceleration change across them %.4g of jmax dt; "
                  "off the kink at rest %.3g; T %.6f (reachability %.6f), %d solves %d iterations %.2f s; dense v-1 "
                  "%.3g a-1 %.3g j-1 %.3g (fd %.3g)\n",
                  name, ToString(dir).c_str(), r.kink_crossings, r.kink_rests,
                  r.kink_phases.empty() ? "-" : std::to_string(r.kink_phases[0]).c_str(), crossings, step, off_kink,
                  r.profile.traversal_time, r.reachability_time, r.solves, r.iterations, r.seconds, d.rv - 1, d.ra - 1,
                  d.rj - 1, d.rj_fd - 1);
    EXPECT_GT(crossings, 0) << name << " " << ToString(dir) << ": the test needs a path that crosses the kink";
    EXPECT_GE(r.kink_crossings, crossings) << name << " " << ToString(dir);
    EXPECT_EQ(static_cast<int>(at.size()), r.kink_rests) << name << " " << ToString(dir) << ": a knot at rest each";
    EXPECT_GT(r.kink_rests, 0) << name << " " << ToString(dir);
    EXPECT_LE(step, 1.0 + kStepTolerance) << name << " " << ToString(dir) << ": the acceleration steps at the kink";
    EXPECT_LE(off_kink, kOnKinkTolerance) << name << " " << ToString(dir);
    EXPECT_LE(d.rv, 1.0 + kLimitTolerance) << name << " " << ToString(dir);
    EXPECT_LE(d.ra, 1.0 + kLimitTolerance) << name << " " << ToString(dir);
    EXPECT_LE(d.rj, 1.0 + kLimitTolerance) << name << " " << ToString(dir);
    EXPECT_LE(d.rj_fd, 1.0 + kStepTolerance) << name << " " << ToString(dir);
  }
}

TEST(JerkProfile, KinkCrossingsKeepTheAccelerationContinuous) {
  RdmpOptions o;
  o.forcing_terms = ForcingTerms::kTwo;
  ExpectContinuousAccelerationAcrossKinks(LearnRdmp(testing::LeavingDemo(), o), 100, "LeavingDemo");
}

TEST(JerkProfileRealData, KinkCrossingsKeepTheAccelerationContinuousOnAngle) {
  REVDMP_REQUIRE_DATA();
  DemoLoadOptions lo;
  const Demonstration d = LoadMat(testing::DataDir() + "/lasa/Angle.mat", lo);
  ExpectContinuousAccelerationAcrossKinks(LearnRdmp(d, RdmpOptions{}), 200, "Angle");
}

// The nominal forward run's state at phase z (as `revdmp profile
// --from-phase z`): the path does not depend on the speed, so it is where a
// motion at any speed is when it reaches z.
Eigen::VectorXd StateAtPhase(const RdmpModel& model, double z) {
  RdmpSystem sys(model);
  Eigen::VectorXd x(1 + model.dofs());
  sys.InitialState(x);
  const double t_z = (std::atanh(z) - model.s_start) / model.options.alpha_z;
  RolloutOptions ro;
  ro.output_times = Eigen::Vector2d(0.0, t_z);
  return Rollout(sys, ro).state.bottomRows(1).transpose();
}

// The largest |lambda| the velocity limits allow at state x, and the path's
// ybar', ybar'' there.
double SpeedLimitAt(SpeedProfilePlanner& planner, const ProfileLimits& lim, ProfileDirection dir,
                    const Eigen::VectorXd& x, double* dy, double* ddy) {
  PathDerivatives pd(planner.system());
  pd.At(dir == ProfileDirection::kForward ? 1.0 : -1.0, x, dy, ddy, nullptr);
  double ub = 1e300;
  for (int j = 0; j < planner.system().dofs(); ++j) ub = std::min(ub, lim.vmax(j) / std::abs(dy[j]));
  return ub;
}

// From a motion in progress at phase z (formulation §12.8, "A start in
// motion"): at |lambda| = frac x the velocity limits' speed there and
// d|lambda|/dt = rate x (the rate at which |a| of the DOF with the smallest
// amax / |ybar'| would reach its limit from lambda_dot alone). Per case: the
// profile starts at the motion's speed and rate exactly (its first knot:
// the executed speed and acceleration continue the motion's), the CVODE
// rollout of the profile holds v, a and j within kLimitTolerance densely
// (and the sampled acceleration's central difference stays below jmax, as
// DenseCvodeRolloutRespectsEveryLimitBothWays), ends at the path's end, and
// the traversal time is no larger than the plan from rest at the same phase
// (a start in motion is a head start there: all these starts are well
// inside the limits; kHeadStartSlack: the two solves' local optima, not
// seen above 0 in these cases).
struct MotionCase {
  double frac, rate;
};
void ExpectPlansFromAMotion(const RdmpModel& model, int n, double z, std::initializer_list<MotionCase> cases,
                            const char* name) {
  constexpr double kHeadStartSlack = 1e-3;
  const Eigen::VectorXd x0 = StateAtPhase(model, z);
  const int D = model.dofs();
  for (ProfileDirection dir : {ProfileDirection::kForward, ProfileDirection::kBackward}) {
    const double sgn = dir == ProfileDirection::kForward ? 1.0 : -1.0;
    SpeedProfilePlanner planner(model, Grid(n));
    const ProfileLimits lim = PeakLimits(planner, dir, 0.7, 0.5, 0.3);
    JerkProfileOptions jo;
    if (getenv("REVDMP_JERK_IPOPT")) jo.print_level = atoi(getenv("REVDMP_JERK_IPOPT"));
    const JerkProfileResult rest = PlanJerkProfile(planner, lim, dir, x0, jo);
    ASSERT_EQ(rest.profile.status, ProfileStatus::kOptimal) << name << " " << ToString(dir) << ": " << rest.profile.message;
    // The path's end as the from-rest profile's execution reaches it (both
    // executions follow the same path: the same end within CVODE's
    // tolerance; kSameEnd relative to the end's size).
    constexpr double kSameEnd = 1e-7;
    const Eigen::VectorXd end = DenseRatios(model, FileOf(planner, lim, rest.profile), 1000).tr.state.bottomRows(1).transpose();
    double dy[8], ddy[8];
    const double ub = SpeedLimitAt(planner, lim, dir, x0, dy, ddy);
    double rate_unit = 1e300;
    for (int j = 0; j < D; ++j) rate_unit = std::min(rate_unit, lim.amax(j) / std::abs(dy[j]));
    for (const MotionCase& mc : cases) {
      const double l0 = mc.frac * ub, a0 = mc.rate * rate_unit;
      const std::string what = std::string(name) + " " + ToString(dir) + " from |lambda| = " + std::to_string(l0) +
                               ", rate " + std::to_string(a0);
      const JerkProfileResult r = PlanJerkProfile(planner, lim, dir, x0, l0, a0, jo);
      ASSERT_EQ(r.profile.status, ProfileStatus::kOptimal) << what << ": " << r.profile.message;
      const SpeedProfile& p = r.profile;
      ASSERT_TRUE(p.cubic());
      EXPECT_EQ(p.lambda(0), sgn * l0) << what;
      EXPECT_EQ(p.rate(0), sgn * a0) << what;
      EXPECT_EQ(p.time(0), 0.0) << what;
      EXPECT_EQ((p.start_state - x0).norm(), 0.0) << what;
      EXPECT_EQ(p.lambda(p.points() - 1), 0.0) << what << ": to rest";
      const Dense d = DenseRatios(model, FileOf(planner, lim, p), 3000);
      // The executed motion's first sample: the motion's velocity and
      // acceleration (lambda_0 ybar', rate ybar' + lambda_0^2 ybar'').
      for (int j = 0; j < D; ++j)
        EXPECT_NEAR(d.acc(0, j), a0 * dy[j] + l0 * l0 * ddy[j], 1e-9 * lim.amax(j)) << what << " DOF " << j;
      if (getenv("REVDMP_PROFILE_VERBOSE"))
        std::printf("%s: T %.6f (from rest %.6f, reachability %.6f), %d solves %d iterations %.2f s, %d tightenings; "
                    "dense v-1 %.3g a-1 %.3g j-1 %.3g (fd %.3g)\n", what.c_str(), p.traversal_time,
                    rest.profile.traversal_time, r.reachability_time, r.solves, r.iterations, r.seconds, p.tightenings,
                    d.rv - 1, d.ra - 1, d.rj - 1, d.rj_fd - 1);
      EXPECT_LE(d.rv, 1.0 + kLimitTolerance) << what;
      EXPECT_LE(d.ra, 1.0 + kLimitTolerance) << what;
      EXPECT_LE(d.rj, 1.0 + kLimitTolerance) << what;
      EXPECT_LE(d.rj_fd, 1.0 + 1e-4) << what;
      EXPECT_LT((d.tr.state.bottomRows(1).transpose() - end).norm(), kSameEnd * end.norm()) << what;
      EXPECT_LE(p.traversal_time, rest.profile.traversal_time * (1.0 + kHeadStartSlack)) << what;
    }
  }
}

TEST(JerkProfile, FromAGivenSpeedAndRateRespectsEveryLimitBothWays) {
  ExpectPlansFromAMotion(Monotone(), 150, 0.0, {{0.5, 0.0}, {0.9, 0.0}, {0.7, 0.3}, {0.7, -0.3}}, "Monotone");
}

TEST(JerkProfileRealData, FromAGivenSpeedRespectsEveryLimitOnAngle) {
  REVDMP_REQUIRE_DATA();
  DemoLoadOptions lo;
  const Demonstration d = LoadMat(testing::DataDir() + "/lasa/Angle.mat", lo);
  ExpectPlansFromAMotion(LearnRdmp(d, RdmpOptions{}), 200, 0.0, {{0.5, 0.0}, {0.9, 0.2}}, "Angle");
}

TEST(JerkProfile, CliRoundTripAndInfeasibleLimits) {
  const testing::ScratchDir scratch("revdmp_jerk");
  const std::string dir = scratch.path();
  SaveModel(dir + "/m.json", MakePrimitive(Monotone()));
  const std::string m = dir + "/m.json", pf = dir + "/p.json", tr = dir + "/t.csv";
  auto r = testing::RunCli("profile " + m + " -o " + pf + " --vmax 70% --amax 50% --jmax 30% --intervals 120");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("jerk limit binds"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("without the jerk limit"), std::string::npos) << r.out;
  const SpeedProfileFile f = LoadSpeedProfile(pf);
  ASSERT_TRUE(f.profile.cubic());
  ASSERT_EQ(f.limits.jmax.size(), 2);
  // The grid's 121 knots, and those the kink crossing just after the start
  // adds (a knot at rest; formulation §12.8).
  EXPECT_GE(f.profile.points(), 121) << r.out;
  EXPECT_NE(r.out.find("the profile comes to rest at 1 of them"), std::string::npos) << r.out;
  // The file's profile, executed as rollout --speed-profile executes it,
  // within every limit (the API's dense check on the loaded file).
  const Dense d = DenseRatios(Monotone(), f, 2000);
  EXPECT_LE(d.rv, 1.0 + kLimitTolerance);
  EXPECT_LE(d.ra, 1.0 + kLimitTolerance);
  EXPECT_LE(d.rj, 1.0 + kLimitTolerance);
  r = testing::RunCli("rollout " + m + " --speed-profile " + pf + " -o " + tr + " --dt 0.001");
  ASSERT_EQ(r.code, 0) << r.out;
  const Demonstration demo = LoadDemonstration(tr);
  EXPECT_NEAR(demo.t(demo.t.size() - 1), f.profile.traversal_time, 1e-9);
  EXPECT_LT((demo.y.bottomRows(1) - d.tr.y.bottomRows(1)).norm(), 1e-6) << "the CLI executes the same profile";
  // Without --jmax: a version-1 file (piecewise linear), as before.
  const std::string p1 = dir + "/p1.json";
  r = testing::RunCli("profile " + m + " -o " + p1 + " --vmax 70% --amax 50% --intervals 120");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_FALSE(LoadSpeedProfile(p1).profile.cubic());
  {
    std::ifstream in(p1);
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    EXPECT_EQ(text.find("lambda_rate"), std::string::npos);
  }
  // From rest at a phase: the profile starts there.
  const std::string ph = dir + "/ph.json";
  r = testing::RunCli("profile " + m + " -o " + ph + " --vmax 70% --amax 50% --jmax 30% --intervals 120 --from-phase 0");
  ASSERT_EQ(r.code, 0) << r.out;
  {
    const SpeedProfileFile fp = LoadSpeedProfile(ph);
    EXPECT_NEAR(std::tanh(fp.profile.start_state(0)), 0.0, 1e-9);
    EXPECT_TRUE(fp.profile.cubic());
    EXPECT_LT(fp.profile.traversal_time, f.profile.traversal_time);
    const Dense dp = DenseRatios(Monotone(), fp, 1000);
    EXPECT_LE(dp.rj, 1.0 + kLimitTolerance);
  }
  // Infeasible: a zero jerk limit on a moving DOF: exit 5, nothing written.
  const std::string bad = dir + "/bad.json";
  r = testing::RunCli("profile " + m + " -o " + bad + " --vmax 1 --jmax 1,0 --intervals 120");
  EXPECT_EQ(r.code, 5) << r.out;
  EXPECT_NE(r.out.find("jerk limit of DOF 'b' is 0"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("phase z = "), std::string::npos) << r.out;
  EXPECT_FALSE(testing::Exists(bad));
  // From a motion at phase 0 (--initial-speed, --initial-rate; formulation
  // §12.8): the file's profile starts at the motion's speed and rate, holds
  // every limit densely, and is faster than the plan from rest there.
  const RdmpModel mono = Monotone();
  SpeedProfilePlanner planner(mono, Grid(120));
  const ProfileLimits lim = PeakLimits(planner, ProfileDirection::kForward, 0.7, 0.5, 0.3);
  const Eigen::VectorXd x0 = StateAtPhase(mono, 0.0);
  double dy[8], ddy[8];
  const double ub = SpeedLimitAt(planner, lim, ProfileDirection::kForward, x0, dy, ddy);
  auto num = [](double v) {
    char b[40];
    std::snprintf(b, sizeof b, "%.17g", v);
    return std::string(b);
  };
  const std::string flags = " --vmax 70% --amax 50% --jmax 30% --intervals 120 --from-phase 0";
  const std::string mv = dir + "/mv.json";
  r = testing::RunCli("profile " + m + " -o " + mv + flags + " --initial-speed " + num(0.5 * ub));
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("from a motion at |lambda| = "), std::string::npos) << r.out;
  {
    const SpeedProfileFile fm = LoadSpeedProfile(mv);
    EXPECT_EQ(fm.profile.lambda(0), 0.5 * ub);
    EXPECT_EQ(fm.profile.rate(0), 0.0);
    EXPECT_LT(fm.profile.traversal_time, LoadSpeedProfile(ph).profile.traversal_time);
    const Dense dm = DenseRatios(mono, fm, 1000);
    EXPECT_LE(dm.rv, 1.0 + kLimitTolerance);
    EXPECT_LE(dm.ra, 1.0 + kLimitTolerance);
    EXPECT_LE(dm.rj, 1.0 + kLimitTolerance);
  }
  // Starts the limits exclude: exit 5 at the start's phase, naming the
  // reason, nothing written. Above the velocity limits' speed there:
  r = testing::RunCli("profile " + m + " -o " + bad + flags + " --initial-speed " + num(1.5 * ub));
  EXPECT_EQ(r.code, 5) << r.out;
  EXPECT_NE(r.out.find("infeasible at phase z = "), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("the initial state is outside the limits: DOF"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("above vmax"), std::string::npos) << r.out;
  EXPECT_FALSE(testing::Exists(bad));
  // An acceleration above amax (the rate that takes the binding DOF's
  // acceleration to twice its limit):
  int jb = 0;  // the DOF whose velocity limit sets ub
  for (int j = 1; j < 2; ++j)
    if (lim.vmax(j) / std::abs(dy[j]) < lim.vmax(jb) / std::abs(dy[jb])) jb = j;
  const double l0 = 0.5 * ub;
  const double r_acc = (2.0 * lim.amax(jb) * (dy[jb] > 0 ? 1.0 : -1.0) - l0 * l0 * ddy[jb]) / dy[jb];
  r = testing::RunCli("profile " + m + " -o " + bad + flags + " --initial-speed " + num(l0) + " --initial-rate " + num(r_acc));
  EXPECT_EQ(r.code, 5) << r.out;
  EXPECT_NE(r.out.find("above amax"), std::string::npos) << r.out;
  EXPECT_FALSE(testing::Exists(bad));
  // Within the velocity and acceleration limits, but the binding DOF at
  // 0.999 of its velocity limit accelerating outwards at 0.9 of amax: under
  // its jerk limit its speed must overshoot (|v| + a^2 / (2 jmax) > vmax).
  const double l1 = 0.999 * ub;
  const double a_out = 0.9 * lim.amax(jb) * (dy[jb] > 0 ? 1.0 : -1.0);
  const double r_out = (a_out - l1 * l1 * ddy[jb]) / dy[jb];
  const int other = 1 - jb;
  ASSERT_LE(std::abs(r_out * dy[other] + l1 * l1 * ddy[other]), lim.amax(other)) << "the test's start: the other DOF within amax";
  ASSERT_GT(l1 * std::abs(dy[jb]) + a_out * a_out / (2.0 * lim.jmax(jb)), lim.vmax(jb)) << "the test's start: an overshoot";
  r = testing::RunCli("profile " + m + " -o " + bad + flags + " --initial-speed " + num(l1) + " --initial-rate " + num(r_out));
  EXPECT_EQ(r.code, 5) << r.out;
  EXPECT_NE(r.out.find("accelerates outwards"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("a^2 / (2 jmax)"), std::string::npos) << r.out;
  EXPECT_FALSE(testing::Exists(bad));
  // Without velocity limits, within amax, but under a jerk limit of 0.03 %
  // of the peak the motion's own jerk terms (3 lambda rate ybar'' +
  // lambda^3 ybar''', fixed at the start) leave no d2|lambda|/dt2 that keeps
  // both DOFs within it.
  r = testing::RunCli("profile " + m + " -o " + bad + " --vmax inf --amax 50% --jmax 0.03% --intervals 120 --from-phase 0 "
                      "--initial-speed " + num(0.5 * ub));
  EXPECT_EQ(r.code, 5) << r.out;
  EXPECT_NE(r.out.find("no d2|lambda|/dt2 at the start keeps every DOF's jerk"), std::string::npos) << r.out;
  EXPECT_FALSE(testing::Exists(bad));
  // --initial-rate belongs to the jerk-limited plan.
  r = testing::RunCli("profile " + m + " -o " + bad + " --vmax 70% --initial-speed 0.1 --initial-rate 0.5");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("--initial-rate needs --jmax"), std::string::npos) << r.out;
  EXPECT_FALSE(testing::Exists(bad));
}

}  // namespace
}  // namespace revdmp
