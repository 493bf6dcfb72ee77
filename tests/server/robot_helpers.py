"""A scripted robot lab for the robot API tests: a study of the robot kind, a session, and
trials walked cell centre to cell centre (the robot where its last waypoint said)."""

from __future__ import annotations

from tests.server.conftest import ADMIN, protocol_content

ROW_M = 6.5 / 11
COLUMN_M = 2.5 / 5


def robot_protocol(folder, **sections) -> dict:
    sections = {
        "kind": "in_person_robot",
        "blocks": {"rounds": 3, "opponents": ["pos_te", "neg_te"]},
        "practice": {"rounds": 0},
        "completion": {"code": None, "redirect_url": None},
        "robot": {"pause_between_blocks_minutes": 0},
        **sections,
    }
    return protocol_content(folder, **sections)


def centre(column: int, row: int) -> dict:
    return {"x": (column + 0.5) * COLUMN_M, "y": (row + 0.5) * ROW_M}


class Lab:
    """The tablet and the robot of one session, over a TestClient."""

    def __init__(self, client, code: str, simulated: bool = False):
        self.client = client
        r = client.post(
            f"/api/admin/robot/studies/{code}/sessions",
            json={"consent": True, "age": 30, "gender": "Female", "simulated": simulated},
            headers=ADMIN,
        )
        assert r.status_code == 201, r.text
        self.state = r.json()
        self.session = self.state["session"]
        self.robot = {"Authorization": f"Bearer {self.state['robot_token']}"}
        self.t = 0.0

    def admin(self, method: str, path: str, body=None, expect=200):
        r = self.client.request(method, f"/api/admin/robot{path}", json=body, headers=ADMIN)
        assert r.status_code == expect, r.text
        return r.json()

    def next_trial(self) -> dict:
        return self.admin("POST", f"/sessions/{self.session}/trials")

    def start(self, trial: dict) -> dict:
        return self.admin("POST", f"/trials/{trial['id']}/start")

    def decision_body(self, trial, step, robot, human, **extra) -> dict:
        self.t += 1.2
        return {
            "trial": trial["id"],
            "step": step,
            "t": self.t,
            "frame": "corridor",
            "unit": "m",
            "robot": robot,
            "human": human,
            **extra,
        }

    def decide(self, body, expect=200) -> dict:
        r = self.client.post(
            f"/api/robot/sessions/{self.session}/decisions", json=body, headers=self.robot
        )
        assert r.status_code == expect, r.text
        return r.json()

    def track(self, trial, samples, expect=200) -> dict:
        r = self.client.post(
            f"/api/robot/sessions/{self.session}/track",
            json={"trial": trial["id"], "frame": "corridor", "unit": "m", "samples": samples},
            headers=self.robot,
        )
        assert r.status_code == expect, r.text
        return r.json()

    def walk(self, trial, human_column=None, stop=5) -> list[dict]:
        """The trial's decisions, the participant walking straight from their start."""
        column = trial["robot_start"]["column"]
        human_column = trial["start_position"] if human_column is None else human_column
        decisions = []
        for step in range(stop):
            body = self.decision_body(
                trial, step, centre(column, step), centre(human_column, 10 - step)
            )
            decision = self.decide(body)
            decisions.append(decision)
            column = decision["waypoint_cell"]["column"]
        self.robot_column = column
        return decisions

    def end(self, trial, human_column=None, expect=200) -> dict:
        human_column = trial["start_position"] if human_column is None else human_column
        self.t += 1.2
        body = {
            "frame": "corridor",
            "positions": {
                "t": self.t,
                "robot": centre(self.robot_column, 5),
                "human": centre(human_column, 5),
            },
        }
        return self.admin("POST", f"/trials/{trial['id']}/end", body, expect=expect)

    def run_trial(self, human_column=None) -> dict:
        trial = self.next_trial()
        self.start(trial)
        self.walk(trial, human_column)
        return self.end(trial, human_column)
