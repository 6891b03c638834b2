// libFuzzer entry point for the camera loader; the body is in fuzz_targets.cpp.
#include "tests/fuzz/fuzz_targets.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  digiteyes::fuzz::cameraYaml(data, size);
  return 0;
}
