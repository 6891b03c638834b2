#!/bin/bash
# The capture tests on real kernel drivers: boots Debian's kernel once under
# QEMU with vivid and vimc (../shared/tools/vm-camera-test, --hostroot so the
# guest runs this build tree's binaries), runs tests/vm/guest_checks.sh there
# and keeps one result per check. ctest runs it twice over:
#
#   run_vm_checks.sh boot PROBE DIGITEYES RESULTS_DIR
#       the one boot (ctest test vm_boot, a fixture setup). Exit 0 when the VM
#       ran (the checks report for themselves), 77 = SKIPPED when no VM could
#       run here (not root, no tool, kernel download impossible...), with the
#       reason printed and recorded for every check.
#   run_vm_checks.sh result CHECK RESULTS_DIR
#       one check's outcome (ctest tests vm_<check>): 0 pass, 1 fail, 77 skipped.
#
# Environment: DIGITEYES_VM_TOOL (default: ../shared/tools/vm-camera-test
# beside the repository), VM_TIMEOUT (seconds, default 420).
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
CHECKS="v4l2_yuyv_60 v4l2_mjpeg_fallback devices_lists_vivid libcamera_vimc_30 pipeline_vivid_100 track_vivid_100
error_no_device error_not_capture error_unsupported_size device_removed"

mode=${1:-}
if [ "$mode" = result ]; then
  check=$2 results=$3
  f=$results/$check
  if [ ! -f "$f" ]; then
    echo "no result for $check: vm_boot did not run (run the whole vm_ test set)"
    exit 1
  fi
  read -r status message < "$f"
  case "$status" in
    PASS) echo "$check: passed: $message"; exit 0 ;;
    SKIP) echo "SKIPPED: $check: $message"; exit 77 ;;
    *)
      echo "$check: FAILED: $message"
      echo "---- guest output of $check ----"
      grep -a "^\[$check" "$results/console.log" 2>/dev/null | tail -40
      exit 1 ;;
  esac
fi
[ "$mode" = boot ] || { echo "usage: $0 boot PROBE DIGITEYES RESULTS_DIR | result CHECK RESULTS_DIR" >&2; exit 2; }
probe=$(readlink -f "$2") digiteyes=$(readlink -f "$3") results=$4
rm -rf "$results"
mkdir -p "$results"

skip_all() {
  echo "SKIPPED: the camera VM cannot run here: $*"
  for c in $CHECKS; do echo "SKIP the camera VM cannot run here: $*" > "$results/$c"; done
  exit 77
}

tool=${DIGITEYES_VM_TOOL:-$repo/../shared/tools/vm-camera-test}
[ -x "$tool" ] || skip_all "vm-camera-test not found at $tool (set DIGITEYES_VM_TOOL)"
[ "$(id -u)" = 0 ] || skip_all "it needs root (the tool installs packages and unpacks the kernel)"
[ -x "$probe" ] && [ -x "$digiteyes" ] || skip_all "the binaries $probe / $digiteyes are not built"
[ -e /dev/kvm ] || echo "note: no /dev/kvm, the guest runs under TCG (slow but fine)"

boot() {  # vimc|novimc
  local flags=(--hostroot)
  [ "$1" = vimc ] && flags+=(--vimc)
  echo "booting the camera VM ($1) ..."
  VIVID_ARGS="n_devs=1 node_types=0x101" TIMEOUT=${VM_TIMEOUT:-420} \
    "$tool" "${flags[@]}" "$here/guest_checks.sh" "$probe" "$digiteyes" "$1" > "$results/console.log" 2>&1
  rc=$?
  tr -d '\r' < "$results/console.log" | grep -a -v '^@@ crw' | tail -n +1 > "$results/console.txt"
}

started=0
boot vimc
if [ $rc -eq 126 ] && grep -aq 'vimc' "$results/console.log" && ! grep -aq 'TEST_START' "$results/console.log"; then
  # vimc.ko is built from linux-source on the first run; without it, the
  # vivid checks still run and libcamera's is skipped with the reason.
  echo "vimc could not be prepared: $(grep -a 'vm-camera-test:' "$results/console.log" | tail -1)"
  mv "$results/console.log" "$results/console-vimc.log"
  boot novimc
fi
grep -aq 'TEST_START' "$results/console.log" && started=1
cat "$results/console.txt"

if [ $started = 0 ]; then
  reason=$(grep -a 'vm-camera-test:' "$results/console.log" | tail -1)
  case $rc in
    126) skip_all "host setup failed (${reason:-no message}); needs qemu-system-x86, busybox-static, cpio and a reachable Debian mirror for the kernel" ;;
    124) skip_all "the guest did not boot within ${VM_TIMEOUT:-420} s (${reason})" ;;
    *) skip_all "the guest never started the test (exit $rc: ${reason:-no message})" ;;
  esac
fi

# One result file per check; a check without a line failed to report.
tr -d '\r' < "$results/console.log" | grep -a '^@@RESULT ' | while read -r _ name status message; do
  echo "$status $message" > "$results/$name"
done
for c in $CHECKS; do
  if [ ! -f "$results/$c" ]; then
    if [ $rc -eq 124 ]; then
      echo "FAIL the VM timed out (${VM_TIMEOUT:-420} s) before this check reported" > "$results/$c"
    else
      echo "FAIL no result reported (guest exit $rc)" > "$results/$c"
    fi
  fi
done
pass=0 fail=0 skip=0
for c in $CHECKS; do
  case "$(cut -d' ' -f1 "$results/$c")" in PASS) pass=$((pass + 1)) ;; SKIP) skip=$((skip + 1)) ;; *) fail=$((fail + 1)) ;; esac
done
echo "camera VM: $pass passed, $fail failed, $skip skipped (each is its own ctest test: ctest -R vm_)"
exit 0
