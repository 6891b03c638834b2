#!/bin/bash
# Builds and runs test_ring under the thread sanitizer: the tsan preset
# (build-tsan), only that target (one source file; the ring is header-only).
# Registered in ctest as test_ring_tsan. Exit 77 = skipped (no ThreadSanitizer).
set -euo pipefail
src=${1:-$(cd "$(dirname "$0")/.." && pwd)}
cd "$src"
echo 'int main(){}' > /tmp/digiteyes_tsan_probe.$$.cpp
if ! c++ -fsanitize=thread /tmp/digiteyes_tsan_probe.$$.cpp -o /tmp/digiteyes_tsan_probe.$$ 2>/dev/null; then
  rm -f /tmp/digiteyes_tsan_probe.$$*
  echo "SKIPPED: the compiler cannot build with -fsanitize=thread"
  exit 77
fi
rm -f /tmp/digiteyes_tsan_probe.$$*
if [ -f build-tsan/CMakeCache.txt ]; then
  cmake --preset tsan > /tmp/digiteyes_tsan_configure.log 2>&1 || { cat /tmp/digiteyes_tsan_configure.log; exit 1; }
else
  gen=(); command -v ninja > /dev/null && gen=(-G Ninja)
  cmake --preset tsan "${gen[@]}" > /tmp/digiteyes_tsan_configure.log 2>&1 || { cat /tmp/digiteyes_tsan_configure.log; exit 1; }
fi
cmake --build build-tsan --target test_ring -j2
# halt_on_error: the first race fails the run; second_deadlock_stack for clearer lock reports.
TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1 ${TSAN_OPTIONS:-}" build-tsan/tests/test_ring
