"""Drive every operation of the OpenAPI schema with generated valid and invalid inputs: no 5xx.

A bounded run (``max_examples`` per operation and generation mode) against the real server on a
free port with the tiny test model loaded, so generated requests that happen to be valid reach
the network. The schema is the app's own ``app.openapi()``, the same document /openapi.json serves.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import content_type_conformance, status_code_conformance

from fsnet.services.infer.app import create_app
from fsnet.services.infer.service import InferenceService
from fsnet.services.infer.settings import InferSettings
from tests.services.test_infer_support import infer_settings, running_server
from tests.shared.test_inference_support import write_checkpoint

schema = schemathesis.openapi.from_dict(create_app(InferenceService(InferSettings(runs_dir=Path("/nonexistent")))
                                                   ).openapi())


@pytest.fixture(scope="module")
def server_url(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("schemathesis")
    write_checkpoint(tmp / "runs" / "r", 1, seed=0)
    with running_server(infer_settings(tmp, max_body_mb=2)) as server:
        yield server.url


@schema.parametrize()
@settings(max_examples=50, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_input_gives_a_server_error(case, server_url):
    case.call_and_validate(base_url=server_url,
                           checks=[not_a_server_error, status_code_conformance, content_type_conformance])
