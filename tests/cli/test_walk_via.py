"""``footstep walk --via``: waypoints read as X,Y[,YAW], and a clear usage error (exit 2, before any session)
for one that is not."""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from common.apps.client_cli import CommandFailed
from common.apps.walk_cli import parse_via

ROOT = Path(__file__).resolve().parents[2]


def test_via_reads_two_or_three_numbers_and_degrees_with_yaw_deg():
    assert parse_via(["1,2", "-3.5, 0, 1.5"]) == [(1.0, 2.0, None), (-3.5, 0.0, 1.5)]
    assert parse_via(["0,0,90"], yaw_deg=True)[0][2] == pytest.approx(math.pi / 2)
    for bad in ("1", "1,2,3,4", "a,b", "1,nan"):
        with pytest.raises(CommandFailed, match="is not X,Y or X,Y,YAW"):
            parse_via(["0,0", bad])


@pytest.mark.parametrize(("args", "says"), [
    (["--via", "1,x", "--goal", "2", "0", "0"], "--via '1,x' (waypoint 0) is not X,Y or X,Y,YAW"),
    (["--via", "1,1", "--goal", "2", "0", "0", "--once"], "--via needs --goal X Y YAW and navigation"),
])
def test_a_bad_via_is_a_usage_error_before_any_session(args, says):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "common.apps.cli", "walk", *args, "--timeout", "0.5"], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and says in r.stderr, (r.returncode, r.stderr)
