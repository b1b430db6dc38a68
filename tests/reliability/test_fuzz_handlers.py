"""Property-based fuzzing (hypothesis) of the decode guard and of every queryable's handler, called in-process.

The property: whatever arrives, the answer is a reply or an error reply whose code is not INTERNAL (INTERNAL
means a bug of ours), within a bounded time, and the service goes on serving.
"""
import copy
import functools
import json
import os

import msgpack
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from common.model.errors import ErrorCode, ServiceError
from common.runtime import guard
from tests.reliability.payloads import plan_request, small_plan
from tests.reliability.services_inproc import build_services, close_services, examples

pytestmark = pytest.mark.timeout(300)

# CI runs a fixed sequence of cases (a red run must mean a regression, not a lucky draw); explore with
# FOOTSTEP_FUZZ_RANDOM=1 FOOTSTEP_FUZZ_SCALE=10 to draw fresh and more cases.
RANDOM = os.environ.get("FOOTSTEP_FUZZ_RANDOM") == "1"
SCALE = float(os.environ.get("FOOTSTEP_FUZZ_SCALE", "1"))

# terrain/save and terrain/load take a client-named file path (DESIGN §13 says they should not): fuzzing them
# would write files wherever a generated path points, so they get only the fixed cases of the Zenoh fuzz.
SKIP = {"terrain/save", "terrain/load"}
CASES = {"planner/plan": 80, "planner/replan": 80}
DEFAULT_CASES = 150

leaf = (st.none() | st.booleans() | st.integers(min_value=-2 ** 70, max_value=2 ** 70)
        | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12) | st.binary(max_size=12)
        | st.sampled_from([1e308, -1e307, 2 ** 63, -1, 0, 1e6 + 1, "", "x" * 300, "left", "right", "3d", "*"]))
# strategies are built once: hypothesis validates each new strategy object, which cost more than the draws
KINDS = st.sampled_from(["seed", "mutate", "values"])
values = st.recursive(leaf, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4),
                      max_leaves=12)


def paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from paths(v, prefix + (i,))


def mutate(obj, data):
    """A copy of ``obj`` with 1-3 random parts replaced by random values or deleted."""
    obj = copy.deepcopy(obj)
    for _ in range(data.draw(st.integers(1, 3))):
        every = list(paths(obj))
        p = every[data.draw(st.integers(0, len(every) - 1))]
        if not p:
            obj = data.draw(values)
            continue
        parent = obj
        for k in p[:-1]:
            parent = parent[k]
        if data.draw(st.booleans()) and isinstance(parent, dict):
            parent.pop(p[-1], None)
        else:
            parent[p[-1]] = data.draw(values)
        if not isinstance(obj, (dict, list)):
            break
    return obj


def tame(suffix, req):
    """Keep the planning budget of a request that may be valid small, so a case takes milliseconds."""
    if isinstance(req, dict) and suffix in ("planner/plan", "planner/replan"):
        req["max_planning_time"] = 0.05
        if suffix == "planner/plan":
            req["max_expansions"] = 200
            req["first_solution_only"] = True
    return req


def seeds_for(svc, suffix):
    """The schema's examples plus valid requests of our own (some schema examples are refused by design)."""
    extra = {"planner/replan": [{"plan": small_plan(), "from_index": 1}],
             "planner/plan": [plan_request()],
             "planner/edit_step": [{"plan": small_plan(), "index": 1,
                                    "pose": {"position": [0.5, 0.12, 0.0], "orientation": [0, 0, 0, 1]}}]}
    return examples(svc._handlers[suffix].schema) + extra.get(suffix, [])


@pytest.fixture(scope="module")
def services(tmp_path_factory):
    s = build_services(tmp_path_factory.mktemp("fuzz"))
    yield s
    close_services(s)


def all_keys(services):
    return [(name, suffix) for name, s in services.items() for suffix in sorted(s.svc._handlers) if suffix not in SKIP]


COUNTS: dict[str, dict[str, int]] = {}


def check(svc, suffix, req=None, payload=None, encoding=None):
    counts = COUNTS.setdefault(suffix, {"cases": 0, "ok": 0, "errors": 0, "internal": 0})
    counts["cases"] += 1
    key = suffix.replace("*", "default") if suffix.endswith("*") else None
    try:
        svc.call(suffix, req, payload=payload, encoding=encoding, key=key, timeout=20.0)
        counts["ok"] += 1
    except ServiceError as e:
        counts["errors"] += 1
        if e.code == ErrorCode.INTERNAL:
            counts["internal"] += 1
        assert e.code != ErrorCode.INTERNAL, f"{suffix}: {req!r:.300} -> {e}"
        assert not e.message.startswith("no reply from"), f"{suffix} stalled on {req!r:.300}"
        assert len(e.message) <= guard.MAX_ECHO + 40, e.message


@settings(max_examples=int(1500 * SCALE), deadline=None, database=None, derandomize=not RANDOM,
          suppress_health_check=list(HealthCheck))
@given(st.binary(max_size=300) | values.map(lambda v: json.dumps(v, default=repr).encode())
       | values.map(lambda v: msgpack.packb(v, default=repr)), st.sampled_from([None, "application/json",
                                                                              "application/msgpack", "text/plain"]))
@example(b"\x81\x90\x00", None)  # a map keyed by an empty array: msgpack parses it, no dict can hold it
def test_decode_guard_maps_every_payload_to_an_object_or_invalid_request(payload, encoding):
    try:
        obj, fmt = guard.decode_payload(payload, encoding, limit=1 << 20, key="fuzz/key")
    except ServiceError as e:
        assert e.code == ErrorCode.INVALID_REQUEST and len(e.message) <= guard.MAX_ECHO + 40
        return
    guard.check_structure(obj)
    assert fmt in ("json", "msgpack")


def test_every_handler_survives_mutated_requests(services):
    COUNTS.clear()
    keys = all_keys(services)
    assert len(keys) >= 15, keys
    for name, suffix in keys:
        svc = services[name].svc
        seeds = seeds_for(svc, suffix)

        @settings(max_examples=int(CASES.get(suffix, DEFAULT_CASES) * SCALE), deadline=None, database=None,
                  derandomize=not RANDOM, suppress_health_check=list(HealthCheck))
        @given(st.data())
        def run(data):
            seed = seeds[data.draw(st.integers(0, len(seeds) - 1))]  # noqa: B023 (run() is called in this iteration)
            kind = data.draw(KINDS)
            req = seed if kind == "seed" else mutate(seed, data) if kind == "mutate" else data.draw(values)
            check(svc, suffix, tame(suffix, req))  # noqa: B023

        run()
    for name, s in services.items():
        assert s.svc.failure is None, f"{name} failed: {s.svc.failure}"
    print("\nhandler fuzz (cases / ok / error replies / INTERNAL):")
    for suffix, c in sorted(COUNTS.items()):
        print(f"  {suffix:<26} {c['cases']:>5} {c['ok']:>5} {c['errors']:>5} {c['internal']:>3}")
    total = sum(c["cases"] for c in COUNTS.values())
    assert total >= 2500 and sum(c["internal"] for c in COUNTS.values()) == 0


NASTY = [None, True, -1, 0, 2 ** 63 - 1, 2 ** 64, 1e308, -1e307, 1e6 + 1, -1e6 - 1, "", "x" * 300, [], {}, [0.0] * 3,
         {"position": [0.0, 0.0, 0.0]}]
MAX_SINGLE = 600


def single_mutations(seed):
    """Every one-place change of ``seed``: each field deleted, each part replaced by each nasty value, each
    list emptied or grown; as (kind, make), ``make()`` building the changed copy, so that a sample of them
    copies only what it takes (copying all of them was a third of the sweep's time)."""
    for p in list(paths(seed))[1:]:
        parent = seed
        for k in p[:-1]:
            parent = parent[k]
        target = parent[p[-1]]
        for op in ["delete", "empty", "grow"] + list(range(len(NASTY))):
            if op == "delete" and not isinstance(parent, dict):
                continue
            if op == "empty" and not isinstance(target, (list, dict)):
                continue
            if op == "grow" and (not isinstance(target, list) or not target):
                continue
            yield ("delete" if op == "delete" else "change"), functools.partial(changed, seed, p, op)


def changed(seed, p, op):
    """A copy of ``seed`` with the part at path ``p`` deleted, emptied, grown or replaced by ``NASTY[op]``."""
    obj = copy.deepcopy(seed)
    parent = obj
    for k in p[:-1]:
        parent = parent[k]
    if op == "delete":
        del parent[p[-1]]
    elif op == "empty":
        parent[p[-1]] = type(parent[p[-1]])()
    elif op == "grow":
        parent[p[-1]].append(copy.deepcopy(parent[p[-1]][-1]))
    else:
        parent[p[-1]] = copy.deepcopy(NASTY[op])
    return obj


def test_every_handler_survives_every_single_field_change(services):
    import random
    COUNTS.clear()
    for name, suffix in all_keys(services):
        svc = services[name].svc
        muts = [m for seed in seeds_for(svc, suffix) for m in single_mutations(seed)]
        cases = [m for kind, m in muts if kind == "delete"]  # every missing field, the others sampled
        rest = [m for kind, m in muts if kind != "delete"]
        cases += random.Random(suffix).sample(rest, min(len(rest), max(0, MAX_SINGLE - len(cases))))
        for make in cases:
            check(svc, suffix, tame(suffix, make()))
    print("\nsingle-change sweep (cases / ok / error replies / INTERNAL):")
    for suffix, c in sorted(COUNTS.items()):
        print(f"  {suffix:<26} {c['cases']:>5} {c['ok']:>5} {c['errors']:>5} {c['internal']:>3}")
    assert all(s.svc.failure is None for s in services.values())
