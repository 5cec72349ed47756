"""A Server-Sent Events parser (the WHATWG HTML "event stream" format).

Fed line by line (``httpx`` ``iter_lines`` / ``aiter_lines`` strip the line ends), it
returns a :class:`ServerSentEvent` at each blank line that ends an event. ``id:``
updates the last event id (what a reconnect sends as ``Last-Event-ID``), ``retry:``
the reconnection delay, lines starting with ``:`` are comments (keep-alives).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class ServerSentEvent:
    event: str
    data: str
    id: str

    def json(self) -> Any:
        return json.loads(self.data)


class EventStreamParser:
    """Incremental parser; one instance per connection (``last_id`` survives it)."""

    def __init__(self, last_id: str = "") -> None:
        self.last_id = last_id
        self.retry_ms: int | None = None
        self._event = ""
        self._data: list[str] = []

    def feed(self, line: str) -> ServerSentEvent | None:
        if line == "":
            if not self._data:
                self._event = ""
                return None
            ev = ServerSentEvent(self._event or "message", "\n".join(self._data), self.last_id)
            self._event, self._data = "", []
            return ev
        if line.startswith(":"):
            return None
        name, _, value = line.partition(":")
        if value.startswith(" "):
            value = value[1:]
        if name == "data":
            self._data.append(value)
        elif name == "event":
            self._event = value
        elif name == "id" and "\0" not in value:
            self.last_id = value
        elif name == "retry" and value.isdigit():
            self.retry_ms = int(value)
        return None
