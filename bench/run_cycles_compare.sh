#!/usr/bin/env bash
# Path throughput of ibpt-render (OpenCL on one PoCL CPU device) against
# Blender Cycles' CPU path tracer on cornell-glass (../shared/scenes), with
# the same depth rules (bench/cycles_cornell.py builds the scene in Cycles).
# Each configuration is rendered at LO and HI samples per pixel, interleaved
# (Cycles, ibpt, Cycles, ibpt, ...) REPS times; samples per second come from
# the differences HI - LO of the fastest wall times, so start-up (Blender,
# scene sync, BVH build, OpenCL set-up, EXR writing) cancels.
# Needs Blender with Cycles (Debian 12: apt-get install -y blender).
# Writes bench/results/cycles-compare-<host>.md.
# usage: bench/run_cycles_compare.sh [LO [HI]]   (default 16 64; REPS=3 in the environment)
# Before timing it waits until $WAIT_LOG (default /tmp/conv.log) has a line
# starting "wrote " (another benchmark on this machine has finished), at
# most $WAIT_MAX seconds (default 1200); WAIT_LOG= skips the wait.
set -euo pipefail
cd "$(dirname "$0")/.."
lo=${1:-16}
hi=${2:-64}
reps=${REPS:-3}
shared=${IBPT_SHARED_DIR:-../shared}
scene=$shared/scenes/cornell-glass.json
wait_log=${WAIT_LOG-/tmp/conv.log}
wait_max=${WAIT_MAX:-1200}
host=$(hostname -s)
out=bench/results/cycles-compare-$host.md

if ! command -v blender > /dev/null; then
  echo "Blender is not installed: apt-get install -y blender" >&2
  exit 1
fi
blender_version=$(blender -b --factory-startup --version 2> /dev/null | sed -n '1p')
[ -n "$blender_version" ] || { echo "blender -b --version failed" >&2; exit 1; }

# Wait for the other benchmark before doing anything heavy (building too).
wait_start=$(date +%s)
wait_note="no wait (WAIT_LOG empty)"
if [ -n "$wait_log" ]; then
  while :; do
    if [ -f "$wait_log" ] && grep -q '^wrote ' "$wait_log"; then
      wait_note="$wait_log had its \"wrote \" line after $(( $(date +%s) - wait_start )) s of waiting"
      break
    fi
    if [ $(( $(date +%s) - wait_start )) -ge "$wait_max" ]; then
      wait_note="gave up waiting for \"wrote \" in $wait_log after $wait_max s: other work may have been running"
      break
    fi
    sleep 10
  done
fi
echo "$wait_note" >&2

cmake -S . -B build-bench -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build-bench -j"$(nproc)" --target ibpt-render > /dev/null
ibpt=build-bench/render/ibpt-render
# OpenEXR reader for the image check.
py=build-bench/exr-venv/bin/python
if ! "$py" -c 'import OpenEXR, numpy' 2> /dev/null; then
  python3 -m venv build-bench/exr-venv
  build-bench/exr-venv/bin/pip install -q openexr numpy
fi
# One PoCL device (PoCL's default: one pthread device using every core).
unset POCL_DEVICES POCL_MAX_PTHREAD_COUNT
devices=$("$ibpt" --list-devices | sed 's/ | / /g')

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The same scene without Russian roulette (rr_depth = max_depth): both
# renderers then end a path only at max_depth, on a miss or on a black
# surface, so they trace the same path-length distribution.
python3 - "$scene" "$work/cornell-glass-norr.json" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))
s["render"]["rr_depth"] = s["render"]["max_depth"]
json.dump(s, open(sys.argv[2], "w"), indent=1)
EOF
norr=$work/cornell-glass-norr.json

# run CONFIG SPP REP: one render, wall time around the command.
# Configurations: cy (Cycles), cy-norr, pt (ibpt --technique pt), pt-norr, ibpt.
run() {
  local cfg=$1 spp=$2 rep=$3 exr=$work/$1-$2-$3.exr log=$work/$1-$2-$3.log t0 t1
  local cmd
  case $cfg in
    cy) cmd=(blender -b --factory-startup --debug-cycles --python bench/cycles_cornell.py --
             --scene "$scene" --samples "$spp" --out "$exr") ;;
    cy-norr) cmd=(blender -b --factory-startup --debug-cycles --python bench/cycles_cornell.py --
                  --scene "$norr" --samples "$spp" --out "$exr") ;;
    pt) cmd=("$ibpt" "$scene" --technique pt --spp "$spp" --out "$exr" --quiet) ;;
    pt-norr) cmd=("$ibpt" "$norr" --technique pt --spp "$spp" --out "$exr" --quiet) ;;
    ibpt) cmd=("$ibpt" "$scene" --technique ibpt --spp "$spp" --out "$exr" --quiet) ;;
  esac
  t0=$(date +%s.%N)
  "${cmd[@]}" > "$log" 2>&1 || { cat "$log" >&2; echo "failed: ${cmd[*]}" >&2; exit 1; }
  t1=$(date +%s.%N)
  # In-process time: Cycles' bpy.ops.render.render (scene sync, BVH build,
  # rendering, EXR writing; not Blender's start-up), ibpt's "in X s"
  # (rendering, after set-up and the kernel build). Path tracing alone:
  # Cycles' "Path Tracing" wall time (--debug-cycles), ibpt's "in X s".
  local inproc ptonly
  case $cfg in
    cy*) inproc=$(sed -n 's/^CYCLES .* seconds=\([0-9.]*\) .*/\1/p' "$log" | tail -1)
         ptonly=$(awk '/^ *Path Tracing /{print $3; exit}' "$log") ;;
    *) inproc=$(sed -n 's/.* per pixel in \([0-9.]*\) s:.*/\1/p' "$log" | tail -1)
       ptonly=$inproc ;;
  esac
  echo "$cfg $spp $rep $(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.4f", b - a }') ${inproc:-nan} ${ptonly:-nan}" >> "$work/times"
}

# Warm-up (kernel caches, file caches), not timed.
for cfg in cy pt ibpt; do run "$cfg" 1 0; done
: > "$work/times"

load_before=$(cut -d' ' -f1-3 /proc/loadavg)
top_before=$(ps -eo pcpu,comm --sort=-pcpu --no-headers | head -3 | awk '{printf "%s%s %s%%", (NR>1?", ":""), $2, $1}')
for rep in $(seq 1 "$reps"); do
  for spp in "$lo" "$hi"; do
    for cfg in cy pt ibpt cy-norr pt-norr; do run "$cfg" "$spp" "$rep"; done
  done
done
load_after=$(cut -d' ' -f1-3 /proc/loadavg)

# Depth-rule check (not timed): ibpt max_depth D against Cycles max_bounces
# D - 2, at D = 2 (direct lighting) and 3.
for d in 2 3; do
  blender -b --factory-startup --python bench/cycles_cornell.py -- --scene "$scene" \
    --samples "$hi" --max-depth "$d" --out "$work/depth-cy-$d.exr" > "$work/depth-cy-$d.log" 2>&1
  "$ibpt" "$scene" --technique pt --spp "$hi" --max-depth "$d" --out "$work/depth-pt-$d.exr" \
    --quiet > "$work/depth-pt-$d.log" 2>&1
done
cy_settings=$(grep '^CYCLES ' "$work/cy-$hi-1.log")
cy_norr_settings=$(grep '^CYCLES ' "$work/cy-norr-$hi-1.log")
cy_kernel=$(sed -n 's/.*\] Using \(.*\) CPU kernels\./\1/p' "$work/cy-$hi-1.log" | head -1)
cy_layout=$(sed -n 's/.*\] Using \(.*\) layout\./\1/p' "$work/cy-$hi-1.log" | head -1)
cy_device=$(sed -n 's/^Path tracing on: //p' "$work/cy-$hi-1.log" | head -1)
ibpt_line=$(tail -1 "$work/pt-$hi-1.log")
ibpt_line_ibpt=$(tail -1 "$work/ibpt-$hi-1.log")
ibpt_line_norr=$(tail -1 "$work/pt-norr-$hi-1.log")

"$py" - "$work" "$lo" "$hi" "$reps" > "$work/report.md" <<'EOF'
import sys, statistics
import numpy as np
import OpenEXR

work, lo, hi, reps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
npx = 256 * 256
rows = {}
for line in open(work + "/times"):
    cfg, spp, rep, *ts = line.split()
    rows.setdefault((cfg, int(spp)), []).append([float(t) for t in ts])

# Paths per pixel sample: ibpt's IBPT technique traces one camera path and
# one light path per pixel sample.
info = {
    "cy": ("Cycles 3.4 (CPU)", "path tracing (MIS)", "Cycles' (from vertex 5)", 1),
    "pt": ("ibpt-render (PoCL)", "pt (MIS: VE+VI)", "ibpt's (from vertex 5)", 1),
    "ibpt": ("ibpt-render (PoCL)", "ibpt (PT + LT, 4 strategies)", "ibpt's (from vertex 5)", 2),
    "cy-norr": ("Cycles 3.4 (CPU)", "path tracing (MIS)", "none", 1),
    "pt-norr": ("ibpt-render (PoCL)", "pt (MIS: VE+VI)", "none", 1),
}
order = ("cy", "pt", "ibpt", "cy-norr", "pt-norr")
kinds = ("wall", "in-process", "path tracing only")

def fastest(cfg, spp, k):
    return min(r[k] for r in rows[(cfg, spp)])

def rate(cfg, k):
    """pixel samples/s from the fastest run at each spp."""
    return npx * (hi - lo) / (fastest(cfg, hi, k) - fastest(cfg, lo, k))

def baseline(cfg):
    return "cy-norr" if cfg.endswith("norr") else "cy"

print("### Times (seconds; fastest of %d, then every repetition in order)" % reps)
print()
print("| renderer | technique | Russian roulette | spp | wall | wall, all | in-process | in-process, all | path tracing only |")
print("|---|---|---|---|---|---|---|---|---|")
for cfg in order:
    name, tech, rr, ppp = info[cfg]
    for spp in (lo, hi):
        rs = rows[(cfg, spp)]
        print("| %s | %s | %s | %d | %.2f | %s | %.2f | %s | %.2f |" % (
            name, tech, rr, spp, fastest(cfg, spp, 0), ", ".join("%.2f" % r[0] for r in rs),
            fastest(cfg, spp, 1), ", ".join("%.2f" % r[1] for r in rs), fastest(cfg, spp, 2)))
print()
print("### Throughput (from t(%d spp) - t(%d spp))" % (hi, lo))
print()
print("| renderer | technique | Russian roulette | pixel samples/s (wall) | paths/s (wall) | "
      "ratio ibpt/Cycles (paths/s, wall) | ratio (in-process) | ratio (path tracing only) | "
      "pixel samples/s per repetition (wall) |")
print("|---|---|---|---|---|---|---|---|---|")
for cfg in order:
    name, tech, rr, ppp = info[cfg]
    b = baseline(cfg)
    ratios = []
    for k in range(3):
        ratios.append("1 (baseline)" if cfg == b else "%.2f" % (rate(cfg, k) * ppp / rate(b, k)))
    per_rep = ", ".join("%.4g" % (npx * (hi - lo) / (h[0] - l[0]))
                        for l, h in zip(rows[(cfg, lo)], rows[(cfg, hi)]))
    print("| %s | %s | %s | %.4g | %.4g | %s | %s | %s | %s |" % (
        name, tech, rr, rate(cfg, 0), rate(cfg, 0) * ppp, *ratios, per_rep))
print()

def rd(p):
    with OpenEXR.File(p) as f:
        return f.channels()["RGB"].pixels.astype(np.float64)

def compare(a, b):
    ma, mb = a.mean(axis=(0, 1)), b.mean(axis=(0, 1))
    # 32x32-pixel blocks of the mean of R, G, B
    ba = a.mean(axis=2).reshape(8, 32, 8, 32).mean(axis=(1, 3))
    bb = b.mean(axis=2).reshape(8, 32, 8, 32).mean(axis=(1, 3))
    mask = (ba + bb) > 1e-3
    rel = np.abs(ba - bb)[mask] / (0.5 * (ba + bb)[mask])
    return ma, mb, abs(ma.mean() - mb.mean()) / mb.mean(), np.median(rel), rel.max()

print("## Image check (mean linear radiance, R G B; relative difference of the RGB means; "
      "32x32-pixel block means: median and largest relative difference, noise included)")
print()
print("| images | Cycles mean | ibpt mean | rel. diff | blocks median | blocks max |")
print("|---|---|---|---|---|---|")
pairs = [("Cycles vs ibpt pt, %d spp, scene RR" % hi, "cy-%d-1" % hi, "pt-%d-1" % hi),
         ("Cycles vs ibpt ibpt, %d spp, scene RR" % hi, "cy-%d-1" % hi, "ibpt-%d-1" % hi),
         ("Cycles vs ibpt pt, %d spp, no RR" % hi, "cy-norr-%d-1" % hi, "pt-norr-%d-1" % hi),
         ("depth 2 (Cycles max_bounces 0), %d spp" % hi, "depth-cy-2", "depth-pt-2"),
         ("depth 3 (Cycles max_bounces 1), %d spp" % hi, "depth-cy-3", "depth-pt-3")]
worst = 0.0
for label, a, b in pairs:
    ma, mb, d, med, mx = compare(rd("%s/%s.exr" % (work, a)), rd("%s/%s.exr" % (work, b)))
    worst = max(worst, d)
    print("| %s | %.4f %.4f %.4f | %.4f %.4f %.4f | %.2f%% | %.1f%% | %.1f%% |" %
          (label, *ma, *mb, 100 * d, 100 * med, 100 * mx))
print()
print("Largest difference of the means: %.2f%% (%s)." %
      (100 * worst, "the scenes agree" if worst < 0.10 else "MISMATCH: the Cycles set-up differs"))
EOF

mkdir -p bench/results
{
  echo "# Path throughput: ibpt-render against Blender Cycles (CPU), cornell-glass, $(date -u +%Y-%m-%d)"
  echo
  echo "Machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores ($(lscpu | sed -n 's/^Thread(s) per core: *//p') thread per core), $(free -g | awk '/Mem:/{print $2}') GiB; $(uname -sr)."
  echo "Blender: $blender_version ($(dpkg-query -W -f='${Package} ${Version}' blender 2>/dev/null || echo unknown)); Cycles device: ${cy_device:-unknown}, ${cy_kernel:-?} kernels, ${cy_layout:-?} BVH."
  echo "ibpt: $ibpt (Release), one PoCL device (POCL_DEVICES unset): $devices."
  echo "PoCL: $(dpkg-query -W -f='${Package} ${Version}' pocl-opencl-icd 2>/dev/null || echo unknown)."
  echo "Command: \`REPS=$reps bench/run_cycles_compare.sh $lo $hi\`. Wait: $wait_note."
  echo "Load average (1, 5, 15 min) before the timed runs: $load_before; after: $load_after. Busiest processes at the start: $top_before."
  echo
  echo "## Commands (each timed by the shell, wall clock, start-up included)"
  echo
  echo '```'
  echo "blender -b --factory-startup --debug-cycles --python bench/cycles_cornell.py -- --scene $scene --samples N --out X.exr"
  echo "$ibpt $scene --technique pt --spp N --out X.exr --quiet"
  echo "$ibpt $scene --technique ibpt --spp N --out X.exr --quiet"
  echo "# no Russian roulette: the same with a copy of the scene with render.rr_depth = max_depth (32)"
  echo '```'
  echo
  echo "Order: $reps repetitions of { for N in $lo $hi: Cycles, ibpt pt, ibpt ibpt, Cycles (no RR), ibpt pt (no RR) }, after one untimed 1-spp warm-up of each renderer."
  echo
  echo "## Settings"
  echo
  echo "- Scene: \`$scene\`, 256x256, max_depth 32 segments, rr_depth 4; thin lens r = 0.02, focus 3.82, fov_y 40."
  echo "- Cycles (bench/cycles_cornell.py): quads as single-face meshes with the JSON vertices and winding;"
  echo "  spheres as smooth-shaded UV-sphere meshes, 256 x 128 segments (about 32.5 k triangles each; ibpt intersects analytic spheres);"
  echo "  Diffuse BSDF (roughness 0), Glossy BSDF SHARP (mirror, colour 0.95), Glass BSDF SHARP IOR 1.5; the light: Emission"
  echo "  (colour x strength = [34, 24, 8], radiance) added to its black diffuse, masked by Geometry.Backfacing so it emits on the"
  echo "  front only; world black; camera sensor fit vertical, angle_y 40 deg, DOF on, focus 3.82, f-stop = lens/(2 r) (lens 32.97 mm,"
  echo "  f/0.824, round aperture); box pixel filter width 1; CPU, $(nproc) threads, tile 256, SVM shading."
  echo "- Cycles integrator: max_bounces 30 and diffuse/glossy/transmission/transparent 30 (Cycles' B bounces allow B + 2 segments, checked"
  echo "  below: max_bounces 0 matches ibpt max_depth 2), caustics reflective and refractive on, filter glossy 0, clamping off,"
  echo "  light sampling threshold 0, adaptive sampling off, denoising off, path guiding off, no light tree in 3.4 (one light anyway),"
  echo "  min_light_bounces 3 (Russian roulette first applied at the vertex after bounce 4 = vertex 5, as ibpt's rr_depth 4); no RR"
  echo "  rows: min_light_bounces 31. Default sampler (Sobol/PMJ), seed 0. View transform Standard, EXR float32 scene-linear."
  echo "- \`$cy_settings\`"
  echo "- \`$cy_norr_settings\`"
  echo "- ibpt at $hi spp reported: \`$ibpt_line\`; \`$ibpt_line_ibpt\`; no RR: \`$ibpt_line_norr\`."
  echo
  echo "## Results"
  echo
  echo "pixel samples/s = 256 x 256 x ($hi - $lo) / (t($hi) - t($lo)), t the fastest wall time of the $reps repetitions."
  echo "paths/s = pixel samples/s, times 2 for ibpt's IBPT technique (a camera path and a light path per pixel sample)."
  echo "Wall: the shell's clock around the whole command (Blender's own start-up, about 4 s, included). In-process: Cycles'"
  echo "bpy.ops.render.render (sync, BVH build, rendering, EXR writing) and ibpt's \"in X s\" (rendering only). Path tracing only:"
  echo "Cycles' \"Path Tracing\" wall time (--debug-cycles) and ibpt's \"in X s\". The differences cancel every fixed cost."
  echo "The ratio compares against Cycles with the same Russian-roulette setting."
  echo
  cat "$work/report.md"
} > "$out"
cat "$out"
