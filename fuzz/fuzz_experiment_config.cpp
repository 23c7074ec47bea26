// libFuzzer target 'experiment_config': see fuzz_checks.hpp (CheckExperimentConfig) for what is checked.
#include "fuzz_checks.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return revdmp::fuzz::RunFuzzOne(&revdmp::fuzz::CheckExperimentConfig, data, size);
}
