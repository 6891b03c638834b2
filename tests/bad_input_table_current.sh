#!/usr/bin/env bash
# docs/bad-input.md is what scripts/bad-input-table prints with this build:
# every message in the table is the one the program gives today.
#   tests/bad_input_table_current.sh BIN SOURCE_DIR
set -euo pipefail
bin=$1 src=$2
if ! diff -u "$src/docs/bad-input.md" <("$src/scripts/bad-input-table" --bin "$bin"); then
  echo "docs/bad-input.md is out of date: run scripts/bad-input-table --out docs/bad-input.md" >&2
  exit 1
fi
