"""Configuration of the API and the workers: one ``Settings`` object, ``LINEUP_*`` variables.

Both the FastAPI app (``service/``) and the Celery workers (``worker/``) read this
module, so it imports neither FastAPI nor Celery. Every field can be set from the
environment with the ``LINEUP_`` prefix (``LINEUP_REDIS_URL``, ``LINEUP_API_KEYS``,
``LINEUP_VISIBILITY_TIMEOUT`` ...) or from a ``.env`` file in the working directory.

Queue timing, and why the defaults are what they are
----------------------------------------------------
Celery on Redis has no broker-side acknowledgements: a task that a worker took but
did not acknowledge sits in the ``unacked`` hash, and it is only put back on the queue
by a periodic sweep (``restore_visible``) in some *other* live worker, after
``visibility_timeout`` seconds. So

* ``visibility_timeout`` must be longer than the longest job may run
  (``task_time_limit``), or a healthy long job is delivered a second time while it
  runs; :class:`Settings` refuses a configuration that breaks this;
* the sweep runs every ``unacked_restore_interval * unacked_restore_throttle`` seconds
  (kombu's defaults are 10 and 10); we set the throttle to 1 so the interval alone
  decides. Measured here: with ``visibility_timeout=10, unacked_restore_interval=5``
  a task whose worker was SIGKILLed came back in about 15 s, with the visibility
  timeout alone it did not come back within 50 s.

Celery has no cap on redeliveries, so a job that kills its worker would loop for
ever; our job records count attempts and fail a job after ``max_attempts`` starts
(see :mod:`jobs.store`).

None of that decides how soon a dead worker's job runs again any more: running jobs
hold a lease (``lease_seconds``) their worker renews, and a reaper (every
``reaper_interval``) re-queues a job whose lease expired (:mod:`jobs.leases`,
:mod:`jobs.reaper`). The visibility timeout only decides when Celery's own copy of
the message comes back, and that copy then finds the job running or finished and is
dropped.
"""

from __future__ import annotations

import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from jobs.networks import Network, parse_networks

#: the shortest API key the service accepts (a generated one, ``lk_`` + 43, has 46)
MIN_API_KEY_LENGTH = 16
#: what a tenant name may be: it is part of Redis keys and store paths
TENANT_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")
#: a value of LINEUP_API_KEYS that the service accepts (the docs use the same shape)
API_KEYS_EXAMPLE = "lk_3Jq9dXo2cV7tLm4pRw8s=tenant-a,lk_Z6nB1yHk5gQe0uFa9jTc=tenant-b"


def parse_api_keys(pairs: list[str], source: str = "LINEUP_API_KEYS") -> dict[str, str]:
    """``{key: tenant}`` of ``key=tenant`` entries; ``ValueError`` naming what is wrong.

    A key must have at least :data:`MIN_API_KEY_LENGTH` characters and a tenant match
    :data:`TENANT_RE`; ``source`` names where the entries came from (in the message).
    """
    out: dict[str, str] = {}
    for pair in pairs:
        key, sep, tenant = pair.strip().partition("=")
        key, tenant = key.strip(), tenant.strip()
        if not sep or not key or not tenant:
            raise ValueError(f"{source}: entry {_masked(pair.strip())!r} is not key=tenant")
        if not TENANT_RE.match(tenant):
            raise ValueError(f"{source}: tenant name {tenant!r} must be 1-64 letters, digits, "
                             "'.', '_' or '-', starting with a letter or digit")
        if len(key) < MIN_API_KEY_LENGTH:
            raise ValueError(f"{source}: the key of tenant {tenant!r} has {len(key)} "
                             f"characters; API keys need at least {MIN_API_KEY_LENGTH}")
        if key.count(".") == 2:  # the shape of a JWT: the API would take it for a token
            raise ValueError(f"{source}: the key of tenant {tenant!r} has two '.' and would "
                             "be taken for a JWT; use letters, digits, '-' and '_'")
        out[key] = tenant
    return out


def _masked(entry: str) -> str:
    """An entry as an error message may show it: never a whole key."""
    key, sep, tenant = entry.partition("=")
    return (key[:3] + "..." if len(key) > 3 else key) + sep + tenant


class Settings(BaseSettings):
    """All run-time configuration; each field is the variable ``LINEUP_<FIELD>``."""

    model_config = SettingsConfigDict(
        env_prefix="LINEUP_", env_file=".env", extra="ignore", validate_default=True
    )

    # ------------------------------------------------------------------ wiring
    redis_url: str = Field(
        "redis://127.0.0.1:6379/0",
        description="Redis for the job records, the Celery broker and its result store.",
    )
    store_url: str | None = Field(
        None,
        description="Artifact store: a directory, file://, s3://bucket/prefix (needs the "
        "[s3] extra) or memory://. Default: LINEUP_CACHE_DIR, else ~/.cache/lineup.",
    )
    cache_dir: Path | None = Field(
        None, description="Local data directory (store default, embedded Redis data)."
    )
    namespace: str = Field(
        "lineup",
        pattern=r"^[A-Za-z0-9_.\-]+$",
        description="Prefix of every Redis key and Celery queue; tests use a unique one "
        "so they never touch another run's data.",
    )

    # ------------------------------------------------------------------ access
    api_keys: str = Field(
        "", description="API keys and their tenants, comma-separated key=tenant pairs, "
        f"keys of at least {MIN_API_KEY_LENGTH} characters: \"{API_KEYS_EXAMPLE}\".",
    )
    api_keys_file: Path | None = Field(
        None, description="File with one `key=tenant` per line (# comments allowed)."
    )
    # OAuth2 / OIDC bearer tokens beside the keys (each entry is checked by the API at start)
    oauth_issuers: str = Field(
        "",
        description='Trusted JWT issuers, a JSON list: [{"issuer": "https://idp.example/", '
        '"audience": "lineup", "jwks_url": "https://idp.example/jwks"}]; each entry also '
        "takes jwks_file | hmac_secret, algorithms, tenant_claim, tenants, leeway_seconds "
        "(docs/api.md, OAuth2 / OIDC tokens).",
    )

    # ------------------------------------------------------------------ binding
    host: str = Field(
        "127.0.0.1",
        description="Interface `lineup api` and `lineup serve` bind (--host); 0.0.0.0 "
        "listens on every interface (what the container's command passes).",
    )
    port: int = Field(8000, ge=1, le=65535, description="Port of the API (--port).")
    redis_port: int | None = Field(
        None, ge=1, le=65535,
        description="Port of the Redis that `lineup serve` starts on 127.0.0.1 "
        "(--redis-port); default: a free one. Its URL is printed at start.",
    )

    # ------------------------------------------------------------------ input caps
    # a 2M-vertex mesh is ~80 MB as binary PLY and ~200 MB as OBJ text
    max_upload_bytes: int = Field(384 * 1024 * 1024, gt=0, description="Largest upload.")
    max_vertices: int = Field(2_000_000, gt=0, description="Largest mesh, in vertices.")
    max_faces: int = Field(4_000_000, gt=0, description="Largest mesh, in faces.")
    max_mesh_memory_bytes: int = Field(
        4 * 1024**3,
        gt=0,
        description="Largest estimated memory to parse and validate one mesh (checked from "
        "the file's header counts before parsing).",
    )
    # API only: JSON bodies (job requests, previews) larger than this are a 413
    max_json_bytes: int = Field(
        1024 * 1024, gt=0, description="Largest JSON request body (API)."
    )
    preview_cache_bases: int = Field(
        32, ge=1, description="Decoded eigenbases each API process keeps for /v1/preview."
    )

    # ------------------------------------------------------------------ fair shares (issue 20)
    max_streams_per_tenant: int = Field(
        25, ge=1, description="Event streams (GET /v1/jobs/{id}/events) one tenant may "
        "hold open per API process; one more is a 429 too-many-streams. The default is a "
        "quarter of the asyncio pool size (100) the streams once exhausted.",
    )
    max_streams: int = Field(
        1000, ge=1, description="Event streams open per API process, all tenants (they "
        "share one Redis reader connection, so this bounds memory, not connections).",
    )
    events_redis_connections: int = Field(
        16, ge=1, le=256, description="Connections of the event streams' short reads "
        "(snapshots, record checks) per API process; a burst waits for one.",
    )
    tenant_max_stored_bytes: int = Field(
        2 * 1024**3, gt=0, description="Bytes of stored meshes one tenant may have; more "
        "is a 413 storage-quota-exceeded (delete meshes: DELETE /v1/meshes/{id}).",
    )
    tenant_max_meshes: int = Field(
        1000, ge=1, description="Meshes one tenant may have stored; more is a 429 "
        "mesh-quota-exceeded (delete meshes: DELETE /v1/meshes/{id}).",
    )
    metrics_token: str = Field(
        "", description="Bearer token of GET /metrics (Prometheus' scrape). Unset: /metrics "
        "answers everyone, with totals only (no tenant labels).",
    )

    # ------------------------------------------------------------------ queue
    queue_spectral: str = Field(
        "spectral", description="Celery queue of line-up, mix, basis and prototype-set jobs."
    )
    queue_neural: str = Field("neural", description="Celery queue of stylization jobs.")
    task_soft_time_limit: int = Field(
        3300, gt=0, description="Seconds before a job is asked to stop (SoftTimeLimitExceeded)."
    )
    task_time_limit: int = Field(
        3600, gt=0, description="Seconds before a job's worker process is killed."
    )
    visibility_timeout: int = Field(
        4200,
        gt=0,
        description="Seconds a taken but unacknowledged task waits before it is redelivered; "
        "must exceed task_time_limit.",
    )
    unacked_restore_interval: int = Field(
        30, gt=0, description="Seconds between sweeps that redeliver abandoned tasks."
    )
    max_attempts: int = Field(
        3, ge=1, description="Starts of one job before it is failed as a poison job."
    )
    tenant_max_active_jobs: int = Field(
        200, ge=1, description="Queued + running jobs one tenant may have at once; more "
        "is a 429 quota-exceeded with Retry-After.",
    )
    tenant_max_active_compute_seconds: float = Field(
        8 * 3600.0, gt=0, description="Estimated seconds of compute (the jobs' "
        "estimated_seconds) one tenant may have queued + running at once; more is a 429.",
    )
    lease_seconds: float = Field(
        5.0, gt=0.5, le=300,
        description="TTL of a running job's lease; its worker renews it every third of "
        "this. A job whose lease expired is re-queued by the reaper: this (+ "
        "reaper_interval) bounds the redelivery time after a worker dies.",
    )
    reaper_interval: float = Field(
        1.0, gt=0, le=60, description="Seconds between the reaper's passes over running jobs."
    )
    lost_message_seconds: float = Field(
        30.0, gt=0, le=3600,
        description="A queued job whose task message has been in no queue (and taken by "
        "no worker that started it) for this long is sent again by the reaper: the "
        "message was lost (a worker killed between taking it and recording it).",
    )
    api_reaper: bool = Field(
        True, description="Run a reaper in each API process too (besides every worker)."
    )
    cancel_poll_seconds: float = Field(
        0.25, gt=0, le=5, description="How often a running job's watch checks for a cancel."
    )
    cancel_grace_seconds: float = Field(
        0.5, ge=0, le=30,
        description="After a cancel (or the soft time limit) a job has this long to stop at "
        "a progress report before its process is killed.",
    )
    result_ttl_days: float = Field(
        7.0, gt=0, description="Days job records, and Celery's own results, are kept."
    )
    worker_concurrency: int = Field(1, ge=1, description="Processes per `lineup worker`.")
    worker_memory_bytes: int | None = Field(
        None, gt=0,
        description="Memory one job may use (jobs.budget): a job estimated above it is a "
        "413 job-too-large at submit, and each job runs capped a little above its own "
        "estimate, never above this. Default: 75 % of the machine's (or its cgroup's) "
        "memory / worker_concurrency, read where the setting is used; set it when the API "
        "and the workers run on different machines.",
    )
    worker_mesh_cache_bytes: int = Field(
        512 * 1024 * 1024, ge=0,
        description="Decoded meshes each worker process keeps between jobs (a prototype "
        "set read by every line-up; lineup.mesh_cache), most recently used first; 0: none.",
    )
    threads: int | None = Field(
        None, ge=1,
        description="CPU threads (torch, BLAS, OpenMP) per job, replacing the thread "
        "policy's division of the usable cores among the worker's processes (capped at the "
        "cores; lineup.threads, `lineup doctor`). Unset, `auto` or 0: the policy.",
    )
    scheduling: Literal["fair", "fifo"] = Field(
        "fair",
        description="`fair`: jobs wait per tenant and a dispatcher gives Celery only as "
        "many as the live workers have processes, the tenant with the fewest in flight "
        "first (a backlog delays another tenant's job by about one job); `fifo`: every "
        "job goes to Celery's queue at once, in submit order (jobs.store.fair).",
    )
    dispatch_headroom: int = Field(
        0, ge=0, le=1000,
        description="Fair scheduling: jobs given to Celery beyond the live workers' "
        "processes, per lane (0: a worker's next job is dispatched as its last one ends).",
    )
    enable_test_tasks: bool = Field(
        False, description="Accept the test-only `sleep` job kind (never in production)."
    )

    # ------------------------------------------------------------------ computation
    prototype_basis_k: int = Field(
        100,
        ge=1,
        description="Eigenpairs computed for each prototype-set member (100 = the paper's "
        "content band, what a default line-up needs of every prototype).",
    )
    register_builtin: bool = Field(
        True, description='Register the built-in car family as prototype set "builtin".'
    )

    # ------------------------------------------------------------------ webhooks
    webhook_allowed_networks: str = Field(
        "",
        description="Comma-separated CIDRs webhook and callback URLs may resolve to; empty "
        "= public addresses only (loopback, private, link-local ranges refused).",
    )
    webhook_timeout: float = Field(
        5.0, gt=0, le=60, description="Seconds per webhook attempt (connect + answer)."
    )
    webhook_threads: int = Field(
        16, ge=1, le=64, description="Webhook attempts in flight per worker process."
    )
    webhook_threads_per_tenant: int = Field(
        4, ge=1, le=64,
        description="Webhook attempts of one tenant in flight per worker process (at most "
        "webhook_threads): a tenant's hanging receivers leave the other threads to others.",
    )
    webhook_retry_schedule: str = Field(
        "5,300,1800,7200,18000,36000",
        description="Seconds before each retry of a failed webhook delivery (then failed).",
    )

    # ------------------------------------------------------------------ logging
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = "INFO"
    log_format: Literal["auto", "json", "text"] = Field(
        "auto",
        description="json: one JSON object per log line; text: one short line per event "
        "(for a person at a terminal); auto: text when stderr is a terminal, else json.",
    )
    json_logs: bool = Field(
        True, description="Deprecated (use log_format): false = log_format text, when "
        "log_format is auto.",
    )

    @field_validator("api_keys")
    @classmethod
    def _check_api_keys(cls, v: str) -> str:
        # a key the API would refuse fails every process at start (api, worker, serve)
        parse_api_keys([p for p in v.split(",") if p.strip()])
        return v

    @field_validator("api_keys_file")
    @classmethod
    def _check_api_keys_file(cls, v: Path | None) -> Path | None:
        if v is not None and Path(v).is_file():
            _read_key_file(Path(v))
        return v

    @field_validator("oauth_issuers", mode="before")
    @classmethod
    def _issuers_json(cls, v: Any) -> Any:
        if isinstance(v, list | tuple):  # Settings(oauth_issuers=[{...}]) in code
            return json.dumps(list(v))
        if isinstance(v, str) and v.strip():
            doc = json.loads(v)  # a ValueError here is a validation error at start-up
            if not isinstance(doc, list) or not all(isinstance(i, dict) for i in doc):
                raise ValueError("oauth_issuers must be a JSON list of objects")
        return v

    @property
    def oauth_issuer_list(self) -> list[dict[str, Any]]:
        """``oauth_issuers`` parsed (each entry is checked by the API when it starts)."""
        return json.loads(self.oauth_issuers) if self.oauth_issuers.strip() else []

    @field_validator("threads", mode="before")
    @classmethod
    def _threads_auto(cls, v: Any) -> Any:
        # LINEUP_THREADS is also read by lineup.threads: "auto", "" and 0 mean the policy
        if isinstance(v, str) and v.strip().lower() in ("", "0", "auto"):
            return None
        return None if v == 0 else v

    @field_validator("webhook_allowed_networks")
    @classmethod
    def _check_networks(cls, v: str) -> str:
        parse_networks(v)  # a typo in a CIDR fails at start-up, not at the first webhook
        return v

    @field_validator("webhook_retry_schedule")
    @classmethod
    def _check_schedule(cls, v: str) -> str:
        waits = [float(x) for x in v.split(",") if x.strip()]
        if any(w < 0 for w in waits):
            raise ValueError("webhook retry waits must be >= 0 seconds")
        return v

    @model_validator(mode="after")
    def _check_timing(self) -> Settings:
        # a visibility timeout below the hard limit redelivers healthy long jobs
        if self.visibility_timeout <= self.task_time_limit:
            raise ValueError(
                f"LINEUP_VISIBILITY_TIMEOUT ({self.visibility_timeout} s) must exceed "
                f"LINEUP_TASK_TIME_LIMIT ({self.task_time_limit} s), e.g. "
                f"LINEUP_VISIBILITY_TIMEOUT={self.task_time_limit + 600}"
            )
        if self.task_soft_time_limit >= self.task_time_limit:
            raise ValueError(
                f"LINEUP_TASK_SOFT_TIME_LIMIT ({self.task_soft_time_limit} s) must be below "
                f"LINEUP_TASK_TIME_LIMIT ({self.task_time_limit} s), e.g. "
                f"LINEUP_TASK_SOFT_TIME_LIMIT={max(1, self.task_time_limit - 300)}"
            )
        return self

    # ------------------------------------------------------------------ derived
    @property
    def data_dir(self) -> Path:
        """Local data directory: ``cache_dir`` or ``lineup.store.default_data_dir()``."""
        if self.cache_dir is not None:
            return Path(self.cache_dir).expanduser()
        # here, not at the top: lineup.store loads numpy and trimesh (~2 s), and every
        # process reads its settings, most without ever asking for this directory
        from lineup.store import default_data_dir

        return default_data_dir()

    @property
    def store_location(self) -> str:
        """What :func:`lineup.store.open_store` is given."""
        return self.store_url or str(self.data_dir)

    @property
    def job_memory_budget(self) -> int:
        """Bytes one job may use (:func:`jobs.budget.worker_budget`)."""
        from jobs.budget import worker_budget  # lazy: the model imports the library

        return worker_budget(self.worker_memory_bytes, self.worker_concurrency)

    @property
    def webhook_networks(self) -> list[Network]:
        return parse_networks(self.webhook_allowed_networks)

    @property
    def webhook_schedule(self) -> tuple[float, ...]:
        return tuple(float(x) for x in self.webhook_retry_schedule.split(",") if x.strip())

    @property
    def result_ttl_seconds(self) -> int:
        return int(self.result_ttl_days * 86400)

    @property
    def json_log_lines(self) -> bool:
        """Whether log lines are JSON objects (``log_format``, see its description)."""
        if self.log_format != "auto":
            return self.log_format == "json"
        if "json_logs" in self.model_fields_set:  # the deprecated switch, set explicitly
            return self.json_logs
        return not _isatty(sys.stderr)

    def api_key_map(self) -> dict[str, str]:
        """``{api_key: tenant}`` from ``api_keys`` and ``api_keys_file`` (file wins)."""
        out = parse_api_keys([p for p in self.api_keys.split(",") if p.strip()])
        if self.api_keys_file is not None and Path(self.api_keys_file).is_file():
            out.update(_read_key_file(Path(self.api_keys_file)))
        return out


def _read_key_file(path: Path) -> dict[str, str]:
    lines = [line.split("#", 1)[0].strip() for line in path.read_text().splitlines()]
    return parse_api_keys([line for line in lines if line], f"LINEUP_API_KEYS_FILE ({path})")


def _isatty(stream: object) -> bool:
    try:
        return bool(stream.isatty())  # type: ignore[attr-defined]
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process-wide settings (read once; ``get_settings.cache_clear()`` re-reads)."""
    return Settings()


def env_for_subprocess(settings: Settings) -> dict[str, str]:
    """``os.environ`` plus ``LINEUP_*`` variables that reproduce ``settings`` in a child."""
    env = dict(os.environ)
    for name, value in settings.model_dump(mode="json").items():
        var = f"LINEUP_{name.upper()}"
        if name == "json_logs":  # the child logs as the parent does (log_format below)
            env.pop(var, None)
            continue
        if name == "log_format":
            value = "json" if settings.json_log_lines else "text"
        if value is None:
            env.pop(var, None)
        elif isinstance(value, bool):
            env[var] = "true" if value else "false"
        elif isinstance(value, dict | list):
            env[var] = json.dumps(value)  # pydantic-settings parses complex fields as JSON
        else:
            env[var] = str(value)
    return env
