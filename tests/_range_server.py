"""A small HTTP server on 127.0.0.1 for download tests: Range requests, dropped connections,
a mode that ignores Range, and a record of every request. Also a CMU-shaped zip built from a
few real files of the shared motion capture (the real host is never contacted)."""

from __future__ import annotations

import io
import re
import threading
import time
import zipfile
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

# (file in shared/mocap, name in the zip): CMU's layout, one folder per subject.
CMU_SUBSET = [
    ("cmu-asfamc/02/02.asf", "all_asfamc/subjects/02/02.asf"),
    ("cmu-asfamc/02/02_01.amc", "all_asfamc/subjects/02/02_01.amc"),
    ("cmu-asfamc/09/09.asf", "all_asfamc/subjects/09/09.asf"),
    ("cmu-asfamc/09/09_06.amc", "all_asfamc/subjects/09/09_06.amc"),
]


def build_cmu_zip(mocap: Path, extra: dict[str, bytes] | None = None) -> bytes:
    """A deflated zip of :data:`CMU_SUBSET` (plus ``extra`` name -> bytes members)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(zipfile.ZipInfo("all_asfamc/"), b"")
        for src, name in CMU_SUBSET:
            zf.writestr(name, (mocap / src).read_bytes())
        for name, data in (extra or {}).items():
            zf.writestr(name, data)
    return buf.getvalue()


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.0"  # one request per connection: a drop is a plain close

    def log_message(self, *args) -> None:  # quiet
        pass

    def do_GET(self) -> None:
        srv: RangeServer = self.server.owner  # type: ignore[attr-defined]
        rng = self.headers.get("Range")
        srv.requests.append({"path": self.path, "range": rng, "if_range": self.headers.get("If-Range")})
        data = srv.files.get(self.path.lstrip("/"))
        if data is None:
            self.send_error(404, "Not Found")
            return
        start, status = 0, 200
        if rng and srv.honour_range:
            m = re.fullmatch(r"bytes=(\d+)-", rng)
            assert m, rng
            start = int(m[1])
            if start >= len(data):
                self.send_response(416)
                self.send_header("Content-Range", f"bytes */{len(data)}")
                self.send_header("Content-Length", "0")
                self.end_headers()
                return
            status = 206
        body = data[start:]
        self.send_response(status)
        self.send_header("Content-Type", "application/zip")
        self.send_header("Content-Length", str(len(body)))
        self.send_header("ETag", '"v1"')
        if status == 206:
            self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
        self.end_headers()
        if srv.drop_after is not None and srv.drops_left != 0:
            srv.drops_left -= 1
            self.wfile.write(body[: srv.drop_after])
            self.wfile.flush()
            self.close_connection = True
            return
        if srv.throttle:  # slowly, so that a test can interrupt the client mid-body
            for i in range(0, len(body), 4096):
                self.wfile.write(body[i : i + 4096])
                self.wfile.flush()
                time.sleep(srv.throttle)
            return
        self.wfile.write(body)


class RangeServer:
    """``ThreadingHTTPServer`` on an ephemeral port of 127.0.0.1 serving ``files`` (name -> bytes).

    Attributes
    ----------
    honour_range : bool
        False: answer every request with 200 and the whole file (a server ignoring Range).
    drop_after : int or None
        Close the connection after this many body bytes of a response ...
    drops_left : int
        ... for this many responses (-1: every one).
    throttle : float
        Seconds to wait after each 4 KiB of body (0: send at once).
    requests : list of dict
        ``{"path", "range", "if_range"}`` of each request, in order.
    """

    def __init__(self, files: dict[str, bytes]):
        self.files = dict(files)
        self.honour_range = True
        self.drop_after: int | None = None
        self.drops_left = 0
        self.throttle = 0.0
        self.requests: list[dict] = []
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
        self.httpd.owner = self  # type: ignore[attr-defined]
        self.httpd.daemon_threads = True
        self.httpd.handle_error = lambda request, client_address: None  # a client gone mid-body
        self.thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, name="range-server", daemon=True)
        self.thread.start()

    def url(self, name: str) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host}:{port}/{name}"

    def drop(self, after: int, times: int = 1) -> None:
        self.drop_after, self.drops_left = after, times

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(5)


def refused_url() -> str:
    """A URL on 127.0.0.1 where nothing listens (a port just bound and released)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}/allasfamc.zip"
