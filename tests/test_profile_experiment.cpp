// The speed-profile experiment's constant lambda (profile_experiment.hpp) is
// the time scale `revdmp tune` ends at with only lambda free. The driver's
// runs and bad values: test_experiment.cpp (Experiment.Profile*).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>

#include "revdmp/experiments/profile_experiment.hpp"
#include "revdmp/solvers/gain_problem.hpp"
#include "revdmp/workflow/prepare.hpp"
#include "revdmp/workflow/tuning.hpp"
#include "test_util.hpp"

namespace revdmp {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// The fine-grid geometry of `model`'s path in `dir` (the experiment's reference).
PathGeometry Geometry(const RdmpModel& model, ProfileDirection dir) {
  SpeedProfileOptions so;
  so.check_geometry = CheckGeometry::kRollout;
  SpeedProfilePlanner planner(model, so);
  ProfileLimits none;
  none.vmax = Eigen::VectorXd::Constant(model.dofs(), kInf);
  planner.SetLimits(none);
  EXPECT_TRUE(planner.Plan(dir).ok());
  return planner.geometry();
}

// `tune` with only the time scale free ends at the largest lambda at which
// its dense CVODE check (forward and the reversal, every output sample)
// holds the velocity limits; the experiment computes that lambda exactly from
// the path's geometry (ConstantSpeedUnder) instead of running tune for every
// case. They agree within tune's program margin (1e-4: the program keeps
// |v| <= (1 - margin) v_max) plus the difference of the two dense samplings
// (RK4 on the fine grid against CVODE at 0.5 ms: 1e-5), on LASA Angle (every
// 5th sample, as test_tune.cpp, for a solve of about a second), 70 %
// (measured: tune 0.6999935, the constant lambda 0.7).
TEST(ProfileExperiment, ConstantSpeedIsTunesTimeScale) {
  REVDMP_REQUIRE_DATA();
  PrepareOptions prep;
  std::vector<std::string> notes;
  const Demonstration full = PrepareDemonstration(testing::DataDir() + "/lasa/Angle.mat", prep, &notes);
  Demonstration demo;
  demo.dof_names = full.dof_names;
  std::vector<int> keep;
  for (int k = 0; k < full.samples(); k += 5) keep.push_back(k);
  if (keep.back() != full.samples() - 1) keep.push_back(full.samples() - 1);
  demo.t.resize(static_cast<Eigen::Index>(keep.size()));
  demo.y.resize(static_cast<Eigen::Index>(keep.size()), full.dofs());
  for (size_t i = 0; i < keep.size(); ++i) {
    demo.t(static_cast<Eigen::Index>(i)) = full.t(keep[i]);
    demo.y.row(static_cast<Eigen::Index>(i)) = full.y.row(keep[i]);
  }
  const RdmpModel model = LearnRdmp(demo, {});
  const PathGeometry fwd = Geometry(model, ProfileDirection::kForward);
  const PathGeometry bwd = Geometry(model, ProfileDirection::kBackward);
  Eigen::VectorXd vpeak, apeak;
  PathPeaks(fwd, &vpeak, &apeak);
  ProfileLimits lim;
  lim.vmax = 0.7 * vpeak;
  const double lambda = ConstantSpeedUnder(fwd, lim).lambda;
  EXPECT_NEAR(lambda, 0.7, 1e-12);  // the limits are fractions of these peaks
  EXPECT_NEAR(ConstantSpeedUnder(fwd, lim).ratio_everywhere, 1.0, 1e-12);
  // The backward path starts at rest at the goal (the profile's); tune's
  // reversal starts where its forward run is at T, a slightly different path
  // (measured here: its peak 0.14 % higher). Forward the paths are the same,
  // so tune checks the forward run only.
  EXPECT_NEAR(ConstantSpeedUnder(bwd, lim).lambda, lambda, 1e-2 * lambda);

  TuneOptions o;
  o.problem.v_max = lim.vmax;
  o.problem.free = tuning::ParseGainList("lambda");
  o.problem.reverse = false;
  o.allow_slowdown = true;
  RdmpModel tuned;
  const TuneSummary s = TuneGains(demo, {}, o, &tuned);
  ASSERT_TRUE(s.status == TuneStatus::kFeasible || s.status == TuneStatus::kFeasibleSlowed) << s.FullReport();
  const double tuned_lambda = s.final_gains[tuning::Gain::kTimeScale];
  if (getenv("REVDMP_PROFILE_VERBOSE")) std::printf("constant lambda %.9g, tune %.9g\n", lambda, tuned_lambda);
  EXPECT_LE(tuned_lambda, lambda * (1.0 + 1e-5));
  EXPECT_GE(tuned_lambda, lambda * (1.0 - 1e-4 - 1e-5));

  // With an acceleration limit the constant speed is the velocity limits' on
  // the middle 90 % here (sqrt(0.7) > 0.7), and at the gating's onset the
  // run at that speed exceeds the acceleration limit: no constant speed
  // meets it on the whole path.
  lim.amax = 0.7 * apeak;
  const ConstantSpeed c = ConstantSpeedUnder(fwd, lim);
  EXPECT_NEAR(c.lambda, 0.7, 1e-12);
  EXPECT_GT(c.ratio_everywhere, 1.0);
  EXPECT_LT(c.lambda_everywhere, c.lambda);
}

}  // namespace
}  // namespace revdmp
