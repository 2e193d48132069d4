#!/usr/bin/env bash
# Render-core benchmark: pixel-samples/s, rays/s and the kernel-busy
# fraction of pt, lt and ibpt on cornell-glass and glasses (../shared/scenes)
# at 64x64, 256x256 and each scene's own size, on 1 and 2 PoCL devices,
# every row the same number of paths (PATHS, default 2^20: spp = PATHS /
# pixels), ROUNDS rounds interleaved (default 5; medians and the rounds'
# range), then whether issue 11's two criteria hold (64x64 no slower per
# pixel-sample than 256x256; kernel busy above 90% at 256x256); the same
# at an equal 16 spp on one device (a small film's render is then short:
# its fixed costs); the scaling of two one-thread devices, the LT splat
# variants and the BVH build time for 1M triangles, one round each.
# Writes bench/results/render-<host>.md.
# usage: [PATHS=N] [ROUNDS=R] bench/run_render_bench.sh [SPP]   (SPP: the one-round sections, default 16)
set -euo pipefail
cd "$(dirname "$0")/.."
spp=${1:-16}
paths=${PATHS:-1048576}
rounds=${ROUNDS:-5}
shared=${IBPT_SHARED_DIR:-../shared}
scenes=("$shared/scenes/cornell-glass.json" "$shared/scenes/glasses.json")
cmake -S . -B build-bench -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build-bench -j"$(nproc)" --target render_bench > /dev/null
export IBPT_CACHE_DIR=$PWD/build-bench/kernel-cache
bench=build-bench/bench/render_bench
mkdir -p bench/results
out=bench/results/render-$(hostname -s).md
{
  echo "# Render benchmark, $(date -u +%Y-%m-%d)"
  echo
  echo "Machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores, $(free -g | awk '/Mem:/{print $2}') GiB; $(uname -sr)."
  echo "Command: \`PATHS=$paths ROUNDS=$rounds bench/run_render_bench.sh $spp\` (Release build) at $(git rev-parse --short HEAD), $(date -u +%H:%M) UTC."
  echo
  echo "## Film sizes: the same $paths paths per row, $rounds rounds, two PoCL devices (POCL_DEVICES=\"pthread pthread\")"
  echo
  POCL_DEVICES="pthread pthread" $bench --paths "$paths" --rounds "$rounds" --no-bvh \
    --size 64x64,256x256,own "${scenes[@]}"
  echo
  echo "## Film sizes at an equal $spp spp, $rounds rounds, one PoCL device"
  echo
  POCL_DEVICES="pthread" $bench --spp "$spp" --rounds "$rounds" --no-bvh --max-devices 1 \
    --size 64x64,256x256 "${scenes[0]}"
  echo
  echo "## Two PoCL devices of one thread each (POCL_MAX_PTHREAD_COUNT=1): scaling from 1 to 2 devices"
  echo
  POCL_DEVICES="pthread pthread" POCL_MAX_PTHREAD_COUNT=1 $bench --spp "$spp" "${scenes[@]}"
  echo
  echo "## Splatting in the LT pass: compare-and-swap (default) against the exchange variant"
  echo
  echo "Default (atomic_cmpxchg on the float bits):"
  echo
  POCL_DEVICES="pthread" $bench --spp "$spp" --only lt --no-bvh --max-devices 1 "${scenes[@]}"
  echo
  echo "Exchange variant (IBPT_KERNEL_DEFINES=-DIBPT_SPLAT_XCHG):"
  echo
  IBPT_KERNEL_DEFINES=-DIBPT_SPLAT_XCHG POCL_DEVICES="pthread" $bench --spp "$spp" --only lt --no-bvh \
    --max-devices 1 "${scenes[@]}"
} | tee "$out"
echo "wrote $out"
