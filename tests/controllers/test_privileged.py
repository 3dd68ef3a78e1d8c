"""busuq.controllers.privileged: full-state controllers that read the as-built bus's state."""

from __future__ import annotations

import numpy as np
import pytest

from busuq.controllers import LQG, ActiveMPC, ClippedLQR, PreviewLQR, SemiActiveMPC
from busuq.controllers.privileged import TrueRoadPreview, reading_true_state
from busuq.envs.vector_env import BusAirSuspensionVectorEnv

SHORT = {"episode_duration_s": 0.6, "mass_dist": 15_742.0}


def _env(cls, n=3, **kw):
    opts = {k: v for k, v in kw.items() if k == "preview"}
    env_kw = {k: v for k, v in kw.items() if k != "preview"}
    return BusAirSuspensionVectorEnv(n, **cls.env_requirements(**opts), **SHORT, **env_kw)


@pytest.mark.parametrize("cls, kw", [(ActiveMPC, {}), (ClippedLQR, {}),
                                     (PreviewLQR, {"preview": "lookahead"})])
def test_on_the_ideal_bus_it_is_the_controller_itself(cls, kw):
    env = _env(cls, **kw)
    base, true = cls(env, **kw), reading_true_state(cls)(env, **kw)
    assert type(true.preview) is type(base.preview)
    obs, _ = env.reset(seed=[1, 2, 3])
    start = np.ones(3, bool)
    for _ in range(30):
        a, _ = base.predict(obs, episode_start=start)
        b, _ = true.predict(obs, episode_start=start)
        np.testing.assert_array_equal(a, b)
        obs, *_ = env.step(a)
        start[:] = False


def _drive(cls, actions, realism_kw, steps=40, **kw):
    """The controller's design state from its tracker and from the env's full state while
    ``actions(k, n)`` drive the buses; returns both ``(steps, n, states)``."""
    env = _env(cls, realism="as_built", **realism_kw, **kw)
    ctrl = reading_true_state(cls)(env, **kw)
    obs, _ = env.reset(seed=[4, 5, 6])
    start = np.ones(3, bool)
    tracked, observed = [], []
    for k in range(steps):
        a, _ = ctrl.predict(obs, episode_start=start)  # advances its tracker by a
        tracked.append(ctrl.tracker.state.copy())
        drive = a if actions is None else actions(k, 3)
        obs, *_ = env.step(drive)
        start[:] = False
        # what the env applied and holds: the design's actuator states after the step
        parts = [obs[:, env.obs_slices[n]] for n in ("actuator_applied", "actuator_pending")
                 if n in env.obs_slices]
        observed.append(np.concatenate(parts, axis=1))
        st = ctrl.actuator_states(obs.astype(np.float64))
        ref = observed[-1].astype(np.float64)
        if ctrl.action_mode == "semi_active":  # the force beyond c_ref at the true rate
            ref = -(ref - ctrl.reference_damping_n_s_per_m) * np.tile(
                ctrl.extension_rate(obs), ref.shape[1] // 4)
        np.testing.assert_allclose(st, ref, rtol=1e-12, atol=0)
    return np.array(tracked), np.array(observed)


def test_active_it_reads_the_applied_force_and_the_pending_commands():
    """Driving itself, its tracked actuator is what the env applied (float32 readings);
    when other actions drive the buses (the student's, in DAgger), it reads theirs."""
    tracked, observed = _drive(ActiveMPC, None, {})
    assert observed.shape[2] == 8  # the lag's applied force and one pending command
    np.testing.assert_allclose(tracked, observed, rtol=1e-5, atol=1e-2)
    rng = np.random.default_rng(0)
    tracked, observed = _drive(ActiveMPC, lambda k, n: rng.uniform(-1, 1, (n, 4)), {})
    # the pending command is the action sent one step before, as the env maps it
    assert np.abs(tracked - observed).max() > 100.0


def test_semi_active_it_reads_the_applied_coefficient():
    rng = np.random.default_rng(1)
    acts = rng.uniform(-1, 1, (40, 3, 4)).astype(np.float32)
    _, observed = _drive(SemiActiveMPC, lambda k, n: acts[k], {})
    lo, hi = 1_000.0, 30_000.0
    assert np.all((observed >= lo - 1e-3) & (observed <= hi + 1e-3))
    # the applied coefficient follows the commands through the 15 ms lag, exactly
    lam = np.exp(-0.01 / 0.015)
    c = lo + 0.5 * (acts.astype(np.float64) + 1.0) * (hi - lo)
    np.testing.assert_allclose(observed[1:], c[1:] + (observed[:-1] - c[1:]) * lam,
                               rtol=1e-5)


def test_true_road_preview_is_the_road_the_wheels_meet():
    """From the true road at the camera's points, the preview's sequence is the road each
    front wheel meets (the near field the window does not show remembered), exactly where
    the camera's noisy, late readings are only close."""
    env = _env(PreviewLQR, n=2, preview="lookahead", realism="as_built",
               rear_track_offset_m=0.0, road_classes=("C",))
    ctrl = reading_true_state(PreviewLQR)(env, preview="lookahead")
    camera = PreviewLQR(env, preview="lookahead")
    assert isinstance(ctrl.preview, TrueRoadPreview)
    assert type(camera.preview).__name__ == "CameraRoadPreview"
    obs, info = env.reset(seed=[7, 8])
    v = info["speed_mps"]
    errs: dict[str, list] = {"true": [], "camera": [], "road": []}
    for k in range(env.settings.horizon - 1):
        seqs = {"true": ctrl.preview.samples(obs), "camera": camera.preview.samples(obs)}
        if k >= 50:  # the near field seen by then
            for i in range(2):
                n = np.arange(int((4.5 + 15.0) / 2 / (v[i] * 0.01)))  # well within reach
                want = env.core.road_heights(i, (k + n) * 0.01)[:, :2]
                for name, seq in seqs.items():
                    errs[name].append(seq[i, n, :2] - want)
                errs["road"].append(want)
        obs, *_ = env.step(np.zeros((2, 4), np.float32))
    rms = {k: float(np.sqrt(np.mean(np.concatenate(e) ** 2))) for k, e in errs.items()}
    # linear in the cells (v dt) the true points fill; the camera's 3 mm noise averaged
    assert rms["true"] < 0.03 * rms["road"] and rms["camera"] > 2 * rms["true"]


def test_only_full_state_model_based_controllers():
    with pytest.raises(ValueError, match="not a full-state model-based"):
        reading_true_state(LQG)
    with pytest.raises(ValueError, match="not a full-state model-based"):
        reading_true_state(dict)
