// Sweeps (src/app/sweep.hpp): a sweep killed part-way with SIGKILL and
// resumed yields exactly the full set of points; shards merged equal the
// unsharded run byte for byte; resuming refuses another config; merging
// refuses an incomplete set; --shard is checked.
#include <gtest/gtest.h>
#include <dirent.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <thread>

#include "app/sweep.hpp"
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

int CountPoints(const std::string& dir) {
  int n = 0;
  for (const auto& f : List(dir + "/points")) n += f.size() == 11 && f[0] == 'p';
  return n;
}

// Starts the CLI with `args` (stdout/stderr to `log`); returns the pid.
pid_t Spawn(const std::vector<std::string>& args, const std::string& log) {
  const pid_t pid = fork();
  if (pid == 0) {
    FILE* f = std::freopen(log.c_str(), "w", stdout);
    (void)f;
    dup2(fileno(stdout), STDERR_FILENO);
    std::vector<char*> argv;
    argv.push_back(const_cast<char*>(REVDMP_CLI_PATH));
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(REVDMP_CLI_PATH, argv.data());
    _exit(127);
  }
  return pid;
}

int Wait(pid_t pid) {
  int status = 0;
  waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

int RunCli(const std::vector<std::string>& args, const std::string& log) { return Wait(Spawn(args, log)); }

class Sweep : public ::testing::Test {
 protected:
  void SetUp() override {
    char tmpl[] = "/tmp/revdmp_sweep_XXXXXX";
    dir_ = mkdtemp(tmpl);
    // 24 points of a small accuracy experiment (about 30-80 ms each).
    config_ = Path("grid.toml");
    std::ofstream(config_) << "[experiment]\nkind = \"accuracy\"\nmodels = [\"rdmp_two\", \"sd\"]\ntrajectories = 0\n"
                           << "[data]\npaths = [\"" << testing::SourcePath("data/pick_place.csv") << "\"]\n"
                           << "[sweep]\n\"rdmp.basis_count\" = { from = 10, to = 40, step = 10 }\n"
                           << "\"sd.stiffness\" = [50, 100, 200]\n"
                           << "\"rdmp.gating_m\" = [2.0, 3.0]\n";
  }
  void TearDown() override { std::system(("rm -rf '" + dir_ + "'").c_str()); }
  std::string Path(const std::string& n) const { return dir_ + "/" + n; }
  std::string dir_, config_;
  static constexpr int kPoints = 4 * 3 * 2;
};

TEST_F(Sweep, KilledAndResumedGivesExactlyTheFullSet) {
  ASSERT_EQ(RunCli({"sweep", config_, "--out", Path("full"), "--jobs", "2"}, Path("full.log")), 0) << ReadAll(Path("full.log"));
  ASSERT_EQ(CountPoints(Path("full")), kPoints);
  const std::string full = ReadAll(Path("full") + "/sweep.csv");
  // The header and one row per model and direction per point.
  EXPECT_EQ(std::count(full.begin(), full.end(), '\n'), 1 + 4 * kPoints);

  const pid_t pid = Spawn({"sweep", config_, "--out", Path("killed"), "--jobs", "2"}, Path("killed.log"));
  const auto t0 = std::chrono::steady_clock::now();
  while (CountPoints(Path("killed")) < 3 && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(60))
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status)) << "the sweep ended before it could be killed; make its points slower";
  const int at_kill = CountPoints(Path("killed"));
  EXPECT_GE(at_kill, 3);
  EXPECT_LT(at_kill, kPoints);
  EXPECT_FALSE(std::ifstream(Path("killed") + "/sweep.csv").good());

  // Without --resume the directory is refused.
  EXPECT_EQ(RunCli({"sweep", config_, "--out", Path("killed")}, Path("refused.log")), 2);
  EXPECT_NE(ReadAll(Path("refused.log")).find("--resume"), std::string::npos) << ReadAll(Path("refused.log"));

  ASSERT_EQ(RunCli({"sweep", config_, "--out", Path("killed"), "--jobs", "2", "--resume"}, Path("resume.log")), 0)
      << ReadAll(Path("resume.log"));
  EXPECT_EQ(CountPoints(Path("killed")), kPoints);
  EXPECT_EQ(ReadAll(Path("killed") + "/sweep.csv"), full);
  for (const auto& f : List(Path("killed") + "/points")) EXPECT_EQ(f[0], 'p') << "left over: " << f;
  EXPECT_NE(ReadAll(Path("resume.log")).find(std::to_string(at_kill) + " resumed"), std::string::npos)
      << ReadAll(Path("resume.log"));

  // Resuming with another config is refused.
  std::ofstream(Path("grid.toml"), std::ios::app) << "\"rdmp.epsilon\" = [0.01, 0.02]\n";
  EXPECT_EQ(RunCli({"sweep", config_, "--out", Path("killed"), "--resume"}, Path("other.log")), 2);
  EXPECT_NE(ReadAll(Path("other.log")).find("another config"), std::string::npos) << ReadAll(Path("other.log"));
}

TEST_F(Sweep, ShardsMergedEqualTheUnshardedRun) {
  SweepOptions o;
  o.config = config_;
  o.jobs = 2;
  ::testing::internal::CaptureStdout();
  o.out = Path("all");
  ASSERT_EQ(RunSweepCommand(o), 0);
  for (int i = 0; i < 3; ++i) {
    o.out = Path("shard" + std::to_string(i));
    o.shard_index = i;
    o.shard_count = 3;
    ASSERT_EQ(RunSweepCommand(o), 0);
  }
  // Merging two of the three shards is incomplete.
  try {
    MergeSweepCommand({Path("shard0"), Path("shard2")}, Path("partial"));
    ADD_FAILURE() << "merge of an incomplete set succeeded";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("8 of 24 points are missing (p000001, p000004"), std::string::npos) << e.what();
  }
  // A shard given twice (overlap) is deduplicated.
  ASSERT_EQ(MergeSweepCommand({Path("shard0"), Path("shard1"), Path("shard2"), Path("shard1")}, Path("merged")), 0);
  ::testing::internal::GetCapturedStdout();
  EXPECT_EQ(CountPoints(Path("shard1")), kPoints / 3);
  EXPECT_FALSE(std::ifstream(Path("shard1") + "/sweep.csv").good());
  EXPECT_EQ(ReadAll(Path("merged") + "/sweep.csv"), ReadAll(Path("all") + "/sweep.csv"));
  EXPECT_EQ(ReadAll(Path("merged") + "/config.toml"), ReadAll(Path("all") + "/config.toml"));
}

TEST(SweepFlags, ShardIsChecked) {
  int i = -1, n = -1;
  ParseShard("2/5", &i, &n);
  EXPECT_EQ(i, 2);
  EXPECT_EQ(n, 5);
  for (const char* bad : {"5/5", "1", "-1/3", "a/3", "1/0", "/3", "1/"}) {
    try {
      ParseShard(bad, &i, &n);
      ADD_FAILURE() << bad;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("--shard"), std::string::npos);
    }
  }
  EXPECT_EQ(SweepPointId(7), "p000007");
}

}  // namespace
}  // namespace revdmp
