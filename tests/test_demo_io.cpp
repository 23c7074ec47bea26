// Tests of src/revdmp/io/demo_io.cpp: strict CSV reading (every class of bad input,
// limits, random bytes), MAT reading (synthetic files written with matio, and
// every real LASA and robot3d file), and atomic writing.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <matio.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "revdmp/io/demo_io.hpp"
#include "revdmp/error.hpp"
#include "test_util.hpp"

namespace revdmp {
namespace {

namespace fs = std::filesystem;

/// Expects `fn` to throw InputError whose message contains every one of `parts`.
template <class Fn>
std::string ExpectInputError(Fn&& fn, const std::vector<std::string>& parts) {
  try {
    fn();
    ADD_FAILURE() << "no InputError thrown";
  } catch (const InputError& e) {
    const std::string msg = e.what();
    for (const auto& p : parts)
      EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' not in: " << msg;
    return msg;
  }
  return {};
}

/// A fresh temporary directory per test, removed afterwards.
class DemoIoTempDir : public ::testing::Test {
 protected:
  std::string Path(const std::string& name) const { return dir_ + "/" + name; }
  std::string Write(const std::string& name, const std::string& contents) const {
    const std::string p = Path(name);
    std::ofstream f(p, std::ios::binary);
    f << contents;
    return p;
  }
  std::vector<std::string> Entries() const {
    std::vector<std::string> out;
    for (const auto& e : fs::directory_iterator(dir_)) out.push_back(e.path().filename().string());
    std::sort(out.begin(), out.end());
    return out;
  }
  static std::string Read(const std::string& p) {
    std::ifstream f(p, std::ios::binary);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
  }
  testing::ScratchDir scratch_{"revdmp_io"};
  std::string dir_ = scratch_.path();
};

// ================================================================== CSV ===

using DemoIoCsv = DemoIoTempDir;

TEST_F(DemoIoCsv, HappyPathNonUniformTime) {
  const std::string p = Write("demo.csv",
                              "# recorded by hand\n"
                              "t,x,y\n"
                              "0,1.5,-2\n"
                              "0.1, 1.75 ,-2.5e-1\n"
                              "# a comment inside\n"
                              "0.35,2,0\n"
                              "1.0,2.25,+3\n"
                              "\n\n");
  const Demonstration d = LoadCsv(p);
  EXPECT_EQ(d.source, p);
  ASSERT_EQ(d.samples(), 4);
  ASSERT_EQ(d.dofs(), 2);
  EXPECT_EQ(d.dof_names, (std::vector<std::string>{"x", "y"}));
  EXPECT_EQ(d.t(0), 0.0);
  EXPECT_EQ(d.t(1), 0.1);
  EXPECT_EQ(d.t(2), 0.35);
  EXPECT_EQ(d.t(3), 1.0);
  EXPECT_EQ(d.y(1, 0), 1.75);
  EXPECT_EQ(d.y(1, 1), -0.25);
  EXPECT_EQ(d.y(3, 1), 3.0);
  EXPECT_EQ(d.yd.size(), 0);
  EXPECT_EQ(CountDemonstrations(p), 1);
  EXPECT_EQ(LoadDemonstration(p).y, d.y);
}

TEST_F(DemoIoCsv, CrlfBomTimeNameAndColumnOrder) {
  const std::string p =
      Write("crlf.csv", "\xEF\xBB\xBFx,time,z\r\n1,0,4\r\n2,0.5,5\r\n3,2,6\r\n\r\n");
  const Demonstration d = LoadCsv(p);
  ASSERT_EQ(d.samples(), 3);
  EXPECT_EQ(d.dof_names, (std::vector<std::string>{"x", "z"}));
  EXPECT_EQ(d.t(2), 2.0);
  EXPECT_EQ(d.y(2, 0), 3.0);
  EXPECT_EQ(d.y(2, 1), 6.0);
  // Quoted header names, no final newline.
  const Demonstration q = LoadCsv(Write("q.csv", "\"t\",\"a b\"\n0,1\n1,2"));
  EXPECT_EQ(q.dof_names, (std::vector<std::string>{"a b"}));
  EXPECT_EQ(q.samples(), 2);
}

TEST_F(DemoIoCsv, RateWhenNoTimeColumn) {
  const std::string p = Write("norate.csv", "x,y\n1,2\n3,4\n5,6\n");
  ExpectInputError([&] { LoadCsv(p); },
                   {"no time column `t` in " + p + " and no rate given (use --rate HZ)"});
  DemoLoadOptions o;
  o.rate_hz = 4.0;
  const Demonstration d = LoadCsv(p, o);
  ASSERT_EQ(d.samples(), 3);
  EXPECT_EQ(d.t(0), 0.0);
  EXPECT_EQ(d.t(1), 0.25);
  EXPECT_EQ(d.t(2), 0.5);
  EXPECT_EQ(d.dof_names, (std::vector<std::string>{"x", "y"}));
  o.rate_hz = -3.0;
  ExpectInputError([&] { LoadCsv(p, o); }, {"--rate"});
  o.rate_hz = std::numeric_limits<double>::infinity();
  ExpectInputError([&] { LoadCsv(p, o); }, {"not a usable sampling rate"});
}

TEST_F(DemoIoCsv, TimeColumnWinsOverRate) {
  DemoLoadOptions o;
  o.rate_hz = 1000.0;
  const Demonstration d = LoadCsv(Write("both.csv", "t,x\n0,1\n0.5,2\n2,3\n"), o);
  EXPECT_EQ(d.t(1), 0.5);
  EXPECT_EQ(d.t(2), 2.0);
}

TEST_F(DemoIoCsv, MissingFileAndDirectory) {
  const std::string p = Path("nope.csv");
  ExpectInputError([&] { LoadCsv(p); }, {"cannot open " + p, "No such file"});
  ExpectInputError([&] { LoadDemonstration(p); }, {"cannot open " + p});
  ExpectInputError([&] { LoadCsv(dir_); }, {dir_});
}

TEST_F(DemoIoCsv, NanAndInfNameLineAndColumn) {
  const std::string p = Write("nan.csv", "t,x,y\n0,1,2\n1,nan,3\n");
  ExpectInputError([&] { LoadCsv(p); }, {p + ":3:2: column 2 (`x`)", "NaN"});
  ExpectInputError([&] { LoadCsv(Write("nan2.csv", "t,x,y\n0,1,2\n1,3,NAN\n")); },
                   {":3:3: column 3 (`y`)", "NaN"});
  ExpectInputError([&] { LoadCsv(Write("inf.csv", "t,x,y\n0,1,2\n1,3,-inf\n")); },
                   {":3:3: column 3 (`y`)", "infinite"});
  ExpectInputError([&] { LoadCsv(Write("inf2.csv", "t,x\n0,1\ninfinity,3\n")); },
                   {":3:1: column 1 (`t`)", "infinite"});
  ExpectInputError([&] { LoadCsv(Write("big.csv", "t,x\n0,1\n1,1e999\n")); },
                   {":3:2: column 2 (`x`)", "out of range"});
}

TEST_F(DemoIoCsv, NonIncreasingTimeNamesTheLine) {
  ExpectInputError([&] { LoadCsv(Write("dec.csv", "t,x\n0,1\n0.5,2\n0.4,3\n")); },
                   {":4:1: column 1 (`t`)", "0.4", "0.5", "line 3", "strictly increasing"});
  ExpectInputError([&] { LoadCsv(Write("eq.csv", "t,x\n0,1\n# c\n0,2\n")); },
                   {":4:1:", "line 2", "strictly increasing"});
}

TEST_F(DemoIoCsv, RaggedRows) {
  ExpectInputError([&] { LoadCsv(Write("short.csv", "t,x,y\n0,1,2\n1,2\n")); },
                   {":3: row has 2 fields but the header (line 1) has 3 columns"});
  ExpectInputError([&] { LoadCsv(Write("long.csv", "t,x\n0,1\n1,2,3\n")); },
                   {":3: row has 3 fields", "2 columns"});
  ExpectInputError([&] { LoadCsv(Write("trail.csv", "t,x\n0,1,\n")); }, {":2: row has 3 fields"});
}

TEST_F(DemoIoCsv, NonNumericAndEmptyValues) {
  for (const std::string bad : {"abc", "1.2.3", "12abc", "0x", "1e", "--1", "1 2", "'1'"}) {
    const std::string p = Write("bad.csv", "t,x,y\n0,1,2\n1,2," + bad + "\n");
    ExpectInputError([&] { LoadCsv(p); }, {p + ":3:3: column 3 (`y`)", "not a number"});
  }
  ExpectInputError([&] { LoadCsv(Write("empty_field.csv", "t,x,y\n0, ,2\n")); },
                   {":2:2: column 2 (`x`): empty value"});
  // An embedded NUL byte is shown, not silently cut.
  const std::string nul = std::string("t,x\n0,1") + '\0' + "5\n";
  const std::string msg =
      ExpectInputError([&] { LoadCsv(Write("nul.csv", nul)); }, {":2:2:", "\\x00"});
  (void)msg;
}

TEST_F(DemoIoCsv, EmptyHeaderOnlyAndStructure) {
  ExpectInputError([&] { LoadCsv(Write("empty.csv", "")); }, {"empty file"});
  ExpectInputError([&] { LoadCsv(Write("blank.csv", "\n  \n# only comments\n")); }, {"empty file"});
  ExpectInputError([&] { LoadCsv(Write("hdr.csv", "t,x,y\n")); },
                   {"no data rows after the header (line 1)"});
  ExpectInputError([&] { LoadCsv(Write("hdr2.csv", "# c\nt,x\n\n\n")); },
                   {"no data rows after the header (line 2)"});
  ExpectInputError([&] { LoadCsv(Write("dup.csv", "t,x,y,x\n0,1,2,3\n")); },
                   {":1:4: column 4", "duplicate column name `x` (also column 2)"});
  ExpectInputError([&] { LoadCsv(Write("emptyname.csv", "t,,y\n0,1,2\n")); },
                   {":1:2: column 2: empty column name"});
  ExpectInputError([&] { LoadCsv(Write("nodof.csv", "t\n0\n1\n")); }, {":1: no DOF column"});
  ExpectInputError([&] { LoadCsv(Write("twotime.csv", "t,time,x\n0,0,1\n")); },
                   {":1:2:", "two time columns"});
  ExpectInputError([&] { LoadCsv(Write("gap.csv", "t,x\n0,1\n\n1,2\n")); },
                   {":3: blank line inside the data", "line 4"});
  ExpectInputError([&] { LoadCsv(Write("one.csv", "t,x\n0,1\n")); }, {"1 samples", "at least 2"});
  DemoLoadOptions o;
  o.index = 1;
  ExpectInputError([&] { LoadCsv(Write("idx.csv", "t,x\n0,1\n1,2\n"), o); },
                   {"demonstration index 1 out of range", "(it holds 1: valid 0..0)"});
}

TEST_F(DemoIoCsv, Limits) {
  // More than 1000 columns.
  std::string header = "t";
  for (int c = 0; c < 1000; ++c) header += ",c" + std::to_string(c);
  ExpectInputError([&] { LoadCsv(Write("wide.csv", header + "\n")); },
                   {":1: 1001 columns; at most 1000"});
  // A single line of several MB.
  ExpectInputError(
      [&] { LoadCsv(Write("longline.csv", "t,x\n0," + std::string(3 << 20, '1') + "\n")); },
      {":2: line longer than"});
  // 10,000,001 samples (20 MB): refused at the first sample beyond the limit.
  std::string many = "x\n";
  many.reserve(2 + 2 * 10'000'001);
  for (int k = 0; k < 10'000'001; ++k) many += "1\n";
  DemoLoadOptions o;
  o.rate_hz = 100.0;
  ExpectInputError([&] { LoadCsv(Write("many.csv", many), o); },
                   {":10000002: more than 10000000 samples"});
}

// A small deterministic fuzzer: random bytes and mutations of a valid file
// either load into a valid demonstration or throw InputError; nothing else.
TEST_F(DemoIoCsv, RandomBytesNeverCrash) {
  std::mt19937 rng(12345);
  const std::string seed = "# c\nt,x,y\n0,1,2\n0.5,1.5,2.5\r\n1,2,3\n\n";
  const std::string alphabet = "0123456789.,-+eEtxy#\n\r \t\"naif\x00\xff";
  const std::string p = Path("fuzz.csv");
  int loaded = 0;
  for (int iter = 0; iter < 3000; ++iter) {
    std::string s;
    if (iter % 3 == 0) {
      const int n = std::uniform_int_distribution<int>(0, 64)(rng);
      for (int i = 0; i < n; ++i)
        s += static_cast<char>(std::uniform_int_distribution<int>(0, 255)(rng));
    } else {
      s = seed;
      const int edits = std::uniform_int_distribution<int>(1, 4)(rng);
      for (int e = 0; e < edits; ++e) {
        const size_t pos = std::uniform_int_distribution<size_t>(0, s.size())(rng);
        const char c = alphabet[std::uniform_int_distribution<size_t>(0, alphabet.size() - 1)(rng)];
        switch (std::uniform_int_distribution<int>(0, 2)(rng)) {
          case 0:
            s.insert(s.begin() + pos, c);
            break;
          case 1:
            if (pos < s.size()) s.erase(pos, 1);
            break;
          default:
            if (pos < s.size()) s[pos] = c;
            break;
        }
      }
    }
    {
      std::ofstream f(p, std::ios::binary | std::ios::trunc);
      f << s;
    }
    DemoLoadOptions o;
    o.rate_hz = (iter % 2) ? 10.0 : 0.0;
    try {
      const Demonstration d = LoadCsv(p, o);
      EXPECT_NO_THROW(ValidateDemonstration(d, 2));
      ++loaded;
    } catch (const InputError& e) {
      EXPECT_GT(std::string(e.what()).size(), 0u);
    } catch (const std::exception& e) {
      ADD_FAILURE() << "unexpected exception " << e.what() << " for input of " << s.size()
                    << " bytes";
    }
  }
  EXPECT_GT(loaded, 0);  // some mutations stay valid
}

// ======================================================== CSV writing ===

using DemoIoWrite = DemoIoTempDir;

TEST_F(DemoIoWrite, RoundTripIsBitExact) {
  Eigen::VectorXd t(4);
  t << 0.0, 0.1, 1.0 / 3.0, 1e300;
  Eigen::MatrixXd y(4, 2);
  y << 1e-300, -0.0, 2.0 / 3.0, -123456789.123456789, 5e-324, 1.7976931348623157e308, 0.1 + 0.2,
      -1.0;
  const std::string p = Path("out.csv");
  WriteTrajectoryCsv(p, {"x", "y"}, t, y);
  EXPECT_EQ(Read(p).substr(0, 6), "t,x,y\n");
  const Demonstration d = LoadCsv(p);
  EXPECT_EQ(d.t, t);
  EXPECT_EQ(d.y, y);
  EXPECT_EQ(d.dof_names, (std::vector<std::string>{"x", "y"}));
  EXPECT_EQ(Entries(), (std::vector<std::string>{"out.csv"}));  // no temporary left
}

TEST_F(DemoIoWrite, RefusesBadNamesAndValuesWithoutWriting) {
  Eigen::VectorXd t(2);
  t << 0, 1;
  Eigen::MatrixXd y = Eigen::MatrixXd::Zero(2, 1);
  const std::string p = Path("o.csv");
  for (const std::string bad : {"", "a,b", "t", "time", "#x", " x", "a\nb", "q\""}) {
    ExpectInputError([&] { WriteTrajectoryCsv(p, {bad}, t, y); }, {p, "DOF name"});
  }
  ExpectInputError(
      [&] {
        WriteTrajectoryCsv(p, {"x", "x"}, t, Eigen::MatrixXd::Zero(2, 2));
      },
      {"DOF name"});
  y(1, 0) = std::nan("");
  ExpectInputError([&] { WriteTrajectoryCsv(p, {"x"}, t, y); },
                   {p, "DOF `x` at sample 2 (1-based)", "not finite"});
  EXPECT_THROW(WriteTrajectoryCsv(p, {"x"}, t, Eigen::MatrixXd::Zero(3, 1)), std::invalid_argument);
  EXPECT_TRUE(Entries().empty());
}

TEST_F(DemoIoWrite, MissingDirectoryThrowsAndLeavesNothing) {
  const std::string p = Path("no/such/dir/out.csv");
  ExpectInputError([&] { WriteFileAtomically(p, "hello\n"); },
                   {"cannot write " + p, "No such file or directory"});
  Eigen::VectorXd t(2);
  t << 0, 1;
  ExpectInputError([&] { WriteTrajectoryCsv(p, {"x"}, t, Eigen::MatrixXd::Zero(2, 1)); }, {p});
  EXPECT_TRUE(Entries().empty());
  EXPECT_FALSE(fs::exists(Path("no")));
}

TEST_F(DemoIoWrite, ReplacesExistingTargetWholeAndKeepsItsMode) {
  const std::string p = Path("f.txt");
  WriteFileAtomically(p, std::string(100000, 'a'));
  ASSERT_EQ(::chmod(p.c_str(), 0640), 0);
  WriteFileAtomically(p, "short\n");
  EXPECT_EQ(Read(p), "short\n");
  struct stat st {};
  ASSERT_EQ(::stat(p.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 07777, 0640u);
  EXPECT_EQ(Entries(), (std::vector<std::string>{"f.txt"}));
  WriteFileAtomically(p, "");
  EXPECT_EQ(Read(p), "");
}

TEST_F(DemoIoWrite, RelativePathAndTargetThatIsADirectory) {
  const fs::path old = fs::current_path();
  fs::current_path(dir_);
  WriteFileAtomically("rel.txt", "x");
  fs::current_path(old);
  EXPECT_EQ(Read(Path("rel.txt")), "x");
  fs::create_directory(Path("sub"));
  ExpectInputError([&] { WriteFileAtomically(Path("sub"), "x"); },
                   {"cannot write " + Path("sub"), "rename"});
  ExpectInputError([&] { WriteFileAtomically(dir_ + "/", "x"); }, {"not a file name"});
  EXPECT_EQ(Entries(), (std::vector<std::string>{"rel.txt", "sub"}));
}

// A full disk, simulated by a file-size limit in a child process: the write
// fails, the temporary file is removed and the old target is intact.
TEST_F(DemoIoWrite, WriteErrorRemovesTemporaryAndKeepsOldTarget) {
  const std::string p = Path("keep.txt");
  WriteFileAtomically(p, "old contents\n");
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    ::signal(SIGXFSZ, SIG_IGN);
    struct rlimit lim {
      4096, 4096
    };
    ::setrlimit(RLIMIT_FSIZE, &lim);
    try {
      WriteFileAtomically(p, std::string(1 << 20, 'z'));
      ::_exit(1);  // should have failed
    } catch (const InputError& e) {
      const std::string msg = e.what();
      ::_exit(msg.find("cannot write " + p) != std::string::npos &&
                      msg.find("File too large") != std::string::npos
                  ? 0
                  : 2);
    } catch (...) {
      ::_exit(3);
    }
  }
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  EXPECT_EQ(Read(p), "old contents\n");
  EXPECT_EQ(Entries(), (std::vector<std::string>{"keep.txt"}));
}

// ======================================================= synthetic MAT ===

/// Builds MAT-files with matio for the tests; owns nothing after Write().
class MatBuilder {
 public:
  static matvar_t* Double(const char* name, size_t rows, size_t cols,
                          const std::vector<double>& v) {
    size_t dims[2] = {rows, cols};
    return Mat_VarCreate(name, MAT_C_DOUBLE, MAT_T_DOUBLE, 2, dims, const_cast<double*>(v.data()),
                         0);
  }
  static matvar_t* Single(const char* name, size_t rows, size_t cols, const std::vector<float>& v) {
    size_t dims[2] = {rows, cols};
    return Mat_VarCreate(name, MAT_C_SINGLE, MAT_T_SINGLE, 2, dims, const_cast<float*>(v.data()),
                         0);
  }
  static matvar_t* Text(const char* name, const std::string& s) {
    size_t dims[2] = {1, s.size()};
    return Mat_VarCreate(name, MAT_C_CHAR, MAT_T_UINT8, 2, dims, const_cast<char*>(s.data()), 0);
  }
  static matvar_t* Cell(const char* name, size_t rows, size_t cols,
                        const std::vector<matvar_t*>& items) {
    size_t dims[2] = {rows, cols};
    matvar_t* c = Mat_VarCreate(name, MAT_C_CELL, MAT_T_CELL, 2, dims, nullptr, 0);
    for (size_t i = 0; i < items.size(); ++i) Mat_VarSetCell(c, static_cast<int>(i), items[i]);
    return c;
  }
  static matvar_t* Struct(const std::vector<std::pair<const char*, matvar_t*>>& fields) {
    size_t dims[2] = {1, 1};
    std::vector<const char*> names;
    for (const auto& f : fields) names.push_back(f.first);
    matvar_t* s =
        Mat_VarCreateStruct(nullptr, 2, dims, names.data(), static_cast<unsigned>(names.size()));
    for (const auto& f : fields) Mat_VarSetStructFieldByName(s, f.first, 0, f.second);
    return s;
  }
  /// Writes the variables (and frees them).
  static void Write(const std::string& path, const std::vector<matvar_t*>& vars) {
    mat_t* m = Mat_CreateVer(path.c_str(), nullptr, MAT_FT_MAT5);
    ASSERT_NE(m, nullptr);
    for (matvar_t* v : vars) {
      EXPECT_EQ(Mat_VarWrite(m, v, MAT_COMPRESSION_ZLIB), 0);
      Mat_VarFree(v);
    }
    Mat_Close(m);
  }
};

/// D x N matrix (column-major) with entries f(row, col).
template <class F>
std::vector<double> Fill(size_t rows, size_t cols, F f) {
  std::vector<double> v(rows * cols);
  for (size_t c = 0; c < cols; ++c)
    for (size_t r = 0; r < rows; ++r) v[c * rows + r] = f(r, c);
  return v;
}

/// A LASA-like demonstration struct: pos DxN, t 1xN, vel DxN, dt.
matvar_t* LasaStruct(size_t d, size_t n, double dt, bool with_t = true, bool with_dt = true) {
  std::vector<std::pair<const char*, matvar_t*>> f;
  f.push_back({"pos", MatBuilder::Double("pos", d, n, Fill(d, n, [](size_t r, size_t c) {
                                           return 10.0 * r + c;
                                         }))});
  if (with_t)
    f.push_back(
        {"t", MatBuilder::Double("t", 1, n, Fill(1, n, [&](size_t, size_t c) { return c * dt; }))});
  f.push_back({"vel", MatBuilder::Double("vel", d, n,
                                         Fill(d, n, [](size_t r, size_t) { return 1.0 + r; }))});
  if (with_dt) f.push_back({"dt", MatBuilder::Double("dt", 1, 1, {dt})});
  return MatBuilder::Struct(f);
}

using DemoIoMatSynthetic = DemoIoTempDir;

TEST_F(DemoIoMatSynthetic, LasaLayoutLoads) {
  const std::string p = Path("lasa.mat");
  MatBuilder::Write(
      p, {MatBuilder::Double("dt", 1, 1, {0.5}),
          MatBuilder::Cell("demos", 1, 2, {LasaStruct(3, 5, 0.1), LasaStruct(2, 4, 0.2)})});
  EXPECT_EQ(CountDemonstrations(p), 2);
  const Demonstration d = LoadMat(p);
  EXPECT_EQ(d.source, p + "#0");
  ASSERT_EQ(d.samples(), 5);
  ASSERT_EQ(d.dofs(), 3);
  EXPECT_EQ(d.dof_names, (std::vector<std::string>{"x", "y", "z"}));
  EXPECT_EQ(d.y(4, 2), 24.0);  // row z, column 5
  EXPECT_EQ(d.yd(4, 2), 3.0);
  EXPECT_NEAR(d.t(4), 0.4, 1e-15);
  DemoLoadOptions o;
  o.index = 1;
  const Demonstration e = LoadDemonstration(p, o);
  EXPECT_EQ(e.source, p + "#1");
  EXPECT_EQ(e.dofs(), 2);
  EXPECT_EQ(e.samples(), 4);
  o.index = 2;
  ExpectInputError([&] { LoadMat(p, o); },
                   {"demonstration index 2 out of range for " + p + " (it holds 2: valid 0..1)"});
  o.index = -1;
  ExpectInputError([&] { LoadMat(p, o); }, {"demonstration index -1 out of range"});
}

TEST_F(DemoIoMatSynthetic, LasaTimeFromDtWhenNoT) {
  // No `t`: the demonstration's own dt wins over the file's; without either, --rate.
  const std::string p = Path("dt.mat");
  MatBuilder::Write(p, {MatBuilder::Double("dt", 1, 1, {0.5}),
                        MatBuilder::Cell("demos", 1, 2,
                                         {LasaStruct(2, 4, 0.1, false, true),
                                          LasaStruct(2, 4, 0.1, false, false)})});
  EXPECT_NEAR(LoadMat(p).t(3), 0.3, 1e-15);
  DemoLoadOptions o;
  o.index = 1;
  EXPECT_EQ(LoadMat(p, o).t(3), 1.5);
  const std::string q = Path("nodt.mat");
  MatBuilder::Write(q, {MatBuilder::Cell("demos", 1, 1, {LasaStruct(2, 4, 0.1, false, false)})});
  ExpectInputError([&] { LoadMat(q); }, {q, "no field `t`", "no `dt`", "--rate"});
  o.index = 0;
  o.rate_hz = 2.0;
  EXPECT_EQ(LoadMat(q, o).t(3), 1.5);
}

TEST_F(DemoIoMatSynthetic, LasaBadContentsNamed) {
  auto with = [&](const char* name, std::vector<std::pair<const char*, matvar_t*>> fields) {
    const std::string p = Path(name);
    MatBuilder::Write(p, {MatBuilder::Cell("demos", 1, 1, {MatBuilder::Struct(fields)})});
    return p;
  };
  const size_t n = 6;
  auto pos = [&] {
    return MatBuilder::Double("pos", 2, n,
                              Fill(2, n, [](size_t r, size_t c) { return r + c * 0.5; }));
  };
  auto tvec = [&](std::vector<double> t) { return MatBuilder::Double("t", 1, t.size(), t); };
  {
    const std::string p = with("dec.mat", {{"pos", pos()}, {"t", tvec({0, 1, 2, 2, 3, 4})}});
    ExpectInputError([&] { LoadMat(p); }, {p, "`demos`", "demonstration index 0", "field `t`",
                                           "not strictly increasing", "sample 4 (1-based)"});
  }
  {
    const std::string p = with("tlen.mat", {{"pos", pos()}, {"t", tvec({0, 1, 2})}});
    ExpectInputError([&] { LoadMat(p); }, {p, "field `t` is 1x3", "6 time stamps"});
  }
  {
    const std::string p = with("tnan.mat", {{"pos", pos()}, {"t", tvec({0, 1, NAN, 3, 4, 5})}});
    ExpectInputError([&] { LoadMat(p); }, {"field `t`", "sample 3 (1-based)", "nan"});
  }
  {
    auto v = Fill(2, n, [](size_t, size_t) { return 1.0; });
    v[2 * 2 + 1] = NAN;  // row 2 (y), column 3
    const std::string p = with("posnan.mat", {{"pos", MatBuilder::Double("pos", 2, n, v)}});
    ExpectInputError([&] { LoadMat(p); },
                     {p, "field `pos`", "row 2 (DOF y)", "sample 3 (1-based)", "nan"});
  }
  {
    const std::string p = with("nopos.mat", {{"t", tvec({0, 1, 2, 3, 4, 5})}});
    ExpectInputError([&] { LoadMat(p); }, {p, "has no field `pos`"});
  }
  {
    const std::string p =
        with("transposed.mat",
             {{"pos", MatBuilder::Double("pos", n, 2, std::vector<double>(2 * n, 1.0))}});
    ExpectInputError([&] { LoadMat(p); }, {"field `pos` is 6x2", "D x N"});
  }
  {
    const std::string p = with("posstr.mat", {{"pos", MatBuilder::Text("pos", "hello")}});
    ExpectInputError([&] { LoadMat(p); }, {"field `pos` is a char array", "numeric"});
  }
  {
    const std::string p =
        with("vel.mat", {{"pos", pos()},
                         {"t", tvec({0, 1, 2, 3, 4, 5})},
                         {"vel", MatBuilder::Double("vel", 2, 3, std::vector<double>(6, 0.0))}});
    ExpectInputError([&] { LoadMat(p); }, {"field `vel` is 2x3", "expected 2x6"});
  }
  {
    const std::string p = Path("notcell.mat");
    MatBuilder::Write(p, {MatBuilder::Double("demos", 1, 1, {1.0})});
    ExpectInputError([&] { LoadMat(p); },
                     {p + ": variable `demos` is a double matrix; expected a cell array"});
  }
  {
    const std::string p = Path("cellofdouble.mat");
    MatBuilder::Write(
        p, {MatBuilder::Cell("demos", 1, 1, {MatBuilder::Double("", 2, 2, {1, 2, 3, 4})})});
    ExpectInputError([&] { LoadMat(p); },
                     {"demonstration index 0 is a 2x2 double matrix", "1x1 struct"});
  }
  {
    // Single precision is converted.
    const std::string p =
        with("single.mat", {{"pos", MatBuilder::Single("pos", 2, 3, {1, 2, 3, 4, 5, 6})}});
    DemoLoadOptions o;
    o.rate_hz = 10.0;
    const Demonstration d = LoadMat(p, o);
    EXPECT_EQ(d.y(2, 1), 6.0);
    EXPECT_EQ(d.yd.size(), 0);
  }
}

TEST_F(DemoIoMatSynthetic, Robot3dLayout) {
  const size_t n = 5;
  auto cellm = [&](size_t rows) {
    return MatBuilder::Double("", rows, n,
                              Fill(rows, n, [](size_t r, size_t c) { return r * 100.0 + c; }));
  };
  const std::string p = Path("r.mat");
  MatBuilder::Write(p, {MatBuilder::Cell("data", 2, 1, {cellm(6), cellm(6)}),
                        MatBuilder::Double("dt", 1, 1, {0.01})});
  EXPECT_EQ(CountDemonstrations(p), 2);
  DemoLoadOptions o;
  o.index = 1;
  o.rate_hz = 1.0;  // ignored: the file has dt
  const Demonstration d = LoadMat(p, o);
  EXPECT_EQ(d.source, p + "#1");
  ASSERT_EQ(d.samples(), 5);
  ASSERT_EQ(d.dofs(), 3);
  EXPECT_EQ(d.y(4, 2), 204.0);
  EXPECT_EQ(d.yd(4, 2), 504.0);
  EXPECT_EQ(d.t(4), 4 * 0.01);

  const std::string q = Path("nodt.mat");
  MatBuilder::Write(q, {MatBuilder::Cell("data", 1, 1, {cellm(6)})});
  ExpectInputError([&] { LoadMat(q); }, {q + " has no `dt`", "--rate HZ"});
  o.index = 0;
  o.rate_hz = 50.0;
  EXPECT_EQ(LoadMat(q, o).t(2), 2 / 50.0);

  const std::string r5 = Path("rows5.mat");
  MatBuilder::Write(
      r5, {MatBuilder::Cell("data", 1, 1, {cellm(5)}), MatBuilder::Double("dt", 1, 1, {0.01})});
  ExpectInputError([&] { LoadMat(r5); },
                   {r5, "`data`", "demonstration index 0 is 5x5", "expected 6xT"});

  const std::string neg = Path("negdt.mat");
  MatBuilder::Write(
      neg, {MatBuilder::Cell("data", 1, 1, {cellm(6)}), MatBuilder::Double("dt", 1, 1, {-0.01})});
  ExpectInputError([&] { LoadMat(neg); }, {neg + ": variable `dt` is -0.01", "positive"});

  const std::string dt2 = Path("dt2.mat");
  MatBuilder::Write(dt2, {MatBuilder::Cell("data", 1, 1, {cellm(6)}),
                          MatBuilder::Double("dt", 1, 2, {0.01, 0.02})});
  ExpectInputError([&] { LoadMat(dt2); }, {"variable `dt` is 1x2; expected a scalar"});

  const std::string txt = Path("txtcell.mat");
  MatBuilder::Write(txt, {MatBuilder::Cell("data", 1, 1, {MatBuilder::Text("", "abc")}),
                          MatBuilder::Double("dt", 1, 1, {0.01})});
  ExpectInputError([&] { LoadMat(txt); }, {"is a char array"});

  auto nanm = Fill(6, n, [](size_t, size_t) { return 0.0; });
  nanm[3 * 6 + 4] = INFINITY;  // row 5 = velocity of y, column 4
  const std::string nanf = Path("nan.mat");
  MatBuilder::Write(nanf, {MatBuilder::Cell("data", 1, 1, {MatBuilder::Double("", 6, n, nanm)}),
                           MatBuilder::Double("dt", 1, 1, {0.01})});
  ExpectInputError([&] { LoadMat(nanf); },
                   {"velocity rows", "row 2 (DOF y)", "sample 4 (1-based)", "inf"});
}

TEST_F(DemoIoMatSynthetic, NotADemonstrationFile) {
  const std::string p = Path("other.mat");
  MatBuilder::Write(
      p, {MatBuilder::Double("foo", 1, 1, {1.0}), MatBuilder::Double("bar", 1, 1, {2.0})});
  ExpectInputError([&] { LoadMat(p); },
                   {p + " holds neither `demos`", "`data`", "variables found: `foo`, `bar`"});
  ExpectInputError([&] { CountDemonstrations(p); }, {"holds neither"});
  const std::string text = Write("text.mat", "t,x\n0,1\n");
  ExpectInputError([&] { LoadMat(text); }, {"cannot open " + text + " as a MAT-file"});
  const std::string garbage = Write("garbage.mat", std::string(300, '\xAB'));
  ExpectInputError([&] { LoadMat(garbage); }, {garbage});
  ExpectInputError([&] { LoadMat(Path("missing.mat")); },
                   {"cannot open " + Path("missing.mat"), "No such file"});
  ExpectInputError([&] { LoadMat(dir_); }, {"not a regular file"});
  ExpectInputError([&] { LoadDemonstration(Write("x.txt", "")); }, {"unknown file type `.txt`"});
  ExpectInputError([&] { CountDemonstrations(Path("x.json")); }, {"unknown file type"});
  ExpectInputError([&] { LoadDemonstration(Path("noext")); }, {"unknown file type"});
}

// ============================================================ real MAT ===

std::vector<std::string> MatFilesIn(const std::string& sub) {
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(revdmp::testing::DataDir() + "/" + sub)) {
    if (e.path().extension() == ".mat") out.push_back(e.path().string());
  }
  std::sort(out.begin(), out.end());
  return out;
}

TEST(DemoIoMatRealData, EveryLasaFileLoadsSevenDemos) {
  REVDMP_REQUIRE_DATA();
  const auto files = MatFilesIn("lasa");
  ASSERT_EQ(files.size(), 30u);
  for (const auto& f : files) {
    ASSERT_EQ(CountDemonstrations(f), 7) << f;
    for (int i = 0; i < 7; ++i) {
      DemoLoadOptions o;
      o.index = i;
      const Demonstration d = LoadDemonstration(f, o);
      SCOPED_TRACE(d.source);
      EXPECT_EQ(d.source, f + "#" + std::to_string(i));
      ASSERT_EQ(d.samples(), 1000);
      ASSERT_EQ(d.dofs(), 2);
      EXPECT_EQ(d.dof_names, (std::vector<std::string>{"x", "y"}));
      ASSERT_EQ(d.yd.rows(), 1000);
      ASSERT_EQ(d.yd.cols(), 2);
      EXPECT_TRUE(d.y.allFinite());
      EXPECT_TRUE(d.yd.allFinite());
      EXPECT_EQ(d.t(0), 0.0);
      for (int k = 1; k < 1000; ++k) ASSERT_GT(d.t(k), d.t(k - 1)) << k;
      // The recorded t is uniform (k * the demonstration's dt) and every
      // demonstration ends at the origin (README).
      const double dt = d.t(1) - d.t(0);
      EXPECT_NEAR(d.t(999), 999 * dt, 1e-12);
      EXPECT_LT(d.y.row(999).norm(), 1e-9);
      // vel is the derivative of pos (mean relative difference ~0.5%).
      const Eigen::MatrixXd fd = FiniteDifferenceVelocities(d.t, d.y);
      EXPECT_LT((fd - d.yd).rowwise().norm().mean(), 0.05 * d.yd.rowwise().norm().mean());
    }
  }
}

TEST(DemoIoMatRealData, EveryRobot3dFileLoadsAllDemos) {
  REVDMP_REQUIRE_DATA();
  const std::map<std::string, int> counts = {
      {"3D_sink.mat", 11},       {"3D_Cshape_top.mat", 12}, {"3D_Cshape_bottom.mat", 15},
      {"3D_viapoint_1.mat", 21}, {"3D_viapoint_2.mat", 15}, {"3D_viapoint_3.mat", 9}};
  const auto files = MatFilesIn("robot3d");
  ASSERT_EQ(files.size(), counts.size());
  int min_n = 1 << 30, max_n = 0;
  for (const auto& [name, count] : counts) {
    const std::string f = revdmp::testing::DataDir() + "/robot3d/" + name;
    ASSERT_EQ(CountDemonstrations(f), count) << f;
    const bool has_dt = name.find("Cshape") == std::string::npos;
    for (int i = 0; i < count; ++i) {
      DemoLoadOptions o;
      o.index = i;
      if (!has_dt) o.rate_hz = 100.0;
      const Demonstration d = LoadMat(f, o);
      SCOPED_TRACE(d.source);
      EXPECT_EQ(d.dofs(), 3);
      EXPECT_EQ(d.dof_names, (std::vector<std::string>{"x", "y", "z"}));
      EXPECT_GE(d.samples(), 340);
      EXPECT_LE(d.samples(), 1145);
      min_n = std::min(min_n, d.samples());
      max_n = std::max(max_n, d.samples());
      ASSERT_EQ(d.yd.rows(), d.samples());
      EXPECT_TRUE(d.y.allFinite());
      EXPECT_TRUE(d.yd.allFinite());
      EXPECT_EQ(d.t(0), 0.0);
      const double dt = d.t(1);
      if (has_dt) {
        EXPECT_GT(dt, 0.0095);  // the files' dt: 0.00968 .. 0.01034 s
        EXPECT_LT(dt, 0.0105);
      } else {
        EXPECT_EQ(dt, 0.01);
      }
      for (int k = 1; k < d.samples(); ++k) ASSERT_EQ(d.t(k), k * dt);
    }
  }
  // README says 390..1145; the shortest are 344 (Cshape_top #10) and 345
  // (Cshape_bottom #7).
  EXPECT_EQ(min_n, 344);
  EXPECT_EQ(max_n, 1145);
}

TEST(DemoIoMatRealData, CshapeWithoutRateAsksForIt) {
  REVDMP_REQUIRE_DATA();
  for (const char* name : {"3D_Cshape_top.mat", "3D_Cshape_bottom.mat"}) {
    const std::string f = revdmp::testing::DataDir() + "/robot3d/" + name;
    ExpectInputError([&] { LoadMat(f); }, {f, "has no `dt`", "--rate HZ"});
  }
}

TEST(DemoIoMatRealData, BadIndexMessage) {
  REVDMP_REQUIRE_DATA();
  const std::string f = revdmp::testing::DataDir() + "/lasa/Angle.mat";
  DemoLoadOptions o;
  o.index = 9;
  try {
    LoadMat(f, o);
    ADD_FAILURE() << "no throw";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()),
              "demonstration index 9 out of range for " + f + " (it holds 7: valid 0..6)");
  }
  const std::string r = revdmp::testing::DataDir() + "/robot3d/3D_viapoint_3.mat";
  o.index = 9;
  ExpectInputError([&] { LoadMat(r, o); },
                   {"demonstration index 9 out of range for " + r + " (it holds 9: valid 0..8)"});
}

using DemoIoMatRealFiles = DemoIoTempDir;

// Every prefix length class of a real file (truncated copies in a temporary
// directory) is refused with an InputError or still loads; no crash.
TEST_F(DemoIoMatRealFiles, TruncatedRealFilesAreRefusedCleanly) {
  REVDMP_REQUIRE_DATA();
  for (const char* rel : {"/lasa/Angle.mat", "/robot3d/3D_sink.mat"}) {
    const std::string whole = Read(revdmp::testing::DataDir() + rel);
    ASSERT_GT(whole.size(), 1000u);
    for (size_t len : {size_t{0}, size_t{10}, size_t{127}, size_t{128}, size_t{136}, size_t{200},
                       whole.size() / 3, whole.size() / 2, whole.size() - 1}) {
      const std::string p = Write("trunc.mat", whole.substr(0, len));
      try {
        LoadMat(p);
      } catch (const InputError&) {
      }
      // Any other exception type fails the test by escaping.
    }
    // Corrupted bytes in the compressed payload.
    std::string bad = whole;
    for (size_t i = 200; i < bad.size(); i += 97) bad[i] = static_cast<char>(bad[i] ^ 0x5A);
    const std::string p = Write("corrupt.mat", bad);
    try {
      LoadMat(p);
    } catch (const InputError&) {
    }
  }
}

TEST_F(DemoIoMatRealFiles, UpperCaseExtensionDispatches) {
  REVDMP_REQUIRE_DATA();
  const std::string link = Path("ANGLE.MAT");
  fs::create_symlink(revdmp::testing::DataDir() + "/lasa/Angle.mat", link);
  EXPECT_EQ(LoadDemonstration(link).samples(), 1000);
  EXPECT_EQ(CountDemonstrations(link), 7);
}

}  // namespace
}  // namespace revdmp
