"""Structured logs: one JSON object per line, with the request id, tenant and job id.

The request id, tenant and job id live in context variables that the request
middleware (and the routes, when they create or touch a job) set, so every log line
written while serving that request carries them without being passed around.
"""

from __future__ import annotations

import contextvars
import json
import logging
import sys
import time
from typing import Any

request_id_var: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "lineup_request_id", default=None
)
tenant_var: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "lineup_tenant", default=None
)
job_id_var: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "lineup_job_id", default=None
)

_RESERVED = set(vars(logging.LogRecord("x", 0, "x", 0, "x", None, None))) | {"message"}


class JsonFormatter(logging.Formatter):
    """Formats a record as a single JSON line; ``extra={...}`` fields are kept."""

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, Any] = {
            "ts": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
            + f".{int(record.msecs):03d}Z",
            "level": record.levelname,
            "logger": record.name,
            "msg": record.getMessage(),
        }
        for name, var in (
            ("request_id", request_id_var),
            ("tenant", tenant_var),
            ("job_id", job_id_var),
        ):
            value = var.get()
            if value is not None:
                out[name] = value
        for key, value in record.__dict__.items():
            if key not in _RESERVED and not key.startswith("_"):
                out[key] = value if _is_json(value) else repr(value)
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str)


def _is_json(value: Any) -> bool:
    return isinstance(value, str | int | float | bool | type(None) | list | dict)


#: the short source names of the text format, by logger name prefix (first match wins)
_SOURCES = (("lineup.api", "api"), ("lineup.service", "api"), ("lineup.worker", "worker"),
            ("lineup.jobs", "jobs"), ("lineup.server", "serve"), ("celery", "worker"),
            ("kombu", "worker"), ("uvicorn", "api"))


class TextFormatter(logging.Formatter):
    """One short line per event, for a person at a terminal::

        21:42:57 worker  job j_006b2c40 succeeded in 10.09 s
        21:43:01 api     WARNING no API keys configured ...
    """

    def format(self, record: logging.LogRecord) -> str:
        source = next((short for prefix, short in _SOURCES if record.name.startswith(prefix)),
                      record.name.rsplit(".", 1)[-1])
        stamp = time.strftime("%H:%M:%S", time.localtime(record.created))
        level = "" if record.levelno == logging.INFO else f"{record.levelname} "
        msg = record.getMessage()
        job = job_id_var.get() or getattr(record, "job_id", None)
        if job and str(job) not in msg:
            msg = f"job {job} {msg[4:]}" if msg.startswith("job ") else f"{msg} (job {job})"
        line = f"{stamp} {source:<7} {level}{msg}"
        if record.exc_info:
            line += "\n" + self.formatException(record.exc_info)
        return line


def configure_logging(level: str = "INFO", json_logs: bool = True) -> None:
    """Install one stderr handler on the ``lineup`` logger tree (idempotent); JSON lines
    or, with ``json_logs=False``, the short lines of :class:`TextFormatter`."""
    root = logging.getLogger("lineup")
    root.setLevel(level)
    for h in list(root.handlers):
        if getattr(h, "_lineup", False):
            root.removeHandler(h)
    handler = logging.StreamHandler(sys.stderr)
    handler._lineup = True  # type: ignore[attr-defined]
    handler.setFormatter(
        JsonFormatter() if json_logs else TextFormatter()
    )
    root.addHandler(handler)
    root.propagate = False
