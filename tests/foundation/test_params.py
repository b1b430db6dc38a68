import pytest

from common.pluginlib.params import ParameterError, ParameterSet, load_parameter_dir


def test_typed_getters_and_defaults():
    p = ParameterSet("atlas", {"foot": {"size": {"x": 0.26, "y": 0.14}}, "bins": 32, "flag": True,
                               "poly": [0, 0.1, 0.2]})
    assert p.get_float("foot/size/x") == 0.26
    assert p.get_float("bins") == 32.0
    assert p.get_int("bins") == 32
    assert p.get_floats("poly") == [0.0, 0.1, 0.2]
    assert p.get_float("missing/key", 1.5) == 1.5
    with pytest.raises(ParameterError, match="must be an integer"):
        p.get_int("foot/size/x")
    with pytest.raises(ParameterError, match="has no parameter"):
        p.get("foot/size/z")
    with pytest.raises(ParameterError, match="true or false"):
        p.get_bool("bins")
    assert p.subset("foot").get_float("size/y") == 0.14
    assert sorted(p.keys()) == ["bins", "flag", "foot/size/x", "foot/size/y", "poly"]


def test_round_trip_through_a_message():
    p = ParameterSet("rough", {"plugin_set": "rtr", "a": {"b": 1}}, revision=4)
    q = ParameterSet.from_dict(p.to_dict())
    assert q == p and q.plugin_set == "rtr" and q.revision == 4


def test_directory_store_with_inheritance(tmp_path):
    (tmp_path / "a.yaml").write_text("parameter_sets:\n  base:\n    plugin_set: default\n    foot: {x: 1.0, y: 2.0}\n"
                                     "  child:\n    inherit: base\n    foot: {y: 3.0}\n    plugin_set: rtr\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.yaml").write_text("name: solo\nbins: 64\n")
    sets = load_parameter_dir(tmp_path)
    assert sorted(sets) == ["base", "child", "solo"]
    assert sets["child"].get("foot") == {"x": 1.0, "y": 3.0}
    assert sets["child"].plugin_set == "rtr"
    assert sets["solo"].get_int("bins") == 64
    (tmp_path / "c.yaml").write_text("name: base\n")
    with pytest.raises(ValueError, match="defined twice"):
        load_parameter_dir(tmp_path)
