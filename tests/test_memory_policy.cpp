// The programs' allocator policy (app/memory_policy.hpp): with it, learning
// the same large demonstration again faults (almost) no page in again; a
// property of the allocator, counted by the kernel (getrusage's minor
// faults), not a timing. Without it, glibc faulted about 1,700 pages per
// learn from 30,000 samples (measured with perf stat: 111,067 faults over
// the benchmark loop, about 11 us each on this project's virtual machines).
#include <gtest/gtest.h>
#include <sys/resource.h>

#include <cstdlib>
#include <cstring>

#include "revdmp/workflow/memory_policy.hpp"
#include "model_fixtures.hpp"
#include "revdmp/rdmp.hpp"

namespace revdmp {
namespace {

long MinorFaults() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_minflt;
}

TEST(MemoryPolicy, LearningAgainFaultsNoPagesIn) {
  const bool applied = RetainFreedMemory();
  const char* env = std::getenv("REVDMP_MALLOC_DEFAULT");
  if (SanitizerAllocator()) {
    EXPECT_FALSE(applied) << "the sanitizer's allocator ignores mallopt: nothing to apply";
    return;
  }
  if (env && std::strcmp(env, "1") == 0) {
    EXPECT_FALSE(applied);
    return;
  }
  ASSERT_TRUE(applied);
  // 30,000 samples: every large buffer of learning (rows, targets, the
  // design's values: about 10 MB) is far above glibc's default thresholds.
  const Demonstration demo = testing::LeavingDemo(20.0, 30000);
  RdmpOptions o;
  o.basis_count = 50;
  RdmpModel m = LearnRdmp(demo, o);  // the first one may grow the heap
  const long before = MinorFaults();
  constexpr int kRepeats = 3;
  for (int r = 0; r < kRepeats; ++r) m = LearnRdmp(demo, o);
  const long faults = MinorFaults() - before;
  // Retained memory is reused: a few faults at most (heap bookkeeping), far
  // from the ~1,700 per learn of the default policy.
  EXPECT_LT(faults, 50 * kRepeats) << faults << " minor faults in " << kRepeats << " learns";
  EXPECT_EQ(m.w_fwd.cols(), 50);
}

}  // namespace
}  // namespace revdmp
