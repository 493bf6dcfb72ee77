"""The whole OpenAPI fuzzed on a real SQLite file (tests/server/fuzzing.py)."""

from __future__ import annotations

import pytest

from tests.server.fuzzing import EXAMPLES, fuzzed_study, no_input_breaks_the_api


@pytest.mark.slow
def test_no_input_breaks_the_api_on_sqlite(tmp_path):
    app, code, token = fuzzed_study(f"sqlite:///{tmp_path / 'fuzz.sqlite'}", tmp_path)
    no_input_breaks_the_api(app, code, token, EXAMPLES["sqlite"])
