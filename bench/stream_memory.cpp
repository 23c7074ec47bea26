// Memory of a streamed rollout against its length.
//
//   revdmp_stream_memory --mode stream --steps N
//     N RK4 steps (FixedStepIntegrator::Step, h = 1 ms) of the reversible DMP
//     (synthetic sums-of-sines model, 2 DOF, N = 50), speed +1 for T then -1
//     for T (back and forth along the movement), nothing stored; prints
//     "stream,N,peak_rss_kb,seconds" (peak RSS = getrusage ru_maxrss).
//   revdmp_stream_memory --mode store --steps N
//     the same length through Rollout() (RK4, h = dt = 1 ms, lambda = 1),
//     which stores the whole trajectory: for contrast.
//   revdmp_stream_memory [--out file.csv]
//     runs each mode at several lengths, each in a fresh process (ru_maxrss is
//     a process's peak), and writes the CSV.
#include <spawn.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include "revdmp/workflow/rollout.hpp"
#include "bench_common.hpp"
#include "revdmp/fixed_step.hpp"

extern char** environ;
using namespace revdmp;

namespace {

long PeakRssKb() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_maxrss;
}

int RunOne(const std::string& mode, long steps) {
  const RdmpModel& model = bench::SineRdmp(2, 50);
  RdmpSystem sys(model);
  const double h = bench::kStep;
  const auto t0 = std::chrono::steady_clock::now();
  double checksum = 0.0;
  if (mode == "stream") {
    FixedStepIntegrator rk4(FixedStepMethod::kRk4, h);
    Eigen::VectorXd x(sys.state_size());
    sys.InitialState(x);
    sys.SetSpeed(1.0);
    rk4.Reset(sys, 0.0, x);
    const long period = static_cast<long>(std::floor(model.duration / h));
    double lambda = 1.0;
    for (long k = 0; k < steps; ++k) {
      if (k > 0 && k % period == 0) {
        lambda = -lambda;
        sys.SetSpeed(lambda);
      }
      if (!rk4.Step(h)) {
        std::fprintf(stderr, "step %ld failed\n", k);
        return 1;
      }
      checksum += rk4.state()(1);  // "use" the state, as a controller would
    }
  } else if (mode == "store") {
    RolloutOptions o;
    o.integrator = IntegratorKind::kRk4;
    o.dt = h;
    o.duration = h * static_cast<double>(steps);
    const Trajectory tr = Rollout(sys, o);
    checksum = tr.y.sum();
  } else if (mode != "none") {
    std::fprintf(stderr, "unknown mode '%s'\n", mode.c_str());
    return 2;
  }
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("%s,%ld,%ld,%.6f\n", mode.c_str(), steps, PeakRssKb(), secs);
  std::fprintf(stderr, "%s steps=%ld peak_rss=%ld kB %.3f s (checksum %g)\n", mode.c_str(), steps, PeakRssKb(), secs,
               checksum);
  return 0;
}

std::string Spawn(const std::string& mode, long steps) {
  int fd[2];
  if (pipe(fd) != 0) return {};
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, fd[1], STDOUT_FILENO);
  posix_spawn_file_actions_addclose(&fa, fd[0]);
  const std::string s = std::to_string(steps);
  std::string exe = "/proc/self/exe";
  std::vector<char*> argv = {exe.data(), const_cast<char*>("--mode"), const_cast<char*>(mode.c_str()),
                             const_cast<char*>("--steps"), const_cast<char*>(s.c_str()), nullptr};
  pid_t pid;
  const int rc = posix_spawn(&pid, "/proc/self/exe", &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  close(fd[1]);
  std::string out;
  char buf[256];
  for (ssize_t n; (n = read(fd[0], buf, sizeof buf)) > 0;) out.append(buf, static_cast<size_t>(n));
  close(fd[0]);
  if (rc != 0) return {};
  int status = 0;
  waitpid(pid, &status, 0);
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) return {};
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  std::string mode, out_path;
  long steps = 0;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--mode")) mode = argv[i + 1];
    else if (!std::strcmp(argv[i], "--steps")) steps = std::atol(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--out")) out_path = argv[i + 1];
  }
  if (!mode.empty()) return RunOne(mode, steps);

  std::string csv = "mode,steps,peak_rss_kb,seconds\n";
  csv += Spawn("none", 0);
  for (long n : {1000L, 10000L, 100000L, 1000000L, 10000000L}) csv += Spawn("stream", n);
  for (long n : {1000L, 10000L, 100000L, 1000000L, 3000000L}) csv += Spawn("store", n);
  if (out_path.empty()) {
    std::cout << csv;
  } else {
    std::ofstream(out_path) << csv;
  }
  return 0;
}
