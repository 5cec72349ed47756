"""Python client of the Lineup web service (depends on ``httpx`` only).

For PLM integrations and scripts::

    from lineup_client import LineupClient

    with LineupClient("http://127.0.0.1:8000", api_key="...") as lc:
        style = lc.upload_mesh("my_style_car.obj")
        job = lc.create_lineup(style["id"])              # the built-in prototype family
        job = lc.wait(job, progress=True)                # live events; tqdm bar if installed
        lc.download_result(job, "lineup.glb")

Instead of ``api_key=``, ``token_provider=`` takes a callable giving OAuth2 access tokens
(asked before every request); :class:`ClientCredentials` is one for the
client-credentials grant, with a cache.

:class:`AsyncLineupClient` has the same methods, awaited. Connection failures, 429 and
503 are retried with backoff (``Retry-After`` honoured; :class:`RetryPolicy`); job
``POST`` s carry an ``Idempotency-Key`` so a retry never makes a second job.
:meth:`LineupClient.wait` follows ``GET /v1/jobs/{id}/events`` (Server-Sent Events) and
polls when the stream is unavailable. :func:`verify_webhook` checks the Standard
Webhooks signature of a webhook request for receivers.

Errors of the service (every 4xx/5xx is RFC 9457 ``application/problem+json``) raise
:class:`LineupAPIError` carrying the problem details; a job that ends ``failed`` makes
``wait()`` raise :class:`JobFailedError` with the job's problem.
"""

from .aio import AsyncLineupClient
from .auth import ClientCredentials, TokenRequestError
from .client import LineupClient
from .errors import JobFailedError, LineupAPIError, WebhookVerificationError
from .retry import RetryPolicy
from .types import Delivery, Job, JobEvent, Mesh, PrototypeSet, Webhook
from .waiting import EventStreamUnavailableError
from .webhooks import verify_webhook

__version__ = "0.2.0"

__all__ = [
    "AsyncLineupClient", "ClientCredentials", "Delivery", "EventStreamUnavailableError", "Job",
    "JobEvent", "JobFailedError", "LineupAPIError", "LineupClient", "Mesh", "PrototypeSet",
    "RetryPolicy", "TokenRequestError", "Webhook", "WebhookVerificationError", "verify_webhook",
]
