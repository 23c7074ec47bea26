// Replays the inputs kept in tests/fuzz_regressions/<target>/ (inputs that
// crashed, hung or broke a property under scripts/fuzz.sh, and a few made by
// hand to pin a fix) through the same parser and the same checks as the fuzz
// targets (fuzz/fuzz_checks.hpp): each must be accepted or rejected with
// revdmp::InputError, never crash, throw anything else or break a property.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <string>
#include <vector>

#include "../fuzz/fuzz_checks.hpp"
#include "test_util.hpp"

namespace revdmp {
namespace {

namespace fs = std::filesystem;

std::vector<fs::path> KeptInputs(const std::string& target) {
  const fs::path dir = fs::path(testing::SourcePath("tests/fuzz_regressions")) / target;
  std::vector<fs::path> files;
  if (!fs::is_directory(dir)) return files;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.is_regular_file()) files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  return files;
}

std::string ReadBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

class FuzzRegressions : public ::testing::TestWithParam<fuzz::Target> {};

TEST_P(FuzzRegressions, KeptInputsAreAcceptedOrInputErrors) {
  const fuzz::Target& target = GetParam();
  const auto files = KeptInputs(target.name);
  if (files.empty()) {  // no finding for this target (yet)
    std::cout << "[          ] " << target.name << ": no kept inputs\n";
    return;
  }
  for (const auto& f : files) {
    SCOPED_TRACE(f.string());
    const std::string bytes = ReadBytes(f);
    try {
      const fuzz::Outcome o = target.check(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
      std::cout << "[          ] " << target.name << "/" << f.filename().string() << ": " << fuzz::ToString(o)
                << "\n";
    } catch (const fuzz::Violation& v) {
      ADD_FAILURE() << v.what();
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Targets, FuzzRegressions, ::testing::ValuesIn(fuzz::Targets()),
                         [](const ::testing::TestParamInfo<fuzz::Target>& info) {
                           return std::string(info.param.name);
                         });

// Each kept input directory exists and holds at least one input for the
// targets where the fuzzers found something.
TEST(FuzzRegressions, InputsArePresent) {
  EXPECT_FALSE(KeptInputs("model_json").empty());
  EXPECT_FALSE(KeptInputs("mat").empty());
}

// The fixes, pinned on the message (not only "no crash").
TEST(FuzzRegressions, NumberOverflowInModelJsonIsAnInputError) {
  try {
    ModelFromJson("{\"format\": 1e999}", "m.json");
    ADD_FAILURE() << "accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("m.json: not valid JSON"), std::string::npos) << e.what();
  }
}

TEST(FuzzRegressions, MatV4HeaderIsRefusedBeforeMatio) {
  const auto path = testing::SourcePath("tests/fuzz_regressions/mat/v4_header_huge_name.mat");
  try {
    LoadMat(path);
    ADD_FAILURE() << "accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("no MATLAB level-5 / 7.3 header"), std::string::npos) << e.what();
  }
}

TEST(FuzzRegressions, MatStructWithoutFieldTableIsAnInputError) {
  const auto path = testing::SourcePath("tests/fuzz_regressions/mat/struct_fieldnames_truncated.mat");
  try {
    LoadMat(path);
    ADD_FAILURE() << "accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("the struct could not be read"), std::string::npos) << e.what();
  }
}

TEST(FuzzRegressions, MatMatrixLargerThanTheFileIsAnInputError) {
  const auto path = testing::SourcePath("tests/fuzz_regressions/mat/dims_exceed_file_size.mat");
  DemoLoadOptions o;
  o.rate_hz = 100.0;
  try {
    LoadMat(path, o);
    ADD_FAILURE() << "accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("more data than the file holds"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace revdmp
