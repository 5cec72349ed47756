"""Property-based conformance of the app to the *committed* OpenAPI document.

schemathesis generates requests from ``openapi/openapi.json`` (not from the running
app, so a drift between code and document shows up here too) and sends them to the
ASGI app in-process. Every response must: not be a 5xx; have a status code, content
type, headers and body that the document declares for that operation. Bounded to a
few examples per operation so the whole run stays well under a minute.

The app under test has its own Redis namespace and no worker, so the jobs the
generated requests create are never run (and are deleted at the end).
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from service.main import create_app
from tests.queue_fixtures import make_settings
from tests.service.helpers import A

SPEC = Path(__file__).resolve().parents[2] / "openapi" / "openapi.json"
CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
]

pytestmark = pytest.mark.integration

# the app and its document are bound at import: schemathesis' pytest integration
# parametrizes the test at collection time (one test per operation); making the app
# contacts no Redis (its lifespan would, and the requests do), so collecting this module
# needs none
_settings = make_settings(Path(tempfile.mkdtemp(prefix="lineup-st-")), api=True,
                          register_builtin=False)
_app = create_app(_settings)
schema = schemathesis.openapi.from_path(str(SPEC))
schema.app = _app  # requests go to the ASGI app in-process, no server


@pytest.fixture(scope="module", autouse=True)
def _cleanup(redis_up: None) -> Iterator[None]:
    yield
    _app.state.ctx.jobs.purge_namespace()
    shutil.rmtree(_settings.cache_dir, ignore_errors=True)


@schema.parametrize()
@settings(max_examples=6, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@pytest.mark.slow
def test_api_conforms_to_committed_spec(case: schemathesis.Case) -> None:
    case.call_and_validate(headers=A, checks=CHECKS)
