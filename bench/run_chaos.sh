#!/usr/bin/env bash
# Chaos figures: tests/test_chaos (a daemon and two workers under random
# kill -9 / SIGSTOP of any process, including right after a job's last
# results and right after done) for ROUNDS jobs; writes
# bench/results/chaos-<host>.md.
# usage: bench/run_chaos.sh [ROUNDS]   (default 20)
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-20}
cmake -S . -B build-bench -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build-bench -j"$(nproc)" --target test_chaos ibpt-daemon ibpt-worker > /dev/null
mkdir -p bench/results
out=bench/results/chaos-$(hostname -s).md
table=$(mktemp)
POCL_DEVICES="pthread pthread" IBPT_SOURCE_DIR=$PWD IBPT_CACHE_DIR=$PWD/build-bench/kernel-cache IBPT_CHAOS_REPORT=$table \
  build-bench/tests/test_chaos build-bench/daemon/ibpt-daemon build-bench/worker/ibpt-worker "$rounds" > /dev/null
{
  echo "# Chaos test, $(date -u +%Y-%m-%d)"
  echo
  echo "Machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores; PoCL CPU devices."
  echo "Command: \`bench/run_chaos.sh $rounds\`: a daemon and two workers; each round submits a job (32x32, 64x64 or"
  echo "192x192, 8 to 40 spp per technique) and deals one to three random blows while it runs (kill -9 or SIGSTOP of"
  echo "the daemon or of a worker, for up to 8-9 s, longer than the heartbeat timeout), and one round in two ends with"
  echo "a kill -9 of the daemon right after the last results or right after the job shows done. Every job must end"
  echo "done with exactly the requested counts and an EXR that agrees tile by tile (1e-4) with a clean local render of"
  echo "the same sample indices; every job done earlier must still be done with its counts after the later kills."
  echo
  cat "$table"
} | tee "$out"
rm -f "$table"
echo "wrote $out"
