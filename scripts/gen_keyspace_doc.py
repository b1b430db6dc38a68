#!/usr/bin/env python3
"""Generate docs/keyspace.md, the key-space and message reference, from schemas/*.json.

    python scripts/gen_keyspace_doc.py           # rewrite docs/keyspace.md
    python scripts/gen_keyspace_doc.py --check   # exit 1 if docs/keyspace.md is stale

The output depends only on the schema files and the key table below, so it is byte-for-byte repeatable.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
SCHEMAS = ROOT / "schemas"
OUTPUT = ROOT / "docs" / "keyspace.md"

sys.path.insert(0, str(ROOT))
from common.runtime.keyspace import KEYS

# Payload schemas whose name does not follow the key (a key `a/b` otherwise uses `a_b.json`).
PAYLOADS: dict[str, list[str]] = {
    "planner/plan": ["step_plan_request", "step_plan_result", "step_plan"],
    "planner/feedback": ["planner_feedback"],
    "planner/feedback/json": ["planner_feedback"],
    "step_control/feedback/json": ["step_control_feedback"],
    "robot/feet/json": ["feet"],
    "info/{service}": ["service_info"],
    "terrain/map": ["terrain_map", "terrain_update"],
    "params/sets/{name}": ["parameter_set"],
    "params/active/{role}": ["param_set_message"],
    "params/applied/{service}": ["param_applied"],
    "robot/feet": ["feet"],
    "planner/body_path": ["body_path_request", "body_path_result"],
    "planner/body_path/result": ["body_path_result"],
}
CONSTRAINTS = ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum", "minLength", "maxLength",
               "minItems", "maxItems", "pattern", "format", "default")


def load_schemas() -> dict[str, dict[str, Any]]:
    """Every schema by file stem, in name order."""
    return {p.stem: json.loads(p.read_text()) for p in sorted(SCHEMAS.glob("*.json"))}


def anchor(stem: str, sub: str = "") -> str:
    """The Markdown anchor of a schema's section (or of one of its $defs)."""
    return f"#schema-{stem}{'-' + sub if sub else ''}".replace("_", "-").lower()


def ref_link(ref: str, stem: str) -> str:
    """A link for a ``$ref`` such as ``foot.json`` or ``#/$defs/array``."""
    target, _, frag = ref.partition("#")
    target_stem = Path(target).stem if target else stem
    sub = frag.rsplit("/", 1)[-1] if frag.startswith("/$defs/") else ""
    label = f"{target_stem}{'.' + sub if sub else ''}"
    return f"[{label}]({anchor(target_stem, sub)})"


def type_of(s: dict[str, Any], stem: str) -> str:
    """A one-line type for a schema node: `number`, `array of [pose](#...)`, `enum: a, b`."""
    if "$ref" in s:
        return ref_link(s["$ref"], stem)
    if "const" in s:
        return f"`{json.dumps(s['const'])}`"
    if "enum" in s:
        return "one of " + ", ".join(f"`{json.dumps(v)}`" for v in s["enum"])
    for key in ("oneOf", "anyOf"):
        if key in s:
            return " or ".join(type_of(alt, stem) for alt in s[key])
    t = s.get("type")
    if t == "array" or (t is None and "items" in s):
        items = s.get("items")
        return f"array of {type_of(items, stem)}" if isinstance(items, dict) else "array"
    if isinstance(t, list):
        return " \\| ".join(t)
    return t or "any"


def notes_of(s: dict[str, Any]) -> str:
    """The description and constraints of a node, for the table's last column."""
    parts = [s["description"]] if "description" in s else []
    parts += [f"{k} {json.dumps(s[k])}" for k in CONSTRAINTS if k in s]
    return "; ".join(parts).replace("|", "\\|").replace("\n", " ")


def field_rows(s: dict[str, Any], stem: str, prefix: str = "") -> list[str]:
    """Table rows for the properties of an object node, nested objects flattened as ``a.b`` and ``a[].b``."""
    rows = []
    required = set(s.get("required", []))
    for name, prop in s.get("properties", {}).items():
        path = f"{prefix}{name}"
        req = "yes" if name in required else ""
        rows.append(f"| `{path}` | {type_of(prop, stem)} | {req} | {notes_of(prop)} |")
        if "$ref" not in prop and "properties" in prop:
            rows += field_rows(prop, stem, path + ".")
        items = prop.get("items")
        if isinstance(items, dict) and "$ref" not in items and "properties" in items:
            rows += field_rows(items, stem, path + "[].")
    return rows


def fields_table(s: dict[str, Any], stem: str) -> list[str]:
    """The field table of an object schema, or a one-line type for anything else."""
    rows = field_rows(s, stem)
    if not rows:
        return [f"Type: {type_of(s, stem)}.", ""]
    return ["| field | type | required | notes |", "|---|---|---|---|", *rows, ""]


def compact_json(value: Any, indent: int = 0) -> str:
    """JSON with objects one key a line and lists of scalars on one line."""
    pad, inner = "  " * indent, "  " * (indent + 1)
    if isinstance(value, dict) and value:
        body = ",\n".join(f"{inner}{json.dumps(k)}: {compact_json(v, indent + 1)}" for k, v in value.items())
        return "{\n" + body + "\n" + pad + "}"
    if isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value):
        return "[\n" + ",\n".join(inner + compact_json(v, indent + 1) for v in value) + "\n" + pad + "]"
    return json.dumps(value)


def payload_schemas(key: str, schemas: dict[str, dict[str, Any]]) -> list[str]:
    """The schemas that describe what travels on ``key``, by convention or by the table above."""
    names = PAYLOADS.get(key, [re.sub(r"/\{[^}]+\}", "", key).replace("/", "_")])
    return [n for n in names if n in schemas]


def human_bytes(n: int) -> str:
    """A byte count as the table shows it (KiB/MiB when exact enough)."""
    for unit, size in (("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.4g} {unit}"
    return f"{n} B"


def key_table(schemas: dict[str, dict[str, Any]]) -> list[str]:
    """The key-space table with links to the payload schemas."""
    rows = ["| key | kind | owner | purpose | payload | max bytes |", "|---|---|---|---|---|---|"]
    for k in KEYS:
        links = ", ".join(f"[{n}]({anchor(n)})" for n in payload_schemas(k.suffix, schemas))
        rows.append(f"| `{{ns}}/{k.suffix}` | {k.kind} | {k.owner} | {k.purpose} | {links or '-'} | {human_bytes(k.max_bytes)} |")
    return rows


def schema_section(stem: str, s: dict[str, Any]) -> list[str]:
    """One schema: title, description, fields, $defs and examples."""
    out = [f'<a id="{anchor(stem)[1:]}"></a>', f"### {s.get('title', stem)} (`schemas/{stem}.json`)", ""]
    if "description" in s:
        out += [s["description"], ""]
    out += fields_table(s, stem)
    for name, sub in s.get("$defs", {}).items():
        out += [f'<a id="{anchor(stem, name)[1:]}"></a>', f"#### `{stem}.{name}`", ""]
        if "description" in sub:
            out += [sub["description"], ""]
        out += fields_table(sub, stem)
    for i, example in enumerate(s.get("examples", []), 1):
        label = "Example" if len(s["examples"]) == 1 else f"Example {i}"
        out += [f"{label}:", "", "```json", compact_json(example), "```", ""]
    return out


def render() -> str:
    """The whole of docs/keyspace.md."""
    schemas = load_schemas()
    out = ["# Key space and message reference", "",
           "<!-- Generated by scripts/gen_keyspace_doc.py from schemas/*.json; do not edit by hand. -->", "",
           "Every key lives under a namespace `{ns}` (default `footstep`, e.g. `atlas/footstep`). Payloads are "
           "msgpack maps, or JSON answered in kind; arrays travel as `{dtype, shape, data}`; poses are "
           "`{position: [x, y, z], orientation: [qx, qy, qz, qw]}` in the `world` frame. A request that fails "
           "its schema gets an [error](#schema-error) reply and changes nothing.", "",
           "## Keys", "", *key_table(schemas), "", "## Messages", ""]
    for stem, s in schemas.items():
        out += schema_section(stem, s)
    return "\n".join(out).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="exit 1 if docs/keyspace.md is not up to date")
    args = p.parse_args(argv)
    text = render()
    if args.check:
        current = OUTPUT.read_text() if OUTPUT.exists() else ""
        if current != text:
            print(f"{OUTPUT.relative_to(ROOT)} is stale: run python scripts/gen_keyspace_doc.py", file=sys.stderr)
            return 1
        return 0
    OUTPUT.parent.mkdir(parents=True, exist_ok=True)
    OUTPUT.write_text(text)
    print(f"wrote {OUTPUT.relative_to(ROOT)} ({len(text.splitlines())} lines)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
