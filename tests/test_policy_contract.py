"""The policy contract (``busuq.controllers.base.Policy``), over every registered controller
and every shipped policy: one observation or a batch, rows independent, episode starts."""

from __future__ import annotations

import numpy as np
import pytest

from busuq.controllers import CONTROLLERS
from busuq.controllers.base import Policy, as_batch, episode_starts, sensor_columns
from busuq.envs.vector_env import BusAirSuspensionVectorEnv
from busuq.evaluation import resolve_policy, shipped_policies

ROWS = 2
STEPS = 4
SHORT = {"episode_duration_s": 1.0}


def _controller(name):
    cls = CONTROLLERS[name]
    return (lambda venv: cls(venv)), cls.env_requirements()


def _shipped(name):
    _, env_kwargs = resolve_policy(name)
    # a fresh instance each time: loaded again (a policy's state is its own)
    return (lambda venv: resolve_policy(name)[0]), env_kwargs


CASES = [("controller", n) for n in sorted(CONTROLLERS)] + \
        [("shipped", n) for n in sorted(shipped_policies())]


@pytest.mark.parametrize("kind, name", CASES, ids=[f"{k}:{n}" for k, n in CASES])
def test_every_policy_meets_the_contract(kind, name):
    make, env_kwargs = _controller(name) if kind == "controller" else _shipped(name)
    venv = BusAirSuspensionVectorEnv(ROWS, **{**env_kwargs, **SHORT})
    batch = make(venv)
    assert isinstance(batch, Policy)
    singles = [make(venv) for _ in range(ROWS)]
    obs, _ = venv.reset(seed=[11, 12])
    for k in range(STEPS):
        start = np.full(ROWS, k == 0)
        a, state = batch.predict(obs, episode_start=start, deterministic=True)
        assert state is None
        assert a.shape == (ROWS, 4) and a.dtype == np.float32
        assert np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
        for i, p in enumerate(singles):  # each row as its own bus, one observation at a time
            b, _ = p.predict(obs[i], episode_start=bool(start[i]), deterministic=True)
            assert b.shape == (4,) and b.dtype == np.float32
            np.testing.assert_allclose(b, a[i], atol=2e-5, rtol=0,
                                       err_msg=f"{name}: row {i} at step {k}")
        obs, *_ = venv.step(a)
    # an episode start on row 1 only: row 1 acts as a fresh policy would, row 0 goes on
    a, _ = batch.predict(obs, episode_start=np.array([False, True]))
    fresh, _ = make(venv).predict(obs[1], episode_start=True)
    np.testing.assert_allclose(a[1], fresh, atol=2e-5, rtol=0)
    going_on, _ = singles[0].predict(obs[0], episode_start=False)
    np.testing.assert_allclose(a[0], going_on, atol=2e-5, rtol=0)


def test_the_batch_helpers_read_one_observation_or_many_and_refuse_the_rest():
    o, s, single = as_batch(np.zeros(5), True)
    assert o.shape == (1, 5) and single and s.tolist() == [True]
    o, s, single = as_batch(np.zeros((3, 5)), np.array([True, False, True]), np.float32)
    assert o.dtype == np.float32 and not single and s.tolist() == [True, False, True]
    assert as_batch(np.zeros((3, 5)), True)[1].tolist() == [True] * 3
    assert as_batch(np.zeros((3, 5)))[1] is None
    with pytest.raises(ValueError, match="2 flags for 3 observation"):
        as_batch(np.zeros((3, 5)), [True, False])
    with pytest.raises(ValueError, match="expected \\(dim,\\) or \\(n, dim\\)"):
        as_batch(np.zeros((2, 3, 5)))
    venv = BusAirSuspensionVectorEnv(2, **SHORT)
    obs, _ = venv.reset(seed=[1, 2])
    cols = sensor_columns(venv.obs_slices)
    assert cols.tolist() == list(range(20))
    # the reset observation's sensors are all 0: a start without any flag
    assert episode_starts(obs, cols, None).tolist() == [True, True]
    obs, *_ = venv.step(np.zeros((2, 4), np.float32))
    assert episode_starts(obs, cols, None).tolist() == [False, False]
    assert episode_starts(obs, cols, np.array([False, True])).tolist() == [False, True]
