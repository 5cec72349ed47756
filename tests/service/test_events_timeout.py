"""The live events route's Redis client must not time out a read inside ``XREAD BLOCK``.

``GET /v1/jobs/{id}/events`` blocks up to ``KEEPALIVE_MS`` on the job's stream between
two events. redis-py (8.x) gives a client without ``socket_timeout`` a 5 s read timeout,
so with the default client the stream of any job silent for 5 s (a fit's frame stage)
ended in a ``TimeoutError`` and an unterminated response (found by the studio's fit
test, docs/studio.md). The invariant: the connection's read timeout outlasts the block.
No server is contacted (making a connection object does not connect).
"""

from __future__ import annotations

from types import SimpleNamespace

from jobs.store import Keys
from service.api.routes.events import KEEPALIVE_MS, _aredis, hub
from tests.queue_fixtures import REDIS_URL


def test_read_timeout_outlasts_the_block() -> None:
    app = SimpleNamespace(state=SimpleNamespace())
    ctx = SimpleNamespace(
        settings=SimpleNamespace(redis_url=REDIS_URL, events_redis_connections=4),
        jobs=SimpleNamespace(keys=Keys("lineup-timeout-test")))
    h = hub(app, ctx)  # type: ignore[arg-type]
    conn = h._reader.connection_pool.make_connection()  # the one blocking reader
    assert conn.socket_timeout is not None, "a dead Redis must still end the read"
    assert conn.socket_timeout > KEEPALIVE_MS / 1000
    assert _aredis(app, ctx) is h.short  # one hub (and short-read client) per app
    assert hub(app, ctx) is h
