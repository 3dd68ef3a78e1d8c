"""Fixtures of the controller tests."""

from __future__ import annotations

from types import SimpleNamespace

import pytest


class _Settings:
    """An env's settings with realism values added or replaced (what a design reads)."""

    def __init__(self, base, values):
        self._base, self._values = base, dict(values)

    def __getattr__(self, name):
        if name in self._values:
            return self._values[name]
        return getattr(self._base, name)


@pytest.fixture
def with_realism():
    """``with_realism(env, **values)``: ``env`` (unwrapped) whose settings carry the realism
    ``values`` (e.g. ``actuator_time_constant_s``), for the designs that read them; the
    env's dynamics are its own."""

    def make(env, **values):
        u = env.unwrapped
        out = SimpleNamespace(settings=_Settings(u.settings, values), obs_slices=u.obs_slices,
                              preview_distances_m=getattr(u, "preview_distances_m", None))
        out.unwrapped = out
        return out

    return make
