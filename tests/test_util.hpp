// Shared helpers for the tests.
#pragma once

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/wait.h>

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace revdmp::testing {

/// Directory of the real demonstration data (../shared/data), from the
/// environment variable REVDMP_DATA_DIR. Empty if unset.
inline std::string DataDir() {
  const char* dir = std::getenv("REVDMP_DATA_DIR");
  return dir ? std::string(dir) : std::string();
}

/// Path of a file below the project's source tree.
inline std::string SourcePath(const std::string& rel) {
  return std::string(REVDMP_SOURCE_DIR) + "/" + rel;
}

/// Exit status and output (stdout and stderr together) of the command line.
struct CliResult {
  int code = -1;
  std::string out;
};

/// Runs the project's `revdmp` binary with `args` (shell syntax) as a child
/// process.
inline CliResult RunCli(const std::string& args) {
  const std::string cmd = std::string(REVDMP_CLI_PATH) + " " + args + " 2>&1";
  CliResult r;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) r.out.append(buf, n);
  const int status = pclose(p);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

/// The same (the name the Ceres tests use).
inline CliResult RunRevdmp(const std::string& args) { return RunCli(args); }

/// A fresh directory in the temporary directory (prefix_XXXXXX), removed
/// with everything in it when the object goes out of scope (entries a test
/// made read-only are made writable first).
class ScratchDir {
 public:
  explicit ScratchDir(const std::string& prefix) {
    std::string tmpl = (std::filesystem::temp_directory_path() / (prefix + "_XXXXXX")).string();
    if (!::mkdtemp(tmpl.data())) throw std::runtime_error("mkdtemp " + tmpl + ": " + std::strerror(errno));
    path_ = tmpl;
  }
  ~ScratchDir() {
    namespace fs = std::filesystem;
    std::error_code ec;
    fs::permissions(path_, fs::perms::owner_all, fs::perm_options::add, ec);
    for (fs::recursive_directory_iterator it(path_, ec), end; !ec && it != end; it.increment(ec))
      fs::permissions(it->path(), fs::perms::owner_all, fs::perm_options::add, ec);
    fs::remove_all(path_, ec);
  }
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;

  const std::string& path() const { return path_; }
  /// path()/name
  std::string Path(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

inline bool Exists(const std::string& path) {
  struct stat st {};
  return stat(path.c_str(), &st) == 0;
}

/// Starts the CLI (REVDMP_CLI_PATH) with `args`, its stdout and stderr to the
/// file `log`, the environment variables `env` added; returns the child's pid
/// (wait for it with waitpid / wait4).
inline pid_t SpawnCli(const std::vector<std::string>& args, const std::string& log,
                      const std::vector<std::pair<std::string, std::string>>& env = {}) {
  std::cout.flush();
  std::fflush(nullptr);  // no copy of buffered output in the child
  const pid_t pid = fork();
  if (pid == 0) {
    for (const auto& [k, v] : env) setenv(k.c_str(), v.c_str(), 1);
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

}  // namespace revdmp::testing

/// Skips a real-data test when REVDMP_DATA_DIR is unset. .ci/run sets it and
/// fails if any test reports "REAL DATA SKIPPED", so CI cannot pass without them.
#define REVDMP_REQUIRE_DATA()                                                   \
  do {                                                                          \
    if (::revdmp::testing::DataDir().empty()) {                                 \
      GTEST_SKIP() << "REAL DATA SKIPPED: set REVDMP_DATA_DIR to ../shared/data"; \
    }                                                                           \
  } while (0)
