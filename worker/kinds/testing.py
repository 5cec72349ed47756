"""The test-only ``sleep`` kind: in the worker's registry only where
``enable_test_tasks`` registers it (:func:`worker.runner.kinds_for`).

It sleeps in steps and can crash or fail on demand, which the queue's reliability
tests need: ``crash`` SIGKILLs its own process (a poison job), ``fail`` ("input" |
"internal"), ``ignore_soft_limit`` swallows the soft-limit signal, ``block`` is one
uninterruptible sleep without progress reports, ``hold_gil`` (an exponent:
``7 ** hold_gil`` holds the GIL for seconds, so no thread of the process runs).
"""

from __future__ import annotations

import os
import signal
import time

from celery.exceptions import SoftTimeLimitExceeded

from jobs.contract import SleepParams, SleepResult
from lineup.errors import LineupInputError
from worker.context import JobContext, JobKindSpec


def run(ctx: JobContext[SleepParams]) -> SleepResult:
    p = ctx.params
    if p.crash:
        os.kill(os.getpid(), signal.SIGKILL)
    if p.fail == "input":
        raise LineupInputError("the test asked for an input error", code="test-input-error")
    if p.fail == "internal":
        raise RuntimeError("the test asked for an internal error")
    if p.hold_gil:  # a long C call that never releases the GIL (7**n in CPython)
        ctx.progress(0.0, "holding the GIL", {"pid": os.getpid()})
        _ = 7 ** p.hold_gil
    if p.block:  # one long call that never reports (like a dense LAPACK solve)
        ctx.progress(0.0, "blocking", {"pid": os.getpid()})
        time.sleep(p.seconds)
    steps = 0 if p.block else max(1, int(p.seconds / 0.1))
    for i in range(steps):
        ctx.progress(i / steps, "sleeping", {"step": i, "pid": os.getpid()})
        try:
            time.sleep(p.seconds / steps)
        except SoftTimeLimitExceeded:  # only the test of the hard time limit swallows it
            if not p.ignore_soft_limit:
                raise
    ctx.progress.check_cancel()
    out = SleepResult(slept=p.seconds, pid=os.getpid(),
                      json=ctx.put_json("sleep.json", ctx.record.params))
    # every completed run of a test job: the chaos test counts duplicates with it
    ctx.jobs.r.rpush(ctx.jobs.system_key("test:completions"), ctx.job_id)
    return out


#: the test kinds, registered by ``enable_test_tasks``
TEST_KINDS = {"sleep": JobKindSpec(run)}
