"""The whole OpenAPI fuzzed with schemathesis: whatever arrives (data that fits the schema and
data that breaks it), no 5xx, and every answer matches the schema, status codes and content type
the API documents. ``test_fuzz_sqlite`` runs it on a real SQLite file, ``test_fuzz_postgresql``
on PostgreSQL: two files, so that ``make test``'s processes (``--dist loadfile``) run them side
by side; together they were the suite's longest file (107 s and 65 s).

Requests carry a real participant's token on the participant routes and the admin token on the
experimenter's, so the fuzz reaches past authentication; the study's code is the real one too.
"""

from __future__ import annotations

import itertools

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
EXAMPLES = {"sqlite": 20, "postgresql": 10}
#: How long a request may take: the fuzz asks for no 5xx, not for speed; a report or an export
#: (made in a child process) took over schemathesis' default 10 s on a machine at load 12.
ANSWER_SECONDS = 120
CHECKS = [
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
    content_type_conformance,
]


#: Requests the generated examples rarely hit, each of which was a 500 once (issue 11): numbers
#: past any protocol's (a round of 2**63 overflowed SQLite), a non-ASCII admin token
#: (compare_digest raised), NUL characters (PostgreSQL's text refuses them).
EXPLICIT = [  # (method, path, who: participant / admin / header, path parameters, body)
    ("POST", "/api/game/moves", "participant", {},
     {"block": 0, "round": 2**63, "turn": 1, "action": "left"}),
    ("POST", "/api/game/moves", "participant", {},
     {"block": 2**63, "round": 1, "turn": 1, "action": "left"}),
    ("POST", "/api/participant/survey", "participant", {}, {"block": 2**63, "responses": {}}),
    ("GET", "/api/admin/studies", "Bearer é", {}, None),  # sent as Latin-1
    ("GET", "/api/participant", "Bearer é", {}, None),
    ("GET", "/api/admin/studies/{code}/monitor", "admin", {"code": "x\x00"}, None),
    ("GET", "/api/studies/{code}", "participant", {"code": "x\x00"}, None),
    ("DELETE", "/api/admin/studies/{code}/participants/{participant_id}", "admin",
     {"participant_id": "p\x00"}, None),
    ("DELETE", "/api/admin/studies/{code}/participants/{participant_id}", "admin",
     {"participant_id": "pnone"}, {"reason": "a\x00b"}),
    ("POST", "/api/admin/studies", "admin", {}, {"protocol": {"name": "x\x00"}}),
    ("GET", "/api/robot/sessions/{session_id}", "participant", {"session_id": 2**63}, None),
    ("GET", "/api/robot/sessions/{session_id}", "participant", {"session_id": 2**31}, None),
]  # fmt: skip


def fuzzed_study(url: str, folder):
    """(app, study code, a playing participant's token) on the database at ``url``."""
    app = create_app(Settings(database_url=url, admin_token=ADMIN_TOKEN))
    with TestClient(app) as client:
        code = create_study(client, protocol_content(folder / "protocol"))
        player = Player(client, code)
        player.to_play()
        player.start()
    return app, code, player.token


def operations(app):
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    return [result.ok() for result in schema.get_all_operations()]


def no_input_breaks_the_api(app, code: str, token: str, examples: int) -> None:
    """Fuzz every operation ``examples`` times per generation mode, then send :data:`EXPLICIT`."""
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
            case.call_and_validate(checks=CHECKS, timeout=ANSWER_SECONDS)

        try:
            fuzz()
        except Unsatisfiable:
            assert mode is GenerationMode.NEGATIVE  # nothing of it to break (no parameters)

    by_route = {(op.method.upper(), op.path): op for op in ops}
    for method, path, who, parameters, body in EXPLICIT:
        known = {"participant": token, "admin": ADMIN_TOKEN}.get(who)
        authorization = f"Bearer {known}" if known else who
        case = by_route[method, path].Case(
            path_parameters={"code": code, **parameters} if "{code}" in path else parameters,
            headers={"Authorization": authorization},
            **({} if body is None else {"body": body, "media_type": "application/json"}),
        )
        case.call_and_validate(checks=CHECKS, timeout=ANSWER_SECONDS)
