"""Webhook fairness and timing against real receivers on 127.0.0.1 and the real Redis.

One tenant's hanging receivers hold at most its share of a dispatcher's threads, so
another tenant's delivery and a retry's schedule do not wait for them. The bounds are
derived from the dispatcher's poll interval and the attempt timeout, not measured.
"""

from __future__ import annotations

import contextlib
import time
import uuid
from collections.abc import Iterator

import pytest
from redis import Redis

from jobs.events import enqueue_notification
from jobs.store.keys import Keys
from jobs.webhooks import (
    POLL_SECONDS,
    Dispatcher,
    WebhookRecord,
    WebhookStore,
    parse_networks,
)
from tests.jobs.receiver import Receiver
from tests.waiting import wait_until

pytest.importorskip("standardwebhooks")
pytestmark = pytest.mark.integration

REDIS_URL = "redis://127.0.0.1:6379/0"
LOOPBACK = parse_networks("127.0.0.0/8")
N_HANGING = 17          # the hostile tenant
HANG_TIMEOUT = 4.0      # seconds an attempt waits for a hanging receiver
POLL = POLL_SECONDS     # the dispatcher's poll interval (its default, 0.5 s)
THREADS, PER_TENANT = 8, 4
#: another tenant's delivery: the claim after its notification (one poll at most, the
#: wake list usually sooner), a second look, and a second for a loaded 2-core machine;
#: without fairness it waits for a hanging attempt's timeout (HANG_TIMEOUT) or longer
LATENCY_BOUND = 2 * POLL + 1.0
assert LATENCY_BOUND < HANG_TIMEOUT

JOBS = {"a_1": ("tenant-a", {"id": "a_1", "status": "succeeded"}),
        "b_1": ("tenant-b", {"id": "b_1", "status": "succeeded"}),
        "b_2": ("tenant-b", {"id": "b_2", "status": "failed"})}


@pytest.fixture()
def store() -> Iterator[WebhookStore]:
    r = Redis.from_url(REDIS_URL)
    try:
        r.ping()
    except Exception:
        pytest.skip(f"no Redis at {REDIS_URL}")
    ns = f"lineup-whfair-{uuid.uuid4().hex[:10]}"
    yield WebhookStore(r, ns, ttl_seconds=600)
    keys = list(r.scan_iter(f"{ns}:*"))
    if keys:
        r.delete(*keys)


@pytest.fixture()
def receiver() -> Iterator[Receiver]:
    rcv = Receiver()
    rcv.behave = lambda path, n: (
        (200, HANG_TIMEOUT + 1.0, {}) if path.startswith("/hang") else
        (500, 0.0, {}) if path == "/flaky" and n == 0 else (204, 0.0, {}))
    yield rcv
    rcv.close()


@pytest.fixture()
def dispatcher(store: WebhookStore) -> Iterator[Dispatcher]:
    d = Dispatcher(store, JOBS.get, networks=LOOPBACK, timeout=HANG_TIMEOUT,
                   threads=THREADS, per_tenant=PER_TENANT, schedule=(1.0, 60.0),
                   poll_interval=POLL).start()
    yield d
    d.stop()
    # let the hanging attempts end (no assertion: teardown only waits for them)
    with contextlib.suppress(AssertionError):
        wait_until(lambda: not d.in_flight(), HANG_TIMEOUT + 3, message="in-flight attempts")


def _notify(store: WebhookStore, job_id: str, event: str = "job.succeeded") -> float:
    pipe = store.r.pipeline()
    enqueue_notification(pipe, Keys(store.ns), job_id, event, "end")
    t = time.time()
    pipe.execute()
    return t


def _hook(store: WebhookStore, tenant: str, url: str) -> WebhookRecord:
    return store.create(WebhookRecord(tenant=tenant, url=url,
                                      events=["job.succeeded", "job.failed"]))


def _hang(store: WebhookStore, receiver: Receiver) -> list[WebhookRecord]:
    """Tenant a's 17 hanging receivers, each holding an attempt until the timeout."""
    hooks = [_hook(store, "tenant-a", f"{receiver.url}/hang/{i}") for i in range(N_HANGING)]
    _notify(store, "a_1")
    wait_until(lambda: _hanging_seen(receiver) >= PER_TENANT, 10, interval=0.01,
               message="the hanging deliveries to start")
    return hooks


def _settled(store: WebhookStore, webhook_id: str):  # noqa: ANN202
    """The delivery once its last attempt is recorded (the receiver answers first)."""
    def settled():  # noqa: ANN202
        (rec,) = store.deliveries(webhook_id)
        return rec if rec.status != "pending" else None

    # past 5 s the delivery is returned as it is (still pending): the test's asserts
    # then say what it is
    try:
        return wait_until(settled, 5, interval=0.02, message="the delivery to settle")
    except AssertionError:
        return store.deliveries(webhook_id)[0]


def _hanging_seen(receiver: Receiver) -> int:
    return sum(len(receiver.on(f"/hang/{i}")) for i in range(N_HANGING))


def test_hanging_receivers_of_one_tenant_do_not_delay_another(
        store: WebhookStore, receiver: Receiver, dispatcher: Dispatcher) -> None:
    _hang(store, receiver)
    hook_b = _hook(store, "tenant-b", receiver.url + "/b")
    t0 = _notify(store, "b_1")
    (got,) = receiver.wait_for("/b", timeout=HANG_TIMEOUT * 3)
    assert got.at - t0 < LATENCY_BOUND, (
        f"tenant b waited {got.at - t0:.2f} s behind tenant a's hanging receivers")
    # tenant a never held more than its share: none of its attempts has timed out yet,
    # and no more than PER_TENANT of them were started
    assert got.at - t0 < HANG_TIMEOUT and _hanging_seen(receiver) == PER_TENANT
    assert dispatcher.in_flight()["tenant-a"] == PER_TENANT
    rec = _settled(store, hook_b.id)
    assert rec.status == "delivered" and rec.latency_s < LATENCY_BOUND


def test_a_retry_runs_on_schedule_under_another_tenants_load(
        store: WebhookStore, receiver: Receiver, dispatcher: Dispatcher) -> None:
    _hang(store, receiver)
    hook_b = _hook(store, "tenant-b", receiver.url + "/flaky")
    _notify(store, "b_2", "job.failed")
    first, second = receiver.wait_for("/flaky", 2, timeout=HANG_TIMEOUT * 3)
    rec = _settled(store, hook_b.id)
    assert [a.status_code for a in rec.log] == [500, 204] and rec.status == "delivered"
    scheduled = rec.log[0].at.timestamp() + 1.0  # the first wait of the schedule
    assert scheduled - 0.01 <= second.at <= scheduled + POLL, (
        f"the retry came {second.at - scheduled:+.2f} s from its scheduled time")


def test_claims_are_round_robin_across_tenants_within_their_cap(store: WebhookStore) -> None:
    s = store.schedule
    now = time.time()
    for i in range(10):  # tenant a's backlog is older than tenant b's one delivery
        s.set_due("tenant-a", f"msg_a{i}", now - 100 + i)
    s.set_due("tenant-b", "msg_b0", now - 1)
    s.set_due("tenant-c", "msg_c0", now + 60)  # not due yet
    got = s.claim(3, busy={}, cap=2)
    assert sorted(got) == ["d|msg_a0|tenant-a", "d|msg_a1|tenant-a", "d|msg_b0|tenant-b"]
    # tenant a already holds its cap here: only what another tenant has due is taken
    assert s.claim(5, busy={"tenant-a": 2}, cap=2) == []
    s.set_due("tenant-b", "msg_b1", now - 1)
    assert s.claim(5, busy={"tenant-a": 2}, cap=2) == ["d|msg_b1|tenant-b"]
    # the next due time skips a capped tenant: tenant c's, a minute away
    assert s.next_due(["tenant-a"]) == pytest.approx(now + 60)
    assert s.next_due() == pytest.approx(now - 98)  # a's oldest unclaimed
    s.set_due("tenant-a", "msg_a2", None)  # delivered: out of the schedule
    assert s.next_due() == pytest.approx(now - 97)
