// Time-optimal speed profiles (speed_profile.hpp, docs/formulation.md §12).
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <new>

#include "model_fixtures.hpp"
#include "test_util.hpp"
#include "revdmp/io/demo_io.hpp"
#include "revdmp/models/builtin.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/primitive.hpp"
#include <fstream>
#include <stdlib.h>
#include "revdmp/error.hpp"
#include "revdmp/rdmp.hpp"
#include "revdmp/solvers/ipopt_profile.hpp"
#include "revdmp/speed_profile.hpp"
#include "revdmp/workflow/rollout.hpp"

// C++ allocations of the whole binary are counted while the flag is set
// (replaced global operator new; malloc itself is interposed by
// test_allocation.cpp, whose counter is private to that file). Eigen's
// buffers are checked by their data pointers, which a reallocation moves.
#if defined(__SANITIZE_ADDRESS__)
#define REVDMP_PROFILE_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define REVDMP_PROFILE_ASAN 1
#endif
#endif
namespace {
std::atomic<bool> g_profile_counting{false};
std::atomic<long> g_profile_news{0};
}  // namespace
#ifndef REVDMP_PROFILE_ASAN  // the sanitizer replaces operator new itself: nothing counted then
// operator new is malloc here, so delete is free (GCC cannot see the pairing).
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
void* operator new(std::size_t n) {
  if (g_profile_counting.load(std::memory_order_relaxed)) g_profile_news.fetch_add(1);
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
#endif

namespace revdmp {
namespace {

using testing::LeavingDemo;
using testing::MonotoneDemo;
using testing::SampleDemo;
using testing::MinJerk;

// Relative tolerance of every limit in the dense checks: the 1e-6.
constexpr double kLimitTolerance = 1e-6;

RdmpModel TwoDofModel(ForcingTerms terms = ForcingTerms::kTwo) {
  RdmpOptions o;
  o.forcing_terms = terms;
  return LearnRdmp(LeavingDemo(), o);
}

// Monotone in both DOFs (inside [y0, g]: exactly reversible with one term).
RdmpModel MonotoneTwoDof() {
  RdmpOptions o;
  o.forcing_terms = ForcingTerms::kSingle;
  const double T = 2.0;
  return LearnRdmp(SampleDemo({"a", "b"}, T, 400,
                              [&](double t) {
                                const double u = t / T;
                                return std::vector<double>{1.0 + 2.0 * MinJerk(u), 3.0 - 1.5 * MinJerk(u * u)};
                              }),
                   o);
}

// Peak |ybar'| per DOF and peak |ybar''| over the middle 90 % of the path at
// lambda = 1 (the gating's onset makes ybar'' unbounded at the very start).
void Peaks(const PathGeometry& g, Eigen::VectorXd* vpeak, Eigen::VectorXd* apeak) {
  const Eigen::Index M = g.dy.rows();
  *vpeak = g.dy.cwiseAbs().colwise().maxCoeff().transpose();
  *apeak = g.ddy.middleRows(M / 20, M - M / 10).cwiseAbs().colwise().maxCoeff().transpose();
}

// Executes a profile densely with CVODE (lambda(t) piecewise linear, as the
// profile is) and returns the largest |v| / vmax and |a| / amax over the
// output samples; a = lambda_dot ybar' + lambda^2 ybar'' from the model's
// own right-hand side and Jacobian at each sample's state.
std::pair<double, double> DenseRatios(const RdmpModel& model, const SpeedProfile& p, const ProfileLimits& lim,
                                      double dt, Trajectory* out = nullptr) {
  std::vector<std::pair<double, double>> knots;
  for (int i = 0; i < p.points(); ++i) knots.emplace_back(p.time(i), p.lambda(i));
  RolloutOptions o = testing::TightCvode(1e-11);
  o.schedule = SpeedSchedule(knots, SpeedSchedule::Interpolation::kLinear);
  o.initial_state = p.start_state;
  o.dt = dt;
  o.duration = p.traversal_time;
  RdmpSystem sys(model);
  const Trajectory tr = Rollout(sys, o);
  const int D = model.dofs();
  const double dir = p.direction == ProfileDirection::kForward ? 1.0 : -1.0;
  RdmpSystem unit(model);
  unit.SetSpeed(dir);
  Eigen::VectorXd x(1 + D), f(1 + D);
  Eigen::MatrixXd J(1 + D, 1 + D);
  double rv = 0.0, ra = 0.0;
  for (Eigen::Index k = 0; k < tr.t.size(); ++k) {
    x = tr.state.row(k).transpose();
    unit.Derivatives(0.0, x, f);
    unit.Jacobian(0.0, x, J);
    const Eigen::VectorXd dd = J * f;
    const double t = tr.t(k);
    const double l = std::abs(p.SpeedAtTime(t));
    // lambda_dot on each side of t (both at a knot).
    const double eps = 1e-9 * std::max(1.0, p.traversal_time);
    const double slopes[2] = {(std::abs(p.SpeedAtTime(t)) - std::abs(p.SpeedAtTime(t - eps))) / eps,
                              (std::abs(p.SpeedAtTime(t + eps)) - std::abs(p.SpeedAtTime(t))) / eps};
    for (int j = 0; j < D; ++j) {
      if (lim.vmax(j) < 1e300) rv = std::max(rv, l * std::abs(f(1 + j)) / lim.vmax(j));
      if (lim.amax.size() && lim.amax(j) < 1e300)
        for (int side = 0; side < 2; ++side) {
          if ((side == 0 && k == 0) || (side == 1 && k + 1 == tr.t.size())) continue;
          ra = std::max(ra, std::abs(slopes[side] * f(1 + j) + l * l * dd(1 + j)) / lim.amax(j));
        }
    }
  }
  if (out) *out = tr;
  return {rv, ra};
}

TEST(SpeedProfile, VelocityLimitedProfileIsTheDemonstratedTimingCapped) {
  // No acceleration limit and lambda <= 1: the optimum is pointwise,
  // lambda_i = min(1, min_j vmax_j / |ybar'_j|) (rest at both ends).
  const RdmpModel model = TwoDofModel();
  SpeedProfileOptions so;
  so.intervals = 400;
  so.check_subdivisions = 1;
  so.max_speed = 1.0;
  SpeedProfilePlanner planner(model, so);
  ProfileLimits lim;
  lim.vmax = Eigen::VectorXd::Constant(2, 1e9);
  planner.SetLimits(lim);
  const SpeedProfile& free_run = planner.Plan(ProfileDirection::kForward);
  ASSERT_TRUE(free_run.ok()) << free_run.message;
  const double free_time = free_run.traversal_time;
  const double h = model.duration / so.intervals;
  // Unconstrained: lambda = 1 except the rest points; one interval at each
  // end takes 2h instead of h.
  for (int i = 1; i < so.intervals; ++i) EXPECT_DOUBLE_EQ(free_run.lambda(i), 1.0) << i;
  EXPECT_NEAR(free_run.traversal_time, model.duration + 2.0 * h, 1e-9 * model.duration);

  Eigen::VectorXd vpeak, apeak;
  Peaks(planner.geometry(), &vpeak, &apeak);
  lim.vmax = 0.6 * vpeak;
  planner.SetLimits(lim);
  const SpeedProfile& p = planner.Plan(ProfileDirection::kForward);
  ASSERT_TRUE(p.ok()) << p.message;
  const PathGeometry& g = planner.geometry();
  for (int i = 1; i < so.intervals; ++i) {
    double cap = 1.0;
    for (int j = 0; j < 2; ++j) cap = std::min(cap, lim.vmax(j) / std::abs(g.dy(i, j)));
    EXPECT_NEAR(p.lambda(i), cap, 1e-12) << i;
  }
  EXPECT_GT(p.traversal_time, free_time * 1.05);
}

// With the default 16 check points per interval every limit holds within
// 1e-6 at every output sample, inside [y0, g] and on a path that crosses the
// stabilised LDE's kinks (LeavingDemo leaves [y0, g]; ybar'' jumps there).
// With 4 check points the parabolic estimates missed up to 2e-3 near the
// phase's ends, where the gating's onset varies fastest (docs/formulation.md §12).

void ExpectDenseLimits(const RdmpModel& model, double tolerance) {
  for (ProfileDirection dir : {ProfileDirection::kForward, ProfileDirection::kBackward}) {
    SpeedProfileOptions so;
    so.intervals = 300;
    SpeedProfilePlanner planner(model, so);
    ProfileLimits lim;
    lim.vmax = Eigen::VectorXd::Constant(2, 1e9);
    planner.SetLimits(lim);
    planner.Plan(dir);
    Eigen::VectorXd vpeak, apeak;
    Peaks(planner.geometry(), &vpeak, &apeak);
    lim.vmax = 0.7 * vpeak;
    lim.amax = 0.5 * apeak;
    planner.SetLimits(lim);
    const SpeedProfile& p = planner.Plan(dir);
    ASSERT_EQ(p.status, ProfileStatus::kOptimal) << p.message;
    // Both kinds of limit bind somewhere.
    EXPECT_GT(p.velocity_ratio.maxCoeff(), 1.0 - 1e-9);
    EXPECT_GT(p.acceleration_ratio.maxCoeff(), 1.0 - 1e-9);
    Trajectory tr;
    const auto [rv, ra] = DenseRatios(model, p, lim, p.traversal_time / 3000.0, &tr);
    EXPECT_LE(rv, 1.0 + tolerance) << ToString(dir);
    EXPECT_LE(ra, 1.0 + tolerance) << ToString(dir);
    EXPECT_GT(rv, 0.999) << "the velocity limit is reached in the rollout";
    // The rollout ends where the path ends.
    const Eigen::VectorXd end = planner.geometry().state.bottomRows(1).transpose();
    EXPECT_LT((tr.state.bottomRows(1).transpose() - end).norm(), 1e-5) << ToString(dir);
  }
}

TEST(SpeedProfile, DenseCvodeRolloutRespectsEveryLimit) { ExpectDenseLimits(MonotoneTwoDof(), kLimitTolerance); }

TEST(SpeedProfile, DenseCvodeRolloutAcrossStabilisationKinks) { ExpectDenseLimits(TwoDofModel(), kLimitTolerance); }

TEST(SpeedProfile, ReversalRetracesTheForwardPathInTheSameTime) {
  const RdmpModel model = MonotoneTwoDof();
  SpeedProfileOptions so;
  so.intervals = 200;
  SpeedProfilePlanner fwd(model, so), bwd(model, so);
  ProfileLimits lim;
  lim.vmax = Eigen::VectorXd::Constant(2, 1e9);
  fwd.SetLimits(lim);
  fwd.Plan(ProfileDirection::kForward);
  Eigen::VectorXd vpeak, apeak;
  Peaks(fwd.geometry(), &vpeak, &apeak);
  lim.vmax = 0.8 * vpeak;
  lim.amax = 0.6 * apeak;
  fwd.SetLimits(lim);
  bwd.SetLimits(lim);
  const SpeedProfile& pf = fwd.Plan(ProfileDirection::kForward);
  ASSERT_TRUE(pf.ok()) << pf.message;
  const Eigen::VectorXd end = fwd.geometry().state.bottomRows(1).transpose();
  const SpeedProfile& pb = bwd.Plan(ProfileDirection::kBackward, end, 0.0);
  ASSERT_TRUE(pb.ok()) << pb.message;
  const Eigen::Index M = fwd.geometry().state.rows();
  // Positions at the same phase: the single-term model is exactly
  // reversible inside [y0, g]; its learned path ends within the fit error of
  // g (measured: 2.8e-5 of a range of 1.5), where the reverse flip differs.
  double worst = 0.0;
  for (Eigen::Index k = 0; k < M; ++k)
    worst = std::max(worst, (fwd.geometry().state.row(k).tail(2) - bwd.geometry().state.row(M - 1 - k).tail(2)).norm());
  EXPECT_LT(worst, 1e-4);
  EXPECT_LT(pb.lambda.maxCoeff(), 1e-300);  // lambda <= 0 backwards
  // Symmetric limits and a mirrored path: the same discrete problem.
  // Symmetric limits on the mirrored path: the mirrored discrete problem
  // (measured: the times differ by 6e-4 relative, from that path difference).
  EXPECT_NEAR(pb.traversal_time, pf.traversal_time, 2e-3 * pf.traversal_time);
  EXPECT_NEAR(-pb.lambda(so.intervals / 3), pf.lambda(so.intervals - so.intervals / 3), 1e-2 * pf.lambda.maxCoeff());
}

TEST(SpeedProfile, InfeasibleLimitsReportThePhase) {
  const RdmpModel model = TwoDofModel();
  SpeedProfileOptions so;
  so.intervals = 100;
  SpeedProfilePlanner planner(model, so);
  ProfileLimits lim;
  lim.vmax = Eigen::Vector2d(1.0, 0.0);
  planner.SetLimits(lim);
  const SpeedProfile& p = planner.Plan(ProfileDirection::kForward);
  EXPECT_EQ(p.status, ProfileStatus::kInfeasible);
  EXPECT_NE(p.message.find("velocity limit of DOF 'b' is 0"), std::string::npos) << p.message;
  EXPECT_TRUE(std::isfinite(p.failed_phase));
  EXPECT_LT(p.failed_phase, -0.9);  // at the phase's start, where b starts to move

  lim.vmax = Eigen::Vector2d(1.0, 1.0);
  lim.amax = Eigen::Vector2d(0.0, 1.0);
  planner.SetLimits(lim);
  const SpeedProfile& q = planner.Plan(ProfileDirection::kForward);
  EXPECT_EQ(q.status, ProfileStatus::kInfeasible);
  EXPECT_TRUE(std::isfinite(q.failed_phase)) << q.message;

  // A start faster than the limits can brake from before the goal.
  lim.amax = Eigen::Vector2d(1.0, 1.0);
  planner.SetLimits(lim);
  const SpeedProfile& r = planner.Plan(ProfileDirection::kForward, planner.geometry().state.row(0).transpose(), 1e6);
  EXPECT_EQ(r.status, ProfileStatus::kInfeasible);
  EXPECT_NE(r.message.find("initial speed"), std::string::npos) << r.message;

  lim.vmax = Eigen::Vector3d(1.0, 1.0, 1.0);
  EXPECT_THROW(planner.SetLimits(lim), InputError);
}

TEST(SpeedProfile, NewGoalChangesThePathAndReplanningDoesNotAllocate) {
  const RdmpModel model = TwoDofModel();
  SpeedProfileOptions so;
  so.intervals = 500;
  SpeedProfilePlanner planner(model, so);
  ProfileLimits lim;
  lim.vmax = Eigen::Vector2d(0.5, 0.5);
  lim.amax = Eigen::Vector2d(2.0, 2.0);
  planner.SetLimits(lim);
  const SpeedProfile& p = planner.Plan(ProfileDirection::kForward);
  ASSERT_TRUE(p.ok()) << p.message;
  const double t1 = p.traversal_time;
  const double* data[] = {p.lambda.data(), p.time.data(), planner.geometry().state.data()};
  Eigen::Vector2d goal = planner.system().goal();
  goal(0) *= 1.5;  // a longer path: slower under the same limits
  planner.system().SetGoal(goal);
  g_profile_news = 0;
  g_profile_counting = true;
  planner.Plan(ProfileDirection::kForward);
  g_profile_counting = false;
  EXPECT_EQ(g_profile_news.load(), 0);
  EXPECT_EQ(data[0], p.lambda.data());
  EXPECT_EQ(data[1], p.time.data());
  EXPECT_EQ(data[2], planner.geometry().state.data());
  ASSERT_TRUE(p.ok()) << p.message;
  EXPECT_NEAR(planner.geometry().state(planner.geometry().state.rows() - 1, 1), goal(0), 0.05 * std::abs(goal(0)));
  EXPECT_GT(p.traversal_time, t1 * 1.05);
}

TEST(SpeedProfile, FollowerSwapsMidRunWithoutAllocationAndContinuousSpeed) {
  const RdmpModel model = TwoDofModel();
  SpeedProfileOptions so;
  so.intervals = 400;
  SpeedProfilePlanner planner(model, so);
  ProfileLimits lim;
  lim.vmax = Eigen::Vector2d(0.6, 0.6);
  lim.amax = Eigen::Vector2d(3.0, 3.0);
  planner.SetLimits(lim);
  const SpeedProfile& p = planner.Plan(ProfileDirection::kForward);
  ASSERT_TRUE(p.ok()) << p.message;
  RdmpSystem sys(model);
  ProfileFollower follower(sys, so.intervals + 1);
  FixedStepIntegrator rk4(FixedStepMethod::kRk4, 0.002);
  Eigen::VectorXd x(3);
  sys.InitialState(x);
  rk4.Reset(follower, 0.0, x);
  follower.Swap(p, 0.0, x(0));
  const double dt = 0.002;
  const double t_swap = 0.5 * p.traversal_time;
  double t = 0.0;
  while (t + dt <= t_swap) {
    ASSERT_TRUE(rk4.Step(dt));
    t += dt;
  }
  // A new goal half-way: re-plan from the current state at the current
  // speed, swap, continue.
  const double l_before = follower.SpeedAt(t);
  ASSERT_GT(l_before, 0.0);
  Eigen::Vector2d goal = planner.system().goal();
  goal(1) += 0.2 * std::abs(goal(1) - planner.system().start()(1));
  const double* buf = p.lambda.data();
  g_profile_news = 0;
  g_profile_counting = true;
  planner.system().SetGoal(goal);
  sys.SetGoal(goal);
  const SpeedProfile& q = planner.Plan(ProfileDirection::kForward, rk4.state(), l_before);
  const bool ok = q.ok();
  if (ok) follower.Swap(q, t, rk4.state()(0));
  const double l_after = follower.SpeedAt(t);
  for (int k = 0; k < 50; ++k) rk4.Step(dt);
  g_profile_counting = false;
  ASSERT_TRUE(ok) << q.message;
  EXPECT_EQ(g_profile_news.load(), 0);
  EXPECT_EQ(buf, p.lambda.data());
  EXPECT_NEAR(l_after, l_before, 1e-12 * l_before);
  // And it reaches the new goal's path end at rest.
  while (t < t_swap + q.traversal_time + 0.1) {
    rk4.Step(dt);
    t += dt;
  }
  EXPECT_NEAR(rk4.state()(2), planner.geometry().state(planner.geometry().state.rows() - 1, 2), 1e-4);
  EXPECT_EQ(follower.SpeedAt(t), 0.0);
}

TEST(SpeedProfile, IpoptTranscriptionAgreesWithReachability) {
  // The same discrete problem (constraints at both ends of every interval)
  // solved twice. Reachability's forward pass takes the largest speed at
  // every point; where u + 2h x_max(u) decreases in u (small |ybar'| with a
  // large ybar'', at the gating's onset) that greedy choice costs time at the
  // next point, which the transcription trades better. The gap is a
  // discretisation effect: it shrinks as the grid is refined.
  const RdmpModel model = TwoDofModel();
  for (ProfileDirection dir : {ProfileDirection::kForward, ProfileDirection::kBackward}) {
    double coarse_gap = 1.0;
    for (int n : {100, 400}) {
      SpeedProfileOptions so;
      so.intervals = n;
      so.check_subdivisions = 1;
      SpeedProfilePlanner planner(model, so);
      ProfileLimits lim;
      lim.vmax = Eigen::VectorXd::Constant(2, 1e9);
      planner.SetLimits(lim);
      planner.Plan(dir);
      Eigen::VectorXd vpeak, apeak;
      Peaks(planner.geometry(), &vpeak, &apeak);
      lim.vmax = 0.7 * vpeak;
      lim.amax = 0.5 * apeak;
      planner.SetLimits(lim);
      const SpeedProfile& p = planner.Plan(dir);
      ASSERT_TRUE(p.ok()) << p.message;
      const IpoptProfileResult r = SolveProfileIpopt(planner.geometry(), n, lim, 0.0, so.end_at_rest, IpoptProfileOptions{});
      ASSERT_TRUE(r.converged) << r.message;
      const double gap = (p.traversal_time - r.traversal_time) / p.traversal_time;
      if (getenv("REVDMP_PROFILE_VERBOSE"))
        std::printf("%s n=%d reachability %.9f ipopt %.9f gap %.3g\n", ToString(dir).c_str(), n, p.traversal_time,
                    r.traversal_time, gap);
      EXPECT_GE(gap, -1e-8) << "Ipopt's optimum is at least as fast (n = " << n << ")";
      // Measured: 0.4 % / 0.7 % (forward / backward) at n = 100, 0.015 % /
      // 0.011 % at n = 400.
      EXPECT_LT(gap, n == 100 ? 0.01 : 5e-4) << n;
      if (n == 100) coarse_gap = gap; else EXPECT_LT(gap, coarse_gap) << "the gap shrinks with the grid";
    }
  }
}

TEST(SpeedProfile, CliWritesAProfileThatRolloutExecutesAndRefusesInfeasibleLimits) {
  char tmpl[] = "/tmp/revdmp_profile_XXXXXX";
  const std::string dir = mkdtemp(tmpl);
  SaveModel(dir + "/m.json", MakePrimitive(TwoDofModel()));
  const std::string m = dir + "/m.json", pf = dir + "/p.json", tr = dir + "/t.csv";
  auto r = testing::RunCli("profile " + m + " -o " + pf + " --vmax 0.8,0.8 --amax 4 --intervals 200");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("time saved"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("velocity limit binds"), std::string::npos) << r.out;
  const SpeedProfileFile f = LoadSpeedProfile(pf);
  EXPECT_EQ(f.profile.points(), 201);
  r = testing::RunCli("rollout " + m + " --speed-profile " + pf + " -o " + tr + " --dt 0.001");
  ASSERT_EQ(r.code, 0) << r.out;
  // The executed trajectory ends where the path does, at the profile's time.
  const Demonstration d = LoadDemonstration(tr);
  EXPECT_NEAR(d.t(d.t.size() - 1), f.profile.traversal_time, 1e-9);
  // The trajectory's own finite-difference speed stays under the limit
  // (to the O(dt^2) error of central differences).
  double vpeak = 0.0;
  for (Eigen::Index k = 1; k + 1 < d.t.size(); ++k)
    vpeak = std::max(vpeak, ((d.y.row(k + 1) - d.y.row(k - 1)) / (d.t(k + 1) - d.t(k - 1))).cwiseAbs().maxCoeff());
  EXPECT_LT(vpeak, 0.8 * (1.0 + 1e-3));
  EXPECT_GT(vpeak, 0.8 * (1.0 - 1e-2));

  const std::string bad = dir + "/bad.json";
  r = testing::RunCli("profile " + m + " -o " + bad + " --vmax 0.8,0");
  EXPECT_EQ(r.code, 5) << r.out;
  EXPECT_NE(r.out.find("phase z = "), std::string::npos) << r.out;
  EXPECT_FALSE(testing::Exists(bad));
  r = testing::RunCli("profile " + m + " -o " + bad + " --vmax 1,2,3");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_FALSE(testing::Exists(bad));
  r = testing::RunCli("profile " + m + " -o " + bad + " --vmax 1 --goal 1,2,3");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("--goal has 3 values"), std::string::npos) << r.out;
  EXPECT_FALSE(testing::Exists(bad));
  r = testing::RunCli("profile " + m + " -o " + bad + " --vmax 1 --from-phase 1.5");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_FALSE(testing::Exists(bad));
  std::system(("rm -rf " + dir).c_str());
}

}  // namespace
}  // namespace revdmp
