// <regex>, without GCC 12's false -Wmaybe-uninitialized warnings (its
// std::function-holding NFA states, at -O1 with the sanitizers: preset asan);
// silenced for this header only, and only for GCC (clang has no such group).
// See docs/reliability.md.
#pragma once

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <regex>
#pragma GCC diagnostic pop
#else
#include <regex>
#endif
