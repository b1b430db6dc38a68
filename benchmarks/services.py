"""Service overheads: what Zenoh adds to a plan request, and how fast an activated parameter set takes effect.

With ``--secure`` it measures only the plan request's Zenoh overhead, in a plain and a secured deployment side by
side (TLS with mutual TLS and access control, each process under its own certificate), alternating the same
request between them so both medians come from the same minutes of a noisy machine; shared memory is off in both
(as between machines): .venv/bin/python benchmarks/services.py --secure [--runs N] [--json]

Starts a router, the params service and the planner service as separate processes on loopback, then measures
  zenoh_overhead_ms   round trip of a plan request minus the time the service spent on it (its own clock)
  activate_to_plan_ms from the activate request to the reply of the first plan made with the new set
  activate_to_applied from the activate request to the planner's report on {ns}/params/applied/planner
  load                --load N plan requests sent at once: how many got a plan, BUSY, anything else, or were
                      lost (no answer), and the median latency of each kind
Reproduce: .venv/bin/python benchmarks/services.py [--json] [--runs N] [--load N]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.stats import p95
from common.apps.params_cli import AppliedReports
from common.model.messages import Feet, Pose, StepPlanRequest
from common.runtime.client import FootstepClient
from tests.procs import Router, spawn, stop, stop_stack, wait_alive
from tests.reliability.load import concurrent_plans

NS = "bench"


def plan_request(goal: tuple[float, float, float]) -> dict:
    start = Feet.from_pose(Pose.from_xyz_rpy(0, 0, 0), 0.22)
    return StepPlanRequest(goal=Pose.from_xyz_rpy(goal[0], goal[1], 0, yaw=goal[2]), start=start, mode="2d",
                           max_planning_time=0.5, first_solution_only=True).to_dict()


def _write_config(path: Path, cfg: dict) -> str:
    cfg.setdefault("transport", {})["shared_memory"] = {"enabled": False}
    path.write_text(json.dumps(cfg))
    return str(path)


def tls_vs_plain(runs: int) -> dict:
    """Median and p95 Zenoh overhead of one plan request, plain TCP and TLS, requests alternating between the two.

    A ``planner/status`` round trip (small request and reply, no planning) follows each plan request: the least
    noisy view of what the link itself costs.
    """
    from common.runtime.zenoh_session import SessionOptions, open_session
    from common.security import certs, zenoh_configs
    from tests.procs import free_port, wait_port

    root = Path(tempfile.mkdtemp(prefix="bench-tls-"))
    certs.init(root)
    eps = {"plain": f"tcp/127.0.0.1:{free_port()}", "tls": f"tls/127.0.0.1:{free_port()}"}
    procs, sessions, clients = [], [], {}
    try:
        for kind, ep in eps.items():
            for name in ("router", "params", "planner", "operator"):
                if kind == "tls":
                    cfg = (zenoh_configs.router_config(root, [ep], [NS]) if name == "router"
                           else zenoh_configs.client_config(root, name, [ep]))
                else:
                    cfg = {"mode": "router" if name == "router" else "client",
                           "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}, "delay": 0},
                           ("listen" if name == "router" else "connect"): {"endpoints": [ep]}}
                conf = _write_config(root / f"{kind}-{name}.json5", cfg)
                if name == "router":
                    procs.append(spawn(["-m", "common.runtime.router", "--zenoh-config", conf]))
                    wait_port(int(ep.rsplit(":", 1)[1]))
                elif name == "operator":
                    sessions.append(open_session(SessionOptions(namespace=NS, zenoh_config=conf)))
                    clients[kind] = FootstepClient(sessions[-1], NS)
                else:
                    extra = ["--state-dir", str(root / f"{kind}-state")] if name == "params" else []
                    procs.append(spawn(["-m", f"services.{name}", "--zenoh-config", conf, "--namespace", NS, *extra]))
        for c in clients.values():
            wait_alive(c.session, f"{NS}/alive/params", 60)
            wait_alive(c.session, f"{NS}/alive/planner", 60)
        req = plan_request((1.0, 0.0, 0.0))
        for c in clients.values():
            for _ in range(5):
                c.plan(req)
        samples: dict[str, list[float]] = {k: [] for k in clients}
        status: dict[str, list[float]] = {k: [] for k in clients}
        for i in range(runs):
            for kind, c in (list(clients.items()) if i % 2 == 0 else list(clients.items())[::-1]):
                t0 = time.perf_counter()
                res = c.plan(req)
                samples[kind].append((time.perf_counter() - t0 - res["stats"]["service_time"]) * 1000.0)
                t0 = time.perf_counter()
                c.request("planner/status")
                status[kind].append((time.perf_counter() - t0) * 1000.0)
    finally:
        for s in sessions:
            s.close()
        for p in reversed(procs):
            stop(p)
    out: dict = {k: {"median": statistics.median(v), "p95": p95(v)} for k, v in samples.items()}
    out["status_round_trip_ms"] = {k: {"median": statistics.median(v), "p95": p95(v)} for k, v in status.items()}
    out["tls_minus_plain_median_ms"] = out["tls"]["median"] - out["plain"]["median"]
    out["ratio"] = out["tls"]["median"] / out["plain"]["median"]
    return out


def secure_main(args: argparse.Namespace) -> int:
    """``--secure``: the table and JSON of ``tls_vs_plain``."""
    cmp = tls_vs_plain(args.runs)
    print(f"command: .venv/bin/python benchmarks/services.py --secure --runs {args.runs}")
    print(f"{'metric':<22} {'median ms':>10} {'p95 ms':>10} {'target':>10}")
    for name in ("plain", "tls"):
        print(f"{'zenoh_overhead_' + name:<22} {cmp[name]['median']:>10.2f} {cmp[name]['p95']:>10.2f} {'<= 5':>10}")
    for name in ("plain", "tls"):
        st = cmp["status_round_trip_ms"][name]
        print(f"{'status_round_trip_' + name:<22} {st['median']:>10.2f} {st['p95']:>10.2f} {'-':>10}")
    print(f"{args.runs} requests each, alternating (order swapped each round), shared memory off: TLS adds "
          f"{cmp['tls_minus_plain_median_ms']:.2f} ms to the median, ratio {cmp['ratio']:.2f}")
    if args.json:
        print(json.dumps({"tls_vs_plain": cmp}))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    ap.add_argument("--secure", action="store_true", help="only the overhead, plain and TLS side by side")
    ap.add_argument("--runs", type=int, default=50, help="plan requests for the overhead (default: 50)")
    ap.add_argument("--swaps", type=int, default=6, help="activations measured (default: 6)")
    ap.add_argument("--load", type=int, default=100, help="concurrent plan requests of the load test (default: 100)")
    args = ap.parse_args(argv)
    if args.secure:
        return secure_main(args)
    router = Router()
    state = tempfile.mkdtemp(prefix="bench-services-")
    procs = [spawn(["-m", "services.params", "--connect", router.endpoint, "--namespace", NS, "--state-dir", state]),
             spawn(["-m", "services.planner", "--connect", router.endpoint, "--namespace", NS])]
    session = router.session()
    try:
        wait_alive(session, f"{NS}/alive/params")
        wait_alive(session, f"{NS}/alive/planner")
        client = FootstepClient(session, NS)
        req = plan_request((1.0, 0.0, 0.0))
        for _ in range(5):
            client.plan(req)
        overhead = []
        for _ in range(args.runs):
            t0 = time.perf_counter()
            res = client.plan(req)
            rt = time.perf_counter() - t0
            overhead.append((rt - res["stats"]["service_time"]) * 1000.0)
        swaps, confirmed = [], []
        names = ["rtr", "default"]
        for i in range(args.swaps):
            target = names[i % 2]
            t0 = time.perf_counter()
            client.request("params/activate", {"role": "planner", "name": target})
            while True:
                res = client.plan(req)
                if res["plan"]["parameter_set"] == target:
                    break
            swaps.append((time.perf_counter() - t0) * 1000.0)
        reports = AppliedReports(client)
        for i in range(args.swaps):
            target = names[i % 2]
            t0 = time.perf_counter()
            ps = client.request("params/activate", {"role": "planner", "name": target})["parameter_set"]
            if reports.wait(["planner"], target, int(ps["revision"]), 10.0)["planner"]:
                confirmed.append((time.perf_counter() - t0) * 1000.0)
        reports.close()
        load = concurrent_plans(client, plan_request((1.0, 0.0, 0.0)) | {"max_planning_time": 2.0}, args.load)
    finally:
        stop_stack(session, procs, router)
    out = {"zenoh_overhead_ms": {"median": statistics.median(overhead), "p95": p95(overhead)},
           "activate_to_plan_ms": {"median": statistics.median(swaps), "p95": p95(swaps)}, "load": load,
           "activate_to_applied_ms": {"median": statistics.median(confirmed) if confirmed else None,
                                      "p95": p95(confirmed) if confirmed else None, "confirmed": len(confirmed),
                                      "of": len(swaps)}}
    print("command: .venv/bin/python benchmarks/services.py")
    print(f"{'metric':<22} {'median ms':>10} {'p95 ms':>10} {'target':>10}")
    print(f"{'zenoh_overhead':<22} {out['zenoh_overhead_ms']['median']:>10.2f} {out['zenoh_overhead_ms']['p95']:>10.2f}"
          f" {'<= 5':>10}")
    print(f"{'activate_to_plan':<22} {out['activate_to_plan_ms']['median']:>10.1f} "
          f"{out['activate_to_plan_ms']['p95']:>10.1f} {'<= 200':>10}")
    ap_ = out["activate_to_applied_ms"]
    if ap_["median"] is not None:
        print(f"{'activate_to_applied':<22} {ap_['median']:>10.1f} {ap_['p95']:>10.1f} {'-':>10}"
              f"   ({ap_['confirmed']} of {ap_['of']} confirmed by the planner's report)")
    print(f"\nload: {load['requests']} concurrent plan requests (planner queue 4) in {load['wall_s']:.2f} s, "
          f"{load['lost']} lost (target 0)")
    print(f"{'answer':<22} {'count':>10} {'median ms':>10} {'max ms':>10}")
    for kind, n in sorted(load["counts"].items()):
        print(f"{kind:<22} {n:>10} {load['median_ms'][kind]:>10.1f} {load['max_ms'][kind]:>10.1f}")
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
