"""The simulated lab: a continuous 10 Hz world that drives a robot study through the same API as
a real robot and the experimenter's tablet (``corridor robot simulate``).

Each trial: the robot starts at its start cell's centre and walks toward the finish line at the
protocol's pace, asking the policy service for a decision each time it enters a grid row and
steering smoothly (a first-order lag) toward the answered waypoint; the participant walks from
their start position toward it, choosing left/straight/right each row as a Non-TE agent does (or
a noisier human model: slips, a wobble, a pace of their own), steered smoothly too; a leg
tracker reports the participant with Gaussian noise and occasional dropouts (the position is
sent as ``null``); the robot link may drop mid-trial (the tablet then interrupts the trial and
the next one repeats it). The tablet's part — enrolment, each trial's set-up, start and end,
the survey after each policy, the pause — goes through the trial runner's endpoints.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import httpx
import numpy as np

from agents.participants import POLICIES, Turn, survey_answers
from agents.rules import COLUMNS, ROWS, next_column

#: The simulated participant's minds: the Non-TE agent, or a person (its slips, plus the
#: world's wobble and pace noise below).
HUMANS = {"non_te": "non_te_one", "noisy": "human"}


@dataclass(frozen=True)
class World:
    hz: float = 10.0
    #: Seconds of the first-order lag of each walker's lateral motion (smoothed steering).
    lag_s: float = 0.5
    tracker_noise_m: float = 0.04
    #: Chance per sample that a dropout begins, and a dropout's mean length (s).
    dropout_rate: float = 0.01
    dropout_mean_s: float = 0.3
    #: Chance per trial that the robot link drops mid-trial.
    link_drop_rate: float = 0.0
    human: str = "non_te"
    seed: int = 0


@dataclass
class Summary:
    study: str
    participants: int = 0
    trials: int = 0
    interrupted: int = 0
    held_positions: int = 0
    trials_with_long_gaps: int = 0
    decisions: int = 0
    decision_ms: list[float] = field(default_factory=list)
    successes: dict[str, list[int]] = field(default_factory=dict)
    seconds: float = 0.0

    def as_dict(self) -> dict:
        lat = np.array(self.decision_ms or [0.0])
        return {
            "study": self.study,
            "participants": self.participants,
            "trials": self.trials,
            "interrupted_attempts": self.interrupted,
            "held_positions": self.held_positions,
            "trials_with_long_gaps": self.trials_with_long_gaps,
            "decisions": self.decisions,
            "decision_ms_p50": round(float(np.percentile(lat, 50)), 2),
            "decision_ms_p99": round(float(np.percentile(lat, 99)), 2),
            "success_rate": {
                key: round(sum(v) / len(v), 3) for key, v in sorted(self.successes.items())
            },
            "seconds": round(self.seconds, 1),
        }


class LabError(Exception):
    """The server answered what a lab cannot go on from (printed as one line)."""


class Api:
    def __init__(self, url: str, admin_token: str, client: httpx.Client | None = None):
        self.client = client or httpx.Client(base_url=url.rstrip("/"), timeout=30.0)
        self.admin_headers = {"Authorization": f"Bearer {admin_token}"}

    def call(self, method: str, path: str, body=None, headers=None, ok=(200, 201)):
        r = self.client.request(method, path, json=body, headers=headers or self.admin_headers)
        if r.status_code not in ok:
            try:
                detail = r.json().get("detail", r.text)
            except ValueError:
                detail = r.text
            raise LabError(f"{method} {path}: {r.status_code} {detail}")
        return r.json()

    def admin(self, method: str, path: str, body=None):
        return self.call(method, f"/api/admin/robot{path}", body)


#: The name a rehearsal study gets after its template's.
REHEARSAL = "(simulated lab"


def rehearsal_study(api: Api, code: str | None, trials: int) -> tuple[str, dict, bool]:
    """(study code, protocol, whether its participants are test data) to run.

    Without ``code``: a rehearsal study of ``trials`` per block made from the newest robot
    study's protocol (not a rehearsal itself), so that no real study gets rows; its
    participants are its data. With ``code``: that study itself if it has ``trials`` per
    block (its participants flagged as test data, ``simulated``), else a rehearsal made
    from it."""
    studies = api.admin("GET", "/studies")
    if code is None:
        real = [s for s in studies if REHEARSAL not in s["name"]] or studies
        if not real:
            raise LabError("the server has no robot study (serve study_protocol/robot.json)")
        template = real[-1]["code"]
    elif code not in {s["code"] for s in studies}:
        raise LabError(f"study {code} is no robot study of this server")
    else:
        template = code
    protocol = api.call("GET", f"/api/admin/studies/{template}/protocol.json")
    if code is not None and protocol["blocks"]["rounds"] == trials:
        return code, protocol, True
    study = api.call("GET", f"/api/admin/studies/{template}")
    protocol["blocks"]["rounds"] = trials
    protocol["name"] = f"{protocol['name']} {REHEARSAL}, {trials} trials)"[:100]
    protocol["opponents"] = {
        kind: {"artefacts": [a["sha256"] for a in entries]}
        for kind, entries in study["artefacts"].items()
    }
    made = api.call("POST", "/api/admin/studies", {"protocol": protocol})
    return made["code"], protocol, False


class Walker:
    """A point walking along the region's long axis with its lateral motion lagged."""

    def __init__(self, lateral: float, long: float):
        self.lateral, self.long = lateral, long
        self.target = lateral

    def step(self, dt: float, speed: float, direction: int, lag: float) -> None:
        self.long += direction * speed * dt
        self.lateral += (self.target - self.lateral) * min(1.0, dt / lag)


class Lab:
    def __init__(self, api: Api, code: str, protocol: dict, world: World):
        self.api, self.code, self.world = api, code, world
        region = protocol["robot"]["region"]
        if region["heading_deg"] != 90.0 or tuple(region["origin_m"]) != (0.0, 0.0):
            raise LabError(
                "the simulated lab walks a region in its own frame (heading 90, origin 0)"
            )
        self.frame = region["frame"]
        self.width, self.length = region["width_m"], region["length_m"]
        self.col_m, self.row_m = self.width / COLUMNS, self.length / ROWS
        self.pace = protocol["robot"]["pace_mps"]
        self.items = [i["key"] for i in protocol["survey"]["items"]]
        self.rng = np.random.default_rng(world.seed)
        self.mind = POLICIES[HUMANS[world.human]]
        self.t = 0.0
        self.summary = Summary(code)
        self._outcomes: dict[tuple[int, int], list[int]] = {}
        self._waypoint_lateral = 0.0

    def centre(self, column: int, row: int) -> tuple[float, float]:
        return (column + 0.5) * self.col_m, (row + 0.5) * self.row_m

    def column_of(self, lateral: float) -> int:
        return min(max(int(lateral // self.col_m), 0), COLUMNS - 1)

    # --- one participant -------------------------------------------------------------------

    def participant(self, simulated: bool = False) -> None:
        gender = ("Female", "Male")[int(self.rng.integers(2))]
        state = self.api.admin(
            "POST",
            f"/studies/{self.code}/sessions",
            {"consent": True, "age": int(self.rng.integers(24, 35)), "gender": gender,
             "simulated": simulated},
        )  # fmt: skip
        session, token = state["session"], state["robot_token"]
        robot = {"Authorization": f"Bearer {token}"}
        pace_factor = 1.0 if self.world.human == "non_te" else float(self.rng.uniform(0.85, 1.15))
        leaning = float(self.rng.normal(0, 0.5))
        while state["stage"] != "complete":
            if state["stage"] == "pause":
                state = self.api.admin("POST", f"/sessions/{session}/pause/end")
            elif state["stage"] == "survey":
                block = state["survey"]["block"]
                done = self._block_successes(state, block)
                rate = sum(done) / max(1, len(done))
                answers = survey_answers(self.items, rate, leaning, self.rng)
                state = self.api.admin(
                    "POST", f"/sessions/{session}/survey", {"block": block, "responses": answers}
                )
            else:
                trial = self.api.admin("POST", f"/sessions/{session}/trials")
                self.trial(session, robot, trial, pace_factor, state)
                state = self.api.admin("GET", f"/sessions/{session}")
        self.summary.participants += 1

    def _block_successes(self, state, block) -> list[int]:
        return self._outcomes.get((state["session"], block), [])

    # --- one trial -------------------------------------------------------------------------

    def trial(self, session: int, robot_headers: dict, trial: dict, pace_factor: float, state):
        w = self.world
        dt = 1.0 / w.hz
        self.api.admin("POST", f"/trials/{trial['id']}/start")
        robot = Walker(*self.centre(trial["robot_start"]["column"], 0))
        human = Walker(*self.centre(trial["start_position"], ROWS - 1))
        robot_path = [trial["robot_start"]["column"]]
        human_path = [trial["start_position"]]
        drop_at = None
        if w.link_drop_rate and self.rng.random() < w.link_drop_rate:
            drop_at = int(self.rng.integers(1, 5))  # the link drops before this step
        dropout_left = 0.0
        samples: list[dict] = []
        step = 0
        finish = self.centre(0, 5)[1]
        self.t += 10.0  # between trials
        # the first decision, at the start cell
        if not self._decide(session, robot_headers, trial, 0, robot, human, None, samples):
            return
        robot.target = self._waypoint_lateral
        while True:
            self.t += dt
            robot.step(dt, self.pace, +1, w.lag_s)
            if robot.long >= finish:
                robot.long = finish
            if human.long > finish:
                human.step(dt, self.pace * pace_factor, -1, w.lag_s)
                human.long = max(human.long, finish)
            else:
                human.step(dt, 0.0, -1, w.lag_s)
            if w.human == "noisy":
                human.lateral += float(self.rng.normal(0, 0.01))
                human.lateral = min(max(human.lateral, 0.02), self.width - 0.02)
            # the participant's own choices: one per row, the first at the start line
            rows_done = int((self.length - self.row_m / 2 - human.long + 1e-9) // self.row_m)
            while len(human_path) <= min(4, rows_done):
                k = len(human_path) - 1
                other = (robot_path + [robot_path[-1]] * 5)[: k + 1]
                action = self.mind.choose(
                    Turn(trial["objective"], list(human_path), other), self.rng
                )
                column = next_column(human_path[-1], ["left", "straight", "right"].index(action))
                human_path.append(column)
                human.target = self.centre(column, 0)[0]
            # the tracker
            seen = dropout_left <= 0
            if seen and self.rng.random() < w.dropout_rate:
                dropout_left = float(self.rng.exponential(w.dropout_mean_s))
                seen = False
            dropout_left -= dt
            tracked = None
            if seen:
                tracked = {
                    "x": min(
                        max(human.lateral + self.rng.normal(0, w.tracker_noise_m), 0), self.width
                    ),
                    "y": human.long + float(self.rng.normal(0, w.tracker_noise_m)),
                }
            sample = {"t": round(self.t, 4), "human": tracked,
                      "robot": {"x": robot.lateral, "y": robot.long}}  # fmt: skip
            samples.append(sample)
            if drop_at is not None and step + 1 == drop_at:
                self.api.admin("POST", f"/trials/{trial['id']}/interrupt", {"reason": "link_lost"})
                self.summary.interrupted += 1
                return
            if step < 4 and robot.long >= (step + 1.5) * self.row_m - 1e-9:
                step += 1
                if not self._decide(
                    session, robot_headers, trial, step, robot, human, tracked, samples
                ):
                    return
                robot.target = self._waypoint_lateral
                robot_path.append(self.column_of(robot.lateral))
            if robot.long >= finish and human.long <= finish + 1e-9 and step == 4:
                break
        if samples:
            self._track(session, robot_headers, trial, samples)
        ended = self.api.admin("POST", f"/trials/{trial['id']}/end")
        self.summary.trials += 1
        self.summary.held_positions += ended["held_positions"]
        self.summary.trials_with_long_gaps += bool(ended["gap_too_long"])
        block = ended["block"]
        key = f"{state['blocks'][block - 1]['opponent']}/{ended['condition']}"
        self.summary.successes.setdefault(key, []).append(int(ended["success"]))
        self._outcomes.setdefault((session, block), []).append(int(ended["success"]))

    def _track(self, session, headers, trial, samples) -> None:
        self.api.call(
            "POST",
            f"/api/robot/sessions/{session}/track",
            {"trial": trial["id"], "frame": self.frame, "unit": "m", "samples": samples},
            headers=headers,
        )
        samples.clear()

    def _decide(self, session, headers, trial, step, robot, human, tracked, samples) -> bool:
        if samples:
            self._track(session, headers, trial, samples)
        if tracked is None and step == 0:
            tracked = {"x": human.lateral, "y": human.long}
        body = {
            "trial": trial["id"], "step": step, "t": round(self.t, 4), "frame": self.frame,
            "unit": "m", "robot": {"x": robot.lateral, "y": robot.long}, "human": tracked,
        }  # fmt: skip
        start = time.perf_counter()
        answer = self.api.call(
            "POST", f"/api/robot/sessions/{session}/decisions", body, headers=headers
        )
        self.summary.decision_ms.append(1000 * (time.perf_counter() - start))
        self.summary.decisions += 1
        self._waypoint_lateral = answer["waypoint"]["x"]
        return True


def simulate(
    url: str,
    admin_token: str,
    participants: int,
    trials: int,
    world: World,
    code: str | None = None,
    client: httpx.Client | None = None,
) -> Summary:
    """Run ``participants`` simulated participants, ``trials`` per policy, through the API."""
    api = Api(url, admin_token, client)
    started = time.perf_counter()
    study, protocol, test_data = rehearsal_study(api, code, trials)
    lab = Lab(api, study, protocol, world)
    for _ in range(participants):
        lab.participant(simulated=test_data)
    lab.summary.seconds = time.perf_counter() - started
    return lab.summary
