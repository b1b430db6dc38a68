"""The shared rule for client-given file names."""
import pytest

from common.model.errors import ErrorCode, ServiceError
from common.runtime.names import safe_name


@pytest.mark.parametrize("name", ["course_a", "map-2026.12.15", "x" * 64, "Ramp 3", "ü"])
def test_plain_names_pass_unchanged(name):
    assert safe_name(name) == name


@pytest.mark.parametrize("name", ["", "a/b", "/etc/passwd", "..", "a..b", "../x", "a\x00b", "x" * 65, "a\\b",
                                  ".hidden", "line\nbreak", 3, None, ["a"]])
def test_names_that_could_leave_the_directory_are_invalid_requests(name):
    with pytest.raises(ServiceError) as e:
        safe_name(name)
    assert e.value.code == ErrorCode.INVALID_REQUEST and e.value.path == "/name"


def test_the_error_quotes_little_of_a_long_name():
    with pytest.raises(ServiceError) as e:
        safe_name("y" * 10_000)
    assert len(str(e.value)) < 200
