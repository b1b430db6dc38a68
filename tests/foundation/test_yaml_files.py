"""Configuration YAML is parsed once per content: an edit is seen at once, a caller's change is its own."""
from common.pluginlib.params import load_parameter_file


def test_an_edit_of_the_same_size_is_read_and_a_callers_change_stays_its_own(tmp_path):
    path = tmp_path / "robot.yaml"
    path.write_text("name: robot\nfoot:\n  size: [0.22, 0.12]\n")
    first = load_parameter_file(path)[0]
    first.data["foot"]["size"][0] = 9.0
    assert load_parameter_file(path)[0].data["foot"]["size"] == [0.22, 0.12]
    path.write_text("name: robot\nfoot:\n  size: [0.25, 0.12]\n")  # same length, same second
    assert load_parameter_file(path)[0].data["foot"]["size"] == [0.25, 0.12]
