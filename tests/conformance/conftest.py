"""Fixtures of the plant-side conformance suite (helpers in :mod:`plant_harness`)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from plant_harness import DOMAINS, Observer, Plant


@pytest.fixture
def domain(request: pytest.FixtureRequest) -> int:
    """231 or 232, fixed per test function (by name), so one function's runs never change domain."""
    return DOMAINS[sum(request.function.__name__.encode()) % len(DOMAINS)]


@pytest.fixture(params=["sim", "bridge"])
def plant(request: pytest.FixtureRequest, tmp_path: Path, domain: int) -> Iterator[Plant]:
    p = Plant(request.param, tmp_path, domain)
    try:
        yield p
    finally:
        p.close()


@pytest.fixture
def observer(domain: int) -> Iterator[Observer]:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    obs = Observer(domain)
    try:
        yield obs
    finally:
        obs.close()
