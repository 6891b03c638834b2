#!/usr/bin/env bash
# The JSON lines of every synthetic scenario, tracked with the defaults, are
# the ones stored in tests/track-digests.txt (issue 19: a reorganisation of
# the code changes no output). Timing fields (*ms, latency) are left out; the
# rest of each line is hashed as parsed JSON with sorted keys.
#   tests/track_digests.sh BIN [--update]
# A change of the tracker's behaviour that is meant updates the file with
# --update, and says so in its commit.
set -euo pipefail
bin=$1
update=${2:-}
here=$(cd "$(dirname "$0")" && pwd)
stored=$here/track-digests.txt
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
now=$work/digests.txt
for s in seed-curl full-hand stop-gesture fast clutter; do
  "$bin" synth --scenario "$s" --out "$work/$s" >/dev/null
  "$bin" track --source "$work/$s" --out "$work/$s.jsonl" --quiet
  /usr/bin/python3 - "$work/$s.jsonl" "$s" >>"$now" <<'PY'
import hashlib, json, sys
h = hashlib.sha256()
n = 0
for line in open(sys.argv[1], encoding="utf-8"):
    r = json.loads(line)
    for k in [k for k in r if k.endswith("ms")]:
        del r[k]
    h.update(json.dumps(r, sort_keys=True).encode() + b"\n")
    n += 1
print(f"{sys.argv[2]} {n} {h.hexdigest()}")
PY
done
if [[ $update == --update ]]; then
  cp "$now" "$stored"
  cat "$stored"
  exit 0
fi
if ! diff -u "$stored" "$now"; then
  echo "the tracked JSON lines changed (tests/track-digests.txt); if that is meant: tests/track_digests.sh BIN --update" >&2
  exit 1
fi
