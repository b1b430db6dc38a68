"""The paper's Fig. 1 and the plugin-set semantics of the original's pluginlib."""
import pytest

from common.pluginlib.params import ParameterSet
from common.pluginlib.plugins import Plugin, PluginDatabase, PluginError, PluginManager, load_plugin_sets


class Drawable(Plugin):
    def draw(self) -> str:
        raise NotImplementedError


class Circle(Drawable):
    def draw(self):
        return f"circle r={self.param('radius', 1.0)}"


class Rectangle(Drawable):
    def draw(self):
        return "rectangle"


class Image(Drawable):
    def draw(self):
        return "image"


class Canvas(Plugin):
    singleton = True


class PaperCanvas(Canvas):
    pass


class ScreenCanvas(Canvas):
    pass


class Counting(Plugin):
    created = 0

    def __init__(self, name, params=None):
        super().__init__(name, params)
        Counting.created += 1


@pytest.fixture
def db():
    d = PluginDatabase()
    d.register_all([Circle, Rectangle, Image, PaperCanvas, ScreenCanvas, Counting])
    return d


def test_lookup_by_base_class_returns_all_drawables_in_set_order(db):
    pm = PluginManager(db)
    sets = load_plugin_sets({"plugin_sets": {"fig1": {"Rectangle": "none", "Circle": "none", "Image": "none",
                                                      "PaperCanvas": "none"}}}, db)
    pm.load_set(sets["fig1"])
    drawables = pm.get_plugins(Drawable)
    assert [p.draw() for p in drawables] == ["rectangle", "circle r=1.0", "image"]
    assert pm.get_plugins(Circle) == [drawables[1]]
    assert isinstance(pm.get_plugin(Canvas), PaperCanvas)


def test_second_singleton_replaces_the_first(db):
    from common.pluginlib.plugins import PluginDescription
    pm = PluginManager(db)
    pm.add(PluginDescription("paper", "PaperCanvas"))
    pm.add(PluginDescription("circle", "Circle"))
    pm.add(PluginDescription("screen", "ScreenCanvas"))
    canvases = pm.get_plugins(Canvas)
    assert len(canvases) == 1 and isinstance(canvases[0], ScreenCanvas)
    assert pm.names() == ["circle", "screen"]


def test_set_with_two_singletons_of_one_type_is_refused_and_nothing_changes(db):
    pm = PluginManager(db)
    sets = load_plugin_sets({"plugin_sets": {"a": {"Circle": "none"},
                                             "bad": {"PaperCanvas": "none", "ScreenCanvas": "none"}}}, db)
    pm.load_set(sets["a"], "a")
    with pytest.raises(PluginError, match="only one"):
        pm.load_set(sets["bad"], "bad")
    assert pm.names() == ["Circle"] and pm.loaded_set == "a"


def test_import_params_and_inheritance(db):
    sets = load_plugin_sets({"plugin_sets": {
        "base": {"big_circle": {"import": "Circle", "params": {"radius": 5.0, "color": "red"}}},
        "derived": {"Image": "none",
                    "huge_circle": {"import": "big_circle", "params": {"radius": 9.0}},
                    "alias": "huge_circle",
                    "by_path": {"import": "tests.foundation.test_plugins:Rectangle"}},
    }}, db)
    desc = {d.name: d for d in sets["derived"]}
    assert desc["huge_circle"].params == {"radius": 9.0, "color": "red"}
    assert desc["alias"].params == {"radius": 9.0, "color": "red"}
    pm = PluginManager(db)
    pm.load_set(sets["derived"])
    assert [p.draw() for p in pm.get_plugins(Drawable)] == ["image", "circle r=9.0", "circle r=9.0", "rectangle"]
    info = {d["name"]: d for d in pm.describe()}
    assert info["huge_circle"]["params"]["color"] == "red"
    assert "Drawable" in info["by_path"]["types"]


def test_unknown_plugin_and_cycles_are_clear_errors(db):
    with pytest.raises(PluginError, match="unknown plugin 'Triangle'"):
        load_plugin_sets({"plugin_sets": {"s": {"Triangle": "none"}}}, db)
    with pytest.raises(PluginError, match="cycle"):
        load_plugin_sets({"plugin_sets": {"s": {"a": "b", "b": "a"}}}, db)
    with pytest.raises(PluginError, match="cannot import"):
        load_plugin_sets({"plugin_sets": {"s": {"x": {"import": "no.such.module:Thing"}}}}, db)


def test_swapping_sets_recreates_only_what_changed(db):
    sets = load_plugin_sets({"plugin_sets": {
        "one": {"counter": {"import": "Counting", "params": {"k": 1}}, "Circle": "none", "Image": "none"},
        "two": {"counter": {"import": "Counting", "params": {"k": 1}}, "Circle": {"params": {"radius": 2.0}},
                "Rectangle": "none"},
    }}, db)
    pm = PluginManager(db)
    pm.load_set(sets["one"], "one")
    counter = pm.get_plugin(Counting)
    before = Counting.created
    report = pm.load_set(sets["two"], "two")
    assert report.kept == ["counter"]
    assert sorted(report.created) == ["Circle", "Rectangle"]
    assert report.removed == ["Image"]
    assert pm.get_plugin(Counting) is counter and Counting.created == before
    assert pm.get_plugin(Circle).draw() == "circle r=2.0"
    report = pm.load_set(sets["two"], "two", global_params=ParameterSet("p", {"x": 1}))
    assert sorted(report.reconfigured) == ["Circle", "Rectangle", "counter"] and not report.created


def test_entry_point_discovery_skips_nothing_it_can_load(db, monkeypatch):
    from importlib import metadata

    class EP:
        name = "EpCircle"

        def load(self):
            return Circle

    class Broken:
        name = "Broken"

        def load(self):
            raise ImportError("missing dependency")

    monkeypatch.setattr(metadata, "entry_points", lambda group: [EP(), Broken()] if group == "footstep.plugins" else [])
    assert db.discover() == ["EpCircle"]
    assert db.resolve("EpCircle") is Circle


def test_an_entry_importing_its_own_name_means_the_class(db):
    sets = load_plugin_sets({"plugin_sets": {
        "a": {"Circle": {"import": "Circle", "params": {"radius": 3.0}}},
        "b": {"Circle": {"import": "Circle", "params": {"radius": 4.0}}, "Image": "none"},
    }}, db)
    assert [(d.name, d.cls, d.params) for d in sets["b"]] == [("Circle", "Circle", {"radius": 4.0}),
                                                              ("Image", "Image", {})]
