"""Where meshcat commands go: a recording for the standalone HTML file, and a
meshcat-server subprocess for the live view.

The scene is drawn once into a :class:`SceneRecorder`. Its messages are then
written into a standalone HTML page (:func:`static_html`: the viewer's
JavaScript inlined, each distinct mesh file once, gzip-compressed, then the
scene's commands) or replayed to a :class:`MeshcatServer`.
"""

from __future__ import annotations

import atexit
import base64
import ctypes
import gzip
import html
import logging
import queue
import signal
import subprocess
import sys
import threading
from pathlib import Path

import umsgpack
import zmq

from calib.errors import CalibError

log = logging.getLogger(__name__)

Message = tuple[str, str, bytes]
"""One meshcat command: its type, its scene path and its msgpack payload."""


class ViewerError(CalibError):
    """The meshcat server could not be started or did not answer."""


class SceneRecorder:
    """Stands in for meshcat's ``ViewerWindow``: records commands instead of sending them.

    ``meshcat.Visualizer(window=SceneRecorder())`` draws into it, and so does
    Pinocchio's ``MeshcatVisualizer`` given that visualizer.

    Attributes:
        messages: The commands, in the order they were sent.
    """

    def __init__(self) -> None:
        self.messages: list[Message] = []

    def send(self, command) -> None:
        """Record a meshcat command (anything with a ``lower()`` giving its dict)."""
        data = command.lower()
        self.messages.append((data["type"], data["path"], umsgpack.packb(data)))


# ---------------------------------------------------------------- standalone HTML
_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>body {{margin: 0;}} #meshcat-pane {{width: 100vw; height: 100vh; overflow: hidden;}}</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{viewer_js}
</script>
<script>
// Each distinct mesh file once, gzip-compressed and base64-encoded; a command names it by its index.
var calibBlobs = [{blobs}];
var calibQueue = [];
function calibCommand() {{ calibQueue.push(Array.prototype.slice.call(arguments)); }}
function calibBytes(b64) {{
    var s = atob(b64), bytes = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) bytes[i] = s.charCodeAt(i);
    return bytes;
}}
async function calibGunzip(b64) {{
    var stream = new Blob([calibBytes(b64)]).stream().pipeThrough(new DecompressionStream("gzip"));
    return new Uint8Array(await new Response(stream).arrayBuffer());
}}
async function calibRun() {{
    var blobs = await Promise.all(calibBlobs.map(calibGunzip));
    var v = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
    for (var parts of calibQueue) {{  // base64 pieces of one msgpack command, and indices of blobs between them
        var chunks = parts.map(function (p) {{ return typeof p === "number" ? blobs[p] : calibBytes(p); }});
        var bytes = new Uint8Array(chunks.reduce(function (n, c) {{ return n + c.length; }}, 0)), at = 0;
        for (var c of chunks) {{ bytes.set(c, at); at += c.length; }}
        v.handle_command_bytearray(bytes);
    }}
    window.viewer = v;  // defined once every command is applied
}}
{commands}
calibRun();
</script>
</body>
</html>
"""


def viewer_js() -> str:
    """The meshcat viewer's JavaScript bundle (three.js included), from the meshcat package."""
    from calib.viz.meshcat_package import meshcat  # with its server stack: loaded when a scene is served or inlined

    return (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text(encoding="utf-8")


GZIP_LEVEL = 6
"""zlib's default: on Baxter's 26 MB of COLLADA meshes 7.38 MB in 2.2 s, where level 9 gave 7.32 MB in 7.3 s."""

BLOB_MIN_BYTES = 4096
"""A value of a ``set_object`` command at least this long (a mesh file, a vertex buffer) is stored once, gzipped."""


def static_html(messages: list[Message], title: str = "calib") -> str:
    """A page that shows the recorded scene with no server: everything is inlined.

    Every large value of the commands (a mesh file's contents) is written once,
    however many visuals use it, gzip-compressed; the page inflates them
    (``DecompressionStream``), then applies the commands in the order they
    were recorded, and only then defines ``viewer``.
    """
    blobs: dict[bytes, int] = {}
    calls = []
    for kind, _, data in messages:
        args = []
        for piece in _pieces(data, _large_values(_unpacked(data)) if kind == "set_object" else []):
            if isinstance(piece, bytes):
                args.append(f'"{base64.b64encode(piece).decode("ascii")}"')
            else:
                args.append(str(blobs.setdefault(piece.value, len(blobs))))
        calls.append(f"calibCommand({', '.join(args)});")
    packed = ",\n".join(f'"{base64.b64encode(gzip.compress(b, GZIP_LEVEL, mtime=0)).decode("ascii")}"' for b in blobs)
    return _PAGE.format(title=html.escape(title), viewer_js=viewer_js(), blobs=packed, commands="\n".join(calls))


def _unpacked(data: bytes):
    """A command decoded (strings that are not UTF-8, such as a binary mesh sent as a string, kept as bytes)."""
    return umsgpack.unpackb(data, allow_invalid_utf8=True)


class _Blob:
    """A large value found in a command's bytes."""

    def __init__(self, value: bytes) -> None:
        self.value = value


def _large_values(obj) -> list[bytes]:
    """The encoded bytes of every value of at least :data:`BLOB_MIN_BYTES` in a decoded command."""
    if isinstance(obj, (bytes, bytearray)):
        return [bytes(obj)] if len(obj) >= BLOB_MIN_BYTES else []
    if isinstance(obj, str):
        raw = obj.encode("utf-8")
        return [raw] if len(raw) >= BLOB_MIN_BYTES else []
    if isinstance(obj, umsgpack.Ext):
        return [obj.data] if len(obj.data) >= BLOB_MIN_BYTES else []
    if isinstance(obj, dict):
        return [v for item in obj.values() for v in _large_values(item)]
    if isinstance(obj, (list, tuple)):
        return [v for item in obj for v in _large_values(item)]
    return []


def _pieces(data: bytes, values: list[bytes]) -> list[bytes | _Blob]:
    """``data`` cut around each of ``values`` (msgpack writes a value's bytes verbatim after its header)."""
    found = sorted((data.find(v), v) for v in set(values))
    out, at = [], 0
    for start, value in found:
        if start < at:  # not found (-1), or inside a value already cut out
            continue
        out += [data[at:start], _Blob(value)]
        at = start + len(value)
    out.append(data[at:])
    return [p for p in out if not isinstance(p, bytes) or p]


# ---------------------------------------------------------------- live server
def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Linux: end the server when the process that started it dies, even by SIGKILL."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class MeshcatServer:
    """A ``meshcat-server`` subprocess on 127.0.0.1, ended by :meth:`close`.

    It is also ended when this Python process exits (``atexit``) or, on Linux,
    dies (``PR_SET_PDEATHSIG``; strictly, when the *thread* that started it
    ends): nothing outlives the command or the notebook kernel.

    Args:
        timeout: Seconds to wait for the server to start and for each answer.

    Attributes:
        web_url: The page to open in a browser.
        zmq_url: Where commands are sent.
        pid: The server's process id.
    """

    def __init__(self, timeout: float = 30.0) -> None:
        self._timeout = timeout
        self._socket = None
        args = [sys.executable, "-u", "-m", "meshcat.servers.zmqserver"]
        self._process = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                         stderr=subprocess.DEVNULL, start_new_session=True,
                                         preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
        atexit.register(self.close)
        try:
            self.zmq_url, self.web_url = self._read_urls()
            self._socket = zmq.Context.instance().socket(zmq.REQ)
            self._socket.setsockopt(zmq.LINGER, 0)
            self._socket.setsockopt(zmq.RCVTIMEO, int(timeout * 1000))
            self._socket.connect(self.zmq_url)
        except BaseException:
            self.close()
            raise
        log.info("meshcat server %d at %s", self.pid, self.web_url)

    @property
    def pid(self) -> int:
        return self._process.pid

    @property
    def running(self) -> bool:
        return self._process.poll() is None

    def _read_urls(self) -> tuple[str, str]:
        lines: queue.Queue = queue.Queue()

        def drain() -> None:  # reads every line, so the server never blocks on a full pipe
            with self._process.stdout as stdout:
                for raw in stdout:
                    lines.put(raw.decode("utf-8", "replace").strip())
            lines.put(None)

        threading.Thread(target=drain, name="meshcat-server-stdout", daemon=True).start()
        urls: dict[str, str] = {}
        while len(urls) < 2:
            try:
                line = lines.get(timeout=self._timeout)
            except queue.Empty:
                raise ViewerError(f"the meshcat server did not start within {self._timeout:g} s.") from None
            if line is None:
                raise ViewerError(f"the meshcat server exited with code {self._process.wait()} before it started.")
            key, _, value = line.partition("=")
            if key in ("zmq_url", "web_url"):
                urls[key] = value
        return urls["zmq_url"], urls["web_url"]

    def send(self, messages: list[Message]) -> None:
        """Replay recorded commands to the server, in order."""
        for kind, path, data in messages:
            self._socket.send_multipart([kind.encode("utf-8"), path.encode("utf-8"), data])
            try:
                reply = self._socket.recv()
            except zmq.Again:
                raise ViewerError(f"the meshcat server did not answer within {self._timeout:g} s.") from None
            if reply != b"ok":
                raise ViewerError(f"the meshcat server refused a '{kind}' command on {path}: {reply!r}.")

    def close(self) -> None:
        """Kill the server and wait for it; safe to call twice."""
        if self._socket is not None:
            self._socket.close(linger=0)
            self._socket = None
        if self._process.poll() is None:
            self._process.kill()
        try:
            self._process.wait(timeout=10)
        except subprocess.TimeoutExpired:  # pragma: no cover - SIGKILL does not wait for the process
            log.warning("meshcat server %d did not exit after SIGKILL", self.pid)
        atexit.unregister(self.close)


__all__ = ["MeshcatServer", "SceneRecorder", "ViewerError", "static_html", "viewer_js"]
