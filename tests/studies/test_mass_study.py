"""busuq.studies.mass_study: the learned policies per load assumption, paired per mass decile."""

from __future__ import annotations

import json
import shutil

import pytest

from busuq.learned import FeatureSpec, LearnedPolicy, policy_config, save_learned_policy
from busuq.studies.mass_study import mass_study


def test_mass_study_rows_intervals_and_a_variant_equal_to_its_base(tmp_path):
    from busuq.evaluation import policy_runs, shipped_policies

    runs = tmp_path / "runs"
    real = policy_runs(shipped_policies()["active"])[0]
    for v in ("nominal", "ass1"):  # the real policy itself: no difference, exactly
        _copy_as(real, runs / v / "active", v)
    est = LearnedPolicy(policy_config({"action_mode": "active", "observe_mass": True,
                                       "mass_noise_std_kg": 190.0},
                                      FeatureSpec(mass_estimate=True), (8,)))
    save_learned_policy(est, runs / "estimate" / "active",
                        extra={"training": {"recipe": "active", "mass_variant": "estimate"}})
    res = mass_study(tmp_path / "out", runs_dir=runs, recipes=("active",), episodes=20,
                     duration_s=0.3, n_resamples=200)
    rows = res["recipes"]["active"]
    seeds = [f"real[{r.name}]" for r in policy_runs(shipped_policies()["active"])[1:]]
    assert list(rows) == ["nominal", "ass1", "real", *seeds, "estimate", "lqr[nominal]",
                          "lqr[estimate]"]
    for label in seeds:  # another training run of the real recipe, against the first
        assert "wk_vs_base" in rows[label]
    for label, r in rows.items():
        assert len(r["wk_change_deciles"]) == 10
        iv = r["wk_change"]
        assert iv["low"] <= iv["value"] <= iv["high"], label
    for v in ("nominal", "ass1"):
        assert rows[v]["wk_vs_base"] == {"value": 0.0, "low": 0.0, "high": 0.0}
        assert rows[v]["wk_change"]["value"] == rows["real"]["wk_change"]["value"]
    assert "wk_vs_base" in rows["estimate"] and "wk_vs_base" in rows["lqr[estimate]"]
    assert "wk_vs_base" not in rows["real"] and "wk_vs_base" not in rows["lqr[nominal]"]
    assert rows["lqr[estimate]"]["policy"]["options"]["design_mass"] == "estimate"
    on_disk = json.loads((tmp_path / "out" / "mass_study.json").read_text())
    assert on_disk["recipes"]["active"]["real"]["wk_change"] == rows["real"]["wk_change"]
    md = (tmp_path / "out" / "mass_study.md").read_text()
    assert all(f"| {label} |" in md for label in rows)
    assert (tmp_path / "out" / "deciles.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "deciles.png", "mass_study.json", "mass_study.md"]


def _copy_as(run, dest, variant):
    """A copy of a training run whose record says it was trained as ``variant`` (the
    weights' sha256 in its config covers policy.pt only)."""
    shutil.copytree(run, dest)
    cfg = json.loads((dest / "config.json").read_text())
    cfg["training"]["mass_variant"] = variant
    (dest / "config.json").write_text(json.dumps(cfg))


def test_mass_study_reads_each_run_s_own_config_not_its_folder(tmp_path):
    """A run trained under the real fleet, put in the ``nominal`` folder, is refused by
    name before anything is evaluated (it was reported as the nominal variant before)."""
    from busuq.evaluation import policy_runs, shipped_policies

    runs = tmp_path / "runs"
    real = policy_runs(shipped_policies()["active"])[0]
    shutil.copytree(real, runs / "nominal" / "active")  # its record: mass_variant real
    _copy_as(real, runs / "ass1" / "active", "ass1")
    with pytest.raises(ValueError, match=r"nominal.*mass_variant='real'|mass_variant='real'"
                       r".*'nominal'") as info:
        mass_study(tmp_path / "out", runs_dir=runs, recipes=("active",), episodes=20,
                   duration_s=0.1, n_resamples=100)
    assert "config.json" in str(info.value)
    (runs / "nominal" / "active").rename(tmp_path / "elsewhere")
    _copy_as(real, runs / "nominal" / "active", "nominal")
    cfg = json.loads((runs / "ass1" / "active" / "config.json").read_text())
    cfg["training"]["recipe"] = "semi_active"
    (runs / "ass1" / "active" / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="recipe 'semi_active'"):
        mass_study(tmp_path / "out", runs_dir=runs, recipes=("active",), episodes=20,
                   duration_s=0.1, n_resamples=100)
    assert not (tmp_path / "out").exists()


def test_mass_study_checks_its_arguments_before_evaluating(tmp_path):
    with pytest.raises(ValueError, match="n_resamples"):
        mass_study(tmp_path / "out", recipes=("active",), episodes=20, n_resamples=10)
    with pytest.raises(ValueError, match="recipe"):
        mass_study(tmp_path / "out", recipes=("bogus",), episodes=20)
    assert not (tmp_path / "out").exists()


def test_mass_study_names_a_missing_variant(tmp_path):
    with pytest.raises(FileNotFoundError, match="--mass-variant nominal"):
        mass_study(tmp_path / "out", runs_dir=tmp_path, recipes=("active",), episodes=20,
                   duration_s=0.1, n_resamples=100)
