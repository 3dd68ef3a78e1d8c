"""The studies on Dask give the serial numbers, bit for bit: the benchmark, the sensitivity
study and the distillation's grouped rollouts, on one loopback cluster of two workers
reached by its scheduler address (``--scheduler``), and one through ``--workers``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from busuq.distillation import distill
from busuq.learned import FeatureSpec
from busuq.studies.benchmark import run_benchmark
from busuq.studies.sensitivity import sensitivity_study

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scheduler():
    import logging

    from distributed import LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None,
                           silence_logs=logging.ERROR)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


def _per_episode(out):
    rows = {}
    for p in sorted((out / "runs").rglob("*.json")):
        row = json.loads(p.read_text())["row"]
        rows[str(p.relative_to(out))] = [r["per_episode"] for r in row["runs"]]
    return rows


def test_benchmark_on_dask_is_the_serial_benchmark(tmp_path, scheduler) -> None:
    """Every per-episode value, change, interval, decile and gap: the same bits (a learned
    policy, a model-based controller designed for each bus and its ideal design)."""
    kw = {"policies": ["skyhook", "clipped_lqr", "ppo_semi_active"],
          "realisms": ["ideal", "as_built"], "episodes": 20, "duration_s": 0.2,
          "n_resamples": 200}
    serial = run_benchmark(tmp_path / "serial", **kw)
    dask = run_benchmark(tmp_path / "dask", **kw, scheduler=scheduler)
    assert dask["executor"] == "dask (scheduler)" and serial["executor"] == "serial"
    assert _per_episode(tmp_path / "serial") == _per_episode(tmp_path / "dask")
    for bus in serial["buses"]:
        for a, b in zip(serial["buses"][bus]["controllers"], dask["buses"][bus]["controllers"],
                        strict=True):
            for key in ("label", "rank", "metrics", "wk_change_vs_passive",
                        "wheel_load_change_vs_passive", "deciles", "stroke", "energy"):
                assert a[key] == b[key], (bus, a["label"], key)
    assert serial["reality_gap"] == dask["reality_gap"]


def test_sensitivity_on_dask_is_the_serial_study(tmp_path, scheduler) -> None:
    kw = {"episodes": 1, "duration_s": 0.3, "samples": 8, "checks": 2, "band": (0.5, 2.0)}
    serial = sensitivity_study(tmp_path / "serial", ["sh_add"], **kw)
    dask = sensitivity_study(tmp_path / "dask", ["sh_add"], **kw, scheduler=scheduler)
    assert serial["executor"] == "serial" and dask["executor"] == "dask"
    for key in ("indices", "error", "wheel_load", "mean_points", "std_points"):
        assert serial[key] == dask[key], key


def test_distillation_rollouts_on_dask_give_the_serial_weights(tmp_path, scheduler) -> None:
    """Two rollout groups (an MPC teacher, a mass estimate in the student's inputs): the
    weights, the log's losses and W_k values of the serial run, on two workers; a run
    stopped after its first iteration and resumed on Dask gives them too."""
    kw = dict(teacher="mpc_semi_active", teacher_options={"preview": "none",
                                                          "design_mass": "true"},
              env_kwargs={"action_mode": "semi_active", "episode_duration_s": 0.4,
                          "observe_mass": True, "mass_noise_std_kg": 190.0},
              features=FeatureSpec(sensor_history=2, action_history=1, mass_observer=True,
                                   mass_estimate=True),
              hidden=(16,), n_envs=6, iterations=2, fit_steps=20, batch_size=64, stride=1,
              heldout_episodes=3, seed=3, rollout_groups=2)
    a = distill(out=tmp_path / "serial", **kw)
    b = distill(out=tmp_path / "dask", scheduler=scheduler, **kw)
    part = distill(out=tmp_path / "resumed", max_wall_s=0.0, **kw)
    assert part["training"]["iterations_done"] == 1
    c = distill(out=tmp_path / "resumed", resume=True, scheduler=scheduler, **kw)
    wa = torch.load(tmp_path / "serial" / "policy.pt", weights_only=True)
    for other in ("dask", "resumed"):
        wb = torch.load(tmp_path / other / "policy.pt", weights_only=True)
        assert all(torch.equal(wa[k], wb[k]) for k in wa), other
    keys = ("fit_loss", "heldout_loss", "student_wk_rms_mps2", "teacher_wk_rms_mps2",
            "samples")
    for cfg in (b, c):
        for ra, rb in zip(a["training"]["log"], cfg["training"]["log"], strict=True):
            assert [ra[k] for k in keys] == [rb[k] for k in keys] or np.isnan(
                ra["student_wk_rms_mps2"])
    assert a["training"]["rollout_groups"] == 2
    with pytest.raises(ValueError, match="other arguments"):
        distill(out=tmp_path / "resumed", resume=True, **{**kw, "rollout_groups": 3})


def test_the_benchmark_command_on_workers(tmp_path, capsys) -> None:
    from busuq.cli import main

    base = ["evaluate", "--study", "benchmark", "--policies", "skyhook", "--episodes", "20",
            "--duration-s", "0.2", "--resamples", "200", "--realism", "ideal,as_built",
            "--json"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 0
    serial = json.loads(capsys.readouterr().out)
    assert main([*base, "--out", str(tmp_path / "b"), "--workers", "2"]) == 0
    dask = json.loads(capsys.readouterr().out)
    assert dask["executor"] == "dask (2 workers)"
    assert serial["reality_gap"] == dask["reality_gap"]


def test_grouped_rollouts_keep_each_bus_on_its_realism_draw(tmp_path, scheduler) -> None:
    """Domain randomisation split into rollout groups: a bus rides on the draw it has in
    one batch (the draws split the buses evenly, the groups split them again), so a teacher
    that acts per bus (the LQR) gives the one-batch samples, serially and on Dask (to float
    rounding: a batch of another size sums its products in another order)."""
    from busuq.distillation import Distiller, _GroupedRollouts

    spec = {"teacher": "lqr", "teacher_options": {}, "features": {
        "sensor_history": 2, "action_history": 1}, "hidden": [8], "init_seed": 1,
        "env_kwargs": {"action_mode": "active", "realism": "as_built",
                       "episode_duration_s": 0.3}}
    from busuq.learned import FeatureSpec

    d = Distiller(**{**spec, "features": FeatureSpec(**spec["features"]),
                     "hidden": tuple(spec["hidden"])}, n_envs=7)
    draws = [{"actuator_time_constant_s": 0.01, "accel_noise_std_mps2": 0.02},
             {"actuator_time_constant_s": 0.03, "accel_noise_std_mps2": 0.05}]
    seeds = list(range(50, 57))
    rows = np.array([True, False, True, False, False, True, False])
    one = _GroupedRollouts(d, spec, 1, None)(seeds, rows, 1, np.random.default_rng(0),
                                             realism=draws)
    three = _GroupedRollouts(d, spec, 3, None)(seeds, rows, 1, np.random.default_rng(0),
                                               realism=draws)
    from busuq.uq import dask_client

    with dask_client(None, scheduler, None) as client:
        on_dask = _GroupedRollouts(d, spec, 3, client)(seeds, rows, 1,
                                                       np.random.default_rng(0),
                                                       realism=draws)
    # the samples come per step, buses in order: compare them per bus and step
    n_steps = one["x"].shape[0] // 7
    for key in ("x", "y", "w"):
        a = one[key].reshape(n_steps, 7, -1)
        for other in (three, on_dask):
            groups = np.split(other[key], np.cumsum([3 * n_steps, 2 * n_steps]))
            b = np.concatenate([g.reshape(n_steps, size, -1)
                                for g, size in zip(groups, (3, 2, 2), strict=True)], axis=1)
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-9, err_msg=key)
    np.testing.assert_allclose(one["wk_rms"], three["wk_rms"], rtol=1e-9)
    np.testing.assert_allclose(one["wk_rms"], on_dask["wk_rms"], rtol=1e-9)
    # a different split of the draws is a different episode set: the check can fail
    swapped = _GroupedRollouts(d, spec, 1, None)(seeds, rows, 1, np.random.default_rng(0),
                                                 realism=draws[::-1])
    assert not np.allclose(one["wk_rms"], swapped["wk_rms"], rtol=1e-4)
