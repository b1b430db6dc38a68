"""SIGKILL the service mid-walk, restart it: it reports the journal's last performed step and resumes without
repeating a performed step."""
from __future__ import annotations

import json
import os
import signal

from tests.step_control.sc_helpers import straight_plan


def _journal(path) -> list[dict]:
    out = []
    for line in open(path, encoding="utf-8"):
        try:
            out.append(json.loads(line))
        except ValueError:
            pass  # a line torn by the kill
    return out


def test_sigkill_mid_walk_then_resume(step_control):
    sc = step_control("--param", "simulation/speed_factor=0.15")
    assert sc.execute(straight_plan(14, plan_id="long"))[0]
    seen = sc.wait(lambda f: f["last_performed"] >= 4)
    os.kill(sc.proc.pid, signal.SIGKILL)
    sc.proc.wait(5)
    records_before = len(_journal(sc.journal))
    performed_before = [r["index"] for r in _journal(sc.journal) if r["event"] == "performed"]
    assert performed_before and performed_before[-1] >= seen["last_performed"]

    sc.start()
    fb = sc.status()
    assert fb["state"] == "PAUSED" and fb["recovered"] and fb["walk_id"] == 1 and fb["plan_id"] == "long"
    assert fb["last_performed"] == performed_before[-1]
    assert fb["first_changeable"] == performed_before[-1] + 1
    assert f"last performed step {performed_before[-1]}" in fb["message"]
    assert sc.command("resume")[0]
    end = sc.wait(lambda f: f["state"] in ("FINISHED", "FAILED"))
    assert end["state"] == "FINISHED" and end["last_performed"] == 13
    performed = [r["index"] for r in _journal(sc.journal) if r["event"] == "performed"]
    assert performed == list(range(14))  # every step performed once, none twice
    # after the restart only unperformed steps are sent; a step sent but unconfirmed at the kill is sent again
    sent_after = [r["index"] for r in _journal(sc.journal)[records_before:] if r["event"] == "sent"]
    assert sent_after == list(range(performed_before[-1] + 1, 14))
