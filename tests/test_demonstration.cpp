// Tests of src/revdmp/demonstration.cpp: validation, finite differences on
// non-uniform grids, glitch detection / repair / exclusion, discontinuity
// detection and time reversal; synthetic data plus the real robot3d data.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include "revdmp/io/demo_io.hpp"
#include "revdmp/demonstration.hpp"
#include "revdmp/error.hpp"
#include "test_util.hpp"

namespace revdmp {
namespace {

/// Expects `fn` to throw InputError whose message contains every one of `parts`.
template <class Fn>
void ExpectInputError(Fn&& fn, const std::vector<std::string>& parts) {
  try {
    fn();
    ADD_FAILURE() << "no InputError thrown";
  } catch (const InputError& e) {
    const std::string msg = e.what();
    for (const auto& p : parts)
      EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' not in: " << msg;
  }
}

/// A 2-DOF demonstration: a sine and a ramp on a uniform grid of `n` samples.
Demonstration SmoothDemo(int n = 200, bool with_velocity = true) {
  Demonstration d;
  d.source = "synthetic";
  d.dof_names = {"a", "b"};
  d.t = Eigen::VectorXd::LinSpaced(n, 0.0, 2.0);
  d.y.resize(n, 2);
  d.yd.resize(with_velocity ? n : 0, with_velocity ? 2 : 0);
  for (int k = 0; k < n; ++k) {
    d.y(k, 0) = std::sin(2.0 * d.t(k));
    d.y(k, 1) = 0.5 * d.t(k);
    if (with_velocity) {
      d.yd(k, 0) = 2.0 * std::cos(2.0 * d.t(k));
      d.yd(k, 1) = 0.5;
    }
  }
  return d;
}

/// One DOF moving linearly by exactly `step` per sample (time grid uniform).
Demonstration RampDemo(int n, double step) {
  Demonstration d;
  d.source = "ramp";
  d.dof_names = {"r"};
  d.t = Eigen::VectorXd::LinSpaced(n, 0.0, n - 1.0);
  d.y = (step * d.t).eval();
  return d;
}

// ------------------------------------------------------------ validation ---

TEST(DemonstrationValidate, ValidAccepted) {
  EXPECT_NO_THROW(ValidateDemonstration(SmoothDemo()));
  EXPECT_NO_THROW(ValidateDemonstration(SmoothDemo(5, false)));
  const Demonstration d = SmoothDemo(10);
  EXPECT_EQ(d.samples(), 10);
  EXPECT_EQ(d.dofs(), 2);
  EXPECT_DOUBLE_EQ(d.duration(), 2.0);
}

TEST(DemonstrationValidate, ValidationNamesTheProblem) {
  {
    Demonstration d = SmoothDemo(2);
    ExpectInputError([&] { ValidateDemonstration(d); }, {"synthetic", "2 samples", "at least 3"});
    EXPECT_NO_THROW(ValidateDemonstration(d, 2));
  }
  {
    Demonstration d = SmoothDemo(10);
    d.t(4) = d.t(3);
    ExpectInputError([&] { ValidateDemonstration(d); },
                     {"synthetic", "not strictly increasing", "sample 5 (1-based)"});
  }
  {
    Demonstration d = SmoothDemo(10);
    d.t(7) = std::nan("");
    ExpectInputError([&] { ValidateDemonstration(d); }, {"sample 8 (1-based)", "nan"});
  }
  {
    Demonstration d = SmoothDemo(10);
    d.y(6, 1) = std::numeric_limits<double>::infinity();
    ExpectInputError([&] { ValidateDemonstration(d); },
                     {"synthetic", "DOF 2 'b'", "sample 7 (1-based)", "inf"});
  }
  {
    Demonstration d = SmoothDemo(10);
    d.yd(2, 0) = std::nan("");
    ExpectInputError([&] { ValidateDemonstration(d); },
                     {"velocity", "DOF 1 'a'", "sample 3 (1-based)"});
  }
  {
    Demonstration d = SmoothDemo(10);
    d.yd.resize(9, 2);
    d.yd.setZero();
    ExpectInputError([&] { ValidateDemonstration(d); }, {"velocities are 9 x 2"});
  }
  {
    Demonstration d = SmoothDemo(10);
    d.dof_names.pop_back();
    ExpectInputError([&] { ValidateDemonstration(d); }, {"1 DOF names for 2 DOF columns"});
  }
  {
    Demonstration d = SmoothDemo(10);
    d.y.resize(10, 0);
    d.yd.resize(0, 0);
    d.dof_names.clear();
    ExpectInputError([&] { ValidateDemonstration(d); }, {"no degrees of freedom"});
  }
  {
    Demonstration d = SmoothDemo(10);
    d.y.conservativeResize(8, 2);
    ExpectInputError([&] { ValidateDemonstration(d); }, {"10 time stamps but 8 position rows"});
  }
}

// ---------------------------------------------------- finite differences ---

// The three-point formulas are the exact derivatives of the interpolating
// parabola, so a quadratic is differentiated exactly in exact arithmetic.
// What remains is rounding: each formula combines O(|y|/h) terms that cancel
// to O(|y'|), so the relative error is about eps * |y| / (h |y'|) ~ 1e-16 *
// 1e3 here; 1e-9 relative leaves a wide margin without hiding a wrong
// coefficient (which would give O(1) errors).
TEST(DemonstrationFiniteDifference, ExactForQuadraticOnNonUniformGrid) {
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> gap(0.001, 0.05);  // spacing varies 50x
  const int n = 300;
  Eigen::VectorXd t(n);
  t(0) = -1.3;
  for (int k = 1; k < n; ++k) t(k) = t(k - 1) + gap(rng);
  Eigen::MatrixXd y(n, 2), exact(n, 2);
  for (int k = 0; k < n; ++k) {
    y(k, 0) = 3.0 - 2.0 * t(k) + 0.7 * t(k) * t(k);
    exact(k, 0) = -2.0 + 1.4 * t(k);
    y(k, 1) = -5.0 * t(k) * t(k) + 4.0;
    exact(k, 1) = -10.0 * t(k);
  }
  const Eigen::MatrixXd v = FiniteDifferenceVelocities(t, y);
  ASSERT_EQ(v.rows(), n);
  ASSERT_EQ(v.cols(), 2);
  const double scale = exact.cwiseAbs().maxCoeff();
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < 2; ++j) {
      EXPECT_NEAR(v(k, j), exact(k, j), 1e-9 * scale) << "sample " << k << " dof " << j;
    }
  }
  // Including the one-sided formulas at both ends.
  EXPECT_NEAR(v(0, 0), exact(0, 0), 1e-9 * scale);
  EXPECT_NEAR(v(n - 1, 1), exact(n - 1, 1), 1e-9 * scale);
}

TEST(DemonstrationFiniteDifference, SecondOrderConvergenceOnSine) {
  // Error on a non-uniform grid must fall ~4x when the spacing halves.
  auto max_error = [](int n) {
    Eigen::VectorXd t(n);
    for (int k = 0; k < n; ++k) {
      const double s = static_cast<double>(k) / (n - 1);
      t(k) = s + 0.2 * s * s;  // smoothly non-uniform
    }
    Eigen::MatrixXd y = t.array().sin().matrix();
    const Eigen::MatrixXd v = FiniteDifferenceVelocities(t, y);
    return (v.col(0).array() - t.array().cos()).abs().maxCoeff();
  };
  const double e1 = max_error(101), e2 = max_error(201);
  EXPECT_GT(e1 / e2, 3.5);
  EXPECT_LT(e1 / e2, 4.5);
}

TEST(DemonstrationFiniteDifference, SmallAndBadInputs) {
  Eigen::VectorXd t(2);
  t << 0.0, 0.5;
  Eigen::MatrixXd y(2, 1);
  y << 1.0, 2.0;
  const Eigen::MatrixXd v = FiniteDifferenceVelocities(t, y);
  EXPECT_DOUBLE_EQ(v(0, 0), 2.0);
  EXPECT_DOUBLE_EQ(v(1, 0), 2.0);
  EXPECT_THROW(FiniteDifferenceVelocities(t.head(1), y.topRows(1)), InputError);
  EXPECT_THROW(FiniteDifferenceVelocities(t, Eigen::MatrixXd(3, 1)), std::invalid_argument);
}

// --------------------------------------------------------------- glitches ---

TEST(DemonstrationGlitches, CleanDataHasNone) {
  EXPECT_TRUE(DetectGlitches(SmoothDemo()).empty());
  EXPECT_TRUE(DetectGlitches(RampDemo(50, 0.01)).empty());
  EXPECT_TRUE(DetectGlitches(SmoothDemo(2)).empty());  // too short to judge
}

TEST(DemonstrationGlitches, InjectedSpikeDetectedExactlyWithItsRatio) {
  // On a ramp the interpolation of the neighbours is exact and the median step
  // stays 0.01 (only two of 99 steps change), so the ratio is exactly J / 0.01.
  Demonstration d = RampDemo(100, 0.01);
  d.y(57, 0) += 0.5;  // 50 x the step
  const auto g = DetectGlitches(d);
  ASSERT_EQ(g.size(), 1u);
  EXPECT_EQ(g[0].dof, 0);
  EXPECT_EQ(g[0].dof_name, "r");
  EXPECT_EQ(g[0].sample, 57);
  EXPECT_EQ(g[0].source, "ramp");
  EXPECT_NEAR(g[0].jump, 0.5, 1e-12);
  EXPECT_NEAR(g[0].typical_step, 0.01, 1e-12);
  EXPECT_NEAR(g[0].ratio, 50.0, 1e-9);
  const std::string s = g[0].ToString();
  EXPECT_NE(s.find("ramp"), std::string::npos) << s;
  EXPECT_NE(s.find("'r'"), std::string::npos) << s;
  EXPECT_NE(s.find("sample 58 (1-based)"), std::string::npos) << s;
  EXPECT_NE(s.find("50"), std::string::npos) << s;
}

TEST(DemonstrationGlitches, ThresholdIsRespected) {
  Demonstration d = RampDemo(100, 0.01);
  d.y(30, 0) -= 0.19;                      // 19 x the step
  EXPECT_TRUE(DetectGlitches(d).empty());  // default threshold 20
  GlitchOptions lower;
  lower.ratio_threshold = 15.0;
  const auto g = DetectGlitches(d, lower);
  ASSERT_EQ(g.size(), 1u);
  EXPECT_EQ(g[0].sample, 30);
  EXPECT_NEAR(g[0].ratio, 19.0, 1e-9);
}

TEST(DemonstrationGlitches, SpikeOnSineInOneDofOnly) {
  Demonstration d = SmoothDemo(200);
  d.y(120, 0) += 1.0;  // ~80 x the sine's median step (~0.012)
  const auto g = DetectGlitches(d);
  ASSERT_EQ(g.size(), 1u);
  EXPECT_EQ(g[0].dof, 0);
  EXPECT_EQ(g[0].dof_name, "a");
  EXPECT_EQ(g[0].sample, 120);
  // The departure is the spike plus the error of the chord over the two
  // neighbours, h^2/2 |y''| <= h^2/2 * 4 ~ 2e-4.
  const double h = 2.0 / 199.0;
  EXPECT_NEAR(g[0].jump, 1.0, h * h / 2.0 * 4.0);
  EXPECT_NEAR(g[0].ratio, g[0].jump / g[0].typical_step, 1e-9);
  EXPECT_GT(g[0].ratio, 50.0);
}

TEST(DemonstrationGlitches, GenuineFastMotionIsNotFlagged) {
  // A slow ramp with a one-sample jump of 200 x the typical step that stays:
  // the neighbours of the jump disagree with each other, so it is motion (or a
  // discontinuity), not a glitch.
  Demonstration d = RampDemo(100, 0.01);
  for (int k = 50; k < 100; ++k) d.y(k, 0) += 2.0;
  EXPECT_TRUE(DetectGlitches(d).empty());
  // A fast smooth transition over a few samples (tanh).
  Demonstration e = RampDemo(200, 0.001);
  for (int k = 0; k < 200; ++k) e.y(k, 0) += std::tanh((k - 100.0) / 1.5);
  EXPECT_TRUE(DetectGlitches(e).empty());
}

TEST(DemonstrationGlitches, EndSamplesUseExtrapolation) {
  Demonstration d = RampDemo(40, 0.01);
  d.y(0, 0) += 0.4;
  d.y(39, 0) -= 0.3;
  const auto g = DetectGlitches(d);
  ASSERT_EQ(g.size(), 2u);
  EXPECT_EQ(g[0].sample, 0);
  EXPECT_NEAR(g[0].ratio, 40.0, 1e-9);
  EXPECT_EQ(g[1].sample, 39);
  EXPECT_NEAR(g[1].ratio, 30.0, 1e-9);
  const Demonstration r = RepairGlitches(d, g);
  EXPECT_NEAR(r.y(0, 0), 0.0, 1e-12);
  EXPECT_NEAR(r.y(39, 0), 0.39, 1e-12);
  EXPECT_TRUE(DetectGlitches(r).empty());
}

TEST(DemonstrationGlitches, NonUniformTimeIsInterpolatedInTime) {
  // y = t on a very irregular grid: neighbours interpolated by index would be
  // far off; interpolated in time they are exact, so nothing is flagged.
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> gap(0.001, 0.1);
  Demonstration d;
  d.source = "irregular";
  d.dof_names = {"q"};
  const int n = 300;
  d.t.resize(n);
  d.t(0) = 0.0;
  for (int k = 1; k < n; ++k) d.t(k) = d.t(k - 1) + gap(rng);
  d.y = d.t;
  EXPECT_TRUE(DetectGlitches(d).empty());
  d.y(150, 0) += 3.0;
  const auto g = DetectGlitches(d);
  ASSERT_EQ(g.size(), 1u);
  EXPECT_EQ(g[0].sample, 150);
  EXPECT_NEAR(g[0].jump, 3.0, 1e-9);
  const Demonstration r = RepairGlitches(d, g);
  EXPECT_NEAR(r.y(150, 0), d.t(150), 1e-12);
}

TEST(DemonstrationGlitches, ConstantDofUsesTheFloor) {
  Demonstration d = RampDemo(30, 0.0);  // never moves: median step 0
  EXPECT_TRUE(DetectGlitches(d).empty());
  d.y(10, 0) = 1e-3;
  const auto g = DetectGlitches(d);
  ASSERT_EQ(g.size(), 1u);
  EXPECT_EQ(g[0].sample, 10);
  EXPECT_GT(g[0].typical_step, 0.0);
  EXPECT_TRUE(std::isfinite(g[0].ratio));
}

TEST(DemonstrationGlitches, RepairRestoresPositionsAndVelocities) {
  const Demonstration clean = SmoothDemo(200);
  Demonstration d = clean;
  d.y(80, 1) += 1.0;
  d.yd(80, 1) = -40.0;
  d.y(150, 0) -= 0.7;
  const auto g = DetectGlitches(d);
  ASSERT_EQ(g.size(), 2u);
  EXPECT_EQ(g[0].sample, 80);
  EXPECT_EQ(g[0].dof, 1);
  EXPECT_EQ(g[1].sample, 150);
  EXPECT_EQ(g[1].dof, 0);
  const Demonstration r = RepairGlitches(d, g);
  EXPECT_TRUE(DetectGlitches(r).empty());
  EXPECT_NEAR(r.y(80, 1), clean.y(80, 1), 1e-12);  // DOF b is linear
  EXPECT_NEAR(r.yd(80, 1), 0.5, 1e-12);
  // The sine is restored to within the chord error h^2/2 * |y''| (|y''| <= 4).
  const double h = 2.0 / 199.0;
  EXPECT_NEAR(r.y(150, 0), clean.y(150, 0), h * h / 2.0 * 4.0);
  // Only the glitched entries change.
  Demonstration untouched = r;
  untouched.y(80, 1) = d.y(80, 1);
  untouched.yd(80, 1) = d.yd(80, 1);
  untouched.y(150, 0) = d.y(150, 0);
  untouched.yd(150, 0) = d.yd(150, 0);
  EXPECT_EQ(untouched.y, d.y);
  EXPECT_EQ(untouched.yd, d.yd);
  EXPECT_EQ(r.t, d.t);
}

TEST(DemonstrationGlitches, ExcludeDropsWholeSamples) {
  Demonstration d = SmoothDemo(100);
  d.y(20, 0) += 5.0;
  d.y(20, 1) += 5.0;  // same sample, both DOFs: dropped once
  d.y(70, 1) -= 5.0;
  const auto g = DetectGlitches(d);
  ASSERT_EQ(g.size(), 3u);
  const Demonstration e = ExcludeGlitches(d, g);
  ASSERT_EQ(e.samples(), 98);
  EXPECT_EQ(e.yd.rows(), 98);
  EXPECT_EQ(e.dof_names, d.dof_names);
  EXPECT_EQ(e.source, d.source);
  EXPECT_EQ(e.t(19), d.t(19));
  EXPECT_EQ(e.t(20), d.t(21));
  EXPECT_EQ(e.t(68), d.t(69));
  EXPECT_EQ(e.t(69), d.t(71));
  EXPECT_EQ(e.y.row(20), d.y.row(21));
  EXPECT_NO_THROW(ValidateDemonstration(e));
  EXPECT_TRUE(DetectGlitches(e).empty());
}

TEST(DemonstrationGlitches, NonFiniteDataIsAnInputError) {
  Demonstration d = SmoothDemo(50);
  d.y(10, 1) = std::nan("");
  EXPECT_THROW(DetectGlitches(d), InputError);
  EXPECT_THROW(DetectDiscontinuities(d), InputError);
}

TEST(DemonstrationGlitches, RepairRejectsGlitchOutsideTheDemonstration) {
  const Demonstration d = SmoothDemo(10);
  Glitch g;
  g.dof = 0;
  g.sample = 10;
  EXPECT_THROW(RepairGlitches(d, {g}), std::invalid_argument);
  g.sample = 0;
  g.dof = 2;
  EXPECT_THROW(ExcludeGlitches(d, {g}), std::invalid_argument);
  EXPECT_EQ(RepairGlitches(d, {}).y, d.y);
}

TEST(DemonstrationDiscontinuities, StepThatStaysIsReportedSpikeIsNot) {
  Demonstration d = RampDemo(100, 0.01);
  for (int k = 60; k < 100; ++k) d.y(k, 0) += 1.0;  // 100 x the step, stays
  const auto s = DetectDiscontinuities(d);
  ASSERT_EQ(s.size(), 1u);
  EXPECT_EQ(s[0].sample, 60);
  EXPECT_NEAR(s[0].step, 1.01, 1e-12);
  EXPECT_NEAR(s[0].ratio, 101.0, 1e-9);
  EXPECT_NE(s[0].ToString().find("between samples 60 and 61 (1-based)"), std::string::npos)
      << s[0].ToString();
  Demonstration spike = RampDemo(100, 0.01);
  spike.y(60, 0) += 1.0;
  EXPECT_TRUE(DetectDiscontinuities(spike).empty());  // two large steps in a row
  EXPECT_TRUE(DetectDiscontinuities(SmoothDemo()).empty());
}

// ---------------------------------------------------------- time reversal ---

TEST(DemonstrationTimeReversal, MirrorsTimeReversesSamplesNegatesVelocity) {
  Demonstration d;
  d.source = "src";
  d.dof_names = {"p"};
  d.t.resize(4);
  d.t << 1.0, 1.5, 2.25, 4.0;  // non-uniform, starts at 1
  d.y.resize(4, 1);
  d.y << 10, 20, 30, 40;
  d.yd.resize(4, 1);
  d.yd << 1, 2, 3, 4;
  const Demonstration r = TimeReversed(d);
  ASSERT_EQ(r.samples(), 4);
  // t'_k = t_end - t_{N-1-k} + t_0
  EXPECT_DOUBLE_EQ(r.t(0), 1.0);
  EXPECT_DOUBLE_EQ(r.t(1), 2.75);
  EXPECT_DOUBLE_EQ(r.t(2), 3.5);
  EXPECT_DOUBLE_EQ(r.t(3), 4.0);
  EXPECT_EQ(r.y(0, 0), 40);
  EXPECT_EQ(r.y(3, 0), 10);
  EXPECT_EQ(r.yd(0, 0), -4);
  EXPECT_EQ(r.yd(3, 0), -1);
  EXPECT_EQ(r.dof_names, d.dof_names);
  EXPECT_NE(r.source.find("src"), std::string::npos);
  EXPECT_NE(r.source.find("reversed"), std::string::npos);
  EXPECT_DOUBLE_EQ(r.duration(), d.duration());
}

TEST(DemonstrationTimeReversal, TwiceIsIdentityAndStartsAtZero) {
  const Demonstration d = SmoothDemo(57);
  const Demonstration r = TimeReversed(d);
  EXPECT_EQ(r.t(0), 0.0);
  EXPECT_NO_THROW(ValidateDemonstration(r));
  const Demonstration rr = TimeReversed(r);
  EXPECT_LT((rr.t - d.t).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(rr.y, d.y);
  EXPECT_EQ(rr.yd, d.yd);
  // y_rev(t') = y(T - t'): a sample of the reversed one at t' is the original at T - t'.
  for (int k = 0; k < r.samples(); ++k) {
    EXPECT_NEAR(r.y(k, 0), std::sin(2.0 * (2.0 - r.t(k))), 1e-12);
  }
  // Without velocities none are invented.
  EXPECT_EQ(TimeReversed(SmoothDemo(5, false)).yd.size(), 0);
}

// -------------------------------------------------- real robot3d glitches ---

const char* const kRobotFiles[] = {"3D_sink.mat",       "3D_Cshape_top.mat", "3D_Cshape_bottom.mat",
                                   "3D_viapoint_1.mat", "3D_viapoint_2.mat", "3D_viapoint_3.mat"};

Demonstration LoadRobot(const std::string& file, int index) {
  DemoLoadOptions options;
  options.index = index;
  options.rate_hz = 100.0;  // only used by the two Cshape files, which have no dt
  return LoadMat(revdmp::testing::DataDir() + "/robot3d/" + file, options);
}

// Findings on the real data (printed): none of the robot3d (or LASA)
// demonstrations holds a single-sample spike, even at a threshold of 5.
// What they do hold is a discontinuity early on (samples 20-100) in almost
// every demonstration: the position steps by 1-19 cm in one sample, 10-300 x
// the median step, and goes on from there (the velocity jumps too): a gap in
// the recording. DetectDiscontinuities reports those.
TEST(DemonstrationRealData, Robot3dFirstDemonstrations) {
  REVDMP_REQUIRE_DATA();
  int discontinuities = 0;
  for (const char* file : kRobotFiles) {
    const Demonstration d = LoadRobot(file, 0);
    const auto glitches = DetectGlitches(d);
    std::cout << "[robot3d glitches] " << d.source << ": " << glitches.size()
              << " single-sample glitch(es)\n";
    for (const auto& g : glitches) std::cout << "  " << g.ToString() << "\n";
    const Demonstration repaired = RepairGlitches(d, glitches);
    EXPECT_TRUE(DetectGlitches(repaired).empty()) << d.source;
    EXPECT_NO_THROW(ValidateDemonstration(repaired));
    for (const auto& s : DetectDiscontinuities(d)) {
      std::cout << "  " << s.ToString() << "\n";
      ++discontinuities;
    }
  }
  EXPECT_GT(discontinuities, 0);
}

TEST(DemonstrationRealData, KnownDiscontinuityInCshapeTop) {
  REVDMP_REQUIRE_DATA();
  const Demonstration d = LoadRobot("3D_Cshape_top.mat", 0);
  const auto s = DetectDiscontinuities(d);
  ASSERT_FALSE(s.empty());
  // x steps from -0.715 to -0.601 m between samples 40 and 41 (0-based).
  EXPECT_EQ(s[0].sample, 41);
  EXPECT_EQ(s[0].dof_name, "x");
  EXPECT_GT(s[0].ratio, 300.0);
  EXPECT_NEAR(s[0].step, 0.1136, 1e-3);
  EXPECT_TRUE(DetectGlitches(d).empty());
}

TEST(DemonstrationRealData, InjectedSpikeFoundAndRepairedInEveryRobotDemo) {
  REVDMP_REQUIRE_DATA();
  for (const char* file : kRobotFiles) {
    const int count = CountDemonstrations(revdmp::testing::DataDir() + "/robot3d/" + file);
    for (int i = 0; i < count; ++i) {
      const Demonstration clean = LoadRobot(file, i);
      Demonstration d = clean;
      const int k = d.samples() / 2 + 7, j = i % 3;
      std::vector<double> steps;
      for (int m = 0; m + 1 < d.samples(); ++m)
        steps.push_back(std::abs(d.y(m + 1, j) - d.y(m, j)));
      std::nth_element(steps.begin(), steps.begin() + steps.size() / 2, steps.end());
      const double med = steps[steps.size() / 2];
      // Large against the DOF's median step and against the local motion.
      const double spread = std::abs(d.y(k + 1, j) - d.y(k - 1, j));
      d.y(k, j) += std::max(100.0 * med, 20.0 * spread);
      const auto g = DetectGlitches(d);
      ASSERT_EQ(g.size(), 1u) << clean.source;
      EXPECT_EQ(g[0].sample, k) << clean.source;
      EXPECT_EQ(g[0].dof, j) << clean.source;
      EXPECT_GT(g[0].ratio, 90.0) << clean.source;
      const Demonstration r = RepairGlitches(d, g);
      EXPECT_TRUE(DetectGlitches(r).empty()) << clean.source;
      EXPECT_NEAR(r.y(k, j), clean.y(k, j), 5.0 * med + spread) << clean.source;
    }
  }
}

}  // namespace
}  // namespace revdmp

#include "revdmp/learning.hpp"

namespace revdmp {
namespace {

TEST(SmoothedDerivative, ExactForQuadraticsOnNonUniformGrids) {
  const int K = 60;
  Eigen::VectorXd t(K);
  Eigen::MatrixXd y(K, 1);
  for (int k = 0; k < K; ++k) {
    t(k) = 0.01 * k + 0.003 * std::sin(1.7 * k);  // non-uniform, increasing
    y(k, 0) = 2.0 - 3.0 * t(k) + 5.0 * t(k) * t(k);
  }
  const Eigen::MatrixXd d = SmoothedDerivative(t, y, 4);
  for (int k = 0; k < K; ++k) EXPECT_NEAR(d(k, 0), -3.0 + 10.0 * t(k), 1e-9) << k;  // round-off of the 3x3 solve
}

TEST(SmoothedDerivative, ReducesNoise) {
  // White noise sigma on positions: three-point differences give velocity
  // noise ~ sigma / (sqrt 2 dt); a quadratic fit over 2h+1 samples reduces it
  // by about (2h+1)^1.5 / sqrt(12) ~ 10x for h = 6.
  const int K = 2000;
  const double dt = 0.008, sigma = 1e-3;
  Eigen::VectorXd t(K);
  Eigen::MatrixXd y(K, 1);
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n(0.0, sigma);
  for (int k = 0; k < K; ++k) {
    t(k) = dt * k;
    y(k, 0) = std::sin(t(k)) + n(rng);
  }
  auto rms = [&](const Eigen::MatrixXd& d) {
    double s = 0.0;
    for (int k = 10; k < K - 10; ++k) s += std::pow(d(k, 0) - std::cos(t(k)), 2);
    return std::sqrt(s / (K - 20));
  };
  const double e0 = rms(SmoothedDerivative(t, y, 0)), e6 = rms(SmoothedDerivative(t, y, 6));
  EXPECT_LT(e6, e0 / 5.0) << e0 << " " << e6;
}

}  // namespace
}  // namespace revdmp
