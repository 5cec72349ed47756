"""Write the OpenAPI document of the app to ``openapi/openapi.json``.

    python scripts/export_openapi.py           # write it
    python scripts/export_openapi.py --check   # exit 1 if the committed file is stale

The document is generated from :func:`service.main.create_app` (no server, no Redis
connection needed) and written with sorted keys, so diffs stay readable;
``tests/service/test_openapi.py`` fails when the committed file drifts from the code.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "openapi" / "openapi.json"


def build_spec() -> dict[str, Any]:
    """The app's OpenAPI document (independent of the local environment)."""
    sys.path.insert(0, str(REPO))
    from jobs.config import Settings
    from service.main import create_app

    # fixed settings: the document must not depend on who runs the script
    settings = Settings(
        _env_file=None,  # type: ignore[call-arg]
        api_keys="",
        api_keys_file=None,
        register_builtin=False,
        redis_url="redis://127.0.0.1:6379/0",
        store_url="memory://lineup-openapi",
        json_logs=True,
        log_level="ERROR",
    )
    return create_app(settings).openapi()


def render(spec: dict[str, Any]) -> str:
    return json.dumps(spec, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compare with the committed file")
    ap.add_argument("-o", "--output", type=Path, default=OUT)
    args = ap.parse_args(argv)
    text = render(build_spec())
    if args.check:
        current = args.output.read_text() if args.output.is_file() else ""
        if current != text:
            print(f"{args.output} is out of date: run python scripts/export_openapi.py",
                  file=sys.stderr)
            return 1
        return 0
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(text)
    print(f"wrote {args.output} ({len(text)} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
