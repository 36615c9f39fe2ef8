"""Property-based tests of the live API (PostgreSQL, Redis, a worker) against its own
OpenAPI schema with schemathesis: whatever the generated request, no 5xx, and every
response conforms to the schema's status codes, content types and bodies.

The schema is the application's own (create_app().openapi()), loaded at import so that
schemathesis parametrizes one test per operation; the requests go to the running stack.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)
from support.stack import Stack

from backend.app import create_app
from backend.settings import Settings

pytestmark = pytest.mark.integration

# A zip body is bytes on the wire, as application/octet-stream is.
schemathesis.serializer.alias("application/zip", "application/octet-stream")

_home = Path(tempfile.mkdtemp(prefix="flapscope-openapi-"))
atexit.register(shutil.rmtree, _home, True)
schema = schemathesis.openapi.from_dict(
    create_app(Settings(home=_home, _env_file=None), sender=lambda _m: None).openapi()  # type: ignore[call-arg]
)
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


@schema.parametrize()
@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_request_makes_the_api_fail(case: schemathesis.Case, pg_stack: Stack) -> None:
    case.call_and_validate(base_url=pg_stack.base_url, headers=pg_stack.auth, checks=CHECKS)


@schema.parametrize()
@settings(max_examples=5, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_request_without_a_token_makes_the_api_fail(case: schemathesis.Case, pg_stack: Stack) -> None:
    case.call_and_validate(base_url=pg_stack.base_url, checks=CHECKS)
