// Sweeps (experiments/revdmp/experiments/sweep.hpp): a sweep killed part-way with SIGKILL and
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
#include <functional>
#include <map>
#include <pwd.h>
#include <random>
#include <cstdio>
#include <iostream>
#include <fstream>
#include <sstream>
#include <thread>

#include "revdmp/experiments/sweep.hpp"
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

pid_t Spawn(const std::vector<std::string>& args, const std::string& log,
            const std::vector<std::pair<std::string, std::string>>& env = {}) {
  return testing::SpawnCli(args, log, env);
}

int Wait(pid_t pid) {
  int status = 0;
  waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

int RunCli(const std::vector<std::string>& args, const std::string& log,
           const std::vector<std::pair<std::string, std::string>>& env = {}) {
  return Wait(Spawn(args, log, env));
}

// Every file below `dir` (relative path -> contents), directories as "<dir>".
std::map<std::string, std::string> Tree(const std::string& dir, const std::string& rel = "") {
  std::map<std::string, std::string> t;
  for (const auto& n : List(dir + (rel.empty() ? "" : "/" + rel))) {
    const std::string r = rel.empty() ? n : rel + "/" + n;
    struct stat st {};
    stat((dir + "/" + r).c_str(), &st);
    if (S_ISDIR(st.st_mode)) {
      t[r] = "<dir>";
      for (auto& [k, v] : Tree(dir, r)) t[k] = v;
    } else {
      t[r] = ReadAll(dir + "/" + r);
    }
  }
  return t;
}

// The result set of a sweep directory: everything but provenance.json (which
// holds the run time and the resume counts).
std::map<std::string, std::string> Results(const std::string& dir) {
  auto t = Tree(dir);
  t.erase("provenance.json");
  return t;
}

class Sweep : public ::testing::Test {
 protected:
  void SetUp() override {
    // 24 points of a small accuracy experiment (about 30-80 ms each).
    config_ = Path("grid.toml");
    std::ofstream(config_) << "[experiment]\nkind = \"accuracy\"\nmodels = [\"rdmp_two\", \"sd\"]\ntrajectories = 0\n"
                           << "[data]\npaths = [\"" << testing::SourcePath("data/pick_place.csv") << "\"]\n"
                           << "[sweep]\n\"rdmp.basis_count\" = { from = 10, to = 40, step = 10 }\n"
                           << "\"sd.stiffness\" = [50, 100, 200]\n"
                           << "\"rdmp.gating_m\" = [2.0, 3.0]\n";
  }
  std::string Path(const std::string& n) const { return dir_ + "/" + n; }
  void MakeRo(const std::string& d) const {
    mkdir(d.c_str(), 0755);
    chmod(d.c_str(), 0555);
  }
  testing::ScratchDir scratch_{"revdmp_sweep"};
  std::string dir_ = scratch_.path(), config_;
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

// SIGKILL at 20 random moments (seeded), each time resuming the same
// directory: start-up, manifest, points in flight, merge; before them, two
// kills right after a point is written (part-way states whatever the load). The final result set
// is exactly that of an uninterrupted run: the same files, byte for byte, and
// nothing else (no temporary file, no duplicate, no missing point).
TEST_F(Sweep, KilledAtRandomMomentsManyTimesResumesToExactlyTheFullSet) {
  const auto f0 = std::chrono::steady_clock::now();
  ASSERT_EQ(RunCli({"sweep", config_, "--out", Path("full"), "--jobs", "2"}, Path("full.log")), 0) << ReadAll(Path("full.log"));
  const double full_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - f0).count();
  const auto full = Results(Path("full"));
  ASSERT_EQ(CountPoints(Path("full")), kPoints);

  // A resume of a complete directory: start-up and merge only.
  const auto n0 = std::chrono::steady_clock::now();
  ASSERT_EQ(RunCli({"sweep", config_, "--out", Path("full"), "--jobs", "2", "--resume"}, Path("noop.log")), 0)
      << ReadAll(Path("noop.log"));
  const double noop_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - n0).count();
  ASSERT_EQ(Results(Path("full")), full) << "a resume of a complete sweep changed its results";

  std::mt19937 rng(20190704);
  // Kill at a uniformly random moment within 90 % of the run's expected
  // time: start-up and merge plus the points still to do (from the two runs
  // above), so the kills fall over the whole sweep and, once every point is
  // done, into the start-up and the merge, however fast the points are.
  std::uniform_real_distribution<double> unit(0.0, 0.9);
  const std::string out = Path("killed");
  int killed = 0, finished = 0, before_any = 0, mid = 0, after_all = 0, last = 0;
  // One resumed run, killed once `wait` returns; checks what it left.
  auto run = [&](int rep, const std::function<void()>& wait) {
    const pid_t pid = Spawn({"sweep", config_, "--out", out, "--jobs", "2", "--resume"}, Path("run.log"));
    wait();
    kill(pid, SIGKILL);
    int status = 0;
    waitpid(pid, &status, 0);
    if (WIFSIGNALED(status)) {
      ++killed;
    } else {
      ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "run " << rep << ":\n" << ReadAll(Path("run.log"));
      ++finished;
    }
    const int now = CountPoints(out);
    EXPECT_GE(now, last) << "run " << rep << " lost points";  // nothing once written disappears
    last = now;
    if (now == 0) ++before_any;
    else if (now < kPoints) ++mid;
    else ++after_all;
    // Every point file present is complete and correct.
    for (const auto& f : List(out + "/points")) {
      if (f[0] != 'p') continue;
      EXPECT_EQ(ReadAll(out + "/points/" + f), full.at("points/" + f)) << "run " << rep << ": " << f;
    }
  };
  // Two kills right after a new point is written, so that part-way states are
  // covered however the machine's load stretches the random schedule below.
  for (int rep = 0; rep < 2; ++rep) {
    run(rep, [&] {
      const auto t0 = std::chrono::steady_clock::now();
      while (CountPoints(out) <= last && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(60))
        std::this_thread::sleep_for(std::chrono::microseconds(500));
    });
  }
  // The expected time follows the load: shortened after a run that finished
  // before its kill, lengthened back after a kill.
  double scale = 1.0;
  for (int rep = 2; rep < 22; ++rep) {
    const double remaining = static_cast<double>(kPoints - last) / kPoints;
    const double expected_ms = scale * (noop_ms + remaining * std::max(0.0, full_ms - noop_ms));
    const int finished_before = finished;
    run(rep, [&] { std::this_thread::sleep_for(std::chrono::microseconds(static_cast<long>(1000.0 * expected_ms * unit(rng)))); });
    scale = finished > finished_before ? 0.7 * scale : std::min(1.0, 1.2 * scale);
  }
  std::cout << "[          ] 22 runs: " << killed << " killed by SIGKILL, " << finished << " finished first; after them "
            << before_any << " with no point, " << mid << " part-way, " << after_all << " with every point\n";
  EXPECT_GE(killed, 12);
  EXPECT_GE(mid, 2) << "the kills did not fall inside the sweep";
  ASSERT_EQ(RunCli({"sweep", config_, "--out", out, "--jobs", "2", "--resume"}, Path("final.log")), 0)
      << ReadAll(Path("final.log"));
  const auto got = Results(out);
  EXPECT_EQ(got.size(), full.size());
  for (const auto& [k, v] : full) {
    auto it = got.find(k);
    if (it == got.end()) ADD_FAILURE() << "missing: " << k;
    else EXPECT_EQ(it->second, v) << k;
  }
  for (const auto& [k, v] : got) EXPECT_TRUE(full.count(k)) << "extra file: " << k;
}

// A directory that cannot be written, and a file system without room, are
// reported before the first point runs (the data is never loaded).
TEST_F(Sweep, ReadOnlyOrFullOutputIsReportedBeforeWork) {
  // Read-only: as root, permissions do not stop writes, so the check runs in
  // a child that drops to the unprivileged user `nobody`.
  chmod(dir_.c_str(), 0755);
  chmod(config_.c_str(), 0644);
  MakeRo(Path("ro"));
  MakeRo(Path("ro_existing"));
  mkdir(Path("ro_existing/out").c_str(), 0555);
  for (const std::string& o : {Path("ro/out"), Path("ro_existing/out")}) {
    const pid_t pid = fork();
    if (pid == 0) {
      if (geteuid() == 0) {
        const passwd* nobody = getpwnam("nobody");
        if (!nobody || setgid(nobody->pw_gid) != 0 || setuid(nobody->pw_uid) != 0) _exit(10);
      }
      SweepOptions opt;
      opt.config = config_;
      opt.out = o;
      std::freopen("/dev/null", "w", stdout);
      try {
        RunSweepCommand(opt);
        _exit(11);
      } catch (const InputError& e) {
        const std::string m = e.what();
        _exit(m.find("Permission denied") != std::string::npos ? 0 : 12);
      } catch (...) {
        _exit(13);
      }
    }
    EXPECT_EQ(Wait(pid), 0) << o << " (10: cannot drop privileges, 11: accepted, 12: other message, 13: other exception)";
    EXPECT_FALSE(std::ifstream(o + "/sweep.json").good()) << o;
    EXPECT_TRUE(List(o).empty()) << o << " holds files";
  }

  // Full: the free space the file system reports (test hook) is too little.
  EXPECT_EQ(RunCli({"sweep", config_, "--out", Path("full_disk")}, Path("full_disk.log"),
                   {{"REVDMP_FAULT_FREE_BYTES", "200000"}}),
            2);
  const std::string log = ReadAll(Path("full_disk.log"));
  EXPECT_NE(log.find("output directory '" + Path("full_disk") + "': only 0.2 MB free, the results need about 1.2 MB"),
            std::string::npos)
      << log;
  EXPECT_TRUE(List(Path("full_disk")).empty());
}

// The disk fills while the sweep runs: the point being written fails (no
// partial file), the sweep stops naming the cause, and --resume completes
// exactly the full set.
TEST_F(Sweep, DiskFillingDuringTheSweepLosesNothing) {
  ASSERT_EQ(RunCli({"sweep", config_, "--out", Path("full"), "--jobs", "2"}, Path("full.log")), 0) << ReadAll(Path("full.log"));
  // 3 writes before the points (probe, sweep.json, config.toml), then 5 points.
  EXPECT_EQ(RunCli({"sweep", config_, "--out", Path("out"), "--jobs", "1"}, Path("enospc.log"),
                   {{"REVDMP_FAULT_ENOSPC_AFTER", "8"}}),
            2);
  const std::string log = ReadAll(Path("enospc.log"));
  EXPECT_NE(log.find("point p000005"), std::string::npos) << log;
  EXPECT_NE(log.find("p000005.csv: write failed: No space left on device"), std::string::npos) << log;
  EXPECT_EQ(CountPoints(Path("out")), 5);
  for (const auto& f : List(Path("out") + "/points")) EXPECT_EQ(f[0], 'p') << "left over: " << f;
  EXPECT_FALSE(std::ifstream(Path("out") + "/sweep.csv").good());
  ASSERT_EQ(RunCli({"sweep", config_, "--out", Path("out"), "--jobs", "2", "--resume"}, Path("resume.log")), 0)
      << ReadAll(Path("resume.log"));
  EXPECT_EQ(Results(Path("out")), Results(Path("full")));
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

// --set overrides a config value like `experiment --set`: in the resolved
// config and its hash (resuming with another value is another config); a
// bad key is refused before any point, and --slurm refuses it (its tasks
// would not get it).
TEST_F(Sweep, SetOverridesAValueOfTheResolvedConfig) {
  ASSERT_EQ(RunCli({"sweep", config_, "--out", Path("set"), "--jobs", "2", "--set", "rdmp.epsilon=0.02"}, Path("set.log")), 0)
      << ReadAll(Path("set.log"));
  EXPECT_EQ(CountPoints(Path("set")), kPoints);
  const std::string resolved = ReadAll(Path("set") + "/config.toml");
  EXPECT_NE(resolved.find("epsilon = 0.02"), std::string::npos) << resolved;
  EXPECT_NE(ReadAll(Path("set") + "/provenance.json").find("--set rdmp.epsilon=0.02"), std::string::npos);
  EXPECT_EQ(RunCli({"sweep", config_, "--out", Path("set"), "--resume", "--set", "rdmp.epsilon=0.03"}, Path("other.log")), 2);
  EXPECT_NE(ReadAll(Path("other.log")).find("another config"), std::string::npos) << ReadAll(Path("other.log"));
  EXPECT_EQ(RunCli({"sweep", config_, "--out", Path("bad"), "--set", "rdmp.epsilom=0.02"}, Path("bad.log")), 2);
  EXPECT_NE(ReadAll(Path("bad.log")).find("epsilom"), std::string::npos) << ReadAll(Path("bad.log"));
  EXPECT_FALSE(std::ifstream(Path("bad") + "/sweep.json").good());
  EXPECT_EQ(RunCli({"sweep", config_, "--out", Path("slurm"), "--slurm", "2", "--dry-run", "--set", "rdmp.epsilon=0.02"},
                   Path("slurm.log")),
            2);
  EXPECT_NE(ReadAll(Path("slurm.log")).find("--set is not passed on"), std::string::npos) << ReadAll(Path("slurm.log"));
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
