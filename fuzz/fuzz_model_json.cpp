// libFuzzer target 'model_json': see fuzz_checks.hpp (CheckModelJson) for what is checked.
#include "fuzz_checks.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return revdmp::fuzz::RunFuzzOne(&revdmp::fuzz::CheckModelJson, data, size);
}
