#!/bin/sh
# Reports one check of the live-view session (live_ui_driver writes one file
# per check: PASS, FAIL or SKIP on the first line, details after).
# Exit 0 pass, 1 fail, 77 skipped (ctest's SKIP_RETURN_CODE).
f="$1"
if [ ! -f "$f" ]; then
  echo "no result file $f: the ui_live_session test did not run"
  exit 1
fi
status=$(head -n 1 "$f")
tail -n +2 "$f"
case "$status" in
  PASS) exit 0 ;;
  SKIP) echo "SKIPPED"; exit 77 ;;
  *) exit 1 ;;
esac
