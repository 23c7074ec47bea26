// `revdmp sweep --slurm` without a scheduler (experiments/revdmp/experiments/slurm.hpp):
// --dry-run writes batch scripts that, run as Slurm runs them (bash with
// SLURM_ARRAY_TASK_ID set, tasks concurrently, then the merge script), give
// the local run's result set byte for byte; on a part-way directory only the
// missing shards are planned; bad requests are refused before anything is
// written. The scheduler itself is exercised by scripts/test_slurm.sh.
#include <gtest/gtest.h>
#include <dirent.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "revdmp/experiments/slurm.hpp"
#include "test_util.hpp"

namespace revdmp {
namespace {

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<std::string> List(const std::string& dir) {
  std::vector<std::string> v;
  if (DIR* d = opendir(dir.c_str())) {
    while (dirent* e = readdir(d)) {
      const std::string n = e->d_name;
      if (n != "." && n != "..") v.push_back(n);
    }
    closedir(d);
  }
  return v;
}

// Files below dir (relative path -> contents), without provenance.json (run
// times, host, job ids) and slurm/ (scripts and logs a local run lacks).
std::map<std::string, std::string> Results(const std::string& dir, const std::string& rel = "") {
  std::map<std::string, std::string> t;
  for (const auto& n : List(dir + (rel.empty() ? "" : "/" + rel))) {
    const std::string r = rel.empty() ? n : rel + "/" + n;
    if (r == "provenance.json" || r == "slurm") continue;
    struct stat st {};
    stat((dir + "/" + r).c_str(), &st);
    if (S_ISDIR(st.st_mode)) {
      for (auto& [k, v] : Results(dir, r)) t[k] = v;
    } else {
      t[r] = ReadAll(dir + "/" + r);
    }
  }
  return t;
}

int Shell(const std::string& cmd) {
  const int s = std::system(cmd.c_str());
  return WIFEXITED(s) ? WEXITSTATUS(s) : -1;
}

class SlurmSweep : public ::testing::Test {
 protected:
  void SetUp() override {
    config_ = dir_ + "/grid.toml";
    // 12 points of a small accuracy experiment.
    std::ofstream(config_) << "[experiment]\nkind = \"accuracy\"\nmodels = [\"rdmp_two\"]\ntrajectories = 0\n"
                           << "[data]\npaths = [\"" << testing::SourcePath("data/pick_place.csv") << "\"]\n"
                           << "[sweep]\n\"rdmp.basis_count\" = [10, 20, 30, 40]\n"
                           << "\"rdmp.gating_m\" = [2.0, 3.0, 4.0]\n";
  }
  testing::ScratchDir scratch_{"revdmp_slurm"};
  std::string dir_ = scratch_.path(), config_;
};

TEST_F(SlurmSweep, DryRunScriptsRunAsSlurmWouldEqualTheLocalRun) {
  const auto local = testing::RunCli("sweep " + config_ + " --out " + dir_ + "/local --jobs 2");
  ASSERT_EQ(local.code, 0) << local.out;
  const std::string out = dir_ + "/s";
  const auto dry = testing::RunCli("sweep " + config_ + " --out " + out + " --slurm 3 --dry-run --slurm-option=--time=5");
  ASSERT_EQ(dry.code, 0) << dry.out;
  EXPECT_NE(dry.out.find("would submit array tasks 0-2 of 3 and the merge job"), std::string::npos) << dry.out;
  const std::string shard = ReadAll(out + "/slurm/shard.sh"), submit = ReadAll(out + "/slurm/submit.sh");
  EXPECT_NE(shard.find("--resume --slurm-task --shard \"${SLURM_ARRAY_TASK_ID}/3\""), std::string::npos) << shard;
  // The user's option after revdmp's (so it wins), the dependency before the merge script.
  EXPECT_NE(submit.find("'--open-mode=append' '--time=5' '--array=0-2' '" + out + "/slurm/shard.sh'"), std::string::npos) << submit;
  EXPECT_NE(submit.find("--dependency=afterok:${array%%;*} '" + out + "/slurm/merge.sh'"), std::string::npos) << submit;
  EXPECT_EQ(Shell("bash -n '" + out + "/slurm/submit.sh'"), 0);
  // Before the merge nothing is merged; the tasks run concurrently into one directory.
  std::string tasks;
  for (int i = 0; i < 3; ++i)
    tasks += "SLURM_ARRAY_TASK_ID=" + std::to_string(i) + " SLURM_ARRAY_JOB_ID=7 SLURM_JOB_ID=" + std::to_string(10 + i) +
             " bash '" + out + "/slurm/shard.sh' > '" + out + "/slurm/shard-" + std::to_string(i) + ".log' 2>&1 & ";
  ASSERT_EQ(Shell("(" + tasks + "wait)"), 0);
  EXPECT_EQ(List(out + "/points").size(), 12u);
  EXPECT_FALSE(testing::Exists(out + "/sweep.csv"));
  ASSERT_EQ(Shell("SLURM_JOB_ID=13 bash '" + out + "/slurm/merge.sh' > '" + out + "/slurm/merge.log' 2>&1"), 0)
      << ReadAll(out + "/slurm/merge.log");
  EXPECT_EQ(Results(out), Results(dir_ + "/local"));
  const std::string prov = ReadAll(out + "/provenance.json");
  EXPECT_NE(prov.find("\"array_task_id\": \"2\""), std::string::npos) << prov;
  EXPECT_NE(prov.find("\"job_id\": \"13\""), std::string::npos) << prov;

  // Part-way: shard 1's points removed -> only task 1 is planned; complete -> nothing.
  Shell("rm -f '" + out + "/sweep.csv' '" + out + "/points/p000001.csv' '" + out + "/points/p000007.csv'");
  const auto again = testing::RunCli("sweep " + config_ + " --out " + out + " --slurm 3 --dry-run");
  ASSERT_EQ(again.code, 0) << again.out;
  EXPECT_NE(again.out.find("10 of 12 points done; would submit array tasks 1 of 3"), std::string::npos) << again.out;
  EXPECT_NE(ReadAll(out + "/slurm/submit.sh").find("'--array=1'"), std::string::npos);
  ASSERT_EQ(Shell("SLURM_ARRAY_TASK_ID=1 bash '" + out + "/slurm/shard.sh' >/dev/null 2>&1 && bash '" + out +
                  "/slurm/merge.sh' >/dev/null 2>&1"),
            0);
  EXPECT_EQ(Results(out), Results(dir_ + "/local"));
  const auto done = testing::RunCli("sweep " + config_ + " --out " + out + " --slurm 3 --dry-run");
  EXPECT_NE(done.out.find("is complete (12 points, sweep.csv present): nothing to submit"), std::string::npos) << done.out;
}

TEST_F(SlurmSweep, MergeRefusesAnIncompleteDirectory) {
  const std::string out = dir_ + "/s";
  ASSERT_EQ(testing::RunCli("sweep " + config_ + " --out " + out + " --slurm 2 --dry-run").code, 0);
  ASSERT_EQ(Shell("SLURM_ARRAY_TASK_ID=0 bash '" + out + "/slurm/shard.sh' >/dev/null 2>&1"), 0);
  const auto merge = testing::RunCli("sweep " + config_ + " --out " + out + " --slurm-merge");
  EXPECT_NE(merge.code, 0);
  EXPECT_NE(merge.out.find("6 of 12 points are missing"), std::string::npos) << merge.out;
  EXPECT_FALSE(testing::Exists(out + "/sweep.csv"));
  EXPECT_FALSE(testing::Exists(out + "/provenance.json"));
}

TEST_F(SlurmSweep, BadRequestsAreRefusedBeforeAnythingIsWritten) {
  const std::string out = dir_ + "/s";
  struct Case {
    std::string args, message;
  };
  const std::vector<Case> cases = {
      {"--slurm 0", "the number of array tasks must be >= 1"},
      {"--slurm -2", "the number of array tasks must be >= 1"},
      {"--slurm 13", "more array tasks than the sweep's 12 points"},
      {"--slurm 2 --shard 0/2", "drop --resume and --shard"},
      {"--wait", "need --slurm N"},
      {"--slurm 2 --slurm-option=--array=0-1%1", "revdmp sets --array itself"},
      {"--slurm 2 --slurm-option=-d", "revdmp sets -d itself"},
      {"--slurm 2 --jobs 4", "use --slurm-option=--cpus-per-task=K"},
  };
  for (const auto& c : cases) {
    const auto r = testing::RunCli("sweep " + config_ + " --out " + out + " " + c.args);
    EXPECT_NE(r.code, 0) << c.args;
    EXPECT_NE(r.out.find(c.message), std::string::npos) << c.args << ": " << r.out;
    EXPECT_FALSE(testing::Exists(out)) << c.args;
  }
  // No sbatch on PATH (without --dry-run).
  const std::string cmd = "env PATH=/nonexistent " + std::string(REVDMP_CLI_PATH) + " sweep " + config_ + " --out " + out +
                          " --slurm 2 > '" + dir_ + "/nosbatch.log' 2>&1";
  EXPECT_NE(Shell(cmd), 0);
  EXPECT_NE(ReadAll(dir_ + "/nosbatch.log").find("no sbatch on PATH"), std::string::npos) << ReadAll(dir_ + "/nosbatch.log");
  EXPECT_FALSE(testing::Exists(out));
  // status of something that is not a sweep.
  const auto st = testing::RunCli("sweep status " + dir_);
  EXPECT_NE(st.code, 0);
  EXPECT_NE(st.out.find("is not a sweep directory"), std::string::npos) << st.out;
}

TEST(SlurmPath, FindOnPathFollowsPath) {
  EXPECT_EQ(FindOnPath("sh").empty(), false);
  EXPECT_EQ(FindOnPath("revdmp-no-such-program"), "");
  EXPECT_EQ(FindOnPath("/bin/sh"), "/bin/sh");
}

}  // namespace
}  // namespace revdmp
