#!/usr/bin/env bash
# README quick start, command 2 (and what .ci/run calls): install, build, run the whole suite.
# Release build with warnings as errors, then the unit tests again under ASan/UBSan.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=$(nproc)
bash scripts/build.sh release
# Real peers for the glTF output (Khronos validator, three.js), pinned in tests/js/package-lock.json.
if command -v npm >/dev/null; then
  npm ci --prefix tests/js --no-audit --no-fund --loglevel=error
fi
ctest --preset release -j "$jobs"
bash scripts/build.sh debug
ctest --preset debug -j "$jobs" -L unit
