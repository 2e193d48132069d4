#!/usr/bin/env bash
# Convergence benchmark: MSE against a high-spp IBPT reference for MIS PT
# and IBPT on cornell-glass and glasses (../shared/scenes), at equal samples
# and equal time, whole image and caustic regions; writes a table and a plot
# to bench/results/. matplotlib comes from PyPI into a tooling venv.
# usage: bench/run_convergence.sh [REF_SPP] [MAX_SPP]
set -euo pipefail
cd "$(dirname "$0")/.."
ref=${1:-512}
max=${2:-32}
shared=${IBPT_SHARED_DIR:-../shared}
# IBPT_BENCH_BUILD=DIR uses an existing build tree instead of build-bench;
# IBPT_CONV_NAME=NAME writes bench/results/NAME-HOST.md (and its CSV, mask
# and plot files) in place of convergence-HOST.
b=${IBPT_BENCH_BUILD:-build-bench}
name=${IBPT_CONV_NAME:-convergence}
[ -n "${IBPT_BENCH_BUILD:-}" ] || cmake -S . -B "$b" -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build "$b" -j"$(nproc)" --target convergence > /dev/null
if [ ! -x build-bench/venv/bin/python ]; then
  python3 -m venv build-bench/venv
  build-bench/venv/bin/pip install -q matplotlib
fi
mkdir -p bench/results
host=$(hostname -s)
out=bench/results/$name-$host.md
{
  echo "# Convergence benchmark, $(date -u +%Y-%m-%d)"
  echo
  echo "Machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores; OpenCL on PoCL (all devices)."
  echo "Command: \`bench/run_convergence.sh $ref $max\`, load $(cut -d' ' -f1-3 /proc/loadavg) at the start."
  echo "Ratios are PT's MSE over IBPT's at equal time (MSE x seconds, as MSE falls as 1/time"
  echo "for an unbiased estimator) and at equal rays (MSE x rays traced: deterministic, the"
  echo "figure to read on a loaded machine), the reference's own noise (a quarter of the squared"
  echo "difference of its two halves) removed; regions and rules in bench/convergence.c."
  for s in cornell-glass glasses; do
    echo
    echo "## $s"
    echo
    # cornell-glass's focus region: the glass sphere's lower half and the
    # focus under it, seen through it (256x256 pixels); glasses has none
    # (its caustic region is the LT-carried one, as issue 11 judges it).
    box=0,0,0,0
    [ "$s" = cornell-glass ] && box=125,130,220,235
    IBPT_FOCUS_BOX=$box "$b"/bench/convergence "$shared/scenes/$s.json" "$ref" "$max" "$b/conv-$s"
    cp "$b/conv-$s.csv" "bench/results/$name-$s-$host.csv"
    cp "$b/conv-$s-mask.png" "bench/results/$name-$s-mask.png"
    # The 8x8 blocks by their variance over 6 seeds, each strategy's share
    # (one render's block MSE above misranks heavy-tailed blocks: IBPT's
    # m(p) PT paths per sample catch the rare paths pt's first ones miss;
    # bench/results/convergence-blocks-vm.md). IBPT_CONV_BLOCKS=0 skips it.
    if [ "${IBPT_CONV_BLOCKS:-1}" != 0 ]; then
      echo
      cmake --build "$b" -j"$(nproc)" --target strategy_blocks > /dev/null
      IBPT_PT_MULT=8 "$b"/bench/strategy_blocks "$shared/scenes/$s.json" 4 6 12
    fi
  done
} | tee "$out"
build-bench/venv/bin/python bench/plot_convergence.py "bench/results/$name-$host.png" \
  "cornell-glass=bench/results/$name-cornell-glass-$host.csv" \
  "glasses=bench/results/$name-glasses-$host.csv"
echo "wrote $out and bench/results/$name-$host.png"
