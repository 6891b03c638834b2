#!/bin/sh
# Runs INSIDE the vm-camera-test guest (--hostroot: the host's tree, our build
# included, at the same paths), with vivid loaded as "n_devs=1 node_types=0x101"
# (a capture node and an output node) and, unless $3 = novimc, vimc.
# Prints one "@@RESULT <check> PASS|FAIL|SKIP <message>" line per check for
# run_vm_checks.sh, which turns them into ctest results. Exit 0 = all passed.
#
# usage: guest_checks.sh CAPTURE_PROBE DIGITEYES [vimc|novimc]
HERE=$(cd "$(dirname "$0")" && pwd)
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

# `digiteyes track` output checked line by line (tests/vm/check_jsonl.py; the
# probe's reader when the host has no python3): check FILE MIN [EXACT].
check_jsonl() {
  if [ -x /usr/bin/python3 ]; then /usr/bin/python3 "$HERE/check_jsonl.py" "$@"
  else "$PROBE" --check-jsonl "$1" --min-lines "$2"; fi
}
# The tracker needs a starting pose on vivid's test pattern: the rest pose
# 400 mm in front of a 60 degree camera (tracking quality does not matter here,
# the pipeline does). The 9-DOF model at 320x180 (vivid offers it): under TCG
# the full hand at 640x480 takes over 3 s a frame, this ~0.3 s.
echo '{"state": {"palm_tz": 400}}' > /tmp/vivid_init.json
TRACK_ARGS="--fov 60 --init /tmp/vivid_init.json --model $HERE/../../data/models/two-finger.yaml --size 320x180 --pyramid 2"

# 9. `digiteyes track` on vivid: the whole pipeline (capture thread, ring,
#    tracker thread with the real tracker, JSON-lines writer) for 100 frames.
step "digiteyes track (100 frames)"
if run track_vivid_100 "$DIGITEYES" track --source "v4l2:$CAP" $TRACK_ARGS --max-frames 100 --out /tmp/track.jsonl; then
  if check_jsonl /tmp/track.jsonl 100 100 > /tmp/track_check.log 2>&1; then
    result track_vivid_100 PASS "$(cat /tmp/track_check.log); $(line track_vivid_100 'latency capture->result' | sed 's/^digiteyes: //')"
  else
    result track_vivid_100 FAIL "output: $(cat /tmp/track_check.log)"
  fi
else
  result track_vivid_100 FAIL "exit status $rc: $(line track_vivid_100 'error')"
fi

step "device removal"
# 10. Last, as it takes vivid away: the device removed mid-stream under
#    `digiteyes track` (the real tracker, so the tracker thread is busy when it
#    happens). rmmod is refused while a node is open (the open file holds the
#    module), so the device is unbound from its driver through sysfs, as a USB
#    unplug does; then the module is unloaded. Within a second of the unbind
#    the run must say so with a message naming the device, and its output be
#    complete up to there. Each stderr line is stamped with /proc/uptime as it
#    arrives (stderr is unbuffered), so the time is measured from outside.
VIVID_DEV=$(basename "$(readlink -f "/sys/class/video4linux/$(basename "$CAP")/device")")
stamp() { while IFS= read -r l; do read -r u _ < /proc/uptime; echo "$u $l"; done; }
rm -f /tmp/removed.jsonl
( "$DIGITEYES" track --source "v4l2:$CAP" $TRACK_ARGS --out /tmp/removed.jsonl 2>&1; echo "@@EXIT $?" ) \
  | stamp > /tmp/device_removed.log &
pid=$!
i=0
while [ "$(cat /tmp/removed.jsonl 2>/dev/null | wc -l)" -lt 20 ] && [ $i -lt 600 ]; do sleep 0.2; i=$((i + 1)); done
u0=$(uptime_s)
echo "$VIVID_DEV" > /sys/bus/platform/drivers/vivid/unbind
u1=$(uptime_s)
wait $pid
sed "s/^/[device_removed] /" /tmp/device_removed.log
rc=$(sed -n 's/^[0-9.]* @@EXIT \([0-9]*\)$/\1/p' /tmp/device_removed.log)
t_msg=$(grep -m1 " digiteyes: error: v4l2:$CAP: device vanished" /tmp/device_removed.log | cut -d' ' -f1)
t_exit=$(grep -m1 ' @@EXIT ' /tmp/device_removed.log | cut -d' ' -f1)
ms=$(awk -v a="$u0" -v b="${t_msg:-1e9}" 'BEGIN { printf "%d", (b - a) * 1000 }')
exit_ms=$(awk -v a="$u0" -v b="${t_exit:-1e9}" 'BEGIN { printf "%d", (b - a) * 1000 }')
echo "[device_removed] unbind of $VIVID_DEV at $u0 s (write returned at $u1 s), message at ${t_msg:-?} s" \
  "($ms ms), process exit ${rc:-?} at ${t_exit:-?} s ($exit_ms ms)"
rmmod vivid > /tmp/rmmod.log 2>&1; rmmod_rc=$?
check_jsonl /tmp/removed.jsonl 20 > /tmp/removed_check.log 2>&1; lines_rc=$?
if [ "${rc:-x}" != 2 ]; then
  result device_removed FAIL "exit status ${rc:-?}, expected 2 (source error); $(line device_removed 'error')"
elif [ -z "$t_msg" ]; then
  result device_removed FAIL "no message naming the device: $(line device_removed 'error')"
elif [ "$ms" -ge 1000 ]; then
  result device_removed FAIL "the message came $ms ms after the unbind (limit 1000 ms)"
elif [ $lines_rc -ne 0 ]; then
  result device_removed FAIL "output not valid up to the removal: $(cat /tmp/removed_check.log)"
elif [ $rmmod_rc -ne 0 ]; then
  result device_removed FAIL "rmmod vivid after the run failed: $(cat /tmp/rmmod.log)"
else
  result device_removed PASS "message $ms ms after the unbind, process gone after $exit_ms ms:" \
    "'$(line device_removed 'error:' | sed 's/^.*error: //')'; $(cat /tmp/removed_check.log); vivid unloaded"
fi

echo "guest: $fails check(s) failed"
[ $fails -eq 0 ]
