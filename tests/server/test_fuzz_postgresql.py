"""The whole OpenAPI fuzzed on PostgreSQL (tests/server/fuzzing.py)."""

from __future__ import annotations

import pytest

from tests.server.fuzzing import EXAMPLES, fuzzed_study, no_input_breaks_the_api


@pytest.mark.slow
def test_no_input_breaks_the_api_on_postgresql(postgres, tmp_path):
    app, code, token = fuzzed_study(postgres.new_database(), tmp_path)
    no_input_breaks_the_api(app, code, token, EXAMPLES["postgresql"])
