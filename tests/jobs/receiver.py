"""A webhook receiver on loopback for tests: records every request, answers as told."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from tests.waiting import wait_until


@dataclass
class Received:
    path: str
    headers: dict[str, str]
    body: bytes
    at: float


@dataclass
class Receiver:
    """``behave(path, n)`` -> (status, seconds to sleep first, extra headers)."""

    behave: Callable[[str, int], tuple[int, float, dict[str, str]]] = (
        lambda path, n: (204, 0.0, {}))
    got: list[Received] = field(default_factory=list)

    def __post_init__(self) -> None:
        recv = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 - http.server's name
                body = self.rfile.read(int(self.headers.get("Content-Length") or 0))
                with recv.lock:
                    n = sum(1 for g in recv.got if g.path == self.path)
                    recv.got.append(Received(self.path, dict(self.headers.items()), body,
                                             time.time()))
                status, delay, extra = recv.behave(self.path, n)
                if delay:
                    time.sleep(delay)
                try:
                    self.send_response(status)
                    for k, v in extra.items():
                        self.send_header(k, v)
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                except OSError:  # the sender gave up waiting
                    pass

            def log_message(self, *args: object) -> None:
                pass

        self.lock = threading.Lock()
        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server.server_address[1]}"

    def on(self, path: str) -> list[Received]:
        with self.lock:
            return [g for g in self.got if g.path == path]

    def wait_for(self, path: str, n: int = 1, timeout: float = 30.0) -> list[Received]:
        """The requests to ``path`` once there are at least ``n`` (``n`` >= 1)."""
        return wait_until(lambda: got if len(got := self.on(path)) >= n else None, timeout,
                          interval=0.01,
                          message=lambda: f"{n} requests to {path} ({len(self.on(path))} came)")

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
