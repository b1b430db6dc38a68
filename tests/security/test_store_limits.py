"""The params store is bounded (set size, number of sets, total bytes) and names files only by safe set names."""
from __future__ import annotations

import pytest

from common.model.errors import ErrorCode, ServiceError
from common.pluginlib.params import ParameterSet
from services.params.store import MAX_SET_BYTES, ParameterStore


@pytest.fixture
def config_root(tmp_path):
    root = tmp_path / "config"
    (root / "plugin_sets").mkdir(parents=True)
    (root / "plugin_sets" / "p.yaml").write_text("plugin_sets:\n  default: {}\n")
    return root


def store(tmp_path, config_root, **quota) -> ParameterStore:
    seeds = {"default": ParameterSet("default", {"plugin_set": "default"}, 0)}
    return ParameterStore(seeds, tmp_path / "state", config_root, **quota)


def refused(fn, *args) -> ServiceError:
    with pytest.raises(ServiceError) as e:
        fn(*args)
    return e.value


def test_a_set_over_one_megabyte_is_refused_and_not_stored(tmp_path, config_root):
    s = store(tmp_path, config_root)
    err = refused(s.update, "big", {"plugin_set": "default", "blob": "x" * MAX_SET_BYTES}, None)
    assert err.code == ErrorCode.INVALID_REQUEST and "limit is 1048576" in err.message
    assert "big" not in s.names()
    assert not (tmp_path / "state" / "sets" / "big.json").exists()
    assert len(err.message) < 300
    s.update("big", {"plugin_set": "default", "blob": "x" * (MAX_SET_BYTES - 1000)}, None)
    assert s.usage()["bytes"] > MAX_SET_BYTES - 1000


def test_the_number_of_sets_is_bounded_but_existing_ones_still_change(tmp_path, config_root):
    s = store(tmp_path, config_root, max_sets=3)
    for i in range(3):
        s.update(f"s{i}", {"plugin_set": "default"}, None)
    err = refused(s.update, "s3", {"plugin_set": "default"}, None)
    assert err.code == ErrorCode.INVALID_REQUEST and "quota" in err.message
    assert s.update("s1", {"plugin_set": "default", "a": 1}, 1)[0].revision == 2
    assert sorted(s.names()) == ["default", "s0", "s1", "s2"]


def test_total_bytes_are_bounded_and_survive_a_restart(tmp_path, config_root):
    s = store(tmp_path, config_root, max_total_bytes=20_000)
    s.update("a", {"plugin_set": "default", "blob": "x" * 9_000}, None)
    s.update("b", {"plugin_set": "default", "blob": "x" * 9_000}, None)
    err = refused(s.update, "c", {"plugin_set": "default", "blob": "x" * 9_000}, None)
    assert "over the quota of 20000" in err.message
    again = store(tmp_path, config_root, max_total_bytes=20_000)  # the usage is read back from disk
    assert again.usage()["sets"] == 2
    refused(again.update, "c", {"plugin_set": "default", "blob": "x" * 9_000}, None)
    again.update("a", {"plugin_set": "default"}, 1)  # shrinking a set frees its bytes
    again.update("c", {"plugin_set": "default", "blob": "x" * 9_000}, None)


@pytest.mark.parametrize("name", ["../escape", "a/b", "..", "x..y", "nul\0byte", "n" * 65, "", "back\\slash"])
def test_unsafe_set_names_are_refused(tmp_path, config_root, name):
    s = store(tmp_path, config_root)
    err = refused(s.update, name, {"plugin_set": "default"}, None)
    assert err.code == ErrorCode.INVALID_REQUEST and err.path == "/name"
    assert len(err.message) < 300
    assert sorted(p.name for p in (tmp_path / "state").rglob("*")) in ([], ["sets"])
