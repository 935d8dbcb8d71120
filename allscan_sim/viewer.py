"""Open recordings in Rerun's viewers: the native one, or the web viewer served on localhost.

The web viewer is served the light way: a small CORS-enabled HTTP server hands out the .rrd
file and ``rerun --serve-web <url>`` hosts only the viewer's page (``rerun --serve-web FILE``
would also start a gRPC proxy that keeps a CPU core busy). Both listen on 127.0.0.1 only, and
``CI=1`` keeps the rerun binary's usage analytics off.
"""

from __future__ import annotations

import functools
import http.server
import os
import signal
import socket
import subprocess
import threading
import time
import urllib.parse
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import AllscanError


def rerun_binary() -> str:
    """The rerun CLI binary shipped with rerun-sdk (not the Python wrapper script, whose child
    would survive a signal sent to the wrapper)."""
    import rerun_cli

    return str(Path(rerun_cli.__file__).with_name("rerun"))


def recording_path(path: Path) -> Path:
    """``path`` itself if it is an .rrd file, else ``path/scan.rrd``; an error if neither exists."""
    path = Path(path)
    candidate = path / "scan.rrd" if path.is_dir() else path
    if not candidate.is_file() or candidate.suffix != ".rrd":
        raise AllscanError(f"view: no recording at {path} (give a run's --out folder or an .rrd file)")
    return candidate


def free_port(port: int = 0) -> int:
    """``port`` if it is free on 127.0.0.1 (0: any free port); an error naming --port if not."""
    if not 0 <= port <= 65535:
        raise AllscanError(f"--port: must be 0 (any free port) to 65535, got {port}")
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            raise AllscanError(f"--port: {port} is not free ({exc.strerror}); choose another, or 0") from exc
        return s.getsockname()[1]


def _wait_port(port: int, server: subprocess.Popen, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if server.poll() is not None:
            raise AllscanError(f"view: the rerun web viewer exited with code {server.returncode}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise AllscanError(f"view: the rerun web viewer did not start on port {port} within {timeout:.0f} s")


class _CORSHandler(http.server.SimpleHTTPRequestHandler):
    def end_headers(self):
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, *args):
        pass


@contextmanager
def serve_web(rrd: Path, *, port: int | None = None) -> Iterator[str]:
    """Serve ``rrd`` in the web viewer on 127.0.0.1; yields the page URL to open."""
    rrd = Path(rrd).resolve()
    viewer_port = free_port(port or 0)
    handler = functools.partial(_CORSHandler, directory=str(rrd.parent))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    data_url = f"http://127.0.0.1:{httpd.server_address[1]}/{urllib.parse.quote(rrd.name)}"
    server = subprocess.Popen(
        [
            rerun_binary(),
            "--serve-web",
            data_url,
            "--bind",
            "127.0.0.1",
            "--web-viewer-port",
            str(viewer_port),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # its own process group: one signal stops all it starts
        env={**os.environ, "CI": "1"},
    )
    query = urllib.parse.urlencode(
        {"url": data_url, "hide_welcome_screen": "", "persist": "false", "renderer": "webgl"}
    )
    try:
        _wait_port(viewer_port, server)
        yield f"http://127.0.0.1:{viewer_port}/?{query}"
    finally:
        try:
            os.killpg(server.pid, signal.SIGTERM)
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        httpd.shutdown()
        httpd.server_close()


def open_native(rrd: Path) -> int:
    """Open ``rrd`` in the native viewer; returns its exit code."""
    if os.name == "posix" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise AllscanError("view: no display found (DISPLAY is not set); use `allscan view --web` instead")
    return subprocess.call([rerun_binary(), str(rrd)], env={**os.environ, "CI": "1"})
