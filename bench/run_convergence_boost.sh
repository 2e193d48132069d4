#!/usr/bin/env bash
# Issue 11's equal-time figure: MSE against a high-spp reference of MIS PT,
# IBPT before (no PT multiplier map, LE of one segment) and IBPT now (map
# with K, the light seen directly left to VI), by region (LT-carried
# caustic, a box around a caustic and the glass that shows it, pixels that
# see a specular surface first, whole image), on cornell-glass
# (../shared/scenes) and scenes/hidden-caustic.json (a caustic seen only
# through a glass sphere); one run, interleaved per row. Writes
# bench/results/convergence-boost-HOST.md.
# usage: bench/run_convergence_boost.sh [REF_SPP] [MAX_SPP] [K]
# (IBPT_CONV_SIZE=WxH renders both scenes at that film size; the boxes
# below are for 256x256 and scaled to it.)
set -euo pipefail
cd "$(dirname "$0")/.."
ref=${1:-512}
max=${2:-16}
k=${3:-4}
shared=${IBPT_SHARED_DIR:-../shared}
# IBPT_BENCH_BUILD=DIR uses an existing build tree instead of build-bench.
b=${IBPT_BENCH_BUILD:-build-bench}
[ -n "${IBPT_BENCH_BUILD:-}" ] || cmake -S . -B "$b" -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build "$b" -j"$(nproc)" --target convergence_boost > /dev/null
mkdir -p bench/results
host=$(hostname -s)
out=bench/results/convergence-boost-$host.md
{
  echo "# Equal-time convergence, issue 11 (per-pixel PT multiplier map), $(date -u +%Y-%m-%d)"
  echo
  echo "Machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg) at the start; OpenCL on PoCL."
  echo "Command: \`bench/run_convergence_boost.sh $ref $max $k\`, ratio ${IBPT_RATIO:-1:1}."
  size=${IBPT_CONV_SIZE:-256x256}
  sx=${size%x*}
  box() { # x0 y0 x1 y1 at 256x256, scaled to the film
    echo "$(($1 * sx / 256)),$(($2 * sx / 256)),$(($3 * sx / 256)),$(($4 * sx / 256))"
  }
  echo "Film ${size}."
  # cornell-glass: the glass sphere's focus on the floor and the sphere's lower half.
  echo; echo "## cornell-glass"; echo
  "$b"/bench/convergence_boost "$shared/scenes/cornell-glass.json" "$ref" "$max" \
    "$b"/boost-cornell-glass "$(box 125 130 220 235)" "$k"
  # hidden-caustic: the back sphere's focus, seen through the front sphere.
  echo; echo "## hidden-caustic"; echo
  "$b"/bench/convergence_boost scenes/hidden-caustic.json "$ref" "$max" \
    "$b"/boost-hidden-caustic "$(box 120 120 200 235)" "$k"
} | tee "$out"
echo "wrote $out"
