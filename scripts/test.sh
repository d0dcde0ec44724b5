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
# Only the unit tests' executables under the sanitizers (the CLI, daemon and benchmarks are not
# run there), as a unity build (the debug preset: a target's files compiled in batches, about
# 40 % less CPU than file by file); a unit-test executable missing from the unit_tests target
# would be skipped silently, so the two builds must list the same unit tests.
bash scripts/build.sh debug unit_tests
n_release=$(ctest --preset release -L unit -N | grep -c "Test *#")
n_debug=$(ctest --preset debug -L unit -N | grep -c "Test *#")
if [[ $n_release != "$n_debug" ]]; then
  echo "scripts/test.sh: the release build has $n_release unit tests, the debug build $n_debug:" \
       "add the missing executable to unit_tests in CMakeLists.txt" >&2
  exit 1
fi
ctest --preset debug -j "$jobs" -L unit
