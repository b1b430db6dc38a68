"""``footstep params list|show|set|activate``: the params service from the command line."""
from __future__ import annotations

import argparse
import sys

import yaml

from common.runtime.client import FootstepClient
from common.model.errors import ServiceError
from common.model import codec
from common.runtime.zenoh_session import add_session_args, open_session


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="footstep params", description="List, show, change and activate parameter sets.")
    sub = p.add_subparsers(dest="action", required=True)

    def action(name: str, help_text: str) -> argparse.ArgumentParser:
        return add_session_args(sub.add_parser(name, help=help_text, description=help_text))

    action("list", "names, revisions and plugin sets of all parameter sets, and the active ones")
    s = action("show", "one set as YAML")
    s.add_argument("name")
    s = action("set", "change values of a set: KEY=VALUE (YAML values, '/'-paths)")
    s.add_argument("name")
    s.add_argument("values", nargs="+", metavar="KEY=VALUE")
    s = action("activate", "make a set the active one of a role")
    s.add_argument("name")
    s.add_argument("--role", default="planner", choices=("planner", "terrain", "step_control"))
    return p


def _nested(key: str, value: object) -> dict:
    out: dict = {}
    node = out
    parts = [k for k in key.strip("/").split("/") if k]
    for k in parts[:-1]:
        node = node.setdefault(k, {})
    node[parts[-1]] = value
    return out


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    session = open_session(args)
    client = FootstepClient(session, args.namespace)
    try:
        if args.action == "list":
            rows = []
            for r in session.get(client.key("params/sets/*"), timeout=5.0):
                if r.ok is not None:
                    rows.append(codec.decode(r.ok.payload.to_bytes(), str(r.ok.encoding))[0])
            active = {}
            for role in ("planner", "terrain", "step_control"):
                try:
                    active[client.request(f"params/active/{role}", timeout=2.0)["parameter_set"]["name"]] = role
                except ServiceError:
                    pass
            print(f"  {'name':<22} {'rev':>4}  {'plugin set':<20} active for")
            for ps in sorted(rows, key=lambda d: d["name"]):
                print(f"  {ps['name']:<22} {ps['revision']:>4}  {str(ps['params'].get('plugin_set', '-')):<20} "
                      f"{active.get(ps['name'], '')}")
        elif args.action == "show":
            ps = client.request(f"params/sets/{args.name}")
            print(f"# {ps['name']} (revision {ps['revision']})")
            print(yaml.safe_dump(ps["params"], sort_keys=False).rstrip())
        elif args.action == "set":
            cur = client.request(f"params/sets/{args.name}")
            change: dict = {}
            from common.pluginlib.params import deep_merge
            for kv in args.values:
                if "=" not in kv:
                    print(f"footstep params: expected KEY=VALUE, got {kv!r}", file=sys.stderr)
                    return 2
                k, v = kv.split("=", 1)
                change = deep_merge(change, _nested(k, yaml.safe_load(v)))
            out = client.request("params/update", {"name": args.name, "params": change, "revision": cur["revision"],
                                                   "merge": True})
            print(f"{args.name} is now at revision {out['parameter_set']['revision']}"
                  + (f" (active for {', '.join(out['active_for'])})" if out["active_for"] else ""))
        else:
            out = client.request("params/activate", {"role": args.role, "name": args.name})
            print(f"{args.role} now uses {out['parameter_set']['name']} (revision {out['parameter_set']['revision']})")
    except ServiceError as e:
        print(f"footstep params: {e}", file=sys.stderr)
        return 1
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
