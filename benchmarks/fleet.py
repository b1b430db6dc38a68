"""Fleet: N robots (namespaces), each running its four services fed by a replay of recorded scans, each planning a
2 m walk again and again from its own client process, on one router and through a mesh of two routers.

Router A carries every robot's services. Router B is a second ``footstep router --connect A`` (Zenoh's own
router-to-router routing). ``one_router``: the robots' clients on A. ``mesh``: the clients (the operator side) on B,
so every request, reply and feedback message crosses both routers. Both topologies run with the same robots in the
same minutes (phases alternate), so their figures share a machine state; B is connected but idle during
``one_router`` phases. Robots are added as N grows (1, 2, 4, 8), each with params, terrain, planner and step_control
processes on A and a replay of recorded simulated scans of the flat world (``--rate`` Hz, lidar and depth, about
0.6 MB a scan) on its own ``{ns}/terrain/points``; the planners plan in 3D on the maps fused from them. Shared
memory is off everywhere (as between machines).

Per N and topology:
  plans_per_s          plans answered per second, all robots together
  rtt_p50/p95_ms       plan round trip at the client
  overhead_p50/p95_ms  round trip minus the planner's in-process planning_time (Zenoh, codecs, the service shell)
  zenoh_p50_ms         round trip minus the service's own time for the request (service_time): Zenoh and codecs
  router_cpu_per_plan  CPU seconds of the routers on the path (A; A and B for mesh) per plan, from /proc, less
                       what they spend on the scans alone (measured for 4 s before each phase, scans flowing, no
                       plans); router_cpu_per_plan_with_scans keeps that part
  shell_p50_ms         the service's time for a request beyond the planner's planning_time (building the plan)
  queue_p50_ms         in the service from the query's arrival to the start of its planning (part of Zenoh p50)
  status_rtt_p50_ms    round trip of a planner/status query sent right after each plan: the link alone, now
  cpu_share            where the CPU of the processes it started went during the phase (planners, terrain,
                       routers, the robots' clients, the rest: params, step_control, the replays and watchers)
  crosstalk            samples or replies in a robot's namespace that another robot produced (must be 0):
                       feedback for ids its client never sent, terrain updates of a map id its own terrain service
                       does not have, plan replies for another request
Prints a table and, last, one JSON line {"topologies": {"one_router"|"mesh": {N: {...}}}}.
Reproduce: .venv/bin/python benchmarks/fleet.py [--robots 1,2,4,8] [--plans 10] [--rate 2] [--json]
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import zenoh

from benchmarks.stats import percentile_ms
from common.model import codec
from common.model.messages import Feet, Pose, StepPlanRequest
from common.runtime.client import request_once
from common.runtime.router import free_port, wait_port
from common.runtime.zenoh_session import SessionOptions, open_session

SERVICES = ("params", "terrain", "planner", "step_control")
TICK = os.sysconf("SC_CLK_TCK")
_NO_SCOUT = {"multicast": {"enabled": False}, "gossip": {"enabled": False}, "delay": 0}


def say(text: str) -> None:
    print(f"fleet: {text}", file=sys.stderr, flush=True)


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process we started (0 once it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            parts = f.read().rsplit(")", 1)[1].split()
        return (int(parts[11]) + int(parts[12])) / TICK
    except (OSError, IndexError, ValueError):
        return 0.0


class Procs:
    """Every process the benchmark starts, by pid and role; all stopped on exit, Ctrl-C or SIGTERM."""

    def __init__(self, workdir: Path):
        self.workdir = workdir
        self.items: list[tuple[str, subprocess.Popen]] = []
        self.env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
                        PYTHONUNBUFFERED="1", FOOTSTEP_STATE_DIR=str(workdir / "state"))

    def start(self, role: str, args: list[str], log_name: str, pipes: bool = False) -> subprocess.Popen:
        log = open(self.workdir / f"{log_name}.log", "ab")
        try:
            p = subprocess.Popen([sys.executable, *args], cwd=ROOT, env=self.env,
                                 stdout=subprocess.PIPE if pipes else log, stdin=subprocess.PIPE if pipes else None,
                                 stderr=log, start_new_session=True, text=pipes)
        finally:
            log.close()
        self.items.append((role, p))
        return p

    def cpu_by_role(self) -> dict:
        """CPU seconds so far by role (``"client"`` processes by ``("pid", PID)`` instead: they end within a
        phase, and their total comes from ``reap``), plus this process's own (``bench``)."""
        out: dict = {}
        for role, p in self.items:
            key = ("pid", p.pid) if role == "client" else role
            out[key] = out.get(key, 0.0) + cpu_seconds(p.pid)
        out["bench"] = sum(os.times()[:2])
        return out

    def stop_all(self) -> None:
        for _, p in reversed(self.items):
            if p.poll() is None:
                try:
                    p.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 15
        for _, p in reversed(self.items):
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def reap(p: subprocess.Popen, timeout: float = 30.0) -> float:
    """Wait for a child that is ending and return the CPU seconds it used in all (from its rusage)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pid, status, usage = os.wait4(p.pid, os.WNOHANG)
        if pid:
            p.returncode = os.waitstatus_to_exitcode(status)
            return usage.ru_utime + usage.ru_stime
        time.sleep(0.02)
    p.kill()
    p.wait(5)
    return 0.0


def zenoh_config(path: Path, mode: str, listen: list[str] | None = None, connect: list[str] | None = None) -> str:
    cfg: dict = {"mode": mode, "scouting": _NO_SCOUT, "transport": {"shared_memory": {"enabled": False}}}
    if listen:
        cfg["listen"] = {"endpoints": listen}
    if connect:
        cfg["connect"] = {"endpoints": connect}
    path.write_text(json.dumps(cfg))
    return str(path)


def first_field(payload: bytes, name: str) -> object:
    """The value of ``name`` in a msgpack map without decoding the rest (the tiles of a map update)."""
    import msgpack
    u = msgpack.Unpacker(raw=False, strict_map_key=False)
    u.feed(payload)
    try:
        for _ in range(u.read_map_header()):
            key = u.unpack()
            if key == name:
                return u.unpack()
            u.skip()
    except (msgpack.OutOfData, msgpack.UnpackValueError, ValueError, TypeError):
        pass
    return None


def record_scans(n: int) -> list[bytes]:
    """Scans of the flat world from a robot standing at the origin, encoded once, for every replay."""
    from services.terrain.sim_sensor import SimSensor
    sensor = SimSensor("flat")
    sensor.set_feet((0.0, 0.0, 0.0))
    return [codec.encode(sensor.step()) for _ in range(n)]


@dataclass
class Robot:
    """One robot: its namespace, its services' processes, and what the benchmark saw in its namespace."""

    ns: str
    map_ids: set[str] = field(default_factory=set)
    crosstalk: int = 0
    subs: list = field(default_factory=list)
    stop: threading.Event = field(default_factory=threading.Event)
    replay: threading.Thread | None = None


def walk_request(rid: str) -> dict:
    return StepPlanRequest(goal=Pose.from_xyz_rpy(2.0, 0.0, 0.0), start=Feet.from_pose(Pose.from_xyz_rpy(0, 0, 0), 0.22),
                           mode="3d", max_planning_time=2.0, id=rid).to_dict()


class Fleet:
    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.workdir = Path(tempfile.mkdtemp(prefix="fleet-"))
        self.procs = Procs(self.workdir)
        self.ep_a = f"tcp/127.0.0.1:{free_port()}"
        self.ep_b = f"tcp/127.0.0.1:{free_port()}"
        self.cfg_a = zenoh_config(self.workdir / "router-a.json5", "router", listen=[self.ep_a])
        self.cfg_b = zenoh_config(self.workdir / "router-b.json5", "router", listen=[self.ep_b], connect=[self.ep_a])
        self.cfg_svc = zenoh_config(self.workdir / "service.json5", "client", connect=[self.ep_a])
        self.robots: list[Robot] = []
        self.sessions: dict[str, zenoh.Session] = {}
        self.scans = record_scans(4)

    def session(self, where: str) -> zenoh.Session:
        if where not in self.sessions:
            cfg = self.workdir / f"client-{where}.json5"
            ep = self.ep_a if where.startswith("A") else self.ep_b
            self.sessions[where] = open_session(SessionOptions(mode="client", zenoh_config=zenoh_config(
                cfg, "client", connect=[ep]), connect=[ep]))
        return self.sessions[where]

    def start_routers(self) -> None:
        self.router_a = self.procs.start("router_a", ["-m", "common.runtime.router", "--zenoh-config", self.cfg_a],
                                         "router-a")
        time.sleep(0.5)
        self.router_b = self.procs.start("router_b", ["-m", "common.runtime.router", "--zenoh-config", self.cfg_b],
                                         "router-b")
        for ep in (self.ep_a, self.ep_b):
            wait_port(int(ep.rsplit(":", 1)[1]), 15.0)

    def add_robots(self, n: int) -> None:
        """Start robots until there are ``n``: four services each (per-namespace state, no --state-dir), a replay."""
        new = []
        while len(self.robots) < n:
            r = Robot(f"fleet{len(self.robots) + 1}")
            for svc in SERVICES:
                self.procs.start(svc, ["-m", f"services.{svc}", "--zenoh-config", self.cfg_svc, "--connect", self.ep_a,
                                       "--namespace", r.ns], f"{r.ns}-{svc}")
            self.robots.append(r)
            new.append(r)
        if not new:
            return
        say(f"starting {len(new)} robot(s) ({', '.join(r.ns for r in new)}): {4 * len(new)} services")
        s = self.session("A-control")
        t0 = time.monotonic()
        for r in new:
            for svc in SERVICES:
                _wait_alive(s, f"{r.ns}/alive/{svc}", 600)
            r.replay = threading.Thread(target=self._replay, args=(r,), daemon=True, name=f"replay-{r.ns}")
            r.replay.start()
        for r in new:
            _wait(lambda r=r: request_once(s, f"{r.ns}/terrain/status", timeout=5)["known_cells"] > 1000, 120,
                  f"{r.ns}'s terrain map")
            _wait(lambda r=r: request_once(s, f"{r.ns}/planner/status", timeout=5)["terrain_version"] >= 1, 120,
                  f"{r.ns}'s planner replica")
            r.map_ids.add(request_once(s, f"{r.ns}/terrain/status", timeout=5)["map_id"])
            self._watch(r)
        say(f"{len(self.robots)} robot(s) up and mapped in {time.monotonic() - t0:.0f} s")

    def _replay(self, r: Robot) -> None:
        """Publish the recorded scans on the robot's points key at ``--rate`` Hz, from its own session on A."""
        s = self.session(f"A-sensor-{r.ns}")
        pub = s.declare_publisher(f"{r.ns}/terrain/points", congestion_control=zenoh.CongestionControl.BLOCK)
        period = 1.0 / self.args.rate
        i, nxt = 0, time.monotonic()
        enc = zenoh.Encoding(codec.ENCODING_MSGPACK)
        while not r.stop.is_set():
            pub.put(self.scans[i % len(self.scans)], encoding=enc)
            i += 1
            nxt += period
            r.stop.wait(max(0.0, nxt - time.monotonic()))
        pub.undeclare()

    def _watch(self, r: Robot) -> None:
        """Count what arrives in the robot's namespace that is not the robot's own: feedback for requests its
        client did not send (on both routers), map updates of another map id (on A, where the planners take them)."""
        prefix = f"{r.ns}-"

        def on_feedback(sample: zenoh.Sample) -> None:
            try:
                rid = codec.decode(sample.payload.to_bytes(), str(sample.encoding))[0].get("id")
            except (codec.DecodeError, AttributeError):
                rid = None
            if not (isinstance(rid, str) and rid.startswith(prefix)):
                r.crosstalk += 1

        def on_update(sample: zenoh.Sample) -> None:
            if first_field(sample.payload.to_bytes(), "map_id") not in r.map_ids:
                r.crosstalk += 1
        for where in ("A-watch", "B-watch"):
            r.subs.append(self.session(where).declare_subscriber(f"{r.ns}/planner/feedback", on_feedback))
        r.subs.append(self.session("A-watch").declare_subscriber(f"{r.ns}/terrain/update", on_update))

    def phase(self, n: int, topology: str) -> dict:
        """Every one of the first ``n`` robots plans ``--plans`` times from its own client process on A or B."""
        robots = self.robots[:n]
        ep = self.ep_a if topology == "one_router" else self.ep_b
        cfg = zenoh_config(self.workdir / f"client-{topology}.json5", "client", connect=[ep])
        clients = [self.procs.start("client", [str(Path(__file__).resolve()), "--client", r.ns, "--endpoint", ep,
                                               "--zenoh-config", cfg, "--plans", str(self.args.plans),
                                               "--tag", f"{topology}-{n}"], f"{r.ns}-client", pipes=True)
                   for r in robots]
        for c, r in zip(clients, robots):  # each plans until one succeeds (the map reaches the goal), then waits
            line = c.stdout.readline().strip()
            if line != "ready":
                raise RuntimeError(f"{r.ns}'s client did not get ready: {line!r}")
        idle = self._idle_router_rate(topology)
        for r in robots:
            r.crosstalk = 0
        cpu0 = self.procs.cpu_by_role()
        t0 = time.monotonic()
        for c in clients:
            c.stdin.write("go\n")
            c.stdin.flush()
        outs = [json.loads(c.stdout.readline()) for c in clients]
        client_cpu = sum(reap(c) - cpu0.get(("pid", c.pid), 0.0) for c in clients)
        self.procs.items = [(role, p) for role, p in self.procs.items if p not in clients]
        results = [x for o in outs for x in o["results"]]
        failures = [e for o in outs for e in o["failures"]]
        for o, r in zip(outs, robots):
            r.crosstalk += o["crosstalk"]
        wall = time.monotonic() - t0
        time.sleep(0.3)  # the last feedback and updates reach the watchers
        used = {k: v - cpu0.get(k, 0.0) for k, v in self.procs.cpu_by_role().items() if isinstance(k, str)}
        used["client"] = client_cpu
        routers = used.get("router_a", 0.0) + (used.get("router_b", 0.0) if topology == "mesh" else 0.0)
        for_plans = max(0.0, routers - idle * wall)
        total = sum(used.values()) or 1.0
        rtt = [x["rtt"] for x in results]
        over = [x["rtt"] - x["planning_time"] for x in results]
        zen = [x["rtt"] - x["service_time"] for x in results]
        shell = [x["service_time"] - x["planning_time"] for x in results]
        status = [x["status_rtt"] for x in results]
        plans = len(results)
        return {"robots": n, "plans": plans, "failed": len(failures), "failures": sorted(set(failures))[:3],
                "wall_s": round(wall, 2), "plans_per_s": round(plans / wall, 3) if wall > 0 else 0.0,
                "rtt_p50_ms": percentile_ms(rtt, 50, 2), "rtt_p95_ms": percentile_ms(rtt, 95, 2),
                "overhead_p50_ms": percentile_ms(over, 50, 2), "overhead_p95_ms": percentile_ms(over, 95, 2),
                "zenoh_p50_ms": percentile_ms(zen, 50, 2), "zenoh_p95_ms": percentile_ms(zen, 95, 2),
                "planning_p50_ms": percentile_ms([x["planning_time"] for x in results], 50, 1),
                "shell_p50_ms": percentile_ms(shell, 50, 2),
                "status_rtt_p50_ms": percentile_ms(status, 50, 2),
                "queue_p50_ms": percentile_ms([x["queue_time"] for x in results], 50, 2),
                "router_cpu_per_plan_s": round(for_plans / plans, 4) if plans else None,
                "router_cpu_per_plan_with_scans_s": round(routers / plans, 4) if plans else None,
                "router_cpu_s": round(routers, 2), "router_idle_cpu_per_s": round(idle, 4),
                "cpu_share": {k: round(v / total, 3) for k, v in sorted(_group(used).items())},
                "crosstalk": sum(r.crosstalk for r in robots)}

    def _idle_router_rate(self, topology: str, seconds: float = 4.0) -> float:
        """CPU seconds per second the routers on the path spend with the scans flowing and no plan requested: the
        part of their CPU that is the sensors', not the plans'."""
        pids = [self.router_a.pid] + ([self.router_b.pid] if topology == "mesh" else [])
        c0 = sum(cpu_seconds(p) for p in pids)
        time.sleep(seconds)
        return (sum(cpu_seconds(p) for p in pids) - c0) / seconds

    def close(self) -> None:
        for r in self.robots:
            r.stop.set()
        for r in self.robots:
            if r.replay is not None:
                r.replay.join(2.0)
            for s in r.subs:
                try:
                    s.undeclare()
                except Exception:
                    pass
        for s in self.sessions.values():
            try:
                s.close()
            except Exception:
                pass
        self.procs.stop_all()
        if not self.args.keep:
            shutil.rmtree(self.workdir, ignore_errors=True)


def plan_once(session: zenoh.Session, ns: str, rid: str) -> tuple[dict, int]:
    """One plan request and, right after, one planner/status query: (timings or {"error": code}, cross-talk)."""
    t0 = time.perf_counter()
    replies = list(session.get(f"{ns}/planner/plan", payload=codec.encode(walk_request(rid)),
                               encoding=zenoh.Encoding(codec.ENCODING_MSGPACK), timeout=30.0))
    rtt = time.perf_counter() - t0
    foreign = max(0, len(replies) - 1)
    if not replies or replies[0].ok is None:
        body = replies[0].err.payload.to_bytes() if replies else b"no reply"
        try:
            err = codec.decode(body)[0]["error"]["code"]
        except Exception:
            err = body[:40].decode(errors="replace")
        return {"error": str(err)}, foreign
    res, _ = codec.decode(replies[0].ok.payload.to_bytes(), str(replies[0].ok.encoding))
    if (res.get("plan") or {}).get("id") != rid:
        foreign += 1
    st = res["stats"]
    t0 = time.perf_counter()  # a small query to the same planner right after: what the link alone costs now
    list(session.get(f"{ns}/planner/status", timeout=10.0))
    return {"rtt": rtt, "planning_time": float(st["planning_time"]), "service_time": float(st["service_time"]),
            "queue_time": float(st.get("queue_time", 0.0)), "status_rtt": time.perf_counter() - t0}, foreign


def client_main(args: argparse.Namespace) -> int:
    """One robot's client (a process of its own): plans until one succeeds, says ``ready``, waits for ``go``, plans
    ``--plans`` times, prints one JSON line."""
    session = open_session(SessionOptions(mode="client", zenoh_config=args.zenoh_config, connect=[args.endpoint]))
    try:
        deadline = time.monotonic() + 90
        k = 0
        while "error" in plan_once(session, args.client, f"{args.client}-{args.tag}-warm{k}")[0] and \
                time.monotonic() < deadline:
            k += 1
            time.sleep(0.5)
        print("ready", flush=True)
        sys.stdin.readline()
        results, failures, foreign = [], [], 0
        for k in range(args.plans):
            out, f = plan_once(session, args.client, f"{args.client}-{args.tag}-{k}")
            foreign += f
            (failures.append(out["error"]) if "error" in out else results.append(out))
        print(json.dumps({"results": results, "failures": failures, "crosstalk": foreign}), flush=True)
    finally:
        session.close()
    return 0


def _group(used: dict[str, float]) -> dict[str, float]:
    out = {"planners": used.get("planner", 0.0), "terrain": used.get("terrain", 0.0),
           "routers": used.get("router_a", 0.0) + used.get("router_b", 0.0),
           "clients": used.get("client", 0.0),
           "rest": used.get("params", 0.0) + used.get("step_control", 0.0) + used.get("bench", 0.0)}
    return out


def _wait_alive(s: zenoh.Session, key: str, timeout: float) -> None:
    _wait(lambda: any(r.ok is not None for r in s.liveliness().get(key, timeout=1.0)), timeout, key)


def _wait(pred, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if pred():
                return
        except Exception:
            pass
        time.sleep(0.25)
    raise TimeoutError(f"waited {timeout:g} s for {what}")


def table(out: dict) -> str:
    cols = ("plans_per_s", "planning_p50_ms", "rtt_p50_ms", "rtt_p95_ms", "overhead_p50_ms", "overhead_p95_ms",
            "zenoh_p50_ms", "queue_p50_ms", "shell_p50_ms", "status_rtt_p50_ms", "router_cpu_per_plan_s", "router_cpu_per_plan_with_scans_s", "crosstalk",
            "failed")
    lines = ["| topology | N | plans/s | planning p50 ms | RTT p50 ms | RTT p95 ms | overhead p50 ms | overhead p95 ms "
             "| Zenoh p50 ms | queue p50 ms | shell p50 ms | status RTT p50 ms | router CPU s/plan | (with scans) | cross-talk | failed "
             "| CPU: planners/terrain/routers/clients/rest |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for topo, per_n in out["topologies"].items():
        for n, row in per_n.items():
            share = row["cpu_share"]
            lines.append(f"| {topo} | {n} | " + " | ".join(str(row[c]) for c in cols)
                         + f" | {share['planners']:.0%}/{share['terrain']:.0%}/{share['routers']:.0%}/"
                           f"{share['clients']:.0%}/{share['rest']:.0%} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", default="1,2,4,8", help="fleet sizes, ascending (default: %(default)s)")
    p.add_argument("--plans", type=int, default=10, help="measured plans per robot per phase (default: %(default)s)")
    p.add_argument("--rate", type=float, default=2.0, help="scans per second per robot (default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print only the JSON line on stdout")
    p.add_argument("--keep", action="store_true", help="keep the work directory (logs, per-namespace state)")
    p.add_argument("--client", default=None, help=argparse.SUPPRESS)  # a robot's client process: its namespace
    p.add_argument("--endpoint", default=None, help=argparse.SUPPRESS)
    p.add_argument("--zenoh-config", default=None, help=argparse.SUPPRESS)
    p.add_argument("--tag", default="", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.client:
        return client_main(args)
    sizes = sorted({int(x) for x in args.robots.split(",") if x.strip()})
    fleet = Fleet(args)

    def on_term(*_):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, on_term)
    out: dict = {"topologies": {"one_router": {}, "mesh": {}}}
    t_start = time.monotonic()
    try:
        fleet.start_routers()
        for i, n in enumerate(sizes):
            fleet.add_robots(n)
            order = ("one_router", "mesh") if i % 2 == 0 else ("mesh", "one_router")
            for topo in order:
                say(f"N={n} {topo}: {n} x {args.plans} plans")
                row = fleet.phase(n, topo)
                out["topologies"][topo][n] = row
                say(f"N={n} {topo}: {row['plans_per_s']} plans/s, RTT p50 {row['rtt_p50_ms']} ms, overhead p50 "
                    f"{row['overhead_p50_ms']} ms, cross-talk {row['crosstalk']}, failed {row['failed']}")
    except KeyboardInterrupt:
        say("interrupted: stopping every process it started")
    finally:
        fleet.close()
    out["machine"] = {"cores": os.cpu_count(), "load_avg_1m_at_end": round(os.getloadavg()[0], 2),
                      "seconds": round(time.monotonic() - t_start, 1)}
    out["command"] = "benchmarks/fleet.py " + " ".join(argv if argv is not None else sys.argv[1:])
    if not args.json:
        print(table(out))
        print(f"reproduce: .venv/bin/python {out['command']}  ({out['machine']['cores']} cores, "
              f"{out['machine']['seconds']:.0f} s)")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
