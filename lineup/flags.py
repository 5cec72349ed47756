"""Renamed command-line options: the new flag, plus its old spellings as hidden aliases.

docs/glossary.md gives every concept one name; a flag that had another name keeps it
for one release (0.2.x). The old spelling is left out of ``--help`` and, when used,
sets the same value and prints one ``warning: --old is deprecated; use --new`` line
on stderr. Kept in a module of its own (stdlib only) because both CLIs of the
library use it -- ``lineup.cli`` and the commands that :mod:`lineup.fit.cli` and
:mod:`lineup.neural.cli` register -- and neither of those imports the other.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

#: What an argparse parser or argument group offers: ``add_argument``.
Container = argparse.ArgumentParser | argparse._ArgumentGroup


def deprecation_line(old: str, new: str) -> str:
    """The one warning line a deprecated flag prints."""
    return f"warning: {old} is deprecated; use {new}"


class DeprecatedAlias(argparse.Action):
    """Store the value under the new option's ``dest``, after one warning on stderr."""

    def __init__(self, option_strings: Sequence[str], dest: str, *, new: str,
                 **kwargs: Any) -> None:
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        print(deprecation_line(option_string or self.option_strings[0], self.new),
              file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_renamed(p: Container, new: str, *old: str, **kwargs: Any) -> argparse.Action:
    """``p.add_argument(new, **kwargs)`` plus a hidden, warning alias per ``old`` flag.

    The aliases take the same ``type``, ``choices`` and ``metavar``; they have no
    default of their own (``argparse.SUPPRESS``), so the new option's default stands
    when neither is given. Returns the new option's action.
    """
    action = p.add_argument(new, **kwargs)
    shared = {k: kwargs[k] for k in ("type", "choices", "metavar") if k in kwargs}
    for flag in old:
        p.add_argument(flag, dest=action.dest, action=DeprecatedAlias, new=new,
                       default=argparse.SUPPRESS, help=argparse.SUPPRESS, **shared)
    return action
