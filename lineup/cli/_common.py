"""What the ``lineup`` commands share: exit codes, the progress bar, band and route
options, the basis cache, mesh loading with the ``--cad-*`` options.

Everything heavy (tqdm, the spectral modules, the store) is imported inside the
function that needs it, so that ``lineup --help`` and the light commands stay fast.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from ..errors import BandError
from ..flags import add_renamed
from ..inputs import cad_params, cad_summary, cli_limits, load_input_mesh, repair_note
from ..progress import Progress

#: Exit codes.
EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2

#: the formats a command writes one mesh per file in (``lineup cars``, ``lineup lineup
#: --export-dir``): docs/glossary.md's **format**
FORMATS = ("obj", "ply", "off", "stl", "glb")


@contextmanager
def progress_bar(desc: str, quiet: bool) -> Iterator[Progress]:
    """A tqdm bar driven by the library's ``progress(fraction, stage)`` callbacks."""
    if quiet or (hasattr(sys.stderr, "isatty") and not sys.stderr.isatty()):
        # no bar -- tqdm's disable=None: none off a terminal, so logs of scripts stay
        # clean -- and no tqdm import either (~70 ms of a CLI run)
        yield lambda fraction, stage: None
        return
    from tqdm import tqdm  # lazy: only when a bar is drawn

    bar = tqdm(total=100, desc=desc, unit="%",
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed} {postfix}",
               file=sys.stderr, leave=False)

    def update(fraction: float, stage: str) -> None:
        bar.n = max(bar.n, int(round(100 * min(max(fraction, 0.0), 1.0))))
        bar.set_postfix_str(stage[:40], refresh=False)
        bar.refresh()

    try:
        yield update
    finally:
        bar.close()


def parse_band(text: str) -> tuple[int, int | None]:
    """``"0:100"`` -> ``(0, 100)``; ``"100:"`` -> ``(100, None)`` (to the top)."""
    lo, sep, hi = text.partition(":")
    try:
        if not sep:
            raise ValueError
        band = (int(lo) if lo.strip() else 0, int(hi) if hi.strip() else None)
    except ValueError:
        raise BandError(
            f"a band is LO:HI in mode indices (e.g. 0:100, 100:3000, or 100: for 'to the "
            f"top'), got {text!r}",
            code="invalid-band",
        ) from None
    return band


def weights_from_args(args: argparse.Namespace) -> Any:
    """The :class:`~lineup.spectral.weights.MixWeights` of the band options."""
    from ..spectral.weights import MixWeights  # lazy: `lineup --help` stays fast

    return MixWeights(
        content_band=parse_band(args.content_band),
        style_band=parse_band(args.style_band),
        ramp=args.ramp,
        content_gain=args.content_gain,
        style_gain=args.style_gain,
    )


def open_cache(args: argparse.Namespace) -> Any:
    """The basis cache: ``--cache`` if given, else ``$LINEUP_CACHE_DIR`` / the default."""
    if getattr(args, "no_cache", False):
        return None
    from ..spectral.cache import BasisCache  # lazy: `lineup --help` stays fast
    from ..store import open_store  # lazy: `lineup --help` stays fast

    return BasisCache(open_store(args.cache))


def say(args: argparse.Namespace, text: str) -> None:
    """Print ``text`` unless ``--quiet``."""
    if not getattr(args, "quiet", False):
        print(text)


def load(args: argparse.Namespace, spec: str) -> Any:
    """:func:`load_input_mesh` under the command's ``--cad-*`` options; says what a
    STEP / IGES input was tessellated into, and what the input stage finds on it."""
    mesh = load_input_mesh(spec, cad_params(args), cli_limits(args))
    if getattr(args, "quiet", False):
        return mesh  # nothing is said: the repair check (scipy, ~0.3 s) is not made
    for line in (cad_summary(mesh), known_repair_note(args, mesh)):
        if line:
            say(args, line)
    return mesh


#: bump when :func:`lineup.meshio.repair_mesh` would say something else of a mesh
REPAIR_NOTE_VERSION = 1


def known_repair_note(args: argparse.Namespace, mesh: Any) -> str | None:
    """:func:`repair_note`, remembered per geometry (``geometry_hash``) beside the bases
    of a local cache: the check imports scipy and walks the mesh (~0.3 s of a CLI
    run for six cars) to print the same line, or none, for the same file every run."""
    from ..store import LocalStore  # lazy: `lineup --help` stays fast

    cache = open_cache(args)
    if cache is None or not isinstance(cache.store, LocalStore):
        return repair_note(mesh)
    name = f"repair-note-{mesh.geometry_hash}-r{REPAIR_NOTE_VERSION}"
    known = cache.get_meta(name)
    if known is not None and "note" in known:
        return known["note"]
    note = repair_note(mesh)
    with contextlib.suppress(OSError):  # a read-only cache: said, not remembered
        cache.put_meta(name, {"note": note})
    return note


def route_text(info: dict[str, Any]) -> str:
    """``route fast (error estimate 6.5e-05 of the diagonal, ...)`` for the user."""
    text = f"route {info.get('route', '?')}"
    if info.get("route") == "fast":
        text += (f" (error estimate {info.get('error_estimate', 0.0):.1e} of the diagonal, "
                 f"route tolerance {info.get('route_tolerance', 0.0):.1e}, "
                 f"degree {info.get('degree')})")
    elif "fast_rejected" in info:
        text += " (the fast route's estimate was above the route tolerance)"
    elif info.get("reason") == "cached":
        text += " (a cached basis covers the band)"
    if "level" in info:
        text += f", on the {info['level']['vertices']}-vertex level"
        top = info["level"].get("band_to_top")
        if top:
            # a band to the top: only its low modes ran on the level (multilevel.lift)
            text += (f" (modes below {top['low_modes']}; the band to the top keeps the "
                     "fine mesh's detail)")
    return text


# --------------------------------------------------------------------------- options


def add_band_options(p: argparse.ArgumentParser) -> None:
    """The mix weights: ``--content-band``, ``--style-band``, ``--ramp``, the gains."""
    g = p.add_argument_group("mix weights (the paper's Eq. 12)")
    g.add_argument("--content-band", default="0:100", metavar="LO:HI",
                   help="modes taken from the content/prototype (default 0:100)")
    g.add_argument("--style-band", default="100:3000", metavar="LO:HI",
                   help="modes taken from the style; 'LO:' = to the top (default 100:3000)")
    g.add_argument("--ramp", type=float, default=0.0, metavar="W",
                   help="raised-cosine transition width in modes at each band edge (0)")
    add_renamed(g, "--style-gain", "--gain", type=float, default=1.0, metavar="G",
                help="style gain; > 1 exaggerates the style (1)")
    g.add_argument("--content-gain", type=float, default=1.0, metavar="G",
                   help="content gain (1)")


def add_route_options(p: argparse.ArgumentParser) -> None:
    """``--route`` and ``--route-tolerance`` (old: ``--solver``, ``--tolerance``)."""
    from ..spectral.mixing import AUTO_TOLERANCE, ROUTES  # lazy: `lineup --help` stays fast

    add_renamed(p, "--route", "--solver", choices=ROUTES, default="auto",
                help="auto (default): the fast Chebyshev route when its a-posteriori error "
                "estimate is within --route-tolerance, else exact; exact; fast")
    add_renamed(p, "--route-tolerance", "--tolerance", type=float, default=AUTO_TOLERANCE,
                metavar="F",
                help="auto's bound on the estimated area-RMS deviation from the exact "
                f"route, fraction of the bbox diagonal ({AUTO_TOLERANCE:g})")


def add_fit_option(p: argparse.ArgumentParser) -> None:
    """``--fit auto|never``: a style of another connectivity is fitted first."""
    p.add_argument("--fit", choices=("auto", "never"), default="auto",
                   help="a style of another connectivity: auto = fit the content's / first "
                   "prototype's connectivity onto it first (lineup fit); never = refuse")


def add_cache_options(p: argparse.ArgumentParser) -> None:
    """``--cache``, ``--no-cache`` and ``-q/--quiet``."""
    p.add_argument("--cache", default=None, metavar="DIR|URL",
                   help="basis cache location (default $LINEUP_CACHE_DIR or ~/.cache/lineup)")
    p.add_argument("--no-cache", action="store_true", help="neither read nor write bases")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars or messages")
