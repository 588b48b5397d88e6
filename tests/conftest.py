import functools

import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.model import data_dir, load_example_robot


@functools.lru_cache(maxsize=None)
def cached_robot(source: str, lock: tuple = ()):
    if source in ("xy_table", "two_link_arm"):
        return ar.load_robot(str(data_dir("urdf") / f"{source}.urdf"))
    return load_example_robot(source, lock_joints=list(lock) or None)


@pytest.fixture(scope="session")
def xy_table():
    return cached_robot("xy_table")


@pytest.fixture(scope="session")
def two_link_arm():
    return cached_robot("two_link_arm")


@pytest.fixture
def rng():
    return np.random.default_rng(0)
