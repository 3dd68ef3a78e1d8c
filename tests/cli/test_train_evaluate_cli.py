"""``busuq train`` and ``busuq evaluate``: outputs, JSON schema, seeds, errors (exit 2)."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from busuq.cli import main
from busuq.training import TRAIN_SEED_LIMIT, train


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_evaluate_baseline_json_schema_and_disjoint_seeds(capsys):
    out = _json(capsys, ["evaluate", "--policy", "passive", "--episodes", "2", "--seed", "1",
                         "--duration-s", "1", "--json"])
    assert out["policy"] == "passive" and out["episodes"] == 2
    assert set(out["metrics"]) == {"wk_accel_rms_mps2", "wheel_load_rms_n",
                                   "deflection_rms_m", "return"}
    assert all(np.isfinite(v) for v in out["metrics"].values())
    assert out["metrics"]["wk_accel_rms_mps2"] > 0
    assert out["eval_seeds"][1] - out["eval_seeds"][0] == 1  # two consecutive reset seeds
    again = _json(capsys, ["evaluate", "--policy", "passive", "--episodes", "2", "--seed", "1",
                           "--duration-s", "1", "--json"])
    assert again["metrics"] == out["metrics"]


def test_evaluation_seeds_lie_above_every_training_reset_seed(tmp_path, capsys):
    """Evaluation roads are disjoint from training roads: the reset seeds ``evaluate`` uses
    (seed 0, the lowest) are above every reset seed ``train`` accepts, and ``train``
    refuses a run whose reset seeds ``1000 seed + i`` would reach them."""
    out = _json(capsys, ["evaluate", "--policy", "passive", "--episodes", "1", "--seed", "0",
                         "--duration-s", "0.05", "--json"])
    assert out["eval_seeds"][0] >= TRAIN_SEED_LIMIT
    last = (TRAIN_SEED_LIMIT - 1) // 1000  # the largest seed of a one-bus run
    for seed, n_envs in ((last + 1, 1), (last, TRAIN_SEED_LIMIT - 1000 * last + 1)):
        with pytest.raises(ValueError, match="reset seeds"):
            train(timesteps=1, out=tmp_path / "never", seed=seed, n_envs=n_envs)
    assert not (tmp_path / "never").exists()  # refused before any work


def test_evaluate_fixed_mass(capsys):
    out = _json(capsys, ["evaluate", "--policy", "skyhook", "--episodes", "2",
                         "--mass-kg", "18000", "--duration-s", "1", "--json"])
    assert out["mean_mass_kg"] == 18_000.0


def test_train_then_evaluate_path(tmp_path, capsys):
    d = tmp_path / "ppo"
    cfg = _json(capsys, ["train", "--algo", "ppo", "--timesteps", "512", "--n-envs", "2",
                         "--out", str(d), "--seed", "3", "--checkpoint-every", "256",
                         "--env-kwargs", '{"episode_duration_s": 1.0}', "--json"])
    assert cfg["algo"] == "ppo" and cfg["timesteps_done"] >= 512 and cfg["seed"] == 3
    assert (d / "model.zip").exists() and zipfile.is_zipfile(d / "model.zip")
    assert list((d / "checkpoints").glob("step_*.zip"))
    saved = json.loads((d / "config.json").read_text())
    assert saved["env_kwargs"]["episode_duration_s"] == 1.0
    assert len(saved["obs_scale"]) == 20
    out = _json(capsys, ["evaluate", "--policy", str(d), "--episodes", "2", "--json"])
    assert out["episodes"] == 2 and np.isfinite(out["metrics"]["return"])


def test_train_with_imitation_init(tmp_path, capsys):
    d = tmp_path / "bc"
    cfg = _json(capsys, ["train", "--algo", "ppo", "--timesteps", "256", "--n-envs", "2",
                         "--out", str(d), "--init-from", "skyhook", "--init-steps", "50",
                         "--init-epochs", "3",
                         "--hyperparams", '{"n_steps": 64, "policy_kwargs": '
                         '{"net_arch": [32, 32], "activation_fn": "relu"}}', "--json"])
    rep = cfg["init_report"]
    assert cfg["init_from"] == "skyhook" and rep["samples"] == 100
    assert cfg["init_epochs"] == 3
    assert 0 <= rep["action_mse"] < 1.0


def test_train_resume_continues_and_init_model_fine_tunes(tmp_path, capsys):
    d = tmp_path / "run"
    base = ["train", "--algo", "ppo", "--n-envs", "2", "--out", str(d), "--seed", "4",
            "--checkpoint-every", "128", "--env-kwargs", '{"episode_duration_s": 1.0}',
            "--hyperparams", '{"n_steps": 64, "policy_kwargs": {"net_arch": [16, 16]}}',
            "--json"]
    first = _json(capsys, base + ["--timesteps", "256"])
    assert first["timesteps_done"] == 256
    more = _json(capsys, base + ["--timesteps", "512", "--resume"])
    # continued from the 256-step checkpoint, not from scratch: 512 in total
    assert more["resumed_from_step"] == 256 and more["timesteps_done"] == 512
    steps = sorted(int(f.stem[5:]) for f in (d / "checkpoints").glob("step_*.zip"))
    assert steps == [128, 256, 384, 512]
    rows = (d / "progress.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == steps
    # fine-tuning starts from the saved parameters (other reward weights allowed)
    import stable_baselines3 as sb3
    import torch

    ft = tmp_path / "ft"
    cfg = _json(capsys, ["train", "--algo", "ppo", "--n-envs", "2", "--out", str(ft),
                         "--timesteps", "64", "--init-model", str(d / "model.zip"),
                         "--env-kwargs", '{"episode_duration_s": 1.0, "comfort_weight": 5}',
                         "--hyperparams", '{"n_steps": 32, "learning_rate": 0.0, '
                         '"policy_kwargs": {"net_arch": [16, 16]}}', "--json"])
    assert cfg["init_model"] == str(d / "model.zip")
    a = sb3.PPO.load(d / "model.zip", device="cpu").policy.state_dict()
    b = sb3.PPO.load(ft / "model.zip", device="cpu").policy.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)  # learning rate 0: unchanged
    # another network: a clear error, exit 2
    assert main(["train", "--algo", "ppo", "--n-envs", "2", "--out", str(ft), "--timesteps",
                 "64", "--init-model", str(d / "model.zip"), "--overwrite", "--json"]) == 2
    assert "init_model" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [
    ["evaluate", "--policy", "passive", "--episodes", "0"],
    ["evaluate", "--policy", "passive", "--mass-kg", "-5"],
    ["evaluate", "--policy", "/no/such/policy"],
    ["evaluate", "--policy", "bangbang"],
    ["evaluate", "--study", "robustness"],
    ["evaluate", "--study", "benchmark"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--episodes", "19"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--policies", "bangbang"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--policies", ","],
    ["evaluate", "--study", "benchmark", "--out", "x", "--preview", "lookahead,foo"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--policies", "skyhook",
     "--preview", "wheelbase"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--mass-kg", "15000"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--policy", "skyhook"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--resamples", "10"],
    ["evaluate", "--study", "robustness", "--out", "x", "--preview", "lookahead"],
    ["evaluate", "--policy", "skyhook", "--out", "x"],
    ["evaluate", "--policy", "passive", "--preview", "foo"],
    ["evaluate", "--policy", "passive", "--preview-distance-m", "-1"],
    ["evaluate", "--policy", "passive", "--preview-points", "0"],
    ["evaluate", "--policy", "passive", "--design-mass", "x"],
    ["evaluate", "--policy", "lqr", "--design-realism", "x"],
    ["evaluate", "--policy", "lqr", "--realism", "x"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--design-realism", "ideal,real"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--policies", "skyhook",
     "--design-realism", "ideal"],
    ["evaluate", "--study", "robustness", "--out", "x", "--design-realism", "ideal"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--realism", "ideal,real"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--realism", "as_built,as_built"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--workers", "0"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--workers", "2", "--scheduler",
     "tcp://localhost:8786"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--scheduler", "localhost:8786"],
    ["evaluate", "--study", "benchmark", "--out", "x", "--samples", "10"],
    ["evaluate", "--study", "robustness", "--out", "x", "--realism", "as_built"],
    ["evaluate", "--policy", "sh_add", "--workers", "2"],
    ["evaluate", "--policy", "sh_add", "--band", "0:2"],
    ["evaluate", "--study", "sensitivity", "--policy", "sh_add"],
    ["evaluate", "--study", "sensitivity", "--out", "x", "--policy", "bangbang"],
    ["evaluate", "--study", "sensitivity", "--out", "x", "--policy", "sh_add,sh_add"],
    ["evaluate", "--study", "sensitivity", "--out", "x", "--realism", "as_built"],
    ["evaluate", "--study", "sensitivity", "--out", "x", "--policies", "sh_add"],
    ["evaluate", "--study", "sensitivity", "--out", "x", "--band", "2:1"],
    ["evaluate", "--study", "sensitivity", "--out", "x", "--band", "0:11"],
    ["evaluate", "--study", "sensitivity", "--out", "x", "--checks", "1"],
    ["evaluate", "--study", "sensitivity", "--out", "x", "--episodes", "0"],
    ["evaluate", "--study", "sensitivity", "--out", "x", "--policy", "sh_add",
     "--design-mass", "true"],
    ["train", "--rollout-groups", "2", "--out", "x"],
    ["train", "--recipe", "semi_active", "--workers", "0", "--out", "x"],
    ["train", "--recipe", "semi_active", "--rollout-groups", "0", "--out", "x"],
    ["evaluate", "--policy", "skyhook", "--preview", "lookahead"],
    ["evaluate", "--policy", "default", "--design-mass", "true"],
    ["train", "--timesteps", "0", "--out", "x"],
    ["train", "--env-kwargs", "{bad", "--out", "x"],
    ["train", "--env-kwargs", '{"stroke_limit_m": -1}', "--out", "x"],
    ["train", "--mass-dist", "-100", "--out", "x"],
    ["train", "--algo", "sac", "--init-from", "skyhook", "--out", "x"],
    ["train", "--init-from", "bangbang", "--algo", "ppo", "--out", "x"],
    ["train", "--hyperparams", "[1]", "--out", "x"],
    ["train", "--resume", "--out", "no_such_run"],
    ["train", "--resume", "--init-from", "skyhook", "--algo", "ppo", "--out", "x"],
    ["train", "--init-model", "no_such.zip", "--out", "x"],
    ["train", "--init-from", "skyhook", "--algo", "ppo", "--init-epochs", "0", "--out", "x"],
])
def test_bad_arguments_exit_2(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "error" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("argv, words", [
    (["--recipe", "active", "--timesteps", "5000"], ["--timesteps", "SB3", "--recipe"]),
    (["--recipe", "active", "--algo", "ppo", "--n-envs", "2"], ["--algo", "--n-envs"]),
    (["--mass-variant", "ass1"], ["--mass-variant", "need --recipe"]),
    (["--iterations", "3"], ["--iterations", "need --recipe"]),
    (["--recipe", "active", "--max-wall-s", "-1"], ["--max-wall-s", "-1"]),
])
def test_train_flags_of_the_other_trainer_are_refused(argv, words, capsys, tmp_path,
                                                      monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["train", "--out", "x", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and all(w in err for w in words), err
    assert not (tmp_path / "x").exists()


def test_argparse_rejects_unknown_algo(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--algo", "dqn", "--out", "x"])
    assert exc.value.code == 2


def test_robustness_study_small(tmp_path, capsys):
    out = _json(capsys, ["evaluate", "--study", "robustness", "--out", str(tmp_path),
                         "--per-decile", "1", "--episodes-per-dist", "2", "--duration-s", "1",
                         "--policies", "passive,skyhook", "--json"])
    for name in ("robustness.md", "robustness.json", "deciles.png", "distributions.png"):
        assert (tmp_path / name).stat().st_size > 0
    sky, pas = out["deciles"]["skyhook"], out["deciles"]["passive"]
    assert len(sky["wk_improvement_vs_passive"]) == 10
    # the improvement per decile is 1 - mean(skyhook) / mean(passive) of that decile's
    # RMS (one episode per decile here, so the decile means are the episodes' RMS)
    np.testing.assert_allclose(
        sky["wk_improvement_vs_passive"],
        1.0 - np.array(sky["wk_accel_rms_mps2"]) / np.array(pas["wk_accel_rms_mps2"]),
        rtol=1e-12)
    np.testing.assert_allclose(
        sky["wheel_load_change_vs_passive"],
        np.array(sky["wheel_load_rms_n"]) / np.array(pas["wheel_load_rms_n"]) - 1.0,
        rtol=1e-12)
    assert np.mean(sky["wk_improvement_vs_passive"]) > 0.0  # skyhook helps comfort
    md = (tmp_path / "robustness.md").read_text()
    assert "| skyhook |" in md and "ass2" in md



def test_evaluate_rrd_records_the_evaluated_episodes(tmp_path, capsys) -> None:
    """``--rrd`` replays the first evaluation episodes; their rewards sum to the return."""
    from rerun.chunk import RrdReader

    rrd = tmp_path / "ev.rrd"
    assert main(["evaluate", "--policy", "skyhook", "--episodes", "2", "--duration-s", "2",
                 "--rrd", str(rrd), "--rrd-episodes", "2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["rrd"] == {"path": str(rrd), "episodes": 2}
    rewards: dict[str, list[float]] = {}
    for chunk in RrdReader(rrd).stream().to_chunks():
        path = chunk.entity_path
        if chunk.is_static or not path.endswith("/reward/total"):
            continue
        col = chunk.to_record_batch().column("Scalars:scalars").to_pylist()
        rewards.setdefault(path, []).extend(v[0] for v in col)
    assert len(rewards) == 2 and all("episodes/" in p for p in rewards)
    mean_return = np.mean([sum(v) for v in rewards.values()])
    assert mean_return == pytest.approx(report["metrics"]["return"], rel=1e-5)


def test_evaluate_rrd_bad_path_is_one_line_exit_2(tmp_path, capsys) -> None:
    assert main(["evaluate", "--policy", "passive", "--episodes", "1", "--rrd",
                 str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--rrd" in err and "\n" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, words", [
    (["--preview", "foo"], ["--preview", "'foo'", "none", "lookahead", "wheelbase"]),
    (["--preview-distance-m", "-1"], ["--preview-distance-m", "-1.0 m", "(0, 50] m"]),
    (["--preview-points", "200"], ["--preview-points", "200", "[1, 100]"]),
    (["--design-mass", "x"], ["--design-mass", "'x'", "robust", "nominal", "true",
                              "estimate"]),
    (["--design-realism", "real"], ["--design-realism", "'real'", "ideal", "as_built"]),
    (["--design-realism", "ideal"], ["skyhook", "design_realism"]),
    (["--preview", "lookahead"], ["skyhook", "preview"]),
])
def test_controller_option_errors_name_flag_value_and_range(argv, words, capsys) -> None:
    assert main(["evaluate", "--policy", "skyhook", "--episodes", "1", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and all(w in err for w in words), err


def test_evaluate_metrics_keys_are_the_same_for_every_controller(capsys) -> None:
    """Every registered controller and shipped policy prints the same ``metrics`` keys,
    on the same episodes for the same --seed (same eval seeds and mean mass)."""
    from busuq.controllers import CONTROLLERS
    from busuq.evaluation import METRICS, shipped_policies

    seen = set()
    for name in [*CONTROLLERS, *shipped_policies()]:
        out = _json(capsys, ["evaluate", "--policy", name, "--episodes", "2", "--seed", "4",
                             "--duration-s", "0.2", "--json"])
        assert set(out["metrics"]) == set(METRICS), name
        assert all(np.isfinite(v) for v in out["metrics"].values()), name
        seen.add((tuple(out["eval_seeds"]), out["mean_mass_kg"]))
    assert len(seen) == 1


def test_benchmark_cli_writes_its_files(tmp_path, capsys) -> None:
    out = _json(capsys, ["evaluate", "--study", "benchmark", "--out", str(tmp_path),
                         "--policies", "skyhook,lqr", "--episodes", "20", "--seed", "2",
                         "--duration-s", "0.3", "--resamples", "200", "--json"])
    assert out["study"] == "benchmark" and out["out"] == str(tmp_path)
    for name in ("benchmark.json", "report.md", "improvement.png", "deciles.png"):
        assert (tmp_path / name).stat().st_size > 0
    # ranked by W_k change; the LQR also scheduled on the mass estimate (a default row)
    assert [c["label"] for c in out["controllers"]][-1] == "passive"
    assert {c["label"] for c in out["controllers"]} == {"passive", "skyhook", "lqr",
                                                        "lqr[estimate mass]"}
    cmd = ("busuq evaluate --study benchmark --out " + str(tmp_path) + " --policies "
           "skyhook,lqr --episodes 20 --seed 2 --duration-s 0.3 --resamples 200")
    assert out["command"] == cmd and cmd in (tmp_path / "report.md").read_text()


def test_evaluate_realism_and_design_realism(capsys) -> None:
    """``--realism as_built`` evaluates the bus as built (the passive reference on it too);
    a model-based controller is designed for it unless ``--design-realism ideal``; the
    same ``metrics`` keys."""
    base = ["--policy", "lqr", "--episodes", "2", "--seed", "1", "--duration-s", "0.5",
            "--json"]
    ideal = _json(capsys, ["evaluate", *base])
    built = _json(capsys, ["evaluate", *base, "--realism", "as_built"])
    today = _json(capsys, ["evaluate", *base, "--realism", "as_built",
                           "--design-realism", "ideal"])
    assert ideal["realism"] == "ideal" and built["realism"] == today["realism"] == "as_built"
    assert today["options"] == {"design_realism": "ideal"} and built["options"] == {}
    assert set(built["metrics"]) == set(today["metrics"]) == set(ideal["metrics"])
    assert built["metrics"] != today["metrics"] != ideal["metrics"]
    assert built["mean_mass_kg"] == ideal["mean_mass_kg"]  # the same episodes
    same = _json(capsys, ["evaluate", *base, "--design-realism", "as_built"])
    assert same["metrics"] == ideal["metrics"]  # the ideal bus: the same design
    assert main(["evaluate", *base, "--realism", "real"]) == 2
    err = capsys.readouterr().err.strip()
    assert all(w in err for w in ("--realism", "'real'", "ideal", "as_built")), err


def test_evaluate_options_reach_the_controller(capsys) -> None:
    """``--preview none`` makes the preview LQR the LQR (the same gains: the same numbers),
    ``--preview wheelbase`` another controller on the same episodes."""
    base = ["--episodes", "2", "--seed", "1", "--duration-s", "0.3", "--json"]
    lqr = _json(capsys, ["evaluate", "--policy", "lqr", *base])
    none = _json(capsys, ["evaluate", "--policy", "preview_lqr", "--preview", "none", *base])
    wb = _json(capsys, ["evaluate", "--policy", "preview_lqr", "--preview", "wheelbase", *base])
    assert none["options"] == {"preview": "none"} and wb["options"] == {"preview": "wheelbase"}
    assert none["metrics"] == lqr["metrics"]
    assert wb["metrics"]["wk_accel_rms_mps2"] != lqr["metrics"]["wk_accel_rms_mps2"]
    assert wb["mean_mass_kg"] == lqr["mean_mass_kg"] and wb["eval_seeds"] == lqr["eval_seeds"]


def test_benchmark_cli_on_two_buses(tmp_path, capsys) -> None:
    out = _json(capsys, ["evaluate", "--study", "benchmark", "--out", str(tmp_path),
                         "--realism", "ideal,as_built", "--policies", "skyhook,clipped_lqr",
                         "--episodes", "20", "--duration-s", "0.2", "--resamples", "200",
                         "--json"])
    assert out["settings"]["realisms"] == ["ideal", "as_built"]
    assert {g["label"] for g in out["reality_gap"]["as_built"]["rows"]} == {"skyhook",
                                                                            "clipped_lqr"}
    assert [d["label"] for d in out["reality_gap"]["as_built"]["ideal_design"]] == [
        "clipped_lqr[ideal design]"]
    assert "--realism ideal,as_built" in out["command"]
    assert (tmp_path / "reality_gap.png").stat().st_size > 0


def test_sensitivity_cli_json(tmp_path, capsys) -> None:
    out = _json(capsys, ["evaluate", "--study", "sensitivity", "--policy", "skyhook",
                         "--out", str(tmp_path), "--episodes", "1", "--duration-s", "0.2",
                         "--samples", "8", "--checks", "2", "--band", "0.5:2", "--json"])
    assert out["study"] == "sensitivity" and out["policy"] == "skyhook"
    names = {p["name"] for p in out["parameters"]}
    assert set(out["indices"]["first_order"]) == set(out["indices"]["total"]) == names
    assert {"loo_error", "check_error", "checks"} <= set(out["error"])
    assert out["settings"]["band"] == [0.5, 2.0]
    assert "--band 0.5:2" in out["command"]
    assert json.loads((tmp_path / "sensitivity.json").read_text())["indices"] == out["indices"]
