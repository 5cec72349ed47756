"""0 lost notifications: 100 jobs, 5 worker SIGKILLs, every terminal event delivered.

Real ``celery worker`` processes with the production code path: a job's terminal
state and its notification are written in one Redis transaction, and the dispatcher
threads of whichever workers are alive deliver it (a killed one's claims come back
after their lease). Receivers dedupe by ``webhook-id``; duplicates are allowed (and
counted), losses are not.
"""

from __future__ import annotations

import os
import random
import signal
import time
from pathlib import Path

import pytest

from jobs.dispatch import submit
from jobs.runtime import get_job_store
from jobs.store import JobRecord
from jobs.webhooks import WebhookRecord, WebhookStore
from tests.jobs.receiver import Received, Receiver
from tests.queue_fixtures import WorkerPool, make_settings
from tests.waiting import wait_until

standardwebhooks = pytest.importorskip("standardwebhooks")
pytestmark = [pytest.mark.integration, pytest.mark.slow]

N_JOBS, N_KILLS = 100, 5


def test_no_notification_is_lost_across_worker_sigkills(pool: WorkerPool,
                                                        tmp_path: Path) -> None:
    s = make_settings(tmp_path, "-whchaos", fast_recovery=True).model_copy(update={
        "webhook_allowed_networks": "127.0.0.0/8", "webhook_retry_schedule": "1,2,4,8,16",
        "webhook_timeout": 2.0, "max_attempts": 10})
    jobs = get_job_store(s)
    receiver = Receiver()
    rng = random.Random(12)
    try:
        hook = WebhookStore(jobs.r, s.namespace).create(
            WebhookRecord(tenant="tenant-chaos", url=receiver.url + "/hook",
                          events=["job.succeeded", "job.failed", "job.canceled"]))
        live = [pool.start(s), pool.start(s)]
        ids = []
        for i in range(N_JOBS):
            rec = JobRecord(tenant="tenant-chaos", kind="sleep",
                            params={"seconds": rng.uniform(0.05, 0.4), "n": i})
            ids.append(submit(jobs, rec, s).id)
        for _ in range(N_KILLS):
            time.sleep(rng.uniform(1.0, 3.0))
            victim = live.pop(rng.randrange(len(live)))
            os.killpg(victim.pid, signal.SIGKILL)  # main process (dispatcher) + pool child
            victim.wait(10)
            live.append(pool.start(s))
        pending = set(ids)

        def all_ended() -> bool:
            pending.difference_update({j for j in pending if jobs.get(j).status.terminal})
            return not pending

        wait_until(all_ended, 180, interval=0.2,
                   message=lambda: f"every job to end ({len(pending)} never did)")
        wh = standardwebhooks.Webhook(hook.secret)
        lost = set(ids)

        def all_notified() -> list[Received]:
            got = receiver.on("/hook")
            lost.difference_update({wh.verify(g.body, g.headers)["data"]["id"] for g in got})
            return got if not lost else []

        got = wait_until(all_notified, 120, interval=0.2, message=lambda: (
            f"every terminal notification ({len(lost)} lost: {sorted(lost)[:5]})"))
        unique = {g.headers["webhook-id"] for g in got}
        assert len(unique) == N_JOBS  # one message per job, however often it came
        print(f"\n{N_JOBS} jobs, {N_KILLS} SIGKILLs: 0 lost, "
              f"{len(got) - len(unique)} duplicate deliveries (deduped by webhook-id)")
    finally:
        receiver.close()
        jobs.purge_namespace()
