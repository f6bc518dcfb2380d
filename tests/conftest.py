"""Shared fixtures: the default scenario and one seeded occluded scene (built once), and
the testing harness's (``station.testing``)."""

from __future__ import annotations

import warnings

import pytest

from station.testing import occgrasp_scenario, staged  # noqa: F401  (the harness's fixtures)

warnings.filterwarnings("ignore", category=DeprecationWarning)


@pytest.fixture(scope="session")
def scenario():
    from station.sim.scenario import load_scenario

    return load_scenario()


@pytest.fixture(scope="session")
def occluded_scene(scenario):
    """Seed 8 at 40-60 % visible: the scene most station/perception tests share."""
    from station.scenes import generate_scene

    return generate_scene(scenario, seed=8, visible=(0.4, 0.6))
