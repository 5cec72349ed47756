"""``lineup api``: the production API server.

``lineup api [--host H] [--port P] [--workers N]`` runs the FastAPI app under uvicorn,
bound to ``LINEUP_HOST:LINEUP_PORT`` (127.0.0.1:8000) unless the options say otherwise
(the container's command passes ``--host 0.0.0.0``);
Redis, the workers and the store are configured with ``LINEUP_*`` variables. The
``lineup`` console script registers it with :func:`add_api_arguments` and calls
:func:`run_api`; ``python -m service.cli api ...`` works too.
"""

from __future__ import annotations

import argparse
import sys

from jobs.config import get_settings


def add_api_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options of ``lineup api``."""
    p.add_argument("--host", default=None,
                   help="interface to bind (default LINEUP_HOST, else 127.0.0.1: this machine "
                        "only; a container passes --host 0.0.0.0 and publishes the port)")
    p.add_argument("--port", type=int, default=None,
                   help="port (default LINEUP_PORT, else 8000)")
    p.add_argument("--workers", type=int, default=1, help="uvicorn worker processes")
    return p


def run_api(args: argparse.Namespace) -> int:
    """Serve the API with uvicorn (Redis and workers run elsewhere)."""
    import uvicorn  # lazy: `lineup api --help` stays fast

    s = get_settings()
    if not s.api_key_map():
        print("warning: no API keys configured (LINEUP_API_KEYS or LINEUP_API_KEYS_FILE); "
              "every /v1 request will get 401", file=sys.stderr)
    uvicorn.run(
        "service.main:create_app",
        factory=True,
        host=args.host or s.host,
        port=int(args.port if args.port is not None else s.port),
        workers=int(getattr(args, "workers", 1) or 1),
        log_config=None,  # our JSON logging (jobs.logging)
        proxy_headers=True,
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m service.cli")
    sub = parser.add_subparsers(dest="command", required=True)
    add_api_arguments(sub.add_parser("api", help="run the API server"))
    return run_api(parser.parse_args(argv))


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
