#!/usr/bin/env bash
# Fuzzes the BVH reader with libFuzzer (clang-14, AddressSanitizer + UBSan) for N seconds.
#
#   scripts/fuzz.sh [SECONDS]        default 300
#
# Configures the `fuzz` preset (build/fuzz), builds only bvh_fuzz, and runs it on a working
# corpus in build/fuzz/corpus-bvh seeded from the regression corpus tests/fuzz/corpus/bvh (which
# it reads but never writes). Any crash, leak, sanitizer report, timeout (10 s per input) or
# allocation over 128 MB stops the run and leaves the input in build/fuzz/artifacts/. Fix the
# bug, then add the input to tests/fuzz/corpus/bvh/ as crash_<what>.bvh: the normal test suite
# replays that folder (ctest -R fuzz.bvh_corpus_replay). The folder holds seed_* (written by
# hand), cov_* (inputs the fuzzer found that add coverage over the seeds, from
#   bvh_fuzz -merge=1 DIR_WITH_THE_CORPUS build/fuzz/corpus-bvh) and crash_* files.
# Environment: FVV_JOBS (build parallelism, default: all cores), FVV_FUZZ_FORK (run N fuzzing
# processes in parallel with -fork=N; default: one).
set -euo pipefail

seconds=${1:-300}
if ! [[ $seconds =~ ^[0-9]+$ ]] || ((seconds == 0)); then
  echo "fuzz.sh: SECONDS must be a positive whole number, got '$seconds'" >&2
  exit 2
fi
root=$(cd "$(dirname "$0")/.." && pwd)
build=$root/build/fuzz
command -v clang++-14 >/dev/null || {
  echo "fuzz.sh: clang++-14 is missing; run scripts/deps.sh" >&2
  exit 1
}

(cd "$root" && cmake --preset fuzz >/dev/null)
cmake --build "$build" --target bvh_fuzz -j "${FVV_JOBS:-$(nproc)}"

work=$build/corpus-bvh
artifacts=$build/artifacts
mkdir -p "$work" "$artifacts"
args=(-max_total_time="$seconds" -max_len=16384 -timeout=10 -rss_limit_mb=2048
      -malloc_limit_mb=128 -dict="$root/tests/fuzz/bvh.dict" -artifact_prefix="$artifacts/"
      -print_final_stats=1)
if [[ -n ${FVV_FUZZ_FORK:-} ]]; then args+=(-fork="$FVV_FUZZ_FORK"); fi
echo "fuzz.sh: fuzzing the BVH reader for ${seconds} s (artifacts: $artifacts)" >&2
"$build/tests/fuzz/bvh_fuzz" "${args[@]}" "$work" "$root/tests/fuzz/corpus/bvh"
