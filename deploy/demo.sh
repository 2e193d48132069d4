#!/usr/bin/env bash
# The main job on its embedded defaults: installs the packages, builds and
# installs ibpt into PREFIX (default /usr/local), and renders the bundled
# scene scenes/demo.json with IBPT on every OpenCL device (PoCL here) into
# out/demo.exr and out/demo.png.
set -euo pipefail
cd "$(dirname "$0")/.."
PREFIX=${PREFIX:-/usr/local}
bash deploy/install-deps.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX="$PREFIX" > /dev/null
cmake --build build -j"$(nproc)"
cmake --install build > /dev/null
mkdir -p out
"$PREFIX/bin/ibpt-render" scenes/demo.json --spp "${SPP:-64}" --out out/demo.exr --png out/demo.png
echo "wrote out/demo.exr and out/demo.png"
