#!/usr/bin/env bash
# Render-core benchmark: samples/s and rays/s on cornell-glass and glasses
# (../shared/scenes) at their own resolution for 1 and 2 PoCL devices, and
# the BVH build time for 1M triangles. Writes bench/results/render-<host>.md.
# usage: bench/run_render_bench.sh [SPP]
set -euo pipefail
cd "$(dirname "$0")/.."
spp=${1:-16}
shared=${IBPT_SHARED_DIR:-../shared}
cmake -S . -B build-bench -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build-bench -j"$(nproc)" --target render_bench > /dev/null
mkdir -p bench/results
out=bench/results/render-$(hostname -s).md
{
  echo "# Render benchmark, $(date -u +%Y-%m-%d)"
  echo
  echo "Machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores, $(free -g | awk '/Mem:/{print $2}') GiB; $(uname -sr)."
  echo "Command: \`bench/run_render_bench.sh $spp\` (Release build; spp per technique)."
  echo
  echo "## Two PoCL devices sharing all cores (POCL_DEVICES=\"pthread pthread\")"
  echo
  POCL_DEVICES="pthread pthread" build-bench/bench/render_bench --spp "$spp" \
    "$shared/scenes/cornell-glass.json" "$shared/scenes/glasses.json"
  echo
  echo "## Two PoCL devices of one thread each (POCL_MAX_PTHREAD_COUNT=1): scaling from 1 to 2 devices"
  echo
  POCL_DEVICES="pthread pthread" POCL_MAX_PTHREAD_COUNT=1 build-bench/bench/render_bench --spp "$spp" \
    "$shared/scenes/cornell-glass.json" "$shared/scenes/glasses.json"
  echo
  echo "## Splatting in the LT pass: compare-and-swap (default) against the exchange variant"
  echo
  echo "Default (atomic_cmpxchg on the float bits):"
  echo
  POCL_DEVICES="pthread" build-bench/bench/render_bench --spp "$spp" --only lt --no-bvh \
    "$shared/scenes/cornell-glass.json" "$shared/scenes/glasses.json"
  echo
  echo "Exchange variant (IBPT_KERNEL_DEFINES=-DIBPT_SPLAT_XCHG):"
  echo
  IBPT_KERNEL_DEFINES=-DIBPT_SPLAT_XCHG POCL_DEVICES="pthread" build-bench/bench/render_bench --spp "$spp" \
    --only lt --no-bvh "$shared/scenes/cornell-glass.json" "$shared/scenes/glasses.json"
} | tee "$out"
echo "wrote $out"
