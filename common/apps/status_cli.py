"""``footstep status``: which services are up (with versions), what each one runs, the terrain and the walk."""
from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from common.apps.client_cli import Context, client_command

SERVICES = ("params", "terrain", "planner", "step_control")
ROLES = ("planner", "terrain", "step_control")


def _replies(cx: Context, suffix: str, timeout: float) -> list[dict[str, Any]]:
    """Every successful reply to a (wildcard) query, decoded."""
    from common.model import codec
    out = []
    for r in cx.session.get(cx.client.key(suffix), timeout=timeout):
        if r.ok is not None:
            try:
                out.append(codec.decode(r.ok.payload.to_bytes(), str(r.ok.encoding))[0])
            except codec.DecodeError:
                pass
    return out


def _one(cx: Context, suffix: str, req: Any = None, timeout: float = 2.0) -> dict[str, Any] | None:
    from common.model.errors import ServiceError
    try:
        return cx.client.request(suffix, req, timeout=timeout)
    except ServiceError:
        return None


def gather(cx: Context, timeout: float = 2.0) -> dict[str, Any]:
    """The whole status as one object (the ``--json`` output), the queries run side by side."""
    jobs = {
        "alive": lambda: cx.client.alive(timeout=min(timeout, 1.0)),
        "info": lambda: _replies(cx, "info/*", timeout),
        "applied": lambda: _replies(cx, "params/applied/*", timeout),
        "planner": lambda: _one(cx, "planner/status", timeout=timeout),
        "terrain": lambda: _one(cx, "terrain/status", timeout=timeout),
        "walk": lambda: _one(cx, "step_control/command", {"command": "status"}, timeout),
        **{f"active/{r}": (lambda r=r: _one(cx, f"params/active/{r}", timeout=timeout)) for r in ROLES},
    }
    with ThreadPoolExecutor(max_workers=len(jobs)) as pool:
        futures = {k: pool.submit(f) for k, f in jobs.items()}
        got = {k: f.result() for k, f in futures.items()}
    now = time.time()
    alive = set(got["alive"])
    info = {i.get("service"): i for i in got["info"] if isinstance(i, dict)}
    applied = {a.get("service"): a for a in got["applied"] if isinstance(a, dict)}
    services = {}
    for name in sorted(set(SERVICES) | alive | set(info)):
        i = info.get(name, {})
        services[name] = {"alive": name in alive, "version": i.get("version"), "pid": i.get("pid"),
                          "host": i.get("host"), "uptime": i.get("uptime"), "runs": _runs(name, got, applied)}
    roles = {}
    for role in ROLES:
        msg = got[f"active/{role}"]
        ps = (msg or {}).get("parameter_set") or {}
        roles[role] = {"name": ps.get("name"), "revision": ps.get("revision")} if ps else None
    terrain = got["terrain"] or {}
    updated = float(terrain.get("updated") or 0.0)
    walk = (got["walk"] or {}).get("feedback")
    controller = (got["walk"] or {}).get("controller") or {}
    return {"namespace": cx.namespace, "services": services, "active": roles,
            "terrain": {"version": terrain.get("version"), "map_id": terrain.get("map_id"),
                        "known_cells": terrain.get("known_cells"), "scans_fused": terrain.get("scans_fused"),
                        "mode": terrain.get("mode"), "origin": terrain.get("origin"),
                        "age": (now - updated) if updated > 0 else None,
                        "restored": _restore_record(terrain.get("restored")),
                        "snapshot": _restore_record(terrain.get("snapshot"))} if terrain else None,
            "planner": {k: (got["planner"] or {}).get(k) for k in ("running", "queued", "terrain_version")}
            if got["planner"] else None,
            "walk": {k: walk.get(k) for k in ("state", "walk_id", "plan_id", "last_performed", "currently_executing",
                                              "queue_size", "stopped", "error_code", "message")}
            | _landing_status(walk, controller) if walk else None}


def _landing_status(walk: dict[str, Any], controller: dict[str, Any]) -> dict[str, Any]:
    """Where the feet landed: whether the controller reports poses, the hold now, the holds so far, the last error."""
    landings = walk.get("landings") or []
    last = landings[-1] if landings else None
    return {"controller": controller.get("name") or walk.get("controller") or None,
            "landed_poses": walk.get("landed_poses") or controller.get("landed_poses") or None,
            "hold": walk.get("hold"), "holds": walk.get("holds") or None,
            "last_landing": {"index": last.get("index"), "off": last.get("off"), **(last.get("error") or {})}
            if isinstance(last, dict) else None}


def _runs(name: str, got: dict[str, Any], applied: dict[str, dict[str, Any]]) -> dict[str, Any] | None:
    """The parameter set a service says it runs: its applied report, else its own status."""
    a = applied.get(name)
    if a:
        running = a.get("running") or {"name": a.get("name"), "revision": a.get("revision")}
        return {"name": running.get("name"), "revision": running.get("revision"), "applied": a.get("applied"),
                "error": a.get("error"), "last_change": {"name": a.get("name"), "revision": a.get("revision")}}
    st = got.get(name) or {}
    if name == "planner" and st.get("parameter_set"):
        return {"name": st["parameter_set"], "revision": st.get("parameter_revision")}
    if name == "terrain" and st.get("parameter_set"):
        return {"name": st["parameter_set"], "revision": st.get("revision")}
    return None


def _restore_record(r: Any) -> dict[str, Any] | None:
    """What ``footstep status`` shows of a restored map or a set-aside snapshot: from, saved_at, age_s, cells."""
    if not isinstance(r, dict):
        return None
    return {k: r.get(k) for k in ("from", "name", "saved_at", "age_s", "cells")}


def _restore_line(tr: dict[str, Any]) -> str:
    r, snap = tr.get("restored"), tr.get("snapshot")
    if r:
        return (f"restored {r['cells']} cells from {r['from']}, saved {_age(r['age_s'])}: "
                "their world frame is the one of that run")
    if snap:
        return (f"started empty; the map saved {_age(snap['age_s'])} ({snap['cells']} cells) is kept as maps/"
                f"{snap['name']} (terrain/load {{\"name\": \"{snap['name']}\"}} brings it back)")
    return "restored: none"


def _window(tr: dict[str, Any]) -> str:
    """Where the map's window is: a rolling one follows the robot, a fixed one stays."""
    o = tr.get("origin")
    where = f" from ({o[0]:.2f}, {o[1]:.2f})" if isinstance(o, list) and len(o) == 2 else ""
    return f"{tr.get('mode') or 'fixed'} window{where}"


def _age(seconds: float | None) -> str:
    if seconds is None:
        return "no update yet"
    if seconds < 120:
        return f"{seconds:.1f} s ago"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min ago"
    return f"{seconds / 3600:.1f} h ago"


def render(st: dict[str, Any]) -> None:
    """The status as rich tables on stdout."""
    from rich.console import Console
    from rich.table import Table

    con = Console()
    t = Table(title=f"footstep services (namespace {st['namespace']})", title_justify="left")
    for col in ("service", "up", "version", "pid", "uptime", "runs"):
        t.add_column(col)
    for name, s in st["services"].items():
        runs = s["runs"]
        refused = runs and runs.get("applied") is False
        runs_text = "-" if not runs else (f"{runs['name']} r{runs['revision']}"
                                         + (f" (refused {runs['last_change']['name']} "
                                            f"r{runs['last_change']['revision']}: {runs.get('error')})" if refused else ""))
        t.add_row(name, "[green]yes[/]" if s["alive"] else "[red]no[/]", s["version"] or "-",
                  str(s["pid"] or "-"), f"{s['uptime']:.0f} s" if s["uptime"] is not None else "-", runs_text)
    con.print(t)
    active = ", ".join(f"{role}: {a['name']} r{a['revision']}" if a else f"{role}: -"
                       for role, a in st["active"].items())
    con.print(f"active parameter sets  {active}")
    tr = st["terrain"]
    con.print("terrain                " + (f"version {tr['version']}, {tr['known_cells']} known cells, "
                                         f"{tr['scans_fused']} scans fused, updated {_age(tr['age'])}, "
                                         f"{_window(tr)}; "
                                         f"{_restore_line(tr)}" if tr else "no answer"))
    pl = st["planner"]
    con.print("planner                " + (f"running {pl['running'] or '-'}, queued {len(pl['queued'] or [])}, "
                                         f"terrain version {pl['terrain_version']}" if pl else "no answer"))
    w = st["walk"]
    con.print("walk                   " + (f"{w['state']}, walk {w['walk_id']} (plan {w['plan_id'] or '-'}), "
                                         f"last step performed {w['last_performed']}, {w['queue_size']} queued"
                                         + (", stopped" if w["stopped"] else "")
                                         + (f" - {w['message']}" if w["message"] else "") if w else "no answer"))
    if w:
        con.print("feet                   " + _landing_line(w))


def _landing_line(w: dict[str, Any]) -> str:
    """One line on landings: reported or planned poses, the last landing's error, the hold in force."""
    text = f"landed poses {w['landed_poses'] or '-'}"
    last = w["last_landing"]
    if last:
        text += (f"; step {last['index']} landed {100 * float(last.get('position_m') or 0):.1f} cm, "
                 f"{math.degrees(float(last.get('yaw_rad') or 0)):.1f} deg off the plan"
                 + (" (beyond tolerance)" if last.get("off") else ""))
    if w["hold"]:
        h = w["hold"]
        text += f"; holding before step {h.get('index')} for {float(h.get('held_s') or 0):.1f} s: {h.get('reason')}"
    return text


@client_command("status")
def status(cx: Context) -> dict[str, Any]:
    """Services alive with their versions, the active sets per service, terrain version and age, walk state."""
    st = gather(cx)
    if not cx.json:
        render(st)
    return st
