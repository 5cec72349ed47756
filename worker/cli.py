"""``lineup worker``: a production Celery worker of the Lineup queues.

Runs ``celery -A worker.celery_app worker`` in this process with our queue names
(``<namespace>.spectral`` and ``<namespace>.neural``), prefork concurrency from
``--concurrency`` or ``LINEUP_WORKER_CONCURRENCY``, and no gossip/mingle/heartbeat
chatter. Scale out by running more of them (``docker compose up --scale worker=N``);
the Redis visibility timeout and the redelivery cap are set in
:mod:`worker.celery_app`. ``python -m worker.cli`` works too.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from jobs.config import get_settings
from jobs.queue import celery_worker_args


def add_worker_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--concurrency", type=int, default=None,
                   help="pool processes (default LINEUP_WORKER_CONCURRENCY)")
    p.add_argument("--queues", default=None,
                   help="comma-separated short queue names, e.g. spectral,neural (default both)")
    p.add_argument("--loglevel", default=None, help="log level (default LINEUP_LOG_LEVEL)")
    p.add_argument("--name", default=None, help="worker node name (default lineup-<id>@host)")
    return p


def worker_argv(args: argparse.Namespace) -> list[str]:
    """The ``celery worker`` arguments for ``lineup worker`` options."""
    queues = [q.strip() for q in (getattr(args, "queues", None) or "").split(",") if q.strip()]
    return celery_worker_args(
        get_settings(), queues=queues, concurrency=getattr(args, "concurrency", None),
        name=getattr(args, "name", None), loglevel=getattr(args, "loglevel", None),
    )


def run_worker(args: argparse.Namespace | None = None) -> int:
    """Run a worker until it is stopped (SIGTERM: finish the current job, then exit)."""
    from worker.celery_app import app  # lazy: building the app reads settings and connects signals

    # --quiet: no ASCII banner (the settings are in the log lines; "ready" is logged)
    app.worker_main(["--quiet", *worker_argv(args or argparse.Namespace())])
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = add_worker_arguments(argparse.ArgumentParser(prog="python -m worker.cli"))
    return run_worker(parser.parse_args(argv))


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
