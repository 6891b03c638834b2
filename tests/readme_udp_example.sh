#!/usr/bin/env bash
# ctest readme_udp_example: the README's "Stream the pose over UDP" example
# run as it stands there (its python block as receive.py, its sh block as the
# commands), on a free loopback port instead of 5005 (another run may hold
# that one), with the digiteyes of this build first on PATH. The receiver
# must print one line per frame, in frame order, for every line of the file.
#   tests/readme_udp_example.sh ROOT BUILD_APP_DIR
set -euo pipefail
root=$1
app_dir=$2
work=$(mktemp -d)
pg=""
cleanup() {
  [[ -n $pg ]] && kill -- -"$pg" 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT
# The fenced blocks of the section, in order: python first, then sh.
python3 - "$root/README.md" "$work" <<'PY'
import re, sys
text = open(sys.argv[1]).read()
sec = text.split("## Stream the pose over UDP", 1)[1].split("\n## ", 1)[0]
blocks = re.findall(r"```(\w+)\n(.*?)```", sec, re.S)
kinds = [k for k, _ in blocks]
assert kinds == ["python", "sh"], f"expected a python and a sh block, found {kinds}"
open(sys.argv[2] + "/receive.py", "w").write(blocks[0][1])
open(sys.argv[2] + "/commands.sh", "w").write(blocks[1][1])
PY
port=$(python3 -c 'import socket; s=socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
grep -q 5005 "$work/receive.py" && grep -q 5005 "$work/commands.sh" || { echo "the example no longer uses port 5005" >&2; exit 1; }
sed -i "s/5005/$port/g" "$work/receive.py" "$work/commands.sh"
cd "$work"
# Its own process group, so the receiver the example leaves running can be stopped.
PATH="$app_dir:$PATH" PYTHONUNBUFFERED=1 setsid bash -e commands.sh >out.txt 2>err.txt &
pg=$!
wait "$pg" || { echo "the README's commands failed:" >&2; cat err.txt >&2; exit 1; }
sleep 1  # the last datagrams
kill -- -"$pg" 2>/dev/null || true
pg=""
frames=$(wc -l < seed-curl.jsonl)
printed=$(grep -cE '^[0-9]+ (True|False) ' out.txt || true)
echo "README example: $frames lines tracked, $printed printed by the receiver on port $port"
[[ $frames -gt 0 && $printed -eq $frames ]] || { echo "receiver output:" >&2; head -5 out.txt >&2; exit 1; }
# In frame order, every frame.
python3 - <<'PY'
import json
want = [json.loads(l)["frame"] for l in open("seed-curl.jsonl")]
got = [int(l.split()[0]) for l in open("out.txt") if l.split() and l.split()[0].isdigit()]
assert got == want, f"frames out of order or missing: {got[:10]}... vs {want[:10]}..."
PY
echo "ok"
