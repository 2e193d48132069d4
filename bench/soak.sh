#!/usr/bin/env bash
# Soak benchmark (not a test): a local daemon and one worker; for a bounded
# time, wrk sends status requests as fast as it can while a loop submits a
# stream of small jobs. Reports request latency percentiles, the daemon's
# memory (RSS) at start and end, and jobs completed. Writes
# bench/results/soak-<host>.md. wrk comes from Debian (apt-get install wrk).
# usage: bench/soak.sh BUILD_DIR [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
build=${1:-build}
secs=${2:-20}
command -v wrk > /dev/null || apt-get install -y -qq wrk > /dev/null
data=$(mktemp -d /tmp/ibpt-soak-XXXXXX)
# No request-rate limit: one wrk client would otherwise be held to 5000/s.
coproc D { exec "$build/daemon/ibpt-daemon" --http 127.0.0.1:0 --workers 127.0.0.1:0 --data "$data" --rate-limit 0 2> "$data/daemon.log"; }
read -r _ _ http _ workers _ <&"${D[0]}"
dpid=$D_PID
export IBPT_DATA=$data
POCL_DEVICES=pthread "$build/worker/ibpt-worker" --connect "$workers" --name soak 2> "$data/worker.log" &
wpid=$!
trap 'kill -TERM $wpid $dpid 2>/dev/null; wait 2>/dev/null || true; rm -rf "$data"' EXIT
token=$(cat "$data/admin.token")
sleep 1
rss() { awk '/VmRSS/{print $2}' "/proc/$dpid/status"; }
rss0=$(rss)
# A stream of small jobs for the whole run.
(
  end=$((SECONDS + secs))
  while [ $SECONDS -lt $end ]; do
    curl -s -o /dev/null -H "Authorization: Bearer $token" -H "Content-Type: application/json" \
      --data-binary @scenes/cornell-caustic.json "http://$http/api/v1/jobs?spp=2&width=32&height=32&name=soak"
    sleep 0.2
  done
) &
spid=$!
out=$(wrk -t2 -c32 -d"${secs}s" --latency -H "Authorization: Bearer $token" "http://$http/api/v1/workers")
wait $spid
sleep 3
rss1=$(rss)
jobs=$(curl -s -H "Authorization: Bearer $token" "http://$http/api/v1/jobs")
done_n=$(grep -o '"state":"done"' <<<"$jobs" | wc -l)
all_n=$(grep -o '"state":"' <<<"$jobs" | wc -l)
mkdir -p bench/results
res=bench/results/soak-$(hostname -s).md
{
  echo "# Soak benchmark, $(date -u +%Y-%m-%d)"
  echo
  echo "Machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores. Command: \`bench/soak.sh $build $secs\`:"
  echo "wrk with 2 threads and 32 connections on \`GET /api/v1/workers\` (with a token) for ${secs} s, while"
  echo "small jobs (32x32, 2 spp) are submitted every 0.2 s to a daemon (\`--rate-limit 0\`) with one worker on the same 2 cores."
  echo
  echo '```'
  echo "$out"
  echo '```'
  echo
  echo "| daemon RSS at start | at end | jobs submitted | jobs completed |"
  echo "|---|---|---|---|"
  echo "| ${rss0} KiB | ${rss1} KiB | ${all_n} | ${done_n} |"
} | tee "$res"
echo "wrote $res"
