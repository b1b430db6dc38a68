"""``footstep params list|show|set|activate``: the params service from the command line.

``set`` and ``activate`` wait for the services that follow the changed role to report (on
``{ns}/params/applied/{service}``) whether they loaded the new revision, and say the truth: exit 0 only when
every one of them applied it, 1 when one refused it (with its reason) or the params service refused the
change, 3 when a service did not confirm within ``--wait`` seconds (or none runs for the role).
"""
from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from typing import Any

import yaml

from common.model import codec
from common.model.errors import ServiceError
from common.pluginlib.config import ROLES
from common.runtime.client import FootstepClient
from common.runtime.zenoh_session import add_session_args, open_session

EXIT_REFUSED = 1
EXIT_UNCONFIRMED = 3


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="footstep params", description="List, show, change and activate parameter sets.")
    sub = p.add_subparsers(dest="action", required=True)

    def action(name: str, help_text: str) -> argparse.ArgumentParser:
        a = add_session_args(sub.add_parser(name, help=help_text, description=help_text))
        a.add_argument("--json", action="store_true", help="print the result (or the error) as one JSON object")
        return a

    action("list", "names, revisions and plugin sets of all parameter sets, the active ones, and what each "
                   "service actually runs")
    s = action("show", "one set as YAML")
    s.add_argument("name")
    s = action("set", "change values of a set: KEY=VALUE (YAML values, '/'-paths); waits for the services to "
                      "confirm")
    s.add_argument("name")
    s.add_argument("values", nargs="+", metavar="KEY=VALUE")
    s.add_argument("--wait", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the services' confirmation (default: %(default)s)")
    s = action("activate", "make a set the active one of a role; waits for the service to confirm")
    s.add_argument("name")
    s.add_argument("--role", default="planner", choices=ROLES)
    s.add_argument("--wait", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the service's confirmation (default: %(default)s)")
    return p


def _nested(key: str, value: object) -> dict:
    out: dict = {}
    node = out
    parts = [k for k in key.strip("/").split("/") if k]
    if not parts:
        raise ValueError(f"empty key in {key!r}")
    for k in parts[:-1]:
        node = node.setdefault(k, {})
    node[parts[-1]] = value
    return out


def parse_values(items: list[str]) -> dict:
    """``KEY=VALUE`` arguments (YAML values) as one nested change; ValueError on a malformed one."""
    from common.pluginlib.params import deep_merge
    change: dict = {}
    for kv in items:
        if "=" not in kv:
            raise ValueError(f"expected KEY=VALUE, got {kv!r}")
        k, v = kv.split("=", 1)
        try:
            value = yaml.safe_load(v)
        except yaml.YAMLError as e:
            raise ValueError(f"{k}: the value {v!r} is not valid YAML ({e.problem})") from None
        change = deep_merge(change, _nested(k, value))
    return change


class AppliedReports:
    """Collects the services' applied reports (subscribed before the change is sent, so none is missed)."""

    def __init__(self, client: FootstepClient):
        self.client = client
        self._lock = threading.Lock()
        self._cv = threading.Condition(self._lock)
        self.reports: list[dict[str, Any]] = []
        self._sub = client.session.declare_subscriber(client.key("params/applied/*"), self._on)

    def _on(self, s: Any) -> None:
        try:
            obj, _ = codec.decode(s.payload.to_bytes(), str(s.encoding))
        except codec.DecodeError:
            return
        if isinstance(obj, dict):
            with self._cv:
                self.reports.append(obj)
                self._cv.notify_all()

    def latest(self, service: str) -> dict[str, Any] | None:
        """The service's latest report, asked for directly (None when it does not answer)."""
        try:
            return self.client.request(f"params/applied/{service}", timeout=1.0)
        except ServiceError:
            return None

    def wait(self, services: list[str], name: str, revision: int, timeout: float) -> dict[str, dict[str, Any] | None]:
        """For each service, its report about ``name`` at ``revision`` (None if none came within ``timeout``)."""
        deadline = time.monotonic() + timeout
        found: dict[str, dict[str, Any] | None] = {s: None for s in services}
        next_poll = time.monotonic() + 1.0

        def match(r: dict[str, Any] | None) -> bool:
            return bool(r) and r.get("name") == name and r.get("revision") == revision and not r.get("initial")

        while True:
            with self._cv:
                for r in self.reports:
                    if r.get("service") in found and match(r):
                        found[r["service"]] = r
                if all(found.values()):  # a pending report answers too: the walk it waits for may take minutes
                    return found
                left = deadline - time.monotonic()
                if left <= 0:
                    return found
                self._cv.wait(min(left, 0.2))
            if time.monotonic() >= next_poll:
                next_poll = time.monotonic() + 1.0
                for s in [s for s, r in found.items() if r is None]:
                    r = self.latest(s)
                    if match(r):
                        found[s] = r

    def close(self) -> None:
        self._sub.undeclare()


def confirm(reports: AppliedReports, client: FootstepClient, roles: list[str], name: str, revision: int,
            timeout: float, out=print, result: dict[str, Any] | None = None) -> int:
    """Wait for the services of ``roles`` to report on ``name`` r``revision``; print what each did; the exit code.

    ``result`` (when given) gets ``services``: each role's report, or None where none came.
    """
    up = set(client.alive(1.0))
    services = [r for r in roles if r in up]
    code = 0
    for role in roles:
        if role not in up:
            out(f"  {role}: no {role} service is running; it will load {name} revision {revision} when it starts")
            code = EXIT_UNCONFIRMED
    got = reports.wait(services, name, revision, timeout) if services else {}
    if result is not None:
        result["services"] = {role: got.get(role) for role in roles}
    for svc, r in got.items():
        if r is None:
            out(f"  {svc}: no confirmation within {timeout:g} s (is it busy, e.g. walking?); the change is stored "
                f"but not known to be applied")
            code = code or EXIT_UNCONFIRMED
        elif r.get("applied"):
            out(f"  {svc}: applied {name} revision {revision}")
        elif r.get("pending"):
            out(f"  {svc}: PENDING {name} revision {revision}: the service holds it and loads it "
                f"once it is free (step_control: when the walk ends); `footstep params list` shows when it runs it")
            code = code or EXIT_UNCONFIRMED
        else:
            running = r.get("running") or {}
            keeps = f"; it keeps running {running['name']} revision {running['revision']}" if running else ""
            out(f"  {svc}: REFUSED {name} revision {revision}: {r.get('error')}{keeps}")
            code = EXIT_REFUSED
    return code


def list_sets(client: FootstepClient, out=print) -> dict[str, Any]:
    """Print every set with its revision, plugin set and roles, then what each service reports running.

    Returns the same as data: ``{sets, active, services}``.
    """
    session = client.session
    rows = []
    for r in session.get(client.key("params/sets/*"), timeout=5.0):
        if r.ok is not None:
            rows.append(codec.decode(r.ok.payload.to_bytes(), str(r.ok.encoding))[0])
    active: dict[str, list[str]] = {}
    for role in ROLES:
        try:
            active.setdefault(client.request(f"params/active/{role}", timeout=2.0)["parameter_set"]["name"],
                              []).append(role)
        except ServiceError:
            pass
    out(f"  {'name':<22} {'rev':>4}  {'plugin set':<20} active for")
    for ps in sorted(rows, key=lambda d: d["name"]):
        out(f"  {ps['name']:<22} {ps['revision']:>4}  {ps['params'].get('plugin_set', '-')!s:<20} "
            f"{', '.join(active.get(ps['name'], []))}")
    reports = []
    for r in session.get(client.key("params/applied/*"), timeout=3.0):
        if r.ok is not None:
            reports.append(codec.decode(r.ok.payload.to_bytes(), str(r.ok.encoding))[0])
    out("")
    out(f"  {'service':<14} {'role':<13} {'runs':<28} last change")
    if not reports:
        out("  (no service reports what it runs: none is up)")
    for r in sorted(reports, key=lambda d: str(d.get("service"))):
        running = r.get("running") or {}
        runs = f"{running.get('name', '?')} r{running.get('revision', '?')}" if running else "?"
        if r.get("initial"):
            last = "none yet (runs its start set)"
        elif r.get("applied"):
            last = f"applied {r['name']} r{r['revision']}"
        else:
            last = f"REFUSED {r['name']} r{r['revision']}: {r.get('error')}"
        out(f"  {r.get('service')!s:<14} {r.get('role')!s:<13} {runs:<28} {last}")
    return {"sets": [{"name": ps["name"], "revision": ps["revision"], "plugin_set": ps["params"].get("plugin_set"),
                      "active_for": active.get(ps["name"], [])} for ps in sorted(rows, key=lambda d: d["name"])],
            "active": {role: name for name, roles in active.items() for role in roles},
            "services": sorted(reports, key=lambda d: str(d.get("service")))}


def set_values(client: FootstepClient, name: str, change: dict, wait: float, out=print,
               result: dict[str, Any] | None = None) -> int:
    """Merge ``change`` into set ``name`` and wait for the services that run it to confirm; the exit code."""
    result = {} if result is None else result
    reports = AppliedReports(client)
    try:
        cur = client.request(f"params/sets/{name}")
        res = client.request("params/update", {"name": name, "params": change, "revision": cur["revision"],
                                               "merge": True})
        rev = int(res["parameter_set"]["revision"])
        roles = list(res.get("active_for") or [])
        result.update(name=name, revision=rev, roles=roles, services={})
        if not roles:
            out(f"{name} is now at revision {rev}; it is not active for any role, so no service loads it")
            return 0
        out(f"{name} is now at revision {rev} (active for {', '.join(roles)}); waiting for the services")
        return confirm(reports, client, roles, name, rev, wait, out, result)
    finally:
        reports.close()


def activate_set(client: FootstepClient, name: str, role: str, wait: float, out=print,
                 result: dict[str, Any] | None = None) -> int:
    """Make ``name`` the active set of ``role`` and wait for the role's service to confirm; the exit code."""
    result = {} if result is None else result
    reports = AppliedReports(client)
    try:
        res = client.request("params/activate", {"role": role, "name": name})
        ps = res["parameter_set"]
        result.update(name=ps["name"], revision=int(ps["revision"]), roles=[role], services={})
        out(f"{role} is to use {ps['name']} (revision {ps['revision']}); waiting for the {role} service")
        return confirm(reports, client, [role], ps["name"], int(ps["revision"]), wait, out, result)
    finally:
        reports.close()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    as_json = bool(args.json)

    def out(line: str) -> None:
        if not as_json:
            print(line)

    def fail(code: str, message: str, exit_code: int, text: str | None = None) -> int:
        if as_json:
            print(json.dumps({"error": {"code": code, "message": message}}, separators=(",", ":")))
        else:
            print(f"footstep params: {text or message}", file=sys.stderr)
        return exit_code

    change: dict = {}
    if args.action == "set":
        try:
            change = parse_values(args.values)
        except ValueError as e:
            return fail("INVALID_REQUEST", str(e), 2)
    session = open_session(args)
    client = FootstepClient(session, args.namespace)
    result: dict[str, Any] = {}
    code = 0
    try:
        if args.action == "list":
            result = list_sets(client, out)
        elif args.action == "show":
            result = client.request(f"params/sets/{args.name}")
            out(f"# {result['name']} (revision {result['revision']})")
            out(yaml.safe_dump(result["params"], sort_keys=False).rstrip())
        elif args.action == "set":
            code = set_values(client, args.name, change, args.wait, out, result)
        else:
            code = activate_set(client, args.name, args.role, args.wait, out, result)
    except ServiceError as e:
        return fail(e.code.value, e.message, EXIT_REFUSED, str(e))
    finally:
        session.close()
    if as_json:
        if args.action in ("set", "activate"):
            result["confirmed"] = code == 0
        print(json.dumps(result, separators=(",", ":"), default=str))
    return code


if __name__ == "__main__":
    sys.exit(main())
