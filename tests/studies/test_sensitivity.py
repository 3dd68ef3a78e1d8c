"""The sensitivity study (``busuq.studies.sensitivity``): inputs, indices, errors, resume."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

import busuq.studies.sensitivity as sens
from busuq.controllers import CONTROLLERS, Passive
from busuq.evaluation import resolve_policy
from busuq.studies.sensitivity import (
    DELAY_LEVELS,
    SENSITIVITY_FILES,
    sensitivity_parameters,
    sensitivity_study,
    sobol_by_delay,
)
from busuq.uq import FromScipy, as_joint


def _names(env_kwargs):
    cont, delay, left = sensitivity_parameters(env_kwargs)
    return {p.name: p for p in cont}, delay, left


def test_inputs_and_their_ranges() -> None:
    """[0.5, 2] x the as-built profile per action mode by default; no sensor noise for a
    full-state controller; the camera's inputs only with the look-ahead preview; the
    fleet's mass."""
    semi, delay, left = _names({"action_mode": "semi_active"})
    assert list(semi) == ["actuator_time_constant_s", "accel_noise_std_mps2",
                          "wheel_accel_noise_std_mps2", "deflection_noise_std_m", "mass_kg"]
    assert (semi["actuator_time_constant_s"].low, semi["actuator_time_constant_s"].high) == (
        pytest.approx(0.0075), pytest.approx(0.030))
    assert semi["accel_noise_std_mps2"].high == pytest.approx(0.06)
    assert semi["wheel_accel_noise_std_mps2"].high == pytest.approx(0.2)
    assert semi["deflection_noise_std_m"].high == pytest.approx(0.001)
    assert 12_000 <= semi["mass_kg"].low < semi["mass_kg"].high <= 20_500
    assert (delay.name, delay.low, delay.high) == ("actuator_delay_steps", 0.0, 2.0)
    assert delay.profile == 0.0 and DELAY_LEVELS == (0, 1, 2)
    assert set(left) == {"preview_noise_std_m", "preview_latency_s", "preview_range_near_m"}
    active, delay, _ = _names({"action_mode": "active"})
    assert active["actuator_time_constant_s"].high == pytest.approx(0.040)
    assert delay.profile == 1.0
    _, kw = resolve_policy("preview_lqr")
    full, _, left = _names(kw)
    assert list(full) == ["actuator_time_constant_s", "preview_noise_std_m",
                          "preview_latency_s", "preview_range_near_m", "mass_kg"]
    assert "full state" in left["accel_noise_std_mps2"]
    assert full["preview_range_near_m"].high == pytest.approx(9.0)  # 2 x 4.5 m (far 15 m)
    assert full["preview_latency_s"].high == pytest.approx(0.1)
    assert full["preview_noise_std_m"].high == pytest.approx(0.006)
    near6, _, _ = _names({"preview": "lookahead", "preview_distance_m": 6.0})
    assert near6["preview_range_near_m"].high == pytest.approx(4.5)  # 0.75 x far 6 m
    zero, _, _ = sensitivity_parameters({"action_mode": "active"}, band=(0.0, 2.0))
    assert (zero[0].low, zero[0].high) == (0.0, pytest.approx(0.040))


def test_a_bus_the_controller_cannot_run_on_is_named(tmp_path) -> None:
    """The as-built LQG has no stable design for body accelerometers ten times better
    than the profile's: the study stops, naming the point and the cure."""
    x = np.array([[0.02, 0.003, 0.1, 0.0005, 15_000.0]])
    names = ("actuator_time_constant_s", "accel_noise_std_mps2",
             "wheel_accel_noise_std_mps2", "deflection_noise_std_m", "mass_kg")
    with pytest.raises(ValueError, match=r"accel_noise_std_mps2=0.003.*--band"):
        sens.evaluate_points(x, policy="lqg", options={}, names=names, delay=1,
                             seeds=(1,), overrides={"episode_duration_s": 0.1})


class _Analytic:
    """A model with a known answer: W_k = 400 lag + 5 delay + 0 noise, wheel load =
    mass / 1000 (inputs: lag U(0, 0.03), one noise U(0, 1), the mass)."""

    def __init__(self, delay: int) -> None:
        self.delay = delay
        self.calls = 0

    def __call__(self, x):
        self.calls += 1
        return np.column_stack([400 * x[:, 0] + 5.0 * self.delay, x[:, 2] / 1000.0])

    def output(self, j):
        return lambda x: self(x)[:, j]


def test_indices_of_a_known_model_through_the_study_s_expansion() -> None:
    """Var(400 lag) = 12^2 / 12 = 12, Var(5 delay) = 25 x 2/3: first order = total = 12 /
    (12 + 50/3) for the lag, the rest for the delay, 0 for the noise; the wheel load is
    the mass's alone. The fresh checks of an exact fit are exact."""
    s = sens._settings({"action_mode": "semi_active"})
    mass = sens._mass_distribution(s)
    joint = as_joint([FromScipy(stats.uniform(0.0, 0.03)), FromScipy(stats.uniform(0, 1)),
                      mass])
    models = {}

    def model(d):
        models[d] = _Analytic(d)
        return models[d]

    res = sobol_by_delay(model, joint, ["lag", "noise", "mass_kg"], samples=24, checks=3,
                         rng_seed=[0])
    wk = res["wk_change_vs_passive"]
    v = 12.0 + 25.0 * 2.0 / 3.0
    for kind in ("first_order", "total"):
        got = wk["indices"][kind]
        assert got["lag"] == pytest.approx(12.0 / v, abs=1e-9)
        assert got["actuator_delay_steps"] == pytest.approx(50.0 / 3.0 / v, abs=1e-9)
        assert abs(got["noise"]) < 1e-9 and abs(got["mass_kg"]) < 1e-9
    assert wk["mean"] == pytest.approx(6.0 + 5.0, abs=1e-9)
    assert wk["std"] == pytest.approx(np.sqrt(v), abs=1e-9)
    assert wk["mean_per_delay"] == pytest.approx({"0": 6.0, "1": 11.0, "2": 16.0}, abs=1e-9)
    e = wk["error"]
    assert e["loo_error"] < 1e-20 and e["check_error"] < 1e-20
    assert len(e["checks"]) == 3 * len(DELAY_LEVELS)
    assert all(abs(c["error"]) < 1e-9 for c in e["checks"])
    wl = res["wheel_load_change_vs_passive"]["indices"]
    assert wl["total"]["mass_kg"] > 0.99 and wl["first_order"]["mass_kg"] > 0.99
    assert abs(wl["total"]["actuator_delay_steps"]) < 1e-9  # the same points per level
    # both outputs' fits drew the same points: one evaluation per set of points would do
    assert all(m.calls == 4 for m in models.values())  # (fit + check) x 2 outputs


class _StiffDamper(Passive):
    """Semi-active, one coefficient at all times (20,000 N s/m): blind to its sensors."""

    def __init__(self, env):
        super().__init__(env, damping_n_s_per_m=20_000.0)

    @classmethod
    def env_requirements(cls, **options):
        return {"action_mode": "semi_active"}


SMALL = {"episodes": 1, "duration_s": 0.5, "samples": 14, "checks": 2}


@pytest.fixture(scope="module")
def blind(tmp_path_factory):
    out = tmp_path_factory.mktemp("sens") / "out"
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(CONTROLLERS, "stiff", _StiffDamper)
        res = sensitivity_study(out, ["stiff"], **SMALL)
        yield out, res, mp


def test_a_controller_blind_to_its_sensors_owes_nothing_to_their_noise(blind) -> None:
    """A fixed damper's change against passive is the mass's (and a little the lag's and
    delay's at the episode's start); what the least-squares fit puts on the noise levels,
    which change nothing, stays within its own error figure."""
    _, res, _ = blind
    for ind, err in ((res["indices"], res["error"]),
                     (res["wheel_load"]["indices"], res["wheel_load"]["error"])):
        for name in ("accel_noise_std_mps2", "wheel_accel_noise_std_mps2",
                     "deflection_noise_std_m"):
            assert 0.0 <= ind["total"][name] < max(err["corrected_loo_error"], 1e-12), name
    assert res["indices"]["total"]["mass_kg"] > 0.9
    assert res["error"]["check_error"] < 0.1


def test_study_files_and_json_keys(blind) -> None:
    out, res, _ = blind
    for name in SENSITIVITY_FILES:
        assert (out / name).stat().st_size > 0
    assert json.loads((out / "sensitivity.json").read_text()) == json.loads(json.dumps(res))
    assert res["study"] == "sensitivity" and res["policy"] == "stiff"
    names = [p["name"] for p in res["parameters"]]
    assert names[-1] == "actuator_delay_steps" and "mass_kg" in names
    for kind in ("first_order", "total"):
        assert set(res["indices"][kind]) == set(names)
        assert set(res["wheel_load"]["indices"][kind]) == set(names)
        assert all(-1e-9 <= v <= 1 + 1e-9 for v in res["indices"][kind].values())
    assert all(res["indices"]["first_order"][n] <= res["indices"]["total"][n] + 1e-9
               for n in names)
    e = res["error"]
    assert set(e) >= {"loo_error", "corrected_loo_error", "check_error", "checks",
                      "per_level"}
    assert len(e["checks"]) == SMALL["checks"] * len(DELAY_LEVELS)
    ev = res["evaluations"]
    assert ev["points"] == (SMALL["samples"] + SMALL["checks"]) * len(DELAY_LEVELS)
    assert ev["controller_episodes"] == ev["points"] * SMALL["episodes"]
    assert ev["computed_points"] == ev["points"] and ev["reused_points"] == 0
    md = (out / "sensitivity.md").read_text()
    assert "## stiff" in md and "sensitivity.png" in md and "left out" in md
    assert not [p for p in out.rglob(".*")]


def test_the_fresh_checks_are_direct_evaluations(blind) -> None:
    """A check point evaluated again by the point function gives its listed value."""
    _, res, _ = blind
    c = res["error"]["checks"][0]
    names = tuple(c["inputs"])
    x = np.array([[c["inputs"][n] for n in names]])
    from busuq.evaluation import eval_seeds

    got = sens.evaluate_points(x, policy="stiff", options={}, names=names,
                               delay=c["actuator_delay_steps"],
                               seeds=tuple(eval_seeds(res["settings"]["seed"], 1)),
                               overrides={"episode_duration_s": SMALL["duration_s"]})
    assert got["wk_change_vs_passive"][0] == c["direct"]


def test_a_study_run_again_reuses_its_points(blind) -> None:
    out, res, _ = blind
    again = sensitivity_study(out, ["stiff"], **SMALL)
    assert again["evaluations"]["reused_points"] == again["evaluations"]["points"]
    assert again["evaluations"]["computed_points"] == 0
    assert again["indices"] == res["indices"] and again["error"] == res["error"]
    fresh = sensitivity_study(out, ["stiff"], **SMALL, resume=False)
    assert fresh["evaluations"]["computed_points"] == fresh["evaluations"]["points"]
    assert fresh["indices"] == res["indices"]


def test_an_interrupted_study_resumes_with_the_same_numbers(blind, tmp_path,
                                                           monkeypatch) -> None:
    _, res, _ = blind
    real = sens.evaluate_points
    calls = []

    def stops(x, **kw):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(len(x))
        return real(x, **kw)

    monkeypatch.setattr(sens, "evaluate_points", stops)
    with pytest.raises(KeyboardInterrupt):
        sensitivity_study(tmp_path, ["stiff"], **SMALL)
    assert not any((tmp_path / n).exists() for n in SENSITIVITY_FILES)
    monkeypatch.setattr(sens, "evaluate_points", real)
    again = sensitivity_study(tmp_path, ["stiff"], **SMALL)
    assert again["evaluations"]["reused_points"] == sum(calls)
    assert again["indices"] == res["indices"] and again["error"] == res["error"]


def test_a_failing_figure_leaves_none_of_the_files(blind, tmp_path, monkeypatch) -> None:
    def boom(studies, plt):
        raise OSError("disk full")

    monkeypatch.setattr(sens, "plot_indices", boom)
    with pytest.raises(OSError, match="disk full"):
        sensitivity_study(tmp_path, ["stiff"], **SMALL)
    assert not any((tmp_path / n).exists() for n in SENSITIVITY_FILES)
    assert not [p for p in tmp_path.glob(".*")]


@pytest.mark.parametrize("kwargs, match", [
    ({"policies": []}, "empty"),
    ({"policies": ["sh_add", "sh_add"]}, "more than once"),
    ({"policies": ["bangbang"]}, "bangbang"),
    ({"episodes": 0}, r"episodes=0 .*\[1, 1000\]"),
    ({"checks": 1}, r"checks=1 .*\[2, 1000\]"),
    ({"samples": 3}, r"samples=3 .*\[7, "),
    ({"duration_s": -1.0}, r"duration_s=-1.0 s"),
    ({"workers": 0}, r"workers=0"),
    ({"band": (2.0, 1.0)}, r"band="),
    ({"band": (0.0, 11.0)}, r"band\[1\]=11.0"),
    ({"options": {"design_realism": "real"}, "policies": ["lqg"]}, "design_realism='real'"),
    ({"options": {"design_mass": "true"}, "policies": ["sh_add"]}, "sh_add"),
])
def test_bad_arguments_are_named(tmp_path, kwargs, match) -> None:
    kw = {"policies": ["sh_add"], **SMALL, **kwargs}
    with pytest.raises(ValueError, match=match):
        sensitivity_study(tmp_path, kw.pop("policies"), **kw)
    assert not (tmp_path / "sensitivity.json").exists()
