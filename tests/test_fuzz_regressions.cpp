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
  EXPECT_FALSE(KeptInputs("experiment_config").empty());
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
    // Since the structural check (src/revdmp/io/mat_check.hpp) the file is refused
    // before matio reads it; StructReadable stays as a second line.
    EXPECT_NE(std::string(e.what()).find("not a valid MAT-file: variable 2: data element of 1584 bytes, but only 116 remain"),
              std::string::npos)
        << e.what();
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
    // Refused by the structural check before matio allocates the matrix.
    EXPECT_NE(std::string(e.what()).find("variable 1 (`demos`){1}.pos: data element of 1095565312 bytes, but only 104 remain"),
              std::string::npos)
        << e.what();
  }
}

// matio 1.5.23 returned `pos` unread (uninitialised memory) when its data
// element has an undefined type; the structural check refuses the file.
TEST(FuzzRegressions, MatDataElementOfUnknownTypeIsRefusedBeforeMatio) {
  const auto path = testing::SourcePath("tests/fuzz_regressions/mat/unknown_data_type_unread_by_matio.mat");
  try {
    LoadMat(path);
    ADD_FAILURE() << "accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("not a valid MAT-file: variable 2 (`demos`){1}.pos: data element of unknown type 19"),
              std::string::npos)
        << e.what();
  }
}

std::string KeptText(const std::string& name) {
  return ReadBytes(testing::SourcePath("tests/fuzz_regressions/experiment_config/" + name));
}

TEST(FuzzRegressions, SweepPointCountDoesNotWrapAround) {
  // 65536^4 = 2^64 points wrapped to 0 in a size_t: a sweep of no points.
  try {
    ParseExperimentConfig(KeptText("point_count_wraps_to_zero.toml"), "c.toml", ".");
    ADD_FAILURE() << "accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("c.toml: the sweep has more than 10^6 points"), std::string::npos) << e.what();
  }
}

TEST(FuzzRegressions, ControlCharactersInStringsAreWrittenBackEscaped) {
  const ExperimentConfig cfg = ParseExperimentConfig(KeptText("control_char_in_string.toml"), "c.toml", ".");
  EXPECT_EQ(cfg.params.Str("experiment.name"), "a\x01" "b\rc");
  const std::string resolved = cfg.ResolvedToml();
  EXPECT_NE(resolved.find("name = \"a\\u0001b\\u000Dc\""), std::string::npos) << resolved;
  EXPECT_EQ(ParseExperimentConfig(resolved, "r.toml", ".").params.Str("experiment.name"), "a\x01" "b\rc");
}

// toml++ 3.3.0 asserts (debug) or assumes (release: undefined behaviour) in
// parse_key on these table headers; they are refused before it parses.
TEST(FuzzRegressions, TableHeadersThatBreakTomlppAreRefusedFirst) {
  for (const char* name : {"tomlpp_table_header_nul.toml", "tomlpp_table_header_bracket.toml"}) {
    try {
      ParseExperimentConfig(KeptText(name), "c.toml", ".");
      ADD_FAILURE() << name << ": accepted";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("c.toml:1: TOML syntax error: "), std::string::npos) << e.what();
    }
  }
  for (const char* text : {"[[=\n", "[ ]\n", "[[[]]\n"}) {
    try {
      ParseExperimentConfig(text, "c.toml", ".");
      ADD_FAILURE() << text << ": accepted";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("c.toml:1: TOML syntax error: a table header must start with a key"),
                std::string::npos)
          << e.what();
    }
  }
  // Valid headers still parse.
  EXPECT_EQ(ParseExperimentConfig("[ experiment ]\nkind = \"accuracy\"\n[\"rdmp\"]\nbasis_count = 20\n", "c.toml", ".")
                .params.Int("rdmp.basis_count"),
            20);
}

TEST(FuzzRegressions, IntegerRangeBeyondInt64IsAnInputError) {
  try {
    ParseExperimentConfig(KeptText("int_range_beyond_int64.toml"), "c.toml", ".");
    ADD_FAILURE() << "accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("too large for an integer range"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace revdmp
