"""The ROS bridge against the simulated lab speaking rosbridge's JSON protocol: ``corridor
robot bridge`` (roslibpy) in a child process between a stand-in rosbridge_server and a real
study server; the tablet's part over the runner's API. Then what was said on the topics is
written into a rosbag2 and ``corridor robot bag`` reads the trials back."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

import corridor
from bots.local import LocalServer
from study_protocol import DEFAULT_PROTOCOL, load_protocol
from tests.e2e.rosbridge_standin import ROW_M, Rosbridge, World

pytest.importorskip("roslibpy")
rosbags = pytest.importorskip("rosbags")

pytestmark = pytest.mark.slow  # a real server (and a bridge) for the module
ROBOT_JSON = Path(DEFAULT_PROTOCOL).parent / "robot.json"


def wait_for(check, seconds: float = 30.0, what: str = ""):
    stop = time.monotonic() + seconds
    while time.monotonic() < stop:
        value = check()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bridge")
    protocol = json.loads(ROBOT_JSON.read_text())
    protocol["blocks"]["rounds"] = 3
    with (
        LocalServer(folder / "server", protocol) as server,
        Rosbridge() as ros,
        World(ros) as world,
    ):
        admin = {"Authorization": f"Bearer {server.admin_token}"}
        api = httpx.Client(base_url=server.base_url, headers=admin, timeout=30)
        enrolled = api.post(
            f"/api/admin/robot/studies/{server.study}/sessions",
            json={"consent": True, "age": 30, "gender": "Male"},
        ).json()
        sid = enrolled["session"]
        log = open(folder / "bridge.log", "w")  # noqa: SIM115 (the child's)
        bridge = subprocess.Popen(
            [sys.executable, "-c", "import corridor, sys; sys.exit(corridor.main())", "robot",
             "bridge", "--url", server.base_url, "--session", str(sid), "--token",
             enrolled["robot_token"], "--ros-host", "127.0.0.1", "--ros-port", str(ros.port),
             "--seconds", "120"],
            stdout=log, stderr=subprocess.STDOUT, env={**os.environ},
        )  # fmt: skip
        wait_for(lambda: {"/people_tracked", "/amcl_pose"} <= set(ros.subscribers), 30, "subscribe")
        ended = []
        for k in range(3):
            trial = api.post(f"/api/admin/robot/sessions/{sid}/trials").json()
            world.place(trial["robot_start"]["column"], trial["start_position"])
            world.tracker_frame = "base_link" if k == 2 else "corridor"
            time.sleep(0.3)
            api.post(f"/api/admin/robot/trials/{trial['id']}/start")
            if k == 2:  # a tracker left in the robot's own frame: refused, nothing decided
                time.sleep(2.0)
                state = api.get(f"/api/admin/robot/sessions/{sid}").json()
                refused_steps = len(state["trial"]["steps"])
                api.post(
                    f"/api/admin/robot/trials/{trial['id']}/interrupt", json={"reason": "frame"}
                )
                break

            def finished(trial=trial):
                state = api.get(f"/api/admin/robot/sessions/{sid}").json()
                done = len((state["trial"] or {}).get("steps", [])) == 5
                return done and world.robot[1] >= 5.5 * ROW_M - 0.02

            wait_for(finished, 40, f"trial {k + 1}'s five decisions and the finish line")
            time.sleep(0.3)  # the last positions streamed
            ended.append(api.post(f"/api/admin/robot/trials/{trial['id']}/end").json())
        time.sleep(0.5)
        bridge.send_signal(signal.SIGTERM)  # a service manager's stop
        bridge.wait(20)
        log.close()
        rounds = api.get(f"/api/admin/studies/{server.study}/export/turns.csv").text
        yield {
            "ros": ros, "ended": ended, "refused_steps": refused_steps, "folder": folder,
            "log": (folder / "bridge.log").read_text(), "turns": rounds, "returncode":
            bridge.returncode,
        }  # fmt: skip


def test_the_bridge_subscribes_publishes_and_decides(session):
    ros = session["ros"]
    ops = ros.received
    subscribed = {op["topic"]: op["type"] for op in ops if op["op"] == "subscribe"}
    assert subscribed["/people_tracked"] == "leg_tracker/PersonArray"
    assert subscribed["/amcl_pose"] == "geometry_msgs/PoseWithCovarianceStamped"
    assert ros.advertised["/move_base_simple/goal"] == "geometry_msgs/PoseStamped"
    goals = [m for topic, _, m, _ in ros.log if topic == "/move_base_simple/goal"]
    assert len(goals) >= 2 * 6  # each trial: its start cell, then five waypoints
    assert {g["header"]["frame_id"] for g in goals} == {"corridor"}
    decisions = [json.loads(m["data"]) for t, _, m, _ in ros.log if t == "/corridor/decision"]
    assert [d["step"] for d in decisions] == [0, 1, 2, 3, 4] * 2
    assert all(d["ideal_human_row"] == 10 - d["step"] for d in decisions)
    for ended in session["ended"]:
        assert ended["status"] == "ended" and len(ended["steps"]) == 5
        assert ended["judged_outcome"] in ("meet", "pass")
    assert session["returncode"] == 0, session["log"]


def test_a_tracker_in_another_frame_makes_no_decision(session):
    assert session["refused_steps"] == 0
    assert (
        "frame: positions must be in this study's frame 'corridor', not 'base_link'"
        in (session["log"])
    )


def _message(store, kind: str, msg: dict):
    """A rosbridge JSON message as the rosbags message of ``kind`` (the types used here)."""
    t = store.types
    Time, Header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
    Point, Quaternion, Pose = (t[f"geometry_msgs/msg/{n}"] for n in ("Point", "Quaternion", "Pose"))

    def header(h):
        return Header(stamp=Time(sec=h["stamp"]["secs"], nanosec=h["stamp"]["nsecs"]),
                      frame_id=h["frame_id"])  # fmt: skip

    def pose(p):
        return Pose(position=Point(**p["position"]), orientation=Quaternion(**p["orientation"]))

    if kind == "std_msgs/String":
        return "std_msgs/msg/String", t["std_msgs/msg/String"](data=msg["data"])
    if kind == "geometry_msgs/PoseStamped":
        return "geometry_msgs/msg/PoseStamped", t["geometry_msgs/msg/PoseStamped"](
            header=header(msg["header"]), pose=pose(msg["pose"]))  # fmt: skip
    if kind == "geometry_msgs/PoseWithCovarianceStamped":
        inner = t["geometry_msgs/msg/PoseWithCovariance"](
            pose=pose(msg["pose"]["pose"]), covariance=np.zeros(36))  # fmt: skip
        return "geometry_msgs/msg/PoseWithCovarianceStamped", t[
            "geometry_msgs/msg/PoseWithCovarianceStamped"
        ](header=header(msg["header"]), pose=inner)
    people = [t["leg_tracker/msg/Person"](pose=pose(p["pose"]), id=p["id"]) for p in msg["people"]]
    return "leg_tracker/msg/PersonArray", t["leg_tracker/msg/PersonArray"](
        header=header(msg["header"]), people=people)  # fmt: skip


def test_a_recorded_bag_reads_back_into_the_trials(session, capsys):
    from rosbags.rosbag2 import Writer

    from server.robot.bags import typestore

    store = typestore()
    bag = session["folder"] / "session-bag"
    with Writer(bag, version=8) as writer:
        connections = {}
        for topic, kind, msg, t in session["ros"].log:
            msgtype, message = _message(store, kind, msg)
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(connections[topic], int(t * 1e9), store.serialize_cdr(message, msgtype))
    out = session["folder"] / "from-bag"
    code = corridor.main(
        ["robot", "bag", str(bag), "--protocol", str(ROBOT_JSON), "--out", str(out)]
    )
    assert code == 0
    import pandas as pd

    trials = pd.read_csv(out / "trials.csv")
    decided = trials[trials["decisions"] == 5]
    assert len(decided) == 2
    assert list(decided["judged_outcome"]) == [e["judged_outcome"] for e in session["ended"]]
    assert list(decided["trial_id"]) == [e["id"] for e in session["ended"]]
    assert (pd.read_csv(out / "track.csv")["trial_id"].isin(trials["trial_id"])).all()
    assert load_protocol(ROBOT_JSON).protocol.is_robot


def test_a_bag_without_the_bridge_topics_is_refused(tmp_path, capsys):
    from rosbags.rosbag2 import Writer

    from server.robot.bags import typestore

    store = typestore()
    bag = tmp_path / "other-bag"
    with Writer(bag, version=8) as writer:
        connection = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        message = store.types["std_msgs/msg/String"](data="hi")
        writer.write(connection, 1, store.serialize_cdr(message, "std_msgs/msg/String"))
    with pytest.raises(SystemExit) as exit_:
        corridor.main(["robot", "bag", str(bag), "--protocol", str(ROBOT_JSON), "--out",
                       str(tmp_path / "out")])  # fmt: skip
    assert exit_.value.code == 2
    assert "no /corridor/trial topic" in capsys.readouterr().err
