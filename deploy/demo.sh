#!/usr/bin/env bash
# The main job on its embedded defaults: installs the packages, builds and
# installs ibpt into PREFIX (default /usr/local), starts a local daemon and
# a worker on every OpenCL device (PoCL here), submits the bundled scene
# scenes/demo.json with the client, follows it with the progress bar and
# writes out/demo.exr and out/demo.png. Everything stops at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
PREFIX=${PREFIX:-/usr/local}
SPP=${SPP:-64}
bash deploy/install-deps.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX="$PREFIX" > /dev/null
cmake --build build -j"$(nproc)"
cmake --install build > /dev/null
mkdir -p out
rm -rf out/demo-data
# The daemon leaves an admin and a worker token in its data folder; the
# client and the worker find them through IBPT_DATA.
export IBPT_DATA=out/demo-data
# Ports chosen by the kernel; the daemon prints them on its first line.
coproc DAEMON { exec "$PREFIX/bin/ibpt-daemon" --http 127.0.0.1:0 --workers 127.0.0.1:0 --data out/demo-data 2> out/daemon.log; }
read -r _ _ http _ workers _ <&"${DAEMON[0]}"
daemon_pid=$DAEMON_PID
"$PREFIX/bin/ibpt-worker" --connect "$workers" --name demo-worker 2> out/worker.log &
worker_pid=$!
trap 'kill -TERM $worker_pid $daemon_pid 2>/dev/null; wait 2>/dev/null || true' EXIT
echo "daemon on http://$http (workers $workers); logs in out/daemon.log and out/worker.log"
"$PREFIX/bin/ibpt" --daemon "http://$http" submit scenes/demo.json --spp "$SPP" --wait \
  --out out/demo.exr --png out/demo.png
"$PREFIX/bin/ibpt" --daemon "http://$http" workers
echo "wrote out/demo.exr and out/demo.png"
