"""The control benchmark (``busuq.studies.benchmark``) and the evaluation values it rests on."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from busuq.controllers import CONTROLLERS, Controller, Passive
from busuq.envs.settings import EnvSettings
from busuq.envs.vector_env import BusAirSuspensionVectorEnv
from busuq.evaluation import (
    EXTRA_METRICS,
    METRICS,
    eval_seeds,
    evaluate_policy,
    resolve_policy,
    shipped_policies,
)
from busuq.studies.benchmark import (
    BENCHMARK_FILES,
    benchmark_entries,
    decile_groups,
    observed_inputs,
    run_benchmark,
)

SHORT = {"episode_duration_s": 0.3}


def _env_variants() -> list[dict[str, Any]]:
    """Env settings that change what a controller acts on or observes, not the episode."""
    out: list[dict[str, Any]] = [
        {}, {"action_mode": "active"}, {"action_mode": "active", "observe_full_state": True},
        {"observe_mass": True, "mass_noise_std_kg": 500.0},
        {"damping_range_n_s_per_m": (500.0, 40_000.0), "max_active_force_n": 8_000.0},
        {"comfort_weight": 5.0, "travel_weight": 0.0}]
    if "preview" in EnvSettings.__dataclass_fields__:  # the road preview, where the env has it
        out += [{"preview": "lookahead", "preview_distance_m": 12.0, "preview_points": 5},
                {"preview": "wheelbase", "preview_noise_std_m": 0.01,
                 "action_mode": "active", "observe_full_state": True}]
    return out


def test_episode_draws_do_not_depend_on_mode_observation_or_preview() -> None:
    """The same reset seeds give the same mass, road class, speed and road (the whole
    table of road heights under the four wheels) whatever the action mode, observation,
    preview, actuator ranges or reward weights: the paired comparison's premise."""
    seeds = eval_seeds(1, 6)
    ref = None
    for kw in _env_variants():
        venv = BusAirSuspensionVectorEnv(6, **{**SHORT, **kw})
        _, info = venv.reset(seed=seeds)
        got = (info["mass_kg"].copy(), info["speed_mps"].copy(), list(info["road_class"]),
               venv.core.road.copy())
        if ref is None:
            ref = got
            assert len(set(ref[2])) > 1 and np.ptp(ref[0]) > 0  # draws that vary
            continue
        np.testing.assert_array_equal(got[0], ref[0], err_msg=str(kw))
        np.testing.assert_array_equal(got[1], ref[1], err_msg=str(kw))
        assert got[2] == ref[2], kw
        np.testing.assert_array_equal(got[3], ref[3], err_msg=str(kw))


def test_every_controller_sees_the_same_episodes() -> None:
    """Every registered controller and shipped policy, through the env keywords it asks
    for, is evaluated on the same masses, classes and speeds for the same seed."""
    names = [*CONTROLLERS, *shipped_policies()]
    ref = None
    for name in names:
        policy, kw = resolve_policy(name)
        r = evaluate_policy(policy, episodes=3, seed=2, env_kwargs={**kw, **SHORT})
        assert set(r["per_episode"]) == {*METRICS, *EXTRA_METRICS}
        assert all(np.all(np.isfinite(v)) for v in r["per_episode"].values()), name
        got = (r["mass_kg"], r["speed_mps"], r["road_class"], r["seeds"])
        if ref is None:
            ref = got
            continue
        np.testing.assert_array_equal(got[0], ref[0], err_msg=name)
        np.testing.assert_array_equal(got[1], ref[1], err_msg=name)
        assert got[2] == ref[2] and got[3] == ref[3], name


def test_passive_is_the_same_reference_in_both_action_modes() -> None:
    """The passive damper (semi-active) and the zero-force actuator beside the same damper
    (active) are the same suspension: one passive run is every controller's reference."""
    a = evaluate_policy("passive", episodes=3, seed=1, env_kwargs=SHORT)
    b = evaluate_policy("passive", episodes=3, seed=1,
                        env_kwargs={**SHORT, "action_mode": "active"})
    for m in METRICS:
        np.testing.assert_allclose(a["per_episode"][m], b["per_episode"][m], rtol=1e-8)
    assert np.all(b["per_episode"]["actuator_power_w"] == 0.0)


class _Constant(Controller):
    """Active: the same normalised force ``level`` at every corner and step."""

    action_mode = "active"
    level = 0.3

    def actions(self, obs):
        return np.full((obs.shape[0], 4), self.level)


def test_actuator_power_stroke_and_force_against_a_single_env_replay() -> None:
    """The vector evaluation's stroke and energy values against a replay in the single env
    (same seeds): max |d|, sum_k sum_i |F (d_k+1 - d_k)| / T and the RMS force."""
    from busuq.envs.bus_env import BusAirSuspensionEnv

    kw = {**SHORT, "action_mode": "active"}
    seeds = eval_seeds(0, 3)
    r = evaluate_policy(_Constant, seeds=seeds, env_kwargs=kw, batch_size=2)
    env = BusAirSuspensionEnv(**kw)
    f = float(np.float32(_Constant.level)) * env.settings.max_active_force_n  # float32 action
    for j, s in enumerate(seeds):
        _, info = env.reset(seed=s)
        d = [info["deflection_m"]]
        done = False
        while not done:
            _, _, term, trunc, info = env.step(np.full(4, _Constant.level, np.float32))
            d.append(info["deflection_m"])
            done = term or trunc
        d = np.array(d)
        duration = (len(d) - 1) * env.settings.control_period_s
        assert r["per_episode"]["deflection_max_m"][j] == pytest.approx(np.abs(d[1:]).max(),
                                                                        rel=1e-9)
        assert r["per_episode"]["actuator_power_w"][j] == pytest.approx(
            np.abs(f * np.diff(d, axis=0)).sum() / duration, rel=1e-6)
        assert r["per_episode"]["actuator_force_rms_n"][j] == pytest.approx(f, rel=1e-12)
    semi = evaluate_policy("skyhook", seeds=seeds, env_kwargs=SHORT)
    assert np.all(semi["per_episode"]["actuator_power_w"] == 0.0)
    assert np.all(semi["per_episode"]["actuator_force_rms_n"] == 0.0)


class _Recorder(Passive):
    """Passive, remembering the ``episode_start`` flags ``predict`` got."""

    calls: list[np.ndarray] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        _Recorder.calls.append(np.array(episode_start))
        return super().predict(observation, state, episode_start, deterministic)


def test_predict_gets_episode_start_on_the_first_step_of_each_batch() -> None:
    _Recorder.calls = []
    evaluate_policy(_Recorder, episodes=3, seed=0, batch_size=2,
                    env_kwargs={"episode_duration_s": 0.05})
    horizon = 5
    starts = list(_Recorder.calls)
    assert len(starts) == 2 * horizon
    assert starts[0].tolist() == [True, True] and starts[horizon].tolist() == [True]
    assert not any(c.any() for k, c in enumerate(starts) if k not in (0, horizon))


def test_timing_counts_every_bus_step() -> None:
    r = evaluate_policy("passive", episodes=3, seed=0, batch_size=2,
                        env_kwargs={"episode_duration_s": 0.05})
    t = r["timing"]
    assert t["bus_steps"] == 3 * 5 and t["predict_s"] > 0 and t["step_s"] > 0


# ----------------------------------------------------------------------------- rows
class _PreviewDummy(Passive):
    """Passive with the preview and design-mass options (it ignores them)."""

    @classmethod
    def env_requirements(cls, **options):
        bad = set(options) - {"preview", "preview_distance_m", "preview_points",
                              "design_mass"}
        if bad:
            raise ValueError(f"no options {sorted(bad)}")
        return {}

    def __init__(self, env, *, preview="lookahead", preview_distance_m=6.0,
                 preview_points=10, design_mass="nominal"):
        super().__init__(env)
        self.options = (preview, preview_distance_m, preview_points, design_mass)


class _CanPreview(_PreviewDummy):
    """A controller that can use a preview but runs without one by default."""

    def __init__(self, env, *, preview="none", preview_distance_m=6.0, preview_points=10,
                 design_mass="nominal"):
        super().__init__(env, preview=preview, preview_distance_m=preview_distance_m,
                         preview_points=preview_points, design_mass=design_mass)


@pytest.fixture
def dummy(monkeypatch):
    monkeypatch.setitem(CONTROLLERS, "dummy", _PreviewDummy)
    monkeypatch.setitem(CONTROLLERS, "can_preview", _CanPreview)
    return "dummy"


def test_rows_of_a_preview_controller(dummy) -> None:
    rows = benchmark_entries([dummy, "can_preview", "skyhook"])
    assert [r.label for r in rows] == ["passive", "dummy", "dummy[wheelbase]", "can_preview",
                                       "skyhook"]
    assert rows[1].options == {"preview": "lookahead"}
    assert rows[2].options == {"preview": "wheelbase"}
    assert rows[3].options == {"preview": "none"}
    assert rows[4].options == {} and rows[4].kind == "controller"
    rows = benchmark_entries(["can_preview"], previews=["none", "wheelbase"])
    assert [r.label for r in rows] == ["passive", "can_preview", "can_preview[wheelbase]"]
    rows = benchmark_entries([dummy], previews=["none", "lookahead"], preview_distance_m=8.0,
                             preview_points=4, design_masses=["nominal", "true"])
    assert [r.label for r in rows] == [
        "passive", "dummy[none]", "dummy[none, true mass]", "dummy[8 m, 4 points]",
        "dummy[8 m, 4 points, true mass]"]
    assert rows[3].options == {"preview": "lookahead", "preview_distance_m": 8.0,
                               "preview_points": 4, "design_mass": "nominal"}
    assert rows[1].options == {"preview": "none", "design_mass": "nominal"}


@pytest.mark.parametrize("kwargs, match", [
    ({"policies": ["skyhook"], "previews": ["lookahead"]}, "no selected controller takes"),
    ({"policies": ["skyhook"], "design_masses": ["true"]}, "no selected controller takes"),
    ({"policies": ["dummy"], "previews": ["wheelbase"], "preview_distance_m": 8.0},
     "preview_distance_m=8.0 is given"),
    ({"policies": ["dummy"], "previews": ["foo"]}, "preview='foo'"),
    ({"policies": ["dummy"], "preview_distance_m": -1.0},
     r"preview_distance_m=-1.0 m .*\(0, 50\] m"),
    ({"policies": ["dummy"], "preview_points": 0}, r"preview_points=0 .*\[1, 100\]"),
    ({"policies": ["dummy"], "design_masses": ["x"]}, "design_mass='x'"),
    ({"policies": ["lqr"], "design_realisms": ["real"]}, "design_realism='real'"),
    ({"policies": ["skyhook"], "design_realisms": ["ideal"]}, "no selected controller takes"),
    ({"policies": ["bangbang"]}, "bangbang"),
    ({"policies": []}, "empty"),
    ({"policies": ["skyhook", "skyhook"]}, "more than once"),
])
def test_bad_rows_are_refused(dummy, kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        benchmark_entries(**kwargs)


def test_default_rows_of_the_model_based_controllers() -> None:
    """The LQR and the LQG also scheduled on the mass estimate by default; each design
    realism asked for is a row of every controller that takes it."""
    rows = benchmark_entries(["lqr", "lqg", "mpc_active", "skyhook"])
    assert [r.label for r in rows] == ["passive", "lqr", "lqr[estimate mass]", "lqg",
                                       "lqg[estimate mass]", "mpc_active", "skyhook"]
    assert rows[2].options == {"design_mass": "estimate"} and rows[1].options == {}
    rows = benchmark_entries(["lqr"], design_masses=["true"])
    assert [r.label for r in rows] == ["passive", "lqr[true mass]"]
    rows = benchmark_entries(["clipped_lqr", "skyhook"], design_realisms=["ideal", "as_built"])
    assert [r.label for r in rows] == ["passive", "clipped_lqr[ideal design]",
                                       "clipped_lqr[as_built design]", "skyhook"]
    assert rows[1].options == {"design_realism": "ideal"}


def test_decile_groups_rank_the_episodes_by_mass() -> None:
    m = np.random.default_rng(0).normal(15_000, 1_500, 53)
    groups = decile_groups(m)
    assert sorted(np.concatenate(groups).tolist()) == list(range(53))
    assert [g.size for g in groups] == [6, 6, 6] + [5] * 7
    for lo, hi in zip(groups[:-1], groups[1:], strict=True):
        assert m[lo].max() <= m[hi].min()


# ----------------------------------------------------------------------------- study
CONTROLLER_KEYS = {"label", "policy", "options", "kind", "action_mode", "env_kwargs", "inputs",
                   "training_runs", "metrics", "wk_accel_rms_mps2", "wk_change_vs_passive",
                   "wheel_load_rms_n", "wheel_load_change_vs_passive", "stroke", "energy",
                   "terminations", "deciles", "worst_decile", "cost", "interval", "wall_s",
                   "cached", "rank"}


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    """A small benchmark: three controllers, the shipped policy, and a policy folder of
    two training runs (the shipped PPO and Ass1-trained PPO models as its two seeds)."""
    tmp = tmp_path_factory.mktemp("bench")
    seeds_dir = tmp / "two_seeds"
    shipped = shipped_policies()
    for k, name in enumerate(("ppo_semi_active", "ppo_semi_active_ass1")):
        shutil.copytree(shipped[name], seeds_dir / f"seed_{k}")
    out = tmp / "out"
    res = run_benchmark(out, policies=["skyhook", "lqr", "ppo_semi_active", "ppo_semi_active_ass1",
                                       str(seeds_dir)],
                        episodes=20, seed=3, duration_s=0.5, n_resamples=300)
    return out, res


def _runs(out: Path) -> dict[str, dict]:
    rows = [json.loads(p.read_text())["row"] for p in (out / "runs").glob("*.json")]
    return {r["label"]: r for r in rows}


def test_benchmark_files_and_json_keys(small_study) -> None:
    out, res = small_study
    for name in BENCHMARK_FILES:
        assert (out / name).stat().st_size > 0
    assert json.loads((out / "benchmark.json").read_text()) == json.loads(json.dumps(res))
    assert set(res) >= {"study", "settings", "reference", "episodes", "deciles",
                        "controllers", "machine", "wall_s", "command"}
    assert res["settings"]["episodes"] == 20 and res["settings"]["seed"] == 3
    assert res["settings"]["eval_seeds"] == [eval_seeds(3, 20)[0], eval_seeds(3, 20)[-1]]
    labels = [c["label"] for c in res["controllers"]]
    assert sorted(labels) == sorted(["passive", "skyhook", "lqr", "lqr[estimate mass]",
                                     "ppo_semi_active",
                                     "ppo_semi_active_ass1", "two_seeds"])
    for c in res["controllers"]:
        assert set(c) >= CONTROLLER_KEYS, c["label"]
        assert set(c["metrics"]) == set(METRICS)
        assert len(c["deciles"]) == 10
        iv = c["wk_change_vs_passive"]
        assert iv["low"] <= iv["value"] <= iv["high"]
        assert (c["energy"] is None) == (c["action_mode"] == "semi_active")
    md = (out / "report.md").read_text()
    assert all(f"| {lab}" in md for lab in labels)
    assert "improvement.png" in md and "deciles.png" in md
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary files


def test_benchmark_numbers_from_the_per_episode_runs(small_study) -> None:
    """Every change, decile and rank recomputed from the per-episode values saved in
    runs/*.json: mean(ctrl) / mean(passive) - 1, within each mass decile, sorted."""
    out, res = small_study
    runs = _runs(out)
    p = runs["passive"]["runs"][0]
    pwk = np.array(p["per_episode"]["wk_accel_rms_mps2"])
    pwl = np.array(p["per_episode"]["wheel_load_rms_n"])
    order = np.argsort(np.array(p["mass_kg"]), kind="stable")
    groups = np.array_split(order, 10)
    by_label = {c["label"]: c for c in res["controllers"]}
    for label, row in runs.items():
        c = by_label[label]
        wk = np.array([r["per_episode"]["wk_accel_rms_mps2"] for r in row["runs"]])
        wl = np.array([r["per_episode"]["wheel_load_rms_n"] for r in row["runs"]])
        assert c["wk_change_vs_passive"]["value"] == pytest.approx(
            wk.mean() / pwk.mean() - 1.0, abs=1e-14)
        assert c["wheel_load_change_vs_passive"]["value"] == pytest.approx(
            wl.mean() / pwl.mean() - 1.0, abs=1e-14)
        for d, g in zip(c["deciles"], groups, strict=True):
            assert d["wk_change_vs_passive"]["value"] == pytest.approx(
                wk[:, g].mean() / pwk[g].mean() - 1.0, abs=1e-14)
        worst = max(range(10), key=lambda k: c["deciles"][k]["wk_change_vs_passive"]["value"])
        assert c["worst_decile"]["decile"] == worst + 1
        assert c["terminations"] == sum(int(np.sum(r["terminated"])) for r in row["runs"])
    changes = [c["wk_change_vs_passive"]["value"] for c in res["controllers"]]
    assert changes == sorted(changes)
    assert [c["rank"] for c in res["controllers"]] == list(range(1, len(changes) + 1))


def test_a_policy_of_several_training_runs(small_study) -> None:
    """The two-run folder pools its runs; each run's change is that policy's own row."""
    _, res = small_study
    by_label = {c["label"]: c for c in res["controllers"]}
    two = by_label["two_seeds"]
    assert two["training_runs"] == 2 and "two-stage" in two["interval"]
    per_run = [r["wk_change_vs_passive"] for r in two["per_run"]]
    assert per_run == pytest.approx([by_label["ppo_semi_active"]["wk_change_vs_passive"]
                                     ["value"],
                                     by_label["ppo_semi_active_ass1"]["wk_change_vs_passive"]
                                     ["value"]], abs=1e-14)
    assert two["wk_change_vs_passive"]["value"] == pytest.approx(np.mean(per_run), abs=1e-14)


def test_benchmark_resumes_from_its_runs(small_study) -> None:
    out, res = small_study
    again = run_benchmark(out, policies=["skyhook", "lqr", "ppo_semi_active",
                                         "ppo_semi_active_ass1", str(out.parent / "two_seeds")],
                          episodes=20, seed=3, duration_s=0.5, n_resamples=300)
    assert all(c["cached"] for c in again["controllers"])
    for a, b in zip(res["controllers"], again["controllers"], strict=True):
        assert a["label"] == b["label"]
        assert a["wk_change_vs_passive"] == b["wk_change_vs_passive"]
        assert a["deciles"] == b["deciles"]
    # other settings: evaluated again (not reused)
    other = run_benchmark(out, policies=["skyhook"], episodes=20, seed=4, duration_s=0.5,
                          n_resamples=300)
    assert not any(c["cached"] for c in other["controllers"])


def test_benchmark_does_not_reuse_runs_of_other_code(tmp_path, monkeypatch) -> None:
    """A run file made by other controller or env sources (their sha256) is not reused."""
    import busuq.studies.benchmark as bm

    kw = {"policies": ["skyhook"], "episodes": 20, "duration_s": 0.1, "n_resamples": 100}
    run_benchmark(tmp_path, **kw)
    assert all(c["cached"] for c in run_benchmark(tmp_path, **kw)["controllers"])
    monkeypatch.setattr(bm, "_CODE_HASH", "0" * 64)  # as if a source had changed
    assert not any(c["cached"] for c in run_benchmark(tmp_path, **kw)["controllers"])


class _FailsLater(Passive):
    steps = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        _FailsLater.steps += 1
        if _FailsLater.steps > 3:
            raise RuntimeError("controller failed")
        return super().predict(observation, state, episode_start, deterministic)


class _OtherEpisodes(Passive):
    @classmethod
    def env_requirements(cls, **options):
        return {"mass_dist": "ass1"}  # other masses on the same seeds


def test_a_failing_benchmark_leaves_none_of_its_files(tmp_path, monkeypatch) -> None:
    monkeypatch.setitem(CONTROLLERS, "fails", _FailsLater)
    out = tmp_path / "b"
    with pytest.raises(RuntimeError, match="controller failed"):
        run_benchmark(out, policies=["skyhook", "fails"], episodes=20, duration_s=0.1,
                      n_resamples=100)
    assert not any((out / name).exists() for name in BENCHMARK_FILES)
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["passive.json", "skyhook.json"]
    assert not [p for p in out.rglob(".*")]
    # a failure while writing the files (the last figure): none of them is left either
    import busuq.studies.benchmark as bm

    def boom(result, plt):
        raise OSError("disk full")

    monkeypatch.setattr(bm, "_plot_deciles", boom)
    with pytest.raises(OSError, match="disk full"):
        run_benchmark(out, policies=["skyhook"], episodes=20, duration_s=0.1, n_resamples=100)
    assert not any((out / name).exists() for name in BENCHMARK_FILES)
    assert not [p for p in out.rglob(".*")]


def test_a_controller_on_other_episodes_is_refused(tmp_path, monkeypatch) -> None:
    monkeypatch.setitem(CONTROLLERS, "other", _OtherEpisodes)
    with pytest.raises(RuntimeError, match="not paired"):
        run_benchmark(tmp_path, policies=["other"], episodes=20, duration_s=0.1,
                      n_resamples=100)
    assert not any((tmp_path / name).exists() for name in BENCHMARK_FILES)


def test_observed_inputs_name_the_privileged_ones() -> None:
    assert observed_inputs({}) == "sensors"
    assert observed_inputs({"observe_full_state": True}) == "full state*"
    assert observed_inputs({"observe_mass": True}) == "sensors + true mass*"
    assert observed_inputs({"observe_mass": True, "mass_noise_std_kg": 190.0}) == (
        "sensors + mass estimate (190 kg)")
    if "preview" in EnvSettings.__dataclass_fields__:
        assert observed_inputs({"preview": "lookahead", "preview_distance_m": 8.0}) == (
            "sensors + preview 8 m")
        assert observed_inputs({"preview": "wheelbase", "preview_noise_std_m": 0.002,
                                "observe_full_state": True}) == (
            "full state* + wheelbase preview (noise 2 mm)")


@pytest.mark.parametrize("module", ["busuq.learned", "busuq.studies.benchmark",
                                    "busuq.intervals", "busuq.envs.episode",
                                    "busuq.utils.validation"])
def test_a_change_to_any_source_a_row_depends_on_changes_the_cache_key(module, monkeypatch):
    """Every source of busuq is in the run files' key (a learned-policy module, the
    benchmark's own runner, the env, the shared validators): a change to any of them
    leaves no stale cached row."""
    import importlib
    from pathlib import Path

    import busuq.studies.benchmark as bm

    target = Path(importlib.import_module(module).__file__).resolve()
    assert target in bm._source_files()
    monkeypatch.setattr(bm, "_CODE_HASH", None)
    before = bm._code_hash()
    real = Path.read_bytes

    def edited(self):
        data = real(self)
        return data + b"\n# edited\n" if self.resolve() == target else data

    monkeypatch.setattr(Path, "read_bytes", edited)
    monkeypatch.setattr(bm, "_CODE_HASH", None)
    assert bm._code_hash() != before
