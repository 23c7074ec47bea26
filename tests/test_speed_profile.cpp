// Time-optimal speed profiles (speed_profile.hpp, docs/formulation.md §12).
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <new>
#include <thread>

#include "model_fixtures.hpp"
#include "test_util.hpp"
#include "revdmp/io/demo_io.hpp"
#include "revdmp/learning.hpp"
#include "revdmp/models/builtin.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/primitive.hpp"
#include <fstream>
#include <stdlib.h>
#include "revdmp/error.hpp"
#include "revdmp/rdmp.hpp"
#include "revdmp/solvers/ipopt_profile.hpp"
#include "revdmp/speed_profile.hpp"
#include "revdmp/workflow/profile_verify.hpp"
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
  return LearnRdmp(testing::MonotoneTwoDofDemo(), o);
}

// Limits at fractions of the nominal path's peaks (PathPeaks) in `direction`;
// leaves them set on the planner.
ProfileLimits PeakLimits(SpeedProfilePlanner& planner, ProfileDirection direction, double vf, double af) {
  ProfileLimits lim;
  lim.vmax = Eigen::VectorXd::Constant(planner.system().dofs(), 1e9);
  planner.SetLimits(lim);
  planner.Plan(direction);
  Eigen::VectorXd vpeak, apeak;
  PathPeaks(planner.geometry(), &vpeak, &apeak);
  lim.vmax = vf * vpeak;
  lim.amax = af * apeak;
  planner.SetLimits(lim);
  return lim;
}

// Executes a profile densely with CVODE (lambda(t) piecewise linear, as the
// profile is) and returns the largest |v| / vmax and |a| / amax over the
// output samples; a = lambda_dot ybar' + lambda^2 ybar'' from the model's
// own right-hand side and Jacobian at each sample's state. `path`: the
// system whose start and goal the profile was planned for (the model's own
// if null).
std::pair<double, double> DenseRatios(const RdmpModel& model, const SpeedProfile& p, const ProfileLimits& lim,
                                      double dt, Trajectory* out = nullptr, const RdmpSystem* path = nullptr) {
  std::vector<std::pair<double, double>> knots;
  for (int i = 0; i <= p.end_point; ++i) knots.emplace_back(p.time(i), p.lambda(i));
  RolloutOptions o = testing::TightCvode(1e-11);
  o.schedule = SpeedSchedule(knots, SpeedSchedule::Interpolation::kLinear);
  o.initial_state = p.start_state;
  o.dt = dt;
  o.duration = p.traversal_time;
  RdmpSystem sys(model), unit(model);
  if (path)
    for (RdmpSystem* s : {&sys, &unit}) {
      s->SetStart(path->start());
      s->SetGoal(path->goal());
    }
  const Trajectory tr = Rollout(sys, o);
  const int D = model.dofs();
  const double dir = p.direction == ProfileDirection::kForward ? 1.0 : -1.0;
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
          {
            const double r = std::abs(slopes[side] * f(1 + j) + l * l * dd(1 + j)) / lim.amax(j);
            if (r > ra && getenv("REVDMP_PROFILE_VERBOSE") && r > 1.0 + 1e-6)
              std::printf("  excess %.3g at t = %.6f (of %.6f), DOF %d, side %d, z = %.6f\n", r - 1.0, t,
                          p.traversal_time, j, side, std::tanh(x(0)));
            ra = std::max(ra, r);
          }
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
  PathPeaks(planner.geometry(), &vpeak, &apeak);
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

void ExpectDenseLimits(const RdmpModel& model, double tolerance, CheckGeometry geometry = CheckGeometry::kRollout) {
  for (ProfileDirection dir : {ProfileDirection::kForward, ProfileDirection::kBackward}) {
    SpeedProfileOptions so;
    so.intervals = 300;
    so.check_geometry = geometry;
    SpeedProfilePlanner planner(model, so);
    ProfileLimits lim;
    lim.vmax = Eigen::VectorXd::Constant(2, 1e9);
    planner.SetLimits(lim);
    planner.Plan(dir);
    Eigen::VectorXd vpeak, apeak;
    PathPeaks(planner.geometry(), &vpeak, &apeak);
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
    if (getenv("REVDMP_PROFILE_VERBOSE"))
      std::printf("%s %s: rv-1 %.3g ra-1 %.3g tightenings %d rolled out %d of %d\n", ToString(geometry).c_str(),
                  ToString(dir).c_str(), rv - 1.0, ra - 1.0, p.tightenings, p.rolled_out_intervals, so.intervals);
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

// The online setting: the check's geometry interpolated between grid points
// (rolled out only where the error estimate is too large) gives the same
// guarantee.
TEST(SpeedProfile, InterpolatedCheckRespectsEveryLimit) {
  ExpectDenseLimits(MonotoneTwoDof(), kLimitTolerance, CheckGeometry::kInterpolated);
}
TEST(SpeedProfile, InterpolatedCheckAcrossStabilisationKinks) {
  ExpectDenseLimits(TwoDofModel(), kLimitTolerance, CheckGeometry::kInterpolated);
}

// Re-plans for a cycle of goals reusing the previous tightening: every plan
// passes the check with far fewer tightening passes, and the traversal time
// stays within 5e-4 of a fresh plan's (measured: at most 1.9e-4 slower; the
// reused factors only shrink over the cycle; a fresh plan's own tightening
// can overshoot, so a reused plan may also be faster by ~1e-6).
TEST(SpeedProfile, ReusedTighteningStaysWithinTheFreshPlansTime) {
  const RdmpModel model = TwoDofModel();
  SpeedProfileOptions so;
  so.intervals = 300;
  so.check_geometry = CheckGeometry::kInterpolated;
  SpeedProfileOptions sr = so;
  sr.reuse_tightening = true;
  SpeedProfilePlanner fresh(model, so), reuse(model, sr);
  reuse.SetLimits(PeakLimits(fresh, ProfileDirection::kForward, 0.7, 0.5));
  const Eigen::VectorXd g0 = fresh.system().goal();
  int fresh_tightenings = 0, reused_tightenings = 0;
  double worst_loss = 0.0;
  for (int k = 0; k < 30; ++k) {
    Eigen::VectorXd goal = g0;
    goal(0) = g0(0) * (1.0 + 0.01 * (k % 10));
    fresh.system().SetGoal(goal);
    reuse.system().SetGoal(goal);
    const SpeedProfile& pf = fresh.Plan(ProfileDirection::kForward);
    const SpeedProfile& pr = reuse.Plan(ProfileDirection::kForward);
    ASSERT_EQ(pf.status, ProfileStatus::kOptimal) << pf.message;
    ASSERT_EQ(pr.status, ProfileStatus::kOptimal) << pr.message;
    if (k >= 10) {
      fresh_tightenings += pf.tightenings;
      reused_tightenings += pr.tightenings;
    }
    worst_loss = std::max(worst_loss, std::abs(pr.traversal_time / pf.traversal_time - 1.0));
  }
  if (getenv("REVDMP_PROFILE_VERBOSE"))
    std::printf("tightenings fresh %d reused %d, worst loss %.3g\n", fresh_tightenings, reused_tightenings, worst_loss);
  EXPECT_LT(worst_loss, 5e-4);
  EXPECT_LT(reused_tightenings * 10, fresh_tightenings);
}

TEST(SpeedProfile, ReversalRetracesTheForwardPathInTheSameTime) {
  const RdmpModel model = MonotoneTwoDof();
  SpeedProfileOptions so;
  so.intervals = 200;
  SpeedProfilePlanner fwd(model, so), bwd(model, so);
  const ProfileLimits lim = PeakLimits(fwd, ProfileDirection::kForward, 0.8, 0.6);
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

// --- reuse_geometry (formulation §12.6): re-plans mapped from the reference path ---

// The largest |a_i - b_i| over max |b|: the profiles' relative difference.
// Of vectors or matrices (the geometry's): a matrix passed as a VectorXd
// trips Eigen's shape assertion in the sanitizer build.
template <typename A, typename B>
double RelativeDifference(const Eigen::MatrixBase<A>& a, const Eigen::MatrixBase<B>& b) {
  return (a - b).cwiseAbs().maxCoeff() / std::max(1e-300, b.cwiseAbs().maxCoeff());
}

// A cached re-plan's geometry is the reference's times S / S_ref: a few
// roundings (one product, one difference) apart from the rollout's, which
// itself carries ~n roundings of its steps. The passes and the check are
// continuous in the geometry (mins and maxes of ratios and affine maps of
// them, with the same decisions), so the profile moves by a small multiple
// of that relative difference: 1e-10 leaves a margin of ~1000 over the
// measured 1e-13.
constexpr double kReuseRoundOff = 1e-10;

// The goal and start changes of a cycle: new goals (larger, smaller and
// mirrored through the start: S < 0), new starts, and both.
std::vector<std::pair<Eigen::VectorXd, Eigen::VectorXd>> GoalStartCycle(const RdmpSystem& sys) {
  const Eigen::VectorXd y0 = sys.start(), g0 = sys.goal(), d = g0 - y0;
  std::vector<std::pair<Eigen::VectorXd, Eigen::VectorXd>> c;
  for (double f : {1.1, 0.8, 1.3, -0.9}) c.emplace_back(y0, (y0 + f * d).eval());
  for (double f : {0.1, -0.2, 0.3}) c.emplace_back((y0 + f * d).eval(), g0);
  c.emplace_back((y0 - 0.1 * d).eval(), (g0 + 0.2 * d).eval());
  c.emplace_back(y0, g0);  // back to the nominal path
  return c;
}

// For a cycle of new goals and starts of spatially scaled DOFs, a planner
// that reuses the geometry (all but its first plan mapped) gives the fresh
// planner's profile to round-off, with the same discrete decisions:
// status, tightenings, midpoint and rolled-out intervals. Both check
// geometries, the tightening reused and not.
TEST(SpeedProfile, ReusedGeometryPlansEqualFreshPlans) {
  const RdmpModel model = TwoDofModel();  // crosses the stabilised LDE's kinks
  for (CheckGeometry geometry : {CheckGeometry::kInterpolated, CheckGeometry::kRollout})
    for (bool reuse_tightening : {true, false}) {
      SpeedProfileOptions so;
      so.intervals = 300;
      so.check_geometry = geometry;
      so.reuse_tightening = reuse_tightening;
      SpeedProfileOptions sc = so;
      sc.reuse_geometry = true;
      SpeedProfilePlanner fresh(model, so), cached(model, sc);
      cached.SetLimits(PeakLimits(fresh, ProfileDirection::kForward, 0.7, 0.5));
      int reused = 0, plans = 0, reused_intervals = 0;
      double worst = 0.0;
      const auto cycle = GoalStartCycle(fresh.system());
      for (int round = 0; round < 2; ++round)
        for (const auto& [start, goal] : cycle) {
          for (SpeedProfilePlanner* p : {&fresh, &cached}) {
            p->system().SetStart(start);
            p->system().SetGoal(goal);
          }
          const SpeedProfile& pf = fresh.Plan(ProfileDirection::kForward);
          const SpeedProfile& pc = cached.Plan(ProfileDirection::kForward);
          ASSERT_EQ(pf.status, ProfileStatus::kOptimal) << pf.message;
          ASSERT_EQ(pc.status, pf.status) << pc.message;
          EXPECT_FALSE(pf.geometry_reused);
          reused += pc.geometry_reused;
          reused_intervals += pc.reused_intervals;
          ++plans;
          EXPECT_EQ(pc.tightenings, pf.tightenings);
          EXPECT_EQ(pc.midpoint_intervals, pf.midpoint_intervals);
          EXPECT_EQ(pc.rolled_out_intervals, pf.rolled_out_intervals);
          const double d = std::max({RelativeDifference(pc.lambda, pf.lambda), RelativeDifference(pc.time, pf.time),
                                     RelativeDifference(cached.geometry().dy, fresh.geometry().dy),
                                     RelativeDifference(cached.geometry().state, fresh.geometry().state),
                                     std::abs(pc.max_violation - pf.max_violation)});
          EXPECT_LT(d, kReuseRoundOff) << "start " << start.transpose() << " goal " << goal.transpose();
          worst = std::max(worst, d);
        }
      if (getenv("REVDMP_PROFILE_VERBOSE"))
        std::printf("%s, reuse tightening %d: %d of %d plans reused, %d intervals, worst difference %.3g\n",
                    ToString(geometry).c_str(), static_cast<int>(reuse_tightening), reused, plans, reused_intervals,
                    worst);
      EXPECT_EQ(reused, plans - 1);  // only the first plan rolls out
      if (geometry == CheckGeometry::kInterpolated) {
        EXPECT_GT(reused_intervals, 0);
      }
    }
}

// A path that differs in the demonstration's frame is rolled out afresh
// (and is then bit for bit the fresh planner's): a degenerate DOF's new
// goal (its Delta changes), the printed LDE form's new scale (kappa = S /
// |A_d| changes), a start off the path, the other direction. A goal of the
// scaled DOFs only, or the printed form translated (S unchanged), is mapped.
TEST(SpeedProfile, ReusedGeometryFallsBackWhenTheDemoFramePathChanges) {
  RdmpOptions printed;
  printed.lde_form = LdeForm::kPrinted;
  const RdmpModel insertion = LearnRdmp(testing::InsertionDemo(), {});  // y degenerate
  const RdmpModel printed_model = LearnRdmp(LeavingDemo(), printed);
  ASSERT_FALSE(insertion.amplitude[1].scaled);
  for (const RdmpModel* model : {&insertion, &printed_model}) {
    const int D = model->dofs();
    SpeedProfileOptions so;
    so.intervals = 200;
    so.check_geometry = CheckGeometry::kInterpolated;
    SpeedProfileOptions sc = so;
    sc.reuse_geometry = true;
    SpeedProfilePlanner fresh(*model, so), cached(*model, sc);
    cached.SetLimits(PeakLimits(fresh, ProfileDirection::kForward, 0.7, 0.5));
    const Eigen::VectorXd y0 = fresh.system().start(), g0 = fresh.system().goal();
    // Plans both from (start, goal, x_from or the start at rest) and returns
    // whether the cached one was mapped.
    auto plan = [&](const Eigen::VectorXd& start, const Eigen::VectorXd& goal, ProfileDirection dir,
                    const Eigen::VectorXd* x_from) {
      for (SpeedProfilePlanner* p : {&fresh, &cached}) {
        p->system().SetStart(start);
        p->system().SetGoal(goal);
      }
      const SpeedProfile& pf = x_from ? fresh.Plan(dir, *x_from, 0.0) : fresh.Plan(dir);
      const SpeedProfile& pc = x_from ? cached.Plan(dir, *x_from, 0.0) : cached.Plan(dir);
      EXPECT_EQ(pf.status, ProfileStatus::kOptimal) << pf.message;
      EXPECT_EQ(pc.status, pf.status) << pc.message;
      if (!pc.geometry_reused) {
        EXPECT_EQ(RelativeDifference(pc.lambda, pf.lambda), 0.0);
        EXPECT_EQ(pc.reused_intervals, 0);
      } else {
        EXPECT_LT(RelativeDifference(pc.lambda, pf.lambda), kReuseRoundOff);
      }
      return pc.geometry_reused;
    };
    EXPECT_FALSE(plan(y0, g0, ProfileDirection::kForward, nullptr));  // the first plan rolls out
    Eigen::VectorXd goal = g0;
    if (model == &insertion) {
      goal(0) += 0.3 * (g0(0) - y0(0));  // x: scaled
      EXPECT_TRUE(plan(y0, goal, ProfileDirection::kForward, nullptr));
      goal(1) += 0.01;  // y: degenerate, Delta changes
      EXPECT_FALSE(plan(y0, goal, ProfileDirection::kForward, nullptr));
      EXPECT_NE(cached.system().map(1).delta, 0.0);
    } else {
      goal(0) += 0.3 * (g0(0) - y0(0));  // S changes: so does kappa
      EXPECT_FALSE(plan(y0, goal, ProfileDirection::kForward, nullptr));
      const Eigen::VectorXd shift = Eigen::VectorXd::Constant(D, 0.25);
      EXPECT_TRUE(plan(y0 + shift, goal + shift, ProfileDirection::kForward, nullptr));  // translated: S unchanged
    }
    // A start beside the path: its demonstration-frame start differs.
    Eigen::VectorXd x(1 + D);
    cached.system().InitialState(x);
    x(1) += 1e-6 * std::abs(g0(0) - y0(0));
    EXPECT_FALSE(plan(cached.system().start(), cached.system().goal(), ProfileDirection::kForward, &x));
    // The other direction, from the path's end.
    EXPECT_FALSE(plan(cached.system().start(), cached.system().goal(), ProfileDirection::kBackward, nullptr));
  }
}

// The online setting: the interpolated check, the tightening and the
// geometry reused.
SpeedProfileOptions OnlineOptions(int intervals) {
  SpeedProfileOptions so;
  so.intervals = intervals;
  so.check_geometry = CheckGeometry::kInterpolated;
  so.reuse_tightening = true;
  so.reuse_geometry = true;
  return so;
}

// The guarantee of §12.5 holds for mapped re-plans: the dense CVODE rollout
// of each cached re-plan (a new goal, a new start, a mirrored goal; limits
// of the nominal path) keeps every limit within 1e-6, across the stabilised
// LDE's kinks and inside [y0, g], both directions, on the grid
// (n = 1000). On coarser grids the interpolated check itself (fresh plans
// alike: they agree to 1e-13) missed by up to 3.1e-6 (n = 300) and 4.5e-6
// (n = 600) on some of these paths (formulation §12.6).
TEST(SpeedProfile, ReusedGeometryPlansRespectEveryLimitDensely) {
  for (const RdmpModel& model : {TwoDofModel(), MonotoneTwoDof()})
    for (ProfileDirection dir : {ProfileDirection::kForward, ProfileDirection::kBackward}) {
      SpeedProfilePlanner planner(model, OnlineOptions(1000));
      const ProfileLimits lim = PeakLimits(planner, dir, 0.7, 0.5);
      ASSERT_EQ(planner.Plan(dir).status, ProfileStatus::kOptimal);
      const Eigen::VectorXd y0 = planner.system().start(), g0 = planner.system().goal(), d = g0 - y0;
      const std::pair<Eigen::VectorXd, Eigen::VectorXd> changes[] = {
          {y0, g0 + 0.2 * d}, {y0 + 0.15 * d, g0}, {y0, y0 - 0.8 * d}};
      for (const auto& [start, goal] : changes) {
        planner.system().SetStart(start);
        planner.system().SetGoal(goal);
        const SpeedProfile& p = planner.Plan(dir);
        ASSERT_EQ(p.status, ProfileStatus::kOptimal) << p.message;
        EXPECT_TRUE(p.geometry_reused);
        EXPECT_GT(p.reused_intervals, 0);
        const auto [rv, ra] = DenseRatios(model, p, lim, p.traversal_time / 3000.0, nullptr, &planner.system());
        if (getenv("REVDMP_PROFILE_VERBOSE"))
          std::printf("reused %s: rv-1 %.3g ra-1 %.3g, %d of %d intervals reused\n", ToString(dir).c_str(), rv - 1.0,
                      ra - 1.0, p.reused_intervals, p.midpoint_intervals + p.rolled_out_intervals);
        EXPECT_LE(rv, 1.0 + kLimitTolerance) << ToString(dir);
        EXPECT_LE(ra, 1.0 + kLimitTolerance) << ToString(dir);
        EXPECT_GT(std::max(rv, ra), 0.999) << "a limit is reached";
      }
    }
}

// One reference per direction, and a mid-run plan (a stop, a plan from the
// current state) does not evict a reference from the path's end: after
// forward, stop and backward plans, a new goal's forward and backward
// re-plans are both mapped, and equal a fresh planner's.
TEST(SpeedProfile, ReusedGeometryKeepsItsReferencesAcrossStopsAndReversals) {
  const RdmpModel model = TwoDofModel();
  SpeedProfileOptions so = OnlineOptions(200);
  so.reuse_geometry = false;
  SpeedProfilePlanner fresh(model, so), cached(model, OnlineOptions(200));
  cached.SetLimits(PeakLimits(fresh, ProfileDirection::kForward, 0.7, 0.5));
  const SpeedProfile& p = cached.Plan(ProfileDirection::kForward);
  ASSERT_EQ(p.status, ProfileStatus::kOptimal) << p.message;
  const Eigen::VectorXd mid = cached.geometry().state.row(100).transpose();
  const double speed = std::abs(p.lambda(100));
  EXPECT_TRUE(cached.PlanStop(ProfileDirection::kForward, mid, speed).ok());
  EXPECT_FALSE(p.geometry_reused);
  EXPECT_TRUE(cached.Plan(ProfileDirection::kForward, mid, speed).ok());
  EXPECT_FALSE(p.geometry_reused);
  EXPECT_EQ(cached.Plan(ProfileDirection::kBackward).status, ProfileStatus::kOptimal);
  EXPECT_FALSE(p.geometry_reused);
  Eigen::VectorXd goal = cached.system().goal();
  goal += 0.2 * (goal - cached.system().start());
  cached.system().SetGoal(goal);
  fresh.system().SetGoal(goal);
  for (ProfileDirection dir : {ProfileDirection::kForward, ProfileDirection::kBackward}) {
    const SpeedProfile& pc = cached.Plan(dir);
    const SpeedProfile& pf = fresh.Plan(dir);
    ASSERT_EQ(pc.status, ProfileStatus::kOptimal) << pc.message;
    EXPECT_TRUE(pc.geometry_reused) << ToString(dir);
    EXPECT_GT(pc.reused_intervals, 0) << ToString(dir);
    EXPECT_LT(RelativeDifference(pc.lambda, pf.lambda), kReuseRoundOff) << ToString(dir);
  }
}

// A mapped re-plan and a fallback (a fresh rollout stored as the new
// reference) allocate nothing and keep the buffers.
TEST(SpeedProfile, ReusedGeometryReplanningDoesNotAllocate) {
  const RdmpModel model = LearnRdmp(testing::InsertionDemo(), {});
  SpeedProfilePlanner planner(model, OnlineOptions(300));
  PeakLimits(planner, ProfileDirection::kForward, 0.7, 0.5);
  const SpeedProfile& p = planner.Plan(ProfileDirection::kForward);
  ASSERT_TRUE(p.ok()) << p.message;
  const double* data[] = {p.lambda.data(), p.time.data(), planner.geometry().state.data(), planner.geometry().dy.data()};
  Eigen::VectorXd goal = planner.system().goal();
  const double x_disp = goal(0) - planner.system().start()(0);
  bool reused[2];
  g_profile_news = 0;
  g_profile_counting = true;
  goal(0) += 0.2 * x_disp;  // scaled DOF: mapped
  planner.system().SetGoal(goal);
  reused[0] = planner.Plan(ProfileDirection::kForward).geometry_reused;
  goal(1) += 0.005;  // degenerate DOF: rolled out
  planner.system().SetGoal(goal);
  reused[1] = planner.Plan(ProfileDirection::kForward).geometry_reused;
  g_profile_counting = false;
  EXPECT_EQ(g_profile_news.load(), 0);
  EXPECT_TRUE(reused[0]);
  EXPECT_FALSE(reused[1]);
  ASSERT_TRUE(p.ok()) << p.message;
  const double* after[] = {p.lambda.data(), p.time.data(), planner.geometry().state.data(), planner.geometry().dy.data()};
  for (int k = 0; k < 4; ++k) EXPECT_EQ(data[k], after[k]) << k;
}

// The planner keeps the phase part of the model's right-hand side across
// plans (RdmpPathEvaluator, rdmp_path.hpp). Cold plans - from a start off
// the path at the start phase, and mid-run from new phases in both
// directions - must give a fresh planner's profile bit for bit whatever its
// memo holds: the nominal plan's phase states, the same plans' (second
// pass), or nothing after it was emptied when full (a plan here computes
// 1700-10300 phase states, the memo holds 32768: measured, it is emptied
// three times over the 21 plans) - and allocate nothing.
TEST(SpeedProfile, ColdReplansEqualAFreshPlannersAndDoNotAllocate) {
  const RdmpModel model = LearnRdmp(testing::InsertionDemo(), {});
  SpeedProfileOptions so;
  so.intervals = 300;
  so.check_geometry = CheckGeometry::kInterpolated;
  SpeedProfilePlanner planner(model, so);
  const ProfileLimits lim = PeakLimits(planner, ProfileDirection::kForward, 0.7, 0.5);
  const Eigen::MatrixXd nominal = planner.geometry().state;
  constexpr int kPlans = 10;
  const int n1 = so.intervals + 1;
  Eigen::MatrixXd starts(nominal.cols(), kPlans);
  ProfileDirection dirs[kPlans];
  for (int k = 0; k < kPlans; ++k) {
    starts.col(k) = nominal.row(25 * k).transpose();
    dirs[k] = k % 3 == 2 ? ProfileDirection::kBackward : ProfileDirection::kForward;
  }
  starts(1, 0) += 1e-6 * model.amplitude[0].range;  // off the path at the start phase
  Eigen::MatrixXd fresh_lambda(n1, kPlans), fresh_time(n1, kPlans);
  for (int k = 0; k < kPlans; ++k) {
    SpeedProfilePlanner fresh(model, so);
    fresh.SetLimits(lim);
    const SpeedProfile& p = fresh.Plan(dirs[k], starts.col(k), 0.0);
    ASSERT_TRUE(p.ok()) << k << ": " << p.message;
    fresh_lambda.col(k) = p.lambda;
    fresh_time.col(k) = p.time;
  }
  Eigen::MatrixXd lambda(n1, 2 * kPlans), time(n1, 2 * kPlans);
  bool ok = true;
  g_profile_news = 0;
  g_profile_counting = true;
  for (int pass = 0; pass < 2; ++pass)
    for (int k = 0; k < kPlans; ++k) {
      const SpeedProfile& p = planner.Plan(dirs[k], starts.col(k), 0.0);
      ok = ok && p.ok();
      lambda.col(pass * kPlans + k) = p.lambda;
      time.col(pass * kPlans + k) = p.time;
    }
  g_profile_counting = false;
  EXPECT_EQ(g_profile_news.load(), 0);
  ASSERT_TRUE(ok);
  for (int c = 0; c < 2 * kPlans; ++c) {
    const int k = c % kPlans;
    int differ = 0;
    for (int i = 0; i < n1; ++i)
      differ += !(lambda(i, c) == fresh_lambda(i, k)) || !(time(i, c) == fresh_time(i, k));
    EXPECT_EQ(differ, 0) << "plan " << k << " pass " << c / kPlans << " (" << ToString(dirs[k]) << ")";
  }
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

// A reversal triggered mid-run (say by a force threshold): the fastest stop
// from the current state and speed, then the backward profile from where it
// stops, chained in the follower. Allocation-free, the speed continuous at
// the swap and at the chain point, the braking within the limits densely,
// and the backward run retraces the forward path back to its start.
TEST(SpeedProfile, FollowerReversesMidRunByBrakingThenRetracing) {
  const RdmpModel model = MonotoneTwoDof();
  SpeedProfileOptions so;
  so.intervals = 400;
  SpeedProfilePlanner planner(model, so), back(model, so);
  const ProfileLimits lim = PeakLimits(planner, ProfileDirection::kForward, 0.7, 0.5);
  back.SetLimits(lim);
  const SpeedProfile& p = planner.Plan(ProfileDirection::kForward);
  ASSERT_EQ(p.status, ProfileStatus::kOptimal) << p.message;
  const Eigen::MatrixXd forward_path = planner.geometry().state;  // phase, positions
  RdmpSystem sys(model);
  ProfileFollower follower(sys, so.intervals + 1);
  const double dt = 0.002;
  FixedStepIntegrator rk4(FixedStepMethod::kRk4, dt);
  Eigen::VectorXd x(3);
  sys.InitialState(x);
  rk4.Reset(follower, 0.0, x);
  follower.Swap(p, 0.0, x(0));
  double t = 0.0;
  while (t + dt <= 0.4 * p.traversal_time) {
    ASSERT_TRUE(rk4.Step(dt));
    t += dt;
  }
  const double l_before = follower.SpeedAt(t);
  ASSERT_GT(l_before, 0.0);
  g_profile_news = 0;
  g_profile_counting = true;
  const SpeedProfile& brake = planner.PlanStop(ProfileDirection::kForward, rk4.state(), l_before);
  const bool brake_ok = brake.status == ProfileStatus::kOptimal;  // ok for the start's own excess
  if (brake_ok) follower.Swap(brake, t, rk4.state()(0));
  const SpeedProfile& bwd = back.Plan(ProfileDirection::kBackward, brake.end_state, 0.0);
  const bool back_ok = bwd.status == ProfileStatus::kOptimal;
  if (brake_ok && back_ok) follower.Chain(bwd);
  const double l_after = follower.SpeedAt(t);
  for (int k = 0; k < 50; ++k) rk4.Step(dt);
  g_profile_counting = false;
  ASSERT_TRUE(brake_ok) << brake.message;
  ASSERT_TRUE(back_ok) << bwd.message;
  EXPECT_EQ(g_profile_news.load(), 0);
  EXPECT_NEAR(l_after, l_before, 1e-12 * l_before);
  // The stop comes before the path's end, at rest, within the limits.
  EXPECT_LT(brake.end_point, so.intervals);
  EXPECT_GT(brake.traversal_time, 0.0);
  EXPECT_EQ(brake.lambda(brake.end_point), 0.0);
  // The velocity limit holds within the tolerance, or within the excess the
  // run had when braking began (RK4 at 2 ms executing the forward profile's
  // knots: measured 3.8e-5), which braking only reduces.
  double start_ratio = 0.0;
  for (int j = 0; j < 2; ++j)
    start_ratio = std::max(start_ratio, l_before * std::abs(brake.velocity_ratio(0, j)) / std::abs(brake.lambda(0)));
  const auto [rv, ra] = DenseRatios(model, brake, lim, brake.traversal_time / 1000.0);
  if (getenv("REVDMP_PROFILE_VERBOSE")) std::printf("braking: start ratio %.9f, rv %.9f ra %.9f\n", start_ratio, rv, ra);
  EXPECT_LE(rv, std::max(1.0, start_ratio) + kLimitTolerance);
  EXPECT_LE(ra, 1.0 + kLimitTolerance);
  EXPECT_GT(ra, 0.999) << "braking as hard as an acceleration limit allows";
  // Continuous at the chain point (rest on both sides).
  const double t_stop = t + brake.traversal_time;
  EXPECT_LE(std::abs(follower.SpeedAt(t_stop - 1e-9)), 1e-6 * l_before);
  EXPECT_LE(std::abs(follower.SpeedAt(t_stop + 1e-9)), 1e-6 * l_before);
  // Run the rest; after the stop the speed is <= 0 and the positions retrace
  // the forward path (at the same phase, interpolated on its fine grid: the
  // single-term model is exactly reversible inside [y0, g]).
  t += 50 * dt;
  double worst = 0.0, max_back_speed = 0.0;
  const Eigen::Index M = forward_path.rows();
  const double s0 = forward_path(0, 0), ds = (forward_path(M - 1, 0) - s0) / (M - 1);
  while (t < t_stop + bwd.traversal_time + 0.1) {
    ASSERT_TRUE(rk4.Step(dt));
    t += dt;
    const double l = follower.SpeedAt(t);
    if (t > t_stop + dt) {
      EXPECT_LE(l, 0.0);
      max_back_speed = std::max(max_back_speed, -l);
      const double q = std::min(std::max((rk4.state()(0) - s0) / ds, 0.0), M - 1.0);
      const Eigen::Index k = std::min<Eigen::Index>(M - 2, static_cast<Eigen::Index>(q));
      const double th = q - k;
      const Eigen::Vector2d y = (1 - th) * forward_path.row(k).tail(2) + th * forward_path.row(k + 1).tail(2);
      worst = std::max(worst, (rk4.state().tail(2) - y).norm());
    }
  }
  if (getenv("REVDMP_PROFILE_VERBOSE"))
    std::printf("stop at point %d after %.4f s; retrace error %.3g\n", brake.end_point, brake.traversal_time, worst);
  EXPECT_GT(max_back_speed, 0.1);
  // Reversibility itself is exact here; the follower's RK4 at 2 ms steps
  // meets the knots of lambda(t) (kinks in time) inside its steps, O(dt^2)
  // each: measured 3.3e-6 of a range of 2.
  EXPECT_LT(worst, 1e-5);
  EXPECT_LT((rk4.state().tail(2) - forward_path.row(0).tail(2).transpose()).norm(), 1e-5) << "back at the start";
  EXPECT_EQ(follower.SpeedAt(t), 0.0);
  // Chain() refuses a profile that does not start where the current one ends.
  EXPECT_THROW(follower.Chain(p), InputError);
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
      PathPeaks(planner.geometry(), &vpeak, &apeak);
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

TEST(SpeedProfile, IpoptSolvesInTwoThreadsAtOnceEqualTheSequentialSolve) {
  // Ipopt's MUMPS (libmumps-seq) keeps global state; revdmp serialises its
  // Ipopt applications (solvers/revdmp/solvers/ipopt_lock.hpp). Without the
  // lock two threads abort the process ("MPI_PACK_SIZE should not be
  // called", measured in the profile experiment with jerk cases).
  const RdmpModel model = TwoDofModel();
  SpeedProfileOptions so;
  so.intervals = 100;
  so.check_subdivisions = 1;
  SpeedProfilePlanner planner(model, so);
  const ProfileLimits lim = PeakLimits(planner, ProfileDirection::kForward, 0.7, 0.5);
  const PathGeometry g = planner.geometry();
  const IpoptProfileResult ref = SolveProfileIpopt(g, so.intervals, lim, 0.0, true, IpoptProfileOptions{});
  ASSERT_TRUE(ref.converged) << ref.message;
  constexpr int kSolves = 6;
  double t[2][kSolves] = {};
  bool ok[2][kSolves] = {};
  auto run = [&](int w) {
    for (int k = 0; k < kSolves; ++k) {
      const IpoptProfileResult r = SolveProfileIpopt(g, so.intervals, lim, 0.0, true, IpoptProfileOptions{});
      ok[w][k] = r.converged;
      t[w][k] = r.traversal_time;
    }
  };
  std::thread a(run, 0), b(run, 1);
  a.join();
  b.join();
  for (int w = 0; w < 2; ++w)
    for (int k = 0; k < kSolves; ++k) {
      EXPECT_TRUE(ok[w][k]) << w << " " << k;
      EXPECT_EQ(t[w][k], ref.traversal_time) << "Ipopt is deterministic: the same iterates in any thread";
    }
}

// The off-line verification (profile_verify.hpp): a plan that passes the
// dense CVODE check is returned as planned (no refinement, the caller's
// planner keeps it). A plan without the planner's dense check
// (check_subdivisions = 1: the limits hold at the grid points only) exceeds
// them between grid points by O(h^2) (measured: 4 % on JShape at n = 400);
// a finer grid reaches closer to the gating's onset, where ybar'' is
// largest (measured on this model: 4.9 % at n = 200, 34 % at n = 800): the
// verification stops at the cap of 2 doublings with a clear message and
// status kInexact.
TEST(SpeedProfile, VerifiedPlansPassTheDenseCheckOrStopAtTheCap) {
  const RdmpModel model = TwoDofModel();
  SpeedProfileOptions so;
  so.intervals = 200;
  SpeedProfilePlanner planner(model, so);
  const ProfileLimits lim = PeakLimits(planner, ProfileDirection::kForward, 0.7, 0.5);
  Eigen::VectorXd x0(3);
  planner.system().InitialState(x0);
  ProfileVerifyOptions vo;
  const VerifiedProfile v = PlanVerified(planner, lim, ProfileDirection::kForward, x0, 0.0, vo);
  ASSERT_TRUE(v.verified) << v.message;
  EXPECT_EQ(v.refinements, 0);
  EXPECT_EQ(v.intervals, 200);
  EXPECT_EQ(v.execution.samples, 16 * 200 + 1);
  EXPECT_LE(v.execution.worst(), 1.0 + kLimitTolerance);
  EXPECT_GT(v.execution.worst(), 0.999);  // a limit is reached
  EXPECT_EQ(v.profile.traversal_time, planner.profile().traversal_time);
  // The library's execution agrees with this file's independent one.
  const auto [rv, ra] = DenseRatios(model, v.profile, lim, v.profile.traversal_time / 3000.0);
  EXPECT_NEAR(std::max(rv, ra), v.execution.worst(), 1e-4);

  so.check_subdivisions = 1;
  SpeedProfilePlanner grid_only(model, so);
  vo.max_refinements = 2;
  const VerifiedProfile f = PlanVerified(grid_only, lim, ProfileDirection::kForward, x0, 0.0, vo);
  EXPECT_FALSE(f.verified);
  EXPECT_EQ(f.refinements, 2);
  EXPECT_EQ(f.intervals, 800);
  EXPECT_EQ(f.profile.status, ProfileStatus::kInexact);
  EXPECT_NE(f.message.find("after 2 grid refinements (n = 800)"), std::string::npos) << f.message;
  EXPECT_GT(f.first_worst, 1.0 + 1e-3);
  EXPECT_GT(f.execution.worst(), 1.0 + kLimitTolerance);
  vo.max_refinements = -1;
  EXPECT_THROW(PlanVerified(planner, lim, ProfileDirection::kForward, x0, 0.0, vo), InputError);
}

TEST(SpeedProfile, CliWritesAProfileThatRolloutExecutesAndRefusesInfeasibleLimits) {
  const testing::ScratchDir scratch("revdmp_profile");
  const std::string dir = scratch.path();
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

  // The online check: the same problem, a profile as fast within the two
  // paths' difference (RK4 at h against h / 16; measured 8e-5 on Angle).
  const std::string pi = dir + "/pi.json";
  r = testing::RunCli("profile " + m + " -o " + pi + " --vmax 0.8,0.8 --amax 4 --intervals 200 --check-geometry interpolated");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NEAR(LoadSpeedProfile(pi).profile.traversal_time, f.profile.traversal_time, 1e-3 * f.profile.traversal_time);

  // Verified by default (CVODE at every output sample); a verification
  // that cannot meet its tolerance within the cap is exit 3, no file.
  EXPECT_NE(r.out.find("verified: CVODE"), std::string::npos) << r.out;
  const std::string bad = dir + "/bad.json";
  r = testing::RunCli("profile " + m + " -o " + bad + " --vmax 0.8,0.8 --amax 4 --intervals 200 --check 1 "
                      "--max-refinements 1");
  EXPECT_EQ(r.code, 3) << r.out;
  EXPECT_NE(r.out.find("after 1 grid refinements (n = 400)"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("no profile written"), std::string::npos) << r.out;
  EXPECT_FALSE(testing::Exists(bad));
  r = testing::RunCli("profile " + m + " -o " + bad + " --vmax 0.8,0.8 --verify fast");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_FALSE(testing::Exists(bad));
  r = testing::RunCli("profile " + m + " -o " + bad + " --vmax 1 --check-geometry fine");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("--check-geometry: 'fine'"), std::string::npos) << r.out;
  EXPECT_FALSE(testing::Exists(bad));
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
}

}  // namespace
}  // namespace revdmp

namespace revdmp {
namespace {

// The path from a phase end is singular there (the gating's onset, v ~
// d^(1/2m)): with uniform RK4 sub-steps the first interval's error (2e-6 of
// the range on Angle, c = 16) was carried along the backward path and showed
// as velocity excesses of 1e-5 in the profile experiment's CVODE executions.
// The first interval is now stepped by step doubling (EndStep): the planned
// path at every grid point against CVODE's nominal rollout (lambda = +-1, so
// t = sigma; rtol 1e-12) from the same state, both directions, both check
// geometries. kPathTolerance: far below the 1e-6 of the limits, above CVODE's
// own error and the RK4 grid's h^4 (Angle, n = 1000: ~1e-11).
TEST(SpeedProfileRealData, PlannedPathFollowsCvodeFromThePhaseEnd) {
  REVDMP_REQUIRE_DATA();
  constexpr double kPathTolerance = 1e-8;
  DemoLoadOptions lo;
  const Demonstration d = LoadMat(testing::DataDir() + "/lasa/Angle.mat", lo);
  const RdmpModel model = LearnRdmp(d, RdmpOptions{});
  for (CheckGeometry geometry : {CheckGeometry::kRollout, CheckGeometry::kInterpolated}) {
    SpeedProfileOptions so;
    so.check_geometry = geometry;
    SpeedProfilePlanner planner(model, so);
    ProfileLimits lim;
    lim.vmax = Eigen::VectorXd::Constant(model.dofs(), 1e9);
    planner.SetLimits(lim);
    for (ProfileDirection dir : {ProfileDirection::kForward, ProfileDirection::kBackward}) {
      ASSERT_TRUE(planner.Plan(dir).ok());
      const PathGeometry& g = planner.geometry();
      const int stride = static_cast<int>((g.state.rows() - 1) / so.intervals);
      RolloutOptions o = testing::TightCvode(1e-12);
      o.schedule = SpeedSchedule({{0.0, dir == ProfileDirection::kForward ? 1.0 : -1.0}});
      o.initial_state = g.state.row(0).transpose();
      o.output_times = Eigen::VectorXd::LinSpaced(so.intervals + 1, 0.0, g.step * stride * so.intervals);
      RdmpSystem sys(model);
      const Trajectory tr = Rollout(sys, o);
      ASSERT_EQ(tr.t.size(), so.intervals + 1);
      double worst = 0.0;
      for (int i = 0; i < so.intervals; ++i)  // the last point is put on the phase's end exactly
        for (int j = 0; j < model.dofs(); ++j)
          worst = std::max(worst, std::abs(g.state(i * stride, 1 + j) - tr.state(i, 1 + j)) /
                                      model.amplitude[static_cast<size_t>(j)].range);
      EXPECT_LE(worst, kPathTolerance) << ToString(geometry) << " " << ToString(dir);
    }
  }
}

}  // namespace
}  // namespace revdmp
