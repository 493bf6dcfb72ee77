"""``corridor robot``: the simulated lab (``simulate``), the ROS bridge (``bridge``) and a
recorded bag read back into trials (``bag``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    robot = subparsers.add_parser(
        "robot",
        help="in-person robot sessions: the simulated lab, the ROS bridge, recorded bags",
        description="In-person robot studies (kind in_person_robot; docs/robot.md).",
    )
    commands = robot.add_subparsers(dest="robot_command", required=True, metavar="COMMAND")
    sim = commands.add_parser(
        "simulate",
        help="a simulated lab runs participants through a robot study over HTTP",
        description="A continuous 10 Hz world (the robot at its pace, smoothed motion, a "
        "walking participant, a leg tracker with noise and dropouts) drives a running robot "
        "study through the robot's API and the trial runner's endpoints. It runs in a "
        "rehearsal study of --trials per policy made from the newest robot study's protocol "
        "(printed, and in --json), so no real study gets rows; its rounds.csv then holds "
        "participants x 2 x trials rows. --study CODE with its own number of trials runs in "
        "that study, the participants flagged as test data.",
    )
    sim.add_argument("--url", required=True, help="the server, e.g. http://127.0.0.1:8000")
    sim.add_argument("--admin-token", required=True, help="the experimenter's token")
    sim.add_argument("--participants", type=int, default=21)
    sim.add_argument("--trials", type=int, default=80, help="trials per policy")
    sim.add_argument("--study", help="the robot study's code (default: the newest)")
    sim.add_argument(
        "--human", choices=("non_te", "noisy"), default="non_te",
        help="the participant's mind: the Non-TE agent, or a noisier person",
    )  # fmt: skip
    sim.add_argument("--hz", type=float, default=10.0, help="the world's and stream's rate")
    sim.add_argument("--tracker-noise", type=float, default=0.04, help="metres (s.d.)")
    sim.add_argument("--dropouts", type=float, default=0.01, help="chance per sample")
    sim.add_argument("--link-drops", type=float, default=0.0, help="chance per trial")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--json", type=Path, help="also write the summary as JSON here")
    sim.add_argument("--export", type=Path, help="also save the study's CSV exports here")
    sim.set_defaults(run=run_simulate)

    bridge = commands.add_parser(
        "bridge",
        help="bridge a robot's rosbridge_server and a session of the policy service",
        description="Subscribes to the people tracker and the robot's pose through rosbridge's "
        "JSON protocol (roslibpy; the optional extra 'robot'), streams them to the study "
        "server, asks for a decision each grid row and publishes the waypoint (docs/robot.md).",
    )
    bridge.add_argument("--url", required=True, help="the study server")
    bridge.add_argument("--session", required=True, type=int, help="the robot session's id")
    bridge.add_argument("--token", required=True, help="the robot session's token")
    bridge.add_argument("--ros-host", default="localhost")
    bridge.add_argument("--ros-port", type=int, default=9090)
    for name, default in (
        ("people", "/people_tracked"), ("people-type", "leg_tracker/PersonArray"),
        ("pose", "/amcl_pose"), ("pose-type", "geometry_msgs/PoseWithCovarianceStamped"),
        ("goal", "/move_base_simple/goal"),
    ):  # fmt: skip
        bridge.add_argument(f"--{name}", default=default, help=f"default {default}")
    bridge.add_argument("--seconds", type=float, help="stop after this long (default: never)")
    bridge.set_defaults(run=run_bridge)

    bag = commands.add_parser(
        "bag",
        help="read a recorded bag (ROS 1 or 2) back into trials",
        description="The trials the bridge published in a bag, with the track recorded beside "
        "them, judged again by the protocol's meet rule (docs/robot.md).",
    )
    bag.add_argument("bag", type=Path, help="a rosbag2 folder or a ROS 1 .bag file")
    bag.add_argument("--protocol", type=Path, required=True, help="the study's protocol file")
    bag.add_argument("--out", type=Path, required=True, help="folder for trials.csv, track.csv")
    bag.add_argument("--people", default="/people_tracked")
    bag.add_argument("--pose", default="/amcl_pose")
    bag.set_defaults(run=run_bag)


def _positive(name: str, value, low=1):
    from corridor import CommandError

    if value < low:
        raise CommandError(f"--{name} must be at least {low}, not {value}")


def run_simulate(args: argparse.Namespace) -> int:
    import httpx

    from corridor import CommandError
    from server.robot.lab import LabError, World, simulate

    _positive("participants", args.participants)
    _positive("trials", args.trials)
    if not 1 <= args.hz <= 50:
        raise CommandError(f"--hz must be within 1..50, not {args.hz}")
    for name in ("dropouts", "link_drops"):
        value = getattr(args, name)
        if not 0 <= value < 1:
            raise CommandError(f"--{name.replace('_', '-')} must be within [0, 1), not {value}")
    world = World(
        hz=args.hz,
        tracker_noise_m=args.tracker_noise,
        dropout_rate=args.dropouts,
        link_drop_rate=args.link_drops,
        human=args.human,
        seed=args.seed,
    )
    try:
        summary = simulate(
            args.url, args.admin_token, args.participants, args.trials, world, args.study
        )
        if args.export:
            _export(args, summary.study)
    except LabError as error:
        raise CommandError(str(error)) from None
    except httpx.HTTPError as error:
        raise CommandError(f"cannot reach {args.url}: {error}") from None
    out = summary.as_dict()
    out["rounds_csv"] = f"{args.url.rstrip('/')}/api/admin/studies/{out['study']}/export/rounds.csv"
    print(
        f"Study {out['study']}: {out['participants']} participants, {out['trials']} trials "
        f"({out['interrupted_attempts']} interrupted attempts repeated), {out['decisions']} "
        f"decisions (p50 {out['decision_ms_p50']} ms, p99 {out['decision_ms_p99']} ms), "
        f"{out['seconds']} s"
    )
    for key, rate in out["success_rate"].items():
        print(f"  success {key}: {rate:.3f}")
    print(
        f"  rounds.csv: {args.url.rstrip('/')}/api/admin/studies/{out['study']}/export/rounds.csv"
    )
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


def _export(args, code: str) -> None:
    import httpx

    args.export.mkdir(parents=True, exist_ok=True)
    headers = {"Authorization": f"Bearer {args.admin_token}"}
    for kind in ("rounds", "turns", "track", "surveys", "participants"):
        r = httpx.get(
            f"{args.url.rstrip('/')}/api/admin/studies/{code}/export/{kind}.csv",
            params={"include_simulated": "true"},
            headers=headers,
            timeout=300,
        )
        r.raise_for_status()
        (args.export / f"{kind}.csv").write_bytes(r.content)


def run_bridge(args: argparse.Namespace) -> int:
    from corridor import CommandError

    try:
        from server.robot.bridge import Topics, run
    except ImportError as error:  # pragma: no cover - the extra missing
        raise CommandError(f"the ROS bridge needs the 'robot' extra: {error}") from None
    topics = Topics(
        people=args.people, people_type=args.people_type, pose=args.pose,
        pose_type=args.pose_type, goal=args.goal,
    )  # fmt: skip
    try:
        core = run(args.url, args.session, args.token, args.ros_host, args.ros_port, topics,
                   args.seconds)  # fmt: skip
    except KeyboardInterrupt:
        return 0
    except Exception as error:  # a connection that failed: one line
        raise CommandError(f"bridge stopped: {type(error).__name__}: {error}") from None
    print(f"{len(core.decisions)} decisions; {len(core.errors)} refused", flush=True)
    for detail in core.errors[:5]:
        print(f"  refused: {detail}", flush=True)
    return 0


def run_bag(args: argparse.Namespace) -> int:
    from corridor import CommandError
    from server.robot.bags import BagError, read_bag, write_trials
    from study_protocol import ProtocolError, load_protocol

    try:
        protocol = load_protocol(args.protocol).protocol
    except ProtocolError as error:
        raise CommandError(str(error)) from None
    if not protocol.is_robot:
        raise CommandError(f"{args.protocol} is a web study's protocol, not a robot study's")
    try:
        trials = read_bag(args.bag, protocol, people=args.people, pose=args.pose)
    except BagError as error:
        raise CommandError(str(error)) from None
    write_trials(trials, args.out)
    print(f"{len(trials)} trials from {args.bag} into {args.out}", flush=True)
    return 0
