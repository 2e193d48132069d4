#!/usr/bin/env bash
# Ray throughput of ibpt's BVH traversal (OpenCL kernel on one PoCL device)
# against Intel Embree 3 on the same CPU, for the same rays, on cornell-glass
# and glasses (../shared/scenes) and bvh-2m, a procedural scene of 2 million
# triangles (bench/make_bvh_scene.py, written to a temporary folder). Needs
# libembree-dev (Debian 12: Embree 3.13). Writes
# bench/results/embree-compare-<host>.md.
# usage: bench/run_embree_compare.sh [RAYS]   (closest-hit rays per scene, default 2000000)
set -euo pipefail
cd "$(dirname "$0")/.."
rays=${1:-2000000}
shared=${IBPT_SHARED_DIR:-../shared}
if [ ! -e /usr/include/embree3/rtcore.h ]; then
  echo "Embree 3 is not installed: apt-get install -y libembree-dev" >&2
  exit 1
fi
cmake -S . -B build-embree -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build-embree -j"$(nproc)" --target embree_rays > /dev/null
mkdir -p bench/results
out=bench/results/embree-compare-$(hostname -s).md
# One PoCL device that uses every core.
export POCL_DEVICES=pthread
load_before=$(cut -d' ' -f1-3 /proc/loadavg)
tmp=$(mktemp)
log=$(mktemp)
big=$(mktemp -d /tmp/ibpt-bvh2m-XXXXXX)
trap 'rm -f "$tmp" "$log" "$tmp.medium" "$log.medium" "$tmp.one" "$log.one"; rm -rf "$big"' EXIT
python3 bench/make_bvh_scene.py "$big" > /dev/null
scenes=("$shared/scenes/cornell-glass.json" "$shared/scenes/glasses.json" "$big/bvh-2m.json")
build-embree/bench/embree_rays --rays "$rays" --quality high "${scenes[@]}" > "$tmp" 2> "$log" ||
  { cat "$log" >&2; exit 1; }
# Embree's MEDIUM build (no spatial splits: closer to ibpt's binned SAH);
# ibpt is measured again beside it.
build-embree/bench/embree_rays --rays "$rays" --quality medium "${scenes[@]}" > "$tmp.medium" \
  2> "$log.medium" || { cat "$log.medium" >&2; exit 1; }
# One thread each (PoCL's device limited to one thread, one Embree thread):
# per-core figures, less exposed to other work on a small shared machine.
POCL_MAX_PTHREAD_COUNT=1 build-embree/bench/embree_rays --rays "$rays" --threads 1 \
  --quality high "${scenes[@]}" > "$tmp.one" 2> "$log.one" || { cat "$log.one" >&2; exit 1; }
load_after=$(cut -d' ' -f1-3 /proc/loadavg)
{
  echo "# Ray throughput: ibpt (OpenCL on PoCL) against Embree, $(date -u +%Y-%m-%d)"
  echo
  echo "Machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores, $(free -g | awk '/Mem:/{print $2}') GiB; $(uname -sr)."
  echo "Embree: $(dpkg-query -W -f='${Package} ${Version}' libembree3-3 2>/dev/null || echo unknown);" \
    "PoCL: $(dpkg-query -W -f='${Package} ${Version}' pocl-opencl-icd 2>/dev/null || echo unknown)."
  echo "Command: \`bench/run_embree_compare.sh $rays\` (Release build, POCL_DEVICES=pthread; the same ray sets, seed 1, in every section; bvh-2m from \`bench/make_bvh_scene.py\`)."
  echo "Load average (1, 5, 15 min) before: $load_before; after: $load_after (other work may share the machine)."
  echo
  echo "## Embree build quality HIGH"
  echo
  cat "$tmp"
  echo
  echo "Log (seconds: the best run over the whole set):"
  echo
  echo '```'
  cat "$log"
  echo '```'
  echo
  echo "## Embree build quality MEDIUM (the same rays; ibpt measured again)"
  echo
  sed -n '/^| scene | ray set | rays |/,/^$/p' "$tmp.medium"
  echo '```'
  cat "$log.medium"
  echo '```'
  echo
  echo "## One thread each: POCL_MAX_PTHREAD_COUNT=1, one Embree thread, build quality HIGH"
  echo
  sed -n '/^| scene | ray set | rays |/,/^$/p' "$tmp.one"
  echo '```'
  cat "$log.one"
  echo '```'
} | tee "$out"
echo "wrote $out"
