"""Recorded sessions read back from bags (ROS 1 ``.bag`` or a rosbag2 folder; ``rosbags``).

A bag recorded during a session (``ros2 bag record`` / ``rosbag record`` of the tracker, the
pose and the bridge's ``/corridor/*`` topics) holds the trials: the bridge's ``/corridor/trial``
messages mark when each trial ran, ``/corridor/decision`` its decisions; the tracker's and the
pose's messages within that span are its track. Each trial's outcome is judged again from its
last positions by the protocol's meet rule, as the server does.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

from server.robot.bridge import people_positions
from server.robot.geometry import Grid
from study_protocol.schema import Protocol

#: leg_tracker's messages, not in the standard type stores (registered for reading and writing).
LEG_TRACKER = {
    "leg_tracker/msg/Person": "geometry_msgs/Pose pose\nuint32 id\n",
    "leg_tracker/msg/PersonArray": "std_msgs/Header header\nleg_tracker/Person[] people\n",
}


class BagError(Exception):
    """A bag that cannot be read into trials (printed as one line)."""


@dataclass
class BagTrial:
    trial: int
    start_t: float
    end_t: float | None = None
    decisions: list[dict] = field(default_factory=list)
    track: list[tuple[float, str, float | None, float | None]] = field(default_factory=list)
    judged_outcome: str | None = None
    human_final: tuple[float, float] | None = None
    robot_final: tuple[float, float] | None = None


def typestore():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    for name, text in LEG_TRACKER.items():
        store.register(get_types_from_msg(text, name))
    return store


def as_dict(message) -> object:
    """A deserialised message as plain dicts and lists (what rosbridge's JSON would hold)."""
    if hasattr(message, "__dataclass_fields__"):
        return {name: as_dict(getattr(message, name)) for name in message.__dataclass_fields__}
    if isinstance(message, list | tuple):
        return [as_dict(v) for v in message]
    if hasattr(message, "tolist"):
        return message.tolist()
    return message


def _stamp(message: dict, fallback_ns: int) -> float:
    stamp = (message.get("header") or {}).get("stamp") or {}
    if "sec" in stamp:
        return stamp["sec"] + stamp.get("nanosec", 0) * 1e-9
    return fallback_ns * 1e-9


def read_bag(
    path: Path, protocol: Protocol, people: str = "/people_tracked", pose: str = "/amcl_pose"
) -> list[BagTrial]:
    """The trials of a bag, each with its decisions, its track and its outcome judged again."""
    from rosbags.highlevel import AnyReader

    if not Path(path).exists():
        raise BagError(f"no bag at {path}")
    grid = Grid(protocol.robot.region)
    trials: dict[int, BagTrial] = {}
    running: BagTrial | None = None
    try:
        with AnyReader([Path(path)], default_typestore=typestore()) as reader:
            wanted = {people, pose, "/corridor/trial", "/corridor/decision"}
            connections = [c for c in reader.connections if c.topic in wanted]
            if not any(c.topic == "/corridor/trial" for c in connections):
                raise BagError(f"{path} has no /corridor/trial topic: not recorded with the bridge")
            for connection, ns, raw in reader.messages(connections=connections):
                message = as_dict(reader.deserialize(raw, connection.msgtype))
                topic = connection.topic
                if topic == "/corridor/trial":
                    event = json.loads(message["data"])
                    t = event.get("t") or ns * 1e-9
                    if running is not None:
                        running.end_t = t
                        running = None
                    if event["status"] == "running":
                        running = trials.setdefault(event["trial"], BagTrial(event["trial"], t))
                elif topic == "/corridor/decision":
                    decision = json.loads(message["data"])
                    if decision["trial"] in trials:
                        trials[decision["trial"]].decisions.append(decision)
                elif running is not None:
                    t = _stamp(message, ns)
                    if topic == people:
                        found = people_positions(message)
                        x, y = found[0] if found else (None, None)
                        running.track.append((t, "human", x, y))
                    else:
                        position = message["pose"].get("pose", message["pose"])["position"]
                        running.track.append((t, "robot", position["x"], position["y"]))
    except BagError:
        raise
    except Exception as error:  # rosbags' own errors: unreadable, unknown types
        raise BagError(f"cannot read {path}: {type(error).__name__}: {error}") from None
    for trial in trials.values():
        final = finish(grid, trial)
        if final is not None:
            trial.human_final, trial.robot_final = final
            trial.judged_outcome = judge(grid, protocol, *final)
    return sorted(trials.values(), key=lambda t: t.start_t)


#: The robot is at the finish line within this many metres of its row's centre.
FINISH_TOLERANCE_M = 0.05


def finish(grid: Grid, trial: BagTrial):
    """(human, robot) positions when the robot reached the finish line after its last
    decision (else at the trial's last positions): what is judged. The span a bag gives a
    trial runs until the bridge saw it end, when the robot may already be driving back."""
    finish_long = grid.centre(0, grid.finish_row)[1] - FINISH_TOLERANCE_M
    human = robot = None
    after = trial.decisions[-1]["t"] if trial.decisions else None
    for t, who, x, y in trial.track:
        if who == "human":
            if x is not None:
                human = (x, y)
            continue
        robot = (x, y)
        arrived = grid.to_region(x, y)[1] >= finish_long
        if human is not None and arrived and (after is None or t >= after):
            return human, robot
    return (human, robot) if human is not None and robot is not None else None


def judge(grid: Grid, protocol: Protocol, human, robot) -> str:
    """meet or pass by the protocol's rule (``service.judge``'s, on frame positions)."""
    h, r = grid.to_region(*human), grid.to_region(*robot)
    rule = protocol.robot.meet
    if rule.rule == "lateral_distance":
        return "meet" if abs(h[0] - r[0]) <= rule.lateral_threshold_m else "pass"
    return "meet" if grid.cell(*h).column == grid.cell(*r).column else "pass"


def write_trials(trials: list[BagTrial], folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "trials.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            ["trial_id", "start_t", "end_t", "decisions", "actions", "judged_outcome",
             "human_x_m", "human_y_m", "robot_x_m", "robot_y_m", "samples"]
        )  # fmt: skip
        for t in trials:
            writer.writerow(
                [t.trial, t.start_t, "" if t.end_t is None else t.end_t, len(t.decisions),
                 "|".join(d["action"] for d in t.decisions), t.judged_outcome or "",
                 *(t.human_final or ("", "")), *(t.robot_final or ("", "")), len(t.track)]
            )  # fmt: skip
    with open(folder / "track.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["trial_id", "t", "who", "x_m", "y_m"])
        for t in trials:
            for sample in t.track:
                writer.writerow([t.trial, *sample])
