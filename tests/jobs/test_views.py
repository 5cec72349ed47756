"""jobs.views: what ``GET /v1/jobs/{id}`` shows of a record's result."""

from __future__ import annotations

from jobs.store import JobRecord
from jobs.store.models import JobStatus
from jobs.views import job_public


def _succeeded(result: dict) -> JobRecord:
    return JobRecord(tenant="t", kind="lineup", status=JobStatus.succeeded,
                     result={"glb": "results/j/lineup.glb", **result})


def test_route_info_is_a_typed_field_and_stays_in_extra() -> None:
    info = {"route": "fast", "error_estimate": 3e-5, "degree": 120, "filter": "rational",
            "error_estimate_abs": 0.01}  # a library-only key: dropped from the model
    pub = job_public(_succeeded({"route_info": info}))
    assert pub.result is not None
    assert pub.result.route_info is not None
    assert pub.result.route_info.route == "fast"
    assert pub.result.route_info.degree == 120
    assert "error_estimate_abs" not in pub.result.route_info.model_dump()
    # the untyped copies the 0.2 clients read
    assert pub.result.extra["route_info"] == info == pub.result.extra["route"]


def test_a_record_written_before_the_rename_shows_its_route() -> None:
    pub = job_public(_succeeded({"route": {"route": "exact", "error_estimate": 0.0}}))
    assert pub.result is not None and pub.result.route_info is not None
    assert pub.result.route_info.route == "exact"


def test_an_unreadable_route_is_left_out_not_an_error() -> None:
    # an older worker's info without the route: the job still shows (never a 500)
    pub = job_public(_succeeded({"route_info": {"degree": 3}}))
    assert pub.result is not None and pub.result.route_info is None
    assert pub.result.extra["route_info"] == {"degree": 3}


def test_jobs_without_a_route_have_none() -> None:
    pub = job_public(_succeeded({"members": {"a": "results/j/a.glb"}}))
    assert pub.result is not None and pub.result.route_info is None
