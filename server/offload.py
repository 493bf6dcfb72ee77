"""Long reads in a child process, streamed back: exports (and the like) never hold up a move.

A move is served on the event loop and needs the GIL for a few milliseconds. An export of a
300-participant study formats some 450,000 turns: in a thread of the server it would hold the
GIL in 5 ms slices for seconds, and every move in between would wait for it. So the job runs
in a child process, niced below the server, and writes to a socket the route streams from.

The children come from a fork server (``multiprocessing``'s "forkserver"), started on first use
with the job modules imported once: a child costs a fork, not a Python start-up, and inherits
none of the server's threads, locks or database connections. Jobs open their own (read-only)
connections.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import socket
from collections.abc import AsyncIterator, Callable

from starlette.concurrency import run_in_threadpool

#: The jobs' priority below the server's own (``nice`` adds this much; the default of
#: ``Settings.job_niceness``).
NICENESS = 10
CHUNK = 64 * 1024

_context = multiprocessing.get_context("forkserver")
# The jobs' modules, the analysis the report job renders with (a second to import), and the
# monitor the report and the archive count the funnel with (through the opponents, numba: 0.3 s
# of each such job when it was imported in the child).
_context.set_forkserver_preload(
    [
        "server.offload",
        "server.services.export",
        "server.services.report",
        "server.services.admin",
        "analysis.report",
    ]
)


class JobFailed(Exception):
    """The job's process ended with an error; what it had sent is incomplete."""


def _run(job: Callable[..., None], args: tuple, connection: socket.socket, niceness: int) -> None:
    os.nice(niceness)
    with connection, connection.makefile("wb", buffering=CHUNK) as out:
        job(out, *args)


class Jobs:
    """The app's child-process jobs: at most ``concurrent`` at once, the others wait, each
    ``niceness`` below the server."""

    def __init__(self, concurrent: int = 2, niceness: int = NICENESS):
        self.concurrent, self.niceness = concurrent, niceness
        self._slots: asyncio.Semaphore | None = None  # made on the app's own event loop

    async def stream(self, job: Callable[..., None], *args) -> AsyncIterator[bytes]:
        """Run ``job(out, *args)`` in a child process and yield what it writes to ``out``.

        ``job`` must be a module-level function and ``args`` picklable. A job that fails
        raises :class:`JobFailed` after its output (so a streamed answer is cut off, not
        completed); a client that goes away kills the job.
        """
        if self._slots is None:
            self._slots = asyncio.Semaphore(self.concurrent)
        async with self._slots:
            ours, theirs = socket.socketpair()
            process = _context.Process(
                target=_run, args=(job, args, theirs, self.niceness), daemon=True
            )
            try:
                await run_in_threadpool(process.start)
            finally:
                theirs.close()
            reader, writer = await asyncio.open_connection(sock=ours)
            try:
                while chunk := await reader.read(CHUNK):
                    yield chunk
                await run_in_threadpool(process.join)
                if process.exitcode != 0:
                    raise JobFailed(f"{job.__name__} ended with exit code {process.exitcode}")
            finally:
                writer.close()
                if process.is_alive():
                    process.kill()
                    await run_in_threadpool(process.join)
