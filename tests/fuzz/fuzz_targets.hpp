// The bodies of the libFuzzer targets (tests/fuzz/fuzz_*.cpp), shared with the
// regression test (tests/test_regressions.cpp) that replays every input kept in
// tests/fuzz/regressions/ through exactly the same code in the normal build.
//
// Each body feeds the bytes to a real loader the way the application does
// (through a file where the loader takes a path), accepts success or an
// InputError, and then uses what was parsed the way its callers would. Any
// other exception escapes and anything non-finite that should have been
// rejected aborts: both are findings (libFuzzer reports them as crashes).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace digiteyes::fuzz {

// Returns true when the input was accepted, false when it was rejected with
// an InputError; aborts on anything else.
bool modelYaml(const uint8_t* data, size_t size);   // parseModel (--model)
bool cameraYaml(const uint8_t* data, size_t size);  // loadCamera (--camera), via a file
bool initJson(const uint8_t* data, size_t size);    // parseInit + stateFromNamed (--init)
bool templateFile(const uint8_t* data, size_t size);  // loadTemplates (--templates-in), via a file
bool jsonLines(const uint8_t* data, size_t size);   // readJsonLines (eval --truth/--track), via a file

// By name ("model", "camera", "init", "templates", "jsonl"); nullptr if unknown.
using Target = bool (*)(const uint8_t*, size_t);
Target targetByName(const std::string& name);

}  // namespace digiteyes::fuzz
