"""Webhook deliveries against real receivers on loopback and the real Redis.

Signatures are checked with the ``standardwebhooks`` reference library (not ours).
"""

from __future__ import annotations

import json
import time
import uuid
from collections.abc import Iterator

import pytest
from redis import Redis

from jobs.events import enqueue_notification
from jobs.networks import parse_networks
from jobs.store.keys import Keys
from jobs.webhooks import Dispatcher, WebhookRecord, WebhookStore
from tests.jobs.receiver import Receiver
from tests.queue_fixtures import REDIS_URL
from tests.waiting import wait_until

standardwebhooks = pytest.importorskip("standardwebhooks")
pytestmark = pytest.mark.integration

LOOPBACK = parse_networks("127.0.0.0/8")
FAST = (0.3, 0.3, 0.3)


@pytest.fixture()
def store(redis_up: None) -> Iterator[WebhookStore]:
    r = Redis.from_url(REDIS_URL)
    ns = f"lineup-whtest-{uuid.uuid4().hex[:10]}"
    yield WebhookStore(r, ns, ttl_seconds=600, lease_seconds=1.0)
    keys = list(r.scan_iter(f"{ns}:*"))
    if keys:
        r.delete(*keys)


@pytest.fixture()
def receiver() -> Iterator[Receiver]:
    rcv = Receiver()
    yield rcv
    rcv.close()


JOBS = {"j_1": ("tenant-a", {"id": "j_1", "status": "succeeded", "progress": 1.0}),
        "j_2": ("tenant-a", {"id": "j_2", "status": "failed", "error": {"code": "x"}})}


def _dispatcher(store: WebhookStore, **kw) -> Dispatcher:  # noqa: ANN003
    kw.setdefault("networks", LOOPBACK)
    kw.setdefault("timeout", 1.0)
    kw.setdefault("schedule", FAST)
    return Dispatcher(store, JOBS.get, **kw)


def _notify(store: WebhookStore, job_id: str, event: str, seq: str = "end") -> None:
    pipe = store.r.pipeline()
    enqueue_notification(pipe, Keys(store.ns), job_id, event, seq)
    pipe.execute()


def _hook(store: WebhookStore, url: str, events: list[str] | None = None) -> WebhookRecord:
    return store.create(WebhookRecord(tenant="tenant-a", url=url,
                                      events=events or ["job.succeeded", "job.failed"]))


def test_a_signed_delivery_verifies_with_the_reference_library(store, receiver) -> None:
    hook = _hook(store, receiver.url + "/a")
    d = _dispatcher(store).start()
    try:
        _notify(store, "j_1", "job.succeeded")
        (got,) = receiver.wait_for("/a")
    finally:
        d.stop()
    payload = standardwebhooks.Webhook(hook.secret).verify(got.body, got.headers)
    assert payload["type"] == "job.succeeded" and payload["data"] == JOBS["j_1"][1]
    assert got.headers["Content-Type"] == "application/json"
    (rec,) = store.deliveries(hook.id)
    assert rec.status == "delivered" and rec.attempts == 1 and rec.id == got.headers[
        "webhook-id"] and rec.log[0].status_code == 204 and rec.latency_s > 0


def test_failures_are_retried_with_the_same_message_id(store, receiver) -> None:
    receiver.behave = lambda path, n: (500 if n < 2 else 200, 0.0, {})
    hook = _hook(store, receiver.url + "/flaky")
    d = _dispatcher(store).start()
    try:
        _notify(store, "j_2", "job.failed")
        got = receiver.wait_for("/flaky", 3, timeout=10)
    finally:
        d.stop()
    assert len({g.headers["webhook-id"] for g in got}) == 1
    assert got[1].at - got[0].at >= FAST[0] * 0.9  # the schedule's wait
    for g in got:  # every attempt freshly signed
        standardwebhooks.Webhook(hook.secret).verify(g.body, g.headers)
    (rec,) = store.deliveries(hook.id)
    assert rec.status == "delivered" and rec.attempts == 3
    assert [a.status_code for a in rec.log] == [500, 500, 200]


def test_a_hanging_receiver_times_out_and_blocks_no_other(store, receiver) -> None:
    receiver.behave = lambda path, n: (200, 3.0 if path == "/slow" else 0.0, {})
    _hook(store, receiver.url + "/slow")
    fast = _hook(store, receiver.url + "/fast")
    d = _dispatcher(store, timeout=0.5).start()
    try:
        _notify(store, "j_1", "job.succeeded")
        (got,) = receiver.wait_for("/fast")
        slow = receiver.wait_for("/slow", 2, timeout=10)  # timed out -> retried
    finally:
        d.stop()
    # the fast receiver was served while the slow one's first attempt still hung: it
    # arrived before that attempt's timeout ran out (an order, not a duration)
    assert got.at < slow[0].at + 0.5
    assert store.deliveries(fast.id)[0].status == "delivered"


def test_redirects_are_not_followed_and_the_schedule_ends(store, receiver) -> None:
    receiver.behave = lambda path, n: (302, 0.0, {"Location": receiver.url + "/target"})
    hook = _hook(store, receiver.url + "/redir")
    d = _dispatcher(store).start()
    try:
        _notify(store, "j_1", "job.succeeded")
        wait_until(lambda: [r.status for r in store.deliveries(hook.id)] == ["failed"], 10,
                   message="the one delivery to end failed")
    finally:
        d.stop()
    rec = store.deliveries(hook.id)[0]
    assert rec.status == "failed" and rec.attempts == 1 + len(FAST)
    assert "redirect" in rec.log[0].error and not receiver.on("/target")
    assert len(receiver.on("/redir")) == 1 + len(FAST)


def test_event_filters_progress_opt_in_and_callbacks(store, receiver) -> None:
    only_failed = _hook(store, receiver.url + "/failed", ["job.failed"])
    progress = _hook(store, receiver.url + "/progress", ["job.progress"])
    store.set_callback("j_1", receiver.url + "/callback", "whsec_" + "QUJD" * 8)
    d = _dispatcher(store).start()
    try:
        _notify(store, "j_1", "job.succeeded")
        _notify(store, "j_1", "job.progress", "1:basis:3")
        (cb,) = receiver.wait_for("/callback")
        (pr,) = receiver.wait_for("/progress")
        time.sleep(0.3)
    finally:
        d.stop()
    assert not receiver.on("/failed") and not store.deliveries(only_failed.id)
    standardwebhooks.Webhook("whsec_" + "QUJD" * 8).verify(cb.body, cb.headers)
    assert json.loads(pr.body)["type"] == "job.progress"
    assert store.deliveries(progress.id)[0].event == "job.progress"


def test_a_claim_whose_worker_died_is_delivered_after_the_lease(store, receiver) -> None:
    hook = _hook(store, receiver.url + "/lease")
    _notify(store, "j_1", "job.succeeded")
    # a worker claims the notification and dies before doing anything with it
    assert store.claim(10) and store.claim(10) == []
    d = _dispatcher(store).start()
    try:
        (got,) = receiver.wait_for("/lease", timeout=10)
    finally:
        d.stop()
    assert store.deliveries(hook.id)[0].status == "delivered"
    assert got.headers["webhook-id"] == store.deliveries(hook.id)[0].id


def test_refused_destination_and_redeliver(store, receiver) -> None:
    hook = _hook(store, receiver.url + "/again")
    d = _dispatcher(store, networks=[]).start()  # the default: public addresses only
    try:
        _notify(store, "j_1", "job.succeeded")
        wait_until(lambda: [r.attempts for r in store.deliveries(hook.id)] == [1], 10,
                   message="the one delivery to have one attempt")
    finally:
        d.stop()
    rec = store.deliveries(hook.id)[0]
    assert not receiver.on("/again") and "outside the allowed networks" in rec.log[0].error
    store.redeliver(rec.id)
    d = _dispatcher(store).start()
    try:
        (got,) = receiver.wait_for("/again")
        time.sleep(0.5)
    finally:
        d.stop()
    assert len(receiver.on("/again")) == 1
    assert got.headers["webhook-id"] == rec.id


def test_an_unreachable_receiver_is_logged_in_plain_words(store) -> None:
    import socket

    with socket.socket() as sock:  # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    hook = _hook(store, f"http://127.0.0.1:{port}/gone")
    d = _dispatcher(store).start()
    try:
        _notify(store, "j_1", "job.succeeded")
        wait_until(lambda: [r.attempts for r in store.deliveries(hook.id)] >= [1], 10,
                   message="the first attempt")
    finally:
        d.stop()
    error = store.deliveries(hook.id)[0].log[0].error
    assert error == "could not connect (refused or unreachable)" and "Errno" not in error


def test_a_delivery_queued_before_per_tenant_schedules_is_still_sent(store, receiver) -> None:
    """Upgrade: a pending "d|<msg id>" in the shared due set (the old layout)."""
    from jobs.webhooks import DeliveryRecord

    receiver.behave = lambda path, n: (500 if n == 0 else 204, 0.0, {})
    hook = _hook(store, receiver.url + "/old")
    rec = DeliveryRecord(id="msg_legacy", webhook_id=hook.id, tenant="tenant-a",
                         url=hook.url, event="job.succeeded", job_id="j_1", body="{}")
    store.r.set(store.keys.webhook_delivery(rec.id), rec.model_dump_json(), ex=600)
    store.r.zadd(store.keys.webhook_log(hook.id), {rec.id: time.time()})
    store.r.zadd(store.keys.webhook_due, {f"d|{rec.id}": time.time()})
    d = _dispatcher(store).start()
    try:
        receiver.wait_for("/old", 2)  # the 500's retry comes from the tenant's schedule
        wait_until(lambda: store.delivery(rec.id).status == "delivered", 10,
                   message="the old delivery to be delivered")
    finally:
        d.stop()
    assert store.delivery(rec.id).attempts == 2 and store.pending_count() == 0
