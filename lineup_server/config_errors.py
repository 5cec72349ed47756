"""A configuration the service cannot accept, as one line per problem (never a traceback).

``lineup api``, ``lineup worker`` and ``lineup serve`` read :class:`jobs.config.Settings`
before anything else; a :class:`pydantic.ValidationError` of it becomes, for each wrong
value, ``<variable>: <what is wrong> (e.g. <a value that works>)``, printed by
:mod:`lineup_server.cli`.
"""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from jobs.config import API_KEYS_EXAMPLE, Settings

#: values that work, for the fields whose default is not a useful example
EXAMPLES: dict[str, str] = {
    "api_keys": f'"{API_KEYS_EXAMPLE}" (make a key with: python -c "import secrets; '
                "print('lk_' + secrets.token_urlsafe(32))\")",
    "api_keys_file": "/etc/lineup/api-keys (one key=tenant per line)",
    "redis_url": "redis://127.0.0.1:6379/0",
    "store_url": "s3://lineup/artifacts",
    "redis_port": "6390",
    "webhook_allowed_networks": "127.0.0.1/32,10.0.0.0/8",
    "webhook_retry_schedule": "5,300,1800",
}
#: fields whose value an error line never repeats
SECRET = {"api_keys"}


def variable(field: str) -> str:
    return f"LINEUP_{field.upper()}"


def example(field: str) -> str:
    if field in EXAMPLES:
        return f"{variable(field)}={EXAMPLES[field]}"
    info = Settings.model_fields.get(field)
    default = None if info is None else info.default
    if isinstance(default, bool):
        return f"{variable(field)}={'true' if default else 'false'}"
    if default is None or default == "":
        return ""
    return f"{variable(field)}={default}"


def problem_lines(exc: ValidationError) -> list[str]:
    """One line per error of a ``Settings`` validation: variable, what is wrong, example."""
    lines = []
    for err in exc.errors():
        loc = [str(p) for p in err.get("loc", ()) if isinstance(p, str)]
        field = loc[0] if loc else ""
        msg = str(err.get("msg", "invalid value")).removeprefix("Value error, ")
        if not field or msg.startswith("LINEUP_"):  # a message that names its variables
            line = msg if msg.startswith("LINEUP_") else f"configuration: {msg}"
        else:
            line = f"{variable(field)}: {msg}"
        if field and field not in SECRET and "input" in err and err.get("type") != "value_error":
            line += f" (got {_show(err['input'])})"
        ex = example(field) if field else ""
        if ex and ", e.g. " not in msg:  # (the timing checks give their own example)
            line += f"; e.g. {ex}"
        lines.append(line)
    return lines


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
