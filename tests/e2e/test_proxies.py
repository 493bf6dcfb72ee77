"""Whose address a served study counts: X-Forwarded-For only from the proxies named, none by
default (uvicorn by itself believes the header from 127.0.0.1)."""

from __future__ import annotations

import httpx
import pytest

from bots.local import LocalServer
from tests.conftest import consent

LIMIT = 10
ARRIVALS = 40


def arrivals(server: LocalServer) -> list[int]:
    """Enrolment answers to 40 requests from loopback, each claiming another address."""
    with httpx.Client(base_url=server.base_url, timeout=30) as client:
        return [
            client.post(
                f"/api/studies/{server.study}/participants",
                json=consent(),
                headers={"X-Forwarded-For": f"198.51.100.{k}"},
            ).status_code
            for k in range(ARRIVALS)
        ]


@pytest.mark.slow
@pytest.mark.parametrize(("proxies", "accepted"), [(None, LIMIT), ("127.0.0.1", ARRIVALS)])
def test_forwarded_addresses_count_only_from_trusted_proxies(
    tmp_path, monkeypatch, proxies, accepted
):
    monkeypatch.setenv("CORRIDOR_ENROL_RATE_LIMIT", str(LIMIT))
    if proxies is None:
        monkeypatch.delenv("CORRIDOR_TRUSTED_PROXIES", raising=False)
    else:
        monkeypatch.setenv("CORRIDOR_TRUSTED_PROXIES", proxies)
    with LocalServer(tmp_path, {"name": "proxies", "practice": {"rounds": 0}}) as server:
        statuses = arrivals(server)
    assert statuses.count(201) == accepted, statuses
    assert set(statuses) <= {201, 429}
