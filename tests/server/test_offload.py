"""Jobs in a child process (server.offload): streamed back whole, cut off when they fail, killed
when the client goes away, and run below the server's priority."""

from __future__ import annotations

import os
import time

import pytest

from server.offload import NICENESS, JobFailed, Jobs
from tests.conftest import run_on_own_loop as run


def write_lines(out, count: int) -> None:
    for i in range(count):
        out.write(f"line {i}\n".encode())


def fail_halfway(out) -> None:
    out.write(b"some rows\n")
    out.flush()
    raise RuntimeError("the database went away")


def report_and_wait(out) -> None:
    out.write(f"{os.getpid()} {os.nice(0)}\n".encode())
    out.flush()
    time.sleep(60)


async def collect(stream) -> bytes:
    return b"".join([chunk async for chunk in stream])


def test_a_job_is_streamed_back_whole():
    data = run(collect(Jobs().stream(write_lines, 50_000)))
    lines = data.decode().splitlines()
    assert len(lines) == 50_000 and lines[-1] == "line 49999"


def test_a_failing_job_cuts_the_answer_off():
    seen = []

    async def read():
        async for chunk in Jobs().stream(fail_halfway):
            seen.append(chunk)

    with pytest.raises(JobFailed, match="fail_halfway"):
        run(read())
    assert b"".join(seen) == b"some rows\n"


def test_a_job_runs_niced_and_dies_with_its_client():
    async def read_one():
        stream = Jobs().stream(report_and_wait)
        first = await anext(stream)
        await stream.aclose()  # the client went away
        return first

    pid, niceness = (int(v) for v in run(read_one()).split())
    assert niceness == min(os.nice(0) + NICENESS, 19)  # 19 is as low as it goes
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
