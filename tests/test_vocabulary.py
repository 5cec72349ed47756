"""One name per concept (docs/glossary.md): every CLI flag of a job command is the API
model's field of the same name.

For each command that has a job kind in the API (``mix``, ``lineup``, ``basis``,
``fit``, ``stylize``) every option the parser shows in ``--help`` -- hidden,
deprecated aliases excluded -- must either be a field of that kind's request model
(``--style-band`` -> ``weights.style_band``, ``--target-faces`` ->
``overrides.target_faces``: the nested models the request embeds are searched too)
or be listed below as a local concern of the command line, with the reason. A flag
renamed on one side only, or a new flag with no API counterpart, fails here.
"""

from __future__ import annotations

import argparse
from typing import Any

import pytest
from pydantic import BaseModel

from lineup.cli import build_parser
from lineup.cubic import CubicParams
from lineup.neural.params import StylizeParams
from lineup.spectral.weights import MixWeights
from service.models import BasisCreate, FitCreate, LineupCreate, MixCreate, StylizationCreate

#: command -> the request model and the nested models its fields embed
MODELS: dict[str, tuple[type[BaseModel], ...]] = {
    "mix": (MixCreate, MixWeights),
    "lineup": (LineupCreate, MixWeights),
    "basis": (BasisCreate,),
    "fit": (FitCreate,),
    "stylize": (StylizationCreate, StylizeParams, CubicParams),
}

#: flags that only make sense on one machine's command line, with why
LOCAL: dict[str, str] = {
    "--out": "the output file (the API answers with result URLs)",
    "--quiet": "progress bars on the terminal",
    "--cache": "the local basis cache (the service has its artifact store)",
    "--no-cache": "the local basis cache",
    "--colors": "rendering of the CLI's own GLB (the studio colours its view)",
    "--spacing": "layout of the CLI's own GLB",
    "--png": "a matplotlib render next to the GLB",
    "--export-dir": "member files next to the GLB (the API has a URL per member)",
    "--format": "member files' format (the API: ?format= on each member's download)",
    "--report": "where the fit report is written (the API returns it in the result)",
    "--no-check": "the API always checks fit quality and answers fit-quality-too-low",
    "--landmarks": "a JSON file of the API's `landmarks` field (a path, not the object)",
    "--device": "which torch device this machine uses",
    "--threads": "this machine's thread count",
    "--no-plot": "the loss-curve PNG beside the output",
    "--cad-tolerance": "STEP/IGES options of the local file (the API takes them at upload)",
    "--cad-relative-tolerance": "as --cad-tolerance",
    "--cad-angular-tolerance": "as --cad-tolerance",
    "--cad-max-memory": "the local parse child's memory cap (the service has its own)",
}

#: flags whose API field has another name for a reason given here (kept short: each
#: entry is a debt against the glossary)
MAPPED: dict[str, str] = {
    # the API takes uploaded mesh ids or a prototype set's name; the CLI takes files
    # and names, but the concept and the name are the same
}


def _fields(model: type[BaseModel]) -> set[str]:
    return set(model.model_fields)


def _public_flags(parser: argparse.ArgumentParser) -> list[str]:
    """The long option of each action ``--help`` shows (no deprecated aliases)."""
    out = []
    for action in parser._actions:
        if action.help == argparse.SUPPRESS or not action.option_strings:
            continue
        longs = [o for o in action.option_strings if o.startswith("--")]
        if longs and longs[0] not in ("--help", "--version"):
            out.append(longs[0])
    return out


def _subparser(name: str) -> argparse.ArgumentParser:
    parser = build_parser(name)  # the neural command's real options need its name
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


@pytest.mark.parametrize("command", sorted(MODELS))
def test_every_job_flag_is_an_api_field(command: str) -> None:
    if command == "stylize":
        pytest.importorskip("torch")
    fields: set[str] = set().union(*(_fields(m) for m in MODELS[command]))
    flags = _public_flags(_subparser(command))
    assert flags, "the walker found no option"  # a walker that saw nothing passes all
    unknown = [f for f in flags if f not in LOCAL and f not in MAPPED
               and f[2:].replace("-", "_") not in fields]
    assert not unknown, (
        f"`lineup {command}` flags with no API field of the same name: {unknown} "
        f"(fields: {sorted(fields)}); rename one side (docs/glossary.md) or list the "
        "flag in LOCAL with the reason")


def test_the_local_list_names_only_real_flags() -> None:
    """A stale entry would hide nothing, but would say something false."""
    seen: set[str] = set()
    for command in MODELS:
        if command == "stylize" and not _has_torch():
            continue
        seen.update(_public_flags(_subparser(command)))
    stale = sorted(set(LOCAL) - seen) if _has_torch() else []
    assert not stale, f"LOCAL lists flags no job command has: {stale}"


def test_a_flag_without_field_would_be_caught() -> None:
    """The rule itself: a made-up flag is neither a field nor local."""
    p = argparse.ArgumentParser()
    p.add_argument("--route")
    p.add_argument("--made-up-flag")
    flags = _public_flags(p)
    fields = _fields(LineupCreate)
    assert [f for f in flags if f[2:].replace("-", "_") not in fields] == ["--made-up-flag"]


def _has_torch() -> Any:
    try:
        import torch  # noqa: F401
    except ImportError:
        return False
    return True
