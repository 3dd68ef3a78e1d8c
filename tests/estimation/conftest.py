"""Shared small simulated logs (built once per test run: ``built_once``)."""

from __future__ import annotations

import pytest

from busuq.estimation.bus import BusVariation, TripConditions
from busuq.estimation.simulate import simulate_batch


@pytest.fixture(scope="session")
def road_sim(built_once):
    """Four 6-minute 10 Hz road tests of nominal buses, with sensor noise."""
    return built_once("road_sim", lambda: simulate_batch(
        [12_500.0, 15_000.0, 17_500.0, 19_500.0], 7, duration_s=360.0))


@pytest.fixture(scope="session")
def exact_sim(built_once):
    """Two 10-minute 10 Hz road tests: nominal bus, F_e = 0, exact sensors."""
    return built_once("exact_sim", lambda: simulate_batch(
        [13_000.0, 18_000.0], 3, duration_s=600.0, fe_rms_n=0.0, sensor_noise=False))


@pytest.fixture(scope="session")
def telem_sim(built_once):
    """Two 20-minute 1 Hz telematics trips of varying buses (passengers, gaps)."""
    return built_once("telem_sim", lambda: simulate_batch(
        [13_000.0, 15_000.0],
        11,
        duration_s=1200.0,
        rate_hz=1.0,
        mode="telematics",
        variations=[BusVariation(1.02, 0.88, 1.05, 1.1, 0.03)] * 2,
        conditions=[TripConditions(1.1, 2.0, 0.005)] * 2,
    ))
