#!/usr/bin/env bash
# Kernel A/B on PoCL: render_bench of a base commit against the working
# tree, in one run, interleaved (base, tree, base, tree, ...) so that a
# loaded machine's drift hits both alike; one PoCL device, no BVH build.
# Writes bench/results/kernel-ab-<host>.md with the speed-up tree / base
# per scene and technique from CPU time (the median of the rounds: on a
# shared machine wall time changes between runs by more than any kernel
# change), and the cost of one LT sample and one IBPT sample (PT + LT
# pass) in PT samples, base and tree: each round also runs a 1-spp PT
# render, whose CPU time is render_bench's fixed part (start, scene,
# warm-up) plus one PT sample, so that with c_pt = (cpu_pt - cpu_1) /
# (spp - 1) a technique's cost per sample is (cpu_t - cpu_1 + c_pt) / spp.
# usage: bench/run_kernel_ab.sh BASE_COMMIT [SPP] [ROUNDS] (SPP >= 2)
# AB_BASE_ENV / AB_TREE_ENV: VAR=VALUE words set for the base's / the
# tree's runs only, e.g. AB_BASE_ENV=IBPT_REGEN=0 AB_TREE_ENV=IBPT_REGEN=1
# with BASE_COMMIT HEAD compares two settings of one tree.
set -euo pipefail
cd "$(dirname "$0")/.."
base=${1:?usage: bench/run_kernel_ab.sh BASE_COMMIT [SPP] [ROUNDS]}
spp=${2:-8}
rounds=${3:-3}
shared=${IBPT_SHARED_DIR:-../shared}
scenes=("$shared/scenes/cornell-glass.json" "$shared/scenes/glasses.json")
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
# The base's tree and Release build, kept in build-ab-COMMIT for reruns.
basedir=build-ab-$(git rev-parse --short "$base")
if [ ! -x "$basedir/build/bench/render_bench" ]; then
  rm -rf "$basedir"
  mkdir -p "$basedir/src"
  git archive "$base" | tar -x -C "$basedir/src"
  cmake -S "$basedir/src" -B "$basedir/build" -DCMAKE_BUILD_TYPE=Release > /dev/null
  cmake --build "$basedir/build" -j2 --target render_bench > /dev/null
fi
cmake -S . -B build-bench -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build-bench -j2 --target render_bench > /dev/null
export POCL_DEVICES=pthread IBPT_CACHE_DIR="$tmp/cache"
# One process per scene and technique, so that its CPU time (user + sys,
# which another process's load on this shared machine disturbs far less
# than wall time) measures that render alone; the same work both ways,
# so base CPU / tree CPU is the tree's speed-up. The first round also
# fills the kernel caches and is not counted.
TIMEFORMAT='%U %S'
for r in $(seq 0 "$rounds"); do
  for sc in "${scenes[@]}"; do
    for t in pt1 pt lt ibpt; do
      for v in base tree; do
        bin=build-bench/bench/render_bench
        envs=${AB_TREE_ENV:-}
        [ "$v" = base ] && bin=$basedir/build/bench/render_bench && envs=${AB_BASE_ENV:-}
        n=$spp
        [ "$t" = pt1 ] && n=1
        cpu=$( { time env $envs "$bin" --spp "$n" --no-bvh --max-devices 1 --only "${t%1}" "$sc" > "$tmp/out.txt"; } 2>&1 | awk '{ print $1 + $2 }')
        sps=$(awk -F'|' '/^\| [a-z]/ && $2 !~ /scene/ { gsub(/ /, "", $8); print $8 }' "$tmp/out.txt")
        [ "$r" -gt 0 ] && echo "$v $r $(basename "$sc" .json) $t $sps $cpu" >> "$tmp/runs.txt"
      done
    done
  done
done
mkdir -p bench/results
out=bench/results/kernel-ab-$(hostname -s).md
{
  echo "# Kernel A/B on PoCL, $(date -u +%Y-%m-%d)"
  echo
  echo "Machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores, shared with other jobs; one PoCL device (POCL_DEVICES=pthread)."
  echo "Command: \`${AB_BASE_ENV:+AB_BASE_ENV=$AB_BASE_ENV }${AB_TREE_ENV:+AB_TREE_ENV=$AB_TREE_ENV }bench/run_kernel_ab.sh $base $spp $rounds\`: base \`$(git rev-parse --short "$base")\` against the"
  echo "working tree at \`$(git rev-parse --short HEAD)\`$(git diff --quiet HEAD -- kernels device || echo ' (with uncommitted kernel changes)'), $rounds interleaved rounds after a warm-up, $spp spp, Release builds,"
  echo "one render_bench process per scene and technique. Speed-up = base CPU seconds / tree CPU seconds for"
  echo "the same render (median over rounds, each round's in brackets); samples/s by wall time for reference."
  echo
  echo "| scene | technique | base samples/s (median) | tree samples/s (median) | speed-up tree / base by CPU time |"
  echo "|---|---|---|---|---|"
  awk '$4 != "pt1" { k = $3 " " $4; keys[k] = 1; if ($1 == "base") { bs[k] = bs[k] " " $5; bc[k] = bc[k] " " $6 } else { ts[k] = ts[k] " " $5; tc[k] = tc[k] " " $6 } }
    END { for (k in keys) print k "|" bs[k] "|" ts[k] "|" bc[k] "|" tc[k] }' "$tmp/runs.txt" | sort |
    while IFS='|' read -r key bs ts bc tc; do
      read -r -a bca <<< "$bc"
      read -r -a tca <<< "$tc"
      ratios=()
      for i in "${!bca[@]}"; do ratios+=("$(awk -v a="${bca[$i]}" -v b="${tca[$i]}" 'BEGIN { printf "%.3f", a / b }')"); done
      med() { printf '%s\n' "$@" | sort -g | awk '{ a[NR] = $1 } END { print a[int((NR + 1) / 2)] }'; }
      echo "| ${key% *} | ${key#* } | $(med $bs) | $(med $ts) | $(med "${ratios[@]}") (${ratios[*]}) |"
    done
  echo
  echo "Cost per sample in PT samples of the same build, by CPU time less render_bench's fixed part"
  echo "(the 1-spp PT run of the round): median over rounds, each round's in brackets."
  echo
  echo "| scene | build | PT CPU ms per sample | LT sample / PT sample | IBPT sample (PT + LT pass) / PT sample |"
  echo "|---|---|---|---|---|"
  awk -v spp="$spp" '{ c[$1 " " $2 " " $3 " " $4] = $6; k[$3 " " $1] = 1; r[$2] = 1 }
    END {
      for (key in k) {
        split(key, a, " "); sc = a[1]; v = a[2]; ms = lt = ib = ""
        for (i in r) {
          p = v " " i " " sc; o = c[p " pt1"]; cp = (c[p " pt"] - o) / (spp - 1)
          if (cp <= 0) continue
          ms = ms " " sprintf("%.1f", 1000 * cp)
          lt = lt " " sprintf("%.3f", (c[p " lt"] - o + cp) / spp / cp)
          ib = ib " " sprintf("%.3f", (c[p " ibpt"] - o + cp) / spp / cp)
        }
        print sc "|" (v == "base" ? "base" : "tree") "|" ms "|" lt "|" ib
      }
    }' "$tmp/runs.txt" | sort |
    while IFS='|' read -r sc v ms lt ib; do
      med() { printf '%s\n' "$@" | sort -g | awk '{ a[NR] = $1 } END { print a[int((NR + 1) / 2)] }'; }
      # shellcheck disable=SC2086
      echo "| $sc | $v | $(med $ms) | $(med $lt) ($lt) | $(med $ib) ($ib) |"
    done
} | tee "$out"
echo "wrote $out"
