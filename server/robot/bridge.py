"""The ROS bridge (optional extra ``robot``): a robot running rosbridge_server talks to the
policy service through this process (``corridor robot bridge``).

Through rosbridge's JSON protocol (``roslibpy``) it subscribes to the people tracker's topic
and the robot's pose, and publishes the waypoint for the robot's planner; through the study
server's WebSocket stream it sends the positions at the protocol's rate and asks for a decision
each time the robot enters its next grid row. It also publishes what it did on two
``std_msgs/String`` topics (JSON), so that a recorded bag holds the trials
(:mod:`server.robot.bags` reads them back).

The robot's and the tracker's ``frame_id`` are sent as the message's frame: the server refuses
positions in another frame than the protocol's (a 422 naming ``frame``), so a tracker left in
``base_link`` never makes a decision. The tablet stays the experimenter's: the bridge only
follows the trial the runner set up and started.
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from dataclasses import dataclass
from typing import Any

from server.robot.geometry import Grid
from study_protocol.schema import Region


@dataclass(frozen=True)
class Topics:
    """The topics and message types; the defaults are leg_tracker's and move_base's."""

    people: str = "/people_tracked"
    people_type: str = "leg_tracker/PersonArray"  # people_msgs/People works too
    pose: str = "/amcl_pose"
    pose_type: str = "geometry_msgs/PoseWithCovarianceStamped"  # or PoseStamped, Odometry
    goal: str = "/move_base_simple/goal"
    goal_type: str = "geometry_msgs/PoseStamped"
    #: What the bridge did, for the bag: the trial's state changes and each decision.
    trial: str = "/corridor/trial"
    decision: str = "/corridor/decision"


def stamp_seconds(header: dict) -> float | None:
    """A header's stamp in seconds (ROS 1 ``secs/nsecs`` or ROS 2 ``sec/nanosec``)."""
    stamp = (header or {}).get("stamp") or {}
    secs = stamp.get("secs", stamp.get("sec"))
    nsecs = stamp.get("nsecs", stamp.get("nanosec", 0))
    return None if secs is None else secs + nsecs * 1e-9


def people_positions(message: dict) -> list[tuple[float, float]]:
    """The people a tracker message holds: leg_tracker's ``people[].pose.position`` or
    people_msgs' ``people[].position``."""
    found = []
    for person in message.get("people") or []:
        position = (person.get("pose") or {}).get("position") or person.get("position")
        if position is not None:
            found.append((float(position["x"]), float(position["y"])))
    return found


def pose_of(message: dict) -> tuple[float, float, float]:
    """(x, y, yaw) of a PoseWithCovarianceStamped, Odometry or PoseStamped message."""
    pose = message["pose"]
    pose = pose.get("pose", pose)
    q = pose.get("orientation") or {"x": 0, "y": 0, "z": 0, "w": 1}
    yaw = math.atan2(2 * (q["w"] * q["z"] + q["x"] * q["y"]), 1 - 2 * (q["y"] ** 2 + q["z"] ** 2))
    return float(pose["position"]["x"]), float(pose["position"]["y"]), yaw


def goal_message(frame: str, x: float, y: float, heading_deg: float, t: float) -> dict:
    """A PoseStamped at the waypoint facing along the region toward the finish line."""
    half = math.radians(heading_deg) / 2
    secs = int(t)
    return {
        "header": {"frame_id": frame, "stamp": {"secs": secs, "nsecs": int((t - secs) * 1e9)}},
        "pose": {
            "position": {"x": x, "y": y, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)},
        },
    }


class Core:
    """The bridge's logic, apart from its connections: messages in, what to send out.

    ``send(message) -> answer`` is the study server's stream (one JSON message, its answer);
    ``publish(topic, message)`` is rosbridge's. The tracker's latest person nearest the last
    one is the participant; none seen, ``human`` goes as null (the server holds the last).
    """

    def __init__(self, view: dict, send, publish, topics: Topics = Topics()):
        self.send, self.publish, self.topics = send, publish, topics
        self.region = Region(**view["region"])
        self.grid = Grid(self.region)
        self.frame = view["frame"]
        self.trial: dict | None = None
        self.next_step = 0
        self.human: tuple[float, float] | None = None
        self.human_frame: str | None = None
        self.human_seen = False
        self.robot: tuple[float, float, float] | None = None
        self.robot_frame: str | None = None
        self.t: float | None = None
        self.last_sent_t: float | None = None
        self.errors: list[str] = []
        self.decisions: list[dict] = []

    # what rosbridge brings
    def on_people(self, message: dict) -> None:
        people = people_positions(message)
        self.human_frame = (message.get("header") or {}).get("frame_id")
        if not people:
            self.human_seen = False
            return
        if self.human is not None:
            people.sort(key=lambda p: math.dist(p, self.human))
        self.human, self.human_seen = people[0], True
        self.t = stamp_seconds(message.get("header")) or self.t

    def on_pose(self, message: dict) -> None:
        self.robot = pose_of(message)
        self.robot_frame = (message.get("header") or {}).get("frame_id")
        self.t = stamp_seconds(message.get("header")) or self.t

    # what the runner set up
    def follow(self, trial: dict | None) -> None:
        """The runner's current trial (from GET /api/robot/sessions/{id})."""
        if trial is not None and trial["status"] != "running":
            trial = None
        changed = (trial or {}).get("id") != (self.trial or {}).get("id")
        if changed:
            self.publish(self.topics.trial, {"data": json.dumps(
                {"trial": (trial or {}).get("id"), "status": "running" if trial else "idle",
                 "previous": (self.trial or {}).get("id"), "t": self.t})})  # fmt: skip
            self.trial = trial
            self.next_step = trial["next_step"] if trial else 0
            self.last_sent_t = None
            if trial is not None:  # first to the start cell
                start = trial["start"]
                self.publish(
                    self.topics.goal,
                    goal_message(self.frame, start["x"], start["y"], self.region.heading_deg,
                                 self.t or 0.0),
                )  # fmt: skip

    def tick(self) -> None:
        """One beat of the stream: the positions, and a decision when the robot entered the
        next grid row."""
        if self.trial is None or self.robot is None or self.t is None:
            return
        if self.last_sent_t is not None and self.t <= self.last_sent_t:
            return  # nothing newer from the robot
        x, y, _ = self.robot
        body = {
            "trial": self.trial["id"],
            "frame": self.robot_frame or self.frame,
            "unit": "m",
            "t": round(self.t, 6),
            "robot": {"x": x, "y": y},
            "human": {"x": self.human[0], "y": self.human[1]} if self.human_seen else None,
        }
        if self.human_seen and self.human_frame and self.human_frame != body["frame"]:
            body["frame"] = self.human_frame  # the server names the frame it refuses
        self.last_sent_t = self.t
        row = self.grid.cell(*self.grid.to_region(x, y)).row
        if self.next_step <= 4 and row >= self.next_step and (self.human or self.human_seen):
            answer = self.send({"type": "decision", "step": self.next_step, **body})
            if answer.get("type") == "decision":
                self.decisions.append(answer)
                self.next_step += 1
                waypoint = answer["waypoint"]
                self.publish(
                    self.topics.goal,
                    goal_message(self.frame, waypoint["x"], waypoint["y"],
                                 self.region.heading_deg, self.t),
                )  # fmt: skip
                self.publish(self.topics.decision, {"data": json.dumps(
                    {k: answer[k] for k in ("trial", "step", "action", "waypoint",
                                            "probabilities", "te", "robot_cell", "human_cell",
                                            "ideal_human_row", "human_held")} | {"t": self.t}
                )})  # fmt: skip
                return
            self._error(answer)
            return
        answer = self.send({"type": "track", **body})
        if answer.get("type") != "ack":
            self._error(answer)

    def _error(self, answer: dict) -> None:
        detail = answer.get("detail", str(answer))
        self.errors.append(detail)
        if "interrupted" in detail or "not running" in detail:
            self.trial = None  # the runner's next trial will be followed


def run(
    server_url: str,
    session: int,
    token: str,
    ros_host: str,
    ros_port: int,
    topics: Topics = Topics(),
    seconds: float | None = None,
    poll_seconds: float = 0.5,
) -> Core:
    """Bridge rosbridge at ``ros_host:ros_port`` and the study server's session until
    ``seconds`` pass (None: until interrupted). Needs the ``robot`` extra (roslibpy)."""
    import httpx
    import roslibpy
    from websockets.sync.client import connect

    headers = {"Authorization": f"Bearer {token}"}
    base = server_url.rstrip("/")
    # one client for the session's polls: each module-level httpx.get builds an SSL context
    api = httpx.Client(headers=headers, timeout=10)
    state_url = f"{base}/api/robot/sessions/{session}"
    view = api.get(state_url)
    view.raise_for_status()
    view = view.json()
    stream = connect(
        base.replace("http", "ws", 1) + f"/api/robot/sessions/{session}/stream",
        additional_headers=headers,
    )
    lock = threading.Lock()

    def send(message: dict) -> dict:
        with lock:
            stream.send(json.dumps(message))
            return json.loads(stream.recv(timeout=10))

    ros = roslibpy.Ros(host=ros_host, port=ros_port)
    ros.run(timeout=10)
    publishers = {
        name: roslibpy.Topic(ros, name, kind)
        for name, kind in (
            (topics.goal, topics.goal_type),
            (topics.trial, "std_msgs/String"),
            (topics.decision, "std_msgs/String"),
        )
    }
    for publisher in publishers.values():
        publisher.advertise()
    core = Core(view, send, lambda name, msg: publishers[name].publish(roslibpy.Message(msg)),
                topics)  # fmt: skip
    people = roslibpy.Topic(ros, topics.people, topics.people_type)
    pose = roslibpy.Topic(ros, topics.pose, topics.pose_type)
    events = threading.Lock()

    def guarded(handler):
        def receive(message: dict[str, Any]) -> None:
            with events:
                handler(message)

        return receive

    people.subscribe(guarded(core.on_people))
    pose.subscribe(guarded(core.on_pose))
    period = 1.0 / view["stream_hz"]
    stop_at = None if seconds is None else time.monotonic() + seconds
    next_poll = 0.0
    on_term = None
    if threading.current_thread() is threading.main_thread():
        # SIGTERM (a service manager's stop) stops it as Ctrl-C does: a shell's background job
        # starts with SIGINT ignored, and then only SIGTERM reaches it.
        on_term = signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        while stop_at is None or time.monotonic() < stop_at:
            now = time.monotonic()
            if now >= next_poll:
                polled = api.get(state_url).json()
                with events:
                    core.follow(polled["trial"])
                next_poll = now + poll_seconds
            with events:
                core.tick()
            time.sleep(max(0.0, period - (time.monotonic() - now)))
    except KeyboardInterrupt:  # Ctrl-C, SIGINT or SIGTERM: a normal stop
        pass
    finally:
        people.unsubscribe()
        pose.unsubscribe()
        for publisher in publishers.values():
            publisher.unadvertise()
        stream.close()
        ros.close()
        api.close()
        if on_term is not None:
            signal.signal(signal.SIGTERM, on_term)
    return core
