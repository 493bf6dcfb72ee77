"""Faults put in on purpose, for the tests that kill servers (``tests/e2e/test_faults.py``).

:class:`CrashAfterMoves` is installed only when ``Settings.test_crash_after_moves`` is set
(``CORRIDOR_TEST_CRASH_AFTER_MOVES``); no route knows of it.
"""

from __future__ import annotations

import json
import os
import signal
import sys


class CrashAfterMoves:
    """An ASGI middleware: the ``n``-th move answered 200 is committed and its answer lost —
    the process group is killed (SIGKILL) just before the answer would go out. Says which move
    on stderr first (``crash-after-commit <participant> <block> <round> <turn> <action>``),
    for the test to check."""

    def __init__(self, app, n: int):
        self.app, self.n, self.answered = app, n, 0

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["path"] != "/api/game/moves":
            return await self.app(scope, receive, send)
        sent, start, answer = [], [], []

        async def receiving():
            message = await receive()
            sent.append(message.get("body", b""))
            return message

        async def sending(message):
            if message["type"] == "http.response.start":
                start.append(message)  # held back: nothing goes out before the crash
                return
            if start[0]["status"] == 200:
                answer.append(message.get("body", b""))
                if not message.get("more_body"):
                    self.answered += 1
                    if self.answered == self.n:
                        _crash(b"".join(sent), b"".join(answer))
            if start[-1] is not None:
                await send(start[-1])
                start.append(None)
            await send(message)

        await self.app(scope, receiving, sending)


def _crash(body: bytes, answer: bytes) -> None:
    move, result = json.loads(body), json.loads(answer)
    key = f"{move['block']} {move['round']} {move['turn']} {move['action']}"
    participant = result["state"]["participant_id"]
    print(f"crash-after-commit {participant} {key}", file=sys.stderr, flush=True)
    os.killpg(os.getpgrp(), signal.SIGKILL)
