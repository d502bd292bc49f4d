import pytest
from hypothesis import settings

from core.experiments.table1 import table1


@pytest.fixture(scope="session")
def t1():
    """The whole identify -> train -> track chain, once per session (no baselines: a test of its own)."""
    return table1(baselines=False)


# the first call of a compiled function loads it from numba's cache: no per-example deadline
settings.register_profile("stribeck", deadline=None, max_examples=200)
settings.load_profile("stribeck")
