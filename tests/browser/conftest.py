"""A real server (``corridor serve`` under uvicorn) and Debian's Chromium through Playwright."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from playwright.sync_api import Locator, Page, expect

from tests.conftest import ADMIN_TOKEN, new_person, write_protocol

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture(scope="session")
def browser_type_launch_args():
    return {"executable_path": CHROMIUM, "args": CHROMIUM_ARGS}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``env``: more of the server's settings (``CORRIDOR_...``)."""

    def __init__(self, folder: Path, protocol: Path, env: dict[str, str] | None = None):
        self.port = free_port()
        self.db = folder / "study.sqlite"
        self.base = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "CORRIDOR_ADMIN_TOKEN": ADMIN_TOKEN, **(env or {})}
        self.log = open(folder / "server.log", "w")  # noqa: SIM115 - closed in stop()
        self.process = subprocess.Popen(
            [
                *(str(Path(sys.executable).parent / "corridor"), "serve", "--port", str(self.port)),
                *("--db", f"sqlite:///{self.db}", "--protocol", str(protocol)),
            ],
            cwd=folder,
            env=env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        # An export runs in a niced child process: beside other tests on every core it takes
        # longer than httpx's default 5 s (the experimenter's browser would wait too).
        self.admin = httpx.Client(
            base_url=self.base, headers={"Authorization": f"Bearer {ADMIN_TOKEN}"}, timeout=60
        )
        deadline = time.monotonic() + 30
        while True:
            try:
                self.study = self.admin.get("/api/admin/studies").json()[-1]["code"]
                break
            except (httpx.HTTPError, IndexError, KeyError):
                if self.process.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError((folder / "server.log").read_text()) from None
                time.sleep(0.2)

    def stop(self):
        self.admin.close()
        self.process.terminate()
        self.process.wait(10)
        self.log.close()


def start_server(folder: Path, env: dict[str, str] | None = None, **sections) -> Server:
    folder.mkdir(parents=True, exist_ok=True)
    return Server(folder, write_protocol(folder, "browser", **sections), env)


@pytest.fixture
def short_server(tmp_path):
    server = start_server(
        tmp_path / "server",
        blocks={"rounds": 4},
        practice={"rounds": 2},
        timing={"turn_seconds": 5.0, "outcome_seconds": 0.6},
        completion={"code": "CORRIDOR-OK"},
    )
    yield server
    server.stop()


def person_query() -> str:
    """A new person's recruitment and session ids, as the platform puts them in the link."""
    return "".join(f"&{k}={v}" for k, v in new_person().items())


def enter_study(
    page: Page, base: str, study: str, age: str, gender: str, query: str | None = None
) -> None:
    """Consent, demographics and instructions: what comes before the first block. ``query``:
    the link's parameters after the study (default: a new person's ids)."""
    page.goto(f"{base}/?study={study}{person_query() if query is None else query}")
    page.click("[data-test=agree]")
    page.fill("input[name=age]", age)
    page.select_option("select[name=gender]", gender)
    page.keyboard.press("Enter")
    expect(page.locator("h2")).to_have_text("How to play")
    page.keyboard.press("Enter")


KEYS = ["ArrowLeft", "ArrowUp", "ArrowRight"]


def play_block(
    page: Page,
    shots: Shots | None = None,
    *,
    time_out: str | None = None,
    shot: str | None = None,
    outcome_shot: str | None = None,
):
    """Answers the start prompt, then presses a key for each open turn until the block ends.

    ``time_out``: the "block/round/turn" left without input.
    """
    game = page.locator("#game")
    expect(page.locator("[data-test=overlay-button]")).to_be_visible()
    page.keyboard.press("Enter")
    done, k = set(), 0
    while True:
        page.wait_for_function(
            """() => {
                const g = document.querySelector('#game');
                return g.hidden || g.querySelector('[data-overlay]').hidden === false ||
                       (g.dataset.status === 'turn' && g.dataset.waiting === 'false');
            }""",
            timeout=15000,
        )
        if game.is_hidden() or page.locator("[data-overlay]").is_visible():
            return
        turn = game.get_attribute("data-turn")
        if turn in done:
            page.wait_for_timeout(200)
            continue
        done.add(turn)
        if turn == time_out:
            expect(game).not_to_have_attribute("data-turn", turn, timeout=8000)
            expect(page.locator("[data-field=note]")).to_have_text(
                "Time was up: you moved straight."
            )
            continue
        if shot and turn.endswith("/2/3"):
            shots.take(page, shot)
        outcome = outcome_shot and turn.endswith("/1/5")
        if outcome:
            _note_outcome_shown(page)
        page.keyboard.press(KEYS[k % 3])
        k += 1
        if outcome:
            # Shown for the protocol's 0.6 s, which a busy machine can let pass before a
            # first look: the page notes it, and the picture is taken if still in time.
            page.wait_for_function("() => window.outcomeShown === true", timeout=5000)
            if game.get_attribute("data-status") == "outcome":
                shots.take(page, outcome_shot)


def _note_outcome_shown(page: Page) -> None:
    """From now on, ``window.outcomeShown`` becomes true once the game shows a round's outcome."""
    page.evaluate(
        """() => {
            const game = document.querySelector('#game');
            window.outcomeShown = false;
            new MutationObserver((_, observer) => {
                if (game.dataset.status === 'outcome') {
                    window.outcomeShown = true;
                    observer.disconnect();
                }
            }).observe(game, {attributes: true, attributeFilter: ['data-status']});
        }"""
    )


class Shots:
    """Screenshots to look at: in the test's folder, and also in ``--screenshots`` if given."""

    def __init__(self, folder: Path, extra: str | None):
        self.folder, self.extra = folder, Path(extra) if extra else None

    def take(self, target: Page | Locator, name: str, full_page: bool = True) -> Path:
        """A page (whole, or ``full_page=False``: what the window shows) or one element."""
        path = self.folder / f"{name}.png"
        if isinstance(target, Page):
            target.screenshot(path=path, full_page=full_page)
        else:
            target.screenshot(path=path)
        if self.extra:
            self.extra.mkdir(parents=True, exist_ok=True)
            shutil.copy(path, self.extra / path.name)
        return path


@pytest.fixture
def shots(tmp_path, request):
    return Shots(tmp_path, request.config.getoption("--screenshots"))


#: axe-core from npm (package.json at the repo root; `make browser` runs `npm ci`).
AXE = Path(__file__).resolve().parents[2] / "node_modules" / "axe-core" / "axe.min.js"
#: The rules of WCAG 2.0 and 2.1, levels A and AA.
WCAG_AA = ["wcag2a", "wcag2aa", "wcag21a", "wcag21aa"]


def assert_accessible(page: Page, where: str) -> None:
    """axe-core's WCAG 2.1 AA rules find nothing on the page as it is now (``where`` names it
    in the failure). Fails, never skips, when axe-core is not installed."""
    if not AXE.is_file():
        pytest.fail(f"axe-core is missing ({AXE}): run `make browser` (npm ci) first")
    if not page.evaluate("() => typeof window.axe === 'object'"):
        # Through the debugging protocol, which the page's Content-Security-Policy (script-src
        # 'self') does not govern; a <script> tag would be refused.
        page.evaluate(AXE.read_text() + "\n;undefined")
    result = page.evaluate(
        "tags => axe.run(document, {runOnly: {type: 'tag', values: tags},"
        " resultTypes: ['violations']})",
        WCAG_AA,
    )
    problems = [
        f"{v['id']} ({v['impact']}): {v['help']}\n"
        + "\n".join(f"    {n['target']}: {n['failureSummary']}" for n in v["nodes"][:5])
        for v in result["violations"]
    ]
    assert not problems, f"{where}: axe-core finds WCAG 2.1 AA violations:\n" + "\n".join(problems)
