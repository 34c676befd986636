"""Fixtures of the plant-side conformance suite (helpers in :mod:`plant_harness`, processes and the observer node
from :mod:`ros_harness`)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from plant_harness import Observer, Plant


@pytest.fixture
def domain(ros_domain: int) -> int:
    """The test's own ROS domain (claimed free, ``tests/conftest.py``)."""
    return ros_domain


@pytest.fixture(params=["sim", "bridge"])
def plant(request: pytest.FixtureRequest, tmp_path: Path, domain: int) -> Iterator[Plant]:
    p = Plant(request.param, tmp_path, domain)
    try:
        yield p
    finally:
        p.close()


@pytest.fixture
def observer(domain: int) -> Iterator[Observer]:
    with Observer(domain) as obs:
        yield obs
