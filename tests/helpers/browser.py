"""A real headless Chromium driven by the Chrome DevTools Protocol over a pipe.

``--remote-debugging-pipe`` makes Chromium read CDP commands from fd 3 and write
replies and events to fd 4, each a JSON message ended by a NUL byte: no
websocket, no npm, no extra package. :class:`Browser` opens a page, records
every console message, uncaught exception, log entry (CSP violations, failed
loads) and network request, and can evaluate JavaScript and take screenshots.
"""
from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    # software WebGL (SwiftShader) for plotly's 3D views, since there is no GPU; without
    # it Chromium logs a deprecation error on the console at the first WebGL context
    "--enable-unsafe-swiftshader",
    "--remote-debugging-pipe",
]


@dataclass
class PageLog:
    """What happened while a page was open."""

    url: str
    console: list[dict] = field(default_factory=list)  # {type, text}
    exceptions: list[str] = field(default_factory=list)
    log: list[dict] = field(default_factory=list)  # {level, source, text, url}
    requests: list[str] = field(default_factory=list)  # every URL the page asked for

    def errors(self) -> list[str]:
        """Console errors, uncaught exceptions and error-level log entries."""
        out = [f"exception: {e}" for e in self.exceptions]
        out += [f"console.{c['type']}: {c['text']}" for c in self.console if c["type"] in ("error", "assert")]
        out += [f"log[{e['source']}]: {e['text']} {e.get('url', '')}" for e in self.log if e["level"] == "error"]
        return out

    def offpage_requests(self) -> list[str]:
        """Requests for anything but the page's own file, data: and blob: URLs."""
        own = self.url
        return [u for u in self.requests if not (u == own or u.startswith(("data:", "blob:", "about:")))]


class Browser:
    """One headless Chromium process with a fresh, empty profile."""

    def __init__(self, timeout: float = 60.0):
        self.timeout = timeout
        self.profile = tempfile.mkdtemp(prefix="psk-chromium-")
        r_cmd, w_cmd = os.pipe()  # we write commands, chromium reads fd 3
        r_evt, w_evt = os.pipe()  # chromium writes fd 4, we read
        cmd = [CHROMIUM, *FLAGS, f"--user-data-dir={self.profile}", "about:blank"]
        # chromium wants the pipe on fds 3 (commands) and 4 (replies): let bash move
        # them there (subprocess closes fds after preexec_fn, so dup2 there is lost)
        a, b = (fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10) for fd in (r_cmd, w_evt))  # fds >= 10, clear of 3, 4
        os.close(r_cmd)
        os.close(w_evt)
        shell = f"exec 3<&{a} 4>&{b} {a}<&- {b}>&-; exec \"$@\""
        self.proc = subprocess.Popen(["/bin/bash", "-c", shell, "bash", *cmd], pass_fds=(a, b), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(a)
        os.close(b)
        self._w = w_cmd
        self._r = r_evt
        self._buf = b""
        self._id = 0
        self._pending: list[dict] = []
        self.session: str | None = None
        self.page: PageLog | None = None

    # -- protocol -------------------------------------------------------------------
    def _read_message(self, deadline: float) -> dict | None:
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            ready, _, _ = select.select([self._r], [], [], min(left, 0.5))
            if ready:
                chunk = os.read(self._r, 1 << 20)
                if not chunk:
                    raise RuntimeError("chromium closed the DevTools pipe")
                self._buf += chunk
        msg, _, self._buf = self._buf.partition(b"\0")
        return json.loads(msg)

    def _dispatch(self, msg: dict) -> None:
        page = self.page
        if page is None or "method" not in msg:
            return
        m, p = msg["method"], msg.get("params", {})
        if m == "Runtime.consoleAPICalled":
            text = " ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", []))
            page.console.append({"type": p.get("type", ""), "text": text})
        elif m == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            page.exceptions.append(d.get("exception", {}).get("description") or d.get("text", "?"))
        elif m == "Log.entryAdded":
            e = p.get("entry", {})
            page.log.append({"level": e.get("level"), "source": e.get("source"), "text": e.get("text"), "url": e.get("url", "")})
        elif m == "Network.requestWillBeSent":
            page.requests.append(p.get("request", {}).get("url", ""))
        self._pending.append(msg)

    def send(self, method: str, params: dict | None = None, *, session: bool = True, timeout: float | None = None) -> dict:
        self._id += 1
        mid = self._id
        msg = {"id": mid, "method": method, "params": params or {}}
        if session and self.session:
            msg["sessionId"] = self.session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + (timeout or self.timeout)
        while True:
            reply = self._read_message(deadline)
            if reply is None:
                raise TimeoutError(f"no reply to {method}")
            if reply.get("id") == mid:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self._dispatch(reply)

    def wait_event(self, method: str, timeout: float | None = None) -> dict:
        deadline = time.monotonic() + (timeout or self.timeout)
        while True:
            for i, msg in enumerate(self._pending):
                if msg.get("method") == method:
                    return self._pending.pop(i)
            msg = self._read_message(deadline)
            if msg is None:
                raise TimeoutError(f"no {method} event")
            self._dispatch(msg)

    def pump(self, seconds: float) -> None:
        """Read events for a while (late console messages)."""
        deadline = time.monotonic() + seconds
        while (msg := self._read_message(deadline)) is not None:
            self._dispatch(msg)

    # -- pages ----------------------------------------------------------------------
    def open(self, path_or_url: str | Path, *, width: int = 1400, height: int = 1000, ready: str | None = None, ready_timeout: float = 45.0) -> PageLog:
        """Open a page in a new tab and wait for its load event (and ``ready``: a JS
        expression that must become truthy)."""
        url = path_or_url if str(path_or_url).startswith(("file:", "data:", "http:", "about:")) else Path(path_or_url).resolve().as_uri()
        if self.session:
            self.close_page()
        target = self.send("Target.createTarget", {"url": "about:blank"}, session=False)["targetId"]
        self.session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True}, session=False)["sessionId"]
        self._target = target
        self._pending.clear()
        self.page = PageLog(url=url)
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.send(f"{domain}.enable")
        self.send("Emulation.setDeviceMetricsOverride", {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
        self.send("Page.navigate", {"url": url})
        self.wait_event("Page.loadEventFired")
        if ready:
            deadline = time.monotonic() + ready_timeout
            while not self.eval(ready):
                if time.monotonic() > deadline:
                    raise TimeoutError(f"page never became ready: {ready}")
                self.pump(0.2)
        self.pump(0.5)
        return self.page

    def eval(self, expression: str):
        r = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True, "awaitPromise": True})
        if "exceptionDetails" in r:
            raise RuntimeError(f"evaluate {expression!r}: {r['exceptionDetails'].get('text')}")
        return r.get("result", {}).get("value")

    def screenshot(self, path: str | Path, full_page: bool = True, max_height: int = 12000) -> Path:
        params: dict = {"format": "png"}
        if full_page:
            h = min(int(self.eval("document.documentElement.scrollHeight")), max_height)
            w = int(self.eval("document.documentElement.scrollWidth"))
            params.update(captureBeyondViewport=True, clip={"x": 0, "y": 0, "width": w, "height": h, "scale": 1})
        data = self.send("Page.captureScreenshot", params)["data"]
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(data))
        return path

    def close_page(self) -> None:
        if self.session:
            self.send("Target.closeTarget", {"targetId": self._target}, session=False)
            self.session = None

    def close(self) -> None:
        try:
            if self.proc.poll() is None:
                try:
                    self.send("Browser.close", session=False, timeout=5)
                except Exception:
                    pass
                try:
                    self.proc.wait(5)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(5)
        finally:
            os.close(self._w)
            os.close(self._r)
            shutil.rmtree(self.profile, ignore_errors=True)
