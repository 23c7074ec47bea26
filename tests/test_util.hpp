// Shared helpers for the tests.
#pragma once

#include <gtest/gtest.h>

#include <cstdlib>
#include <string>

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

}  // namespace revdmp::testing

/// Skips a real-data test when REVDMP_DATA_DIR is unset. .ci/run sets it and
/// fails if any test reports "REAL DATA SKIPPED", so CI cannot pass without them.
#define REVDMP_REQUIRE_DATA()                                                   \
  do {                                                                          \
    if (::revdmp::testing::DataDir().empty()) {                                 \
      GTEST_SKIP() << "REAL DATA SKIPPED: set REVDMP_DATA_DIR to ../shared/data"; \
    }                                                                           \
  } while (0)
