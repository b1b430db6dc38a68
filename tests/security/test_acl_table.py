"""The access rules are generated from the key space: every key has a decision for every identity."""
from __future__ import annotations

import json

import pytest
import zenoh

from common.runtime.keyspace import KEYS
from common.security import acl
from common.security.certs import IDENTITIES, SERVICES


def test_every_key_has_a_rule_for_every_identity():
    acl.check_complete()
    assert [k.suffix for k in KEYS] == list(acl.ACCESS)
    for key, row in acl.ACCESS.items():
        assert set(row) == set(IDENTITIES), key


def test_a_key_added_to_the_key_space_without_a_rule_fails_the_check(monkeypatch):
    from common.runtime.keyspace import KeySpec
    monkeypatch.setattr(acl, "KEYS", (*KEYS, KeySpec("planner/new_thing", "queryable", "planner", "new")))
    with pytest.raises(acl.AccessTableError, match="planner/new_thing"):
        acl.check_complete()


def test_the_owner_of_each_key_holds_it():
    """A service may declare what the key space says it owns (serve queryables, publish its topics)."""
    for k in KEYS:
        owners = SERVICES if k.owner == "each" else (k.owner,)
        for owner in owners:
            if owner == "robot" or (k.owner == "each" and not any(acl.ACCESS[k.suffix][owner])):
                continue
            rights = acl.ACCESS[k.suffix][owner]
            if "queryable" in k.kind:
                assert "serve" in rights, (k.suffix, owner)
            if "publisher" in k.kind:
                assert "publish" in rights, (k.suffix, owner)
            if k.kind == "subscriber":
                assert "subscribe" in rights, (k.suffix, owner)


def test_viewer_only_reads_and_robot_only_feeds_and_stops():
    for key, row in acl.ACCESS.items():
        assert set(row["viewer"]) <= {"subscribe", "query", "watch"}, key
        assert not row["router"], key
    writes = {"step_control/execute", "step_control/command", "params/update", "params/activate", "planner/plan",
              "terrain/save", "terrain/load", "terrain/clear"}
    for key in writes:
        assert not acl.ACCESS[key]["viewer"] and not acl.ACCESS[key]["robot"], key
        assert acl.ACCESS[key]["operator"] == ("query",), key
    robot = {k: r for k, r in acl.ACCESS.items() if acl.ACCESS[k]["robot"]}
    assert set(robot) == {"terrain/points", "robot/feet", "step_control/emergency_stop",
                          "step_control/bridge/step", "step_control/bridge/stop", "step_control/bridge/done"}
    assert acl.ACCESS["step_control/emergency_stop"]["operator"] == ("query",)


def test_a_service_speaks_for_itself_only():
    g = acl.grants("planner")
    assert g["token"] == {"alive/planner"}
    assert g["publish"] >= {"params/applied/planner", "planner/feedback"}
    assert not any(p.startswith("alive/") or p.startswith("params/applied/terrain") for p in g["publish"])


def test_the_router_section_is_default_deny_with_subjects_by_common_name_and_zenoh_accepts_it():
    ac = acl.access_control(["footstep", "atlas/footstep"])
    assert ac["enabled"] is True and ac["default_permission"] == "deny"
    assert {s["id"]: s["cert_common_names"] for s in ac["subjects"]} == {n: [n] for n in IDENTITIES}
    rule_ids = {r["id"] for r in ac["rules"]}
    assert all(set(p["rules"]) <= rule_ids for p in ac["policies"])
    plan_rules = [r for r in ac["rules"] if "footstep/planner/plan" in r["key_exprs"]]
    assert {r["id"].split("-")[0] for r in plan_rules} == {"planner", "operator", "ros2"}
    assert any("atlas/footstep/planner/plan" in r["key_exprs"] for r in plan_rules)
    cfg = {"mode": "router", "listen": {"endpoints": ["tls/127.0.0.1:0"]}, "access_control": ac}
    zenoh.Config.from_json5(json.dumps(cfg))


def test_the_table_renders_one_line_per_key():
    md = acl.table_markdown().splitlines()
    assert len(md) == 2 + len(KEYS)
    assert "| `{ns}/step_control/emergency_stop` |" in "\n".join(md)


def test_only_the_gateway_and_ros_nodes_reach_the_ros_graph_and_ros_nodes_nothing_else(tmp_path):
    from common.security import certs, zenoh_configs
    ac = acl.access_control(["footstep"], [0, 3])
    by_identity: dict[str, set[str]] = {}
    for r in ac["rules"]:
        by_identity.setdefault(r["id"].split("-")[0], set()).update(r["key_exprs"])
    ros = {"0/**", "0/**/@adv/**", "@ros2_lv/0/**", "3/**", "3/**/@adv/**", "@ros2_lv/3/**"}
    for identity, keys in by_identity.items():
        if identity in ("ros2", "rosnode"):
            assert ros <= keys, identity
        else:
            assert not keys & ros, identity
    assert by_identity["rosnode"] == ros, "a ROS node's certificate reaches nothing of the namespace"
    assert {"footstep/ros2/status", "footstep/step_control/command", "footstep/alive/ros2"} <= by_identity["ros2"]
    assert not any(k.startswith("footstep/params/update") or k.startswith("footstep/terrain/clear")
                   for k in by_identity["ros2"])
    with pytest.raises(ValueError, match="domain"):
        acl.access_control(["footstep"], [300])
    certs.init(tmp_path)
    zenoh_configs.write_all(tmp_path, tmp_path, ros2_domains=[3])
    assert zenoh_configs.ros2_domains(tmp_path / "router.json5") == {3}
    assert (tmp_path / "ros2.json5").exists() and (tmp_path / "rosnode.json5").exists()
