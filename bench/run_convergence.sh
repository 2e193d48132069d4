#!/usr/bin/env bash
# Convergence benchmark: MSE against a high-spp IBPT reference for MIS PT
# and IBPT on cornell-glass and glasses (../shared/scenes), at equal samples
# and equal time, whole image and caustic regions; writes a table and a plot
# to bench/results/. matplotlib comes from PyPI into a tooling venv.
# usage: bench/run_convergence.sh [REF_SPP] [MAX_SPP]
set -euo pipefail
cd "$(dirname "$0")/.."
ref=${1:-2048}
max=${2:-64}
shared=${IBPT_SHARED_DIR:-../shared}
cmake -S . -B build-bench -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build-bench -j"$(nproc)" --target convergence > /dev/null
if [ ! -x build-bench/venv/bin/python ]; then
  python3 -m venv build-bench/venv
  build-bench/venv/bin/pip install -q matplotlib
fi
mkdir -p bench/results
host=$(hostname -s)
out=bench/results/convergence-$host.md
{
  echo "# Convergence benchmark, $(date -u +%Y-%m-%d)"
  echo
  echo "Machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores; OpenCL on PoCL (all devices)."
  echo "Command: \`bench/run_convergence.sh $ref $max\`. Ratios are PT's MSE over IBPT's"
  echo "(equal time: MSE x seconds, as MSE falls as 1/time for an unbiased estimator)."
  echo "The reference's own noise (about 1/$((ref / max)) of the 64-spp IBPT error) inflates both MSEs;"
  echo "the last column removes an estimate of it (IBPT's 1-spp MSE / (REF_SPP + 1))."
  for s in cornell-glass glasses; do
    echo
    echo "## $s"
    echo
    build-bench/bench/convergence "$shared/scenes/$s.json" "$ref" "$max" "build-bench/conv-$s"
    cp "build-bench/conv-$s.csv" "bench/results/convergence-$s-$host.csv"
    cp "build-bench/conv-$s-mask.png" "bench/results/convergence-$s-mask.png"
  done
} | tee "$out"
build-bench/venv/bin/python bench/plot_convergence.py bench/results/convergence-$host.png \
  "cornell-glass=bench/results/convergence-cornell-glass-$host.csv" \
  "glasses=bench/results/convergence-glasses-$host.csv"
echo "wrote $out and bench/results/convergence-$host.png"
