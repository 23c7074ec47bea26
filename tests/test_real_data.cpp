// Accuracy on the real demonstrations in ../shared/data (REVDMP_DATA_DIR):
// every LASA shape and every robot3d file (first demonstration), both
// models, both integrators.
#include <gtest/gtest.h>

#include <cstdio>

#include "app/metrics.hpp"
#include "app/prepare.hpp"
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

}  // namespace
}  // namespace revdmp
