// Accuracy on the real demonstrations in ../shared/data (REVDMP_DATA_DIR):
// every LASA shape and every robot3d file (first demonstration), both
// models, both integrators.
#include <gtest/gtest.h>

#include <cstdio>

#include "revdmp/workflow/metrics.hpp"
#include "revdmp/workflow/prepare.hpp"
#include "revdmp/dmp.hpp"
#include "revdmp/rdmp.hpp"
#include "test_util.hpp"

namespace revdmp {
namespace {

const char* kLasaShapes[] = {"Angle", "BendedLine", "CShape", "DoubleBendedLine", "GShape", "JShape", "JShape_2",
                             "Khamesh", "LShape", "Leaf_1", "Leaf_2", "Line", "Multi_Models_1", "Multi_Models_2",
                             "Multi_Models_3", "Multi_Models_4", "NShape", "PShape", "RShape", "Saeghe", "Sharpc",
                             "Sine", "Snake", "Spoon", "Sshape", "Trapezoid", "WShape", "Worm", "Zshape", "heee"};
const char* kRobotFiles[] = {"3D_Cshape_bottom", "3D_Cshape_top", "3D_sink", "3D_viapoint_1", "3D_viapoint_2", "3D_viapoint_3"};

RolloutOptions Cvode() { return RolloutOptions{}; }  // BDF, rtol 1e-8 (the default)
RolloutOptions Rk4() {
  RolloutOptions o;
  o.integrator = IntegratorKind::kRk4;
  o.step = 0.001;
  return o;
}

struct Worst {
  double rmse = 0.0, max = 0.0;
  std::string where;
  void Add(const std::vector<DofErrors>& errs, const std::string& what) {
    for (const auto& e : errs) {
      if (e.rmse_pct() > rmse) { rmse = e.rmse_pct(); where = what + " " + e.name; }
      max = std::max(max, e.max_pct());
    }
  }
};

// Bounds of the issue: RMSE <= 0.2 % and max <= 1 % of each DOF's range.
constexpr double kLasaRmsePct = 0.2;
constexpr double kLasaMaxPct = 1.0;

TEST(RealData, LasaEveryShapeBothModelsBothIntegrators) {
  REVDMP_REQUIRE_DATA();
  Worst rdmp, dmp;
  for (const char* shape : kLasaShapes) {
    const std::string path = testing::DataDir() + "/lasa/" + shape + ".mat";
    std::vector<std::string> notes;
    const Demonstration demo = PrepareDemonstration(path, PrepareOptions{}, &notes);
    const RdmpModel rm = LearnRdmp(demo, {});
    const DmpModel dm = LearnDmp(demo, {});
    RdmpSystem rs(rm);
    DmpSystem ds(dm);
    for (const auto& [name, opt] : {std::pair<const char*, RolloutOptions>{"cvode", Cvode()}, {"rk4", Rk4()}}) {
      const auto re = ReproductionErrors(rs, demo, opt);
      const auto de = ReproductionErrors(ds, demo, opt);
      rdmp.Add(re, std::string(shape) + " " + name);
      dmp.Add(de, std::string(shape) + " " + name);
      for (const auto& e : re) {
        EXPECT_LE(e.rmse_pct(), kLasaRmsePct) << "rdmp " << shape << " " << name << " " << e.name;
        EXPECT_LE(e.max_pct(), kLasaMaxPct) << "rdmp " << shape << " " << name << " " << e.name;
      }
      for (const auto& e : de) {
        EXPECT_LE(e.rmse_pct(), kLasaRmsePct) << "dmp " << shape << " " << name << " " << e.name;
        EXPECT_LE(e.max_pct(), kLasaMaxPct) << "dmp " << shape << " " << name << " " << e.name;
      }
    }
  }
  std::printf("LASA worst: rdmp RMSE %.4f%% (%s), max %.4f%%; dmp RMSE %.4f%% (%s), max %.4f%%\n", rdmp.rmse,
              rdmp.where.c_str(), rdmp.max, dmp.rmse, dmp.where.c_str(), dmp.max);
}

// Bound of the issue for the robot recordings: RMSE <= 2 % of each DOF's range.
constexpr double kRobotRmsePct = 2.0;

TEST(RealData, Robot3dEveryFileBothModelsBothIntegrators) {
  REVDMP_REQUIRE_DATA();
  Worst rdmp, dmp;
  for (const char* file : kRobotFiles) {
    const std::string path = testing::DataDir() + "/robot3d/" + file + ".mat";
    PrepareOptions prep;
    prep.load.rate_hz = 100.0;  // only used by the two Cshape files, which have no dt
    prep.glitches = GlitchPolicy::kRepair;
    std::vector<std::string> notes;
    const Demonstration demo = PrepareDemonstration(path, prep, &notes);
    const RdmpModel rm = LearnRdmp(demo, {});
    const DmpModel dm = LearnDmp(demo, {});
    RdmpSystem rs(rm);
    DmpSystem ds(dm);
    for (const auto& [name, opt] : {std::pair<const char*, RolloutOptions>{"cvode", Cvode()}, {"rk4", Rk4()}}) {
      const auto re = ReproductionErrors(rs, demo, opt);
      const auto de = ReproductionErrors(ds, demo, opt);
      rdmp.Add(re, std::string(file) + " " + name);
      dmp.Add(de, std::string(file) + " " + name);
      for (const auto& e : re) EXPECT_LE(e.rmse_pct(), kRobotRmsePct) << "rdmp " << file << " " << name << " " << e.name;
      for (const auto& e : de) EXPECT_LE(e.rmse_pct(), kRobotRmsePct) << "dmp " << file << " " << name << " " << e.name;
    }
  }
  std::printf("robot3d worst: rdmp RMSE %.4f%% (%s), max %.4f%%; dmp RMSE %.4f%% (%s), max %.4f%%\n", rdmp.rmse,
              rdmp.where.c_str(), rdmp.max, dmp.rmse, dmp.where.c_str(), dmp.max);
}

// After T the classic DMP must settle at the goal as the critically damped
// spring-damper it then is: with the forcing off (forcing_ends_at_T, the
// default), y(t) - g = (e + (v + w e) s) exp(-w s), s = t - T, w =
// alpha_y / (2 tau), e and v the offset and velocity at T. Checked against that
// analytic solution on every LASA shape for 2 T after T, and the overshoot
// after T stays small. The printed (3) keeps pushing after T with the last
// kernel's weight (LASA Sine: tens of % of the range), shown as well so this
// test can tell the two apart.
TEST(RealData, DmpSettlesAtTheGoalAfterTheDemonstration) {
  REVDMP_REQUIRE_DATA();
  // CVODE at rtol 1e-8 on a solution of size ~range: 1e-6 of the range leaves
  // two orders of magnitude for error accumulation over 3 T.
  constexpr double kAnalyticTolerance = 1e-6;
  // Overshoot after T. LASA demonstrations arrive at the goal still moving
  // (Sharpc: 4.8 ranges per T), so the spring overshoots as physics says: for
  // an offset |e| <= kLasaMaxPct and an arrival speed v_d, the solution above
  // peaks at most |e| + (|v| + w |e|) / (w e_Euler); the rollout's speed at T
  // may differ from the demonstration's by its own velocity error, for which
  // kVelocitySlack allows 20 %.
  constexpr double kVelocitySlack = 1.2;
  double worst_after = 0.0, worst_printed = 0.0, worst_margin = 0.0;
  std::string where;
  for (const char* shape : kLasaShapes) {
    const std::string path = testing::DataDir() + "/lasa/" + shape + ".mat";
    std::vector<std::string> notes;
    const Demonstration demo = PrepareDemonstration(path, PrepareOptions{}, &notes);
    for (const bool ends : {true, false}) {
      DmpOptions o;
      o.forcing_ends_at_T = ends;
      const DmpModel m = LearnDmp(demo, o);
      DmpSystem sys(m);
      RolloutOptions ro;
      ro.dt = 0.01;
      ro.duration = 3.0 * m.duration;
      const Trajectory tr = Rollout(sys, ro);
      const double T = m.duration, w = m.options.alpha_y / (2.0 * T);
      Eigen::Index kT = 0;
      while (kT + 1 < tr.t.size() && tr.t(kT) < T) ++kT;
      for (int j = 0; j < m.dofs(); ++j) {
        const double g = m.amplitude[static_cast<size_t>(j)].g, range = m.amplitude[static_cast<size_t>(j)].range;
        const double e = tr.y(kT, j) - g, v = tr.state(kT, 1 + m.dofs() + j) / T;
        const Eigen::Index K = demo.samples();
        const double v_demo = (demo.y(K - 1, j) - demo.y(K - 2, j)) / (demo.t(K - 1) - demo.t(K - 2));
        const double e_bound = kLasaMaxPct / 100.0 * range;
        const double bound_pct =
            100.0 * (e_bound + (kVelocitySlack * std::abs(v_demo) + w * e_bound) / (w * std::exp(1.0))) / range;
        double after = 0.0;
        for (Eigen::Index k = kT; k < tr.t.size(); ++k) {
          const double dev = tr.y(k, j) - g;
          after = std::max(after, std::abs(dev) / range * 100.0);
          if (ends) {
            const double s = tr.t(k) - tr.t(kT);
            ASSERT_NEAR(dev, (e + (v + w * e) * s) * std::exp(-w * s), kAnalyticTolerance * range)
                << shape << " DOF " << j << " t = " << tr.t(k);
          }
        }
        if (ends) {
          EXPECT_LT(after, bound_pct) << shape << " DOF " << j;
          worst_margin = std::max(worst_margin, after / bound_pct);
          EXPECT_LT(std::abs(tr.y(tr.t.size() - 1, j) - g), 1e-3 * range) << shape << " DOF " << j;
          if (after > worst_after) { worst_after = after; where = std::string(shape) + " DOF " + std::to_string(j); }
        } else {
          worst_printed = std::max(worst_printed, after);
        }
      }
    }
  }
  std::printf("DMP after T, max |y - g| / range: %.3g %% (%s; at most %.2f of its bound) with the forcing off; %.3g %% "
              "with (3) after T\n", worst_after, where.c_str(), worst_margin, worst_printed);
  EXPECT_GT(worst_printed, 5.0 * worst_after) << "the printed forcing after T no longer overshoots: revisit this test";
}

}  // namespace
}  // namespace revdmp
