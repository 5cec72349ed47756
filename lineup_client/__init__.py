"""A small Python client of the Lineup web service (``httpx`` only).

For PLM integrations and scripts::

    from lineup_client import LineupClient

    with LineupClient("http://127.0.0.1:8000", api_key="...") as lc:
        style = lc.upload_mesh("my_style_car.obj")
        job = lc.create_lineup(style["id"])              # the built-in prototype family
        job = lc.wait(job, progress=True)                # tqdm bar when tqdm is installed
        lc.download_result(job, "lineup.glb")

Errors of the service (every 4xx/5xx is RFC 9457 ``application/problem+json``) raise
:class:`LineupAPIError` carrying the problem details; a job that ends ``failed`` makes
:meth:`LineupClient.wait` raise :class:`JobFailedError` with the job's problem.
"""

from .client import JobFailedError, LineupAPIError, LineupClient

__all__ = ["JobFailedError", "LineupAPIError", "LineupClient"]
