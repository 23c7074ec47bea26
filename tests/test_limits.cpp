// Limits: demonstrations far larger than usual are learned within a stated
// memory bound or refused with a message naming the limit, never an
// out-of-memory kill. `revdmp learn` runs as a child process on generated
// CSV files; its peak resident set size comes from wait4's rusage.
//
// The bounds (README, "Limits"): a CSV holds at most 2.5e7 values (samples x
// columns, 200 MB of doubles), a regression at most 2.5e7 design-matrix
// entries (samples x basis functions). At those limits `learn` peaks below
// kPeakRssBoundMb (measured ~1.1 GB natively; asserted only without ASan,
// whose shadow memory and quarantine add to the RSS).
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "test_util.hpp"

namespace revdmp {
namespace {

#if defined(__SANITIZE_ADDRESS__)
constexpr bool kAsan = true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
constexpr bool kAsan = true;
#else
constexpr bool kAsan = false;
#endif
#else
constexpr bool kAsan = false;
#endif

constexpr long kPeakRssBoundMb = 1536;

struct CliRun {
  int code = -1;
  long peak_rss_mb = 0;
  std::string out;
};

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

CliRun RunCli(const std::vector<std::string>& args, const std::string& log) {
  const pid_t pid = testing::SpawnCli(args, log);
  CliRun r;
  int status = 0;
  struct rusage ru {};
  wait4(pid, &status, 0, &ru);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.peak_rss_mb = ru.ru_maxrss / 1024;  // kB on Linux
  r.out = ReadAll(log);
  return r;
}

bool Exists(const std::string& p) {
  struct stat st {};
  return stat(p.c_str(), &st) == 0;
}

// `samples` rows of t (1 ms steps) and `dofs` smooth DOF columns (a ramp
// with a sine: no flat part, where quantisation would read as jumps), values
// written with `digits` significant digits. same_dofs: every DOF holds the
// same values (formatted once per row: a 0.5 GB file in seconds).
void WriteCsv(const std::string& path, long samples, int dofs, int digits, bool same_dofs = false) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  ASSERT_NE(f, nullptr) << path;
  std::string buf = "t";
  for (int j = 0; j < dofs; ++j) buf += ",q" + std::to_string(j);
  buf += "\n";
  char num[32];
  auto append = [&](double v, std::chars_format fmt, int precision) {
    const auto r = std::to_chars(num, num + sizeof num, v, fmt, precision);
    buf.append(num, r.ptr);
  };
  for (long k = 0; k < samples; ++k) {
    append(0.001 * static_cast<double>(k), std::chars_format::fixed, 3);
    const double u = static_cast<double>(k) / static_cast<double>(samples - 1);
    const double s = u + 0.1 * std::sin(2.0 * M_PI * u);
    if (same_dofs) {
      const size_t at = buf.size();
      buf += ',';
      append(s, std::chars_format::general, digits);
      const std::string cell = buf.substr(at);
      for (int j = 1; j < dofs; ++j) buf += cell;
    } else {
      for (int j = 0; j < dofs; ++j) {
        buf += ',';
        append(0.01 * j + s * (1.0 + 0.1 * j), std::chars_format::general, digits);
      }
    }
    buf += '\n';
    if (buf.size() > (1u << 20)) {
      ASSERT_EQ(std::fwrite(buf.data(), 1, buf.size(), f), buf.size());
      buf.clear();
    }
  }
  ASSERT_EQ(std::fwrite(buf.data(), 1, buf.size(), f), buf.size());
  ASSERT_EQ(std::fclose(f), 0);
}

class Limits : public ::testing::Test {
 protected:
  std::string Path(const std::string& n) const { return dir_ + "/" + n; }
  void ExpectWithinBound(const CliRun& r, const std::string& what) const {
    std::cout << "[          ] " << what << ": exit " << r.code << ", peak RSS " << r.peak_rss_mb << " MB"
              << (kAsan ? " (ASan build: bound not asserted)" : "") << "\n";
    if (!kAsan) {
      EXPECT_LE(r.peak_rss_mb, kPeakRssBoundMb) << what;
    }
  }
  testing::ScratchDir scratch_{"revdmp_limits"};
  std::string dir_ = scratch_.path();
};

// 10^6 samples x 100 DOFs (1.01e8 values, a 0.5 GB file): refused while
// reading, at the first row beyond the limit, naming it.
TEST_F(Limits, MillionSamplesOfHundredDofsAreRefusedWithTheLimit) {
  WriteCsv(Path("big.csv"), 1000000, 100, 4, /*same_dofs=*/true);
  const std::string out = Path("big.json");
  const CliRun r = RunCli({"learn", Path("big.csv"), "-o", out}, Path("big.log"));
  EXPECT_EQ(r.code, 2) << r.out;
  // 25e6 / 101 columns: row 247524 is the last accepted (line 247525 with the header).
  EXPECT_NE(r.out.find("big.csv:247526: more than 25000000 values (samples x 101 columns)"), std::string::npos)
      << r.out;
  EXPECT_FALSE(Exists(out));
  ExpectWithinBound(r, "learn 10^6 x 100 (refused)");
}

// At the limits: 10^6 samples x 24 DOFs (+ t: 2.5e7 values) is learned, with
// 25 basis functions (2.5e7 design entries); 26 are refused before the
// regression allocates, naming the limit and the way out.
TEST_F(Limits, MillionSamplesAtTheLimitAreLearnedWithinTheBound) {
  WriteCsv(Path("edge.csv"), 1000000, 24, 9);
  const std::string out = Path("edge.json");
  for (const char* model : {"rdmp", "dmp"}) {
    const CliRun ok = RunCli({"learn", Path("edge.csv"), "-o", out, "--model", model, "--basis", "25"}, Path("ok.log"));
    EXPECT_EQ(ok.code, 0) << ok.out;
    EXPECT_TRUE(Exists(out));
    ExpectWithinBound(ok, std::string("learn --model ") + model + " 10^6 x 24, 25 basis functions");
    std::remove(out.c_str());
  }
  const CliRun no = RunCli({"learn", Path("edge.csv"), "-o", out, "--basis", "26"}, Path("no.log"));
  EXPECT_EQ(no.code, 2) << no.out;
  EXPECT_NE(no.out.find("1000000 samples x 26 basis functions is a design matrix of more than 25000000 entries"),
            std::string::npos)
      << no.out;
  EXPECT_NE(no.out.find("--basis 25 or less"), std::string::npos) << no.out;
  EXPECT_FALSE(Exists(out));
  ExpectWithinBound(no, "learn 10^6 x 24, 26 basis functions (refused)");
}

}  // namespace
}  // namespace revdmp
