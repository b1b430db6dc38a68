"""Where state and caches go: STATE/{namespace}/{service}, explicit directories win, a namespace cannot leave
STATE, the cache is found whatever the state directory."""
from pathlib import Path

import pytest

from common.runtime import state


def test_state_is_per_namespace_and_explicit_wins(tmp_path, monkeypatch):
    monkeypatch.setenv("FOOTSTEP_STATE_DIR", str(tmp_path))
    assert state.service_dir("terrain", "atlas/footstep") == tmp_path / "atlas" / "footstep" / "terrain"
    assert state.service_dir("params", "robot1") == tmp_path / "robot1" / "params"
    assert state.service_dir("params", "robot1", explicit=tmp_path / "mine") == tmp_path / "mine"
    monkeypatch.delenv("FOOTSTEP_STATE_DIR")
    assert state.service_dir("terrain", "robot2") == Path("var") / "robot2" / "terrain"


@pytest.mark.parametrize("ns", ["a/../b", "..", "robot/.hidden", "r*"])
def test_a_namespace_cannot_name_a_directory_outside_state(ns):
    with pytest.raises(SystemExit, match="cannot name a state directory"):
        state.namespace_path(ns)


def test_old_layout_goes_to_the_default_namespace_only(tmp_path, monkeypatch):
    monkeypatch.setenv("FOOTSTEP_STATE_DIR", str(tmp_path))
    (tmp_path / "params" / "sets").mkdir(parents=True)
    (tmp_path / "params" / "sets" / "mine.json").write_text("{}")
    (tmp_path / "params" / "unrelated.txt").write_text("kept")
    state.service_dir("params", "robot7")
    assert (tmp_path / "params" / "sets" / "mine.json").exists()  # not another robot's to take
    assert not (tmp_path / "robot7" / "params").exists()
    where = state.service_dir("params", "footstep")
    assert (where / "sets" / "mine.json").read_text() == "{}"
    assert not (tmp_path / "params" / "sets").exists() and (tmp_path / "params" / "unrelated.txt").exists()


def test_the_cache_does_not_follow_the_state_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("FOOTSTEP_STATE_DIR", str(tmp_path / "a"))
    monkeypatch.delenv("FOOTSTEP_CACHE_DIR", raising=False)
    first = state.cache_dir("step_tables")
    monkeypatch.setenv("FOOTSTEP_STATE_DIR", str(tmp_path / "b"))
    assert state.cache_dir("step_tables") == first and tmp_path not in first.parents
    monkeypatch.setenv("FOOTSTEP_CACHE_DIR", str(tmp_path / "cache"))
    assert state.cache_dir("step_tables") == tmp_path / "cache" / "step_tables"
