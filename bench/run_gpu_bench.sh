#!/usr/bin/env bash
# One command for a machine with a GPU: builds (Release), lists the OpenCL
# devices, runs the render benchmark on the first device at 64x64, 256x256
# and 1920x1080 for pt, lt and ibpt (cornell-glass), every size the same
# PATHS paths (default 2^22: spp = PATHS / pixels, as
# bench/run_render_bench.sh), ROUNDS rounds (default 3; medians, range,
# kernel busy and issue 11's two criteria), the furnace test and the
# device tests, and prints one table; writes it to
# bench/results/gpu-<device>.md. Runs on PoCL as well (a dry run).
# usage: [PATHS=N] [ROUNDS=R] bench/run_gpu_bench.sh [SPP]   (SPP: the regeneration rows, default 16)
set -euo pipefail
cd "$(dirname "$0")/.."
spp=${1:-16}
paths=${PATHS:-4194304}
rounds=${ROUNDS:-3}
shared=${IBPT_SHARED_DIR:-../shared}
scene=$shared/scenes/cornell-glass.json
[ -f "$scene" ] || scene=scenes/cornell-caustic.json
[ -x /usr/bin/cmake ] || bash deploy/install-deps.sh > /dev/null
cmake -S . -B build-gpu -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build-gpu -j"$(nproc)" --target render_bench test_kernels test_render test_mis test_regen ibpt-render > /dev/null
export IBPT_CACHE_DIR=$PWD/build-gpu/kernel-cache
# test_render compares 1 and 2 devices: PoCL adds two CPU devices where it is
# installed (after the GPU platform in the ICD order).
export POCL_DEVICES=${POCL_DEVICES:-"pthread pthread"}
devices=$(clinfo -l 2> /dev/null || true)
device=$( (clinfo --raw 2> /dev/null | sed -n 's/.*CL_DEVICE_NAME *//p' | head -n 1) || true)
slug=$(echo "${device:-unknown}" | tr -c 'A-Za-z0-9\n' '-' | tr -s '-' | sed 's/^-//; s/-$//' | tr 'A-Z' 'a-z')
mkdir -p bench/results
out=bench/results/gpu-${slug:-unknown}.md
log=$(mktemp)
{
  echo "# GPU benchmark, $(date -u +%Y-%m-%d)"
  echo
  echo "Command: \`PATHS=$paths ROUNDS=$rounds bench/run_gpu_bench.sh $spp\` (Release build, first OpenCL device, scene \`$(basename "$scene")\`)."
  echo "Host: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores."
  echo
  echo '```'
  echo "$devices"
  echo '```'
  echo
  echo "### 64x64, 256x256 and 1920x1080, $paths paths per row"
  echo
  build-gpu/bench/render_bench --paths "$paths" --rounds "$rounds" --no-bvh \
    --size 64x64,256x256,1920x1080 --max-devices 1 "$scene"
  echo
  # Path regeneration (issue 11): the same render without and with it
  # (the GPU default is with it; bench/results/path-regen-vm.md has the model).
  for regen in 0 1; do
    echo "### 256x256, IBPT_REGEN=$regen"
    echo
    IBPT_REGEN=$regen build-gpu/bench/render_bench --spp "$spp" --no-bvh --size 256x256 --max-devices 1 "$scene"
    echo
  done
  echo "### Tests on the device"
  echo
  echo "| test | result | seconds |"
  echo "|---|---|---|"
  for t in test_kernels test_render test_mis test_regen; do
    t0=$(date +%s.%N)
    if IBPT_SOURCE_DIR=$PWD IBPT_SHARED_DIR=$shared build-gpu/tests/$t > "$log" 2>&1; then r=passed; else r="FAILED: $(tail -n 1 "$log")"; fi
    echo "| $t | $r | $(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }') |"
  done
} | tee "$out"
rm -f "$log"
echo "wrote $out"
