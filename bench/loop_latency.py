#!/usr/bin/env python3
"""Loop-latency benchmark (not a test): how long the daemon's event loop is
blocked, seen from outside and from inside.

Outside: a probe sends GET /healthz every 20 ms on one kept-alive connection
and records each answer's latency (a blocked loop answers late); this works
for any daemon binary, so an old one can be compared. Inside: the daemon's
own histogram of loop-iteration busy time (ibpt_loop_iteration_seconds in
/metrics, when the binary has it).

Scenarios: "burst" (no worker: 200 submissions of a 32x32 scene from 8
clients at once, each answered 201: the job-table commit of each), "soak" (one worker, a small job every 0.2 s and 8 clients polling
/api/v1/workers for SECONDS), "4k" (a 3840x2160 job of 1 spp per
technique on 4 workers, one PoCL device each) and "bigscene" (no worker:
one submission of bench/make_scale_gltf.py's grid of N x N quads, default
301, whose four 4096 x 4096 textures make a compiled scene of about
300 MiB: its import, sealing and SHA-256, until the 201).

usage: bench/loop_latency.py DAEMON WORKER [--scenario soak|4k|bigscene|burst] [--seconds S] [--grid N] [--label L]
Prints one Markdown table row per scenario.
"""
import argparse
import http.client
import io
import os
import subprocess
import sys
import tarfile
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class Daemon:
    def __init__(self, binary):
        self.data = tempfile.mkdtemp(prefix="ibpt-loop-")
        self.log = open(os.path.join(self.data, "daemon.log"), "w")
        self.p = subprocess.Popen([binary, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data",
                                   self.data, "--rate-limit", "0"], stdout=subprocess.PIPE, stderr=self.log,
                                  text=True)
        parts = self.p.stdout.readline().split()
        self.http, self.workers = parts[2], parts[4]
        self.token = open(os.path.join(self.data, "admin.token")).read().strip()
        self.wtoken = open(os.path.join(self.data, "worker.token")).read().strip()

    def conn(self):
        host, port = self.http.rsplit(":", 1)
        return http.client.HTTPConnection(host, int(port), timeout=120)

    def request(self, method, path, body=None, ctype=None):
        h = {"Authorization": f"Bearer {self.token}"}
        if ctype:
            h["Content-Type"] = ctype
        # A reset connection (a loaded machine's listen queue) is tried again.
        for attempt in range(5):
            c = self.conn()
            try:
                c.request(method, path, body=body, headers=h)
                r = c.getresponse()
                out = r.read()
                return r.status, out
            except (ConnectionError, http.client.HTTPException):
                if attempt == 4 or method != "GET":
                    raise
                time.sleep(0.5)
            finally:
                c.close()

    def stop(self):
        self.p.terminate()
        self.p.wait(timeout=60)


def probe(d, stop, out):
    c = d.conn()
    while not stop.is_set():
        t0 = time.monotonic()
        try:
            c.request("GET", "/healthz")
            c.getresponse().read()
        except Exception:
            c.close()
            c = d.conn()
            continue
        out.append(time.monotonic() - t0)
        time.sleep(0.02)


def pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))] if xs else float("nan")


def inside(d):
    st, body = d.request("GET", "/metrics")
    m = {}
    for line in body.decode().splitlines():
        if line and not line.startswith("#"):
            k, v = line.rsplit(" ", 1)
            m[k] = float(v)
    total = m.get("ibpt_loop_iteration_seconds_count")
    if not total:
        return None
    buckets = sorted((float(k.split('"')[1]), v) for k, v in m.items()
                     if k.startswith("ibpt_loop_iteration_seconds_bucket") and "+Inf" not in k)
    p99 = next((le for le, v in buckets if v >= 0.99 * total), float("inf"))
    return p99, m.get("ibpt_loop_iteration_max_seconds", float("nan")), int(total)


def start_workers(d, binary, n):
    env = dict(os.environ, POCL_DEVICES="pthread", IBPT_WORKER_TOKEN=d.wtoken)
    return [subprocess.Popen([binary, "--connect", d.workers, "--name", f"w{i}"], env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for i in range(n)]


def run(args):
    d = Daemon(args.daemon)
    scene = open(os.path.join(ROOT, "scenes", "cornell-caustic.json"), "rb").read()
    ws = start_workers(d, args.worker, {"soak": 1, "4k": 4}.get(args.scenario, 0))
    bundle = None
    if args.scenario == "bigscene":
        src = tempfile.mkdtemp(prefix="ibpt-loop-grid-")
        subprocess.run([sys.executable, os.path.join(ROOT, "bench", "make_scale_gltf.py"), src, str(args.grid)],
                       check=True, stdout=subprocess.DEVNULL)
        os.rename(os.path.join(src, "grid.gltf"), os.path.join(src, "scene.gltf"))
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w") as tf:
            for name in sorted(os.listdir(src)):
                tf.add(os.path.join(src, name), arcname=name)
        bundle = buf.getvalue()
        subprocess.run(["rm", "-rf", src])
    time.sleep(1.5)
    lat, stop = [], threading.Event()
    pt = threading.Thread(target=probe, args=(d, stop, lat), daemon=True)
    pt.start()
    t0 = time.monotonic()
    if args.scenario == "soak":
        def poller():
            c = d.conn()
            while not stop.is_set():
                c.request("GET", "/api/v1/workers", headers={"Authorization": f"Bearer {d.token}"})
                c.getresponse().read()
        ps = [threading.Thread(target=poller, daemon=True) for _ in range(8)]
        for p in ps:
            p.start()
        while time.monotonic() - t0 < args.seconds:
            d.request("POST", "/api/v1/jobs?spp=2&width=32&height=32&name=soak", scene, "application/json")
            time.sleep(0.2)
        what = f"soak {args.seconds} s"
    elif args.scenario == "burst":
        codes = []

        def submitter(k):
            for i in range(k, 200, 8):
                st, _ = d.request("POST", f"/api/v1/jobs?spp=1&width=32&height=32&name=burst{i}", scene,
                                  "application/json")
                codes.append(st)
        ss = [threading.Thread(target=submitter, args=(k,)) for k in range(8)]
        for s in ss:
            s.start()
        for s in ss:
            s.join()
        assert codes.count(201) == 200, codes
        what = "200 submissions (32x32), 8 clients at once"
    elif args.scenario == "bigscene":
        st, body = d.request("POST", "/api/v1/jobs?spp=1&width=64&height=64&name=grid", bundle, "application/x-tar")
        assert st == 201, body
        what = f"one submission of a {args.grid}x{args.grid} grid with 4 4096x4096 textures"
    else:
        st, body = d.request("POST", "/api/v1/jobs?spp=1&width=3840&height=2160&name=4k", scene,
                             "application/json")
        assert st == 201, body
        jid = body.decode().split('"id":"')[1].split('"')[0]
        while True:
            st, body = d.request("GET", f"/api/v1/jobs/{jid}")
            if b'"state":"done"' in body or b'"state":"failed"' in body:
                break
            time.sleep(0.5)
        what = "3840x2160, 1+1 spp, 4 workers"
    wall = time.monotonic() - t0
    stop.set()
    pt.join()
    if args.scenario == "soak":
        for p in ps:
            p.join()
    ins = inside(d)
    for w in ws:
        w.terminate()
    for w in ws:
        w.wait(timeout=60)
    d.stop()
    inside_s = (f"{ins[0] * 1000:.0f} ms | {ins[1] * 1000:.0f} ms ({ins[2]} iterations)" if ins else "n/a | n/a")
    print(f"| {args.label} | {what} | {wall:.1f} s | {len(lat)} | {pct(lat, 0.5) * 1000:.1f} ms | "
          f"{pct(lat, 0.99) * 1000:.1f} ms | {max(lat) * 1000:.0f} ms | {inside_s} |")
    subprocess.run(["rm", "-rf", d.data])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("daemon")
    ap.add_argument("worker")
    ap.add_argument("--scenario", default="soak", choices=["soak", "4k", "bigscene", "burst"])
    ap.add_argument("--grid", type=int, default=301)
    ap.add_argument("--seconds", type=float, default=20)
    ap.add_argument("--label", default="")
    run(ap.parse_args())


if __name__ == "__main__":
    sys.exit(main())
