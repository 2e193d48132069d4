#!/usr/bin/env python3
"""The status page in a real browser: headless Chromium, driven through
its DevTools protocol over a pipe (--remote-debugging-pipe: no websocket,
nothing but the standard library), against a real daemon and worker.

It loads the page, types a token, submits a job, and fails unless the DOM
shows the job's PT and LT progress advance (two distinct readings after
the first), the preview <img> loads (a blob: PNG with a size), pause and
resume work where the job offers them, and the two-click cancel ends the
job (in the DOM and in the API); an animation has a row of its own (its
progress, ETA and group actions) above its frames, and its pause, resume
and delete act on every frame. A screenshot of the page with the job
running goes to the path given last (docs/web-ui.png is one such).

usage: test_web_ui.py DAEMON WORKER SCREENSHOT.png
Exit 77 (skipped) when no Chromium is installed.
"""
import base64
import json
import re
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request

SRC = os.environ.get("IBPT_SOURCE_DIR", os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
DEADLINE = time.monotonic() + 420  # the whole test; ctest's TIMEOUT is above it


def fail(msg):
    print("test_web_ui: FAIL: " + msg, file=sys.stderr)
    raise SystemExit(1)


class Browser:
    """Chromium with the DevTools protocol on fds 3 (commands) and 4
    (replies and events), each message JSON ended by a NUL byte."""

    def __init__(self, exe, profile):
        cmd_r, self.cmd_w = os.pipe()
        self.ev_r, ev_w = os.pipe()

        def child():
            # Out of the way first (either may be 3 or 4), then onto 3 and 4
            # without close-on-exec.
            a, b = os.dup(cmd_r), os.dup(ev_w)
            os.dup2(a, 3)
            os.dup2(b, 4)

        args = [exe, "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--no-first-run", "--no-default-browser-check", "--disable-extensions",
                "--remote-debugging-pipe", "--user-data-dir=" + profile, "--window-size=1366,900", "about:blank"]
        self.log = open(os.path.join(profile, "..", "chromium.log"), "wb")
        self.proc = subprocess.Popen(args, preexec_fn=child, close_fds=False, stdout=self.log,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        os.close(cmd_r)
        os.close(ev_w)
        self.next_id = 0
        self.replies = {}
        self.cv = threading.Condition()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()
        self.session = None

    def _read(self):
        buf = b""
        while True:
            try:
                chunk = os.read(self.ev_r, 1 << 16)
            except OSError:
                chunk = b""
            if not chunk:
                with self.cv:
                    self.replies[None] = "closed"
                    self.cv.notify_all()
                return
            buf += chunk
            while b"\0" in buf:
                msg, buf = buf.split(b"\0", 1)
                m = json.loads(msg)
                if "id" in m:
                    with self.cv:
                        self.replies[m["id"]] = m
                        self.cv.notify_all()

    def call(self, method, params=None, session=True, timeout=60):
        with self.cv:
            self.next_id += 1
            i = self.next_id
        msg = {"id": i, "method": method, "params": params or {}}
        if session and self.session:
            msg["sessionId"] = self.session
        os.write(self.cmd_w, json.dumps(msg).encode() + b"\0")
        end = time.monotonic() + timeout
        with self.cv:
            while i not in self.replies:
                if None in self.replies:
                    fail("the browser went away during " + method)
                left = end - time.monotonic()
                if left <= 0:
                    fail("no answer to " + method)
                self.cv.wait(left)
            m = self.replies.pop(i)
        if "error" in m:
            fail("%s: %s" % (method, m["error"]))
        return m.get("result", {})

    def open(self, url):
        t = self.call("Target.createTarget", {"url": "about:blank"}, session=False)
        a = self.call("Target.attachToTarget", {"targetId": t["targetId"], "flatten": True}, session=False)
        self.session = a["sessionId"]
        self.call("Page.enable")
        self.call("Emulation.setDeviceMetricsOverride",
                  {"width": 1366, "height": 900, "deviceScaleFactor": 1, "mobile": False})
        self.call("Page.navigate", {"url": url})

    def js(self, expr):
        r = self.call("Runtime.evaluate", {"expression": expr, "returnByValue": True, "awaitPromise": True})
        if "exceptionDetails" in r:
            fail("page script %r: %s" % (expr, r["exceptionDetails"].get("text")))
        return r["result"].get("value")

    def wait(self, expr, what, timeout=60):
        end = min(time.monotonic() + timeout, DEADLINE)
        while time.monotonic() < end:
            v = self.js(expr)
            if v:
                return v
            time.sleep(0.2)
        fail("timed out waiting for " + what + " (" + expr + ")")

    def close(self):
        try:
            self.call("Browser.close", session=False, timeout=10)
        except SystemExit:
            pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        self.log.close()


def http(method, url, token, body=None, ctype=None):
    req = urllib.request.Request(url, data=body, method=method)
    req.add_header("Authorization", "Bearer " + token)
    if ctype:
        req.add_header("Content-Type", ctype)
    with urllib.request.urlopen(req, timeout=60) as r:
        return json.loads(r.read())


def main():
    if len(sys.argv) != 4:
        print(__doc__, file=sys.stderr)
        return 2
    daemon_bin, worker_bin, shot = sys.argv[1:]
    exe = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if not exe:
        print("test_web_ui: no Chromium installed (apt-get install chromium); skipped")
        return 77
    tmp = tempfile.mkdtemp(prefix="ibpt-test-webui-")
    procs = []
    browser = None
    try:
        data = os.path.join(tmp, "data")
        dlog = open(os.path.join(tmp, "daemon.log"), "wb")
        d = subprocess.Popen([daemon_bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", data],
                             stdout=subprocess.PIPE, stderr=dlog)
        procs.append(d)
        line = d.stdout.readline().decode().split()
        if len(line) < 6 or line[0] != "ibpt-daemon":
            fail("daemon's first line: %r" % line)
        base, workers = "http://" + line[2], line[4]
        token = open(os.path.join(data, "admin.token")).read().strip()
        env = dict(os.environ, POCL_DEVICES="pthread")
        wlog = open(os.path.join(tmp, "worker.log"), "wb")
        procs.append(subprocess.Popen([worker_bin, "--connect", workers, "--devices", "0", "--name", "ui-worker",
                                       "--token-file", os.path.join(data, "worker.token")],
                                      stdout=wlog, stderr=subprocess.STDOUT, env=env))

        profile = os.path.join(tmp, "profile")
        os.mkdir(profile)
        browser = Browser(exe, profile)
        browser.call("Browser.getVersion", session=False, timeout=90)
        browser.open(base + "/")
        b = browser
        b.wait("document.readyState === 'complete' && !document.querySelector('#login').hidden", "the token form")
        # Type the token as a person would: focus the field, insert the text, press Connect.
        b.js("document.querySelector('#token').focus()")
        b.call("Input.insertText", {"text": token})
        b.js("document.querySelector('#login-go').click()")
        b.wait("document.querySelector('#conn').textContent === 'live'", "the event stream")
        b.wait("document.querySelector('#workers tbody tr[data-worker]') !== null", "the worker's row")
        if "ui-worker" not in b.js("document.querySelector('#workers tbody').textContent"):
            fail("the workers table does not name the worker")

        scene = open(os.path.join(SRC, "scenes", "cornell-caustic.json"), "rb").read()
        job = http("POST", base + "/api/v1/jobs?width=160&height=120&spp=0&time=120&name=web-ui", token, scene,
                   "application/json")
        jid = job["id"]
        row = "document.querySelector('#jobs tr[data-job=\"%s\"]')" % jid
        b.wait(row + " !== null", "the job's row")
        # The worker may first build its kernels (minutes under ASan on a loaded machine).
        b.wait(row + ".querySelector('.state').textContent === 'running'", "the job running", timeout=300)
        bars = "(() => { const r = %s; return r ? [...r.querySelectorAll('.bar em')].map(e => e.textContent).join(' ') : ''; })()" % row
        seen = [b.wait(bars, "progress bars")]
        end = min(time.monotonic() + 90, DEADLINE)
        while len(seen) < 3 and time.monotonic() < end:
            v = b.js(bars)
            if v != seen[-1]:
                seen.append(v)
            time.sleep(0.2)
        print("progress in the DOM (PT LT):", " -> ".join(seen))
        if len(seen) < 3:
            fail("the DOM shows no progress change: " + " -> ".join(seen))
        nums = [sum(int(x) for x in s.replace("/", " ").split()[::2] if x.isdigit()) for s in seen]
        if not all(a < b2 for a, b2 in zip(nums, nums[1:])):
            fail("progress went back: %s" % nums)
        # The one progress figure (below 100% while running) and the ETA
        # (this job has a time limit, so it has one from the start).
        pc = b.js(row + ".querySelector('.progress').textContent")
        if not re.fullmatch(r"\d{1,2}%", pc):
            fail("the Done column shows %r for a running job" % pc)
        eta = b.js(row + ".querySelector('.eta').textContent")
        if not re.fullmatch(r"[0-9.]+[smhd].*", eta):
            fail("the ETA column shows %r for a running job with a time limit" % eta)
        print("progress column:", pc, " eta:", eta)
        b.wait("(() => { const i = document.querySelector('#preview'); return i.src.startsWith('blob:') && i.complete && i.naturalWidth === 160 && i.naturalHeight === 120; })()",
               "the preview image", timeout=60)
        src1 = b.js("document.querySelector('#preview').src")
        b.wait("document.querySelector('#preview').src !== %s" % json.dumps(src1), "the preview refreshing", timeout=60)
        print("preview: a 160x120 PNG, refreshed as samples arrived")
        png = b.call("Page.captureScreenshot", {"format": "png"})["data"]
        with open(shot, "wb") as f:
            f.write(base64.b64decode(png))
        print("screenshot:", shot)

        actions = b.js(row + ".querySelector('td.actions').textContent")
        btn = row + ".querySelector('button[data-action=\"%s\"]')"
        if b.js("!!" + btn % "pause"):
            b.js(btn % "pause" + ".click()")
            b.wait(row + ".querySelector('.state').textContent === 'paused'", "the job paused")
            b.wait("!!" + btn % "resume", "a resume button")
            b.js(btn % "resume" + ".click()")
            b.wait(row + ".querySelector('.state').textContent === 'running'", "the job running again")
            print("pause and resume: pressed, the state followed")
        else:
            print("pause/resume: not offered by this daemon (actions: %s)" % actions.strip())
        b.js(btn % "cancel" + ".click()")
        b.wait(btn % "cancel" + ".textContent.startsWith('Sure')", "the cancel button asking to confirm")
        b.js(btn % "cancel" + ".click()")
        b.wait(row + ".querySelector('.state').textContent === 'cancelled'", "the job cancelled in the DOM")
        if http("GET", base + "/api/v1/jobs/" + jid, token)["state"] != "cancelled":
            fail("the API does not show the job cancelled")
        if b.js("!!" + btn % "cancel"):
            fail("a cancelled job still shows a cancel button")
        print("cancel: two clicks, the job cancelled (DOM and API)")
        # Continue: this job has a time limit and no sample target, so the
        # page asks for a new time limit (samples per pixel were refused:
        # the daemon takes only time= there); 2 s more than it rendered.
        b.wait("!!" + btn % "continue", "a continue button on the cancelled job")
        el = http("GET", base + "/api/v1/jobs/" + jid, token)["elapsed_seconds"]
        b.js("window.__asked = null; window.prompt = (q) => { window.__asked = q; return %s; }"
             % json.dumps("%.1f" % (el + 2)))
        b.js(btn % "continue" + ".click()")
        b.wait("window.__asked !== null", "the continue prompt")
        if "time limit" not in b.js("window.__asked"):
            fail("continue on a time-limited job asks %r" % b.js("window.__asked"))
        b.wait(row + ".querySelector('.state').textContent === 'done'", "the continued job done", timeout=120)
        if b.js("document.querySelector('#message') && document.querySelector('#message').textContent"):
            fail("continue left a message: %r" % b.js("document.querySelector('#message').textContent"))
        print("continue: asked for a new time limit, the job rendered on to it")
        b.js(btn % "delete" + ".click()")
        b.wait(btn % "delete" + ".textContent.startsWith('Sure')", "the delete button asking to confirm")
        b.js(btn % "delete" + ".click()")
        b.wait("!" + row, "the deleted job's row gone", timeout=60)
        print("delete: two clicks, the row gone")
        # An animation: one row for it as a whole (its progress, ETA and the
        # group actions, from the stream's `group` events), its frames
        # below it; its pause acts on every frame, its delete on all.
        anim = http("POST", base + "/api/v1/jobs?width=32&height=24&spp=2&frames=1..3&require=nobody-has-this&name=web-anim",
                    token, scene, "application/json")
        gid = anim["id"]
        grow = "document.querySelector('#jobs tr[data-group=\"%s\"]')" % gid
        gbtn = grow + ".querySelector('button[data-action=\"%s\"]')"
        frames = "[...document.querySelectorAll('#jobs tr.frame')]"
        b.wait(grow + " !== null", "the animation's row")
        b.wait(frames + ".length === 3", "its three frame rows")
        text = b.js(grow + ".textContent")
        if "frames 1–3" not in text or "0/3 done" not in text:
            fail("the animation's row reads %r" % text)
        if b.js(grow + ".querySelector('.progress').textContent") != "0%":
            fail("the animation's Done column: %r" % b.js(grow + ".querySelector('.progress').textContent"))
        if b.js(grow + ".querySelector('.eta').textContent") != "–":
            fail("the animation's ETA column: %r" % b.js(grow + ".querySelector('.eta').textContent"))
        if not b.js("%s.nextElementSibling && %s.nextElementSibling.classList.contains('frame')" % (grow, grow)):
            fail("the frames do not follow their animation's row")
        acts = b.js("[...%s.querySelectorAll('button')].map(x => x.dataset.action).join(',')" % grow)
        if acts != "cancel,pause,priority,delete":
            fail("the animation's actions: %r" % acts)
        b.js(gbtn % "pause" + ".click()")
        b.wait(grow + ".querySelector('.state').textContent === 'paused'", "the animation paused")
        b.wait(frames + ".every(r => r.querySelector('.state').textContent === 'paused')", "every frame paused")
        b.wait("!!" + gbtn % "resume", "the animation's resume button")
        b.js(gbtn % "resume" + ".click()")
        b.wait(grow + ".querySelector('.state').textContent === 'queued'", "the animation queued again")
        if http("GET", base + "/api/v1/jobs/" + gid, token)["state"] != "queued":
            fail("the API does not show the animation queued")
        b.js(gbtn % "delete" + ".click()")
        b.wait(gbtn % "delete" + ".textContent.startsWith('Sure')", "the animation's delete asking to confirm")
        b.js(gbtn % "delete" + ".click()")
        b.wait("!" + grow + " && " + frames + ".length === 0", "the animation and its frames gone", timeout=60)
        print("animation: a row with its progress, ETA and group actions; pause, resume and delete acted on every frame")
        browser.close()
        browser = None
        for p in reversed(procs):
            p.send_signal(signal.SIGTERM)
            if p.wait(60) != 0:
                fail("%s exited %d after SIGTERM (see its log)" % (p.args[0], p.returncode))
        print("test_web_ui: all passed")
        return 0
    finally:
        if browser:
            browser.close()
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
