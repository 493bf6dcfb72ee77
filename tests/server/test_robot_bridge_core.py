"""The ROS bridge's logic without its connections: rosbridge messages in, stream messages and
published goals out."""

from __future__ import annotations

import json
import math

import pytest

from server.robot.bridge import Core, goal_message, people_positions, pose_of, stamp_seconds
from study_protocol.schema import Region

ROW_M = 6.5 / 11
VIEW = {"frame": "map", "region": Region(frame="map").model_dump(mode="json")}


class Fake:
    def __init__(self):
        self.sent, self.published = [], []

    def send(self, message):
        self.sent.append(message)
        if message["type"] == "decision":
            return {
                "type": "decision",
                "trial": message["trial"],
                "step": message["step"],
                "action": "straight",
                "waypoint": {"x": 1.25, "y": (message["step"] + 1.5) * ROW_M},
                "probabilities": {"left": 0.1, "straight": 0.8, "right": 0.1},
                "te": 0.2,
                "robot_cell": {},
                "human_cell": {},
                "ideal_human_row": 10 - message["step"],
                "human_held": False,
            }
        return {"type": "ack"}

    def publish(self, topic, message):
        self.published.append((topic, message))


def header(t, frame="map"):
    return {"stamp": {"secs": int(t), "nsecs": round((t % 1) * 1e9)}, "frame_id": frame}


def pose(t, y, frame="map"):
    return {
        "header": header(t, frame),
        "pose": {
            "pose": {
                "position": {"x": 1.25, "y": y, "z": 0},
                "orientation": {"x": 0, "y": 0, "z": 0, "w": 1},
            }
        },
    }


def people(t, *positions, frame="map"):
    return {
        "header": header(t, frame),
        "people": [{"pose": {"position": {"x": x, "y": y, "z": 0}}} for x, y in positions],
    }


def test_the_bridge_decides_once_per_row_and_streams_between():
    fake = Fake()
    core = Core(VIEW, fake.send, fake.publish)
    trial = {"id": 7, "status": "running", "next_step": 0, "start": {"x": 1.25, "y": 0.3}}
    core.follow(trial)
    assert fake.published[0][0] == "/corridor/trial"
    assert fake.published[1][0] == "/move_base_simple/goal"  # the start cell first
    t, y = 100.0, ROW_M / 2
    while y < 5.5 * ROW_M:
        core.on_pose(pose(t, y))
        core.on_people(people(t, (1.3, 6.5 - y), (0.2, 1.0)))
        core.tick()
        t, y = t + 0.1, y + 0.05
    decisions = [m for m in fake.sent if m["type"] == "decision"]
    assert [d["step"] for d in decisions] == [0, 1, 2, 3, 4]
    assert all(d["frame"] == "map" and d["human"]["x"] == 1.3 for d in decisions)
    goals = [m for topic, m in fake.published if topic == "/move_base_simple/goal"]
    assert len(goals) == 1 + 5 and goals[-1]["pose"]["position"]["y"] == pytest.approx(5.5 * ROW_M)
    logged = [json.loads(m["data"]) for topic, m in fake.published if topic == "/corridor/decision"]
    assert [d["step"] for d in logged] == [0, 1, 2, 3, 4]
    assert len([m for m in fake.sent if m["type"] == "track"]) > 20


def test_a_lost_participant_goes_as_null_and_another_frame_is_passed_on():
    fake = Fake()
    core = Core(VIEW, fake.send, fake.publish)
    core.follow({"id": 1, "status": "running", "next_step": 1, "start": {"x": 1.25, "y": 0.3}})
    core.on_pose(pose(5.0, 0.35))
    core.on_people(people(5.0))  # nobody seen
    core.tick()
    assert fake.sent[-1]["type"] == "track" and fake.sent[-1]["human"] is None
    core.on_pose(pose(5.1, 0.36))
    core.on_people(people(5.1, (1.0, 6.0), frame="base_link"))
    core.tick()
    assert fake.sent[-1]["frame"] == "base_link"  # for the server to refuse by name
    core.tick()  # nothing newer: nothing sent again
    assert len(fake.sent) == 2


def test_message_readers():
    assert stamp_seconds({"stamp": {"sec": 3, "nanosec": 500_000_000}}) == 3.5
    assert stamp_seconds({"stamp": {"secs": 3, "nsecs": 250_000_000}}) == 3.25
    assert people_positions({"people": [{"position": {"x": 1, "y": 2}}]}) == [(1.0, 2.0)]
    x, y, yaw = pose_of(
        {
            "pose": {
                "position": {"x": 1, "y": 2},
                "orientation": {"x": 0, "y": 0, "z": math.sin(0.5), "w": math.cos(0.5)},
            }
        }
    )
    assert (x, y) == (1.0, 2.0) and yaw == pytest.approx(1.0)
    goal = goal_message("map", 1.0, 2.0, 90.0, 12.25)
    assert goal["header"] == {"frame_id": "map", "stamp": {"secs": 12, "nsecs": 250_000_000}}
    assert goal["pose"]["orientation"]["z"] == pytest.approx(math.sin(math.pi / 4))
