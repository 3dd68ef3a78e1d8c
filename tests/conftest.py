"""Test-suite wide helpers."""

from __future__ import annotations

import os
import pickle
from collections.abc import Callable
from typing import Any

import pytest


def _built_once(tmp_path_factory: pytest.TempPathFactory, name: str,
                build: Callable[[], Any]) -> Any:
    """``build()``, computed once per test run even across pytest-xdist workers.

    ``make test`` hands tests between two workers, so the tests that share an expensive
    fixture (a simulated fleet, simulated CAN logs) may run on both: the first worker to
    get there builds the value and leaves it (pickled) in the run's shared temporary
    folder, the other loads it. Without xdist it is ``build()``. The value depends only
    on ``build`` (seeded simulations), so every worker sees the same numbers.
    """
    if os.environ.get("PYTEST_XDIST_WORKER") is None:
        return build()
    from filelock import FileLock

    shared = tmp_path_factory.getbasetemp().parent  # this run's, common to its workers
    path = shared / f"built_once-{name}.pkl"
    with FileLock(str(path) + ".lock"):
        if path.is_file():
            return pickle.loads(path.read_bytes())
        value = build()
        tmp = path.with_suffix(".tmp")
        tmp.write_bytes(pickle.dumps(value))
        tmp.replace(path)
        return value


@pytest.fixture(scope="session")
def built_once(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str, Callable[[], Any]], Any]:
    """:func:`_built_once` for a fixture: ``built_once("name", build)``."""
    return lambda name, build: _built_once(tmp_path_factory, name, build)
