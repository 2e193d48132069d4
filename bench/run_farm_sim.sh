#!/usr/bin/env bash
# The farm at scale, by simulation (issue 12 item 8, and the soak figure of
# item 3): bench/farm_sim runs the real daemon against 100, 250 and 500
# simulated workers (1-4 devices each) with 10 and 50 concurrent jobs, then
# the soak (200 finished 1024x1024 jobs). Writes bench/results/farm-sim-<host>.md.
# With BEFORE=PATH (another build's ibpt-daemon, e.g. of the commit before a
# change) each configuration runs against that daemon too, in the same run,
# one row each ("before", "after"); SOAK=0 leaves the soak out.
# usage: [BEFORE=DAEMON] [SOAK=0] bench/run_farm_sim.sh [BUILD_DIR] [SPP] [SAMPLES_PER_SECOND]
set -euo pipefail
cd "$(dirname "$0")/.."
build=${1:-build}
spp=${2:-16384}
sps=${3:-1e7}
sim=$build/bench/farm_sim
daemon=$build/daemon/ibpt-daemon
scene=scenes/cornell-caustic.json
mkdir -p bench/results
res=bench/results/farm-sim-$(hostname -s).md
rows=$(mktemp)
soak=$(mktemp)
trap 'rm -f "$rows" "$soak"' EXIT
for w in 100 250 500; do
  for j in 10 50; do
    for which in ${BEFORE:+before} after; do
      bin=$daemon label=this
      if [ -n "${BEFORE:-}" ]; then label=$which; fi
      if [ "$which" = before ]; then bin=$BEFORE; fi
      "$sim" "$bin" "$scene" --workers "$w" --jobs "$j" --spp "$spp" --sps "$sps" --label "$label" | tee -a "$rows" ||
        echo "| $label | $w | $j | FAILED: see the run's standard error |" | tee -a "$rows"
    done
  done
done
if [ "${SOAK:-1}" != 0 ]; then
  "$sim" "$daemon" "$scene" --workers 8 --soak 200 --spp 2 --max-jobs 10 | tee -a "$soak" ||
    echo "| 200 | FAILED: see the run's standard error |" | tee -a "$soak"
fi
{
  echo "# The farm at scale, by simulation, $(date -u +%Y-%m-%d)"
  echo
  echo "Machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores, $(free -g | awk '/Mem:/{print $2}') GiB,"
  echo "shared with other builds. Command: \`${BEFORE:+BEFORE=$BEFORE }bench/run_farm_sim.sh $build $spp $sps\`. The real \`ibpt-daemon\`"
  echo "against simulated workers (\`bench/farm_sim\`, one epoll thread; worker i has 1 + i % 4 devices of"
  echo "$sps paths/s each), jobs of \`$scene\` at 64x64, $spp spp per technique, submitted over HTTP."
  echo "Once half the jobs are submitted every other worker is disconnected at once. Every job is checked to end \`done\` with"
  echo "exact counts (spp_pt = spp_lt = target, nothing in flight) and its EXR equal to the known image."
  echo
  echo "| daemon | workers | jobs | film | connect all (s) | submit all (s) | run (s) | assignments/s | results/s | loop p99 (ms) | loop max (ms) | loop max CPU (ms) | RSS/worker (KiB) | RSS/job (KiB) | lost in the drop: all reissued after | reconnects (evicted pre-HELLO) | daemon CPU (s) | simulator CPU (s) | jobs checked |"
  echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
  cat "$rows"
  if [ "${SOAK:-1}" != 0 ]; then
  echo
  echo "Soak (issue 12 item 3): 8 simulated workers, jobs of 1024x1024 four at a time, \`--max-jobs 10\`"
  echo "(the retention setting: finished jobs beyond it are forgotten, their folders removed)."
  echo
  echo "| jobs finished | film | --max-jobs | RSS start (KiB) | RSS after 5 | RSS after all | ratio | data dir after 5 (KiB) | after all (KiB) | run (s) | check |"
  echo "|---|---|---|---|---|---|---|---|---|---|---|"
  cat "$soak"
  fi
} > "$res"
echo "wrote $res"
