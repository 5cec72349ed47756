"""One module per job kind; :data:`KINDS` is the worker's registry of the public ones.

Each module's ``run(ctx)`` reads its params as the kind's :mod:`jobs.contract` model
(``ctx.params``) and returns the kind's result model. The test-only kinds
(:mod:`.testing`) are not here: :func:`worker.runner.kinds_for` adds them where
``enable_test_tasks`` is set.
"""

from __future__ import annotations

from jobs.contract import JOB_KINDS
from worker.context import JobKindSpec
from worker.kinds import basis, fit, lineup, mix, prototype_set, stylization

KINDS: dict[str, JobKindSpec] = {
    "lineup": JobKindSpec(lineup.run, prepares_bases=True),
    "mix": JobKindSpec(mix.run, prepares_bases=True),
    "basis": JobKindSpec(basis.run, prepares_bases=True),
    "prototype-set": JobKindSpec(prototype_set.run, prepares_bases=True,
                                 after=prototype_set.after),
    "stylization": JobKindSpec(stylization.run),
    "fit": JobKindSpec(fit.run),
}
assert set(KINDS) == set(JOB_KINDS), "every public kind of the contract has a handler"
