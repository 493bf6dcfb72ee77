"""The whole OpenAPI fuzzed with schemathesis, on a real SQLite file and on PostgreSQL: whatever
arrives (data that fits the schema and data that breaks it), no 5xx, and every answer matches
the schema, status codes and content type the API documents.

Requests carry a real participant's token on the participant routes and the admin token on the
experimenter's, so the fuzz reaches past authentication; the study's code is the real one too.
"""

from __future__ import annotations

import itertools

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from server.app import create_app
from server.settings import Settings
from tests.conftest import ADMIN_TOKEN
from tests.server.conftest import Player, create_study, protocol_content

#: Examples per operation: enough to find the edges, few enough for a short suite. PostgreSQL
#: runs the same routes; fewer examples there catch what its stricter types and limits refuse.
EXAMPLES = {"sqlite": 40, "postgresql": 20}
CHECKS = [
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
    content_type_conformance,
]


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def fuzzed(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")
    if request.param == "postgresql":
        url = request.getfixturevalue("postgres").new_database()
    else:
        url = f"sqlite:///{folder / 'fuzz.sqlite'}"
    app = create_app(Settings(database_url=url, admin_token=ADMIN_TOKEN))
    with TestClient(app) as client:
        code = create_study(client, protocol_content(folder / "protocol"))
        player = Player(client, code)
        player.to_play()
        player.start()
    return app, code, player.token, EXAMPLES[request.param]


def operations(app):
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    return [result.ok() for result in schema.get_all_operations()]


@pytest.mark.slow
def test_no_input_breaks_the_api(fuzzed):
    app, code, token, examples = fuzzed
    ops = operations(app)
    assert len(ops) >= 15
    for op, mode in itertools.product(ops, GenerationMode):
        admin = op.path.startswith("/api/admin")
        auth = {"Authorization": f"Bearer {ADMIN_TOKEN if admin else token}"}

        @given(case=op.as_strategy(mode), real_code=st.booleans())
        @settings(max_examples=examples, deadline=None, suppress_health_check=list(HealthCheck))
        def fuzz(case, real_code):
            if real_code and "code" in (case.path_parameters or {}):
                case.path_parameters["code"] = code  # a study that exists
            case.headers = {**(case.headers or {}), **auth}  # noqa: B023 (run at once)
            case.call_and_validate(checks=CHECKS)

        try:
            fuzz()
        except Unsatisfiable:
            assert mode is GenerationMode.NEGATIVE  # nothing of it to break (no parameters)
