#!/bin/sh
# Runs INSIDE the vm-camera-test guest (--hostroot: the host's tree, our build
# included, at the same paths), with vivid loaded as "n_devs=1 node_types=0x101"
# (a capture node and an output node) and, unless $3 = novimc, vimc.
# Prints one "@@RESULT <check> PASS|FAIL|SKIP <message>" line per check for
# run_vm_checks.sh, which turns them into ctest results. Exit 0 = all passed.
#
# usage: guest_checks.sh CAPTURE_PROBE DIGITEYES [vimc|novimc]
PROBE=$1
DIGITEYES=$2
VIMC=${3:-vimc}
fails=0

result() {  # check status message...
  name=$1; status=$2; shift 2
  echo "@@RESULT $name $status $*"
  [ "$status" = FAIL ] && fails=$((fails + 1))
  return 0
}
# Runs a command with its output in /tmp/<check>.log, echoed with a prefix.
run() {  # check command...
  name=$1; shift
  "$@" > "/tmp/$name.log" 2>&1
  rc=$?
  sed "s/^/[$name] /" "/tmp/$name.log"
  return $rc
}
has() { grep -q -- "$2" "/tmp/$1.log"; }
uptime_s() { read -r u _ < /proc/uptime; echo "$u"; }  # == CLOCK_MONOTONIC here (no suspend)
step() { echo "guest: [$(uptime_s) s] $*"; }
line() { grep -m1 -- "$2" "/tmp/$1.log" | tr -d '\r'; }

echo "guest: $(uname -r), nodes: $(ls /dev/video* 2>/dev/null | tr '\n' ' ')"
for d in /sys/class/video4linux/video*; do echo "guest: $(basename "$d") = $(cat "$d/name")"; done

# The vivid nodes by name, not by number (vimc's nodes come after them).
CAP=""; OUT=""
for d in /sys/class/video4linux/video*; do
  case "$(cat "$d/name")" in
    vivid-*-vid-cap) CAP=/dev/$(basename "$d") ;;
    vivid-*-vid-out) OUT=/dev/$(basename "$d") ;;
  esac
done
[ -n "$CAP" ] || CAP=/dev/video0

# 1, 2, 4, 5, 6-8 in one process (each start of a binary with OpenCV's ~250
# shared libraries costs seconds under emulation):
#   v4l2_yuyv_60        60 frames of 640x480 YUYV, sequence numbers and timestamps
#                       strictly increasing, consecutive frames differ (vivid's clock overlay)
#   v4l2_mjpeg_fallback MJPEG asked for; vivid has none: a note, then YUYV frames
#   libcamera_vimc_30   30 frames from vimc through libcamera
#   pipeline_vivid_100  the app pipeline (capture thread, ring, tracker thread,
#                       JSON-lines sink) for 100 frames; the output parses line by line
#   error_*             a missing node, vivid's output node, a size vivid lacks
step "capture_probe --suite"
lc=""
[ "$VIMC" = vimc ] && lc=--libcamera
"$PROBE" --suite --capture-node "$CAP" --output-node "$OUT" $lc > /tmp/suite.log 2>&1
sed "s/^/[suite] /" /tmp/suite.log
grep '^@@RESULT ' /tmp/suite.log
fails=$((fails + $(grep -c '^@@RESULT [a-z0-9_]* FAIL' /tmp/suite.log)))
[ "$VIMC" = vimc ] || result libcamera_vimc_30 SKIP "vimc.ko could not be built on this host (see vm_boot's log)"

# 3. digiteyes devices lists vivid with its formats (and vimc's camera).
step "digiteyes devices"
if run devices_lists_vivid "$DIGITEYES" devices && has devices_lists_vivid "$CAP: vivid" \
     && has devices_lists_vivid "'YUYV'" && has devices_lists_vivid "Discrete 640x480" \
     && has devices_lists_vivid "not a video capture device"; then
  if [ "$VIMC" = vimc ] && ! has devices_lists_vivid "libcamera:0"; then
    result devices_lists_vivid FAIL "vivid listed but the vimc camera is missing from the libcamera part"
  else
    result devices_lists_vivid PASS "$(line devices_lists_vivid "$CAP: vivid")"
  fi
else
  result devices_lists_vivid FAIL "vivid, YUYV, 640x480 or the output node missing from the listing"
fi

step "device removal"
# 9. Last, as it takes vivid away: the device removed mid-stream. rmmod is
#    refused while a node is open (the open file holds the module), so the
#    device is unbound from its driver through sysfs, as a USB unplug does;
#    then the module is unloaded. The run must end within a second with a
#    message naming the device, its output complete up to there.
VIVID_DEV=$(basename "$(readlink -f "/sys/class/video4linux/$(basename "$CAP")/device")")
"$PROBE" --source "v4l2:$CAP" --fps 25 --pipeline --frames 0 --out /tmp/removed.jsonl --ready-file /tmp/removed.ready \
  --ready-after 20 --timeout 120 > /tmp/device_removed.log 2>&1 &
pid=$!
i=0
while [ ! -e /tmp/removed.ready ] && [ $i -lt 150 ]; do sleep 0.2; i=$((i + 1)); done
t0=$(date +%s%N); u0=$(uptime_s)
echo "$VIVID_DEV" > /sys/bus/platform/drivers/vivid/unbind
u1=$(uptime_s)
wait $pid
rc=$?
t1=$(date +%s%N); u2=$(uptime_s)
exit_ms=$(( (t1 - t0) / 1000000 ))
sed "s/^/[device_removed] /" /tmp/device_removed.log
# The message is printed when the pipeline has ended; its clock (monotonic)
# is /proc/uptime's here, so compare the two.
t_end=$(sed -n 's/^pipeline ended at monotonic \([0-9.]*\) s$/\1/p' /tmp/device_removed.log)
ms=$(awk -v a="$u0" -v b="${t_end:-1e9}" 'BEGIN { printf "%d", (b - a) * 1000 }')
echo "[device_removed] unbind of $VIVID_DEV at $u0 s (write returned at $u1 s), error reported at ${t_end:-?} s" \
  "($ms ms), process exit $rc at $u2 s ($exit_ms ms)"
rmmod vivid > /tmp/rmmod.log 2>&1; rmmod_rc=$?
lines=$(cat /tmp/removed.jsonl 2>/dev/null | wc -l)
if [ $rc -ne 3 ]; then
  result device_removed FAIL "exit status $rc, expected 3 (source error); $(line device_removed 'error')"
elif ! has device_removed "error: v4l2:$CAP: device vanished"; then
  result device_removed FAIL "message does not name the device: $(line device_removed 'error')"
elif [ "$ms" -ge 1000 ]; then
  result device_removed FAIL "the error came $ms ms after the unbind (limit 1000 ms)"
elif ! has device_removed "complete lines"; then
  result device_removed FAIL "output not valid up to the removal: $(line device_removed 'output not valid')"
elif [ "$lines" -lt 20 ]; then
  result device_removed FAIL "only $lines lines before the removal"
elif [ $rmmod_rc -ne 0 ]; then
  result device_removed FAIL "rmmod vivid after the run failed: $(cat /tmp/rmmod.log)"
else
  result device_removed PASS "error $ms ms after the unbind (process gone after $exit_ms ms): '$(line device_removed 'error:' | sed 's/^.*error: //')'; $lines complete lines; vivid unloaded"
fi

echo "guest: $fails check(s) failed"
[ $fails -eq 0 ]
