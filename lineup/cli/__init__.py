"""The library's command line: ``lineup basis|mix|lineup|demo|cars|fit|stylize|...``.

Subcommands: ``basis``, ``mix``, ``lineup`` (:mod:`lineup.cli.spectral`), ``demo``,
``cars`` (:mod:`lineup.cli.cars`), ``doctor`` (:mod:`lineup.cli.doctor`: versions and
the thread policy, which every run applies first: :mod:`lineup.threads`), ``fit``
(:mod:`lineup.fit.cli`) and the neural ``stylize`` / ``train-meshnet`` (registered
from :mod:`lineup.neural.cli` when it imports). :func:`build_parser` and :func:`main`
take ``extra_commands``: hooks that add more subcommands to the same parser, which is
how the server's composition root adds ``api``, ``worker`` and ``serve`` -- the
library itself names no server package.

Bad user input (:class:`~lineup.errors.LineupInputError`: an unreadable mesh, a band
outside the spectrum, meshes of different topology) prints one ``lineup: error:``
line with the stable error code and exits with status 2, without a traceback.
Long steps show tqdm progress bars on a terminal (``--quiet`` turns them off).
Bases are cached in ``$LINEUP_CACHE_DIR`` (default ``~/.cache/lineup``), so a second
run over the same meshes costs file reads, not eigensolves.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from .. import __version__
from ..errors import LineupInputError
from ..inputs import load_input_mesh
from . import cars, doctor, spectral
from ._common import EXIT_FAILURE, EXIT_OK, EXIT_USAGE, parse_band, progress_bar

__all__ = ["EXIT_FAILURE", "EXIT_OK", "EXIT_USAGE", "CommandHook", "build_parser", "main",
           "parse_band", "progress_bar"]

#: ``hook(subparsers, command)``: adds subcommands; ``command`` is the one about to run
#: (None for ``--help``), so a hook can import a command's package only when it runs.
CommandHook = Callable[[argparse._SubParsersAction, "str | None"], None]

#: Subcommands that lineup.neural.cli registers (its add_parser imports torch: ~3-6 s).
NEURAL_COMMANDS = {
    "stylize": "neural style transfer with MeshNet features (needs torch)",
    "train-meshnet": "train the MeshNet feature extractor (needs torch)",
}


def build_parser(command: str | None = None, *,
                 extra_commands: Sequence[CommandHook] = ()) -> argparse.ArgumentParser:
    """The argument parser.

    Parameters
    ----------
    command
        The subcommand about to run: only a neural command named here gets its real
        options (importing torch); the others appear in ``--help`` without importing
        anything.
    extra_commands
        Hooks called with the subparsers and ``command`` after the library's commands.
    """
    parser = argparse.ArgumentParser(
        prog="lineup",
        description="Design line-ups by mesh style transfer (spectral mixing, MeshNet).",
        epilog="Meshes: .obj .ply .off .stl .glb .gltf, or a built-in car name "
               "(compact sedan suv sport van | gt rally luxury offroad). See docs/cli.md.",
    )
    parser.add_argument("--version", action="version", version=f"lineup {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    spectral.add_parsers(sub)
    cars.add_parsers(sub)
    doctor.add_parsers(sub)
    from ..fit.cli import add_parser as add_fit_parser  # lazy: keeps `lineup --help` fast

    add_fit_parser(sub, load=load_input_mesh, bar=progress_bar)
    _add_neural_commands(sub, command in NEURAL_COMMANDS)
    for hook in extra_commands:
        hook(sub, command)
    return parser


def _add_neural_commands(sub: argparse._SubParsersAction, full: bool) -> None:
    """Register the neural commands: for real when one of them runs, else as entries
    in the command list only, so ``lineup mix ...`` does not pay for importing torch."""
    if full:
        try:
            from ..neural.cli import add_parser  # lazy: torch (~3-6 s), only for neural commands
        except ImportError as exc:  # neural package absent: say so when it is asked for
            for name in NEURAL_COMMANDS:
                p = sub.add_parser(name, help=NEURAL_COMMANDS[name])
                p.set_defaults(func=_unavailable(name, exc))
            return
        add_parser(sub)
        return
    for name, text in NEURAL_COMMANDS.items():
        sub.add_parser(name, help=text, add_help=False)


def _unavailable(name: str, exc: Exception) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        print(f"lineup: error: `lineup {name}` is not available: {exc}", file=sys.stderr)
        return EXIT_USAGE

    return run


def command_of(argv: Sequence[str]) -> str | None:
    """The first positional token (the subcommand), skipping global options."""
    for tok in argv:
        if not tok.startswith("-"):
            return tok
    return None


def main(argv: Sequence[str] | None = None, *,
         extra_commands: Sequence[CommandHook] = ()) -> int:
    """Run one command of ``argv`` (default ``sys.argv[1:]``); returns the exit status.

    ``extra_commands`` as for :func:`build_parser`.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(command_of(argv), extra_commands=extra_commands)
    args = parser.parse_args(argv)
    # the thread policy (lineup.threads): one job at once; LINEUP_THREADS overrides,
    # `stylize --threads` too (for torch)
    from ..threads import apply_thread_policy  # threadpoolctl: light, torch not imported

    try:
        apply_thread_policy(1)
    except ValueError as exc:  # a LINEUP_THREADS that is no number
        print(f"lineup: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    # every CLI run is a process's first: keep the steps' freed memory, and no huge
    # pages for numpy's passing arrays (lineup.allocator)
    from ..allocator import keep_freed_memory, transient_arrays_in_small_pages

    keep_freed_memory()
    transient_arrays_in_small_pages()
    try:
        return int(args.func(args) or 0)
    except LineupInputError as exc:
        print(f"lineup: error: {exc.detail} [{exc.code}]", file=sys.stderr)
        return EXIT_USAGE
    except FileNotFoundError as exc:
        print(f"lineup: error: {exc.strerror}: {exc.filename}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"lineup: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print("lineup: interrupted", file=sys.stderr)
        return 130
