#!/usr/bin/env bash
# ctest consumer_install: `cmake --install` of this build into a temporary
# prefix, what it holds, tests/consumer configured and built against it with
# find_package(digiteyes) and run; the same main.cpp built with pkg-config
# (digiteyes-synth.pc) and run on a few frames; the installed executable and
# Python module finding their data in PREFIX/share/digiteyes.
#   tests/consumer/run.sh BUILD_DIR SOURCE_DIR PYTHON PYTHON_INSTALL_DIR (PYTHON "": no module)
set -euo pipefail
build=$1 src=$2 python=$3 pydir=${4:-lib/python3/dist-packages}
tmp=$(mktemp -d "${TMPDIR:-/tmp}/digiteyes-consumer.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
P=$tmp/prefix
unset DIGITEYES_DATA  # the installed code must find its data itself

# README's "Use from C++" code: every line of it is in the consumer's files (they cannot drift).
awk '/^## Use from C\+\+/{s=1;next} /^## /{s=0} s&&/^```(cmake|cpp)/{c=1;next} s&&/^```/{c=0} s&&c' "$src/README.md" |
  sed 's/^ *//; s/ *$//' | grep -vx -e '' -e '// \.\.\.' >"$tmp/readme-lines"
[[ -s $tmp/readme-lines ]] || { echo "consumer_install: README.md has no C++ example under '## Use from C++'" >&2; exit 1; }
while IFS= read -r line; do
  sed 's/^ *//' "$src/tests/consumer/main.cpp" "$src/tests/consumer/CMakeLists.txt" | grep -qxF -- "$line" ||
    { echo "consumer_install: README.md's C++ line is not in tests/consumer: $line" >&2; exit 1; }
done <"$tmp/readme-lines"

cmake --install "$build" --prefix "$P" >"$tmp/install.log"
libdir=$(sed -n 's/^libdir=\${prefix}\///p' "$build/core/package/digiteyes.pc")
for f in "$libdir/libdigiteyes_core.a" "$libdir/libdigiteyes_detect.a" "$libdir/libdigiteyes_synth.a" \
  include/digiteyes/core/tracker.hpp include/digiteyes/core/detect/guided_tracker.hpp \
  include/digiteyes/core/synth/scenarios.hpp "$libdir/cmake/digiteyes/digiteyesConfig.cmake" \
  "$libdir/cmake/digiteyes/digiteyesConfigVersion.cmake" "$libdir/cmake/digiteyes/digiteyesTargets.cmake" \
  "$libdir/pkgconfig/digiteyes.pc" share/digiteyes/models/full-hand.yaml share/digiteyes/camera-640x480.yaml \
  share/digiteyes/models/mediapipe-hands/palm_detection.onnx share/digiteyes/models/mediapipe-hands/LICENSE \
  bin/digiteyes; do
  [[ -e $P/$f ]] || { echo "consumer_install: $P/$f not installed" >&2; exit 1; }
done
if [[ -e $P/include/digiteyes/core/eval ]]; then echo "consumer_install: core/eval headers installed" >&2; exit 1; fi

# 1. find_package
cmake -S "$src/tests/consumer" -B "$tmp/build" -DCMAKE_PREFIX_PATH="$P" -DCMAKE_BUILD_TYPE=Release >"$tmp/configure.log" ||
  { cat "$tmp/configure.log" >&2; exit 1; }
cmake --build "$tmp/build" -j2 >"$tmp/build.log" || { cat "$tmp/build.log" >&2; exit 1; }
"$tmp/build/consumer" 30

# 2. pkg-config (relocatable .pc files: the prefix comes from their folder)
export PKG_CONFIG_PATH=$P/$libdir/pkgconfig
datadir=$(pkg-config --variable=pkgdatadir digiteyes)
[[ $(realpath "$datadir") == $(realpath "$P/share/digiteyes") ]] ||
  { echo "consumer_install: pkgdatadir is $datadir, not $P/share/digiteyes" >&2; exit 1; }
# shellcheck disable=SC2046  # pkg-config's flags are words
c++ -std=c++20 -O1 -DCONSUMER_DATA_DIR="\"$datadir\"" "$src/tests/consumer/main.cpp" -o "$tmp/consumer-pc" \
  $(pkg-config --cflags --libs digiteyes-synth)
"$tmp/consumer-pc" 5

# 3. the installed executable and module find PREFIX/share/digiteyes
"$P/bin/digiteyes" track --source synth:seed-curl --max-frames 3 --detector off --quiet --out "$tmp/track.jsonl"
[[ $(wc -l <"$tmp/track.jsonl") -eq 3 ]] || { echo "consumer_install: installed digiteyes wrote no 3 lines" >&2; exit 1; }
if [[ -n $python ]]; then
  got=$(PYTHONPATH=$P/$pydir "$python" -c 'import digiteyes; print(digiteyes.__file__); print(digiteyes.data_dir())')
  echo "$got"
  [[ $(sed -n 1p <<<"$got") == "$P/$pydir"/digiteyes* ]] ||
    { echo "consumer_install: the module imported is not the installed one" >&2; exit 1; }
  [[ $(realpath "$(sed -n 2p <<<"$got")") == $(realpath "$P/share/digiteyes") ]] ||
    { echo "consumer_install: the installed module's data_dir is not $P/share/digiteyes" >&2; exit 1; }
fi
echo "consumer_install: passed (prefix $P)"
