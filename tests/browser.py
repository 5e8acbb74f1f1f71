"""A headless Chromium driven over the DevTools protocol, for the viewer tests.

The protocol runs over a pipe (``--remote-debugging-pipe``: commands on the
child's fd 3, answers on its fd 4), so no port, no chromedriver and no
websocket client are needed. Chromium runs in its own process group, which
:meth:`Browser.close` kills as a whole.

WebGL renders in software: ``--use-angle=swiftshader --enable-unsafe-swiftshader``.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--mute-audio", "--hide-scrollbars")


_WIRE = """
import fcntl, os, sys
given = [int(fd) for fd in sys.argv[1:3]]
src = [fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in given]
for fd in given:
    os.close(fd)
for fd, target in zip(src, (3, 4)):
    os.dup2(fd, target)
    os.close(fd)
os.execv(sys.argv[3], sys.argv[3:])
"""


class BrowserError(RuntimeError):
    """Chromium did not start, did not answer, or reported an error."""


def find_chromium() -> str | None:
    """The Chromium executable: /usr/bin/chromium (Debian's package), else one on PATH."""
    if Path(CHROMIUM).is_file():
        return CHROMIUM
    return shutil.which("chromium") or shutil.which("chromium-browser")


class Browser:
    """One headless Chromium with one page.

    Args:
        width, height: Size of the page [px].
        timeout: Seconds to wait for any answer.
        executable: The browser; default :func:`find_chromium`.
    """

    def __init__(self, width: int = 1200, height: int = 900, timeout: float = 60.0,
                 executable: str | None = None) -> None:
        exe = executable or find_chromium()
        if exe is None:
            raise BrowserError("no chromium executable (install the Debian package 'chromium')")
        self.timeout = timeout
        self.profile = tempfile.mkdtemp(prefix="calib-chromium-")
        self._ids = itertools.count(1)
        self._buffer = b""
        to_child, self._to_browser = os.pipe()
        self._from_browser, from_child = os.pipe()
        args = [exe, *FLAGS, f"--user-data-dir={self.profile}", f"--window-size={width},{height}",
                "--remote-debugging-pipe", "about:blank"]
        # A tiny Python exec wrapper puts the pipe ends on fds 3 and 4, then becomes Chromium (same pid).
        self.process = subprocess.Popen([sys.executable, "-c", _WIRE, str(to_child), str(from_child), *args],
                                        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL, pass_fds=(to_child, from_child),
                                        start_new_session=True)
        os.close(to_child)
        os.close(from_child)
        try:
            target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
            self.session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
            self.call("Emulation.setDeviceMetricsOverride",
                      {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False}, self.session)
            self.call("Page.enable", {}, self.session)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------ protocol
    def call(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        """Send one command and return its result; events in between are dropped."""
        msg_id = next(self._ids)
        msg = {"id": msg_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._to_browser, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + self.timeout
        while True:
            reply = self._read(deadline)
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise BrowserError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def _read(self, deadline: float) -> dict:
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0:
                raise BrowserError(f"chromium did not answer within {self.timeout:g} s")
            ready, _, _ = select.select([self._from_browser], [], [], left)
            if ready:
                chunk = os.read(self._from_browser, 1 << 20)
                if not chunk:
                    raise BrowserError(f"chromium exited (code {self.process.poll()})")
                self._buffer += chunk
        raw, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(raw)

    # ------------------------------------------------------------ page
    def open(self, url: str) -> None:
        """Navigate the page to ``url``."""
        self.call("Page.navigate", {"url": url}, self.session)

    def evaluate(self, expression: str, await_promise: bool = False):
        """The JSON value of a JavaScript expression in the page."""
        result = self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                                "awaitPromise": await_promise}, self.session)
        if "exceptionDetails" in result:
            raise BrowserError(f"{expression[:60]}...: {result['exceptionDetails'].get('text')}")
        return result["result"].get("value")

    def wait_for(self, expression: str, timeout: float | None = None, poll: float = 0.2):
        """Poll a JavaScript expression until it is truthy; return its value."""
        deadline = time.monotonic() + (timeout or self.timeout)
        while time.monotonic() < deadline:
            try:
                value = self.evaluate(expression)
            except BrowserError:
                value = None
            if value:
                return value
            time.sleep(poll)
        raise BrowserError(f"timed out waiting for: {expression}")

    def next_frames(self, n: int = 3) -> None:
        """Let the page render ``n`` animation frames."""
        self.evaluate("new Promise(r => { let k = %d; const f = () => (--k > 0 ? requestAnimationFrame(f) : r(true));"
                      " requestAnimationFrame(f); })" % n, await_promise=True)

    def screenshot(self) -> bytes:
        """A PNG of the page."""
        return base64.b64decode(self.call("Page.captureScreenshot", {"format": "png"}, self.session)["data"])

    # ------------------------------------------------------------ ending
    def close(self) -> None:
        """Kill Chromium and every process it started (its process group), remove its profile."""
        try:
            try:  # no graceful Browser.close: the profile is thrown away, and SIGKILL is 1.5 s faster
                os.killpg(self.process.pid, signal.SIGKILL)  # the group we created: renderer, GPU, zygote
            except ProcessLookupError:
                pass
            self.process.wait(timeout=10)
            deadline = time.monotonic() + 10  # killed children are reaped by init, asynchronously
            while group_alive(self.process.pid) and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            for fd in (self._to_browser, self._from_browser):
                try:
                    os.close(fd)
                except OSError:
                    pass
            shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> "Browser":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def group_alive(pgid: int) -> bool:
    """True while any process of the process group ``pgid`` exists."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - exists, owned by someone else
        return True
    return True
