"""PNG plot of a stylization's loss curve (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - backend first

#: the curves drawn, in order (those a run has: neural loss terms, cubic energies)
TERMS: tuple[str, ...] = ("total", "content", "style", "edge", "normal", "laplacian",
                          "arap", "l1")


def plot_losses(losses: list[dict[str, float]], path: str | Path, *, title: str = "") -> Path:
    """Log-scale plot of every loss term against the iteration, written to ``path``.

    Each term is divided by its first value so all curves start at 1 and can share
    one axis (a term that starts at 0 is drawn unscaled).
    """
    path = Path(path)
    fig, ax = plt.subplots(figsize=(5.0, 3.2), dpi=100)
    its = [row["iteration"] for row in losses]
    for term in TERMS:
        vals = [row.get(term, float("nan")) for row in losses]
        if not vals or not any(term in row for row in losses):
            continue
        v0 = vals[0] if vals[0] > 0 else 1.0
        ax.plot(its, [max(v / v0, 1e-12) for v in vals], label=term, lw=1.2)
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss / initial")
    if title:
        ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
