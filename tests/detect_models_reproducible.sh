#!/usr/bin/env bash
# The shipped hand networks (data/models/mediapipe-hands/*.onnx) must be byte for
# byte what scripts/convert-hand-models writes from the upstream files in
# ../shared/models/mediapipe-hands (skipped, exit 77, when those are not here).
set -euo pipefail
root=$1
src=$root/../shared/models/mediapipe-hands
if [[ ! -f $src/palm_detection.onnx || ! -f $src/hand_landmark.onnx ]]; then
  echo "SKIPPED: $src: the upstream ONNX files are not here"
  exit 77
fi
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
/usr/bin/python3 "$root/scripts/convert-hand-models" "$src" "$out"
status=0
for f in palm_detection.onnx hand_landmark.onnx; do
  if cmp -s "$out/$f" "$root/data/models/mediapipe-hands/$f"; then
    echo "same: $f"
  else
    echo "DIFFERENT: data/models/mediapipe-hands/$f is not what scripts/convert-hand-models makes" >&2
    status=1
  fi
done
# And a changed upstream file must give a different output (the check can fail).
cp "$src/hand_landmark.onnx" "$out/changed.onnx"
/usr/bin/python3 - "$out/changed.onnx" <<'PY'
import sys, onnx
m = onnx.load(sys.argv[1])
m.graph.initializer[0].raw_data = bytes(reversed(m.graph.initializer[0].raw_data))
onnx.save(m, sys.argv[1])
PY
mkdir -p "$out/changed"
cp "$out/changed.onnx" "$out/changed/hand_landmark.onnx"
cp "$src/palm_detection.onnx" "$out/changed/palm_detection.onnx"
/usr/bin/python3 "$root/scripts/convert-hand-models" "$out/changed" "$out/changed-out" >/dev/null
if cmp -s "$out/changed-out/hand_landmark.onnx" "$root/data/models/mediapipe-hands/hand_landmark.onnx"; then
  echo "a changed upstream file gave the same output: the comparison cannot fail" >&2
  status=1
fi
exit $status
