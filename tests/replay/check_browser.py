#!/usr/bin/env python3
"""Opens a replay HTML file in headless Chromium and checks it as a person would look at it.

Drives Chromium over the DevTools protocol on a pipe (--remote-debugging-pipe: NUL-separated JSON
on file descriptors 3 and 4), standard library only. Checks:
  1. the page loads with no console errors, warnings of type error, or uncaught exceptions;
  2. frame 0 draws the expected number of herders and targets at the expected pixel positions
     (from EXPECTED, computed from the recorded state by the Rust side), read back through
     window.replay.drawnPositions(), AND a screenshot has the herder / target colours there;
  3. after scrubbing the slider to frame k (an 'input' event, as a drag does), the drawn positions
     and the step counter are frame k's, and the screenshot shows them;
  4. clicking Play (a real mouse click at the button) advances the step counter.

usage: check_browser.py REPLAY.html EXPECTED.json [--chromium PATH] [--keep-screenshots DIR]
EXPECTED: {"size", "herder_rgb", "target_out_rgb", "target_in_rgb", "herder_radius",
           "frames": [{"frame", "step", "herders": [[px, py]], "targets": [[px, py, inside]]}]}
"""
import argparse
import base64
import json
import os
import subprocess
import sys
import tempfile
import time


class Cdp:
    def __init__(self, chromium, user_dir):
        r_cmd, w_cmd = os.pipe()   # we write commands -> chromium reads fd 3
        r_res, w_res = os.pipe()   # chromium writes fd 4 -> we read
        args = [chromium, "--headless", "--remote-debugging-pipe", "--no-sandbox",
                "--disable-gpu", "--no-first-run", "--no-default-browser-check",
                "--disable-extensions", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--mute-audio",
                "--allow-file-access-from-files", "--hide-scrollbars",
                "--user-data-dir=" + user_dir, "about:blank"]

        def child():
            os.dup2(r_cmd, 3)
            os.dup2(w_res, 4)

        self.proc = subprocess.Popen(args, pass_fds=(3, 4), preexec_fn=child,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        os.close(r_cmd)
        os.close(w_res)
        self.w = os.fdopen(w_cmd, "wb", buffering=0)
        self.r = os.fdopen(r_res, "rb", buffering=0)
        self.buf = b""
        self.next_id = 0
        self.events = []
        self.session = None

    def _read_msg(self, deadline):
        while b"\0" not in self.buf:
            if time.time() > deadline:
                raise TimeoutError("no answer from chromium")
            chunk = self.r.read(1 << 16)
            if not chunk:
                raise RuntimeError("chromium closed the pipe: " +
                                   self.proc.stderr.read().decode(errors="replace")[-2000:])
            self.buf += chunk
        msg, self.buf = self.buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method, params=None, timeout=30, session=True):
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params or {}}
        if session and self.session:
            msg["sessionId"] = self.session
        self.w.write(json.dumps(msg).encode() + b"\0")
        deadline = time.time() + timeout
        while True:
            m = self._read_msg(deadline)
            if m.get("id") == self.next_id:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})
            if "method" in m:
                self.events.append(m)

    def wait_event(self, method, timeout=30):
        deadline = time.time() + timeout
        for i, e in enumerate(self.events):
            if e["method"] == method:
                return self.events.pop(i)
        while True:
            m = self._read_msg(deadline)
            if "method" in m:
                if m["method"] == method:
                    return m
                self.events.append(m)

    def eval(self, expr):
        r = self.call("Runtime.evaluate", {"expression": expr, "returnByValue": True,
                                           "awaitPromise": True})
        if "exceptionDetails" in r:
            raise RuntimeError(f"evaluating {expr!r}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def close(self):
        try:
            self.call("Browser.close", session=False, timeout=5)
        except Exception:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


PIXELS_JS = """(async () => {
  const img = new Image();
  img.src = "data:image/png;base64,%s";
  await img.decode();
  const c = document.createElement("canvas");
  c.width = img.naturalWidth; c.height = img.naturalHeight;
  const g = c.getContext("2d");
  g.drawImage(img, 0, 0);
  const d = g.getImageData(0, 0, c.width, c.height).data;
  return %s.map(([x, y]) => (x < 0 || y < 0 || x >= c.width || y >= c.height) ? null
    : [d[4 * (y * c.width + x)], d[4 * (y * c.width + x) + 1], d[4 * (y * c.width + x) + 2]]);
})()"""


def screenshot_pixels(cdp, png_b64, points):
    """Decodes the screenshot with the browser's own PNG decoder (an Image and a detached
    canvas, never added to the page) and returns the RGB of each (x, y) page pixel."""
    return cdp.eval(PIXELS_JS % (png_b64, json.dumps(points)))


class Checker:
    def __init__(self):
        self.failures = []
        self.passed = 0

    def check(self, ok, what):
        if ok:
            self.passed += 1
        else:
            self.failures.append(what)
            print("FAIL:", what, flush=True)


def close_rgb(a, b, tol=6):
    return all(abs(x - y) <= tol for x, y in zip(a, b))


def check_frame(cdp, chk, exp, fr, tag, shots):
    drawn = cdp.eval("window.replay.drawnPositions()")
    chk.check(cdp.eval("window.replay.frame()") == fr["frame"], f"{tag}: frame() is {fr['frame']}")
    chk.check(cdp.eval("window.replay.step()") == fr["step"], f"{tag}: step() is {fr['step']}")
    counter = cdp.eval("document.getElementById('step').textContent")
    chk.check(counter.split(" / ")[0] == str(fr["step"]),
              f"{tag}: step counter shows {fr['step']} (shows {counter!r})")
    chk.check(len(drawn["herders"]) == len(fr["herders"]),
              f"{tag}: {len(fr['herders'])} herders drawn (got {len(drawn['herders'])})")
    chk.check(len(drawn["targets"]) == len(fr["targets"]),
              f"{tag}: {len(fr['targets'])} targets drawn (got {len(drawn['targets'])})")
    worst = 0.0
    for d, e in zip(drawn["herders"] + drawn["targets"], fr["herders"] + fr["targets"]):
        worst = max(worst, abs(d[0] - e[0]), abs(d[1] - e[1]))
    chk.check(worst < 0.25, f"{tag}: drawn positions within 0.25 px of the recorded state "
                            f"(worst {worst:.4f} px)")
    # The screenshot: the pixel under each expected position has the agent's colour.
    rect = cdp.eval("window.replay.canvasRect()")
    shot = cdp.call("Page.captureScreenshot", {"format": "png"}, timeout=20)
    if shots:
        with open(os.path.join(shots, tag.replace(" ", "_") + ".png"), "wb") as f:
            f.write(base64.b64decode(shot["data"]))
    pts = [[int(rect["x"] + e[0]), int(rect["y"] + e[1])] for e in fr["herders"] + fr["targets"]]
    # One point far from every agent: the canvas's top-left corner, background or goal.
    pts.append([int(rect["x"] + 1), int(rect["y"] + 1)])
    got_px = screenshot_pixels(cdp, shot["data"], pts)
    nh = len(fr["herders"])
    px_h, px_t, corner = got_px[:nh], got_px[nh:-1], got_px[-1]
    chk.check(corner is not None and close_rgb(corner, exp["background_rgb"]),
              f"{tag}: screenshot background at the canvas corner ({corner})")

    hr = exp["herder_radius"]
    bad_h = [(e, g) for e, g in zip(fr["herders"], px_h)
             if g is None or not close_rgb(g, exp["herder_rgb"])]
    chk.check(not bad_h, f"{tag}: screenshot shows herder colour at all {nh} "
                         f"herders ({len(bad_h)} wrong, e.g. {bad_h[:2]})")
    bad_t, covered = [], 0
    tr = exp["target_radius"]
    for e, got in zip(fr["targets"], px_t):
        want = exp["target_in_rgb"] if e[2] else exp["target_out_rgb"]
        if got is not None and close_rgb(got, want):
            continue
        # A herder drawn on top (its disc or anti-aliased rim), or the rim of a target of the
        # other colour, may cover the centre pixel.
        near_h = any((e[0] - q[0]) ** 2 + (e[1] - q[1]) ** 2 <= (hr + 1.5) ** 2
                     for q in fr["herders"])
        near_t = any(o is not e and o[2] != e[2] and
                     (e[0] - o[0]) ** 2 + (e[1] - o[1]) ** 2 <= (2 * tr + 1.5) ** 2
                     for o in fr["targets"])
        if got is not None and (near_h or near_t):
            covered += 1
            continue
        bad_t.append((e, got))
    chk.check(not bad_t, f"{tag}: screenshot shows target colour at all {len(fr['targets'])} "
                         f"targets ({covered} covered by a herder or neighbour; "
                         f"{len(bad_t)} wrong, e.g. {bad_t[:2]})")
    chk.check(covered <= max(2, len(fr["targets"]) // 10),
              f"{tag}: few targets covered ({covered})")
    # Away from every agent the canvas is background or goal.
    return worst


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("html")
    ap.add_argument("expected")
    ap.add_argument("--chromium", default=os.environ.get("CHROMIUM", "/usr/bin/chromium"))
    ap.add_argument("--keep-screenshots")
    a = ap.parse_args()
    exp = json.load(open(a.expected))
    t0 = time.time()
    chk = Checker()
    with tempfile.TemporaryDirectory(prefix="replay-chromium-") as user_dir:
        cdp = Cdp(a.chromium, user_dir)
        try:
            target = cdp.call("Target.createTarget", {"url": "about:blank"}, session=False)
            att = cdp.call("Target.attachToTarget", {"targetId": target["targetId"],
                                                     "flatten": True}, session=False)
            cdp.session = att["sessionId"]
            for dom in ("Page", "Runtime", "Log"):
                cdp.call(dom + ".enable")
            size = exp["size"]
            cdp.call("Emulation.setDeviceMetricsOverride",
                     {"width": size + 400, "height": size + 200, "deviceScaleFactor": 1,
                      "mobile": False})
            url = "file://" + os.path.abspath(a.html)
            cdp.call("Page.navigate", {"url": url})
            cdp.wait_event("Page.loadEventFired", timeout=60)
            deadline = time.time() + 30
            while cdp.eval("document.body && document.body.dataset.ready") != "1":
                if time.time() > deadline:
                    break
                time.sleep(0.05)
            chk.check(cdp.eval("document.body.dataset.ready") == "1", "page ready (script ran)")
            load_s = time.time() - t0
            frames = exp["frames"]
            check_frame(cdp, chk, exp, frames[0], "first frame", a.keep_screenshots)
            for fr in frames[1:]:
                # Scrub: move the slider as a drag does (value + input event).
                cdp.eval(f"(() => {{ const s = document.getElementById('scrub'); s.value = "
                         f"'{fr['frame']}'; s.dispatchEvent(new Event('input', "
                         f"{{bubbles: true}})); }})()")
                check_frame(cdp, chk, exp, fr, f"scrubbed to frame {fr['frame']}",
                            a.keep_screenshots)
            # Play: a real click on the button, then the counter must move on.
            cdp.eval("window.replay.seek(0)")
            before = cdp.eval("window.replay.step()")
            b = cdp.eval("(() => { const r = document.getElementById('play')"
                         ".getBoundingClientRect(); return [r.left + r.width / 2, "
                         "r.top + r.height / 2]; })()")
            for kind in ("mousePressed", "mouseReleased"):
                cdp.call("Input.dispatchMouseEvent", {"type": kind, "x": b[0], "y": b[1],
                                                      "button": "left", "clickCount": 1})
            time.sleep(0.2)
            chk.check(cdp.eval("window.replay.playing()") is True, "clicking Play starts playing")
            time.sleep(1.0)
            # Read in one evaluation (one task): the animation cannot move in between.
            after, shown = cdp.eval("[window.replay.step(), "
                                    "document.getElementById('step').textContent]")
            chk.check(after > before, f"play advances the step counter ({before} -> {after})")
            chk.check(shown.split(" / ")[0] == str(after), f"counter shows the step ({shown!r})")
            # Space pauses (keyboard shortcut).
            for kind in ("keyDown", "keyUp"):
                cdp.call("Input.dispatchKeyEvent", {"type": kind, "key": " ", "code": "Space",
                                                    "windowsVirtualKeyCode": 32, "text": " "
                                                    if kind == "keyDown" else ""})
            time.sleep(0.1)
            chk.check(cdp.eval("window.replay.playing()") is False, "Space pauses")
            # Console errors and exceptions seen at any point.
            errors = []
            for e in cdp.events:
                p = e.get("params", {})
                if e["method"] == "Runtime.exceptionThrown":
                    errors.append(p["exceptionDetails"].get("text", "exception"))
                elif e["method"] == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                    errors.append(" ".join(str(x.get("value", x.get("description")))
                                           for x in p.get("args", [])))
                elif e["method"] == "Log.entryAdded" and p["entry"]["level"] == "error":
                    errors.append(p["entry"].get("text", ""))
            chk.check(not errors, f"no console errors ({errors[:3]})")
        finally:
            cdp.close()
    total = time.time() - t0
    print(f"browser check: {chk.passed} passed, {len(chk.failures)} failed; "
          f"page loaded in {load_s:.2f} s, {total:.2f} s in all")
    sys.exit(1 if chk.failures else 0)


if __name__ == "__main__":
    main()
