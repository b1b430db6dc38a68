"""``footstep sim-sensor --scenario mixed --rate 5``: publish simulated scans of a scenario on {ns}/terrain/points.

The sensor follows the robot: it sits on the head above the feet last seen on ``{ns}/robot/feet`` (the start
feet at the origin until then) and alternates spinning-lidar revolutions with depth-camera frames; the head
pitches between camera frames, looking ahead and then down at the feet.
"""
from __future__ import annotations

import argparse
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
from common.sim.worlds import SCENARIOS, make_world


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
        self.world = make_world(scenario)
        self.feet: Any = (0.0, 0.0, 0.0)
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
        with self.lock:
            self.feet = feet

    def step(self) -> dict[str, Any]:
        with self.lock:
            feet = self.feet
        name, model = self.models[self.seq % len(self.models)]
        pose = sensor_pose_for_feet(feet)
        pts, origin = scan(self.world, pose, model, self.rng, revolution=self.seq)
        msg = points_message(pts, origin, self.seq, name, pose.yaw, model.footprint)
        self.seq += 1
        return msg


def default_mode(args: argparse.Namespace, argv: list[str]) -> None:
    """Without an explicit --mode, be a client of the router (peers reach each other through a router only with
    gossip, which is off), or a peer when only --listen endpoints are given."""
    if not any(a == "--mode" or a.startswith("--mode=") for a in argv):
        args.mode = "peer" if args.listen and not args.connect else "client"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="footstep sim-sensor", description=__doc__.splitlines()[0])
    add_session_args(p)
    p.add_argument("--scenario", default="mixed", choices=sorted(SCENARIOS))
    p.add_argument("--rate", type=float, default=5.0, help="scans per second")
    p.add_argument("--sensors", default="lidar,depth", help="comma-separated: lidar, depth")
    p.add_argument("--noise-scale", type=float, default=1.0, help="multiplies the sensors' range noise")
    p.add_argument("--artefacts", type=float, default=0.0, metavar="FRACTION",
                   help="add real-sensor artefacts: this fraction of spurious returns (dust, reflections) and "
                        "mixed pixels at depth discontinuities (0: off; try 0.02)")
    p.add_argument("--count", type=int, default=0, help="stop after this many scans (0: run until stopped)")
    p.add_argument("--seed", type=int, default=0)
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
