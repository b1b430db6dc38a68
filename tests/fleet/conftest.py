import pytest

from tests.procs import Router


@pytest.fixture
def router():
    r = Router()
    yield r
    r.stop()
