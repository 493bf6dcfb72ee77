"""A tiny rosbridge_server stand-in for the bridge's tests: rosbridge's JSON protocol over a
WebSocket (the ``subscribe``, ``advertise``, ``publish``, ``unsubscribe`` and ``unadvertise``
ops of rosbridge v2), and a simulated lab behind it publishing a leg tracker's people and the
robot's pose at 10 Hz, the robot driving toward each goal the bridge publishes. Every message
either way is kept with its time, for a test to write into a bag."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import threading
import time

import websockets

from bots.local import free_port

ROW_M, COLUMN_M, LENGTH = 6.5 / 11, 2.5 / 5, 6.5


class Rosbridge:
    def __init__(self):
        self.port = free_port()
        self.subscribers: dict[str, set] = {}
        self.advertised: dict[str, str] = {}
        self.received: list[dict] = []  # ops from clients
        self.log: list[tuple[str, str, dict, float]] = []  # (topic, type, msg, t) both ways
        self.on_publish = lambda topic, msg: None
        self.loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> Rosbridge:
        self._thread.start()
        self._ready.wait(10)
        return self

    def __exit__(self, *exc) -> None:
        self.loop.call_soon_threadsafe(self._stop.set_result, None)
        self._thread.join(10)

    def _run(self) -> None:
        asyncio.set_event_loop(self.loop)
        self.loop.run_until_complete(self._serve())

    async def _serve(self) -> None:
        self._stop = self.loop.create_future()
        async with websockets.serve(self._client, "127.0.0.1", self.port):
            self._ready.set()
            await self._stop

    async def _client(self, ws) -> None:
        try:
            async for text in ws:
                op = json.loads(text)
                self.received.append(op)
                kind, topic = op.get("op"), op.get("topic")
                if kind == "subscribe":
                    self.subscribers.setdefault(topic, set()).add(ws)
                elif kind == "unsubscribe":
                    self.subscribers.get(topic, set()).discard(ws)
                elif kind == "advertise":
                    self.advertised[topic] = op["type"]
                elif kind == "publish":
                    self.log.append((topic, self.advertised.get(topic, ""), op["msg"], time.time()))
                    self.on_publish(topic, op["msg"])
                    await self._deliver(topic, op["msg"])
        except websockets.ConnectionClosed:
            pass
        finally:
            for subscribers in self.subscribers.values():
                subscribers.discard(ws)

    async def _deliver(self, topic: str, msg: dict) -> None:
        text = json.dumps({"op": "publish", "topic": topic, "msg": msg})
        for ws in list(self.subscribers.get(topic, ())):
            with contextlib.suppress(websockets.ConnectionClosed):
                await ws.send(text)

    def publish(self, topic: str, kind: str, msg: dict) -> None:
        """Publish as a node on the robot would (the tracker, the localisation)."""
        self.log.append((topic, kind, msg, time.time()))
        asyncio.run_coroutine_threadsafe(self._deliver(topic, msg), self.loop)


def header(t: float, frame: str = "corridor") -> dict:
    return {"stamp": {"secs": int(t), "nsecs": int((t % 1) * 1e9)}, "frame_id": frame}


class World:
    """The lab at 10 Hz: the robot drives toward the bridge's latest goal (1.2 m/s at most),
    the participant walks level with it down their start column."""

    def __init__(self, bridge: Rosbridge, hz: float = 10.0, speed: float = 1.2):
        self.bridge, self.hz, self.speed = bridge, hz, speed
        self.robot = [1.25, ROW_M / 2]
        self.goal = None
        self.human_column = 2
        self.tracker_frame = "corridor"
        self.lost = False  # the tracker sees nobody
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        bridge.on_publish = self._published

    def _published(self, topic: str, msg: dict) -> None:
        if topic == "/move_base_simple/goal":
            self.goal = (msg["pose"]["position"]["x"], msg["pose"]["position"]["y"])

    def place(self, robot_column: int, human_column: int) -> None:
        self.robot = [(robot_column + 0.5) * COLUMN_M, ROW_M / 2]
        self.human_column, self.goal = human_column, None

    def __enter__(self) -> World:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5)

    def _run(self) -> None:
        dt = 1 / self.hz
        while not self._stop.wait(dt):
            if self.goal is not None:
                dx, dy = self.goal[0] - self.robot[0], self.goal[1] - self.robot[1]
                distance = math.hypot(dx, dy)
                step = min(distance, self.speed * dt)
                if distance > 1e-9:
                    self.robot[0] += dx / distance * step
                    self.robot[1] += dy / distance * step
            t = time.time()
            self.bridge.publish(
                "/amcl_pose",
                "geometry_msgs/PoseWithCovarianceStamped",
                {"header": header(t), "pose": {"pose": {
                    "position": {"x": self.robot[0], "y": self.robot[1], "z": 0.0},
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.7071, "w": 0.7071},
                }, "covariance": [0.0] * 36}},
            )  # fmt: skip
            human_y = max(LENGTH - self.robot[1], 5.5 * ROW_M)
            people = [] if self.lost else [{"id": 1, "pose": {
                "position": {"x": (self.human_column + 0.5) * COLUMN_M, "y": human_y, "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}]  # fmt: skip
            self.bridge.publish(
                "/people_tracked",
                "leg_tracker/PersonArray",
                {"header": header(t, self.tracker_frame), "people": people},
            )
