#!/usr/bin/env bash
# Texture benchmark: memory per texel of each texture format in the blob,
# and the kernel speed cost of texturing: pt, lt and ibpt samples/s of
# scenes/pbr-mis.json (four textures: base colour, metallic-roughness,
# normal map, alpha cut-out) and scenes/pbr-textured.json against copies
# whose textures are replaced by constant factors, runs interleaved
# (A B A B A B) so that a shared machine's load hits both alike.
# Writes bench/results/textures-<host>.md.
# usage: bench/run_texture_bench.sh [SPP]
set -euo pipefail
cd "$(dirname "$0")/.."
spp=${1:-16}
# BUILD=build reuses an existing (RelWithDebInfo) build instead.
build=${BUILD:-build-bench}
if [ "$build" = build-bench ]; then
  cmake -S . -B build-bench -DCMAKE_BUILD_TYPE=Release > /dev/null
fi
cmake --build "$build" -j2 --target render_bench > /dev/null
# The untextured twins: every *_texture key dropped, alpha_mode opaque
# (they need no files, so they live in the build folder).
work=$build/texbench
mkdir -p "$work"
for s in pbr-mis pbr-textured; do
  python3 - "$s" "$work" <<'PY'
import json, sys
s, work = sys.argv[1], sys.argv[2]
d = json.load(open(f"scenes/{s}.json"))
for m in d["materials"].values():
    for k in [k for k in m if k.endswith("_texture")]:
        del m[k]
    if "alpha_mode" in m:
        m["alpha_mode"] = "opaque"
json.dump(d, open(f"{work}/{s}-untextured.json", "w"))
PY
done
host=$(hostname -s)
out=bench/results/textures-$host.md
{
  echo "# Texture benchmark, $(date -u +%Y-%m-%d)"
  echo
  echo "Machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores; one PoCL device."
  echo "Command: \`BUILD=$build bench/run_texture_bench.sh $spp\` ($build: $(sed -n 's/^CMAKE_BUILD_TYPE:STRING=//p' "$build/CMakeCache.txt"))."
  echo
  echo "## Memory per texel in the compiled scene"
  echo
  echo "| source | stored as | bytes per texel |"
  echo "|---|---|---|"
  echo "| PNG / JPEG, 8 bits per channel (colour: sRGB, decoded in the kernel) | RGBA8 (\`IBPT_TEX_RGBA8_SRGB\`/\`_LINEAR\`) | 4 |"
  echo "| EXR / HDR | RGBA half (\`IBPT_TEX_RGBA16F\`) | 8 |"
  echo "| HDR from an importer that keeps RGBE | shared exponent (\`IBPT_TEX_RGBE\`) | 4 |"
  echo
  echo "Each texture starts at a 16-byte boundary (at most 15 bytes of padding per texture); a"
  echo "triangle with UVs costs 80 bytes (UVs and tangents) plus its 48-byte normal record."
  echo
  echo "## Kernel speed with and without textures (interleaved runs)"
  for round in 1 2 3; do
    for s in scenes/pbr-mis.json "$work/pbr-mis-untextured.json" scenes/pbr-textured.json \
      "$work/pbr-textured-untextured.json"; do
      echo
      echo "### $(basename "$s" .json), round $round"
      echo
      POCL_DEVICES="pthread" "$build/bench/render_bench" --spp "$spp" --no-bvh --max-devices 1 \
        --size 96x96 "$s"
    done
  done
} | tee "$out"
