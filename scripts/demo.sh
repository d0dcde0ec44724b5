#!/usr/bin/env bash
# README quick start, command 1: install, build, and run the main job on its embedded default.
# Usage: scripts/demo.sh [fvv demo options, e.g. --out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh release
exec ./build/release/processor/fvv demo "$@"
