#!/usr/bin/env python3
"""Farm benchmark (not a test): a local daemon with one worker, then with two
(one PoCL device each), renders the same full-HD job; reports job time,
samples per second, the fraction of device time lost to scheduling and
transfers (1 - device busy time / (wall time x devices)) and the bytes on the
wire per pass. Writes bench/results/farm-<host>.md.

usage: bench/farm_bench.py BUILD_DIR [--spp N] [--width W --height H]
"""
import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import time
import urllib.request

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


TOKEN = {}


def get(http, path):
    req = urllib.request.Request(f"http://{http}{path}",
                                 headers={"Authorization": f"Bearer {TOKEN['admin']}"})
    with urllib.request.urlopen(req, timeout=30) as r:
        return r.read()


def metrics(http):
    out = {}
    for line in get(http, "/metrics").decode().splitlines():
        if line and not line.startswith("#"):
            k, v = line.rsplit(" ", 1)
            out[k] = float(v)
    return out


def run(build, nworkers, spp, width, height, scene):
    data = f"/tmp/ibpt-farm-bench-{os.getpid()}-{nworkers}"
    subprocess.run(["rm", "-rf", data], check=True)
    d = subprocess.Popen([f"{build}/daemon/ibpt-daemon", "--http", "127.0.0.1:0", "--workers",
                          "127.0.0.1:0", "--data", data], stdout=subprocess.PIPE,
                         stderr=subprocess.DEVNULL, text=True)
    first = d.stdout.readline().split()
    http, workers = first[2], first[4]
    # The daemon leaves its tokens in its data folder (no --auth).
    with open(f"{data}/admin.token") as f:
        TOKEN["admin"] = f.read().strip()
    env = dict(os.environ, POCL_DEVICES="pthread pthread", IBPT_DATA=data)
    ws = [subprocess.Popen([f"{build}/worker/ibpt-worker", "--connect", workers, "--devices", str(i),
                            "--name", f"bench{i}"], env=env, stderr=subprocess.DEVNULL)
          for i in range(nworkers)]
    # Wait until every worker has joined.
    while len(json.loads(get(http, "/api/v1/workers"))["workers"]) < nworkers:
        time.sleep(0.1)
    with open(scene, "rb") as f:
        body = f.read()
    before = metrics(http)
    req = urllib.request.Request(
        f"http://{http}/api/v1/jobs?spp={spp}&width={width}&height={height}&name=bench",
        data=body, headers={"Content-Type": "application/json", "Authorization": f"Bearer {TOKEN['admin']}"},
        method="POST")
    t0 = time.time()
    job = json.loads(urllib.request.urlopen(req, timeout=60).read())
    while job["state"] not in ("done", "failed", "cancelled"):
        time.sleep(0.2)
        job = json.loads(get(http, f"/api/v1/jobs/{job['id']}"))
    wall = time.time() - t0
    after = metrics(http)
    results = after["ibpt_results_total"] - before["ibpt_results_total"]
    rx = after["ibpt_worker_bytes_received_total"] - before["ibpt_worker_bytes_received_total"]
    tx = after["ibpt_worker_bytes_sent_total"] - before["ibpt_worker_bytes_sent_total"]
    for w in ws:
        w.terminate()
    for w in ws:
        w.wait()
    d.terminate()
    d.wait()
    subprocess.run(["rm", "-rf", data], check=True)
    passes = job["spp_pt"] + job["spp_lt"]
    render = job["elapsed_seconds"]
    return {
        "workers": nworkers, "state": job["state"], "spp_pt": job["spp_pt"], "spp_lt": job["spp_lt"],
        "wall": wall, "render": render,
        "samples_per_second": passes * width * height / render,
        "lost": 1 - job["device_seconds"] / (render * nworkers),
        "results": results, "bytes_per_pass": rx / passes, "bytes_per_result": rx / max(results, 1),
        "bytes_to_workers": tx,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("build")
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=1080)
    ap.add_argument("--scene", default=os.path.join(ROOT, "scenes", "cornell-caustic.json"))
    a = ap.parse_args()
    rows = [run(a.build, n, a.spp, a.width, a.height, a.scene) for n in (1, 2)]
    cpu = "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    lines = [
        f"# Farm benchmark, {time.strftime('%Y-%m-%d', time.gmtime())}",
        "",
        f"Machine: {cpu}, {os.cpu_count()} cores, {platform.platform()}. One PoCL device per worker "
        "(two PoCL devices share the same two cores, so two workers do not double throughput here).",
        f"Command: `bench/farm_bench.py {a.build} --spp {a.spp} --width {a.width} --height {a.height}` "
        f"on `{os.path.relpath(a.scene, ROOT)}` (IBPT, 1:1).",
        "",
        "| workers | spp (PT+LT) | job seconds | samples/s | device time lost to scheduling and transfers | "
        "results | bytes per pass (worker to daemon, zstd) | bytes per result | bytes to workers |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['workers']} | {r['spp_pt']}+{r['spp_lt']} | {r['render']:.1f} | {r['samples_per_second']:.3g} | "
            f"{100 * r['lost']:.1f}% | {r['results']:.0f} | {r['bytes_per_pass']:.3g} | "
            f"{r['bytes_per_result']:.3g} | {r['bytes_to_workers']:.3g} |")
    raw = a.width * a.height * 12
    lines += ["", f"An uncompressed pass is {raw:.3g} bytes (float32 RGB sums)."]
    text = "\n".join(lines) + "\n"
    print(text)
    os.makedirs(os.path.join(ROOT, "bench", "results"), exist_ok=True)
    out = os.path.join(ROOT, "bench", "results", f"farm-{socket.gethostname().split('.')[0]}.md")
    with open(out, "w") as f:
        f.write(text)
    print(f"wrote {out}")
    return 0 if all(r["state"] == "done" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
