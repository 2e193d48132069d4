#!/usr/bin/env bash
# GPU compile check without a GPU: compiles the flattened kernels (exactly
# the source the host hands to clBuildProgram) for NVIDIA and AMD GPUs and
# reads what their back ends report per kernel:
#   NVIDIA sm_90: clang-15 (OpenCL C 1.2, nvptx64) + libclc + full inlining
#                 + llc + ptxas -v (from PyPI's nvidia-cuda-nvcc-cu12):
#                 registers, stack frame, spill stores and loads;
#   AMD gfx1030 (RDNA2) and gfx90a (CDNA2): clang-15 + libclc + llc
#                 metadata: VGPRs, SGPRs, scratch, VGPR spills.
# These are proxies for the vendors' OpenCL drivers (whose front ends are
# their own), good for trends and for catching code that stops compiling.
# It fails (exit 1) when a kernel does not compile for a target.
#
# usage: bench/gpu_compile_check.sh [BUILD_DIR] [OUT.md]
#   BUILD_DIR: a configured build tree (default build-gpu-check, made here)
#   OUT.md:    table written there (default bench/results/gpu-compile.md)
# Extra clang options (e.g. -DIBPT_SPLAT_XCHG) in IBPT_GPU_CFLAGS.
set -euo pipefail
cd "$(dirname "$0")/.."
build=${1:-build-gpu-check}
out=${2:-bench/results/gpu-compile.md}
L=/usr/lib/llvm-15/bin
CLC=/usr/lib/clc
for tool in clang-15 "$L/llvm-link" "$L/opt" "$L/llc"; do
  command -v "$tool" > /dev/null || { echo "gpu_compile_check: $tool missing (apt-get install clang-15 llvm-15 libclc-15)"; exit 2; }
done
[ -f "$CLC/nvptx64--nvidiacl.bc" ] || { echo "gpu_compile_check: libclc-15 missing"; exit 2; }

# ptxas from PyPI, in a virtual environment of the build tree (tooling
# only: nothing at run time uses it).
venv=$build/gpu-venv
ptxas=$(ls "$venv"/lib/python3*/site-packages/nvidia/cuda_nvcc/bin/ptxas 2> /dev/null | head -n 1 || true)
if [ -z "$ptxas" ]; then
  python3 -m venv "$venv" > /dev/null
  "$venv/bin/pip" install -q --disable-pip-version-check nvidia-cuda-nvcc-cu12 > /dev/null
  ptxas=$(ls "$venv"/lib/python3*/site-packages/nvidia/cuda_nvcc/bin/ptxas | head -n 1)
fi

if [ ! -f "$build/CMakeCache.txt" ]; then
  cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo > /dev/null
fi
cmake --build "$build" --target ibpt_kernel_flat > /dev/null
flat=$build/kernels/ibpt_flat.cl
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cflags=(-cl-std=CL1.2 -Xclang -finclude-default-header -O2 ${IBPT_GPU_CFLAGS:-})
rows=()
fail=0

# The LT pass's splat variants (kernels/film/film.h): the CAS loop every
# device gets without a native float add, then what the host picks where
# there is one: inline PTX red.global.add.f32 on NVIDIA, cl_ext_float_atomics
# (built as OpenCL C 3.0, as the host does) elsewhere, which the AMD back end lowers to
# global_atomic_add_f32 where the chip has it (gfx90a; -munsafe-fp-atomics,
# as for coarse-grained buffers such as ours) and to a CAS loop where not
# (gfx1030). Rows name the variant; atomics counts the splat instructions.
atomics=()

# NVIDIA: nv VARIANT [clang options]
nv() {
  local v=$1
  shift
  if clang-15 "${cflags[@]}" "$@" -target nvptx64-nvidia-nvcl -emit-llvm -c "$flat" -o "$tmp/nv.bc" 2> "$tmp/nv.err" &&
    "$L/llvm-link" --only-needed "$tmp/nv.bc" "$CLC/nvptx64--nvidiacl.bc" -o "$tmp/nvl.bc" 2> /dev/null &&
    "$L/opt" -O3 -inline-threshold=100000 "$tmp/nvl.bc" -o "$tmp/nvo.bc" &&
    "$L/llc" -mcpu=sm_80 -mattr=+ptx72 "$tmp/nvo.bc" -o "$tmp/k.ptx" &&
    "$ptxas" -arch=sm_90 -v -O3 "$tmp/k.ptx" -o /dev/null 2> "$tmp/ptxas.txt"; then
    while IFS= read -r r; do rows+=("$r"); done < <(awk -v t="nvidia sm_90$v" '
      /Compiling entry function/ { k = $0; sub(/.*function .?/, "", k); sub(/.? for .*/, "", k) }
      /bytes stack frame/ { sf = $1; ss = $5; sl = $9 }
      /Used [0-9]+ registers/ { for (i = 1; i <= NF; i++) if ($i == "Used") r = $(i + 1);
        printf "| %s | %s | %s regs | %s B stack | %s B spill stores, %s B spill loads |\n", t, k, r, sf, ss, sl }' "$tmp/ptxas.txt")
    atomics+=("| nvidia sm_90$v | $(grep -c 'atom.global.cas' "$tmp/k.ptx" || true) \`atom.global.cas\` | $(grep -c -E '(red|atom)\.global(\.[a-z]+)*\.add\.f32' "$tmp/k.ptx" || true) \`red/atom.global.add.f32\` |")
  else
    echo "gpu_compile_check: the kernels do not compile for nvptx64$v:"; cat "$tmp/nv.err" "$tmp/ptxas.txt" 2> /dev/null | head -n 40
    fail=1
  fi
}

# AMD: amd CPU VARIANT [clang options]
amd() {
  local cpu=$1 v=$2
  shift 2
  if clang-15 "${cflags[@]}" "$@" -target amdgcn-amd-amdhsa -mcpu=$cpu -nogpulib -emit-llvm -c "$flat" -o "$tmp/a.bc" 2> "$tmp/a.err" &&
    "$L/llvm-link" --only-needed "$tmp/a.bc" "$CLC/amdgcn--amdhsa.bc" -o "$tmp/al.bc" 2> /dev/null &&
    "$L/opt" -O3 "$tmp/al.bc" -o "$tmp/ao.bc" && "$L/llc" "$tmp/ao.bc" -o "$tmp/a.s" 2> "$tmp/a.err"; then
    while IFS= read -r r; do rows+=("$r"); done < <(awk -v c="$cpu$v" '
      /^[ \t]+\.name:/ { n = $2 } /\.sgpr_count:/ { s = $2 } /\.vgpr_count:/ { v = $2 }
      /\.private_segment_fixed_size:/ { p = $2 }
      /\.vgpr_spill_count:/ { if (n ~ /^ibpt_/) printf "| amd %s | %s | %s VGPR, %s SGPR | %s B scratch | %s VGPR spills |\n", c, n, v, s, p, $2 }' "$tmp/a.s")
    atomics+=("| amd $cpu$v | $(grep -c 'global_atomic_cmpswap ' "$tmp/a.s" || true) \`global_atomic_cmpswap\` | $(grep -c 'global_atomic_add_f32' "$tmp/a.s" || true) \`global_atomic_add_f32\` |")
  else
    echo "gpu_compile_check: the kernels do not compile for amdgcn $cpu$v:"; head -n 40 "$tmp/a.err"
    fail=1
  fi
}

nv ""
nv " (ptx-red)" -DIBPT_SPLAT_PTX_RED
for cpu in gfx1030 gfx90a; do
  amd $cpu ""
  amd $cpu " (float-atomic)" -cl-std=CL3.0 -munsafe-fp-atomics -DIBPT_SPLAT_FLOAT_ATOMIC
done
# The pass kernels without path regeneration (kernels/ibpt.cl, what the
# host builds for CPU devices or with IBPT_REGEN=0); the rows above are
# the GPU default, with it.
nv " (no regen)" -DIBPT_REGEN=0
amd gfx90a " (no regen)" -DIBPT_REGEN=0

kernels=$(grep -c '^__kernel' "$flat")
reported=$(printf '%s\n' "${rows[@]}" | grep -c '^| nvidia sm_90 |' || true)
if [ "$fail" -eq 0 ] && [ "$reported" -ne "$kernels" ]; then
  echo "gpu_compile_check: ptxas reported $reported kernels, the source has $kernels"
  fail=1
fi
{
  echo "# GPU compile check (no GPU: offline compilers), $(date -u +%Y-%m-%d)"
  echo
  echo "\`bench/gpu_compile_check.sh\` on $(uname -m), $(clang-15 --version | head -n 1), $("$ptxas" --version | tail -n 1)."
  echo "Source: the flattened kernels (\`$(basename "$flat")\`, $(wc -l < "$flat") lines) the host passes to the driver; options \`${cflags[*]}\`."
  echo "Proxies for the vendors' OpenCL compilers, not the drivers themselves."
  echo
  echo "| target | kernel | registers | stack / scratch | spills |"
  echo "|---|---|---|---|---|"
  printf '%s\n' "${rows[@]}"
  echo
  echo "LT splat instructions (whole program; the CAS loop is the default, the other rows the native variant):"
  echo
  echo "| target | CAS | native float add |"
  echo "|---|---|---|"
  printf '%s\n' "${atomics[@]}"
} > "$tmp/table.md"
cat "$tmp/table.md"
if [ "$fail" -eq 0 ]; then
  mkdir -p "$(dirname "$out")"
  cp "$tmp/table.md" "$out"
fi
exit "$fail"
