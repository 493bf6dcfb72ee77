"""Simulated participants over real HTTP: each goes through the whole protocol (consent,
demographics, instructions, practice, blocks, surveys, debrief) with the JSON API the browser
uses, and keeps its own record of what it did, to be checked against the server's export.

The experimenter's API (admin token) is used only to find the study, to tell the matched Non-TE
policy which artefact each block plays, and to export.
"""

from __future__ import annotations

import asyncio
import json
import multiprocessing
import os
import re
import secrets
import time
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from urllib.parse import parse_qs, urlsplit

import aiohttp
import numpy as np

from agents.participants import POLICIES, Policy, Turn, survey_answers


class SimulationError(Exception):
    """The simulation cannot start or go on (unreachable server, unknown study, ...)."""


@dataclass
class TurnRecord:
    action: str | None  # what the participant sent and the server accepted; None: timed out
    late: bool = False  # the participant sent it after the deadline (the server moved straight)
    reaction_ms: float | None = None


@dataclass
class RoundRecord:
    block: int
    index: int
    objective: str
    turns: dict[int, TurnRecord] = field(default_factory=dict)
    success: bool | None = None  # as the server reported it, when the participant saw it


@dataclass
class ParticipantRecord:
    index: int
    participant_id: str | None = None
    finished: bool = False
    rounds: dict[tuple[int, int], RoundRecord] = field(default_factory=dict)
    surveys: dict[int, dict[str, int]] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)

    @property
    def timeouts(self) -> int:
        return sum(t.action is None for r in self.rounds.values() for t in r.turns.values())


@dataclass
class Tally:
    """Running counts for the progress display and the summary; turn latencies in seconds."""

    participants: int = 0
    finished: int = 0
    rounds: int = 0
    turns: int = 0
    timeouts: int = 0
    #: Moves sent in time (not a planned timeout) that the server refused as timed out.
    refused_late: int = 0
    errors: int = 0
    requests: int = 0
    latencies: list[float] = field(default_factory=list)
    #: When each move of ``latencies`` was sent (``time.perf_counter``).
    sent_at: list[float] = field(default_factory=list)
    #: The server's own time for each move (its Server-Timing header), in seconds.
    server_latencies: list[float] = field(default_factory=list)
    started: float = field(default_factory=time.perf_counter)
    #: CPU seconds the simulation itself used (all its processes), to tell whether the bots
    #: held the server back.
    client_cpu_seconds: float = 0.0

    COUNTS = ("participants", "finished", "rounds", "turns", "timeouts", "refused_late")
    COUNTS += ("errors", "requests")

    def add(self, other: Tally) -> None:
        """Count ``other`` (another process's tally) in."""
        for name in self.COUNTS:
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.latencies += other.latencies
        self.sent_at += other.sent_at
        self.server_latencies += other.server_latencies
        self.client_cpu_seconds += other.client_cpu_seconds

    def note_server_time(self, header: str | None) -> None:
        match = re.search(r"\bdur=([0-9.]+)", header or "")
        if match:
            self.server_latencies.append(float(match.group(1)) / 1000)

    def summary(self) -> dict:
        wall = time.perf_counter() - self.started
        q = _percentiles_ms(self.latencies)
        server = _percentiles_ms(self.server_latencies)
        return {
            "participants": self.participants,
            "finished": self.finished,
            "rounds": self.rounds,
            "turns": self.turns,
            "timeouts": self.timeouts,
            "refused_late": self.refused_late,
            "errors": self.errors,
            "requests": self.requests,
            "wall_seconds": wall,
            "turns_per_second": self.turns / wall if wall else 0.0,
            "requests_per_second": self.requests / wall if wall else 0.0,
            "turn_latency_ms": {"p50": q[0], "p95": q[1], "p99": q[2]},
            "server_time_ms": {"p50": server[0], "p95": server[1], "p99": server[2]},
            "client_cpu_seconds": self.client_cpu_seconds,
            #: Of the machine's cores, the share the simulation kept busy.
            "client_cpu_share": self.client_cpu_seconds / (wall * os.cpu_count()) if wall else 0,
        }


def _percentiles_ms(seconds: list[float]) -> list[float]:
    return list(np.percentile(seconds, [50, 95, 99]) * 1000) if seconds else [np.nan] * 3


@dataclass(frozen=True)
class Simulation:
    """Who plays: the server, the study, how many, how, and how fast."""

    base_url: str
    study: str
    participants: int
    policy: Policy
    concurrency: int = 10
    seed: int = 0
    #: Reaction times are slept for this share of their drawn length (0: answer at once).
    time_scale: float = 1.0
    admin_token: str | None = None
    #: Stop (participants unfinished) after this many seconds; None: run to the end.
    max_seconds: float | None = None
    #: Arrivals are spread evenly over this many seconds (0: everyone clicks the link at once).
    arrival_seconds: float = 0.0
    #: Processes the participants are spread over (one event loop in Python keeps about one
    #: core busy: a few hundred participants need more, or the bots are what is measured).
    processes: int = 1
    #: Enrol as test data (``simulated``): left out of the study's counts, balance, target and
    #: report unless asked for. False where they stand in for real people (load tests).
    simulated: bool = True


def study_from_link(url: str) -> tuple[str, str | None]:
    """Base URL and study code from a participant link (``http://host:port/?study=CODE``)."""
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise SimulationError(f"not an http(s) URL: {url!r}")
    code = parse_qs(parts.query).get("study", [None])[0]
    return f"{parts.scheme}://{parts.netloc}", code


@dataclass
class Answer:
    """A server's answer, read whole."""

    status_code: int
    headers: Mapping[str, str]
    body: bytes

    def json(self):
        return json.loads(self.body)

    @property
    def text(self) -> str:
        return self.body.decode(errors="replace")


#: How long a request may take before the bot calls it a failure.
REQUEST_SECONDS = 30.0


def client_session(connections: int = 100) -> aiohttp.ClientSession:
    """An HTTP client: aiohttp's, whose request costs a tenth of httpx's CPU (0.3 against 2.3 ms
    measured here), and its session a thousandth (httpx made an SSL context per client, 38 ms);
    with hundreds of bots beside the server on the same cores, the bots' CPU was what a load
    level measured. No cookies: the API is authorised by the token."""
    return aiohttp.ClientSession(
        connector=aiohttp.TCPConnector(limit=connections),
        timeout=aiohttp.ClientTimeout(total=REQUEST_SECONDS),
        cookie_jar=aiohttp.DummyCookieJar(),
    )


class Api:
    """One participant's (or the experimenter's) calls, counted, with server errors named."""

    def __init__(
        self, client: aiohttp.ClientSession, base: str, tally: Tally, token: str | None = None
    ):
        self.client, self.base, self.tally, self.token = client, base.rstrip("/"), tally, token

    async def call(self, method: str, path: str, json=None, ok=(200, 201)) -> Answer:
        self.tally.requests += 1
        answer = await self.send(method, path, json)
        if answer.status_code not in ok:
            status, text = answer.status_code, answer.text[:200]
            raise SimulationError(f"{method} {path}: HTTP {status}: {text}")
        return answer

    async def send(self, method: str, path: str, json=None) -> Answer:
        """The answer, whatever its status; a failure to get one as a :class:`SimulationError`."""
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else None
        try:
            async with self.client.request(
                method, self.base + path, json=json, headers=headers
            ) as r:
                return Answer(r.status, r.headers, await r.read())
        except (aiohttp.ClientError, TimeoutError) as error:
            name = type(error).__name__
            raise SimulationError(f"{method} {path}: {name}: {error}") from None


async def _block_artefacts(admin: Api, study: str, participant_id: str) -> dict[int, str]:
    path = f"/api/admin/studies/{study}/monitor?include_simulated=true"
    monitor = (await admin.call("GET", path)).json()
    me = next(p for p in monitor["participants"] if p["participant_id"] == participant_id)
    return {b["position"]: b["artefact_sha256"] for b in me["blocks"]}


#: A participant gives up after this many unexpected answers from the server.
MAX_ERRORS = 20


class _Participant:
    def __init__(self, sim: Simulation, index: int, client, admin: Api | None, tally: Tally):
        self.sim, self.tally, self.admin = sim, tally, admin
        self.api = Api(client, sim.base_url, tally)
        self.rng = np.random.default_rng([sim.seed, index])
        self.record = ParticipantRecord(index)
        self.leaning = float(self.rng.normal(0.0, 0.5))  # this participant's survey leaning
        self.artefacts: dict[int, str] = {}
        self.warmup: int | None = None  # an adaptive study's warm-up rounds

    async def sleep(self, seconds: float) -> None:
        if seconds > 0:
            await asyncio.sleep(seconds)

    async def run(self, info: dict) -> ParticipantRecord:
        # One person each: a recruitment id of their own (a rerun against the same study
        # brings new people), and a request id, as the browser sends, for retries.
        body = consent(f"bot-{self.sim.seed}-{self.record.index}-{info['run']}")
        body["request_id"] = secrets.token_hex(8)
        body["simulated"] = self.sim.simulated
        r = await self.api.call("POST", f"/api/studies/{self.sim.study}/participants", json=body)
        body = r.json()
        self.api.token = body["token"]
        state = body["state"]
        self.record.participant_id = state["participant_id"]
        if self.sim.policy.needs_opponent:
            self.artefacts = await _block_artefacts(
                self.admin, self.sim.study, self.record.participant_id
            )
            self.warmup = info.get("adaptive_warmup")
        while state["stage"] != "complete":
            try:
                state = await self.step(state, info)
            except SimulationError as error:
                self.record.errors.append(str(error))
                self.tally.errors += 1
                if len(self.record.errors) >= MAX_ERRORS:
                    raise
                state = (await self.api.call("GET", "/api/participant")).json()
        self.record.finished = True
        return self.record

    async def step(self, state: dict, info: dict) -> dict:
        stage = state["stage"]
        if stage == "demographics":
            texts = state["page"]
            age = int(self.rng.integers(max(texts["min_age"], 18), min(texts["max_age"], 40) + 1))
            gender = str(self.rng.choice(texts["genders"]))
            body = {"age": age, "gender": gender}
            return (await self.api.call("POST", "/api/participant/demographics", body)).json()
        if stage == "instructions":
            return (await self.api.call("POST", "/api/participant/instructions")).json()
        if stage == "survey":
            return await self.answer_survey(state, info)
        if stage == "debrief":
            return (await self.api.call("POST", "/api/participant/debrief")).json()
        return await self.play(state, info)

    async def answer_survey(self, state: dict, info: dict) -> dict:
        block = state["block"]
        played = [
            r for r in self.record.rounds.values() if r.block == block and r.success is not None
        ]
        rate = np.mean([r.success for r in played]) if played else 0.5
        items = [i["key"] for i in state["page"]["items"]]
        answers = survey_answers(items, float(rate), self.leaning, self.rng)
        r = await self.api.call(
            "POST", "/api/participant/survey", {"block": block, "responses": answers}
        )
        self.record.surveys[block] = answers
        return r.json()

    def note_round(self, result: dict | None, block: int) -> None:
        if result is None:
            return
        round_ = self.record.rounds.get((block, result["index"]))
        if round_ is not None:
            round_.success = bool(result["success"])

    def record_turn(self, round_: RoundRecord, index: int, turn: TurnRecord) -> None:
        round_.turns[index] = turn
        if index == 5:
            self.tally.rounds += 1

    async def play(self, state: dict, info: dict) -> dict:
        game = state["game"]
        self.note_round(game["last_round"], game["block"])
        status = game["status"]
        if status == "ready":
            return (await self.api.call("POST", "/api/game/start")).json()
        if status == "paused":
            return (await self.api.call("POST", "/api/game/resume")).json()
        if status == "outcome":
            await self.sleep(game["opens_in"])
            return (await self.api.call("GET", "/api/participant")).json()
        if status == "lobby" or game.get("awaiting_partner"):
            # a human block: waiting for another bot to arrive, or for its move (the server's
            # clock runs as it does: these waits are not scaled)
            await asyncio.sleep(LOBBY_POLL if status == "lobby" else PARTNER_POLL)
            return (await self.api.call("GET", "/api/participant")).json()
        return await self.take_turn(game)

    async def take_turn(self, game: dict) -> dict:
        block, round_view, turn = game["block"], game["round"], game["turn"]
        key = _turn_key(game)
        round_ = self.record.rounds.setdefault(
            key[:2], RoundRecord(block, round_view["index"], round_view["objective"])
        )
        mind = self.sim.policy
        if self.warmup is not None and key[1] == self.warmup + 1 and turn == 1:
            # the first round after an adaptive block's warm-up: its opponent may have switched
            self.artefacts = await _block_artefacts(
                self.admin, self.sim.study, self.record.participant_id
            )
        seen = Turn(
            objective=round_view["objective"],
            own_path=[p["x"] for p in round_view["participant_path"]],
            other_path=[p["x"] for p in round_view["opponent_path"]],
            opponent_sha256=self.artefacts.get(block),
        )
        action = mind.choose(seen, self.rng)
        reaction_ms = mind.timing.reaction_ms(self.rng)
        self.tally.turns += 1
        if self.rng.random() < mind.timing.timeout_share:
            late_action = action if mind.timing.late_press else None
            return await self.let_time_out(game, key, round_, late_action)
        await self.sleep(reaction_ms / 1000 * self.sim.time_scale)
        move = {"block": block, "round": key[1], "turn": turn, "action": action}
        move["client_reaction_ms"] = round(reaction_ms, 1)
        start = time.perf_counter()
        r = await self.api.call("POST", "/api/game/moves", move, ok=(200, 409))
        if r.status_code == 409:  # slept past the deadline (or the game moved on): timed out
            self.record_turn(round_, turn, TurnRecord(None, late=True, reaction_ms=reaction_ms))
            self.tally.timeouts += 1
            self.tally.refused_late += 1
            return (await self.api.call("GET", "/api/participant")).json()
        self.tally.latencies.append(time.perf_counter() - start)
        self.tally.sent_at.append(start)
        self.tally.note_server_time(r.headers.get("server-timing"))
        body = r.json()
        self.record_turn(round_, turn, TurnRecord(action, reaction_ms=reaction_ms))
        self.note_round(body["round_result"], block)
        return body["state"]

    async def let_time_out(self, game, key, round_: RoundRecord, late_action: str | None):
        """Wait until the server has timed the turn out; a late participant then presses its key
        anyway (and is refused)."""
        await self.sleep(game["seconds_left"])
        for _ in range(MAX_POLLS):  # the server's grace allowance is not public: poll past it
            state = (await self.api.call("GET", "/api/participant")).json()
            now = state["game"]
            if now is None or now["status"] != "turn" or _turn_key(now) != key:
                break
            await self.sleep(0.05)
        else:
            raise SimulationError(f"turn {key} was not timed out by the server")
        self.record_turn(round_, key[2], TurnRecord(None, late=late_action is not None))
        self.tally.timeouts += 1
        if late_action is not None:
            move = {"block": key[0], "round": key[1], "turn": key[2], "action": late_action}
            await self.api.call("POST", "/api/game/moves", move, ok=(409,))
        return state


#: Polls (every 50 ms) for the server to time out a turn after its deadline.
MAX_POLLS = 200
#: Seconds between a bot's polls in a human block's lobby, and while its partner's move is to
#: come (as the page polls).
LOBBY_POLL, PARTNER_POLL = 0.25, 0.05


def new_person(recruitment_id: str | None = None) -> dict[str, str]:
    """A recruitment platform's link parameters for one person (the default protocol requires
    the id, and resumes a participant only with the same session id)."""
    return {
        "PROLIFIC_PID": recruitment_id or secrets.token_hex(12),
        "SESSION_ID": secrets.token_hex(8),
    }


def consent(recruitment_id: str | None = None) -> dict:
    """The body of a new person's enrolment."""
    return {"consent": True, "url_params": new_person(recruitment_id)}


def _turn_key(game: dict) -> tuple[int, int, int]:
    return game["block"], game["round"]["index"], game["turn"]


async def _check_server(client: aiohttp.ClientSession, sim: Simulation, tally: Tally) -> dict:
    api = Api(client, sim.base_url, tally)
    try:
        r = await api.send("GET", f"/api/studies/{sim.study}")
    except SimulationError as error:
        raise SimulationError(f"cannot reach {sim.base_url}: {error}") from None
    if r.status_code == 404:
        raise SimulationError(f"the server at {sim.base_url} has no study {sim.study!r}")
    if r.status_code != 200:
        raise SimulationError(f"GET /api/studies/{sim.study}: HTTP {r.status_code}")
    if sim.policy.needs_opponent:
        if not sim.admin_token:
            raise SimulationError(
                f"policy {sim.policy.name!r} must be told each block's opponent: give the "
                "experimenter token (--admin-token or CORRIDOR_ADMIN_TOKEN), or use non_te_one"
            )
        api.token = sim.admin_token
        await api.call("GET", f"/api/admin/studies/{sim.study}")
        protocol = (await api.call("GET", f"/api/admin/studies/{sim.study}/protocol.json")).json()
        if "adaptive" in protocol["blocks"]["opponents"]:
            # an adaptive block's opponent changes after its warm-up: asked for again then
            return {**r.json(), "run": secrets.token_hex(3),
                    "adaptive_warmup": protocol["adaptive"]["warmup_rounds"]}  # fmt: skip
    return {**r.json(), "run": secrets.token_hex(3)}


async def simulate_async(
    sim: Simulation,
    on_progress: Callable[[Tally], None] | None = None,
    share: tuple[int, int] = (0, 1),
    info: dict | None = None,
    start: float | None = None,
) -> tuple[list[ParticipantRecord], Tally]:
    """Run every participant, at most ``concurrency`` at once; records in arrival order.

    ``share`` (k, n): only the participants whose index is k modulo n (process k of n), whose
    arrivals are counted from ``start`` (``time.monotonic``, the same in every process).
    """
    tally = Tally()
    cpu = time.process_time()
    k, n = share
    mine = range(k, sim.participants, n)
    # Each participant has a client (one connection) of their own, as a browser does.
    async with client_session() as client:
        info = info or await _check_server(client, sim, tally)
        start = time.monotonic() if start is None else start
        admin = Api(client, sim.base_url, tally, sim.admin_token) if sim.admin_token else None
        gate = asyncio.Semaphore(-(-sim.concurrency // n))  # this process's share, rounded up
        records: list[ParticipantRecord] = []

        async def one(index: int) -> None:
            arrival = start + index * sim.arrival_seconds / sim.participants
            await asyncio.sleep(max(0.0, arrival - time.monotonic()))
            async with gate, client_session(connections=1) as own:
                participant = _Participant(sim, index, own, admin, tally)
                records.append(participant.record)
                tally.participants += 1
                try:
                    await participant.run(info)
                    tally.finished += 1
                except SimulationError as error:
                    if error.args[0] not in participant.record.errors:
                        participant.record.errors.append(str(error))
                        tally.errors += 1
                if on_progress:
                    on_progress(tally)

        async def ticker() -> None:
            while on_progress:
                on_progress(tally)
                await asyncio.sleep(0.5)

        tick = asyncio.create_task(ticker())
        tasks = [asyncio.create_task(one(i)) for i in mine]
        deadline = None if sim.max_seconds is None else start + sim.max_seconds
        _, pending = await asyncio.wait(
            tasks, timeout=None if deadline is None else max(0.0, deadline - time.monotonic())
        )
        for task in pending:
            task.cancel()
        await asyncio.gather(*pending, return_exceptions=True)
        tick.cancel()
    records.sort(key=lambda r: r.index)
    tally.client_cpu_seconds = time.process_time() - cpu
    return records, tally


def run_loop(main):
    """``asyncio.run``, on uvloop's event loop where it is installed (uvicorn's standard extra
    brings it): the bots' own loop costs less of the cores they share with the server. Called
    where an event loop already runs in this thread (a notebook, Playwright's sync API), the
    bots' loop runs in a thread of its own."""
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return _run_here(main)
    with ThreadPoolExecutor(1) as pool:
        return pool.submit(_run_here, main).result()


def _run_here(main):
    try:
        import uvloop
    except ImportError:
        return asyncio.run(main)
    return uvloop.run(main)


_progress: multiprocessing.Queue | None = None  # in a process of simulate's: its counts go here


def _report_to(queue: multiprocessing.Queue) -> None:
    global _progress
    _progress = queue


def _process_share(sim, share, info, start) -> tuple[list[ParticipantRecord], Tally]:
    """One process's participants (see :func:`simulate`)."""

    def report(tally: Tally) -> None:
        _progress.put((share[0], {name: getattr(tally, name) for name in Tally.COUNTS}))

    return run_loop(simulate_async(sim, report, share, info, start))


def simulate(sim: Simulation, on_progress=None) -> tuple[list[ParticipantRecord], Tally]:
    """Run the simulation; with ``sim.processes`` > 1 the participants are dealt out over that
    many processes (participant k to process k mod n), which arrive on one shared schedule."""
    if sim.processes <= 1:
        return run_loop(simulate_async(sim, on_progress))
    tally = Tally()
    cpu = time.process_time()

    async def check() -> dict:
        async with client_session() as client:
            return await _check_server(client, sim, tally)

    info = run_loop(check())
    context = multiprocessing.get_context("spawn")  # no threads or sockets of the caller's
    progress = context.Queue()
    # The children take about a second to start (imports); they all arrive on this schedule.
    start = time.monotonic() + 2.0 + 0.3 * sim.processes
    with context.Pool(sim.processes, _report_to, (progress,)) as pool:
        results = [
            pool.apply_async(_process_share, (sim, (k, sim.processes), info, start))
            for k in range(sim.processes)
        ]
        latest: dict[int, dict] = {}
        while not all(r.ready() for r in results):
            while not progress.empty():
                k, counts = progress.get()
                latest[k] = counts
            if on_progress and latest:
                shown = Tally(started=tally.started)
                for counts in latest.values():
                    for name, value in counts.items():
                        setattr(shown, name, getattr(shown, name) + value)
                on_progress(shown)
            time.sleep(0.2)
        shares = [r.get() for r in results]
    records: list[ParticipantRecord] = []
    for share_records, share_tally in shares:
        records += share_records
        tally.add(share_tally)
    records.sort(key=lambda r: r.index)
    tally.client_cpu_seconds += time.process_time() - cpu
    if on_progress:
        on_progress(tally)
    return records, tally


def policy_named(name: str) -> Policy:
    """A policy by name, or a P1 artefact file (``.npz``) playing the participant's seat."""
    if name.endswith(".npz"):
        from agents.participants import artefact_policy

        try:
            return artefact_policy(name)
        except (OSError, ValueError, KeyError) as error:
            raise SimulationError(f"cannot play the P1 artefact {name}: {error}") from None
    if name not in POLICIES:
        raise SimulationError(
            f"no policy {name!r}; choose one of {', '.join(POLICIES)} or a P1 artefact (.npz)"
        )
    return POLICIES[name]
