#!/usr/bin/env python3
"""Drive headless Chromium over the DevTools protocol, for camreg's page tests.

Standard library only: Chromium is started with --remote-debugging-pipe (it reads commands on
fd 3 and writes replies on fd 4, NUL-separated JSON), so no WebSocket client is needed.

    browser.py CHROMIUM SCRIPT.json  ->  JSON on stdout

SCRIPT is {"url": ..., "width": W, "height": H, "offline": true, "steps": [...]}; each step is
one of
    {"wait": "JS expression", "timeout": seconds}   poll until the expression is truthy
    {"eval": "JS expression"}                       its value (JSON) goes to "values"
    {"screenshot": "path.png"}                      the viewport, as PNG
    {"sleep": seconds}
    {"touch": "path"}                               create an empty file (a signal to the test)
The output holds "values" (one per eval), "errors" (console errors, uncaught exceptions and
failed loads, in order), "load_s" (navigation to the first wait's success) and "failed" (a wait
that timed out, with the expression).
"""

import base64
import json
import os
import subprocess
import sys
import tempfile
import time


class Browser:
    def __init__(self, chromium, width, height):
        self.profile = tempfile.TemporaryDirectory()
        to_chrome_r, self.to_chrome = os.pipe()
        self.from_chrome, from_chrome_w = os.pipe()

        def fds():
            # via fresh copies, so that a pipe end already numbered 3 or 4 is not clobbered
            r, w = os.dup(to_chrome_r), os.dup(from_chrome_w)
            os.dup2(r, 3)
            os.dup2(w, 4)

        self.proc = subprocess.Popen(
            [
                chromium,
                "--headless",
                "--no-sandbox",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--disable-quic",
                "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader",
                "--hide-scrollbars",
                "--remote-debugging-pipe",
                f"--user-data-dir={self.profile.name}",
                f"--window-size={width},{height}",
                "about:blank",
            ],
            preexec_fn=fds,
            close_fds=False,
            stdout=subprocess.DEVNULL,
            stderr=None if os.environ.get("CAMREG_BROWSER_DEBUG") else subprocess.DEVNULL,
        )
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self.buf = b""
        self.next_id = 0
        self.events = []
        self.session = None

    def close(self):
        try:
            self.call("Browser.close", session=False)
        except Exception:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.profile.cleanup()

    def _read_message(self):
        while b"\0" not in self.buf:
            chunk = os.read(self.from_chrome, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed the DevTools pipe")
            self.buf += chunk
        msg, self.buf = self.buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method, params=None, session=True):
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params or {}}
        if session and self.session:
            msg["sessionId"] = self.session
        os.write(self.to_chrome, json.dumps(msg).encode() + b"\0")
        while True:
            m = self._read_message()
            if m.get("id") == self.next_id:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})
            self.events.append(m)

    def drain(self):
        """Events that arrived so far (a cheap call flushes the pipe)."""
        self.call("Runtime.evaluate", {"expression": "0"})
        out, self.events = self.events, []
        return out


def error_of(event):
    method, p = event.get("method"), event.get("params", {})
    if method == "Runtime.exceptionThrown":
        d = p.get("exceptionDetails", {})
        exc = d.get("exception", {}).get("description") or d.get("text")
        return f"exception: {exc}"
    if method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
        args = [a.get("value", a.get("description", "")) for a in p.get("args", [])]
        return "console.error: " + " ".join(str(a) for a in args)
    if method == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
        e = p["entry"]
        return f"log: {e.get('text')} {e.get('url', '')}".strip()
    if method == "Network.loadingFailed" and not p.get("canceled"):
        return f"load failed: {p.get('errorText')}"
    return None


def evaluate(b, expr):
    r = b.call(
        "Runtime.evaluate",
        {"expression": expr, "returnByValue": True, "awaitPromise": True},
    )
    if "exceptionDetails" in r:
        raise RuntimeError(f"{expr}: {r['exceptionDetails'].get('text')}")
    return r.get("result", {}).get("value")


def main():
    chromium, script_path = sys.argv[1], sys.argv[2]
    with open(script_path) as f:
        script = json.load(f)
    b = Browser(chromium, script.get("width", 1200), script.get("height", 800))
    out = {"values": [], "errors": [], "load_s": None, "failed": None}
    try:
        target = b.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        b.session = b.call(
            "Target.attachToTarget", {"targetId": target, "flatten": True}
        )["sessionId"]
        for domain in ("Runtime", "Log", "Page", "Network"):
            b.call(f"{domain}.enable")
        if script.get("offline", True):
            # the network is off: only file:// and the page's own data: URLs load
            b.call(
                "Network.emulateNetworkConditions",
                {
                    "offline": True,
                    "latency": 0,
                    "downloadThroughput": -1,
                    "uploadThroughput": -1,
                },
            )
        start = time.monotonic()
        b.call("Page.navigate", {"url": script["url"]})
        for step in script.get("steps", []):
            if "wait" in step:
                deadline = time.monotonic() + step.get("timeout", 30)
                while not evaluate(b, f"!!({step['wait']})"):
                    if time.monotonic() > deadline:
                        out["failed"] = step["wait"]
                        break
                    time.sleep(0.05)
                if out["failed"]:
                    break
                if out["load_s"] is None:
                    out["load_s"] = time.monotonic() - start
            elif "eval" in step:
                out["values"].append(evaluate(b, step["eval"]))
            elif "screenshot" in step:
                png = b.call("Page.captureScreenshot", {"format": "png"})["data"]
                with open(step["screenshot"], "wb") as f:
                    f.write(base64.b64decode(png))
            elif "sleep" in step:
                time.sleep(step["sleep"])
            elif "touch" in step:
                open(step["touch"], "w").close()
        out["errors"] = [e for e in map(error_of, b.drain()) if e]
    finally:
        b.close()
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
