#!/usr/bin/env bash
# data/models/mediapipe-hands-{full,lite}/hand_landmark.onnx must be byte for
# byte what scripts/convert-landmark-tflite writes from the shipped TFLite file
# beside each; a TFLite file with one weight changed must convert to a different
# graph, and a file that is not TFLite must be refused with its name.
set -euo pipefail
root=$1
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
for kind in full lite; do
  dir=$root/data/models/mediapipe-hands-$kind
  /usr/bin/python3 "$root/scripts/convert-landmark-tflite" "$dir/hand_landmark_$kind.tflite" "$out/$kind.onnx"
  if ! cmp -s "$out/$kind.onnx" "$dir/hand_landmark.onnx"; then
    echo "DIFFERENT: $dir/hand_landmark.onnx is not what scripts/convert-landmark-tflite makes" >&2
    exit 1
  fi
  echo "same: mediapipe-hands-$kind/hand_landmark.onnx"
  # One byte in the middle of the file (inside the weights, most of it) changed.
  cp "$dir/hand_landmark_$kind.tflite" "$out/changed.tflite"
  size=$(stat -c %s "$out/changed.tflite")
  printf '\x5a' | dd of="$out/changed.tflite" bs=1 seek=$((size / 2)) conv=notrunc status=none
  /usr/bin/python3 "$root/scripts/convert-landmark-tflite" "$out/changed.tflite" "$out/c.onnx"
  if cmp -s "$out/c.onnx" "$dir/hand_landmark.onnx"; then
    echo "a changed $kind TFLite file converted to the shipped graph: the check cannot fail" >&2
    exit 1
  fi
  echo "a changed $kind file gives another graph"
done
dir=$root/data/models/mediapipe-hands-full
head -c 4096 "$dir/palm_detection.onnx" > "$out/not.tflite"
if msg=$(/usr/bin/python3 "$root/scripts/convert-landmark-tflite" "$out/not.tflite" "$out/n.onnx" 2>&1); then
  echo "a file that is not TFLite was converted" >&2
  exit 1
fi
[[ $msg == *"not.tflite: not a TensorFlow Lite file"* ]] || { echo "unclear refusal: $msg" >&2; exit 1; }
[[ ! -e $out/n.onnx ]] || { echo "a refused conversion left an output file" >&2; exit 1; }
echo "refused: $msg"
