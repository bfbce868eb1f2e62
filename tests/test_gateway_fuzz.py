"""API fuzzing: schemathesis generates requests from the checked-in OpenAPI document (which
test_gateway checks equals the served one) and sends them to the running gateway on
127.0.0.1, with an operator and with a drifter token: no 5xx, no crash. Bounded: a few
examples per operation (well under 20 s in all)."""

from __future__ import annotations

from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error

from fleet_support import Gateway

schema = schemathesis.openapi.from_path(Path(__file__).parents[1] / "docs" / "openapi.json")


@pytest.fixture(scope="module")
def gw(tmp_path_factory):
    from hardware.gateway.app import Limits

    g = Gateway("sqlite", tmp_path_factory.mktemp("gw-fuzz"), limits=Limits(rate=1000.0, burst=1000))
    g.add("fsn-01")
    yield g
    g.stop()


OPERATIONS = [r.ok() for r in schema.get_all_operations()]


# One test per operation, by label, rather than ``@schema.parametrize()``: that gives all its
# items one node id, which pytest-xdist (make test) collapses into a single test, so only the
# first operation would be fuzzed.
@pytest.mark.parametrize("operation", OPERATIONS, ids=[op.label for op in OPERATIONS])
def test_no_server_errors(operation, gw):
    @given(case=operation.as_strategy())
    @settings(max_examples=6, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
    def fuzz(case):
        drifter = case.path.startswith("/v1/drifters") or (case.path.startswith("/v1/blobs") and case.method == "GET")
        token = gw.tokens["fsn-01"] if drifter else gw.operator
        response = case.call(base_url=gw.url, headers={"Authorization": f"Bearer {token}"}, timeout=10)
        case.validate_response(response, checks=[not_a_server_error])
        assert response.status_code < 500

    fuzz()
