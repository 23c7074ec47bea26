// The command line, run as a child process: every bad input gets a message
// naming the problem, a non-zero exit and no output file; values may start
// with a minus sign; --help works on every subcommand.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include "test_util.hpp"

namespace revdmp {
namespace {

using Result = testing::CliResult;
using testing::Exists;
using testing::RunCli;

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    Write("demo.csv", Demo());
  }
  std::string Path(const std::string& name) const { return dir_ + "/" + name; }
  void Write(const std::string& name, const std::string& text) const {
    std::ofstream(Path(name)) << text;
  }
  static std::string Demo(int n = 200) {
    std::ostringstream os;
    os << "t,shoulder,elbow\n";
    for (int k = 0; k < n; ++k) {
      const double t = 0.01 * k, u = t / (0.01 * (n - 1));
      const double s = u * u * u * (10 - 15 * u + 6 * u * u);
      os << t << "," << 0.2 + 0.5 * s << "," << -0.3 - 0.4 * s + 0.1 * std::sin(M_PI * s) << "\n";
    }
    return os.str();
  }
  // Runs a command that must fail: non-zero exit, the message contains
  // `needle`, and `output` was not created.
  void ExpectFailure(const std::string& args, const std::string& needle, const std::string& output) {
    const Result r = RunCli(args);
    EXPECT_NE(r.code, 0) << args << "\n" << r.out;
    EXPECT_NE(r.out.find(needle), std::string::npos) << "message lacks '" << needle << "':\n" << r.out;
    EXPECT_FALSE(Exists(output)) << output << " was written";
  }
  testing::ScratchDir scratch_{"revdmp_cli"};
  std::string dir_ = scratch_.path();
};

TEST_F(Cli, LearnRolloutRoundTripWithNamesAndNegativeValues) {
  Result r = RunCli("learn " + Path("demo.csv") + " -o " + Path("m.json"));
  ASSERT_EQ(r.code, 0) << r.out;
  r = RunCli("rollout " + Path("m.json") + " -o " + Path("a.csv") + " --dt 0.01 --goal -0.5,0.2 --lambda-schedule 0:1,1:-1");
  ASSERT_EQ(r.code, 0) << r.out;
  std::ifstream in(Path("a.csv"));
  std::string header;
  std::getline(in, header);
  EXPECT_EQ(header, "t,shoulder,elbow");
  r = RunCli("rollout " + Path("m.json") + " -o " + Path("b.csv") + " --goal=-0.5,0.2 --start=-0.1,0 --integrator rk4");
  EXPECT_EQ(r.code, 0) << r.out;
  r = RunCli("learn " + Path("demo.csv") + " --model dmp -o " + Path("d.json"));
  ASSERT_EQ(r.code, 0) << r.out;
  r = RunCli("rollout " + Path("d.json") + " -o " + Path("c.csv") + " --integrator euler --dt 0.001");
  EXPECT_EQ(r.code, 0) << r.out;
  r = RunCli("evaluate " + Path("m.json") + " " + Path("demo.csv"));
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("shoulder"), std::string::npos);
}

TEST_F(Cli, HelpOnEverySubcommand) {
  for (const char* sub : {"", "learn", "rollout", "evaluate", "synth", "demo"}) {
    const Result r = RunCli(std::string(sub) + " --help");
    EXPECT_EQ(r.code, 0) << sub;
    EXPECT_NE(r.out.find("Usage"), std::string::npos) << sub;
  }
}

TEST_F(Cli, BadDemonstrationsAreRefused) {
  const std::string out = Path("m.json");
  ExpectFailure("learn " + Path("missing.csv") + " -o " + out, "missing.csv", out);
  Write("nan.csv", "t,a\n0,1\n0.1,nan\n0.2,3\n0.3,4\n0.4,5\n0.5,6\n");
  ExpectFailure("learn " + Path("nan.csv") + " -o " + out, "nan.csv:3:2", out);  // file:line:column
  Write("inf.csv", "t,a\n0,1\n0.1,2\n0.2,inf\n0.3,4\n0.4,5\n0.5,6\n");
  ExpectFailure("learn " + Path("inf.csv") + " -o " + out, "inf.csv:4:2", out);
  Write("time.csv", "t,a\n0,1\n0.1,2\n0.1,3\n0.3,4\n0.4,5\n0.5,6\n");
  ExpectFailure("learn " + Path("time.csv") + " -o " + out, "increas", out);
  Write("ragged.csv", "t,a,b\n0,1,2\n0.1,2\n0.2,3,4\n");
  ExpectFailure("learn " + Path("ragged.csv") + " -o " + out, "ragged.csv:3:", out);
  Write("short.csv", "t,a\n0,1\n0.1,2\n0.2,3\n");
  ExpectFailure("learn " + Path("short.csv") + " -o " + out, "sample", out);
  Write("notime.csv", "a,b\n1,2\n2,3\n3,4\n4,5\n5,6\n6,7\n");
  ExpectFailure("learn " + Path("notime.csv") + " -o " + out, "--rate", out);
  EXPECT_EQ(RunCli("learn " + Path("notime.csv") + " --rate 125 -o " + out).code, 0);
}

TEST_F(Cli, BadModelsAndRolloutOptionsAreRefused) {
  ASSERT_EQ(RunCli("learn " + Path("demo.csv") + " -o " + Path("m.json")).code, 0);
  const std::string out = Path("out.csv");
  Write("bad.json", "{ not json");
  ExpectFailure("rollout " + Path("bad.json") + " -o " + out, "not valid JSON", out);
  // A model of another format version.
  std::ifstream in(Path("m.json"));
  std::stringstream ss;
  ss << in.rdbuf();
  std::string text = ss.str();
  const auto pos = text.find("\"version\": 1");
  ASSERT_NE(pos, std::string::npos);
  std::string v9 = text;
  v9.replace(pos, 12, "\"version\": 9");
  Write("v9.json", v9);
  ExpectFailure("rollout " + Path("v9.json") + " -o " + out, "version 9", out);
  // A model missing a field.
  std::string nobasis = text;
  nobasis.replace(nobasis.find("\"basis\""), 7, "\"basis_\"");
  Write("nobasis.json", nobasis);
  ExpectFailure("rollout " + Path("nobasis.json") + " -o " + out, "basis", out);
  ExpectFailure("rollout " + Path("m.json") + " -o " + out + " --goal 1,2,3", "--goal has 3 values", out);
  ExpectFailure("rollout " + Path("m.json") + " -o " + out + " --start nan,1", "not a finite number", out);
  ExpectFailure("rollout " + Path("m.json") + " -o " + out + " --integrator leapfrog", "leapfrog", out);
  ExpectFailure("rollout " + Path("m.json") + " -o " + out + " --lambda-schedule 0:1,0:2", "increase", out);
  ExpectFailure("rollout " + Path("m.json") + " -o " + out + " --bogus 3", "bogus", out);
  ExpectFailure("rollout " + Path("m.json") + " -o " + Path("nodir/out.csv"), "does not exist", Path("nodir/out.csv"));
  ExpectFailure("learn " + Path("demo.csv") + " -o " + Path("x.json") + " --model gp", "gp", Path("x.json"));
}

TEST_F(Cli, NumericalFailuresAreReportedWithoutOutput) {
  ASSERT_EQ(RunCli("learn " + Path("demo.csv") + " -o " + Path("m.json")).code, 0);
  const std::string out = Path("out.csv");
  // A step budget CVODE cannot meet.
  ExpectFailure("rollout " + Path("m.json") + " -o " + out + " --max-steps 3", "CV_TOO_MUCH_WORK", out);
  // A model whose forcing overflows: the right-hand side is not finite.
  std::ifstream in(Path("m.json"));
  std::stringstream ss;
  ss << in.rdbuf();
  std::string text = ss.str();
  const auto pos = text.find("\"weights_fwd\": [");
  ASSERT_NE(pos, std::string::npos);
  const auto num = text.find_first_of("-0123456789", pos + 16);
  const auto end = text.find_first_of(",\n]", num);
  text.replace(num, end - num, "1e308");
  Write("huge.json", text);
  for (const char* integ : {"cvode", "rk4"}) {
    const Result r = RunCli("rollout " + Path("huge.json") + " -o " + out + " --integrator " + integ);
    EXPECT_EQ(r.code, 3) << r.out;
    EXPECT_NE(r.out.find("not finite"), std::string::npos) << r.out;
    EXPECT_FALSE(Exists(out));
  }
}

// As many basis functions as samples and no ridge: the reversible DMP's
// normal matrix is singular to working precision (Cholesky fails). Refused
// naming it, exit 3, no model file. More basis functions than samples are
// refused before the regression.
TEST_F(Cli, SingularRegressionIsReportedWithoutOutput) {
  Write("short.csv", Demo(60));
  const std::string out = Path("m.json");
  const Result r = RunCli("learn " + Path("short.csv") + " -o " + out + " --basis 60 --ridge 0");
  EXPECT_EQ(r.code, 3) << r.out;
  EXPECT_NE(r.out.find("short.csv: least-squares normal matrix is singular; increase the regularisation (ridge)"),
            std::string::npos)
      << r.out;
  EXPECT_FALSE(Exists(out));
  ExpectFailure("learn " + Path("short.csv") + " -o " + out + " --basis 61", "60 samples are fewer than the 61 basis functions",
                out);
}

// Ipopt told that iterates beyond 1e-3 diverge stops with Diverging_Iterates:
// the optimiser's failure is named, exit 6, no tuned model file (even though
// its last point meets these loose limits).
TEST_F(Cli, DivergingOptimiserIsReportedWithoutOutput) {
  const std::string out = Path("tuned.json");
  const Result r = RunCli("tune " + Path("demo.csv") + " -o " + out +
                          " --vmax 10,10 --ipopt-option diverging_iterates_tol=1e-3");
  EXPECT_EQ(r.code, 6) << r.out;
  EXPECT_NE(r.out.find("failure: the optimiser failed (Ipopt: Diverging_Iterates)"), std::string::npos) << r.out;
  EXPECT_FALSE(Exists(out));
}

TEST_F(Cli, RobotGlitchesAreReportedAndRepairedOnRequest) {
  REVDMP_REQUIRE_DATA();
  const std::string demo = testing::DataDir() + "/robot3d/3D_sink.mat";
  const std::string out = Path("sink.json");
  // Refused by default, naming the sample and the size of the jump.
  ExpectFailure("learn " + demo + " -o " + out, "samples 74 and 75", out);
  const Result r = RunCli("learn " + demo + " -o " + out + " --glitches repair");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("re-timed the jump"), std::string::npos) << r.out;
  EXPECT_TRUE(Exists(out));
  // A robot file without dt needs a rate.
  ExpectFailure("learn " + testing::DataDir() + "/robot3d/3D_Cshape_top.mat --glitches repair -o " + Path("c.json"), "--rate",
                Path("c.json"));
}

}  // namespace
}  // namespace revdmp
