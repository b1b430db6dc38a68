"""``footstep sim-sensor --scenario mixed --rate 5``: publish simulated scans of a scenario on {ns}/terrain/points.

The sensor follows the robot: it sits on the head above the feet last seen on ``{ns}/robot/feet`` (the start
feet at the origin until then) and alternates spinning-lidar revolutions with depth-camera frames; the head
pitches between camera frames, looking ahead and then down at the feet.

A scenario with late obstacles (``flat_late_box``) grows its boxes once their trigger fires: the steps landed
(one per change of ``robot/feet``) or the seconds since the first scan. Each appearance is printed as one line
``sim-sensor: appeared {json}`` with the box, the steps and the seconds, so a benchmark can judge the walk
against the same ground truth (``World.with_late``).
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from typing import Any

import numpy as np
import zenoh

from common.model import codec
from common.runtime.zenoh_session import add_session_args, open_session, options_from_args
from common.sim.lidar import SpinningLidar, head_cameras, scan, sensor_pose_for_feet, with_artefacts
from common.sim.worlds import make_world, scenario_names


def points_message(points: np.ndarray, origin: np.ndarray, seq: int, sensor: str, yaw: float = 0.0,
                   footprint: float | None = None) -> dict[str, Any]:
    """A terrain_points message (the orientation carries the sensor's heading)."""
    pts = np.ascontiguousarray(points, np.float32)
    packed = pts if pts.size else {"dtype": "float32", "shape": [0, 3], "data": b""}
    msg = {"points": packed, "origin": [float(v) for v in origin],
           "orientation": [0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2))],
           "stamp": time.time(), "frame": "world", "sensor": sensor, "seq": int(seq)}
    if footprint is not None:
        msg["footprint"] = float(footprint)
    return msg


class SimSensor:
    """Scans a world from the pose of the latest feet; `step()` produces the next message."""

    def __init__(self, scenario: str, sensors: tuple[str, ...] = ("lidar", "depth"), noise_scale: float = 1.0,
                 seed: int = 0, artefacts: float = 0.0):
        self.base = make_world(scenario)
        self.world = self.base.at(0, 0.0, seed)
        self.seed = seed
        self.feet: Any = (0.0, 0.0, 0.0)
        self.steps = 0
        self.t0: float | None = None
        self.appeared: list[dict[str, Any]] = []
        self._shown: list[int] = []
        self.rng = np.random.default_rng(seed)
        self.models = []
        lidar = SpinningLidar()
        lidar.noise *= noise_scale
        cams = head_cameras()
        for cam in cams:
            cam.noise *= noise_scale
        for cam in cams if "depth" in sensors else [None]:  # lidar, camera ahead, lidar, camera down
            if "lidar" in sensors:
                self.models.append(("lidar", lidar))
            if cam is not None:
                self.models.append(("depth", cam))
        if not self.models:
            raise ValueError("at least one of lidar, depth")
        if artefacts > 0:
            self.models = [(n, with_artefacts(m, spurious=artefacts)) for n, m in self.models]
        self.seq = 0
        self.lock = threading.Lock()

    def set_feet(self, feet: Any) -> None:
        """The robot's latest feet; a change of either foot counts as one landed step."""
        with self.lock:
            if _moved(self.feet, feet):
                self.steps += 1
            self.feet = feet

    def update_world(self, now: float | None = None) -> list[dict[str, Any]]:
        """Add the late boxes whose trigger fired; what appeared now (box, steps and seconds at that moment)."""
        now = time.monotonic() if now is None else now
        if self.t0 is None:
            self.t0 = now
        with self.lock:
            steps = self.steps
        due = self.base.appeared(steps, now - self.t0)
        if due == self._shown:
            return []
        new = [i for i in due if i not in self._shown]
        self._shown = due
        self.world = self.base.with_late(due, self.seed)
        out = [dict(self.base.late[i].describe(self.seed, i), index=i, steps=steps, elapsed_s=round(now - self.t0, 3))
               for i in new]
        self.appeared.extend(out)
        return out

    def step(self) -> dict[str, Any]:
        with self.lock:
            feet = self.feet
        if self.base.late:
            for event in self.update_world():
                print(f"sim-sensor: appeared {json.dumps(event)}", flush=True)
        name, model = self.models[self.seq % len(self.models)]
        pose = sensor_pose_for_feet(feet)
        pts, origin = scan(self.world, pose, model, self.rng, revolution=self.seq)
        msg = points_message(pts, origin, self.seq, name, pose.yaw, model.footprint)
        self.seq += 1
        return msg


def _xy_of(feet: Any) -> np.ndarray | None:
    """Both feet's x, y and quaternion z, w as one vector, from a feet dict (None for anything else)."""
    try:
        return np.array([v for leg in ("left", "right") for v in
                         (*feet[leg]["pose"]["position"][:2], *feet[leg]["pose"]["orientation"][2:])], float)
    except (KeyError, TypeError, IndexError):
        return None


def _moved(before: Any, after: Any, tol: float = 1e-4) -> bool:
    """Whether a foot moved between two feet messages (robot/feet repeats the same feet between steps)."""
    a, b = _xy_of(before), _xy_of(after)
    return a is not None and b is not None and bool(np.abs(a - b).max() > tol)


def default_mode(args: argparse.Namespace, argv: list[str]) -> None:
    """Without an explicit --mode, be a client of the router (peers reach each other through a router only with
    gossip, which is off), or a peer when only --listen endpoints are given."""
    if not any(a == "--mode" or a.startswith("--mode=") for a in argv):
        args.mode = "peer" if args.listen and not args.connect else "client"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="footstep sim-sensor", description=__doc__.splitlines()[0])
    add_session_args(p)
    p.add_argument("--scenario", default="mixed", choices=scenario_names())
    p.add_argument("--rate", type=float, default=5.0, help="scans per second")
    p.add_argument("--sensors", default="lidar,depth", help="comma-separated: lidar, depth")
    p.add_argument("--noise-scale", type=float, default=1.0, help="multiplies the sensors' range noise")
    p.add_argument("--artefacts", type=float, default=0.0, metavar="FRACTION",
                   help="add real-sensor artefacts: this fraction of spurious returns (dust, reflections) and "
                        "mixed pixels at depth discontinuities (0: off; try 0.02)")
    p.add_argument("--count", type=int, default=0, help="stop after this many scans (0: run until stopped)")
    p.add_argument("--seed", type=int, default=0, help="the range noise's seed, and where a late box lands")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    default_mode(args, argv)
    opts = options_from_args(args)
    session = open_session(opts)
    ns = opts.namespace
    sensor = SimSensor(args.scenario, tuple(s.strip() for s in args.sensors.split(",") if s.strip()),
                       args.noise_scale, args.seed, args.artefacts)

    def on_feet(sample: Any) -> None:
        try:
            obj, _ = codec.decode(sample.payload.to_bytes(), str(sample.encoding))
            sensor.set_feet(obj.get("feet", obj) if isinstance(obj, dict) else obj)
        except Exception:
            pass

    sub = session.declare_subscriber(f"{ns}/robot/feet", on_feet)
    pub = session.declare_publisher(f"{ns}/terrain/points")
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    period = 1.0 / max(args.rate, 1e-3)
    print(f"sim-sensor: {args.scenario} at {args.rate} Hz on {ns}/terrain/points", flush=True)
    try:
        next_t = time.monotonic()
        while not stop.is_set():
            msg = sensor.step()
            pub.put(codec.encode(msg), encoding=zenoh.Encoding(codec.ENCODING_MSGPACK))
            if args.count and sensor.seq >= args.count:
                break
            next_t += period
            stop.wait(max(0.0, next_t - time.monotonic()))
    finally:
        sub.undeclare()
        pub.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
