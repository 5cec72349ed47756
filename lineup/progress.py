"""The progress callbacks of long library calls (the CLI's bars and the workers' job
records both listen to them).

``progress(fraction, stage)``: ``fraction`` in [0, 1] of the whole call, ``stage`` a
short human label ("style basis (gt)"). Neural calls add a dict of live details
(iteration, losses): ``progress(fraction, stage, info)``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

Progress = Callable[[float, str], None]
DetailedProgress = Callable[[float, str, dict[str, Any]], None]
