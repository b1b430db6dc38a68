"""A replica in its own process: prints `version map_id known_cells` whenever its map changes (for the tests)."""
import sys
import threading
import time

import numpy as np

from common.runtime.zenoh_session import open_session, session_options
from common.terrain.terrain_replica import TerrainReplica


def main() -> None:
    endpoint, ns = sys.argv[1], sys.argv[2]
    session = open_session(session_options(connect=endpoint, mode="client", namespace=ns))
    changed = threading.Event()
    replica = TerrainReplica(session, ns, on_update=lambda m: changed.set())
    last = None
    while True:
        changed.wait(0.2)
        changed.clear()
        with replica.lock:
            m = replica.map
            state = None if m is None else (m.version, m.map_id, int(np.isfinite(m.height).sum()))
        if state is not None and state != last:
            print(*state, flush=True)
            last = state
        time.sleep(0.01)


if __name__ == "__main__":
    main()
