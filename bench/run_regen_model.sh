#!/usr/bin/env bash
# SIMT model of path regeneration (bench/regen_model.c) on cornell-glass
# and glasses: lane use and traversal efficiency with warps of 32, paths
# traced to the end (IBPT_REGEN=0) against regeneration (IBPT_REGEN=1),
# for queues of Q samples per work-item. Builds the model against a copy
# of kernels/ whose traversal counts its node visits (two lines patched
# in; the build fails if they are not found). Prints a markdown table.
# usage: bench/run_regen_model.sh [BUILD_DIR] [Q...]   (default build, 1 4 8 16)
set -euo pipefail
cd "$(dirname "$0")/.."
build=${1:-build}
shift || true
qs=("$@")
[ ${#qs[@]} -gt 0 ] || qs=(1 4 8 16)
shared=${IBPT_SHARED_DIR:-../shared}
cmake --build "$build" -j2 --target ibpt_device ibpt_scene > /dev/null
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cp -r kernels "$tmp/kernels"
python3 - "$tmp/kernels/bvh/intersect.h" <<'PY'
import sys
p = sys.argv[1]
s = open(p).read()
hook = "extern long sim_visits[2];\nextern int sim_kind;\n"
a = "  hit->prim = IBPT_NO_INDEX;\n"
b = "    ibpt_u32 inner = intersect_node(&scene_nodes(sc)[node], r.o, inv_d, tmin, hit->t, t, child,\n"
if s.count(a) != 1 or s.count(b) != 1:
    sys.exit("regen model: scene_intersect changed; update the patch in bench/run_regen_model.sh")
s = s.replace('#include "../util/scene_view.h"\n', '#include "../util/scene_view.h"\n' + hook, 1)
s = s.replace(a, "  sim_kind = any_hit != 0;\n" + a, 1)
s = s.replace(b, "    sim_visits[sim_kind]++;\n" + b, 1)
open(p, "w").write(s)
PY
libs=()
for l in device/libibpt_device.a scene/libibpt_scene.a scene/libibpt_scene_blob.a image/libibpt_image.a kernels/libibpt_kernels.a base/libibpt_base.a; do
  libs+=("$build/$l")
done
cc -O2 -std=c11 -D_GNU_SOURCE -I "$tmp/kernels" -I "$tmp/kernels/shared" -I include -I protocol/include \
  bench/regen_model.c "${libs[@]}" "${libs[@]}" $(pkg-config --libs libcjson libpng OpenEXR libzstd 2> /dev/null) \
  -lassimp -ljpeg -larchive -lOpenCL -lm -lpthread -o "$tmp/regen_model"
echo "| scene | pass | Q | rays/path | bounces/path | lane use, traced to the end | lane use, regeneration | gain | traversal efficiency, to the end | regeneration | gain |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for sc in "$shared/scenes/cornell-glass.json" "$shared/scenes/glasses.json"; do
  for pass in pt ptmap ptorder lt; do
    for q in "${qs[@]}"; do
      "$tmp/regen_model" "$sc" "$pass" "$q"
    done
  done
done
