// libFuzzer target 'speed_schedule': see fuzz_checks.hpp (CheckSpeedSchedule) for what is checked.
#include "fuzz_checks.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return revdmp::fuzz::RunFuzzOne(&revdmp::fuzz::CheckSpeedSchedule, data, size);
}
