from functools import cache
from pathlib import Path

import pytest

from tests.procs import Router


@pytest.fixture
def router():
    r = Router()
    yield r
    r.stop()


@cache
def _names_the_serial_marker(path: str) -> bool:
    return "pytest.mark.serial" in Path(path).read_text()


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Refuse a serial test whose file does not name ``pytest.mark.serial``: `make test`'s serial pass collects
    only the files that do (the Makefile's SERIAL_FILES), so such a test would run in neither pass."""
    hidden = sorted({item.nodeid.split("::")[0] for item in items
                     if item.get_closest_marker("serial") and not _names_the_serial_marker(str(item.path))})
    if hidden:
        raise pytest.UsageError(f"serial tests in files that do not name pytest.mark.serial: {hidden}; "
                                "mark them in the file (the Makefile's serial pass greps for it)")
