// Shared set-up of the benchmark suite. See bench_common.hpp.
#include "bench_common.hpp"

#include <benchmark/benchmark.h>

#include <fstream>

#include "revdmp/workflow/memory_policy.hpp"
#include "revdmp/workflow/prepare.hpp"
#include "revdmp/simd.hpp"

namespace revdmp::bench {

// Which compilation of the vector kernels ran (simd.hpp), in every JSON
// report's context: results are the same bits either way, speeds are not.
[[maybe_unused]] static const bool kSimdContext = (benchmark::AddCustomContext("revdmp_simd", simd::ActiveIsa()), true);

// The CLI's allocator policy (app/memory_policy.hpp), so that the benchmarks
// time what a sweep gets; recorded in the context (REVDMP_MALLOC_DEFAULT=1
// measures glibc's default instead).
[[maybe_unused]] static const bool kMemoryContext =
    (benchmark::AddCustomContext("revdmp_malloc", RetainFreedMemory() ? "retain freed memory" : "glibc default"), true);

bool CliMemoryPolicy() { return kMemoryContext; }

const std::vector<std::string>& LasaShapes() {
  static const std::vector<std::string> shapes = {
      "Angle",   "BendedLine", "CShape", "DoubleBendedLine", "GShape",         "JShape",
      "JShape_2", "Khamesh",   "LShape", "Leaf_1",           "Leaf_2",         "Line",
      "Multi_Models_1", "Multi_Models_2", "Multi_Models_3", "Multi_Models_4", "NShape", "PShape",
      "RShape",  "Saeghe",     "Sharpc", "Sine",             "Snake",          "Spoon",
      "Sshape",  "Trapezoid",  "WShape", "Worm",             "Zshape",         "heee"};
  return shapes;
}

const Demonstration* LasaDemo(const std::string& shape, int index) {
  static std::mutex mu;
  static std::map<std::pair<std::string, int>, std::unique_ptr<Demonstration>> cache;
  std::lock_guard<std::mutex> lock(mu);
  auto& p = cache[{shape, index}];
  if (!p) {
    const std::string dir = DataDir();
    if (dir.empty()) return nullptr;
    const std::string path = dir + "/lasa/" + shape + ".mat";
    if (!std::ifstream(path).good()) return nullptr;
    PrepareOptions prep;
    prep.load.index = index;
    std::vector<std::string> notes;
    p = std::make_unique<Demonstration>(PrepareDemonstration(path, prep, &notes));
  }
  return p.get();
}

}  // namespace revdmp::bench
