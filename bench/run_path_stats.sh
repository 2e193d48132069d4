#!/usr/bin/env bash
# Rays and connections per PT and LT sample by kind on cornell-glass and
# glasses, and scenes/direct-light.json (its lamp panel left to VI) (bench/path_stats.c: the kernels' own path code on the host,
# deterministic counts, no timings). Prints the counts.
# usage: bench/run_path_stats.sh [BUILD_DIR] [SPP]   (default build-bench, 1)
set -euo pipefail
cd "$(dirname "$0")/.."
b=${1:-build-bench}
spp=${2:-1}
shared=${IBPT_SHARED_DIR:-../shared}
[ -f "$b/CMakeCache.txt" ] || cmake -S . -B "$b" -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build "$b" -j2 --target path_stats > /dev/null
for s in "$shared/scenes/cornell-glass" "$shared/scenes/glasses" scenes/direct-light; do
  for t in pt lt; do
    "$b"/bench/path_stats "$s.json" "$t" "$spp"
    echo
  done
done
