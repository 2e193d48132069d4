#!/usr/bin/env bash
# Where an ibpt render's time goes beyond its rays (bench/ibpt_cost.c) on
# glasses and cornell-glass (../shared/scenes): the PT map's host time,
# CPU and device time per ray of pt and ibpt (with and without the map),
# interleaved rounds, and each pass alone by map on one PoCL thread.
# usage: bench/run_ibpt_cost.sh [SPP] [ROUNDS]   (default 16 3); prints markdown
set -euo pipefail
cd "$(dirname "$0")/.."
spp=${1:-16}
rounds=${2:-3}
shared=${IBPT_SHARED_DIR:-../shared}
b=${IBPT_BENCH_BUILD:-build}
cmake --build "$b" -j2 --target ibpt_cost > /dev/null
echo "Machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores; load $(cut -d' ' -f1-3 /proc/loadavg) at the start."
for s in glasses cornell-glass; do
  echo
  echo "### $s: two PoCL devices (POCL_DEVICES=\"pthread pthread\")"
  echo
  POCL_DEVICES="pthread pthread" "$b"/bench/ibpt_cost "$shared/scenes/$s.json" "$spp" "$rounds" |
    sed '/^One pass alone/,$d'
  echo
  echo "### $s: one PoCL device of one thread (POCL_MAX_PTHREAD_COUNT=1)"
  echo
  POCL_DEVICES=pthread POCL_MAX_PTHREAD_COUNT=1 "$b"/bench/ibpt_cost "$shared/scenes/$s.json" "$spp" 0 |
    sed -n '/^One pass alone/,$p'
done
