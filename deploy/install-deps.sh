#!/usr/bin/env bash
# Installs, from Debian 12's packages, everything ibpt needs to build, run
# and test. Run as root. Safe to run again.
set -euo pipefail
export DEBIAN_FRONTEND=noninteractive
PKGS=(
  build-essential cmake pkg-config git
  ocl-icd-opencl-dev opencl-headers opencl-c-headers pocl-opencl-icd clinfo
  libuv1-dev libopenexr-dev libcjson-dev libassimp-dev libpng-dev libjpeg62-turbo-dev libzstd-dev libssl-dev
  libh2o-dev libcurl4-openssl-dev libarchive-dev libsqlite3-dev
  clang libclang-rt-14-dev clang-15 llvm-15 libclc-15
  python3 python3-venv python3-pip ca-certificates openssl systemd
  chromium # tests only: tests/test_web_ui.py drives the status page in it (skipped without)
  prometheus # tests only: test_ops.promtool runs its promtool check metrics (skipped without)
)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing: ${missing[*]}"
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
