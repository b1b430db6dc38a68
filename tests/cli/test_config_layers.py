"""Configuration layers: the shipped config/, then $FOOTSTEP_CONFIG, then --config-dir, later ones winning."""
import argparse
import subprocess
import sys

import pytest

from common.pluginlib import config
from tests.procs import ROOT


@pytest.fixture
def layer(tmp_path, monkeypatch):
    monkeypatch.delenv(config.ENV, raising=False)
    (tmp_path / "params").mkdir()
    (tmp_path / "params" / "mine.yaml").write_text(
        "parameter_sets:\n  my_robot:\n    inherit: default\n    foot: {separation: 0.3}\n"
        "  rtr:\n    plugin_set: default\n")
    (tmp_path / "plugin_sets").mkdir()
    (tmp_path / "plugin_sets" / "planner.yaml").write_text("plugin_sets:\n  my_set:\n    import_from: none\n")
    (tmp_path / "terrain").mkdir()
    (tmp_path / "terrain" / "default.yaml").write_text("parameter_set: {name: my_terrain}\n")
    return tmp_path


def test_a_user_layer_adds_and_replaces_sets_and_files(layer, monkeypatch):
    shipped = config.parameter_sets()
    monkeypatch.setenv(config.ENV, str(layer))
    sets = config.parameter_sets()
    assert set(shipped) < set(sets)
    assert sets["my_robot"].get("foot/separation") == 0.3
    assert sets["my_robot"].get("foot/size/x") == shipped["default"].get("foot/size/x")  # inherited across layers
    assert sets["rtr"].plugin_set == "default" != shipped["rtr"].plugin_set
    assert "my_set" in config.raw_plugin_sets() and "default" in config.raw_plugin_sets()
    assert config.find_file("terrain/default.yaml") == layer / "terrain" / "default.yaml"
    from services.terrain.service import load_config
    assert load_config()[1].name == "my_terrain"


def test_config_dir_flag_layers_on_top_of_the_environment(layer, tmp_path_factory, monkeypatch):
    top = tmp_path_factory.mktemp("top")
    (top / "params").mkdir()
    (top / "params" / "x.yaml").write_text("parameter_sets:\n  my_robot:\n    plugin_set: rtr\n")
    monkeypatch.setenv(config.ENV, str(layer))
    from common.runtime.zenoh_session import add_session_args
    args = add_session_args(argparse.ArgumentParser()).parse_args(["--config-dir", str(top)])
    assert args.config_dir == [str(top)]
    assert config.config_dirs()[-2:] == [layer, top]
    assert config.parameter_sets()["my_robot"].plugin_set == "rtr"
    with pytest.raises(SystemExit):
        add_session_args(argparse.ArgumentParser()).parse_args(["--config-dir", str(top / "missing")])


def test_services_read_the_layers(layer):
    code = ("from services.step_control.service import build_parser; from common.pluginlib import config; "
            f"build_parser().parse_args(['--config-dir', {str(layer)!r}]); print(sorted(config.parameter_sets()))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "my_robot" in out.stdout
