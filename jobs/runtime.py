"""Process-wide handles built from :class:`~jobs.config.Settings`.

One Redis connection pool, one artifact store and one :class:`~jobs.store.JobStore`
per process and configuration; both the API and the workers get them from here, so
they always agree on where records and artifacts live.
"""

from __future__ import annotations

from functools import lru_cache

from redis import Redis

from jobs.config import Settings, get_settings
from jobs.store import JobStore
from lineup.store import ArtifactStore, open_store


@lru_cache(maxsize=8)
def redis_client(url: str) -> Redis:
    """A pooled client (thread-safe) for ``url``; bytes responses."""
    return Redis.from_url(url, socket_connect_timeout=5, health_check_interval=30)


@lru_cache(maxsize=8)
def artifact_store(location: str) -> ArtifactStore:
    return open_store(location)


def get_redis(settings: Settings | None = None) -> Redis:
    return redis_client((settings or get_settings()).redis_url)


def get_store(settings: Settings | None = None) -> ArtifactStore:
    return artifact_store((settings or get_settings()).store_location)


def get_job_store(settings: Settings | None = None) -> JobStore:
    s = settings or get_settings()
    return JobStore(get_redis(s), s.namespace, ttl_seconds=s.result_ttl_seconds)


def reset() -> None:
    """Forget cached handles (tests that change settings)."""
    redis_client.cache_clear()
    artifact_store.cache_clear()
    get_settings.cache_clear()
