"""Several uvicorn workers on PostgreSQL share nothing in-process: arrivals that come all at once,
spread over the workers, still use the six block orders equally; the admin token is the same
in every worker (the rate limit's sharing across workers is in tests/server/test_security.py)."""

from __future__ import annotations

from collections import Counter
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from tests.conftest import consent, write_protocol
from tests.e2e.test_faults import ADMIN, Server

ORDERS = 6
EACH = 4  # participants per block order


@pytest.fixture(scope="module")
def workers(postgres, tmp_path_factory):
    folder = tmp_path_factory.mktemp("scaleout")
    protocol = write_protocol(folder / "protocol", "scaleout", blocks={"rounds": 3})
    server = Server(folder, postgres.new_database(), protocol, workers=3)
    server.start()
    yield server
    server.stop()


@pytest.mark.slow
def test_block_orders_stay_balanced_under_concurrent_arrivals(workers):
    code = workers.study()

    def arrive(_):
        with httpx.Client(base_url=workers.base_url, timeout=60) as client:
            r = client.post(f"/api/studies/{code}/participants", json=consent())
            assert r.status_code == 201, r.text
            return r.json()["state"]["participant_id"]

    with ThreadPoolExecutor(ORDERS * EACH) as pool:
        ids = list(pool.map(arrive, range(ORDERS * EACH)))
    assert len(set(ids)) == ORDERS * EACH
    monitor = httpx.get(f"{workers.base_url}/api/admin/studies/{code}/monitor", headers=ADMIN)
    people = monitor.json()["participants"]
    orders = Counter(tuple(p["block_order"]) for p in people)
    assert len(orders) == ORDERS and set(orders.values()) == {EACH}, orders
    assert sorted(p["arrival_index"] for p in people) == list(range(1, ORDERS * EACH + 1))


@pytest.mark.slow
def test_every_worker_accepts_the_same_admin_token(workers):
    with httpx.Client(base_url=workers.base_url) as client:
        # New connections are spread over the workers by the kernel; ask often enough.
        statuses = {
            httpx.get(f"{workers.base_url}/api/admin/studies", headers=ADMIN).status_code
            for _ in range(30)
        }
        assert statuses == {200}
        assert client.get("/api/admin/studies").status_code == 401
