// Experiment configs and drivers (experiments/revdmp/experiments/experiment*.hpp, contact_sim.hpp):
// bad configs are rejected naming the key; every driver runs on a small
// config and its headline properties hold; a re-run gives the same bytes;
// the results directory holds the resolved config and the provenance.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>

#include "revdmp/experiments/contact_sim.hpp"
#include "revdmp/experiments/experiment.hpp"
#include "revdmp/experiments/experiment_config.hpp"
#include "revdmp/error.hpp"
#include "test_util.hpp"

namespace revdmp {
namespace {

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

bool Exists(const std::string& p) {
  struct stat st {};
  return stat(p.c_str(), &st) == 0;
}

// The InputError message of parsing `text`, or "" if it parsed.
std::string ParseError(const std::string& text) {
  try {
    ParseExperimentConfig(text, "test.toml", ".");
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

// Column `col` of the rows of a CSV whose first columns match `match`.
std::vector<std::map<std::string, std::string>> ReadCsv(const std::string& path) {
  std::ifstream in(path);
  std::string line;
  std::vector<std::string> header;
  std::vector<std::map<std::string, std::string>> rows;
  auto split = [](const std::string& s) {
    std::vector<std::string> v;
    std::string cell;
    bool q = false;
    for (char c : s) {
      if (c == '"') q = !q;
      else if (c == ',' && !q) { v.push_back(cell); cell.clear(); }
      else cell += c;
    }
    v.push_back(cell);
    return v;
  };
  if (std::getline(in, line)) header = split(line);
  while (std::getline(in, line)) {
    const auto cells = split(line);
    std::map<std::string, std::string> r;
    for (size_t i = 0; i < header.size() && i < cells.size(); ++i) r[header[i]] = cells[i];
    rows.push_back(r);
  }
  return rows;
}

double D(const std::map<std::string, std::string>& row, const std::string& key) {
  auto it = row.find(key);
  if (it == row.end()) ADD_FAILURE() << "no column " << key;
  return it == row.end() ? NAN : std::strtod(it->second.c_str(), nullptr);
}

const std::map<std::string, std::string>* Find(const std::vector<std::map<std::string, std::string>>& rows,
                                               std::initializer_list<std::pair<std::string, std::string>> match) {
  for (const auto& r : rows) {
    bool ok = true;
    for (const auto& [k, v] : match) ok &= r.count(k) && r.at(k) == v;
    if (ok) return &r;
  }
  return nullptr;
}

class Experiment : public ::testing::Test {
 protected:
  std::string Path(const std::string& n) const { return dir_ + "/" + n; }
  // The profile kind plans for one model: experiment.models set.
  std::string ProfileConfig(const std::string& extra, const std::string& models = "[\"rdmp_two\"]") {
    const std::string path = Config("profile", "[profile]\n" + extra + (extra.find("intervals") == std::string::npos ? "intervals = 300\n" : ""));
    std::string text = ReadAll(path);
    text.replace(text.find("trajectories = 1\n"), 17, "trajectories = 1\nmodels = " + models + "\n");
    std::ofstream(path) << text;
    return path;
  }
  // A profile config for one model on the first `demos` demonstrations of a
  // LASA file (REVDMP_DATA_DIR), with these [profile] lines.
  std::string LasaProfileConfig(const std::string& name, const std::string& file, int demos,
                                const std::string& profile) {
    const std::string path = Path(name + ".toml");
    std::ofstream(path) << "[experiment]\nkind = \"profile\"\nmodels = [\"rdmp_two\"]\n"
                        << "[data]\npaths = [\"" << testing::DataDir() << "/lasa\"]\nfiles = [\"" << file << "\"]\n"
                        << "max_demos_per_file = " << demos << "\n[profile]\n" << profile;
    return path;
  }
  // A small config on the shipped synthetic data.
  std::string Config(const std::string& kind, const std::string& extra = "", const std::string& files = "\"pick_place\"") {
    std::ostringstream os;
    os << "[experiment]\nkind = \"" << kind << "\"\ntrajectories = 1\n"
       << "[data]\npaths = [\"" << testing::SourcePath("data") << "\"]\nfiles = [" << files << "]\n"
       << "[rollout]\nsamples = 200\n"
       << extra;
    const std::string path = Path(kind + ".toml");
    std::ofstream(path) << os.str();
    return path;
  }
  // Runs a config into DIR/<name>; returns the directory.
  std::string Run(const std::string& config, const std::string& name, int jobs = 2) {
    const std::string out = Path(name);
    ::testing::internal::CaptureStdout();
    RunExperimentCommand(config, out, jobs, {}, "test");
    ::testing::internal::GetCapturedStdout();
    return out;
  }
  testing::ScratchDir scratch_{"revdmp_exp"};
  std::string dir_ = scratch_.path();
};

// ---- configs ----

TEST(ExperimentConfig, UnknownKeyIsRejectedWithItsName) {
  const std::string e = ParseError("[rdmp]\nbasis_cout = 10\n");
  EXPECT_NE(e.find("unknown key 'rdmp.basis_cout'"), std::string::npos) << e;
  EXPECT_NE(e.find("test.toml:2"), std::string::npos) << e;  // the line
  EXPECT_NE(e.find("basis_count"), std::string::npos) << e;   // the valid keys are listed
  const std::string s = ParseError("[rdmpp]\nbasis_count = 10\n");
  EXPECT_NE(s.find("unknown section [rdmpp]"), std::string::npos) << s;
  const std::string top = ParseError("seed = 3\n");
  EXPECT_NE(top.find("unknown key 'seed'"), std::string::npos) << top;
}

TEST(ExperimentConfig, WrongTypesAndValuesAreRejectedWithTheKey) {
  std::string e = ParseError("[rdmp]\nbasis_count = \"ten\"\n");
  EXPECT_NE(e.find("key 'rdmp.basis_count' must be an integer, got a string"), std::string::npos) << e;
  e = ParseError("[rdmp]\nbasis_count = 10.5\n");
  EXPECT_NE(e.find("'rdmp.basis_count' must be an integer"), std::string::npos) << e;
  e = ParseError("[rollout]\nintegrator = \"rk5\"\n");
  EXPECT_NE(e.find("'rollout.integrator': unknown value 'rk5' (valid: cvode, rk4, euler)"), std::string::npos) << e;
  e = ParseError("[experiment]\nmodels = [\"dmp\", 3]\n");
  EXPECT_NE(e.find("'experiment.models' must be a list of strings; element 2"), std::string::npos) << e;
  e = ParseError("[rdmp]\nspeed_scales_forcing = 1\n");
  EXPECT_NE(e.find("'rdmp.speed_scales_forcing' must be a boolean"), std::string::npos) << e;
  e = ParseError("[rdmp\n");
  EXPECT_NE(e.find("TOML syntax error"), std::string::npos) << e;
  // An int is accepted for a float key.
  EXPECT_EQ(ParseError("[rollout]\nrtol = 1\n"), "");
}

TEST(ExperimentConfig, BadSweepsAreRejectedWithTheKey) {
  std::string e = ParseError("[sweep]\n\"rdmp.basis_count\" = { from = 10, to = 5, step = 1 }\n");
  EXPECT_NE(e.find("sweep 'rdmp.basis_count': empty range"), std::string::npos) << e;
  e = ParseError("[sweep]\n\"rdmp.basis_count\" = []\n");
  EXPECT_NE(e.find("sweep 'rdmp.basis_count': empty list"), std::string::npos) << e;
  e = ParseError("[sweep]\n\"rollout.rtol\" = { from = 1e-8, to = 1e-6, num = 0 }\n");
  EXPECT_NE(e.find("sweep 'rollout.rtol': empty range"), std::string::npos) << e;
  e = ParseError("[sweep]\n\"rdmp.basis_cout\" = [1, 2]\n");
  EXPECT_NE(e.find("unknown sweep key 'rdmp.basis_cout'"), std::string::npos) << e;
  e = ParseError("[sweep]\n\"rdmp.basis_count\" = [10, \"x\"]\n");
  EXPECT_NE(e.find("sweep value 2 of 'rdmp.basis_count' must be an integer"), std::string::npos) << e;
  e = ParseError("[sweep]\n\"rollout.integrator\" = [\"rk4\", \"rk5\"]\n");
  EXPECT_NE(e.find("'rollout.integrator': unknown value 'rk5'"), std::string::npos) << e;
  e = ParseError("[sweep]\n\"experiment.kind\" = [\"accuracy\"]\n");
  EXPECT_NE(e.find("cannot be swept"), std::string::npos) << e;
  e = ParseError("[sweep]\n\"rdmp.basis_count\" = { from = 1, to = 5, stride = 1 }\n");
  EXPECT_NE(e.find("unknown range key 'stride'"), std::string::npos) << e;
}

TEST(ExperimentConfig, SweepRangesExpandAndTheResolvedConfigRoundTrips) {
  const ExperimentConfig c = ParseExperimentConfig(
      "[experiment]\nkind = \"accuracy\"\n[sweep]\n\"rdmp.basis_count\" = { from = 10, to = 40, step = 10 }\n"
      "\"rollout.rtol\" = { from = 1e-10, to = 1e-6, num = 3, scale = \"log\" }\n"
      "rdmp.lde_form = [\"normalised\", \"printed\"]\n",
      "s.toml", ".");
  ASSERT_EQ(c.sweep.size(), 3u);
  EXPECT_EQ(c.PointCount(), 4u * 3u * 2u);
  EXPECT_EQ(c.sweep[0].key, "rdmp.basis_count");
  EXPECT_EQ(std::get<long long>(c.sweep[0].values[3]), 40);
  EXPECT_DOUBLE_EQ(std::get<double>(c.sweep[2].values[1]), 1e-8);
  // Last axis fastest.
  const ParamSet p5 = c.PointParams(5);
  EXPECT_EQ(p5.Int("rdmp.basis_count"), 10);
  EXPECT_EQ(p5.Str("rdmp.lde_form"), "printed");
  EXPECT_DOUBLE_EQ(p5.Float("rollout.rtol"), 1e-6);
  EXPECT_EQ(c.params.Str("experiment.name"), "s");
  const ExperimentConfig again = ParseExperimentConfig(c.ResolvedToml(), "again.toml", ".");
  EXPECT_EQ(again.ResolvedToml(), c.ResolvedToml());
}

// ---- drivers ----

TEST_F(Experiment, AccuracyRunsEveryModelAndTheNaiveReversalDiverges) {
  const std::string out = Run(Config("accuracy"), "acc");
  const auto rows = ReadCsv(out + "/metrics/summary.csv");
  const auto* two_f = Find(rows, {{"model", "rdmp_two"}, {"direction", "forward"}});
  const auto* two_b = Find(rows, {{"model", "rdmp_two"}, {"direction", "backward"}});
  const auto* naive = Find(rows, {{"model", "dmp_naive"}, {"direction", "backward"}});
  const auto* sd = Find(rows, {{"model", "sd"}, {"direction", "forward"}});
  ASSERT_TRUE(two_f && two_b && naive && sd);
  EXPECT_LT(D(*two_f, "rmse_pct_max"), 1.0);
  EXPECT_LT(D(*two_b, "rmse_pct_max"), 1.0);
  EXPECT_LT(D(*sd, "rmse_pct_max"), 1.0);
  EXPECT_GT(D(*naive, "rmse_pct_max"), 100.0);  // negated time: shown, not hidden
  EXPECT_TRUE(Exists(out + "/metrics/accuracy.csv"));
  EXPECT_TRUE(Exists(out + "/trajectories/accuracy_0.csv"));
  EXPECT_FALSE(Exists(out + ".tmp-" + std::to_string(getpid())));
  // Resolved config and provenance.
  const std::string cfg = ReadAll(out + "/config.toml");
  EXPECT_NE(cfg.find("[rdmp]\nbasis_count = 0\n"), std::string::npos);
  const std::string prov = ReadAll(out + "/provenance.json");
  for (const char* k : {"\"commit\"", "\"dirty\"", "\"compiler\"", "\"sundials\"", "\"eigen\"", "\"seed\"", "\"date_utc\""})
    EXPECT_NE(prov.find(k), std::string::npos) << k;
  // The commit is the source tree's (also when ccache's base_dir makes
  // __FILE__ relative), whenever the tree is a git checkout.
  std::string head;
  if (FILE* g = popen(("git -C '" + testing::SourcePath("") + "' rev-parse HEAD 2>/dev/null").c_str(), "r")) {
    char buf[128];
    while (fgets(buf, sizeof buf, g)) head += buf;
    pclose(g);
  }
  while (!head.empty() && (head.back() == '\n' || head.back() == '\r')) head.pop_back();
  if (!head.empty()) {
    EXPECT_NE(prov.find("\"commit\": \"" + head + "\""), std::string::npos) << prov;
  }
}

TEST_F(Experiment, ReversibilityRetracesForRdmpAndNotForThePair) {
  const std::string out = Run(Config("reversibility", "[reversibility]\nfractions = [0.5, 1.0]\n"), "rev");
  const auto rows = ReadCsv(out + "/metrics/summary.csv");
  const auto* two = Find(rows, {{"model", "rdmp_two"}, {"fraction", "0.5"}});
  const auto* pair = Find(rows, {{"model", "dmp_pair"}, {"fraction", "0.5"}});
  ASSERT_TRUE(two && pair);
  EXPECT_LT(D(*two, "retrace_pct_max"), 2.0);
  EXPECT_LT(D(*two, "back_to_start_pct_max"), 2.0);
  // The second primitive replays the whole way back, scaled, from half way:
  // it does not retrace the path it came along.
  EXPECT_GT(D(*pair, "retrace_pct_max"), 5.0 * D(*two, "retrace_pct_max"));
}

TEST_F(Experiment, GeneralisationReachesNewGoals) {
  const std::string out = Run(Config("generalisation", "[generalisation]\nring_radii = [0.1]\nring_points = 4\n"), "gen");
  const auto rows = ReadCsv(out + "/metrics/summary.csv");
  for (const char* m : {"rdmp_two", "sd"}) {
    const auto* r = Find(rows, {{"model", m}, {"goal_kind", "ring"}});
    ASSERT_TRUE(r) << m;
    EXPECT_LT(D(*r, "end_pct_max"), 1.0) << m;
    EXPECT_LT(D(*r, "deviation_pct_max"), 10.0) << m;
  }
  EXPECT_EQ(ReadCsv(out + "/metrics/generalisation.csv").size(), 4u * (4 + 2));
}

TEST_F(Experiment, PerturbationAndSpeedDriversRun) {
  const std::string pout = Run(Config("perturbation"), "pert");
  const auto prow = ReadCsv(pout + "/metrics/summary.csv");
  const auto* sd = Find(prow, {{"model", "sd"}, {"phase", "forward"}});
  ASSERT_TRUE(sd);
  EXPECT_NEAR(D(*sd, "peak_deviation_pct_max"), 10.0, 0.5);  // the push itself
  EXPECT_LT(D(*sd, "recovery_T_max"), 0.5);
  const std::string sout = Run(Config("speed", "[speed]\nstep = 0.004\n"), "speed");
  const auto srow = ReadCsv(sout + "/metrics/summary.csv");
  const auto* two = Find(srow, {{"model", "rdmp_two"}});
  ASSERT_TRUE(two);
  EXPECT_EQ(D(*two, "halt_drift_pct_max"), 0.0);  // lambda = 0 halts exactly
  EXPECT_LT(D(*two, "invariance_max_pct_max"), 1.0);
}

TEST_F(Experiment, RecoveryBacksOffFasterThanThePair) {
  const std::string cfg = Config("recovery",
                                 "[recovery]\ntrials = 12\njam_probability = 0.5\n",
                                 "\"insertion_125hz\"");
  // models default to all; dmp alone is skipped with a note.
  const std::string out = Run(cfg, "rec");
  const auto rows = ReadCsv(out + "/metrics/summary.csv");
  const auto* two = Find(rows, {{"model", "rdmp_two"}});
  const auto* pair = Find(rows, {{"model", "dmp_pair"}});
  ASSERT_TRUE(two && pair);
  EXPECT_GE(D(*two, "success_rate"), 0.5);
  EXPECT_LT(D(*two, "time_s_median"), D(*pair, "time_s_median"));
  EXPECT_NE(ReadAll(out + "/notes.txt").find("dmp skipped"), std::string::npos);
}

TEST_F(Experiment, FiguresMatchTheClosedFormEscapeTime) {
  const std::string out = Run(Config("figures"), "fig");
  const auto rows = ReadCsv(out + "/metrics/escape.csv");
  const auto* r = Find(rows, {{"variant", "lde"}, {"direction", "forward"}, {"y_start", "0.5"}});
  ASSERT_TRUE(r);
  EXPECT_EQ(r->at("status"), "escape detected");
  EXPECT_NEAR(D(*r, "t_escape_closed_form"), 0.25 * std::log(9.0), 1e-5);  // FORMULATION: 1/4 ln 9
  EXPECT_NEAR(D(*r, "t_end_or_failure"), D(*r, "t_escape_closed_form"), 0.05);
  for (const auto& row : rows)
    if (row.at("variant") == "slde") {
      EXPECT_EQ(row.at("status"), "ok");
    }
  EXPECT_EQ(ReadCsv(out + "/metrics/lde_field.csv").size(), 401u);
}

TEST_F(Experiment, ReRunningAConfigGivesIdenticalBytes) {
  const std::string cfg = Config("reversibility", "[reversibility]\nfractions = [0.5]\n", "\"pick_place\", \"insertion_125hz\"");
  const std::string a = Run(cfg, "a", 2), b = Run(cfg, "b", 1);
  for (const char* f : {"config.toml", "notes.txt", "metrics/reversibility.csv", "metrics/summary.csv",
                        "trajectories/reversibility_0.csv"}) {
    const std::string x = ReadAll(a + "/" + f), y = ReadAll(b + "/" + f);
    EXPECT_FALSE(x.empty()) << f;
    EXPECT_EQ(x, y) << f;
  }
  // Running into an existing directory replaces it as a whole.
  Run(cfg, "a", 2);
  EXPECT_EQ(ReadAll(a + "/metrics/summary.csv"), ReadAll(b + "/metrics/summary.csv"));
}

TEST_F(Experiment, BadValuesAreRejectedNamingTheKey) {
  auto error_of = [&](const std::string& extra, const std::string& kind = "accuracy") {
    try {
      Run(Config(kind, extra), "bad");
    } catch (const InputError& e) {
      ::testing::internal::GetCapturedStdout();
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(error_of("[rdmp]\nepsilon = 2.0\n").find("[rdmp]: epsilon = 2: must be in (0, 1)"), std::string::npos);
  EXPECT_NE(error_of("[sd]\nstiffness = -1.0\n").find("[sd]: stiffness"), std::string::npos);
  EXPECT_NE(error_of("[reversibility]\nfractions = [0.5, 1.5]\n", "reversibility").find("reversibility.fractions"),
            std::string::npos);
  EXPECT_FALSE(Exists(Path("bad")));
}

// The profile kind (profile_experiment.cpp) on pick_place: every case
// optimal; the profile never slower than the constant lambda (feasible for
// the same limits); velocity limits only with lambda free: the saving does
// not depend on the level (u scales with vmax^2); the cap and the
// acceleration limits only slow; CVODE's execution within the limits up to
// the planner's geometry (an RK4 path: measured up to 4e-5 on real data);
// the files it writes.
TEST_F(Experiment, ProfileSavesTimeWithinTheLimits) {
  const std::string out = Run(ProfileConfig("levels = [0.9, 0.5]\nfigure_level = 0.5\n"), "prof");
  const auto rows = ReadCsv(out + "/metrics/profile.csv");
  ASSERT_EQ(rows.size(), 2u * 2 * 2 * 2);  // limit sets x levels x directions x caps
  std::map<std::string, double> saved;
  for (const auto& r : rows) {
    EXPECT_EQ(r.at("status"), "optimal");
    EXPECT_GT(D(r, "saved_pct"), 0.0) << r.at("limits") << " " << r.at("level");
    EXPECT_LE(D(r, "max_violation"), 1.0 + 1e-6);
    if (r.at("max_speed") == "1") {
      EXPECT_LE(D(r, "peak_lambda"), 1.0 + 1e-12);
    }
    saved[r.at("limits") + r.at("level") + r.at("direction") + r.at("max_speed")] = D(r, "saved_pct");
  }
  for (const std::string dir : {"forward", "backward"}) {
    EXPECT_NEAR(saved["velocity0.9" + dir + "inf"], saved["velocity0.5" + dir + "inf"], 0.05) << dir;
    for (const char* s : {"velocity", "velocity+acceleration"})
      for (const char* l : {"0.9", "0.5"}) {
        const std::string k = std::string(s) + l + dir;
        EXPECT_LE(saved[k + "1"], saved[k + "inf"] + 1e-9) << k;
      }
    EXPECT_LE(saved["velocity+acceleration0.5" + dir + "inf"], saved["velocity0.5" + dir + "inf"] + 1e-9) << dir;
  }
  // The executed profiles are verified (profile_verify.hpp): within the
  // issue's 1e-6 at every one of 16 samples per grid interval.
  const auto checks = ReadCsv(out + "/metrics/profile_check.csv");
  ASSERT_EQ(checks.size(), 2u);
  for (const auto& c : checks) {
    EXPECT_EQ(c.at("status"), "ok");
    EXPECT_LE(D(c, "velocity_ratio"), 1.0 + 1e-6);
    EXPECT_LE(D(c, "acceleration_ratio"), 1.0 + 1e-6);
    EXPECT_GT(std::max(D(c, "velocity_ratio"), D(c, "acceleration_ratio")), 0.999);  // a limit is reached
    EXPECT_EQ(D(c, "samples"), 16.0 * D(c, "intervals") + 1.0);
  }
  EXPECT_EQ(ReadCsv(out + "/metrics/profile_timing.csv").size(), rows.size());
  const auto* fwd = Find(checks, {{"direction", "forward"}});
  ASSERT_NE(fwd, nullptr);
  EXPECT_EQ(static_cast<double>(ReadCsv(out + "/trajectories/profile_0.csv").size()), 2.0 * D(*fwd, "intervals") + 1.0);
  EXPECT_EQ(ReadCsv(out + "/metrics/summary.csv").size(), 2u * 2 * 2 * 2);
  // Every file but the plan times is reproduced byte for byte.
  const std::string again = Run(ProfileConfig("levels = [0.9, 0.5]\nfigure_level = 0.5\n"), "prof2", 1);
  for (const char* f : {"metrics/profile.csv", "metrics/profile_check.csv", "metrics/summary.csv", "trajectories/profile_0.csv"})
    EXPECT_EQ(ReadAll(out + "/" + f), ReadAll(again + "/" + f)) << f;
}

// On the real data 9 of the profile experiment's 590 CVODE executions
// exceeded a limit by more than the 1e-6 before the verification
// (docs/profile.md "Verified plans"); JShape #3 forward was one (2.2e-6:
// the planner's interpolated check geometry misses it at n = 1000). Now the
// experiment verifies every executed plan and refines the grid: every
// execution within 1e-6, and the case that exceeded says so (first_worst,
// refinements >= 1).
TEST_F(Experiment, ProfileVerificationRefinesTheRealDataCasesThatExceeded) {
  REVDMP_REQUIRE_DATA();
  const std::string cfg = LasaProfileConfig("profile_real", "JShape", 4,
                                            "levels = [0.7]\nintervals = 1000\ncheck_subdivisions = 16\n"
                                            "check_geometry = \"interpolated\"\nfigure_demo = \"JShape.mat#3\"\n"
                                            "figure_level = 0.7\n");
  const std::string out = Run(cfg, "prof_real");
  const auto checks = ReadCsv(out + "/metrics/profile_check.csv");
  ASSERT_EQ(checks.size(), 8u);  // 4 demonstrations x 2 directions
  for (const auto& c : checks) {
    EXPECT_EQ(c.at("status"), "ok") << c.at("demo");
    EXPECT_LE(D(c, "velocity_ratio"), 1.0 + 1e-6) << c.at("demo") << " " << c.at("direction");
    EXPECT_LE(D(c, "acceleration_ratio"), 1.0 + 1e-6) << c.at("demo") << " " << c.at("direction");
  }
  const auto* j3 = Find(checks, {{"demo", "lasa/JShape.mat#3"}, {"direction", "forward"}});
  ASSERT_NE(j3, nullptr);
  EXPECT_GE(D(*j3, "refinements"), 1.0);
  EXPECT_GT(D(*j3, "first_worst"), 1.0 + 1e-6);  // measured 1.0000022 on n = 1000
  EXPECT_EQ(D(*j3, "intervals"), 1000.0 * std::pow(2.0, D(*j3, "refinements")));
  for (const auto& r : ReadCsv(out + "/metrics/profile.csv")) EXPECT_EQ(r.at("status"), "optimal") << r.at("demo");
}

TEST_F(Experiment, ProfileJerkCasesAreWithinEveryLimitAndNoFasterThanWithoutTheJerkLimit) {
  // profile.jerk_demos: the jerk-limited plan (PlanJerkProfile, Ipopt) of the
  // selected demonstrations, both directions, against the acceleration-only
  // plan of the same grid (the other demonstration plans on the second
  // thread meanwhile). A jerk-limited profile meets the
  // velocity and acceleration limits, so it is no faster than their optimum
  // on the same grid, up to the grid's discretisation (the transcription
  // constrains knots and midpoints; the reachability plan its grid points:
  // measured gaps of the two methods <= 0.7 % at n = 100).
  REVDMP_REQUIRE_DATA();
  constexpr double kGridGap = 0.01;
  const std::string cfg = LasaProfileConfig("profile_jerk", "Angle", 2,
                                            "levels = [0.7]\nintervals = 200\ncvode_check = false\nfigure_level = 0.7\n"
                                            "jerk_demos = [\"Angle.mat#1\", \"no_such_demo\"]\njerk_intervals = 100\n"
                                            "jerk_fraction = 0.3\n");
  const std::string out = Run(cfg, "prof_jerk");
  const auto rows = ReadCsv(out + "/metrics/profile_jerk.csv");
  ASSERT_EQ(rows.size(), 2u);  // one demonstration matched, two directions
  for (const auto& r : rows) {
    EXPECT_EQ(r.at("demo"), "lasa/Angle.mat#1");
    EXPECT_EQ(r.at("status"), "optimal") << r.at("direction");
    EXPECT_EQ(r.at("intervals"), "100");
    for (const char* k : {"velocity_ratio", "acceleration_ratio", "jerk_ratio"}) EXPECT_LE(D(r, k), 1.0 + 1e-6) << k;
    EXPECT_GE(D(r, "t_jerk_s"), D(r, "t_accel_s") * (1.0 - kGridGap)) << r.at("direction");
    EXPECT_NEAR(D(r, "added_pct"), 100.0 * (D(r, "t_jerk_s") / D(r, "t_accel_s") - 1.0), 1e-3);
  }
  EXPECT_NE(ReadAll(out + "/notes.txt").find("no demonstration matches profile.jerk_demos entry 'no_such_demo'"),
            std::string::npos);
}

TEST_F(Experiment, ProfileBadValuesAreRejectedNamingTheKey) {
  auto error_of = [&](const std::string& extra, const std::string& models = "[\"rdmp_two\"]") {
    try {
      Run(ProfileConfig(extra, models), "bad");
    } catch (const InputError& e) {
      ::testing::internal::GetCapturedStdout();
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(error_of("levels = [0.7, 1.5]\n").find("profile.levels: 1.5 is not in (0, 1]"), std::string::npos);
  EXPECT_NE(error_of("levels = []\n").find("profile.levels is empty"), std::string::npos);
  EXPECT_NE(error_of("figure_level = 0.3\n").find("profile.figure_level = 0.3 is not one of profile.levels"),
            std::string::npos);
  EXPECT_NE(error_of("check_subdivisions = 0\n").find("profile.check_subdivisions = 0"), std::string::npos);
  EXPECT_NE(error_of("intervals = 1\n").find("profile.intervals = 1"), std::string::npos);
  EXPECT_NE(error_of("check_geometry = \"exact\"\n").find("profile.check_geometry"), std::string::npos);
  EXPECT_NE(error_of("jerk_fraction = 0\n").find("profile.jerk_fraction = 0"), std::string::npos);
  EXPECT_NE(error_of("jerk_intervals = 1\n").find("profile.jerk_intervals = 1"), std::string::npos);
  EXPECT_NE(error_of("", "[\"sd\"]").find("experiment.models: 'sd'"), std::string::npos);
  EXPECT_NE(error_of("", "[\"rdmp_two\", \"rdmp_single\"]").find("plans for one model"), std::string::npos);
  EXPECT_FALSE(Exists(Path("bad")));
}

TEST_F(Experiment, CliReportsConfigErrorsWithExitCode2) {
  const std::string cfg = Path("bad.toml");
  std::ofstream(cfg) << "[rollout]\nintegrator = 3\n";
  const std::string cmd = std::string(REVDMP_CLI_PATH) + " experiment " + cfg + " --out " + Path("o") + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  ASSERT_TRUE(p);
  std::string out;
  char buf[1024];
  size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  const int status = pclose(p);
  EXPECT_EQ(WEXITSTATUS(status), 2) << out;
  EXPECT_NE(out.find("'rollout.integrator' must be a string"), std::string::npos) << out;
  EXPECT_FALSE(Exists(Path("o")));
}

TEST(ContactSim, CounterUniformIsUniformAndForceModelBehaves) {
  double sum = 0.0;
  int below = 0;
  for (int i = 0; i < 20000; ++i) {
    const double u = CounterUniform(7, static_cast<std::uint64_t>(i), 3, 1);
    sum += u;
    below += u < 0.3;
  }
  EXPECT_NEAR(sum / 20000, 0.5, 0.01);
  EXPECT_NEAR(below / 20000.0, 0.3, 0.015);
  // A straight vertical hole at x = 0: 1 mm clearance, 5000 N/m.
  Demonstration d;
  d.dof_names = {"x", "z"};
  d.t = Eigen::VectorXd::LinSpaced(101, 0.0, 1.0);
  d.y.resize(101, 2);
  for (int k = 0; k <= 100; ++k) d.y.row(k) << 0.0, 0.1 - 0.001 * k;  // z from 0.1 to 0.0
  d.source = "vertical";
  ContactOptions o;
  o.z_dof = 1;
  o.depth = 0.02;
  InsertionContact hole(d, o, Eigen::Vector2d(0.0005, 0.0));
  EXPECT_EQ(hole.Force(Eigen::Vector2d(0.0, 0.03)), 0.0);
  EXPECT_EQ(hole.Force(Eigen::Vector2d(0.0, 0.019)), 0.0);  // entered (0.5 mm off, clearance 1 mm)
  EXPECT_TRUE(hole.inside());
  EXPECT_NEAR(hole.Force(Eigen::Vector2d(0.0025, 0.015)), 5000 * 0.001, 1e-9);  // 1 mm into the wall
  hole.SetJam(0.012);
  EXPECT_NEAR(hole.Force(Eigen::Vector2d(0.0005, 0.010)), 5000 * 0.002, 1e-9);
  EXPECT_EQ(hole.Force(Eigen::Vector2d(0.0005, 0.03)), 0.0);  // out again
  EXPECT_NEAR(hole.Force(Eigen::Vector2d(0.003, 0.019)), 5000 * 0.001, 1e-9);  // on the rim
  EXPECT_FALSE(hole.inside());
}

TEST(ExperimentConfig, NonAsciiOnlyInsideStringsAndComments) {
  // Accepted inside comments and strings (paths with umlauts), refused
  // elsewhere (a TOML syntax error, and undefined behaviour in toml++ 3.3).
  const ExperimentConfig c = ParseExperimentConfig(
      "# \xC3\x9C" "bung \xEF\xBB\xBE\n[experiment]\nname = \"\xC3\x9C" "bung\"\n[data]\npaths = ['/home/j\xC3\xBCrgen']\n",
      "u.toml", ".");
  EXPECT_EQ(c.params.Str("experiment.name"), "\xC3\x9C" "bung");
  for (const char* bad : {"[experiment]\n\xC3\xA4name = \"x\"\n", "[experiment]\nname\xEF\xBB\xBE = \"x\"\n",
                          "[experiment]\nname = \"\"\"a\\\n \xC3\xA4\"\"\"\n",
                          // a bare value, which toml++ scans through the quotes
                          "[experiment]\nname = 0a'''\xD2\x94'''\n", "[data]\npaths = [1, 0'''\xC3\xA4''']\n"}) {
    try {
      ParseExperimentConfig(bad, "bad.toml", ".");
      ADD_FAILURE() << "accepted: " << bad;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("non-ASCII"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("bad.toml:"), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace revdmp
