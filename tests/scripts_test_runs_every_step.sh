#!/usr/bin/env bash
# scripts/test runs every step after a failure and says so (issue 21 item 3):
# the real scripts/test in a scratch copy of the tree whose install, build and
# reliability steps are stubs that record that they ran, and whose build folder
# holds one failing ctest test (run by the real ctest). Checks: ctest FAILED,
# then ASan, TSan and fuzz still ran, one summary line per step, exit non-zero;
# and with the build failing: ctest "not run: the build failed".
#   tests/scripts_test_runs_every_step.sh SOURCE_DIR
set -uo pipefail
src=$1
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
fail() { echo "scripts_test_runs_every_step: $*" >&2; exit 1; }

make_tree() {  # make_tree BUILD_EXIT
  rm -rf "$work/tree"
  mkdir -p "$work/tree/scripts" "$work/tree/build"
  cp "$src/scripts/test" "$work/tree/scripts/test"
  printf '#!/usr/bin/env bash\necho ran >> "%s/steps.log"; echo "install $*" >> "%s/steps.log"\n' "$work" "$work" > "$work/tree/scripts/setup-deps"
  printf '#!/usr/bin/env bash\necho "build $*" >> "%s/steps.log"; exit %s\n' "$work" "$1" > "$work/tree/scripts/build"
  printf '#!/usr/bin/env bash\necho "reliability $*" >> "%s/steps.log"; echo "reliability: 1 passed, 0 failed"\n' "$work" > "$work/tree/scripts/test-reliability"
  chmod +x "$work/tree/scripts/"*
  printf 'add_test(passes "true")\nadd_test(fails "false")\n' > "$work/tree/build/CTestTestfile.cmake"
  : > "$work/steps.log"
}

# 1. A failing ctest: the reliability steps still run.
make_tree 0
out=$(CI=1 bash "$work/tree/scripts/test" 2>&1)
rc=$?
[[ $rc -ne 0 ]] || fail "exit 0 after a failing ctest"
for s in asan tsan fuzz; do
  grep -q "^reliability $s$" "$work/steps.log" || fail "the $s step did not run after the failing ctest: $(cat "$work/steps.log")"
done
grep -Eq '^   ctest +FAILED' <<<"$out" || fail "no 'ctest FAILED' summary line: $out"
grep -Eq '50% tests passed, 1 tests failed out of 2' <<<"$out" || fail "no ctest count in the summary: $out"
for s in "install" "build" "asan \+ ubsan" "tsan" "fuzz"; do
  grep -Eq "^   $s +ok" <<<"$out" || fail "no '$s ok' summary line: $out"
done
grep -q "1 step(s) FAILED" <<<"$out" || fail "the last line does not count the failure: $out"

# 2. A failing build: ctest is not run and says why; the reliability steps still run.
make_tree 3
out=$(CI=1 bash "$work/tree/scripts/test" 2>&1)
rc=$?
[[ $rc -ne 0 ]] || fail "exit 0 after a failing build"
grep -Eq '^   ctest +not run: the build failed' <<<"$out" || fail "no 'ctest not run' line: $out"
grep -q "^reliability fuzz$" "$work/steps.log" || fail "fuzz did not run after the failing build"

# 3. All passing (the failing test left out): exit 0.
make_tree 0
printf 'add_test(passes "true")\n' > "$work/tree/build/CTestTestfile.cmake"
out=$(CI=1 bash "$work/tree/scripts/test" 2>&1) || fail "exit non-zero with every step passing: $out"
grep -q "every step that ran passed" <<<"$out" || fail "no closing line: $out"
echo "scripts/test: every step runs after a failure, and the summary says which failed"
