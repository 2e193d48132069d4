#!/bin/sh
# The scale benchmark (issue 10, item 6): a procedural glTF of 2,004,002
# triangles with four 4096 x 4096 PNG textures (256 MiB of texels) written
# by bench/make_scale_gltf.py, imported and compiled by bench/scale_import
# (times of each, peak RSS) and rendered by ibpt-render (wall time and peak
# RSS from /usr/bin/time). Appends a row to bench/results/scale-vm.md.
#   bench/run_scale.sh [BUILD_DIR] [N]
set -eu
build=${1:-build}
n=${2:-1001}
tmp=$(mktemp -d /tmp/ibpt-scale-XXXXXX)
trap 'rm -rf "$tmp"' EXIT
python3 bench/make_scale_gltf.py "$tmp" "$n" > /dev/null
imp=$("$build"/bench/scale_import "$tmp/grid.gltf")
ren=$(POCL_DEVICES=pthread /usr/bin/time -f "%e %M" "$build"/render/ibpt-render "$tmp/grid.gltf" --out "$tmp/x.exr" \
      --spp 4 --width 320 --height 240 --quiet 2>&1 >/dev/null | tail -1)
set -- $imp
tri=$2 tex=$4 texel=$6 imp_s=$8 bvh_s=${10} blob=${12} rss=${14}
set -- $ren
echo "| $(date -u +%Y-%m-%d) | $tri | $tex ($((texel / 1048576)) MiB of texels) | $imp_s | $bvh_s | $blob | $rss | $1 | $(($2 / 1024)) |" \
  >> bench/results/scale-vm.md
tail -1 bench/results/scale-vm.md
