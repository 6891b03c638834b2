#!/usr/bin/env bash
# The tracker library (digiteyes_core) holds no ground truth and no evaluation
# (issue 19): none of core/synth's or core/eval's objects is a member, and no
# symbol of theirs is defined in it or needed by it.
# And no file under core/ includes a header of capture/, ui/ or app/ (the
# layers: core is below them all).
#   tests/core_link_check.sh LIBDIGITEYES_CORE.a [SOURCE_DIR]
set -euo pipefail
lib=$1
src=${2:-}
if [[ -n $src ]]; then
  up=$(grep -rnE '^\s*#\s*include\s+"(capture|ui|app)/' "$src/core" || true)
  if [[ -n $up ]]; then
    echo "core/ includes headers of the layers above it:" >&2
    printf '%s\n' "$up" >&2
    exit 1
  fi
fi
members=$(ar t "$lib")
bad=$(printf '%s\n' "$members" | grep -E '^(render|scenarios|board_render|eval|plot)\.cpp\.o$' || true)
if [[ -n $bad ]]; then
  echo "$lib holds objects of core/synth or core/eval: $bad" >&2
  exit 1
fi
# Their API by name: defined or undefined anywhere in the tracker library.
pattern='digiteyes::(HandRenderer|SyntheticSequence|RendererData|fillTruthRecord|scenarios\(|scenarioInfo|renderChessboard|chessboardCorners|evaluateFiles|evaluate\(|formatEvalTable|evalToJson|writeEvalPlots|renderPlot|plotGrid|writePlotPng|niceTicks)'
hits=$(nm -C "$lib" | grep -E "$pattern" || true)
if [[ -n $hits ]]; then
  echo "$lib defines or needs ground-truth / evaluation code:" >&2
  printf '%s\n' "$hits" | head -20 >&2
  exit 1
fi
echo "$lib: $(printf '%s\n' "$members" | wc -l) objects, none of core/synth or core/eval"
