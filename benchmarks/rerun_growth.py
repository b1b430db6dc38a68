"""How fast a ``footstep up --rerun save`` recording grows while the robot walks with the sensor scanning.

Starts the router and the four services (the launcher of ``footstep up``, recording through its Rerun proxy),
the simulated sensor (``footstep sim-sensor``, following the robot's feet) and walks the robot across a
scenario, planning and replanning as ``footstep demo`` does, for about ``--seconds``. Then it stops everything
and reports the finished recording's size per minute of scanning (and the proxy's raw stream before it is compacted),
and the largest chunk per entity group (uncompressed Arrow bytes, as RrdReader gives them).
Reproduce: .venv/bin/python benchmarks/rerun_growth.py [--seconds 25] [--scenario flat] [--json]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.rerun.walk_recording import measure


def mesh_cost(scenario: str = "mixed", runs: int = 3) -> dict[str, float]:
    """What meshing costs the terrain worker: ms and bytes per tile over a ground-truth map of a scenario."""
    import time

    import numpy as np

    from common.sim.worlds import make_world, rasterize
    from services.terrain.rerun_view import tile_mesh

    m = rasterize(make_world(scenario), 0.02, (-4.0, 12.0), (-6.0, 6.0))
    tiles = [(r, c) for r in range(m.tile_grid_shape[0]) for c in range(m.tile_grid_shape[1])]
    best = float("inf")
    for _ in range(runs):
        t0 = time.perf_counter()
        meshes = [tile_mesh(m, r, c, 2) for r, c in tiles]
        best = min(best, time.perf_counter() - t0)
    sizes = [x.nbytes for x in meshes if len(x.triangles)]
    return {"tiles": len(tiles), "ms_per_tile": round(best / len(tiles) * 1e3, 3),
            "kb_per_tile": round(float(np.mean(sizes)) / 1e3, 1) if sizes else 0.0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=25.0, help="length of the run (default: %(default)s)")
    ap.add_argument("--scenario", default="flat", help="sim world (default: %(default)s)")
    ap.add_argument("--speed", type=float, default=1.0, help="simulated step time factor (default: %(default)s)")
    ap.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    args = ap.parse_args(argv)
    r = measure(args.seconds, args.scenario, args.speed)
    r["mesh"] = mesh_cost()
    print(f"recording {r['recording']}: {r['bytes'] / 1e6:.2f} MB in {r['seconds']} s "
          f"= {r['mb_per_min']} MB/min (raw proxy stream at the end {r['raw_mb_per_min']} MB/min; {r['legs']} walk "
          f"legs, robot ends at x = {r['end_x']})")
    print(f"{'entity group':<34} {'chunks':>7} {'max chunk':>11} {'total':>11}")
    for g, v in sorted(r["chunks"].items(), key=lambda kv: -kv[1]["total_bytes"]):
        print(f"{g:<34} {v['chunks']:>7} {v['max_bytes'] / 1e3:>9.1f}kB {v['total_bytes'] / 1e6:>9.2f}MB")
    print(f"meshing (mixed world, 4 cm mesh): {r['mesh']['ms_per_tile']} ms and {r['mesh']['kb_per_tile']} kB "
          f"per tile, {r['mesh']['tiles']} tiles")
    print("raw stream (s, MB): " + " ".join(f"{t:.0f}:{b / 1e6:.1f}" for t, b in r["raw_samples"][::5]))
    print(f"reproduce: .venv/bin/python benchmarks/rerun_growth.py --seconds {args.seconds} "
          f"--scenario {args.scenario} --speed {args.speed}")
    if args.json:
        print(json.dumps({k: v for k, v in r.items() if k != "raw_samples"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
